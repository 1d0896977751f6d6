"""A contour drawing redrawn the way people doodle: the outline, thin parts as single strokes.

Quick, Draw! doodles draw an object's outline and nothing inside it, and a leg, an antenna or a
tail as one stroke; a rendered view draws every crease, and a leg as the two sides of a tube.
Here the drawing's silhouette (everything the border cannot reach) is split by a morphological
opening into thick parts, drawn as their outline, and thin parts (narrower than `thin_fraction`
of the object's size), drawn as their centre line. sketch-cnn trains on these beside the plain
drawings so that its embedding spans both (BENCHMARKS.md, retrieval-beyond).
"""

from __future__ import annotations

import cv2
import numpy as np

from .sketch_norm import thinned

_3x3 = np.ones((3, 3), np.uint8)


def doodle_abstraction(drawing: np.ndarray, thin_fraction: float = 0.04) -> np.ndarray:
    """(H, W) uint8 drawing, dark strokes on white -> the same size, dark strokes on white.
    A drawing without strokes comes back unchanged."""
    if not 0 < thin_fraction < 0.5:
        raise ValueError(f"thin_fraction must be in (0, 0.5), got {thin_fraction}")
    strokes = (np.asarray(drawing) < 128).astype(np.uint8)
    if strokes.ndim != 2:
        raise ValueError(f"drawing must be a (H, W) grey image, got shape {strokes.shape}")
    if not strokes.any():
        return np.asarray(drawing).copy()
    silhouette = _filled(strokes)
    ys, xs = np.nonzero(silhouette)
    size = max(ys.max() - ys.min(), xs.max() - xs.min()) + 1
    r = max(2, int(round(thin_fraction * size)))
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    thick = cv2.morphologyEx(silhouette, cv2.MORPH_OPEN, disk)
    thin = silhouette & (1 - cv2.dilate(thick, _3x3))
    lines = (thick - cv2.erode(thick, _3x3)) > 0
    if thin.any():
        lines |= thinned(thin > 0)
    # A 2 px pen closes the one-pixel gap where a centre line leaves an outline.
    return np.where(cv2.dilate(lines.astype(np.uint8), np.ones((2, 2), np.uint8)) > 0, 0, 255).astype(np.uint8)


def _filled(strokes: np.ndarray) -> np.ndarray:
    """1 where the image border cannot be reached without crossing a stroke (strokes included)."""
    closed = cv2.copyMakeBorder(cv2.dilate(strokes, _3x3), 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0) * 255
    cv2.floodFill(closed, None, (0, 0), 128)
    return (closed != 128)[1:-1, 1:-1].astype(np.uint8)
