"""Shared fixtures: the real data in ../shared/data, skipped cleanly where a clone has none."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("CLOUDSKETCH_SHARED_DATA", ROOT.parent / "shared" / "data"))
PSB = SHARED_DATA / "psb_watertight"
QUICKDRAW = SHARED_DATA / "quickdraw_dev"

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


@pytest.fixture(scope="session")
def psb_dir() -> Path:
    if not PSB.is_dir():
        pytest.skip(f"real meshes not found at {PSB}")
    return PSB


def psb_mesh_path(category: str, index: int = 0) -> Path:
    files = sorted((PSB / category).glob("*.off"), key=lambda p: int(p.stem))
    return files[index]
