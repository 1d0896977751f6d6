"""PyrenderRenderer: real offscreen rendering (EGL, or whatever platform this process has); what
every renderer must do is in test_renderer_contract.py."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from services.core import plugins
from services.core.camera import Camera
from services.render.pyrender_renderer import PyrenderRenderer, default_platform, gl_platform_in_use
from services.render.renderer import Renderer


def _rot_y(deg: float) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = trimesh.transformations.rotation_matrix(np.radians(deg), [0, 1, 0])[:3, :3]
    return m


def test_mesh_cache_reuses_uploads(box):
    r = PyrenderRenderer(platform=default_platform(), cache_size=2)
    try:
        cam = Camera(width=32, height=32)
        r.render(box, cam)
        first = next(iter(r._cache.values()))
        r.render(box, cam)
        assert len(r._cache) == 1 and next(iter(r._cache.values())) is first
        others = [trimesh.creation.icosphere(subdivisions=1, radius=0.1 * (i + 1)) for i in range(3)]
        for m in others:
            r.render(m, cam)
        assert len(r._cache) == 2  # least recently used entries are evicted
        small = r.render(others[0], cam)  # re-uploaded after eviction, still right
        assert (small.depth > 0).sum() < (r.render(others[2], cam).depth > 0).sum()
    finally:
        r.close()


def test_rejects_a_platform_it_does_not_know():
    with pytest.raises(ValueError, match="platform"):
        PyrenderRenderer(platform="glx")


def test_platform_is_per_process(renderer):
    in_use = gl_platform_in_use()
    assert in_use == default_platform()
    other = "osmesa" if in_use == "egl" else "egl"
    with pytest.raises(RuntimeError, match="PYOPENGL_PLATFORM"):
        PyrenderRenderer(platform=other)


def test_entry_point_plugin_validates():
    cls = plugins.load_class(plugins.RENDERERS, "pyrender", Renderer)
    assert cls is PyrenderRenderer


def test_numpy2_compatibility(box):
    """Runs on the installed numpy (2.x in CI): pyrender 0.1.45's Mesh.bounds uses np.infty,
    removed in numpy 2; the renderer pre-fills it, so scene.bounds (shadows, viewers) works."""
    r = PyrenderRenderer(platform=default_platform())
    try:
        res = r.render(box, Camera(width=48, height=48))
        assert res.depth.dtype == np.float32 and res.normals.dtype == np.float32
        assert np.allclose(r._scene.bounds, [[-0.5] * 3, [0.5] * 3], atol=1e-6)
    finally:
        r.close()
