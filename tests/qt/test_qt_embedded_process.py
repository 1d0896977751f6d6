"""`cloudsketch qt --embedded` as a process: ended by SIGTERM it stops its services and its
private redis-server on the way out; killed outright, the kernel ends the redis-server with it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .conftest import TOKEN

ROOT = Path(__file__).resolve().parents[2]
START_S = 600  # the services start on a busy machine (the demo database is built by the fixture)


def children(pid: int, name: str) -> list[int]:
    """Live processes called `name` whose parent is pid (from /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)
            comm = fields[0].split("(", 1)[1]
            state, ppid = fields[1].split()[:2]
        except (OSError, IndexError):
            continue
        if comm == name and int(ppid) == pid and state != "Z":
            out.append(int(stat.parent.name))
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def wait_for(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError(f"{what} within {timeout:.0f} s")


@pytest.fixture
def embedded(database, tmp_path):
    """A running `python -m clients.qt_client --embedded`, its window open; -> (process, redis pid)."""
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen", PYTHONPATH=str(ROOT), XDG_CONFIG_HOME=str(tmp_path))
    env.pop("CLOUDSKETCH_REDIS_URL", None)  # the private redis-server is the point
    log = tmp_path / "qt.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "clients.qt_client", "--embedded", "--token", TOKEN],
            cwd=ROOT,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    try:
        wait_for(lambda: "window open" in log.read_text() or proc.poll() is not None, START_S, "the window opens")
        assert proc.poll() is None, log.read_text()
        redis = children(proc.pid, "redis-server")
        assert len(redis) == 1, log.read_text()
        yield proc, redis[0], log
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)


def test_sigterm_stops_the_private_redis_server(embedded):
    proc, redis, log = embedded
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(120) == 0, log.read_text()  # a clean quit, not a death by signal
    wait_for(lambda: not alive(redis), 30, "the redis-server ends")


def test_a_killed_client_leaves_no_redis_server(embedded):
    proc, redis, _ = embedded
    proc.kill()  # no handler runs: only the kernel can end the child now
    proc.wait(30)
    wait_for(lambda: not alive(redis), 30, "the redis-server ends with its parent")
