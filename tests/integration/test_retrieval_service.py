"""Retrieval over gRPC on an index of 20 real meshes (4 classes) built by `cloudsketch index build`."""

from __future__ import annotations

import json
import shutil

import grpc
import numpy as np
import pytest
import trimesh

from cloudsketch.v1 import common_pb2, retrieval_pb2, retrieval_pb2_grpc
from services.core import formats
from services.core.camera import Camera
from services.core.geometry import normalize_mesh
from services.core.limits import Limits
from services.core.views import view_set
from services.render.line_drawing import draw
from services.render.pyrender_renderer import PyrenderRenderer
from services.render.server import RenderService
from services.render.server import load_config as render_config
from services.retrieval.config import RetrievalConfig
from services.retrieval.index import SearchOptions, SketchIndex
from services.retrieval.persistence import IndexIntegrityError
from services.retrieval.records import Hit
from services.retrieval.server import RetrievalService, load_config
from tests.tokens import token_for

from .conftest import CNN_INDEX_BUILD, INDEX_BUILD, INDEX_CLASSES, assert_health_and_reflection, assert_status, running

ADMIN = token_for("curator", "admin")


@pytest.fixture(scope="module")
def render_address(models_dir):
    with running(RenderService(render_config(port=0, model_dir=models_dir))) as address:
        yield address


@pytest.fixture(scope="module")
def retrieval_address(index_dir, models_dir, render_address):
    """The retrieval service, refining its top hits with views drawn by a real render service."""
    config = load_config(
        port=0, index_dir=index_dir, model_dir=models_dir, limits=Limits(max_k=20), render_address=render_address
    )
    with running(RetrievalService(config)) as address:
        yield address


@pytest.fixture
def stub(retrieval_address, channel_to):
    return retrieval_pb2_grpc.RetrievalStub(channel_to(retrieval_address))


def _png(image) -> common_pb2.Image:
    return common_pb2.Image(data=formats.encode_png(image), format="png")


def _random_off_grid_direction(rng) -> np.ndarray:
    grid = view_set(INDEX_BUILD["view_set"])  # the integration index's
    while True:
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        if np.degrees(np.arccos(np.clip(grid @ d, -1, 1))).min() > 3.0:  # not one of the index's
            return d


def test_health_reflection_and_info(retrieval_address, channel_to, stub):
    assert_health_and_reflection(channel_to(retrieval_address), "cloudsketch.v1.Retrieval")
    info = stub.GetIndexInfo(retrieval_pb2.GetIndexInfoRequest(), timeout=5)
    assert (info.models, info.views, info.descriptor) == (
        20,
        20 * len(view_set(INDEX_BUILD["view_set"])),
        INDEX_BUILD["descriptor"],
    )
    assert sorted(info.categories) == list(INDEX_CLASSES)


def test_unseen_views_rank_the_model_in_the_top_5(stub, models_dir):
    rng = np.random.default_rng(2026)
    models = sorted(p for p in models_dir.glob("*/*.off"))
    renderer = PyrenderRenderer()
    try:
        hits_at_5, hits_at_1 = 0, 0
        for _ in range(40):
            path = models[rng.integers(len(models))]
            mesh, _ = normalize_mesh(formats.load_mesh(path))
            sketch = draw(renderer, mesh, Camera.from_direction(_random_off_grid_direction(rng)))
            resp = stub.Search(retrieval_pb2.SearchRequest(sketch=_png(sketch), k=5), timeout=30)
            ids = [h.model_id for h in resp.hits]
            assert len(ids) == 5 and len(set(ids)) == 5
            target = f"{path.parent.name}/{path.stem}"
            hits_at_5 += target in ids
            hits_at_1 += ids[0] == target
    finally:
        renderer.close()
    assert hits_at_5 >= 36, f"top-5 {hits_at_5}/40, top-1 {hits_at_1}/40"


