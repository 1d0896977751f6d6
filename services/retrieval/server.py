"""The retrieval service: sketch search over the index, and adding models to it live."""

from __future__ import annotations

import logging
import sys
import threading
from collections.abc import Iterator

import faiss
import grpc
import numpy as np

from cloudsketch.v1 import common_pb2, render_pb2, render_pb2_grpc, retrieval_pb2, retrieval_pb2_grpc
from services.core import convert, formats, thumbnails
from services.core.camera import DEFAULT_SIZE
from services.core.client import downstream_timeout, service_channel
from services.core.config import load
from services.core.defaults import DEFAULT_K
from services.core.errors import AlreadyExists, FailedPrecondition, InvalidArgument
from services.core.limits import check
from services.core.metrics import ServiceMetrics
from services.core.model_store import ModelStore, parse_model_id
from services.core.server import ServiceBinding

from . import view_refinement
from .backend import make_backend
from .config import RetrievalConfig
from .index import SearchOptions, SketchIndex
from .records import Hit

log = logging.getLogger("cloudsketch.retrieval")

# The calls services.core.admission bounds; the others are cheap and never wait behind them.
EXPENSIVE = frozenset({"Search", "AddModels"})


def hit_message(hit: Hit, index: SketchIndex, with_thumbnail: bool = False) -> retrieval_pb2.Hit:
    """The hit as sent; with_thumbnail: with the build's thumbnail of its view when the index has one."""
    png = index.thumbnail(hit) if with_thumbnail else None
    return retrieval_pb2.Hit(
        model_id=hit.model_id,
        category=hit.category,
        score=float(hit.score),
        view_index=int(hit.view_index),
        view_direction=convert.vec3_to_proto(hit.direction),
        view_camera=convert.camera_to_proto(index.view_camera(hit.direction, hit.roll_deg)),
        roll_deg=float(hit.roll_deg),
        thumbnail=thumbnails.as_image(png, thumbnails.SIDE) if png else None,
    )


class RetrievalServicer(retrieval_pb2_grpc.RetrievalServicer):
    def __init__(self, config: RetrievalConfig, index: SketchIndex, store: ModelStore | None):
        self.config, self.index, self.store = config, index, store
        self.pooling, self.turns, self.refinement = config.pooling, config.turns, config.refinement
        self._channel = service_channel(config.render_address, config, "retrieval")
        self._render = render_pb2_grpc.RenderStub(self._channel)

    def Search(self, request, context):
        limits = self.config.limits
        k = request.k or DEFAULT_K
        check("k", k, limits.max_k)
        if not request.sketch.data:
            raise InvalidArgument("sketch.data is empty")
        sketch = formats.load_image(request.sketch.data, name="sketch", limits=limits)
        options = SearchOptions(
            k=k,
            category=request.category or None,
            pooling=self.pooling,
            turns=self.turns,
            refinement=self.refinement,
            drawer=lambda requests: self._draw(requests, context),
        )
        hits = self.index.search(sketch, options)
        return retrieval_pb2.SearchResponse(hits=[hit_message(h, self.index, request.with_thumbnails) for h in hits])

    def _line_mode(self) -> int:
        """The render request's line mode: the one the index was drawn with."""
        return convert.LINE_MODE_ENUMS.get(self.index.camera_params.get("line_mode", self.config.line_mode), 0)

    def _draw(self, requests, context) -> Iterator[list[np.ndarray]]:
        """View refinement's drawings, by the render service: one RenderViews per model, all sent at
        once; each model's drawings are yielded as its answer comes (in the requests' order), so that
        refinement describes one model's ring while the render service draws the next."""
        timeout = downstream_timeout(context, self.config.downstream_timeout_s)
        futures = [
            self._render.RenderViews.future(
                render_pb2.RenderViewsRequest(
                    model=common_pb2.ModelRef(model_id=model_id),
                    cameras=[convert.camera_to_proto(c) for c in cameras],
                    line_mode=self._line_mode(),
                    skip_shaded=True,
                ),
                timeout=timeout,
            )
            for model_id, cameras in requests
        ]
        return self._drawings_of(futures)

    def _drawings_of(self, futures) -> Iterator[list[np.ndarray]]:
        try:
            for f in futures:
                yield [formats.load_image(v.line_drawing.data, name="line drawing") for v in f.result().views]
        except grpc.RpcError as exc:
            raise view_refinement.DrawingUnavailable(
                f"render service at {self.config.render_address}: {exc.code().name}: {exc.details()}"
            ) from exc
        finally:  # a refinement that stopped early (an error, a cancelled call) leaves no drawing running
            for f in futures:
                f.cancel()

    def AddModels(self, request, context):
        if not request.models:
            raise InvalidArgument("models: nothing to add")
        if self.store is None:
            raise FailedPrecondition(
                "AddModels needs a model store (set CLOUDSKETCH_RETRIEVAL_MODEL_DIR) "
                "so that render and align can find the new models"
            )
        check("models", len(request.models), self.config.limits.max_models_per_add)
        with _ADDING:  # one at a time: each checks the index and the store before the other writes
            added = add_models_atomically(
                request.models, self.index, self.store, self.config.limits, lambda m: self._views_of(m, context)
            )
        if self.config.index_dir is not None:
            self.index.save(self.config.index_dir)
        return retrieval_pb2.AddModelsResponse(model_ids=added, total_models=self.index.model_count)

    def _views_of(self, m, context) -> tuple[list[np.ndarray], np.ndarray, list[bytes]]:
        """The index's drawings of a new model (by the render service), their view directions and
        thumbnails (framed from the same renders, as the index build frames them)."""
        cam = self.index.camera_params
        req = render_pb2.RenderViewsRequest(
            model=common_pb2.ModelRef(mesh=m.mesh),
            view_set=self.index.view_set,
            line_mode=self._line_mode(),
            width=int(cam.get("width", DEFAULT_SIZE)),
            height=int(cam.get("height", DEFAULT_SIZE)),
        )
        resp = self._render.RenderViews(req, timeout=downstream_timeout(context, self.config.downstream_timeout_s))
        drawings = [formats.load_image(v.line_drawing.data, name="line drawing") for v in resp.views]
        thumbs = []  # an index drawn at another size than the thumbnails' renders: its hits' are rendered
        if all(d.shape[:2] == (thumbnails.RENDER_SIDE,) * 2 for d in drawings):
            shaded = [formats.load_image(v.shaded.data) for v in resp.views]
            thumbs = [thumbnails.png(s, d) for s, d in zip(shaded, drawings, strict=True)]
        return drawings, np.array([convert.vec3_from_proto(v.direction) for v in resp.views]), thumbs

    def GetIndexInfo(self, request, context):
        info = self.index.info()
        turns = [retrieval_pb2.CategoryTurns(category=c, degrees=d) for c, d in info.pop("category_turns").items()]
        return retrieval_pb2.IndexInfo(**info, category_turns=turns)  # category_offsets: a map, as it is

    def close(self) -> None:
        self._channel.close()


