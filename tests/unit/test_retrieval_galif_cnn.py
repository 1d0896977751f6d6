"""GalifCnn: the two parts' cosines summed with their weights, trained and saved through the index."""

from __future__ import annotations

import numpy as np
import pytest

from services.retrieval.build import index_from_drawings
from services.retrieval.descriptor import LocalFeatureDescriptor
from services.retrieval.faiss_backend import FaissFlat
from services.retrieval.galif_cnn import GalifCnn
from services.retrieval.index import SearchOptions, SketchIndex

from .test_retrieval_shapes import SHAPES, draw
from .test_retrieval_sketch_cnn import SMALL, _models

pytest.importorskip("torch")

PARTS = {"galif": {"vocab_size": 32}, "cnn": SMALL}


@pytest.fixture(scope="module")
def index() -> SketchIndex:
    d = GalifCnn(galif_weight=0.3, **PARTS)
    return index_from_drawings(d, FaissFlat(d.dim), _models(), "test-4")


def test_vector_is_both_parts_weighted(index):
    d = index.descriptor
    assert isinstance(d, LocalFeatureDescriptor) and d.uses_labels and d.dim == 32 + 16
    img = draw("star", width=3)
    v = d.compute(img)
    g, c = d.galif.compute(img), d.cnn.compute(img)
    np.testing.assert_allclose(v, np.concatenate([np.sqrt(0.3) * g, np.sqrt(0.7) * c]), atol=1e-5)
    other = draw("circle")
    expected = 0.3 * float(g @ d.galif.compute(other)) + 0.7 * float(c @ d.cnn.compute(other))
    assert float(v @ d.compute(other)) == pytest.approx(expected, abs=1e-5)


def test_the_builds_vectors_are_the_fitted_descriptors(index):
    """The build takes the fit's own vectors (fit_encode): they are what encoding gives afterwards."""
    d = index.descriptor
    models = _models()
    stored = index.backend._index.reconstruct_n(0, index.view_count)
    rows = np.cumsum([0] + [len(m.drawings) for m in models])
    for m, start, stop in zip(models, rows[:-1], rows[1:], strict=True):
        again = d.encode_many([d.compact(d.local_features(x)) for x in m.drawings])
        np.testing.assert_allclose(stored[start:stop], again, atol=1e-6)


def test_compute_many_is_compute_in_one_batch(index):
    d = index.descriptor
    images = [draw(s, width=w) for s in SHAPES for w in (1, 4)]
    np.testing.assert_allclose(d.compute_many(images), np.stack([d.compute(i) for i in images]), atol=1e-5)
    assert d.compute_many([]).shape == (0, d.dim)
    with pytest.raises(ValueError, match="no strokes"):
        d.compute_many([images[0], np.full((64, 64), 255, np.uint8)])


def test_search_finds_the_shape(index):
    for s in SHAPES:
        assert index.search(draw(s, scale=0.2, offset=(30, -20), width=4), SearchOptions(k=1))[0].category == s


def test_index_save_and_load_rebuild_it_from_its_params(index, tmp_path):
    index.save(tmp_path / "idx")
    again = SketchIndex.load(tmp_path / "idx")
    assert isinstance(again.descriptor, GalifCnn) and again.descriptor.params() == index.descriptor.params()
    img = draw("triangle")
    np.testing.assert_allclose(again.descriptor.compute(img), index.descriptor.compute(img), atol=1e-5)


@pytest.mark.parametrize("w", [0.0, 1.0, 1.5])
def test_weight_must_leave_room_for_both(w):
    with pytest.raises(ValueError, match="galif_weight"):
        GalifCnn(galif_weight=w)


def test_vocab_size_from_the_build_reaches_the_galif_part():
    assert GalifCnn(vocab_size=77).galif.vocab_size == 77


@pytest.mark.parametrize("part", ["galif", "cnn"])
def test_bench_part_index_searches_with_one_part_alone(index, part):
    from bench.eval_retrieval import part_index

    sub = part_index(index, part)
    d = getattr(index.descriptor, part)
    assert sub.descriptor is d and sub.model_count == index.model_count and len(sub) == len(index)
    query = draw("square", width=3)
    hit = sub.search(query, SearchOptions(k=1))[0]
    model = next(m for m in _models() if m.model_id == hit.model_id)
    best = max(float(d.compute(query) @ d.compute(view)) for view in model.drawings)
    assert hit.score == pytest.approx(best, abs=1e-4)
    with pytest.raises(ValueError, match="galif-cnn"):
        part_index(sub, "galif")