def test_category_filter_and_hit_fields(stub, models_dir):
    renderer = PyrenderRenderer()
    mesh, _ = normalize_mesh(formats.load_mesh(sorted(models_dir.glob("Cup/*.off"))[0]))
    sketch = draw(renderer, mesh, Camera.from_direction([0.1, 0.5, 0.9]))
    renderer.close()
    resp = stub.Search(retrieval_pb2.SearchRequest(sketch=_png(sketch), k=3, category="Vase"), timeout=30)
    assert [h.category for h in resp.hits] == ["Vase"] * 3
    assert not any(h.thumbnail.data for h in resp.hits)  # only when asked for
    asked = stub.Search(retrieval_pb2.SearchRequest(sketch=_png(sketch), k=10, with_thumbnails=True), timeout=30)
    shown = [h for h in asked.hits if h.thumbnail.data]  # refinement moves at most 4 hits off their database view
    assert len(shown) >= 6 and all(formats.load_image(h.thumbnail.data).shape[:2] == (128, 128) for h in shown)
    scores = [h.score for h in resp.hits]
    assert scores == sorted(scores, reverse=True)
    h = resp.hits[0]
    d = np.array([h.view_direction.x, h.view_direction.y, h.view_direction.z])
    assert abs(np.linalg.norm(d) - 1) < 1e-5 and h.view_camera.width == 256


def test_search_ranks_with_the_configured_class_pooling_and_refinement(
    stub, index_dir, models_dir, channel_to, monkeypatch
):
    """The service's hits are the index's pooled ranking with the top models refined by views the
    render service drew (the same as drawn in-process); class_pooling = 0 and refine_top = 0 give
    the models' own scores; a bad setting is refused when the config loads."""
    from services.retrieval.class_pooling import ClassPooling
    from services.retrieval.index import SketchIndex
    from services.retrieval.view_drawers import LocalDrawer

    renderer = PyrenderRenderer()
    mesh, _ = normalize_mesh(formats.load_mesh(sorted(models_dir.glob("Chair/*.off"))[1]))
    sketch = draw(renderer, mesh, Camera.from_direction([0.6, 0.3, 0.7]))
    renderer.close()
    index = SketchIndex.load(index_dir)
    config = RetrievalConfig()
    drawer = LocalDrawer(index)
    refined = index.search(
        sketch, SearchOptions(k=10, pooling=config.pooling, refinement=config.refinement, drawer=drawer)
    )
    drawer.close()
    pooled = index.search(sketch, SearchOptions(k=10, pooling=config.pooling))
    before = {h.model_id: h.score for h in pooled}
    assert any(h.score > before[h.model_id] + 1e-4 for h in refined if h.model_id in before)
    assert refined[0].category == pooled[0].category  # refinement picks the model, not the class
    resp = stub.Search(retrieval_pb2.SearchRequest(sketch=_png(sketch), k=10), timeout=30)
    assert [h.model_id for h in resp.hits] == [h.model_id for h in refined]
    np.testing.assert_allclose([h.score for h in resp.hits], [h.score for h in refined], atol=5e-3)  # float32 cameras
    raw = index.search(sketch, SearchOptions(k=10))
    unpooled = index.search(sketch, SearchOptions(k=10, pooling=ClassPooling(0.0)))
    assert [h.model_id for h in raw] == [h.model_id for h in unpooled]
    with running(
        RetrievalService(load_config(port=0, index_dir=index_dir, class_pooling=0.0, refine_top=0))
    ) as address:
        plain = retrieval_pb2_grpc.RetrievalStub(channel_to(address)).Search(
            retrieval_pb2.SearchRequest(sketch=_png(sketch), k=10), timeout=30
        )
    assert [(h.model_id, round(h.score, 5)) for h in plain.hits] == [(h.model_id, round(h.score, 5)) for h in raw]
    with pytest.raises(ValueError, match="class pooling weight must be in"):
        load_config(port=0, index_dir=index_dir, class_pooling=1.5)
    with pytest.raises(ValueError, match="view refinement: ring_deg"):
        load_config(port=0, index_dir=index_dir, refine_ring_deg=0.0)
    monkeypatch.setenv("CLOUDSKETCH_RETRIEVAL_CLASS_POOLING_TOP", "0")
    with pytest.raises(ValueError, match="class pooling top must be"):
        load_config()


def test_search_with_render_down_answers_unrefined(index_dir, models_dir, channel_to, caplog):
    """No render service: Search still answers (the pooled ranking, unrefined) and says why in the log."""
    from services.retrieval.index import SketchIndex

    renderer = PyrenderRenderer()
    mesh, _ = normalize_mesh(formats.load_mesh(sorted(models_dir.glob("Cup/*.off"))[2]))
    sketch = draw(renderer, mesh, Camera.from_direction([0.2, 0.6, 0.7]))
    renderer.close()
    pooled = SketchIndex.load(index_dir).search(sketch, SearchOptions(k=5, pooling=RetrievalConfig().pooling))
    config = load_config(port=0, index_dir=index_dir, render_address="127.0.0.1:1")
    with caplog.at_level("WARNING", logger="cloudsketch.retrieval"), running(RetrievalService(config)) as address:
        resp = retrieval_pb2_grpc.RetrievalStub(channel_to(address)).Search(
            retrieval_pb2.SearchRequest(sketch=_png(sketch), k=5), timeout=30
        )
    assert [(h.model_id, round(h.score, 5)) for h in resp.hits] == [(h.model_id, round(h.score, 5)) for h in pooled]
    assert "view refinement skipped" in caplog.text and "UNAVAILABLE" in caplog.text


