"""The index build spread over render services (Render.DescribeModels) and in shards: the index it
writes is the one a single local build writes (same vectors to float tolerance, same catalogue).
Real render services on loopback, real meshes, real rendering and training."""

from __future__ import annotations

import json
import shutil
import socket

import grpc
import numpy as np
import pytest

from cloudsketch.v1 import common_pb2, render_pb2, render_pb2_grpc
from services.core import formats
from services.render.server import RenderService, load_config
from services.retrieval.build import BuildPlan, build_index
from services.retrieval.index import SketchIndex
from services.retrieval.render_pool import RenderServiceError
from services.retrieval.shards import build_shard, merge_shards, missing_shards, wait_for_shards

from .conftest import assert_status, running

CLASSES = ("Chair", "Cup", "Vase")
# galif-cnn (the default: both halves, tuple inputs, a trained network) on few views, a small
# vocabulary and one epoch: the same code paths as the defaults, in seconds.
BUILD = {"descriptor": "galif-cnn", "view_set": "fibonacci-6", "vocab_size": 32}


@pytest.fixture(scope="module")
def store(psb_dir, tmp_path_factory):
    """Two real meshes of each of three classes."""
    root = tmp_path_factory.mktemp("dist-models")
    for cls in CLASSES:
        (root / cls).mkdir()
        for path in sorted((psb_dir / cls).glob("*.off"), key=lambda p: int(p.stem))[:2]:
            shutil.copy(path, root / cls / path.name)
    return root


@pytest.fixture(scope="module")
def local_index(store, tmp_path_factory):
    out = tmp_path_factory.mktemp("dist-local") / "index"
    build_index(store, out, workers=1, progress=False, **BUILD)
    return SketchIndex.load(out)


@pytest.fixture(scope="module")
def render_addresses(store):
    """Two render services reading the same model store (as pods on a shared volume do)."""
    with running(RenderService(load_config(port=0, model_dir=store))) as a:
        with running(RenderService(load_config(port=0, model_dir=store))) as b:
            yield [a, b]


@pytest.fixture(scope="module")
def storeless_address():
    """A render service with no model store: it draws only the meshes a request carries."""
    with running(RenderService(load_config(port=0))) as address:
        yield address


def assert_same_index(got: SketchIndex, want: SketchIndex) -> None:
    assert [m.to_json() for m in got.models] == [m.to_json() for m in want.models]  # the catalogue
    assert got.views.dtype == want.views.dtype
    for field in want.views.dtype.names:  # each view's model, direction, roll
        np.testing.assert_allclose(got.views[field], want.views[field], atol=1e-9)
    got_v, want_v = (i.backend._index.reconstruct_n(0, i.backend.ntotal) for i in (got, want))
    assert got_v.shape == want_v.shape
    np.testing.assert_allclose(got_v, want_v, atol=2e-4)
    rows = range(want.view_count)  # each view's thumbnail, made where the view was drawn
    assert [got._thumbnails.get(r) for r in rows] == [want._thumbnails.get(r) for r in rows]
    assert want._thumbnails.stored == want.view_count


def test_a_build_on_two_render_services_writes_the_local_build_s_index(store, local_index, render_addresses, tmp_path):
    built = build_index(store, tmp_path / "index", progress=False, render_servers=render_addresses, **BUILD)
    assert built.stages["draw"] > 0 and built.stages["describe"] > 0 and built.stages["fit"] > 0
    assert_same_index(SketchIndex.load(tmp_path / "index"), local_index)


def test_meshes_sent_in_the_calls_reach_a_service_without_a_model_store(
    store, local_index, storeless_address, tmp_path
):
    build_index(
        store, tmp_path / "index", progress=False, render_servers=[storeless_address], send_meshes=True, **BUILD
    )
    assert_same_index(SketchIndex.load(tmp_path / "index"), local_index)


def test_ids_to_a_service_without_the_store_fail_naming_the_model_and_the_fix(store, storeless_address, tmp_path):
    with pytest.raises(RenderServiceError, match=r"FAILED_PRECONDITION.*MODEL_DIR") as excinfo:
        build_index(store, tmp_path / "index", progress=False, render_servers=[storeless_address], **BUILD)
    assert storeless_address in str(excinfo.value) and "model Chair/" in str(excinfo.value)


def _closed_port() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"127.0.0.1:{s.getsockname()[1]}"


def test_an_unreachable_render_service_s_models_go_to_the_others(store, local_index, render_addresses, tmp_path):
    servers = [_closed_port(), render_addresses[0]]
    build_index(store, tmp_path / "index", progress=False, render_servers=servers, **BUILD)
    assert_same_index(SketchIndex.load(tmp_path / "index"), local_index)


def test_no_reachable_render_service_fails_the_build_naming_them(store, tmp_path):
    dead = _closed_port()
    with pytest.raises(RenderServiceError, match="unavailable") as excinfo:
        build_index(store, tmp_path / "index", progress=False, render_servers=[dead], **BUILD)
    assert dead in str(excinfo.value)


