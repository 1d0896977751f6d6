"""The index build: every view of every model drawn, described, the descriptor fitted, all indexed.

build_index renders a model store (<Category>/<model>.<ext>) in parallel worker processes: each owns
a GL context (a renderer) and a copy of the unfitted descriptor, and turns one model into its views'
descriptor inputs (compact local features for a LocalFeatureDescriptor, else the line drawings).
The main process writes each model's to a spill file as it comes (model_records), fits the descriptor
once over them (at most fit_models of them: fit_sample), reading them back one at a time, encodes
each and writes the index directory.
index_from_drawings does the same in memory for drawings already made; render_drawings draws the
views alone, for callers that describe them more than one way (bench.variants).
"""

from __future__ import annotations

import inspect
import logging
import multiprocessing as mp
import os
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from services.core import plugins
from services.core.model_store import ModelEntry, ModelStore
from services.core.views import view_set as make_view_set

from .backend import IndexBackend, make_backend
from .descriptor import Descriptor, LocalFeatureDescriptor, descriptor_class
from .fit_sample import check_fit_models, fit_sample
from .index import SketchIndex
from .model_records import ModelSpill
from .records import ModelDrawings
from .render_pool import RenderPool
from .view_inputs import DRAWING_SIZE, DescriptorSpec, ModelViews, describe_renders, descriptor_input, render_views

log = logging.getLogger("cloudsketch.index")


@dataclass(frozen=True)
class ViewDrawing:
    """How every database view is drawn (picklable: the worker processes get it)."""

    renderer: str  # a plugins.RENDERERS entry point
    platform: str  # its GL platform
    directions: np.ndarray  # (V, 3) view directions
    line_mode: str

    @classmethod
    def configured(cls, view_set: str, line_mode: str, config_path=None) -> ViewDrawing:
        """With the render service's renderer and platform (its config)."""
        from services.render.server import load_config

        render = load_config(config_path)
        return cls(render.renderer, render.platform, make_view_set(view_set), line_mode)

    @property
    def camera_params(self) -> dict:
        """What the index keeps of how its views were drawn (SketchIndex.camera_params); its
        renderer too, so that views drawn later in-process are drawn by the same one."""
        return {**DRAWING_SIZE, "line_mode": self.line_mode, "renderer": self.renderer}


@dataclass(frozen=True)
class BuildReport:
    index: SketchIndex
    models: int
    views_per_model: int
    render_s: float  # wall seconds of drawing and descriptor inputs (worker processes or render services)
    train_s: float  # wall seconds of the fit and the encoding
    # Seconds per stage summed over the models: draw and describe (where they ran; core-seconds
    # of the workers), fit and encode (in this process).
    stages: dict = field(default_factory=dict)


def fit_and_index(
    descriptor: Descriptor,
    backend: IndexBackend,
    models: Sequence[ModelDrawings],
    views: Sequence[ModelViews] | Callable[[Sequence[int]], Iterable[ModelViews]],
    view_set_name: str,
    camera_params: dict | None = None,
    timings: dict | None = None,
    fit_models: int | None = None,
) -> SketchIndex:
    """Fit the descriptor on the descriptor inputs of fit_sample(len(models), fit_models), then encode
    and index every model in order, one at a time, with its views' thumbnails when it has them.
    views: each model's ModelViews, or a function yielding those of the models at the positions it is
    given, in that order (the shard merge reads them from disk: only the fit's sample is held at
    once). timings: receives the seconds of "fit" and "encode"."""
    if not models:
        raise ValueError("index build: no models")
    views_of = views if callable(views) else lambda positions: (views[p] for p in positions)
    sample = fit_sample(len(models), fit_models)
    index = SketchIndex.create(descriptor, backend, view_set_name, camera_params)
    start = time.perf_counter()
    # The sample's own vectors come out of the fit (galif-bof then quantises each view once).
    fitted_vectors = _fit(descriptor, [models[p] for p in sample], [v.inputs for v in views_of(sample)])
    encoded = dict(zip(sample, fitted_vectors, strict=False))  # none for a descriptor without local features
    fitted = time.perf_counter()
    if isinstance(descriptor, LocalFeatureDescriptor):
        encode = descriptor.encode_many
    else:
        encode = lambda drawings: np.stack([descriptor.compute(d) for d in drawings])  # noqa: E731
    # One zip, not enumerate over a zip: enumerate's tuple would keep a third model's inputs alive.
    for i, m, v in zip(range(len(models)), models, views_of(range(len(models))), strict=True):
        vectors = encoded.pop(i) if i in encoded else encode(v.inputs)
        index.add_encoded(m.model_id, m.category, m.source, vectors, m.directions, m.faces, v.thumbnails)
    if timings is not None:
        timings.update(fit=fitted - start, encode=time.perf_counter() - fitted)
    return index


