"""bench.drawing_cache and bench.encoder_eval: real meshes drawn once, read back, and a network
trained and measured on them with real doodles (cheap sizes: a few views, one epoch)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from bench import drawing_cache, encoder_eval

from ..conftest import psb_mesh_path

pytest.importorskip("torch")


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_cache_of_real_drawings_feeds_a_variant_measured_on_doodles(psb_dir, tmp_path):
    models = tmp_path / "models"
    for cls, i in [(c, i) for c in ("Chair", "Cup") for i in range(2)]:
        (models / cls).mkdir(parents=True, exist_ok=True)
        shutil.copy(psb_mesh_path(cls, i), models / cls)
    cache = tmp_path / "cache"
    assert drawing_cache.cache_drawings(models, cache, "polar-142", "contours+creases", 2, views_every=36) == 4
    assert drawing_cache.cache_drawings(models, cache, "polar-142", "contours+creases", 2, views_every=36) == 0
    meta, drawn = drawing_cache.load_cache(cache)
    assert meta["views_every"] == 36 and [m.category for m in drawn] == ["Chair", "Chair", "Cup", "Cup"]
    assert all(len(m.drawings) == 4 and m.drawings[0].shape == (256, 256) for m in drawn)
    assert (np.asarray(drawn[0].drawings[0]) < 128).any()  # strokes were drawn
    with pytest.raises(ValueError, match="holds drawings of"):
        drawing_cache.cache_drawings(models, cache, "opensse-102", "contours+creases", 2)

    out = tmp_path / "eval.json"
    variant = json.dumps({"epochs": 1, "batch_size": 4, "pretrained": "none"})
    encoder_eval.main(["--cache", str(cache), "--variant", variant, "--split", "tune,report", "--out", str(out)])
    result = json.loads(out.read_text())
    assert [r["split"] for r in result["variants"]] == ["tune", "report"]
    for r in result["variants"]:
        assert 0 <= r["nn"] <= 1 and 0 <= r["map"] <= 1 and set(r["per_class_nn"]) == {"Chair", "Cup"}
        assert r["train_cpu_s"] > 0


def test_round_robin_deals_every_category_first():
    class E:
        def __init__(self, category):
            self.category = category

    entries = [E("A"), E("A"), E("A"), E("B"), E("C"), E("C")]
    assert [e.category for e in drawing_cache._round_robin(entries)] == ["A", "B", "C", "A", "C", "A"]