def test_category_turns_are_served_and_refined_turned(index_dir, models_dir, render_address, tmp_path, channel_to):
    """An index calibrated to search Chair's views turned: GetIndexInfo says so, a chair drawn turned is
    found with its roll, refined through the render service as in-process."""
    from services.retrieval.index import SketchIndex
    from services.retrieval.view_drawers import LocalDrawer

    live = tmp_path / "live"
    shutil.copytree(index_dir, live)
    index = SketchIndex.load(live)
    index.set_category_calibration({"Chair": (270,)}, {"Vase": 0.01})
    index.save(live)
    renderer = PyrenderRenderer()
    mesh, _ = normalize_mesh(formats.load_mesh(sorted(models_dir.glob("Chair/*.off"))[0]))
    sketch = draw(renderer, mesh, Camera.from_direction([0.6, 0.3, 0.7]).rolled(90))  # turned on screen
    renderer.close()
    drawer = LocalDrawer(index)
    local = index.search(
        sketch,
        SearchOptions(k=5, pooling=RetrievalConfig().pooling, refinement=RetrievalConfig().refinement, drawer=drawer),
    )
    drawer.close()
    config = load_config(port=0, index_dir=live, model_dir=models_dir, render_address=render_address)
    with running(RetrievalService(config)) as address:
        stub = retrieval_pb2_grpc.RetrievalStub(channel_to(address))
        info = stub.GetIndexInfo(retrieval_pb2.GetIndexInfoRequest(), timeout=5)
        assert [(t.category, list(t.degrees)) for t in info.category_turns] == [("Chair", [270])]
        assert dict(info.category_offsets) == {"Vase": pytest.approx(0.01)}
        resp = stub.Search(retrieval_pb2.SearchRequest(sketch=_png(sketch), k=5), timeout=30)
    assert resp.hits[0].category == "Chair" and resp.hits[0].roll_deg == 90.0
    assert all(h.roll_deg == 0.0 for h in resp.hits if h.category != "Chair")
    assert [h.model_id for h in resp.hits] == [h.model_id for h in local]
    np.testing.assert_allclose([h.score for h in resp.hits], [h.score for h in local], atol=5e-3)


def test_status_codes(stub):
    ok = np.full((64, 64), 255, np.uint8)
    ok[10:50, 30:33] = 0
    cases = [
        (retrieval_pb2.SearchRequest(sketch=_png(ok), k=21), grpc.StatusCode.RESOURCE_EXHAUSTED, "k: 21"),
        (retrieval_pb2.SearchRequest(), grpc.StatusCode.INVALID_ARGUMENT, "sketch.data is empty"),
        (
            retrieval_pb2.SearchRequest(sketch=_png(np.full((64, 64), 255, np.uint8))),
            grpc.StatusCode.INVALID_ARGUMENT,
            "no strokes",
        ),
        (
            retrieval_pb2.SearchRequest(sketch=common_pb2.Image(data=b"GIF89a....")),
            grpc.StatusCode.INVALID_ARGUMENT,
            "sketch",
        ),
        (
            retrieval_pb2.SearchRequest(sketch=_png(ok), category="Spaceship"),
            grpc.StatusCode.INVALID_ARGUMENT,
            "Spaceship",
        ),
    ]
    for request, code, fragment in cases:
        with pytest.raises(grpc.RpcError) as e:
            stub.Search(request, timeout=10)
        assert_status(e, code, fragment)


