"""Mesh, point-cloud and image I/O through one format -> loader registry.

Every loader takes (data: bytes, name: str, limits: Limits) and returns the kind's raw result
(a trimesh.Trimesh, an (N,3) array, a uint8 image array); the load_* functions then apply the
checks every format shares (empty, NaN, limits), so a new format is one register() call.
Errors: InvalidInput names the file (or field) and the problem, LimitExceeded names the limit.
"""
from __future__ import annotations

import io
import re
import struct
import tempfile
from collections.abc import Callable, Iterable
from os import PathLike
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image, ImageOps

from services.core.limits import InvalidInput, LimitExceeded, Limits, check

MESH, POINT_CLOUD, IMAGE = "mesh", "point_cloud", "image"
KINDS = (MESH, POINT_CLOUD, IMAGE)

Loader = Callable[[bytes, str, Limits], object]
Exporter = Callable[[object], bytes]

_LOADERS: dict[str, dict[str, Loader]] = {k: {} for k in KINDS}
_EXPORTERS: dict[str, dict[str, Exporter]] = {k: {} for k in KINDS}
_ALIASES: dict[str, dict[str, str]] = {k: {} for k in KINDS}
_MAGIC: dict[str, list[tuple[bytes, str]]] = {k: [] for k in KINDS}


# --- registry ---------------------------------------------------------------------------------
def register(kind: str, fmt: str, loader: Loader | None, *, exporter: Exporter | None = None,
             aliases: Iterable[str] = (), magic: Iterable[bytes] = ()) -> None:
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


def _lookup(table: dict, kind: str, fmt: str, name: str, what: str):
    canonical = _canonical_or_none(kind, fmt)
    if canonical not in table:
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


def _resolve(kind: str, fmt: str | None, name: str, data: bytes) -> tuple[str, Loader]:
    """Explicit format first, else the name's extension, else the data's leading bytes."""
    if fmt:
        return _lookup(_LOADERS[kind], kind, fmt, name, "input")
    guess = format_of(kind, name) or _sniff(kind, data)
    if guess is None:
        known = ", ".join(_LOADERS[kind])
        raise InvalidInput(name, f"cannot tell the {kind.replace('_', ' ')} format from the name or the "
                                 f"contents; give one of: {known}")
    return guess, _LOADERS[kind][guess]


def _describe(exc: BaseException, width: int = 160) -> str:
    """A parser's complaint, short enough for a status message."""
    text = str(exc).strip()
    text = text if len(text) <= width else text[:width - 3] + "..."
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


# --- meshes -----------------------------------------------------------------------------------
def load_mesh(data_or_path, fmt: str | None = None, name: str | None = None,
              limits: Limits | None = None) -> trimesh.Trimesh:
    """A triangulated trimesh (duplicate vertices merged, no colours/UVs) from bytes or a path."""
    limits = limits or Limits()
    data, name = _read_input(data_or_path, name, MESH)
    _, loader = _resolve(MESH, fmt, name, data)
    return _validated_mesh(loader(data, name, limits), name, limits)


def export_mesh(mesh: trimesh.Trimesh, fmt: str) -> bytes:
    _, exporter = _lookup(_EXPORTERS[MESH], MESH, fmt, "export_mesh", "output")
    return exporter(mesh)


def _validated_mesh(mesh, name: str, limits: Limits) -> trimesh.Trimesh:
    vertices = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3)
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


def _trimesh_geometries(data: bytes, name: str, fmt: str) -> list:
    """Every geometry in the file; dump() bakes each instance's scene transform."""
    try:
        return trimesh.load_scene(io.BytesIO(data), file_type=fmt, process=False).dump()
    except Exception as exc:  # trimesh raises anything from ValueError to JSONDecodeError
        raise InvalidInput(name, f"not a valid {fmt.upper()} file ({_describe(exc)})") from exc


