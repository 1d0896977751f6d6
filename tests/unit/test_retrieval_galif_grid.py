"""GalifGrid: pooled Gabor cells, optional whitening, persistence, invariance, the plugin."""

from __future__ import annotations

import numpy as np
import pytest

from services.core import plugins
from services.retrieval.descriptor import Descriptor, LocalFeatureDescriptor
from services.retrieval.galif_grid import GalifGrid

from .test_retrieval_shapes import SHAPES, draw, views_of


def _drawings():
    return [v for s in SHAPES for v in views_of(s)] + [draw(s, scale=0.25, width=3) for s in SHAPES]


@pytest.fixture(scope="module")
def whitened() -> GalifGrid:
    d = GalifGrid(grids=(2, 4), orientations=4, pca_dim=8)
    d.fit(_drawings())
    return d


def test_raw_vector_layout_and_norm():
    d = GalifGrid()
    f = d.local_features(draw("star"))
    assert f.shape == (1, 8 * (16 + 64)) == (1, d.raw_dim) and f.dtype == np.float32
    assert (f >= 0).all() and np.linalg.norm(f) == pytest.approx(1.0, abs=1e-5)
    v = d.compute(draw("star"))
    assert v.shape == (d.dim,) and np.linalg.norm(v) == pytest.approx(1.0, abs=1e-5)
    assert isinstance(d, LocalFeatureDescriptor)  # index build computes the rows in its workers


def test_cells_keep_where_strokes_are():
    """A bag of words cannot tell a shape from its mirror-free rearrangement; the grid can."""
    d = GalifGrid(grids=(4,), orientations=4)
    left = np.full((256, 256), 255, np.uint8)
    left[40:216, 60:64] = 0  # a vertical bar on the left...
    left[120:124, 60:200] = 0  # ...with a horizontal arm
    right = left[:, ::-1].copy()
    a, b = d.compute(left), d.compute(right)
    assert float(a @ b) < 0.9
    assert float(a @ d.compute(left)) == pytest.approx(1.0, abs=1e-6)


def test_same_shape_matches_best_across_position_scale_and_width():
    d = GalifGrid()
    refs = {s: d.compute(draw(s)) for s in SHAPES}
    for s in SHAPES:
        q = d.compute(draw(s, scale=0.2, offset=(30, -20), width=4))
        assert max(refs, key=lambda k: float(refs[k] @ q)) == s


def test_whitening_is_learnt_and_changes_the_space(whitened):
    assert whitened.fitted and whitened.dim == 8
    v = whitened.compute(draw("circle"))
    assert v.shape == (8,) and np.linalg.norm(v) == pytest.approx(1.0, abs=1e-5)
    refs = {s: whitened.compute(draw(s)) for s in SHAPES}
    q = whitened.compute(draw("triangle", scale=0.3, width=3))
    assert max(refs, key=lambda k: float(refs[k] @ q)) == "triangle"


def test_fit_encode_is_fit_then_encode_many_without_labels(whitened):
    """The index build's path for a descriptor that takes no labels (fit_from_features(features))."""
    d = GalifGrid(grids=(2, 4), orientations=4, pca_dim=8)
    feats = [d.local_features(img) for img in _drawings()]
    np.testing.assert_allclose(d.fit_encode(feats), whitened.encode_many(feats), atol=1e-5)


def test_unfitted_whitening_refuses_to_encode():
    with pytest.raises(RuntimeError, match="not fitted"):
        GalifGrid(pca_dim=8).compute(draw("circle"))


def test_too_few_drawings_for_the_whitening():
    with pytest.raises(ValueError, match="too few"):
        GalifGrid(grids=(2,), orientations=4, pca_dim=8).fit([draw("circle")] * 3)


def test_save_load_roundtrip(whitened, tmp_path):
    files = whitened.save(tmp_path)
    assert sorted(files) == ["galif_grid_params.json", "galif_grid_pca.npz"]
    again = GalifGrid(grids=(2, 4), orientations=4, pca_dim=8)
    again.load(tmp_path)
    img = draw("square", width=3)
    np.testing.assert_allclose(again.compute(img), whitened.compute(img), atol=1e-6)
    with pytest.raises(ValueError, match="pca_dim"):
        GalifGrid(grids=(2, 4), orientations=4, pca_dim=6).load(tmp_path)


def test_plain_grid_saves_only_its_params(tmp_path):
    assert GalifGrid().save(tmp_path) == ["galif_grid_params.json"]
    GalifGrid().load(tmp_path)


@pytest.mark.parametrize(
    "kw",
    [
        {"grids": ()},
        {"grids": (0,)},
        {"orientations": 0},
        {"pca_dim": -1},
        {"pca_dim": 10_000},
        {"peak_frequency": 0.6},
        {"whiten_eps": 0},
    ],
)
def test_bad_parameters_are_refused(kw):
    with pytest.raises(ValueError, match="galif-grid"):
        GalifGrid(**kw)


def test_plugin_entry_point_creates_it():
    d = plugins.create(plugins.DESCRIPTORS, "galif-grid", Descriptor, pca_dim=0)
    assert isinstance(d, GalifGrid) and d.params()["grids"] == [4, 8]
