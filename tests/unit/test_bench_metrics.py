"""SHREC measures on hand-made rankings whose values are worked out by hand in the comments."""

import json
import math

import numpy as np
import pytest

from bench import metrics as m

R, N = True, False


def test_perfect_ranking_scores_one_everywhere_but_e():
    rel = [R, R, R] + [N] * 37  # |C| = 3 of 40 models, all on top
    assert m.nearest_neighbor(rel) == 1.0
    assert m.first_tier(rel, 3) == 1.0
    assert m.second_tier(rel, 3) == 1.0
    assert m.dcg(rel, 3) == pytest.approx(1.0)
    assert m.average_precision(rel, 3) == pytest.approx(1.0)
    np.testing.assert_allclose(m.precision_recall(rel, 3), 1.0)
    # top 32: P = 3/32, R = 1 -> 2PR/(P+R) = (6/32)/(35/32) = 6/35, the best any ranking can do
    assert m.e_measure(rel, 3) == pytest.approx(6 / 35)


def test_known_ranking():
    rel = [R, N, R, N, N]  # |C| = 2, relevant at ranks 1 and 3
    assert m.nearest_neighbor(rel) == 1.0
    assert m.first_tier(rel, 2) == 0.5  # top 2 holds one of two
    assert m.second_tier(rel, 2) == 1.0  # top 4 holds both
    assert m.average_precision(rel, 2) == pytest.approx((1 / 1 + 2 / 3) / 2)
    assert m.dcg(rel, 2) == pytest.approx((1 + 1 / math.log2(3)) / (1 + 1 / math.log2(2)))
    # a 5-model database: P over its 5 = 2/5, R = 1 -> 2 * 0.4 / 1.4 = 4/7
    assert m.e_measure(rel, 2) == pytest.approx(4 / 7)
    pr = m.precision_recall(rel, 2)
    np.testing.assert_allclose(pr[m.RECALL_LEVELS <= 0.5], 1.0)
    np.testing.assert_allclose(pr[m.RECALL_LEVELS > 0.5], 2 / 3)


def test_worst_top_and_single_relevant():
    rel = [N, N, R]
    assert m.nearest_neighbor(rel) == 0.0
    assert m.first_tier(rel, 1) == 0.0
    assert m.second_tier(rel, 1) == 0.0
    assert m.average_precision(rel, 1) == pytest.approx(1 / 3)
    assert m.dcg(rel, 1) == pytest.approx(1 / math.log2(3))
    assert m.e_measure(rel, 1) == pytest.approx(2 * (1 / 3) / (1 / 3 + 1))
    np.testing.assert_allclose(m.precision_recall(rel, 1), 1 / 3)


def test_interpolated_precision_takes_the_best_later_precision():
    rel = [R, N, N, R, R, R]  # precisions 1, 2/4, 3/5, 4/6 at recalls .25, .5, .75, 1
    pr = m.precision_recall(rel, 4)
    np.testing.assert_allclose(pr[m.RECALL_LEVELS <= 0.25], 1.0)
    np.testing.assert_allclose(pr[m.RECALL_LEVELS > 0.25], 2 / 3)  # 4/6 beats 2/4 and 3/5
    assert m.average_precision(rel, 4) == pytest.approx((1 + 2 / 4 + 3 / 5 + 4 / 6) / 4)


def test_e_measure_uses_the_top_32_only():
    rel = [N] * 32 + [R] * 5
    assert m.e_measure(rel, 5) == 0.0
    rel = [N] * 31 + [R] * 5  # one relevant at rank 32: P = 1/32, R = 1/5
    p, r = 1 / 32, 1 / 5
    assert m.e_measure(rel, 5) == pytest.approx(2 * p * r / (p + r))


def test_incomplete_ranking_counts_missing_relevant_as_never_found():
    rel = [R, N]  # |C| = 3, only one reached
    assert m.average_precision(rel, 3) == pytest.approx(1 / 3)
    assert m.first_tier(rel, 3) == pytest.approx(1 / 3)
    pr = m.precision_recall(rel, 3)
    np.testing.assert_allclose(pr[m.RECALL_LEVELS <= 1 / 3], 1.0)
    np.testing.assert_allclose(pr[m.RECALL_LEVELS > 1 / 3 + 1e-9], 0.0)
    assert m.dcg(rel, 3) == pytest.approx(1 / (1 + 1 + 1 / math.log2(3)))


def test_bad_arguments():
    with pytest.raises(ValueError, match="n_relevant"):
        m.first_tier([R], 0)
    with pytest.raises(ValueError, match="more than n_relevant"):
        m.average_precision([R, R], 1)
    with pytest.raises(ValueError, match="ranked_ids"):
        m.query_measures(["a"], "a", 1, target_id="x")
    with pytest.raises(ValueError, match="no queries"):
        m.summarize([])


def test_target_rank():
    assert m.target_rank(["a", "b", "c"], "c") == 3
    assert m.target_rank(["a", "b"], "z") is None


