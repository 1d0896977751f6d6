"""The align service: ICP of a model onto a point cloud over gRPC."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from scipy.spatial import cKDTree

from cloudsketch.v1 import align_pb2, align_pb2_grpc
from services.core import convert, plugins
from services.core.cancellation import checker, checkpoint
from services.core.config import load
from services.core.errors import InvalidArgument
from services.core.lru import Lru, digest
from services.core.metrics import ServiceMetrics
from services.core.model_ref import cloud_from_proto, resolve_model
from services.core.model_store import ModelStore
from services.core.server import ServiceBinding

from .aligner import Aligner, AlignParams
from .config import AlignConfig
from .estimation import estimation_named
from .fit import fit_error
from .initial_pose import align_best_of, initial_pose_candidates
from .sampling import sample_surface

# The calls services.core.admission bounds; the others are cheap and never wait behind them.
EXPENSIVE = frozenset({"Align"})
SAMPLED_KEPT = 32  # models whose surface samples stay drawn


def params_from_proto(msg: align_pb2.AlignParameters) -> AlignParams:
    """The request's parameters; method and estimate_scale become the estimation strategy here."""
    defaults = AlignParams()
    try:
        estimation = estimation_named(msg.method or defaults.estimation.name, msg.estimate_scale)
    except ValueError as exc:
        raise InvalidArgument(f"params: {exc}") from None
    if msg.max_correspondence_distance < 0 or not np.isfinite(msg.max_correspondence_distance):
        raise InvalidArgument("params.max_correspondence_distance must be a positive number")
    if msg.max_iterations > 10000:
        raise InvalidArgument(f"params.max_iterations must be <= 10000, got {msg.max_iterations}")
    return AlignParams(
        control_points=msg.control_points or defaults.control_points,
        max_iterations=msg.max_iterations or defaults.max_iterations,
        max_correspondence_distance=msg.max_correspondence_distance or defaults.max_correspondence_distance,
        estimation=estimation,
        seed=msg.seed,
    )


class AlignServicer(align_pb2_grpc.AlignServicer):
    def __init__(
        self, config: AlignConfig, aligner: Aligner, store: ModelStore | None, metrics: ServiceMetrics | None = None
    ):
        self.config, self.aligner, self.store = config, aligner, store
        metrics = metrics or ServiceMetrics()
        self._sampled: Lru[tuple[np.ndarray, np.ndarray, cKDTree]] = Lru(SAMPLED_KEPT)
        self.icp_seconds = metrics.histogram("cloudsketch_icp_seconds", "Time of ICP in an Align call (every start)")

    def _samples(self, mesh, seed: int) -> tuple[np.ndarray, np.ndarray, cKDTree]:
        """The model's ICP samples, their normals and a KD-tree of them (for the fit error), made once
        per mesh and seed (the same ones each time)."""

        def make():
            points, normals = sample_surface(mesh, self.config.model_samples, seed=seed)
            return points, normals, cKDTree(points)

        return self._sampled.get((digest(mesh.vertices, mesh.faces), self.config.model_samples, seed), make)

    @staticmethod
    def _fit_error_samples(points: np.ndarray, n: int) -> np.ndarray:
        """The samples whose distances to the cloud the fit error averages: all the ICP's (n = 0, or
        at least as many as there are), or n of them spread evenly through them (drawn at random over
        the surface, so any even stride is a spread). The cloud's distances to the model are always
        to all of them (fewer would lie farther apart and read farther)."""
        if n == 0 or n >= len(points):
            return points
        return points[np.linspace(0, len(points) - 1, n).astype(int)]

    def _initial_poses(self, request) -> list[np.ndarray]:
        """ICP's starts: the pose given, or the candidates a retrieval hit's view implies."""
        if request.WhichOneof("initialisation") == "from_view":
            fv = request.from_view
            direction = convert.vec3_from_proto(fv.matched_view_direction)
            if np.linalg.norm(direction) < 1e-9:
                raise InvalidArgument("from_view.matched_view_direction is a zero vector")
            camera = convert.camera_from_proto(fv.sketch_camera, self.config.limits, "from_view.sketch_camera")
            up = convert.vec3_from_proto(fv.matched_view_up) if fv.HasField("matched_view_up") else None
            if up is not None and (not np.all(np.isfinite(up)) or np.linalg.norm(up) < 1e-9):
                raise InvalidArgument("from_view.matched_view_up must be a finite non-zero vector when set")
            rolls, yaws = self.config.start_turns
            return initial_pose_candidates([direction], camera, roll_deg=rolls, model_up=up, yaw_deg=yaws)
        return [
            convert.matrix_from_proto(
                request.initial_pose if request.HasField("initial_pose") else None, "initial_pose"
            )
        ]

    def Align(self, request, context):
        """Between its stages (and ICP's iterations) the call checks that its caller still waits:
        a passed deadline or a cancel ends it there and frees the worker for the next call."""
        start = time.perf_counter()
        checkpoint(context, "Align", need_s=self.config.min_start_s)  # too little time to do anything
        params = dataclasses.replace(params_from_proto(request.params), checkpoint=checker(context, "Align"))
        cloud = cloud_from_proto(request.cloud, request.normalize_cloud, self.config.limits)
        params.checkpoint()
        mesh, _, _ = resolve_model(request.model, self.store, self.config.limits)
        starts = self._initial_poses(request)
        params.checkpoint()
        points, normals, tree = self._samples(mesh, params.seed)
        measured = self._fit_error_samples(points, request.params.fit_error_samples)
        # Normals ride along so an estimation that needs them need not estimate them.
        with self.icp_seconds.time():
            result, best = align_best_of(self.aligner, np.hstack([points, normals]), cloud, starts, params)
        params.checkpoint()
        init = starts[best]
        return align_pb2.AlignResponse(
            pose=convert.matrix_to_proto(result.pose),
            fitness=result.fitness,
            inlier_rmse=result.inlier_rmse,
            iterations=result.iterations,
            seconds=time.perf_counter() - start,
            initial_pose=convert.matrix_to_proto(init),
            fit_error=fit_error(measured, result.pose, cloud, checkpoint=params.checkpoint, model_tree=tree),
        )


class AlignService:
    def __init__(self, config: AlignConfig):
        self.config = config
        self.metrics = ServiceMetrics()
        aligner = plugins.create(plugins.ALIGNERS, config.aligner, Aligner)
        store = ModelStore(config.model_dir, limits=config.limits) if config.model_dir else None
        self.bindings = [
            ServiceBinding(
                align_pb2.DESCRIPTOR.services_by_name["Align"].full_name,
                align_pb2_grpc.add_AlignServicer_to_server,
                AlignServicer(config, aligner, store, self.metrics),
                expensive=EXPENSIVE,
            )
        ]

    def close(self) -> None:
        pass


def load_config(toml_path=None, **overrides) -> AlignConfig:
    return load(AlignConfig, "align", toml_path, **overrides)
