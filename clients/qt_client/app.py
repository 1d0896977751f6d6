"""The desktop client's main window, and `cloudsketch qt` / `cloudsketch-qt`.

A thin client: the canvas and the sketch live here, every step of the loop is a call to the
session service made off the UI thread (workflow.py, workers.py). The window only wires
actions to steps and results to widgets.
"""

from __future__ import annotations

import argparse
import contextlib
import getpass
import os
import signal
import sys
import threading
from pathlib import Path

from PySide6.QtCore import QEvent, QObject, Qt, QTimer
from PySide6.QtGui import QAction, QActionGroup, QKeySequence
from PySide6.QtWidgets import (
    QApplication,
    QDockWidget,
    QFileDialog,
    QFrame,
    QHBoxLayout,
    QInputDialog,
    QLabel,
    QMainWindow,
    QMessageBox,
    QProgressBar,
    QPushButton,
    QSpinBox,
    QToolBar,
    QVBoxLayout,
    QWidget,
)

from . import add_arguments
from .camera_control import ROLL_STEP, UP_AXES, OrbitCamera, auto_up_axis
from .canvas import BRUSH, ERASER, VIEW, Canvas
from .cloud_io import FILE_FILTER
from .help_sheet import ShortcutSheet
from .panels import HistoryList, HitStrip, ModelInfo
from .settings import ASK, AUTO, PIN, Settings
from .sketch_check import sketch_problem
from .sketch_layer import SketchLayer
from .workers import CancellableSessionClient, Runner
from .workflow import EXPORT_FORMATS, Workflow

EXPORT_FILTER = "Wavefront OBJ (*.obj);;Stanford PLY (*.ply);;glTF binary (*.glb)"
CALL_TIMEOUT_S = 120.0
TOOL_PANEL_WIDTH = 96  # fixed: the panel never follows its buttons' text, so the canvas never moves
HITS_LABEL = "Hits by sketch similarity (click one to align it to the cloud)"
FUSED_LABEL = "Hits by similarity fused with ICP fit to the cloud, so not in score order (click one to align it)"


def _fill(container, actions) -> None:
    """Adds actions to a menu or toolbar; None is a separator."""
    for act in actions:
        if act is None:
            container.addSeparator()
        else:
            container.addAction(act)


def _unique_path(path: Path) -> Path:
    """path, or path with -2, -3 ... before its suffix: a name that no file has yet."""
    n = 2
    candidate = path
    while candidate.exists():
        candidate = path.with_name(f"{path.stem}-{n}{path.suffix}")
        n += 1
    return candidate


class ErrorBanner(QFrame):
    """A failed call's message over the top of the canvas, until dismissed or the next call: never
    modal, so an error cannot block the window (or a test), and floating over the canvas rather
    than in the layout, so showing it never moves the canvas under the pen."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setAutoFillBackground(True)
        self.setStyleSheet("ErrorBanner { background: #fde2e1; border: 1px solid #e0a09c; }")
        row = QHBoxLayout(self)
        row.setContentsMargins(8, 4, 8, 4)
        self.label = QLabel()
        self.label.setWordWrap(True)
        self.label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        close = QPushButton("Dismiss")
        close.clicked.connect(self.hide)
        row.addWidget(self.label, 1)
        row.addWidget(close)
        self.hide()

    def show_message(self, text: str) -> None:
        self.label.setText(text)
        self.place()
        self.show()
        self.raise_()

    def place(self) -> None:
        host = self.parentWidget()
        if host is not None:
            width = max(100, host.width() - 16)
            self.setGeometry(8, 8, width, self.heightForWidth(width) if self.hasHeightForWidth() else 0)
            self.adjustSize()
            self.setFixedWidth(width)


class _FollowResize(QObject):
    """Keeps the banner across the canvas's top when the canvas is resized."""

    def __init__(self, banner: ErrorBanner):
        super().__init__(banner)
        self.banner = banner

    def eventFilter(self, obj, event):
        if event.type() == QEvent.Type.Resize and self.banner.isVisible():
            self.banner.place()
        return False


