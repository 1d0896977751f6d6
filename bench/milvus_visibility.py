"""How soon one retrieval replica finds a model another added, per Milvus consistency level.

    python -m bench.milvus_visibility --uri http://HOST:19530 [--levels Strong Session] [--models 12]

Two milvus backends on one collection of a Milvus server, as two retrieval replicas hold them: the
first adds a model of 4 views, the second asks its catch-up (`added_elsewhere`, what SketchIndex
calls before each search) and searches for the model's first view until it is found; the time from
the add's return to that search's answer, per model, and the second's search time. Each level gets a
collection of its own, dropped after. Prints one JSON object (medians and maxima in ms).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
import uuid

import numpy as np

from .report import machine

VIEWS = 4
DIM = 64


def _backend(uri: str, level: str, collection: str):
    from services.retrieval.backend_config import MilvusConfig
    from services.retrieval.milvus_backend import MilvusBackend
    from services.retrieval.server import load_config

    milvus = MilvusConfig(uri=uri, consistency=level, collection=collection)
    return MilvusBackend(DIM, dataclasses.replace(load_config(), milvus=milvus))


def measure(uri: str, level: str, models: int, timeout_s: float = 30.0) -> dict:
    from services.retrieval.backend import StoredModel
    from services.retrieval.records import CatalogEntry

    collection = f"visibility_{uuid.uuid4().hex[:10]}"
    writer, reader = _backend(uri, level, collection), _backend(uri, level, collection)
    reader._connect()  # a replica that serves (an empty index is never asked to catch up)
    rng = np.random.default_rng(0)
    found, searches = [], []
    try:
        for m in range(models):
            v = rng.standard_normal((VIEWS, DIM)).astype(np.float32)
            v /= np.linalg.norm(v, axis=1, keepdims=True)
            entry = CatalogEntry(f"C/m{m}", "C", f"m{m}.off", None, VIEWS)
            writer.add(v, StoredModel(entry, np.tile([[0.0, 0.0, 1.0]], (VIEWS, 1))))
            start = time.perf_counter()
            while time.perf_counter() - start < timeout_s:
                if reader.added_elsewhere():
                    t = time.perf_counter()
                    _, rows = reader.search(v[:1], 1)
                    searches.append(time.perf_counter() - t)
                    if rows[0, 0] >= 0:
                        break
            else:
                raise TimeoutError(f"{level}: model {m} not found within {timeout_s} s")
            found.append(time.perf_counter() - start)
    finally:
        writer._connect().drop_collection(collection)
    ms = np.array(found) * 1000
    return {
        "consistency": level,
        "models": models,
        "found_after_ms_median": float(np.median(ms)),
        "found_after_ms_max": float(ms.max()),
        "search_ms_median": float(np.median(searches) * 1000),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.milvus_visibility", description=__doc__.split("\n\n")[0])
    p.add_argument("--uri", required=True, help="a Milvus server, e.g. http://127.0.0.1:19530")
    p.add_argument("--levels", nargs="+", default=["Strong", "Bounded", "Session", "Eventually"])
    p.add_argument("--models", type=int, default=12)
    a = p.parse_args(argv)
    runs = [measure(a.uri, level, a.models) for level in a.levels]
    print(json.dumps({"machine": machine(), "date": time.strftime("%Y-%m-%d"), "uri": a.uri, "runs": runs}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
