"""Which EGL device renders: a GPU when the machine has one, Mesa's software device otherwise.

pyrender renders on EGL device $EGL_DEVICE_ID (default 0), in the order eglQueryDevicesEXT lists
them, and that order depends on the vendors' drivers installed: on a machine with an NVIDIA card and
Mesa, device 0 may be Mesa's software rasteriser (llvmpipe, which says so by the extension
EGL_MESA_device_software). So unless EGL_DEVICE_ID is set, the render service picks the first
device that is not software; the GL_RENDERER string it logs at start shows which one draws.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence

log = logging.getLogger("cloudsketch.render")

EGL_EXTENSIONS = 0x3055  # eglQueryDeviceStringEXT's name for a device's extension list
SOFTWARE = "EGL_MESA_device_software"


def first_hardware(extensions: Sequence[str]) -> int:
    """The index of the first device whose extension list is not a software device's, else 0."""
    for i, ext in enumerate(extensions):
        if SOFTWARE not in ext.split():
            return i
    return 0


def device_extensions() -> list[str]:
    """Each EGL device's extension string, in pyrender's order (EGL must be the GL platform)."""
    from pyrender.platforms import egl

    return [
        (egl._eglQueryDeviceStringEXT(d._display, EGL_EXTENSIONS) or b"").decode("ascii", "replace")
        for d in egl.query_devices()
    ]


def choose_egl_device() -> None:
    """Set EGL_DEVICE_ID to the first GPU's device, unless someone set it (then theirs is used)."""
    if "EGL_DEVICE_ID" in os.environ:
        return
    try:
        extensions = device_extensions()
    except RuntimeError as exc:  # no device query extension: pyrender's default display
        log.info("EGL devices cannot be listed (%s): the default display renders", exc)
        return
    os.environ["EGL_DEVICE_ID"] = str(first_hardware(extensions))
