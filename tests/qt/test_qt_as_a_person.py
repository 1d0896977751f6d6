"""The desktop client as a new user trips over it: a second cloud, the keys, stale panels, Cancel,
a jumping layout, a dot for a sketch, a revert, navigation, quitting. Each test drives the real
window (offscreen Qt) and, where a call is made, the real services."""

from __future__ import annotations

import threading
import time

import grpc
import numpy as np
import pytest
from PySide6.QtCore import QPoint, QPointF, Qt
from PySide6.QtGui import QWheelEvent
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QFileDialog, QToolBar

from clients.qt_client.camera_control import OrbitCamera, auto_up_axis

from .conftest import TOKEN, close_window, open_window
from .test_qt_client import CALL_MS, TARGET, drag, traced_outline, user_view, wait_idle

CTRL, SHIFT = Qt.KeyboardModifier.ControlModifier, Qt.KeyboardModifier.ShiftModifier
Y_TO_Z = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # model +Y (up) -> world +Z: a z-up scan


def scan_file(database, tmp_path, model_id: str, name: str, rotate: np.ndarray | None = None):
    from services.core import formats
    from services.core.model_store import ModelStore
    from simulation.scans import make_scan

    mesh, _ = ModelStore(database[0]).load(model_id)
    scan = make_scan(mesh, n_points=2000, noise=0.01, cap_fraction=0.2, seed=3)
    points = scan.points if rotate is None else scan.points @ rotate.T
    path = tmp_path / name
    path.write_bytes(formats.export_point_cloud(points, "ply"))
    return path, scan


def wheel(canvas, steps: int, pos=QPointF(200, 200)) -> None:
    canvas.wheelEvent(
        QWheelEvent(
            pos,
            canvas.mapToGlobal(pos),
            QPoint(),
            QPoint(0, 120 * steps),
            Qt.MouseButton.NoButton,
            Qt.KeyboardModifier.NoModifier,
            Qt.ScrollPhase.NoScrollPhase,
            False,
        )
    )


def draw_outline(window, stack, pose) -> int:
    """Traces the true model's outline at the canvas's camera with the brush; -> strokes drawn."""
    window.act_brush.trigger()
    strokes = traced_outline(stack, TARGET, pose, window.canvas.camera())
    for poly in strokes:
        drag(window.canvas, poly)
    return len(strokes)


def turn_to_user_view(window, scan):
    from services.core.geometry import Normalization

    az, el, pose = user_view(scan, Normalization.of(scan.points))
    window.canvas.set_orbit(OrbitCamera(az, el))
    return pose


class Asked:
    """Stands in for the window's yes/no dialog: records each question, answers as told."""

    def __init__(self, answer: bool):
        self.answer, self.questions = answer, []

    def __call__(self, title, text, yes):
        self.questions.append(text)
        return self.answer


# --- a second cloud ------------------------------------------------------------------------------
def test_a_second_cloud_starts_afresh_and_asks_first(qtbot, window, database, tmp_path):
    chair, scan = scan_file(database, tmp_path, TARGET, "chair.ply")
    vase, _ = scan_file(database, tmp_path, "Vase/vase_01", "vase_z_up.ply", rotate=Y_TO_Z)
    canvas = window.canvas
    assert window.import_cloud(str(chair))
    wait_idle(qtbot, window)
    first_session = window.workflow.session_id
    turn_to_user_view(window, scan)
    window.act_brush.trigger()
    drag(canvas, [(200, 200), (260, 300), (320, 220)])
    sketched_at = window.sketch.view.orbit

    # Work on the canvas: the import asks, and "no" leaves everything as it was.
    window.confirm = Asked(False)
    assert not window.import_cloud(str(vase))
    assert window.confirm.questions and "sketch not retrieved" in window.confirm.questions[0]
    assert window.workflow.session_id == first_session and len(window.sketch.strokes) == 1

    window.confirm = Asked(True)
    assert window.import_cloud(str(vase))
    wait_idle(qtbot, window)
    assert window.workflow.session_id != first_session
    assert window.sketch.is_empty() and window.sketch.undo_stack.count() == 0  # nothing to undo back into
    assert canvas.orbit.up_axis == "+z" and canvas.orbit.azimuth == 0 and canvas.orbit.elevation == 0
    assert not canvas.orbit.same_direction(sketched_at)
    # The first stroke on the new cloud stays at the new view: no snap back to the old one.
    here = canvas.orbit
    drag(canvas, [(150, 150), (250, 260), (330, 180)])
    assert canvas.orbit.same_view(here) and window.sketch.view.orbit.same_view(here)


