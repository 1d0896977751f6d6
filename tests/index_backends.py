"""Every index backend, as the contract tests and the growth tests run them: its retrieval config
(the two Milvus ones against Milvus Lite embedded in the test process, and against a Milvus server
process), and an index copied into it from a built faiss-flat index."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from services.retrieval.backend import make_backend
from services.retrieval.backend_config import MilvusConfig
from services.retrieval.config import RetrievalConfig
from services.retrieval.index import SketchIndex
from services.retrieval.server import load_config

# (test id, entry point): one row per backend, each Milvus one once per way of running it.
BACKENDS = {
    "faiss-flat": "faiss-flat",
    "faiss-hnsw": "faiss-hnsw",
    "faiss-ivfpq": "faiss-ivfpq",
    "milvus-lite": "milvus",
    "milvus-server": "milvus",
}
SHARED = {"milvus-lite", "milvus-server"}  # what other processes add is seen


def backend_config(kind: str, tmp_path: Path, request, **overrides) -> RetrievalConfig:
    """The retrieval config of backend `kind`; milvus-server starts (once a session) a real server."""
    milvus = MilvusConfig()
    if kind == "milvus-lite":
        milvus = MilvusConfig(uri=str(tmp_path / "milvus-lite.db"))
    elif kind == "milvus-server":
        milvus = MilvusConfig(uri=request.getfixturevalue("milvus_server").uri)
    return dataclasses.replace(load_config(port=0, **overrides), backend=BACKENDS[kind], milvus=milvus)


def copy_index(source: Path, out: Path, config: RetrievalConfig) -> Path:
    """The faiss-flat index saved in `source`, its vectors added model by model into a new index of
    config's backend (what AddModels does), saved in `out`."""
    built = SketchIndex.load(source)
    vectors = built.backend._index.reconstruct_n(0, built.backend.ntotal)  # faiss-flat's own vectors
    views = built.views
    backend = make_backend(config.backend, built.descriptor.dim, config)
    index = SketchIndex.create(built.descriptor, backend, built.view_set, built.camera_params)
    for pos, m in enumerate(built.models):
        rows = views["model"] == pos
        index.add_encoded(m.model_id, m.category, m.source, vectors[rows], views["direction"][rows], m.faces)
    index.set_category_calibration(built.category_turns, built.category_offsets)
    index.save(out)
    return out
