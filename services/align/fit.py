"""How well a placed model explains a scan: a two-way, trimmed surface distance.

ICP's inlier RMSE only looks from the cloud to the model, so a model with extra parts the scan
never saw (a table offered for a chair) can fit as well as the right one. The fit error adds
the other direction, from the model's surface samples to the cloud, trimmed to the closest
`coverage` share, because a real scan misses regions (the benchmarks' simulated scans lose a 20% cap). Both
directions are mean nearest-neighbour distances in the cloud's (normalised) units.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial import cKDTree

DEFAULT_COVERAGE = 0.8  # share of the model's surface a scan is expected to see
_CHUNK = 100_000  # cloud points queried between two checkpoints (a 1M-point cloud takes seconds)


def fit_error(
    model_points: np.ndarray,
    pose: np.ndarray,
    cloud: np.ndarray,
    coverage: float = DEFAULT_COVERAGE,
    checkpoint: Callable[[], None] | None = None,
    model_tree: cKDTree | None = None,
) -> float:
    """Mean of the cloud->model mean distance and the trimmed model->cloud mean distance.

    checkpoint, when given, is called between chunks of the cloud; it raises to stop the work.
    model_tree: a KD-tree of model_points as given (unposed), or of a denser sampling of the same
    surface that model_points are drawn from (the cloud->model distances are then to that), kept by
    a caller that fits the same model again; the cloud is then searched in the model's frame (pose is
    a similarity: distances there are the cloud's divided by its scale), which spares building a
    tree of the posed model."""
    if not 0 < coverage <= 1:
        raise ValueError(f"coverage must be in (0, 1], got {coverage}")
    checkpoint = checkpoint or (lambda: None)
    points = np.asarray(model_points, dtype=np.float64)[:, :3]
    model = points @ pose[:3, :3].T + pose[:3, 3]
    cloud = np.asarray(cloud, dtype=np.float64)
    if model_tree is None:
        model_tree, to_model, scale = cKDTree(model), np.eye(4), 1.0
    else:
        to_model, scale = np.linalg.inv(pose), float(np.cbrt(np.linalg.det(pose[:3, :3])))
    cloud_to_model = np.empty(len(cloud))
    model_to_cloud = np.full(len(model), np.inf)
    # Chunk by chunk of the cloud; a model point's nearest cloud point is the nearest of the chunks'
    # nearest, so the distances are exactly those of one tree over the whole cloud.
    for start in range(0, len(cloud), _CHUNK):
        checkpoint()
        chunk = cloud[start : start + _CHUNK]
        moved = chunk @ to_model[:3, :3].T + to_model[:3, 3]
        cloud_to_model[start : start + len(chunk)] = model_tree.query(moved, workers=1)[0] * scale
        np.minimum(model_to_cloud, cKDTree(chunk).query(model, workers=1)[0], out=model_to_cloud)
    model_to_cloud = np.sort(model_to_cloud)
    kept = model_to_cloud[: max(1, int(round(coverage * len(model_to_cloud))))]
    return float((cloud_to_model.mean() + kept.mean()) / 2)
