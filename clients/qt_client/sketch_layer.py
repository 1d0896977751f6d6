"""The sketch: polylines in the pixels of the view they were drawn at, with undo and redo.

A sketch belongs to one view (an OrbitCamera and the canvas size at the first stroke): it is
what the services need to relate the drawing to the cloud. Every edit replaces the whole state
(strokes + view) through a QUndoStack command, so undo also restores the view of a sketch that
"Extract contours" replaced. Strokes stay polylines: they go to the server as a Strokes message
and can be rasterised to PNG.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from PySide6.QtCore import QObject, Signal
from PySide6.QtGui import QUndoCommand, QUndoStack

from cloudsketch.v1 import common_pb2

from .camera_control import OrbitCamera


@dataclass(frozen=True)
class SketchView:
    orbit: OrbitCamera
    width: int
    height: int

    def camera(self):
        return self.orbit.camera(self.width, self.height)


@dataclass(frozen=True, eq=False)
class Stroke:
    points: np.ndarray  # (N, 2) float32 pixels, x right, y down
    width: float = 3.0


@dataclass(frozen=True)
class SketchState:
    strokes: tuple = ()
    view: SketchView | None = field(default=None)


class _SetState(QUndoCommand):
    def __init__(self, layer: SketchLayer, before: SketchState, after: SketchState, text: str):
        super().__init__(text)
        self.layer, self.before, self.after = layer, before, after

    def redo(self):
        self.layer._set(self.after)

    def undo(self):
        self.layer._set(self.before)


class SketchLayer(QObject):
    changed = Signal()

    def __init__(self, parent=None, undo_limit: int = 500):
        super().__init__(parent)
        self.undo_stack = QUndoStack(self)
        self.undo_stack.setUndoLimit(undo_limit)
        self._state = SketchState()

    # --- state --------------------------------------------------------------------------------
    @property
    def state(self) -> SketchState:
        return self._state

    @property
    def strokes(self) -> tuple:
        return self._state.strokes

    @property
    def view(self) -> SketchView | None:
        return self._state.view

    def is_empty(self) -> bool:
        return not self._state.strokes

    def _set(self, state: SketchState) -> None:
        self._state = state
        self.changed.emit()

    def commit(self, after: SketchState, text: str, before: SketchState | None = None) -> None:
        """One undoable step from `before` (default: the current state) to `after`."""
        self.undo_stack.push(_SetState(self, before or self._state, after, text))

    # --- edits --------------------------------------------------------------------------------
    def add_stroke(self, points, width: float, view: SketchView) -> None:
        pts = np.asarray(points, dtype=np.float32).reshape(-1, 2)
        if len(pts) == 1:  # a dot: a zero-length segment still rasterises
            pts = np.vstack([pts, pts + 0.5])
        if len(pts) == 0:
            return
        keep_view = self._state.view if self._state.strokes else view
        self.commit(SketchState(self._state.strokes + (Stroke(pts, float(width)),), keep_view), "stroke")

    def erased(self, path, radius: float, state: SketchState | None = None) -> SketchState:
        """The state with every stroke point within `radius` of the eraser path removed."""
        state = state or self._state
        strokes = erase(state.strokes, np.asarray(path, dtype=np.float32).reshape(-1, 2), radius)
        return SketchState(strokes, state.view)

    def clear(self) -> None:
        if self._state.strokes:
            self.commit(SketchState((), self._state.view), "clear")

    def reset(self) -> None:
        """No sketch and no history (another cloud: the old strokes and views belong to the old one)."""
        self.undo_stack.clear()
        self._set(SketchState())

    def replace(self, strokes, view: SketchView, text: str) -> None:
        self.commit(SketchState(tuple(strokes), view), text)

    # --- export -------------------------------------------------------------------------------
    def to_proto(self) -> common_pb2.Strokes:
        """The Strokes message (one line width for all: the median stroke's)."""
        view = self._state.view
        width = int(round(float(np.median([s.width for s in self.strokes])))) if self.strokes else 2
        out = common_pb2.Strokes(
            width=view.width if view else 0, height=view.height if view else 0, line_width=max(1, width)
        )
        for s in self.strokes:
            out.polylines.add(points=s.points.ravel().tolist(), closed=False)
        return out

    def to_image(self) -> np.ndarray:
        """Black strokes on white, uint8 HxW, at the sketch's own view size."""
        from services.core.strokes import strokes_to_image

        view = self._state.view
        if view is None:
            raise ValueError("the sketch is empty")
        image = np.full((view.height, view.width), 255, np.uint8)
        for s in self.strokes:  # per-stroke width: each stroke rasterised with its own
            image = np.minimum(image, strokes_to_image([s.points], view.width, view.height, max(1, round(s.width))))
        return image


def strokes_from_proto(msg: common_pb2.Strokes) -> list[Stroke]:
    width = float(msg.line_width or 2)
    out = []
    for p in msg.polylines:
        pts = np.asarray(p.points, dtype=np.float32).reshape(-1, 2)
        if len(pts) >= 2:
            out.append(Stroke(pts, width))
    return out


def densify(points: np.ndarray, spacing: float) -> np.ndarray:
    """The polyline with extra points so that no segment is longer than `spacing` (vectorised)."""
    if len(points) < 2:
        return points
    seg = np.diff(points, axis=0)
    n = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / spacing)).astype(int)
    starts = np.repeat(points[:-1], n, axis=0)
    t = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    return np.vstack([starts + np.repeat(seg, n, axis=0) * t[:, None], points[-1:]]).astype(np.float32)


def erase(strokes, path: np.ndarray, radius: float) -> tuple:
    """Strokes with the parts within `radius` of the eraser path cut out; a stroke cut in the
    middle becomes two. Untouched strokes are kept as they are (same objects)."""
    if len(path) == 0 or not strokes:
        return tuple(strokes)
    path = densify(path, max(0.5, radius / 2))
    lo, hi = path.min(axis=0) - radius, path.max(axis=0) + radius
    out = []
    for s in strokes:
        if np.any(s.points.max(axis=0) < lo) or np.any(s.points.min(axis=0) > hi):
            out.append(s)
            continue
        pts = densify(s.points, max(0.5, radius / 2))
        d2 = ((pts[:, None, :] - path[None, :, :]) ** 2).sum(-1).min(axis=1)
        gone = d2 <= radius * radius
        if not gone.any():
            out.append(s)
            continue
        # Runs of surviving points: boundaries where `gone` flips.
        keep = np.flatnonzero(~gone)
        if len(keep):
            breaks = np.flatnonzero(np.diff(keep) > 1) + 1
            for run in np.split(keep, breaks):
                if len(run) >= 2:
                    out.append(Stroke(pts[run], s.width))
    return tuple(out)
