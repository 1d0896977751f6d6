"""What query turns cost a search: the same sketches searched with each set of turns, alternated in
one process, medians and ratios to the sketch searched as drawn.

    python -m bench.turn_cost --index DIR [--turns 0 every:90 every:45 every:30 every:30+fine:-10,-5,5,10] \\
        [--sketches 30] \\
        [--refine-top 0] [--json out.json]

The sketches are the first doodles of the report half of quickdraw_dev (bench.doodle_split), one
per class in turn. Each search is SketchIndex.search with the retrieval service's class pooling and
k = 10, as the service asks; with --refine-top > 0 also view refinement (drawn in-process), whose
drawing cost does not depend on the turns. Wall time per search (the descriptor at every turn and
the scan of every row at every turn) and this process's CPU time per search (steadier than wall time
on a shared machine), medians over the sketches, after one warm-up round.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from bench import doodle_split
from bench.eval_retrieval import query_turns
from bench.queries import DEFAULT_QUICKDRAW, quickdraw_queries
from bench.report import machine, print_result, save_results
from services.retrieval.config import RetrievalConfig
from services.retrieval.query_turns import QueryTurns
from services.retrieval.view_refinement import ViewRefinement


def spread_over_classes(queries, n: int) -> list:
    """n queries taking each class in turn (the classes' first doodles first)."""
    by_class: dict[str, list] = {}
    for q in queries:
        by_class.setdefault(q.psb_class, []).append(q)
    out, i = [], 0
    while len(out) < n and any(i < len(v) for v in by_class.values()):
        out += [v[i] for v in by_class.values() if i < len(v)]
        i += 1
    return out[:n]


def _turns(spec, penalty: float) -> QueryTurns:
    """A turn set given as degrees or as an --turns spec (bench.eval_retrieval.query_turns)."""
    return query_turns(spec, penalty) if isinstance(spec, str) else QueryTurns(tuple(spec), penalty)


def measure(index, images, turn_sets, refinement: ViewRefinement) -> dict:
    """Median ms per search for each turn set (degrees, or a spec with fine turns), alternated sketch by
    sketch."""
    from services.retrieval.index import SearchOptions
    from services.retrieval.view_drawers import LocalDrawer

    config = RetrievalConfig()
    drawer = LocalDrawer(index) if refinement.active else None
    options = {
        name: SearchOptions(
            k=10,
            pooling=config.pooling,
            turns=_turns(spec, config.query_turn_penalty),
            refinement=refinement,
            drawer=drawer,
        )
        for name, spec in turn_sets.items()
    }
    times: dict[str, list[float]] = {name: [] for name in turn_sets}
    cpu: dict[str, list[float]] = {name: [] for name in turn_sets}
    try:
        for round_ in range(2):
            for image in images if round_ else images[:1]:
                for name, o in options.items():
                    t0, c0 = time.perf_counter(), time.process_time()
                    index.search(image, o)
                    if round_:
                        times[name].append(time.perf_counter() - t0)
                        cpu[name].append(time.process_time() - c0)
    finally:
        if drawer is not None:
            drawer.close()
    base = float(np.median(next(iter(cpu.values()))))
    return {
        name: {
            "turns": len(options[name].turns.degrees),  # coarse; fine ones come per sketch
            "median_ms": round(1e3 * float(np.median(t)), 1),
            "p90_ms": round(1e3 * float(np.percentile(t, 90)), 1),
            "cpu_median_ms": round(1e3 * float(np.median(cpu[name])), 1),
            "cpu_ratio_to_first": round(float(np.median(cpu[name])) / base, 2),
        }
        for name, t in times.items()
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bench.turn_cost", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--index", type=Path, required=True)
    p.add_argument("--quickdraw", type=Path, default=DEFAULT_QUICKDRAW)
    p.add_argument("--turns", nargs="+", default=["0", "every:90", "every:45", "every:30"])
    p.add_argument("--sketches", type=int, default=30)
    p.add_argument("--refine-top", type=int, default=0)
    p.add_argument("--json", type=Path, help="write the results here too")
    a = p.parse_args(argv)
    try:
        turn_sets = {spec: spec for spec in a.turns}
        for spec in a.turns:
            query_turns(spec, 0.0)
        refinement = ViewRefinement(a.refine_top, RetrievalConfig.refine_ring, RetrievalConfig.refine_ring_deg)
    except ValueError as exc:
        p.error(str(exc))
    from services.retrieval.index import SketchIndex

    index = SketchIndex.load(a.index)
    index.set_category_calibration({})
    sketches = spread_over_classes(doodle_split.select(quickdraw_queries(a.quickdraw), "report"), a.sketches)
    result = {
        "command": "python -m bench.turn_cost " + " ".join(argv if argv is not None else sys.argv[1:]),
        "index": str(a.index),
        "models": index.model_count,
        "views": index.view_count,
        "sketches": len(sketches),
        "refine_top": a.refine_top,
        "searches": measure(index, [q.image for q in sketches], turn_sets, refinement),
        "machine": machine(),
        "date": time.strftime("%Y-%m-%d %H:%M"),
    }
    print_result(
        result,
        False,
        lambda r: "\n".join(
            f"{n:10s} {v['turns']:3d} turns  {v['median_ms']:8.1f} ms median wall  {v['cpu_median_ms']:8.1f} ms CPU"
            f"  x{v['cpu_ratio_to_first']} CPU"
            for n, v in r["searches"].items()
        ),
    )
    save_results(a.json, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
