"""Choose the retrieval's settings on the tuning half of the doodles: a sweep of class pooling and
of the query turns' penalty, each setting measured on the same sketches.

    python -m bench.tune_retrieval --index DIR [--split tune] \\
        [--pooling 0,0.5:3,0.6:4,0.7:3,0.7:4,0.7:5,0.8:4] [--turns every:30 --penalties 0.02,0.04,0.06] \\
        [--out F.json]
    python -m bench.tune_retrieval --index DIR --queries synthetic --seed 1 --per-model 1 --random-roll \\
        --pooling 0.7:4 --turns every:30 --penalties 0.02,0.04,0.06

Every doodle of the split (bench.doodle_split; 'tune' by default: settings are chosen there and
measured on 'report') is described once at every turn searched, and each setting ranks those vectors
(SketchIndex.search of QueryVectors), unrefined (view refinement reorders the first category's models
only, so it changes no class figure) and uncalibrated (category calibration is fitted after, with the
pooling chosen). --pooling: weight:top pairs, a bare 0 for no pooling; --turns and --penalties: the
sketch also searched turned (bench.eval_retrieval.parse_turns), each penalty tried with the first
pooling setting given after 0. --queries synthetic: sketches of the index's models instead (as
bench.eval_retrieval draws them; a seed other than the reported figures' keeps the choice apart from
them), for the turns' penalty against sketches drawn turned. Prints a table (NN, mAP, mean over
classes, top-1, lowest class) and writes JSON with every setting's measures.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from bench import doodle_split
from bench.eval_retrieval import evaluate, make_queries, parse_turns
from bench.queries import DEFAULT_MODELS, DEFAULT_QUICKDRAW
from bench.report import machine, print_result, save_results
from services.retrieval.class_pooling import ClassPooling
from services.retrieval.query_turns import QueryTurns


def parse_pooling(spec: str) -> list[ClassPooling]:
    """'0,0.7:4' -> [ClassPooling(0, 1), ClassPooling(0.7, 4)]."""
    out = []
    for part in filter(None, (x.strip() for x in spec.split(","))):
        weight, _, top = part.partition(":")
        out.append(ClassPooling(float(weight), int(top) if top else 1))
    if not out:
        raise ValueError("--pooling: no setting given")
    return out


def sweep(index, queries, poolings, turns: QueryTurns | None = None, penalties=()) -> list[dict]:
    """Each setting's measures on the queries: every pooling without turns, then each penalty with
    `turns` and the first non-zero pooling. Each query is described once, at every turn."""
    from services.retrieval.index import QueryVectors

    index.set_category_calibration({})
    degrees = turns.degrees if turns is not None else (0,)
    t0 = time.perf_counter()
    vectors = {q.key_id: _describe(index, q.image, QueryTurns(degrees, 0.0)) for q in queries}
    describe_s = time.perf_counter() - t0
    settings = [(p, QueryTurns((0,), 0.0)) for p in poolings]
    if turns is not None:
        base = next((p for p in poolings if p.active), poolings[0])
        settings += [(base, QueryTurns(degrees, float(pen))) for pen in penalties]
    rows = []
    for pooling, setting in settings:
        n = len(setting.degrees)

        def search_input(q, n=n):
            v = vectors[q.key_id]
            return None if v is None else QueryVectors(v[:n])

        kept = [q for q in queries if vectors[q.key_id] is not None]
        r = evaluate(index, kept, pooling=pooling, turns=setting, search_input=search_input)
        rows.append(
            {
                "class_pooling": {"weight": pooling.weight, "top": pooling.top},
                "query_turns": {"degrees": list(setting.degrees), "penalty": setting.penalty},
                "mean": r["mean"],
                "class_mean": r["class_mean"],
                "per_class_nn": {c: v["nn"] for c, v in r["per_class"].items()},
                "search_median_ms": r["timing"]["search_median_ms"],
                "failed": len(queries) - len(kept),
            }
        )
    for row in rows:
        row["describe_ms_per_query"] = round(1e3 * describe_s / max(1, len(queries)), 1)
    return rows


def _describe(index, image, turns: QueryTurns):
    try:
        return np.asarray(index.query_vectors(image, turns).vectors)
    except ValueError:  # no strokes: no setting can rank it
        return None


def table(result: dict) -> str:
    lines = [
        f"{result['queries']} {result['set']} queries ({result['split']}), index {result['index']}",
        f"{'pooling':12s}{'turns':>8s}{'penalty':>9s}{'NN':>8s}{'mAP':>8s}{'cls NN':>8s}{'cls mAP':>8s}"
        f"{'top-1':>8s}  lowest",
    ]
    for r in result["settings"]:
        p, t = r["class_pooling"], r["query_turns"]
        low = min(r["per_class_nn"].items(), key=lambda kv: kv[1])
        top1 = r["mean"].get("top1")
        lines.append(
            f"{p['weight']:.2f}:{p['top']:<7d}{len(t['degrees']):8d}{t['penalty']:9.3f}{r['mean']['nn']:8.3f}"
            f"{r['mean']['map']:8.3f}{r['class_mean']['nn']:8.3f}{r['class_mean']['map']:8.3f}"
            + (f"{top1:8.3f}" if top1 is not None else f"{'-':>8s}")
            + f"  {low[0]} {low[1]:.2f}"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bench.tune_retrieval", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--index", type=Path, required=True)
    p.add_argument("--queries", choices=("human", "synthetic"), default="human")
    p.add_argument("--quickdraw", type=Path, default=DEFAULT_QUICKDRAW)
    p.add_argument("--split", choices=doodle_split.SPLITS, default="tune", help="human queries: which doodles")
    p.add_argument("--models", type=Path, default=DEFAULT_MODELS, help="synthetic: the meshes drawn")
    p.add_argument("--seed", type=int, default=1, help="synthetic: the sketches' seed")
    p.add_argument("--per-model", type=int, default=1)
    p.add_argument("--random-roll", action="store_true", help="synthetic: turned by random angles")
    p.add_argument("--limit", type=int, help="synthetic: at most this many, spread over the classes")
    p.add_argument("--pooling", default="0,0.5:3,0.6:4,0.7:3,0.7:4,0.7:5,0.8:4")
    p.add_argument("--turns", default=None, help="also search turned: degrees or every:D")
    p.add_argument("--penalties", default="0.02,0.04,0.06")
    p.add_argument("--out", type=Path)
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    try:
        poolings = parse_pooling(a.pooling)
        turns = None if a.turns is None else QueryTurns(parse_turns(a.turns), 0.0)
        penalties = [float(x) for x in a.penalties.split(",") if x.strip()]
    except ValueError as exc:
        p.error(str(exc))
    from services.retrieval.index import SketchIndex

    index = SketchIndex.load(a.index)
    synthetic = a.queries == "synthetic"
    made, described = make_queries(
        index,
        a.queries,
        a.models,
        a.quickdraw,
        a.seed,
        a.per_model,
        split="all" if synthetic else a.split,
        random_roll=a.random_roll and synthetic,
        limit=a.limit if synthetic else None,
    )
    queries = list(made)
    t0 = time.perf_counter()
    result = {
        "command": "python -m bench.tune_retrieval " + " ".join(argv if argv is not None else sys.argv[1:]),
        "index": str(a.index),
        "set": a.queries,
        "split": "all" if synthetic else a.split,
        "queries_made": described,
        "queries": len(queries),
        "settings": sweep(index, queries, poolings, turns, penalties),
        "machine": machine(),
        "date": time.strftime("%Y-%m-%d %H:%M"),
    }
    result["total_s"] = round(time.perf_counter() - t0, 1)
    print_result(result, a.json, table)
    save_results(a.out, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
