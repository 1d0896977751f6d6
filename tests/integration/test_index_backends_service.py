"""Every index backend behind the real retrieval service: an index grows by a new category through
AddModels and finds its models, and is calibrated for it, with no rebuild; and two replicas over one
Milvus server share the index (what one adds the other finds; one restarted serves the same)."""

from __future__ import annotations

import dataclasses
import time

import pytest

from bench.queries import quickdraw_queries
from cloudsketch.v1 import common_pb2, retrieval_pb2, retrieval_pb2_grpc
from services.core import formats
from services.core.camera import Camera
from services.core.geometry import normalize_mesh
from services.render.line_drawing import draw
from services.render.pyrender_renderer import PyrenderRenderer
from services.render.server import RenderService
from services.render.server import load_config as render_config
from services.retrieval.category_calibration import calibrate_saved, read_sketches
from services.retrieval.server import RetrievalService
from tests.conftest import QUICKDRAW
from tests.index_backends import BACKENDS, backend_config, copy_index
from tests.tokens import token_for

from .conftest import running

ADMIN = token_for("curator", "admin")
NEW_CATEGORY = "Teddy"  # not among the integration index's four
VISIBLE_WITHIN_S = 30.0  # how long the other replica is polled: a bound for a loaded machine, not a timing


@pytest.fixture(scope="module")
def render_address():
    with running(RenderService(render_config(port=0))) as address:
        yield address


@pytest.fixture(scope="module")
def teddies(psb_dir):
    """Three new meshes of the new category, and a drawing of each from a view the index does not hold."""
    paths = sorted((psb_dir / NEW_CATEGORY).glob("*.off"), key=lambda p: int(p.stem))[:3]
    renderer = PyrenderRenderer()
    try:
        drawings = [
            draw(renderer, normalize_mesh(formats.load_mesh(p))[0], Camera.from_direction([0.3, 0.2, 0.9]))
            for p in paths
        ]
    finally:
        renderer.close()
    return [(p.read_bytes(), d) for p, d in zip(paths, drawings, strict=True)]


def _new_model(name: str, mesh: bytes) -> retrieval_pb2.NewModel:
    return retrieval_pb2.NewModel(category=NEW_CATEGORY, name=name, mesh=common_pb2.Mesh(data=mesh, format="off"))


def _search(stub, drawing, k: int = 5):
    image = common_pb2.Image(data=formats.encode_png(drawing), format="png")
    return list(stub.Search(retrieval_pb2.SearchRequest(sketch=image, k=k), timeout=60).hits)


def _live_config(kind, tmp_path, request, index_dir, render_address, name="live"):
    """A copy of the built index in backend `kind`, served without view refinement (not what is tested)."""
    config = backend_config(kind, tmp_path, request, refine_top=0)
    live = copy_index(index_dir, tmp_path / name, config)
    return dataclasses.replace(config, index_dir=live, model_dir=tmp_path / "store", render_address=render_address)


@pytest.mark.parametrize("kind", sorted(BACKENDS))
def test_an_index_grows_by_a_category_and_is_calibrated_for_it_without_a_rebuild(
    kind, index_dir, teddies, render_address, tmp_path, request, channel_to
):
    config = _live_config(kind, tmp_path, request, index_dir, render_address)
    with running(RetrievalService(config)) as address:
        stub = retrieval_pb2_grpc.RetrievalStub(channel_to(address, ADMIN))
        models = [_new_model(f"bear{i}", mesh) for i, (mesh, _) in enumerate(teddies[:2])]
        resp = stub.AddModels(retrieval_pb2.AddModelsRequest(models=models), timeout=300)
        assert list(resp.model_ids) == ["Teddy/bear0", "Teddy/bear1"] and resp.total_models == 22
        for i, (_, drawing) in enumerate(teddies[:2]):
            assert _search(stub, drawing)[0].model_id == f"Teddy/bear{i}"
    if not QUICKDRAW.is_dir():
        pytest.skip(f"no doodles at {QUICKDRAW} to calibrate with")
    sketches = tmp_path / "sketches"
    for q in quickdraw_queries(QUICKDRAW, classes=[NEW_CATEGORY, "Chair", "Cup"]):
        folder = sketches / q.psb_class
        if len(list(folder.glob("*.png"))) < 4:  # a few sketches of each
            folder.mkdir(parents=True, exist_ok=True)
            (folder / f"{q.key_id}.png").write_bytes(formats.encode_png(q.image))
    result = calibrate_saved(config.index_dir, read_sketches(sketches), pooling=config.pooling)
    assert result.sketches == 12 and not result.ignored  # the new category's sketches count like the others'
    with running(RetrievalService(config)) as address:  # the calibrated index, as grown
        stub = retrieval_pb2_grpc.RetrievalStub(channel_to(address))
        info = stub.GetIndexInfo(retrieval_pb2.GetIndexInfoRequest(), timeout=10)
        assert info.models == 22 and NEW_CATEGORY in info.categories and info.backend == config.backend
        assert _search(stub, teddies[0][1])[0].model_id == "Teddy/bear0"


