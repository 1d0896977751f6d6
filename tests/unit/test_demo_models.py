"""The demo's parametric model database: every model builds, is sane, deterministic and distinct;
write_database writes the model store's layout and caches; contact sheets tile and label."""
from __future__ import annotations

import json
import os

import cv2
import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from clients.cli import demo_models as dm
from services.core.formats import load_mesh
from services.core.model_store import ModelStore

VARIANTS = 6


def _all_models():
    return [(c, v) for c in dm.CATEGORIES for v in range(dm.variant_count(c))]


@pytest.fixture(scope="module")
def models():
    return {(c, v): dm.make_model(c, v) for c, v in _all_models()}


def _normalised_samples(mesh: trimesh.Trimesh, n: int = 1500) -> np.ndarray:
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=0)
    lo, hi = mesh.bounds
    pts = pts - (lo + hi) / 2
    return pts / np.linalg.norm(pts, axis=1).max()


def _chamfer(a: np.ndarray, b: np.ndarray) -> float:
    return float((cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean()) / 2)


def test_categories_and_presets():
    assert dm.CATEGORIES == ("Cup", "Chair", "Table", "Vase", "FourLeg")
    for c in dm.CATEGORIES:
        assert dm.variant_count(c) >= VARIANTS


def test_every_model_is_a_sane_closed_mesh(models):
    lo_faces, hi_faces = dm.FACE_RANGE
    for (c, v), m in models.items():
        where = f"{c}/{v}"
        assert isinstance(m, trimesh.Trimesh), where
        assert np.isfinite(m.vertices).all(), where
        assert lo_faces <= len(m.faces) <= hi_faces, (where, len(m.faces))
        assert m.area > 0 and (m.area_faces > 0).mean() > 0.99, where
        # Each part is closed with outward normals, so the union is too.
        assert m.is_watertight and m.is_winding_consistent and m.volume > 0, where
        lo, hi = m.bounds
        assert abs(lo[1]) < 1e-9, where  # resting on y = 0
        assert np.allclose([lo[0] + hi[0], lo[2] + hi[2]], 0.0, atol=1e-9), where  # centred on Y
        assert m.metadata["name"] == f"{c.lower()}_{v:02d}"


def test_orientation_conventions(models):
    for v in range(dm.variant_count("Chair")):
        m = models[("Chair", v)]
        top = m.vertices[m.vertices[:, 1] > 0.8 * m.bounds[1, 1]]
        assert top[:, 2].mean() < 0, f"Chair/{v}: the backrest should be at -Z (front is +Z)"
    for v in range(dm.variant_count("Cup")):
        vx = models[("Cup", v)].vertices
        rim = vx[vx[:, 1] > 0.99 * vx[:, 1].max()]
        axis = (rim[:, 0].max() + rim[:, 0].min()) / 2  # the revolved body's axis
        mid = vx[np.abs(vx[:, 1] / vx[:, 1].max() - 0.55) < 0.15]
        reach_px, reach_nx = mid[:, 0].max() - axis, axis - mid[:, 0].min()
        assert reach_px > reach_nx + 0.05, f"Cup/{v}: the handle should stick out at +X"
        assert np.isclose(mid[:, 2].max(), -mid[:, 2].min(), atol=1e-3), f"Cup/{v}"
    for v in range(dm.variant_count("FourLeg")):
        m = models[("FourLeg", v)]
        low = m.vertices[m.vertices[:, 1] < 0.05 * m.bounds[1, 1]]  # the feet on the ground
        assert np.unique(np.sign(low[:, 0])).size == 2 and np.unique(np.sign(low[:, 2])).size == 2


def test_deterministic():
    for c in dm.CATEGORIES:
        for v, seed in ((0, 0), (3, 0), (2, 7), (dm.variant_count(c) + 1, 0)):
            a, b = dm.make_model(c, v, seed=seed), dm.make_model(c, v, seed=seed)
            assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces), (c, v, seed)


def test_seed_and_extra_variants_jitter_a_preset():
    n = dm.variant_count("Chair")
    base = dm.make_model("Chair", 1)
    for other in (dm.make_model("Chair", 1, seed=1), dm.make_model("Chair", 1 + n)):
        assert not np.array_equal(base.bounds, other.bounds)
    assert dm.model_params("chair", 1) == dm.model_params("Chair", 1)  # case-insensitive


def test_variants_of_a_category_differ(models):
    for c in dm.CATEGORIES:
        samples = [_normalised_samples(models[(c, v)]) for v in range(VARIANTS)]
        for i in range(VARIANTS):
            for j in range(i + 1, VARIANTS):
                d = _chamfer(samples[i], samples[j])
                assert d > 0.02, f"{c}/{i} and {c}/{j} are too alike (chamfer {d:.4f})"


