"""A simulated scan and a simulated user, for the demo, the tests and the benchmarks.

make_scan: the paper's input, a sparse noisy partial point cloud of a mesh in a random pose and
scale (in "user units"). doodle: a line drawing redrawn as a person would: wobbly, broken
strokes of uneven width.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from services.core.geometry import normalize_mesh


@dataclass(frozen=True)
class Scan:
    points: np.ndarray  # (N, 3) in the scan's own units
    model_to_scan: np.ndarray  # 4x4: the normalised true mesh -> scan coordinates (similarity)
    mesh: object  # the true mesh, normalised


def make_scan(mesh, n_points: int = 2000, noise: float = 0.01, cap_fraction: float = 0.2,
              seed: int = 0, max_rotation_deg: float = 180.0, scale_range=(0.5, 50.0)) -> Scan:
    """Sample the (normalised) mesh, cut away a random cap, add Gaussian noise (unit-sphere units),
    then move it by a random rotation, scale and translation. Reproducible from `seed`."""
    rng = np.random.default_rng(seed)
    unit, _ = normalize_mesh(mesh)
    # Oversample so that n_points remain after the cap is cut.
    want = int(np.ceil(n_points / max(1e-6, 1 - cap_fraction))) + 16
    pts, _ = _sample(unit, want, rng)
    if cap_fraction > 0:
        u = _random_unit(rng)
        height = pts @ u
        pts = pts[height <= np.quantile(height, 1 - cap_fraction)]
    pts = pts[rng.permutation(len(pts))[:n_points]]
    pts = pts + rng.normal(0, noise, pts.shape)
    angle = np.radians(rng.uniform(0, max_rotation_deg))
    rot = Rotation.from_rotvec(_random_unit(rng) * angle).as_matrix()
    scale = float(np.exp(rng.uniform(*np.log(scale_range))))
    shift = rng.uniform(-2, 2, 3) * scale
    m = np.eye(4)
    m[:3, :3] = rot * scale
    m[:3, 3] = shift
    return Scan(points=pts @ m[:3, :3].T + m[:3, 3], model_to_scan=m, mesh=unit)


def _sample(mesh, n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    from services.align.sampling import sample_surface

    return sample_surface(mesh, n, seed=int(rng.integers(2**31)))


def _random_unit(rng) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def doodle(drawing: np.ndarray, seed: int = 0, wobble_px: float = 3.0, breaks: int = 10, break_px: int = 5,
           width_jitter: bool = True) -> np.ndarray:
    """A line drawing (dark on light, uint8) redrawn by hand: a smooth random warp makes the
    strokes wobble, small gaps break them, and their width varies."""
    rng = np.random.default_rng(seed)
    h, w = drawing.shape[:2]
    gray = drawing if drawing.ndim == 2 else cv2.cvtColor(drawing, cv2.COLOR_RGB2GRAY)
    grid_y, grid_x = np.mgrid[0:h, 0:w].astype(np.float32)
    # A coarse random field, upsampled smoothly: neighbouring stroke points move together.
    fields = [cv2.resize(rng.normal(0, 1, (6, 6)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
              for _ in range(2)]
    out = cv2.remap(gray, grid_x + fields[0] * wobble_px, grid_y + fields[1] * wobble_px,
                    interpolation=cv2.INTER_LINEAR, borderValue=255)
    ink = np.argwhere(out < 128)
    if len(ink) and breaks:
        for y, x in ink[rng.choice(len(ink), size=min(breaks, len(ink)), replace=False)]:
            cv2.circle(out, (int(x), int(y)), break_px, 255, -1)
    if width_jitter:
        kernel = np.ones((2, 2), np.uint8)
        thick = cv2.erode(out, kernel)  # dark strokes grow where the pen pressed harder
        pressure = cv2.resize(rng.uniform(0, 1, (4, 4)).astype(np.float32), (w, h)) > 0.6
        out = np.where(pressure, thick, out)
    return out
