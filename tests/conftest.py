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
# Services started by the tests serve no /metrics port unless a test asks (several share a process).
for _service in ("render", "retrieval", "align", "session"):
    os.environ.setdefault(f"CLOUDSKETCH_{_service.upper()}_METRICS_PORT", "0")

from tests import tokens  # noqa: E402

tokens.install()


@pytest.fixture(scope="session")
def psb_dir() -> Path:
    if not PSB.is_dir():
        pytest.skip(f"real meshes not found at {PSB}")
    return PSB


def psb_mesh_path(category: str, index: int = 0) -> Path:
    files = sorted((PSB / category).glob("*.off"), key=lambda p: int(p.stem))
    return files[index]


@pytest.fixture(scope="module")
def renderer():
    """A real pyrender renderer (EGL unless the process chose OSMesa), one per test module."""
    from services.render.pyrender_renderer import PyrenderRenderer, default_platform

    r = PyrenderRenderer(platform=default_platform())
    yield r
    r.close()


@pytest.fixture(scope="module")
def box():
    import trimesh

    return trimesh.creation.box(extents=(1.0, 1.0, 1.0))


@pytest.fixture(scope="session")
def milvus_server():
    """A real Milvus server process on a free loopback port (tests/milvus_server.py)."""
    from tests.milvus_server import MilvusServer

    with MilvusServer() as server:
        yield server
