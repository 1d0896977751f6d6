"""What the window remembers between runs (QSettings): geometry, last folder, server, tools.

Tests pass their own QSettings (an ini file in a tmp dir) so they never touch the user's.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QByteArray, QSettings

from .camera_control import UP_AXES

ORGANISATION, APPLICATION = "cloudsketch", "cloudsketch-qt"
DEFAULT_SERVER = "127.0.0.1:50050"
PIN, ASK = "pin", "ask"  # what orbiting with a sketch on the canvas does
AUTO = "auto"  # the up axis from each cloud's shape and file format (camera_control.auto_up_axis)


class Settings:
    def __init__(self, qsettings: QSettings | None = None):
        self.q = qsettings or QSettings(ORGANISATION, APPLICATION)

    @classmethod
    def at(cls, ini_path: Path) -> Settings:
        return cls(QSettings(str(ini_path), QSettings.Format.IniFormat))

    def _get(self, key: str, default, typ):
        value = self.q.value(key, default)
        try:
            return typ(value) if value is not None else default
        except (TypeError, ValueError):
            return default

    def _set(self, key: str, value) -> None:
        self.q.setValue(key, value)
        self.q.sync()

    # --- values ---------------------------------------------------------------------------------
    @property
    def server(self) -> str:
        return self._get("server", DEFAULT_SERVER, str)

    @server.setter
    def server(self, value: str) -> None:
        self._set("server", value)

    @property
    def last_folder(self) -> str:
        return self._get("last_folder", str(Path.home()), str)

    @last_folder.setter
    def last_folder(self, value) -> None:
        self._set("last_folder", str(value))

    @property
    def pin_policy(self) -> str:
        value = self._get("sketch/pin_policy", PIN, str)
        return value if value in (PIN, ASK) else PIN

    @pin_policy.setter
    def pin_policy(self, value: str) -> None:
        if value not in (PIN, ASK):
            raise ValueError(f"pin_policy must be {PIN!r} or {ASK!r}, got {value!r}")
        self._set("sketch/pin_policy", value)

    @property
    def up_axis(self) -> str:
        value = self._get("view/up_axis", AUTO, str)
        return value if value == AUTO or value in UP_AXES else AUTO

    @up_axis.setter
    def up_axis(self, value: str) -> None:
        if value != AUTO and value not in UP_AXES:
            raise ValueError(f"up axis must be {AUTO!r} or one of {', '.join(UP_AXES)}, got {value!r}")
        self._set("view/up_axis", value)

    @property
    def brush_size(self) -> int:
        return self._get("sketch/brush_size", 3, int)

    @brush_size.setter
    def brush_size(self, value: int) -> None:
        self._set("sketch/brush_size", int(value))

    @property
    def eraser_size(self) -> int:
        return self._get("sketch/eraser_size", 16, int)

    @eraser_size.setter
    def eraser_size(self, value: int) -> None:
        self._set("sketch/eraser_size", int(value))

    @property
    def mesh_sample_points(self) -> int:
        """Points sampled from an imported mesh: sparse, like the scans the paper starts from."""
        return self._get("import/mesh_sample_points", 5000, int)

    def geometry(self) -> QByteArray | None:
        value = self.q.value("window/geometry")
        return value if isinstance(value, QByteArray) and not value.isEmpty() else None

    def window_state(self) -> QByteArray | None:
        value = self.q.value("window/state")
        return value if isinstance(value, QByteArray) and not value.isEmpty() else None

    def save_window(self, geometry: QByteArray, state: QByteArray) -> None:
        self.q.setValue("window/geometry", geometry)
        self.q.setValue("window/state", state)
        self.q.sync()