class MainWindow(QMainWindow):
    def __init__(
        self, server: str, token: str, settings: Settings | None = None, remember_server: bool = True, tls=None
    ):
        super().__init__()
        self.settings = settings or Settings()
        self.server, self.token, self.remember_server, self.tls = server, token, remember_server, tls
        self.sketch = SketchLayer(self)
        self.canvas = Canvas(self.sketch)
        self.runner = Runner(self)
        self.workflow = Workflow(
            self.runner,
            CancellableSessionClient(server, token, CALL_TIMEOUT_S, tls),
            mesh_samples=self.settings.mesh_sample_points,
            parent=self,
        )
        self.banner = ErrorBanner(self.canvas)
        self.canvas.installEventFilter(_FollowResize(self.banner))
        self.hits_label = QLabel(HITS_LABEL)
        self.hit_strip = HitStrip()
        self.history = HistoryList()
        self.info = ModelInfo()
        self.camera_label = QLabel()
        self.progress = QProgressBar()
        self.stage_label = QLabel()
        self.cancel_button = QPushButton("Cancel")
        self.confirm = self._confirm_dialog  # replaceable (tests)
        self._chosen_hit = -1
        self._exported: tuple[int, str] | None = None  # (iteration, model) last exported
        self._sheet: ShortcutSheet | None = None
        self._build_layout()
        self._build_actions()
        self._connect()
        self._restore()
        self._update_camera_label()
        self._update_actions()
        self.canvas.setFocus()  # single-key tool shortcuts (V, B, E) go to the canvas, not a spin box

    # --- construction ---------------------------------------------------------------------------
    def _build_layout(self) -> None:
        self.setWindowTitle(f"cloudsketch — {self.server}")
        central = QWidget()
        col = QVBoxLayout(central)
        col.setContentsMargins(4, 4, 4, 4)
        col.addWidget(self.canvas, 1)
        col.addWidget(self.hits_label)
        col.addWidget(self.hit_strip)
        self.setCentralWidget(central)
        side = QWidget()
        side_col = QVBoxLayout(side)
        side_col.addWidget(self.info)
        side_col.addWidget(QLabel("History (select an iteration to go back to it)"))
        side_col.addWidget(self.history, 1)
        dock = QDockWidget("Session", self)
        dock.setObjectName("session-dock")
        dock.setWidget(side)
        self.addDockWidget(Qt.DockWidgetArea.RightDockWidgetArea, dock)
        self.progress.setRange(0, 0)  # busy mode: no percentage, just motion
        self.progress.setMaximumWidth(140)
        self.progress.hide()
        self.stage_label.hide()
        self.cancel_button.hide()
        self.camera_label.setStyleSheet("font-family: monospace;")
        bar = self.statusBar()
        bar.addPermanentWidget(self.stage_label)
        bar.addPermanentWidget(self.progress)
        bar.addPermanentWidget(self.cancel_button)
        bar.addPermanentWidget(self.camera_label)

    def _action(
        self, text: str, slot, shortcut=None, tip: str = "", checkable: bool = False, checked: bool = False
    ) -> QAction:
        a = QAction(text, self)
        if shortcut is not None:
            a.setShortcut(QKeySequence(shortcut))
            tip = f"{tip} ({a.shortcut().toString()})" if tip else ""
        a.setToolTip(tip or text)
        a.setStatusTip(tip or text)
        a.setCheckable(checkable)
        if checkable:
            a.setChecked(checked)
            a.toggled.connect(slot)
        else:
            a.triggered.connect(lambda _=False: slot())
        self.addAction(a)  # shortcuts work wherever the focus is
        return a

    def _build_actions(self) -> None:
        a = self._action
        self.act_import = a(
            "&Import point cloud…",
            self.import_cloud,
            QKeySequence.StandardKey.Open,
            "Open a point cloud (ply, pcd, xyz) or a mesh to sample (off, obj, ply)",
        )
        self.act_export = a("&Export model…", self.export_model, "Ctrl+S", "Save the aligned model (obj, ply, glb)")
        self.act_quit = a("&Quit", self.close, QKeySequence.StandardKey.Quit)
        self.act_retrieve = a("&Retrieve", self.retrieve, "Ctrl+R", "Find the models that match the sketch")
        self.act_align = a("&Align (ICP)", self.align, "Ctrl+L", "Align the selected hit to the cloud with ICP")
        self.act_contours = a(
            "Extract &contours",
            self.extract_contours,
            "Ctrl+E",
            "Replace the sketch with the aligned model's contours, to edit",
        )
        self.act_cancel = a("Cancel", self.runner.cancel, "Esc", "Cancel the running call")
        # Undo and Redo keep their text (what they would undo goes in the tooltip), so the tool
        # panel's buttons keep their width; each key sequence is bound once (a key bound twice is
        # ambiguous to Qt, and then does nothing).
        stack = self.sketch.undo_stack
        self.act_undo = a("&Undo", stack.undo, None, "Undo the last sketch edit")
        self.act_undo.setShortcuts(_keys("Ctrl+Z"))
        self.act_redo = a("&Redo", stack.redo, None, "Redo the sketch edit undone last")
        self.act_redo.setShortcuts(_keys("Ctrl+Shift+Z", "Ctrl+Y"))
        stack.canUndoChanged.connect(self.act_undo.setEnabled)
        stack.canRedoChanged.connect(self.act_redo.setEnabled)
        stack.undoTextChanged.connect(lambda t: self._tip(self.act_undo, f"Undo {t}" if t else "Undo"))
        stack.redoTextChanged.connect(lambda t: self._tip(self.act_redo, f"Redo {t}" if t else "Redo"))
        self.act_undo.setEnabled(False)
        self.act_redo.setEnabled(False)
        self.act_clear = a("C&lear sketch", self.sketch.clear, "Ctrl+Delete", "Remove every stroke (undoable)")
        self.act_reset = a("Reset &view", self.canvas.reset_view, "Home", "Back to the front view")
        self.act_front = a("&Front view", lambda: self.canvas.preset_view("front"), "1", "Look from the front, level")
        self.act_side = a("&Side view", lambda: self.canvas.preset_view("side"), "3", "Look from the right side, level")
        self.act_top = a("&Top view", lambda: self.canvas.preset_view("top"), "7", "Look down the up axis")
        self.act_roll_left = a(
            "Roll &left", lambda: self.canvas.roll(ROLL_STEP), "[", f"Turn the picture {ROLL_STEP:g}° anticlockwise"
        )
        self.act_roll_right = a(
            "Roll &right", lambda: self.canvas.roll(-ROLL_STEP), "]", f"Turn the picture {ROLL_STEP:g}° clockwise"
        )
        ups = QActionGroup(self)
        self.up_actions = {}
        for axis in (AUTO, *UP_AXES):
            text = "Auto (from the cloud's shape and file format)" if axis == AUTO else f"{axis.upper()} up"
            act = a(text, lambda on, axis=axis: on and self.set_up_axis(axis), None, "", True, axis == AUTO)
            ups.addAction(act)
            self.up_actions[axis] = act
        self.act_sketch_view = a(
            "&Back to sketch view",
            self.canvas.back_to_sketch_view,
            "Ctrl+B",
            "Turn the view back to the one the sketch was drawn at",
        )
        self.act_axes = a("Show &axes", lambda on: self.canvas.set_toggle("axes", on), "Ctrl+1", "", True, True)
        self.act_cloud = a(
            "Show point &cloud", lambda on: self.canvas.set_toggle("cloud", on), "Ctrl+2", "", True, True
        )
        self.act_model = a("Show &model", lambda on: self.canvas.set_toggle("model", on), "Ctrl+3", "", True, True)
        self.act_ask = a(
            "Ask before turning a sketched view",
            self._set_pin_policy,
            None,
            "Otherwise the sketch stays pinned to its view",
            True,
            self.settings.pin_policy == ASK,
        )
        self.act_server = a("Server address…", self.ask_server, None, "The session service HOST:PORT")
        modes = QActionGroup(self)
        self.act_view = a("&View (orbit)", lambda on: on and self.set_mode(VIEW), "V", "Drag to orbit", True, True)
        self.act_brush = a("&Brush", lambda on: on and self.set_mode(BRUSH), "B", "Drag to draw", True)
        self.act_eraser = a("&Eraser", lambda on: on and self.set_mode(ERASER), "E", "Drag to erase", True)
        for act in (self.act_view, self.act_brush, self.act_eraser):
            modes.addAction(act)
        self.brush_spin = self._spin(1, 30, self.settings.brush_size, "Brush size (px)")
        self.eraser_spin = self._spin(2, 120, self.settings.eraser_size, "Eraser size (px)")
        self.canvas.brush_size, self.canvas.eraser_size = self.brush_spin.value(), self.eraser_spin.value()

        self.act_shortcuts = a("&Shortcuts", self.show_shortcuts, QKeySequence.StandardKey.HelpContents)
        menus = {
            "&File": (self.act_import, self.act_export, None, self.act_quit),
            "&Edit": (self.act_undo, self.act_redo, self.act_clear),
            "&View": (
                self.act_reset,
                self.act_front,
                self.act_side,
                self.act_top,
                self.act_roll_left,
                self.act_roll_right,
                self.act_sketch_view,
                None,
                self.act_axes,
                self.act_cloud,
                self.act_model,
            ),
            "&Sketch": (self.act_view, self.act_brush, self.act_eraser),
            "&Model": (self.act_retrieve, self.act_align, self.act_contours, None, self.act_cancel),
            "Se&ttings": (self.act_server, self.act_ask),
            "&Help": (self.act_shortcuts,),
        }
        self.menus = list(menus.items())
        for title, acts in menus.items():
            menu = self.menuBar().addMenu(title)
            _fill(menu, acts)
            if title == "Se&ttings":
                _fill(menu.addMenu("&Up axis"), self.up_actions.values())
        main = self.addToolBar("Model")
        main.setObjectName("model-toolbar")
        _fill(
            main,
            (
                self.act_import,
                self.act_retrieve,
                self.act_align,
                self.act_contours,
                self.act_export,
                None,
                self.act_reset,
                self.act_sketch_view,
                None,
                self.act_axes,
                self.act_cloud,
                self.act_model,
            ),
        )
        tools = QToolBar("Sketch")  # on the left, as drawing tools' palettes are
        tools.setObjectName("sketch-toolbar")
        tools.setOrientation(Qt.Orientation.Vertical)
        tools.setFixedWidth(TOOL_PANEL_WIDTH)
        tools.setMovable(False)
        self.addToolBar(Qt.ToolBarArea.LeftToolBarArea, tools)
        _fill(tools, (self.act_view, self.act_brush, self.act_eraser))
        for widget in (QLabel("brush"), self.brush_spin, QLabel("eraser"), self.eraser_spin):
            tools.addWidget(widget)
        _fill(tools, (None, self.act_undo, self.act_redo, self.act_clear))
        self._server_actions = (
            self.act_import,
            self.act_export,
            self.act_retrieve,
            self.act_align,
            self.act_contours,
            self.act_server,
        )

    @staticmethod
    def _tip(act: QAction, text: str) -> None:
        keys = act.shortcut().toString()
        act.setToolTip(f"{text} ({keys})" if keys else text)
        act.setStatusTip(text)

    def _spin(self, lo: int, hi: int, value: int, tip: str) -> QSpinBox:
        spin = QSpinBox()
        spin.setRange(lo, hi)
        spin.setValue(min(hi, max(lo, value)))
        spin.setSuffix(" px")
        spin.setToolTip(tip)
        spin.setMaximumWidth(84)
        spin.setFocusPolicy(Qt.FocusPolicy.ClickFocus)
        return spin

    def _connect(self) -> None:
        c, w = self.canvas, self.workflow
        c.pin_policy = self.settings.pin_policy
        c.view_changed.connect(self._update_camera_label)
        c.view_changed.connect(lambda: setattr(w, "up_axis", c.orbit.up_axis))  # views read back turn about it
        c.status.connect(lambda text: self.statusBar().showMessage(text, 8000))
        self.sketch.changed.connect(self._update_actions)
        self.brush_spin.valueChanged.connect(self._set_brush)
        self.eraser_spin.valueChanged.connect(self._set_eraser)
        self.cancel_button.clicked.connect(self.runner.cancel)
        self.runner.busy_changed.connect(self._on_busy)
        self.runner.stage_changed.connect(self.stage_label.setText)
        self.runner.failed.connect(self._on_failed)
        self.runner.cancelled.connect(lambda label: self.statusBar().showMessage(f"Cancelled: {label}", 8000))
        self.runner.too_late.connect(
            lambda label: self.statusBar().showMessage(
                f"Too late to cancel {label}: the server has done it; its result is shown", 10000
            )
        )
        self.hit_strip.chosen.connect(self.choose)
        self.history.revert_requested.connect(self.revert)
        w.session_changed.connect(self._on_session)
        w.cloud_loaded.connect(self._on_cloud)
        w.hits_ready.connect(self._on_hits)
        w.aligned.connect(self._on_aligned)
        w.contours_ready.connect(self._on_contours)
        w.iterations_ready.connect(self._on_iterations)
        w.exported.connect(self._on_exported)
        w.settled.connect(self._on_settled)

    def _restore(self) -> None:
        geometry, state = self.settings.geometry(), self.settings.window_state()
        if geometry is None or not self.restoreGeometry(geometry):
            self.resize(1280, 860)
        if state is not None:
            self.restoreState(state)

    # --- small slots ----------------------------------------------------------------------------
    def set_mode(self, mode: str) -> None:
        self.canvas.set_mode(mode)
        {VIEW: self.act_view, BRUSH: self.act_brush, ERASER: self.act_eraser}[mode].setChecked(True)

    def _set_brush(self, value: int) -> None:
        self.canvas.brush_size = value
        self.settings.brush_size = value

    def _set_eraser(self, value: int) -> None:
        self.canvas.eraser_size = value
        self.canvas.update()
        self.settings.eraser_size = value

    def set_up_axis(self, axis: str) -> None:
        """AUTO: from the cloud's shape and file format (again at every import); else that axis, kept."""
        self.settings.up_axis = axis
        self.up_actions[axis].setChecked(True)
        chosen = auto_up_axis(self.canvas.cloud, self.workflow.up_convention) if axis == AUTO else axis
        if chosen != self.canvas.orbit.up_axis:
            self.canvas.set_up_axis(chosen)
            self.statusBar().showMessage(f"Up axis {chosen.upper()}: the view turns about it", 8000)

    def _set_pin_policy(self, ask: bool) -> None:
        self.canvas.pin_policy = ASK if ask else PIN
        self.settings.pin_policy = self.canvas.pin_policy

    def _update_camera_label(self) -> None:
        self.camera_label.setText(self.canvas.orbit.describe())

    def _update_actions(self) -> None:
        busy = self.runner.busy
        for act in self._server_actions:
            act.setEnabled(not busy)
        w = self.workflow
        has_session = w.session_id is not None
        self.act_retrieve.setEnabled(not busy)  # an empty or too small sketch: retrieve() says why
        self.act_align.setEnabled(not busy and bool(w.hits.get(w.current)))
        chosen = w.current in w.alignments and bool(w.alignments[w.current].model_id)
        self.act_contours.setEnabled(not busy and chosen)
        self.act_export.setEnabled(not busy and has_session and chosen)
        self.act_cancel.setEnabled(busy)
        self.history.setEnabled(not busy)
        self.hit_strip.setEnabled(not busy)

    def _on_busy(self, busy: bool, label: str) -> None:
        self.progress.setVisible(busy)
        self.stage_label.setVisible(busy)
        self.stage_label.setText("")
        self.cancel_button.setVisible(busy)
        if busy:
            self.banner.hide()
            self.statusBar().showMessage(f"{label}…")
        self._update_actions()

    def _on_failed(self, label: str, message: str) -> None:
        self.banner.show_message(f"{label} failed. {message}")
        self.statusBar().showMessage(f"{label} failed (your sketch is unchanged)", 15000)

    def show_error(self, message: str) -> None:
        self.banner.show_message(message)

    def _confirm_dialog(self, title: str, text: str, yes: str) -> bool:
        box = QMessageBox(QMessageBox.Icon.Question, title, text, parent=self)
        go = box.addButton(yes, QMessageBox.ButtonRole.AcceptRole)
        box.addButton(QMessageBox.StandardButton.Cancel)
        box.exec()
        return box.clickedButton() is go

    def show_shortcuts(self) -> ShortcutSheet:
        if self._sheet is not None:  # made afresh: action texts change ("Retrieve again")
            self._sheet.close()
            self._sheet.deleteLater()
        self._sheet = ShortcutSheet(self.menus, self)
        self._sheet.show()
        self._sheet.raise_()
        return self._sheet

    # --- what would be lost -----------------------------------------------------------------------
    def _sketch_unretrieved(self) -> bool:
        w = self.workflow
        return not self.sketch.is_empty() and w.sketches.get(w.current) != self.sketch.state

    def _model_unexported(self) -> bool:
        a = self.workflow.alignments.get(self.workflow.current)
        return bool(a and a.model_id) and self._exported != (a.iteration, a.model_id)

    def unsaved_work(self, with_session: bool = False) -> str:
        """What leaving would lose, in words ("" when nothing); with_session: leaving the session too."""
        parts = []
        if self._model_unexported():
            parts.append("an aligned model that is not exported")
        if self._sketch_unretrieved():
            parts.append("a sketch not retrieved with")
        if with_session and self.workflow.iteration_count and not parts:
            parts.append(f"a session of {self.workflow.iteration_count} iterations")
        return " and ".join(parts)

    # --- the loop -------------------------------------------------------------------------------
    def import_cloud(self, path: str | None = None) -> bool:
        """A new cloud starts a new session: the old session, its sketch and its view are left."""
        work = self.unsaved_work(with_session=True)
        if work and not self.confirm(
            "Replace the session?",
            f"Importing another cloud starts a new session and clears the sketch; this one has {work}.",
            "Import and replace",
        ):
            return False
        if path is None:
            path, _ = QFileDialog.getOpenFileName(self, "Import point cloud", self.settings.last_folder, FILE_FILTER)
            if not path:
                return False
        self.settings.last_folder = str(Path(path).parent)
        return self.workflow.import_cloud(Path(path))

    def retrieve(self) -> bool:
        problem = sketch_problem(self.sketch.state)
        if problem:
            self.show_error(problem)
            return False
        w = self.workflow
        if w.current in w.hits and w.sketches.get(w.current) == self.sketch.state:
            # The same sketch again would only add a duplicate iteration with the same hits.
            self._on_hits(w.current, w.hits[w.current])
            self.statusBar().showMessage(
                f"The sketch has not changed since iteration #{w.current}: its hits are shown "
                "(change the sketch to retrieve again)",
                10000,
            )
            return False
        self.banner.hide()
        return w.retrieve(self.sketch.view, self.sketch.to_proto(), self.canvas.sketch_seconds, self.sketch.state)

    def choose(self, hit_index: int) -> bool:
        self._chosen_hit = hit_index
        return self.workflow.choose(hit_index)

    def align(self) -> bool:
        row = self.hit_strip.currentRow()
        return self.choose(row if row >= 0 else max(0, self._chosen_hit))

    def extract_contours(self) -> bool:
        return self.workflow.extract_contours()

    def revert(self, iteration: int) -> bool:
        return self.workflow.revert(iteration)

    def export_model(self, path: str | None = None) -> bool:
        if path is None:
            a = self.workflow.alignments.get(self.workflow.current)
            name = (a.model_id.replace("/", "_") if a and a.model_id else "model") + ".obj"
            start = str(_unique_path(Path(self.settings.last_folder) / name))  # never an existing file
            path, chosen_filter = QFileDialog.getSaveFileName(self, "Export model", start, EXPORT_FILTER)
            if not path:
                return False
            if Path(path).suffix.lower().lstrip(".") not in EXPORT_FORMATS:  # no suffix typed: the filter's
                path += "." + next((f for f in EXPORT_FORMATS if f"*.{f}" in chosen_filter), "obj")
        fmt = Path(path).suffix.lower().lstrip(".")
        if fmt not in EXPORT_FORMATS:
            self.show_error(f"Export as obj, ply or glb (not .{fmt}).")
            return False
        self.settings.last_folder = str(Path(path).parent)
        return self.workflow.export(Path(path), fmt)

    def ask_server(self) -> None:
        text, ok = QInputDialog.getText(self, "Server", "Session service address (HOST:PORT):", text=self.server)
        if ok and text.strip():
            self.connect_to(text.strip())

    def connect_to(self, server: str) -> None:
        self.server = server
        self.workflow.set_client(CancellableSessionClient(server, self.token, CALL_TIMEOUT_S, self.tls))
        if self.remember_server:
            self.settings.server = server
        self.setWindowTitle(f"cloudsketch — {server}")
        self.info.session.setText("none (import a point cloud)")
        self.hit_strip.clear()
        self.history.clear()
        self.statusBar().showMessage(f"Connected to {server}; import a point cloud to start a session", 8000)
        self._update_actions()

    # --- results --------------------------------------------------------------------------------
    def _on_session(self, info) -> None:
        self.info.session.setText(info.session_id[:12])
        self.info.cloud.setText(f"{info.cloud_points} points" if info.cloud_points else "none (retrieval only)")
        self._update_actions()

    def _on_cloud(self, points, description: str) -> None:
        # Nothing of the old cloud carries over: its sketch (and the view it is pinned to), its
        # model, its hits. The view starts at the front about the new cloud's up axis.
        self.sketch.reset()
        self.canvas.sketch_seconds = 0.0
        self.canvas.set_cloud(points)
        self.canvas.set_model_points(None)
        self.canvas.set_overlay(None, None)
        axis = self.settings.up_axis
        up = auto_up_axis(points, self.workflow.up_convention) if axis == AUTO else axis
        self.canvas.set_orbit(OrbitCamera(up_axis=up))
        self.hit_strip.clear()
        self.hits_label.setText(HITS_LABEL)
        self.history.clear()
        self.info.set_alignment()
        self.info.iteration.setText("-")
        self._exported = None
        self.act_retrieve.setText("&Retrieve")
        self.statusBar().showMessage(
            f"Imported {description}; up axis {up.upper()} ({'from its shape and format' if axis == AUTO else 'set'}). "
            "Turn it to a view that shows its shape (1 front, 3 side, 7 top), then sketch",
            10000,
        )

    def _on_hits(self, iteration: int, hits) -> None:
        self.hit_strip.set_hits(hits)
        fused = any(h.fit_error > 0 for h in hits)
        self.hits_label.setText(FUSED_LABEL if fused else HITS_LABEL)
        self.canvas.sketch_seconds = 0.0
        self.info.iteration.setText(str(iteration))
        if iteration not in self.workflow.alignments:  # nothing chosen here yet: no model from before
            self.info.set_alignment()
            self.canvas.set_overlay(None, None)
            self.canvas.set_model_points(None)
        self.statusBar().showMessage(f"{len(hits)} hits; click one to align it to the cloud", 10000)
        self._update_actions()

    def _restore_sketch(self, iteration: int) -> bool:
        """After a revert: that iteration's sketch, to edit again (undoable)."""
        state = self.workflow.sketches.get(iteration)
        if state is None or state == self.sketch.state:
            return False
        self.sketch.replace(state.strokes, state.view, f"go back to #{iteration}")
        return True

    def _on_aligned(self, a) -> None:
        if a.reverted:
            restored = self._restore_sketch(a.iteration)
        self._show_alignment(a)
        if a.reverted:
            what = f"{a.model_id}: fitness {a.fitness:.3f}, RMSE {a.rmse:.4f}" if a.model_id else "no model chosen"
            sketch = "its sketch is back (Undo returns to yours)" if restored else "the sketch is unchanged"
            self.statusBar().showMessage(f"Reverted to #{a.iteration} ({what}); {sketch}", 10000)

    def _show_alignment(self, a) -> None:
        self.info.iteration.setText(str(a.iteration))
        if not a.model_id:
            self.info.set_alignment()
            self.canvas.set_overlay(None, None)
            self.canvas.set_model_points(None)
            return
        self.info.set_alignment(a.model_id, a.fitness, a.rmse)
        self.hit_strip.mark_chosen(a.hit_index)
        self.canvas.set_model_points(a.model_points)
        self.canvas.set_overlay(a.overlay_png, a.view)
        if a.view is not None:  # the overlay belongs to the sketch's view: show it there
            self.canvas.set_orbit(a.view.orbit)
        self.statusBar().showMessage(f"Aligned {a.model_id}: fitness {a.fitness:.3f}, RMSE {a.rmse:.4f}", 10000)
        self._update_actions()

    def _on_settled(self, iteration: int) -> None:
        if iteration < 0:
            self.statusBar().showMessage("Cancelled: the server stored nothing", 10000)
        else:
            text = f"Too late to cancel: the server had stored iteration #{iteration} already; it is shown"
            self.statusBar().showMessage(text, 10000)

    def _on_exported(self, path: str, model: str) -> None:
        self._exported = (self.workflow.current, model)
        self.statusBar().showMessage(f"Exported {model} to {path} (in the cloud's coordinates and units)", 15000)

    def _on_contours(self, strokes, view) -> None:
        self.sketch.replace(strokes, view, "extract contours")
        self.canvas.set_orbit(view.orbit)
        self.act_retrieve.setText("&Retrieve again")
        self.statusBar().showMessage(
            f"{len(strokes)} contour strokes replace the sketch: erase, redraw, retrieve "
            "again (Undo restores your sketch)",
            10000,
        )

    def _on_iterations(self, response) -> None:
        self.history.set_iterations(response)
        self._update_actions()

    # --- lifetime -------------------------------------------------------------------------------
    def closeEvent(self, event) -> None:
        work = self.unsaved_work()
        if work and not self.confirm("Quit?", f"Quitting leaves {work}.", "Quit"):
            event.ignore()
            return
        self.settings.save_window(self.saveGeometry(), self.saveState())
        self.runner.cancel()  # the call is cancelled on the wire: nothing to wait for but the thread
        self.runner.wait(1000)
        if self.workflow.client is not None:
            self.workflow.client.close()
        super().closeEvent(event)


