"""RaycastRenderer against pyrender on real meshes, and its rays cast in blocks."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from services.core.camera import PERSPECTIVE, Camera
from services.core.formats import load_mesh
from services.core.geometry import normalize_mesh
from services.core.views import view_set
from services.render import raycast_renderer
from services.render.line_drawing import line_drawing
from services.render.raycast_renderer import RaycastRenderer
from tests.conftest import psb_mesh_path


@pytest.fixture(scope="module")
def raycast():
    r = RaycastRenderer()
    yield r
    r.close()


@pytest.mark.parametrize("category", ["Chair", "Ant"])
def test_line_drawings_match_pyrenders_on_psb_meshes(renderer, raycast, category):
    """The database's drawings barely move when the renderer changes: the same silhouettes, depth
    and normals, lines within a pixel (pyrender's MSAA samples sit off the pixel centre)."""
    mesh, _ = normalize_mesh(load_mesh(psb_mesh_path(category)))
    moved, inked = [], []
    for direction in view_set("polar-142")[::20]:
        cam = Camera.from_direction(direction)
        a, b = renderer.render(mesh, cam), raycast.render(mesh, cam)
        fa, fb = a.depth > 0, b.depth > 0
        assert np.mean(fa != fb) < 0.01  # silhouettes agree but for edge pixels
        both = fa & fb
        # pyrender's depth is one MSAA sample's, a third of a pixel (0.008) off centre: 0.006 on a slope of 1.
        assert np.median(np.abs(a.depth[both] - b.depth[both])) < 0.01
        assert np.median(np.sum(a.normals[both] * b.normals[both], axis=-1)) > 0.99
        la, lb = line_drawing(a), line_drawing(b)
        moved.append(np.mean(la != lb))
        inked.append(np.mean(la == 0))
    assert np.mean(moved) < 0.35 * np.mean(inked)


@pytest.mark.parametrize("projection", ["orthographic", PERSPECTIVE])
def test_an_image_larger_than_a_block_is_the_same_cast_in_blocks(box, projection, monkeypatch):
    cam = Camera.from_direction([0.4, 0.7, 1.0], projection=projection, width=90, height=70)
    whole = RaycastRenderer(shading="smooth").render(box, cam)
    monkeypatch.setattr(raycast_renderer, "BLOCK", 1000)  # 90x70 pixels in 7 blocks
    monkeypatch.setattr(raycast_renderer, "KEPT_RAYS", 100)  # and their rays made per block
    blocks = RaycastRenderer(shading="smooth").render(box, cam)
    for field in ("color", "depth", "normals"):
        assert np.array_equal(getattr(whole, field), getattr(blocks, field)), field


def test_the_render_service_config_accepts_it_with_a_gl_platform(box):
    """The render service passes its GL platform to every renderer; the ray caster needs none."""
    for platform in ("egl", "osmesa", None):
        res = RaycastRenderer(platform=platform).render(box, Camera(width=32, height=32))
        assert (res.depth > 0).any()


def test_depth_is_exact_at_pixel_centres_on_a_tilted_plane(raycast):
    corners = 2.0 * np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])  # beyond the frame
    plane = trimesh.Trimesh(np.c_[corners, corners @ [0.5, 0.3]], [[0, 1, 2], [0, 2, 3]])  # z = 0.5x + 0.3y
    cam = Camera(width=64, height=64)
    depth = raycast.render(plane, cam).depth
    rows, cols = np.mgrid[0:64, 0:64]
    x = ((cols + 0.5) / 64 * 2 - 1) * cam.ortho_scale
    y = (1 - (rows + 0.5) / 64 * 2) * cam.ortho_scale
    assert (depth > 0).all()
    assert np.abs(depth - (2.5 - (0.5 * x + 0.3 * y))).max() < 1e-5


def _every_ray(camera, points):
    h, w = camera.height, camera.width
    return 0, h, 0, w


@pytest.mark.parametrize(
    "category, projection, pose",
    [
        ("Chair", "orthographic", None),
        ("Ant", "orthographic", trimesh.transformations.rotation_matrix(0.7, [1, 2, 0.5])),
        ("Airplane", PERSPECTIVE, trimesh.transformations.scale_and_translate(0.6, [0.3, -0.2, 0.1])),
        ("Cup", PERSPECTIVE, trimesh.transformations.translation_matrix([0.0, 0.0, 2.2])),  # partly behind the eye
    ],
)
def test_casting_only_the_models_pixel_box_renders_what_every_ray_renders(category, projection, pose, monkeypatch):
    """The rays outside the box around the projected convex hull miss: not casting them changes no pixel."""
    mesh, _ = normalize_mesh(load_mesh(psb_mesh_path(category)))
    cams = [Camera.from_direction(d, projection=projection, width=96, height=80) for d in view_set("polar-142")[::29]]
    boxed = [RaycastRenderer(shading="smooth").render(mesh, c, pose) for c in cams]
    monkeypatch.setattr(raycast_renderer, "pixel_box", _every_ray)
    whole = [RaycastRenderer(shading="smooth").render(mesh, c, pose) for c in cams]
    assert any((w.depth > 0).any() for w in whole)
    for a, b in zip(boxed, whole, strict=True):
        for field in ("color", "depth", "normals"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), field


def test_the_pixel_box_bounds_the_projection_by_a_pixel_and_is_empty_off_screen():
    cam = Camera(width=100, height=50, ortho_scale=1.0)  # x in [-2, 2], y in [-1, 1] world units
    r0, r1, c0, c1 = raycast_renderer.pixel_box(cam, np.array([[0.0, 0.0, -3.0], [1.0, 0.5, -3.0]]))
    # The pixel centres within x 0..1 are columns 50..74's, within y 0..0.5 rows 12..24's: those and
    # a pixel or two more each side.
    assert 48 <= c0 <= 49 and 75 <= c1 - 1 <= 76
    assert 10 <= r0 <= 11 and 25 <= r1 - 1 <= 26
    assert raycast_renderer.pixel_box(cam, np.array([[5.0, 0.0, -3.0], [6.0, 0.5, -3.0]])) == (0, 0, 0, 0)
    persp = Camera(width=40, height=40, projection=PERSPECTIVE)
    assert raycast_renderer.pixel_box(persp, np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])) == (0, 40, 0, 40)


def test_a_flat_mesh_without_a_convex_hull_renders(raycast):
    square = trimesh.Trimesh(
        [[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.5, 0.5, 0.0], [-0.5, 0.5, 0.0]], [[0, 1, 2], [0, 2, 3]]
    )
    res = raycast.render(square, Camera(width=64, height=64))
    assert 0.05 < (res.depth > 0).mean() < 0.5
