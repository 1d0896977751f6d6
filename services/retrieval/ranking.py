"""Ranking: the backend's scored rows (views) into hits of distinct models.

Pure functions over one search's scores and rows and the index's catalogue (views: VIEW_DTYPE rows,
models: the CatalogEntry of each model position, model_category: each model position's category
code); the index calls them under its lock.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .class_pooling import ClassPooling, pooled_scores
from .records import CatalogEntry, Hit


def view_hit(
    views: np.ndarray,
    models: Sequence[CatalogEntry],
    row: int,
    score: float,
    roll_deg: float = 0.0,
    view_score: float | None = None,
) -> Hit:
    view = views[row]
    entry = models[int(view["model"])]
    return Hit(
        entry.model_id,
        entry.category,
        score,
        int(view["view"]),
        tuple(float(x) for x in view["direction"]),
        roll_deg,
        score if view_score is None else view_score,
    )


def grouped_hits(
    scores: np.ndarray,
    rows: np.ndarray,
    views: np.ndarray,
    models: Sequence[CatalogEntry],
    allowed: np.ndarray | None,
    k: int,
    per_model: int,
    rolls: np.ndarray | None = None,
) -> tuple[list[Hit], int, bool]:
    """Hits of the k best models among rows ranked best first, up to per_model views each; also how
    many models, and whether every one of them has all the views asked for. allowed: per model
    position, whether it may be a hit (None: all); rolls: each row's roll (query turns)."""
    keep = rows >= 0
    rolls = np.zeros(len(rows)) if rolls is None else rolls
    scores, rows, rolls = scores[keep], rows[keep], rolls[keep]
    owners = views["model"][rows]
    if allowed is not None:
        keep = allowed[owners]
        scores, rows, owners, rolls = scores[keep], rows[keep], owners[keep], rolls[keep]
    uniq, first = np.unique(owners, return_index=True)
    ranked = uniq[np.argsort(first, kind="stable")][:k]
    hits, complete = [], True
    for m in ranked:
        at = np.flatnonzero(owners == m)[:per_model]
        complete &= len(at) >= min(per_model, models[m].views)
        hits.extend(view_hit(views, models, int(rows[i]), float(scores[i]), float(rolls[i])) for i in at)
    return hits, len(ranked), complete


def pooled_hits(
    row_scores: np.ndarray,
    first_rows: np.ndarray,
    views: np.ndarray,
    models: Sequence[CatalogEntry],
    model_category: np.ndarray,
    k: int,
    per_model: int,
    pooling: ClassPooling,
    row_rolls: np.ndarray | None = None,
) -> list[Hit]:
    """Hits of the k best models by pooled score. row_scores: every row's score in row order (-inf:
    not scored; IndexBackend.scores); first_rows: each model position's first row (a model's views
    are consecutive rows); row_rolls: each row's roll (query turns)."""
    scores = np.asarray(row_scores, dtype=np.float64)
    ends = np.append(first_rows[1:], len(scores))
    best = best_per_model(scores[None], first_rows)[0]
    present = np.flatnonzero(np.isfinite(best))
    best = best[present]
    blended = pooled_scores(best, model_category[present], pooling)
    class_part = blended - (1.0 - pooling.weight) * best  # weight * the category's score
    hits = []
    for pos in np.argsort(-blended, kind="stable")[:k]:
        m = int(present[pos])
        first = int(first_rows[m])
        own = scores[first : ends[m]]
        for i in np.argsort(-own, kind="stable")[:per_model]:
            if not np.isfinite(own[i]):
                break
            row = first + int(i)
            score = (1.0 - pooling.weight) * float(own[i]) + float(class_part[pos])
            roll = 0.0 if row_rolls is None else float(row_rolls[row])
            hits.append(view_hit(views, models, row, score, roll, float(own[i])))
    return hits


def turned_rows(scores: np.ndarray, penalties: np.ndarray, row_category: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every row's score at its best turn (cosine - penalty) and that turn, in row order. scores:
    (turns, rows), each turn's vector's score at every row (IndexBackend.scores); penalties: (turns,
    categories by code), inf where a category is not searched at a turn; row_category: each row's code."""
    dense = np.asarray(scores, dtype=np.float64) - penalties[:, row_category]
    turn = dense.argmax(axis=0)
    return dense[turn, np.arange(dense.shape[1])], turn


def ranked_rows(row_scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The scored rows best first (ties in row order): scores, rows."""
    order = np.argsort(-row_scores, kind="stable")
    order = order[np.isfinite(row_scores[order])]
    return row_scores[order], order


def best_per_model(row_scores: np.ndarray, first_rows: np.ndarray) -> np.ndarray:
    """(Q, n_models): each query's best score over each model's rows; row_scores (Q, rows) in row
    order, first_rows each model position's first row."""
    return np.maximum.reduceat(np.asarray(row_scores, dtype=np.float64), first_rows, axis=1)
