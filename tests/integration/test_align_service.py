"""The align service over gRPC: health, reflection, status codes, and ICP recovery."""

from __future__ import annotations

import numpy as np
import pytest
from grpc import StatusCode
from scipy.spatial.transform import Rotation

from cloudsketch.v1 import align_pb2, align_pb2_grpc, common_pb2
from services.align.sampling import sample_surface
from services.align.server import AlignService, load_config
from services.core import convert, formats
from services.core.limits import Limits
from services.core.model_store import ModelStore

from .conftest import assert_health_and_reflection, assert_status, running


@pytest.fixture(scope="module")
def align_address(psb_dir):
    service = AlignService(load_config(port=0, model_dir=psb_dir, limits=Limits(max_points=50_000)))
    with running(service) as address:
        yield address


def _stub(channel_to, address):
    return align_pb2_grpc.AlignStub(channel_to(address))


def _cloud_request(points, model_id="Chair/101", **kw):
    return align_pb2.AlignRequest(
        cloud=common_pb2.PointCloud(data=formats.export_point_cloud(points, "f32"), format="f32"),
        model=common_pb2.ModelRef(model_id=model_id),
        **kw,
    )


def test_health_and_reflection(align_address, channel_to):
    assert_health_and_reflection(channel_to(align_address), "cloudsketch.v1.Align")


def test_recovers_a_rigid_motion(align_address, channel_to, psb_dir):
    mesh, _ = ModelStore(psb_dir).load("Chair/101")
    rng = np.random.default_rng(3)
    pts, _ = sample_surface(mesh, 3000, seed=3)
    pts = pts + rng.normal(0, 0.01, pts.shape)
    truth = np.eye(4)
    truth[:3, :3] = Rotation.from_rotvec(
        np.radians(20) * np.array([0.3, 1, 0.2]) / np.linalg.norm([0.3, 1, 0.2])
    ).as_matrix()
    truth[:3, 3] = [0.05, -0.03, 0.04]
    cloud = pts @ truth[:3, :3].T + truth[:3, 3]
    resp = _stub(channel_to, align_address).Align(_cloud_request(cloud), timeout=60)
    pose = convert.matrix_from_proto(resp.pose)
    err_deg = np.degrees(Rotation.from_matrix(pose[:3, :3] @ truth[:3, :3].T).magnitude())
    assert err_deg < 2.0
    assert np.linalg.norm(pose[:3, 3] - truth[:3, 3]) < 0.02  # 1% of the unit sphere's diameter
    assert resp.fitness > 0.9 and resp.inlier_rmse < 0.03 and resp.iterations >= 1


def test_fit_error_on_fewer_samples_estimates_the_full_one_and_leaves_the_fit_alone(align_address, channel_to, psb_dir):
    """fit_error_samples measures the fit error on an even share of the model's samples (the session's
    re-ranking): the same ICP, a fit error close to the full one; 0 or more than there are: all."""
    stub = _stub(channel_to, align_address)
    for model_id, other in (("Chair/101", "Cup/21"), ("Vase/361", "Chair/101")):
        mesh, _ = ModelStore(psb_dir).load(model_id)
        cloud = sample_surface(mesh, 2000, seed=5)[0] + np.random.default_rng(5).normal(0, 0.01, (2000, 3))
        answers = {
            (target, n): stub.Align(
                _cloud_request(cloud, target, params=align_pb2.AlignParameters(fit_error_samples=n)), timeout=60
            )
            for target in (model_id, other)
            for n in (0, 2500, 1_000_000)
        }
        for target in (model_id, other):
            full, quick, beyond = (answers[target, n] for n in (0, 2500, 1_000_000))
            assert convert.matrix_from_proto(quick.pose).tolist() == convert.matrix_from_proto(full.pose).tolist()
            assert beyond.fit_error == full.fit_error
            assert abs(quick.fit_error - full.fit_error) < 0.1 * full.fit_error, (quick.fit_error, full.fit_error)
        assert answers[model_id, 2500].fit_error < answers[other, 2500].fit_error  # the right model still fits best


