"""The session service: the paper's modelling loop, one session per user task, state in a store.

Every call reads the session, checks its owner, calls render/retrieval/align over gRPC with
the caller's remaining deadline, and records the outcome with an atomic update of the store.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid

import grpc
import numpy as np

from cloudsketch.v1 import (
    align_pb2,
    align_pb2_grpc,
    common_pb2,
    render_pb2,
    render_pb2_grpc,
    retrieval_pb2,
    retrieval_pb2_grpc,
    session_pb2,
    session_pb2_grpc,
)
from services.core import convert, formats, thumbnails
from services.core.auth import caller
from services.core.camera import Camera
from services.core.cancellation import Cancelled, checkpoint
from services.core.client import downstream_timeout, service_channel
from services.core.config import load
from services.core.defaults import DEFAULT_K
from services.core.errors import FailedPrecondition, InvalidArgument, NotFound
from services.core.geometry import Normalization
from services.core.limits import MIN_CLOUD_POINTS, InvalidInput, check
from services.core.model_store import ModelStore
from services.core.server import ServiceBinding
from services.core.strokes import strokes_to_image

from . import progress, records, rerank
from .config import SessionConfig
from .store import StateStore, check_name
from .store_factory import make_store

# The calls services.core.admission bounds; the others are cheap and never wait behind them.
EXPENSIVE = frozenset({"SubmitSketch", "ChooseModel", "ExtractContours"})

log = logging.getLogger("cloudsketch.session")
THUMBNAILS_IN_FLIGHT = 2  # render calls one SubmitSketch keeps in flight for its thumbnails

CLOUD_BLOB = "cloud"
HEALTH_PING_S = 2.0  # how often health checking pings the state store


class SessionServicer(session_pb2_grpc.SessionServicer):
    def __init__(self, config: SessionConfig, store: StateStore, model_store: ModelStore | None):
        self.config, self.store, self.models = config, store, model_store
        self._channels = [
            service_channel(a, config, "session")
            for a in (config.render_address, config.retrieval_address, config.align_address)
        ]
        self.render = render_pb2_grpc.RenderStub(self._channels[0])
        self.retrieval = retrieval_pb2_grpc.RetrievalStub(self._channels[1])
        self.align = align_pb2_grpc.AlignStub(self._channels[2])

    def close(self) -> None:
        for ch in self._channels:
            ch.close()

    # --- helpers ------------------------------------------------------------------------------
    def _timeout(self, context) -> float:
        return downstream_timeout(context, self.config.downstream_timeout_s)

    def _start(self, method, request, context) -> grpc.Future:
        """A downstream call with the caller's remaining deadline, cancelled when this call ends
        first (its client cancelled or went away), so no work runs on for no one."""
        future = method.future(request, timeout=self._timeout(context))
        if context is not None:
            context.add_callback(future.cancel)
        return future

    @staticmethod
    def _result(future: grpc.Future, what: str):
        try:
            return future.result()
        except grpc.FutureCancelledError:
            raise Cancelled(f"{what}: the caller cancelled") from None

    def _call(self, method, request, context, what: str):
        """_start and wait: one downstream call that ends when the caller goes."""
        checkpoint(context, what)
        return self._result(self._start(method, request, context), what)

    def _owned(self, session_id: str, context) -> dict:
        if not session_id:
            raise InvalidArgument("session_id is empty")
        return self.store.get(session_id, owner=caller().subject)

    def _update(self, session_id: str, context, fn) -> dict:
        """Atomic read-modify-write; fn may run again on a conflict, so it only edits the doc."""
        return self.store.update(session_id, fn, owner=caller().subject)

    @staticmethod
    def _iteration(doc: dict, index: int) -> dict:
        its = doc["iterations"]
        if not its:
            raise FailedPrecondition("the session has no iteration yet: SubmitSketch first")
        index = doc["current"] if index < 0 else index
        if index >= len(its):
            raise NotFound(f"iteration {index} does not exist (the session has {len(its)})")
        return its[index]

    def _cloud(self, session_id: str) -> bytes | None:
        return self.store.get_blob(session_id, CLOUD_BLOB)

    def _overlay(self, cloud: bytes, model_id: str, pose: np.ndarray, camera: Camera, context) -> common_pb2.Image:
        req = render_pb2.RenderOverlayRequest(
            cloud=common_pb2.PointCloud(data=cloud, format="f32"),
            model=common_pb2.ModelRef(model_id=model_id),
            pose=convert.matrix_to_proto(pose),
            camera=convert.camera_to_proto(camera),
        )
        return self._call(self.render.RenderOverlay, req, context, "RenderOverlay").image

    # --- the loop -------------------------------------------------------------------------------
    def CreateSession(self, request, context):
        owner = caller().subject
        doc = {"cloud": None, "iterations": [], "current": -1, "ttl_seconds": self.config.ttl_seconds}
        session_id = uuid.uuid4().hex
        points = None
        if request.cloud.data:
            points = formats.load_point_cloud(
                request.cloud.data, fmt=request.cloud.format or None, name="cloud", limits=self.config.limits
            )
            if len(points) < MIN_CLOUD_POINTS:  # the loop aligns to this cloud: refuse what Align would
                raise InvalidInput("cloud", f"{len(points)} points; aligning needs at least {MIN_CLOUD_POINTS}")
            norm = Normalization.of(points)
            doc["cloud"] = {"points": len(points), "center": list(norm.center), "scale": norm.scale}
        elif request.cloud.format:
            raise InvalidArgument("cloud.data is empty (omit the cloud for a retrieval-only session)")
        doc = self.store.create(session_id, owner, doc)
        if points is not None:
            normalised = Normalization(**{k: doc["cloud"][k] for k in ("center", "scale")}).apply(points)
            self.store.put_blob(session_id, CLOUD_BLOB, formats.export_point_cloud(normalised, "f32"))
        return records.session_info(session_id, doc)

    def GetSession(self, request, context):
        return records.session_info(request.session_id, self._owned(request.session_id, context))

    def _sketch_image(self, request, doc: dict) -> tuple[bytes, str]:
        which = request.WhichOneof("drawing")
        if which == "sketch":
            if not request.sketch.data:
                raise InvalidArgument("sketch.data is empty")
            formats.load_image(request.sketch.data, name="sketch", limits=self.config.limits)  # validate
            return request.sketch.data, "sketch"
        if which == "strokes":
            polylines, w, h, lw = convert.strokes_from_proto(request.strokes, self.config.limits)
            return formats.encode_png(strokes_to_image(polylines, w, h, lw)), "strokes"
        if which == "reuse_contours":
            it = self._iteration(doc, -1)
            if not it.get("contours_blob"):
                raise FailedPrecondition("no contours to reuse: ExtractContours first")
            return self.store.get_blob(request.session_id, it["contours_blob"]), "contours"
        raise InvalidArgument("drawing: set sketch, strokes or reuse_contours")

    def SubmitSketch(self, request, context):
        doc = self._owned(request.session_id, context)
        rid = check_name("request_id", request.request_id) if request.request_id else ""
        earlier = doc.get("calls", {}).get(rid) if rid else None
        if earlier is not None:
            state = progress.state_of(earlier)
            if state == progress.STORED:  # sent again after it stored: that iteration's answer again
                it = self._iteration(doc, earlier["iteration"])
                return self._answer(it["index"], it["hits"], context)
            if state == progress.RUNNING:
                raise FailedPrecondition(f"request {rid} is still running (GetProgress follows it)")
        check("iterations", len(doc["iterations"]) + 1, self.config.max_iterations)
        k = request.k or DEFAULT_K
        check("k", k, self.config.limits.max_k)
        png, source = self._sketch_image(request, doc)
        camera = convert.camera_from_proto(request.camera, self.config.limits)
        now = time.time()
        stages = progress.plan(bool(doc["cloud"]) and self.config.rerank_top > 0)
        call = progress.Call(rid, stages, now, now + self._timeout(context)) if rid else None

        def note(**fields):  # the call's progress in the session, for GetProgress (with a request_id)
            if call is not None:
                self._update(request.session_id, context, lambda d: call.record(d, **fields))

        try:
            return self._submit(request, context, doc, png, source, camera, k, call, note)
        except BaseException as exc:
            gone = isinstance(exc, Cancelled) or (context is not None and not context.is_active())
            why = "cancelled" if gone else f"failed: {exc}"
            try:
                note(state=progress.ENDED, detail=why[:200])
            except Exception:  # noqa: BLE001 - the store failing too: the call's own error says more
                log.warning("could not record the end of request %s", rid, exc_info=True)
            raise

    def _submit(self, request, context, doc, png, source, camera, k, call, note):
        note(stage=progress.SEARCH)
        t0 = time.perf_counter()
        resp = self._call(
            self.retrieval.Search,
            retrieval_pb2.SearchRequest(
                sketch=common_pb2.Image(data=png),
                k=k,
                category=request.category,
                with_thumbnails=self.config.thumbnail_size == thumbnails.SIDE,
            ),
            context,
            "Search",
        )
        t1 = time.perf_counter()
        timings = {"search_s": t1 - t0}
        hits = [records.hit_to_dict(h) for h in resp.hits]
        built = {h.model_id: h.thumbnail for h in resp.hits if h.thumbnail.data}  # the index's, of database views
        cloud = self._cloud(request.session_id) if doc["cloud"] else None
        if cloud is not None and self.config.rerank_top > 0 and hits:
            note(stage=progress.RERANK)
            hits = self._rerank(cloud, camera, hits, context)
            timings["rerank_s"] = time.perf_counter() - t1
        note(stage=progress.THUMBNAILS)
        t2 = time.perf_counter()
        answer = self._answer(-1, hits, context, built)
        timings["thumbnails_s"] = time.perf_counter() - t2
        note(stage=progress.STORE)
        checkpoint(context, "storing the iteration")  # a caller gone by now gets no iteration
        blob = f"sketch-{uuid.uuid4().hex[:12]}"
        self.store.put_blob(request.session_id, blob, png)

        assigned = {}

        def append(d):  # may run again on a conflict: the last run is the one stored
            assigned["index"] = index = len(d["iterations"])
            d["iterations"].append(
                records.new_iteration(index, camera, hits, blob, request.sketch_seconds, source, timings)
            )
            d["current"] = index
            if call is not None:  # stored and said so in one write: no moment when it is neither
                call.record(d, state=progress.STORED, iteration=index)
            return d

        self._update(request.session_id, context, append)
        answer.iteration = assigned["index"]
        return answer

    def _answer(self, index: int, hits: list[dict], context, built=None) -> session_pb2.SubmitSketchResponse:
        """The hits with their thumbnails: the index build's (built: model id -> Image, for hits at
        database views), the others rendered THUMBNAILS_IN_FLIGHT at a time (the render service
        caches views): one sketch's thumbnails must not take every render slot other users need."""
        protos = [records.hit_to_proto(h) for h in hits]
        checkpoint(context, "thumbnails")
        size, built = self.config.thumbnail_size, built or {}
        todo = [p for p in protos if p.model_id not in built]
        rendered = {}
        for start in range(0, len(todo), THUMBNAILS_IN_FLIGHT):
            batch = todo[start : start + THUMBNAILS_IN_FLIGHT]
            futures = [self._start(self.render.RenderViews, self._thumbnail_request(p), context) for p in batch]
            for p, f in zip(batch, futures, strict=True):
                rendered[p.model_id] = thumbnails.image(self._result(f, "thumbnail").views[0], size)
        thumbs = [built.get(p.model_id) or rendered[p.model_id] for p in protos]
        return session_pb2.SubmitSketchResponse(
            iteration=index,
            hits=[
                session_pb2.HitWithThumbnail(
                    hit=p,
                    thumbnail=t,
                    fit_error=h.get("fit", {}).get("fit_error", 0.0),
                    fused_score=h.get("fused_score", 0.0),
                )
                for p, t, h in zip(protos, thumbs, hits, strict=True)
            ],
        )

    def GetProgress(self, request, context):
        doc = self._owned(request.session_id, context)
        rid = check_name("request_id", request.request_id)
        entry = doc.get("calls", {}).get(rid)
        if entry is None:
            raise NotFound(f"session {request.session_id} has no request {rid} (not started, or long ago)")
        return progress.to_proto(rid, entry)

    def _align_request(self, cloud: bytes, camera: Camera, hit: dict, quick: bool = False) -> align_pb2.AlignRequest:
        """ICP of a hit's model onto the cloud, starting from the hit's matched view; quick: the
        re-ranking's fit (SessionConfig.rerank_control_points)."""
        params = align_pb2.AlignParameters(estimate_scale=self.config.estimate_scale)
        if quick:
            params.control_points = self.config.rerank_control_points
            params.max_iterations = self.config.rerank_iterations
            params.fit_error_samples = self.config.rerank_fit_samples
        return align_pb2.AlignRequest(
            cloud=common_pb2.PointCloud(data=cloud, format="f32"),
            model=common_pb2.ModelRef(model_id=hit["model_id"]),
            from_view=align_pb2.ViewCorrespondence(
                matched_view_direction=convert.vec3_to_proto(hit["direction"]),
                sketch_camera=convert.camera_to_proto(camera),
                matched_view_up=convert.vec3_to_proto(hit["view_camera"]["up"]),
            ),
            params=params,
        )

    def _rerank(self, cloud: bytes, camera: Camera, hits: list[dict], context) -> list[dict]:
        """Align the top hits to the cloud (concurrently) and reorder them by the fused score.

        Each aligned hit keeps its alignment; a full one (rerank_control_points = 0) spares
        ChooseModel on it a second ICP, a quick one is marked so and ChooseModel fits again."""
        top = hits[: self.config.rerank_top]
        quick = self.config.rerank_control_points > 0
        checkpoint(context, "re-ranking")
        futures = [self._start(self.align.Align, self._align_request(cloud, camera, h, quick), context) for h in top]
        for h, f in zip(top, futures, strict=True):
            h["fit"] = {**records.alignment_to_dict(self._result(f, "re-ranking")), "quick": quick}
        fused = rerank.fused_scores(
            [h["score"] for h in top], [h["fit"]["fit_error"] for h in top], self.config.rerank_weight
        )
        for h, v in zip(top, fused, strict=True):
            h["fused_score"] = float(v)
        order = rerank.rerank_order(fused)
        return [top[i] for i in order] + hits[len(top) :]

    def _thumbnail_request(self, hit) -> render_pb2.RenderViewsRequest:
        """The hit's view at thumbnails.OVERSAMPLE times the thumbnail's side, to crop to the model."""
        side = self.config.thumbnail_size * thumbnails.OVERSAMPLE
        cam = common_pb2.Camera()
        cam.CopyFrom(hit.view_camera)  # the hit itself keeps the index's camera, as the client sees it
        cam.width, cam.height = side, side
        return render_pb2.RenderViewsRequest(model=common_pb2.ModelRef(model_id=hit.model_id), cameras=[cam])

    def ChooseModel(self, request, context):
        doc = self._owned(request.session_id, context)
        it = self._iteration(doc, request.iteration)
        if request.hit_index >= len(it["hits"]):
            raise InvalidArgument(
                f"hit_index {request.hit_index} is out of range (iteration {it['index']} has {len(it['hits'])} hits)"
            )
        hit = it["hits"][request.hit_index]
        camera = records.camera_from_dict(it["camera"])
        cloud = self._cloud(request.session_id) if doc["cloud"] else None
        out = session_pb2.ChooseModelResponse(iteration=it["index"], model_id=hit["model_id"])
        t0 = time.perf_counter()
        timings = {}
        if cloud is None:  # retrieval-only session: the model stays in model space
            pose, fitness, rmse, iters, fit = np.eye(4), 0.0, 0.0, 0, {}
        else:
            fit = hit.get("fit")  # aligned already by the re-ranking (fully, unless quick)
            if fit is None or fit.get("quick"):
                fit = records.alignment_to_dict(
                    self._call(self.align.Align, self._align_request(cloud, camera, hit), context, "ChooseModel")
                )
            pose = np.asarray(fit["pose"]).reshape(4, 4)
            fitness, rmse, iters = fit["fitness"], fit["inlier_rmse"], fit["iterations"]
            t1 = time.perf_counter()
            timings["align_s"] = t1 - t0
            out.overlay_before.CopyFrom(
                self._overlay(cloud, hit["model_id"], np.asarray(fit["initial_pose"]).reshape(4, 4), camera, context)
            )
            out.overlay_after.CopyFrom(self._overlay(cloud, hit["model_id"], pose, camera, context))
            timings["overlay_s"] = time.perf_counter() - t1
        chosen = {
            "hit_index": int(request.hit_index),
            "model_id": hit["model_id"],
            "score": hit["score"],
            "pose": pose.ravel().tolist(),
            "fitness": fitness,
            "inlier_rmse": rmse,
            "icp_iterations": iters,
            "fit_error": fit.get("fit_error", 0.0),
        }

        def record(d):
            target = d["iterations"][it["index"]]
            target["chosen"], target["contours_blob"] = chosen, None
            target["timings"].update(timings)
            d["current"] = it["index"]
            return d

        self._update(request.session_id, context, record)
        out.pose.CopyFrom(convert.matrix_to_proto(pose))
        out.fitness, out.inlier_rmse = fitness, rmse
        return out

    def ExtractContours(self, request, context):
        doc = self._owned(request.session_id, context)
        it = self._iteration(doc, -1)
        if not it.get("chosen"):
            raise FailedPrecondition(f"iteration {it['index']} has no chosen model: ChooseModel first")
        camera = (
            convert.camera_from_proto(request.camera, self.config.limits)
            if request.HasField("camera")
            else records.camera_from_dict(it["camera"])
        )
        t0 = time.perf_counter()
        resp = self._call(
            self.render.ExtractContours,
            render_pb2.ExtractContoursRequest(
                model=common_pb2.ModelRef(model_id=it["chosen"]["model_id"]),
                pose=convert.matrix_to_proto(np.asarray(it["chosen"]["pose"]).reshape(4, 4)),
                camera=convert.camera_to_proto(camera),
            ),
            context,
            "ExtractContours",
        )
        blob = f"contours-{uuid.uuid4().hex[:12]}"
        self.store.put_blob(request.session_id, blob, resp.image.data)
        elapsed = time.perf_counter() - t0

        def record(d):
            target = d["iterations"][it["index"]]
            target["contours_blob"] = blob
            target["timings"]["contours_s"] = elapsed
            return d

        self._update(request.session_id, context, record)
        return session_pb2.SessionContoursResponse(image=resp.image, strokes=resp.strokes)

    def Revert(self, request, context):
        def revert(d):
            if not 0 <= request.iteration < len(d["iterations"]):
                raise NotFound(f"iteration {request.iteration} does not exist (the session has {len(d['iterations'])})")
            d["current"] = request.iteration
            return d

        self._owned(request.session_id, context)
        return records.session_info(request.session_id, self._update(request.session_id, context, revert))

    def ListIterations(self, request, context):
        doc = self._owned(request.session_id, context)
        return session_pb2.ListIterationsResponse(
            iterations=[records.iteration_to_proto(it) for it in doc["iterations"]], current_iteration=doc["current"]
        )

    def Export(self, request, context):
        fmt = (request.format or "obj").lower()
        allowed = self.config.export_formats.split(",")
        if fmt not in allowed:
            raise InvalidArgument(f"format must be one of {', '.join(allowed)}, got {request.format!r}")
        doc = self._owned(request.session_id, context)
        it = self._iteration(doc, -1)
        if not it.get("chosen"):
            raise FailedPrecondition(f"iteration {it['index']} has no chosen model: ChooseModel first")
        if self.models is None:
            raise FailedPrecondition("Export needs the model store (set CLOUDSKETCH_SESSION_MODEL_DIR)")
        model_id = it["chosen"]["model_id"]
        mesh, model_norm = self.models.load(model_id)
        transform = np.asarray(it["chosen"]["pose"]).reshape(4, 4)
        if doc["cloud"]:  # back to the cloud's own coordinates and units
            norm = Normalization(center=tuple(doc["cloud"]["center"]), scale=doc["cloud"]["scale"])
            transform = norm.to_original_matrix() @ transform
        else:  # no cloud: the model in its own file's coordinates
            transform = model_norm.to_original_matrix()
        out = mesh.copy()
        out.apply_transform(transform)
        return session_pb2.ExportResponse(
            mesh=common_pb2.Mesh(data=formats.export_mesh(out, fmt), format=fmt), model_id=model_id
        )

    def DeleteSession(self, request, context):
        self._owned(request.session_id, context)
        self.store.delete(request.session_id)
        return session_pb2.DeleteSessionResponse()


