"""LAS and LAZ point clouds (airborne and terrestrial lidar, photogrammetry) through laspy.

LAZ is LAS compressed with LASzip; laspy decompresses it through the lazrs backend, in a child
process (services.core.formats.isolated: lazrs aborts the process it runs in on some corrupt files).
The header's point count is checked against max_points before any point is read.
"""

from __future__ import annotations

import io
import struct

import numpy as np

from services.core.errors import ServiceError
from services.core.limits import InvalidInput, Limits, check

from .isolated import run_isolated
from .registry import POINT_CLOUD, Loader, describe, register
from .scans import first_line, missing, scan_library

# Fixed fields of the LAS public header block (little-endian), every version: its size (u16 at 94),
# the offset of the point data (u32 at 96), the count of variable-length records (u32 at 100);
# from LAS 1.4: the offset of the first extended VLR (u64 at 235) and their count (u32 at 243).
_VLR_FIELDS = struct.Struct("<HII")
_EVLR_FIELDS = struct.Struct("<QI")
_VLR_HEADER_BYTES, _EVLR_HEADER_BYTES = 54, 60


def _check_record_counts(data: bytes, name: str, fmt: str) -> None:
    """laspy reads as many (extended) VLRs as the header counts, making each from empty bytes once
    the file ends: a count of 4 billion is hours of work. VLRs lie between the header and the
    points (and inside the file), extended ones between their offset and the end of the file."""
    if not data.startswith(b"LASF") or len(data) < 94 + _VLR_FIELDS.size:
        return  # not LAS, or too short: laspy's own refusal says so
    header_size, point_offset, vlrs = _VLR_FIELDS.unpack_from(data, 94)
    room = min(point_offset, len(data)) - header_size
    if vlrs * _VLR_HEADER_BYTES > room:
        raise InvalidInput(
            name,
            f"corrupt {fmt} header: {vlrs} variable-length records cannot fit in the {room} bytes before the points",
        )
    if (data[24], data[25]) >= (1, 4) and header_size >= 235 + _EVLR_FIELDS.size <= len(data):
        start, evlrs = _EVLR_FIELDS.unpack_from(data, 235)
        room = max(0, len(data) - start)
        if evlrs * _EVLR_HEADER_BYTES > room:
            raise InvalidInput(
                name,
                f"corrupt {fmt} header: {evlrs} extended variable-length records cannot fit in the {room} bytes"
                f" from offset {start}",
            )


def _las_loader(registered: str) -> Loader[np.ndarray]:
    return lambda data, name, limits: _load_las(data, name, limits, registered)


def _load_las(data: bytes, name: str, limits: Limits, fmt: str) -> np.ndarray:
    """fmt: the name errors use until the header says whether the points are compressed."""
    laspy = scan_library("laspy", "LAS/LAZ")
    _check_record_counts(data, name, fmt)
    try:
        with laspy.open(io.BytesIO(data)) as reader:
            declared = int(reader.header.point_count)
            fmt = "LAZ" if reader.header.are_points_compressed else "LAS"
            check(f"{name} points", declared, limits.max_points, "max_points")  # before reading any
            compressed = reader.header.are_points_compressed
            if compressed:
                scan_library("lazrs", fmt)  # laspy imports its LAZ backend only when it meets the points
                _check_chunk_count(data, reader.header.offset_to_point_data, declared, name)
                _check_chunk_size(reader.header.vlrs, name)
            else:
                _check_length(reader.header, declared, len(data), name)
                xyz = _xyz(reader.read_points(declared))
        if compressed:  # lazrs can abort the process it runs in: decompress in a child of its own
            xyz = run_isolated(_read_compressed, data, declared, name=name, what="LAZ point data")
    except ServiceError:  # the limits and checks, raised inside the reader's block
        raise
    except ImportError as exc:
        raise missing("lazrs", "LAZ") from exc
    except laspy.errors.LaspyException as exc:
        raise InvalidInput(name, f"not a valid {fmt} file ({first_line(exc)})") from exc
    except BaseException as exc:  # numpy, lazrs and struct errors; a lazrs panic is a BaseException
        if not isinstance(exc, Exception) and type(exc).__name__ != "PanicException":
            raise  # KeyboardInterrupt, SystemExit
        raise InvalidInput(name, f"corrupt or truncated {fmt} point data ({describe(exc)})") from exc
    if len(xyz) != declared:
        raise InvalidInput(name, f"truncated {fmt}: the header declares {declared} points, the file holds {len(xyz)}")
    return xyz.astype(np.float64)


