"""The index build: every view of every model drawn, described, the descriptor fitted, all indexed.

build_index renders a model store (<Category>/<model>.<ext>) in parallel worker processes: each owns
a GL context (a renderer) and a copy of the unfitted descriptor, and turns one model into its views'
descriptor inputs (compact local features for a LocalFeatureDescriptor, else the line drawings).
The main process fits the descriptor once over all of them and writes the index directory.
index_from_drawings does the same in memory for drawings already made; render_drawings draws the
views alone, for callers that describe them more than one way (bench.variants).
"""

from __future__ import annotations

import inspect
import logging
import multiprocessing as mp
import os
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from services.core import plugins
from services.core.camera import Camera
from services.core.model_store import ModelEntry, ModelStore
from services.core.views import view_set as make_view_set

from .backend import IndexBackend, make_backend
from .descriptor import Descriptor, LocalFeatureDescriptor, descriptor_class, make_descriptor
from .index import SketchIndex
from .records import ModelDrawings

log = logging.getLogger("cloudsketch.index")

DRAWING_SIZE = {"width": 256, "height": 256}  # the database drawings' camera image size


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
        """What the index keeps of how its views were drawn (SketchIndex.camera_params)."""
        return {**DRAWING_SIZE, "line_mode": self.line_mode}


@dataclass(frozen=True)
class BuildReport:
    index: SketchIndex
    models: int
    views_per_model: int
    render_s: float  # rendering and descriptor inputs, in the workers
    train_s: float  # the fit and the encoding


def descriptor_input(descriptor: Descriptor, drawing: np.ndarray):
    """What the fit needs of one database drawing: its compact local features, or the drawing."""
    if isinstance(descriptor, LocalFeatureDescriptor):
        return descriptor.compact(descriptor.local_features(drawing))
    return drawing


def fit_and_index(
    descriptor: Descriptor,
    backend: IndexBackend,
    models: Sequence[ModelDrawings],
    inputs: Sequence[Sequence],
    view_set_name: str,
    camera_params: dict | None = None,
) -> SketchIndex:
    """Fit the descriptor on every model's descriptor_input()s (one list per model), then index them."""
    if not models:
        raise ValueError("index build: no models")
    index = SketchIndex.create(descriptor, backend, view_set_name, camera_params)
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
    if isinstance(descriptor, LocalFeatureDescriptor):
        descriptor.fit_from_features(flat, **labels)
        encode = descriptor.encode_many
    else:
        descriptor.fit(flat, **labels)
        encode = lambda drawings: np.stack([descriptor.compute(d) for d in drawings])  # noqa: E731
    for m, data in zip(models, inputs, strict=True):
        index.add_encoded(m.model_id, m.category, m.source, encode(data), m.directions, m.faces)
    return index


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
        inputs = [list(pool.map(lambda d: descriptor_input(descriptor, d), m.drawings)) for m in models]
    return fit_and_index(descriptor, backend, models, inputs, view_set_name, camera_params)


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
) -> BuildReport:
    """Render, describe and index every model of the model store `models`, and write the index to
    `out`. None: the retrieval service's configured descriptor, backend, view set, vocabulary size;
    the render service's renderer; all cores. progress: a progress bar."""
    from services.retrieval.server import load_config

    cfg = load_config(config_path)
    entries = ModelStore(Path(models)).list_models()
    if not entries:
        raise ValueError(f"no models found in {models} (expected <Category>/<model>.<ext>)")
    view_set = view_set or cfg.view_set
    descriptor = descriptor or cfg.descriptor
    desc_kw = {"vocab_size": vocab_size or cfg.vocab_size} if _takes(descriptor, "vocab_size") else {}
    drawing = ViewDrawing.configured(view_set, cfg.line_mode, config_path)
    start = time.perf_counter()
    per_model = _each_model(
        entries, drawing, _inputs_of, (descriptor, desc_kw), workers or os.cpu_count() or 1, progress, "render+features"
    )
    rendered = time.perf_counter() - start

    desc = make_descriptor(descriptor, **desc_kw)
    backend_obj = make_backend(backend or cfg.backend, desc.dim, cfg)
    start = time.perf_counter()
    metas = [ModelDrawings(e.id, e.category, str(e.path), (), drawing.directions) for e in entries]
    index = fit_and_index(desc, backend_obj, metas, per_model, view_set, drawing.camera_params)
    trained = time.perf_counter() - start
    index.save(out)
    log.info(
        "indexed %d models x %d views: render+features %.1f s, train+encode %.1f s",
        len(entries),
        len(drawing.directions),
        rendered,
        trained,
    )
    return BuildReport(index, len(entries), len(drawing.directions), rendered, trained)


