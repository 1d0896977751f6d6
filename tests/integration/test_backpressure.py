"""Backpressure: beyond its bound an expensive call is refused at once, with retry advice; cheap calls still answer.

A session service whose retrieval stub holds every Search inside the handler until the test
releases it: so "at once" is checked by order (the refusal comes back while the held call is still
held), not by a time limit.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import threading
import time

import grpc
import numpy as np
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc

from clients.session_client import SessionClient
from cloudsketch.v1 import common_pb2, retrieval_pb2, session_pb2, session_pb2_grpc
from services.core import admission, convert, formats
from services.core.camera import Camera
from services.core.errors import RETRY_AFTER_MS, RETRY_PUSHBACK_MS
from services.session.server import SessionService, load_config
from tests.tokens import token_for

from .conftest import assert_status, running

TOKEN = token_for("backpressure")
WAIT_S = 60  # only ever reached when something is broken


class HeldSearch:
    """Stands in for the session's retrieval stub: each Search waits inside until released."""

    def __init__(self):
        self.entered = threading.Semaphore(0)
        self.release = threading.Event()

        self.Search = _Held(self)  # noqa: N815 - the stub's method name


class _Held:
    """HeldSearch's Search: called, or started as a future (the session starts its calls so)."""

    def __init__(self, held: HeldSearch):
        self.held = held

    def __call__(self, request, timeout=None):
        self.held.entered.release()
        assert self.held.release.wait(WAIT_S)
        return retrieval_pb2.SearchResponse()

    def future(self, request, timeout=None) -> concurrent.futures.Future:
        future = concurrent.futures.Future()
        threading.Thread(target=lambda: future.set_result(self(request, timeout)), daemon=True).start()
        return future


class RecordedAdmission(admission.Admission):
    """The server's Admission, kept where the test can see it."""

    made: list[RecordedAdmission] = []

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        RecordedAdmission.made.append(self)


@contextlib.contextmanager
def held_session(monkeypatch, **config):
    """(address, held search, the server's Admission) of a session service with HeldSearch."""
    RecordedAdmission.made = []
    monkeypatch.setattr(admission, "Admission", RecordedAdmission)
    service = SessionService(load_config(port=0, **config))
    held = HeldSearch()
    service.servicer.retrieval = held
    try:
        with running(service) as address:
            yield address, held, RecordedAdmission.made[0]
    finally:
        held.release.set()


def _sketch_request(session_id: str) -> session_pb2.SubmitSketchRequest:
    png = formats.encode_png(np.full((64, 64), 255, np.uint8))
    camera = convert.camera_to_proto(Camera.from_direction([0.0, 0.0, 1.0], width=64, height=64))
    return session_pb2.SubmitSketchRequest(
        session_id=session_id, camera=camera, k=5, sketch=common_pb2.Image(data=png, format="png")
    )


@contextlib.contextmanager
def no_retry_stub(address: str):
    """A Session stub whose channel does not retry: it sees the first answer as it is."""
    with grpc.insecure_channel(address, options=[("grpc.enable_retries", 0)]) as ch:
        yield session_pb2_grpc.SessionStub(ch)


AUTH = (("authorization", f"Bearer {TOKEN}"),)


def _assert_cheap_calls_answer(client: SessionClient, address: str, session_id: str) -> None:
    assert client.call("GetSession", session_pb2.GetSessionRequest(session_id=session_id), timeout=WAIT_S)
    assert client.create().session_id
    with grpc.insecure_channel(address) as ch:
        health = health_pb2_grpc.HealthStub(ch).Check(health_pb2.HealthCheckRequest(), timeout=WAIT_S)
    assert health.status == health_pb2.HealthCheckResponse.SERVING


def _first_call_held(client: SessionClient, pool, held: HeldSearch) -> tuple[str, concurrent.futures.Future]:
    """(a new session, its SubmitSketch held inside Search)."""
    session_id = client.create().session_id
    first = pool.submit(client.stub.SubmitSketch, _sketch_request(session_id), metadata=AUTH, timeout=WAIT_S)
    assert held.entered.acquire(timeout=WAIT_S)
    return session_id, first


def _assert_refused_with_advice(refused, *fragments: str, pushback: str | None = None) -> None:
    """RESOURCE_EXHAUSTED with retry-after-ms, and gRPC's pushback the same (or `pushback`)."""
    assert_status(refused, grpc.StatusCode.RESOURCE_EXHAUSTED, "busy", "retry in", *fragments)
    advice = dict(refused.value.trailing_metadata())
    assert int(advice[RETRY_AFTER_MS]) > 0 and advice[RETRY_PUSHBACK_MS] == (pushback or advice[RETRY_AFTER_MS])


def test_a_full_queue_is_refused_at_once_with_retry_advice_and_cheap_calls_still_answer(monkeypatch):
    with (
        held_session(monkeypatch, max_expensive_in_flight=1, max_expensive_queued=0) as (address, held, _),
        SessionClient(address, TOKEN, timeout=WAIT_S) as client,
        concurrent.futures.ThreadPoolExecutor(1) as pool,
    ):
        session_id, first = _first_call_held(client, pool, held)

        with no_retry_stub(address) as stub, pytest.raises(grpc.RpcError) as refused:
            stub.SubmitSketch(_sketch_request(session_id), metadata=AUTH, timeout=WAIT_S)
        assert not first.done()  # refused while the first call was still held: at once, not at a deadline
        _assert_refused_with_advice(refused)

        _assert_cheap_calls_answer(client, address, session_id)
        assert not first.done()
        held.release.set()
        assert first.result(timeout=WAIT_S).iteration == 0


