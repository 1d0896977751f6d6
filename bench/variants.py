"""Retrieval variants side by side on one model set: descriptors, view sets, line drawings.

    python -m bench.variants --models DIR [--classes Cup,Chair,Table,Vase,FourLeg] \\
        --variant galif-bof --variant galif-grid --variant galif-bof@polar-142 \\
        --variant galif-bof@opensse-102@silhouette --variant 'galif-grid{"pca_dim": 256}' --out F.json

A variant is DESCRIPTOR[{json kwargs}][@VIEW_SET[@LINE_MODE]] (defaults opensse-102,
contours+creases). Each (view set, line mode) is rendered once and shared; every variant is then
fitted and indexed by the index build's own code (services.retrieval.build.fit_and_index) and
measured by bench.eval_retrieval.evaluate on the same queries: the human doodles of the classes
present and synthetic sketches (bench.queries, 5-12 degrees off OpenSSE's 102 views whatever the
variant's view set, so that every variant answers the same queries; drawn in the variant's line
mode). Prints a table and writes every variant's measures as JSON.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import re
import sys
import time
from pathlib import Path

from bench.report import machine, save_results

_VARIANT = re.compile(r"^(?P<name>[\w-]+)(?P<kw>\{.*\})?(?:@(?P<views>[\w-]+))?(?:@(?P<mode>[\w+-]+))?$")
MEASURES = ("nn", "ft", "st", "e", "dcg", "map", "top1", "top5")


def parse_variant(text: str) -> dict:
    m = _VARIANT.match(text.strip())
    if not m:
        raise ValueError(f"variant {text!r}: expected DESCRIPTOR[{{json}}][@VIEW_SET[@LINE_MODE]]")
    return {
        "label": text,
        "descriptor": m["name"],
        "kwargs": json.loads(m["kw"]) if m["kw"] else {},
        "view_set": m["views"] or "opensse-102",
        "line_mode": m["mode"] or "contours+creases",
    }


_features: dict = {}


def _init_features(name: str, kwargs: dict) -> None:
    import cv2

    from services.retrieval.descriptor import make_descriptor

    cv2.setNumThreads(1)
    _features["descriptor"] = make_descriptor(name, **kwargs)


def _feature(image):
    from services.retrieval.build import descriptor_input

    return descriptor_input(_features["descriptor"], image)


def render(entries, view_set: str, line_mode: str, workers: int) -> list:
    from services.retrieval.build import ViewDrawing, render_drawings

    return render_drawings(entries, ViewDrawing.configured(view_set, line_mode), workers)


def run_variant(variant: dict, entries, drawings: list, queries: list, workers: int) -> dict:
    from bench.eval_retrieval import evaluate
    from services.core.views import view_set as make_view_set
    from services.retrieval.backend import make_backend
    from services.retrieval.build import DRAWING_SIZE, fit_and_index
    from services.retrieval.descriptor import make_descriptor
    from services.retrieval.records import ModelDrawings
    from services.retrieval.view_inputs import ModelViews

    t0 = time.perf_counter()
    flat = [img for per_model in drawings for img in per_model]
    args = (variant["descriptor"], variant["kwargs"])
    with mp.get_context("spawn").Pool(workers, initializer=_init_features, initargs=args) as pool:
        feats = pool.map(_feature, flat, chunksize=32)
    per_view = len(drawings[0])
    views = [ModelViews(feats[i * per_view : (i + 1) * per_view]) for i in range(len(drawings))]
    desc = make_descriptor(*args[:1], **args[1])
    backend = make_backend("faiss-flat", desc.dim)
    dirs = make_view_set(variant["view_set"])
    metas = [ModelDrawings(e.id, e.category, str(e.path), (), dirs) for e in entries]
    index = fit_and_index(
        desc, backend, metas, views, variant["view_set"], {**DRAWING_SIZE, "line_mode": variant["line_mode"]}
    )
    out = {**variant, "build_s": round(time.perf_counter() - t0, 1)}
    for name, qs in queries:
        r = evaluate(index, qs)
        out[name] = {k: r["mean"][k] for k in MEASURES if r["mean"].get(k) is not None}
        out[name + "_class_nn"] = {c: v["nn"] for c, v in r["per_class"].items()}
    return out


def main(argv=None) -> int:
    from bench.queries import DEFAULT_QUICKDRAW, quickdraw_queries, synthetic_queries
    from services.core.model_store import ModelStore
    from services.core.views import opensse_102

    p = argparse.ArgumentParser(prog="python -m bench.variants", description=__doc__.split("\n\n")[0])
    p.add_argument("--models", type=Path, required=True)
    p.add_argument("--classes", default="Cup,Chair,Table,Vase,FourLeg")
    p.add_argument("--variant", action="append", required=True)
    p.add_argument("--per-model", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    variants = [parse_variant(v) for v in args.variant]
    classes = [c for c in args.classes.split(",") if c]
    entries = [e for e in ModelStore(args.models).list_models() if e.category in classes]
    human = quickdraw_queries(DEFAULT_QUICKDRAW, width=3, classes=classes)
    results, drawings, synthetic = [], {}, {}
    for v in variants:
        key = (v["view_set"], v["line_mode"])
        if key not in drawings:
            drawings[key] = render(entries, *key, args.workers)
        if v["line_mode"] not in synthetic:
            synthetic[v["line_mode"]] = list(
                synthetic_queries(
                    args.models,
                    per_model=args.per_model,
                    seed=args.seed,
                    views=opensse_102(),
                    line_mode=v["line_mode"],
                    model_ids=[e.id for e in entries],
                )
            )
        r = run_variant(
            v, entries, drawings[key], [("synthetic", synthetic[v["line_mode"]]), ("human", human)], args.workers
        )
        results.append(r)
        print(
            f"{r['label']:<48} synthetic "
            + " ".join(f"{k} {r['synthetic'][k]:.3f}" for k in ("nn", "map", "top1"))
            + "  human "
            + " ".join(f"{k} {r['human'][k]:.3f}" for k in ("nn", "ft", "map")),
            flush=True,
        )
    save_results(
        args.out,
        {
            "command": "python -m bench.variants " + " ".join(sys.argv[1:] if argv is None else argv),
            "models": str(args.models),
            "classes": classes,
            "seed": args.seed,
            "machine": machine(),
            "variants": results,
        },
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