class SessionService:
    def __init__(self, config: SessionConfig):
        self.config = config
        self.store = make_store(config.redis_url, namespace=config.namespace, ttl_seconds=config.ttl_seconds)
        models = ModelStore(config.model_dir, limits=config.limits) if config.model_dir else None
        self.servicer = SessionServicer(config, self.store, models)
        self.bindings = [
            ServiceBinding(
                session_pb2.DESCRIPTOR.services_by_name["Session"].full_name,
                session_pb2_grpc.add_SessionServicer_to_server,
                self.servicer,
                expensive=EXPENSIVE,
            )
        ]
        self._stopping = threading.Event()
        self._watcher: threading.Thread | None = None

    def watch_health(self, health) -> None:
        """NOT_SERVING while the state store is unreachable (every call would fail), SERVING once it is
        back: a thread pings it every HEALTH_PING_S (services.core.server calls this when serving)."""

        def watch():
            while not self._stopping.is_set():
                try:
                    self.store.ping()
                    health.report(True, "state store reachable")
                except Exception as exc:  # Unavailable, or whatever a broken store raises
                    health.report(False, f"state store unreachable: {exc}")
                self._stopping.wait(HEALTH_PING_S)

        self._watcher = threading.Thread(target=watch, name="session-health", daemon=True)
        self._watcher.start()

    def close(self) -> None:
        self._stopping.set()
        if self._watcher is not None:
            self._watcher.join(10)
        self.servicer.close()


def load_config(toml_path=None, **overrides) -> SessionConfig:
    return load(SessionConfig, "session", toml_path, **overrides)