def test_shards_merged_give_the_single_build_s_index(store, local_index, render_addresses, tmp_path):
    plan = BuildPlan.of(store, BUILD["descriptor"], BUILD["view_set"], BUILD["vocab_size"])
    shards = tmp_path / "shards"
    build_shard(plan, shards, (0, 4), workers=1)
    build_shard(plan, shards, (1, 4), render_servers=render_addresses)  # shards may draw anywhere
    assert missing_shards(shards) == (4, [2, 3])
    with pytest.raises(ValueError, match=r"shards \[2, 3\] of 4 are missing"):
        merge_shards(shards, tmp_path / "index")
    with pytest.raises(ValueError, match=r"shards \[2, 3\] of 4 not written after 0 s"):
        wait_for_shards(shards, 0)
    build_shard(plan, shards, (2, 4), workers=1)
    build_shard(plan, shards, (3, 4), workers=1)
    built = merge_shards(shards, tmp_path / "index")
    assert built.models == 6 and built.stages["encode"] > 0
    assert_same_index(SketchIndex.load(tmp_path / "index"), local_index)


def test_a_merge_fitted_on_a_sample_is_the_single_build_with_that_sample(store, local_index, tmp_path):
    plan = BuildPlan.of(store, BUILD["descriptor"], BUILD["view_set"], BUILD["vocab_size"])
    shards = tmp_path / "shards"
    for i in range(2):
        build_shard(plan, shards, (i, 2), workers=1)
    merge_shards(shards, tmp_path / "at-the-cap", fit_models=6)  # the cap at the models: every one
    assert_same_index(SketchIndex.load(tmp_path / "at-the-cap"), local_index)
    merge_shards(shards, tmp_path / "merged", fit_models=3)  # one model of each class fits it
    build_index(store, tmp_path / "single", workers=1, progress=False, fit_models=3, **BUILD)
    merged = SketchIndex.load(tmp_path / "merged")
    assert_same_index(merged, SketchIndex.load(tmp_path / "single"))
    assert [m.to_json() for m in merged.models] == [m.to_json() for m in local_index.models]
    with pytest.raises(AssertionError):  # every model encoded, with another fit than all six's
        assert_same_index(merged, local_index)


def test_shards_of_other_builds_are_refused(store, tmp_path):
    shards = tmp_path / "shards"
    build_shard(BuildPlan.of(store, "galif-bof", "fibonacci-2", 16), shards, (0, 2), workers=1)
    build_shard(BuildPlan.of(store, "galif-bof", "fibonacci-3", 16), shards, (1, 2), workers=1)
    with pytest.raises(ValueError, match=r"shards \[1\] differ from shard 0 in view_set"):
        merge_shards(shards, tmp_path / "index")


def test_describe_models_answers_one_input_per_view_for_each_model(render_addresses, channel_to):
    reply = render_pb2_grpc.RenderStub(channel_to(render_addresses[0])).DescribeModels(
        render_pb2.DescribeModelsRequest(
            models=[common_pb2.ModelRef(model_id=f"{c}/{n}") for c, n in (("Chair", 101), ("Cup", 21))],
            view_set="fibonacci-3",
            descriptor="galif-bof",
            descriptor_params_json=json.dumps({"vocab_size": 16}),
        ),
        timeout=120,
    )
    assert [m.name for m in reply.models] == ["Chair/101", "Cup/21"] and len(reply.directions) == 3
    for model in reply.models:
        assert len(model.views) == 3 and model.draw_seconds > 0
        feats = model.views[0].parts[0]
        assert feats.dtype == "uint8" and feats.shape[1] == 64 and not model.views[0].is_tuple
        assert len(model.thumbnails) == 3 and formats.load_image(model.thumbnails[0]).shape[:2] == (128, 128)


def test_an_answer_over_the_message_limit_is_refused_by_size(store, channel_to):
    from services.core.limits import Limits

    with running(RenderService(load_config(port=0, model_dir=store, limits=Limits(max_message_bytes=200_000)))) as a:
        with pytest.raises(grpc.RpcError) as excinfo:
            render_pb2_grpc.RenderStub(channel_to(a)).DescribeModels(
                render_pb2.DescribeModelsRequest(
                    models=[common_pb2.ModelRef(model_id="Chair/101")], view_set="fibonacci-6"
                ),
                timeout=120,
            )
    assert_status(excinfo, grpc.StatusCode.RESOURCE_EXHAUSTED, "max_message_bytes", "fewer models")


def test_the_cli_builds_shards_and_merges_them(store, tmp_path, capsys):
    from clients.cli.main import main

    shards, small = (
        tmp_path / "shards",
        ["--descriptor", "galif-bof", "--view-set", "fibonacci-2", "--vocab-size", "16"],
    )
    for i in range(2):
        assert (
            main(
                ["index", "build", "--models", str(store), "--out", str(shards), "--shard", f"{i}/2", "--json", *small]
            )
            == 0
        )
        assert json.loads(capsys.readouterr().out)["models"] == 3
    assert main(["index", "merge", "--shards", str(shards), "--out", str(tmp_path / "index"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["models"] == 6 and set(summary["stages_s"]) == {"draw", "describe", "fit", "encode"}
    with pytest.raises(SystemExit, match=r"index build: shard '2/2': need 0 <= I < N"):
        main(["index", "build", "--models", str(store), "--out", str(shards), "--shard", "2/2", *small])
