"""View sets: the directions from which every database model is rendered.

A view set is a (N, 3) array of unit vectors from the model's centre towards the camera;
Camera.from_direction turns one into a camera.
"""
from __future__ import annotations

import numpy as np

from .camera import Camera


def opensse_102() -> np.ndarray:
    """OpenSSE's set: 20 azimuths at 18 degree steps x elevations 0, +-30, +-60, and the poles."""
    az = np.radians(np.arange(20) * 18.0)
    dirs = []
    for el_deg in (0.0, 30.0, -30.0, 60.0, -60.0):
        el = np.radians(el_deg)
        dirs.append(np.stack([np.cos(el) * np.sin(az), np.full_like(az, np.sin(el)),
                              np.cos(el) * np.cos(az)], axis=1))
    dirs.append(np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]]))
    return np.concatenate(dirs)


def fibonacci(n: int) -> np.ndarray:
    """n near-uniform directions on the sphere (golden-angle spiral)."""
    if n < 1:
        raise ValueError(f"fibonacci view set needs n >= 1, got {n}")
    i = np.arange(n) + 0.5
    y = 1 - 2 * i / n
    r = np.sqrt(1 - y * y)
    phi = np.pi * (3 - np.sqrt(5)) * i
    return np.stack([r * np.sin(phi), y, r * np.cos(phi)], axis=1)


def view_set(name: str) -> np.ndarray:
    """'opensse-102' or 'fibonacci-N' (any N)."""
    if name == "opensse-102":
        return opensse_102()
    if name.startswith("fibonacci-"):
        try:
            n = int(name.split("-", 1)[1])
        except ValueError:
            raise ValueError(f"view set {name!r}: expected fibonacci-<count>") from None
        return fibonacci(n)
    raise ValueError(f"unknown view set {name!r}; known: opensse-102, fibonacci-<count>")


def cameras_for(directions: np.ndarray, **camera_kw) -> list[Camera]:
    return [Camera.from_direction(d, **camera_kw) for d in np.asarray(directions)]