def render_drawings(
    entries: Sequence[ModelEntry], drawing: ViewDrawing, workers: int, progress: bool = False
) -> list[list[np.ndarray]]:
    """Every model's line drawings, one per view direction, drawn in worker processes."""
    return _each_model(entries, drawing, _drawings_of, None, workers, progress, "render")


def _takes(descriptor: str, argument: str) -> bool:
    """Whether the descriptor plugin's constructor accepts `argument` (e.g. --vocab-size)."""
    return argument in inspect.signature(descriptor_class(descriptor)).parameters


# --- worker processes -------------------------------------------------------------------------
_worker: dict = {}


def _init_worker(drawing: ViewDrawing, descriptor: tuple[str, dict] | None) -> None:
    import cv2

    from services.render.renderer import Renderer

    cv2.setNumThreads(1)  # one process per core already
    renderer_cls = plugins.load_class(plugins.RENDERERS, drawing.renderer, Renderer)
    _worker.update(
        drawing=drawing,
        renderer=renderer_cls(platform=drawing.platform),
        descriptor=None if descriptor is None else make_descriptor(descriptor[0], **descriptor[1]),
    )


def _drawings_of(job: tuple[int, Path]) -> tuple[int, list[np.ndarray]]:
    from services.core.formats import load_mesh
    from services.core.geometry import normalize_mesh
    from services.render.line_drawing import line_drawing

    position, path = job
    drawing, renderer = _worker["drawing"], _worker["renderer"]
    mesh, _ = normalize_mesh(load_mesh(path))
    return position, [
        line_drawing(renderer.render(mesh, Camera.from_direction(d, **DRAWING_SIZE)), drawing.line_mode)
        for d in drawing.directions
    ]


def _inputs_of(job: tuple[int, Path]) -> tuple[int, list]:
    position, drawings = _drawings_of(job)
    return position, [descriptor_input(_worker["descriptor"], img) for img in drawings]


def _each_model(
    entries: Sequence[ModelEntry],
    drawing: ViewDrawing,
    work: Callable,
    descriptor: tuple | None,
    workers: int,
    progress: bool,
    what: str,
) -> list:
    """work((position, mesh path)) of every model in worker processes, in the entries' order."""
    jobs = [(i, e.path) for i, e in enumerate(entries)]
    results: list = [None] * len(jobs)
    # Spawned workers: a fresh process has no GL or OpenMP state inherited from this one.
    ctx = mp.get_context("spawn")
    old = os.environ.get("OMP_NUM_THREADS")
    os.environ["OMP_NUM_THREADS"] = "1"
    try:
        with ctx.Pool(workers, initializer=_init_worker, initargs=(drawing, descriptor)) as pool:
            bar = tqdm(total=len(jobs), unit="model", desc=what, disable=not progress)
            for position, data in pool.imap_unordered(work, jobs):
                results[position] = data
                bar.update()
            bar.close()
    finally:
        if old is None:
            os.environ.pop("OMP_NUM_THREADS", None)
        else:
            os.environ["OMP_NUM_THREADS"] = old
    return results
