"""The paper's aligner: Open3D ICP between the cloud's 2000 random control points and the model.

Direction: ICP runs with source = the cloud's control points and target = the dense model
samples, and the result is inverted, so the returned pose still maps model -> cloud. This way
fitness means "fraction of control points with the model surface within
max_correspondence_distance": a partial cloud (a region missing, some noise) can still score
1.0, because every cloud point has surface near it, while the model side is never penalised for
parts the scan did not see. It also lets coarse stages use a large correspondence distance
safely: a cloud point is only ever pulled towards the model surface.

Iterations are real: Open3D's legacy RegistrationResult has no iteration count, so each stage
calls registration_icp one iteration at a time and applies ICPConvergenceCriteria's test
itself (Open3D's own rule: absolute change of fitness and of inlier RMSE both below the
thresholds), which gives exactly the iterates of a single multi-iteration call.

The model side is built once per model (IcpTarget: Open3D cloud, normals, KD-tree; kept in an LRU
keyed by the samples' contents): registration_icp would build a KD-tree of the target at every
call, and search each iterate twice. Here each iteration searches once (scipy's cKDTree, the
nearest model point within the distance, as Open3D's hybrid search) and lets Open3D's
TransformationEstimation fit the step, which gives the iterates registration_icp gives.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from services.core.limits import MIN_CLOUD_POINTS
from services.core.lru import Lru, digest

from .aligner import Aligner, AlignParams, AlignResult
from .estimation import Estimation
from .sampling import choose_control_points

DEFAULT_STAGES = (4.0, 2.0, 1.0)  # correspondence distance multipliers, coarse to fine
_ROTATION_TOL = 1e-5
# The scale change a scaled fit may make (cloud -> model). The model and the cloud are both normalised to
# their unit bounding sphere, so a partial scan of the right model differs by some 10-30%.
SCALE_RANGE = (2 / 3, 1.5)
TARGETS_KEPT = 32  # models whose ICP target stays built (10,000 samples: about 1 MB each)


class Match(NamedTuple):
    """The control points' correspondences at a transform: Open3D's RegistrationResult's measures."""

    correspondences: np.ndarray  # (K, 2): control point index, model point index
    fitness: float  # K / control points
    inlier_rmse: float  # over the K matched


class StageFit(NamedTuple):
    """Where ICP stands after a stage (or all of them): the cloud -> model transform, the Match
    there, and the iterations spent."""

    transform: np.ndarray
    result: Match
    iterations: int


class IcpTarget:
    """A model's dense side: its Open3D cloud (with normals where the estimation needs them) and a
    KD-tree of its points, built once and searched by every iterate."""

    def __init__(self, model: np.ndarray, normals: np.ndarray | None):
        self.cloud = _cloud(model)
        if normals is not None:
            self.cloud.normals = o3d.utility.Vector3dVector(np.ascontiguousarray(normals, dtype=np.float64))
        self.tree = cKDTree(model)

    def match(self, source: np.ndarray, transform: np.ndarray, dist: float, scale: float = 1.0) -> Match:
        """Each source point moved by transform, paired with its nearest model point within dist;
        distances (and rmse) multiplied by scale."""
        moved = source @ transform[:3, :3].T + transform[:3, 3]
        d, j = self.tree.query(moved, distance_upper_bound=dist, workers=1)
        inlier = np.flatnonzero(np.isfinite(d))
        if not len(inlier):
            return Match(np.empty((0, 2), np.int32), 0.0, 0.0)
        rmse = float(np.sqrt(np.mean(np.square(d[inlier])))) * scale
        return Match(np.column_stack([inlier, j[inlier]]).astype(np.int32), len(inlier) / len(source), rmse)


