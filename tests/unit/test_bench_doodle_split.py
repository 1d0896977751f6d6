"""The fixed split of quickdraw_dev into a tuning and a report half, and the tools that use it."""

from __future__ import annotations

import json

import pytest

from bench import doodle_split as ds
from bench.queries import DEFAULT_QUICKDRAW, Query, quickdraw_queries, stratified_folds

needs_data = pytest.mark.skipif(not DEFAULT_QUICKDRAW.is_dir(), reason="quickdraw_dev is not on this machine")


@pytest.fixture(scope="module")
def doodles():
    return quickdraw_queries(DEFAULT_QUICKDRAW) if DEFAULT_QUICKDRAW.is_dir() else []


def test_the_split_file_holds_disjoint_halves_of_every_class():
    saved = json.loads(ds.SPLIT_FILE.read_text())
    half = ds.load_split()
    assert len(half) == len(saved["tune"]) + len(saved["report"]) == 260
    assert not set(saved["tune"]) & set(saved["report"])
    for category, counts in saved["classes"].items():
        assert abs(counts["tune"] - counts["report"]) <= 1, category
        assert counts["tune"] >= 2 and counts["report"] >= 2, category


@needs_data
def test_the_split_file_is_what_the_code_makes_from_the_data(doodles, tmp_path):
    assert ds.main(["--check"]) == 0
    saved = json.loads(ds.SPLIT_FILE.read_text())
    fold = stratified_folds(doodles, 2)  # the cross-validation's folds are the same two halves
    assert sorted(saved["tune"]) == sorted(k for k, f in fold.items() if f == 0)
    stale = dict(saved, tune=saved["tune"][1:], report=saved["report"] + saved["tune"][:1])
    (tmp_path / "stale.json").write_text(json.dumps(stale))
    assert ds.main(["--check", "--out", str(tmp_path / "stale.json")]) == 1
    assert ds.main(["--write", "--out", str(tmp_path / "new.json")]) == 0
    assert json.loads((tmp_path / "new.json").read_text()) == saved


@needs_data
def test_select_gives_each_half(doodles):
    tune, report = ds.select(doodles, "tune"), ds.select(doodles, "report")
    assert len(tune) + len(report) == len(doodles) and ds.select(doodles, "all") == doodles
    assert {q.key_id for q in tune}.isdisjoint(q.key_id for q in report)
    assert {q.psb_class for q in tune} == {q.psb_class for q in report} == {q.psb_class for q in doodles}


def test_select_refuses_sketches_outside_the_split_and_unknown_halves():
    other = [Query(None, "Cup", "not-a-quickdraw-key")]
    with pytest.raises(ValueError, match="in neither half.*--split all"):
        ds.select(other, "report")
    assert ds.select(other, "all") == other
    with pytest.raises(ValueError, match="split must be one of"):
        ds.select(other, "test")


@needs_data
def test_export_writes_the_tuning_half_for_calibration(tmp_path):
    from bench.export_sketches import main as export_main

    assert export_main(["--out", str(tmp_path / "tune"), "--split", "tune"]) == 0
    written = {p.stem.rsplit("_", 1)[1] for p in (tmp_path / "tune").glob("*/*.png")}
    assert written == set(json.loads(ds.SPLIT_FILE.read_text())["tune"])