def _concatenate(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Geometry only: colours and UVs would block vertex merging and nothing downstream uses them."""
    if not meshes:
        return trimesh.Trimesh()
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    vertices = np.concatenate([m.vertices for m in meshes])
    faces = np.concatenate([m.faces + off for m, off in zip(meshes, offsets, strict=True)])
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=False)


def _trimesh_loader(fmt: str) -> Loader:
    def load(data: bytes, name: str, limits: Limits) -> trimesh.Trimesh:
        geoms = _trimesh_geometries(data, name, fmt)  # points and paths are dropped
        return _concatenate([g for g in geoms if isinstance(g, trimesh.Trimesh) and len(g.faces)])
    return load


def _trimesh_exporter(fmt: str) -> Exporter:
    def export(mesh: trimesh.Trimesh) -> bytes:
        out = mesh.export(file_type=fmt)
        return out.encode() if isinstance(out, str) else out
    return export


def _ply_counts(data: bytes, name: str) -> dict[str, int]:
    """Element counts from a PLY header; for ASCII, also that the body has that many rows
    (trimesh fills a truncated ASCII body with zeros instead of failing)."""
    end = data.find(b"end_header", 0, 65536)
    if not data.startswith(b"ply") or end < 0:
        raise InvalidInput(name, "not a valid PLY file (no 'ply ... end_header' header)")
    lines = [line.split() for line in data[:end].decode("ascii", "replace").splitlines()]
    try:
        counts = {p[1]: int(p[2]) for p in lines if len(p) == 3 and p[0] == "element"}
    except ValueError as exc:
        raise InvalidInput(name, f"bad PLY header ({_describe(exc)})") from exc
    if any(p[:2] == ["format", "ascii"] for p in lines):
        newline = data.find(b"\n", end)
        body = data[newline + 1:] if newline >= 0 else b""
        rows = body.count(b"\n") + (1 if body[-1:] not in (b"", b"\n") else 0)
        if rows < sum(counts.values()):
            raise InvalidInput(name, f"truncated PLY: the header declares {sum(counts.values())} rows, "
                                     f"the body holds {rows}")
    return counts


def _load_ply_mesh(data: bytes, name: str, limits: Limits) -> trimesh.Trimesh:
    # Declared polygons never outnumber triangles: reject an oversized file before parsing it.
    check(f"{name} faces", _ply_counts(data, name).get("face", 0), limits.max_mesh_faces, "max_mesh_faces")
    return _trimesh_loader("ply")(data, name, limits)


for _fmt, _magic in (("off", (b"OFF",)), ("obj", ()), ("ply", (b"ply",)), ("stl", ()), ("glb", (b"glTF",))):
    register(MESH, _fmt, _load_ply_mesh if _fmt == "ply" else _trimesh_loader(_fmt),
             exporter=_trimesh_exporter(_fmt), magic=_magic)


# --- point clouds -----------------------------------------------------------------------------
def load_point_cloud(data_or_path, fmt: str | None = None, name: str | None = None,
                     limits: Limits | None = None, drop_nonfinite: bool = False) -> np.ndarray:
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


def _load_ply_cloud(data: bytes, name: str, limits: Limits) -> np.ndarray:
    check(f"{name} points", _ply_counts(data, name).get("vertex", 0), limits.max_points, "max_points")
    # A mesh PLY works too: its vertices are the cloud.
    parts = [np.asarray(g.vertices) for g in _trimesh_geometries(data, name, "ply")
             if len(getattr(g, "vertices", ()))]
    return np.concatenate(parts) if parts else np.empty((0, 3))


def _load_xyz(data: bytes, name: str, limits: Limits) -> np.ndarray:
    if not re.search(rb"^[ \t]*[^#\s]", data, re.MULTILINE):
        return np.empty((0, 3))  # only blank lines and comments
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InvalidInput(name, f"not a text file (byte {exc.start} is not UTF-8)") from exc
    try:
        return np.loadtxt(io.StringIO(text.replace(",", " ")), comments="#", usecols=(0, 1, 2),
                          ndmin=2, dtype=np.float64)
    except ValueError as exc:
        raise InvalidInput(name, f"not rows of x y z numbers ({exc})") from exc


def _load_f32(data: bytes, name: str, limits: Limits) -> np.ndarray:
    if len(data) % 12:
        raise InvalidInput(name, f"{len(data)} bytes is not a whole number of float32 x,y,z triplets "
                                 "(12 bytes each)")
    check(f"{name} points", len(data) // 12, limits.max_points, "max_points")
    return np.frombuffer(data, dtype="<f4").reshape(-1, 3).astype(np.float64)


# PCD: ASCII and binary are parsed here (Open3D pads a truncated ASCII file with zeros);
# binary_compressed (LZF) goes through Open3D, which needs a real file.
_PCD_KINDS = {"F": "f", "I": "i", "U": "u"}


def _pcd_header(data: bytes, name: str) -> tuple[dict[str, list[str]], int]:
    header: dict[str, list[str]] = {}
    pos = 0
    while "DATA" not in header:
        end = data.find(b"\n", pos)
        if end < 0 or end > 65536:
            raise InvalidInput(name, "not a PCD file or truncated header (no DATA line)")
        line = data[pos:end].strip()
        pos = end + 1
        if line and not line.startswith(b"#"):
            key, *values = line.decode("ascii", "replace").split()
            header[key.upper()] = values
    return header, pos


def _pcd_layout(header: dict[str, list[str]], name: str) -> tuple[np.dtype, list[int], list[int], int]:
    """Record dtype, the x/y/z field indices, each field's first column, and the point count."""
    try:
        names = header["FIELDS"]
        sizes = [int(s) for s in header["SIZE"]]
        types = header["TYPE"]
        counts = [int(c) for c in header.get("COUNT", ["1"] * len(names))]
        if "POINTS" in header:
            n = int(header["POINTS"][0])
        else:
            n = int(header["WIDTH"][0]) * int(header["HEIGHT"][0])
        if not len(names) == len(sizes) == len(types) == len(counts):
            raise ValueError("FIELDS, SIZE, TYPE and COUNT differ in length")
        xyz = [names.index(axis) for axis in ("x", "y", "z")]
        # Field names may repeat (PCL pads with "_"), so the dtype uses positional names.
        dtype = np.dtype([(f"f{i}", f"<{_PCD_KINDS[t.upper()]}{s}", (c,))
                          for i, (t, s, c) in enumerate(zip(types, sizes, counts, strict=True))])
    except (KeyError, ValueError, IndexError, TypeError) as exc:
        raise InvalidInput(name, f"bad PCD header ({_describe(exc)})") from exc
    if n < 0:
        raise InvalidInput(name, f"bad PCD header (POINTS {n})")
    columns = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(int).tolist()
    return dtype, xyz, columns, n


def _load_pcd(data: bytes, name: str, limits: Limits) -> np.ndarray:
    header, offset = _pcd_header(data, name)
    dtype, xyz, columns, n = _pcd_layout(header, name)
    check(f"{name} points", n, limits.max_points, "max_points")  # declared count, before reading
    mode = (header["DATA"] or [""])[0].lower()
    if mode == "binary":
        return _pcd_binary(data, offset, dtype, xyz, n, name)
    if mode == "ascii":
        if n == 0:
            return np.empty((0, 3))
        return _pcd_ascii(data[offset:], [columns[i] for i in xyz], n, name)
    if mode == "binary_compressed":
        return _pcd_open3d(data, n, name)
    raise InvalidInput(name, f"unknown PCD DATA mode {mode!r} (ascii, binary, binary_compressed)")


def _pcd_binary(data: bytes, offset: int, dtype: np.dtype, xyz: list[int], n: int, name: str) -> np.ndarray:
    need = n * dtype.itemsize
    if len(data) - offset < need:
        raise InvalidInput(name, f"truncated PCD: {n} points need {need} bytes of data, "
                                 f"found {len(data) - offset}")
    records = np.frombuffer(data, dtype=dtype, count=n, offset=offset)
    return np.stack([records[f"f{i}"][:, 0] for i in xyz], axis=1).astype(np.float64)


def _pcd_ascii(body: bytes, usecols: list[int], n: int, name: str) -> np.ndarray:
    try:
        pts = np.loadtxt(io.StringIO(body.decode("ascii")), usecols=usecols, max_rows=n, ndmin=2,
                         dtype=np.float64)
    except (ValueError, UnicodeDecodeError) as exc:
        raise InvalidInput(name, f"malformed or truncated PCD ASCII data ({_describe(exc)})") from exc
    if len(pts) < n:
        raise InvalidInput(name, f"truncated PCD: header declares {n} points, data holds {len(pts)}")
    return pts


def _pcd_open3d(data: bytes, n: int, name: str) -> np.ndarray:
    import open3d as o3d  # heavy; only binary_compressed needs it

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "cloud.pcd"
        path.write_bytes(data)
        pts = np.asarray(o3d.io.read_point_cloud(str(path), format="pcd").points, dtype=np.float64)
    if len(pts) != n:
        raise InvalidInput(name, f"corrupt or truncated PCD binary_compressed data "
                                 f"(header declares {n} points, decoded {len(pts)})")
    return pts


def _export_ply_cloud(pts: np.ndarray) -> bytes:
    # Doubles keep large coordinates (e.g. UTM metres) exact in the user's units.
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(pts)}\n"
              "property double x\nproperty double y\nproperty double z\nend_header\n")
    return header.encode() + pts.astype("<f8").tobytes()


