"""The render service refuses costly or malformed requests, and survives a GL failure.

Real servers on loopback ports, real pyrender rendering, real meshes.
"""

from __future__ import annotations

import grpc
import numpy as np
import pytest
import trimesh

from cloudsketch.v1 import common_pb2, render_pb2, render_pb2_grpc
from services.core import convert, formats
from services.core.camera import Camera
from services.core.limits import Limits
from services.render import pyrender_renderer
from services.render.server import RenderService, load_config
from tests.integration.conftest import assert_health_and_reflection, channel_to, running  # noqa: F401

from .bad_input import BAD_CAMERAS, STATUS_FOR_LIMITS, instanced_glb, mesh_ref, refused, truncated_off

CHAIR = common_pb2.ModelRef(model_id="Chair/101")


@pytest.fixture(scope="module")
def render_address(psb_dir):
    with running(RenderService(load_config(port=0, model_dir=psb_dir))) as address:
        yield address


@pytest.fixture
def stub(render_address, channel_to):  # noqa: F811
    return render_pb2_grpc.RenderStub(channel_to(render_address))


def _camera(width: int, height: int) -> common_pb2.Camera:
    return convert.camera_to_proto(Camera.from_direction([0.3, 0.4, 1.0]).with_size(width, height))


def _renders(stub, model=CHAIR) -> None:
    """A valid render still works: the service is not left broken."""
    resp = stub.RenderViews(render_pb2.RenderViewsRequest(model=model, cameras=[_camera(128, 96)]), timeout=60)
    drawing = formats.load_image(resp.views[0].line_drawing.data)
    assert drawing.shape[:2] == (96, 128) and (drawing < 128).any()


def _contours(stub, **knobs) -> render_pb2.ExtractContoursResponse:
    return stub.ExtractContours(
        render_pb2.ExtractContoursRequest(model=CHAIR, camera=_camera(64, 64), **knobs), timeout=60
    )


# --- image size the GL driver cannot draw ------------------------------------------------------
def test_a_side_beyond_the_driver_is_refused_and_rendering_goes_on(stub, render_address, channel_to):  # noqa: F811
    # 20000 x 800 is within max_image_pixels (4096^2) but no renderbuffer can be that wide.
    refused(
        lambda: stub.RenderViews(render_pb2.RenderViewsRequest(model=CHAIR, cameras=[_camera(20000, 800)]), timeout=60),
        STATUS_FOR_LIMITS,
        "cameras[0].width",
        "20000",
        "max_image_side",
    )
    refused(
        lambda: stub.ExtractContours(
            render_pb2.ExtractContoursRequest(model=CHAIR, camera=_camera(800, 20000)), timeout=60
        ),
        STATUS_FOR_LIMITS,
        "camera.height",
        "20000",
    )
    refused(
        lambda: stub.RenderViews(
            render_pb2.RenderViewsRequest(model=CHAIR, view_set="opensse-102", width=20000, height=800), timeout=60
        ),
        STATUS_FOR_LIMITS,
        "width",
        "20000",
    )
    _renders(stub)
    assert_health_and_reflection(channel_to(render_address), "cloudsketch.v1.Render")


def test_the_renderer_recovers_when_gl_fails_anyway(psb_dir, monkeypatch, channel_to):  # noqa: F811
    # pyrender's GL path: a driver that claims no size limit, and limits that let 20000 px through,
    # so GL itself fails.
    monkeypatch.setattr(pyrender_renderer, "_driver_max_side", lambda offscreen: None)
    config = load_config(port=0, model_dir=psb_dir, renderer="pyrender", limits=Limits(max_image_side=100_000))
    with running(RenderService(config)) as address:
        stub = render_pb2_grpc.RenderStub(channel_to(address))
        _renders(stub)
        big = render_pb2.RenderViewsRequest(model=CHAIR, cameras=[_camera(20000, 800)])
        refused(lambda: stub.RenderViews(big, timeout=60), grpc.StatusCode.INTERNAL, "20000x800", "fresh GL context")
        _renders(stub)  # the same mesh again (it was cached in the failed context)
        assert len(_contours(stub).strokes.polylines) >= 1
        sphere = formats.export_mesh(trimesh.creation.icosphere(3), "ply")
        _renders(stub, mesh_ref(sphere, "ply"))


def test_the_raycast_renderers_own_maximum_bounds_the_service(psb_dir, channel_to):  # noqa: F811
    # Limits that would let 20000 px through: the service lowers them to what its renderer draws.
    config = load_config(port=0, model_dir=psb_dir, renderer="raycast", limits=Limits(max_image_side=100_000))
    with running(RenderService(config)) as address:
        stub = render_pb2_grpc.RenderStub(channel_to(address))
        big = render_pb2.RenderViewsRequest(model=CHAIR, cameras=[_camera(20000, 800)])
        refused(lambda: stub.RenderViews(big, timeout=60), STATUS_FOR_LIMITS, "20000", "max_image_side", within_s=5)
        _renders(stub)


