"""The modelling loop as the window drives it: each step one background job on the Runner.

Holds what the client keeps of a session: its id, the cloud's normalisation (from the server,
so the canvas and the services agree on world space to the bit), and per iteration the view
the sketch was drawn at, the sketch itself (strokes, to edit again after a revert), its hits
with thumbnails and its overlay: the server keeps no thumbnails, overlays or strokes, and the
client needs them to go back in the history. Results come back
as signals in the UI thread; a failed step changes nothing here (and never touches the sketch).
"""

from __future__ import annotations

import time
import uuid
from dataclasses import dataclass, replace
from pathlib import Path

import grpc
import numpy as np
from PySide6.QtCore import QObject, Signal

from cloudsketch.v1 import session_pb2
from services.core import convert, formats
from services.core.camera import Camera
from services.core.geometry import Normalization

from .camera_control import OrbitCamera
from .cloud_io import conventional_up, load_points
from .sketch_layer import SketchState, SketchView, strokes_from_proto
from .workers import Runner, committed, stage

MODEL_POINTS = 20000  # surface samples of the aligned model drawn at views the overlay does not cover
EXPORT_FORMATS = ("obj", "ply", "glb")


# The server's stages of a SubmitSketch (services/session/progress.py), for the busy bar.
STAGE_WORDS = {
    "search": "searching the index",
    "rerank": "aligning the top hits to the cloud (ICP)",
    "thumbnails": "rendering the thumbnails",
    "store": "storing the iteration",
}
SETTLE_S = 60.0  # the longest a cancelled retrieve's server side is waited for
UNSEEN_S = 3.0  # a call the server has no record of this long after Cancel never started there


def stage_words(progress) -> str:
    words = STAGE_WORDS.get(progress.stage, progress.stage)
    return f"server: {words} (step {progress.stage_index} of {progress.stage_count}, {progress.elapsed_s:.1f} s)"


class StageWatch:
    """A watched call's watch(): polls GetProgress and names the server's stage on the busy bar.
    Polling is best effort: a server without GetProgress, or a slow answer, leaves the bar as it is."""

    def __init__(self, client, session_id: str, request_id: str):
        self.client, self.session_id, self.request_id = client, session_id, request_id
        self.working = True

    def __call__(self) -> None:
        if not self.working:
            return
        try:
            progress = self.client.progress(self.session_id, self.request_id, timeout=2.0)
        except grpc.RpcError as exc:
            self.working = exc.code() not in (grpc.StatusCode.UNIMPLEMENTED, grpc.StatusCode.PERMISSION_DENIED)
            return
        if progress.state == session_pb2.SubmitProgress.RUNNING and progress.stage:
            stage(stage_words(progress))


def settled_state(client, session_id: str, request_id: str, limit_s: float = SETTLE_S) -> int:
    """The call's state once it is no longer RUNNING (job thread; polls GetProgress): STORED or
    ENDED, ENDED too when the server has no record of it UNSEEN_S after being asked (the call never
    reached its handler), or when it still runs after limit_s."""
    start = time.monotonic()
    while time.monotonic() - start < limit_s:
        try:
            progress = client.progress(session_id, request_id)
            if progress.state != session_pb2.SubmitProgress.RUNNING:
                return progress.state
        except grpc.RpcError as exc:
            if exc.code() != grpc.StatusCode.NOT_FOUND or time.monotonic() - start > UNSEEN_S:
                return session_pb2.SubmitProgress.ENDED
        time.sleep(0.2)
    return session_pb2.SubmitProgress.ENDED


@dataclass(frozen=True)
class Alignment:
    iteration: int
    model_id: str
    fitness: float
    rmse: float
    overlay_png: bytes | None
    view: SketchView | None
    model_points: np.ndarray | None
    hit_index: int = -1
    reverted: bool = False  # shown because the session went back to this iteration


