"""Line drawings from a RenderResult: occluding contours and creases, black on white.

Lines are found between neighbouring pixels (4-neighbourhood, vectorised over slices):
- silhouette: one pixel of the pair is background (depth 0), the other is not;
- occluding contour inside the silhouette: a depth jump that is large against the depth range of
  the view and also against the surface's own slope on either side (so a plane seen at a grazing
  angle, whose depth changes fast but evenly, draws no line);
- crease: the angle between the pixels' normals exceeds the crease angle. The renderer's MSAA
  may blend the pixel that straddles a crease, halving the angle each side, so pixels two apart
  are compared too.
With line_width >= 2 both pixels of a pair are drawn, so a line is centred on the edge.
"""

from __future__ import annotations

import cv2
import numpy as np

from services.core.image_box import bounding_box

from .renderer import RenderResult

MODES = ("contours+creases", "silhouette")
_SLOPE_FACTOR = 2.0  # a depth jump must exceed this multiple of the neighbouring slope


def _axis_pairs(a: np.ndarray, axis: int):
    """(first, second) views of all neighbouring pairs along the array's `axis` (an (H, W) image's
    0: vertical, 1: horizontal; a planar (C, H, W) array's 1 and 2)."""
    if axis == 0:
        return a[:-1], a[1:]
    if axis == 1:
        return a[:, :-1], a[:, 1:]
    return a[:, :, :-1], a[:, :, 1:]


class _Marks:
    """Accumulates line pixels from pair masks; draws one side or both depending on the width."""

    def __init__(self, shape, both_sides: bool):
        self.lines = np.zeros(shape, dtype=bool)
        self.both = both_sides

    def pairs(self, axis: int, cond: np.ndarray, first_is_near: np.ndarray | bool = True) -> None:
        first, second = _axis_pairs(self.lines, axis)
        if self.both:
            first |= cond
            second |= cond
        else:
            first |= cond & first_is_near
            second |= cond & ~np.asarray(first_is_near)

    def middles(self, axis: int, cond: np.ndarray) -> None:
        """Marks the pixel between each pair two apart."""
        if axis == 0:
            self.lines[1:-1] |= cond
        else:
            self.lines[:, 1:-1] |= cond


def _silhouette(marks: _Marks, fg: np.ndarray) -> None:
    for axis in (0, 1):
        a, b = _axis_pairs(fg, axis)
        marks.pairs(axis, a != b, first_is_near=a)


def _shift(g: np.ndarray, axis: int, step: int) -> np.ndarray:
    """g moved by `step` along axis, padded with +inf (a missing neighbour never vetoes)."""
    out = np.full_like(g, np.inf)
    n = g.shape[axis]
    src = [slice(None)] * 2
    dst = [slice(None)] * 2
    src[axis] = slice(max(0, -step), n - max(0, step))
    dst[axis] = slice(max(0, step), n - max(0, -step))
    out[tuple(dst)] = g[tuple(src)]
    return out


def _depth_jumps(marks: _Marks, depth: np.ndarray, fg: np.ndarray, rel_threshold: float) -> None:
    if not fg.any():
        return
    d = depth.astype(np.float64)
    extent = max(float(d[fg].max() - d[fg].min()), 1e-3)
    tau = rel_threshold * extent
    for axis in (0, 1):
        da, db = _axis_pairs(d, axis)
        fa, fb = _axis_pairs(fg, axis)
        g = np.where(fa & fb, np.abs(db - da), np.inf)
        slope = np.minimum(_shift(g, axis, 1), _shift(g, axis, -1))
        jump = np.isfinite(g) & (g > tau) & (g > _SLOPE_FACTOR * slope)
        marks.pairs(axis, jump, first_is_near=da < db)


def _triples(a: np.ndarray, axis: int):
    """(before, middle, after) views of all runs of three pixels along the array's `axis` (as in
    _axis_pairs)."""
    if axis == 0:
        return a[:-2], a[1:-1], a[2:]
    if axis == 1:
        return a[:, :-2], a[:, 1:-1], a[:, 2:]
    return a[:, :, :-2], a[:, :, 1:-1], a[:, :, 2:]


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-pixel dot products of planar (3, ...) normals."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _creases(marks: _Marks, normals: np.ndarray, fg: np.ndarray, angle_deg: float) -> None:
    cos_max = np.cos(np.radians(angle_deg))
    # Planar (3, H, W): the products run over contiguous rows (3x faster than einsum over the
    # interleaved last axis, and the same sums in the same order).
    n = np.ascontiguousarray(np.moveaxis(normals.astype(np.float32), -1, 0))
    for axis in (0, 1):
        na, nb = _axis_pairs(n, axis + 1)
        fa, fb = _axis_pairs(fg, axis)
        marks.pairs(axis, fa & fb & (_dot(na, nb) < cos_max))
        # Pixels two apart, across a middle pixel that MSAA may have blended.
        n0, _, n2 = _triples(n, axis + 1)
        f0, f1, f2 = _triples(fg, axis)
        marks.middles(axis, f0 & f1 & f2 & (_dot(n0, n2) < cos_max))


def _drop_specks(lines: np.ndarray, min_length: int) -> np.ndarray:
    """Removes 8-connected components whose bounding box is under min_length px on both sides."""
    if min_length <= 1 or not lines.any():
        return lines
    _, labels, stats, _ = cv2.connectedComponentsWithStats(lines.astype(np.uint8), connectivity=8)
    keep = np.maximum(stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT]) >= min_length
    keep[0] = False  # label 0 is the background
    return keep[labels]


def line_drawing(
    result: RenderResult,
    mode: str = "contours+creases",
    crease_angle_deg: float = 40.0,
    line_width: int = 2,
    depth_threshold: float = 0.02,
    min_length: int = 6,
) -> np.ndarray:
    """Black (0) lines on white (255), uint8 HxW.

    depth_threshold: the smallest depth jump drawn, as a fraction of the view's foreground depth range.
    min_length: interior lines (creases, inner contours) spanning fewer pixels are dropped: on
    coarse or noisy meshes single facets make specks that are not part of the shape's drawing.
    """
    if mode not in MODES:
        raise ValueError(f"line drawing mode must be one of {', '.join(MODES)}, got {mode!r}")
    if line_width < 1:
        raise ValueError(f"line_width must be >= 1 px, got {line_width}")
    fg = result.depth > 0
    out = np.full(fg.shape, 255, dtype=np.uint8)
    # Every test is between pixels a step or two apart, so the lines of the model's box, with a
    # border wider than a line, are the whole image's (the rest is background, where none is drawn).
    box = bounding_box(fg, line_width + 3)
    if box is None:
        return out
    depth, normals, fg = result.depth[box], result.normals[box], fg[box]
    both = line_width >= 2
    outline = _Marks(fg.shape, both)
    _silhouette(outline, fg)
    lines = outline.lines
    if mode == "contours+creases":
        inner = _Marks(fg.shape, both)
        _depth_jumps(inner, depth, fg, depth_threshold)
        _creases(inner, normals, fg, crease_angle_deg)
        lines = lines | _drop_specks(inner.lines, min_length)
    lines = lines.astype(np.uint8)
    if line_width > 2:  # the two-pixel line grows by line_width - 2
        k = line_width - 1
        lines = cv2.dilate(lines, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    out[box] = np.where(lines > 0, 0, 255)
    return out


def draw(renderer, mesh, camera, pose=None, mode: str = "contours+creases", **kwargs) -> np.ndarray:
    """Render `mesh` and return its line drawing (see line_drawing for the keyword arguments)."""
    return line_drawing(renderer.render(mesh, camera, pose), mode=mode, **kwargs)