_ADDING = threading.Lock()


def add_models_atomically(models, index: SketchIndex, store: ModelStore, limits, views_of) -> list[str]:
    """All of `models` or none: every one is checked, loaded, drawn and encoded before anything is
    written; a store write that fails removes the files written before it. -> the new model ids."""
    seen: set[str] = set()
    ready = []
    for i, m in enumerate(models):
        model_id = f"{m.category}/{m.name}"
        parse_model_id(model_id)
        if model_id in seen:
            raise InvalidArgument(f"models[{i}]: {model_id!r} is named twice in this request")
        seen.add(model_id)
        if model_id in {e.model_id for e in index.models}:
            raise InvalidArgument(f"models[{i}]: {model_id!r} is already in the index")
        if model_id in store:
            raise AlreadyExists(f"models[{i}]: {model_id!r} is already in the model store")
        fmt = m.mesh.format or "off"  # what the store writes it as
        formats.load_mesh(m.mesh.data, fmt=fmt, name=f"models[{i}].mesh", limits=limits)
        ready.append((m, fmt))
    encoded = []
    for m, fmt in ready:
        drawings, directions, thumbs = views_of(m)
        if not drawings:
            raise FailedPrecondition(f"the render service drew no views of {m.category}/{m.name}")
        encoded.append((m, fmt, np.stack([index.descriptor.compute(d) for d in drawings]), directions, thumbs))
    written = []
    try:
        for m, fmt, *_ in encoded:
            written.append(store.add(m.category, m.name, m.mesh.data, fmt))
    except BaseException:
        for entry in written:
            entry.path.unlink(missing_ok=True)
        raise
    for entry, (m, _, vectors, directions, thumbs) in zip(written, encoded, strict=True):
        index.add_encoded(entry.id, m.category, str(entry.path), vectors, directions, thumbnails=thumbs)
        log.info("added %s (%d views)", entry.id, len(vectors))
    return [entry.id for entry in written]


def search_threads(n: int) -> None:
    """FAISS's threads, and PyTorch's where the index's descriptor loaded it, for one search: gRPC
    serves searches in parallel, and a sketch's one network pass on two threads cost 16 ms more CPU
    than on one (of 57) for the same wall time."""
    faiss.omp_set_num_threads(max(1, n))
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(max(1, n))


class RetrievalService:
    def __init__(self, config: RetrievalConfig):
        if config.index_dir is None:
            raise ValueError(
                "retrieval: no index (set CLOUDSKETCH_RETRIEVAL_INDEX_DIR; build one with `cloudsketch index build`)"
            )
        self.config = config
        index = SketchIndex.load(config.index_dir, backend_factory=lambda name, dim: make_backend(name, dim, config))
        search_threads(config.search_threads)
        store = ModelStore(config.model_dir, limits=config.limits) if config.model_dir else None
        self.servicer = RetrievalServicer(config, index, store)
        self.metrics = ServiceMetrics()  # the index as it is now (AddModels grows it)
        self.metrics.gauge("cloudsketch_index_models", "Models in the index", lambda: self.servicer.index.model_count)
        self.metrics.gauge("cloudsketch_index_views", "Views in the index", lambda: self.servicer.index.view_count)
        self.bindings = [
            ServiceBinding(
                retrieval_pb2.DESCRIPTOR.services_by_name["Retrieval"].full_name,
                retrieval_pb2_grpc.add_RetrievalServicer_to_server,
                self.servicer,
                expensive=EXPENSIVE,
            )
        ]

    def close(self) -> None:
        self.servicer.close()


def load_config(toml_path=None, **overrides) -> RetrievalConfig:
    return load(RetrievalConfig, "retrieval", toml_path, **overrides)