def _keys(*keys: str) -> list[QKeySequence]:
    """Explicit sequences, not the platform's standard keys: those differ by platform and may
    repeat one given here, and a sequence bound twice is ambiguous to Qt (and then does nothing)."""
    return [QKeySequence(k) for k in keys]


@contextlib.contextmanager
def quit_on_sigterm(app: QApplication):
    """SIGTERM (and SIGINT) end the event loop like closing the window, so what run() started
    (the embedded services, their private Redis) is stopped on the way out; before the loop runs
    (the services starting) they raise SystemExit, which unwinds the same way. Python runs its
    signal handlers only between bytecodes, so a timer hands it the thread now and then."""
    looping = []
    QTimer.singleShot(0, lambda: looping.append(True))  # runs once exec() has started

    def stop(signum, _frame):
        if not looping:
            raise SystemExit(128 + signum)
        for w in QApplication.topLevelWidgets():
            if isinstance(w, MainWindow):
                w.confirm = lambda *a: True  # a signal asks no one
        app.quit()

    if threading.current_thread() is not threading.main_thread():  # only the main thread gets signals
        yield
        return
    before = {s: signal.signal(s, stop) for s in (signal.SIGTERM, signal.SIGINT)}
    timer = QTimer(app)
    timer.timeout.connect(lambda: None)
    timer.start(200)
    try:
        yield
    finally:
        timer.stop()
        for s, handler in before.items():
            signal.signal(s, handler)


