"""Every RPC of the four services x every class of bad input: a specific status (never INTERNAL or
UNKNOWN), an answer in bounded time (relative to a valid call of the same method), and the service
still serving a valid call afterwards. Real servers on loopback ports, real signed tokens.

Requests go out as bytes (the generic unary_unary with no serializer), so a case may send bytes no
generated stub would: malformed messages, the wire form of a negative number in an unsigned field.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass

import grpc
import numpy as np
import pytest
import trimesh

from clients.cli.stack import run_stack
from clients.cli.up import ORDER, stack_overrides
from cloudsketch.v1 import align_pb2, common_pb2, render_pb2, retrieval_pb2, session_pb2
from services.align.sampling import sample_surface
from services.core import convert, formats
from services.core.camera import Camera
from services.core.client import make_channel
from services.core.limits import Limits
from services.core.model_store import ModelStore
from tests.chaos.figures import record
from tests.tokens import token_for

PACKAGE = "cloudsketch.v1"
SERVICE_OF = {"render": "Render", "retrieval": "Retrieval", "align": "Align", "session": "Session"}
NEVER = {grpc.StatusCode.INTERNAL, grpc.StatusCode.UNKNOWN}
TIME_FACTOR, TIME_SLACK_S = 20.0, 10.0  # a bad input may take 20 valid calls' time, plus parsing what it sent
LIMIT_BEING_ADDED = "limit being added"
LIMITS = Limits()
U32_MINUS_ONE = 2**32 - 1  # what -1 becomes in a uint32 field
HUGE_VIEW_SET = "fibonacci-100000"  # far over max_views_per_request, yet quick to compute where nothing refuses it

OK, INVALID, NOT_FOUND, EXHAUSTED = (
    grpc.StatusCode.OK,
    grpc.StatusCode.INVALID_ARGUMENT,
    grpc.StatusCode.NOT_FOUND,
    grpc.StatusCode.RESOURCE_EXHAUSTED,
)
PRECONDITION, DENIED, UNAUTH = (
    grpc.StatusCode.FAILED_PRECONDITION,
    grpc.StatusCode.PERMISSION_DENIED,
    grpc.StatusCode.UNAUTHENTICATED,
)


# --- inputs -----------------------------------------------------------------------------------------
def _cloud(points) -> common_pb2.PointCloud:
    return common_pb2.PointCloud(
        data=formats.export_point_cloud(np.asarray(points, dtype=np.float32), "f32"), format="f32"
    )


def _sphere_points(n: int, seed: int = 0) -> np.ndarray:
    pts = np.random.default_rng(seed).normal(size=(n, 3))
    return pts / np.linalg.norm(pts, axis=1, keepdims=True)


def _big_mesh_ply(faces: int) -> bytes:
    """A binary PLY with few vertices and `faces` triangles (over max_mesh_faces when faces is)."""
    verts = np.random.default_rng(0).normal(size=(64, 3)).astype("<f4")
    tris = np.random.default_rng(1).integers(0, 64, size=(faces, 3)).astype("<i4")
    header = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(verts)}\nproperty float x\n"
        f"property float y\nproperty float z\nelement face {faces}\nproperty list uchar int vertex_indices\n"
        "end_header\n"
    ).encode()
    body = np.empty(faces, dtype=[("n", "u1"), ("v", "<i4", 3)])
    body["n"], body["v"] = 3, tris
    return header + verts.tobytes() + body.tobytes()


def _mesh(data: bytes, fmt: str) -> common_pb2.ModelRef:
    return common_pb2.ModelRef(mesh=common_pb2.Mesh(data=data, format=fmt))


BOX_OFF = formats.export_mesh(trimesh.creation.box(extents=(1.0, 0.5, 0.3)), "off")
BAD_PLY = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n1 2\n"
BAD_PNG = b"\x89PNG\r\n\x1a\n" + b"\x00" * 64
TRUNCATED_OFF = BOX_OFF[: len(BOX_OFF) // 2]


def _camera(size: int = 64, **over) -> common_pb2.Camera:
    cam = convert.camera_to_proto(Camera.from_direction([0.3, 0.4, 1.0]).with_size(size, size))
    for k, v in over.items():
        setattr(cam.look_at.eye, k, v)
    return cam


NAN_CAMERA = _camera(x=float("nan"))


def _huge_camera() -> common_pb2.Camera:
    cam = _camera()
    cam.width = cam.height = U32_MINUS_ONE
    return cam


# --- the stack and a valid request for every RPC -----------------------------------------------------
@dataclass
class Ctx:
    addresses: dict
    model_id: str
    sketch: bytes
    session_id: str  # alice's: a cloud, one iteration, a chosen model
    bare_session: str  # alice's: no iteration yet
    cloud: common_pb2.PointCloud
    scratch_session: str = ""  # alice's: where the valid SubmitSketch adds its iterations


def _stub_call(address: str, method: str, payload: bytes, token: str, timeout: float = 120):
    with make_channel(address, token=token) as ch:
        return ch.unary_unary(method)(payload, timeout=timeout)


def _path(service: str, method: str) -> str:
    return f"/{PACKAGE}.{SERVICE_OF[service]}/{method}"


FIRST_SKETCH = "first-sketch"  # the request_id of the SubmitSketch that gives ctx's session its iteration
TOKENS = {"alice": token_for("alice"), "bob": token_for("bob"), "admin": token_for("root", "admin"), "none": ""}


@pytest.fixture(scope="module")
def ctx(models_dir, index_dir, tmp_path_factory):
    root = tmp_path_factory.mktemp("matrix")  # AddModels writes: to copies, never the shared cache
    models, index = root / "models", root / "index"
    shutil.copytree(models_dir, models)
    shutil.copytree(index_dir, index)
    with run_stack(ORDER, overrides=stack_overrides(models, index, None)) as stack:
        store = ModelStore(models)
        model_id = store.list_models()[0].id
        mesh, _ = store.load(model_id)
        points, _ = sample_surface(mesh, 3000, seed=2)
        cam = Camera.from_direction([0.3, 0.4, 1.0])
        views = render_pb2.RenderViewsResponse.FromString(
            _stub_call(
                stack.addresses["render"],
                _path("render", "RenderViews"),
                render_pb2.RenderViewsRequest(
                    model=common_pb2.ModelRef(model_id=model_id),
                    cameras=[convert.camera_to_proto(cam)],
                    skip_shaded=True,
                ).SerializeToString(),
                TOKENS["alice"],
            )
        )
        sketch = views.views[0].line_drawing.data
        c = Ctx(stack.addresses, model_id, sketch, "", "", _cloud(points))

        def session(method, request):
            return _stub_call(
                c.addresses["session"], _path("session", method), request.SerializeToString(), TOKENS["alice"]
            )

        c.session_id = session_pb2.SessionInfo.FromString(
            session("CreateSession", session_pb2.CreateSessionRequest(cloud=c.cloud))
        ).session_id
        session(
            "SubmitSketch",
            session_pb2.SubmitSketchRequest(
                session_id=c.session_id,
                camera=convert.camera_to_proto(cam),
                k=2,
                sketch=common_pb2.Image(data=sketch, format="png"),
                request_id=FIRST_SKETCH,
            ),
        )
        session("ChooseModel", session_pb2.ChooseModelRequest(session_id=c.session_id, iteration=-1, hit_index=0))
        c.bare_session, c.scratch_session = (
            session_pb2.SessionInfo.FromString(session("CreateSession", session_pb2.CreateSessionRequest())).session_id
            for _ in range(2)
        )
        yield c


def _align_valid(c: Ctx) -> align_pb2.AlignRequest:
    return align_pb2.AlignRequest(
        cloud=c.cloud, model=common_pb2.ModelRef(model_id=c.model_id), initial_pose=convert.matrix_to_proto(np.eye(4))
    )


_added = iter(range(10**6))


def _new_model_request(**over) -> retrieval_pb2.AddModelsRequest:
    fields = {"category": "Plank", "name": f"p{next(_added)}", "mesh": common_pb2.Mesh(data=BOX_OFF, format="off")}
    return retrieval_pb2.AddModelsRequest(models=[retrieval_pb2.NewModel(**{**fields, **over})])


# method -> (token, a valid request): the baseline time, and the check that the service still serves.
VALID: dict[tuple[str, str], tuple[str, Callable[[Ctx], object]]] = {
    ("render", "RenderViews"): (
        "alice",
        lambda c: render_pb2.RenderViewsRequest(model=common_pb2.ModelRef(model_id=c.model_id), cameras=[_camera()]),
    ),
    ("render", "ExtractContours"): (
        "alice",
        lambda c: render_pb2.ExtractContoursRequest(model=common_pb2.ModelRef(model_id=c.model_id), camera=_camera()),
    ),
    ("render", "RenderOverlay"): (
        "alice",
        lambda c: render_pb2.RenderOverlayRequest(
            cloud=c.cloud, model=common_pb2.ModelRef(model_id=c.model_id), camera=_camera()
        ),
    ),
    ("render", "GetViewSet"): ("alice", lambda c: render_pb2.GetViewSetRequest()),
    ("render", "DescribeModels"): (
        "alice",
        lambda c: render_pb2.DescribeModelsRequest(
            models=[common_pb2.ModelRef(model_id=c.model_id)], view_set="fibonacci-2", descriptor="galif-bof"
        ),
    ),
    ("retrieval", "Search"): (
        "alice",
        lambda c: retrieval_pb2.SearchRequest(sketch=common_pb2.Image(data=c.sketch), k=2),
    ),
    ("retrieval", "AddModels"): ("admin", lambda c: _new_model_request()),
    ("retrieval", "GetIndexInfo"): ("alice", lambda c: retrieval_pb2.GetIndexInfoRequest()),
    ("align", "Align"): ("alice", _align_valid),
    ("session", "CreateSession"): ("alice", lambda c: session_pb2.CreateSessionRequest(cloud=c.cloud)),
    ("session", "GetSession"): ("alice", lambda c: session_pb2.GetSessionRequest(session_id=c.session_id)),
    ("session", "SubmitSketch"): (
        "alice",
        lambda c: session_pb2.SubmitSketchRequest(
            session_id=c.scratch_session, camera=_camera(), k=2, sketch=common_pb2.Image(data=c.sketch, format="png")
        ),
    ),
    ("session", "ChooseModel"): (
        "alice",
        lambda c: session_pb2.ChooseModelRequest(session_id=c.session_id, iteration=0, hit_index=0),
    ),
    ("session", "ExtractContours"): ("alice", lambda c: session_pb2.SessionContoursRequest(session_id=c.session_id)),
    ("session", "Revert"): ("alice", lambda c: session_pb2.RevertRequest(session_id=c.session_id, iteration=0)),
    ("session", "ListIterations"): ("alice", lambda c: session_pb2.ListIterationsRequest(session_id=c.session_id)),
    ("session", "GetProgress"): (
        "alice",
        lambda c: session_pb2.GetProgressRequest(session_id=c.session_id, request_id=FIRST_SKETCH),
    ),
    ("session", "Export"): ("alice", lambda c: session_pb2.ExportRequest(session_id=c.session_id, format="obj")),
    ("session", "DeleteSession"): (
        "alice",
        lambda c: session_pb2.DeleteSessionRequest(
            session_id=session_pb2.SessionInfo.FromString(
                _stub_call(
                    c.addresses["session"],
                    _path("session", "CreateSession"),
                    session_pb2.CreateSessionRequest().SerializeToString(),
                    TOKENS["alice"],
                )
            ).session_id
        ),
    ),
}


def _small_align(c: Ctx) -> align_pb2.AlignRequest:
    return align_pb2.AlignRequest(
        cloud=_cloud(_sphere_points(200)),
        params=align_pb2.AlignParameters(max_iterations=5),
        model=_mesh(formats.export_mesh(trimesh.creation.icosphere(2), "ply"), "ply"),
    )


# The cheap valid call that shows a service still serves after a bad request.
STILL_SERVES = {
    "render": ("alice", lambda c: render_pb2.GetViewSetRequest(), "GetViewSet"),
    "retrieval": ("alice", lambda c: retrieval_pb2.GetIndexInfoRequest(), "GetIndexInfo"),
    "align": ("alice", _small_align, "Align"),
    "session": ("alice", lambda c: session_pb2.GetSessionRequest(session_id=c.session_id), "GetSession"),
}


# --- the bad inputs ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    service: str
    method: str
    kind: str  # the bad-input class
    build: Callable[[Ctx], object]  # -> a message, or bytes sent as they are
    code: grpc.StatusCode
    token: str = "alice"
    xfail: bool = False  # a limit another change adds


def _ses(method: str, kind: str, build, code, **kw) -> Case:
    return Case("session", method, kind, build, code, **kw)


SESSION_ID_METHODS = {
    "GetSession": lambda sid: session_pb2.GetSessionRequest(session_id=sid),
    "SubmitSketch": lambda sid: session_pb2.SubmitSketchRequest(
        session_id=sid, camera=_camera(), k=2, sketch=common_pb2.Image(data=b"x")
    ),
    "ChooseModel": lambda sid: session_pb2.ChooseModelRequest(session_id=sid, hit_index=0),
    "ExtractContours": lambda sid: session_pb2.SessionContoursRequest(session_id=sid),
    "Revert": lambda sid: session_pb2.RevertRequest(session_id=sid, iteration=0),
    "ListIterations": lambda sid: session_pb2.ListIterationsRequest(session_id=sid),
    "GetProgress": lambda sid: session_pb2.GetProgressRequest(session_id=sid, request_id=FIRST_SKETCH),
    "Export": lambda sid: session_pb2.ExportRequest(session_id=sid, format="obj"),
    "DeleteSession": lambda sid: session_pb2.DeleteSessionRequest(session_id=sid),
}


def _session_cases() -> list[Case]:
    cases = []
    for method, req in SESSION_ID_METHODS.items():
        cases += [
            _ses(method, "empty", lambda c, req=req: req(""), INVALID),
            _ses(method, "wrong type of id", lambda c, req=req: req("../etc/passwd:blob"), INVALID),
            _ses(method, "wrong type of id (a model id)", lambda c, req=req: req(c.model_id), INVALID),
            _ses(method, "unknown id", lambda c, req=req: req("0" * 32), NOT_FOUND),
            _ses(method, "another user's session", lambda c, req=req: req(c.session_id), NOT_FOUND, token="bob"),
        ]
    sketch = lambda c, **kw: session_pb2.SubmitSketchRequest(  # noqa: E731
        session_id=c.scratch_session, **{"camera": _camera(), "k": 2, **kw}
    )
    png = lambda c: common_pb2.Image(data=c.sketch, format="png")  # noqa: E731
    big_png = formats.encode_png(np.zeros((4200, 4200), dtype=np.uint8))
    cases += [
        _ses(
            "GetProgress",
            "wrong type of id (request)",
            lambda c: session_pb2.GetProgressRequest(session_id=c.session_id, request_id="a b:c"),
            INVALID,
        ),
        _ses(
            "GetProgress",
            "unknown id (request)",
            lambda c: session_pb2.GetProgressRequest(session_id=c.session_id, request_id="never-sent"),
            NOT_FOUND,
        ),
        _ses(
            "SubmitSketch",
            "wrong type of id (request)",
            lambda c: sketch(c, sketch=png(c), request_id="a b:c"),
            INVALID,
        ),
        _ses(
            "CreateSession",
            "malformed PLY",
            lambda c: session_pb2.CreateSessionRequest(cloud=common_pb2.PointCloud(data=BAD_PLY, format="ply")),
            INVALID,
        ),
        _ses(
            "CreateSession",
            "oversized cloud",
            lambda c: session_pb2.CreateSessionRequest(cloud=_cloud(_sphere_points(LIMITS.max_points + 1))),
            EXHAUSTED,
        ),
        _ses(
            "CreateSession",
            "NaN fields",
            lambda c: session_pb2.CreateSessionRequest(cloud=_cloud(np.full((100, 3), np.nan))),
            INVALID,
        ),
        _ses(
            "CreateSession",
            "missing required field (data)",
            lambda c: session_pb2.CreateSessionRequest(cloud=common_pb2.PointCloud(format="ply")),
            INVALID,
        ),
        _ses(
            "CreateSession",
            "bad enum (format)",
            lambda c: session_pb2.CreateSessionRequest(cloud=common_pb2.PointCloud(data=b"1 2 3\n", format="dwg")),
            INVALID,
        ),
        _ses(
            "CreateSession",
            "1-point cloud",
            lambda c: session_pb2.CreateSessionRequest(cloud=_cloud(np.zeros((1, 3)))),
            INVALID,
        ),
        _ses("SubmitSketch", "missing required field (drawing)", lambda c: sketch(c), INVALID),
        _ses("SubmitSketch", "malformed PNG", lambda c: sketch(c, sketch=common_pb2.Image(data=BAD_PNG)), INVALID),
        _ses("SubmitSketch", "oversized image", lambda c: sketch(c, sketch=common_pb2.Image(data=big_png)), EXHAUSTED),
        _ses("SubmitSketch", "huge k", lambda c: sketch(c, sketch=png(c), k=U32_MINUS_ONE), EXHAUSTED),
        _ses(
            "SubmitSketch",
            "NaN fields (camera)",
            lambda c: sketch(c, sketch=png(c), camera=NAN_CAMERA),
            INVALID,
        ),
        _ses(
            "SubmitSketch",
            "negative size (strokes)",
            lambda c: sketch(
                c,
                strokes=common_pb2.Strokes(
                    polylines=[common_pb2.Polyline(points=[0, 0, 5, 5])], width=U32_MINUS_ONE, height=U32_MINUS_ONE
                ),
            ),
            EXHAUSTED,
        ),
        _ses(
            "SubmitSketch",
            "NaN fields (strokes)",
            lambda c: sketch(
                c,
                strokes=common_pb2.Strokes(
                    polylines=[common_pb2.Polyline(points=[0, float("nan"), 5, 5])], width=64, height=64
                ),
            ),
            INVALID,
        ),
        _ses("SubmitSketch", "nothing to reuse", lambda c: sketch(c, reuse_contours=True), PRECONDITION),
        _ses(
            "ChooseModel",
            "no iteration yet",
            lambda c: session_pb2.ChooseModelRequest(session_id=c.bare_session),
            PRECONDITION,
        ),
        _ses(
            "ChooseModel",
            "huge index",
            lambda c: session_pb2.ChooseModelRequest(session_id=c.session_id, hit_index=U32_MINUS_ONE),
            INVALID,
        ),
        _ses(
            "ChooseModel",
            "unknown iteration",
            lambda c: session_pb2.ChooseModelRequest(session_id=c.session_id, iteration=10**6),
            NOT_FOUND,
        ),
        _ses(
            "ExtractContours",
            "NaN fields (camera)",
            lambda c: session_pb2.SessionContoursRequest(session_id=c.session_id, camera=NAN_CAMERA),
            INVALID,
        ),
        _ses(
            "ExtractContours",
            "negative size (camera)",
            lambda c: session_pb2.SessionContoursRequest(session_id=c.session_id, camera=_huge_camera()),
            EXHAUSTED,
        ),
        _ses(
            "Revert",
            "unknown iteration",
            lambda c: session_pb2.RevertRequest(session_id=c.session_id, iteration=10**6),
            NOT_FOUND,
        ),
        _ses(
            "Revert",
            "negative iteration",
            lambda c: session_pb2.RevertRequest(session_id=c.session_id, iteration=-7),
            NOT_FOUND,
        ),
        _ses(
            "Export",
            "bad enum (format)",
            lambda c: session_pb2.ExportRequest(session_id=c.session_id, format="exe"),
            INVALID,
        ),
        _ses(
            "Export",
            "nothing chosen",
            lambda c: session_pb2.ExportRequest(session_id=c.bare_session, format="obj"),
            PRECONDITION,
        ),
    ]
    return cases


def _model_cases(
    service: str, method: str, make: Callable[[common_pb2.ModelRef], object], big_mesh: bytes
) -> list[Case]:
    """The bad models a request that takes a ModelRef may carry."""
    return [
        Case(service, method, "missing required field (model)", lambda c: make(common_pb2.ModelRef()), INVALID),
        Case(
            service,
            method,
            "unknown id",
            lambda c: make(common_pb2.ModelRef(model_id="Chair/no-such-model")),
            NOT_FOUND,
        ),
        Case(
            service,
            method,
            "wrong type of id",
            lambda c: make(common_pb2.ModelRef(model_id="../../etc/passwd")),
            INVALID,
        ),
        Case(service, method, "malformed PLY", lambda c: make(_mesh(BAD_PLY, "ply")), INVALID),
        Case(service, method, "truncated OFF", lambda c: make(_mesh(TRUNCATED_OFF, "off")), INVALID),
        Case(service, method, "oversized mesh", lambda c: make(_mesh(big_mesh, "ply")), EXHAUSTED),
    ]


def _render_cases(big_mesh: bytes) -> list[Case]:
    def views(c, **kw):
        return render_pb2.RenderViewsRequest(
            **{"model": common_pb2.ModelRef(model_id=c.model_id), "cameras": [_camera()], **kw}
        )

    def contours(c, **kw):
        return render_pb2.ExtractContoursRequest(
            **{"model": common_pb2.ModelRef(model_id=c.model_id), "camera": _camera(), **kw}
        )

    def overlay(c, **kw):
        return render_pb2.RenderOverlayRequest(
            **{"cloud": c.cloud, "model": common_pb2.ModelRef(model_id=c.model_id), "camera": _camera(), **kw}
        )

    def describe(c, **kw):
        return render_pb2.DescribeModelsRequest(
            **{"models": [common_pb2.ModelRef(model_id=c.model_id)], "view_set": "fibonacci-2", **kw}
        )

    r = lambda method, kind, build, code, **kw: Case("render", method, kind, build, code, **kw)  # noqa: E731
    cases = (
        _model_cases(
            "render", "RenderViews", lambda m: render_pb2.RenderViewsRequest(model=m, cameras=[_camera()]), big_mesh
        )
        + _model_cases(
            "render",
            "ExtractContours",
            lambda m: render_pb2.ExtractContoursRequest(model=m, camera=_camera()),
            big_mesh,
        )
        + _model_cases(
            "render",
            "RenderOverlay",
            lambda m: render_pb2.RenderOverlayRequest(cloud=_cloud(_sphere_points(100)), model=m, camera=_camera()),
            big_mesh,
        )
        + _model_cases(
            "render",
            "DescribeModels",
            lambda m: render_pb2.DescribeModelsRequest(models=[m], view_set="fibonacci-2"),
            big_mesh,
        )
    )
    return cases + [
        r("DescribeModels", "missing required field (models)", lambda c: describe(c, models=[]), INVALID),
        r(
            "DescribeModels",
            "too many models",
            lambda c: describe(
                c, models=[common_pb2.ModelRef(model_id=c.model_id)] * (LIMITS.max_models_per_describe + 1)
            ),
            EXHAUSTED,
        ),
        r("DescribeModels", "bad enum (line_mode)", lambda c: describe(c, line_mode=77), INVALID),
        r("DescribeModels", "bad view-set name", lambda c: describe(c, view_set="no-such-set"), INVALID),
        r("DescribeModels", "huge view set", lambda c: describe(c, view_set=HUGE_VIEW_SET), EXHAUSTED),
        r("DescribeModels", "other drawing size", lambda c: describe(c, width=U32_MINUS_ONE, height=1), INVALID),
        r("DescribeModels", "unknown descriptor", lambda c: describe(c, descriptor="no-such-descriptor"), INVALID),
        r(
            "DescribeModels",
            "malformed JSON (descriptor params)",
            lambda c: describe(c, descriptor="galif-bof", descriptor_params_json="{vocab"),
            INVALID,
        ),
        r(
            "DescribeModels",
            "wrong type of descriptor param",
            lambda c: describe(c, descriptor="galif-bof", descriptor_params_json='{"vocab_size": "many"}'),
            INVALID,
        ),
        r(
            "DescribeModels",
            "unknown descriptor param",
            lambda c: describe(c, descriptor="galif-bof", descriptor_params_json='{"no_such_param": 1}'),
            INVALID,
        ),
        r("RenderViews", "NaN fields (camera)", lambda c: views(c, cameras=[NAN_CAMERA]), INVALID),
        r("RenderViews", "negative size (camera)", lambda c: views(c, cameras=[_huge_camera()]), EXHAUSTED),
        r(
            "RenderViews",
            "negative size (view set)",
            lambda c: views(c, cameras=[], view_set="opensse-102", width=U32_MINUS_ONE, height=1),
            EXHAUSTED,
        ),
        r("RenderViews", "bad view-set name", lambda c: views(c, cameras=[], view_set="no-such-set"), INVALID),
        r("RenderViews", "huge view set", lambda c: views(c, cameras=[], view_set=HUGE_VIEW_SET), EXHAUSTED),
        r(
            "RenderViews",
            "too many cameras",
            lambda c: views(c, cameras=[_camera(8)] * (LIMITS.max_views_per_request + 1)),
            EXHAUSTED,
        ),
        r("RenderViews", "bad enum (line_mode)", lambda c: views(c, line_mode=77), INVALID),
        r(
            "RenderViews",
            "NaN fields (pose)",
            lambda c: views(c, pose=common_pb2.Matrix4(values=[float("nan")] * 16)),
            INVALID,
        ),
        r("ExtractContours", "NaN fields (camera)", lambda c: contours(c, camera=NAN_CAMERA), INVALID),
        r("ExtractContours", "negative size (camera)", lambda c: contours(c, camera=_huge_camera()), EXHAUSTED),
        r("ExtractContours", "even median_ksize", lambda c: contours(c, median_ksize=4), INVALID),
        r(
            "ExtractContours",
            "huge median_ksize",
            lambda c: contours(c, median_ksize=U32_MINUS_ONE),
            grpc.StatusCode.RESOURCE_EXHAUSTED,  # over a configured limit (max_median_ksize)
        ),
        r(
            "ExtractContours",
            "huge line_width",
            lambda c: contours(c, line_width=U32_MINUS_ONE),
            grpc.StatusCode.RESOURCE_EXHAUSTED,  # over a configured limit (max_line_width)
        ),
        r("ExtractContours", "huge threshold", lambda c: contours(c, threshold=U32_MINUS_ONE), INVALID),
        r(
            "RenderOverlay",
            "missing required field (cloud)",
            lambda c: overlay(c, cloud=common_pb2.PointCloud()),
            INVALID,
        ),
        r(
            "RenderOverlay",
            "malformed PLY (cloud)",
            lambda c: overlay(c, cloud=common_pb2.PointCloud(data=BAD_PLY, format="ply")),
            INVALID,
        ),
        r(
            "RenderOverlay",
            "oversized cloud",
            lambda c: overlay(c, cloud=_cloud(_sphere_points(LIMITS.max_points + 1))),
            EXHAUSTED,
        ),
        r("RenderOverlay", "NaN fields (cloud)", lambda c: overlay(c, cloud=_cloud(np.full((10, 3), np.nan))), INVALID),
        r("RenderOverlay", "NaN fields (camera)", lambda c: overlay(c, camera=NAN_CAMERA), INVALID),
        r("GetViewSet", "bad view-set name", lambda c: render_pb2.GetViewSetRequest(name="no-such-set"), INVALID),
        r(
            "GetViewSet",
            "bad view-set name (fibonacci)",
            lambda c: render_pb2.GetViewSetRequest(name="fibonacci-x"),
            INVALID,
        ),
        r(
            "GetViewSet",
            "huge view set",
            lambda c: render_pb2.GetViewSetRequest(name=HUGE_VIEW_SET),
            EXHAUSTED,
        ),
    ]


def _retrieval_cases(big_mesh: bytes) -> list[Case]:
    q = lambda kind, build, code, **kw: Case("retrieval", "Search", kind, build, code, **kw)  # noqa: E731
    a = lambda kind, build, code, **kw: Case(  # noqa: E731
        "retrieval",
        "AddModels",
        kind,
        build,
        code,  # noqa: E731
        **{"token": "admin", **kw},
    )
    big_png = formats.encode_png(np.zeros((4200, 4200), dtype=np.uint8))
    return [
        q("empty", lambda c: retrieval_pb2.SearchRequest(), INVALID),
        q("malformed PNG", lambda c: retrieval_pb2.SearchRequest(sketch=common_pb2.Image(data=BAD_PNG)), INVALID),
        q("oversized image", lambda c: retrieval_pb2.SearchRequest(sketch=common_pb2.Image(data=big_png)), EXHAUSTED),
        q(
            "huge k",
            lambda c: retrieval_pb2.SearchRequest(sketch=common_pb2.Image(data=c.sketch), k=U32_MINUS_ONE),
            EXHAUSTED,
        ),
        a("empty", lambda c: retrieval_pb2.AddModelsRequest(), INVALID),
        a("a user's token", lambda c: _new_model_request(), DENIED, token="alice"),
        a("malformed PLY", lambda c: _new_model_request(mesh=common_pb2.Mesh(data=BAD_PLY, format="ply")), INVALID),
        a(
            "truncated OFF",
            lambda c: _new_model_request(mesh=common_pb2.Mesh(data=TRUNCATED_OFF, format="off")),
            INVALID,
        ),
        a("oversized mesh", lambda c: _new_model_request(mesh=common_pb2.Mesh(data=big_mesh, format="ply")), EXHAUSTED),
        a("missing required field (mesh)", lambda c: _new_model_request(mesh=common_pb2.Mesh()), INVALID),
        a("wrong type of id (category)", lambda c: _new_model_request(category="../../etc"), INVALID),
        a(
            "an id that exists",
            lambda c: _new_model_request(category=c.model_id.split("/")[0], name=c.model_id.split("/")[1]),
            INVALID,
        ),
        a(
            "too many models",
            lambda c: retrieval_pb2.AddModelsRequest(
                models=[
                    retrieval_pb2.NewModel(
                        category="Plank", name=f"many{i}", mesh=common_pb2.Mesh(data=BOX_OFF, format="off")
                    )
                    for i in range(LIMITS.max_models_per_add + 1)
                ]
            ),
            EXHAUSTED,
        ),
    ]


def _align_cases(big_mesh: bytes) -> list[Case]:
    def req(c, **kw):
        return align_pb2.AlignRequest(
            **{
                **{
                    "cloud": c.cloud,
                    "model": common_pb2.ModelRef(model_id=c.model_id),
                    "initial_pose": convert.matrix_to_proto(np.eye(4)),
                },
                **kw,
            }
        )

    al = lambda kind, build, code, **kw: Case("align", "Align", kind, build, code, **kw)  # noqa: E731
    view = lambda **kw: align_pb2.ViewCorrespondence(  # noqa: E731
        **{
            "matched_view_direction": common_pb2.Vec3(z=1),
            "sketch_camera": _camera(),
            **kw,
        }
    )
    return _model_cases(
        "align", "Align", lambda m: align_pb2.AlignRequest(cloud=_cloud(_sphere_points(500)), model=m), big_mesh
    ) + [
        al("empty", lambda c: align_pb2.AlignRequest(), INVALID),
        al("missing required field (cloud)", lambda c: req(c, cloud=common_pb2.PointCloud()), INVALID),
        al("malformed PLY (cloud)", lambda c: req(c, cloud=common_pb2.PointCloud(data=BAD_PLY, format="ply")), INVALID),
        al("oversized cloud", lambda c: req(c, cloud=_cloud(_sphere_points(LIMITS.max_points + 1))), EXHAUSTED),
        al("NaN fields (cloud)", lambda c: req(c, cloud=_cloud(np.full((100, 3), np.nan))), INVALID),
        al("1-point cloud", lambda c: req(c, cloud=_cloud(np.zeros((1, 3)))), INVALID),
        al(
            "NaN fields (params)",
            lambda c: req(c, params=align_pb2.AlignParameters(max_correspondence_distance=float("nan"))),
            INVALID,
        ),
        al(
            "negative size (distance)",
            lambda c: req(c, params=align_pb2.AlignParameters(max_correspondence_distance=-1.0)),
            INVALID,
        ),
        al(
            "huge iterations", lambda c: req(c, params=align_pb2.AlignParameters(max_iterations=U32_MINUS_ONE)), INVALID
        ),
        al("bad enum (method)", lambda c: req(c, params=align_pb2.AlignParameters(method="point-to-nowhere")), INVALID),
        al("NaN fields (pose)", lambda c: req(c, initial_pose=common_pb2.Matrix4(values=[float("nan")] * 16)), INVALID),
        al("wrong shape (pose)", lambda c: req(c, initial_pose=common_pb2.Matrix4(values=[1.0] * 9)), INVALID),
        al(
            "zero vector (view)",
            lambda c: req(c, initial_pose=None, from_view=view(matched_view_direction=common_pb2.Vec3())),
            INVALID,
        ),
        al(
            "NaN fields (view camera)",
            lambda c: req(c, initial_pose=None, from_view=view(sketch_camera=NAN_CAMERA)),
            INVALID,
        ),
    ]


def _malformed_and_token_cases() -> list[Case]:
    """For every RPC: a message that does not parse, and no token at all."""
    # Field 1 says 'length-delimited, 100 bytes' and 3 follow: no parser can read it.
    truncated = b"\x0a\x64abc"
    cases = []
    for (service, method), (token, build) in VALID.items():
        cases.append(Case(service, method, "missing token", build, UNAUTH, token="none"))
        if method != "GetIndexInfo":
            cases.append(Case(service, method, "malformed message", lambda c: truncated, INVALID, token=token))
    return cases


def _cases() -> list[Case]:
    big_mesh = _big_mesh_ply(LIMITS.max_mesh_faces + 1)
    return (
        _session_cases()
        + _render_cases(big_mesh)
        + _retrieval_cases(big_mesh)
        + _align_cases(big_mesh)
        + _malformed_and_token_cases()
    )


CASES = _cases()


def _payload(message) -> bytes:
    return message if isinstance(message, bytes) else message.SerializeToString()


def _timed(c: Ctx, service: str, method: str, token: str, message) -> tuple[grpc.StatusCode, float, str]:
    start = time.perf_counter()
    try:
        _stub_call(c.addresses[service], _path(service, method), _payload(message), TOKENS[token], timeout=300)
        code, details = OK, ""
    except grpc.RpcError as e:
        code, details = e.code(), e.details()
    return code, time.perf_counter() - start, details


@pytest.fixture(scope="module")
def baseline(ctx) -> dict:
    """The time of one valid call of every RPC (each must succeed)."""
    times = {}
    for (service, method), (token, build) in VALID.items():
        code, seconds, details = _timed(ctx, service, method, token, build(ctx))
        assert code == OK, f"valid {service}.{method}: {code} {details}"
        times[(service, method)] = seconds
    return times


def _params():
    for case in CASES:
        marks = [pytest.mark.xfail(strict=False, reason=LIMIT_BEING_ADDED)] if case.xfail else []
        yield pytest.param(case, id=f"{case.service}.{case.method}-{case.kind}", marks=marks)


@pytest.mark.parametrize("case", list(_params()))
def test_bad_input_gets_its_status_quickly_and_the_service_still_serves(case, ctx, baseline):
    code, seconds, details = _timed(ctx, case.service, case.method, case.token, case.build(ctx))
    bound = TIME_FACTOR * baseline[(case.service, case.method)] + TIME_SLACK_S
    record(
        "status-matrix",
        case=f"{case.service}.{case.method}: {case.kind}",
        expected=case.code.name,
        got=code.name,
        seconds=seconds,
        bound=bound,
        xfail=case.xfail,
    )
    assert code not in NEVER, f"{code}: {details}"
    assert code == case.code, f"expected {case.code.name}, got {code.name}: {details}"
    assert seconds < bound, f"answered in {seconds:.2f} s, over {bound:.2f} s"
    token, build, method = STILL_SERVES[case.service]
    after, _, details = _timed(ctx, case.service, method, token, build(ctx))
    assert after == OK, f"after the bad request a valid {case.service}.{method} got {after.name}: {details}"
