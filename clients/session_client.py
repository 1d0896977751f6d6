"""A thin client of cloudsketch.v1.Session: the bearer token and a deadline on every call."""

from __future__ import annotations

import grpc

from cloudsketch.v1 import common_pb2, session_pb2, session_pb2_grpc
from services.core import convert
from services.core.client import make_channel
from services.core.defaults import DEFAULT_K
from services.core.tls import ClientTls

DEFAULT_TIMEOUT_S = 120.0  # a call's deadline: SubmitSketch aligns several hits, ChooseModel renders overlays
WATCH_S = 0.25  # how often a watched call's watch() runs


class SessionClient:
    """token None: CLOUDSKETCH_TOKEN; tls None: CLOUDSKETCH_CA (make_channel's defaults)."""

    def __init__(
        self, address: str, token: str | None = None, timeout: float = DEFAULT_TIMEOUT_S, tls: ClientTls | None = None
    ):
        self.channel = make_channel(address, token=token, tls=tls)
        self.stub = session_pb2_grpc.SessionStub(self.channel)
        self.timeout = timeout

    def close(self) -> None:
        self.channel.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def call(self, method: str, request, timeout: float | None = None, watch=None):
        """One call; watch, when given, is called every WATCH_S while it runs."""
        if watch is None:
            return getattr(self.stub, method)(request, timeout=timeout or self.timeout)
        return self.wait(getattr(self.stub, method).future(request, timeout=timeout or self.timeout), watch)

    @staticmethod
    def wait(future, watch=None):
        while True:
            try:
                return future.result(timeout=WATCH_S if watch else None)
            except grpc.FutureTimeoutError:
                watch()

    def create(self, cloud: bytes | None = None, fmt: str = "ply") -> session_pb2.SessionInfo:
        req = session_pb2.CreateSessionRequest()
        if cloud is not None:
            req.cloud.CopyFrom(common_pb2.PointCloud(data=cloud, format=fmt))
        return self.call("CreateSession", req)

    def submit_sketch(
        self,
        session_id: str,
        camera,
        png: bytes | None = None,
        strokes=None,
        reuse_contours: bool = False,
        k: int = DEFAULT_K,
        category: str = "",
        sketch_seconds: float = 0.0,
        request_id: str = "",
        watch=None,
    ) -> session_pb2.SubmitSketchResponse:
        """request_id: see SubmitSketchRequest (progress() follows the call; resending it after
        the call stored its iteration answers that iteration). watch(): called now and then
        while the call runs, from the calling thread (CancellableSessionClient polls progress)."""
        req = session_pb2.SubmitSketchRequest(
            session_id=session_id,
            camera=convert.camera_to_proto(camera),
            k=k,
            category=category,
            sketch_seconds=sketch_seconds,
            request_id=request_id,
        )
        if png is not None:
            req.sketch.CopyFrom(common_pb2.Image(data=png, format="png"))
        elif strokes is not None:
            req.strokes.CopyFrom(strokes)
        elif reuse_contours:
            req.reuse_contours = True
        return self.call("SubmitSketch", req, watch=watch)

    def progress(self, session_id: str, request_id: str, timeout: float = 5.0) -> session_pb2.SubmitProgress:
        req = session_pb2.GetProgressRequest(session_id=session_id, request_id=request_id)
        return self.stub.GetProgress(req, timeout=timeout)  # never the job's: Cancel does not stop it

    def choose(self, session_id: str, hit_index: int = 0, iteration: int = -1) -> session_pb2.ChooseModelResponse:
        return self.call(
            "ChooseModel",
            session_pb2.ChooseModelRequest(session_id=session_id, iteration=iteration, hit_index=hit_index),
        )

    def contours(self, session_id: str, camera=None) -> session_pb2.SessionContoursResponse:
        req = session_pb2.SessionContoursRequest(session_id=session_id)
        if camera is not None:
            req.camera.CopyFrom(convert.camera_to_proto(camera))
        return self.call("ExtractContours", req)

    def revert(self, session_id: str, iteration: int) -> session_pb2.SessionInfo:
        return self.call("Revert", session_pb2.RevertRequest(session_id=session_id, iteration=iteration))

    def iterations(self, session_id: str) -> session_pb2.ListIterationsResponse:
        return self.call("ListIterations", session_pb2.ListIterationsRequest(session_id=session_id))

    def info(self, session_id: str) -> session_pb2.SessionInfo:
        return self.call("GetSession", session_pb2.GetSessionRequest(session_id=session_id))

    def export(self, session_id: str, fmt: str = "obj") -> session_pb2.ExportResponse:
        return self.call("Export", session_pb2.ExportRequest(session_id=session_id, format=fmt))

    def delete(self, session_id: str) -> None:
        self.call("DeleteSession", session_pb2.DeleteSessionRequest(session_id=session_id))
