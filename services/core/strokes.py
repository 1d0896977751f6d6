"""Editable strokes <-> images: one rasteriser for every service and client."""
from __future__ import annotations

import cv2
import numpy as np

WHITE, BLACK = 255, 0


def strokes_to_image(polylines, width: int, height: int, line_width: int = 2) -> np.ndarray:
    """Rasterises strokes ((N, 2) pixel-coordinate arrays, open or closed) black on white."""
    if width <= 0 or height <= 0:
        raise ValueError(f"stroke image size must be positive, got {width}x{height}")
    if line_width < 1:
        raise ValueError(f"line_width must be >= 1 px, got {line_width}")
    canvas = np.full((height, width), WHITE, dtype=np.uint8)
    paths = []
    for i, p in enumerate(polylines):
        pts = np.asarray(p, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) == 0:
            raise ValueError(f"stroke {i} must be an (N, 2) array of pixel coordinates, got {pts.shape}")
        if not np.isfinite(pts).all():
            raise ValueError(f"stroke {i} has non-finite coordinates")
        paths.append(np.rint(pts).astype(np.int32).reshape(-1, 1, 2))
    if paths:
        # Same rasteriser and rounding as drawContours, so extracted strokes redraw identically.
        cv2.polylines(canvas, paths, isClosed=False, color=BLACK, thickness=line_width)
    return canvas
