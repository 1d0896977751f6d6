"""PLY: meshes and point clouds read through trimesh after the header's counts are checked
(trimesh pads a truncated ASCII body with zeros), clouds written through Open3D."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import trimesh

from services.core.limits import InvalidInput, Limits, check

from .mesh_trimesh import trimesh_geometries, trimesh_loader
from .registry import MESH, POINT_CLOUD, describe, register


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
        raise InvalidInput(name, f"bad PLY header ({describe(exc)})") from exc
    if any(p[:2] == ["format", "ascii"] for p in lines):
        newline = data.find(b"\n", end)
        body = data[newline + 1 :] if newline >= 0 else b""
        rows = body.count(b"\n") + (1 if body[-1:] not in (b"", b"\n") else 0)
        if rows < sum(counts.values()):
            raise InvalidInput(
                name, f"truncated PLY: the header declares {sum(counts.values())} rows, the body holds {rows}"
            )
    return counts


_load_trimesh_ply = trimesh_loader("ply")


def _load_mesh(data: bytes, name: str, limits: Limits) -> trimesh.Trimesh:
    # Declared polygons never outnumber triangles: reject an oversized file before parsing it.
    check(f"{name} faces", _ply_counts(data, name).get("face", 0), limits.max_mesh_faces, "max_mesh_faces")
    return _load_trimesh_ply(data, name, limits)


def _load_cloud(data: bytes, name: str, limits: Limits) -> np.ndarray:
    check(f"{name} points", _ply_counts(data, name).get("vertex", 0), limits.max_points, "max_points")
    # A mesh PLY works too: its vertices are the cloud.
    parts = [np.asarray(g.vertices) for g in trimesh_geometries(data, name, "ply") if len(getattr(g, "vertices", ()))]
    return np.concatenate(parts) if parts else np.empty((0, 3))


def _export_cloud(pts: np.ndarray) -> bytes:
    """Binary PLY through Open3D, whose doubles keep large coordinates (e.g. UTM metres) exact in
    the user's units (trimesh writes float32). Open3D writes PLY only to a file."""
    import open3d as o3d  # heavy; only this exporter needs it here

    if len(pts) == 0:
        raise InvalidInput("export_point_cloud", "no points to write (Open3D writes no empty PLY)")
    with tempfile.TemporaryDirectory(prefix="cloudsketch-ply-") as tmp:
        path = Path(tmp) / "cloud.ply"
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(pts, dtype=np.float64)))
        if not o3d.io.write_point_cloud(path, cloud, write_ascii=False):
            raise InvalidInput("export_point_cloud", f"Open3D could not write a PLY of {len(pts)} points")
        return path.read_bytes()


register(MESH, "ply", _load_mesh)  # replaces mesh_trimesh's loader; its exporter and place in the order stay
register(POINT_CLOUD, "ply", _load_cloud, exporter=_export_cloud, magic=(b"ply",))
