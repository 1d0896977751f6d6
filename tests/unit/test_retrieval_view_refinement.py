"""View refinement: the top models re-scored at views rendered around their best view (real meshes,
real rendering, a small real index)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from services.core.camera import Camera
from services.core.formats import load_mesh
from services.core.geometry import normalize_mesh
from services.core.lru import Lru
from services.core.views import view_set
from services.render.line_drawing import draw
from services.retrieval.class_pooling import ClassPooling
from services.retrieval.index import SearchOptions, SketchIndex
from services.retrieval.view_drawers import LocalDrawer
from services.retrieval.view_refinement import DrawingUnavailable, ViewRefinement

VIEWS = "fibonacci-20"  # about 45 degrees apart: a sketch between views is far from every one
RING = ViewRefinement(top=4, ring=6, ring_deg=20.0)
OFF_VIEW = RING.directions_around(view_set(VIEWS)[10])[1]  # 20 degrees off a database view, on its ring


@pytest.fixture(scope="module")
def small_index(psb_dir, tmp_path_factory):
    """Two chairs and two cups, galif-bof on 20 views, built by the index build's code."""
    from services.retrieval.build import build_index

    root = tmp_path_factory.mktemp("models")
    for cls in ("Chair", "Cup"):
        (root / cls).mkdir()
        for path in sorted((psb_dir / cls).glob("*.off"), key=lambda p: int(p.stem))[:2]:
            shutil.copy(path, root / cls / path.name)
    out = tmp_path_factory.mktemp("index") / "idx"
    build_index(root, out, descriptor="galif-bof", view_set=VIEWS, vocab_size=64, workers=1, progress=False)
    return SketchIndex.load(out)


@pytest.fixture(scope="module")
def drawer(small_index):
    d = LocalDrawer(small_index)
    yield d
    d.close()


def _sketch(index, model_id, direction):
    mesh, _ = normalize_mesh(load_mesh(index.model(model_id).source))
    with_renderer = LocalDrawer(index)
    try:
        return with_renderer([(model_id, [index.view_camera(direction)])])[0][0] if direction is not None else mesh
    finally:
        with_renderer.close()


@pytest.mark.parametrize(
    "kw,message",
    [
        ({"top": -1}, "top"),
        ({"top": 51}, "top"),
        ({"ring": 0}, "ring"),
        ({"ring_deg": 0.0}, "ring_deg"),
        ({"ring_deg": 45.0}, "ring_deg"),
    ],
)
def test_bad_settings_are_refused(kw, message):
    with pytest.raises(ValueError, match=f"view refinement: {message}"):
        ViewRefinement(**kw)


@pytest.mark.parametrize("direction", [(0.3, 0.4, 0.87), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0), (1.0, 0.0, 0.0)])
def test_the_ring_is_ring_deg_around_the_view(direction):
    r = ViewRefinement(ring=6, ring_deg=6.0)
    d = np.asarray(direction) / np.linalg.norm(direction)
    ring = r.directions_around(direction)
    assert ring.shape == (6, 3)
    assert np.allclose(np.linalg.norm(ring, axis=1), 1.0)
    assert np.allclose(np.degrees(np.arccos(np.clip(ring @ d, -1, 1))), 6.0)
    spokes = ring - (ring @ d)[:, None] * d
    spokes /= np.linalg.norm(spokes, axis=1, keepdims=True)
    assert np.allclose(np.degrees(np.arccos(np.clip(np.sum(spokes * np.roll(spokes, 1, axis=0), axis=1), -1, 1))), 60)


def test_local_drawer_draws_as_the_index_build_did(small_index, drawer):
    """The drawer's view of a database direction is the database's drawing: same descriptor vector."""
    model = small_index.models[0]
    direction = view_set(VIEWS)[3]
    image = drawer([(model.model_id, [small_index.view_camera(direction)])])[0][0]
    hits = small_index.search(image, SearchOptions(k=1))
    assert hits[0].model_id == model.model_id and hits[0].view_index == 3
    assert hits[0].score == pytest.approx(1.0, abs=1e-3)  # float32 encoding: not bit-identical


def test_refinement_finds_the_sketchs_view_of_the_right_model(small_index, drawer):
    target = small_index.models[0].model_id
    sketch = _sketch(small_index, target, OFF_VIEW)
    plain = small_index.search(sketch, SearchOptions(k=4))
    refined = small_index.search(sketch, SearchOptions(k=4, refinement=RING, drawer=drawer))
    assert sorted(h.model_id for h in refined) == sorted(h.model_id for h in plain)
    assert refined[0].category == plain[0].category
    before, after = ({h.model_id: h for h in hits} for hits in (plain, refined))
    other = [h.model_id for h in plain if h.category != plain[0].category]
    assert other and all(after[m] == before[m] for m in other)  # only the first category is refined
    for model_id, hit in after.items():
        assert hit.score >= before[model_id].score - 1e-9  # a model's score never falls
    assert before[target].view_index == 10 and before[target].score < 0.97
    hit = refined[0]
    assert hit.model_id == target and hit.view_index == 10  # the database view it refined
    assert hit.score == pytest.approx(1.0, abs=1e-3)  # the ring passes through the sketch's own view
    assert np.allclose(hit.direction, OFF_VIEW, atol=1e-6) and hit.view_score == hit.score
    assert [h.score for h in refined] == sorted((h.score for h in refined), reverse=True)


