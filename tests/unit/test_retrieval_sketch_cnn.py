"""SketchCnn: input layout, augmentation, training from labels through the index build, persistence."""

from __future__ import annotations

import numpy as np
import pytest

from services.core import plugins
from services.retrieval.build import index_from_drawings
from services.retrieval.descriptor import Descriptor, LocalFeatureDescriptor
from services.retrieval.doodle_abstraction import doodle_abstraction
from services.retrieval.faiss_backend import FaissFlat
from services.retrieval.index import SearchOptions, SketchIndex
from services.retrieval.records import ModelDrawings
from services.retrieval.sketch_cnn import SketchCnn, augment

from .test_retrieval_shapes import SHAPES, directions, draw, views_of

torch = pytest.importorskip("torch")  # make setup installs it; the check names the dependency if not

# Small and from random weights: the shipped doodle encoder is of the default architecture.
SMALL = {"width": 8, "embedding": 16, "epochs": 15, "batch_size": 16, "pretrained": "none"}


def _models() -> list[ModelDrawings]:
    """Two 'models' per shape: the shape's views, and the same shape smaller and drawn thicker."""
    out = []
    for s in SHAPES:
        out.append(ModelDrawings(f"{s}/a", s, f"{s}_a.off", views_of(s), directions(4)))
        out.append(
            ModelDrawings(
                f"{s}/b",
                s,
                f"{s}_b.off",
                [draw(s, scale=0.25, width=3, angle_deg=a) for a in (0, 5, 10, 15)],
                directions(4),
            )
        )
    return out


@pytest.fixture(scope="module")
def index() -> SketchIndex:
    # Plain drawings only: this checks the labels' path through the build; doodles have their test.
    d = SketchCnn(**SMALL, doodle_share=0.0)
    return index_from_drawings(d, FaissFlat(d.dim), _models(), "test-4")


def test_input_is_the_normalised_sketch_small_with_bright_strokes_and_its_doodle():
    d = SketchCnn()
    sketch = draw("star")
    f = d.local_features(sketch)
    assert f.shape == (2, 64 * 64) and f.dtype == np.uint8
    img = f[0].reshape(64, 64)
    assert img[0, 0] == 0 and img.max() > 128  # black page, bright strokes
    np.testing.assert_array_equal(f[1], d.local_features(doodle_abstraction(sketch))[0])
    assert not np.array_equal(f[0], f[1])  # the star's points became single strokes
    np.testing.assert_array_equal(d.query_features(sketch), f[:1])  # queries skip the doodle
    assert isinstance(d, LocalFeatureDescriptor) and d.uses_labels


def test_training_learns_from_the_doodles_it_mixes_in():
    """Plain rows carry nothing (one blank-ish image for every class), doodle rows the shapes:
    only training that uses the doodle rows can tell the classes apart."""
    d = SketchCnn(**SMALL, doodle_share=1.0)
    dot = d._input(draw("circle", scale=0.05))
    feats, cats, ids = [], [], []
    for s in SHAPES:
        for i, view in enumerate(views_of(s)):
            feats.append(np.stack([dot, d._input(view)]))
            cats.append(s)
            ids.append(f"{s}/{i % 2}")
    d.fit_from_features(feats, cats, ids)
    queries = d.encode_many([np.stack([d._input(draw(s, width=3)), dot]) for s in SHAPES])
    protos = d.encode_many([np.stack([d._input(v), dot]) for s in SHAPES for v in views_of(s)[:1]])
    assert (np.argmax(queries @ protos.T, axis=1) == np.arange(len(SHAPES))).all()


def test_augment_keeps_shape_and_range_and_follows_its_generator():
    x = torch.from_numpy(np.stack([SketchCnn().local_features(draw(s))[0] for s in SHAPES]).astype(np.float32) / 255)
    x = x.view(-1, 1, 64, 64)
    a = augment(x, torch.Generator().manual_seed(1))
    assert a.shape == x.shape and float(a.min()) >= 0 and float(a.max()) <= 1
    assert torch.equal(a, augment(x, torch.Generator().manual_seed(1)))
    assert not torch.equal(a, augment(x, torch.Generator().manual_seed(2)))
    assert float((a - x).abs().mean()) > 0.01


def test_the_index_build_trains_it_from_categories_and_models(index):
    """Moved, shrunk, thicker queries find their shape: the index build passed the labels."""
    for s in SHAPES:
        hits = index.search(draw(s, scale=0.2, offset=(30, -20), width=4), SearchOptions(k=2))
        assert hits[0].category == s
    vectors = index.descriptor.encode_many([index.descriptor.local_features(draw("star"))])
    assert vectors.shape == (1, 16) and np.linalg.norm(vectors[0]) == pytest.approx(1.0, abs=1e-5)


def test_training_needs_labels_of_two_categories():
    d = SketchCnn(**SMALL)
    with pytest.raises(ValueError, match="category and a model id"):
        d.fit([draw("circle")] * 4)
    with pytest.raises(ValueError, match="at least 2 categories"):
        d.fit([draw("circle")] * 4, ["circle"] * 4, ["c/1", "c/1", "c/2", "c/2"])


def test_unfitted_refuses_to_encode():
    with pytest.raises(RuntimeError, match="not fitted"):
        SketchCnn().compute(draw("circle"))


def test_save_load_roundtrip(index, tmp_path):
    files = index.descriptor.save(tmp_path)
    assert sorted(files) == ["sketch_cnn.pt", "sketch_cnn_params.json"]
    again = SketchCnn(**SMALL)
    again.load(tmp_path)
    img = draw("triangle", width=3)
    np.testing.assert_allclose(again.compute(img), index.descriptor.compute(img), atol=1e-5)
    with pytest.raises(ValueError, match="embedding"):
        SketchCnn(**{**SMALL, "embedding": 32}).load(tmp_path)


@pytest.mark.parametrize(
    "kw", [{"input_size": 40}, {"norm_size": 32}, {"width": 2}, {"epochs": 0}, {"lr": 0}, {"instance_weight": -1}]
)
def test_bad_parameters_are_refused(kw):
    with pytest.raises(ValueError, match="sketch-cnn"):
        SketchCnn(**kw)


def test_plugin_entry_point_creates_it():
    d = plugins.create(plugins.DESCRIPTORS, "sketch-cnn", Descriptor, epochs=1)
    assert isinstance(d, SketchCnn) and d.dim == 128