def test_bad_arguments():
    with pytest.raises(ValueError, match="unknown demo category"):
        dm.make_model("Sofa", 0)
    with pytest.raises(ValueError, match="variant"):
        dm.make_model("Cup", -1)
    with pytest.raises(ValueError, match="variants_per_category"):
        dm.write_database("unused", variants_per_category=0)
    with pytest.raises(ValueError, match="format"):
        dm.write_database("unused", fmt="xyz")


def _mtimes(paths):
    return [p.stat().st_mtime_ns for p in paths]


def test_write_database_layout_cache_and_rebuild(tmp_path):
    root = tmp_path / "db"
    paths = dm.write_database(root, variants_per_category=2)
    expected = [root / c / f"{c.lower()}_{v:02d}.off" for c in dm.CATEGORIES for v in range(2)]
    assert paths == expected and all(p.is_file() for p in paths)
    store = ModelStore(root)
    assert [e.id for e in store.list_models()] == sorted(
        (f"{c}/{c.lower()}_{v:02d}" for c in dm.CATEGORIES for v in range(2)),
        key=lambda s: (s.split("/")[0], s))
    loaded = load_mesh(paths[0])
    assert np.allclose(loaded.bounds, dm.make_model("Cup", 0).bounds, atol=1e-6)
    stamp = json.loads((root / dm.STAMP_NAME).read_text())
    assert stamp["generator"] == dm.generator_version() and len(stamp["files"]) == len(paths)

    # Cached: a second call writes nothing; a deleted file is written again.
    before = _mtimes(paths)
    assert dm.write_database(root, variants_per_category=2) == paths
    assert _mtimes(paths) == before
    paths[3].unlink()
    dm.write_database(root, variants_per_category=2)
    assert paths[3].is_file() and _mtimes(paths[:3]) == before[:3]

    # Fewer variants drop the generated extras, never a user's own files.
    mine = root / "Cup" / "my_mug.off"
    mine.write_bytes(paths[0].read_bytes())
    fewer = dm.write_database(root, variants_per_category=1)
    assert all(p.is_file() for p in fewer) and not (root / "Cup" / "cup_01.off").exists()
    assert mine.is_file()

    # A changed generator (another version in the stamp) rewrites every file.
    stamp = json.loads((root / dm.STAMP_NAME).read_text())
    stamp["generator"] = "0-old"
    (root / dm.STAMP_NAME).write_text(json.dumps(stamp))
    for p in fewer:
        os.utime(p, ns=(1, 1))
    dm.write_database(root, variants_per_category=1)
    assert all(t > 1 for t in _mtimes(fewer))
    assert json.loads((root / dm.STAMP_NAME).read_text())["generator"] == dm.generator_version()


def test_write_database_other_format(tmp_path):
    paths = dm.write_database(tmp_path, variants_per_category=1, fmt="ply", categories=("Vase",))
    assert paths == [tmp_path / "Vase" / "vase_00.ply"]
    assert len(load_mesh(paths[0]).faces) == len(dm.make_model("Vase", 0).faces)


def test_contact_sheet_from_image_tiles(tmp_path):
    gray = np.full((50, 80), 200, dtype=np.uint8)
    rgb = np.zeros((64, 64, 3), dtype=np.uint8)
    rgba = np.zeros((30, 30, 4), dtype=np.uint8)
    out = tmp_path / "sub" / "sheet.png"
    sheet = dm.make_contact_sheet([("gray", gray), ("rgb\nsecond line", rgb), ("rgba", rgba)], out,
                                  columns=2, tile_size=64)
    assert out.is_file()
    back = cv2.cvtColor(cv2.imread(str(out)), cv2.COLOR_BGR2RGB)
    assert back.shape == sheet.shape and np.array_equal(back, sheet)
    assert sheet.shape[1] > 2 * 64 and sheet.shape[0] > 2 * 64  # two columns, two rows
    assert (sheet < 100).any()  # the black tile and the label text
    with pytest.raises(ValueError, match="no items"):
        dm.make_contact_sheet([], None)
    with pytest.raises(TypeError, match="item 0"):
        dm.make_contact_sheet([("x", 3)], None)


def test_contact_sheet_renders_meshes(tmp_path):
    try:
        from services.render.pyrender_renderer import PyrenderRenderer, default_platform

        renderer = PyrenderRenderer(platform=default_platform())
    except Exception as exc:  # no GL on this machine
        pytest.skip(f"no offscreen renderer: {exc}")
    try:
        path = dm.write_database(tmp_path, variants_per_category=1, categories=("Cup",))[0]
        sheet = dm.make_contact_sheet([path, ("mug", dm.make_model("Cup", 1))], None, columns=2,
                                      tile_size=96, renderer=renderer)
        tile = sheet[4:100, 4:100]
        assert (tile < 128).mean() > 0.01 and (tile == 255).mean() > 0.3  # lines on white
        both = dm.render_tile(renderer, dm.make_model("Chair", 0), 64, style="both")
        assert both.shape == (64, 128, 3)
    finally:
        renderer.close()