def test_query_measures_and_summary():
    ids = ["Cup/1", "Chair/1", "Cup/2", "Chair/2"]
    labels = [i.split("/")[0] for i in ids]
    q1 = m.query_measures(labels, "Cup", 2, ids, "Cup/1")  # rel R N R N, own model first
    assert (q1.nn, q1.ft, q1.st) == (1.0, 0.5, 1.0)
    assert q1.ap == pytest.approx(5 / 6) and q1.rank == 1
    q2 = m.query_measures(labels, "Cup", 2, ids, "Cup/2")  # same ranking, own model third
    assert q2.rank == 3
    q3 = m.query_measures(labels, "Chair", 2, ids, "Chair/2")  # rel N R N R: AP (1/2 + 2/4) / 2
    assert q3.nn == 0.0 and q3.ap == pytest.approx(0.5) and q3.rank == 4
    s = m.summarize([q1, q2, q3])
    assert s["mean"]["nn"] == pytest.approx(2 / 3)
    assert s["mean"]["map"] == pytest.approx((5 / 6 + 5 / 6 + 0.5) / 3)
    assert s["mean"]["top1"] == pytest.approx(1 / 3)
    assert s["mean"]["top5"] == pytest.approx(1.0)
    assert s["per_class"]["Cup"]["nn"] == 1.0 and s["per_class"]["Chair"]["nn"] == 0.0
    assert s["class_mean"]["nn"] == pytest.approx(0.5)  # classes weigh equally
    assert s["class_mean"]["classes"] == 2
    assert len(s["pr"]["precision"]) == len(m.RECALL_LEVELS) == 20
    assert s["pr"]["recall"][0] == 0.05 and s["pr"]["recall"][-1] == 1.0
    assert q1.to_json()["rank"] == 1


def test_queries_without_target_have_no_instance_figures():
    q = m.query_measures(["a", "b"], "a", 1)
    assert not q.has_target and q.rank is None
    s = m.summarize([q])
    assert "top1" not in s["mean"] and s["mean"]["nn"] == 1.0


# --- the evaluation loop, on a fake index -----------------------------------------------------
class _FakeIndex:
    """Ranks models by how close their number is to the query image's mean grey level."""

    def __init__(self):
        from services.retrieval.records import CatalogEntry

        self.models = [CatalogEntry(f"{c}/{i}", c, "", None, 1) for c, i in (("A", 1), ("A", 2), ("B", 3), ("B", 4))]

    def search(self, image, options):
        from services.retrieval.records import Hit

        k = options.k
        assert options.pooling is None and options.turns is None and not options.category  # as evaluate is given

        if not (image < 128).any():
            raise ValueError("sketch has no strokes")
        x = float(image[0, 0])
        ranked = sorted(self.models, key=lambda e: abs(int(e.model_id.split("/")[1]) - x))[:k]
        return [Hit(e.model_id, e.category, 1.0 / (1 + i), 0, (0.0, 0.0, 1.0)) for i, e in enumerate(ranked)]


def test_evaluate_on_a_fake_index(tmp_path):
    from bench.eval_retrieval import evaluate, table, write_plots
    from bench.queries import Query

    def img(v):
        a = np.full((8, 8), 255, np.uint8)
        a[0, 0], a[4, 4] = v, 0
        return a

    queries = [
        Query(img(1), "A", "q1", model_id="A/1"),  # ranks A/1 A/2 B/3 B/4: perfect, own first
        Query(img(3), "A", "q2", model_id="A/2"),  # B/3 then A/2 (|3-2| = 1 ties B/4, stable) ...
        Query(np.full((8, 8), 255, np.uint8), "B", "q3"),  # no strokes: empty ranking
        Query(img(1), "Z", "q4"),
    ]  # class not in the index: skipped
    r = evaluate(_FakeIndex(), queries)
    assert r["mean"]["queries"] == 3 and r["skipped"] == {"Z": 1} and r["failed"] == 1
    per = {p["key"]: p for p in r["per_query"]}
    assert per["q1"]["nn"] == 1.0 and per["q1"]["ap"] == 1.0 and per["q1"]["rank"] == 1
    assert per["q2"]["nn"] == 0.0 and per["q2"]["rank"] == 2
    assert per["q3"]["nn"] == 0.0 and per["q3"]["ap"] == 0.0 and "error" in per["q3"]
    assert r["models"] == 4 and r["classes_in_index"] == {"A": 2, "B": 2}
    assert r["mean"]["top1"] == 0.5  # q1, q2 have targets; q3 has none
    r.update(queries={"set": "fake"}, index={"descriptor": "fake", "view_set": "none"})
    text = table(r)
    assert "mean over queries" in text and "A " in text
    paths = write_plots([r, r], tmp_path)
    import cv2

    for p in paths:
        im = cv2.imread(str(p))
        assert im is not None and im.shape[0] > 100 and (im < 200).any()
    from bench.eval_retrieval import main

    (tmp_path / "r.json").write_text(json.dumps(r))
    assert (
        main(
            [
                "--compare",
                str(tmp_path / "r.json"),
                str(tmp_path / "r.json"),
                "--plots",
                str(tmp_path / "p"),
                "--plot-stem",
                "side",
            ]
        )
        == 0
    )
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == ["side_class_nn.png", "side_pr.png"]


def test_eval_cli_refuses_a_bad_class_pooling(capsys):
    from bench.eval_retrieval import main

    with pytest.raises(SystemExit) as e:
        main(["--index", "unused", "--class-pooling", "1.2"])
    assert e.value.code == 2 and "class pooling weight must be in [0, 1)" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--index", "unused", "--class-pooling-top", "0"])
    assert "class pooling top must be a positive integer" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--index", "unused", "--category-turns", "Ant"])
    assert "expected Category:degrees" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--index", "unused", "--queries", "synthetic", "--category-turns", "cv"])
    assert "needs all the doodles" in capsys.readouterr().err
    for args, message in (
        (["--category-turns", "tune"], "measure on --split report"),
        (["--category-turns", "tune", "--split", "tune"], "measure on --split report"),
        (["--category-turns", "cv", "--split", "report"], "needs all the doodles"),
        (["--queries", "synthetic", "--split", "report"], "a half of the doodles"),
        (["--random-roll"], "turns synthetic sketches"),
        (["--turns", "every:7"], "divide 360"),
        (["--turns", "0,x"], "expected degrees"),
        (["--turns", "0,400"], "in [0, 360)"),
    ):
        with pytest.raises(SystemExit):
            main(["--index", "unused", *args])
        assert message in capsys.readouterr().err, args
