"""Help > Shortcuts: every action of the window with its keys, and the mouse gestures, in one sheet.

Made from the window's own actions, so the sheet cannot drift from what the keys do."""

from __future__ import annotations

from PySide6.QtGui import QKeySequence
from PySide6.QtWidgets import QDialog, QDialogButtonBox, QTextBrowser, QVBoxLayout

GESTURES = (
    ("Left drag (View tool), Ctrl/Alt + left drag (any tool)", "orbit about the up axis"),
    ("Middle drag, Shift + left drag", "pan (the sketch moves with the view)"),
    ("Wheel", "zoom (the sketch zooms with the view)"),
    ("Left drag (Brush / Eraser)", "draw / erase"),
)


def shortcut_rows(menus) -> list[tuple[str, str, str]]:
    """(menu, action, keys) for every action with a shortcut; menus: [(title, [QAction | None])]."""
    rows = []
    for title, actions in menus:
        for act in actions:
            if act is None or not act.shortcuts():
                continue
            keys = ", ".join(s.toString(QKeySequence.SequenceFormat.NativeText) for s in act.shortcuts())
            rows.append((title.replace("&", ""), act.text().replace("&", ""), keys))
    return rows


class ShortcutSheet(QDialog):
    def __init__(self, menus, parent=None):
        super().__init__(parent)
        self.setWindowTitle("Shortcuts")
        self.rows = shortcut_rows(menus)
        html = ["<table cellpadding='3'>"]
        section = None
        for menu, action, keys in self.rows:
            if menu != section:
                html.append(f"<tr><td colspan='2'><b>{menu}</b></td></tr>")
                section = menu
            html.append(f"<tr><td>{action}</td><td><code>{keys}</code></td></tr>")
        html.append("<tr><td colspan='2'><b>Mouse</b></td></tr>")
        html += [f"<tr><td>{g}</td><td>{what}</td></tr>" for g, what in GESTURES]
        html.append("</table>")
        self.text = QTextBrowser()
        self.text.setHtml("".join(html))
        buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Close)
        buttons.rejected.connect(self.close)
        col = QVBoxLayout(self)
        col.addWidget(self.text)
        col.addWidget(buttons)
        self.resize(560, 640)