def _fit(descriptor: Descriptor, models: Sequence[ModelDrawings], inputs: Sequence[Sequence]) -> list[np.ndarray]:
    """Fit on these models' inputs; returns the vectors the fit made of each model's (none for a
    descriptor without local features: it encodes each drawing afresh)."""
    flat = [x for per_model in inputs for x in per_model]
    # A descriptor that learns from the database's labels gets each drawing's category and model.
    labels = (
        {
            "categories": [m.category for m, data in zip(models, inputs, strict=True) for _ in data],
            "model_ids": [m.model_id for m, data in zip(models, inputs, strict=True) for _ in data],
        }
        if descriptor.uses_labels
        else {}
    )
    if not isinstance(descriptor, LocalFeatureDescriptor):
        descriptor.fit(flat, **labels)
        return []
    vectors = descriptor.fit_encode(flat, **labels)
    return np.split(vectors, np.cumsum([len(data) for data in inputs])[:-1])


def index_from_drawings(
    descriptor: Descriptor,
    backend: IndexBackend,
    models: Iterable[ModelDrawings],
    view_set_name: str,
    camera_params: dict | None = None,
    workers: int = 1,
) -> SketchIndex:
    """Fit the descriptor on all drawings of `models` (in memory), then index them."""
    models = list(models)
    with ThreadPoolExecutor(max(1, workers)) as pool:  # FFTs and OpenCV release the GIL
        views = [ModelViews(list(pool.map(lambda d: descriptor_input(descriptor, d), m.drawings))) for m in models]
    return fit_and_index(descriptor, backend, models, views, view_set_name, camera_params)


@dataclass(frozen=True)
class BuildPlan:
    """What a build draws and describes (the configuration resolved once: a full build, a shard and
    the merge of shards agree on it)."""

    entries: list[ModelEntry]
    view_set: str
    drawing: ViewDrawing
    spec: DescriptorSpec
    config: Any  # the retrieval service's RetrievalConfig: its backend and credentials

    @classmethod
    def of(cls, models: Path, descriptor=None, view_set=None, vocab_size=None, config_path=None) -> BuildPlan:
        from services.retrieval.server import load_config

        cfg = load_config(config_path)
        entries = ModelStore(Path(models)).list_models()
        if not entries:
            raise ValueError(f"no models found in {models} (expected <Category>/<model>.<ext>)")
        view_set = view_set or cfg.view_set
        descriptor = descriptor or cfg.descriptor
        desc_kw = {"vocab_size": vocab_size or cfg.vocab_size} if _takes(descriptor, "vocab_size") else {}
        drawing = ViewDrawing.configured(view_set, cfg.line_mode, config_path)
        return cls(entries, view_set, drawing, DescriptorSpec(descriptor, desc_kw), cfg)

    def describe(
        self,
        entries: Sequence[ModelEntry] | None = None,
        workers: int | None = None,
        render_servers: Sequence[str] = (),
        send_meshes: bool = False,
        progress: bool = False,
        sink: Callable[[int, ModelViews], None] | None = None,
    ) -> list:
        """Each model's ModelViews (all, or `entries`), in order: drawn and described in local worker
        processes, or by the render services at `render_servers`. With `sink`, each is handed to
        sink(position, views) as it is done instead (memory for one model at a time)."""
        entries = self.entries if entries is None else list(entries)
        if render_servers:
            pool = RenderPool(render_servers, send_meshes=send_meshes, config=self.config)
            return pool.describe(
                entries, self.view_set, self.drawing.directions, self.drawing.line_mode, self.spec, progress, sink
            )
        workers = workers or os.cpu_count() or 1
        return _each_model(entries, self.drawing, _describe_of, self.spec, workers, progress, "render+features", sink)

    def index(
        self, entries: Sequence[ModelEntry], views, backend: str | None, timings=None, fit_models=None
    ) -> SketchIndex:
        """The descriptor fitted on a sample of the models (fit_models, None: the configured cap) and
        every one of them encoded into `backend` (None: the configured one); views, timings: as
        fit_and_index's."""
        desc = self.spec.make()
        backend_obj = make_backend(backend or self.config.backend, desc.dim, self.config)
        metas = [ModelDrawings(e.id, e.category, str(e.path), (), self.drawing.directions) for e in entries]
        cap = self.config.fit_models if fit_models is None else fit_models
        camera = self.drawing.camera_params
        return fit_and_index(desc, backend_obj, metas, views, self.view_set, camera, timings, cap)


def stage_seconds(described: Sequence[ModelViews], timings: dict | None = None) -> dict:
    """Per-stage seconds summed over the models: draw, describe, then fit and encode if timed."""
    return {
        "draw": sum(m.draw_s for m in described),
        "describe": sum(m.describe_s for m in described),
        **(timings or {}),
    }