# --- contour knobs -------------------------------------------------------------------------------
def test_median_ksize_is_bounded(stub):
    refused(
        lambda: _contours(stub, median_ksize=999999), STATUS_FOR_LIMITS, "median_ksize", "max_median_ksize", within_s=20
    )
    refused(lambda: _contours(stub, median_ksize=4), grpc.StatusCode.INVALID_ARGUMENT, "median_ksize", "odd")
    assert _contours(stub, median_ksize=Limits().max_median_ksize).image.width == 64


def test_threshold_is_a_gray_level(stub):
    refused(lambda: _contours(stub, threshold=256), grpc.StatusCode.INVALID_ARGUMENT, "threshold", "0-255")
    assert _contours(stub, threshold=255).image.width == 64


def test_line_width_is_bounded(stub):
    # OpenCV asserts past 32767 (an INTERNAL error before); far below that it is only slow.
    refused(lambda: _contours(stub, line_width=100000), STATUS_FOR_LIMITS, "line_width", "max_line_width")
    refused(lambda: _contours(stub, line_width=Limits().max_line_width + 1), STATUS_FOR_LIMITS, "line_width")
    resp = _contours(stub, line_width=Limits().max_line_width)
    assert resp.strokes.line_width == Limits().max_line_width


# --- view sets -------------------------------------------------------------------------------
def test_a_huge_fibonacci_view_set_is_refused_before_it_is_made(stub):
    # A 20-byte name asked for 2.5 M directions (2.5 GB and 43 s through the protos).
    refused(
        lambda: stub.GetViewSet(render_pb2.GetViewSetRequest(name="fibonacci-2500000"), timeout=30),
        STATUS_FOR_LIMITS,
        "fibonacci-2500000",
        "max_views_per_request",
        within_s=5,
    )
    refused(
        lambda: stub.RenderViews(render_pb2.RenderViewsRequest(model=CHAIR, view_set="fibonacci-2500000"), timeout=30),
        STATUS_FOR_LIMITS,
        "fibonacci-2500000",
        within_s=5,
    )
    assert len(stub.GetViewSet(render_pb2.GetViewSetRequest(name="fibonacci-512"), timeout=30).directions) == 512


# --- cameras -------------------------------------------------------------------------------------
@pytest.mark.parametrize("problem, field, camera", BAD_CAMERAS, ids=[c[0] for c in BAD_CAMERAS])
def test_non_finite_cameras_are_refused(stub, problem, field, camera):
    refused(
        lambda: stub.RenderViews(render_pb2.RenderViewsRequest(model=CHAIR, cameras=[camera]), timeout=30),
        grpc.StatusCode.INVALID_ARGUMENT,
        f"cameras[0].{field}",
    )
    refused(
        lambda: stub.ExtractContours(render_pb2.ExtractContoursRequest(model=CHAIR, camera=camera), timeout=30),
        grpc.StatusCode.INVALID_ARGUMENT,
        f"camera.{field}",
    )


# --- meshes --------------------------------------------------------------------------------------
def test_instanced_faces_count_before_the_scene_is_expanded(stub):
    data = instanced_glb(copies=150)  # ~0.4 MB, 3 M faces once each instance is placed
    assert len(data) < 1_000_000
    refused(
        lambda: stub.RenderViews(
            render_pb2.RenderViewsRequest(model=mesh_ref(data, "glb"), cameras=[_camera(64, 64)]), timeout=60
        ),
        grpc.StatusCode.RESOURCE_EXHAUSTED,
        "3072000",
        "max_mesh_faces",
        "every instance",
        within_s=5,
    )
    few = instanced_glb(copies=3, subdivisions=2)
    assert len(formats.load_mesh(few, fmt="glb").faces) == 3 * 320  # instances below the limit still load
    _renders(stub, mesh_ref(few, "glb"))


def test_a_truncated_off_is_refused(stub):
    refused(
        lambda: stub.RenderViews(
            render_pb2.RenderViewsRequest(model=mesh_ref(truncated_off(), "off"), cameras=[_camera(64, 64)]), timeout=30
        ),
        grpc.StatusCode.INVALID_ARGUMENT,
        "model.mesh",
        "truncated",
        "12 faces",
    )
    box = trimesh.creation.box()
    assert np.isclose(formats.load_mesh(formats.export_mesh(box, "off"), fmt="off").volume, box.volume)
