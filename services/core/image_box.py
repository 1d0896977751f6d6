"""The bounding box of a mask's true pixels, as slices: where the image work of a drawing (its
lines, thinning, framing) need look, the rest being background."""

from __future__ import annotations

import numpy as np


def bounding_box(mask: np.ndarray, border: int = 0) -> tuple[slice, slice] | None:
    """(rows, cols) slices of the mask's true pixels' box grown by `border` on each side (within the
    image); None if no pixel is true."""
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    h, w = mask.shape
    return (
        slice(max(rows[0] - border, 0), min(rows[-1] + 1 + border, h)),
        slice(max(cols[0] - border, 0), min(cols[-1] + 1 + border, w)),
    )
