"""The shard merge's and the single build's memory is bounded by the fit's sample (fit_models), not
by the database: they read the models' records one message at a time. Real shards of the 20 real meshes (galif-bof
on 12 views: seconds), measured by the models' inputs alive at once and by tracemalloc's peak."""

from __future__ import annotations

import dataclasses
import tracemalloc
import weakref

import pytest

from services.retrieval import model_records
from services.retrieval.build import BuildPlan, build_index
from services.retrieval.index import SketchIndex
from services.retrieval.shards import build_shard, merge_shards
from services.retrieval.view_inputs import DescriptorSpec, model_from_proto

# A small k-means sample, so that the fit's own arrays do not hide what the merge holds.
SPEC = DescriptorSpec("galif-bof", {"vocab_size": 16, "train_samples": 2000})


@pytest.fixture(scope="module")
def shards(models_dir, tmp_path_factory):
    plan = dataclasses.replace(BuildPlan.of(models_dir, "galif-bof", "fibonacci-12", 16), spec=SPEC)
    out = tmp_path_factory.mktemp("merge-memory") / "shards"
    for i in range(2):
        build_shard(plan, out, (i, 2), workers=1)
    return out


class LiveModels:
    """How many models' descriptor inputs read from the shards are alive at once, at most."""

    def __init__(self):
        self.now = self.most = 0

    def read(self, msg, views):
        got = model_from_proto(msg, views)
        self.now += 1
        self.most = max(self.most, self.now)
        weakref.finalize(got.inputs[0], self._gone)  # the model's inputs go together
        return got

    def _gone(self):
        self.now -= 1


def test_the_merge_holds_the_fit_s_sample_and_a_model_or_two_not_every_model(shards, tmp_path, monkeypatch):
    live = LiveModels()
    monkeypatch.setattr(model_records, "model_from_proto", live.read)
    held, peak = {}, {}
    for cap in (1, 3, 20):  # 20: every model, as a merge that holds the whole database
        live.most = 0
        tracemalloc.start()
        try:
            merge_shards(shards, tmp_path / f"cap-{cap}", fit_models=cap)
            peak[cap] = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        held[cap] = live.most
        assert len(SketchIndex.load(tmp_path / f"cap-{cap}").models) == 20  # every model encoded
    # The fit's sample, then the model being encoded and the next one read.
    assert held == {1: 2, 3: 3, 20: 20}
    # A merge holding every model holds at least the shards' bytes (the inputs, a few bytes of
    # framing a view); the one fitted on one model stays under them.
    inputs = sum(p.stat().st_size for p in shards.glob("*.pb"))
    assert peak[1] < 0.8 * inputs < inputs < peak[20], (peak, inputs)


def test_the_single_build_holds_the_fit_s_sample_and_a_model_or_two_too(models_dir, tmp_path, monkeypatch):
    """The build spills each described model to a file beside the index and reads them back."""
    live = LiveModels()
    monkeypatch.setattr(model_records, "model_from_proto", live.read)
    out = tmp_path / "single"
    built = build_index(
        models_dir, out, "galif-bof", view_set="fibonacci-12", vocab_size=16, workers=1, progress=False, fit_models=1
    )
    assert live.most == 2 and built.models == 20 and len(SketchIndex.load(out).models) == 20
    assert built.stages["draw"] > 0 and built.stages["describe"] > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["single"]  # the spill is gone
