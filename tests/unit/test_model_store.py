"""The model store: catalogue of the real PSB meshes, normalised cached loads, safe add()."""

from __future__ import annotations

import threading

import grpc
import numpy as np
import pytest
import trimesh

from services.core.errors import status_for
from services.core.formats import export_mesh
from services.core.limits import InvalidInput, LimitExceeded, Limits
from services.core.model_store import ModelEntry, ModelExists, ModelNotFound, ModelStore
from tests.conftest import PSB  # one place knows where the shared data lives

BAD_IDS = [
    "../etc/passwd",
    "Chair/../../x",
    "Chair/..",
    "../Chair",
    "Chair",
    "",
    "/Chair/101",
    "Chair/101/x",
    "Chair\\101",
    "Ch air/101",
    "Chair/.hidden",
    "Chair/",
    "Chair/a\x00b",
]


@pytest.fixture(scope="module")
def psb() -> ModelStore:
    if not PSB.is_dir():
        pytest.skip(f"real meshes not found at {PSB}")
    return ModelStore(PSB)


@pytest.fixture
def store(tmp_path) -> ModelStore:
    return ModelStore(tmp_path / "models")


def box_bytes(fmt: str = "off", extents=(2.0, 4.0, 6.0), at=(10.0, 0.0, 0.0)) -> bytes:
    return export_mesh(trimesh.creation.box(extents=extents).apply_translation(at), fmt)


# --- the real database -----------------------------------------------------------------------
def test_psb_catalogue(psb):
    models = psb.list_models()
    assert len(models) == 300
    assert len(psb.categories()) == 15 and "Chair" in psb.categories()
    ids = [m.id for m in models]
    assert len(set(ids)) == 300 and "Chair/101" in ids
    assert all(m.format == "off" and m.path.is_file() for m in models)
    assert models == psb.list_models()  # a stable order: the index maps positions to ids
    chairs = [m.name for m in models if m.category == "Chair"]
    assert chairs == sorted(chairs, key=int)  # numeric, not lexicographic


def test_psb_get(psb):
    entry = psb.get("Chair/101")
    assert entry == ModelEntry("Chair/101", "Chair", PSB / "Chair" / "101.off", "off")
    assert entry.name == "101"


def test_psb_load_normalised(psb):
    mesh, norm = psb.load("Chair/101")
    assert len(mesh.faces) > 1000
    assert np.linalg.norm(mesh.vertices, axis=1).max() == pytest.approx(1.0)
    np.testing.assert_allclose(mesh.bounds.mean(axis=0), 0.0, atol=1e-9)  # box-centred
    raw = psb.load_raw("Chair/101")
    np.testing.assert_allclose(norm.invert(mesh.vertices), raw.vertices, atol=1e-9)


def test_unknown_id_is_model_not_found(psb):
    with pytest.raises(ModelNotFound) as info:
        psb.get("Chair/999999")
    assert isinstance(info.value, KeyError) and info.value.model_id == "Chair/999999"
    assert str(info.value) == "no model 'Chair/999999' in the model store"
    assert info.value.args[0] == str(info.value)  # what the gRPC error mapping shows
    with pytest.raises(ModelNotFound):
        psb.load("Spaceship/1")
    assert "Chair/101" in psb and "Chair/999999" not in psb and "../x" not in psb


@pytest.mark.parametrize("bad", BAD_IDS)
def test_get_rejects_malformed_ids(psb, bad):
    with pytest.raises(InvalidInput, match="model_id"):
        psb.get(bad)


# --- loading and the cache -------------------------------------------------------------------
def test_load_is_cached_and_returns_copies(store):
    store.add("Box", "b1", box_bytes(), "off")
    first, norm = store.load("Box/b1")
    first.vertices += 100  # a caller's edit must not reach the cache
    second, norm2 = store.load("Box/b1")
    assert norm2 == norm and np.linalg.norm(second.vertices, axis=1).max() == pytest.approx(1.0)
    assert norm.center == pytest.approx((10.0, 0.0, 0.0)) and norm.scale == pytest.approx(np.sqrt(14))
    assert list(store._cache) == ["Box/b1"]


def test_load_without_copy_shares_the_cached_mesh_until_the_file_changes(store):
    """copy=False (render and align, which only read): the same object each time, whether parsed by
    this call or cached, and never one a copying caller edits; a changed file gives a new one."""
    entry = store.add("Box", "s", box_bytes(), "off")
    shared, _ = store.load("Box/s", copy=False)
    assert store.load("Box/s", copy=False)[0] is shared
    edited, _ = store.load("Box/s")
    edited.vertices += 100
    assert edited is not shared and np.linalg.norm(shared.vertices, axis=1).max() == pytest.approx(1.0)
    entry.path.write_bytes(box_bytes(extents=(2, 2, 2)))
    assert store.load("Box/s", copy=False)[0] is not shared


def test_cache_is_bounded_lru(tmp_path):
    store = ModelStore(tmp_path, cache_size=2)
    for name in "abc":
        store.add("Box", name, box_bytes(), "off")
    for model_id in ("Box/a", "Box/b", "Box/a", "Box/c"):
        store.load(model_id)
    assert list(store._cache) == ["Box/a", "Box/c"]  # b was least recently used