class Open3dIcp(Aligner):
    """ICP with a shrinking correspondence distance.

    stages: multipliers of params.max_correspondence_distance, strictly decreasing, ending at 1.0;
    (1.0,) is plain single-stage ICP. The coarse stages widen the basin of convergence (a 30
    degree initial error is routine) and the final stage is the one reported.
    normal_neighbours: k for estimating model normals when the estimation needs them and gets none.
    """

    name = "open3d-icp"

    def __init__(self, stages: tuple[float, ...] = DEFAULT_STAGES, normal_neighbours: int = 30):
        self.stages = tuple(float(s) for s in stages)
        self.normal_neighbours = int(normal_neighbours)
        self.validate()
        self._targets: Lru[IcpTarget] = Lru(TARGETS_KEPT)

    def validate(self) -> None:
        s = self.stages
        if not s or s[-1] != 1.0 or any(a <= b for a, b in zip(s, s[1:], strict=False)):
            raise ValueError(f"open3d-icp stages must be strictly decreasing and end at 1.0, got {s}")
        if self.normal_neighbours < 3:
            raise ValueError(f"open3d-icp normal_neighbours must be >= 3, got {self.normal_neighbours}")

    def align(
        self, model_points: np.ndarray, cloud_points: np.ndarray, init_pose: np.ndarray, params: AlignParams
    ) -> AlignResult:
        """model_points: (N, 3) surface samples, or (N, 6) with unit normals in columns 3-5."""
        _check_params(params)
        scaled = params.estimation.scale
        model = _points("model_points", model_points, allow_normals=True)
        cloud = _points("cloud_points", cloud_points)
        init = _check_pose(init_pose, scaled)
        source = choose_control_points(cloud, params.control_points, params.seed)
        target = self._target(model, params.estimation)
        fit = self._run_stages(source, target, np.linalg.inv(init), params)
        pose = np.linalg.inv(fit.transform)
        result = fit.result
        if scaled:  # report in cloud units, against the scaled model: the distances grow by its scale
            s = _scale_of(pose)
            result = target.match(source, fit.transform, params.max_correspondence_distance / s, scale=s)
        return AlignResult(
            pose=pose, fitness=float(result.fitness), inlier_rmse=float(result.inlier_rmse), iterations=fit.iterations
        )

    # --- helpers --------------------------------------------------------------------------
    def _run_stages(self, source, target, cloud_to_model: np.ndarray, params: AlignParams) -> StageFit:
        """Coarse to fine within one iteration budget; the fit after the last stage kept.

        With a scaled estimation every stage is rigid and one more stage at the final distance fits the
        scale too, kept only when the scale changes within SCALE_RANGE: scaling from the start lets
        the cloud collapse onto a part of a wrong model (seen: a model blown up 3x)."""
        estimation = params.estimation
        # Too small a budget for every stage: run the final one alone.
        rigid = self.stages if params.max_iterations >= len(self.stages) + estimation.scale else (1.0,)
        stages = [(f, False) for f in rigid]
        if estimation.scale and params.max_iterations > len(stages):
            stages.append((1.0, True))
        iterations = 0
        for i, (factor, scaled) in enumerate(stages):
            # Coarse stages get an equal share at most; the final stage gets whatever is left.
            last = i == len(stages) - 1
            budget = params.max_iterations - iterations if last else params.max_iterations // len(stages)
            dist = params.max_correspondence_distance * factor
            stage = _icp_stage(source, target, dist, cloud_to_model, estimation.open3d(scaled), params, budget)
            iterations += stage.iterations
            if scaled and not _scale_change_allowed(stage.transform, cloud_to_model):
                break  # keep the rigid fit
            cloud_to_model, result = stage.transform, stage.result
        return StageFit(cloud_to_model, result, iterations)

    def _target(self, model: np.ndarray, estimation: Estimation) -> IcpTarget:
        """The model's IcpTarget, built on its first use."""
        needs_normals = estimation.needs_target_normals
        return self._targets.get((digest(model), needs_normals), lambda: self._build_target(model, needs_normals))

    def _build_target(self, model: np.ndarray, needs_normals: bool) -> IcpTarget:
        xyz = model[:, :3]
        if not needs_normals:
            return IcpTarget(xyz, None)
        if model.shape[1] == 6:
            return IcpTarget(xyz, model[:, 3:])
        # Orientation does not matter to a point-to-plane fit, so no orientation pass.
        estimated = _cloud(xyz)
        estimated.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=self.normal_neighbours))
        return IcpTarget(xyz, np.asarray(estimated.normals))


