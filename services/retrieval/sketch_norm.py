"""Sketch normalisation: any drawing -> a square uint8 image, dark strokes on white.

Queries (user sketches, doodles) and database drawings (rendered contour views) go through the
same function, so what matters is that both land on the same canvas: strokes cropped to their
bounding box, a margin, the longer side scaled to `size`, centred. With `thin=True` strokes are
reduced to their skeleton and redrawn at `stroke_width`, so a thick marker and a thin pen give
the same image.
"""

from __future__ import annotations

import cv2
import numpy as np

from services.core.image_box import bounding_box

# Below this grey-level spread an image is treated as blank (JPEG noise, paper texture).
MIN_CONTRAST = 24.0


def normalize_sketch(
    image: np.ndarray,
    size: int = 256,
    margin: float = 0.05,
    thin: bool = True,
    stroke_width: int = 3,
    threshold: float | None = None,
) -> np.ndarray:
    """(size, size) uint8, strokes 0 on 255.

    image: (H, W) grey, (H, W, 3) RGB or (H, W, 4) RGBA (transparent = background), any dtype;
    strokes may be dark on light or light on dark (the minority class is taken as strokes).
    margin: blank border on each side, as a fraction of `size`.
    threshold: a fixed grey level (0-255) instead of Otsu's.
    """
    _check_params(size, margin, stroke_width)
    mask = stroke_mask(image, threshold)
    crop = _crop(mask)
    if crop is None:
        raise ValueError("sketch has no strokes")
    content = size - 2 * int(round(margin * size))
    if thin:
        canvas = _thin_canvas(crop, size, content, stroke_width)
    else:
        canvas = _place(crop.astype(np.float32), size, content)
    return (255.0 - 255.0 * np.clip(canvas, 0.0, 1.0)).round().astype(np.uint8)


def stroke_mask(image: np.ndarray, threshold: float | None = None) -> np.ndarray:
    """Boolean (H, W) mask, True on strokes."""
    gray = to_gray(image)
    if float(gray.max()) - float(gray.min()) < MIN_CONTRAST:
        return np.zeros(gray.shape, dtype=bool)
    g8 = np.clip(gray, 0, 255).astype(np.uint8)
    if threshold is None:
        t, _ = cv2.threshold(g8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    else:
        t = float(threshold)
    dark = g8 <= t
    # Strokes cover less of the page than the background, whichever polarity the tool used.
    return ~dark if dark.mean() > 0.5 else dark


def to_gray(image: np.ndarray) -> np.ndarray:
    """float32 (H, W) in [0, 255]; RGBA is composited over white."""
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (3, 4)):
        raise ValueError(f"sketch must be (H, W), (H, W, 3) or (H, W, 4), got shape {img.shape}")
    if img.shape[0] < 2 or img.shape[1] < 2:
        raise ValueError(f"sketch is too small: {img.shape[1]}x{img.shape[0]} pixels")
    img = _to_unit_range(img) * 255.0
    if img.ndim == 2:
        return img
    rgb = cv2.cvtColor(np.ascontiguousarray(img[:, :, :3]), cv2.COLOR_RGB2GRAY)
    if img.shape[2] == 3:
        return rgb
    alpha = img[:, :, 3] / 255.0
    gray = rgb * alpha + 255.0 * (1.0 - alpha)
    # Light strokes on a transparent page vanish over white: then the alpha itself is the drawing.
    if np.ptp(gray) < MIN_CONTRAST <= np.ptp(img[:, :, 3]):
        gray = 255.0 - img[:, :, 3]
    return gray.astype(np.float32)


def _to_unit_range(img: np.ndarray) -> np.ndarray:
    if img.dtype == bool:
        return img.astype(np.float32)
    if np.issubdtype(img.dtype, np.integer):
        top = 65535.0 if img.dtype.itemsize > 1 and img.max() > 255 else 255.0
        return img.astype(np.float32) / top
    out = img.astype(np.float32)
    if not np.isfinite(out).all():
        raise ValueError("sketch contains NaN or infinite pixel values")
    return out if out.max() <= 1.0 else out / 255.0


def _check_params(size: int, margin: float, stroke_width: int) -> None:
    if size < 16:
        raise ValueError(f"normalised sketch size must be >= 16, got {size}")
    if not 0 <= margin < 0.4:
        raise ValueError(f"sketch margin must be in [0, 0.4), got {margin}")
    if stroke_width < 1:
        raise ValueError(f"stroke_width must be >= 1, got {stroke_width}")


def _crop(mask: np.ndarray) -> np.ndarray | None:
    box = bounding_box(mask)
    return None if box is None else mask[box]


def _place(crop: np.ndarray, size: int, content: int) -> np.ndarray:
    """Scale a float coverage crop so its longer side is `content`, centred on a size^2 canvas."""
    h, w = crop.shape
    s = content / max(h, w)
    nw, nh = max(1, int(round(w * s))), max(1, int(round(h * s)))
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
    scaled = cv2.resize(crop, (nw, nh), interpolation=interp)
    canvas = np.zeros((size, size), dtype=np.float32)
    y0, x0 = (size - nh) // 2, (size - nw) // 2
    canvas[y0 : y0 + nh, x0 : x0 + nw] = scaled
    return canvas


def _place_nearest(mask: np.ndarray, size: int) -> np.ndarray:
    """A mask that already fits, centred unscaled on a size^2 canvas (uint8)."""
    h, w = (min(n, size) for n in mask.shape)
    canvas = np.zeros((size, size), dtype=np.uint8)
    y0, x0 = (size - h) // 2, (size - w) // 2
    canvas[y0 : y0 + h, x0 : x0 + w] = mask[:h, :w]
    return canvas


def _skeleton(coverage: np.ndarray, level: float) -> np.ndarray:
    return thinned(coverage > level, cv2.ximgproc.THINNING_GUOHALL)


def thinned(mask: np.ndarray, kind: int = cv2.ximgproc.THINNING_ZHANGSUEN) -> np.ndarray:
    """OpenCV's thinning of a boolean mask, run on the strokes' box and a 1-pixel border only: the
    same skeleton (thinning looks at 3x3 neighbourhoods of stroke pixels), in a fraction of the time."""
    out = np.zeros(mask.shape, dtype=bool)
    box = bounding_box(mask, 1)
    if box is not None:
        out[box] = cv2.ximgproc.thinning(mask[box].astype(np.uint8) * 255, thinningType=kind) > 0
    return out


def _thin_canvas(crop: np.ndarray, size: int, content: int, stroke_width: int) -> np.ndarray:
    # Pass 1 skeletonises at roughly the final scale; pass 2 re-crops to the skeleton, whose
    # box (unlike the stroke box) does not grow with the pen width, and re-thins after scaling.
    downscaled = content < max(crop.shape)
    first = _place(crop.astype(np.float32), size, content)
    # Any coverage counts when shrinking (thin lines fade), half coverage when enlarging.
    skel = _crop(_skeleton(first, 0.0 if downscaled else 0.5))
    if skel is None:  # thinning keeps at least a pixel of a blob; kept for safety
        skel = _crop(first > 0)
    if max(skel.shape) >= content - 2:  # thin pen: the boxes agree, so only re-centre
        line = _place_nearest(skel, size)
    else:
        line = _skeleton(_place(skel.astype(np.float32), size, content), 0.0).astype(np.uint8)
    if stroke_width > 1:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (stroke_width, stroke_width))
        line = cv2.dilate(line, kernel)
    return line.astype(np.float32)
