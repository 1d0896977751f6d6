"""What a render's covered pixels mean, whichever renderer made them: unit normals in camera space
turned towards the eye, and their Lambert shading with lights fixed to the camera.

The shading is computed here in numpy, not by a GL shader: pyrender's PBR shader costs ~5x more per
view on a software GL, and the brightness range is exactly ours (the model stays well below the
contour threshold of 250 while the background is 255). Per-pixel maths works on planar (3, K)
arrays of the K covered pixels: BLAS-friendly 3xK products and contiguous rows.
"""

from __future__ import annotations

import numpy as np

from services.core.camera import Camera

SHADINGS = ("flat", "smooth")
SMOOTH_ANGLE_DEG = 40.0  # edges sharper than this stay sharp under smooth shading

_ONE_CORE_PRODUCT = 200_000  # multiply-adds: OpenBLAS's gemm runs on one thread below 262,144


def matmul_one_core(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b (float32, 2-D) in pieces that OpenBLAS computes on one thread. A larger product runs on
    every core, and the helper threads then spin for milliseconds after it: in a render service,
    which multiplies per view, that burnt a second core's worth of CPU for nothing."""
    (m, k), n = a.shape, b.shape[1]
    if m * n * k <= _ONE_CORE_PRODUCT:
        return a @ b
    out = np.empty((m, n), dtype=np.result_type(a, b))
    if m >= n:
        step = max(1, _ONE_CORE_PRODUCT // (n * k))
        for i in range(0, m, step):
            np.matmul(a[i : i + step], b, out=out[i : i + step])
    else:
        step = max(1, _ONE_CORE_PRODUCT // (m * k))
        for j in range(0, n, step):
            out[:, j : j + step] = a @ b[:, j : j + step]
    return out


# Lights in camera space (unit vectors towards the light) with their weights, plus ambient.
_LIGHTS = np.array([[-0.35, 0.45, 1.0], [0.6, -0.25, 0.5]], dtype=np.float32)
_LIGHTS /= np.linalg.norm(_LIGHTS, axis=1, keepdims=True)
_LIGHT_WEIGHTS = np.array([0.62, 0.18], dtype=np.float32)
_AMBIENT = 0.28
_ALBEDO = 215.0  # light gray; the brightest lit pixel stays <= 215 < 250
_BACKGROUND = 255.0


def camera_normals(raw: np.ndarray, matrix: np.ndarray, view_vec: np.ndarray) -> np.ndarray:
    """Object-space normals up to scale (3, K) -> unit camera-space normals (3, K) facing the eye
    (matrix: normal_matrix(camera, pose); view_vec: towards the eye, (3, 1) or (3, K))."""
    n = matmul_one_core(matrix, raw)
    norm = np.sqrt(np.einsum("ij,ij->j", n, n))
    # A face seen from behind (inconsistent winding, open sheets) still faces the viewer.
    facing = np.einsum("ij,ij->j", n, np.broadcast_to(view_vec, n.shape))
    scale = np.divide(
        np.where(facing < 0, -1.0, 1.0).astype(np.float32), norm, out=np.zeros_like(norm), where=norm > 1e-3
    )
    n *= scale
    return n


def normal_matrix(camera: Camera, pose: np.ndarray) -> np.ndarray:
    """Object-to-camera matrix for normals; the inverse transpose is right under non-uniform scale."""
    linear = camera.view_matrix()[:3, :3] @ pose[:3, :3]
    return np.linalg.inv(linear).T.astype(np.float32)


def shade(normals: np.ndarray, coverage: np.ndarray) -> np.ndarray:
    """Lambert lighting of planar camera-space normals (3, K), on white by coverage -> (K,) gray."""
    lam = _AMBIENT + _LIGHT_WEIGHTS @ np.maximum(matmul_one_core(_LIGHTS, normals), 0.0)
    gray = np.minimum(_ALBEDO * lam, _ALBEDO)
    return gray * coverage + _BACKGROUND * (1.0 - coverage)


def check_pose(pose) -> np.ndarray:
    """The 4x4 pose (identity for None), refused when it is not finite or not invertible."""
    m = np.eye(4) if pose is None else np.asarray(pose, dtype=np.float64)
    if m.shape != (4, 4) or not np.isfinite(m).all():
        raise ValueError(f"pose must be a finite 4x4 matrix, got shape {m.shape}")
    if abs(np.linalg.det(m[:3, :3])) < 1e-12:
        raise ValueError("pose must be invertible (its 3x3 part is singular)")
    return m