def test_changed_file_is_reloaded(store):
    entry = store.add("Box", "b", box_bytes(extents=(1, 1, 1)), "off")
    assert store.load("Box/b")[1].scale == pytest.approx(np.sqrt(3) / 2)
    entry.path.write_bytes(box_bytes(extents=(2, 2, 2)))
    assert store.load("Box/b")[1].scale == pytest.approx(np.sqrt(3))


def test_concurrent_loads_agree(store):
    for i in range(4):
        store.add("Box", f"b{i}", box_bytes(extents=(1 + i, 1, 1)), "off")
    results, errors = [], []

    def work(i):
        try:
            results.append((i % 4, store.load(f"Box/b{i % 4}")[1].scale))
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(32)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(results) == 32
    assert len({(i, round(s, 9)) for i, s in results}) == 4


def test_faces_limit_applies_to_store(tmp_path):
    ModelStore(tmp_path).add("Box", "b", box_bytes(), "off")
    with pytest.raises(LimitExceeded):
        ModelStore(tmp_path, limits=Limits(max_mesh_faces=4)).load("Box/b")


# --- adding ----------------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", ["off", "obj", "ply", "stl", "glb"])
def test_add_then_list_and_load(store, fmt):
    entry = store.add("Box", "box-1.v2", box_bytes(fmt), fmt.upper())
    assert entry == ModelEntry("Box/box-1.v2", "Box", store.root / "Box" / f"box-1.v2.{fmt}", fmt)
    assert store.list_models() == [entry] and store.categories() == ["Box"]
    assert len(store.load("Box/box-1.v2")[0].faces) == 12
    assert sorted(p.name for p in (store.root / "Box").iterdir()) == [f"box-1.v2.{fmt}"]  # no temp file
    assert (entry.path.stat().st_mode & 0o777) == 0o644


def test_add_existing_needs_overwrite(store):
    store.add("Box", "b", box_bytes(extents=(1, 1, 1)), "off")
    store.load("Box/b")
    with pytest.raises(ModelExists, match="model_id: 'Box/b' already exists") as info:
        store.add("Box", "b", box_bytes("obj"), "obj")
    assert status_for(info.value)[0] == grpc.StatusCode.ALREADY_EXISTS
    entry = store.add("Box", "b", box_bytes(extents=(2, 2, 2), fmt="obj"), "obj", overwrite=True)
    assert [e.path.name for e in store.list_models()] == ["b.obj"] and entry.format == "obj"
    assert store.load("Box/b")[1].scale == pytest.approx(np.sqrt(3))


@pytest.mark.parametrize(
    "category, name",
    [
        ("..", "x"),
        ("Box", ".."),
        ("Box", "../x"),
        ("Box", "a/b"),
        ("", "x"),
        ("Box", ""),
        ("Box", ".hidden"),
        ("Box", "a b"),
        ("Bo\\x", "y"),
        ("Box", "x" * 200),
        ("Box", "caf\u00e9"),
    ],
)
def test_add_rejects_bad_names(store, category, name):
    with pytest.raises(InvalidInput, match="not a valid name"):
        store.add(category, name, box_bytes(), "off")
    assert not store.root.exists()


def test_add_rejects_bad_mesh_and_format(store):
    with pytest.raises(InvalidInput, match="Box/b: not a valid OFF file"):
        store.add("Box", "b", b"OFF\n3 1 0\n0 0\n", "off")
    with pytest.raises(InvalidInput, match="unknown mesh format '3ds'"):
        store.add("Box", "b", box_bytes(), "3ds")
    assert store.list_models() == []


# --- the directory layout --------------------------------------------------------------------
def test_listing_skips_what_is_not_a_model(tmp_path):
    root = tmp_path / "models"
    (root / "Box").mkdir(parents=True)
    (root / "Box" / "a.off").write_bytes(box_bytes())
    (root / "Box" / "a.obj").write_bytes(box_bytes("obj"))  # same id: the off wins
    (root / "Box" / "B.OFF").write_bytes(box_bytes())
    (root / "Box" / "notes.txt").write_text("hi")
    (root / "Box" / ".a.off.123.tmp").write_bytes(b"half")
    (root / "Box" / "bad name.off").write_bytes(box_bytes())
    (root / "Bad Category").mkdir()
    (root / "Bad Category" / "c.off").write_bytes(box_bytes())
    (root / "stray.off").write_bytes(box_bytes())
    store = ModelStore(root)
    assert [(e.id, e.format) for e in store.list_models()] == [("Box/B", "off"), ("Box/a", "off")]
    assert store.get("Box/a").format == "off"
    assert store.get("Box/B").path.name == "B.OFF"
    assert len(store.load("Box/B")[0].faces) == 12


def test_missing_root_is_empty(tmp_path):
    store = ModelStore(tmp_path / "nowhere")
    assert store.list_models() == [] and store.categories() == [] and len(store) == 0
    with pytest.raises(ModelNotFound) as info:
        store.get("Box/a")
    assert status_for(info.value) == (grpc.StatusCode.NOT_FOUND, "no model 'Box/a' in the model store")