def _xyz(points) -> np.ndarray:
    return np.stack([np.asarray(points.x), np.asarray(points.y), np.asarray(points.z)], axis=1)


def _read_compressed(data: bytes, declared: int) -> np.ndarray:
    """In the child process (services.core.formats.isolated): the LAZ file's coordinates."""
    laspy = scan_library("laspy", "LAZ")
    with laspy.open(io.BytesIO(data)) as reader:
        return _xyz(reader.read_points(declared))


def _check_chunk_count(data: bytes, point_offset: int, declared: int, name: str) -> None:
    """lazrs allocates the chunk table the file declares before reading it, and aborts the whole
    process when that fails. The table's offset (i64) opens the point data; its chunk count (u32)
    follows the table's version there. Every chunk holds at least one point."""
    if len(data) < point_offset + 8:
        return  # lazrs reports the missing data itself
    (table,) = struct.unpack_from("<q", data, point_offset)
    if 0 < table <= len(data) - 8:
        (chunks,) = struct.unpack_from("<I", data, table + 4)
        if chunks > declared + 1:
            raise InvalidInput(name, f"corrupt LAZ chunk table: {chunks} chunks for {declared} points")


_MAX_CHUNK_POINTS = 1_000_000  # LASzip writes 50,000; lazrs allocates a chunk's records up front
_VARIABLE_CHUNKS = 0xFFFFFFFF


def _check_chunk_size(vlrs, name: str) -> None:
    """The LASzip VLR's chunk size (u32 at byte 12 of its payload) sizes lazrs's buffer."""
    for vlr in vlrs:
        if type(vlr).__name__ == "LasZipVlr":
            payload = vlr.record_data_bytes()
            (size,) = struct.unpack_from("<I", payload, 12) if len(payload) >= 16 else (0,)
            if _MAX_CHUNK_POINTS < size != _VARIABLE_CHUNKS:
                raise InvalidInput(name, f"corrupt LAZ header: chunks of {size} points (LASzip writes 50000)")


def _check_length(header, declared: int, size: int, name: str) -> None:
    need = header.offset_to_point_data + declared * header.point_format.size
    if size < need:
        raise InvalidInput(
            name, f"truncated LAS: {declared} points need {need} bytes (header and records), the file holds {size}"
        )


def _export_las(pts: np.ndarray, compress: bool = False) -> bytes:
    laspy = scan_library("laspy", "LAS/LAZ")
    # Point format 0, LAS 1.4: coordinates only, as int32 steps of 0.1 mm from the minimum corner.
    if not np.isfinite(pts).all():
        raise InvalidInput(
            "export_point_cloud", "LAS holds integer coordinates: NaN or infinite points cannot be written"
        )
    low = pts.min(axis=0) if len(pts) else np.zeros(3)
    span = float((pts.max(axis=0) - low).max()) if len(pts) else 0.0
    header = laspy.LasHeader(point_format=0, version="1.4")
    header.offsets = low
    header.scales = np.full(3, max(1e-4, span / 2e9))  # coarser only past a 200 km span (int32 steps)
    las = laspy.LasData(header)
    las.x, las.y, las.z = pts[:, 0], pts[:, 1], pts[:, 2]
    buf = io.BytesIO()
    las.write(buf, do_compress=compress)
    return buf.getvalue()


register(POINT_CLOUD, "las", _las_loader("LAS"), exporter=_export_las, magic=(b"LASF",))
register(POINT_CLOUD, "laz", _las_loader("LAZ"), exporter=lambda pts: _export_las(pts, compress=True))