def _export_xyz(pts: np.ndarray, chunk: int = 65536) -> bytes:
    # One %-format per chunk formats in C; np.savetxt loops over rows in Python.
    rows = "%.15g %.15g %.15g\n"
    parts = [(rows * len(block) % tuple(block.ravel().tolist())).encode()
             for block in np.array_split(pts, max(1, -(-len(pts) // chunk)))]
    return b"".join(parts)


def _export_f32(pts: np.ndarray) -> bytes:
    return pts.astype("<f4").tobytes()


def _export_pcd(pts: np.ndarray) -> bytes:
    # float32 fields: what PCL's PointXYZ expects.
    header = ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\n"
              f"TYPE F F F\nCOUNT 1 1 1\nWIDTH {len(pts)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
              f"POINTS {len(pts)}\nDATA binary\n")
    return header.encode() + pts.astype("<f4").tobytes()


register(POINT_CLOUD, "ply", _load_ply_cloud, exporter=_export_ply_cloud, magic=(b"ply",))
register(POINT_CLOUD, "pcd", _load_pcd, exporter=_export_pcd, magic=(b"# .PCD", b"VERSION"))
register(POINT_CLOUD, "xyz", _load_xyz, exporter=_export_xyz, aliases=("txt", "csv"))
register(POINT_CLOUD, "f32", _load_f32, exporter=_export_f32, aliases=("float32",))


# --- images -----------------------------------------------------------------------------------
_UNSUPPORTED_IMAGES = ((b"GIF8", "GIF"), (b"BM", "BMP"), (b"II*\x00", "TIFF"), (b"MM\x00*", "TIFF"),
                       (b"RIFF", "WebP/RIFF"), (b"\x00\x00\x01\x00", "ICO"))
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}  # frame headers; C4/C8/CC are not
_JPEG_STANDALONE = frozenset([0x01, *range(0xD0, 0xD8)])  # markers without a length


def load_image(data_or_path, name: str | None = None, limits: Limits | None = None) -> np.ndarray:
    """uint8 (H,W) gray, (H,W,3) RGB or (H,W,4) RGBA; the format is sniffed from the bytes."""
    limits = limits or Limits()
    data, name = _read_input(data_or_path, name, IMAGE)
    fmt = _sniff(IMAGE, data)
    if fmt is None or fmt not in _LOADERS[IMAGE]:
        raise InvalidInput(name, _unsupported_image(data))
    return _LOADERS[IMAGE][fmt](data, name, limits)


def encode_png(array: np.ndarray) -> bytes:
    """uint8 or bool (H,W), (H,W,1), (H,W,3) or (H,W,4) -> PNG bytes."""
    arr = np.asarray(array)
    if arr.dtype == np.bool_:
        arr = arr.astype(np.uint8) * 255
    if arr.dtype != np.uint8:
        raise InvalidInput("encode_png", f"image dtype must be uint8 or bool, got {arr.dtype}")
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[..., 0]
    if not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] in (3, 4))) or arr.size == 0:
        raise InvalidInput("encode_png", f"image shape must be (H,W), (H,W,3) or (H,W,4), got {arr.shape}")
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(arr)).save(buf, format="PNG")
    return buf.getvalue()


