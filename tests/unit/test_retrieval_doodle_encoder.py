"""The doodle encoder: the shipped file, its loading and refusals, the build starting from it, and
bench.pretrain_sketch making one from real Quick, Draw! doodles."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bench import pretrain_sketch
from services.retrieval.doodle_encoder import ENCODER_FILE, drop_strokes, load_encoder, save_encoder, sidecar
from services.retrieval.sketch_cnn import SketchCnn, _embedding_net

from ..conftest import SHARED_DATA
from .test_retrieval_shapes import SHAPES, draw, views_of
from .test_retrieval_sketch_cnn import SMALL

torch = pytest.importorskip("torch")
OTHER_DOODLES = SHARED_DATA / "quickdraw_other"


def _shape_features(d: SketchCnn):
    feats, cats, ids = [], [], []
    for s in SHAPES:
        for i, view in enumerate(views_of(s)):
            feats.append(d.local_features(view))
            cats.append(s)
            ids.append(f"{s}/{i % 2}")
    return feats, cats, ids


def test_the_shipped_encoder_fits_the_default_network_and_names_its_data():
    info = json.loads(sidecar(ENCODER_FILE).read_text())
    assert info["params"] == SketchCnn().params()
    assert "CC BY 4.0" in info["attribution"] and "Quick, Draw!" in info["attribution"]
    assert info["data"]["folder"] == "quickdraw_other" and info["data"]["words"] == 319
    assert ENCODER_FILE.stat().st_size < 4_000_000  # float16 weights
    net = SketchCnn().pretrained_net()
    assert sum(p.numel() for p in net.parameters()) == sum(p.numel() for p in _embedding_net(SketchCnn()).parameters())


def test_the_build_starts_from_the_shipped_encoder():
    """With a learning rate of nothing, fine-tuning leaves the encoder's convolutions as they were:
    the default build's network is the encoder's, not a random one."""
    d = SketchCnn(epochs=1, batch_size=16, lr=1e-12)
    assert d.pretrained == "doodles" and d.training_params()["pretrained"] == "doodles"
    d.fit_from_features(*_shape_features(d))
    start = SketchCnn().pretrained_net().state_dict()
    trained = d.network.state_dict()
    assert torch.allclose(trained["0.weight"], start["0.weight"], atol=1e-6)
    fresh = _embedding_net(SketchCnn()).state_dict()["0.weight"]
    assert not torch.allclose(fresh, start["0.weight"], atol=1e-3)


def test_an_encoder_roundtrips_and_is_refused_by_another_architecture(tmp_path):
    d = SketchCnn(**SMALL, seed=3)
    d.fit_from_features(*_shape_features(d))
    path = tmp_path / "enc.pt"
    save_encoder(d.network, d.params(), path, {"data": {"folder": "shapes"}})
    again = load_encoder(_embedding_net(d), d.params(), path).eval()
    x = d._tensor([d.query_features(draw("star"))])
    with torch.inference_mode():
        np.testing.assert_allclose(again(x).numpy(), d.network(x).numpy(), atol=0.05)  # float16 weights
    with pytest.raises(ValueError, match="width 8 .encoder. vs 16"):
        SketchCnn(**{**SMALL, "width": 16, "pretrained": str(path)}).pretrained_net()
    with pytest.raises(FileNotFoundError, match="no pre-trained encoder"):
        SketchCnn(**{**SMALL, "pretrained": str(tmp_path / "none.pt")}).fit_from_features(*_shape_features(d))
    with pytest.raises(ValueError, match="does not fit"):  # the small network from the shipped file
        SketchCnn(**{**SMALL, "pretrained": "doodles"}).fit_from_features(*_shape_features(d))


def test_drop_strokes_keeps_the_longest_and_leaves_some_out():
    strokes = [[[0, 1], [0, 1]]] * 9 + [[[0, 1, 2, 3], [0, 1, 2, 3]]]
    rng = np.random.default_rng(0)
    kept = [drop_strokes(strokes, rng, share=0.5) for _ in range(20)]
    assert all(strokes[-1] in k for k in kept)
    assert 2 < np.mean([len(k) for k in kept]) < 9
    assert drop_strokes(strokes[:1], rng) == strokes[:1]


@pytest.mark.slow
def test_pretrain_sketch_makes_an_encoder_the_build_can_start_from(tmp_path):
    """A tiny run of the real command on real doodles (6 words x 10): the file, its sidecar, and
    a sketch-cnn fitted from it."""
    if not OTHER_DOODLES.is_dir():
        pytest.skip(f"no doodles at {OTHER_DOODLES}")
    out = tmp_path / "tiny.pt"
    argv = ["--doodles", str(OTHER_DOODLES), "--out", str(out), "--epochs", "2", "--words", "6", "--per-word", "10"]
    assert pretrain_sketch.main(argv) == 0
    info = json.loads(sidecar(out).read_text())
    assert info["data"] == {"folder": "quickdraw_other", "words": 6, "doodles": 54, "held_out": 6}
    assert 0 <= info["held_out_word_accuracy"] <= 1 and info["training"]["pretrained"] == "none"
    d = SketchCnn(epochs=1, batch_size=16, pretrained=str(out))
    d.fit_from_features(*_shape_features(d))
    assert d.compute(draw("circle")).shape == (128,)
