import numpy as np
import pytest

from services.core.camera import Camera
from services.core.views import fibonacci, opensse_102, polar_142, view_set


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


def test_polar_142_adds_rings_of_in_plane_turns_near_the_poles():
    d = polar_142()
    assert d.shape == (142, 3) and np.allclose(np.linalg.norm(d, axis=1), 1.0)
    np.testing.assert_allclose(d[:102], opensse_102())
    elevations = np.degrees(np.arcsin(d[102:, 1]))
    assert np.allclose(np.sort(np.unique(elevations.round(6))), [-80.0, 80.0])
    azimuths = np.degrees(np.arctan2(d[102:122, 0], d[102:122, 2])) % 360
    np.testing.assert_allclose(np.sort(azimuths), np.arange(20) * 18.0, atol=1e-9)
    assert len(np.unique(d.round(6), axis=0)) == 142
    assert view_set("polar-142").shape == (142, 3)
