"""Hit thumbnails that show their model: cropped to it, outlined, in the full gray range.

A hit's view camera is the index's, which frames the unit sphere: a thin or elongated model seen
along its length fills a small part of it, and the renderer's Lambert gray on white (kept light so
that contour extraction finds the model) looks pale at thumbnail size. So a thumbnail is the view
rendered at OVERSAMPLE times its side, cropped to the model's bounding box plus MARGIN (square:
the model's aspect is kept, the shorter side padded with white), the model's gray levels
stretched to [DARKEST, LIGHTEST], the view's contour lines drawn dark over it, and resized to the
thumbnail's side with an area filter.

The index build makes the thumbnail of every database view from the render it draws anyway (the
view's camera at SIDE * OVERSAMPLE pixels, the database drawings' size), so a hit at a database
view needs no render at query time; a hit at a view refinement drew, or a model added later, is rendered then.
"""

from __future__ import annotations

import cv2
import numpy as np

from cloudsketch.v1 import common_pb2, render_pb2
from services.core import formats
from services.core.image_box import bounding_box

SIDE = 128  # the thumbnails' side the index build stores (a session with another side renders them)
OVERSAMPLE = 2
RENDER_SIDE = SIDE * OVERSAMPLE  # the renders the stored thumbnails are framed from
MARGIN = 0.05  # each side, as a fraction of the model's longer extent
MODEL_BELOW = 250  # gray levels below this are the model (the renderer's background is 255, its model <= 215)
DARKEST, LIGHTEST = 40, 215
LINE_GRAY = 25


def _gray(image: np.ndarray) -> np.ndarray:
    return image[..., 0] if image.ndim == 3 else image


def framed(shaded: np.ndarray, lines: np.ndarray, size: int) -> np.ndarray:
    """A (size, size) uint8 thumbnail from one view's shaded image and line drawing (same shape)."""
    gray, ink = _gray(shaded), _gray(lines) < 128
    model = gray < MODEL_BELOW
    box = bounding_box(model | ink) if model.any() else None
    if box is None:  # nothing in view: the render as it is
        return cv2.resize(gray.astype(np.uint8), (size, size), interpolation=cv2.INTER_AREA)
    (y0, y1), (x0, x1) = (box[0].start, box[0].stop), (box[1].start, box[1].stop)
    side = int(np.ceil(max(y1 - y0, x1 - x0) * (1 + 2 * MARGIN)))
    top, left = (y0 + y1 - side) // 2, (x0 + x1 - side) // 2
    # Only the square around the model is worked on; where it reaches past the render's edge, white.
    (r0, r1), (c0, c1) = (max(top, 0), min(top + side, gray.shape[0])), (max(left, 0), min(left + side, gray.shape[1]))
    gray, model, ink = gray[r0:r1, c0:c1].astype(np.float32), model[r0:r1, c0:c1], ink[r0:r1, c0:c1]
    values = gray[model]
    lo, hi = np.percentile(values, [2, 98])
    stretched = DARKEST + (np.clip(values, lo, hi) - lo) / max(hi - lo, 1.0) * (LIGHTEST - DARKEST)
    crop = np.full((side, side), 255.0, dtype=np.float32)
    inside = crop[r0 - top : r1 - top, c0 - left : c1 - left]
    inside[model] = stretched
    inside[ink] = np.minimum(inside[ink], LINE_GRAY)
    small = cv2.resize(crop, (size, size), interpolation=cv2.INTER_AREA)
    return np.clip(np.rint(small), 0, 255).astype(np.uint8)


def png(shaded: np.ndarray, lines: np.ndarray, size: int = SIDE) -> bytes:
    """framed() as PNG bytes."""
    return formats.encode_png(framed(shaded, lines, size))


def as_image(data: bytes, size: int) -> common_pb2.Image:
    return common_pb2.Image(data=data, format="png", width=size, height=size)


def image(view: render_pb2.RenderedView, size: int) -> common_pb2.Image:
    """A RenderedView (shaded and line drawing) as a hit's thumbnail PNG."""
    shaded, lines = formats.load_image(view.shaded.data), formats.load_image(view.line_drawing.data)
    return as_image(png(shaded, lines, size), size)