def _icp_stage(
    source: np.ndarray, target: IcpTarget, dist: float, init: np.ndarray, estimation, params: AlignParams, budget: int
) -> StageFit:
    """ICP steps until Open3D's convergence rule holds or budget runs out: each step fits the
    transform to the current correspondences (Open3D's estimation) and matches again there."""
    transform = init
    source_cloud = _cloud(source)
    prev = target.match(source, transform, dist)
    for n in range(1, budget + 1):
        if params.checkpoint is not None:
            params.checkpoint()
        moved = o3d.geometry.PointCloud(source_cloud).transform(transform)
        pairs = o3d.utility.Vector2iVector(prev.correspondences)
        transform = np.asarray(estimation.compute_transformation(moved, target.cloud, pairs)) @ transform
        result = target.match(source, transform, dist)
        if (
            abs(result.fitness - prev.fitness) < params.relative_fitness
            and abs(result.inlier_rmse - prev.inlier_rmse) < params.relative_rmse
        ):
            return StageFit(transform, result, n)
        prev = result
    return StageFit(transform, prev, budget)


def _scale_of(transform: np.ndarray) -> float:
    return float(np.cbrt(np.linalg.det(transform[:3, :3])))


def _scale_change_allowed(new: np.ndarray, old: np.ndarray) -> bool:
    return SCALE_RANGE[0] <= _scale_of(new) / _scale_of(old) <= SCALE_RANGE[1]


def _cloud(xyz: np.ndarray) -> o3d.geometry.PointCloud:
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(xyz, dtype=np.float64)))


# --- validation -----------------------------------------------------------------------------
def _check_params(p: AlignParams) -> None:
    if not isinstance(p.estimation, Estimation):
        raise ValueError(f"params.estimation must be an Estimation (PointToPoint, PointToPlane), got {p.estimation!r}")
    if p.max_iterations < 1:
        raise ValueError(f"params.max_iterations must be >= 1, got {p.max_iterations}")
    if p.control_points < 3:
        raise ValueError(f"params.control_points must be >= 3, got {p.control_points}")
    if not (np.isfinite(p.max_correspondence_distance) and p.max_correspondence_distance > 0):
        raise ValueError(f"params.max_correspondence_distance must be positive, got {p.max_correspondence_distance}")
    if not (p.relative_fitness >= 0 and p.relative_rmse >= 0):
        raise ValueError("params.relative_fitness and params.relative_rmse must be >= 0")


def _points(name: str, points, allow_normals: bool = False) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    widths = (3, 6) if allow_normals else (3,)
    if pts.ndim != 2 or pts.shape[1] not in widths:
        want = "(N, 3) or (N, 6)" if allow_normals else "(N, 3)"
        raise ValueError(f"{name} must be {want}, got shape {pts.shape}")
    if len(pts) < MIN_CLOUD_POINTS:
        raise ValueError(f"{name} needs at least {MIN_CLOUD_POINTS} points, got {len(pts)}")
    if not np.isfinite(pts).all():
        raise ValueError(f"{name} contains NaN or infinite values")
    return pts


def _check_pose(pose, scaled: bool) -> np.ndarray:
    m = np.asarray(pose, dtype=np.float64)
    if m.shape != (4, 4):
        raise ValueError(f"init_pose must be 4x4, got shape {m.shape}")
    if not np.isfinite(m).all():
        raise ValueError("init_pose contains NaN or infinite values")
    if not np.allclose(m[3], [0, 0, 0, 1], atol=1e-9):
        raise ValueError(f"init_pose bottom row must be [0, 0, 0, 1], got {m[3].tolist()}")
    a = m[:3, :3]
    det = np.linalg.det(a)
    if det <= 0:
        raise ValueError(f"init_pose is not a rotation: determinant {det:.3g} (a reflection or singular)")
    scale = det ** (1 / 3)
    if not scaled and abs(scale - 1) > _ROTATION_TOL:
        raise ValueError(f"init_pose has scale {scale:.6g}; a rigid pose needs 1 (or estimate the scale)")
    if np.abs(a.T @ a / scale**2 - np.eye(3)).max() > _ROTATION_TOL:
        raise ValueError("init_pose is not a rotation (with uniform scale): its 3x3 part is sheared")
    return m