def _wait_found(stub, drawing, model_id: str) -> float:
    """Seconds until a search through stub finds model_id first (polled; fails past VISIBLE_WITHIN_S)."""
    start = time.monotonic()
    while time.monotonic() - start < VISIBLE_WITHIN_S:
        if _search(stub, drawing)[0].model_id == model_id:
            return time.monotonic() - start
        time.sleep(0.05)
    pytest.fail(f"{model_id} not found through the other replica within {VISIBLE_WITHIN_S} s")


def _ranked(stub, drawings) -> list[list[tuple[str, float]]]:
    return [[(h.model_id, round(h.score, 4)) for h in _search(stub, d, k=8)] for d in drawings]


def test_two_replicas_over_one_milvus_server_share_the_index(
    index_dir, teddies, render_address, tmp_path, request, channel_to, models_dir
):
    # Each replica opens its own copy of the index directory (as baked into its image): what one
    # adds reaches the other through Milvus alone.
    config_a = _live_config("milvus-server", tmp_path, request, index_dir, render_address, "a")
    config_b = dataclasses.replace(config_a, index_dir=tmp_path / "b")
    config_b.index_dir.mkdir()
    for f in config_a.index_dir.iterdir():
        (config_b.index_dir / f.name).write_bytes(f.read_bytes())
    renderer = PyrenderRenderer()
    try:
        chairs = sorted((models_dir / "Chair").glob("*.off"))[:1] + sorted((models_dir / "Cup").glob("*.off"))[:1]
        others = [
            draw(renderer, normalize_mesh(formats.load_mesh(p))[0], Camera.from_direction([0.5, 0.4, 0.8]))
            for p in chairs
        ]
    finally:
        renderer.close()
    (first_mesh, first_drawing), (second_mesh, second_drawing), (third_mesh, third_drawing) = teddies
    with running(RetrievalService(config_a)) as address_a:
        a = retrieval_pb2_grpc.RetrievalStub(channel_to(address_a, ADMIN))
        with running(RetrievalService(config_b)) as address_b:
            b = retrieval_pb2_grpc.RetrievalStub(channel_to(address_b, ADMIN))
            assert all(h.category != NEW_CATEGORY for h in _search(b, first_drawing))
            a.AddModels(retrieval_pb2.AddModelsRequest(models=[_new_model("bear0", first_mesh)]), timeout=300)
            _wait_found(b, first_drawing, "Teddy/bear0")
            info = b.GetIndexInfo(retrieval_pb2.GetIndexInfoRequest(), timeout=10)
            assert info.models == 21 and NEW_CATEGORY in info.categories
        # b is down; a grows on; b restarted from its own (older) directory serves what a serves.
        a.AddModels(retrieval_pb2.AddModelsRequest(models=[_new_model("bear1", second_mesh)]), timeout=300)
        with running(RetrievalService(config_b)) as address_b:
            b = retrieval_pb2_grpc.RetrievalStub(channel_to(address_b, ADMIN))
            drawings = [first_drawing, second_drawing, *others]
            assert _ranked(b, drawings) == _ranked(a, drawings)
            assert _search(b, second_drawing)[0].model_id == "Teddy/bear1"
            b.AddModels(retrieval_pb2.AddModelsRequest(models=[_new_model("bear2", third_mesh)]), timeout=300)
            _wait_found(a, third_drawing, "Teddy/bear2")  # and back: what the restarted one adds
            assert a.GetIndexInfo(retrieval_pb2.GetIndexInfoRequest(), timeout=10).models == 23
