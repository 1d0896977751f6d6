"""A server process of the tests' own: a free loopback port, its files in a temporary directory,
ready once it answers (never after a fixed wait); only the process started here is signalled.
Subclasses say how to start it (`_popen`) and how to tell that it answers (`_answers`)."""

from __future__ import annotations

import contextlib
import signal
import subprocess
import tempfile
import time
from pathlib import Path

from clients.cli.up import free_port


class ServerProcess:
    log_name = "server.log"
    poll_s = 0.1  # between readiness checks
    start_timeout_s = 10.0
    stop_timeout_s = 10.0

    def __init__(self, prefix: str, port: int | None = None):
        self._fixed_port = port is not None
        self.port = port or free_port()
        self._tmp = tempfile.TemporaryDirectory(prefix=prefix)
        self.dir = Path(self._tmp.name)
        self.proc: subprocess.Popen | None = None

    def _popen(self) -> subprocess.Popen:
        raise NotImplementedError

    def _answers(self) -> bool:
        raise NotImplementedError

    def start(self, timeout: float | None = None):
        if self.proc is not None and self.proc.poll() is None:
            return self
        for _ in range(3):
            self.proc = self._popen()
            if self._wait_ready(self.start_timeout_s if timeout is None else timeout):
                return self
            if self._fixed_port or self.proc.poll() is None:
                break
            self.port = free_port()  # lost the port to someone else between picking and binding: pick again
        self.stop()
        raise RuntimeError(f"{type(self).__name__} on port {self.port} did not start:\n{self.log()}")

    def _wait_ready(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                return False
            if self._answers():
                return True
            time.sleep(self.poll_s)
        return False

    def stop(self, timeout: float | None = None) -> None:
        """SIGTERM (after SIGCONT: a paused process cannot act on it), SIGKILL past the timeout."""
        proc, self.proc = self.proc, None
        if proc is None or proc.poll() is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(signal.SIGCONT)
        proc.terminate()
        try:
            proc.wait(self.stop_timeout_s if timeout is None else timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()

    def log(self) -> str:
        path = self.dir / self.log_name
        return path.read_text(errors="replace")[-4000:] if path.exists() else "(no log)"

    def close(self) -> None:
        self.stop()
        self._tmp.cleanup()

    def __enter__(self):
        try:
            return self.start()
        except BaseException:
            self._tmp.cleanup()
            raise

    def __exit__(self, *exc) -> None:
        self.close()
