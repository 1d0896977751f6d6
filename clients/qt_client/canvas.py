"""The canvas: the point cloud seen from the current camera, the model overlay, and the sketch.

Gestures: left-drag orbits in view mode (or with Ctrl/Alt in any mode), middle-drag or
Shift+left-drag pans, the wheel zooms. In brush mode left-drag draws, in eraser mode it erases.

The sketch is stored in the pixels of the view it was drawn at. Zoom and pan keep the
direction of view, so (orthographic) the sketch follows them exactly: one can zoom in to draw
detail and every stroke still lands in the sketch's own pixels. When the view turns away (orbit,
roll, a preset), the sketch is pinned: it stays where it was on screen, faded, and the status
bar says so (policy "pin"); with policy "ask" the canvas asks first whether to clear it.
Drawing more strokes goes back to the sketch's direction first, so a sketch never mixes two
views. The server's overlay image belongs to a view the same way and is shown only there;
elsewhere the aligned model is drawn from its own points.
"""

from __future__ import annotations

import time

import numpy as np
from PySide6.QtCore import QPointF, QRectF, Qt, Signal
from PySide6.QtGui import QColor, QImage, QPainter, QPainterPath, QPen, QTransform
from PySide6.QtWidgets import QMessageBox, QWidget

from . import point_raster
from .camera_control import OrbitCamera
from .settings import ASK, PIN
from .sketch_layer import SketchLayer, SketchState, SketchView, erase

VIEW, BRUSH, ERASER = "view", "brush", "eraser"
CLEAR, KEEP, CANCEL = "clear", "keep", "cancel"
CLOUD_RGB, MODEL_RGB = (30, 60, 140), (230, 120, 20)
AXES = (
    (np.array([1.0, 0, 0]), QColor(210, 40, 40), "x"),
    (np.array([0, 1.0, 0]), QColor(30, 160, 60), "y"),
    (np.array([0, 0, 1.0]), QColor(40, 80, 220), "z"),
)
ORBIT_MODIFIERS = Qt.KeyboardModifier.ControlModifier | Qt.KeyboardModifier.AltModifier
PINNED_NOTE = "The sketch stays pinned to the view it was drawn at; View > Back to sketch view (Ctrl+B) returns to it."


def view_transform(view: SketchView, width: int, height: int, orbit: OrbitCamera | None = None) -> QTransform:
    """A sketch view's pixels -> this canvas's pixels. At the sketch's direction (orbit None: its
    very camera) the two orthographic pictures differ by a zoom and a shift: three world points
    projected by both cameras give that map exactly. Elsewhere the sketch is pinned to the
    screen: only the canvas size is followed (pixels scale with the height, centred)."""
    if orbit is None or not orbit.same_direction(view.orbit):
        s = height / view.height
        return QTransform().translate(width / 2, height / 2).scale(s, s).translate(-view.width / 2, -view.height / 2)
    src_cam, dst_cam = view.camera(), orbit.camera(width, height)
    axes = src_cam.view_matrix()[:3, :3]
    world = np.asarray(view.orbit.target, dtype=np.float64) + np.vstack([np.zeros(3), axes[0], axes[1]])
    src, dst = src_cam.project(world)[0], dst_cam.project(world)[0]
    # dst = [x y 1] @ m: three correspondences, one exact affine map.
    m = np.linalg.solve(np.hstack([src, np.ones((3, 1))]), dst)
    return QTransform(m[0, 0], m[0, 1], m[1, 0], m[1, 1], m[2, 0], m[2, 1])


def transform_scale(t: QTransform) -> float:
    """How many canvas pixels one sketch pixel spans (the map is a similarity)."""
    return float(np.sqrt(abs(t.determinant()))) or 1.0


