"""LAS and LAZ point clouds (airborne and terrestrial lidar, photogrammetry) through laspy.

LAZ is LAS compressed with LASzip; laspy decompresses it through the lazrs backend. The header's
point count is checked against max_points before any point is read.
"""

from __future__ import annotations

import io

import numpy as np

from services.core.limits import InvalidInput, Limits, check

from .registry import POINT_CLOUD, describe, register
from .scans import first_line, scan_library


def _load_las(data: bytes, name: str, limits: Limits) -> np.ndarray:
    laspy = scan_library("laspy", "LAS/LAZ")
    fmt = "LAZ" if name.lower().endswith(".laz") else "LAS"
    try:
        with laspy.open(io.BytesIO(data)) as reader:
            declared = int(reader.header.point_count)
            fmt = "LAZ" if reader.header.are_points_compressed else "LAS"
            check(f"{name} points", declared, limits.max_points, "max_points")  # before reading any
            if not reader.header.are_points_compressed:
                _check_length(reader.header, declared, len(data), name)
            points = reader.read_points(declared)
            xyz = np.stack([np.asarray(points.x), np.asarray(points.y), np.asarray(points.z)], axis=1)
    except laspy.errors.LaspyException as exc:
        raise InvalidInput(name, f"not a valid {fmt} file ({first_line(exc)})") from exc
    except (ValueError, RuntimeError, OSError, EOFError) as exc:  # numpy and lazrs on a cut file
        raise InvalidInput(name, f"corrupt or truncated {fmt} point data ({describe(exc)})") from exc
    if len(xyz) != declared:
        raise InvalidInput(name, f"truncated {fmt}: the header declares {declared} points, the file holds {len(xyz)}")
    return xyz.astype(np.float64)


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


register(POINT_CLOUD, "las", _load_las, exporter=_export_las, magic=(b"LASF",))
register(POINT_CLOUD, "laz", _load_las, exporter=lambda pts: _export_las(pts, compress=True))
