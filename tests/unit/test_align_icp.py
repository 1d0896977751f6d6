"""Open3D ICP aligner: recovers known poses of real meshes from noisy, partial, sparse clouds."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from services.align.aligner import Aligner, AlignParams
from services.align.estimation import PointToPlane, PointToPoint
from services.align.open3d_icp import Open3dIcp
from services.align.sampling import choose_control_points, sample_surface
from services.core.geometry import normalize_mesh
from services.core.plugins import ALIGNERS, PluginError, create

MESHES = ["Chair/101.off", "FourLeg/381.off"]
NOISE = 0.01  # 1% of the unit bounding-sphere radius
MAX_ROT_DEG, MAX_TRANS = 2.0, 0.01  # acceptance: under 2 degrees and 1% of the size
SCALED = PointToPoint(scale=True)


@pytest.fixture(scope="module")
def models(psb_dir) -> dict:
    """name -> (normalised mesh, 10k surface samples with normals as (N, 6))."""
    out = {}
    for name in MESHES:
        path = psb_dir / name
        if not path.is_file():
            pytest.skip(f"real mesh not found at {path}")
        mesh, _ = normalize_mesh(trimesh.load(path, force="mesh"))
        pts, normals = sample_surface(mesh, 10_000, seed=1)
        out[name] = (mesh, np.hstack([pts, normals]))
    return out


def random_pose(rng, max_deg=30.0, min_deg=15.0, max_trans=0.1, scale=1.0) -> np.ndarray:
    axis = rng.normal(size=3)
    angle = np.radians(rng.uniform(min_deg, max_deg))
    direction = rng.normal(size=3)
    pose = np.eye(4)
    pose[:3, :3] = scale * Rotation.from_rotvec(angle * axis / np.linalg.norm(axis)).as_matrix()
    pose[:3, 3] = direction / np.linalg.norm(direction) * rng.uniform(0.5, 1.0) * max_trans
    return pose


def make_cloud(mesh, pose, seed, n=3000, noise=NOISE) -> np.ndarray:
    rng = np.random.default_rng(1000 + seed)
    pts, _ = sample_surface(mesh, n, seed=2000 + seed)
    return pts @ pose[:3, :3].T + pose[:3, 3] + rng.normal(0, noise, pts.shape)


def pose_errors(found: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
    """(rotation error in degrees, translation error, scale ratio found/truth)."""
    s_found, s_truth = np.cbrt(np.linalg.det(found[:3, :3])), np.cbrt(np.linalg.det(truth[:3, :3]))
    rel = (found[:3, :3] / s_found) @ (truth[:3, :3] / s_truth).T
    angle = np.degrees(Rotation.from_matrix(rel).magnitude())
    return angle, float(np.linalg.norm(found[:3, 3] - truth[:3, 3])), s_found / s_truth


def assert_recovered(result, truth, size=1.0):
    rot, trans, _ = pose_errors(result.pose, truth)
    assert rot < MAX_ROT_DEG, f"rotation error {rot:.3f} deg"
    assert trans < MAX_TRANS * size, f"translation error {trans:.4f}"


# --- acceptance -----------------------------------------------------------------------------
@pytest.mark.parametrize("name", MESHES)
@pytest.mark.parametrize("seed", range(5))
def test_recovers_a_30_degree_pose_from_a_noisy_3000_point_cloud(models, name, seed):
    mesh, samples = models[name]
    truth = random_pose(np.random.default_rng(seed))
    cloud = make_cloud(mesh, truth, seed)
    result = Open3dIcp().align(samples[:, :3], cloud, np.eye(4), AlignParams(seed=seed))
    assert_recovered(result, truth)
    assert result.fitness > 0.99  # every control point has surface nearby
    assert result.inlier_rmse < 2.5 * NOISE
    assert 1 <= result.iterations <= AlignParams().max_iterations


@pytest.mark.parametrize("seed", range(3))
def test_point_to_plane_recovers(models, seed):
    mesh, samples = models["Chair/101.off"]
    truth = random_pose(np.random.default_rng(seed))
    params = AlignParams(estimation=PointToPlane(), seed=seed)
    assert_recovered(Open3dIcp().align(samples, make_cloud(mesh, truth, seed), np.eye(4), params), truth)


def test_point_to_plane_estimates_model_normals_when_not_given(models):
    mesh, samples = models["FourLeg/381.off"]
    truth = random_pose(np.random.default_rng(11))
    params = AlignParams(estimation=PointToPlane())
    assert_recovered(Open3dIcp().align(samples[:, :3], make_cloud(mesh, truth, 11), np.eye(4), params), truth)


@pytest.mark.parametrize("seed", range(2))
def test_estimate_scale_recovers_a_1_2x_scale(models, seed):
    mesh, samples = models["Chair/101.off"]
    truth = random_pose(np.random.default_rng(seed), scale=1.2)
    cloud = make_cloud(mesh, truth, seed, noise=NOISE * 1.2)
    result = Open3dIcp().align(samples[:, :3], cloud, np.eye(4), AlignParams(estimation=SCALED, seed=seed))
    rot, trans, ratio = pose_errors(result.pose, truth)
    assert rot < MAX_ROT_DEG and trans < MAX_TRANS * 1.2
    assert ratio == pytest.approx(1.0, abs=0.01)
    assert result.inlier_rmse < 2.5 * NOISE * 1.2  # reported in cloud units


def test_a_scale_change_beyond_the_allowed_range_keeps_the_rigid_fit(models, monkeypatch):
    """A scaled fit that leaves SCALE_RANGE has collapsed onto part of a surface (normalised model
    and cloud of the right model differ some 10-30%): the rigid result is returned instead."""
    from services.align import open3d_icp

    mesh, samples = models["Chair/101.off"]
    truth = random_pose(np.random.default_rng(3), scale=1.2)
    cloud = make_cloud(mesh, truth, 3, noise=NOISE * 1.2)
    params = AlignParams(estimation=SCALED, seed=3)
    monkeypatch.setattr(open3d_icp, "SCALE_RANGE", (0.95, 1.05))  # 1/1.2 is outside
    result = Open3dIcp().align(samples[:, :3], cloud, np.eye(4), params)
    assert np.cbrt(np.linalg.det(result.pose[:3, :3])) == pytest.approx(1.0, abs=1e-6)
    assert result.fitness > 0.5 and result.iterations > 0


def test_partial_cloud_with_a_20_percent_cap_cut_away_still_aligns(models):
    mesh, samples = models["Chair/101.off"]
    rng = np.random.default_rng(4)
    truth = random_pose(rng, min_deg=30.0)
    cloud = make_cloud(mesh, truth, 4)
    direction = rng.normal(size=3)
    height = cloud @ (direction / np.linalg.norm(direction))
    partial = cloud[height < np.quantile(height, 0.8)]
    result = Open3dIcp().align(samples[:, :3], partial, np.eye(4), AlignParams())
    assert_recovered(result, truth)
    assert result.fitness > 0.99  # the cloud-to-model direction does not punish the missing cap


def test_coarse_to_fine_widens_the_basin(models):
    """From 50 degrees off (this pose, this chair), single-stage ICP at 0.1 falls into a wrong
    minimum; the default 4x, 2x, 1x distance schedule does not."""
    mesh, samples = models["Chair/101.off"]
    truth = random_pose(np.random.default_rng(3), min_deg=50.0, max_deg=50.0)
    cloud = make_cloud(mesh, truth, 3)
    params = AlignParams(seed=3)
    single = Open3dIcp(stages=(1.0,)).align(samples[:, :3], cloud, np.eye(4), params)
    assert pose_errors(single.pose, truth)[0] > 10.0
    assert_recovered(Open3dIcp().align(samples[:, :3], cloud, np.eye(4), params), truth)


# --- the control points and determinism -----------------------------------------------------
def test_fewer_than_2000_points_uses_them_all(models):
    """With every point used, the control-point seed cannot change anything."""
    mesh, samples = models["FourLeg/381.off"]
    truth = random_pose(np.random.default_rng(2))
    cloud = make_cloud(mesh, truth, 2, n=800)
    a = Open3dIcp().align(samples[:, :3], cloud, np.eye(4), AlignParams(seed=1))
    b = Open3dIcp().align(samples[:, :3], cloud, np.eye(4), AlignParams(seed=2))
    assert np.allclose(a.pose, b.pose, rtol=0, atol=1e-12)
    assert round(a.fitness * 800) == pytest.approx(a.fitness * 800)  # a fraction of all 800
    assert_recovered(a, truth)


def test_seeded_alignment_is_deterministic_and_the_seed_picks_the_points(models):
    mesh, samples = models["Chair/101.off"]
    cloud = make_cloud(mesh, random_pose(np.random.default_rng(3)), 3)
    runs = [Open3dIcp().align(samples[:, :3], cloud, np.eye(4), AlignParams(seed=s)) for s in (5, 5, 6)]
    # Open3D sums over threads (OpenMP), so repeat runs may differ in the last bits only.
    assert np.allclose(runs[0].pose, runs[1].pose, rtol=0, atol=1e-12)
    assert runs[0].fitness == runs[1].fitness and runs[0].iterations == runs[1].iterations
    assert runs[0].inlier_rmse == pytest.approx(runs[1].inlier_rmse, rel=1e-12)
    assert not np.allclose(runs[0].pose, runs[2].pose, rtol=0, atol=1e-9)


def test_iterations_are_real_and_match_one_open3d_call(models):
    """Single stage, stepping one iteration at a time, must reproduce one registration_icp call
    that stops by itself after exactly the reported number of iterations."""
    mesh, samples = models["Chair/101.off"]
    truth = random_pose(np.random.default_rng(8))
    cloud = make_cloud(mesh, truth, 8)
    params = AlignParams(seed=8)
    result = Open3dIcp(stages=(1.0,)).align(samples[:, :3], cloud, np.eye(4), params)
    assert 1 < result.iterations < params.max_iterations
    reg = o3d.pipelines.registration
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(choose_control_points(cloud, 2000, 8)))
    tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(samples[:, :3]))

    def icp(max_iteration):
        criteria = reg.ICPConvergenceCriteria(params.relative_fitness, params.relative_rmse, max_iteration)
        return reg.registration_icp(
            src,
            tgt,
            params.max_correspondence_distance,
            np.eye(4),
            reg.TransformationEstimationPointToPoint(),
            criteria,
        )

    full = icp(params.max_iterations)  # stops on its own convergence test
    assert np.allclose(np.linalg.inv(full.transformation), result.pose, atol=1e-9)
    assert np.allclose(icp(result.iterations).transformation, full.transformation, atol=1e-12)
    assert not np.allclose(icp(result.iterations - 1).transformation, full.transformation, atol=1e-12)
    assert result.fitness == pytest.approx(full.fitness)
    assert result.inlier_rmse == pytest.approx(full.inlier_rmse)


@pytest.mark.parametrize("stages", [(1.0,), (4.0, 2.0, 1.0)])
def test_max_iterations_caps_all_stages_together(models, stages):
    mesh, samples = models["Chair/101.off"]
    cloud = make_cloud(mesh, random_pose(np.random.default_rng(0)), 0)
    result = Open3dIcp(stages=stages).align(samples[:, :3], cloud, np.eye(4), AlignParams(max_iterations=5))
    assert 1 <= result.iterations <= 5


def test_returned_pose_maps_model_into_cloud_coordinates():
    """Synthetic, exact: a noiseless cloud of the model moved by a pure translation."""
    rng = np.random.default_rng(0)
    model = rng.uniform(-0.5, 0.5, size=(4000, 3)) * [1.0, 0.6, 0.3]
    truth = np.eye(4)
    truth[:3, 3] = [0.03, -0.02, 0.01]
    result = Open3dIcp().align(model, model[:2500] + truth[:3, 3], np.eye(4), AlignParams())
    assert np.allclose(result.pose, truth, atol=1e-6)
    assert result.inlier_rmse < 1e-6 and result.fitness == 1.0


# --- validation and the plugin --------------------------------------------------------------
GOOD = np.random.default_rng(0).normal(size=(50, 3))


def _with(value, row=0, col=0):
    bad = GOOD.copy()
    bad[row, col] = value
    return bad


def _pose(a):
    m = np.eye(4)
    m[:3, :3] = a
    return m


@pytest.mark.parametrize(
    "model, cloud, match",
    [
        (GOOD, np.zeros((0, 3)), "cloud_points needs at least 3 points"),
        (np.zeros((0, 3)), GOOD, "model_points needs at least 3 points"),
        (GOOD, _with(np.nan), "cloud_points contains NaN"),
        (_with(np.inf), GOOD, "model_points contains NaN or infinite"),
        (GOOD, GOOD[:, :2], r"cloud_points must be \(N, 3\)"),
        (GOOD[:, :2], GOOD, r"model_points must be \(N, 3\) or \(N, 6\)"),
    ],
)
def test_bad_points_raise(model, cloud, match):
    with pytest.raises(ValueError, match=match):
        Open3dIcp().align(model, cloud, np.eye(4), AlignParams())


@pytest.mark.parametrize(
    "pose, match",
    [
        (np.eye(3), "must be 4x4"),
        (_pose(np.full((3, 3), np.nan)), "NaN"),
        (_pose(np.diag([1.0, 1.0, -1.0])), "determinant"),
        (_pose(np.diag([1.2, 1.2, 1.2])), "scale 1.2"),
        (_pose([[1.0, 0.3, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), "sheared"),
        (np.vstack([np.eye(4)[:3], [0.1, 0, 0, 1]]), "bottom row"),
    ],
)
def test_bad_init_pose_raises(pose, match):
    with pytest.raises(ValueError, match=match):
        Open3dIcp().align(GOOD, GOOD, pose, AlignParams())


def test_uniform_scale_init_is_accepted_with_a_scaled_estimation():
    result = Open3dIcp().align(GOOD, GOOD * 1.2, _pose(np.eye(3) * 1.2), AlignParams(estimation=SCALED))
    assert np.isfinite(result.pose).all()
    with pytest.raises(ValueError, match="sheared"):
        Open3dIcp().align(GOOD, GOOD, _pose(np.diag([1.0, 1.2, 1.0])), AlignParams(estimation=SCALED))


@pytest.mark.parametrize(
    "params, match",
    [
        (AlignParams(estimation="point-to-point"), "params.estimation"),
        (AlignParams(max_iterations=0), "params.max_iterations"),
        (AlignParams(control_points=2), "params.control_points"),
        (AlignParams(max_correspondence_distance=0.0), "params.max_correspondence_distance"),
        (AlignParams(relative_rmse=-1.0), "params.relative"),
    ],
)
def test_bad_params_raise(params, match):
    with pytest.raises(ValueError, match=match):
        Open3dIcp().align(GOOD, GOOD, np.eye(4), params)


@pytest.mark.parametrize("stages", [(), (2.0,), (1.0, 2.0), (4.0, 4.0, 1.0)])
def test_bad_stages_raise(stages):
    with pytest.raises(ValueError, match="stages"):
        Open3dIcp(stages=stages)


def test_found_through_its_entry_point():
    try:
        aligner = create(ALIGNERS, "open3d-icp", Aligner)
    except PluginError as exc:  # the project is not pip-installed in this environment
        pytest.skip(str(exc))
    assert isinstance(aligner, Open3dIcp) and aligner.name == "open3d-icp"


def test_a_models_target_is_built_once_and_gives_the_same_fit_again(models):
    mesh, samples = models["Chair/101.off"]
    truth = random_pose(np.random.default_rng(9))
    icp, params = Open3dIcp(), AlignParams(seed=9, estimation=SCALED)
    first = icp.align(samples, make_cloud(mesh, truth, 9), np.eye(4), params)
    again = icp.align(samples.copy(), make_cloud(mesh, truth, 9), np.eye(4), params)  # equal contents, new array
    assert (icp._targets.misses, icp._targets.hits) == (1, 1)
    assert np.array_equal(first.pose, again.pose) and first.inlier_rmse == again.inlier_rmse
    other = samples.copy()
    other[0, 0] += 1e-3
    icp.align(other, make_cloud(mesh, truth, 9), np.eye(4), params)
    assert icp._targets.misses == 2  # other contents, another target