@pytest.mark.parametrize(
    "mesh,up",  # real PSB meshes and their up axis as the files have it (bench/splits/psb_up_labels.json)
    [("Table/142", "+y"), ("Table/153", "+z"), ("Airplane/66", "+z"), ("Chair/101", "+y"), ("FourLeg/381", "+y")],
)
def test_auto_up_axis_stands_wide_and_flat_objects_up(psb_dir, mesh, up):
    """A table, an aeroplane and an animal are wider than tall: their longest principal axis is not
    up. Each is scanned as its file stands and turned to y-up and z-up (with a heading about up)."""
    import trimesh
    from scipy.spatial.transform import Rotation

    from simulation.scans import make_scan

    model = trimesh.load(psb_dir / f"{mesh}.off", force="mesh")
    axis = {"+y": (0.0, 1.0, 0.0), "+z": (0.0, 0.0, 1.0)}
    for frame, heading in (("+y", 30.0), ("+z", 70.0)):
        turn, _ = Rotation.align_vectors([axis[frame]], [axis[up]])
        model_to_frame = Rotation.from_rotvec(np.radians(heading) * np.asarray(axis[frame])) * turn
        m = model.copy()
        m.vertices = model_to_frame.apply(model.vertices)
        scan = make_scan(m, n_points=2000, noise=0.01, cap_fraction=0.2, seed=5, max_rotation_deg=0, scale_range=(1, 1))
        assert auto_up_axis(scan.points, convention=frame) == frame  # a file as its format has it
        if mesh.split("/")[0] in ("Table", "Airplane"):  # clear enough to overrule the format
            other = "+z" if frame == "+y" else "+y"
            assert auto_up_axis(scan.points, convention=other) == frame


def test_auto_up_axis_falls_back_on_the_formats_convention():
    from clients.qt_client.cloud_io import conventional_up

    rng = np.random.default_rng(0)
    blob = rng.normal(size=(3000, 3))  # no floor, nothing flat: nothing to overrule the format
    assert auto_up_axis(blob, "+y") == "+y" and auto_up_axis(blob, "+z") == "+z"
    assert auto_up_axis(None, "+z") == "+z"
    assert [conventional_up(f"scan.{f}") for f in ("las", "e57", "pcd", "xyz", "ply", "obj", "off")] == (
        ["+z"] * 4 + ["+y"] * 3
    )


# --- keys ----------------------------------------------------------------------------------------
@pytest.fixture
def offline_window(qtbot, settings):
    w = open_window(qtbot, "127.0.0.1:1", settings, size=(1000, 760))  # nothing listens on port 1
    w.activateWindow()
    yield w
    close_window(w)


def test_redo_answers_ctrl_shift_z_and_ctrl_y(qtbot, offline_window, qtlog):
    win = offline_window
    win.act_brush.trigger()
    for y in (100, 200, 300):
        drag(win.canvas, [(100, y), (300, y + 20)])
    for _ in range(3):
        QTest.keyClick(win.canvas, Qt.Key.Key_Z, CTRL)
    assert win.sketch.is_empty()
    QTest.keyClick(win.canvas, Qt.Key.Key_Z, CTRL | SHIFT)
    assert len(win.sketch.strokes) == 1
    QTest.keyClick(win.canvas, Qt.Key.Key_Y, CTRL)
    assert len(win.sketch.strokes) == 2
    assert not [r for r in qtlog.records if "Ambiguous" in r.message]
    bound = [s.toString() for a in win.actions() for s in a.shortcuts()]
    assert len(bound) == len(set(bound)), sorted(bound)  # no key sequence bound twice


