"""Query sets for retrieval evaluation: synthetic sketches of database models and human doodles.

synthetic_queries: for each model, line drawings from random view directions that are not
database views (between min_offset_deg and max_offset_deg from the nearest of the index's view
set), drawn with a random line width and redrawn by simulation.doodles.doodle (wobble, broken
strokes, uneven pressure); with random_roll, each then turned in the image plane by an angle drawn
uniformly from [0, 360) (as a sketch of a scan in any pose; the upright sketches stay the same).
Every model's queries depend only on the seed and the model's id, so a subset of models gets the
same queries as the full set.

quickdraw_queries: the Quick, Draw! drawings in ../shared/data/quickdraw_dev, rasterised from
their strokes (anti-aliased polylines of a fixed width on a white canvas sized from the stroke
bounding box plus a margin); psb_class is the target class.
"""

from __future__ import annotations

import json
import math
import os
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("CLOUDSKETCH_SHARED_DATA", ROOT.parent / "shared" / "data"))
DEFAULT_MODELS = SHARED_DATA / "psb_watertight"
DEFAULT_QUICKDRAW = SHARED_DATA / "quickdraw_dev"
LINE_WIDTHS = (1, 2, 3, 4)  # the database's drawings use 2


@dataclass(frozen=True)
class Query:
    image: np.ndarray  # uint8 (H, W), dark strokes on white
    psb_class: str  # the target class
    key_id: str  # unique within its query set
    word: str = ""  # the Quick, Draw! word (human sketches)
    model_id: str | None = None  # the database model drawn (synthetic sketches)
    meta: dict = field(default_factory=dict)


# --- synthetic sketches ---------------------------------------------------------------------
def offset_deg(directions: np.ndarray, views: np.ndarray) -> np.ndarray:
    """(N,) angle in degrees from each direction to its nearest view."""
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    v = np.asarray(views, dtype=np.float64).reshape(-1, 3)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    v = v / np.linalg.norm(v, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip((d @ v.T).max(axis=1), -1.0, 1.0)))


