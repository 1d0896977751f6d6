"""The desktop client's tests: offscreen Qt, real services on the demo's parametric database."""

from __future__ import annotations

import contextlib
import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")  # before any QApplication exists: no display needed

import pytest  # noqa: E402

pytest.importorskip("PySide6.QtWidgets", reason="PySide6 (or a system library it needs) is missing")

from tests.tokens import token_for  # noqa: E402

TOKEN = token_for("qt-user")
SESSION_MAX_POINTS = 10_000  # the session's own limit, so an oversized cloud is the server's error


@contextlib.contextmanager
def small_limit_stack(models, index, max_points: int):
    """running_stack's four services, with the session's max_points lowered."""
    from clients.cli.stack import run_stack
    from clients.cli.up import ORDER, session_store_url, stack_overrides
    from services.core.client import wait_healthy
    from services.core.limits import Limits

    with session_store_url() as url:
        overrides = stack_overrides(models, index, url)
        overrides["session"]["limits"] = Limits(max_points=max_points)
        with run_stack(ORDER, overrides=overrides) as stack:
            for address in stack.addresses.values():
                wait_healthy(address, timeout=30)
            yield stack


@pytest.fixture(scope="module")
def database():
    from simulation.demo_database import ensure_database

    return ensure_database(None)  # cached in ~/.cache/cloudsketch after the first build


@pytest.fixture(scope="module")
def stack(database):
    with small_limit_stack(*database, SESSION_MAX_POINTS) as s:
        yield s


@pytest.fixture
def settings(tmp_path):
    from clients.qt_client.settings import Settings

    return Settings.at(tmp_path / "cloudsketch-qt.ini")


def open_window(qtbot, address: str, settings, size=(1280, 860)):
    """A shown main window talking to `address`; the caller yields it, then close_window()."""
    from clients.qt_client.app import MainWindow

    w = MainWindow(address, TOKEN, settings)
    w.confirm = lambda *a: True  # a modal question would hang the test (pytest-qt closes the window too)
    qtbot.addWidget(w)
    w.resize(*size)
    w.show()
    qtbot.waitExposed(w)
    return w


def close_window(w) -> None:
    w.runner.cancel()  # no call may outlive its window
    w.runner.wait(5000)


@pytest.fixture
def window(qtbot, stack, settings):
    w = open_window(qtbot, stack.addresses["session"], settings)
    yield w
    close_window(w)
