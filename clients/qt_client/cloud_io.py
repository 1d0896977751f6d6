"""Reading what "Import point cloud" accepts: clouds (ply, pcd, xyz, las, laz, e57) and meshes sampled to points.

A PLY with faces is a mesh and is sampled like off/obj; one without is a cloud. Sampling keeps
the import sparse (the paper's input), reproducibly (a fixed seed).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from services.core import formats

CLOUD_FORMATS = ("ply", "pcd", "xyz", "las", "laz", "e57")  # las, laz, e57: the `scans` extra
MESH_FORMATS = ("off", "obj", "stl", "glb")
_CLOUDS = " ".join(f"*.{f}" for f in CLOUD_FORMATS)
_MESHES = " ".join(f"*.{f}" for f in (*MESH_FORMATS, "ply"))
FILE_FILTER = (
    f"Point clouds and meshes ({_CLOUDS} {' '.join(f'*.{f}' for f in MESH_FORMATS)});;"
    f"Point clouds ({_CLOUDS});;Meshes ({_MESHES});;Scans (*.las *.laz *.e57);;All files (*)"
)


# The up axis each format's files usually have: scanners and 3-D printing z-up; meshes (OBJ,
# OFF, glTF) and PLY (the Stanford scans and models) y-up.
Z_UP_FORMATS = ("las", "laz", "e57", "pcd", "xyz", "stl")


def conventional_up(path: Path) -> str:
    return "+z" if Path(path).suffix.lower().lstrip(".") in Z_UP_FORMATS else "+y"


def _ply_faces(data: bytes) -> int:
    header = data[:4096].split(b"end_header", 1)[0]
    m = re.search(rb"element\s+face\s+(\d+)", header)
    return int(m.group(1)) if m else 0


def load_points(path: Path, mesh_samples: int = 5000, seed: int = 0) -> tuple[np.ndarray, str]:
    """-> ((N, 3) float64 points in the file's units, a short description of what was read)."""
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    data = path.read_bytes()
    if fmt in MESH_FORMATS or (fmt == "ply" and _ply_faces(data) > 0):
        import trimesh

        mesh = formats.load_mesh(data, fmt=fmt, name=path.name)
        points, _ = trimesh.sample.sample_surface(mesh, int(mesh_samples), seed=seed)
        return np.asarray(points, dtype=np.float64), f"{len(points)} points sampled from the mesh {path.name}"
    if fmt not in CLOUD_FORMATS:
        raise ValueError(
            f"{path.name}: cannot import .{fmt} files (point clouds: {', '.join(CLOUD_FORMATS)}; "
            f"meshes: {', '.join(MESH_FORMATS + ('ply',))})"
        )
    points = formats.load_point_cloud(data, fmt=fmt, name=path.name, drop_nonfinite=True)
    return points, f"{len(points)} points from {path.name}"
