"""Line drawings of real renders against analytic outlines."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from services.core.camera import PERSPECTIVE, Camera
from services.core.geometry import normalize_mesh
from services.render import line_drawing as line_drawing_module
from services.render.line_drawing import draw, line_drawing
from services.render.renderer import RenderResult
from tests.conftest import PSB


@pytest.fixture(scope="module")
def sphere():
    return trimesh.creation.icosphere(subdivisions=5, radius=0.8)


def _line_radii(img: np.ndarray, centre: float) -> np.ndarray:
    v, u = np.nonzero(img == 0)
    return np.hypot(u + 0.5 - centre, v + 0.5 - centre)


def test_orthographic_sphere_outline_is_its_analytic_circle(renderer, sphere):
    cam = Camera(width=256, height=256)
    img = draw(renderer, sphere, cam, mode="silhouette")
    assert img.dtype == np.uint8 and set(np.unique(img)) == {0, 255}
    expected = 0.8 / cam.ortho_scale * cam.height / 2  # 97.5 px
    radii = _line_radii(img, 128.0)
    assert abs(radii.mean() - expected) < 0.5
    assert radii.min() > expected - 1.6 and radii.max() < expected + 1.6
    # The whole circle is drawn: every 2-degree sector has line pixels.
    v, u = np.nonzero(img == 0)
    sectors = np.unique((np.degrees(np.arctan2(v + 0.5 - 128, u + 0.5 - 128)) // 2).astype(int))
    assert len(sectors) == 180


def test_perspective_sphere_outline(renderer, sphere):
    cam = Camera(projection=PERSPECTIVE, yfov_deg=40.0)
    img = draw(renderer, sphere, cam, mode="silhouette")
    d, r = 2.5, 0.8
    f = 1 / np.tan(np.radians(20.0))
    expected = f * r / np.sqrt(d * d - r * r) * cam.height / 2  # the tangent cone's image
    radii = _line_radii(img, 128.0)
    assert abs(radii.mean() - expected) < 0.6
    assert radii.max() - radii.min() < 3.5


def test_smooth_sphere_has_no_inner_lines(renderer, sphere):
    res = renderer.render(sphere, Camera.from_direction([0.3, 0.8, 0.5]))
    assert np.array_equal(line_drawing(res), line_drawing(res, mode="silhouette"))


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0, 1)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def test_cube_from_a_corner_shows_its_three_creases(renderer):
    cube = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    cam = Camera.from_direction([1.0, 1.0, 1.0])
    res = renderer.render(cube, cam)
    full, outline = line_drawing(res), line_drawing(res, mode="silhouette")
    extra = (full == 0) & (outline == 255)
    assert ((full == 0) | (outline == 255)).all()  # the outline is part of the full drawing
    assert extra.sum() > 400  # three creases ~99 px long, 2 px wide
    assert (res.depth[extra] > 0).all()  # inside the silhouette
    # Every crease pixel lies on one of the three edges that meet at the near corner.
    corner = np.array([0.5, 0.5, 0.5])
    ends = [corner - np.eye(3)[i] for i in range(3)]
    (c_uv,), _ = cam.project(corner[None])
    ends_uv, _ = cam.project(np.array(ends))
    v, u = np.nonzero(extra)
    pix = np.stack([u + 0.5, v + 0.5], axis=1)
    dist = np.min([_segment_distance(pix, c_uv, e) for e in ends_uv], axis=0)
    assert dist.max() < 2.0
    for e in ends_uv:  # and each edge is covered along its length
        mid = (c_uv + e) / 2
        assert np.min(np.linalg.norm(pix - mid, axis=1)) < 1.5


def test_depth_jump_inside_the_silhouette(renderer):
    # A small box floating in front of a big one: its outline over the big box is a contour.
    big = trimesh.creation.box(extents=(1.2, 1.2, 0.2))
    small = trimesh.creation.box(extents=(0.4, 0.4, 0.2)).apply_translation([0.0, 0.0, 0.6])
    scene = trimesh.util.concatenate([big, small])
    res = renderer.render(scene, Camera())
    img = line_drawing(res, crease_angle_deg=179.0)  # creases off: only depth can draw it
    half = 0.2 / Camera().ortho_scale * 128
    v0, v1 = int(128 - half - 2), int(128 + half + 2)
    assert (img[v0:v1, v0:v1] == 0).sum() > 4 * 2 * 2 * half * 0.9


def test_line_width(renderer, sphere):
    res = renderer.render(sphere, Camera())
    counts = [(line_drawing(res, mode="silhouette", line_width=w) == 0).sum() for w in (1, 2, 3, 5)]
    circumference = 2 * np.pi * 97.5
    for w, c in zip((1, 2, 3, 5), counts, strict=True):
        assert abs(c / circumference - w) < 0.35 * w
    assert counts == sorted(counts)


def test_rejects_bad_arguments(renderer, sphere):
    res = renderer.render(sphere, Camera(width=32, height=32))
    with pytest.raises(ValueError, match="mode"):
        line_drawing(res, mode="suggestive")
    with pytest.raises(ValueError, match="line_width"):
        line_drawing(res, line_width=0)


def test_real_chair(renderer):
    path = PSB / "Chair" / "101.off"
    if not path.is_file():
        pytest.skip(f"real mesh not found at {path}")
    chair, _ = normalize_mesh(trimesh.load(path, force="mesh"))
    res = renderer.render(chair, Camera.from_direction([1.0, 0.6, 1.2]))
    full, outline = line_drawing(res), line_drawing(res, mode="silhouette")
    assert ((full == 0) | (outline == 255)).all()
    extra = (full == 0) & (outline == 255)
    assert extra.sum() > 100  # legs and the seat edge inside the outline
    assert (res.depth[extra] > 0).all()


@pytest.mark.parametrize("ortho_scale, line_width", [(1.0, 2), (0.45, 2), (0.45, 4)])
def test_lines_drawn_in_the_models_box_are_the_whole_images(renderer, ortho_scale, line_width, monkeypatch):
    """Lines are looked for in the model's box only: the same lines as over the whole image, also where
    the model runs off the frame (ortho_scale 0.45 cuts the chair), and in a render with a wide blank border."""
    path = PSB / "Chair" / "101.off"
    if not path.is_file():
        pytest.skip(f"real mesh not found at {path}")
    chair, _ = normalize_mesh(trimesh.load(path, force="mesh"))
    res = renderer.render(chair, Camera.from_direction([1.0, 0.6, 1.2], ortho_scale=ortho_scale, width=120, height=100))
    p = 30
    padded = RenderResult(
        color=np.pad(res.color, ((p, p), (p, p), (0, 0)), constant_values=255),
        depth=np.pad(res.depth, p),
        normals=np.pad(res.normals, ((p, p), (p, p), (0, 0))),
    )
    boxed, boxed_padded = line_drawing(res, line_width=line_width), line_drawing(padded, line_width=line_width)
    assert (boxed == 0).sum() > 200
    monkeypatch.setattr(line_drawing_module, "bounding_box", lambda mask, border: (slice(None), slice(None)))
    assert np.array_equal(boxed, line_drawing(res, line_width=line_width))
    assert np.array_equal(boxed_padded, line_drawing(padded, line_width=line_width))
    if ortho_scale == 1.0:  # the whole chair in view: the border adds nothing
        assert np.array_equal(boxed_padded[p:-p, p:-p], boxed)


def test_a_render_without_a_model_draws_no_line(sphere, renderer):
    res = renderer.render(sphere, Camera.from_direction([0.0, 0.0, 1.0]))
    blank = RenderResult(res.color * 0 + 255, res.depth * 0, res.normals * 0)
    assert (line_drawing(blank) == 255).all()
