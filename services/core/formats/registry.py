"""The format -> loader registry, and the load/export entry points with the checks every format shares.

Every loader takes (data: bytes, name: str, limits: Limits) and returns the kind's raw result
(a trimesh.Trimesh, an (N,3) array, a uint8 image array); the load_* functions then apply the
checks every format shares (empty, NaN, limits), so a new format is one register() call.
Errors: InvalidInput names the file (or field) and the problem, LimitExceeded names the limit.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from os import PathLike
from pathlib import Path
from typing import Any, Final, Literal, TypeVar, overload

import numpy as np
import trimesh

from services.core.limits import InvalidInput, Limits, check

# Final, so that register() can tell the kinds apart by their literal types.
MESH: Final = "mesh"
POINT_CLOUD: Final = "point_cloud"
IMAGE: Final = "image"
KINDS = (MESH, POINT_CLOUD, IMAGE)

T = TypeVar("T")
V = TypeVar("V")
# Generic in what the kind loads: Loader[trimesh.Trimesh] for meshes, Loader[np.ndarray] otherwise.
Loader = Callable[[bytes, str, Limits], T]
Exporter = Callable[[T], bytes]

_LOADERS: dict[str, dict[str, Loader[Any]]] = {k: {} for k in KINDS}
_EXPORTERS: dict[str, dict[str, Exporter[Any]]] = {k: {} for k in KINDS}
_ALIASES: dict[str, dict[str, str]] = {k: {} for k in KINDS}
_MAGIC: dict[str, list[tuple[bytes, str]]] = {k: [] for k in KINDS}

# Leading bytes of images no loader reads, so the refusal can say what was sent.
_UNSUPPORTED_IMAGES = (
    (b"GIF8", "GIF"),
    (b"BM", "BMP"),
    (b"II*\x00", "TIFF"),
    (b"MM\x00*", "TIFF"),
    (b"RIFF", "WebP/RIFF"),
    (b"\x00\x00\x01\x00", "ICO"),
)


# --- registry ---------------------------------------------------------------------------------
@overload
def register(
    kind: Literal["mesh"],
    fmt: str,
    loader: Loader[trimesh.Trimesh] | None,
    *,
    exporter: Exporter[trimesh.Trimesh] | None = None,
    aliases: Iterable[str] = (),
    magic: Iterable[bytes] = (),
) -> None: ...
@overload
def register(
    kind: Literal["point_cloud", "image"],
    fmt: str,
    loader: Loader[np.ndarray] | None,
    *,
    exporter: Exporter[np.ndarray] | None = None,
    aliases: Iterable[str] = (),
    magic: Iterable[bytes] = (),
) -> None: ...
def register(
    kind: str,
    fmt: str,
    loader: Loader[Any] | None,
    *,
    exporter: Exporter[Any] | None = None,
    aliases: Iterable[str] = (),
    magic: Iterable[bytes] = (),
) -> None:
    """Add (or replace) a format: its loader, optional exporter, other names and leading bytes."""
    if kind not in KINDS:
        raise ValueError(f"unknown kind {kind!r} (known: {', '.join(KINDS)})")
    fmt = fmt.lower()
    if loader is not None:
        _LOADERS[kind][fmt] = loader
    if exporter is not None:
        _EXPORTERS[kind][fmt] = exporter
    _ALIASES[kind].update({a.lower(): fmt for a in aliases})
    _MAGIC[kind].extend((m, fmt) for m in magic)


def formats(kind: str) -> tuple[str, ...]:
    """Loadable formats of a kind, in registration order (the order a model store prefers)."""
    return tuple(_LOADERS[kind])


def export_formats(kind: str) -> tuple[str, ...]:
    return tuple(_EXPORTERS[kind])


def canonical_format(kind: str, fmt: str | None) -> str | None:
    """The registered loadable name for fmt ("JPG" -> "jpeg", ".off" -> "off"), or None."""
    fmt = _canonical_or_none(kind, fmt)
    return fmt if fmt in _LOADERS[kind] else None


def format_of(kind: str, filename: str) -> str | None:
    """The canonical loadable format a file name's extension means, or None."""
    return canonical_format(kind, Path(filename).suffix)


def _canonical_or_none(kind: str, fmt: str | None) -> str | None:
    if not fmt:
        return None
    fmt = fmt.lower().lstrip(".")
    return _ALIASES[kind].get(fmt, fmt)


def _lookup(table: Mapping[str, V], kind: str, fmt: str, name: str, what: str) -> tuple[str, V]:
    canonical = _canonical_or_none(kind, fmt)
    if canonical is None or canonical not in table:
        known = ", ".join(table) or "none"
        raise InvalidInput(name, f"unknown {kind.replace('_', ' ')} {what} format {fmt!r} (known: {known})")
    return canonical, table[canonical]


def _sniff(kind: str, data: bytes) -> str | None:
    head = data[:64].lstrip()
    return next((fmt for magic, fmt in _MAGIC[kind] if head.startswith(magic)), None)


# --- shared input handling --------------------------------------------------------------------
def _read_input(data_or_path, name: str | None, kind: str) -> tuple[bytes, str]:
    """Bytes as given, or a file's contents; a str is always a path."""
    if isinstance(data_or_path, bytes):
        return data_or_path, name or f"<{kind.replace('_', ' ')} data>"
    if isinstance(data_or_path, bytearray | memoryview):
        return bytes(data_or_path), name or f"<{kind.replace('_', ' ')} data>"
    if not isinstance(data_or_path, str | PathLike):
        raise TypeError(f"expected bytes or a path, got {type(data_or_path).__name__}")
    path = Path(data_or_path)
    try:
        return path.read_bytes(), name or str(path)
    except OSError as exc:
        raise InvalidInput(name or str(path), f"cannot read file: {exc.strerror or exc}") from exc


