"""PNG images: loaded through Pillow (the IHDR size checked before decoding); encode_png writes them."""

from __future__ import annotations

import io

import numpy as np
from PIL import Image, PngImagePlugin

from services.core.limits import InvalidInput

from .images import pillow_loader
from .registry import IMAGE, register


def encode_png(array: np.ndarray) -> bytes:
    """uint8 or bool (H,W), (H,W,1), (H,W,3) or (H,W,4) -> PNG bytes."""
    arr = np.asarray(array)
    if arr.dtype == np.bool_:
        arr = arr.astype(np.uint8) * 255
    if arr.dtype != np.uint8:
        raise InvalidInput("encode_png", f"image dtype must be uint8 or bool, got {arr.dtype}")
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[..., 0]
    if not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] in (3, 4))) or arr.size == 0:
        raise InvalidInput("encode_png", f"image shape must be (H,W), (H,W,3) or (H,W,4), got {arr.shape}")
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(arr)).save(buf, format="PNG")
    return buf.getvalue()


_load_png = pillow_loader(PngImagePlugin.PngImageFile, "IHDR header")
register(IMAGE, "png", _load_png, exporter=encode_png, magic=(b"\x89PNG\r\n\x1a\n",))
