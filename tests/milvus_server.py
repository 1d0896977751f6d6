"""A Milvus server for tests: `python -m milvus_lite server` (the milvus-lite package) on a free
loopback port, with its data in a temporary directory.

    with MilvusServer() as server:     # skips the test when milvus-lite is not installed
        MilvusConfig(uri=server.uri)

Ready once a client's call is answered (not after a fixed wait); only the process this helper
started is ever signalled.
"""

from __future__ import annotations

import importlib.util
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from clients.cli.up import free_port

START_TIMEOUT_S = 120.0  # a bound for a loaded machine, not a speed check


class MilvusServer:
    def __init__(self):
        if importlib.util.find_spec("milvus_lite") is None or importlib.util.find_spec("pymilvus") is None:
            pytest.skip("milvus-lite and pymilvus are not installed (pip install '.[milvus]')")
        self._tmp = tempfile.TemporaryDirectory(prefix="cloudsketch-milvus-")
        self.dir = Path(self._tmp.name)
        self.port = free_port()
        self.proc: subprocess.Popen | None = None

    @property
    def uri(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> MilvusServer:
        for _ in range(3):
            log = open(self.dir / "server.log", "ab")  # noqa: SIM115 - the process writes it while it runs
            self.proc = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "milvus_lite",
                    "server",
                    "--data-dir",
                    str(self.dir / "data"),
                    "--host",
                    "127.0.0.1",
                    "--port",
                    str(self.port),
                ],
                stdout=log,
                stderr=subprocess.STDOUT,
            )
            log.close()
            if self._wait_ready():
                return self
            if self.proc.poll() is None:
                break
            self.port = free_port()  # lost the port between picking and binding: pick again
        self.stop()
        raise RuntimeError(f"milvus_lite server on port {self.port} did not start:\n{self.log()}")

    def _wait_ready(self) -> bool:
        from pymilvus import MilvusClient

        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                return False
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.5):
                    pass
                client = MilvusClient(uri=self.uri, timeout=5)
                client.list_collections()
                client.close()
                return True
            except Exception:  # not listening yet, or not answering yet
                time.sleep(0.1)
        return False

    def stop(self, timeout: float = 20.0) -> None:
        proc, self.proc = self.proc, None
        if proc is None or proc.poll() is not None:
            return
        proc.terminate()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()

    def log(self) -> str:
        path = self.dir / "server.log"
        return path.read_text(errors="replace")[-4000:] if path.exists() else "(no log)"

    def __enter__(self) -> MilvusServer:
        try:
            return self.start()
        except BaseException:
            self._tmp.cleanup()
            raise

    def __exit__(self, *exc) -> None:
        self.stop()
        self._tmp.cleanup()
