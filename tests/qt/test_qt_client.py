"""The desktop client driven like a person would, against the real services (offscreen Qt).

The loop test imports a sparse scan of a database model, orbits with the mouse, traces the
model's outline with simulated strokes, and runs retrieve, choose (ICP), extract contours,
erase, retrieve again, revert and export, checking the widgets and the session after each step
and saving screenshots to out/screenshots/qt_*.png (the README's are made from a real X window by
scripts/qt_screenshots.py).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import QPoint, QPointF, Qt
from PySide6.QtGui import QImage, QPainter, QWheelEvent
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QApplication, QFileDialog

from clients.qt_client import camera_control
from clients.qt_client.camera_control import OrbitCamera
from clients.qt_client.sketch_layer import SketchLayer, Stroke, erase

from .conftest import SESSION_MAX_POINTS, TOKEN, close_window, open_window

ROOT = Path(__file__).resolve().parents[2]
# The run saves its (offscreen) screenshots to look at; the README's come from a real X window
# (scripts/qt_screenshots.py).
SHOTS = ROOT / "out/screenshots"
TARGET = "Chair/chair_01"
CALL_MS = 240_000  # generous: two shared cores, real rendering and ICP


# --- helpers -------------------------------------------------------------------------------------
def drag(widget, points, button=Qt.MouseButton.LeftButton, modifier=Qt.KeyboardModifier.NoModifier):
    pts = [QPoint(round(x), round(y)) for x, y in points]
    QTest.mousePress(widget, button, modifier, pts[0])
    for p in pts[1:]:
        QTest.mouseMove(widget, p)
    QTest.mouseRelease(widget, button, modifier, pts[-1])


def wait_idle(qtbot, window, timeout: int = CALL_MS) -> None:
    qtbot.waitUntil(lambda: not window.runner.busy, timeout=timeout)
    assert not window.banner.isVisible(), window.banner.label.text()


def shot(widget, name: str) -> None:
    SHOTS.mkdir(parents=True, exist_ok=True)
    QApplication.processEvents()
    assert widget.grab().save(str(SHOTS / f"qt_{name}.png"))


def user_view(scan, cloud_norm):
    """The demo's 3/4 view from above in the cloud's frame, and the true model's pose there."""
    from simulation.user import user_camera

    camera, pose = user_camera(scan, cloud_norm)
    d = camera.direction
    return float(np.degrees(np.arctan2(d[0], d[2]))), float(np.degrees(np.arcsin(d[1]))), pose


def traced_outline(stack, model_id: str, pose, camera) -> list[np.ndarray]:
    """What a person would draw: the true model's contours at the canvas camera, in short strokes."""
    from simulation.tracing import traced_strokes

    return traced_strokes(stack.addresses["render"], model_id, pose, camera)


def total_points(strokes) -> int:
    return sum(len(s.points) for s in strokes)


