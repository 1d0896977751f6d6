"""The database's line drawings drawn once and kept on disk, to describe them many ways.

    python -m bench.drawing_cache --models DIR --out CACHE [--view-set polar-142] [--views-every 1] [--workers 2]

Rendering is most of an index build's time; training experiments (bench.encoder_eval) read the
drawings back from here instead. One compressed .npz a model (<Category>/<model>.npz, the views in
the view set's order) and a meta.json naming the view set and line mode (and --views-every K:
every K-th view of the set only, a cheaper cache whose views are still the set's, so an index of
the whole set can be cut down to them). Models already cached are skipped, so an interrupted run
goes on where it stopped, and they are drawn a category's first, every category's second, ..., so
a partial cache holds every category.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

META = "meta.json"


def cache_drawings(
    models: Path, out: Path, view_set: str, line_mode: str, workers: int, views_every: int = 1, chunk: int = 30
) -> int:
    """Draw every model of the store not yet in `out`; returns how many were drawn."""
    from services.core.model_store import ModelStore
    from services.retrieval.build import ViewDrawing, render_drawings

    out.mkdir(parents=True, exist_ok=True)
    meta = {"view_set": view_set, "line_mode": line_mode, "views_every": views_every}
    if (out / META).exists() and json.loads((out / META).read_text()) != meta:
        raise ValueError(f"{out} holds drawings of {json.loads((out / META).read_text())}, not {meta}")
    (out / META).write_text(json.dumps(meta))
    todo = [e for e in _round_robin(ModelStore(models).list_models()) if not _path(out, e.id).exists()]
    drawing = ViewDrawing.configured(view_set, line_mode)
    drawing = dataclasses.replace(drawing, directions=drawing.directions[::views_every])
    for start in range(0, len(todo), chunk):  # a chunk at a time: a stopped run keeps what it drew
        part = todo[start : start + chunk]
        for entry, views in zip(part, render_drawings(part, drawing, workers), strict=True):
            path = _path(out, entry.id)
            path.parent.mkdir(exist_ok=True)
            np.savez_compressed(path, views=np.stack(views), source=str(entry.path))
        print(f"{min(start + chunk, len(todo))}/{len(todo)} models drawn", flush=True)
    return len(todo)


def load_cache(cache: Path, classes=None) -> tuple[dict, list]:
    """(meta, [records.ModelDrawings]) of every cached model (optionally of some classes only)."""
    from services.core.views import view_set as make_view_set
    from services.retrieval.records import ModelDrawings

    cache = Path(cache)
    meta = json.loads((cache / META).read_text())
    dirs = make_view_set(meta["view_set"])[:: meta.get("views_every", 1)]
    out = []
    for path in sorted(cache.glob("*/*.npz")):
        category = path.parent.name
        if classes is not None and category not in classes:
            continue
        with np.load(path) as z:
            out.append(ModelDrawings(f"{category}/{path.stem}", category, str(z["source"]), list(z["views"]), dirs))
    return meta, out


def _round_robin(entries: list) -> list:
    """The first model of every category, then the second, ...: a run stopped early leaves a
    cache that holds every category."""
    by_cat: dict = {}
    for e in entries:
        by_cat.setdefault(e.category, []).append(e)
    rank = {id(e): i for group in by_cat.values() for i, e in enumerate(group)}
    return sorted(entries, key=lambda e: rank[id(e)])  # stable: categories in store order


def _path(out: Path, model_id: str) -> Path:
    return out / f"{model_id}.npz"  # ids are <Category>/<name>


def main(argv=None) -> int:
    from services.core.defaults import LINE_MODE, VIEW_SET

    p = argparse.ArgumentParser(prog="python -m bench.drawing_cache", description=__doc__.split("\n\n")[0])
    p.add_argument("--models", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--view-set", default=VIEW_SET)
    p.add_argument("--line-mode", default=LINE_MODE)
    p.add_argument("--views-every", type=int, default=1)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args(argv)
    cache_drawings(args.models, args.out, args.view_set, args.line_mode, args.workers, args.views_every)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
