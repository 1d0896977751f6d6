"""ICP's initial pose from a retrieval hit, and a best-of-several-starts wrapper.

A hit says: the model seen by the database camera at view direction d_m looks like the sketch the
user drew with camera C over the cloud. Both worlds are normalised (centred), so only a rotation
is implied. Points seen in camera coordinates must agree: C_rot @ (R @ p) = D_rot @ p for every
model point p, hence R = C_rot^T @ D_rot, with D_rot and C_rot the world-to-camera rotations.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from services.core.camera import Camera

from .aligner import Aligner, AlignParams, AlignResult

DATABASE_UP = (0.0, 1.0, 0.0)  # the database cameras' up (Camera's default; look_at swaps it at poles)


def database_camera(view_direction, model_up=None) -> Camera:
    """The camera that rendered a model's contour view from view_direction (model centre -> camera)."""
    up = DATABASE_UP if model_up is None else tuple(float(x) for x in np.asarray(model_up).ravel())
    return Camera.from_direction(np.asarray(view_direction, dtype=np.float64).ravel(), up=up)


def initial_pose_from_views(matched_view_direction, sketch_camera: Camera, model_up=None) -> np.ndarray:
    """4x4 rotation moving the model so that the sketch camera sees what the database camera saw.

    model_up: the up vector the database views were rendered with, when not +Y.
    """
    d_rot = database_camera(matched_view_direction, model_up).view_matrix()[:3, :3]
    c_rot = _rotation_part(sketch_camera.view_matrix(), "sketch_camera")
    pose = np.eye(4)
    pose[:3, :3] = c_rot.T @ d_rot
    return pose


def initial_pose_candidates(
    view_directions,
    sketch_camera: Camera,
    roll_deg: Sequence[float] = (0.0,),
    flip: bool = False,
    model_up=None,
    yaw_deg: Sequence[float] = (0.0,),
) -> list[np.ndarray]:
    """Initial poses for align_best_of: each matched view (e.g. the top few hits' views), each
    turned about the sketch camera's view axis by roll_deg, then about the camera's up axis by each
    of yaw_deg; flip is yaw_deg (0, 180) (a silhouette cannot tell front from back on a symmetric
    object; nor, on a sparse sketch of a chair or a table, front from side: (0, 90, 180, 270))."""
    dirs = np.asarray(view_directions, dtype=np.float64).reshape(-1, 3)
    if len(dirs) == 0:
        raise ValueError("candidate_poses needs at least one view direction")
    c_rot = _rotation_part(sketch_camera.view_matrix(), "sketch_camera")
    view_axis, up_axis = c_rot[2], c_rot[1]  # camera +Z and +Y in world (cloud) coordinates
    rolls = [Rotation.from_rotvec(np.radians(a) * view_axis).as_matrix() for a in roll_deg]
    yaws = sorted({float(y) % 360.0 for y in yaw_deg} | ({0.0, 180.0} if flip else set()))
    turns = [Rotation.from_rotvec(np.radians(y) * up_axis).as_matrix() @ t for y in yaws for t in rolls]
    out = []
    for d in dirs:
        base = initial_pose_from_views(d, sketch_camera, model_up)
        for t in turns:
            pose = np.eye(4)
            pose[:3, :3] = t @ base[:3, :3]
            out.append(pose)
    return out


def align_best_of(
    aligner: Aligner,
    model_points: np.ndarray,
    cloud: np.ndarray,
    candidate_poses: Sequence[np.ndarray],
    params: AlignParams,
    fitness_tolerance: float = 0.01,
) -> tuple[AlignResult, int]:
    """ICP from every candidate start; the result with the best fitness, then the lowest RMSE.

    Fitness within fitness_tolerance of the best counts as a tie (a single noisy control point
    should not beat a clearly tighter fit); 0 makes the ordering strictly lexicographic.
    Returns the chosen result and the index of the candidate it started from.
    """
    if len(candidate_poses) == 0:
        raise ValueError("align_best_of needs at least one candidate pose")
    results = []
    for pose in candidate_poses:
        if params.checkpoint is not None:  # an aligner may not call it itself
            params.checkpoint()
        results.append(aligner.align(model_points, cloud, pose, params))
    best_fitness = max(r.fitness for r in results)
    near = [i for i, r in enumerate(results) if r.fitness >= best_fitness - fitness_tolerance]
    best = min(near, key=lambda i: (results[i].inlier_rmse, -results[i].fitness))
    return results[best], best


def _rotation_part(view: np.ndarray, name: str) -> np.ndarray:
    rot = np.asarray(view, dtype=np.float64)[:3, :3]
    if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-6) or np.linalg.det(rot) <= 0:
        raise ValueError(f"{name}: view matrix's 3x3 part is not a rotation")
    return rot
