"""PCD point clouds (PCL's format) through pypcd4: ASCII, binary and binary_compressed (LZF).

pypcd4 trusts the header: it reads what is there, allocates what binary_compressed declares and
returns fewer points than declared from a cut file. So the header (parsed by pypcd4) is checked
first: the point count against max_points, a compressed block's sizes against the point records
and the bytes present, and afterwards the count read against the count declared.
"""

from __future__ import annotations

import io
import struct

import numpy as np
import pydantic
from pypcd4 import Encoding, MetaData, PointCloud

from services.core.limits import InvalidInput, Limits, check

from .registry import POINT_CLOUD, describe, register

_HEADER_LINES = 64  # PCD v0.7 has 11 header lines; comments may add a few
_LZF_MAX_RATIO = 88  # an LZF back-reference of 3 bytes copies at most 264 bytes
# pypcd4 names every element of a field (a COUNT of 10**8 builds 10**8 names): a point record is
# kept to what real PCD files hold (PCL's widest, a 308-bin FPFH/VFH histogram).
_MAX_RECORD_ELEMENTS = 4096


def _header(data: bytes, name: str) -> tuple[MetaData, int]:
    """pypcd4's parse of the header, and the offset of the data after it."""
    entries: dict[str, list[str]] = {}
    pos = 0
    while "DATA" not in entries:
        end = data.find(b"\n", pos, pos + 65536)
        if end < 0 or len(entries) >= _HEADER_LINES:
            raise InvalidInput(name, "not a PCD file or truncated header (no DATA line)")
        line = data[pos:end].decode("ascii", "replace").strip()
        pos = end + 1
        if line and not line.startswith("#"):
            key, *values = line.split()
            entries[key.upper()] = values
    _check_record_size(entries, name)
    try:
        meta = MetaData.parse_header([" ".join([k, *v]) for k, v in _with_defaults(entries).items()])
        meta.build_dtype()
    except pydantic.ValidationError as exc:
        problems = "; ".join(f"{'.'.join(map(str, e['loc'])) or 'header'}: {e['msg']}" for e in exc.errors())
        raise InvalidInput(name, f"bad PCD header ({problems})") from exc
    except (ValueError, TypeError, KeyError, IndexError) as exc:  # FIELDS, SIZE, TYPE, COUNT of unequal length
        raise InvalidInput(name, f"bad PCD header ({describe(exc)})") from exc
    return meta, pos


def _check_record_size(entries: dict[str, list[str]], name: str) -> None:
    counts = entries.get("COUNT", [])
    if not all(c.isdigit() for c in counts):
        raise InvalidInput(name, f"bad PCD header (COUNT {' '.join(counts)} is not a list of counts)")
    elements = sum(int(c) for c in counts) if counts else len(entries.get("FIELDS", []))
    if elements > _MAX_RECORD_ELEMENTS:
        raise InvalidInput(name, f"bad PCD header ({elements} values per point, at most {_MAX_RECORD_ELEMENTS})")


def _with_defaults(entries: dict[str, list[str]]) -> dict[str, list[str]]:
    """What PCL fills in when a header leaves it out: COUNT 1 per field, an unorganised cloud
    (WIDTH = POINTS, HEIGHT 1) or POINTS = WIDTH x HEIGHT. pypcd4 requires every line."""
    out = dict(entries)
    out.setdefault("VERSION", ["0.7"])
    out.setdefault("COUNT", ["1"] * len(out.get("FIELDS", [])))
    if "POINTS" not in out and {"WIDTH", "HEIGHT"} <= out.keys():
        out["POINTS"] = [str(int(out["WIDTH"][0]) * int(out["HEIGHT"][0]))]
    if "POINTS" in out and "WIDTH" not in out:
        out["WIDTH"], out["HEIGHT"] = out["POINTS"][:1], ["1"]
    return out


def _load_pcd(data: bytes, name: str, limits: Limits) -> np.ndarray:
    meta, offset = _header(data, name)
    if not {"x", "y", "z"} <= set(meta.fields):
        raise InvalidInput(name, f"bad PCD header (fields {' '.join(meta.fields)} lack x, y or z)")
    check(f"{name} points", meta.points, limits.max_points, "max_points")  # declared count, before reading
    if meta.points == 0:
        return np.empty((0, 3))
    if meta.data == Encoding.BINARY_COMPRESSED:
        _check_compressed(data, offset, meta.points * meta.build_dtype().itemsize, name)
    try:
        # pypcd4 reads the header again: give it the completed one, with the body as sent.
        cloud = PointCloud.from_fileobj(io.BufferedReader(io.BytesIO(meta.compose_header().encode() + data[offset:])))
        points = cloud.numpy(("x", "y", "z"))
    except Exception as exc:  # numpy, lzf and struct errors from a corrupt body
        raise InvalidInput(name, f"corrupt or truncated PCD {meta.data.value} data ({describe(exc)})") from exc
    if len(points) != meta.points:
        raise InvalidInput(name, f"truncated PCD: header declares {meta.points} points, data holds {len(points)}")
    return points.astype(np.float64)


def _check_compressed(data: bytes, offset: int, need: int, name: str) -> None:
    """binary_compressed starts with the compressed and uncompressed sizes: both are checked
    before pypcd4 allocates the uncompressed one."""
    if len(data) < offset + 8:
        raise InvalidInput(name, "truncated PCD binary_compressed data (no block sizes)")
    packed, unpacked = struct.unpack_from("<II", data, offset)
    if unpacked != need:
        raise InvalidInput(name, f"corrupt PCD binary_compressed data: {unpacked} bytes declared, points need {need}")
    if packed > len(data) - offset - 8:
        raise InvalidInput(
            name, f"truncated PCD binary_compressed data: {packed} bytes declared, {len(data) - offset - 8} present"
        )
    if unpacked > _LZF_MAX_RATIO * packed:
        raise InvalidInput(name, f"corrupt PCD binary_compressed data: {packed} bytes cannot expand to {unpacked}")


def _export_pcd(pts: np.ndarray) -> bytes:
    # float32 fields: what PCL's PointXYZ expects.
    buf = io.BytesIO()
    PointCloud.from_xyz_points(pts.astype(np.float32)).save(buf, encoding=Encoding.BINARY)
    return buf.getvalue()


register(POINT_CLOUD, "pcd", _load_pcd, exporter=_export_pcd, magic=(b"# .PCD", b"VERSION"))
