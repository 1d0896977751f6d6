"""Query sets: off-view synthetic sketches (reproducible) and rasterised Quick, Draw! doodles."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from bench import queries as bq
from services.core.views import opensse_102
from tests.conftest import QUICKDRAW

PSB_CLASSES = {
    "Airplane",
    "Ant",
    "Bird",
    "Chair",
    "Cup",
    "Fish",
    "FourLeg",
    "Glasses",
    "Hand",
    "Human",
    "Octopus",
    "Plier",
    "Table",
    "Teddy",
    "Vase",
}


# --- rasterisation ----------------------------------------------------------------------------
def test_rasterize_strokes_canvas_is_bbox_plus_margin():
    drawing = [[[100, 200, 200], [50, 50, 120], [0, 1, 2]], [[150], [80], [3]]]  # an L and a tap
    img = bq.rasterize_strokes(drawing, width=3, margin=10)
    pad = 10 + 3
    assert img.dtype == np.uint8 and img.shape == (70 + 2 * pad + 1, 100 + 2 * pad + 1)
    assert img[pad, pad + 50] < 64  # on the horizontal stroke
    assert img[pad + 30, pad + 50] < 128  # the tap became a dot
    assert img[pad + 60, pad + 20] == 255  # blank elsewhere
    assert (img[: pad - 3] == 255).all() and (img[:, : pad - 3] == 255).all()


def test_rasterize_strokes_width_and_scale():
    drawing = [[[0, 400], [0, 300]]]
    thin = bq.rasterize_strokes(drawing, width=1)
    thick = bq.rasterize_strokes(drawing, width=5)
    assert (thick < 128).sum() > 3 * (thin < 128).sum()
    assert max(bq.rasterize_strokes(drawing, scale_to=100).shape) == 100 + 2 * (10 + 3) + 1
    assert max(bq.rasterize_strokes(drawing, max_side=200).shape) <= 200 + 2 * (10 + 3) + 1


def test_rasterize_strokes_rejects_empty():
    with pytest.raises(ValueError, match="no strokes"):
        bq.rasterize_strokes([])
    with pytest.raises(ValueError, match="width"):
        bq.rasterize_strokes([[[0, 1], [0, 1]]], width=0)


def test_quickdraw_queries_from_a_file(tmp_path):
    rows = [
        {"word": "mug", "psb_class": "Cup", "key_id": "1", "drawing": [[[0, 50, 90], [0, 40, 10], [0, 5, 9]]]},
        {"word": "dog", "psb_class": "FourLeg", "key_id": "2", "drawing": [[[5, 9], [5, 60]]]},
    ]
    (tmp_path / "x.ndjson").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    qs = bq.quickdraw_queries(tmp_path)
    assert [(q.psb_class, q.word, q.key_id) for q in qs] == [("Cup", "mug", "1"), ("FourLeg", "dog", "2")]
    assert [q.psb_class for q in bq.quickdraw_queries(tmp_path, classes=["FourLeg"])] == ["FourLeg"]
    with pytest.raises(FileNotFoundError):
        bq.quickdraw_queries(tmp_path / "none")


@pytest.mark.skipif(not QUICKDRAW.is_dir(), reason=f"no Quick, Draw! data at {QUICKDRAW}")
def test_every_quickdraw_file_rasterises_to_bounded_non_empty_images():
    files = sorted(QUICKDRAW.glob("*.ndjson"))
    assert files
    for path in files:
        n = 0
        for line in path.read_text().splitlines():
            d = json.loads(line)
            img = bq.rasterize_strokes(d["drawing"])
            ink = (img < 128).mean()
            assert img.dtype == np.uint8 and img.ndim == 2, path.name
            assert 0.001 < ink < 0.5, f"{path.name} {d['key_id']}: ink {ink:.4f}"
            assert 16 <= min(img.shape) and max(img.shape) <= 2048 + 2 * 13 + 1, (path.name, img.shape)
            assert d["psb_class"] in PSB_CLASSES
            n += 1
        assert n > 0, path.name
    assert len(bq.quickdraw_queries()) == sum(len(p.read_text().splitlines()) for p in files)


# --- synthetic directions -------------------------------------------------------------------
def test_off_view_directions_keep_away_from_the_102():
    views = opensse_102()
    rng = np.random.default_rng(3)
    d = bq.off_view_directions(2000, rng, views, 5.0, 12.0)
    assert d.shape == (2000, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-9)
    cos = d @ views.T
    angle = np.degrees(np.arccos(np.clip(cos.max(axis=1), -1, 1)))
    assert angle.min() >= 5.0 and angle.max() <= 12.0
    free = bq.off_view_directions(2000, rng, views, 10.0, None)
    assert bq.offset_deg(free, views).min() >= 10.0
    assert (free[:, 1] > 0).mean() == pytest.approx(0.5, abs=0.05)  # both hemispheres


def test_off_view_directions_bad_bounds():
    with pytest.raises(ValueError):
        bq.off_view_directions(3, np.random.default_rng(0), opensse_102(), 12.0, 5.0)
    with pytest.raises(ValueError, match="no directions"):
        bq.off_view_directions(3, np.random.default_rng(0), opensse_102(), 40.0, 50.0)


def test_sketch_plan_is_reproducible_and_per_model():
    views = opensse_102()
    a = bq.sketch_plan("Chair/101", 5, 7, views)
    assert a == bq.sketch_plan("Chair/101", 5, 7, views)
    assert a != bq.sketch_plan("Chair/101", 5, 8, views)
    assert a != bq.sketch_plan("Chair/102", 5, 7, views)
    for p in a:
        assert 5.0 <= p["offset_deg"] <= 12.0
        assert p["line_width"] in bq.LINE_WIDTHS and "doodle_seed" in p
    assert "doodle_seed" not in bq.sketch_plan("Chair/101", 1, 7, views, perturb=False)[0]
    widths = {p["line_width"] for i in range(40) for p in bq.sketch_plan(f"X/{i}", 2, 0, views)}
    assert widths == set(bq.LINE_WIDTHS)


def test_a_random_roll_leaves_the_rest_of_the_plan_as_upright():
    views = opensse_102()
    upright = bq.sketch_plan("Chair/101", 5, 7, views)
    rolled = bq.sketch_plan("Chair/101", 5, 7, views, random_roll=True)
    assert [{k: v for k, v in p.items() if k != "roll_deg"} for p in rolled] == upright
    assert rolled == bq.sketch_plan("Chair/101", 5, 7, views, random_roll=True)
    rolls = [p["roll_deg"] for i in range(100) for p in bq.sketch_plan(f"X/{i}", 2, 0, views, random_roll=True)]
    assert all(0 <= r < 360 for r in rolls) and len(set(rolls)) > 190
    assert np.histogram(rolls, bins=4, range=(0, 360))[0].min() >= 30  # uniform: 50 a quarter


@pytest.fixture(scope="module")
def two_models(tmp_path_factory):
    root = tmp_path_factory.mktemp("models")
    for cat, mesh in (
        ("Box", trimesh.creation.box((1.0, 0.5, 0.3))),
        ("Cone", trimesh.creation.cone(0.5, 1.2, sections=24)),
    ):
        (root / cat).mkdir()
        mesh.export(root / cat / "1.off")
    return root


def test_synthetic_queries_render_reproducibly(two_models):
    renderer = bq.make_renderer()
    try:
        first = list(bq.synthetic_queries(two_models, per_model=2, seed=5, renderer=renderer))
        again = list(bq.synthetic_queries(two_models, per_model=2, seed=5, renderer=renderer))
        other = list(bq.synthetic_queries(two_models, per_model=2, seed=6, renderer=renderer))
        cone = list(bq.synthetic_queries(two_models, per_model=2, seed=5, model_ids=["Cone/1"], renderer=renderer))
    finally:
        renderer.close()
    assert [q.key_id for q in first] == ["Box/1#0", "Box/1#1", "Cone/1#0", "Cone/1#1"]
    assert [q.model_id for q in first] == ["Box/1", "Box/1", "Cone/1", "Cone/1"]
    assert [q.psb_class for q in first] == ["Box", "Box", "Cone", "Cone"]
    for q, r in zip(first, again, strict=True):
        assert np.array_equal(q.image, r.image) and q.meta == r.meta
    assert not all(np.array_equal(q.image, r.image) for q, r in zip(first, other, strict=True))
    for q, r in zip(first[2:], cone, strict=True):  # a subset gets the same queries
        assert np.array_equal(q.image, r.image)
    for q in first:
        assert q.image.dtype == np.uint8 and q.image.shape == (256, 256)
        assert 0.001 < (q.image < 128).mean() < 0.3
        assert 5.0 <= bq.offset_deg(np.array(q.meta["direction"]), opensse_102())[0] <= 12.0
    with pytest.raises(ValueError, match="not under"):
        next(bq.synthetic_queries(two_models, model_ids=["Nope/1"], renderer=object()))


def test_random_roll_turns_the_upright_sketch(two_models):
    from services.retrieval.query_turns import turn_image

    renderer = bq.make_renderer()
    try:
        upright = list(bq.synthetic_queries(two_models, per_model=2, seed=5, renderer=renderer))
        rolled = list(bq.synthetic_queries(two_models, per_model=2, seed=5, renderer=renderer, random_roll=True))
    finally:
        renderer.close()
    for u, r in zip(upright, rolled, strict=True):
        assert u.key_id == r.key_id and 0 <= r.meta["roll_deg"] < 360 and "roll_deg" not in u.meta
        assert np.array_equal(r.image, turn_image(u.image, r.meta["roll_deg"]))