def test_tampered_or_stale_index_is_refused(index_dir, tmp_path):
    tampered = tmp_path / "tampered"
    shutil.copytree(index_dir, tampered)
    vectors = next(p for p in tampered.iterdir() if p.name.startswith("vectors."))
    data = bytearray(vectors.read_bytes())
    data[-5] ^= 0xFF
    vectors.write_bytes(bytes(data))
    with pytest.raises(IndexIntegrityError, match="checksum"):
        RetrievalService(load_config(port=0, index_dir=tampered))
    stale = tmp_path / "stale"
    shutil.copytree(index_dir, stale)
    manifest = json.loads((stale / "manifest.json").read_text())
    manifest["format_version"] = 99
    (stale / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(IndexIntegrityError, match="format"):
        RetrievalService(load_config(port=0, index_dir=stale))


@pytest.mark.parametrize(
    ("built", "descriptor"),
    [("index_dir", INDEX_BUILD["descriptor"]), ("cnn_index_dir", CNN_INDEX_BUILD["descriptor"])],
)
def test_add_models_to_a_live_index(built, descriptor, request, psb_dir, tmp_path, channel_to):
    """New models are rendered by the render service and encoded by the index's descriptor, the
    default's network included; the grown index is persisted."""
    index_dir = request.getfixturevalue(built)
    live = tmp_path / "live"
    shutil.copytree(index_dir, live)
    store = tmp_path / "store"
    with running(RenderService(render_config(port=0))) as render_address:
        config = load_config(port=0, index_dir=live, model_dir=store, render_address=render_address)
        with running(RetrievalService(config)) as address:
            stub = retrieval_pb2_grpc.RetrievalStub(channel_to(address, ADMIN))  # AddModels needs admin
            teddy = sorted((psb_dir / "Teddy").glob("*.off"))[0]
            new = retrieval_pb2.NewModel(
                category="Teddy", name="bear", mesh=common_pb2.Mesh(data=teddy.read_bytes(), format="off")
            )
            resp = stub.AddModels(retrieval_pb2.AddModelsRequest(models=[new]), timeout=120)
            assert list(resp.model_ids) == ["Teddy/bear"] and resp.total_models == 21
            with pytest.raises(grpc.RpcError) as e:  # the same id twice: refused, nothing changed
                stub.AddModels(retrieval_pb2.AddModelsRequest(models=[new]), timeout=30)
            assert_status(e, grpc.StatusCode.INVALID_ARGUMENT, "Teddy/bear")
            renderer = PyrenderRenderer()
            mesh, _ = normalize_mesh(formats.load_mesh(teddy))
            sketch = draw(renderer, mesh, Camera.from_direction([0.3, 0.2, 0.9]))
            renderer.close()
            hits = stub.Search(retrieval_pb2.SearchRequest(sketch=_png(sketch), k=3), timeout=30).hits
            assert hits[0].model_id == "Teddy/bear"
    assert (store / "Teddy" / "bear.off").is_file()
    with running(RetrievalService(load_config(port=0, index_dir=live))) as address:  # persisted
        info = retrieval_pb2_grpc.RetrievalStub(channel_to(address)).GetIndexInfo(
            retrieval_pb2.GetIndexInfoRequest(), timeout=5
        )
        assert info.models == 21 and "Teddy" in info.categories and info.descriptor == descriptor
    grown, before = SketchIndex.load(live), SketchIndex.load(index_dir)
    for model_id in ("Teddy/bear", before.models[0].model_id):  # the new model's views, and the build's
        pos = [m.model_id for m in grown.models].index(model_id)
        rows = grown.views[grown.views["model"] == pos]
        hits = [
            Hit(model_id, model_id.split("/")[0], 0.0, v, tuple(map(float, r["direction"]))) for v, r in enumerate(rows)
        ]
        pngs = [grown.thumbnail(h) for h in hits]
        assert all(pngs) and formats.load_image(pngs[0]).shape[:2] == (128, 128)
        if model_id in {m.model_id for m in before.models}:
            assert pngs == [before.thumbnail(h) for h in hits]


def test_add_models_with_render_down_is_unavailable(index_dir, tmp_path, channel_to):
    live = tmp_path / "live"
    shutil.copytree(index_dir, live)
    config = load_config(
        port=0, index_dir=live, model_dir=tmp_path / "store", render_address="127.0.0.1:1", downstream_timeout_s=3.0
    )
    mesh = formats.export_mesh(trimesh.creation.box(), "off")
    with running(RetrievalService(config)) as address:
        stub = retrieval_pb2_grpc.RetrievalStub(channel_to(address, ADMIN))
        new = retrieval_pb2.NewModel(category="Box", name="b1", mesh=common_pb2.Mesh(data=mesh, format="off"))
        with pytest.raises(grpc.RpcError) as e:
            stub.AddModels(retrieval_pb2.AddModelsRequest(models=[new]), timeout=20)
        assert e.value.code() in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED)
        assert stub.GetIndexInfo(retrieval_pb2.GetIndexInfoRequest(), timeout=5).models == 20  # nothing lost
    assert not (tmp_path / "store" / "Box").exists()
