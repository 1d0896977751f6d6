"""The renderer plugin interface (entry-point group cloudsketch.renderers)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from services.core.camera import Camera
from services.core.errors import ServiceError
from services.core.limits import check


class RenderFailed(ServiceError):
    """The GL driver failed a render the checks let through; the renderer made a fresh context."""


@dataclass
class RenderResult:
    color: np.ndarray  # (H, W, 3) uint8, shaded
    depth: np.ndarray  # (H, W) float32, distance along the view axis; 0 where background
    normals: np.ndarray  # (H, W, 3) float32 unit normals in camera space; 0 where background


class Renderer(ABC):
    """Renders a mesh (trimesh.Trimesh, in normalised world space) posed by a 4x4 matrix.

    A renderer owns a GL context, which belongs to the thread that made it: the render
    service drives it from one dedicated worker thread.
    """

    name: str = "abstract"
    max_image_side: int | None = None  # the largest width or height it can draw; None: no known bound

    def check_image_side(self, camera: Camera, what: str) -> None:
        """Refuses (LimitExceeded) a camera wider or taller than max_image_side, `what` naming the bound."""
        if self.max_image_side is None:
            return
        for side in ("width", "height"):
            check(f"camera.{side}", getattr(camera, side), self.max_image_side, what)

    @abstractmethod
    def render(self, mesh, camera: Camera, pose: np.ndarray | None = None) -> RenderResult:
        """Shaded colour, depth and camera-space normals of `mesh` transformed by `pose`."""

    def close(self) -> None:
        """Free the GL context."""


class MeshCache:
    """What a renderer prepared per mesh (GL uploads, a ray-casting scene), least recently used out.

    get(mesh) checks the mesh, then returns its prepared value, made by prepare(mesh, vertices,
    faces) when it is new; evict(value) hears each value dropped. An entry holds its mesh, so the
    mesh's id is not reused while cached; trimesh's content hash (cached until the arrays change)
    catches a mesh edited in place.
    """

    def __init__(self, size: int, prepare: Callable, evict: Callable | None = None):
        if size < 1:
            raise ValueError(f"renderer cache_size must be >= 1, got {size}")
        self._size, self._prepare, self._evict = size, prepare, evict
        self._entries: OrderedDict[tuple, tuple] = OrderedDict()  # key -> (mesh, content hash, value)

    def get(self, mesh):
        import trimesh

        if not isinstance(mesh, trimesh.Trimesh):
            raise TypeError(f"render expects a trimesh.Trimesh, got {type(mesh).__name__}")
        vertices, faces = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        if len(vertices) == 0 or len(faces) == 0:
            raise ValueError("cannot render an empty mesh (no vertices or faces)")
        key = (id(mesh), len(vertices), len(faces))
        entry = self._entries.get(key)
        if entry is not None and entry[0] is mesh and entry[1] == hash(mesh):
            self._entries.move_to_end(key)
            return entry[2]
        if entry is not None:
            self._drop(key)
        value = self._prepare(mesh, vertices, faces)
        self._entries[key] = (mesh, hash(mesh), value)
        while len(self._entries) > self._size:
            self._drop(next(iter(self._entries)))
        return value

    def _drop(self, key: tuple) -> None:
        value = self._entries.pop(key)[2]
        if self._evict is not None:
            self._evict(value)

    def values(self) -> list:
        return [entry[2] for entry in self._entries.values()]

    def clear(self) -> None:
        """Forgets every entry without evicting it (its GL context or scene is gone with it)."""
        self._entries.clear()

    def __len__(self) -> int:
        return len(self._entries)
