"""The index build's thumbnails of its database views: made from the build's own renders, kept
through save and load, and given only for hits at those views (real meshes, real rendering)."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest

from services.core import formats, plugins, thumbnails
from services.core.formats import load_mesh
from services.core.geometry import normalize_mesh
from services.render.line_drawing import line_drawing
from services.render.renderer import Renderer
from services.retrieval.index import SketchIndex
from services.retrieval.persistence import IndexIntegrityError
from services.retrieval.records import Hit
from services.retrieval.thumbnail_store import DATA, OFFSETS, ThumbnailStore

VIEWS = "fibonacci-12"


@pytest.fixture(scope="module")
def built(psb_dir, tmp_path_factory):
    """A chair and a cup, galif-bof on 12 views, built by the index build's code -> its directory."""
    from services.retrieval.build import build_index

    root = tmp_path_factory.mktemp("models")
    for cls in ("Chair", "Cup"):
        (root / cls).mkdir()
        path = min((psb_dir / cls).glob("*.off"), key=lambda p: int(p.stem))
        shutil.copy(path, root / cls / path.name)
    out = tmp_path_factory.mktemp("index") / "idx"
    build_index(root, out, descriptor="galif-bof", view_set=VIEWS, vocab_size=32, workers=1, progress=False)
    return out


def _hit(index: SketchIndex, model_id: str, view: int, **changes) -> Hit:
    row = index.views[index.views["model"] == [m.model_id for m in index.models].index(model_id)][view]
    hit = Hit(model_id, model_id.split("/")[0], 0.5, view, tuple(float(x) for x in row["direction"]))
    return dataclasses.replace(hit, **changes)


def _renderer_of(index: SketchIndex) -> Renderer:
    """The renderer the index was drawn with, as a session's render service would draw."""
    return plugins.load_class(plugins.RENDERERS, index.camera_params["renderer"], Renderer)()


def test_every_database_view_has_the_thumbnail_a_render_of_its_camera_gives(built):
    index = SketchIndex.load(built)
    assert (built / DATA).is_file() and (built / OFFSETS).is_file()
    renderer = _renderer_of(index)
    try:
        for model in index.models:
            mesh, _ = normalize_mesh(load_mesh(model.source))
            for view in (0, 7):
                hit = _hit(index, model.model_id, view)
                stored = formats.load_image(index.thumbnail(hit))
                assert stored.shape == (thumbnails.SIDE, thumbnails.SIDE)
                camera = index.view_camera(hit.direction)  # what the session would render: the hit's camera
                result = renderer.render(mesh, camera)
                fresh = thumbnails.framed(result.color, line_drawing(result, "contours+creases"), thumbnails.SIDE)
                assert np.abs(stored.astype(int) - fresh.astype(int)).mean() < 1.0
                assert (stored < 200).mean() > 0.1  # the model, not an empty frame
    finally:
        renderer.close()


def test_no_thumbnail_for_a_view_the_build_did_not_draw(built):
    index = SketchIndex.load(built)
    model = index.models[0].model_id
    assert index.thumbnail(_hit(index, model, 3)) is not None
    assert index.thumbnail(_hit(index, model, 3, direction=(0.0, 0.0, 1.0))) is None  # refined to another view
    assert index.thumbnail(_hit(index, model, 3, roll_deg=30.0)) is None  # turned by other than quarter turns
    assert index.thumbnail(_hit(index, model, 3, view_index=99)) is None  # no such view
    assert index.thumbnail(dataclasses.replace(_hit(index, model, 3), model_id="Cup/none")) is None


def test_a_hit_turned_by_quarter_turns_gets_the_view_s_thumbnail_turned_as_its_camera_turns_it(built):
    """The model where the turned camera sees it (its lights turn with the camera, so the shading is
    not the same: the model's outline is compared)."""
    index = SketchIndex.load(built)
    model = index.models[1]
    mesh, _ = normalize_mesh(load_mesh(model.source))
    renderer = _renderer_of(index)
    try:
        for roll in (90.0, 180.0, 270.0, -90.0):
            hit = _hit(index, model.model_id, 4, roll_deg=roll)
            stored = formats.load_image(index.thumbnail(hit))
            result = renderer.render(mesh, index.view_camera(hit.direction, roll))  # the hit's camera
            fresh = thumbnails.framed(result.color, line_drawing(result, "contours+creases"), thumbnails.SIDE)
            mine, theirs = stored < 250, fresh < 250
            assert (mine & theirs).sum() / (mine | theirs).sum() > 0.95, roll
    finally:
        renderer.close()


