"""Write Quick, Draw! doodles as sketch images by category, for `cloudsketch index calibrate`.

    python -m bench.export_sketches [--quickdraw DIR] --out DIR [--split tune|report|all]
        [--exclude-fold F --folds N]

Each drawing becomes DIR/<psb_class>/<word>_<key>.png, rasterised as the evaluation rasterises it
(bench.queries.quickdraw_queries). --split tune writes the tuning half only (bench.doodle_split), the
sketches to calibrate an index with before measuring it on the report half; --exclude-fold leaves out
the drawings of fold F of N (bench.queries.stratified_folds).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2

from bench import doodle_split
from bench.queries import DEFAULT_QUICKDRAW, quickdraw_queries, stratified_folds


def export(quickdraw: Path, out: Path, exclude_fold: int | None = None, folds: int = 2, split: str = "all") -> int:
    written = 0
    queries = doodle_split.select(quickdraw_queries(quickdraw), split)
    fold = stratified_folds(queries, folds)
    for q in queries:
        if exclude_fold is not None and fold[q.key_id] == exclude_fold:
            continue
        (out / q.psb_class).mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(out / q.psb_class / f"{q.word.replace(' ', '-')}_{q.key_id}.png"), q.image)
        written += 1
    return written


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.export_sketches", description=__doc__.split("\n\n")[0])
    p.add_argument("--quickdraw", type=Path, default=DEFAULT_QUICKDRAW)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--split", choices=doodle_split.SPLITS, default="all", help="a half of quickdraw_dev, or all")
    p.add_argument("--exclude-fold", type=int, default=None)
    p.add_argument("--folds", type=int, default=2)
    a = p.parse_args(argv)
    try:
        written = export(a.quickdraw, a.out, a.exclude_fold, a.folds, a.split)
    except ValueError as exc:
        p.error(str(exc))
    print(f"wrote {written} sketches under {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
