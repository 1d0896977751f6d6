"""The settings sweep on the tuning half: each setting ranks vectors described once, as a search would."""

from __future__ import annotations

import numpy as np
import pytest

from bench.eval_retrieval import evaluate
from bench.queries import Query
from bench.tune_retrieval import parse_pooling, sweep
from services.retrieval.class_pooling import ClassPooling
from services.retrieval.query_turns import QueryTurns, turn_image

from .test_retrieval_index import CATEGORY, _build
from .test_retrieval_shapes import draw


@pytest.fixture(scope="module")
def built():
    return _build()


def _queries():
    out = [Query(draw(s, aspect=0.9, angle_deg=3.0), c, f"{s}-up") for s, c in CATEGORY.items()]
    out += [Query(turn_image(draw(s, aspect=0.85), 100.0), c, f"{s}-turned") for s, c in CATEGORY.items()]
    return out + [Query(np.full((64, 64), 255, np.uint8), "Round", "blank")]


def test_parse_pooling():
    assert parse_pooling("0, 0.7:4") == [ClassPooling(0.0, 1), ClassPooling(0.7, 4)]
    for bad, message in (("", "no setting"), ("1.2:3", "weight"), ("0.5:0", "top")):
        with pytest.raises(ValueError, match=message):
            parse_pooling(bad)


def test_every_setting_ranks_as_a_search_of_the_sketch_does(built):
    queries = _queries()
    turns = QueryTurns((0, 90, 180, 270), 0.0)
    rows = sweep(built, queries, parse_pooling("0,0.5:2"), turns, (0.0, 0.05))
    assert [(r["class_pooling"]["weight"], len(r["query_turns"]["degrees"])) for r in rows] == [
        (0.0, 1),
        (0.5, 1),
        (0.5, 4),
        (0.5, 4),
    ]
    assert all(r["failed"] == 1 and r["mean"]["queries"] == 8 for r in rows)  # the blank one cannot rank
    kept = queries[:-1]
    for row, (pooling, setting) in zip(
        rows,
        [(ClassPooling(0.0, 1), None), (ClassPooling(0.5, 2), None), (ClassPooling(0.5, 2), turns)],
        strict=False,
    ):
        direct = evaluate(built, kept, pooling=pooling, turns=setting)
        assert row["mean"] == direct["mean"]
    assert rows[2]["query_turns"]["penalty"] == 0.0 and rows[3]["query_turns"]["penalty"] == 0.05


def test_turn_cost_times_each_turn_set_on_the_same_sketches(built):
    from bench.turn_cost import measure, spread_over_classes
    from services.retrieval.view_refinement import ViewRefinement

    queries = _queries()[:-1]
    assert [q.psb_class for q in spread_over_classes(queries, 3)] == ["Round", "Angular", "Round"]
    assert len(spread_over_classes(queries, 50)) == len(queries)
    out = measure(built, [q.image for q in queries[:3]], {"0": (0,), "every:90": (0, 90, 180, 270)}, ViewRefinement(0))
    assert [v["turns"] for v in out.values()] == [1, 4] and out["0"]["cpu_ratio_to_first"] == 1.0
    assert all(v["median_ms"] > 0 and v["cpu_median_ms"] > 0 for v in out.values())