def test_help_lists_every_shortcut(qtbot, offline_window):
    sheet = offline_window.show_shortcuts()
    qtbot.waitExposed(sheet)
    keys = {action: k for _, action, k in sheet.rows}
    assert "Ctrl+Y" in keys["Redo"] and "Ctrl+Shift+Z" in keys["Redo"]
    assert keys["Top view"] == "7" and keys["Retrieve"] == "Ctrl+R"
    text = sheet.text.toPlainText()
    assert "Roll left" in text and "Wheel" in text
    sheet.close()


# --- the sketch check and the layout -------------------------------------------------------------
def test_an_empty_or_tiny_sketch_is_refused_with_why(qtbot, offline_window):
    win = offline_window
    QTest.keyClick(win.canvas, Qt.Key.Key_R, CTRL)
    assert win.banner.isVisible() and "Draw a sketch first" in win.banner.label.text()
    win.banner.hide()
    win.act_brush.trigger()
    QTest.mouseClick(win.canvas, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, QPoint(300, 300))
    assert len(win.sketch.strokes) == 1  # a dot
    QTest.keyClick(win.canvas, Qt.Key.Key_R, CTRL)
    assert not win.runner.busy  # refused here, never sent
    assert win.banner.isVisible() and "too small" in win.banner.label.text(), win.banner.label.text()


def test_the_canvas_never_moves_under_the_pen(qtbot, offline_window):
    win, canvas = offline_window, offline_window.canvas

    def where():
        return canvas.mapTo(win, QPoint(0, 0)), canvas.size(), win.findChild(QToolBar, "sketch-toolbar")

    before_pos, before_size, tools = where()
    width = tools.width()
    win.act_brush.trigger()
    drag(canvas, [(100, 100), (200, 150), (300, 120)])  # the undo action now reads "Undo stroke" somewhere
    win.act_clear.trigger()
    QTest.keyClick(canvas, Qt.Key.Key_R, CTRL)  # an error banner
    assert win.banner.isVisible()
    qtbot.wait(50)
    pos, size, _ = where()
    assert (pos, size, tools.width()) == (before_pos, before_size, width)


# --- the loop: retrieve, stale panels, duplicates, revert ----------------------------------------
def test_a_new_retrieve_and_a_revert_show_only_their_own_state(qtbot, window, stack, database, tmp_path):
    from clients.session_client import SessionClient

    path, scan = scan_file(database, tmp_path, TARGET, "chair.ply")
    canvas, w = window.canvas, window.workflow
    client = SessionClient(stack.addresses["session"], TOKEN)
    window.import_cloud(str(path))
    wait_idle(qtbot, window)
    pose = turn_to_user_view(window, scan)
    draw_outline(window, stack, pose)
    first_sketch = window.sketch.state

    window.act_retrieve.trigger()
    qtbot.waitUntil(lambda: "server:" in window.stage_label.text(), timeout=CALL_MS)  # the busy bar names it
    wait_idle(qtbot, window)
    assert "fused with ICP fit" in window.hits_label.text()  # why the scores are not in order
    # The unchanged sketch again: no duplicate iteration, its hits stay.
    window.act_retrieve.trigger()
    assert not window.runner.busy and "has not changed" in window.statusBar().currentMessage()
    assert len(client.iterations(w.session_id).iterations) == 1

    window.choose(0)
    wait_idle(qtbot, window)
    assert window.info.model.text() != "-" and canvas.overlay_here()

    # A changed sketch, retrieved: iteration #1 has no model yet, and nothing of #0's shows.
    window.act_brush.trigger()
    drag(canvas, [(120, 120), (220, 140), (260, 240)])
    window.act_retrieve.trigger()
    wait_idle(qtbot, window)
    assert client.iterations(w.session_id).current_iteration == 1
    assert window.info.model.text() == "-" and window.info.fitness.text() == "-"
    assert not canvas.overlay_here() and canvas.model_points is None

    # Revert to #0: its model and its sketch come back, and it says so.
    second_sketch = window.sketch.state
    window.revert(0)
    wait_idle(qtbot, window)
    assert window.statusBar().currentMessage().startswith("Reverted to #0")
    assert window.sketch.state.strokes == first_sketch.strokes and window.info.model.text() != "-"
    window.act_undo.trigger()  # Undo gives back the sketch of #1
    assert window.sketch.state.strokes == second_sketch.strokes
    client.close()