class Workflow(QObject):
    session_changed = Signal(object)  # SessionInfo
    cloud_loaded = Signal(object, str)  # normalised (N, 3) points, description
    hits_ready = Signal(int, object)  # iteration, [HitWithThumbnail]
    aligned = Signal(object)  # Alignment
    contours_ready = Signal(object, object)  # [Stroke], SketchView
    iterations_ready = Signal(object)  # ListIterationsResponse
    exported = Signal(str, str)  # path, model id
    settled = Signal(int)  # a cancelled retrieve had stored this iteration after all (shown), or -1: none

    def __init__(self, runner: Runner, client, mesh_samples: int = 5000, k: int = 10, parent=None):
        super().__init__(parent)
        self.runner, self.client, self.mesh_samples, self.k = runner, client, mesh_samples, k
        self.up_axis = "+y"  # the canvas's: a view read back from the server turns about it too
        self.up_convention = "+y"  # the imported file format's usual up axis (auto_up_axis's prior)
        self.reset()

    def reset(self) -> None:
        self.session_id: str | None = None
        self.norm: Normalization | None = None
        self.views: dict[int, SketchView] = {}
        self.hits: dict[int, list] = {}
        self.alignments: dict[int, Alignment] = {}
        self.sketches: dict[int, SketchState] = {}  # the sketch each iteration was retrieved with
        self.current = -1

    @property
    def iteration_count(self) -> int:
        return len(self.views)

    def set_client(self, client) -> None:
        """Another server: the session lived on the old one."""
        old, self.client = self.client, client
        if old is not None:
            old.close()
        self.reset()

    # --- helpers ------------------------------------------------------------------------------
    @staticmethod
    def _model_points(client, sid: str, norm: Normalization | None) -> np.ndarray | None:
        """The current iteration's aligned model as surface points in normalised space (job thread):
        Export gives it in the cloud's own units, the normalisation brings it to the canvas."""
        if norm is None:
            return None  # retrieval-only: the model is not placed in any cloud's frame
        import trimesh

        mesh = formats.load_mesh(client.export(sid, "ply").mesh.data, fmt="ply")
        points, _ = trimesh.sample.sample_surface(mesh, MODEL_POINTS, seed=0)
        return norm.apply(points)

    def _view_of(self, record) -> SketchView:
        if record.index in self.views:
            return self.views[record.index]
        cam = convert.camera_from_proto(record.camera)
        return SketchView(OrbitCamera.from_camera(cam, self.up_axis), cam.width, cam.height)

    def _start(self, label: str, fn, on_done) -> bool:
        return self.runner.start(label, fn, on_done) is not None

    # --- steps --------------------------------------------------------------------------------
    def import_cloud(self, path: Path) -> bool:
        client, old = self.client, self.session_id

        def job():
            stage(f"reading {Path(path).name}")
            points, description = load_points(path, self.mesh_samples)
            stage(f"creating the session with {len(points)} points")
            info = client.create(formats.export_point_cloud(points, "f32"), "f32")
            committed()
            if old:  # the replaced session is no use to anyone: best effort, never fatal
                try:
                    client.delete(old)
                except Exception:  # noqa: BLE001
                    pass
            return points, description, info

        def done(result):
            points, description, info = result
            self.reset()
            self.up_convention = conventional_up(path)
            self.session_id = info.session_id
            self.norm = Normalization(
                center=tuple(convert.vec3_from_proto(info.cloud_center).tolist()), scale=info.cloud_scale
            )
            self.cloud_loaded.emit(self.norm.apply(points), description)
            self.session_changed.emit(info)

        return self._start(f"Importing {Path(path).name}", job, done)

    def retrieve(
        self, view: SketchView, strokes, sketch_seconds: float = 0.0, state: SketchState | None = None
    ) -> bool:
        client, sid = self.client, self.session_id
        request_id = uuid.uuid4().hex  # names the call to GetProgress, and makes resending it safe
        started = {}

        def job():
            info = None
            session = sid
            if session is None:  # no cloud yet: a retrieval-only session
                stage("creating a retrieval-only session")
                info = client.create()
                session = info.session_id
            started["session"] = session
            stage("server: receiving the sketch")
            resp = client.submit_sketch(
                session,
                view.camera(),
                strokes=strokes,
                k=self.k,
                sketch_seconds=sketch_seconds,
                request_id=request_id,
                watch=StageWatch(client, session, request_id),
            )
            committed()  # the iteration is stored: show it, whatever Cancel says now
            stage("reading the history")
            return info, resp, client.iterations(session)

        def done(result):
            info, resp, iterations = result
            if info is not None:
                self.session_id = info.session_id
                self.session_changed.emit(info)
            self.current = resp.iteration
            self.views[resp.iteration] = view
            if state is not None:
                self.sketches[resp.iteration] = state
            self.hits[resp.iteration] = list(resp.hits)
            self.hits_ready.emit(resp.iteration, list(resp.hits))
            self.iterations_ready.emit(iterations)

        def cancelled():  # the server may have stored it while Cancel was on its way: ask it
            if "session" in started:
                self._settle(client, started["session"], request_id, done)

        return self.runner.start("Retrieving", job, done, on_cancel=cancelled) is not None

    def _settle(self, client, session: str, request_id: str, done) -> None:
        """After a cancelled retrieve: wait for the server's word on it; when it stored the
        iteration after all, its answer (resent by request_id: no second search) is shown."""

        def job():
            stage("server: did the cancelled retrieve store an iteration?")
            if settled_state(client, session, request_id) != session_pb2.SubmitProgress.STORED:
                return None
            stage("server: it did; fetching its hits")
            resp = client.submit_sketch(session, Camera(), request_id=request_id)
            return None, resp, client.iterations(session)

        def shown(result):
            if result is not None:
                done(result)
            self.settled.emit(-1 if result is None else result[1].iteration)

        self.runner.start("Checking the cancelled retrieve", job, shown)

    def choose(self, hit_index: int) -> bool:
        client, sid, norm = self.client, self.session_id, self.norm

        def job():
            stage("server: aligning the model to the cloud (ICP) and rendering the overlay")
            resp = client.choose(sid, hit_index)
            committed()
            stage("fetching the aligned model to draw it")
            points = self._model_points(client, sid, norm)
            return resp, points, client.iterations(sid)

        def done(result):
            resp, points, iterations = result
            self.current = resp.iteration
            record = iterations.iterations[resp.iteration]
            alignment = Alignment(
                resp.iteration,
                resp.model_id,
                resp.fitness,
                resp.inlier_rmse,
                resp.overlay_after.data or None,
                self._view_of(record),
                points,
                hit_index,
            )
            self.alignments[resp.iteration] = alignment
            self.aligned.emit(alignment)
            self.iterations_ready.emit(iterations)

        return self._start("Aligning (ICP)", job, done)

    def extract_contours(self) -> bool:
        client, sid = self.client, self.session_id

        def job():
            stage("server: rendering the aligned model's contours at the sketch's view")
            contours = client.contours(sid)
            committed()
            return contours, client.iterations(sid)

        def done(result):
            resp, iterations = result
            view = self._view_of(iterations.iterations[iterations.current_iteration])
            if (resp.strokes.width, resp.strokes.height) != (view.width, view.height):
                view = SketchView(view.orbit, resp.strokes.width, resp.strokes.height)
            self.contours_ready.emit(strokes_from_proto(resp.strokes), view)
            self.iterations_ready.emit(iterations)

        return self._start("Extracting contours", job, done)

    def revert(self, iteration: int) -> bool:
        client, sid, norm = self.client, self.session_id, self.norm

        def job():
            stage(f"server: going back to iteration {iteration}")
            client.revert(sid, iteration)
            committed()
            iterations = client.iterations(sid)
            record = iterations.iterations[iteration]
            if record.chosen_model_id:
                stage("fetching that iteration's model to draw it")
            points = self._model_points(client, sid, norm) if record.chosen_model_id else None
            return iterations, points

        def done(result):
            iterations, points = result
            self.current = iteration
            record = iterations.iterations[iteration]
            if iteration not in self.hits:  # an iteration from before this window: no thumbnails
                self.hits[iteration] = [session_pb2.HitWithThumbnail(hit=h) for h in record.hits]
            self.hits_ready.emit(iteration, self.hits[iteration])
            old = self.alignments.get(iteration)
            if record.chosen_model_id:
                same = old is not None and old.model_id == record.chosen_model_id
                self.alignments[iteration] = Alignment(
                    iteration,
                    record.chosen_model_id,
                    record.fitness,
                    record.inlier_rmse,
                    old.overlay_png if same else None,
                    self._view_of(record),
                    points,
                    old.hit_index if same else -1,
                )
                self.aligned.emit(replace(self.alignments[iteration], reverted=True))
            else:
                self.aligned.emit(Alignment(iteration, "", 0.0, 0.0, None, self._view_of(record), None, reverted=True))
            self.iterations_ready.emit(iterations)

        return self._start(f"Going back to iteration {iteration}", job, done)

    def export(self, path: Path, fmt: str) -> bool:
        client, sid = self.client, self.session_id
        if fmt not in EXPORT_FORMATS:
            raise ValueError(f"export format must be one of {', '.join(EXPORT_FORMATS)}, got {fmt!r}")

        def job():
            stage(f"server: writing the model as {fmt}")
            resp = client.export(sid, fmt)
            Path(path).write_bytes(resp.mesh.data)
            return str(path), resp.model_id

        return self._start("Exporting", job, lambda r: self.exported.emit(*r))
