"""Retrieval accuracy of a sketch index with the SHREC measures (see bench/metrics.py).

    python -m bench.eval_retrieval --index DIR --queries human [--quickdraw DIR] [--split report] --out human.json
    python -m bench.eval_retrieval --index DIR --queries synthetic --models DIR --seed 0 \\
        [--per-model 2] [--random-roll] --out synthetic.json [--plots DIR]
    python -m bench.eval_retrieval --compare a.json b.json --plots DIR   # plots of several runs

Each query ranks every model of the index (SketchIndex.search with k = number of models); a model's
score is its best view's, blended with its category's as the retrieval service does
(--class-pooling, services.retrieval.class_pooling; 0 for the models' own scores), the sketch
searched as drawn and turned by the service's query turns (--turns, services.retrieval.query_turns;
--turns 0 for the sketch as drawn only), and the top models re-scored at views drawn around the
sketch's (--refine-top, services.retrieval.view_refinement; 0: off), drawn in-process from the
meshes the index's catalog names, with the index's category calibration (--category-turns;
'tune' calibrates on the tuning half of the doodles, to measure on the report half; 'cv': each half
calibrated on the other). --split picks a half of quickdraw_dev (bench.doodle_split: settings are
chosen on 'tune', headline figures measured on 'report'). --random-roll turns every synthetic sketch
by a random angle in the image plane (the hit's roll is then compared with it). Prints a table
(means over queries, per-class NN) and writes JSON with the measures, per-class figures, the
precision-recall curve, timings, every query's outcome, and the command, data, seed and machine.
Plots (precision-recall curves, per-class NN bars) are PNGs drawn with OpenCV (matplotlib is not a
dependency of the project).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path

import cv2
import numpy as np

from bench import doodle_split, metrics
from bench.progress import progress_bar
from bench.queries import (
    DEFAULT_MODELS,
    DEFAULT_QUICKDRAW,
    LINE_WIDTHS,
    Query,
    quickdraw_queries,
    stratified_folds,
    synthetic_queries,
)
from bench.report import machine, print_result, save_results
from services.retrieval.class_pooling import ClassPooling
from services.retrieval.config import RetrievalConfig
from services.retrieval.query_turns import QueryTurns, evenly_spaced
from services.retrieval.view_refinement import ViewRefinement

# OpenSSE (C++ tools, default parameters, 1000 words) on quickdraw_dev, 380 models: the reference figures.
OPENSSE_QUICKDRAW = {"nn": 0.335, "ft": 0.238, "st": 0.368, "e": 0.250, "dcg": 0.564, "map": 0.258}
OPENSSE_PER_CLASS_NN = {"FourLeg": 0.14, "Bird": 0.04}
TABLE_MEASURES = ("nn", "ft", "st", "e", "dcg", "map", "top1", "top5")


def _angle_deg(a, b) -> float:
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    c = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def evaluate(
    index,
    queries: Iterable[Query],
    progress: bool = False,
    pooling=None,
    turns=None,
    refinement=None,
    category_turns=None,
    search_input=None,
) -> dict:
    """Rank all models of `index` for every query and measure. Queries of a class the index does
    not hold are skipped (counted); a query the descriptor cannot encode (no strokes) gets an
    empty ranking, so it scores 0. pooling, turns, refinement: the ClassPooling, QueryTurns and
    ViewRefinement the ranking uses (as the service does; refinement draws with a LocalDrawer).
    category_turns: query -> the category (turns, offsets) to search it with (cross-validation); None:
    the index's. search_input: query -> what the index searches (default its image; QueryVectors
    computed once serve a sweep of settings, bench.tune_retrieval)."""
    from services.retrieval.index import SearchOptions
    from services.retrieval.view_drawers import LocalDrawer

    drawer = LocalDrawer(index) if refinement is not None and refinement.active else None
    models = index.models
    n_models = len(models)
    options = SearchOptions(k=n_models, pooling=pooling, turns=turns, refinement=refinement, drawer=drawer)
    class_size = Counter(m.category for m in models)
    ids = {m.model_id for m in models}
    measured, records, search_s, skipped, failed = [], [], [], Counter(), 0
    gen_s = 0.0
    it = iter(queries)
    bar = progress_bar(
        total=len(queries) if isinstance(queries, Sequence) else None, unit="query", desc="retrieval", enabled=progress
    )
    while True:
        t0 = time.perf_counter()
        q = next(it, None)
        gen_s += time.perf_counter() - t0
        if q is None:
            break
        bar.update()
        if q.psb_class not in class_size:
            skipped[q.psb_class] += 1
            continue
        t0 = time.perf_counter()
        error = None
        if category_turns is not None:
            index.set_category_calibration(*category_turns(q))
        try:
            hits = index.search(q.image if search_input is None else search_input(q), options)
        except ValueError as exc:  # e.g. "sketch has no strokes"
            hits, error = [], str(exc)
            failed += 1
        search_s.append(time.perf_counter() - t0)
        target = q.model_id if q.model_id in ids else None
        m = metrics.query_measures(
            [h.category for h in hits], q.psb_class, class_size[q.psb_class], [h.model_id for h in hits], target
        )
        measured.append(m)
        rec = {
            "key": q.key_id,
            "class": q.psb_class,
            "word": q.word,
            "model": q.model_id,
            **{k: v for k, v in m.to_json().items() if k not in ("label", "n_relevant")},
            "top5": [[h.model_id, round(h.score, 4)] for h in hits[:5]],
            "roll_deg": hits[0].roll_deg if hits else 0.0,
        }
        if error:
            rec["error"] = error
        if target is not None and hits and hits[0].model_id == target and "direction" in q.meta:
            rec["view_error_deg"] = round(_angle_deg(hits[0].direction, q.meta["direction"]), 2)
            if "roll_deg" in q.meta:  # the sketch was turned by roll_deg: the hit's roll should say so
                rec["roll_error_deg"] = round(abs((hits[0].roll_deg - q.meta["roll_deg"] + 180.0) % 360.0 - 180.0), 2)
        for key in ("offset_deg", "elevation_deg", "line_width", "roll_deg"):
            if key in q.meta:
                rec[key] = q.meta[key]
        records.append(rec)
    bar.close()
    if drawer is not None:
        drawer.close()
    if not measured:
        raise ValueError("no query of a class the index holds")
    summary = metrics.summarize(measured)
    s = np.asarray(search_s)
    summary["timing"] = {
        "queries_s": round(gen_s, 2),
        "search_total_s": round(float(s.sum()), 2),
        "search_mean_ms": round(float(s.mean()) * 1e3, 1),
        "search_median_ms": round(float(np.median(s)) * 1e3, 1),
        "search_p95_ms": round(float(np.percentile(s, 95)) * 1e3, 1),
    }
    summary.update(
        models=n_models,
        classes_in_index=dict(sorted(class_size.items())),
        skipped=dict(skipped),
        failed=failed,
        per_query=records,
    )
    view_err = [r["view_error_deg"] for r in records if "view_error_deg" in r]
    if view_err:
        summary["matched_view_error_deg"] = {
            "median": float(np.median(view_err)),
            "within_30": float(np.mean(np.asarray(view_err) <= 30)),
        }
    roll_err = [r["roll_error_deg"] for r in records if "roll_error_deg" in r]
    if roll_err:
        summary["hit_roll_error_deg"] = {
            "median": float(np.median(roll_err)),
            "within_30": float(np.mean(np.asarray(roll_err) <= 30)),
        }
    return summary


def make_queries(
    index,
    query_set: str,
    models_dir: Path | str = DEFAULT_MODELS,
    quickdraw_dir: Path | str = DEFAULT_QUICKDRAW,
    seed: int = 0,
    per_model: int = 2,
    min_offset_deg: float = 5.0,
    max_offset_deg: float | None = 12.0,
    perturb: bool = True,
    line_widths: Sequence[int] = LINE_WIDTHS,
    human_width: int = 3,
    human_scale_to: float | None = None,
    classes: Sequence[str] | None = None,
    limit: int | None = None,
    split: str = "all",
    random_roll: bool = False,
) -> tuple[Iterable[Query], dict]:
    """The query iterable and a description of it (for the results). split: a half of quickdraw_dev
    (bench.doodle_split; human queries only); random_roll: synthetic sketches turned at random."""
    from services.core.views import view_set

    if query_set == "human":
        if random_roll:
            raise ValueError("--random-roll turns synthetic sketches (--queries synthetic)")
        qs = doodle_split.select(
            quickdraw_queries(quickdraw_dir, width=human_width, scale_to=human_scale_to, classes=classes), split
        )
        qs = qs[:limit] if limit else qs
        return qs, {
            "set": "human",
            "data": str(quickdraw_dir),
            "split": split,
            "width_px": human_width,
            "scale_to": human_scale_to,
            "queries": len(qs),
        }
    if query_set != "synthetic":
        raise ValueError(f"query set must be 'synthetic' or 'human', got {query_set!r}")
    if split != "all":
        raise ValueError("--split picks a half of the doodles (--queries human)")
    cam = dict(index.camera_params)
    line_mode = cam.pop("line_mode", "contours+creases")
    cam = {
        k: v for k, v in cam.items() if k in ("width", "height", "distance", "projection", "ortho_scale", "yfov_deg")
    }
    chosen = [m.model_id for m in index.models if classes is None or m.category in classes]
    if limit:
        # A spread over classes: every k-th model rather than the first classes only.
        step = max(1, len(chosen) // max(1, math.ceil(limit / per_model)))
        chosen = chosen[::step][: math.ceil(limit / per_model)]
    qs = synthetic_queries(
        models_dir,
        per_model=per_model,
        seed=seed,
        views=view_set(index.view_set),
        min_offset_deg=min_offset_deg,
        max_offset_deg=max_offset_deg,
        perturb=perturb,
        line_widths=line_widths,
        camera_kw=cam,
        line_mode=line_mode,
        model_ids=chosen,
        random_roll=random_roll,
    )
    return qs, {
        "set": "synthetic",
        "data": str(models_dir),
        "seed": seed,
        "per_model": per_model,
        "offset_deg": [min_offset_deg, max_offset_deg],
        "perturb": perturb,
        "line_widths": list(line_widths),
        "line_mode": line_mode,
        "camera": cam,
        "random_roll": random_roll,
        "queries": per_model * len(chosen),
    }


def part_index(index, part: str):
    """A galif-cnn index searched with one part alone ('galif' or 'cnn'), from the same stored vectors
    (each part's slice, renormalised), so a fused index and its parts answer the same queries."""
    from services.retrieval.faiss_backend import FaissFlat
    from services.retrieval.index import SketchIndex

    fused = index.descriptor
    if fused.name != "galif-cnn" or part not in ("galif", "cnn"):
        raise ValueError(f"parts exist for galif-cnn indexes ('galif', 'cnn'), not {fused.name!r} / {part!r}")
    desc = fused.galif if part == "galif" else fused.cnn
    cut = slice(0, fused.galif.dim) if part == "galif" else slice(fused.galif.dim, None)
    vectors = index.backend._index.reconstruct_n(0, index.backend.ntotal)[:, cut]
    vectors /= np.maximum(np.linalg.norm(vectors, axis=1, keepdims=True), 1e-12)
    out = SketchIndex.create(desc, FaissFlat(desc.dim), index.view_set, index.camera_params)
    views = index.views
    for pos, m in enumerate(index.models):
        rows = views["model"] == pos
        out.add_encoded(m.model_id, m.category, m.source, vectors[rows], views["direction"][rows], m.faces)
    out.set_category_calibration(index.category_turns, index.category_offsets)
    return out


def parse_turns(spec: str) -> tuple:
    """--turns: degrees, comma-separated ('0,90,270'), or 'every:30' (evenly round the circle)."""
    if spec.strip().startswith("every:"):
        step = float(spec.split(":", 1)[1])
        count = 360.0 / step if step > 0 else 0.0
        if not count.is_integer():
            raise ValueError(f"--turns every:D needs D to divide 360, got {spec!r}")
        return evenly_spaced(int(count))
    try:
        return tuple(float(d) for d in spec.split(",") if d.strip())
    except ValueError:
        raise ValueError(f"--turns: expected degrees, comma-separated, or every:D, got {spec!r}") from None


def query_turns(spec: str, penalty: float) -> QueryTurns:
    """A turn spec as QueryTurns: parse_turns' forms, optionally '+fine:OFFSETS' for coarse-to-fine
    ('every:30+fine:-10,-5,5,10': the offsets also searched around the leading hits' turns)."""
    coarse, _, fine = spec.partition("+fine:")
    try:
        offsets = tuple(float(d) for d in fine.split(",") if d.strip())
    except ValueError:
        raise ValueError(f"fine turns: expected offsets in degrees, comma-separated, got {fine!r}") from None
    return QueryTurns(parse_turns(coarse), penalty, fine=offsets)


def parse_category_turns(spec: str | None):
    """--category-turns: None or 'index' (the index's own turns and offsets), 'none' (neither), 'tune'
    (both calibrated on the tuning half of the doodles), 'cv' (both cross-validated, human queries), or
    'Ant:90,Bird:90+270' (category:degrees, + between a category's turns; no offsets)."""
    if spec in (None, "index", "none", "tune", "cv"):
        return spec
    out = {}
    for part in filter(None, (x.strip() for x in spec.split(","))):
        category, sep, degrees = part.partition(":")
        if not sep or not category or not degrees:
            raise ValueError(f"category turns: expected Category:degrees, got {part!r}")
        out[category] = tuple(int(d) for d in degrees.split("+"))
    return out


def cross_validated_turns(index, queries: Sequence[Query], folds: int = 2, pooling=None, offsets=None):
    """Category turns and offsets for each query calibrated on the other folds' queries only
    (bench.queries.stratified_folds), as (query -> (turns, offsets), each fold's calibration JSON)."""
    from services.retrieval.category_calibration import calibrate_categories

    fold = stratified_folds(queries, folds)
    per_fold, described = [], []
    for f in range(folds):
        calibration = calibrate_categories(
            index,
            [(q.image, q.psb_class) for q in queries if fold[q.key_id] != f],
            pooling=pooling,
            **({} if offsets is None else {"offsets": offsets}),
        )
        per_fold.append((calibration.turns, calibration.offsets))
        described.append({"fold": f, "queries": sum(fold[q.key_id] == f for q in queries), **calibration.to_json()})
    return (lambda q: per_fold[fold[q.key_id]]), described


def tuning_calibration(index, quickdraw_dir, pooling=None, offsets=None, width: int = 3, scale_to=None) -> dict:
    """Category turns and offsets calibrated on the tuning half of the doodles (bench.doodle_split),
    set on the index; returns the calibration's JSON."""
    from services.retrieval.category_calibration import calibrate_categories

    tuning = doodle_split.select(quickdraw_queries(quickdraw_dir, width=width, scale_to=scale_to), "tune")
    calibration = calibrate_categories(
        index,
        [(q.image, q.psb_class) for q in tuning],
        pooling=pooling,
        **({} if offsets is None else {"offsets": offsets}),
    )
    index.set_category_calibration(calibration.turns, calibration.offsets)
    return {"calibrated_on": "tune", **calibration.to_json()}


def run(
    index_dir: Path | str,
    query_set: str,
    models_dir: Path | str = DEFAULT_MODELS,
    quickdraw_dir: Path | str = DEFAULT_QUICKDRAW,
    seed: int = 0,
    per_model: int = 2,
    progress: bool = False,
    parts: bool = False,
    pooling=None,
    turns=None,
    refinement=None,
    category_turns=None,
    calibration_offsets=None,
    **query_kw,
) -> dict:
    """Evaluate the index in index_dir on a query set ('synthetic' or 'human'); returns the results
    (what the CLI writes as JSON). parts: a galif-cnn index's parts answer the same queries too
    (result["parts"]). pooling: the ClassPooling to rank with (default: the retrieval service's
    configured default). turns, refinement: the QueryTurns and ViewRefinement (default: the service's).
    category_turns: see parse_category_turns (a dict sets them); calibration_offsets: the offsets 'cv'
    and 'tune' try (default: the calibration's). query_kw: see make_queries."""
    from services.retrieval.index import SketchIndex
    from services.retrieval.server import search_threads

    pooling = RetrievalConfig().pooling if pooling is None else pooling
    turns = RetrievalConfig().turns if turns is None else turns
    refinement = RetrievalConfig().refinement if refinement is None else refinement

    t0 = time.perf_counter()
    index = SketchIndex.load(index_dir)
    load_s = time.perf_counter() - t0
    # Searched as the retrieval service searches: on a busy machine two network threads spin
    # against each other (a sketch's network pass took 0.5 s of a loaded 2-core machine).
    search_threads(RetrievalConfig().search_threads)
    queries, described = make_queries(index, query_set, models_dir, quickdraw_dir, seed, per_model, **query_kw)
    if parts or category_turns == "cv":
        queries = list(queries)
    per_query_turns, calibration = None, None
    split = query_kw.get("split", "all")
    if category_turns == "cv":
        if query_set != "human" or split != "all":
            raise ValueError("cross-validated category turns need all the doodles (--queries human --split all)")
        per_query_turns, calibration = cross_validated_turns(
            index, queries, pooling=pooling, offsets=calibration_offsets
        )
    elif category_turns == "tune":
        if query_set == "human" and split != "report":
            raise ValueError("a calibration on the tuning half is measured on the report half (--split report)")
        calibration = tuning_calibration(
            index,
            quickdraw_dir,
            pooling,
            calibration_offsets,
            query_kw.get("human_width", 3),
            query_kw.get("human_scale_to"),
        )
    elif category_turns == "none":
        index.set_category_calibration({})
    elif isinstance(category_turns, dict):
        index.set_category_calibration(category_turns)
    t0 = time.perf_counter()
    result = evaluate(
        index,
        queries,
        progress=progress,
        pooling=pooling,
        turns=turns,
        refinement=refinement,
        category_turns=per_query_turns,
    )
    if parts:
        result["parts"] = {}
        for part in ("galif", "cnn"):
            sub = evaluate(part_index(index, part), queries, pooling=pooling, turns=turns, refinement=refinement)
            result["parts"][part] = {k: sub[k] for k in ("mean", "per_class", "class_mean", "pr")}
    result["timing"].update(index_load_s=round(load_s, 2), total_s=round(time.perf_counter() - t0, 2))
    result["queries"] = {**described, "queries": result["mean"]["queries"]}
    result["index"] = {
        "dir": str(index_dir),
        **index.info(),
        "descriptor_params": getattr(index.descriptor, "params", dict)(),
    }
    result["class_pooling"] = {"weight": pooling.weight, "top": pooling.top}
    result["query_turns"] = {"degrees": list(turns.degrees), "penalty": turns.penalty, "fine": list(turns.fine)}
    if category_turns == "cv":
        result["category_turns"] = {"cross_validated": calibration}
    else:
        result["category_turns"] = {c: list(d) for c, d in index.category_turns.items()}
        result["category_offsets"] = index.category_offsets
        if calibration is not None:
            result["calibration"] = calibration
    result["view_refinement"] = {"top": refinement.top, "ring": refinement.ring, "ring_deg": refinement.ring_deg}
    result["machine"] = machine()
    result["date"] = time.strftime("%Y-%m-%d %H:%M")
    if query_set == "human":
        result["reference"] = {
            "opensse_quickdraw_380_models": OPENSSE_QUICKDRAW,
            "opensse_per_class_nn": OPENSSE_PER_CLASS_NN,
        }
    return result


# --- report -------------------------------------------------------------------------------
def _fmt(v) -> str:
    return f"{v:.3f}" if isinstance(v, (int, float)) and v is not None else "  -  "


def table(result: dict) -> str:
    mean, cm = result["mean"], result["class_mean"]
    cols = [k for k in TABLE_MEASURES if k in mean]
    lines = [
        f"{result['queries']['set']} queries: {mean['queries']} on {result['models']} models "
        f"({result['index'].get('descriptor')}, {result['index'].get('view_set')})",
        f"{'':22s}" + "".join(f"{c.upper():>8s}" for c in cols),
        f"{'mean over queries':22s}" + "".join(f"{_fmt(mean[c]):>8s}" for c in cols),
        f"{'mean over classes':22s}" + "".join(f"{_fmt(cm.get(c)):>8s}" for c in cols),
    ]
    ref = result.get("reference", {}).get("opensse_quickdraw_380_models")
    if ref:
        lines.append(f"{'OpenSSE (reference)':22s}" + "".join(f"{_fmt(ref.get(c)):>8s}" for c in cols))
    lines.append("")
    lines.append(f"{'class':12s}{'n':>5s}" + "".join(f"{c.upper():>8s}" for c in cols))
    for c, v in result["per_class"].items():
        lines.append(f"{c:12s}{v['queries']:5d}" + "".join(f"{_fmt(v.get(k)):>8s}" for k in cols))
    t = result["timing"]
    lines.append("")
    lines.append(
        f"search {t['search_mean_ms']} ms mean, {t['search_median_ms']} median, {t['search_p95_ms']} p95; "
        f"queries made in {t['queries_s']} s; total {t.get('total_s', '?')} s; failed {result['failed']}, "
        f"skipped {sum(result['skipped'].values())}"
    )
    if "matched_view_error_deg" in result:
        v = result["matched_view_error_deg"]
        lines.append(
            f"matched view of a correct top-1: median {v['median']:.1f} deg off the query's view, "
            f"{100 * v['within_30']:.0f}% within 30 deg"
        )
    return "\n".join(lines)


# --- plots (OpenCV; no matplotlib in the project) ------------------------------------------
_COLORS = [
    (180, 119, 31),
    (14, 127, 255),
    (44, 160, 44),
    (40, 39, 214),
    (189, 103, 148),
    (75, 86, 140),
    (194, 119, 227),
    (127, 127, 127),
    (34, 189, 188),
    (207, 190, 23),
]  # BGR, tab10
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def table_with_parts(result: dict) -> str:
    """table(), and a line for each part measured alone (--parts)."""
    lines = [table(result)]
    for part, sub in result.get("parts", {}).items():
        lines.append(
            f"part {part}: "
            + "  ".join(f"{k} {sub['mean'][k]:.3f}" for k in TABLE_MEASURES if sub["mean"].get(k) is not None)
        )
    return "\n".join(lines)


def _text(img, s, org, scale=0.45, color=(0, 0, 0), anchor="left"):
    (w, h), _ = cv2.getTextSize(s, _FONT, scale, 1)
    x, y = org
    if anchor == "center":
        x -= w // 2
    elif anchor == "right":
        x -= w
    cv2.putText(img, s, (int(x), int(y + h // 2)), _FONT, scale, color, 1, cv2.LINE_AA)


def _vertical_text(img, s, center, scale=0.45):
    (w, h), base = cv2.getTextSize(s, _FONT, scale, 1)
    patch = np.full((h + base + 4, w + 4, 3), 255, np.uint8)
    cv2.putText(patch, s, (2, h + 2), _FONT, scale, (0, 0, 0), 1, cv2.LINE_AA)
    patch = cv2.rotate(patch, cv2.ROTATE_90_COUNTERCLOCKWISE)
    ph, pw = patch.shape[:2]
    y0, x0 = int(center[1] - ph // 2), int(center[0] - pw // 2)
    y0, x0 = max(0, y0), max(0, x0)
    region = img[y0 : y0 + ph, x0 : x0 + pw]
    np.minimum(region, patch[: region.shape[0], : region.shape[1]], out=region)


class _Axes:
    def __init__(self, width, height, left=70, right=20, top=40, bottom=60, ymax=1.0):
        self.img = np.full((height, width, 3), 255, np.uint8)
        self.x0, self.x1, self.y0, self.y1 = left, width - right, height - bottom, top
        self.ymax = ymax

    def px(self, x, y):
        return (
            int(round(self.x0 + x * (self.x1 - self.x0))),
            int(round(self.y0 - y / self.ymax * (self.y0 - self.y1))),
        )

    def frame(self, title, xlabel, ylabel, xticks=True):
        img = self.img
        for t in np.linspace(0, self.ymax, 6):
            p = self.px(0, t)
            cv2.line(img, (self.x0, p[1]), (self.x1, p[1]), (225, 225, 225), 1)
            _text(img, f"{t:.1f}", (self.x0 - 8, p[1]), anchor="right")
        if xticks:
            for t in np.linspace(0, 1, 6):
                p = self.px(t, 0)
                cv2.line(img, (p[0], self.y0), (p[0], self.y1), (225, 225, 225), 1)
                _text(img, f"{t:.1f}", (p[0], self.y0 + 14), anchor="center")
        cv2.rectangle(img, (self.x0, self.y1), (self.x1, self.y0), (0, 0, 0), 1)
        _text(img, title, ((self.x0 + self.x1) // 2, 18), scale=0.55, anchor="center")
        if xlabel:
            _text(img, xlabel, ((self.x0 + self.x1) // 2, img.shape[0] - 16), anchor="center")
        _vertical_text(img, ylabel, (16, (self.y0 + self.y1) // 2))

    def legend(self, names, corner="upper-right"):
        """A boxed legend inside the axes at a corner ('upper-right' or 'lower-left')."""
        width = max(cv2.getTextSize(n, _FONT, 0.45, 1)[0][0] for n in names) + 40
        height = 20 * len(names) + 6
        if corner == "lower-left":
            left, top = self.x0 + 10, self.y0 - 10 - height
        else:
            left, top = self.x1 - 10 - width, self.y1 + 10
        cv2.rectangle(self.img, (left, top), (left + width, top + height), (255, 255, 255), -1)
        cv2.rectangle(self.img, (left, top), (left + width, top + height), (160, 160, 160), 1)
        for i, n in enumerate(names):
            yy = top + 13 + 20 * i
            cv2.line(self.img, (left + 6, yy), (left + 28, yy), _COLORS[i % len(_COLORS)], 3, cv2.LINE_AA)
            _text(self.img, n, (left + 34, yy))


def plot_pr_curves(
    curves: dict[str, tuple[Sequence[float], Sequence[float]]], path: Path | str, title: str = "Precision-recall"
) -> Path:
    """One line per method: name -> (recall levels, precision). Writes a PNG."""
    ax = _Axes(760, 520)
    ax.frame(title, "recall", "precision")
    for i, (_, (r, p)) in enumerate(curves.items()):
        color = _COLORS[i % len(_COLORS)]
        pts = np.array([ax.px(x, y) for x, y in zip(r, p, strict=True)], np.int32)
        cv2.polylines(ax.img, [pts.reshape(-1, 1, 2)], False, color, 2, cv2.LINE_AA)
        for q in pts:
            cv2.circle(ax.img, tuple(int(v) for v in q), 3, color, -1, cv2.LINE_AA)
    ax.legend(list(curves), corner="lower-left")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), ax.img)
    return path


def plot_class_bars(
    values: dict[str, dict[str, float]],
    path: Path | str,
    title: str = "Nearest neighbour per class",
    ylabel: str = "NN",
) -> Path:
    """Grouped bars: values[method][class]. Writes a PNG."""
    methods = list(values)
    classes = sorted({c for v in values.values() for c in v})
    group = max(40, 14 * len(methods) + 16)
    ax = _Axes(max(520, 90 + group * len(classes)), 540 + 20 * len(methods), top=50 + 20 * len(methods), bottom=100)
    ax.frame(title, "", ylabel, xticks=False)
    span = ax.x1 - ax.x0
    bar = (span / max(1, len(classes)) - 12) / max(1, len(methods))
    for ci, c in enumerate(classes):
        gx = ax.x0 + span * ci / len(classes) + 6
        for mi, m in enumerate(methods):
            v = values[m].get(c)
            if v is None:
                continue
            top = ax.px(0, v)[1]
            x = int(gx + mi * bar)
            cv2.rectangle(ax.img, (x, top), (int(x + bar) - 1, ax.y0), _COLORS[mi % len(_COLORS)], -1)
            if bar >= 22:
                _text(ax.img, f"{v:.2f}", (x + bar / 2, top - 8), scale=0.35, anchor="center")
        _vertical_text(ax.img, c, (int(gx + bar * len(methods) / 2), ax.y0 + 45))
    for i, m in enumerate(methods):  # legend above the axes, where no bar reaches
        y = 38 + 20 * i
        cv2.line(ax.img, (ax.x0 + 4, y), (ax.x0 + 26, y), _COLORS[i % len(_COLORS)], 6)
        _text(ax.img, m, (ax.x0 + 32, y))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), ax.img)
    return path


def label_of(result: dict) -> str:
    return result.get("label") or f"{result['index'].get('descriptor')} ({result['queries']['set']})"


def _labels(results: Sequence[dict]) -> list[str]:
    seen: Counter = Counter()
    out = []
    for r in results:
        name = label_of(r)
        seen[name] += 1
        out.append(name if seen[name] == 1 else f"{name} #{seen[name]}")
    return out


def write_plots(results: Sequence[dict], directory: Path | str, stem: str = "retrieval") -> list[Path]:
    """<stem>_pr.png (precision-recall, one curve per result) and <stem>_class_nn.png."""
    directory = Path(directory)
    names = _labels(results)
    curves = {n: (r["pr"]["recall"], r["pr"]["precision"]) for n, r in zip(names, results, strict=True)}
    bars = {n: {c: v["nn"] for c, v in r["per_class"].items()} for n, r in zip(names, results, strict=True)}
    return [
        plot_pr_curves(curves, directory / f"{stem}_pr.png"),
        plot_class_bars(bars, directory / f"{stem}_class_nn.png"),
    ]


# --- CLI ------------------------------------------------------------------------------------
def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--index", type=Path, help="index directory (cloudsketch index build)")
    p.add_argument("--queries", choices=("synthetic", "human"), default="human")
    p.add_argument("--models", type=Path, default=DEFAULT_MODELS, help="meshes the synthetic sketches are drawn from")
    p.add_argument("--quickdraw", type=Path, default=DEFAULT_QUICKDRAW, help="directory of *.ndjson")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--per-model", type=int, default=2, help="synthetic sketches per model")
    p.add_argument("--min-offset", type=float, default=5.0, help="degrees from the nearest database view")
    p.add_argument("--max-offset", type=float, default=12.0, help="degrees; 0 for no upper bound")
    p.add_argument("--clean", action="store_true", help="synthetic: plain line drawings, no doodle")
    p.add_argument(
        "--line-widths",
        default="1,2,3,4",
        help="synthetic: pen widths (px) drawn at random, comma-separated (the database's is 2)",
    )
    p.add_argument("--human-width", type=int, default=3, help="stroke width of rasterised human sketches, px")
    p.add_argument(
        "--human-scale",
        type=float,
        default=None,
        help="rescale human drawings to this longer side (px) before rasterising",
    )
    p.add_argument(
        "--split",
        choices=doodle_split.SPLITS,
        default="all",
        help="human queries: the tuning or the report half of quickdraw_dev (bench/splits), or all",
    )
    p.add_argument(
        "--random-roll",
        action="store_true",
        help="synthetic: every sketch turned in the image plane by an angle drawn uniformly at random",
    )
    p.add_argument("--classes", help="comma-separated classes to query (default all)")
    p.add_argument("--limit", type=int, help="at most this many queries (development)")
    p.add_argument("--label", help="name of this run in tables and plots")
    p.add_argument("--out", type=Path, help="results JSON")
    p.add_argument("--plots", type=Path, help="directory for PNG plots")
    p.add_argument("--plot-stem", help="file name start of the plots (default: compare, or retrieval_<queries>)")
    p.add_argument("--compare", type=Path, nargs="+", help="plot these results JSON files together")
    p.add_argument("--parts", action="store_true", help="galif-cnn index: measure each part alone too")
    p.add_argument(
        "--class-pooling",
        type=float,
        default=RetrievalConfig.class_pooling,
        help="weight of the category's score in each model's (default: the retrieval service's, "
        f"{RetrievalConfig.class_pooling}; 0: models' own scores)",
    )
    p.add_argument(
        "--class-pooling-top",
        type=int,
        default=RetrievalConfig.class_pooling_top,
        help="a category's score is the mean of its this many best models",
    )
    p.add_argument(
        "--turns",
        default=",".join(str(d) for d in RetrievalConfig.query_turns),
        help="turns (degrees, comma-separated, 0 first) the sketch is also searched at, or every:D for "
        "turns every D degrees (default: the retrieval service's; 0: the sketch as drawn only); "
        "'+fine:-10,-5,5,10' adds coarse-to-fine offsets around the leading hits' turns",
    )
    p.add_argument(
        "--turn-penalty",
        type=float,
        default=RetrievalConfig.query_turn_penalty,
        help="what a turned match loses from its cosine",
    )
    p.add_argument(
        "--category-turns",
        default="index",
        help="'index' (its own turns and offsets, default), 'none', 'tune' (calibrated on the tuning half "
        "of the doodles, services.retrieval.category_calibration), 'cv' (human queries: each half "
        "calibrated on the other) or Category:degrees,...",
    )
    p.add_argument(
        "--calibration-offsets",
        default=None,
        help="with --category-turns cv or tune: the category offsets to try (comma-separated; default "
        "the calibration's)",
    )
    p.add_argument(
        "--refine-top",
        type=int,
        default=RetrievalConfig.refine_top,
        help="models re-scored at views drawn around the sketch's (default: the retrieval service's; 0: off)",
    )
    p.add_argument("--refine-ring", type=int, default=RetrievalConfig.refine_ring)
    p.add_argument("--refine-ring-deg", type=float, default=RetrievalConfig.refine_ring_deg)
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--json", action="store_true", help="print the results as JSON, not the table; no progress")
    a = p.parse_args(argv)
    if a.compare:
        results = [json.loads(f.read_text()) for f in a.compare]
        print_result({"results": results}, a.json, lambda r: "\n\n".join(table(x) for x in r["results"]) + "\n")
        if a.plots:
            for path in write_plots(results, a.plots, stem=a.plot_stem or "compare"):
                print(f"wrote {path}", file=sys.stderr)
        return 0
    if a.index is None:
        p.error("--index is required (or --compare)")
    try:
        pooling = ClassPooling(a.class_pooling, a.class_pooling_top)
        turns = query_turns(a.turns, a.turn_penalty)
        refinement = ViewRefinement(a.refine_top, a.refine_ring, a.refine_ring_deg)
        category_turns = parse_category_turns(a.category_turns)
        if category_turns == "cv" and (a.queries != "human" or a.split != "all"):
            raise ValueError("--category-turns cv needs all the doodles (--queries human --split all)")
        if category_turns == "tune" and a.queries == "human" and a.split != "report":
            raise ValueError("--category-turns tune calibrates on the tuning half: measure on --split report")
        if a.split != "all" and a.queries != "human":
            raise ValueError("--split picks a half of the doodles (--queries human)")
        if a.random_roll and a.queries != "synthetic":
            raise ValueError("--random-roll turns synthetic sketches (--queries synthetic)")
    except ValueError as exc:
        p.error(str(exc))
    result = run(
        a.index,
        a.queries,
        a.models,
        a.quickdraw,
        a.seed,
        a.per_model,
        progress=not (a.quiet or a.json),
        parts=a.parts,
        pooling=pooling,
        turns=turns,
        refinement=refinement,
        category_turns=category_turns,
        calibration_offsets=None
        if a.calibration_offsets is None
        else tuple(float(o) for o in a.calibration_offsets.split(",") if o.strip()),
        min_offset_deg=a.min_offset,
        max_offset_deg=a.max_offset or None,
        perturb=not a.clean,
        line_widths=tuple(int(w) for w in a.line_widths.split(",")),
        human_width=a.human_width,
        human_scale_to=a.human_scale,
        classes=a.classes.split(",") if a.classes else None,
        limit=a.limit,
        split=a.split,
        random_roll=a.random_roll,
    )
    result["command"] = "python -m bench.eval_retrieval " + " ".join(argv if argv is not None else sys.argv[1:])
    if a.label:
        result["label"] = a.label
    print_result(result, a.json, table_with_parts)
    save_results(a.out, result)
    if a.plots:
        for path in write_plots([result], a.plots, stem=a.plot_stem or f"retrieval_{a.queries}"):
            print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