def _unsupported_image(data: bytes) -> str:
    if not data:
        return "empty image data"
    known = next((label for magic, label in _UNSUPPORTED_IMAGES if data.startswith(magic)), None)
    supported = " or ".join(f.upper() for f in _LOADERS[IMAGE])
    if known:
        return f"{known} images are not supported (send {supported})"
    return f"not a {supported} image (unrecognised leading bytes {data[:8].hex()})"


def _png_size(data: bytes, name: str) -> tuple[int, int]:
    if len(data) < 24 or data[12:16] != b"IHDR":
        raise InvalidInput(name, "corrupt or truncated PNG (no IHDR header)")
    return struct.unpack(">II", data[16:24])


def _jpeg_size(data: bytes, name: str) -> tuple[int, int]:
    """Width and height from the frame header, walking segment lengths (not pixel data)."""
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            raise InvalidInput(name, f"corrupt JPEG (no marker at byte {i})")
        marker = data[i + 1]
        if marker == 0xFF or marker in _JPEG_STANDALONE:
            i += 1 if marker == 0xFF else 2  # fill byte, or a marker with no length
            continue
        if marker in (0xD9, 0xDA):
            break  # end of image or start of scan before any frame header
        if marker in _JPEG_SOF and i + 9 <= len(data):
            height, width = struct.unpack(">HH", data[i + 5:i + 9])
            return width, height
        i += 2 + int.from_bytes(data[i + 2:i + 4], "big")
    raise InvalidInput(name, "corrupt or truncated JPEG (no frame header)")


