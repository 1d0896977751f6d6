"""GalifBof: filter bank, local features, tf-idf, fit/encode split, persistence, invariance."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from services.core import plugins
from services.retrieval.descriptor import Descriptor
from services.retrieval.galif import GalifBof, compact_features, idf_weights, tfidf_vector

from .test_retrieval_shapes import SHAPES, draw, views_of


@pytest.fixture(scope="module")
def fitted() -> GalifBof:
    d = GalifBof(vocab_size=64)
    drawings = [v for s in SHAPES for v in views_of(s)]
    drawings += [draw(s, scale=0.2 + 0.05 * i, width=1 + i) for s in SHAPES for i in range(3)]
    d.fit(drawings)
    return d


def _cos(a: np.ndarray, b: np.ndarray) -> float:
    return float(a @ b)


def test_local_features_shape_and_norm():
    d = GalifBof(vocab_size=64)
    f = d.local_features(draw("circle"))
    assert f.dtype == np.float32 and f.shape[1] == 64
    assert 0 < len(f) <= 32 * 32
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), 1.0, atol=1e-5)
    assert (f >= 0).all()


def test_patches_without_strokes_are_skipped():
    d = GalifBof(vocab_size=64, patch_area=0.02)
    img = np.full((256, 256), 255, np.uint8)
    img[20:24, 20:236] = 0  # one horizontal bar: most small patches see nothing
    assert len(d.local_features(img)) < 32 * 32 / 2


def test_patch_size_is_whole_tiles_of_the_requested_area():
    d = GalifBof(vocab_size=64, patch_area=0.125)
    assert d.patch_size % d.tiles == 0
    assert abs(d.patch_size**2 / 256**2 - 0.125) < 0.01


def test_orientations_respond_to_matching_lines():
    d = GalifBof(vocab_size=64, tiles=1, grid=1, patch_area=1.0)
    vertical = np.full((256, 256), 255, np.uint8)
    vertical[20:236, 60:62] = 0
    vertical[20:236, 190:192] = 0
    horizontal = vertical.T.copy()
    fv, fh = d.local_features(vertical)[0], d.local_features(horizontal)[0]
    # Filter 0 passes frequencies along x, i.e. vertical strokes; filter 2 horizontal ones.
    assert fv[0] > 3 * fv[2] and fh[2] > 3 * fh[0]


def test_tfidf_formula_on_a_hand_made_case():
    d = GalifBof(vocab_size=3, train_samples=3)
    e = np.eye(3, d.feature_dim, dtype=np.float32)
    d.set_vocabulary(e)
    images = [e[[0, 0, 1]], e[[1]], e[[2, 2, 2, 2]]]  # words: {0: 2x, 1: 1x}, {1}, {2: 4x}
    d.fit_idf(images)
    np.testing.assert_array_equal(d.document_frequency(images), [1, 2, 1])
    idf = np.array([math.log(1 + 3 / 1), math.log(1 + 3 / 2), math.log(1 + 3 / 1)])
    expected = np.array([(1 + math.log(2)) * idf[0], 1.0 * idf[1], 0.0])
    np.testing.assert_allclose(d.encode(images[0]), expected / np.linalg.norm(expected), rtol=1e-5)
    np.testing.assert_allclose(d.encode(images[2]), [0, 0, 1], atol=1e-6)
    np.testing.assert_allclose(d.encode_many(images)[0], d.encode(images[0]), rtol=1e-6)


def test_idf_and_tf_helpers():
    np.testing.assert_allclose(idf_weights([4, 1, 0], 4), [math.log(2), math.log(5), math.log(5)], rtol=1e-6)
    v = tfidf_vector(np.array([0, 1, 7]), np.ones(3))
    expected = np.array([0, 1, 1 + math.log(7)])
    np.testing.assert_allclose(v, expected / np.linalg.norm(expected), rtol=1e-6)
    with pytest.raises(ValueError, match="no local features"):
        tfidf_vector(np.zeros(3), np.ones(3))


def test_fit_learns_vocabulary_and_idf(fitted):
    assert fitted.fitted and fitted.dim == 64
    assert fitted._vocab.shape == (64, 64) and fitted._idf.shape == (64,)
    assert (fitted._idf > 0).all()
    v = fitted.compute(draw("square"))
    assert v.shape == (64,) and v.dtype == np.float32 and np.isclose(np.linalg.norm(v), 1, atol=1e-5)


def test_fit_from_features_matches_fit(fitted):
    drawings = [v for s in SHAPES for v in views_of(s)]
    drawings += [draw(s, scale=0.2 + 0.05 * i, width=1 + i) for s in SHAPES for i in range(3)]
    other = GalifBof(vocab_size=64)
    feats = [other.compact(other.local_features(img)) for img in drawings]
    other.fit_from_features(feats)
    np.testing.assert_allclose(other._vocab, fitted._vocab, atol=1e-5)
    q = draw("star", width=4)
    np.testing.assert_allclose(other.compute(q), fitted.compute(q), atol=1e-5)
    np.testing.assert_allclose(other.encode_many(feats)[3], other.compute(drawings[3]), atol=0.02)


def test_fit_encode_is_fit_then_encode_many():
    """The index build's fit_encode quantises each drawing once: the same state and vectors."""
    drawings = [v for s in SHAPES for v in views_of(s)]
    feats = [compact_features(GalifBof().local_features(img)) for img in drawings]
    apart, together = GalifBof(vocab_size=32), GalifBof(vocab_size=32)
    apart.fit_from_features(feats)
    vectors = together.fit_encode(feats)
    np.testing.assert_array_equal(together._vocab, apart._vocab)
    np.testing.assert_array_equal(together._idf, apart._idf)
    np.testing.assert_array_equal(vectors, apart.encode_many(feats))
    with pytest.raises(ValueError, match="fewer than vocab_size=5000"):
        GalifBof(vocab_size=5000, train_samples=5000).fit_encode(feats[:1])


