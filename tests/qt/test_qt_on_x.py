"""The keys on a real X display (Xvfb): Qt's xcb platform binds the standard keys as a Linux
desktop does, which the offscreen plugin does not (there Redo is Ctrl+Y, so a Ctrl+Shift+Z bound
twice never shows)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.skipif(shutil.which("xvfb-run") is None, reason="xvfb-run (package xvfb) is missing")


def test_undo_and_both_redo_keys_work_on_x():
    env = dict(os.environ, QT_QPA_PLATFORM="xcb", PYTHONPATH=str(ROOT))
    out = subprocess.run(
        ["xvfb-run", "-a", sys.executable, str(Path(__file__).with_name("keys_on_x.py"))],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["platform"] == "xcb" and result["active"]
    assert result["counts"] == [2, 1, 0, 1, 2], result  # undo, undo, redo (Ctrl+Shift+Z), redo (Ctrl+Y)
    assert sorted(result["redo"]) == ["Ctrl+Shift+Z", "Ctrl+Y"]
    assert "Ambiguous shortcut" not in out.stderr, out.stderr