def test_status_codes(align_address, channel_to):
    stub = _stub(channel_to, align_address)
    good = np.random.default_rng(0).normal(size=(100, 3))
    with pytest.raises(Exception) as e:
        stub.Align(
            align_pb2.AlignRequest(
                cloud=common_pb2.PointCloud(data=b"\x00" * 13, format="f32"),
                model=common_pb2.ModelRef(model_id="Chair/101"),
            ),
            timeout=10,
        )
    assert_status(e, StatusCode.INVALID_ARGUMENT, "cloud")
    with pytest.raises(Exception) as e:
        stub.Align(_cloud_request(good, model_id="Chair/nope"), timeout=10)
    assert_status(e, StatusCode.NOT_FOUND, "Chair/nope")
    with pytest.raises(Exception) as e:
        stub.Align(_cloud_request(np.zeros((50_001, 3)) + np.arange(3)), timeout=10)
    assert_status(e, StatusCode.RESOURCE_EXHAUSTED, "50000")
    with pytest.raises(Exception) as e:
        stub.Align(_cloud_request(good, params=align_pb2.AlignParameters(method="magic")), timeout=10)
    assert_status(e, StatusCode.INVALID_ARGUMENT, "params: method must be one of")
    with pytest.raises(Exception) as e:
        stub.Align(
            _cloud_request(good, params=align_pb2.AlignParameters(method="point-to-plane", estimate_scale=True)),
            timeout=10,
        )
    assert_status(e, StatusCode.INVALID_ARGUMENT, "cannot estimate scale")
    bad_pose = align_pb2.AlignRequest(initial_pose=common_pb2.Matrix4(values=[1.0] * 15))
    bad_pose.MergeFrom(_cloud_request(good))
    with pytest.raises(Exception) as e:
        stub.Align(bad_pose, timeout=10)
    assert_status(e, StatusCode.INVALID_ARGUMENT, "initial_pose", "16 values")


@pytest.mark.parametrize("candidates", ["flip", "flip+roll"])
def test_from_view_can_try_the_front_back_flip(candidates, channel_to, psb_dir):
    """A contour cannot tell front from back: the truth here is the hit's view turned 180 degrees."""
    from services.align.initial_pose import initial_pose_from_views
    from services.core.camera import Camera

    mesh, _ = ModelStore(psb_dir).load("Chair/101")
    camera = Camera.from_direction([0.3, 0.4, 1.0])
    matched = np.array([0.2, 0.3, 0.93])
    up = camera.pose()[:3, 1]
    truth = np.eye(4)
    truth[:3, :3] = Rotation.from_rotvec(np.pi * up).as_matrix() @ initial_pose_from_views(matched, camera)[:3, :3]
    pts, _ = sample_surface(mesh, 3000, seed=5)
    cloud = pts @ truth[:3, :3].T
    req = _cloud_request(
        cloud,
        from_view=align_pb2.ViewCorrespondence(
            matched_view_direction=convert.vec3_to_proto(matched), sketch_camera=convert.camera_to_proto(camera)
        ),
    )
    with running(AlignService(load_config(port=0, model_dir=psb_dir, view_candidates=candidates))) as address:
        resp = _stub(channel_to, address).Align(req, timeout=60)
    pose = convert.matrix_from_proto(resp.pose)
    assert np.degrees(Rotation.from_matrix(pose[:3, :3] @ truth[:3, :3].T).magnitude()) < 2.0
    assert resp.fitness > 0.95
    used = convert.matrix_from_proto(resp.initial_pose)
    assert np.degrees(Rotation.from_matrix(used[:3, :3] @ truth[:3, :3].T).magnitude()) < 1.0  # the flipped start


def test_from_view_starts_from_the_rolled_view_camera(align_address, channel_to, psb_dir):
    """A hit found with the sketch turned (query turns) carries its view camera's turned up; ICP
    starts there: the sketch camera then sees the model as the turned view does."""
    from services.core.camera import Camera

    mesh, _ = ModelStore(psb_dir).load("Chair/101")
    camera = Camera.from_direction([0.3, 0.4, 1.0])
    matched = np.array([0.2, 0.3, 0.93])
    rolled = Camera.from_direction(matched).rolled(90)
    truth = np.eye(4)
    truth[:3, :3] = camera.view_matrix()[:3, :3].T @ rolled.view_matrix()[:3, :3]
    pts, _ = sample_surface(mesh, 3000, seed=5)
    cloud = pts @ truth[:3, :3].T
    req = _cloud_request(
        cloud,
        from_view=align_pb2.ViewCorrespondence(
            matched_view_direction=convert.vec3_to_proto(matched),
            sketch_camera=convert.camera_to_proto(camera),
            matched_view_up=convert.vec3_to_proto(rolled.up),
        ),
    )
    resp = _stub(channel_to, align_address).Align(req, timeout=60)
    used = convert.matrix_from_proto(resp.initial_pose)
    assert np.degrees(Rotation.from_matrix(used[:3, :3] @ truth[:3, :3].T).magnitude()) < 1e-3
    assert resp.fitness > 0.95
    req.from_view.matched_view_up.CopyFrom(common_pb2.Vec3())
    with pytest.raises(Exception) as e:
        _stub(channel_to, align_address).Align(req, timeout=60)
    assert_status(e, StatusCode.INVALID_ARGUMENT, "matched_view_up")


def test_unknown_view_candidates_stop_start_up():
    with pytest.raises(ValueError, match="view_candidates"):
        AlignService(load_config(port=0, view_candidates="everything"))
