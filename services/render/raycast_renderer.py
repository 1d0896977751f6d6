"""A renderer without OpenGL: one ray per pixel through Open3D's RaycastingScene (Embree).

Why: on a machine without a GPU, pyrender draws through Mesa's software rasteriser with 4x MSAA,
about 18 ms of CPU a 256x256 view, a third of an index build's time; a bounding-volume hierarchy
built once per mesh answers the same view's 65k rays in about 4 ms on one core (7 ms the whole view).

What a view gives is what the pyrender plugin's flat pass gives (services.render.pyrender_renderer):
depth along the view axis, each covered pixel's face normal (trimesh's, rotated into camera space
and turned towards the eye) and the same Lambert shading of those normals. Rays are cast only for
the pixels of the box around the mesh's projected convex hull (the rest miss; a database view's
box covers 40% of its frame, median of the 300 PSB meshes). One ray per pixel means
no multisampling: coverage is 0 or 1, so edges are not blended. shading="smooth" interpolates the
vertex normals of the mesh split along sharp edges, as pyrender's smooth pass does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from services.core.camera import ORTHOGRAPHIC, Camera

from .renderer import MeshCache, Renderer, RenderResult
from .surface import SHADINGS, SMOOTH_ANGLE_DEG, camera_normals, check_pose, matmul_one_core, normal_matrix, shade

MAX_SIDE = 4096  # the service's default limit too: a view's arrays are about 35 bytes a pixel, 0.6 GB here
# Rays cast at once. Open3D holds the GIL while it casts, so a block is about a millisecond's work:
# the other threads of the process (the services of `cloudsketch up`) run between blocks.
BLOCK = 1 << 14
KEPT_RAYS = 1 << 18  # images up to this many pixels keep their camera-space rays (7 MB at most)


@dataclass
class _Scene:
    scene: object  # open3d RaycastingScene
    face_normals: np.ndarray  # (F, 3) float32, trimesh's
    smooth: np.ndarray | None  # (F, 3, 3) float32 corner normals, or None
    hull: np.ndarray  # (K, 3) float64: the vertices of the mesh's convex hull (all vertices if it has none)


def camera_rays(camera: Camera, flat: np.ndarray) -> np.ndarray:
    """Rays in camera space through the centres of the pixels `flat` (row-major indices), (K, 7)
    float32: origin xyz, direction xyz and a 1, so that one matrix product moves them all (see
    _ray_transform). A direction's z is -1, so a hit's parameter t is its depth along the view axis."""
    x = (flat % camera.width + 0.5) / camera.width * 2 - 1  # normalised device coordinates
    y = 1 - (flat // camera.width + 0.5) / camera.height * 2
    rays = np.zeros((flat.size, 7), dtype=np.float32)
    rays[:, 5] = -1.0
    rays[:, 6] = 1.0
    if camera.projection == ORTHOGRAPHIC:
        rays[:, 0] = x * camera.ortho_scale * camera.aspect
        rays[:, 1] = y * camera.ortho_scale
    else:
        f = 1.0 / np.tan(np.radians(camera.yfov_deg) / 2)
        rays[:, 3] = x * camera.aspect / f
        rays[:, 4] = y / f
    return rays


def pixel_box(camera: Camera, points_cam: np.ndarray) -> tuple[int, int, int, int]:
    """Rows r0:r1 and columns c0:c1 holding every pixel whose ray can meet what lies within the
    convex hull of points_cam (camera space, (K, 3)): the rays outside it miss, so they are not cast.
    A pixel's margin on each side keeps a ray at the box's edge whatever the float rounding; the whole
    image where a perspective camera has points beside or behind it."""
    h, w = camera.height, camera.width
    if camera.projection == ORTHOGRAPHIC:
        x = points_cam[:, 0] / (camera.ortho_scale * camera.aspect)
        y = points_cam[:, 1] / camera.ortho_scale
    else:
        depth = -points_cam[:, 2]
        if not (depth > 1e-6).all():
            return 0, h, 0, w
        f = 1.0 / np.tan(np.radians(camera.yfov_deg) / 2)
        x = f * points_cam[:, 0] / (depth * camera.aspect)
        y = f * points_cam[:, 1] / depth
    # A pixel's ray passes through its centre: column c at x = (c + 0.5) / w * 2 - 1,
    # row r at y = 1 - (r + 0.5) / h * 2.
    c0 = int(np.floor((x.min() + 1) / 2 * w - 0.5)) - 1
    c1 = int(np.ceil((x.max() + 1) / 2 * w - 0.5)) + 2
    r0 = int(np.floor((1 - y.max()) / 2 * h - 0.5)) - 1
    r1 = int(np.ceil((1 - y.min()) / 2 * h - 0.5)) + 2
    r0, r1, c0, c1 = max(r0, 0), min(r1, h), max(c0, 0), min(c1, w)
    return (r0, r1, c0, c1) if r0 < r1 and c0 < c1 else (0, 0, 0, 0)


def _ray_transform(cam_to_obj: np.ndarray) -> np.ndarray:
    """(7, 6) float32 M with camera_rays @ M = the rays in object space (origins moved, directions turned)."""
    m = np.zeros((7, 6), dtype=np.float32)
    rot_t = cam_to_obj[:3, :3].T
    m[0:3, 0:3] = rot_t
    m[3:6, 3:6] = rot_t
    m[6, 0:3] = cam_to_obj[:3, 3]
    return m


class RaycastRenderer(Renderer):
    """Embree ray casting on the CPU. platform is accepted for the render service's config and ignored.

    threads: Open3D's threads per view (1: an index build already runs a process per core).
    """

    name = "raycast"
    max_image_side = MAX_SIDE

    def __init__(self, platform: str | None = None, shading: str = "flat", cache_size: int = 32, threads: int = 1):
        if shading not in SHADINGS:
            raise ValueError(f"renderer shading must be one of {', '.join(SHADINGS)}, got {shading!r}")
        import open3d as o3d

        self._o3d = o3d
        self.shading = shading
        self.threads = threads
        self.gl_renderer = "Open3D RaycastingScene (Embree, CPU)"
        self._cache = MeshCache(cache_size, self._prepare)
        self._ray_cache: dict[tuple, np.ndarray] = {}
        self._closed = False

    def _prepare(self, mesh, vertices: np.ndarray, faces: np.ndarray) -> _Scene:
        o3d = self._o3d
        scene = o3d.t.geometry.RaycastingScene(nthreads=self.threads)
        scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(faces.astype(np.uint32)))
        return _Scene(
            scene=scene,
            face_normals=np.asarray(mesh.face_normals, dtype=np.float32),
            smooth=_corner_normals(mesh) if self.shading == "smooth" else None,
            hull=_hull_points(vertices),
        )

    def _camera_rays(self, camera: Camera) -> np.ndarray | None:
        """A small image's camera-space rays, kept per camera shape; None for a large one (made per block)."""
        n = camera.width * camera.height
        if n > KEPT_RAYS:
            return None
        key = (camera.projection, camera.ortho_scale, camera.yfov_deg, camera.width, camera.height)
        if key not in self._ray_cache:
            if len(self._ray_cache) >= 8:
                self._ray_cache.clear()
            self._ray_cache[key] = camera_rays(camera, np.arange(n))
        return self._ray_cache[key]

    def _cast(self, entry: _Scene, camera: Camera, cam_to_obj: np.ndarray, want_uv: bool):
        """The hits of the rays of the mesh's pixel_box, cast in BLOCKs: the box's pixels (row-major
        flat indices), each one's t (inf: none), face id and uv (or None)."""
        to_camera = np.linalg.inv(cam_to_obj)
        r0, r1, c0, c1 = pixel_box(camera, entry.hull @ to_camera[:3, :3].T + to_camera[:3, 3])
        pixels = (np.arange(r0, r1)[:, None] * camera.width + np.arange(c0, c1)).ravel()
        kept = self._camera_rays(camera)
        to_object = _ray_transform(cam_to_obj)
        n = pixels.size
        t = np.empty(n, dtype=np.float32)
        faces = np.empty(n, dtype=np.uint32)
        uv = np.empty((n, 2), dtype=np.float32) if want_uv else None
        for start in range(0, n, BLOCK):
            stop = min(n, start + BLOCK)
            block = kept[pixels[start:stop]] if kept is not None else camera_rays(camera, pixels[start:stop])
            rays = matmul_one_core(block, to_object)
            hit = entry.scene.cast_rays(self._o3d.core.Tensor.from_numpy(rays), nthreads=self.threads)
            t[start:stop] = hit["t_hit"].numpy()
            faces[start:stop] = hit["primitive_ids"].numpy()
            if uv is not None:
                uv[start:stop] = hit["primitive_uvs"].numpy()
        return pixels, t, faces, uv

    def render(self, mesh, camera: Camera, pose: np.ndarray | None = None) -> RenderResult:
        if self._closed:
            raise RuntimeError("renderer is closed")
        self.check_image_side(camera, "the ray caster's maximum")
        pose = check_pose(pose)
        entry = self._cache.get(mesh)
        # Camera space -> object space: the rays meet the untransformed mesh, and an affine map keeps t.
        pixels, t, faces, uv = self._cast(entry, camera, np.linalg.inv(pose) @ camera.pose(), entry.smooth is not None)
        hit = np.isfinite(t) & (t >= camera.znear) & (t <= camera.zfar)
        idx = pixels[hit]  # the covered pixels, in row-major order
        faces = faces[hit].astype(np.int64)
        h, w = camera.height, camera.width
        depth = np.zeros(h * w, dtype=np.float32)
        depth[idx] = t[hit]
        nmat = normal_matrix(camera, pose)
        view_vec = np.array([[0.0], [0.0], [1.0]], dtype=np.float32)
        if camera.projection != ORTHOGRAPHIC:
            view_vec = -camera_rays(camera, idx)[:, 3:6].T
        normals_k = camera_normals(entry.face_normals[faces].T, nmat, view_vec)
        shading_k = normals_k
        if uv is not None:
            uv = uv[hit]
            weights = np.stack([1.0 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], axis=1)
            shading_k = camera_normals(np.einsum("kc,kcj->jk", weights, entry.smooth[faces]), nmat, view_vec)
        normals = np.zeros((h * w, 3), dtype=np.float32)
        normals[idx] = normals_k.T
        gray = np.full(h * w, 255, dtype=np.uint8)
        gray[idx] = np.rint(shade(shading_k, np.ones(len(idx), dtype=np.float32))).astype(np.uint8)
        color = np.repeat(gray[:, None], 3, axis=1)
        return RenderResult(color=color.reshape(h, w, 3), depth=depth.reshape(h, w), normals=normals.reshape(h, w, 3))

    def close(self) -> None:
        self._cache.clear()
        self._closed = True


def _hull_points(vertices: np.ndarray) -> np.ndarray:
    """The convex hull's vertices (a box around their projection bounds the mesh's), or all of them
    where qhull finds no hull (a flat or degenerate mesh)."""
    points = np.asarray(vertices, dtype=np.float64)
    try:
        return points[ConvexHull(points).vertices]
    except (QhullError, ValueError):
        return points


def _corner_normals(mesh) -> np.ndarray:
    """Each face's three corner normals, smoothed across edges flatter than the smooth angle."""
    split = trimesh.graph.smooth_shade(mesh, angle=np.radians(SMOOTH_ANGLE_DEG), facet_minarea=None)
    if len(split.faces) != len(mesh.faces):  # the split keeps faces in order; fall back to flat if not
        return np.repeat(np.asarray(mesh.face_normals, dtype=np.float32)[:, None, :], 3, axis=1)
    return np.asarray(split.vertex_normals, dtype=np.float32)[np.asarray(split.faces)]
