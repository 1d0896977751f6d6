import numpy as np
import pytest

from services.core.camera import Camera
from services.core.views import fibonacci, opensse_102, view_set


def test_opensse_102_views_are_distinct_unit_vectors():
    d = opensse_102()
    assert d.shape == (102, 3)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    gaps = np.linalg.norm(d[:, None] - d[None], axis=2) + np.eye(102) * 9
    assert gaps.min() > 0.1  # no two views coincide
    elevations = np.round(np.degrees(np.arcsin(d[:, 1])))
    assert sorted(set(elevations)) == [-90, -60, -30, 0, 30, 60, 90]


def test_fibonacci_is_near_uniform():
    d = fibonacci(200)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    assert np.abs(d.mean(axis=0)).max() < 0.02
    nearest = np.sort(np.linalg.norm(d[:, None] - d[None], axis=2), axis=1)[:, 1]
    assert nearest.max() / nearest.min() < 2.0


def test_view_set_names():
    assert len(view_set("fibonacci-64")) == 64
    with pytest.raises(ValueError, match="unknown view set"):
        view_set("cube")
    with pytest.raises(ValueError, match="fibonacci-<count>"):
        view_set("fibonacci-x")


def test_camera_projection_and_poles():
    cam = Camera.from_direction([0, 0, 1])
    uv, depth = cam.project(np.array([[0.0, 0.0, 0.0], [0.0, cam.ortho_scale, 0.0]]))
    assert np.allclose(uv[0], [128, 128]) and np.allclose(uv[1], [128, 0])
    assert np.allclose(depth, 2.5)
    top = Camera.from_direction([0, 1, 0])  # up parallel to the view: replaced, not degenerate
    assert np.allclose(top.direction, [0, 1, 0])
    assert np.isfinite(top.view_matrix()).all()