class Canvas(QWidget):
    view_changed = Signal()
    status = Signal(str)

    def __init__(self, sketch: SketchLayer, parent=None):
        super().__init__(parent)
        self.sketch = sketch
        self.sketch.changed.connect(self.update)
        self.orbit = OrbitCamera()
        self.cloud: np.ndarray | None = None  # normalised (N, 3)
        self.model_points: np.ndarray | None = None  # the aligned model's surface, normalised
        self.overlay: tuple[QImage, SketchView] | None = None
        self.show_axes = self.show_cloud = self.show_model = True
        self.mode = VIEW
        self.brush_size, self.eraser_size = 3, 16
        self.pin_policy = PIN
        self.ask_turn = self._ask_turn_dialog  # replaceable (tests)
        self.last_draw_ms = 0.0
        self._drag: str | None = None
        self._last = QPointF()
        self._live: list[tuple[float, float]] = []
        self._erasing: tuple[SketchState, SketchState] | None = None  # (before, working)
        self._pointer: QPointF | None = None
        self._cache: tuple[tuple, QImage] | None = None
        self.sketch_seconds = 0.0  # time spent drawing since the last retrieval
        self._stroke_started = 0.0
        self.setMouseTracking(True)
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)
        self.setMinimumSize(320, 240)
        self.setCursor(Qt.CursorShape.OpenHandCursor)

    # --- content ------------------------------------------------------------------------------
    def set_cloud(self, points: np.ndarray | None) -> None:
        self.cloud = None if points is None else np.ascontiguousarray(points, dtype=np.float64)
        self._invalidate()

    def set_model_points(self, points: np.ndarray | None) -> None:
        self.model_points = None if points is None else np.ascontiguousarray(points, dtype=np.float64)
        self._invalidate()

    def set_overlay(self, png: bytes | None, view: SketchView | None) -> None:
        image = QImage.fromData(png) if png else QImage()
        self.overlay = (image, view) if png and view and not image.isNull() else None
        self.update()

    def set_toggle(self, name: str, on: bool) -> None:
        setattr(self, f"show_{name}", bool(on))
        self._invalidate()

    def set_mode(self, mode: str) -> None:
        self.mode = mode
        self.setCursor(
            {
                VIEW: Qt.CursorShape.OpenHandCursor,
                BRUSH: Qt.CursorShape.CrossCursor,
                ERASER: Qt.CursorShape.BlankCursor,
            }[mode]
        )
        self.update()

    def _invalidate(self) -> None:
        self._cache = None
        self.update()

    # --- views --------------------------------------------------------------------------------
    def current_view(self) -> SketchView:
        return SketchView(self.orbit, max(1, self.width()), max(1, self.height()))

    def camera(self):
        return self.current_view().camera()

    def at_sketch_view(self) -> bool:
        """Looking the sketch's way: zoomed and panned or not, the sketch maps onto the canvas."""
        view = self.sketch.view
        return view is not None and self.orbit.same_direction(view.orbit)

    def sketch_transform(self, view: SketchView) -> QTransform:
        return view_transform(view, self.width(), self.height(), self.orbit)

    def set_orbit(self, orbit: OrbitCamera) -> None:
        if not orbit.same_view(self.orbit) or orbit.up_axis != self.orbit.up_axis:
            self.orbit = orbit
            self._invalidate()
            self.view_changed.emit()

    def turn(self, orbit: OrbitCamera) -> bool:
        """A user's change of view, under the pin policy; False when the user cancelled it."""
        if not self.sketch.is_empty() and self.at_sketch_view() and not orbit.same_direction(self.sketch.view.orbit):
            if self.pin_policy == ASK:
                answer = self.ask_turn()
                if answer == CANCEL:
                    return False
                if answer == CLEAR:
                    self.sketch.clear()
                    self.status.emit("Sketch cleared to turn the view (Undo brings it back).")
                else:
                    self.status.emit(PINNED_NOTE)
            else:
                self.status.emit(PINNED_NOTE)
        self.set_orbit(orbit)
        return True

    def reset_view(self) -> None:
        """The front view about the current up axis, at the default distance, centred."""
        self.turn(OrbitCamera(up_axis=self.orbit.up_axis))

    def set_up_axis(self, up_axis: str) -> None:
        self.turn(self.orbit.with_up(up_axis))

    def preset_view(self, name: str) -> None:
        self.turn(self.orbit.preset(name))

    def roll(self, degrees: float) -> None:
        self.turn(self.orbit.rolled(degrees))

    def back_to_sketch_view(self) -> bool:
        if self.sketch.view is None:
            return False
        self.set_orbit(self.sketch.view.orbit)
        return True

    def _ask_turn_dialog(self) -> str:
        box = QMessageBox(
            QMessageBox.Icon.Question,
            "Turn the view?",
            "The sketch belongs to this view. Turning the view keeps it pinned here.",
            parent=self,
        )
        clear = box.addButton("Clear sketch and turn", QMessageBox.ButtonRole.DestructiveRole)
        keep = box.addButton("Keep it pinned and turn", QMessageBox.ButtonRole.AcceptRole)
        box.addButton(QMessageBox.StandardButton.Cancel)
        box.exec()
        return {id(clear): CLEAR, id(keep): KEEP}.get(id(box.clickedButton()), CANCEL)

    # --- painting -----------------------------------------------------------------------------
    def render_scene(self, width: int, height: int) -> QImage:
        """The cloud and model points at the current camera (cached until the view changes)."""
        key = (self.orbit, width, height, self.show_cloud, self.show_model, id(self.cloud), id(self.model_points))
        if self._cache and self._cache[0] == key:
            return self._cache[1]
        t0 = time.perf_counter()
        camera = self.orbit.camera(width, height)
        buf = point_raster.new_buffer(width, height)
        if self.show_model and self.model_points is not None:
            point_raster.draw_points(buf, self.model_points, camera, MODEL_RGB, 1)
        if self.show_cloud and self.cloud is not None:
            point_raster.draw_points(buf, self.cloud, camera, CLOUD_RGB, 2 if len(self.cloud) > 20000 else 3)
        image = point_raster.to_qimage(buf)
        self.last_draw_ms = (time.perf_counter() - t0) * 1000
        self._cache = (key, image)
        return image

    def overlay_here(self) -> bool:
        return bool(self.overlay and self.show_model and self.orbit.same_view(self.overlay[1].orbit))

    def paintEvent(self, event):
        p = QPainter(self)
        p.setRenderHint(QPainter.RenderHint.Antialiasing)
        w, h = self.width(), self.height()
        p.fillRect(self.rect(), QColor("white"))
        if self.overlay_here():  # the server's picture of cloud + aligned model at this view
            image, view = self.overlay
            p.save()
            p.setTransform(view_transform(view, w, h))
            p.drawImage(QRectF(0, 0, view.width, view.height), image)
            p.restore()
        else:
            p.drawImage(0, 0, self.render_scene(w, h))
        if self.show_axes:
            self._paint_axes(p, h)
        self._paint_sketch(p, w, h)
        self._paint_pointer(p)
        p.end()

    def _paint_axes(self, p: QPainter, h: int) -> None:
        rot = self.orbit.camera(1, 1).view_matrix()[:3, :3]
        origin = QPointF(42, h - 42)
        for axis, colour, name in sorted(AXES, key=lambda a: (rot @ a[0])[2]):  # far axes first
            x, y, _ = rot @ axis
            end = origin + QPointF(x, -y) * 30
            p.setPen(QPen(colour, 2.5))
            p.drawLine(origin, end)
            p.drawText(end + QPointF(x, -y) * 8 - QPointF(3, -4), name)

    def _sketch_state(self) -> SketchState:
        return self._erasing[1] if self._erasing else self.sketch.state

    def _paint_sketch(self, p: QPainter, w: int, h: int) -> None:
        state = self._sketch_state()
        view = state.view if state.strokes else self.current_view()
        pinned_away = bool(state.strokes) and not self.orbit.same_direction(view.orbit)
        p.save()
        p.setTransform(view_transform(view, w, h, self.orbit))
        colour = QColor(20, 20, 20, 90 if pinned_away else 255)
        for s in state.strokes:
            self._stroke_path(p, s.points, s.width, colour)
        if self._live:
            width = self.brush_size / transform_scale(view_transform(self._drawing_view(), w, h, self.orbit))
            self._stroke_path(p, np.asarray(self._live, np.float32), width, QColor(20, 20, 20))
        p.restore()
        if pinned_away:
            p.setPen(QColor(120, 60, 0))
            p.drawText(QRectF(8, 6, w - 16, 20), Qt.AlignmentFlag.AlignLeft, "sketch pinned to its view (Ctrl+B)")

    @staticmethod
    def _stroke_path(p: QPainter, pts: np.ndarray, width: float, colour: QColor) -> None:
        pen = QPen(colour, width, Qt.PenStyle.SolidLine, Qt.PenCapStyle.RoundCap, Qt.PenJoinStyle.RoundJoin)
        p.setPen(pen)
        path = QPainterPath(QPointF(*pts[0]))
        for x, y in pts[1:]:
            path.lineTo(x, y)
        p.drawPath(path)

    def _paint_pointer(self, p: QPainter) -> None:
        if self.mode == ERASER and self._pointer is not None:
            r = self.eraser_size / 2
            p.setPen(QPen(QColor(200, 0, 0), 1.2))
            p.setBrush(Qt.BrushStyle.NoBrush)
            p.drawEllipse(self._pointer, r, r)

    # --- gestures -----------------------------------------------------------------------------
    def _to_sketch(self, pos: QPointF, view: SketchView) -> tuple[float, float]:
        inv, _ = self.sketch_transform(view).inverted()
        q = inv.map(pos)
        return q.x(), q.y()

    def mousePressEvent(self, e):
        pos, mods = e.position(), e.modifiers()
        self._last = pos
        left = e.button() == Qt.MouseButton.LeftButton
        if e.button() == Qt.MouseButton.MiddleButton or (left and mods & Qt.KeyboardModifier.ShiftModifier):
            self._drag = "pan"
        elif left and (self.mode == VIEW or mods & ORBIT_MODIFIERS):
            self._drag = "orbit"
            if self.mode == VIEW:
                self.setCursor(Qt.CursorShape.ClosedHandCursor)
        elif left and self.mode == BRUSH:
            self._begin_stroke(pos)
        elif left and self.mode == ERASER:
            self._begin_erase(pos)
        else:
            self._drag = None

    def _drawing_view(self) -> SketchView:
        """The view new strokes belong to: the sketch's, or the current one for a new sketch."""
        return self.sketch.view if not self.sketch.is_empty() else self.current_view()

    def _begin_stroke(self, pos: QPointF) -> None:
        if not self.sketch.is_empty() and not self.at_sketch_view():
            self.back_to_sketch_view()
            self.status.emit("Back at the sketch's view: a sketch belongs to one view (Clear starts a new one).")
        self._drag = "stroke"
        self._stroke_started = time.perf_counter()
        self._live = [self._to_sketch(pos, self._drawing_view())]
        self.update()

    def _begin_erase(self, pos: QPointF) -> None:
        if self.sketch.is_empty():
            self._drag = None
            return
        if not self.at_sketch_view():
            self.back_to_sketch_view()
            self.status.emit("Back at the sketch's view to erase.")
        self._drag = "erase"
        self._erasing = (self.sketch.state, self.sketch.state)
        self._erase_segment(pos, pos)

    def _erase_segment(self, a: QPointF, b: QPointF) -> None:
        before, working = self._erasing
        view = before.view
        radius = self.eraser_size / 2 / transform_scale(self.sketch_transform(view))
        path = np.array([self._to_sketch(a, view), self._to_sketch(b, view)], np.float32)
        self._erasing = (before, SketchState(erase(working.strokes, path, radius), view))
        self.update()

    def mouseMoveEvent(self, e):
        pos = e.position()
        self._pointer = pos
        d = pos - self._last
        if self._drag == "orbit":
            if not self.turn(self.orbit.orbit(d.x(), d.y())):
                self._drag = None
        elif self._drag == "pan":
            if not self.turn(self.orbit.pan(d.x(), d.y(), self.height())):
                self._drag = None
        elif self._drag == "stroke":
            self._live.append(self._to_sketch(pos, self._drawing_view()))
        elif self._drag == "erase":
            self._erase_segment(self._last, pos)
        self._last = pos
        self.update()

    def mouseReleaseEvent(self, e):
        if self._drag == "stroke" and self._live:
            self.sketch_seconds += time.perf_counter() - self._stroke_started
            view = self._drawing_view()
            points, self._live = self._live, []
            self.sketch.add_stroke(points, self.brush_size / transform_scale(self.sketch_transform(view)), view)
        elif self._drag == "erase" and self._erasing:
            before, after = self._erasing
            self._erasing = None
            if len(after.strokes) != len(before.strokes) or any(
                a is not b for a, b in zip(after.strokes, before.strokes, strict=True)
            ):
                self.sketch.commit(after, "erase", before=before)
        if self.mode == VIEW:
            self.setCursor(Qt.CursorShape.OpenHandCursor)
        self._drag = None
        self.update()

    def wheelEvent(self, e):
        steps = e.angleDelta().y() / 120.0
        if steps:
            self.turn(self.orbit.zoom(steps))
        e.accept()

    def leaveEvent(self, e):
        self._pointer = None
        self.update()