def test_queued_calls_wait_their_turn_and_cheap_calls_never_wait_for_their_threads(monkeypatch):
    # One thread for cheap calls: had the queued expensive call taken it, GetSession would hang.
    config = {"max_expensive_in_flight": 1, "max_expensive_queued": 1, "max_workers": 1}
    with (
        held_session(monkeypatch, **config) as (address, held, admitted),
        SessionClient(address, TOKEN, timeout=WAIT_S) as client,
        concurrent.futures.ThreadPoolExecutor(2) as pool,
    ):
        session_id = client.create().session_id
        calls = [
            pool.submit(client.stub.SubmitSketch, _sketch_request(session_id), metadata=AUTH, timeout=WAIT_S)
            for _ in range(2)
        ]
        assert held.entered.acquire(timeout=WAIT_S)
        _wait_until(lambda: admitted.admitted == 2)  # one running, one waiting for its turn

        with no_retry_stub(address) as stub, pytest.raises(grpc.RpcError) as refused:
            stub.SubmitSketch(_sketch_request(session_id), metadata=AUTH, timeout=WAIT_S)
        assert_status(refused, grpc.StatusCode.RESOURCE_EXHAUSTED, "busy")
        _assert_cheap_calls_answer(client, address, session_id)
        assert not any(c.done() for c in calls)

        held.release.set()
        assert sorted(c.result(timeout=WAIT_S).iteration for c in calls) == [0, 1]
        assert admitted.admitted == 0


def test_a_refused_call_is_retried_after_the_advised_wait(monkeypatch):
    """SubmitSketch is not idempotent, yet a refusal is safe to retry: the handler never ran."""
    with (
        held_session(monkeypatch, max_expensive_in_flight=1, max_expensive_queued=0) as (address, held, admitted),
        SessionClient(address, TOKEN, timeout=WAIT_S) as client,
        concurrent.futures.ThreadPoolExecutor(1) as pool,
    ):
        session_id, first = _first_call_held(client, pool, held)
        refusals = []

        def advise_and_release():  # the first refusal frees the place; the retry comes 2 s later
            refusals.append(1)
            held.release.set()
            return 2000

        admitted.retry_after_ms = advise_and_release
        second = client.submit_sketch(
            session_id,
            Camera.from_direction([0.0, 0.0, 1.0], width=64, height=64),
            png=formats.encode_png(np.full((64, 64), 255, np.uint8)),
            k=5,
        )
        assert refusals and first.result(timeout=WAIT_S).iteration == 0
        assert second.iteration == 1


def test_a_call_whose_turn_would_come_past_its_deadline_is_refused_at_once(monkeypatch):
    with (
        held_session(monkeypatch, max_expensive_in_flight=1, max_expensive_queued=4) as (address, held, admitted),
        SessionClient(address, TOKEN, timeout=WAIT_S) as client,
        concurrent.futures.ThreadPoolExecutor(2) as pool,
    ):
        session_id, first = _first_call_held(client, pool, held)
        admitted.mean_s = 20.0  # as measured when calls take 20 s: the next one would wait 20 s and run 20 s

        # The client's own channel (retries on): the advised wait (10-30 s) and a run (20 s) would
        # not fit in 30 s either, so gRPC is told not to retry and the refusal comes back at once.
        with pytest.raises(grpc.RpcError) as refused:
            client.stub.SubmitSketch(_sketch_request(session_id), metadata=AUTH, timeout=30)
        assert not first.done() and admitted.admitted == 1  # refused at once, never queued
        _assert_refused_with_advice(refused, "past the call's deadline", pushback="-1")

        # A deadline that leaves time for the wait and the run: the call queues for its turn.
        second = pool.submit(client.stub.SubmitSketch, _sketch_request(session_id), metadata=AUTH, timeout=WAIT_S)
        _wait_until(lambda: admitted.admitted == 2)
        _assert_cheap_calls_answer(client, address, session_id)
        held.release.set()
        assert sorted(c.result(timeout=WAIT_S).iteration for c in (first, second)) == [0, 1]


def test_a_call_that_would_start_at_once_runs_whatever_its_deadline():
    """Only a wait behind other calls refuses: a short deadline on an idle server still gets its turn."""
    gate = admission.Admission(in_flight=1, queued=2)
    gate.mean_s = 100.0
    with gate.admit("X", _Remaining(1.0)):
        assert gate.running == 1
        with pytest.raises(admission.Overloaded, match="past the call's deadline"):
            with gate.admit("X", _Remaining(150.0)):  # would wait 100 s and run 100 s
                pass
        assert gate.admitted == 1
    assert gate.admitted == 0


class _Remaining:
    """A server call's context with `seconds` left before its deadline."""

    def __init__(self, seconds: float):
        self.seconds = seconds

    def time_remaining(self) -> float:
        return self.seconds

    def is_active(self) -> bool:
        return True


def test_admission_bounds_are_validated():
    with pytest.raises(ValueError, match="max_expensive_in_flight"):
        load_config(port=0, max_expensive_in_flight=0)
    with pytest.raises(ValueError, match="max_expensive_queued"):
        load_config(port=0, max_expensive_queued=-1)


def _wait_until(condition, timeout: float = WAIT_S) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "the condition never held"
        time.sleep(0.01)
