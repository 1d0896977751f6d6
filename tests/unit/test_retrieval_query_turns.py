"""Query turns: the sketch searched turned (quarter turns and any angle), the hit's roll, and the rolled camera."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from services.core.camera import Camera
from services.retrieval.build import index_from_drawings
from services.retrieval.class_pooling import ClassPooling
from services.retrieval.faiss_backend import FaissFlat
from services.retrieval.index import SearchOptions
from services.retrieval.query_turns import MAX_TURNS, QueryTurns, evenly_spaced, turn_image
from services.retrieval.records import ModelDrawings

from .test_retrieval_index import CAMERA, CATEGORY, _build, _descriptor
from .test_retrieval_shapes import directions, views_of

TURNS = QueryTurns((0, 90, 270), penalty=0.0)


@pytest.fixture(scope="module")
def built():
    return _build()


@pytest.mark.parametrize(
    "degrees,penalty,message",
    [
        ((0, 90, 90), 0.0, "distinct"),
        ((0, 45, 45.0), 0.0, "distinct"),
        ((90, 0), 0.0, "start with 0"),
        ((0, 360), 0.0, r"in \[0, 360\)"),
        ((0, -30), 0.0, r"in \[0, 360\)"),
        ((0, float("nan")), 0.0, r"in \[0, 360\)"),
        ((0, "x"), 0.0, "angles in degrees"),
        (tuple(range(MAX_TURNS + 1)), 0.0, f"at most {MAX_TURNS}"),
        ((0, 90), -0.1, "penalty"),
        ((0, 90), 1.5, "penalty"),
    ],
)
def test_bad_turns_are_refused(degrees, penalty, message):
    with pytest.raises(ValueError, match=message):
        QueryTurns(degrees, penalty)


def test_turns_and_rolls():
    turns = QueryTurns((0.0, 90.0, 180, 270), 0.05)
    assert turns.degrees == (0, 90, 180, 270) and turns.active
    assert not QueryTurns((0,)).active and not QueryTurns(()).active and QueryTurns(()).degrees == (0,)
    img = np.arange(12, dtype=np.uint8).reshape(3, 4)
    out = turns.turned(img)
    assert [o.shape for o in out] == [(3, 4), (4, 3), (3, 4), (4, 3)]
    assert np.array_equal(out[1], np.rot90(img)) and np.array_equal(out[3], np.rot90(img, 3))
    assert list(turns.penalty_table(["Any"])[:, 0]) == [0.0, 0.05, 0.05, 0.05]
    # The sketch turned by 90 matched the view: the sketch is the view turned by 270.
    assert [turns.roll_deg(t) for t in range(4)] == [0.0, 270.0, 180.0, 90.0]


def test_a_turned_sketch_matches_its_view_with_the_roll(built):
    view = views_of("triangle")[0]
    sketch = np.ascontiguousarray(np.rot90(view))  # the view, turned counter-clockwise by 90
    plain = built.search(sketch, SearchOptions(k=4))
    hits = built.search(sketch, SearchOptions(k=4, turns=TURNS))
    assert hits[0].model_id == "Angular/triangle" and hits[0].roll_deg == 90.0
    assert hits[0].score == pytest.approx(1.0, abs=1e-4)  # the view itself, turned back
    assert max(h.score for h in plain if h.model_id == "Angular/triangle") < 0.99
    assert [h.score for h in hits] == sorted((h.score for h in hits), reverse=True)
    assert len({h.model_id for h in hits}) == 4


def test_vectors_computed_once_search_as_the_sketch(built):
    sketch = np.ascontiguousarray(np.rot90(views_of("triangle")[0]))
    vectors = built.query_vectors(sketch, TURNS)
    assert vectors.vectors.shape == (3, built.descriptor.dim)
    for options in (SearchOptions(k=4, turns=TURNS), SearchOptions(k=2, turns=TURNS, pooling=ClassPooling(0.5, 2))):
        assert built.search(vectors, options) == built.search(sketch, options)
    with pytest.raises(ValueError, match=r"query vectors must be \(1, 64\)"):
        built.search(vectors, SearchOptions(k=4))  # turned vectors, unturned search


def test_a_turned_match_pays_the_penalty(built):
    sketch = np.ascontiguousarray(np.rot90(views_of("triangle")[0]))
    hits = built.search(sketch, SearchOptions(k=4, turns=QueryTurns((0, 90, 270), penalty=0.2)))
    turned = [h for h in hits if h.roll_deg]
    assert turned and all(h.score <= 0.8 + 1e-4 for h in turned)
    assert hits[0].model_id == "Angular/triangle"


def test_an_upright_sketch_keeps_roll_zero(built):
    for shape in CATEGORY:
        options = SearchOptions(k=4, turns=QueryTurns((0, 90, 180, 270), penalty=0.03))
        hits = built.search(views_of(shape)[1], options)
        assert hits[0].model_id.endswith(shape) and hits[0].roll_deg == 0.0


def test_turns_with_pooling_and_with_a_category(built):
    sketch = np.ascontiguousarray(np.rot90(views_of("triangle")[0], 3))
    pooled = built.search(sketch, SearchOptions(k=4, turns=TURNS, pooling=ClassPooling(0.5, 2), views_per_model=2))
    assert pooled[0].model_id == "Angular/triangle" and pooled[0].roll_deg == 270.0
    assert [h.model_id for h in pooled[:2]] == ["Angular/triangle"] * 2
    only = built.search(sketch, SearchOptions(k=4, turns=TURNS, category="Round"))
    assert {h.category for h in only} == {"Round"} and len(only) == 2


def test_the_rolled_camera_turns_the_image_counter_clockwise():
    points = np.random.default_rng(0).normal(size=(20, 3)) * 0.4
    for camera in (
        Camera.from_direction((0.3, 0.5, 1.0), width=200, height=200),
        Camera.from_matrix(Camera.from_direction((-1.0, 0.2, 0.1)).view_matrix(), width=200, height=200),
    ):
        uv, _ = camera.project(points)
        turned, _ = camera.rolled(90).project(points)
        # On screen (v down), counter-clockwise by 90 about the centre: (u, v) -> (v, width - u).
        assert np.allclose(turned, np.stack([uv[:, 1], 200 - uv[:, 0]], axis=1))
        assert np.allclose(camera.rolled(360).project(points)[0], uv)
        assert np.allclose(camera.rolled(90).direction, camera.direction)


def test_a_hit_camera_carries_the_roll(built):
    cam = built.view_camera((0.0, 0.0, 1.0), 90.0)
    assert np.allclose(cam.up, (1.0, 0.0, 0.0)) and np.allclose(cam.direction, (0, 0, 1))
    assert built.view_camera((0.0, 0.0, 1.0)).up == (0.0, 1.0, 0.0)


def test_turns_at_any_angle():
    turns = QueryTurns(evenly_spaced(12), 0.04)
    assert turns.degrees == (0, 30, 60, 90, 120, 150, 180, 210, 240, 270, 300, 330)
    assert QueryTurns((0, 22.5)).degrees == (0, 22.5) and evenly_spaced(8)[1] == 45
    assert evenly_spaced(1) == (0,) and len(evenly_spaced(MAX_TURNS)) == MAX_TURNS
    for bad in (0, MAX_TURNS + 1, 2.5):
        with pytest.raises(ValueError, match="number of turns"):
            evenly_spaced(bad)
    assert [turns.roll_deg(t) for t in (0, 1, 11)] == [0.0, 330.0, 30.0]
    # A hit's roll gives back its turn's penalty, the nearest turn for a roll not exactly one of them.
    assert turns.penalty_for_roll("Any", 330.0) == 0.04 and turns.penalty_for_roll("Any", 0.0) == 0.0
    assert turns.penalty_for_roll("Any", 359.9) == 0.0 and turns.penalty_for_roll("Any", 30.2) == 0.04
    with_category = turns.with_categories({"Ant": (90,)})
    assert with_category.penalty_of("Ant", 90) == 0.0 and with_category.penalty_of("Cup", 90) == 0.04


def _dark_centroid(image: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(image < 128)
    return np.array([xs.mean(), ys.mean()]) - (np.array(image.shape[::-1]) - 1) / 2


def test_turn_image_turns_counter_clockwise_and_keeps_the_whole_sketch():
    img = np.full((60, 100), 255, np.uint8)
    cv2.circle(img, (90, 30), 4, 0, -1)  # a dot 40 px right of the centre, at a corner's reach
    assert np.array_equal(turn_image(img, 90), np.rot90(img)) and np.array_equal(turn_image(img, 0), img)
    for degrees in (30.0, 135.0, 222.5, 300.0):
        out = turn_image(img, degrees)
        a = np.radians(degrees)
        # counter-clockwise on screen (v down): right of centre goes up
        expected = 40.5 * np.array([np.cos(a), -np.sin(a)])
        assert np.allclose(_dark_centroid(out), expected, atol=1.5), degrees
        assert out.dtype == np.uint8 and out.shape[0] >= 60 and out.shape[1] >= 60
        assert abs(int((out < 128).sum()) - int((img < 128).sum())) < 12  # nothing cut off
        assert out[0, 0] == 255 and out[-1, -1] == 255  # new corners are background
    dark = 255 - img  # light strokes on dark: the corners take the dark background
    assert turn_image(dark, 45)[0, 0] == 0
    rgb = np.dstack([img] * 3)
    assert turn_image(rgb, 45).shape[2] == 3 and (turn_image(rgb, 45)[0, 0] == 255).all()


def _hook() -> np.ndarray:
    """An asymmetric drawing (a hook with a flag): no turn of it looks like another."""
    img = np.full((256, 256), 255, np.uint8)
    pts = np.array([[128, 40], [128, 200], [70, 200], [70, 160]], np.int32)
    cv2.polylines(img, [pts], False, 0, 3, cv2.LINE_AA)
    cv2.fillPoly(img, [np.array([[128, 40], [200, 60], [128, 90]], np.int32)], 0)
    cv2.circle(img, (100, 120), 12, 0, 2, cv2.LINE_AA)
    return img


@pytest.fixture(scope="module")
def hooks():
    models = [
        ModelDrawings("Hook/hook", "Hook", "hook.off", [_hook(), turn_image(_hook(), 8.0)], directions(2), faces=10),
        ModelDrawings("Round/star", "Round", "star.off", views_of("star")[:2], directions(2), faces=10),
        ModelDrawings("Angular/square", "Angular", "square.off", views_of("square")[:2], directions(2), faces=10),
    ]
    d = _descriptor()
    return index_from_drawings(d, FaissFlat(d.dim), models, "test-2", CAMERA, workers=1)


def test_a_sketch_turned_by_any_angle_finds_its_model_with_the_roll(hooks):
    turns = QueryTurns(evenly_spaced(12), penalty=0.03)
    upright = hooks.search(_hook(), SearchOptions(k=3, turns=turns))
    assert upright[0].model_id == "Hook/hook" and upright[0].roll_deg == 0.0
    # Turned by 128: turning it back by 240 (= -120) leaves 8 degrees, the hook's second view; the
    # hit's roll says the sketch is that view turned by 120, and its camera is turned so.
    sketch = turn_image(_hook(), 128.0)
    hits = hooks.search(sketch, SearchOptions(k=3, turns=turns))
    assert hits[0].model_id == "Hook/hook" and hits[0].roll_deg == 120.0 and hits[0].view_index == 1
    assert hits[0].score > 0.9 - 0.03 and hits[0].score > hooks.search(sketch, SearchOptions(k=3))[0].score
    camera = hooks.view_camera(hits[0].direction, hits[0].roll_deg)
    assert np.allclose(camera.up, hooks.view_camera(hits[0].direction).rolled(120.0).up)
    # Every angle: the nearest turn is at most 15 degrees away and the hook is found.
    for degrees in (17.0, 75.0, 200.0, 344.0):
        hit = hooks.search(turn_image(_hook(), degrees), SearchOptions(k=1, turns=turns))[0]
        gap = abs((hit.roll_deg - degrees + 180) % 360 - 180)
        assert hit.model_id == "Hook/hook" and gap <= 15 + 8, (degrees, hit)


def test_fine_turns_go_around_the_leaders_turns():
    turns = QueryTurns(evenly_spaced(12), penalty=0.03, fine=(10, -5, 5, -10), fine_leaders=2)
    assert turns.fine == (-10, -5, 5, 10)
    # Rolls 120 and 350 are the sketch turned by 240 and 10; the third leader is beyond fine_leaders.
    finer = turns.finer([120.0, 350.0, 200.0])
    added = sorted(set(finer.degrees) - set(turns.degrees))
    assert added == [5, 15, 20, 230, 235, 245, 250]  # 0 (= 10 - 10) was a coarse turn already
    assert finer.fine == () and finer.penalty == 0.03 and finer.degrees[0] == 0
    many = QueryTurns(evenly_spaced(MAX_TURNS - 2), fine=(1, 2, 3))
    assert len(many.finer([0.0, 90.0]).degrees) == MAX_TURNS  # never beyond what a search may try
    for bad, message in (((0,), "other than 0"), ((180,), r"\(-180, 180\)"), (("x",), "offsets in degrees")):
        with pytest.raises(ValueError, match=message):
            QueryTurns(evenly_spaced(12), fine=bad)
    with pytest.raises(ValueError, match="fine_leaders"):
        QueryTurns(evenly_spaced(12), fine=(5,), fine_leaders=0)


def test_coarse_to_fine_turns_close_the_gap_to_the_sketchs_turn(hooks):
    coarse = QueryTurns(evenly_spaced(12), penalty=0.03)
    fine = QueryTurns(evenly_spaced(12), penalty=0.03, fine=(-10, -5, 5, 10))
    for degrees in (75.0, 140.0, 200.0):  # 7-15 degrees from the nearest coarse turn, for either of its two views
        sketch = turn_image(_hook(), degrees)
        was = hooks.search(sketch, SearchOptions(k=1, turns=coarse))[0]
        hit = hooks.search(sketch, SearchOptions(k=1, turns=fine))[0]
        true_roll = degrees - (8.0 if hit.view_index == 1 else 0.0)  # view 1 is the hook turned by 8
        gap = abs((hit.roll_deg - true_roll + 180) % 360 - 180)
        assert hit.model_id == "Hook/hook" and gap <= 5, (degrees, hit)
        assert hit.score >= was.score - 1e-6, (degrees, hit, was)
