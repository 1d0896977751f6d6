"""The fixed split of quickdraw_dev into a tuning half and a report half.

    python -m bench.doodle_split [--quickdraw DIR] [--write | --check]

quickdraw_dev is the only set of labelled human sketches here, and every setting of the retrieval
(class pooling, query turns' penalty, category calibration) is chosen from doodles. So the doodles
are split once, within each class (bench.queries.stratified_folds, 2 folds: fold 0 the tuning half,
fold 1 the report half), and the split is kept in the repository (bench/splits/quickdraw_dev.json),
so that it cannot drift: settings are chosen on the tuning half only, headline figures are measured
on the report half. The same two halves are the folds of the cross-validated figures.
--write (re)writes the file from the data; --check says whether the file still matches it.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from bench.queries import DEFAULT_QUICKDRAW, Query, quickdraw_queries, stratified_folds

SPLIT_FILE = Path(__file__).resolve().parent / "splits" / "quickdraw_dev.json"
HALVES = ("tune", "report")
SPLITS = (*HALVES, "all")


def make_split(queries: Sequence[Query]) -> dict:
    """The split of these queries as written to SPLIT_FILE: each half's key_ids (sorted), per class counts."""
    fold = stratified_folds(queries, 2)
    halves = {h: sorted(k for k, f in fold.items() if f == i) for i, h in enumerate(HALVES)}
    counts = {h: Counter(q.psb_class for q in queries if fold[q.key_id] == i) for i, h in enumerate(HALVES)}
    classes = sorted({q.psb_class for q in queries})
    return {
        "about": "quickdraw_dev split within each class into a tuning half (settings are chosen on it) and a "
        "report half (headline figures); made by `python -m bench.doodle_split --write` "
        "(bench.queries.stratified_folds, 2 folds: fold 0 tune, fold 1 report)",
        "classes": {c: {h: counts[h][c] for h in HALVES} for c in classes},
        **halves,
    }


def load_split(path: Path | str = SPLIT_FILE) -> dict[str, str]:
    """key_id -> 'tune' or 'report', from the split file."""
    data = json.loads(Path(path).read_text())
    out = {str(k): h for h in HALVES for k in data[h]}
    if len(out) != sum(len(data[h]) for h in HALVES):
        raise ValueError(f"{path}: a key_id is in both halves")
    return out


def select(queries: Sequence[Query], split: str, path: Path | str = SPLIT_FILE) -> list[Query]:
    """The queries of one half ('tune', 'report') or all of them ('all'). Every query must be in the
    split file when a half is asked for (the split is of quickdraw_dev's doodles)."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
    if split == "all":
        return list(queries)
    half = load_split(path)
    missing = [q.key_id for q in queries if q.key_id not in half]
    if missing:
        raise ValueError(
            f"{len(missing)} queries are in neither half of {path} (e.g. key_id {missing[0]}): "
            "the split is of quickdraw_dev's doodles; use --split all for other sketches"
        )
    return [q for q in queries if half[q.key_id] == split]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.doodle_split", description=__doc__.split("\n\n")[0])
    p.add_argument("--quickdraw", type=Path, default=DEFAULT_QUICKDRAW)
    p.add_argument("--out", type=Path, default=SPLIT_FILE)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--write", action="store_true", help="write the split file from the data")
    g.add_argument("--check", action="store_true", help="exit 1 when the split file differs from the data's split")
    a = p.parse_args(argv)
    split = make_split(quickdraw_queries(a.quickdraw))
    if a.write:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(split, indent=1) + "\n")
        print(f"wrote {a.out}: {len(split['tune'])} tuning, {len(split['report'])} report doodles")
        return 0
    if a.check:
        saved = json.loads(a.out.read_text())
        same = all(saved.get(k) == split[k] for k in ("tune", "report", "classes"))
        print(f"{a.out}: {'matches' if same else 'differs from'} the split of {a.quickdraw}")
        return 0 if same else 1
    json.dump({"classes": split["classes"]}, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