def test_a_ring_drawn_once_is_not_drawn_again(small_index, drawer):
    drawn = []

    def counting(requests):
        drawn.extend(model_id for model_id, _ in requests)
        return drawer(requests)

    sketch = _sketch(small_index, small_index.models[3].model_id, OFF_VIEW)
    small_index.refined_views = Lru(64)  # a fresh cache: other tests' rings are not this one's
    first = small_index.search(sketch, SearchOptions(k=4, refinement=RING, drawer=counting))
    rings = len(drawn)
    assert rings and len(small_index.refined_views) == rings
    again = small_index.search(sketch, SearchOptions(k=4, refinement=RING, drawer=counting))
    assert again == first and len(drawn) == rings  # nothing drawn the second time
    wider = ViewRefinement(RING.top, RING.ring, RING.ring_deg + 3)  # other directions: drawn anew
    small_index.search(sketch, SearchOptions(k=4, refinement=wider, drawer=counting))
    assert len(drawn) == 2 * rings == len(small_index.refined_views)


def test_rings_are_described_as_the_drawer_yields_them(small_index, drawer):
    """A drawer that yields each model's drawings as they come (the retrieval service's, from the
    render service's answers) has each ring described before it is asked for the next model's."""
    described_before = []

    def one_at_a_time(requests):
        for request in requests:
            described_before.append(len(small_index.refined_views))
            yield drawer([request])[0]

    sketch = _sketch(small_index, small_index.models[3].model_id, OFF_VIEW)
    small_index.refined_views = Lru(64)
    lazy = small_index.search(sketch, SearchOptions(k=4, refinement=RING, drawer=one_at_a_time))
    assert len(described_before) >= 2 and described_before == list(range(len(described_before)))
    small_index.refined_views = Lru(64)
    assert small_index.search(sketch, SearchOptions(k=4, refinement=RING, drawer=drawer)) == lazy


def test_pooled_scores_move_by_the_models_share(small_index, drawer):
    sketch = _sketch(small_index, small_index.models[1].model_id, OFF_VIEW)
    pooling = ClassPooling(0.5, 1)
    plain = {h.model_id: h for h in small_index.search(sketch, SearchOptions(k=4, pooling=pooling))}
    refined = small_index.search(sketch, SearchOptions(k=4, pooling=pooling, refinement=RING, drawer=drawer))
    for h in refined:
        gain = h.view_score - plain[h.model_id].view_score
        assert gain >= 0 and h.score == pytest.approx(plain[h.model_id].score + 0.5 * gain, abs=1e-6)


def test_fewer_hits_than_top_and_the_rest_untouched(small_index, drawer):
    sketch = _sketch(small_index, small_index.models[2].model_id, OFF_VIEW)
    one = small_index.search(sketch, SearchOptions(k=1, refinement=RING, drawer=drawer))
    four = small_index.search(sketch, SearchOptions(k=4, refinement=RING, drawer=drawer))
    assert len(one) == 1 and one[0] == four[0]  # refined among the top 4, then cut to k
    partial = small_index.search(sketch, SearchOptions(k=4, refinement=ViewRefinement(1, 6, 20.0), drawer=drawer))
    plain = small_index.search(sketch, SearchOptions(k=4))
    assert partial[1:] == [h for h in plain if h.model_id != partial[0].model_id][:3]


def test_off_or_no_drawer_is_the_plain_search(small_index, drawer):
    sketch = _sketch(small_index, small_index.models[0].model_id, OFF_VIEW)
    plain = small_index.search(sketch, SearchOptions(k=4))
    assert small_index.search(sketch, SearchOptions(k=4, refinement=ViewRefinement(top=0), drawer=drawer)) == plain
    assert small_index.search(sketch, SearchOptions(k=4, refinement=ViewRefinement())) == plain


def test_a_missing_mesh_leaves_the_search_unrefined(small_index, tmp_path, caplog):
    sketch = _sketch(small_index, small_index.models[0].model_id, OFF_VIEW)
    plain = small_index.search(sketch, SearchOptions(k=4))
    moved = SketchIndex.create(
        small_index.descriptor,
        type(small_index.backend)(small_index.descriptor.dim),
        small_index.view_set,
        small_index.camera_params,
    )
    vectors = small_index.backend._index.reconstruct_n(0, small_index.backend.ntotal)
    views = small_index.views
    for pos, m in enumerate(small_index.models):
        rows = views["model"] == pos
        moved.add_encoded(
            m.model_id, m.category, str(tmp_path / "gone.off"), vectors[rows], views["direction"][rows], m.faces
        )
    gone = LocalDrawer(moved)
    with pytest.raises(DrawingUnavailable, match="gone.off"):
        gone([(moved.models[0].model_id, [Camera()])])
    with caplog.at_level("WARNING", logger="cloudsketch.retrieval"):
        hits = moved.search(sketch, SearchOptions(k=4, refinement=ViewRefinement(), drawer=gone))
    assert [(h.model_id, round(h.score, 5)) for h in hits] == [(h.model_id, round(h.score, 5)) for h in plain]
    assert "view refinement skipped" in caplog.text
    gone.close()


