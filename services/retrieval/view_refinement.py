"""View refinement: the top models re-scored at views drawn between the database's.

A sketch is drawn from anywhere; the database holds 142 views per model. The angle between the
sketch's view and the nearest database view costs instance top-1 more than anything else measured
(the same doodled pens: 0.92 at 0-3 degrees off a database view, 0.81 at 5-12; BENCHMARKS.md). So
after the search, the `top` best models of the best hit's category are each drawn on a ring of
`ring` views `ring_deg` around its best-matching view, and a model's own score becomes the best of
that view's and the new views' cosines; the hits are then re-sorted. Only the first category's
models can rise, so the first hit's category (class-level NN) stays what the search said: this
decides which model, not which kind of object. (Drawing around a direction
estimated from the model's best views, or on a second, wider ring, measured no better.) Drawing goes
through a ViewDrawer: the render service for the retrieval service, a local renderer for `cloudsketch
search --index` and the evaluation. SketchIndex.search refines when its options have a refinement
and a drawer.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from services.core.camera import Camera

from .query_turns import QueryTurns
from .records import Hit

if TYPE_CHECKING:
    from .index import SketchIndex

log = logging.getLogger("cloudsketch.retrieval")

# [(model_id, cameras), ...] -> each model's line drawings, one per camera (dark strokes on white), in
# the requests' order; an iterator may yield them as they are drawn (refinement describes as they come)
ViewDrawer = Callable[[Sequence[tuple[str, Sequence[Camera]]]], Iterable[list[np.ndarray]]]


class DrawingUnavailable(RuntimeError):
    """The drawer could not draw (render service down, mesh missing): search goes on unrefined."""


@dataclass(frozen=True)
class ViewRefinement:
    top: int = 4  # models re-scored; 0 turns refinement off
    ring: int = 6  # views drawn around each one's best view
    ring_deg: float = 6.0  # their angle from it (database views are about 18 degrees apart)

    def __post_init__(self):
        checks = [
            (
                isinstance(self.top, (int, np.integer)) and 0 <= self.top <= 50,
                f"top must be 0-50 models, got {self.top!r}",
            ),
            (
                isinstance(self.ring, (int, np.integer)) and 1 <= self.ring <= 24,
                f"ring must be 1-24 views, got {self.ring!r}",
            ),
            (0 < self.ring_deg <= 30, f"ring_deg must be in (0, 30], got {self.ring_deg}"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"view refinement: {message}")

    @property
    def active(self) -> bool:
        return self.top > 0

    def directions_around(self, direction) -> np.ndarray:
        """(ring, 3): unit directions ring_deg from `direction`, evenly around it."""
        c = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
        a = np.cross(c, (0.0, 1.0, 0.0) if abs(c[1]) < 0.9 else (1.0, 0.0, 0.0))
        a /= np.linalg.norm(a)
        b = np.cross(c, a)
        t = np.radians(self.ring_deg)
        phases = np.arange(self.ring) * 2 * np.pi / self.ring
        return np.cos(t) * c + np.sin(t) * (np.cos(phases)[:, None] * a + np.sin(phases)[:, None] * b)

    def hits_wanted(self, k: int) -> int:
        """How many hits the search ranks to refine k: the first category's best models are looked
        for among a few more hits than k."""
        return max(k, 3 * self.top)


def refine(
    index: SketchIndex,
    query: np.ndarray,
    hits: Sequence[Hit],
    k: int,
    refinement: ViewRefinement,
    drawer: ViewDrawer,
    pool_weight: float = 0.0,
    turns: QueryTurns | None = None,
) -> list[Hit]:
    """The k best of hits refined; when the drawer fails (logged), hits[:k] as they are. hits: one per
    model, best first (refinement.hits_wanted(k) of them); query: the sketch's descriptor vector.

    The first `top` hits of the first hit's category are refined: a drawn view's cosine replaces
    the model's own score when higher, and the hit's direction becomes that view's; with class
    pooling the hit's blended score moves by (1 - pool_weight) times as much (its category's part
    stays). A turned hit (roll) is drawn turned; its drawn views pay what its search match paid
    (the turn's penalty, less its category's offset: turns)."""
    try:
        return _refined(index, query, hits, refinement, drawer, pool_weight, turns)[:k]
    except DrawingUnavailable as exc:
        log.warning("view refinement skipped: %s", exc)
        return list(hits[:k])


def _refined(
    index: SketchIndex,
    query: np.ndarray,
    hits: Sequence[Hit],
    refinement: ViewRefinement,
    drawer: ViewDrawer,
    pool_weight: float,
    turns: QueryTurns | None,
) -> list[Hit]:
    if not hits:
        return []
    chosen = [i for i, h in enumerate(hits) if h.category == hits[0].category][: refinement.top]
    top = [hits[i] for i in chosen]
    plans = [refinement.directions_around(h.direction) for h in top]
    rings = _ring_vectors(index, top, plans, drawer)
    refined = []
    for hit, dirs, vectors in zip(top, plans, rings, strict=True):
        penalty = turns.penalty_for_roll(hit.category, hit.roll_deg) if turns is not None else 0.0
        cosines = np.nan_to_num(vectors.astype(np.float64) @ query, nan=-np.inf) - penalty
        i = int(np.argmax(cosines))
        own = hit.score if hit.view_score is None else hit.view_score
        if cosines[i] > own:
            hit = replace(
                hit,
                score=hit.score + (1.0 - pool_weight) * (cosines[i] - own),
                view_score=float(cosines[i]),
                direction=tuple(float(x) for x in dirs[i]),
            )
        refined.append(hit)
    out = list(hits)
    for i, hit in zip(chosen, refined, strict=True):
        out[i] = hit
    out.sort(key=lambda h: -h.score)  # stable: ties keep the search's order
    return out


def _ring_vectors(index: SketchIndex, top: Sequence[Hit], plans: Sequence[np.ndarray], drawer: ViewDrawer) -> list:
    """Each hit's ring of views described, (ring, dim): drawn and described once per model,
    directions and roll (index.refined_views), as the same ring always gives the same vectors."""
    keys = [(h.model_id, dirs.tobytes(), h.roll_deg) for h, dirs in zip(top, plans, strict=True)]
    rings = {i: v for i, key in enumerate(keys) if (v := index.refined_views.peek(key)) is not None}
    todo = [i for i in range(len(top)) if i not in rings]
    if todo:
        drawings = drawer([(top[i].model_id, [index.view_camera(d, top[i].roll_deg) for d in plans[i]]) for i in todo])
        for i, images in zip(todo, drawings, strict=True):
            rings[i] = index.refined_views.get(keys[i], lambda images=images: _described(index.descriptor, images))
    return [rings[i] for i in range(len(top))]


def _described(descriptor, images: Sequence[np.ndarray]) -> np.ndarray:
    """(n, dim): the drawings' vectors, in one batch; an empty drawing (no strokes) gets a row of NaN."""
    try:
        return descriptor.compute_many(images)
    except ValueError:
        out = np.full((len(images), descriptor.dim), np.nan, dtype=np.float32)
        for i, img in enumerate(images):
            try:
                out[i] = descriptor.compute(img)
            except ValueError:
                pass
        return out
