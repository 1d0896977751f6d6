"""ICP's initial pose from a retrieval hit's matched view, and best-of-several-starts."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from services.align.aligner import Aligner, AlignParams, AlignResult
from services.align.config import AlignConfig
from services.align.initial_pose import (
    align_best_of,
    database_camera,
    initial_pose_candidates,
    initial_pose_from_views,
)
from services.align.open3d_icp import Open3dIcp
from services.align.sampling import sample_surface
from services.core.camera import Camera
from services.core.views import opensse_102

# Ordinary views, both poles (where look_at swaps the up vector) and one just off a pole.
VIEWS = [opensse_102()[i] for i in (0, 7, 25, 63, 100, 101)] + [np.array([0.01, 0.999, 0.0])]


def rotated_camera(camera: Camera, r0: np.ndarray) -> Camera:
    """The camera moved rigidly with the world by r0 (camera-to-world pose left-multiplied)."""
    pose = np.eye(4)
    pose[:3, :3] = r0
    return Camera.from_matrix(np.linalg.inv(pose @ camera.pose()))


def rotation_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(Rotation.from_matrix(a[:3, :3] @ b[:3, :3].T).magnitude()))


@pytest.mark.parametrize("view", VIEWS)
@pytest.mark.parametrize("seed", range(3))
def test_recovers_a_known_rotation(view, seed):
    """The model is rotated by r0 to make the cloud; the user sketched with the database camera
    moved by r0; the initial pose must be r0."""
    r0 = Rotation.random(random_state=seed).as_matrix()
    sketch = rotated_camera(database_camera(view), r0)
    pose = initial_pose_from_views(view, sketch)
    assert np.allclose(pose[:3, :3], r0, atol=1e-9)
    assert np.allclose(pose[:3, 3], 0) and np.allclose(pose[3], [0, 0, 0, 1])


def test_the_sketch_camera_sees_what_the_database_camera_saw():
    """Defining property: the posed model projects through the sketch camera to the same pixels
    as the model through the database camera (an arbitrary, unrelated sketch camera)."""
    points = np.random.default_rng(0).uniform(-0.7, 0.7, size=(200, 3))
    view = opensse_102()[31]
    sketch = Camera(eye=(1.3, -0.8, 1.9), up=(0.2, 1.0, 0.1))
    pose = initial_pose_from_views(view, sketch)
    posed = points @ pose[:3, :3].T
    seen_db, _ = database_camera(view).project(points)
    seen_user, _ = sketch.project(posed)
    assert np.allclose(seen_db, seen_user, atol=1e-6)


def test_same_camera_gives_identity():
    view = opensse_102()[12]
    assert np.allclose(initial_pose_from_views(view, Camera.from_direction(view)), np.eye(4), atol=1e-12)


def test_model_up_is_the_database_cameras_up():
    r0 = Rotation.from_euler("xyz", [20, -35, 50], degrees=True).as_matrix()
    view, up = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
    sketch = rotated_camera(Camera.from_direction(view, up=tuple(up)), r0)
    assert np.allclose(initial_pose_from_views(view, sketch, model_up=up)[:3, :3], r0, atol=1e-9)
    assert not np.allclose(initial_pose_from_views(view, sketch)[:3, :3], r0, atol=1e-3)


def test_non_rotation_sketch_camera_raises():
    with pytest.raises(ValueError, match="sketch_camera"):
        initial_pose_from_views([0, 0, 1], Camera.from_matrix(np.diag([2.0, 1.0, 1.0, 1.0])))


def test_candidates_roll_about_the_view_axis_and_flip_about_the_up_axis():
    sketch = Camera(eye=(0.5, 1.0, 2.0))
    views = opensse_102()[[3, 40]]
    cands = initial_pose_candidates(views, sketch, roll_deg=(0.0, 90.0, 180.0), flip=True)
    assert len(cands) == 2 * 3 * 2
    base = initial_pose_from_views(views[0], sketch)
    assert np.allclose(cands[0], base)
    assert np.allclose(cands[6], initial_pose_from_views(views[1], sketch))
    rot = sketch.view_matrix()[:3, :3]
    roll = Rotation.from_matrix(cands[1][:3, :3] @ base[:3, :3].T).as_rotvec()
    assert np.allclose(roll, np.radians(90) * rot[2])  # about the camera's +Z (its view axis)
    flip = Rotation.from_matrix(cands[3][:3, :3] @ base[:3, :3].T).as_rotvec()
    assert abs(np.linalg.norm(flip) - np.pi) < 1e-9 and abs(abs(flip @ rot[1]) - np.pi) < 1e-9
    with pytest.raises(ValueError, match="at least one"):
        initial_pose_candidates(np.zeros((0, 3)), sketch)


def test_quarter_turn_candidates_turn_about_the_up_axis():
    sketch = Camera(eye=(0.5, 1.0, 2.0))
    view = opensse_102()[3]
    roll, yaw = AlignConfig(view_candidates="quarter-turns").start_turns
    cands = initial_pose_candidates([view], sketch, roll_deg=roll, yaw_deg=yaw)
    assert len(cands) == 4
    base, up = initial_pose_from_views(view, sketch), sketch.view_matrix()[1, :3]
    for i, cand in enumerate(cands):
        turn = Rotation.from_matrix(cand[:3, :3] @ base[:3, :3].T).as_rotvec()
        want = Rotation.from_rotvec(np.radians(90 * i) * up).as_rotvec()
        assert np.allclose(turn, want, atol=1e-9), i
    flip = initial_pose_candidates([view], sketch, flip=True, yaw_deg=(0.0, 180.0))
    assert len(flip) == 2  # flip and a 180-degree yaw are the same start, tried once


# --- align_best_of ------------------------------------------------------------------------------
class Scripted(Aligner):
    """Returns preset results in order, to test the choice alone."""

    name = "scripted"

    def __init__(self, results):
        self.results = iter(results)

    def align(self, model_points, cloud_points, init_pose, params):
        return next(self.results)


def _result(fitness, rmse):
    return AlignResult(pose=np.eye(4), fitness=fitness, inlier_rmse=rmse, iterations=1)


def test_best_of_prefers_fitness_then_rmse():
    results = [_result(0.80, 0.01), _result(1.00, 0.04), _result(0.998, 0.012), _result(1.0, 0.05)]
    best, index = align_best_of(Scripted(results), None, None, [np.eye(4)] * 4, AlignParams())
    assert index == 2 and best is results[2]  # within the tie tolerance, the tighter fit wins
    best, index = align_best_of(Scripted(results), None, None, [np.eye(4)] * 4, AlignParams(), fitness_tolerance=0.0)
    assert index == 1  # strictly lexicographic: best fitness, then lowest RMSE


def test_best_of_needs_a_candidate():
    with pytest.raises(ValueError, match="at least one candidate"):
        align_best_of(Scripted([]), None, None, [], AlignParams())


def test_best_of_recovers_from_a_wrong_view_with_a_flip_candidate():
    """An asymmetric L-shaped block seen from the back: the flip candidate is the one that aligns."""
    shape = trimesh.util.concatenate(
        [
            trimesh.creation.box(extents=(1.2, 0.3, 0.4)),
            trimesh.creation.box(extents=(0.3, 0.9, 0.4), transform=_translation(-0.45, 0.45, 0.1)),
        ]
    )
    model, _ = sample_surface(shape, 6000, seed=0)
    truth = np.eye(4)
    truth[:3, :3] = Rotation.from_euler("y", 10, degrees=True).as_matrix()
    cloud = sample_surface(shape, 2500, seed=1)[0] @ truth[:3, :3].T
    sketch = Camera.from_direction([0.0, 0.0, 1.0])
    # The hit matched the view from behind (-Z), so its own pose is 180 degrees off.
    cands = initial_pose_candidates([0.0, 0.0, -1.0], sketch, flip=True)
    params = AlignParams(max_correspondence_distance=0.05)
    best, index = align_best_of(Open3dIcp(), model, cloud, cands, params)
    assert index == 1
    assert rotation_angle_deg(best.pose, truth) < 1.0


def _translation(x, y, z):
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m