# --- the loop ------------------------------------------------------------------------------------
def test_the_modelling_loop_through_the_window(qtbot, window, stack, database, tmp_path, monkeypatch):
    from clients.session_client import SessionClient
    from services.core import formats
    from services.core.geometry import Normalization
    from services.core.model_store import ModelStore
    from simulation.scans import make_scan

    mesh, _ = ModelStore(database[0]).load(TARGET)
    scan = make_scan(mesh, n_points=2000, noise=0.01, cap_fraction=0.2, seed=3)
    cloud_file = tmp_path / "scan.ply"
    cloud_file.write_bytes(formats.export_point_cloud(scan.points, "ply"))
    canvas, w = window.canvas, window.workflow
    client = SessionClient(stack.addresses["session"], TOKEN)

    # 1. Import: the cloud is on the canvas and the session holds it.
    assert window.import_cloud(str(cloud_file))
    assert window.progress.isVisible() and window.cancel_button.isVisible()  # busy indicator while it runs
    wait_idle(qtbot, window)
    assert not window.progress.isVisible()
    info = client.info(w.session_id)
    assert info.cloud_points == 2000 and len(canvas.cloud) == 2000
    assert np.abs(canvas.cloud).max() <= 1.0 + 1e-6  # normalised like the services' world space
    assert window.settings.last_folder == str(tmp_path)

    # 2. Orbit with a left drag (view mode) to a view that shows the structure.
    az, el, true_pose = user_view(scan, Normalization.of(scan.points))
    label = window.camera_label.text()
    dx, dy = -az / camera_control.DEG_PER_PX, el / camera_control.DEG_PER_PX
    c = QPointF(canvas.width() / 2, canvas.height() / 2)
    drag(canvas, [(c.x() + dx * t / 20, c.y() + dy * t / 20) for t in range(21)])
    assert window.camera_label.text() != label and "azimuth" in window.camera_label.text()
    assert abs(canvas.orbit.azimuth - az) < 0.5 and abs(canvas.orbit.elevation - el) < 0.5

    # 3. Sketch: the brush, strokes along the model's outline, then undo and redo.
    window.act_brush.trigger()
    strokes = traced_outline(stack, TARGET, true_pose, canvas.camera())
    for poly in strokes:
        drag(canvas, poly)
    n = len(strokes)
    assert len(window.sketch.strokes) == n >= 3
    assert window.sketch.view.orbit.same_view(canvas.orbit)
    assert window.sketch.view.width == canvas.width()
    shot(window, "sketch")
    window.act_undo.trigger()
    window.act_undo.trigger()
    assert len(window.sketch.strokes) == n - 2
    window.act_redo.trigger()
    window.act_redo.trigger()
    assert len(window.sketch.strokes) == n and window.sketch.undo_stack.count() == n

    # 4. Retrieve: the hit strip fills, the session has its first iteration.
    assert window.act_retrieve.isEnabled()
    window.act_retrieve.trigger()
    qtbot.waitUntil(lambda: window.hit_strip.count() > 0, timeout=CALL_MS)
    wait_idle(qtbot, window)
    iterations = client.iterations(w.session_id)
    assert len(iterations.iterations) == 1 and iterations.current_iteration == 0
    assert window.hit_strip.count() == len(iterations.iterations[0].hits) == 10
    assert window.history.count() == 1
    assert "score" in window.hit_strip.item(0).text() and not window.hit_strip.item(0).icon().isNull()
    shot(window, "hits")

    # 5. Choose a hit (a click): ChooseModel runs ICP; the overlay and fitness appear.
    ids = [h.hit.model_id for h in w.hits[0]]
    index = ids.index(TARGET) if TARGET in ids else 0
    rect = window.hit_strip.visualItemRect(window.hit_strip.item(index))
    QTest.mouseClick(
        window.hit_strip.viewport(), Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, rect.center()
    )
    wait_idle(qtbot, window)
    assert canvas.overlay_here()
    assert float(window.info.fitness.text()) > 0.3 and float(window.info.rmse.text()) > 0
    assert window.info.model.text() == ids[index] == client.info(w.session_id).current_model_id
    assert client.iterations(w.session_id).iterations[0].chosen_model_id == ids[index]
    assert canvas.model_points is not None and len(canvas.model_points) > 1000
    shot(window, "overlay")

    # 6. Extract contours: the model's contours replace the sketch as editable strokes.
    before = window.sketch.strokes
    window.act_contours.trigger()
    wait_idle(qtbot, window)
    after = window.sketch.strokes
    assert after and not set(map(id, after)) & set(map(id, before))
    assert window.sketch.view.orbit.same_view(w.views[0].orbit)
    assert client.iterations(w.session_id).iterations[0].has_contours
    assert window.act_retrieve.text().replace("&", "") == "Retrieve again"
    canvas.set_toggle("model", False)  # the contours over the cloud alone read best
    shot(window, "contours")
    canvas.set_toggle("model", True)

    # 7. Erase across a contour stroke's middle.
    window.act_eraser.trigger()
    longest = max(after, key=lambda s: len(s.points))
    mid = longest.points[len(longest.points) // 2]
    steps = window.sketch.undo_stack.count()
    drag(canvas, [(mid[0] - 40, mid[1] - 40), (mid[0], mid[1]), (mid[0] + 40, mid[1] + 40)])
    assert window.sketch.undo_stack.count() == steps + 1
    assert len(window.sketch.strokes) > len(after) or total_points(window.sketch.strokes) != total_points(after)
    canvas.set_toggle("model", False)
    shot(window, "erased")
    canvas.set_toggle("model", True)

    # 8. Retrieve again: a second iteration.
    window.act_retrieve.trigger()
    wait_idle(qtbot, window)
    iterations = client.iterations(w.session_id)
    assert len(iterations.iterations) == 2 and iterations.current_iteration == 1
    assert window.history.count() == 2

    # 9. Revert: select iteration 0 in the history.
    rect = window.history.visualItemRect(window.history.item(0))
    QTest.mouseClick(
        window.history.viewport(), Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, rect.center()
    )
    wait_idle(qtbot, window)
    assert client.info(w.session_id).current_iteration == 0
    assert window.history.item(0).text().startswith("▸") and window.info.model.text() == ids[index]
    assert canvas.orbit.same_view(w.views[0].orbit) and canvas.overlay_here()
    assert window.sketch.strokes  # the user's work is kept across a revert

    # 10. Export through the file dialog: a mesh in the scan's own units.
    out = tmp_path / "model.obj"
    monkeypatch.setattr(QFileDialog, "getSaveFileName", lambda *a, **k: (str(out), "Wavefront OBJ (*.obj)"))
    window.act_export.trigger()
    wait_idle(qtbot, window)
    exported = formats.load_mesh(out)
    assert len(exported.faces) > 100
    scan_size, mesh_size = np.ptp(scan.points, axis=0).max(), np.ptp(exported.vertices, axis=0).max()
    assert 0.5 < mesh_size / scan_size < 2.0  # back in the cloud's units, not the unit sphere
    client.close()


def test_a_server_error_is_shown_and_the_sketch_survives(qtbot, window, tmp_path):
    window.act_brush.trigger()
    drag(window.canvas, [(100, 100), (200, 150), (300, 120)])
    kept = window.sketch.strokes
    from services.core import formats

    big = tmp_path / "big.xyz"  # over the session's limit, well under the client's own
    big.write_bytes(
        formats.export_point_cloud(np.random.default_rng(0).normal(size=(SESSION_MAX_POINTS + 2000, 3)), "xyz")
    )
    window.import_cloud(str(big))
    qtbot.waitUntil(lambda: not window.runner.busy, timeout=CALL_MS)
    assert window.banner.isVisible()
    text = window.banner.label.text()
    assert "more than the server accepts" in text and f"limit of {SESSION_MAX_POINTS}" in text, text
    assert window.sketch.strokes == kept  # the very same strokes
    assert window.workflow.session_id is None and window.canvas.cloud is None
    shot(window, "error")


OUTLINE = [(100, 100), (300, 400), (500, 120), (120, 110)]  # big enough to retrieve with


@pytest.mark.parametrize("fmt", ["las", "e57"])
def test_a_scanner_file_is_imported_through_the_window(qtbot, window, stack, tmp_path, fmt):
    """LAS (laspy) and E57 (pye57) from a scanner's export: on the canvas and in the session; the
    same file cut short is refused in the banner, naming the file and its format."""
    from clients.session_client import SessionClient
    from tests.unit.test_formats_scans import laspy_file, pye57_file, xyz

    rng = np.random.default_rng(8)
    points = rng.normal(size=(1200, 3)) * [1.5, 0.8, 1.0] + [512_300.0, 5_402_100.0, 310.0]
    data = laspy_file(points) if fmt == "las" else pye57_file(tmp_path, [{"data": xyz(points)}])
    scan = tmp_path / f"station.{fmt}"
    scan.write_bytes(data)
    assert window.import_cloud(str(scan))
    wait_idle(qtbot, window)
    info = SessionClient(stack.addresses["session"], TOKEN).info(window.workflow.session_id)
    assert info.cloud_points == 1200 and len(window.canvas.cloud) == 1200
    assert np.abs(window.canvas.cloud).max() <= 1.0 + 1e-6
    cut = tmp_path / f"cut.{fmt}"
    cut.write_bytes(data[: len(data) // 2])
    window.import_cloud(str(cut))
    qtbot.waitUntil(lambda: not window.runner.busy, timeout=CALL_MS)
    assert window.banner.isVisible()
    text = window.banner.label.text()
    assert f"cut.{fmt}" in text and fmt.upper() in text, text


def test_cancel_drops_the_late_result(qtbot, window):
    window.act_brush.trigger()
    drag(window.canvas, OUTLINE)
    window.act_retrieve.trigger()
    assert window.runner.busy
    window.cancel_button.click()
    assert not window.runner.busy and not window.progress.isVisible()
    assert "Cancelled" in window.statusBar().currentMessage()
    window.runner.wait(CALL_MS)
    qtbot.wait(200)  # any late signal is delivered now, and must be dropped
    assert window.hit_strip.count() == 0 and not window.banner.isVisible()
    assert len(window.sketch.strokes) == 1


# --- without a server ----------------------------------------------------------------------------
@pytest.fixture
def offline_window(qtbot, settings):
    w = open_window(qtbot, "127.0.0.1:1", settings, size=(1000, 760))  # nothing listens on port 1
    yield w
    close_window(w)


def test_unreachable_server_is_said_in_plain_words(qtbot, offline_window):
    win = offline_window
    win.act_brush.trigger()
    drag(win.canvas, OUTLINE)
    win.act_retrieve.trigger()
    qtbot.waitUntil(lambda: not win.runner.busy, timeout=60_000)
    assert "The server cannot be reached" in win.banner.label.text()
    assert len(win.sketch.strokes) == 1


def test_pinned_sketch_and_ask_policy(qtbot, offline_window):
    win, canvas = offline_window, offline_window.canvas
    win.act_brush.trigger()
    drag(canvas, [(100, 100), (200, 150)])
    view = win.sketch.view
    # Default "pin": orbiting with Ctrl keeps the sketch at its view, and says so.
    drag(canvas, [(300, 300), (360, 300)], modifier=Qt.KeyboardModifier.ControlModifier)
    assert not canvas.at_sketch_view() and len(win.sketch.strokes) == 1
    assert "pinned" in win.statusBar().currentMessage()
    # Drawing again goes back to the sketch's view first: one sketch, one view.
    drag(canvas, [(120, 200), (220, 240)])
    assert canvas.at_sketch_view() and win.sketch.view == view and len(win.sketch.strokes) == 2
    # "ask": cancel keeps the view, clear empties the sketch (undoable).
    win.act_ask.setChecked(True)
    assert win.settings.pin_policy == "ask"
    canvas.ask_turn = lambda: "cancel"
    drag(canvas, [(300, 300), (360, 300)], modifier=Qt.KeyboardModifier.ControlModifier)
    assert canvas.at_sketch_view()
    canvas.ask_turn = lambda: "clear"
    drag(canvas, [(300, 300), (360, 300)], modifier=Qt.KeyboardModifier.ControlModifier)
    assert win.sketch.is_empty() and not canvas.at_sketch_view()
    win.act_undo.trigger()
    assert len(win.sketch.strokes) == 2


def test_zoom_pan_reset_and_toggles(qtbot, offline_window):
    win, canvas = offline_window, offline_window.canvas
    canvas.set_cloud(np.random.default_rng(1).uniform(-1, 1, (5000, 3)))
    pos = QPointF(200, 200)
    canvas.wheelEvent(
        QWheelEvent(
            pos,
            canvas.mapToGlobal(pos),
            QPoint(),
            QPoint(0, 240),
            Qt.MouseButton.NoButton,
            Qt.KeyboardModifier.NoModifier,
            Qt.ScrollPhase.NoScrollPhase,
            False,
        )
    )
    assert canvas.orbit.distance == pytest.approx(2.5 * 0.81)
    assert "distance  2.0" in win.camera_label.text()
    drag(canvas, [(200, 200), (260, 200)], button=Qt.MouseButton.MiddleButton)
    assert canvas.orbit.target[0] < 0  # the scene follows the pointer to the right
    drag(canvas, [(200, 200), (200, 260)], modifier=Qt.KeyboardModifier.ShiftModifier)
    assert canvas.orbit.target[1] > 0
    win.act_reset.trigger()
    assert canvas.orbit == OrbitCamera()
    win.act_axes.setChecked(False)
    win.act_cloud.setChecked(False)
    assert not canvas.show_axes and not canvas.show_cloud
    blank = canvas.grab().toImage()
    assert blank.pixelColor(canvas.width() // 2, canvas.height() // 2).name() == "#ffffff"


def test_window_state_and_folders_are_remembered(qtbot, settings, tmp_path):
    from clients.qt_client.app import MainWindow
    from clients.qt_client.settings import Settings

    first = MainWindow("127.0.0.1:1", TOKEN, settings)
    qtbot.addWidget(first)
    first.resize(760, 560)  # inside the offscreen screen (800x600): restoreGeometry clamps to it
    first.show()
    first.brush_spin.setValue(7)
    first.connect_to("10.1.2.3:50050")
    first.close()
    first.settings.last_folder = tmp_path
    reread = Settings.at(tmp_path / "cloudsketch-qt.ini")  # the fixture's file, read afresh
    assert reread.last_folder == str(tmp_path)
    again = MainWindow(reread.server, TOKEN, reread)
    qtbot.addWidget(again)
    assert again.server == "10.1.2.3:50050" and again.brush_spin.value() == 7
    assert (again.size().width(), again.size().height()) == (760, 560)


# --- pieces --------------------------------------------------------------------------------------
def test_drawing_100k_points_stays_fluid(qtbot):
    """Benchmark-style: project (Camera.project) and draw 100,000 points; printed, loosely bounded."""
    from clients.qt_client.canvas import Canvas

    canvas = Canvas(SketchLayer())
    qtbot.addWidget(canvas)
    canvas.resize(1000, 700)
    canvas.set_cloud(np.random.default_rng(2).normal(size=(100_000, 3)) * 0.4)
    target = QImage(1000, 700, QImage.Format.Format_ARGB32_Premultiplied)
    times = []
    for _ in range(12):
        canvas.set_orbit(canvas.orbit.orbit(7.0, 1.0))  # a new view: no cached picture
        t0 = time.perf_counter()
        p = QPainter(target)
        p.drawImage(0, 0, canvas.render_scene(1000, 700))
        p.end()
        times.append((time.perf_counter() - t0) * 1000)
    median = float(np.median(times[2:]))
    print(f"\n100k points projected + drawn: median {median:.1f} ms, best {min(times):.1f} ms (target < 50 ms)")
    assert median < 400  # loose: a shared CI core; the figure above is the measurement


def test_orbit_camera_maths():
    o = OrbitCamera()
    cam = o.camera(256, 256)
    assert np.allclose(cam.eye, (0, 0, 2.5)) and cam.ortho_scale == pytest.approx(1.05)
    turned = o.orbit(-90 / camera_control.DEG_PER_PX, 0)
    assert np.allclose(turned.eye, (2.5, 0, 0), atol=1e-9)
    assert o.orbit(0, 1e6).elevation == camera_control.MAX_ELEVATION
    assert o.zoom(1e3).distance == camera_control.MIN_DISTANCE
    back = OrbitCamera.from_camera(OrbitCamera(33.0, -21.0, 3.1, (0.1, 0.2, 0.3)).camera(64, 64))
    assert back.same_view(OrbitCamera(33.0, -21.0, 3.1, (0.1, 0.2, 0.3)), tol=1e-6)
    # The point under the pointer stays there while panning.
    cam = o.camera(400, 300)
    moved = o.pan(40, 0, 300).camera(400, 300)
    uv0, _ = cam.project(np.zeros((1, 3)))
    uv1, _ = moved.project(np.zeros((1, 3)))
    assert uv1[0, 0] - uv0[0, 0] == pytest.approx(40, abs=1e-6)


def test_eraser_cuts_strokes_and_keeps_the_rest():
    line = Stroke(np.array([[0, 0], [100, 0]], np.float32), 2.0)
    other = Stroke(np.array([[0, 50], [100, 50]], np.float32), 2.0)
    out = erase((line, other), np.array([[50, -10], [50, 10]], np.float32), radius=5)
    assert out[-1] is other  # untouched: the same object
    pieces = out[:-1]
    assert len(pieces) == 2
    assert pieces[0].points[:, 0].max() < 45.5 and pieces[1].points[:, 0].min() > 54.5


def test_undo_many_steps_and_strokes_message(qtbot):
    from clients.qt_client.sketch_layer import SketchView

    layer = SketchLayer()
    view = SketchView(OrbitCamera(), 320, 240)
    for i in range(60):
        layer.add_stroke([(i, 0), (i, 10), (i + 3, 20)], 3, view)
    for _ in range(55):
        layer.undo_stack.undo()
    assert len(layer.strokes) == 5
    for _ in range(55):
        layer.undo_stack.redo()
    msg = layer.to_proto()
    assert len(msg.polylines) == 60 and (msg.width, msg.height, msg.line_width) == (320, 240, 3)
    image = layer.to_image()
    assert image.shape == (240, 320) and image.min() == 0


def test_import_reads_clouds_and_samples_meshes(tmp_path, database):
    import trimesh

    from clients.qt_client.cloud_io import load_points
    from services.core import formats

    pts = np.random.default_rng(4).normal(size=(300, 3))
    for fmt in ("ply", "pcd", "xyz", "las", "laz", "e57"):
        (tmp_path / f"c.{fmt}").write_bytes(formats.export_point_cloud(pts, fmt))
        got, _ = load_points(tmp_path / f"c.{fmt}")
        assert np.allclose(got, pts, atol=1e-4), fmt
    box = trimesh.creation.box(extents=(2.0, 1.0, 1.0))
    for fmt in ("ply", "obj"):
        (tmp_path / f"m.{fmt}").write_bytes(formats.export_mesh(box, fmt))
        got, text = load_points(tmp_path / f"m.{fmt}", mesh_samples=1500)
        assert got.shape == (1500, 3) and "sampled" in text and np.ptp(got[:, 0]) > 1.9, fmt
    off = next(database[0].glob("Vase/*.off"))
    assert load_points(off, mesh_samples=800)[0].shape == (800, 3)
    with pytest.raises(ValueError, match="cannot import"):
        (tmp_path / "x.txt").write_text("1 2 3")
        load_points(tmp_path / "x.txt")


def test_cli_has_the_qt_command():
    from clients.cli.main import _qt, build_parser

    args = build_parser().parse_args(["qt", "--server", "10.0.0.1:50050", "--token", "t" * 12, "--embedded"])
    assert args.func is _qt and args.server == "10.0.0.1:50050" and args.embedded and args.token == "t" * 12


def test_embedded_starts_the_services_then_the_window(qtbot, database, settings):
    """`cloudsketch qt --embedded`: run() starts a local stack, the window talks to it, closing ends both."""
    from PySide6.QtCore import QTimer

    from clients.qt_client import app as qt_app
    from clients.session_client import SessionClient

    seen = {}

    def check_and_close():
        windows = [w for w in QApplication.topLevelWidgets() if isinstance(w, qt_app.MainWindow) and w.isVisible()]
        if not windows:
            QTimer.singleShot(200, check_and_close)
            return
        win = windows[0]
        seen["server"] = win.server
        with SessionClient(win.server, TOKEN, timeout=30) as client:
            seen["session"] = client.create().session_id
        win.close()

    QTimer.singleShot(0, check_and_close)
    QTimer.singleShot(120_000, QApplication.quit)  # never hang the suite
    assert qt_app.run(embedded=True, token=TOKEN, settings=settings) == 0
    assert seen.get("session") and seen["server"].startswith("127.0.0.1:")
    assert settings.server == "127.0.0.1:50050"  # an embedded stack's port is not remembered