# --- command line -------------------------------------------------------------------------------
def _token(settings: Settings, given: str | None) -> str:
    """--token, else CLOUDSKETCH_TOKEN, else the one given last time ("" when none: the server says so)."""
    token = given or os.environ.get("CLOUDSKETCH_TOKEN")
    if token:
        settings.q.setValue("token", token)  # kept: sessions stay the user's between runs
    return str(token or settings.q.value("token") or "")


def run(
    server: str | None = None,
    embedded: bool = False,
    token: str | None = None,
    settings: Settings | None = None,
    ca: Path | None = None,
) -> int:
    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setApplicationName("cloudsketch")
    settings = settings or Settings()
    with quit_on_sigterm(app):
        return _run(app, server, embedded, token, settings, ca)


def _run(app, server, embedded, token, settings, ca) -> int:
    from services.core.tls import ClientTls

    if embedded:
        from clients.cli.up import running_stack
        from simulation.demo_database import ensure_database

        print("starting the services (the first run builds the demo database: a few minutes) ...", flush=True)
        with running_stack(*ensure_database(None, progress=lambda m: print(m, flush=True))) as stack:
            window = MainWindow(
                stack.addresses["session"],
                token or stack.token_for(getpass.getuser()),
                settings,
                remember_server=False,
                tls=stack.tls,
            )
            window.show()
            print(f"window open; the session service listens at {window.server}", flush=True)
            return app.exec()
    token = _token(settings, token)
    window = MainWindow(server or settings.server, token, settings, tls=ClientTls.from_env(ca))
    window.show()
    return app.exec()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="cloudsketch-qt", description="The cloudsketch desktop client")
    add_arguments(p)
    args = p.parse_args(argv)
    return run(args.server, args.embedded, args.token, ca=args.ca)
