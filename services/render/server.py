"""The render service: contour views, contour extraction and overlays over gRPC."""

from __future__ import annotations

import functools
import logging
import time
from dataclasses import replace

from cloudsketch.v1 import render_pb2, render_pb2_grpc
from services.core import convert, formats, plugins
from services.core.camera import DEFAULT_SIZE
from services.core.client import downstream_timeout
from services.core.config import load
from services.core.errors import InvalidArgument
from services.core.limits import Limits, check
from services.core.lru import Lru, digest
from services.core.metrics import ServiceMetrics
from services.core.model_ref import cloud_from_proto, resolve_model
from services.core.model_store import ModelStore
from services.core.plugins import PluginError
from services.core.server import ServiceBinding
from services.core.views import cameras_for, view_set
from services.retrieval import view_inputs

from .config import RenderConfig
from .contours import extract_contours
from .line_drawing import line_drawing
from .overlay import render_overlay
from .renderer import Renderer
from .worker import RenderWorker

log = logging.getLogger("cloudsketch.render")

# The calls services.core.admission bounds; the others are cheap and never wait behind them.
EXPENSIVE = frozenset({"RenderViews", "ExtractContours", "RenderOverlay", "DescribeModels"})
MAX_GRAY = 255  # threshold is a gray level of the 8-bit render


def make_renderer_factory(config: RenderConfig):
    cls = plugins.load_class(plugins.RENDERERS, config.renderer, Renderer)
    return functools.partial(cls, platform=config.platform)


def renderer_limits(limits: Limits, worker: RenderWorker) -> Limits:
    """The configured limits, with max_image_side lowered to what the renderer's GL driver draws."""
    driver = worker.call(lambda r: r.max_image_side)
    return limits if driver is None else replace(limits, max_image_side=min(limits.max_image_side, driver))


def check_contour_params(request, limits: Limits) -> None:
    """ExtractContours' knobs: each one's cost grows with its value, so each has a bound."""
    if request.median_ksize and request.median_ksize % 2 == 0:
        raise InvalidArgument(f"median_ksize must be odd, got {request.median_ksize}")
    check("median_ksize", request.median_ksize, limits.max_median_ksize, "max_median_ksize")
    if request.threshold > MAX_GRAY:
        raise InvalidArgument(f"threshold must be 0-{MAX_GRAY} (a gray level), got {request.threshold}")
    check("line_width", request.line_width, limits.max_line_width, "max_line_width")


def _image(array) -> convert.pb.Image:
    return convert.pb.Image(data=formats.encode_png(array), format="png", width=array.shape[1], height=array.shape[0])