def test_compact_features_are_close():
    f = GalifBof(vocab_size=64).local_features(draw("triangle"))
    c = compact_features(f)
    assert c.dtype == np.uint8 and np.abs(c / 255.0 - f).max() <= 0.5 / 255 + 1e-6


def test_too_few_features_for_the_vocabulary():
    d = GalifBof(vocab_size=5000, train_samples=5000)
    with pytest.raises(ValueError, match="fewer than vocab_size=5000"):
        d.fit([draw("circle")])


def test_unfitted_descriptor_refuses_to_compute():
    with pytest.raises(RuntimeError, match="not fitted"):
        GalifBof(vocab_size=64).compute(draw("circle"))


def test_descriptor_invariance_to_translation_scale_and_width(fitted):
    for shape in SHAPES:
        ref = fitted.compute(draw(shape))
        moved = [
            draw(shape, offset=(50, -30), scale=0.18, width=1),
            draw(shape, canvas=700, scale=0.3, width=12),
            draw(shape, canvas=160, offset=(8, 8), width=1),
        ]
        others = [fitted.compute(draw(s)) for s in SHAPES if s != shape]
        worst_same = min(_cos(ref, fitted.compute(m)) for m in moved)
        best_other = max(_cos(ref, o) for o in others)
        assert worst_same > best_other + 0.1, (shape, worst_same, best_other)
        assert worst_same > 0.9


def test_save_load_roundtrip(fitted, tmp_path):
    names = fitted.save(tmp_path)
    assert sorted(names) == sorted(p.name for p in tmp_path.iterdir())
    loaded = GalifBof(vocab_size=64)
    loaded.load(tmp_path)
    q = draw("circle", width=5)
    np.testing.assert_array_equal(loaded.compute(q), fitted.compute(q))


def test_load_refuses_other_params(fitted, tmp_path):
    fitted.save(tmp_path)
    with pytest.raises(ValueError, match="peak_frequency"):
        GalifBof(vocab_size=64, peak_frequency=0.12).load(tmp_path)


def test_params_cover_what_must_match():
    p = GalifBof(vocab_size=64).params()
    for key in (
        "vocab_size",
        "size",
        "orientations",
        "peak_frequency",
        "line_width",
        "bandwidth",
        "patch_area",
        "tiles",
        "grid",
        "thin",
        "stroke_width",
        "margin",
    ):
        assert key in p
    assert "seed" not in p  # training-only: a search server need not repeat it


@pytest.mark.parametrize(
    "kw", [{"vocab_size": 1}, {"peak_frequency": 0.6}, {"patch_area": 0}, {"tiles": 0}, {"train_samples": 10}]
)
def test_bad_parameters_are_refused(kw):
    with pytest.raises(ValueError, match="galif-bof"):
        GalifBof(**kw)


def test_plugin_entry_point_creates_it():
    d = plugins.create(plugins.DESCRIPTORS, "galif-bof", Descriptor, vocab_size=64)
    assert isinstance(d, GalifBof) and d.name == "galif-bof"


def test_compute_is_fast(fitted):
    img = draw("star", width=2)
    fitted.compute(img)
    # CPU time, not wall time: the bound must hold on a machine shared with other jobs.
    t = time.process_time()
    for _ in range(5):
        fitted.compute(img)
    assert (time.process_time() - t) / 5 < 0.1  # ~15-20 ms of CPU here