def _resolve(kind: str, fmt: str | None, name: str, data: bytes) -> tuple[str, Loader[Any]]:
    """Explicit format first, else the name's extension, else the data's leading bytes."""
    if fmt:
        return _lookup(_LOADERS[kind], kind, fmt, name, "input")
    guess = format_of(kind, name) or _sniff(kind, data)
    if guess is None:
        known = ", ".join(_LOADERS[kind])
        raise InvalidInput(
            name, f"cannot tell the {kind.replace('_', ' ')} format from the name or the contents; give one of: {known}"
        )
    return guess, _LOADERS[kind][guess]


def describe(exc: BaseException, width: int = 160) -> str:
    """A parser's complaint, short enough for a status message."""
    text = str(exc).strip()
    text = text if len(text) <= width else text[: width - 3] + "..."
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


# --- meshes -----------------------------------------------------------------------------------
def load_mesh(
    data_or_path, fmt: str | None = None, name: str | None = None, limits: Limits | None = None
) -> trimesh.Trimesh:
    """A triangulated trimesh (duplicate vertices merged, no colours/UVs) from bytes or a path."""
    limits = limits or Limits()
    data, name = _read_input(data_or_path, name, MESH)
    _, loader = _resolve(MESH, fmt, name, data)
    return _validated_mesh(loader(data, name, limits), name, limits)


def export_mesh(mesh: trimesh.Trimesh, fmt: str) -> bytes:
    _, exporter = _lookup(_EXPORTERS[MESH], MESH, fmt, "export_mesh", "output")
    return exporter(mesh)


def _validated_mesh(mesh, name: str, limits: Limits) -> trimesh.Trimesh:
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    if vertices.size and (vertices.ndim != 2 or vertices.shape[1] != 3):
        # trimesh's OBJ reader keeps a file's vertices 2-D when one line holds two coordinates
        raise InvalidInput(name, f"vertices are not x y z triples (got {vertices.shape[-1]} coordinates a vertex)")
    vertices = vertices.reshape(-1, 3)
    faces = np.asarray(mesh.faces)
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise InvalidInput(name, "contains no triangles (empty, truncated or not a mesh)")
    check(f"{name} faces", len(faces), limits.max_mesh_faces, "max_mesh_faces")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InvalidInput(name, f"face indices outside the {len(vertices)} vertices")
    bad = int((~np.isfinite(vertices).all(axis=1)).sum())
    if bad:
        raise InvalidInput(name, f"{bad} of {len(vertices)} vertices have NaN or infinite coordinates")
    # process=True merges duplicate vertices (STL stores three per triangle).
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=True)


# --- point clouds -----------------------------------------------------------------------------
def load_point_cloud(
    data_or_path,
    fmt: str | None = None,
    name: str | None = None,
    limits: Limits | None = None,
    drop_nonfinite: bool = False,
) -> np.ndarray:
    """An (N,3) float64 array. NaN/inf rows are an error unless drop_nonfinite (organised scans)."""
    limits = limits or Limits()
    data, name = _read_input(data_or_path, name, POINT_CLOUD)
    _, loader = _resolve(POINT_CLOUD, fmt, name, data)
    return _validated_cloud(loader(data, name, limits), name, limits, drop_nonfinite)


def export_point_cloud(points: np.ndarray, fmt: str) -> bytes:
    _, exporter = _lookup(_EXPORTERS[POINT_CLOUD], POINT_CLOUD, fmt, "export_point_cloud", "output")
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InvalidInput("export_point_cloud", f"points must have shape (N, 3), got {pts.shape}")
    return exporter(pts)


def _validated_cloud(points, name: str, limits: Limits, drop_nonfinite: bool) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.size == 0:
        raise InvalidInput(name, "contains no points")
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InvalidInput(name, f"points must have shape (N, 3), got {pts.shape}")
    check(f"{name} points", len(pts), limits.max_points, "max_points")
    finite = np.isfinite(pts).all(axis=1)
    if not finite.all():
        bad = int(len(pts) - finite.sum())
        if not drop_nonfinite or bad == len(pts):
            raise InvalidInput(name, f"{bad} of {len(pts)} points have NaN or infinite coordinates")
        pts = pts[finite]
    return np.ascontiguousarray(pts)


# --- images -----------------------------------------------------------------------------------
def load_image(data_or_path, name: str | None = None, limits: Limits | None = None) -> np.ndarray:
    """uint8 (H,W) gray, (H,W,3) RGB or (H,W,4) RGBA; the format is sniffed from the bytes."""
    limits = limits or Limits()
    data, name = _read_input(data_or_path, name, IMAGE)
    fmt = _sniff(IMAGE, data)
    if fmt is None or fmt not in _LOADERS[IMAGE]:
        raise InvalidInput(name, _unsupported_image(data))
    return _LOADERS[IMAGE][fmt](data, name, limits)


def _unsupported_image(data: bytes) -> str:
    if not data:
        return "empty image data"
    known = next((label for magic, label in _UNSUPPORTED_IMAGES if data.startswith(magic)), None)
    supported = " or ".join(f.upper() for f in _LOADERS[IMAGE])
    if known:
        return f"{known} images are not supported (send {supported})"
    return f"not a {supported} image (unrecognised leading bytes {data[:8].hex()})"
