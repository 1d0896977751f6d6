"""The backends' config sections ([faiss], [milvus]) and limits, and the milvus backend's refusals:
a model without its catalogue entry or with too many views, a collection of another index, a
collection gone, a server that does not answer."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from services.core.config import load_section
from services.core.errors import Unavailable
from services.retrieval.backend import StoredModel, make_backend
from services.retrieval.backend_config import FaissConfig, MilvusConfig, pq_sub_quantisers
from services.retrieval.config import RetrievalConfig
from services.retrieval.index import SketchIndex
from services.retrieval.persistence import IndexIntegrityError
from services.retrieval.records import CatalogEntry
from services.retrieval.server import load_config

from .test_retrieval_shapes import SHAPES, views_of

pytest.importorskip("pymilvus", reason="the milvus extra: pip install '.[milvus]'")
from services.retrieval.milvus_backend import MAX_VIEWS, MilvusBackend  # noqa: E402


def _model(model_id: str = "C/x", views: int = 2) -> StoredModel:
    entry = CatalogEntry(model_id, "C", f"{model_id}.off", None, views)
    return StoredModel(entry, np.tile([[0.0, 0.0, 1.0]], (views, 1)))


def _unit(n: int, dim: int = 8, seed: int = 0) -> np.ndarray:
    v = np.random.default_rng(seed).normal(size=(n, dim))
    return (v / np.linalg.norm(v, axis=1, keepdims=True)).astype(np.float32)


def _milvus(tmp_path, **kw) -> RetrievalConfig:
    return dataclasses.replace(load_config(), milvus=MilvusConfig(uri=str(tmp_path / "lite.db"), **kw))


@pytest.mark.parametrize(
    ("cls", "field", "value", "message"),
    [
        (FaissConfig, "hnsw_m", 0, "hnsw_m must be >= 1"),
        (FaissConfig, "ivf_nlist", -1, "ivf_nlist must be >= 0"),
        (FaissConfig, "hnsw_storage", "pq", "hnsw_storage must be one of"),
        (FaissConfig, "refine", "fp8", "refine must be one of"),
        (MilvusConfig, "ef", 0, "ef must be >= 1"),
        (MilvusConfig, "timeout_s", 0.0, "timeout_s must be > 0"),
        (MilvusConfig, "consistency", "strong", "consistency must be one of Strong, Bounded"),
    ],
)
def test_bad_settings_are_refused_naming_the_field(cls, field, value, message):
    with pytest.raises(ValueError, match=message):
        cls(**{field: value})


def test_settings_come_from_their_sections_in_the_environment():
    config = load_section(
        RetrievalConfig,
        "retrieval",
        env={"CLOUDSKETCH_FAISS_HNSW_EF_SEARCH": "64", "CLOUDSKETCH_MILVUS_URI": "http://milvus:19530"},
    )
    assert config.faiss.hnsw_ef_search == 64 and config.milvus.uri == "http://milvus:19530"


def test_credentials_are_read_from_a_file_and_a_missing_file_is_named(tmp_path):
    (tmp_path / "token").write_text("root:secret\n")
    assert MilvusConfig(token_file=tmp_path / "token").credentials() == "root:secret"
    with pytest.raises(ValueError, match="token_file"):
        MilvusConfig(token_file=tmp_path / "none").credentials()


def test_product_quantisation_divides_the_dimension():
    assert pq_sub_quantisers(1128) == 141 and pq_sub_quantisers(256) == 32 and pq_sub_quantisers(64, 16) == 16
    with pytest.raises(ValueError, match="does not divide"):
        pq_sub_quantisers(1128, 10)


def test_milvus_wants_each_model_whole_and_at_most_its_view_limit(tmp_path):
    b = MilvusBackend(8, _milvus(tmp_path))
    with pytest.raises(ValueError, match="needs the model"):
        b.add(_unit(2))
    with pytest.raises(ValueError, match=f"at most {MAX_VIEWS}"):
        b.add(_unit(MAX_VIEWS + 1), _model(views=MAX_VIEWS + 1))
    with pytest.raises(ValueError, match="3 vectors for 2 directions"):
        b.add(_unit(3), _model(views=2))
    b.add(_unit(2), _model())
    with pytest.raises(ValueError, match="already in collection"):
        b.add(_unit(2, seed=1), _model())
    assert b.ntotal == 2


@pytest.mark.parametrize("level", ["Strong", "Bounded", "Session", "Eventually"])
def test_each_consistency_level_searches_and_counts_through_milvus(tmp_path, level):
    b = MilvusBackend(8, _milvus(tmp_path, consistency=level))
    vectors = _unit(2)
    b.add(vectors, _model())
    scores, rows = b.search(vectors[1:], 2)
    assert rows[0, 0] == 1 and scores[0, 0] == pytest.approx(1.0, abs=1e-5)
    assert b._count() == 2 and b.added_elsewhere() == []


def test_a_new_index_refuses_a_collection_that_holds_another_ones_views(tmp_path):
    first = MilvusBackend(8, _milvus(tmp_path, collection="views"))
    first.add(_unit(2), _model())
    second = MilvusBackend(8, _milvus(tmp_path, collection="views"))
    with pytest.raises(ValueError, match="already holds 2 views of another index"):
        second.add(_unit(2), _model("C/y"))


def test_an_index_whose_collection_is_gone_is_refused(tmp_path):
    from services.retrieval.galif import GalifBof

    config = _milvus(tmp_path)
    descriptor = GalifBof(vocab_size=16)
    descriptor.fit([d for shape in SHAPES for d in views_of(shape)])
    index = SketchIndex.create(descriptor, make_backend("milvus", descriptor.dim, config), "test", {})
    index.add_encoded("C/x", "C", "x.off", _unit(2, descriptor.dim), np.eye(3)[:2])
    index.save(tmp_path / "index")
    index.backend._connect().drop_collection(index.backend.collection)
    with pytest.raises(IndexIntegrityError, match="no collection"):
        SketchIndex.load(tmp_path / "index", backend_factory=lambda name, dim: make_backend(name, dim, config))


def test_a_server_that_does_not_answer_is_unavailable():
    config = dataclasses.replace(load_config(), milvus=MilvusConfig(uri="http://127.0.0.1:1", timeout_s=2))
    with pytest.raises(Unavailable, match="milvus at http://127.0.0.1:1"):
        MilvusBackend(8, config).add(_unit(2), _model())


def test_a_restarted_milvus_server_serves_the_saved_index(tmp_path):
    """A Milvus server restarted holds its collections released: opening the index loads it again."""
    from tests.milvus_server import MilvusServer

    with MilvusServer() as server:
        config = dataclasses.replace(load_config(), milvus=MilvusConfig(uri=server.uri))
        b = MilvusBackend(8, config)
        vectors = _unit(4)
        b.add(vectors[:2], _model("C/x"))
        b.add(vectors[2:], _model("C/y"))
        b.save(tmp_path / "vectors.milvus")
        b.close()
        server.stop()
        server.start()
        again = MilvusBackend(8, config)
        again.load(tmp_path / "vectors.milvus")
        _, ids = again.search(vectors, 1)
        assert ids[:, 0].tolist() == [0, 1, 2, 3]


def test_catching_up_lists_more_models_than_one_query_returns(tmp_path, monkeypatch):
    import services.retrieval.milvus_backend as milvus_backend

    monkeypatch.setattr(milvus_backend, "MAX_TOPK", 8)  # a query's row limit, small: the key range is split
    config = _milvus(tmp_path)
    first = MilvusBackend(8, config)
    first.add(_unit(2), _model("C/first"))
    first.save(tmp_path / "vectors.milvus")
    other = MilvusBackend(8, config)
    other.load(tmp_path / "vectors.milvus")
    for m in range(30):
        first.add(_unit(2, seed=m + 1), _model(f"C/m{m:02d}"))
    seen = other.added_elsewhere()
    assert sorted(m.entry.model_id for m in seen) == [f"C/m{m:02d}" for m in range(30)]
    assert other.ntotal == first.ntotal == 62
