"""gRPC calls off the UI thread: one job at a time on a QThreadPool, cancellable, errors in words.

A job is a plain function run in a pool thread. The session client it uses sends every call as
a gRPC future registered with the running job, so Cancel cancels the call on the wire; a read
whose answer arrives after Cancel is dropped, never applied. A change whose answer has arrived
(Job.cancel) or that the job has marked committed() is the server's already: Cancel is then too
late and the result is shown. A job names its stages with stage("..."), which the window shows
next to the busy bar.
"""

from __future__ import annotations

import itertools
import re
import threading
from collections.abc import Callable

import grpc
from PySide6.QtCore import QObject, QRunnable, QThreadPool, Signal

from clients.session_client import SessionClient

_local = threading.local()

# What each status means to a person at the canvas; the server's own message follows it.
_PLAIN = {
    grpc.StatusCode.UNAVAILABLE: "The server cannot be reached",
    grpc.StatusCode.DEADLINE_EXCEEDED: "The server took too long to answer",
    grpc.StatusCode.RESOURCE_EXHAUSTED: "That is more than the server accepts",
    grpc.StatusCode.INVALID_ARGUMENT: "The server did not accept the input",
    grpc.StatusCode.FAILED_PRECONDITION: "That step is not possible yet",
    grpc.StatusCode.NOT_FOUND: "The server does not know it",
    grpc.StatusCode.PERMISSION_DENIED: "Your token's role does not allow that",
    grpc.StatusCode.UNAUTHENTICATED: "The server did not accept the token",
    grpc.StatusCode.ABORTED: "Someone else changed the session at the same time; try again",
    grpc.StatusCode.INTERNAL: "The server failed",
}


# A file reader's own words, as they come through a message "(ValueError: ...)", said plainly.
_LIBRARY_WORDS = (
    (
        re.compile(r"PLY is unexpected length!?", re.I),
        "it ends before the data its header announces: cut short or damaged",
    ),
    (re.compile(r"unexpected end of (file|data)", re.I), "it ends early: cut short or damaged"),
)
_RAW_EXCEPTION = re.compile(r"\(?\b([A-Z]\w*(Error|Exception)): ([^)]*)\)?")


def plain_words(message: str) -> str:
    """A message with the raw library exceptions in it ("ValueError: PLY is unexpected length!")
    turned into words a person can act on; the library's text stays when no rule knows it."""

    def say(m: re.Match) -> str:
        text = m.group(3).strip()
        words = next((w for pattern, w in _LIBRARY_WORDS if pattern.search(text)), f"the reader said: {text}")
        return f"({words})" if m.group(0).startswith("(") else words[0].upper() + words[1:]

    return _RAW_EXCEPTION.sub(say, message)


def describe_error(exc: BaseException) -> str:
    """The server's message (exc.details()) in plain words; local errors as their message."""
    if isinstance(exc, grpc.RpcError) and hasattr(exc, "code"):
        code, details = exc.code(), plain_words((exc.details() or "").strip())
        lead = _PLAIN.get(code, f"The call failed ({code.name})")
        return f"{lead}: {details}" if details else f"{lead}."
    return plain_words(str(exc)) or type(exc).__name__


# The calls whose answer means the session changed on the server.
CHANGES = frozenset({"CreateSession", "SubmitSketch", "ChooseModel", "ExtractContours", "Revert"})


def _succeeded(future) -> bool:
    """A finished call that answered (not cancelled, no error)."""
    return future.done() and not future.cancelled() and future.exception() is None


class Cancelled(Exception):
    """The job was cancelled before or during a call."""


class Job:
    _ids = itertools.count(1)

    def __init__(self, label: str, on_stage: Callable[[Job, str], None] | None = None):
        self.id, self.label = next(self._ids), label
        self._lock = threading.Lock()
        self._futures: list = []
        self.cancelled = False
        self.committed = False  # the server has done the job's change: too late to cancel
        self.on_stage = on_stage

    def attach(self, future, method: str = "") -> None:
        with self._lock:
            if self.cancelled:
                future.cancel()
                raise Cancelled(self.label)
            self._futures.append((future, method))

    def commit(self) -> None:
        with self._lock:
            if self.cancelled:
                raise Cancelled(self.label)
            self.committed = True

    def cancel(self) -> bool:
        """False when the job has committed: it then runs to its end, and its result is shown.

        A job's calls run one after another, so its last call is the one in flight, or one whose
        answer has just come back; when that answer is a change the server made (CHANGES) and
        the job has not reached committed() yet, the change is done all the same: too late."""
        with self._lock:
            if self.committed:
                return False
            self.cancelled = True
            futures, self._futures = self._futures, []
        for i, (future, method) in enumerate(futures):
            if not future.cancel() and i == len(futures) - 1 and method in CHANGES and _succeeded(future):
                with self._lock:
                    self.cancelled, self.committed = False, True
                return False
        return True


