"""Resolving the geometry a request carries: a ModelRef (database id or inline mesh), a point cloud."""

from __future__ import annotations

from cloudsketch.v1 import common_pb2 as pb

from .errors import FailedPrecondition, InvalidArgument, NotFound
from .formats import load_mesh, load_point_cloud
from .geometry import Normalization, normalize_mesh
from .limits import Limits
from .model_store import ModelNotFound, ModelStore


def resolve_model(
    ref: pb.ModelRef, store: ModelStore | None, limits: Limits, field: str = "model"
) -> tuple[object, Normalization, str]:
    """-> (normalised trimesh, its Normalization, a name for messages).

    A database model is the store's shared, cached mesh (ModelStore.load(copy=False)): the services
    only read it, and a renderer drawing the same object again keeps its GL buffers."""
    which = ref.WhichOneof("source") if ref is not None else None
    if which == "model_id":
        if store is None:
            raise FailedPrecondition(
                f"{field}.model_id given but this service has no model store (set CLOUDSKETCH_<SERVICE>_MODEL_DIR)"
            )
        try:
            mesh, norm = store.load(ref.model_id, copy=False)
        except ModelNotFound as exc:
            raise NotFound(str(exc.args[0]) if exc.args else f"unknown model {ref.model_id!r}") from None
        return mesh, norm, ref.model_id
    if which == "mesh":
        if not ref.mesh.data:
            raise InvalidArgument(f"{field}.mesh.data is empty")
        mesh = load_mesh(ref.mesh.data, fmt=ref.mesh.format or None, name=f"{field}.mesh", limits=limits)
        normalised, norm = normalize_mesh(mesh)
        return normalised, norm, f"{field}.mesh"
    raise InvalidArgument(f"{field}: set model_id or mesh")


def cloud_from_proto(cloud: pb.PointCloud, normalize: bool, limits: Limits, field: str = "cloud"):
    """(N, 3) points; `normalize`: the client sent its own units, bring them to the unit sphere."""
    if not cloud.data:
        raise InvalidArgument(f"{field}.data is empty")
    points = load_point_cloud(cloud.data, fmt=cloud.format or None, name=field, limits=limits)
    return Normalization.of(points).apply(points) if normalize else points
