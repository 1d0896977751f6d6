"""Small valid files of every loadable format: what the mutations start from."""

from __future__ import annotations

import functools
import io
import tempfile
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from services.core import formats


def _mesh() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(1)  # 80 faces: every case stays fast


def _cloud() -> np.ndarray:
    return np.random.default_rng(7).normal(size=(40, 3))


def _image() -> np.ndarray:
    rng = np.random.default_rng(3)
    return rng.integers(0, 256, size=(12, 16, 3), dtype=np.uint8)


@functools.cache
def mesh_seeds() -> dict[str, list[bytes]]:
    mesh = _mesh()
    seeds = {fmt: [formats.export_mesh(mesh, fmt)] for fmt in ("off", "obj", "ply", "stl", "glb")}
    seeds["ply"].append(mesh.export(file_type="ply", encoding="ascii"))
    seeds["stl"].append(mesh.export(file_type="stl_ascii").encode())
    return seeds


@functools.cache
def cloud_seeds() -> dict[str, list[bytes]]:
    pts = _cloud()
    seeds = {fmt: [formats.export_point_cloud(pts, fmt)] for fmt in ("ply", "pcd", "xyz", "f32", "las", "laz", "e57")}
    seeds["pcd"] += [_ascii_pcd(pts), _compressed_pcd(pts)]
    return seeds


@functools.cache
def image_seeds() -> dict[str, list[bytes]]:
    rgb = _image()
    out = {"png": [formats.encode_png(rgb), formats.encode_png(rgb[..., 0])], "jpeg": []}
    for mode in ("RGB", "L"):
        buf = io.BytesIO()
        Image.fromarray(rgb if mode == "RGB" else rgb[..., 0]).save(buf, format="JPEG", quality=80)
        out["jpeg"].append(buf.getvalue())
    return out


def _ascii_pcd(pts: np.ndarray) -> bytes:
    header = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {len(pts)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(pts)}\nDATA ascii\n"
    )
    return header.encode() + "".join(f"{x:.6g} {y:.6g} {z:.6g}\n" for x, y, z in pts).encode()


def _compressed_pcd(pts: np.ndarray) -> bytes:
    import open3d as o3d

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "seed.pcd"
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        o3d.io.write_point_cloud(str(path), cloud, write_ascii=False, compressed=True)
        return path.read_bytes()
