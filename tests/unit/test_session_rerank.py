"""Fused sketch-and-fit scores and the two-way fit error they use."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from services.align.fit import fit_error
from services.session.rerank import fused_scores, rerank_order


def test_fusion_is_a_weighted_sum_of_ratios_to_the_best():
    fused = fused_scores([0.8, 0.4], [0.04, 0.01], 0.5)
    assert fused.tolist() == pytest.approx([0.5 * 1.0 + 0.5 * 0.25, 0.5 * 0.5 + 0.5 * 1.0])
    assert rerank_order(fused) == [1, 0]


def test_weight_zero_keeps_the_sketch_order_and_one_is_the_fit_alone():
    scores, fits = [0.9, 0.8, 0.7], [0.05, 0.01, 0.02]
    assert rerank_order(fused_scores(scores, fits, 0.0)) == [0, 1, 2]
    assert rerank_order(fused_scores(scores, fits, 1.0)) == [1, 2, 0]


def test_ties_keep_the_sketch_order():
    assert rerank_order(fused_scores([0.5, 0.5, 0.5], [0.02, 0.02, 0.02], 0.5)) == [0, 1, 2]


def test_a_perfect_fit_does_not_divide_by_zero():
    fused = fused_scores([0.5, 0.6], [0.0, 0.01], 0.5)
    assert np.isfinite(fused).all() and rerank_order(fused) == [0, 1]


@pytest.mark.parametrize(
    "scores,fits,weight,match",
    [
        ([0.5], [0.01], 1.2, "weight"),
        ([0.5], [0.01], -0.1, "weight"),
        ([0.5, 0.4], [0.01], 0.5, "equal-length"),
        ([], [], 0.5, "non-empty"),
        ([0.5], [np.nan], 0.5, "finite"),
        ([0.5], [-1.0], 0.5, ">= 0"),
    ],
)
def test_bad_input_is_named(scores, fits, weight, match):
    with pytest.raises(ValueError, match=match):
        fused_scores(scores, fits, weight)


def _sphere_samples(n=4000, seed=0):
    pts, _ = trimesh.sample.sample_surface(trimesh.creation.icosphere(4, radius=0.5), n, seed=seed)
    return np.asarray(pts)


def test_fit_error_tolerates_a_missing_cap_but_not_extra_parts_or_an_offset():
    model = _sphere_samples(seed=1)
    cloud = _sphere_samples(seed=2)
    partial = cloud[cloud[:, 2] < np.quantile(cloud[:, 2], 0.8)]  # a 20% cap cut away
    eye = np.eye(4)
    assert fit_error(model, eye, partial) < 0.02  # sample spacing, about 0.03 here
    # A model twice the size of the cloud: both directions grow.
    big = eye.copy()
    big[:3, :3] *= 2
    assert fit_error(model, big, partial) > 0.2
    shifted = eye.copy()
    shifted[0, 3] = 0.1
    assert fit_error(model, shifted, partial) > 3 * fit_error(model, eye, partial)
    # Extra parts the scan lacks: a second sphere beside the first doubles the surface, so the
    # trimmed model->cloud term sees them though cloud->model does not.
    extra = np.vstack([model, model + [1.2, 0, 0]])
    assert fit_error(extra, eye, partial) > 5 * fit_error(model, eye, partial)


def test_fit_error_with_a_kept_model_tree_is_the_same_in_the_cloud_frame():
    """A kept KD-tree of the unposed samples searches the cloud moved into the model's frame: the
    same distances, for a pose with rotation, scale and translation."""
    model = _sphere_samples(seed=1)
    pose = np.eye(4)
    pose[:3, :3] = 1.3 * Rotation.from_rotvec([0.3, -1.1, 0.4]).as_matrix()
    pose[:3, 3] = [0.2, -0.1, 0.3]
    cloud = _sphere_samples(3000, seed=2) @ pose[:3, :3].T + pose[:3, 3] + 0.01
    tree = cKDTree(model)
    assert fit_error(model, pose, cloud, model_tree=tree) == pytest.approx(fit_error(model, pose, cloud), rel=1e-12)
    off = pose.copy()
    off[0, 3] += 0.2  # a worse pose: the same (larger) value either way
    assert fit_error(model, off, cloud, model_tree=tree) == pytest.approx(fit_error(model, off, cloud), rel=1e-12)


def test_fit_error_coverage_is_checked():
    with pytest.raises(ValueError, match="coverage"):
        fit_error(_sphere_samples(100), np.eye(4), _sphere_samples(100), coverage=0)
