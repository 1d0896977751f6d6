"""The default renderer plugin: pyrender offscreen (EGL or OSMesa), one GL pass per view.

How a view is made: the mesh is uploaded once with each face's *object-space* unit normal
encoded as its colour (n * 0.5 + 0.5), and drawn flat-shaded with culling off. From that one
pass come the depth buffer, exact face normals (decoded, then rotated into camera space here,
so the uploaded colours never depend on the view) and coverage (alpha, from the 4x MSAA that
pyrender always uses). The shaded colour is services.render.surface's Lambert lighting of those
normals, in numpy: pyrender's PBR shader costs ~5x more per view on a software GL.
shading="smooth" adds a second flat pass whose colours are interpolated vertex normals, for a
smooth-looking colour image (overlays). services.render.raycast_renderer draws the same without GL.

The MSAA resolve blends a face's colour with the background; the background is the byte 128,
which decodes to the zero vector, so a blend only scales the normal and its direction is kept.

pyrender and OpenGL are imported inside the constructor: PYOPENGL_PLATFORM is read once, when
OpenGL is first imported, so importing this module (e.g. through its entry point) fixes nothing.
"""

from __future__ import annotations

import gc
import logging
import os
import sys
from dataclasses import dataclass

import numpy as np
import trimesh

from services.core.camera import ORTHOGRAPHIC, Camera

from .egl_device import choose_egl_device
from .renderer import MeshCache, Renderer, RenderFailed, RenderResult
from .surface import SHADINGS, SMOOTH_ANGLE_DEG, camera_normals, check_pose, normal_matrix, shade

log = logging.getLogger(__name__)

PLATFORMS = ("egl", "osmesa")

_BG_BYTE = 128  # the normal passes' background byte; decodes to (almost exactly) the zero vector
_TRIANGLES = 4  # GLTF primitive mode


def gl_platform_in_use() -> str | None:
    """The platform OpenGL was imported with in this process ('egl', 'osmesa', 'glx', ...), or None."""
    mod = sys.modules.get("OpenGL.platform")
    plat = getattr(mod, "PLATFORM", None) if mod is not None else None
    if plat is None:
        return None
    return type(plat).__module__.rsplit(".", 1)[-1]


def default_platform() -> str:
    """The platform this process can still use: the one OpenGL already has, else
    $PYOPENGL_PLATFORM when it names egl or osmesa, else egl."""
    in_use = gl_platform_in_use()
    if in_use is not None:
        return in_use
    env = os.environ.get("PYOPENGL_PLATFORM", "")
    return env if env in PLATFORMS else "egl"


def _select_platform(platform: str) -> None:
    if platform not in PLATFORMS:
        raise ValueError(f"renderer platform must be one of {', '.join(PLATFORMS)}, got {platform!r}")
    in_use = gl_platform_in_use()
    if in_use is None:
        os.environ["PYOPENGL_PLATFORM"] = platform
    elif in_use != platform:
        raise RuntimeError(
            f"OpenGL was already imported in this process with platform {in_use!r}; cannot render "
            f"with {platform!r}. The GL platform is per process: set PYOPENGL_PLATFORM={platform} "
            "before anything imports OpenGL/pyrender, or use a separate process."
        )


@dataclass
class _Entry:
    """One cached mesh's scene nodes."""

    flat: object  # pyrender Node
    smooth: object | None

    def nodes(self):
        return [n for n in (self.flat, self.smooth) if n is not None]


def _encode(normals: np.ndarray) -> np.ndarray:
    """Unit normals -> RGBA float colours the flat shader writes out unchanged."""
    rgba = np.ones((len(normals), 4), dtype=np.float32)
    rgba[:, :3] = np.asarray(normals, dtype=np.float32) * 0.5 + 0.5
    return rgba


# Per-pixel maths works on planar (3, K) arrays of the K covered pixels: BLAS-friendly 3xK
# products and contiguous rows, several times faster than (K, 3) rows at these sizes.