class RenderServicer(render_pb2_grpc.RenderServicer):
    def __init__(
        self,
        config: RenderConfig,
        worker: RenderWorker,
        store: ModelStore | None,
        metrics: ServiceMetrics | None = None,
    ):
        self.config, self.worker, self.store = config, worker, store
        self.views: Lru[render_pb2.RenderedView] = Lru(config.view_cache_size)
        self.descriptors: Lru = Lru(4)
        self.limits = renderer_limits(config.limits, worker)
        metrics = metrics or ServiceMetrics()
        self.render_seconds = metrics.histogram(
            "cloudsketch_render_seconds", "Time a call held the GL worker (its renders), by method", ("method",)
        )

    def _on_gl(self, method: str, fn, context):
        """fn(renderer) on the GL worker, timed (the wait for the worker is not)."""
        timer = self.render_seconds.labels(method)

        def timed(renderer):
            with timer.time():
                return fn(renderer)

        return self.worker.call(timed, timeout=downstream_timeout(context, self.config.call_timeout_s))

    def _cameras(self, request):
        limits = self.limits
        if request.cameras:
            check("cameras", len(request.cameras), limits.max_views_per_request)
            return [convert.camera_from_proto(c, limits, f"cameras[{i}]") for i, c in enumerate(request.cameras)]
        dirs = view_set(request.view_set or self.config.view_set, limits.max_views_per_request)
        size = {"width": request.width or DEFAULT_SIZE, "height": request.height or DEFAULT_SIZE}
        for side, value in size.items():
            check(side, value, limits.max_image_side, "max_image_side")
        check("width*height", size["width"] * size["height"], limits.max_image_pixels)
        return cameras_for(dirs, **size)

    def RenderViews(self, request, context):
        """Views drawn before (the same mesh, camera, pose and mode: thumbnails of database views,
        view refinement's rings) come from the view cache; only the others are rendered."""
        mesh, _, _ = resolve_model(request.model, self.store, self.limits)
        cameras = self._cameras(request)
        pose = convert.matrix_from_proto(request.pose if request.HasField("pose") else None)
        if request.line_mode not in (render_pb2.LINE_MODE_UNSPECIFIED, *convert.LINE_MODE_NAMES):
            raise InvalidArgument(f"line_mode {request.line_mode} is not a LineMode")
        mode = convert.LINE_MODE_NAMES.get(request.line_mode, self.config.line_mode)
        scene = (digest(mesh.vertices, mesh.faces, pose), mode, request.skip_shaded)
        keys = [(*scene, convert.camera_to_proto(cam).SerializeToString(deterministic=True)) for cam in cameras]
        views = {k: v for k in keys if (v := self.views.peek(k)) is not None}
        missing = [(k, cam) for k, cam in zip(keys, cameras, strict=True) if k not in views]

        def work(renderer):
            return [(k, cam, renderer.render(mesh, cam, pose)) for k, cam in missing]

        for key, cam, result in self._on_gl("RenderViews", work, context) if missing else ():
            view = render_pb2.RenderedView(
                camera=convert.camera_to_proto(cam),
                line_drawing=_image(line_drawing(result, mode)),
                direction=convert.vec3_to_proto(cam.direction),
            )
            if not request.skip_shaded:
                view.shaded.CopyFrom(_image(result.color))
            views[key] = self.views.get(key, lambda v=view: v)
        return render_pb2.RenderViewsResponse(views=[views[k] for k in keys])

    def ExtractContours(self, request, context):
        check_contour_params(request, self.limits)
        mesh, _, _ = resolve_model(request.model, self.store, self.limits)
        camera = convert.camera_from_proto(request.camera, self.limits)
        pose = convert.matrix_from_proto(request.pose if request.HasField("pose") else None)
        result = self._on_gl("ExtractContours", lambda r: r.render(mesh, camera, pose), context)
        image, polylines = extract_contours(
            result.color,
            median_ksize=request.median_ksize or 5,
            threshold=request.threshold or 250,
            line_width=request.line_width or 2,
        )
        return render_pb2.ExtractContoursResponse(
            image=_image(image),
            strokes=convert.strokes_to_proto(polylines, camera.width, camera.height, request.line_width or 2),
        )

    def RenderOverlay(self, request, context):
        points = cloud_from_proto(request.cloud, request.normalize_cloud, self.limits)
        mesh, _, _ = resolve_model(request.model, self.store, self.limits)
        camera = convert.camera_from_proto(request.camera, self.limits)
        pose = convert.matrix_from_proto(request.pose if request.HasField("pose") else None)
        rgba = self._on_gl("RenderOverlay", lambda r: render_overlay(r, points, mesh, pose, camera), context)
        return render_pb2.RenderOverlayResponse(image=_image(rgba))

    def DescribeModels(self, request, context):
        """The index build's per-model work (services.retrieval.view_inputs): GL renders on the worker,
        line drawings and descriptor inputs on this handler's thread, so that calls overlap."""
        limits = self.limits
        if not request.models:
            raise InvalidArgument("models: give at least one model")
        check("models", len(request.models), limits.max_models_per_describe, "max_models_per_describe")
        if request.line_mode not in (render_pb2.LINE_MODE_UNSPECIFIED, *convert.LINE_MODE_NAMES):
            raise InvalidArgument(f"line_mode {request.line_mode} is not a LineMode")
        mode = convert.LINE_MODE_NAMES.get(request.line_mode, self.config.line_mode)
        size = {"width": request.width or 256, "height": request.height or 256}
        if size != view_inputs.DRAWING_SIZE:  # the database drawings' size is the descriptors' premise
            raise InvalidArgument(f"width x height must be {view_inputs.DRAWING_SIZE} (the database drawings')")
        dirs = view_set(request.view_set or self.config.view_set, limits.max_views_per_request)
        descriptor = self._descriptor(request.descriptor, request.descriptor_params_json)
        response = render_pb2.DescribeModelsResponse(directions=[convert.vec3_to_proto(d) for d in dirs])
        for i, ref in enumerate(request.models):
            mesh, _, name = resolve_model(ref, self.store, limits, f"models[{i}]")
            start = time.perf_counter()
            renders = self._on_gl("DescribeModels", lambda r, m=mesh: view_inputs.render_views(r, m, dirs), context)
            views = view_inputs.describe_renders(renders, mode, descriptor, time.perf_counter() - start)
            response.models.append(view_inputs.model_to_proto(name, views))
            check(
                "response bytes", response.ByteSize(), limits.max_message_bytes, "max_message_bytes: send fewer models"
            )
        return response

    def _descriptor(self, name: str, params_json: str):
        """An unfitted descriptor plugin, kept per (name, params): its filter banks are built once."""
        spec = view_inputs.DescriptorSpec.from_json(name, params_json)
        try:
            return self.descriptors.get((spec.name, spec.params_json), spec.make)
        except (PluginError, TypeError, ValueError) as exc:
            raise InvalidArgument(f"descriptor {name!r} with {spec.params_json}: {exc}") from None

    def GetViewSet(self, request, context):
        dirs = view_set(request.name or self.config.view_set, self.limits.max_views_per_request)
        return render_pb2.ViewSet(
            name=request.name or self.config.view_set, directions=[convert.vec3_to_proto(d) for d in dirs]
        )


class RenderService:
    """Owns the GL worker; `bindings` is what services.core.server.serve hosts."""

    def __init__(self, config: RenderConfig):
        self.config = config
        self.metrics = ServiceMetrics()
        self.worker = RenderWorker(make_renderer_factory(config))
        log.info("rendering with %s", self.worker.call(lambda r: getattr(r, "gl_renderer", type(r).__name__)))
        store = ModelStore(config.model_dir, limits=config.limits) if config.model_dir else None
        self.bindings = [
            ServiceBinding(
                render_pb2.DESCRIPTOR.services_by_name["Render"].full_name,
                render_pb2_grpc.add_RenderServicer_to_server,
                RenderServicer(config, self.worker, store, self.metrics),
                expensive=EXPENSIVE,
            )
        ]

    def watch_health(self, health) -> None:
        """NOT_SERVING while the GL worker is broken, SERVING once it renders again (services.core.server)."""
        self.worker.watch(health.report)

    def close(self) -> None:
        self.worker.close()


def load_config(toml_path=None, **overrides) -> RenderConfig:
    return load(RenderConfig, "render", toml_path, **overrides)