def test_cancel_cancels_on_the_server_and_never_hides_what_it_stored(
    qtbot, window, stack, database, tmp_path, monkeypatch
):
    from clients.session_client import SessionClient
    from services.session.server import SessionServicer

    real_rerank = SessionServicer._rerank

    def slow_rerank(self, *args):  # a fault on purpose: a sketch whose views are cached takes 0.3 s,
        time.sleep(3)  # less than the busy bar's first look at the server's stage
        return real_rerank(self, *args)

    path, scan = scan_file(database, tmp_path, TARGET, "chair.ply")
    client = SessionClient(stack.addresses["session"], TOKEN)
    window.import_cloud(str(path))
    wait_idle(qtbot, window)
    draw_outline(window, stack, turn_to_user_view(window, scan))
    sid = window.workflow.session_id

    # Cancel while the server works: no iteration is stored, none shown. The window then asks the
    # server what became of the call (it says: ended, cancelled) and shows nothing.
    monkeypatch.setattr(SessionServicer, "_rerank", slow_rerank)
    window.act_retrieve.trigger()
    # At once when the call is on the server (its re-ranking held 3 s): a fixed wait could outlast it.
    qtbot.waitUntil(lambda: "step" in window.stage_label.text(), timeout=CALL_MS)  # the server's own word
    window.cancel_button.click()
    wait_idle(qtbot, window)
    assert window.statusBar().currentMessage() == "Cancelled: the server stored nothing"
    qtbot.wait(8000)  # what the server would have finished by now
    assert len(client.iterations(sid).iterations) == 0 and window.hit_strip.count() == 0
    monkeypatch.setattr(SessionServicer, "_rerank", real_rerank)

    # Cancel once the server has stored the iteration (the client reads the history then): too
    # late to undo it, so it is shown, not hidden as a ghost iteration without thumbnails.
    def cancel_now(text):
        if text.startswith("reading the history"):
            window.cancel_button.click()

    refused = []
    window.runner.too_late.connect(refused.append)
    window.runner.stage_changed.connect(cancel_now)
    window.act_retrieve.trigger()
    wait_idle(qtbot, window)
    window.runner.stage_changed.disconnect(cancel_now)
    assert refused == ["Retrieving"]
    stored = client.iterations(sid).iterations
    assert len(stored) == 1 and window.history.count() == 1 and window.hit_strip.count() == len(stored[0].hits)
    assert not window.hit_strip.item(0).icon().isNull()  # with its thumbnails
    client.close()


class HeldAnswer:
    """A fault on purpose: SubmitSketch's answer held back on the client once the server has sent it.

    lost: a Cancel then wins on the client, as one does that lands while the answer is on its way
    back; the server has stored an iteration the window never hears of. Otherwise the answer has
    arrived (cancel() is too late, as gRPC's is on a finished call) and the job has not seen it yet."""

    def __init__(self, inner, lost: bool):
        self.inner, self.lost, self._cancelled = inner, lost, False
        self.release = threading.Event()

    def cancel(self) -> bool:
        if not self.lost:
            return self.inner.cancel()
        self._cancelled = True
        self.release.set()
        return True

    def cancelled(self) -> bool:
        return self._cancelled

    def done(self) -> bool:
        return self._cancelled or self.inner.done()

    def exception(self, timeout=None):
        return self.inner.exception(timeout)

    def result(self, timeout=None):
        if not self.release.wait(timeout):
            raise grpc.FutureTimeoutError()
        if self._cancelled:
            raise grpc.FutureCancelledError()
        return self.inner.result()


class HoldingStub:
    """The session stub with the first SubmitSketch's answer held (HeldAnswer); the rest as they are."""

    def __init__(self, stub, lost: bool):
        self.stub, self.lost, self.held = stub, lost, []

    def __getattr__(self, name):
        method = getattr(self.stub, name)
        if name != "SubmitSketch" or self.held:
            return method
        outer = self

        class Holding:
            def future(self, request, timeout=None):
                outer.held.append(HeldAnswer(method.future(request, timeout=timeout), outer.lost))
                return outer.held[-1]

        return Holding()