def off_view_directions(
    n: int,
    rng: np.random.Generator,
    views: np.ndarray,
    min_offset_deg: float = 5.0,
    max_offset_deg: float | None = 12.0,
) -> np.ndarray:
    """(n, 3) unit directions, uniform on the sphere restricted to those whose nearest view is
    min_offset_deg to max_offset_deg away (None: no upper bound). Rejection sampling."""
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    hi = math.inf if max_offset_deg is None else float(max_offset_deg)
    if not 0 <= min_offset_deg < hi:
        raise ValueError(f"need 0 <= min_offset_deg < max_offset_deg, got {min_offset_deg}, {max_offset_deg}")
    out = np.zeros((0, 3))
    for _ in range(1000):
        if len(out) >= n:
            break
        d = rng.normal(size=(max(64, 4 * n), 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        a = offset_deg(d, views)
        out = np.concatenate([out, d[(a >= min_offset_deg) & (a <= hi)]])
    if len(out) < n:
        raise ValueError(f"no directions {min_offset_deg}-{max_offset_deg} degrees from the views")
    return out[:n]


def model_rng(seed: int, model_id: str) -> np.random.Generator:
    """A generator that depends on the seed and the model's id only."""
    return np.random.default_rng([int(seed), zlib.crc32(model_id.encode())])


def sketch_plan(
    model_id: str,
    per_model: int,
    seed: int,
    views: np.ndarray,
    min_offset_deg: float = 5.0,
    max_offset_deg: float | None = 12.0,
    line_widths: Sequence[int] = LINE_WIDTHS,
    perturb: bool = True,
    random_roll: bool = False,
) -> list[dict]:
    """What each of a model's synthetic sketches will be: direction, offset, width, doodle seed (and
    roll: from a generator of its own, so that the rest of the plan is the upright one's)."""
    rng = model_rng(seed, model_id)
    roll_rng = np.random.default_rng([int(seed), zlib.crc32(model_id.encode()), 1])
    dirs = off_view_directions(per_model, rng, views, min_offset_deg, max_offset_deg)
    plans = []
    for j, d in enumerate(dirs):
        plan = {
            "direction": [float(x) for x in d],
            "offset_deg": float(offset_deg(d, views)[0]),
            "elevation_deg": float(np.degrees(np.arcsin(np.clip(d[1], -1, 1)))),
            "line_width": int(rng.choice(np.asarray(line_widths))),
            "index": j,
        }
        if perturb:
            plan.update(
                doodle_seed=int(rng.integers(2**31)),
                wobble_px=float(rng.uniform(1.5, 3.5)),
                breaks=int(rng.integers(4, 16)),
                break_px=int(rng.integers(3, 7)),
            )
        if random_roll:
            plan["roll_deg"] = round(float(roll_rng.uniform(0.0, 360.0)), 2) % 360.0
        plans.append(plan)
    return plans


def render_sketch(
    renderer, mesh, plan: dict, camera_kw: dict | None = None, line_mode: str = "contours+creases"
) -> np.ndarray:
    """The line drawing of one plan (see sketch_plan), doodled and turned when the plan says so."""
    from services.core.camera import Camera
    from services.render.line_drawing import draw
    from services.retrieval.query_turns import turn_image
    from simulation.doodles import doodle

    camera = Camera.from_direction(plan["direction"], **(camera_kw or {"width": 256, "height": 256}))
    image = draw(renderer, mesh, camera, mode=line_mode, line_width=plan["line_width"])
    if "doodle_seed" in plan:
        image = doodle(
            image,
            seed=plan["doodle_seed"],
            wobble_px=plan["wobble_px"],
            breaks=plan["breaks"],
            break_px=plan["break_px"],
        )
    if "roll_deg" in plan:  # counter-clockwise on screen, as a hit's roll
        image = turn_image(image, plan["roll_deg"])
    return image


def make_renderer(platform: str | None = None):
    from services.render.pyrender_renderer import PyrenderRenderer, default_platform

    return PyrenderRenderer(platform=platform or default_platform())


def synthetic_queries(
    models_dir: Path | str = DEFAULT_MODELS,
    per_model: int = 2,
    seed: int = 0,
    views: np.ndarray | None = None,
    min_offset_deg: float = 5.0,
    max_offset_deg: float | None = 12.0,
    line_widths: Sequence[int] = LINE_WIDTHS,
    perturb: bool = True,
    camera_kw: dict | None = None,
    line_mode: str = "contours+creases",
    model_ids: Sequence[str] | None = None,
    renderer=None,
    random_roll: bool = False,
) -> Iterator[Query]:
    """Yield per_model synthetic sketches of every model (or of model_ids) under models_dir.

    views: the database's view directions (default OpenSSE's 102); camera_kw and line_mode
    should be the index's, so that only the view direction and the pen differ.
    """
    from services.core.model_store import ModelStore
    from services.core.views import opensse_102

    views = opensse_102() if views is None else np.asarray(views, dtype=np.float64)
    store = ModelStore(Path(models_dir))
    entries = store.list_models()
    if model_ids is not None:
        wanted = set(model_ids)
        entries = [e for e in entries if e.id in wanted]
        missing = wanted - {e.id for e in entries}
        if missing:
            raise ValueError(f"models not under {models_dir}: {', '.join(sorted(missing))}")
    own = renderer is None
    renderer = make_renderer() if own else renderer
    try:
        for entry in entries:
            mesh, _ = store.load(entry.id)
            for plan in sketch_plan(
                entry.id, per_model, seed, views, min_offset_deg, max_offset_deg, line_widths, perturb, random_roll
            ):
                image = render_sketch(renderer, mesh, plan, camera_kw, line_mode)
                yield Query(
                    image,
                    entry.category,
                    f"{entry.id}#{plan['index']}",
                    entry.category.lower(),
                    entry.id,
                    {**plan, "seed": seed},
                )
    finally:
        if own:
            renderer.close()


# --- human sketches -------------------------------------------------------------------------
def rasterize_strokes(
    drawing: Sequence, width: int = 3, margin: int = 10, scale_to: float | None = None, max_side: int = 2048
) -> np.ndarray:
    """Quick, Draw! strokes [[xs, ys, (ts)], ...] -> uint8 image, black anti-aliased lines on white.

    The canvas is the strokes' bounding box plus `margin` px each side. scale_to: rescale the
    drawing so its longer side is that many px first (None: keep screen pixels); a drawing longer
    than max_side is shrunk to it either way.
    """
    if width < 1:
        raise ValueError(f"width must be >= 1 px, got {width}")
    strokes = [
        np.stack([np.asarray(s[0], dtype=np.float64), np.asarray(s[1], dtype=np.float64)], axis=1)
        for s in drawing
        if len(s) >= 2 and len(s[0]) and len(s[0]) == len(s[1])
    ]
    if not strokes:
        raise ValueError("drawing has no strokes")
    pts = np.concatenate(strokes)
    lo, extent = pts.min(axis=0), float(np.ptp(pts, axis=0).max())
    scale = 1.0 if scale_to is None else float(scale_to) / max(extent, 1e-9)
    if extent * scale > max_side:
        scale = max_side / max(extent, 1e-9)
    pad = margin + width
    size = np.ceil(np.ptp(pts, axis=0) * scale).astype(int) + 2 * pad + 1
    canvas = np.full((int(size[1]), int(size[0])), 255, dtype=np.uint8)
    shift = 4  # sub-pixel coordinates for cv2 (1/16 px)
    for s in strokes:
        p = np.round(((s - lo) * scale + pad) * (1 << shift)).astype(np.int32)
        if len(p) == 1 or (p == p[0]).all():  # a tap: a dot the pen's width
            cv2.circle(canvas, tuple(int(v) for v in p[0]), (width << shift) // 2, 0, -1, cv2.LINE_AA, shift)
        else:
            cv2.polylines(canvas, [p.reshape(-1, 1, 2)], False, 0, width, cv2.LINE_AA, shift)
    return canvas


def read_quickdraw(data_dir: Path | str = DEFAULT_QUICKDRAW) -> Iterator[dict]:
    """Each drawing's JSON object, file by file in name order."""
    files = sorted(Path(data_dir).glob("*.ndjson"))
    if not files:
        raise FileNotFoundError(f"no *.ndjson files in {data_dir}")
    for path in files:
        with open(path) as f:
            for line in f:
                if line.strip():
                    yield json.loads(line)


def stratified_folds(queries: Sequence[Query], folds: int) -> dict[str, int]:
    """Each query's cross-validation fold (by key_id): within each class, in the order of a hash of
    the keys, the queries are dealt out in turn, so every fold holds its share of every class."""
    out = {}
    by_class: dict[str, list[str]] = {}
    for q in queries:
        by_class.setdefault(q.psb_class, []).append(q.key_id)
    for keys in by_class.values():
        for i, key in enumerate(sorted(keys, key=lambda k: (zlib.crc32(k.encode()), k))):
            out[key] = i % folds
    return out


def quickdraw_queries(
    data_dir: Path | str = DEFAULT_QUICKDRAW,
    width: int = 3,
    margin: int = 10,
    scale_to: float | None = None,
    classes: Sequence[str] | None = None,
) -> list[Query]:
    """Every drawing as a Query (image, psb_class, word, key_id), optionally of some classes only."""
    keep = None if classes is None else set(classes)
    out = []
    for d in read_quickdraw(data_dir):
        if keep is not None and d["psb_class"] not in keep:
            continue
        image = rasterize_strokes(d["drawing"], width=width, margin=margin, scale_to=scale_to)
        out.append(
            Query(
                image,
                d["psb_class"],
                str(d["key_id"]),
                d.get("word", ""),
                meta={"strokes": len(d["drawing"]), "country": d.get("countrycode"), "recognized": d.get("recognized")},
            )
        )
    return out
