"""The render service over gRPC with real pyrender rendering and real meshes."""

from __future__ import annotations

import cv2
import grpc
import numpy as np
import pytest
import trimesh

from cloudsketch.v1 import common_pb2, render_pb2, render_pb2_grpc
from services.core import convert, formats
from services.core.camera import Camera
from services.core.limits import Limits
from services.render.server import RenderService, load_config

from .conftest import assert_health_and_reflection, assert_status, running


@pytest.fixture(scope="module")
def render_address(psb_dir):
    limits = Limits(max_views_per_request=120, max_image_pixels=1024 * 1024)
    with running(RenderService(load_config(port=0, model_dir=psb_dir, limits=limits))) as address:
        yield address


@pytest.fixture
def stub(render_address, channel_to):
    return render_pb2_grpc.RenderStub(channel_to(render_address))


def _sphere_ref():
    data = formats.export_mesh(trimesh.creation.icosphere(4, radius=1.0), "ply")
    return common_pb2.ModelRef(mesh=common_pb2.Mesh(data=data, format="ply"))


def test_health_and_reflection(render_address, channel_to):
    assert_health_and_reflection(channel_to(render_address), "cloudsketch.v1.Render")


def test_render_views_of_the_opensse_set(stub):
    resp = stub.RenderViews(
        render_pb2.RenderViewsRequest(
            model=common_pb2.ModelRef(model_id="Chair/101"), view_set="opensse-102", skip_shaded=True
        ),
        timeout=120,
    )
    assert len(resp.views) == 102
    dirs = np.array([convert.vec3_from_proto(v.direction) for v in resp.views])
    assert len(np.unique(np.round(dirs, 4), axis=0)) == 102
    first = formats.load_image(resp.views[0].line_drawing.data)
    assert first.shape[:2] == (256, 256) and (first < 128).mean() > 0.01  # lines were drawn
    assert not resp.views[0].HasField("shaded")


def test_sphere_contours_match_its_silhouette(stub):
    cam = Camera.from_direction([0.2, 0.3, 1.0])
    resp = stub.ExtractContours(
        render_pb2.ExtractContoursRequest(model=_sphere_ref(), camera=convert.camera_to_proto(cam)), timeout=30
    )
    image = formats.load_image(resp.image.data)
    assert image.shape == (256, 256)
    # The unit sphere normalised stays a unit sphere: its outline is a circle of radius
    # H/2 / ortho_scale pixels around the centre.
    ys, xs = np.nonzero(image < 128)
    radii = np.hypot(xs + 0.5 - 128, ys + 0.5 - 128)
    expected = 128 / cam.ortho_scale
    assert np.abs(np.median(radii) - expected) < 2.0 and radii.min() > expected - 5
    assert len(resp.strokes.polylines) >= 1
    for p in resp.strokes.polylines:  # closed polylines: the last point repeats the first
        pts = np.asarray(p.points).reshape(-1, 2)
        assert p.closed and np.allclose(pts[0], pts[-1])
    outline = max(resp.strokes.polylines, key=lambda p: len(p.points))
    area = cv2.contourArea(np.asarray(outline.points, dtype=np.float32).reshape(-1, 2))
    assert abs(area / (np.pi * expected**2) - 1) < 0.05


def test_overlay_is_rgba_with_the_cloud(stub):
    pts = trimesh.creation.icosphere(3).vertices * 50 + 7  # the client's own units
    req = render_pb2.RenderOverlayRequest(
        cloud=common_pb2.PointCloud(data=formats.export_point_cloud(pts, "xyz"), format="xyz"),
        normalize_cloud=True,
        model=_sphere_ref(),
        camera=convert.camera_to_proto(Camera()),
    )
    image = formats.load_image(stub.RenderOverlay(req, timeout=30).image.data)
    assert image.shape == (256, 256, 4)
    assert image[..., 3].max() == 255 and image[0, 0, 3] == 0  # opaque points, transparent corner
    reds = (image[..., 0] > 180) & (image[..., 1] < 90)
    assert reds.sum() > 50


