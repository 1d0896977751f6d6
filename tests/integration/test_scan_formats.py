"""Scanner files over gRPC: LAS, LAZ and E57 written by laspy and pye57, sent to a real Align
service and aligned; cut ones refused with INVALID_ARGUMENT naming the file format."""

from __future__ import annotations

import numpy as np
import pytest
from grpc import StatusCode

from cloudsketch.v1 import align_pb2, align_pb2_grpc, common_pb2
from services.align.sampling import sample_surface
from services.align.server import AlignService, load_config
from services.core import convert
from services.core.limits import Limits
from services.core.model_store import ModelStore

from ..unit.test_formats_scans import laspy_file, pye57_file, xyz
from .conftest import assert_status, running

SITE = np.array([512_300.0, 5_402_100.0, 310.0])  # UTM metres: the scan is in its own units
METRES = 2.5  # the chair's size on site


@pytest.fixture(scope="module")
def align_address(psb_dir):
    service = AlignService(load_config(port=0, model_dir=psb_dir, limits=Limits(max_points=50_000)))
    with running(service) as address:
        yield address


@pytest.fixture
def align_stub(align_address, channel_to):
    return align_pb2_grpc.AlignStub(channel_to(align_address))


@pytest.fixture(scope="module")
def chair_on_site(psb_dir):
    mesh, _ = ModelStore(psb_dir).load("Chair/101")
    pts, _ = sample_surface(mesh, 3000, seed=11)
    return pts * METRES + SITE


def _scan(fmt: str, points: np.ndarray, tmp_path) -> bytes:
    if fmt == "e57":
        return pye57_file(tmp_path, [{"data": xyz(points)}])
    return laspy_file(points, compress=fmt == "laz")


def _align(stub, data: bytes, fmt: str):
    return stub.Align(
        align_pb2.AlignRequest(
            cloud=common_pb2.PointCloud(data=data, format=fmt),
            normalize_cloud=True,
            model=common_pb2.ModelRef(model_id="Chair/101"),
        ),
        timeout=120,
    )


@pytest.mark.parametrize("fmt", ["las", "laz", "e57"])
def test_a_scanner_file_is_aligned(align_stub, chair_on_site, fmt, tmp_path):
    resp = _align(align_stub, _scan(fmt, chair_on_site, tmp_path), fmt)
    pose = convert.matrix_from_proto(resp.pose)
    # The cloud is the model, moved and scaled: once both are normalised the fit is near identity.
    assert np.degrees(np.arccos(np.clip((np.trace(pose[:3, :3]) - 1) / 2, -1, 1))) < 2.0
    assert resp.fitness > 0.9 and resp.inlier_rmse < 0.03


@pytest.mark.parametrize("fmt", ["las", "laz", "e57"])
def test_a_cut_scanner_file_is_invalid_argument(align_stub, chair_on_site, fmt, tmp_path):
    data = _scan(fmt, chair_on_site, tmp_path)
    for cut in (len(data) // 2, 200):
        with pytest.raises(Exception) as e:
            _align(align_stub, data[:cut], fmt)
        assert_status(e, StatusCode.INVALID_ARGUMENT, "cloud: ", fmt.upper()[:3])


def test_a_scan_over_the_limit_is_refused_from_its_header(align_stub, tmp_path):
    big = np.random.default_rng(0).normal(size=(50_001, 3)) + SITE
    with pytest.raises(Exception) as e:
        _align(align_stub, laspy_file(big, compress=True), "laz")
    assert_status(e, StatusCode.RESOURCE_EXHAUSTED, "50001", "50000")
