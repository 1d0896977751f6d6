"""The index build's fit sample: every model up to the cap, else the cap's worth spread over the
listing; a bad cap refused by the config, the functions and the CLI before any work."""

from __future__ import annotations

import itertools
import math

import pytest

from clients.cli.main import main
from services.core.config import load_section
from services.retrieval.config import RetrievalConfig
from services.retrieval.fit_sample import fit_sample
from services.retrieval.shards import merge_shards


@pytest.mark.parametrize("cap", [None, 20, 500])
def test_a_database_at_or_under_the_cap_is_fitted_on_every_model(cap):
    assert fit_sample(20, cap) == list(range(20))


def test_over_the_cap_the_sample_is_the_cap_s_worth_spread_over_every_category():
    sizes = {"Airplane": 40, "Chair": 7, "Cup": 3, "Vase": 50}  # a listing by category, uneven
    listing = [c for c, n in sizes.items() for _ in range(n)]
    cap = 30
    sample = fit_sample(len(listing), cap)
    assert len(sample) == cap and sample == sorted(set(sample)) and sample == fit_sample(len(listing), cap)
    step = math.ceil(len(listing) / cap)
    picked = [listing[p] for p in sample]
    for category, n in sizes.items():
        if n >= step:  # every category of at least a step's models is in it, in proportion
            assert abs(picked.count(category) - n * cap / len(listing)) < 1
    assert max(b - a for a, b in itertools.pairwise(sample)) <= step


@pytest.mark.parametrize("bad", [0, -3, 2.5, "10", True])
def test_a_bad_cap_is_refused_naming_the_setting(bad):
    with pytest.raises(ValueError, match=r"fit_models must be a whole number >= 1, got"):
        fit_sample(10, bad)


def test_the_config_refuses_a_bad_cap_when_loaded():
    assert RetrievalConfig().fit_models == 500
    with pytest.raises(ValueError, match="fit_models must be a whole number >= 1, got 0"):
        load_section(RetrievalConfig, "retrieval", env={"CLOUDSKETCH_RETRIEVAL_FIT_MODELS": "0"})


def test_the_merge_refuses_a_bad_cap_before_reading_shards(tmp_path, capsys):
    with pytest.raises(ValueError, match="fit_models must be a whole number >= 1, got -1"):
        merge_shards(tmp_path / "none", tmp_path / "index", fit_models=-1)
    with pytest.raises(SystemExit, match=r"index merge: fit_models must be a whole number >= 1, got 0"):
        main(["index", "merge", "--shards", str(tmp_path), "--out", str(tmp_path / "i"), "--fit-models", "0"])
    with pytest.raises(SystemExit, match=r"index build: a shard is not fitted: pass --fit-models to `index merge`"):
        main(
            ["index", "build", "--models", str(tmp_path), "--out", str(tmp_path), "--shard", "0/2", "--fit-models", "5"]
        )
