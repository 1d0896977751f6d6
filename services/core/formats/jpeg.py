"""JPEG images: loaded through Pillow, the frame header's size checked before decoding (no JPEG writer)."""

from __future__ import annotations

from PIL import JpegImagePlugin

from .images import pillow_loader
from .registry import IMAGE, register

_load_jpeg = pillow_loader(JpegImagePlugin.JpegImageFile, "frame header")
register(IMAGE, "jpeg", _load_jpeg, aliases=("jpg",), magic=(b"\xff\xd8\xff",))