def test_view_set_directions(stub):
    resp = stub.GetViewSet(render_pb2.GetViewSetRequest(name="fibonacci-50"), timeout=5)
    assert len(resp.directions) == 50


def test_status_codes(stub):
    with pytest.raises(grpc.RpcError) as e:
        stub.RenderViews(render_pb2.RenderViewsRequest(model=common_pb2.ModelRef(model_id="Chair/none")), timeout=10)
    assert_status(e, grpc.StatusCode.NOT_FOUND, "Chair/none")
    garbled = common_pb2.ModelRef(mesh=common_pb2.Mesh(data=b"OFF\n3 1 0\n0 0 0\n1 1", format="off"))
    with pytest.raises(grpc.RpcError) as e:
        stub.RenderViews(render_pb2.RenderViewsRequest(model=garbled, view_set="fibonacci-2"), timeout=10)
    assert_status(e, grpc.StatusCode.INVALID_ARGUMENT, "model.mesh")
    with pytest.raises(grpc.RpcError) as e:
        stub.RenderViews(render_pb2.RenderViewsRequest(model=_sphere_ref(), view_set="fibonacci-121"), timeout=10)
    assert_status(e, grpc.StatusCode.RESOURCE_EXHAUSTED, "121", "120")
    big = convert.camera_to_proto(Camera(width=2048, height=1024))
    with pytest.raises(grpc.RpcError) as e:
        stub.ExtractContours(render_pb2.ExtractContoursRequest(model=_sphere_ref(), camera=big), timeout=10)
    assert_status(e, grpc.StatusCode.RESOURCE_EXHAUSTED, "camera.width*height")
    with pytest.raises(grpc.RpcError) as e:
        stub.ExtractContours(render_pb2.ExtractContoursRequest(model=_sphere_ref(), median_ksize=4), timeout=10)
    assert_status(e, grpc.StatusCode.INVALID_ARGUMENT, "median_ksize")
    with pytest.raises(grpc.RpcError) as e:
        stub.GetViewSet(render_pb2.GetViewSetRequest(name="dodecahedron"), timeout=10)
    assert_status(e, grpc.StatusCode.INVALID_ARGUMENT, "unknown view set")


def test_views_drawn_before_come_from_the_view_cache(psb_dir, channel_to):
    service = RenderService(load_config(port=0, model_dir=psb_dir, view_cache_size=8))
    servicer = service.bindings[0].servicer
    cams = [convert.camera_to_proto(Camera.from_direction(d).with_size(96, 96)) for d in ([0, 0, 1.0], [1.0, 0, 0])]
    chair = common_pb2.ModelRef(model_id="Chair/101")

    with running(service) as address:
        stub = render_pb2_grpc.RenderStub(channel_to(address))
        first = stub.RenderViews(render_pb2.RenderViewsRequest(model=chair, cameras=cams), timeout=120)
        assert len(servicer.views) == 2 and servicer.views.hits == 0
        again = stub.RenderViews(render_pb2.RenderViewsRequest(model=chair, cameras=cams[::-1]), timeout=120)
        assert servicer.views.hits == 2 and len(servicer.views) == 2  # both from the cache, none rendered
        assert [v.SerializeToString() for v in again.views] == [v.SerializeToString() for v in first.views[::-1]]

        turned = convert.matrix_to_proto(np.diag([-1.0, 1.0, -1.0, 1.0]))  # another pose: other views
        stub.RenderViews(render_pb2.RenderViewsRequest(model=chair, cameras=cams, pose=turned), timeout=120)
        lines = stub.RenderViews(
            render_pb2.RenderViewsRequest(model=chair, cameras=cams, skip_shaded=True), timeout=120
        )
        assert len(servicer.views) == 6 and servicer.views.hits == 2
        assert not lines.views[0].HasField("shaded") and first.views[0].HasField("shaded")
        assert lines.views[0].line_drawing == first.views[0].line_drawing


def test_the_view_cache_size_is_validated():
    with pytest.raises(ValueError, match="view_cache_size"):
        load_config(port=0, view_cache_size=-1)
