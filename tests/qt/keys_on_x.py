"""Run by test_qt_on_x.py under Xvfb: the window on Qt's xcb platform (the desktop's key bindings,
not the offscreen plugin's), two strokes, then Ctrl+Z twice, Ctrl+Shift+Z, Ctrl+Y as key events.
Prints one JSON line: the stroke count after each step and the Redo action's keys."""

import json
import sys
import tempfile

from PySide6.QtCore import QPoint, Qt
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QApplication

app = QApplication(sys.argv[:1])

from clients.qt_client.app import MainWindow  # noqa: E402
from clients.qt_client.settings import Settings  # noqa: E402

window = MainWindow("127.0.0.1:1", "unused-token", Settings.at(tempfile.mktemp(suffix=".ini")))
window.confirm = lambda *a: True
window.resize(900, 700)
window.show()
window.activateWindow()
active = QTest.qWaitForWindowActive(window, 10_000)
window.act_brush.trigger()
for y in (100, 200):
    QTest.mousePress(window.canvas, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, QPoint(100, y))
    QTest.mouseMove(window.canvas, QPoint(300, y + 20))
    QTest.mouseRelease(window.canvas, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, QPoint(300, y + 20))
CTRL, SHIFT = Qt.KeyboardModifier.ControlModifier, Qt.KeyboardModifier.ShiftModifier
counts = [len(window.sketch.strokes)]
for mods, key in ((CTRL, Qt.Key.Key_Z), (CTRL, Qt.Key.Key_Z), (CTRL | SHIFT, Qt.Key.Key_Z), (CTRL, Qt.Key.Key_Y)):
    QTest.keyClick(window.canvas, key, mods)
    counts.append(len(window.sketch.strokes))
redo = [s.toString() for s in window.act_redo.shortcuts()]
print(json.dumps({"platform": app.platformName(), "active": active, "counts": counts, "redo": redo}))