def committed() -> None:
    """From a job: the call that changes the session has returned, so the server has done it.
    Cancel cannot undo it any more; dropping the rest (e.g. the history read after it) would
    only hide a change that happened, so from here the job runs to its end and is shown."""
    job = getattr(_local, "job", None)
    if job is not None:
        job.commit()


def stage(text: str) -> None:
    """Names what the job running in this thread does now (from the job's own thread)."""
    job = getattr(_local, "job", None)
    if job is not None and job.on_stage is not None and not job.cancelled:
        job.on_stage(job, text)


class CancellableSessionClient(SessionClient):
    """SessionClient whose calls are futures owned by the job running in this thread."""

    def call(self, method: str, request, timeout: float | None = None, watch=None):
        future = getattr(self.stub, method).future(request, timeout=timeout or self.timeout)
        job = getattr(_local, "job", None)
        if job is not None:
            job.attach(future, method)
        try:
            return self.wait(future, watch)
        except grpc.FutureCancelledError:
            raise Cancelled(method) from None


class _Signals(QObject):
    done = Signal(object, object)  # job, result
    failed = Signal(object, object)  # job, exception
    stage = Signal(object, str)  # job, what it does now


class _Task(QRunnable):
    def __init__(self, job: Job, fn: Callable, signals: _Signals):
        super().__init__()
        self.job, self.fn, self.signals = job, fn, signals

    def run(self):
        _local.job = self.job
        try:
            result = self.fn()
        except BaseException as exc:  # noqa: BLE001 - any failure goes back to the UI thread as a message
            self.signals.failed.emit(self.job, exc)
        else:
            self.signals.done.emit(self.job, result)
        finally:
            _local.job = None


class Runner(QObject):
    """Runs one job at a time; `busy_changed` drives the progress bar and the Cancel button."""

    busy_changed = Signal(bool, str)  # busy, label
    stage_changed = Signal(str)  # what the running job does now
    failed = Signal(str, str)  # label, message in plain words
    cancelled = Signal(str)
    too_late = Signal(str)  # Cancel came after the job's change was done on the server

    def __init__(self, parent=None, pool: QThreadPool | None = None):
        super().__init__(parent)
        self.pool = pool or QThreadPool(self)
        self.pool.setMaxThreadCount(2)
        self._signals = _Signals(self)  # lives in the UI thread: its slots run there
        self._signals.done.connect(self._on_done)
        self._signals.failed.connect(self._on_failed)
        self._signals.stage.connect(self._on_stage)
        self._job: Job | None = None
        self._callbacks: dict[int, tuple] = {}
        self._on_cancel: dict[int, Callable | None] = {}

    @property
    def busy(self) -> bool:
        return self._job is not None

    @property
    def label(self) -> str:
        return self._job.label if self._job else ""

    def start(
        self,
        label: str,
        fn: Callable,
        on_done: Callable,
        on_error: Callable | None = None,
        on_cancel: Callable | None = None,
    ) -> Job | None:
        """Runs fn() in the pool; on_done(result) / on_error(message) run in the UI thread, and
        on_cancel() there after a Cancel that stopped the job (the Runner is free again by then).
        Refuses (returns None) while another job runs: the actions are disabled then anyway."""
        if self._job is not None:
            return None
        job = Job(label, self._signals.stage.emit)
        self._job = job
        self._callbacks[job.id] = (on_done, on_error)
        self._on_cancel[job.id] = on_cancel
        self.busy_changed.emit(True, label)
        self.pool.start(_Task(job, fn, self._signals))
        return job

    def cancel(self) -> None:
        job = self._job
        if job is None:
            return
        if not job.cancel():
            self.too_late.emit(job.label)
            return
        on_cancel = self._on_cancel.get(job.id)
        self._finish(job)
        self.cancelled.emit(job.label)
        if on_cancel is not None:
            on_cancel()

    def _finish(self, job: Job):
        self._on_cancel.pop(job.id, None)
        callbacks = self._callbacks.pop(job.id, (None, None))
        if self._job is job:
            self._job = None
            self.busy_changed.emit(False, "")
        return callbacks

    def _on_stage(self, job: Job, text: str) -> None:
        if self._job is job:
            self.stage_changed.emit(text)

    def _on_done(self, job: Job, result) -> None:
        if job.cancelled:
            return
        on_done, _ = self._finish(job)
        if on_done:
            on_done(result)

    def _on_failed(self, job: Job, exc: BaseException) -> None:
        if job.cancelled or isinstance(exc, Cancelled):
            return
        _, on_error = self._finish(job)
        message = describe_error(exc)
        if on_error:
            on_error(message)
        self.failed.emit(job.label, message)

    def wait(self, msecs: int = 30000) -> bool:
        return self.pool.waitForDone(msecs)