def test_the_drawn_sketch_is_a_real_line_drawing(small_index, renderer):
    """_sketch draws through the same line drawing code as the database (a sanity check of the test)."""
    mesh = _sketch(small_index, small_index.models[0].model_id, None)
    img = draw(renderer, mesh, Camera.from_direction(OFF_VIEW))
    assert img.dtype == np.uint8 and (img < 128).sum() > 200


def test_an_empty_drawn_view_scores_nothing(small_index):
    """A drawn view with no strokes (the model out of frame) gets NaN (so no cosine); the others their vectors."""
    from services.retrieval.view_refinement import _described

    image = _sketch(small_index, small_index.models[0].model_id, OFF_VIEW)
    q = small_index.descriptor.compute(image)
    out = _described(small_index.descriptor, [image, np.full_like(image, 255)])
    assert float(out[0] @ q) == pytest.approx(1.0, abs=1e-5) and np.isnan(out[1]).all()


def test_calibration_sheet_draws_doodles_and_their_matched_views(small_index, tmp_path):
    import cv2

    from bench.calibration_sheet import TILE
    from bench.calibration_sheet import main as sheet_main
    from bench.queries import DEFAULT_QUICKDRAW

    if not DEFAULT_QUICKDRAW.is_dir():
        pytest.skip("quickdraw_dev is not on this machine")
    small_index.set_category_calibration({"Chair": (90,)})
    try:
        small_index.save(tmp_path / "idx")
    finally:
        small_index.set_category_calibration({})
    out = tmp_path / "sheet.png"
    assert (
        sheet_main(["--index", str(tmp_path / "idx"), "--classes", "Chair,Cup", "--per-class", "2", "--out", str(out)])
        == 0
    )
    image = cv2.imread(str(out))
    assert image.shape[:2] == (2 * (TILE + 4), 6 * (TILE + 4)) and (image < 100).any()


def test_index_build_calibrates_with_sketches(small_index, psb_dir, tmp_path, capsys):
    """`cloudsketch index build --sketches DIR` builds, then calibrates the new index with the sketches
    (here chairs drawn turned on screen, cups upright) and says what it chose."""
    import json

    import cv2

    from clients.cli.main import main as cli_main

    models = tmp_path / "models"
    for cls in ("Chair", "Cup"):
        (models / cls).mkdir(parents=True)
        (tmp_path / "sketches" / cls).mkdir(parents=True)
        for path in sorted((psb_dir / cls).glob("*.off"), key=lambda p: int(p.stem))[:2]:
            shutil.copy(path, models / cls / path.name)
    drawer = LocalDrawer(small_index)
    try:
        for model in small_index.models:
            roll = 90.0 if model.category == "Chair" else 0.0
            cameras = [
                small_index.view_camera(np.array(d), roll)
                for d in ((0.3, 0.4, 0.87), (-0.5, 0.3, 0.81), (0.9, 0.2, 0.39))
            ]
            for i, image in enumerate(drawer([(model.model_id, cameras)])[0]):
                cv2.imwrite(
                    str(tmp_path / "sketches" / model.category / f"{model.model_id.split('/')[1]}_{i}.png"), image
                )
    finally:
        drawer.close()
    out = tmp_path / "idx"
    assert (
        cli_main(
            [
                "index",
                "build",
                "--models",
                str(models),
                "--out",
                str(out),
                "--descriptor",
                "galif-bof",
                "--view-set",
                VIEWS,
                "--vocab-size",
                "64",
                "--workers",
                "1",
                "--quiet",
                "--sketches",
                str(tmp_path / "sketches"),
            ]
        )
        == 0
    )
    said = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert said["written"] and said["sketches"] == 12 and said["right_after"] >= said["right_before"]
    built = SketchIndex.load(out)
    assert built.category_turns == {c: tuple(d) for c, d in said["turns"].items()}
    assert built.category_offsets == said["offsets"]


def test_views_drawn_later_use_the_renderer_the_index_was_drawn_with(small_index, monkeypatch):
    from services.render.server import load_config

    built_with = load_config().renderer
    assert small_index.camera_params["renderer"] == built_with
    other = "raycast" if built_with != "raycast" else "pyrender"
    monkeypatch.setenv("CLOUDSKETCH_RENDER_RENDERER", other)  # the render service now draws otherwise
    drawer = LocalDrawer(small_index)
    try:
        drawer([(small_index.models[0].model_id, [small_index.view_camera((0.0, 0.0, 1.0))])])
        assert drawer._renderer.name == built_with
    finally:
        drawer.close()
