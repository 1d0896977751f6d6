"""A private redis-server for tests that stop, pause or restart Redis.

    with RedisServer() as server:      # skips the test when redis-server is not installed
        store = RedisStateStore(server.url)
        server.stop(); ...; server.start()   # same port, same data (AOF in its temp dir)

Only the process this helper started is ever signalled.
"""

from __future__ import annotations

import shutil
import signal
import socket
import subprocess

import pytest

from tests.server_process import ServerProcess


def _ping(port: int, timeout: float = 0.5) -> bool:
    """True when a Redis on the port answers PING (and has finished loading its data)."""
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=timeout) as s:
            s.sendall(b"PING\r\n")
            return s.recv(64).startswith(b"+PONG")
    except OSError:
        return False


class RedisServer(ServerProcess):
    log_name = "redis.log"
    poll_s = 0.05

    def __init__(self, port: int | None = None, *, appendonly: bool = True, binary: str = "redis-server"):
        self.binary = shutil.which(binary)
        if self.binary is None:
            pytest.skip(f"{binary} is not installed")
        self.appendonly = appendonly
        super().__init__("cloudsketch-redis-", port)

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def _args(self) -> list[str]:
        return [
            self.binary,
            "--port",
            str(self.port),
            "--bind",
            "127.0.0.1",
            "--dir",
            str(self.dir),
            "--appendonly",
            "yes" if self.appendonly else "no",
            "--appendfsync",
            "always",
            "--save",
            "",
            "--daemonize",
            "no",
            "--logfile",
            str(self.dir / self.log_name),
        ]

    def _popen(self) -> subprocess.Popen:
        return subprocess.Popen(self._args(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def _answers(self) -> bool:
        return _ping(self.port)

    # stop(): SIGTERM, so Redis shuts down cleanly and the AOF keeps every acknowledged write.

    def pause(self) -> None:
        """SIGSTOP: the port still accepts connections but nothing answers (a hung Redis)."""
        self.proc.send_signal(signal.SIGSTOP)

    def resume(self) -> None:
        self.proc.send_signal(signal.SIGCONT)
