"""What every renderer plugin must do, run for each one installed with the project (pyrender's GL
passes and the raycast plugin's rays): one test class a new renderer is held to."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import trimesh

from services.core import plugins
from services.core.camera import PERSPECTIVE, Camera
from services.render.renderer import Renderer, RenderResult

RENDERERS = ("pyrender", "raycast")


def make_renderer(name: str, **kwargs) -> Renderer:
    """The plugin `name` as the render service makes it (pyrender on this process's GL platform)."""
    from services.render.pyrender_renderer import default_platform

    return plugins.load_class(plugins.RENDERERS, name, Renderer)(platform=default_platform(), **kwargs)


@pytest.fixture(scope="module", params=RENDERERS)
def renderer(request):
    r = make_renderer(request.param)
    yield r
    r.close()


def _rot_y(deg: float) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = trimesh.transformations.rotation_matrix(np.radians(deg), [0, 1, 0])[:3, :3]
    return m


def test_result_types_and_background(renderer, box):
    res = renderer.render(box, Camera(width=96, height=64))
    assert isinstance(res, RenderResult)
    assert res.color.shape == (64, 96, 3) and res.color.dtype == np.uint8
    assert res.depth.shape == (64, 96) and res.depth.dtype == np.float32
    assert res.normals.shape == (64, 96, 3) and res.normals.dtype == np.float32
    bg = res.depth == 0
    assert bg.any() and (~bg).any()
    assert (res.normals[bg] == 0).all()
    # Edge pixels blend towards white by coverage; the rest of the background is pure white.
    far_bg = cv2.erode(bg.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    assert (res.color[far_bg] == 255).all()
    # The model stays well below the contour threshold (250) wherever it is fully covered.
    inside = cv2.erode((~bg).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    assert 40 < res.color[inside].min() and res.color[inside].max() <= 220


@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_depth_of_a_known_point(renderer, box, projection):
    # The face z = +0.5 seen head-on from z = 2.5: depth along the view axis is 2.0 everywhere on it.
    cam = Camera(projection=projection)
    res = renderer.render(box, cam)
    assert res.depth[128, 128] == pytest.approx(2.0, abs=1e-3)
    pose = np.eye(4)
    pose[2, 3] = 0.3
    assert renderer.render(box, cam, pose).depth[128, 128] == pytest.approx(1.7, abs=1e-3)


def test_depth_matches_camera_project_under_a_pose(renderer, box):
    cam = Camera.from_direction([0.3, 0.4, 1.0], projection=PERSPECTIVE, width=200, height=160)
    pose = _rot_y(25.0)
    res = renderer.render(box, cam, pose)
    # The centre of the face the camera sees best, posed.
    face_centre = (pose @ np.array([0.0, 0.0, 0.5, 1.0]))[:3]
    (u, v), d = (a[0] for a in cam.project(face_centre[None]))
    assert res.depth[int(v), int(u)] == pytest.approx(d, abs=5e-3)


def test_normals_are_exact_unit_camera_space(renderer, box):
    cam = Camera.from_direction([0.2, 0.5, 1.0])
    pose = _rot_y(20.0)
    res = renderer.render(box, cam, pose)
    expected = cam.view_matrix()[:3, :3] @ pose[:3, :3] @ np.array([0.0, 0.0, 1.0])
    u, v = (int(x) for x in cam.project(pose[:3, :3] @ np.array([0.0, 0.0, 0.5]))[0][0])
    n = res.normals[v, u]
    assert np.linalg.norm(n) == pytest.approx(1.0, abs=1e-4)
    assert np.degrees(np.arccos(np.clip(n @ expected, -1, 1))) < 1.0
    fg = res.depth > 0
    assert np.allclose(np.linalg.norm(res.normals[fg], axis=1), 1.0, atol=1e-3)
    assert (res.normals[fg][:, 2] > 0).all()  # every visible normal faces the camera


def test_normals_under_non_uniform_scale(renderer):
    # A sphere scaled 2x along x is an ellipsoid; its normal is grad(x^2/4 + y^2 + z^2).
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.45)
    pose = np.diag([2.0, 1.0, 1.0, 1.0])
    cam = Camera()
    res = renderer.render(sphere, cam, pose)
    v, u = 100, 160
    assert res.depth[v, u] > 0
    half = cam.ortho_scale
    x = ((u + 0.5) / cam.width * 2 - 1) * half * cam.aspect
    y = (1 - (v + 0.5) / cam.height * 2) * half
    z = 2.5 - res.depth[v, u]
    grad = np.array([x / 4, y, z])
    grad /= np.linalg.norm(grad)
    assert np.degrees(np.arccos(np.clip(res.normals[v, u] @ grad, -1, 1))) < 4.0


def test_inverted_winding_still_renders_and_faces_camera(renderer, box):
    flipped = box.copy()
    flipped.invert()
    a = renderer.render(box, Camera.from_direction([1, 1, 1]))
    b = renderer.render(flipped, Camera.from_direction([1, 1, 1]))
    assert ((a.depth > 0) == (b.depth > 0)).all()
    assert np.allclose(a.normals, b.normals, atol=3e-2)  # 8-bit rounding at blended edges


def test_resizes_between_cameras_and_switches_projection(renderer, box):
    for w, h, proj in [(64, 64, "orthographic"), (128, 80, PERSPECTIVE), (64, 64, "orthographic")]:
        res = renderer.render(box, Camera(width=w, height=h, projection=proj))
        assert res.depth.shape == (h, w)
        assert res.depth[h // 2, w // 2] == pytest.approx(2.0, abs=1e-3)


def test_mesh_edited_in_place_is_uploaded_again(renderer):
    mesh = trimesh.creation.box(extents=(0.5, 0.5, 0.5))
    cam = Camera(width=64, height=64)
    before = (renderer.render(mesh, cam).depth > 0).sum()
    mesh.vertices *= 2.0  # same object, same counts, new content
    after = (renderer.render(mesh, cam).depth > 0).sum()
    assert after > 3 * before


def test_smooth_shading_keeps_geometry(renderer, box):
    r = make_renderer(renderer.name, shading="smooth")
    try:
        sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.8)
        cam = Camera.from_direction([1, 0.5, 1])
        flat, smooth = renderer.render(sphere, cam), r.render(sphere, cam)
        assert np.array_equal(flat.depth, smooth.depth)
        assert np.array_equal(flat.normals, smooth.normals)

        # Smooth shading has far fewer sharp steps between neighbouring pixels.
        def steps(c):
            return (np.abs(np.diff(c[..., 0].astype(int), axis=1))[:, 1:-1] > 4).sum()

        assert steps(smooth.color) < steps(flat.color) / 2
    finally:
        r.close()


def test_rejects_bad_arguments(renderer):
    with pytest.raises(ValueError, match="shading"):
        make_renderer(renderer.name, shading="toon")
    with pytest.raises(ValueError, match="empty"):
        renderer.render(trimesh.Trimesh(), Camera())
    with pytest.raises(TypeError, match="Trimesh"):
        renderer.render(trimesh.Scene(), Camera())
    box = trimesh.creation.box()
    with pytest.raises(ValueError, match="4x4"):
        renderer.render(box, Camera(), np.full((4, 4), np.nan))
    with pytest.raises(ValueError, match="singular"):
        renderer.render(box, Camera(), np.diag([1.0, 0.0, 1.0, 1.0]))


def test_image_side_beyond_the_renderers_maximum_is_refused(renderer, box):
    from services.core.limits import LimitExceeded

    side = renderer.max_image_side
    assert side is not None and side >= 256
    with pytest.raises(LimitExceeded, match="camera.width"):
        renderer.render(box, Camera(width=side + 1, height=8))


@pytest.mark.parametrize("name", RENDERERS)
def test_entry_point_plugin_validates(name):
    cls = plugins.load_class(plugins.RENDERERS, name, Renderer)
    assert cls.name == name
