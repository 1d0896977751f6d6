"""E57 point clouds (ASTM E2807: terrestrial laser scanners) through pye57 (libE57Format).

Every scan in the file is read in the file's frame (each scan's pose applied, spherical coordinates
converted, points flagged invalid dropped) and the scans are concatenated. libE57Format reads only
real files, so the bytes go through a temporary file. The headers' point counts are checked
against max_points before any point is read. libE57Format runs in a child process
(services.core.formats.isolated): a crash on a crafted file is that file's refusal, and its
complaints on stderr stay out of the service's log.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from services.core.errors import ServiceError
from services.core.limits import InvalidInput, Limits, check

from .isolated import run_isolated
from .registry import POINT_CLOUD, describe, register
from .scans import first_line, scan_library

_SIGNATURE = b"ASTM-E57"


def _load_e57(data: bytes, name: str, limits: Limits) -> np.ndarray:
    scan_library("pye57", "E57")  # a missing extra is the service's lack, said here, not the child's
    if not data.startswith(_SIGNATURE):
        raise InvalidInput(name, "not an E57 file (no ASTM-E57 signature)")
    return run_isolated(_read_e57, data, name, limits, name=name, what="E57")


def _read_e57(data: bytes, name: str, limits: Limits) -> np.ndarray:
    """In the child process (services.core.formats.isolated): every scan's points."""
    pye57 = scan_library("pye57", "E57")
    with tempfile.TemporaryDirectory(prefix="cloudsketch-e57-") as tmp:
        path = Path(tmp) / "scan.e57"
        path.write_bytes(data)
        try:
            e57 = pye57.E57(str(path), mode="r")
        except pye57.libe57.E57Exception as exc:
            raise InvalidInput(name, f"not a valid E57 file ({first_line(exc)})") from exc
        try:
            return _read_scans(e57, pye57, name, limits)
        finally:
            e57.close()


def _read_scans(e57, pye57, name: str, limits: Limits) -> np.ndarray:
    try:
        declared = sum(int(e57.get_header(i).point_count) for i in range(e57.scan_count))
        check(f"{name} points", declared, limits.max_points, "max_points")  # before reading any
        parts = []
        for i in range(e57.scan_count):
            scan = e57.read_scan(i, ignore_missing_fields=True)
            parts.append(np.stack([scan["cartesianX"], scan["cartesianY"], scan["cartesianZ"]], axis=1))
    except ServiceError:  # the limit
        raise
    except pye57.libe57.E57Exception as exc:
        raise InvalidInput(name, f"corrupt or truncated E57 ({first_line(exc)})") from exc
    except Exception as exc:  # pye57 on a scan without x, y, z or range, azimuth, elevation, or a bad pose
        raise InvalidInput(name, f"E57 scan without readable coordinates ({describe(exc)})") from exc
    return np.concatenate(parts).astype(np.float64) if parts else np.empty((0, 3))


def _export_e57(pts: np.ndarray) -> bytes:
    pye57 = scan_library("pye57", "E57")
    with tempfile.TemporaryDirectory(prefix="cloudsketch-e57-") as tmp:
        path = Path(tmp) / "scan.e57"
        e57 = pye57.E57(str(path), mode="w")
        try:
            e57.write_scan_raw({"cartesianX": pts[:, 0], "cartesianY": pts[:, 1], "cartesianZ": pts[:, 2]})
        finally:
            e57.close()
        return path.read_bytes()


register(POINT_CLOUD, "e57", _load_e57, exporter=_export_e57, magic=(_SIGNATURE,))
