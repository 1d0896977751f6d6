"""Admission of expensive calls: a bounded number run, a bounded number wait, the rest are refused at once.

gRPC's sync server runs every handler on one thread pool, and a handler waiting for its turn holds
its thread. So serve() sizes the pool with pool_size(): the max_workers threads cheap calls use,
plus one for every expensive call that may run or wait. An expensive call therefore never holds a
thread a cheap call needs, and refusing one takes a thread for a moment only.

A refused call never reached its handler: its RESOURCE_EXHAUSTED advises, in trailing metadata
(services.core.errors.retry_advice), when to try again, and the clients' retry policy
(services.core.service_config) does, for any method. A call that waits past its deadline ends
DEADLINE_EXCEEDED without running.

A call is refused at once, too, when it could only finish past its deadline: when the calls ahead
of it (measured duration, turns free) would take longer than its deadline leaves for it to wait
and run. It gets the same RESOURCE_EXHAUSTED and advice, while there is still time to try again or
elsewhere, instead of waiting in vain. A call that would start at once always runs. When the
advised wait and a run would not fit in the call's deadline either, the refusal tells gRPC not to
retry (services.core.errors.retry_advice): the client hears RESOURCE_EXHAUSTED and the advice at
once, rather than DEADLINE_EXCEEDED after a retry that could not have finished.
"""

from __future__ import annotations

import contextlib
import random
import threading
import time
from collections.abc import Iterable

import grpc

from .config import ServiceConfig
from .errors import DeadlineExceeded, ResourceExhausted

_POLL_S = 0.5  # how often a waiting call checks that its client still waits
_FIRST_ESTIMATE_S = 1.0  # an expensive call's duration until one has been measured
_RETRY_AFTER_MS = (50, 30_000)  # the bounds of the advised wait


class Overloaded(ResourceExhausted):
    """Every place for an expensive call is taken; retry_after_ms says when one is likely free."""

    def __init__(self, method: str, why: str, retry_after_ms: int, retry_in_time: bool = True):
        self.retry_after_ms, self.retry_in_time = retry_after_ms, retry_in_time
        super().__init__(f"{method}: the server is busy ({why}); retry in {retry_after_ms} ms")


class Admission:
    """At most `in_flight` expensive calls run at once and `queued` more wait for a turn."""

    def __init__(self, in_flight: int, queued: int, rng: random.Random | None = None):
        self.in_flight, self.capacity = in_flight, in_flight + queued
        self._turns = threading.Semaphore(in_flight)
        self._lock = threading.Lock()
        self._admitted = 0  # running or waiting
        self._running = 0
        self.mean_s = _FIRST_ESTIMATE_S  # a call's duration: a running mean of the measured ones
        self._rng = rng or random.Random()

    @property
    def admitted(self) -> int:
        return self._admitted

    @property
    def running(self) -> int:
        return self._running

    @property
    def queued(self) -> int:
        """Admitted calls waiting for a turn (services.core.metrics shows both)."""
        return max(self._admitted - self._running, 0)

    def expected_wait_s(self) -> float:
        """How long a call admitted now would wait for its turn: the calls ahead of it beyond the free
        turns, each taking the measured mean, `in_flight` at a time."""
        ahead = self._admitted - self.in_flight + 1
        return self.mean_s * max(ahead, 0) / self.in_flight

    def _refusal(self, remaining_s: float | None) -> str | None:
        """Why a call with `remaining_s` left may not be admitted now, or None (caller holds the lock)."""
        if self._admitted >= self.capacity:
            return f"{self.capacity} expensive calls running or queued"
        wait_s = self.expected_wait_s()
        if remaining_s is not None and wait_s > 0 and wait_s + self.mean_s > remaining_s:
            return (
                f"{self.queued} calls queued: expected to wait {wait_s:.1f} s and run {self.mean_s:.1f} s, "
                f"past the call's deadline in {remaining_s:.1f} s"
            )
        return None

    def retry_after_ms(self) -> int:
        """About when the calls admitted now will have run, jittered so refused clients come back apart."""
        drain_s = self.mean_s * max(self._admitted, 1) / self.in_flight
        ms = int(drain_s * 1e3 * self._rng.uniform(0.5, 1.5))
        return min(max(ms, _RETRY_AFTER_MS[0]), _RETRY_AFTER_MS[1])

    @contextlib.contextmanager
    def admit(self, method: str, context):
        """Run the block when a turn is free; raise Overloaded at once when no place is left, or when
        the call's turn would come too late for its deadline."""
        with self._lock:
            remaining = context.time_remaining()
            why = self._refusal(remaining)
            if why is not None:
                ms = self.retry_after_ms()
                in_time = remaining is None or ms / 1e3 + self.mean_s < remaining
                raise Overloaded(method, why, ms, retry_in_time=in_time)
            self._admitted += 1
        try:
            self._wait_for_turn(method, context)
            start = time.perf_counter()
            with self._lock:
                self._running += 1
            try:
                yield
            finally:
                self._turns.release()
                self._finished(time.perf_counter() - start)
        finally:
            with self._lock:
                self._admitted -= 1

    def _wait_for_turn(self, method: str, context) -> None:
        while True:
            remaining = context.time_remaining()
            wait = _POLL_S if remaining is None else min(_POLL_S, max(remaining, 0.0))
            if self._turns.acquire(timeout=wait):
                return
            if not context.is_active() or (remaining is not None and remaining <= wait):
                raise DeadlineExceeded(f"{method}: the deadline passed while the call waited for its turn")

    def _finished(self, seconds: float) -> None:
        """A running call ended after `seconds`."""
        with self._lock:
            self._running -= 1
            self.mean_s += 0.2 * (seconds - self.mean_s)  # a running mean that follows the load


class AdmissionInterceptor(grpc.ServerInterceptor):
    """Admits the calls of `expensive` (full method names, /package.Service/Method) through `admission`."""

    def __init__(self, expensive: Iterable[str], admission: Admission):
        self.expensive, self.admission = frozenset(expensive), admission

    def intercept_service(self, continuation, handler_call_details):
        handler = continuation(handler_call_details)
        method = handler_call_details.method
        if handler is None or handler.unary_unary is None or method not in self.expensive:
            return handler
        behavior = handler.unary_unary

        def admitted(request, context):
            with self.admission.admit(method, context):
                return behavior(request, context)

        return handler._replace(unary_unary=admitted)


def pool_size(config: ServiceConfig) -> int:
    """Threads for the cheap calls, and one for every expensive call that may run or wait."""
    return config.max_workers + config.max_expensive_in_flight + config.max_expensive_queued


def admission_interceptor(bindings, config: ServiceConfig) -> AdmissionInterceptor:
    """The interceptor for the methods each binding declares expensive, with the config's bounds."""
    methods = [f"/{b.full_name}/{m}" for b in bindings for m in b.expensive]
    return AdmissionInterceptor(methods, Admission(config.max_expensive_in_flight, config.max_expensive_queued))
