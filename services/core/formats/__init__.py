"""Mesh, point-cloud and image I/O through one format -> loader registry.

registry.py holds the registry, the load_*/export_* entry points and the checks every format
shares; each other module is one format (or, for trimesh's meshes, one library) and registers
itself when imported. Importing them here, in this order, is what registers them: registration
order is the order formats() lists and the model store prefers between files of one model.
"""

# isort: off
from . import mesh_trimesh, off, ply, pcd, xyz, f32, las, e57, png, jpeg  # noqa: F401  (registration, in this order)

# isort: on
from .png import encode_png
from .registry import (
    IMAGE,
    KINDS,
    MESH,
    POINT_CLOUD,
    Exporter,
    Loader,
    canonical_format,
    export_formats,
    export_mesh,
    export_point_cloud,
    format_of,
    formats,
    load_image,
    load_mesh,
    load_point_cloud,
    register,
)

__all__ = [
    "IMAGE",
    "KINDS",
    "MESH",
    "POINT_CLOUD",
    "Exporter",
    "Loader",
    "canonical_format",
    "encode_png",
    "export_formats",
    "export_mesh",
    "export_point_cloud",
    "format_of",
    "formats",
    "load_image",
    "load_mesh",
    "load_point_cloud",
    "register",
]