def _pillow_loader(fmt: str, size_of: Callable[[bytes, str], tuple[int, int]]) -> Loader:
    def load(data: bytes, name: str, limits: Limits) -> np.ndarray:
        width, height = size_of(data, name)
        if width == 0 or height == 0:
            raise InvalidInput(name, f"{fmt} header gives an empty image ({width}x{height})")
        # Checked from the header alone, before Pillow allocates or decodes anything.
        check(f"{name} pixels", width * height, limits.max_image_pixels,
              f"{width}x{height}, max_image_pixels")
        return _decode(data, name, fmt, width * height)
    return load


def _decode(data: bytes, name: str, fmt: str, pixels: int) -> np.ndarray:
    try:
        with Image.open(io.BytesIO(data), formats=[fmt]) as im:
            im.load()
            return _to_array(_upright(im))
    except Image.UnidentifiedImageError as exc:
        raise InvalidInput(name, f"corrupt or truncated {fmt} image (the decoder rejects it)") from exc
    except Image.DecompressionBombError as exc:  # only when limits exceed Pillow's own cap
        raise LimitExceeded(f"{name} pixels", pixels, 2 * Image.MAX_IMAGE_PIXELS, "Pillow's cap") from exc
    except Exception as exc:  # Pillow raises OSError, SyntaxError, ValueError, struct.error...
        raise InvalidInput(name, f"corrupt or truncated {fmt} image ({_describe(exc)})") from exc


def _upright(im: Image.Image) -> Image.Image:
    """Apply EXIF orientation: phone photos of sketches are often stored sideways."""
    if im.getexif().get(0x0112, 1) in (1, None):
        return im
    return ImageOps.exif_transpose(im)


def _to_array(im: Image.Image) -> np.ndarray:
    if im.mode.startswith("I"):  # 16/32-bit gray: keep the high byte of the 16-bit range
        return (np.clip(np.asarray(im, dtype=np.int64), 0, 65535) >> 8).astype(np.uint8)
    if im.mode in ("LA", "PA") or (im.mode == "P" and "transparency" in im.info):
        im = im.convert("RGBA")
    elif im.mode == "1":
        im = im.convert("L")
    elif im.mode not in ("L", "RGB", "RGBA"):
        im = im.convert("RGB")  # P, CMYK, YCbCr, LAB
    return np.array(im, dtype=np.uint8)


register(IMAGE, "png", _pillow_loader("PNG", _png_size), exporter=encode_png,
         magic=(b"\x89PNG\r\n\x1a\n",))
register(IMAGE, "jpeg", _pillow_loader("JPEG", _jpeg_size), aliases=("jpg",), magic=(b"\xff\xd8\xff",))
