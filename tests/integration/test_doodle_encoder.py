"""The doodle encoder through the real path: real meshes drawn by the index build's code, sketch-cnn
fitted on their drawings from the shipped encoder or from random weights, searched with real
Quick, Draw! doodles of their classes (quickdraw_dev; the encoder never saw these words)."""

from __future__ import annotations

import numpy as np
import pytest

from services.core.defaults import LINE_MODE
from services.core.model_store import ModelStore
from services.retrieval.build import ViewDrawing, index_from_drawings, render_drawings
from services.retrieval.faiss_backend import FaissFlat
from services.retrieval.index import SearchOptions
from services.retrieval.records import ModelDrawings
from services.retrieval.sketch_cnn import SketchCnn

from ..conftest import QUICKDRAW
from .conftest import INDEX_CLASSES

pytest.importorskip("torch")


@pytest.mark.slow
def test_the_doodle_encoder_finds_more_doodles_than_random_weights(models_dir):
    from bench.queries import quickdraw_queries

    if not QUICKDRAW.is_dir():
        pytest.skip(f"no doodles at {QUICKDRAW}")
    entries = ModelStore(models_dir).list_models()  # 4 classes x 5 real meshes
    drawing = ViewDrawing.configured("fibonacci-12", LINE_MODE)
    models = [
        ModelDrawings(e.id, e.category, str(e.path), views, drawing.directions)
        for e, views in zip(entries, render_drawings(entries, drawing, workers=2), strict=True)
    ]
    doodles = quickdraw_queries(QUICKDRAW, width=3, classes=INDEX_CLASSES)
    nn = {}
    for pretrained in ("doodles", "none"):
        d = SketchCnn(epochs=3, pretrained=pretrained)
        index = index_from_drawings(d, FaissFlat(d.dim), models, "fibonacci-12")
        first = [index.search(q.image, SearchOptions(k=1))[0].category for q in doodles]
        nn[pretrained] = float(np.mean([f == q.psb_class for f, q in zip(first, doodles, strict=True)]))
    assert nn["doodles"] >= nn["none"] + 0.05, nn