def build_index(
    models: Path,
    out: Path,
    descriptor: str | None = None,
    backend: str | None = None,
    view_set: str | None = None,
    workers: int | None = None,
    config_path=None,
    vocab_size: int | None = None,
    progress: bool = True,
    render_servers: Sequence[str] = (),
    send_meshes: bool = False,
    fit_models: int | None = None,
) -> BuildReport:
    """Render, describe and index every model of the model store `models`, and write the index to
    `out`. None: the retrieval service's configured descriptor, backend, view set, vocabulary size,
    fit_models (the cap on the fit's sample, fit_sample); the render service's renderer; all cores.
    render_servers: render services (HOST:PORT or a DNS name) draw and describe instead of local
    processes (RenderPool; send_meshes: with the models' bytes, else by id from their own model
    store). progress: a progress bar."""
    check_fit_models(fit_models)  # before any drawing
    plan = BuildPlan.of(models, descriptor, view_set, vocab_size, config_path)
    out = Path(out)
    out.absolute().parent.mkdir(parents=True, exist_ok=True)
    # Each model's views go to a spill file beside the index as they are described, and are read
    # back one at a time: the build holds the fit's sample, not every model (model_records).
    with tempfile.TemporaryDirectory(prefix=f".{out.name}.described-", dir=out.absolute().parent) as tmp:
        names = [e.id for e in plan.entries]
        spill = ModelSpill(Path(tmp) / "models.pb", names, len(plan.drawing.directions))
        try:
            start = time.perf_counter()
            plan.describe(None, workers, render_servers, send_meshes, progress, sink=spill.add)
            rendered = time.perf_counter() - start
            records = spill.records()
        finally:
            spill.close()
        start = time.perf_counter()
        timings: dict = {}
        index = plan.index(plan.entries, records, backend, timings, fit_models)
        trained = time.perf_counter() - start
    index.save(out)
    n_views = len(plan.drawing.directions)
    log.info(
        "indexed %d models x %d views: render+features %.1f s, train+encode %.1f s",
        len(plan.entries),
        n_views,
        rendered,
        trained,
    )
    stages = stage_seconds(records.described(), timings)
    return BuildReport(index, len(plan.entries), n_views, rendered, trained, stages)


def render_drawings(
    entries: Sequence[ModelEntry], drawing: ViewDrawing, workers: int, progress: bool = False
) -> list[list[np.ndarray]]:
    """Every model's line drawings, one per view direction, drawn in worker processes."""
    described = _each_model(entries, drawing, _describe_of, DescriptorSpec("", {}), workers, progress, "render")
    return [m.inputs for m in described]


def _takes(descriptor: str, argument: str) -> bool:
    """Whether the descriptor plugin's constructor accepts `argument` (e.g. --vocab-size)."""
    return argument in inspect.signature(descriptor_class(descriptor)).parameters


# --- worker processes -------------------------------------------------------------------------
_worker: dict = {}


def _init_worker(drawing: ViewDrawing, spec: DescriptorSpec) -> None:
    import cv2

    from services.render.renderer import Renderer

    cv2.setNumThreads(1)  # one process per core already
    renderer_cls = plugins.load_class(plugins.RENDERERS, drawing.renderer, Renderer)
    _worker.update(drawing=drawing, renderer=renderer_cls(platform=drawing.platform), descriptor=spec.make())


def _describe_of(job: tuple[int, Path]) -> tuple[int, ModelViews]:
    from services.core.formats import load_mesh
    from services.core.geometry import normalize_mesh

    position, path = job
    drawing = _worker["drawing"]
    start = time.perf_counter()
    mesh, _ = normalize_mesh(load_mesh(path))
    renders = render_views(_worker["renderer"], mesh, drawing.directions)
    return position, describe_renders(renders, drawing.line_mode, _worker["descriptor"], time.perf_counter() - start)


def _each_model(
    entries: Sequence[ModelEntry],
    drawing: ViewDrawing,
    work: Callable,
    spec: DescriptorSpec,
    workers: int,
    progress: bool,
    what: str,
    sink: Callable | None = None,
) -> list:
    """work((position, mesh path)) of every model in worker processes, in the entries' order (or each
    handed to sink(position, result) as it is done)."""
    jobs = [(i, e.path) for i, e in enumerate(entries)]
    results: list = [None] * len(jobs)
    # Spawned workers: a fresh process has no GL or OpenMP state inherited from this one.
    ctx = mp.get_context("spawn")
    old = os.environ.get("OMP_NUM_THREADS")
    os.environ["OMP_NUM_THREADS"] = "1"
    try:
        with ctx.Pool(workers, initializer=_init_worker, initargs=(drawing, spec)) as pool:
            bar = tqdm(total=len(jobs), unit="model", desc=what, disable=not progress)
            for position, data in pool.imap_unordered(work, jobs):
                if sink is None:
                    results[position] = data
                else:
                    sink(position, data)
                bar.update()
            bar.close()
    finally:
        if old is None:
            os.environ.pop("OMP_NUM_THREADS", None)
        else:
            os.environ["OMP_NUM_THREADS"] = old
    return results
