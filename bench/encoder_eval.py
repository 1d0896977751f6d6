"""sketch-cnn training settings compared on drawings cached once (bench.drawing_cache), on doodles.

    python -m bench.encoder_eval --cache CACHE [--galif-from INDEX] [--galif-weight 0.3,0.5] \\
        --variant index --variant '{"pretrained": "none"}' --variant '{"epochs": 3}' [--train-every 1] \\
        [--split tune[,report]] [--class-pooling 0.8 --class-pooling-top 4] [--save DIR] --out F.json

Each variant (SketchCnn keyword arguments) is trained as the index build trains it
(SketchCnn.fit_from_features on every cached drawing with its category and model) and indexed:
alone, or with --galif-from as galif-cnn, its galif-bof half taken from that index's vectors at
the cache's views (an index of the same models whose views include the cache's, e.g. the default
build, or a galif-bof index of the cache that --build-galif makes: galif-bof does not depend on the
network, so it is computed once); the variant 'index' is
that index itself at the cache's views, its network as it was built. The doodles of a half of
quickdraw_dev (settings are chosen on 'tune', bench.doodle_split) then rank the models as
bench.eval_retrieval does (no query turns, no refinement, the index uncalibrated; each galif weight
and half listed). --train-every K trains on every K-th cached view only (a cheaper look; the
index keeps all). --save DIR writes each index (DIR/<variant>-w<weight>), for bench.eval_retrieval. Prints NN,
mAP and the lowest classes a variant, its training time (wall and CPU seconds), and writes them
as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from bench.drawing_cache import load_cache
from bench.report import machine, save_results


def cnn_features(cache: Path, models: list, workers: int) -> np.ndarray:
    """(N, 2, S*S) uint8 sketch-cnn inputs of every cached drawing, computed once into the cache."""
    from services.retrieval.sketch_cnn import SketchCnn

    d = SketchCnn()
    path = cache / ("cnn_inputs_" + "_".join(f"{k}{v}" for k, v in sorted(d.params().items())) + ".npy")
    n = sum(len(m.drawings) for m in models)
    if path.exists():
        feats = np.load(path, mmap_mode="r")
        if len(feats) == n:
            return feats
    with ThreadPoolExecutor(workers) as pool:  # OpenCV releases the GIL
        feats = np.stack(list(pool.map(d.local_features, (img for m in models for img in m.drawings))))
    np.save(path, feats)
    return feats


def build_galif(out: Path, meta: dict, models: list, workers: int) -> None:
    """A galif-bof index of the cached drawings (the index build's settings) into `out`."""
    from services.retrieval.build import DRAWING_SIZE, index_from_drawings
    from services.retrieval.descriptor import make_descriptor
    from services.retrieval.faiss_backend import FaissFlat

    desc = make_descriptor("galif-bof")
    camera = {**DRAWING_SIZE, "line_mode": meta["line_mode"]}
    index_from_drawings(desc, FaissFlat(desc.dim), models, meta["view_set"], camera, workers).save(out)


def index_vectors(index_dir: Path, models: list):
    """(the saved galif-cnn or galif-bof index's descriptor, {model id: (V, dim) its vectors at the
    cache's views})."""
    from services.retrieval.index import SketchIndex

    index = SketchIndex.load(index_dir)
    desc = index.descriptor
    if desc.name not in ("galif-cnn", "galif-bof"):
        raise ValueError(f"--galif-from: {index_dir} is a {desc.name} index, not galif-cnn or galif-bof")
    vectors = index.backend._index.reconstruct_n(0, index.backend.ntotal)
    views = index.views
    position = {m.model_id: i for i, m in enumerate(index.models)}
    out = {}
    for m in models:
        rows = np.flatnonzero(views["model"] == position[m.model_id])
        cos = np.asarray(m.directions) @ views["direction"][rows].T
        if not (cos.max(axis=1) > 1 - 1e-6).all():
            raise ValueError(f"--galif-from: {m.model_id}'s views are not the cache's")
        out[m.model_id] = vectors[rows[np.argmax(cos, axis=1)]]
    return desc, out


def galif_part(vectors: np.ndarray, desc) -> np.ndarray:
    if desc.name == "galif-bof":
        return vectors
    g = vectors[:, : desc.galif.dim]
    return g / np.linalg.norm(g, axis=1, keepdims=True).clip(1e-12)


def saved_index(meta: dict, models, saved) -> object:
    """The --galif-from index itself, cut down to the cache's views (its network as it was built)."""
    from services.retrieval.build import DRAWING_SIZE
    from services.retrieval.faiss_backend import FaissFlat
    from services.retrieval.index import SketchIndex

    desc, vectors = saved
    index = SketchIndex.create(
        desc, FaissFlat(desc.dim), meta["view_set"], {**DRAWING_SIZE, "line_mode": meta["line_mode"]}
    )
    for m in models:
        index.add_encoded(m.model_id, m.category, m.source, vectors[m.model_id], m.directions)
    return index


def train_variant(kwargs: dict, models, feats, every: int):
    """A SketchCnn(**kwargs) fitted on the cached drawings (every `every`-th view) -> (it, wall s, CPU s)."""
    from services.retrieval.sketch_cnn import SketchCnn

    per = len(models[0].drawings)
    keep = [i for i in range(len(feats)) if (i % per) % every == 0]
    cnn = SketchCnn(**kwargs)
    t0, c0 = time.perf_counter(), time.process_time()
    cnn.fit_from_features(
        [feats[i] for i in keep], [models[i // per].category for i in keep], [models[i // per].model_id for i in keep]
    )
    return cnn, time.perf_counter() - t0, time.process_time() - c0


def make_index(meta: dict, models, feats, cnn, galif, galif_weight: float):
    """The cached views indexed with `cnn` alone, or as galif-cnn with --galif-from's galif-bof half."""
    from services.retrieval.build import DRAWING_SIZE
    from services.retrieval.faiss_backend import FaissFlat
    from services.retrieval.galif_cnn import GalifCnn
    from services.retrieval.index import SketchIndex

    if galif is None:
        desc = cnn
    else:
        bof = galif[0] if galif[0].name == "galif-bof" else galif[0].galif
        desc = GalifCnn(galif_weight=galif_weight, galif=bof.params(), cnn=cnn.params())
        desc.galif, desc.cnn = bof, cnn
    index = SketchIndex.create(
        desc, FaissFlat(desc.dim), meta["view_set"], {**DRAWING_SIZE, "line_mode": meta["line_mode"]}
    )
    per, w = len(models[0].drawings), galif_weight
    for k, m in enumerate(models):
        c = cnn.encode_many(feats[k * per : (k + 1) * per])
        if galif is not None:
            c = np.hstack([np.sqrt(w) * galif_part(galif[1][m.model_id], galif[0]), np.sqrt(1 - w) * c])
        index.add_encoded(m.model_id, m.category, m.source, c, m.directions)
    return index


def main(argv=None) -> int:
    from bench import doodle_split
    from bench.eval_retrieval import evaluate
    from bench.queries import DEFAULT_QUICKDRAW, quickdraw_queries
    from services.retrieval.class_pooling import ClassPooling

    p = argparse.ArgumentParser(prog="python -m bench.encoder_eval", description=__doc__.split("\n\n")[0])
    p.add_argument("--cache", type=Path, required=True)
    p.add_argument("--galif-from", type=Path, default=None)
    p.add_argument("--build-galif", action="store_true", help="first build --galif-from (galif-bof, the cache)")
    p.add_argument("--galif-weight", default="0.5", help="galif-cnn's galif_weight, or several: 0.3,0.5")
    p.add_argument("--variant", action="append", required=True, help="SketchCnn keyword arguments (JSON), or 'index'")
    p.add_argument("--train-every", type=int, default=1)
    p.add_argument("--split", default="tune", help="tune, report, all, or several: tune,report")
    p.add_argument("--class-pooling", type=float, default=0.8)
    p.add_argument("--class-pooling-top", type=int, default=4)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--save", type=Path, default=None)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    meta, models = load_cache(args.cache)
    feats = cnn_features(args.cache, models, args.workers)
    if args.build_galif and not (args.galif_from / "manifest.json").is_file():
        t0, c0 = time.perf_counter(), time.process_time()
        build_galif(args.galif_from, meta, models, args.workers)
        print(f"galif-bof index: {time.perf_counter() - t0:.0f} s ({time.process_time() - c0:.0f} CPU s)", flush=True)
    galif = None if args.galif_from is None else index_vectors(args.galif_from, models)
    classes = sorted({m.category for m in models})
    doodles = quickdraw_queries(DEFAULT_QUICKDRAW, width=3, classes=classes)
    queries = {split: doodle_split.select(doodles, split) for split in args.split.split(",")}
    pooling = ClassPooling(args.class_pooling, args.class_pooling_top)
    results: list = []
    summary = {
        "command": "python -m bench.encoder_eval " + " ".join(sys.argv[1:] if argv is None else argv),
        "cache": str(args.cache),
        "models": len(models),
        "split": args.split,
        "queries": {k: len(v) for k, v in queries.items()},
        "galif_from": None if args.galif_from is None else str(args.galif_from),
        "train_every": args.train_every,
        "pooling": [args.class_pooling, args.class_pooling_top],
        "machine": machine(),
        "variants": results,
    }
    for number, text in enumerate(args.variant):
        if text == "index":  # the --galif-from index as built
            built = [(None, saved_index(meta, models, galif))]
            kwargs, wall, cpu = "index", 0.0, 0.0
        else:
            kwargs = json.loads(text)
            cnn, wall, cpu = train_variant(kwargs, models, feats, args.train_every)
            weights = [float(w) for w in args.galif_weight.split(",")] if galif is not None else [None]
            built = [(w, make_index(meta, models, feats, cnn, galif, w)) for w in weights]
        for w, index in built:
            for split in args.split.split(","):
                r = evaluate(index, queries[split], pooling=pooling)
                per_class = {c: round(v["nn"], 3) for c, v in r["per_class"].items()}
                row = {"variant": kwargs, "galif_weight": w, "split": split, "nn": r["mean"]["nn"]}
                row.update(map=r["mean"]["map"], per_class_nn=per_class, train_s=round(wall, 1))
                results.append({**row, "train_cpu_s": round(cpu, 1)})
                low = ", ".join(f"{c} {v:.2f}" for c, v in sorted(per_class.items(), key=lambda kv: kv[1])[:3])
                print(
                    f"{text:<50} w {w} {split:<6} NN {row['nn']:.3f} mAP {row['map']:.3f}  lowest {low}  "
                    f"train {wall:.0f} s ({cpu:.0f} CPU s)",
                    flush=True,
                )
            if args.save is not None:
                index.save(args.save / f"{number}-w{w}")
        save_results(args.out, summary)  # after every variant: a long run stopped keeps what it measured
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
