"""Index backends at scale: recall@10 of models against exact search, search latency, build time and
memory, on databases of 100k and 1M views grown from a real index.

    python -m bench.scale_bench --index DIR [--sizes 100000 1000000] [--backends NAME ...]
                                [--queries 200] [--work DIR] [--json FILE] [--out BENCHMARKS.md]

The database: the real descriptor vectors of the index in DIR (a faiss-flat index, e.g. the 300 PSB
meshes), then perturbed copies of its models until the size is reached: each copy is a model of its
own whose every view vector has Gaussian noise of COPY_NOISE times its norm added (renormalised; a
cosine of about 0.9 to the original). The queries: Quick, Draw! doodles of the index's classes,
described by the index's own descriptor. Ground truth: each query's 10 best models by exact cosine.

Each backend ([faiss] and [milvus] config sections, CLOUDSKETCH_CONFIG) is built, model by model as
the index build and AddModels add them, in a process of its own; measured there: build time (until
saved, as the index build ends), resident memory it added (per million views), and for each query, one at a time on
one thread, the search the index makes for 10 models (services.retrieval.index: 256 rows, widened
until 10 models are whole) and the recall@10 of its models.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import json
import multiprocessing
import os
import resource
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .report import machine, save_results, write_section

COPY_NOISE = 0.5
K_MODELS = 10
FIRST_ROWS = 256  # what SketchIndex.search asks a backend for first (k = 10)
BACKENDS = ("faiss-flat", "faiss-hnsw", "faiss-ivfpq", "milvus")
CHUNK_MODELS = 256
HNSW_KEYS = ("hnsw_m", "hnsw_ef_construction", "hnsw_ef_search", "hnsw_storage", "train_size")
IVFPQ_KEYS = ("ivf_nlist", "ivf_nprobe", "pq_m", "refine", "refine_factor", "train_size")
MILVUS_KEYS = ("index_type", "consistency", "hnsw_m", "ef_construction", "ef", "nlist", "nprobe")


def _rss(pids: Sequence[int] = ()) -> int:
    """Resident bytes of this process, or of the given processes together (a server's)."""
    total = 0
    for pid in pids or ["self"]:
        with open(f"/proc/{pid}/statm") as f:
            total += int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    return total


# --- the database ---------------------------------------------------------------------------------
def base_vectors(index_dir: Path) -> tuple[np.ndarray, np.ndarray, object]:
    """The index's vectors (its faiss-flat rows), each row's model position, and the index."""
    from services.retrieval.index import SketchIndex

    index = SketchIndex.load(index_dir)
    if index.backend.name != "faiss-flat":
        raise ValueError(f"{index_dir}: the bench grows a faiss-flat index, this one is {index.backend.name}")
    vectors = index.backend._index.reconstruct_n(0, index.backend.ntotal)
    return vectors, index.views["model"].astype(np.int64), index


def write_database(vectors: np.ndarray, owners: np.ndarray, size: int, path: Path) -> np.ndarray:
    """size views (whole models) into the float32 file `path`; -> each row's model number."""
    per_model = [np.flatnonzero(owners == m) for m in range(int(owners.max()) + 1)]
    rows_of_model, written, copy = [], 0, 0
    with open(path, "wb") as f:
        while written < size:
            rng = np.random.default_rng(copy)
            for rows in per_model:
                v = vectors[rows]
                if copy:
                    noise = rng.normal(size=v.shape).astype(np.float32) / np.sqrt(v.shape[1])
                    v = v + COPY_NOISE * np.linalg.norm(v, axis=1, keepdims=True) * noise
                    v /= np.linalg.norm(v, axis=1, keepdims=True)
                f.write(np.ascontiguousarray(v, dtype=np.float32).tobytes())
                rows_of_model.append(len(rows))
                written += len(rows)
                if written >= size:
                    break
            copy += 1
    return np.repeat(np.arange(len(rows_of_model)), rows_of_model)


def read_models(path: Path, dim: int, owners: np.ndarray, first: int, count: int) -> list[tuple[int, np.ndarray]]:
    """Models first..first+count-1 of the database file: (model number, its vectors)."""
    starts = np.searchsorted(owners, np.arange(first, first + count + 1))
    rows = int(starts[-1] - starts[0])
    block = np.fromfile(path, dtype=np.float32, count=rows * dim, offset=int(starts[0]) * dim * 4).reshape(-1, dim)
    return [(first + i, block[starts[i] - starts[0] : starts[i + 1] - starts[0]]) for i in range(count)]


def exact_models(path: Path, dim: int, owners: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """(Q, K_MODELS): each query's best models by their best view's exact cosine."""
    n_models = int(owners.max()) + 1
    best = np.full((len(queries), n_models), -np.inf, dtype=np.float32)
    for first in range(0, n_models, CHUNK_MODELS):
        models = read_models(path, dim, owners, first, min(CHUNK_MODELS, n_models - first))
        for m, v in models:
            best[:, m] = (queries @ v.T).max(axis=1)
    return np.argsort(-best, axis=1, kind="stable")[:, :K_MODELS]


# --- one backend, in a process of its own ----------------------------------------------------------
def _top_models(rows: np.ndarray, owners: np.ndarray) -> list[int]:
    found = owners[rows[rows >= 0]]
    _, first = np.unique(found, return_index=True)
    return [int(found[i]) for i in sorted(first)][:K_MODELS]


def run_backend(
    name: str,
    path: str,
    dim: int,
    owners: np.ndarray,
    queries: np.ndarray,
    truth: np.ndarray,
    work: str,
    server_pids: Sequence[int] = (),
):
    """server_pids: the processes that hold the backend's data when it is a server (Milvus
    standalone): their resident memory is the backend's, not this client's."""
    import faiss

    from services.retrieval.backend import StoredModel, make_backend
    from services.retrieval.records import CatalogEntry
    from services.retrieval.server import load_config

    config = load_config()
    if name == "milvus" and not config.milvus.uri:  # embedded Milvus Lite, in this process
        config = dataclasses.replace(config, milvus=dataclasses.replace(config.milvus, uri=f"{work}/lite.db"))
    n_models, total = int(owners.max()) + 1, len(owners)
    rss0 = _rss(server_pids)
    start = time.perf_counter()
    backend = make_backend(name, dim, config)
    for first in range(0, n_models, CHUNK_MODELS):
        for m, v in read_models(Path(path), dim, owners, first, min(CHUNK_MODELS, n_models - first)):
            entry = CatalogEntry(f"C{m % 300}/m{m}", f"C{m % 300}", f"m{m}.off", None, len(v))
            backend.add(v, StoredModel(entry, np.tile([[0.0, 0.0, 1.0]], (len(v), 1))))
    backend.save(Path(work) / "saved")  # as the index build ends (a trained backend trains on what it holds)
    build_s = time.perf_counter() - start
    memory = _rss(server_pids) - rss0
    faiss.omp_set_num_threads(1)  # as the retrieval service searches (search_threads = 1)
    latencies, recalls = [], []
    for warm in queries[:5]:
        backend.search(warm[None], FIRST_ROWS)
    for q, want in zip(queries, truth, strict=True):
        t0 = time.perf_counter()
        wanted = FIRST_ROWS
        while True:  # as SketchIndex.search widens until it has 10 whole models
            _, rows = backend.search(q[None], wanted)
            models = _top_models(rows[0], owners)
            if len(models) >= K_MODELS or wanted >= total:
                break
            wanted = min(total, wanted * 4)
        latencies.append(time.perf_counter() - t0)
        recalls.append(len(set(models) & set(want.tolist())) / K_MODELS)
    settings = {"faiss": dataclasses.asdict(config.faiss), "milvus": dataclasses.asdict(config.milvus)}
    settings["milvus"].update(token="", token_file=None)  # never a credential in a result file
    return {
        "backend": name,
        "views": total,
        "models": n_models,
        "recall_at_10": float(np.mean(recalls)),
        "p50_ms": 1000 * float(np.percentile(latencies, 50)),
        "p99_ms": 1000 * float(np.percentile(latencies, 99)),
        "build_s": build_s,
        "memory_mb": memory / 2**20,
        "memory_gb_per_million_views": memory / 2**30 * 1e6 / total,
        "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
        "memory_of": "server processes" if server_pids else "the backend's process",
        # what a local backend holds, as it saves it (a shared one saves only its row order)
        "saved_gb_per_million_views": (Path(work) / "saved").stat().st_size / 2**30 * 1e6 / total,
        "settings": {} if name == "faiss-flat" else settings[name.split("-")[0]],
    }


# --- the whole bench -------------------------------------------------------------------------------
def query_vectors(index, count: int, seed: int = 0) -> np.ndarray:
    from bench.queries import quickdraw_queries

    queries = [q for q in quickdraw_queries() if q.psb_class in set(index.categories)]
    pick = np.random.default_rng(seed).choice(len(queries), min(count, len(queries)), replace=False)
    return np.stack([index.descriptor.compute(queries[i].image) for i in sorted(pick)]).astype(np.float32)


def run(
    index_dir: Path,
    sizes,
    backends,
    n_queries: int,
    work: Path,
    json_path: Path | None = None,
    command: str = "",
    server_pids: Sequence[int] = (),
) -> dict:
    vectors, owners0, index = base_vectors(index_dir)
    queries = query_vectors(index, n_queries)
    dim = vectors.shape[1]
    work.mkdir(parents=True, exist_ok=True)
    result = {
        "command": command,
        "machine": machine(),
        "index": str(index_dir),
        "base": {
            "models": index.model_count,
            "views": index.view_count,
            "dim": dim,
            "descriptor": index.descriptor.name,
        },
        "queries": len(queries),
        "copy_noise": COPY_NOISE,
        "date": time.strftime("%Y-%m-%d"),
        "runs": [],
    }
    for size in sizes:
        path = work / f"views-{size}.f32"
        owners = write_database(vectors, owners0, size, path)
        truth = exact_models(path, dim, owners, queries)
        for name in backends:
            lite = work / f"lite-{size}"
            shutil.rmtree(lite, ignore_errors=True)
            lite.mkdir()
            ctx = multiprocessing.get_context("spawn")
            with concurrent.futures.ProcessPoolExecutor(1, mp_context=ctx) as pool:
                pids = server_pids if name == "milvus" else ()
                row = pool.submit(run_backend, name, str(path), dim, owners, queries, truth, str(lite), pids).result()
            shutil.rmtree(lite, ignore_errors=True)
            print(json.dumps(row), flush=True)
            result["runs"].append(row)
            save_results(json_path, result)  # each row as it comes: a long run keeps what it measured
        path.unlink()
    result["machine_end"] = f"load average {os.getloadavg()[0]:.1f} when the run ended"
    save_results(json_path, result)
    return result


TARGETS = {"recall_at_10": 0.95, "p50_ms": 20.0, "memory_gb_per_million_views": 1.5}  # at 1M views


def _targets(rows: list[dict]) -> list[str]:
    """Which backends meet the targets at the largest size measured (recall at least, the others at most)."""
    largest = max(r["views"] for r in rows)
    out = []
    for r in (r for r in rows if r["views"] == largest):
        missed = [
            f"{key} {r[key]:.3g}"
            for key, bound in TARGETS.items()
            if (r[key] < bound if key == "recall_at_10" else r[key] > bound)
        ]
        verdict = "meets every target" if not missed else "misses " + ", ".join(missed)
        out.append(f"- {_label(r)} at {largest:,} views {verdict}")
    measured = {_label(r) for r in rows if r["views"] == largest}
    for name in sorted({_label(r) for r in rows} - measured):
        out.append(f"- {name}: not run at {largest:,} views")
    targets = ", ".join(f"{k} {'>=' if k == 'recall_at_10' else '<='} {v}" for k, v in TARGETS.items())
    return [f"Targets ({targets}):", *out]


def _label(row: dict) -> str:
    """The backend, and for milvus its index type and consistency (rows before that setting: Strong)."""
    if row["backend"] != "milvus":
        return row["backend"]
    values = row.get("settings", {})
    return f"milvus ({values.get('index_type', '?')}, {values.get('consistency', 'Strong')})"


def _saved(row: dict) -> str:
    size = row.get("saved_gb_per_million_views")
    return "-" if size is None or row["backend"] == "milvus" else f"{size:.2f}"


def markdown(results: list[dict]) -> str:
    """One table of every run of the results (each a run's JSON: its command, machine and date said)."""
    result = results[0]
    b = result["base"]
    runs = "; ".join(
        f"`{r['command']}` ({r['date']}; {r['machine']}, {r.get('machine_end', 'unfinished')})" for r in results
    )
    lines = [
        "## Index backends at scale: 100k and 1M views",
        "",
        f"{runs}. The database: the",
        f"{b['descriptor']} vectors ({b['dim']} dimensions) of {b['models']} models' {b['views']} views,",
        f"then perturbed copies of those models (noise {result['copy_noise']} x each vector's norm, renormalised)",
        f"up to the size; {result['queries']} Quick, Draw! doodles of the index's classes as queries. Recall@10:",
        "the share of each query's 10 best models (exact cosine) among the backend's 10; latency: the",
        "index's search for 10 models (256 rows, widened until 10 whole models), one query at a time on",
        "one thread; memory: the resident memory the backend's process grew by (allocator slack",
        "included; a Milvus server's processes, --server-pids, for milvus on a server), and the size of the",
        "index the backend saves (what a FAISS index holds), per million views.",
        "",
        "| views | backend | recall@10 | p50 ms | p99 ms | build s | GB / 1M views, resident | GB / 1M views, saved |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in (row for result in results for row in result["runs"]):
        lines.append(
            f"| {r['views']:,} | {_label(r)} | {r['recall_at_10']:.3f} | {r['p50_ms']:.1f} | {r['p99_ms']:.1f} "
            f"| {r['build_s']:.0f} | {r['memory_gb_per_million_views']:.2f} | {_saved(r)} |"
        )
    lines += ["", *_targets([row for result in results for row in result["runs"]])]
    settings = {_label(r): r for result in results for r in result["runs"] if r["settings"]}
    lines += ["", "Settings (services/retrieval/backend_config.py defaults unless CLOUDSKETCH_CONFIG said else):"]
    for label, r in sorted(settings.items()):
        name, values = r["backend"], r["settings"]
        keys = MILVUS_KEYS if name == "milvus" else HNSW_KEYS if name == "faiss-hnsw" else IVFPQ_KEYS
        where = f" (memory: {r['memory_of']})" if "memory_of" in r else ""
        lines.append(f"- {label}{where}: " + ", ".join(f"{k} = {values[k]!r}" for k in keys if k in values))
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.scale_bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--index", type=Path, help="a faiss-flat index to grow (e.g. the 300 PSB meshes')")
    p.add_argument("--sizes", type=int, nargs="+", default=[100_000, 1_000_000])
    p.add_argument("--backends", nargs="+", default=list(BACKENDS))
    p.add_argument("--queries", type=int, default=200)
    p.add_argument("--work", type=Path, default=Path("out/scale_bench"), help="the databases' files (deleted after)")
    p.add_argument("--json", type=Path, default=Path("bench/results/scale_bench.json"))
    p.add_argument("--out", type=Path, default=None, help="write the table into this BENCHMARKS.md")
    p.add_argument("--report", type=Path, nargs="+", default=None, help="no run: the table of these results' files")
    p.add_argument(
        "--server-pids",
        type=int,
        nargs="+",
        default=[],
        help="with [milvus] uri set: the Milvus server's processes, whose resident memory is the backend's",
    )
    a = p.parse_args(argv)
    if a.report:
        results = [json.loads(path.read_text()) for path in a.report]
    elif a.index is None:
        p.error("--index DIR (or --report FILE ...) is needed")
    else:
        command = "python -m bench.scale_bench " + " ".join(argv if argv is not None else sys.argv[1:])
        results = [run(a.index, a.sizes, a.backends, a.queries, a.work, a.json, command, a.server_pids)]
    if a.out:
        write_section(a.out, "scale-bench", markdown(results))
    print(markdown(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