def test_thumbnails_survive_adding_a_model_and_saving_again(built, psb_dir, tmp_path):
    index = SketchIndex.load(built)
    before = {m.model_id: index.thumbnail(_hit(index, m.model_id, 5)) for m in index.models}
    path = min((psb_dir / "Vase").glob("*.off"), key=lambda p: int(p.stem))
    vectors = np.eye(len(index.views[index.views["model"] == 0]), index.backend.dim, dtype=np.float32)
    directions = index.views[index.views["model"] == 0]["direction"]
    index.add_encoded("Vase/added", "Vase", str(path), vectors, directions)  # with none (as another replica adds)
    index.save(tmp_path / "again")
    again = SketchIndex.load(tmp_path / "again")
    assert {m: again.thumbnail(_hit(again, m, 5)) for m in before} == before
    assert again.thumbnail(_hit(again, "Vase/added", 5)) is None


def test_an_index_without_thumbnails_loads_and_has_none(built, tmp_path):
    """An index saved before the build made thumbnails (no thumbnail files) loads as it did."""
    index = SketchIndex.load(built)
    index._thumbnails = ThumbnailStore()
    index._thumbnails.extend(index.view_count)
    index.save(tmp_path / "plain")
    assert not (tmp_path / "plain" / DATA).exists()
    plain = SketchIndex.load(tmp_path / "plain")
    assert plain.thumbnail(_hit(plain, plain.models[0].model_id, 0)) is None


def test_thumbnail_files_that_do_not_fit_the_index_are_refused(built, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(built, copy)
    offsets = np.load(copy / OFFSETS)
    store = ThumbnailStore.load(copy, len(offsets) - 1)
    assert store.stored == len(offsets) - 1
    with pytest.raises(ValueError, match="offsets do not fit"):
        ThumbnailStore.load(copy, len(offsets) - 2)  # more thumbnail rows than the index has views
    (copy / DATA).write_bytes((copy / DATA).read_bytes()[:-10])  # truncated
    with pytest.raises(ValueError, match="offsets do not fit"):
        ThumbnailStore.load(copy, len(offsets) - 1)
    with pytest.raises(IndexIntegrityError):  # and the index, whose manifest has their checksums
        SketchIndex.load(copy)


def test_a_store_keeps_rows_with_and_without_thumbnails(tmp_path):
    store = ThumbnailStore()
    store.extend(2, [b"png-a", b"png-bb"])
    store.extend(3)
    store.extend(1, [b"png-c"])
    assert len(store) == 6 and store.stored == 3
    assert [store.get(r) for r in range(7)] == [b"png-a", b"png-bb", None, None, None, b"png-c", None]
    with pytest.raises(ValueError, match="2 for 3 views"):
        store.extend(3, [b"x", b"y"])
    store.save(tmp_path)
    loaded = ThumbnailStore.load(tmp_path, 8)  # the index gained two views since
    assert [loaded.get(r) for r in range(8)] == [b"png-a", b"png-bb", None, None, None, b"png-c", None, None]


def test_a_model_cut_by_the_frame_is_framed_with_white_where_the_square_leaves_the_render():
    """The square around the model is taken from the render where it lies inside it, white beyond."""
    shaded = np.full((64, 64, 3), 255, np.uint8)
    shaded[10:30, 0:12] = 120  # a model cut by the left edge: 12 px wide, 20 tall
    shaded[12:28, 0:8] = 200
    lines = np.full((64, 64), 255, np.uint8)
    lines[10:30, 11] = 0
    thumb = thumbnails.framed(shaded, lines, 44)  # the square: 22 px from row 9, column -5; drawn at 2x
    assert thumb.shape == (44, 44)
    assert (thumb[:, :10] == 255).all()  # left of the render's edge
    assert (thumb[3, 12:20] == thumbnails.DARKEST).all()  # the model's darker part, stretched to the range
    assert (thumb[20, 12:24] == thumbnails.LIGHTEST).all()  # its lighter part
    assert (thumb[10:30, 32:34] == thumbnails.LINE_GRAY).all()  # the line drawn over it
    blank = thumbnails.framed(np.full((64, 64, 3), 255, np.uint8), np.full((64, 64), 255, np.uint8), 44)
    assert (blank == 255).all()