@pytest.mark.parametrize("lost", [True, False], ids=["answer-lost-to-cancel", "answer-arrived-first"])
def test_a_cancel_as_the_answer_comes_back_shows_the_stored_iteration_at_once(
    qtbot, window, stack, database, tmp_path, lost
):
    from clients.session_client import SessionClient

    path, scan = scan_file(database, tmp_path, TARGET, "chair.ply")
    window.import_cloud(str(path))
    wait_idle(qtbot, window)
    draw_outline(window, stack, turn_to_user_view(window, scan))
    holding = HoldingStub(window.workflow.client.stub, lost)
    window.workflow.client.stub = holding
    settled, refused = [], []
    window.workflow.settled.connect(settled.append)
    window.runner.too_late.connect(refused.append)
    window.act_retrieve.trigger()
    qtbot.waitUntil(lambda: bool(holding.held) and holding.held[0].inner.done(), timeout=CALL_MS)  # stored
    window.cancel_button.click()
    holding.held[0].release.set()
    wait_idle(qtbot, window)
    with SessionClient(stack.addresses["session"], TOKEN) as client:
        stored = client.iterations(window.workflow.session_id).iterations
    assert len(stored) == 1  # shown at once, without another history read by hand:
    assert window.history.count() == 1 and window.hit_strip.count() == len(stored[0].hits)
    assert not window.hit_strip.item(0).icon().isNull()  # with its thumbnails
    assert window.workflow.current == 0 and window.info.iteration.text() == "0"
    assert (settled, refused) == (([0], []) if lost else ([], ["Retrieving"]))
    if lost:
        assert "server had stored iteration #0" in window.statusBar().currentMessage()


def test_the_busy_bar_names_the_servers_stage_as_it_changes(qtbot, window, stack, database, tmp_path, monkeypatch):
    import clients.session_client
    from clients.qt_client.workflow import STAGE_WORDS

    monkeypatch.setattr(clients.session_client, "WATCH_S", 0.05)  # polled often: short stages are seen too
    path, scan = scan_file(database, tmp_path, TARGET, "chair.ply")
    window.import_cloud(str(path))
    wait_idle(qtbot, window)
    draw_outline(window, stack, turn_to_user_view(window, scan))
    shown = []
    window.runner.stage_changed.connect(lambda text: shown.append((text, window.stage_label.text())))
    window.act_retrieve.trigger()
    wait_idle(qtbot, window)
    assert all(text == label for text, label in shown)  # each one is what the bar says
    server = [w for text, _ in shown for w in STAGE_WORDS.values() if w in text and "step" in text]
    stages = list(dict.fromkeys(server))
    assert len(stages) >= 2, shown  # the stage changes during the one call ...
    assert stages == [w for w in STAGE_WORDS.values() if w in stages]  # ... in the server's order
    assert any("of 4," in text for text, _ in shown)  # search, re-ranking, thumbnails, storing


# --- navigation ----------------------------------------------------------------------------------
def test_presets_roll_and_up_axis_from_the_keys_and_menu(qtbot, offline_window):
    win, canvas = offline_window, offline_window.canvas
    canvas.set_cloud(np.random.default_rng(1).uniform(-1, 1, (2000, 3)))
    QTest.keyClick(canvas, Qt.Key.Key_7)
    assert canvas.orbit.elevation == 90 and np.allclose(canvas.orbit.direction, (0, 1, 0))
    cam = canvas.camera()
    assert np.isfinite(cam.view_matrix()).all() and abs(cam.direction @ np.array(cam.up)) < 1e-9
    QTest.keyClick(canvas, Qt.Key.Key_3)
    assert np.allclose(canvas.orbit.direction, (1, 0, 0))
    QTest.keyClick(canvas, Qt.Key.Key_BracketLeft)
    assert canvas.orbit.roll == 15 and "roll  15.0" in win.camera_label.text()
    QTest.keyClick(canvas, Qt.Key.Key_1)
    assert canvas.orbit.roll == 0 and np.allclose(canvas.orbit.direction, (0, 0, 1))
    win.up_actions["+z"].trigger()
    assert canvas.orbit.up_axis == "+z" and win.settings.up_axis == "+z"
    assert np.allclose(canvas.camera().view_matrix()[1, :3], (0, 0, 1))  # +Z is up on screen
    QTest.keyClick(canvas, Qt.Key.Key_7)
    assert np.allclose(canvas.orbit.direction, (0, 0, 1))