def _decode(px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Resolved RGBA pixels (K, 4) uint8 -> planar normals (3, K) up to a positive scale, coverage (K,)."""
    planar = px.T.astype(np.float32)
    alpha = planar[3] / 255.0
    # resolved = a * 127.5 * (1 + n) + (1 - a) * BG, so resolved - BG + a * (BG - 127.5) = 127.5 * a * n
    return planar[:3] - (_BG_BYTE - (_BG_BYTE - 127.5) * alpha), alpha


def _depth_from_pyrender(depth: np.ndarray, camera: Camera) -> np.ndarray:
    """pyrender linearises depth as if every camera were perspective; undo that for orthographic."""
    if camera.projection != ORTHOGRAPHIC:
        return depth
    n, f = camera.znear, camera.zfar
    fg = depth > 0
    out = np.zeros_like(depth)
    # perspective formula d = 2nf / (f + n - z (f - n)) inverted for z, then z mapped linearly.
    out[fg] = (n + f - n * f / depth[fg].astype(np.float64)).astype(np.float32)
    return out


def _view_vectors(camera: Camera) -> np.ndarray:
    """Per-pixel camera-space direction towards the eye, planar (3, H*W); one (3, 1) if orthographic."""
    if camera.projection == ORTHOGRAPHIC:
        return np.array([[0.0], [0.0], [1.0]], dtype=np.float32)
    f = 1.0 / np.tan(np.radians(camera.yfov_deg) / 2)
    x_ndc = (np.arange(camera.width, dtype=np.float32) + 0.5) / camera.width * 2 - 1
    y_ndc = 1 - (np.arange(camera.height, dtype=np.float32) + 0.5) / camera.height * 2
    view = np.empty((3, camera.height, camera.width), dtype=np.float32)
    view[0] = -x_ndc[None, :] * camera.aspect / f
    view[1] = -y_ndc[:, None] / f
    view[2] = 1.0
    return view.reshape(3, -1)


def _gather(rgba: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """RGBA pixels at flat indices idx as (K, 4) uint8, moving each pixel as one 4-byte word."""
    words = np.ascontiguousarray(rgba).view(np.uint32).reshape(-1)
    return words[idx].view(np.uint8).reshape(-1, 4)


def _scatter_rows(values: np.ndarray, idx: np.ndarray, size: int) -> np.ndarray:
    """(size, 3) float32 zeros with planar `values` (3, K) placed at rows idx (one 12-byte move each)."""
    out = np.zeros((size, 3), dtype=np.float32)
    row = np.dtype((np.void, 12))
    out.view(row).reshape(-1)[idx] = np.ascontiguousarray(values.T, dtype=np.float32).view(row).reshape(-1)
    return out


def _camera_key(camera: Camera) -> tuple:
    """What the pyrender camera and the per-pixel view vectors depend on (not the pose)."""
    if camera.projection == ORTHOGRAPHIC:
        return (ORTHOGRAPHIC, camera.ortho_scale, camera.width, camera.height, camera.znear, camera.zfar)
    return (camera.projection, camera.yfov_deg, camera.width, camera.height, camera.znear, camera.zfar)


def _pyrender_camera(pr, key: tuple):
    projection, size, width, height, znear, zfar = key
    aspect = width / height
    if projection == ORTHOGRAPHIC:
        return pr.OrthographicCamera(xmag=size * aspect, ymag=size, znear=znear, zfar=zfar)
    return pr.PerspectiveCamera(yfov=np.radians(size), aspectRatio=aspect, znear=znear, zfar=zfar)


class PyrenderRenderer(Renderer):
    """pyrender offscreen renderer. Use it from the thread that made it (see worker.RenderWorker)."""

    name = "pyrender"

    # cache_size: meshes kept uploaded; 32 holds a page of hits whose thumbnails are drawn in a row.
    def __init__(self, platform: str = "egl", shading: str = "flat", cache_size: int = 32):
        if shading not in SHADINGS:
            raise ValueError(f"renderer shading must be one of {', '.join(SHADINGS)}, got {shading!r}")
        _select_platform(platform)
        import pyrender  # only now: importing it imports OpenGL, which fixes the platform

        self.platform = platform
        self.shading = shading
        self._pr = pyrender
        flags = pyrender.RenderFlags
        self._flags = flags.FLAT | flags.SKIP_CULL_FACES | flags.RGBA
        self._cache_size = cache_size
        self._offscreen = None
        self._open()
        self.max_image_side = _driver_max_side(self._offscreen)
        self.gl_renderer = _driver_name(self._offscreen)

    def _open(self) -> None:
        """A new GL context with an empty scene: uploaded meshes belong to the context that made them."""
        pr = self._pr
        self._cache = MeshCache(self._cache_size, self._build, self._evict)
        self._visible: _Entry | None = None
        self._scene = pr.Scene(bg_color=[_BG_BYTE / 255.0] * 3 + [0.0], ambient_light=[0.0] * 3)
        self._cam_node = None
        self._cam_key = None
        self._view_vec = None
        if self.platform == "egl":
            choose_egl_device()
        try:
            self._offscreen = pr.OffscreenRenderer(256, 256)
        except Exception as exc:
            hint = " (no EGL device/driver? try platform='osmesa')" if self.platform == "egl" else ""
            raise RuntimeError(f"pyrender could not create a {self.platform} GL context{hint}: {exc}") from exc
        _use_framebuffers(self._offscreen)

    def _reopen(self) -> None:
        """After a failed GL call pyrender's state is half changed (a framebuffer half made breaks every
        later render), so the context is replaced; the meshes are uploaded again as they come."""
        try:
            self.close()
        except Exception:
            log.exception("closing the failed GL context failed")
            self._offscreen = None
        self._open()

    # --- mesh cache ---------------------------------------------------------------------
    def _evict(self, old: _Entry) -> None:
        for node in old.nodes():
            self._scene.remove_node(node)  # pyrender frees its GL buffers on the next render
        if self._visible is old:
            self._visible = None

    def _build(self, mesh, vertices: np.ndarray, faces: np.ndarray) -> _Entry:
        pr = self._pr
        v = vertices.astype(np.float32)
        tri = v[faces].reshape(-1, 3)  # unshared corners: one colour per face
        face_colors = np.repeat(_encode(mesh.face_normals), 3, axis=0)
        flat = pr.Primitive(positions=tri, color_0=face_colors, mode=_TRIANGLES)
        nodes = [self._mesh_node(flat, v)]
        if self.shading == "smooth":
            # Vertices split along sharp edges, so a box stays a box and a sphere looks round.
            split = trimesh.graph.smooth_shade(mesh, angle=np.radians(SMOOTH_ANGLE_DEG), facet_minarea=None)
            smooth = pr.Primitive(
                positions=np.asarray(split.vertices, dtype=np.float32),
                indices=np.asarray(split.faces, dtype=np.uint32),
                color_0=_encode(split.vertex_normals),
                mode=_TRIANGLES,
            )
            nodes.append(self._mesh_node(smooth, v))
        return _Entry(flat=nodes[0], smooth=nodes[1] if len(nodes) > 1 else None)

    def _mesh_node(self, primitive, vertices: np.ndarray):
        pm = self._pr.Mesh([primitive], is_visible=False)
        # pyrender's lazy Mesh.bounds uses np.infty (gone in numpy 2); fill its cache up front.
        pm._bounds = np.stack([vertices.min(axis=0), vertices.max(axis=0)]).astype(np.float64)
        return self._scene.add(pm)

    # --- camera -------------------------------------------------------------------------
    def _set_camera(self, camera: Camera) -> None:
        key = _camera_key(camera)
        if key != self._cam_key:
            if self._cam_node is not None:
                self._scene.remove_node(self._cam_node)
            self._cam_node = self._scene.add(_pyrender_camera(self._pr, key))
            self._cam_key = key
            self._view_vec = _view_vectors(camera)
        self._scene.set_pose(self._cam_node, camera.pose())
        if self._offscreen.viewport_width != camera.width or self._offscreen.viewport_height != camera.height:
            self._offscreen.viewport_width, self._offscreen.viewport_height = camera.width, camera.height

    # --- rendering ----------------------------------------------------------------------
    def _show(self, entry: _Entry, pose: np.ndarray) -> None:
        if self._visible is not None and self._visible is not entry:
            for node in self._visible.nodes():
                node.mesh.is_visible = False
        self._visible = entry
        for node in entry.nodes():
            self._scene.set_pose(node, pose)

    def _pass(self, node):
        node.mesh.is_visible = True
        try:
            return self._offscreen.render(self._scene, flags=self._flags)
        finally:
            node.mesh.is_visible = False

    def _draw(self, entry: _Entry, camera: Camera, pose: np.ndarray):
        """The GL part: the flat pass's colour and depth, and the smooth pass's colour (or None)."""
        self._set_camera(camera)
        self._show(entry, pose)
        rgba, depth = self._pass(entry.flat)
        smooth = self._pass(entry.smooth)[0] if entry.smooth is not None else None
        return rgba, depth, smooth

    def render(self, mesh, camera: Camera, pose: np.ndarray | None = None) -> RenderResult:
        if self._offscreen is None:
            raise RuntimeError("renderer is closed")
        self.check_image_side(camera, "the GL driver's maximum")
        pose = check_pose(pose)
        entry = self._cache.get(mesh)
        try:
            rgba, depth, smooth_rgba = self._draw(entry, camera, pose)
        except Exception as exc:
            self._reopen()
            raise RenderFailed(
                f"the GL driver failed a {camera.width}x{camera.height} render "
                f"({type(exc).__name__}); the renderer has a fresh GL context"
            ) from exc
        depth = _depth_from_pyrender(depth, camera)
        # Work on covered pixels only: the model fills a fraction of the frame.
        h, w = depth.shape
        idx = np.flatnonzero(rgba[..., 3])
        covered = _gather(rgba, idx)
        view_vec = self._view_vec if self._view_vec.shape[1] == 1 else self._view_vec[:, idx]
        nmat = normal_matrix(camera, pose)
        raw, coverage = _decode(covered)
        normals_k = camera_normals(raw, nmat, view_vec)
        shading_k = normals_k
        if smooth_rgba is not None:
            smooth_px = _gather(smooth_rgba, idx)
            shading_k = camera_normals(_decode(smooth_px)[0], nmat, view_vec)
        has_depth = depth.reshape(-1)[idx] > 0  # RenderResult: normals are 0 where depth is 0
        normals = _scatter_rows(normals_k[:, has_depth], idx[has_depth], h * w)
        gray = np.full(h * w, 255, dtype=np.uint8)
        gray[idx] = np.rint(shade(shading_k, coverage)).astype(np.uint8)
        color = np.empty((h * w, 3), dtype=np.uint8)
        color[:] = gray[:, None]
        return RenderResult(color=color.reshape(h, w, 3), depth=depth, normals=normals.reshape(h, w, 3))

    def close(self) -> None:
        if self._offscreen is not None:
            _delete_offscreen(self._offscreen)
            self._offscreen = None
            self._cache.clear()
            self._visible = None


def _use_framebuffers(offscreen) -> None:
    """Makes OSMesa render through pyrender's own framebuffer, as EGL does.

    pyrender 0.1.45 claims OSMesa has no framebuffer objects (it has, in the 3.3 core profile it
    asks for), and so would re-create the whole context on every resize (dropping the uploaded
    meshes) and read back RGB without alpha or MSAA. With this, both platforms give the same image.
    """
    platform = offscreen._platform
    if not platform.supports_framebuffers():
        platform.supports_framebuffers = lambda: True


def _delete_offscreen(offscreen) -> None:
    """Frees one renderer's GL objects and context and nothing else.

    pyrender's EGL delete_context calls eglTerminate on the display, which is shared by every
    context on that device in the process: closing one renderer would break all the others.
    """
    platform = offscreen._platform
    platform.make_current()
    try:
        offscreen._renderer.delete()
    except Exception as exc:  # after a failed render: what is left goes with the context
        log.warning(
            "freeing the renderer's GL objects failed (%s: %s); destroying its context anyway", type(exc).__name__, exc
        )
    if type(platform).__name__ != "EGLPlatform":
        platform.delete_context()
        offscreen._renderer = offscreen._platform = None
        gc.collect()
        return
    from OpenGL.EGL import EGL_NO_CONTEXT, EGL_NO_SURFACE, eglDestroyContext, eglMakeCurrent

    eglMakeCurrent(platform._egl_display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT)
    eglDestroyContext(platform._egl_display, platform._egl_context)
    platform._egl_context = platform._egl_display = None
    offscreen._renderer = offscreen._platform = None  # its __del__ then finds nothing to free


def _driver_name(offscreen) -> str:
    """GL_RENDERER: the GPU, or Mesa's software rasteriser ("llvmpipe ..."), that draws."""
    from OpenGL import GL

    offscreen._platform.make_current()
    return GL.glGetString(GL.GL_RENDERER).decode("ascii", "replace")


def _driver_max_side(offscreen) -> int:
    """The largest image side the context's driver gives a renderbuffer and a viewport."""
    from OpenGL import GL

    offscreen._platform.make_current()
    renderbuffer = int(GL.glGetIntegerv(GL.GL_MAX_RENDERBUFFER_SIZE))
    viewport = [int(v) for v in np.ravel(GL.glGetIntegerv(GL.GL_MAX_VIEWPORT_DIMS))]
    return min(renderbuffer, *viewport)
