"""Whether a sketch is worth retrieving with: the index matches outlines, and a dot or a scribble
a few pixels across matches whatever happens to score best (a single dot scores tables at 0.70,
above a real vase sketch), so such a sketch is refused with what to do instead."""

from __future__ import annotations

import numpy as np

from .sketch_layer import SketchState

MIN_EXTENT = 0.15  # the sketch's bounding box, as a share of the view's shorter side
MIN_INK = 0.5  # the strokes' total length, in the view's shorter sides


def sketch_problem(state: SketchState) -> str | None:
    """None when the sketch can be retrieved with, else why not, in words for the banner."""
    if not state.strokes or state.view is None:
        return "Draw a sketch first: choose the Brush (B) and outline the object over the cloud."
    pts = np.vstack([s.points for s in state.strokes])
    side = float(min(state.view.width, state.view.height))
    extent = float(np.ptp(pts, axis=0).max()) / side
    ink = sum(float(np.linalg.norm(np.diff(s.points, axis=0), axis=1).sum()) for s in state.strokes) / side
    if extent < MIN_EXTENT or ink < MIN_INK:
        return (
            f"The sketch is too small to retrieve with: it spans {extent:.0%} of the view and its lines add up "
            f"to {ink:.2f} of the view's side (at least {MIN_EXTENT:.0%} and {MIN_INK:g} are needed). "
            "Outline the whole object over the cloud."
        )
    return None