def test_zoom_and_pan_while_sketching_keep_the_sketch_with_the_view(qtbot, offline_window):
    win, canvas = offline_window, offline_window.canvas
    canvas.set_cloud(np.random.default_rng(1).uniform(-1, 1, (2000, 3)))
    win.act_brush.trigger()
    drag(canvas, [(200, 200), (300, 260), (400, 200)])
    base = win.sketch.view
    point = np.array([[0.2, -0.1, 0.3]])  # a world point, where the next stroke starts
    wheel(canvas, 3)
    drag(canvas, [(300, 300), (360, 300)], button=Qt.MouseButton.MiddleButton)
    assert canvas.at_sketch_view() and not canvas.orbit.same_view(base.orbit)  # zoomed and panned, not pinned
    assert "pinned" not in win.statusBar().currentMessage()
    u, v = canvas.camera().project(point)[0][0]
    drag(canvas, [(u, v), (u + 30, v + 10)])
    assert len(win.sketch.strokes) == 2 and win.sketch.view == base  # still the one sketch, at its view
    assert canvas.orbit.distance < base.orbit.distance  # drawing did not undo the zoom
    stored = win.sketch.strokes[1].points[0]
    expected = base.camera().project(point)[0][0]  # the same world point in the sketch's own pixels
    assert np.allclose(stored, expected, atol=0.5), (stored, expected)
    # Turning away still pins it; the next stroke goes back to its direction.
    drag(canvas, [(300, 300), (360, 300)], modifier=CTRL)
    assert not canvas.at_sketch_view() and "pinned" in win.statusBar().currentMessage()


# --- leaving, exporting, bad files ---------------------------------------------------------------
def test_quit_asks_when_there_is_unsaved_work(qtbot, offline_window):
    win = offline_window
    win.act_brush.trigger()
    drag(win.canvas, [(100, 100), (200, 150), (300, 120)])
    win.confirm = Asked(False)
    win.act_quit.trigger()
    assert win.isVisible() and "sketch not retrieved" in win.confirm.questions[0]
    win.confirm = Asked(True)
    win.act_quit.trigger()
    assert not win.isVisible()


def test_export_never_preselects_an_existing_file(qtbot, offline_window, tmp_path, monkeypatch):
    win = offline_window
    (tmp_path / "model.obj").write_text("o kept\n")
    win.settings.last_folder = tmp_path
    offered = []
    monkeypatch.setattr(
        QFileDialog, "getSaveFileName", lambda parent, title, start, f: offered.append(start) or ("", "")
    )
    assert not win.export_model()
    assert offered and not (tmp_path / offered[0]).exists() and offered[0].endswith(".obj")


def test_a_damaged_file_is_said_in_plain_words(qtbot, offline_window, tmp_path):
    from services.core import formats

    data = formats.export_point_cloud(np.random.default_rng(0).normal(size=(500, 3)), "ply")
    cut = tmp_path / "cut.ply"
    cut.write_bytes(data[: len(data) - 100])
    win = offline_window
    win.import_cloud(str(cut))
    qtbot.waitUntil(lambda: not win.runner.busy, timeout=60_000)
    text = win.banner.label.text()
    assert "cut.ply" in text and "cut short or damaged" in text and "ValueError" not in text, text


def test_turntable_about_any_up_axis_round_trips_through_a_camera():
    from clients.qt_client.camera_control import UP_AXES

    for axis in UP_AXES:
        for az, el, roll in ((33, -21, 0), (10, 90, 0), (120, 40, 30), (-70, -90, -45)):
            orbit = OrbitCamera(az, el, 3.1, (0.1, 0.2, 0.3), axis, roll)
            cam = orbit.camera(64, 64)
            assert abs(cam.direction @ np.asarray(cam.up)) < 1e-9  # the up vector never degenerates
            back = OrbitCamera.from_camera(cam, axis)
            assert back.same_view(orbit), (axis, az, el, roll, back)
    assert np.allclose(OrbitCamera(up_axis="+z").camera(8, 8).view_matrix()[1, :3], (0, 0, 1))
