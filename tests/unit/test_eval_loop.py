"""bench.eval_loop: target selection, the user's choice, the summary, and one real leave-one-out run
on the demo database through the real stack (one target forced to fail, so the edit-and-retrieve
path runs too)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from bench import eval_loop as el
from services.core.model_store import ModelEntry, ModelStore


def _entries():
    return [ModelEntry(f"{c}/{i}", c, None, "off") for c in ("A", "B") for i in range(4)]


def _hit(model_id):
    return SimpleNamespace(hit=SimpleNamespace(model_id=model_id, category=model_id.split("/")[0]))


def test_select_targets_is_deterministic_interleaved_and_limited():
    a = el.select_targets(_entries(), ["A", "B"], 4, seed=3)
    assert a == el.select_targets(_entries(), ["A", "B"], 4, seed=3)
    assert [e.category for e in a] == ["A", "B", "A", "B"]
    assert len({e.id for e in el.select_targets(_entries(), ["A", "B"], None, seed=3)}) == 8
    with pytest.raises(SystemExit):
        el.select_targets(_entries(), ["C"], None, seed=0)


def test_pick_hit_skips_the_target_only_when_left_out():
    hits = [_hit("A/1"), _hit("A/2")]
    assert el.pick_hit(hits, "A/1", "in-database") == 0
    assert el.pick_hit(hits, "A/1", "leave-one-out") == 1
    assert el.pick_hit(hits[:1], "A/1", "leave-one-out") is None
    target = ModelEntry("A/1", "A", None, "off")
    assert el.is_success("A/1", "A", target, "in-database")
    assert not el.is_success("A/2", "A", target, "in-database")
    assert el.is_success("A/2", "A", target, "leave-one-out")
    assert not el.is_success("B/2", "B", target, "leave-one-out")


def test_summary_counts_failures_as_max_sketches_and_checks_targets():
    recs = [
        {
            "class": "A",
            "success": True,
            "final_class": "A",
            "times_of_sketching": 1,
            "sketch_similarity": 0.8,
            "icp_error": 0.02,
            "chamfer": 0.01,
            "f_score": 0.9,
            "watertight": True,
            "database_watertight": True,
        },
        {
            "class": "B",
            "success": False,
            "final_class": "A",
            "times_of_sketching": 5,
            "sketch_similarity": 0.6,
            "icp_error": 0.04,
            "chamfer": 0.2,
            "f_score": 0.1,
            "watertight": False,
            "database_watertight": False,
        },
    ]
    s = el.summarize(recs, el.LoopSettings())
    assert s["success_rate"] == 0.5 and s["right_class_rate"] == 0.5
    assert s["times_of_sketching"]["mean"] == 3.0 and s["times_of_sketching_successful"]["mean"] == 1.0
    assert s["icp_error"]["mean"] == pytest.approx(0.03)
    assert s["targets_met"] == {
        "success_rate": False,
        "times_mean": False,
        "icp_error_mean": True,
        "chamfer_mean": False,
        "f_score_mean": False,
        "watertight_kept": True,
    }
    assert s["watertight_rate"] == 0.5
    recs[1]["database_watertight"] = True  # a watertight model exported with holes must be flagged
    assert el.summarize(recs, el.LoopSettings())["targets_met"]["watertight_kept"] is False
    with pytest.raises(ValueError):
        el.LoopSettings(regime="nope")


def test_hard_scans_are_held_to_their_own_bar():
    hard = el.LoopSettings(**el.HARD_SCAN)
    assert hard.hard_scan and hard.targets["chamfer_mean"] == 0.01 and "times_mean" not in hard.targets
    assert el.LoopSettings(regime="leave-one-out", **el.HARD_SCAN).targets["success_rate"] == 0.95
    standard = el.LoopSettings()
    assert not standard.hard_scan and standard.targets == el.TARGETS["in-database"]
    rec = {
        "class": "A", "success": True, "final_class": "A", "times_of_sketching": 1, "sketch_similarity": 0.8,
        "icp_error": 0.02, "chamfer": 0.012, "f_score": 0.95, "watertight": True, "database_watertight": True,
    }  # fmt: skip
    assert el.summarize([rec], standard)["targets_met"]["chamfer_mean"] is True  # 0.012 <= 0.015
    assert el.summarize([rec], hard)["targets_met"]["chamfer_mean"] is False  # 0.012 > 0.01


@pytest.mark.parametrize("flag", [["--cut", "0.95"], ["--noise", "-1"], ["--points", "3"]])
def test_scan_settings_out_of_range_are_refused_by_name(flag, capsys):
    with pytest.raises(SystemExit):
        el.main(["--models", "m", "--index", "i", "--scan", "hard", *flag])
    assert "scan settings out of range" in capsys.readouterr().err


@pytest.mark.timeout(1800)  # builds the demo index first when no cache has it (minutes; a hang guard only)
def test_leave_one_out_run_on_the_demo_database(monkeypatch):
    from simulation.demo_database import ensure_database

    models, index = ensure_database(None)
    settings = el.LoopSettings(regime="leave-one-out", max_sketches=2, k=3, chamfer_samples=2000, seed=1)
    first = el.select_targets(ModelStore(models).list_models(), el.PAPER_CLASSES, 1, settings.seed)[0]
    real = el.is_success
    monkeypatch.setattr(el, "is_success", lambda m, c, t, r: t.id != first.id and real(m, c, t, r))
    results = el.run_loop(models, index, settings, limit=2, progress=None)
    recs = results["records"]
    assert [r["target"] for r in recs][0] == first.id and len(recs) == 2
    for r in recs:
        assert all(step["model_id"] != r["target"] for step in r["steps"])  # the target is never chosen
        assert r["final_model"] == r["steps"][-1]["model_id"]
        assert np.isfinite(r["chamfer"]) and 0 <= r["chamfer"] < 1
        assert 0 <= r["icp_error"] < 0.2 and -1 <= r["sketch_similarity"] <= 1
        assert r["watertight"] == r["database_watertight"]  # export keeps the model's topology
        assert all(len(step["hits"]) == 4 for step in r["steps"])  # k + 1 in leave-one-out
    forced = recs[0]
    assert not forced["success"] and forced["times_of_sketching"] == 2  # edited contours, retrieved again
    assert results["summary"]["targets"] == 2
    assert "sketches" in el.format_table(results)
