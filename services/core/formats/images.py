"""Image decoding through Pillow, shared by the PNG and JPEG loaders.

Pillow opens an image lazily: its format plugin parses the header (size, mode) and decodes no
pixel until load(). The pixel limit is checked from that size, before anything is allocated.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image, ImageFile, ImageOps

from services.core.limits import InvalidInput, LimitExceeded, Limits, check

from .registry import Loader, describe


def pillow_loader(plugin: type[ImageFile.ImageFile], header: str) -> Loader[np.ndarray]:
    """A loader for one Pillow format plugin; `header` names what holds the size (for errors)."""
    fmt = plugin.format

    def load(data: bytes, name: str, limits: Limits) -> np.ndarray:
        im = _open(plugin, data, name, header)
        width, height = im.size
        if width == 0 or height == 0:
            raise InvalidInput(name, f"{fmt} header gives an empty image ({width}x{height})")
        check(f"{name} pixels", width * height, limits.max_image_pixels, f"{width}x{height}, max_image_pixels")
        if Image.MAX_IMAGE_PIXELS is not None:  # Pillow's own cap still holds when the limit is above it
            check(f"{name} pixels", width * height, 2 * Image.MAX_IMAGE_PIXELS, "Pillow's decompression-bomb cap")
        return _decode(im, name, fmt)

    return load


def _open(plugin: type[ImageFile.ImageFile], data: bytes, name: str, header: str) -> ImageFile.ImageFile:
    """The plugin's lazy open, as Image.open runs it once it has picked the format; Image.open
    would also refuse a size past Pillow's cap before the configured limit could name it."""
    try:
        return plugin(io.BytesIO(data))
    except Exception as exc:  # SyntaxError, OSError, struct.error, ... from a cut or garbled header
        raise InvalidInput(name, f"corrupt or truncated {plugin.format} (no {header} Pillow can read)") from exc


def _decode(im: ImageFile.ImageFile, name: str, fmt: str | None) -> np.ndarray:
    try:
        with im:
            im.load()
            return _to_array(_upright(im))
    except (LimitExceeded, InvalidInput):
        raise
    except Exception as exc:  # Pillow raises OSError, SyntaxError, ValueError, struct.error...
        raise InvalidInput(name, f"corrupt or truncated {fmt} image ({describe(exc)})") from exc


def _upright(im: Image.Image) -> Image.Image:
    """Apply EXIF orientation: phone photos of sketches are often stored sideways."""
    if im.getexif().get(0x0112, 1) in (1, None):
        return im
    return ImageOps.exif_transpose(im)


def _to_array(im: Image.Image) -> np.ndarray:
    if im.mode.startswith("I"):  # 16/32-bit gray: keep the high byte of the 16-bit range
        return (np.clip(np.asarray(im, dtype=np.int64), 0, 65535) >> 8).astype(np.uint8)
    if im.mode in ("LA", "PA") or (im.mode == "P" and "transparency" in im.info):
        im = im.convert("RGBA")
    elif im.mode == "1":
        im = im.convert("L")
    elif im.mode not in ("L", "RGB", "RGBA"):
        im = im.convert("RGB")  # P, CMYK, YCbCr, LAB
    return np.array(im, dtype=np.uint8)
