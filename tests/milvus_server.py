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

import pytest

from tests.server_process import ServerProcess

START_TIMEOUT_S = 120.0  # a bound for a loaded machine, not a speed check


class MilvusServer(ServerProcess):
    start_timeout_s = START_TIMEOUT_S
    stop_timeout_s = 20.0

    def __init__(self):
        if importlib.util.find_spec("milvus_lite") is None or importlib.util.find_spec("pymilvus") is None:
            pytest.skip("milvus-lite and pymilvus are not installed (pip install '.[milvus]')")
        super().__init__("cloudsketch-milvus-")

    @property
    def uri(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def _popen(self) -> subprocess.Popen:
        with open(self.dir / self.log_name, "ab") as log:  # the process keeps writing it while it runs
            return subprocess.Popen(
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

    def _answers(self) -> bool:
        from pymilvus import MilvusClient

        try:
            with socket.create_connection(("127.0.0.1", self.port), timeout=0.5):
                pass
            client = MilvusClient(uri=self.uri, timeout=5)
            client.list_collections()
            client.close()
            return True
        except Exception:  # not listening yet, or not answering yet
            return False
