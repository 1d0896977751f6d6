"""Real services on loopback ports (port 0: the OS picks a free one)."""
from __future__ import annotations

import contextlib

import grpc
import pytest

from services.core.client import make_channel
from services.core.server import serve


@contextlib.contextmanager
def running(service):
    """Serve `service` (anything with bindings, config and close) -> its loopback address."""
    try:
        with serve(service.bindings, service.config) as (_, port):
            yield f"127.0.0.1:{port}"
    finally:
        service.close()


@pytest.fixture
def channel_to():
    opened = []

    def connect(address: str) -> grpc.Channel:
        ch = make_channel(address)
        opened.append(ch)
        return ch

    yield connect
    for ch in opened:
        ch.close()


def assert_status(excinfo, code: grpc.StatusCode, *fragments: str) -> None:
    err = excinfo.value
    assert err.code() == code, f"expected {code}, got {err.code()}: {err.details()}"
    for f in fragments:
        assert f in err.details(), f"{f!r} not in {err.details()!r}"


def assert_health_and_reflection(channel: grpc.Channel, service_name: str) -> None:
    """grpc.health.v1 says SERVING for the server and the service; reflection lists both."""
    from grpc_health.v1 import health_pb2, health_pb2_grpc
    from grpc_reflection.v1alpha import reflection_pb2, reflection_pb2_grpc

    health = health_pb2_grpc.HealthStub(channel)
    for name in ("", service_name):
        resp = health.Check(health_pb2.HealthCheckRequest(service=name), timeout=5)
        assert resp.status == health_pb2.HealthCheckResponse.SERVING
    refl = reflection_pb2_grpc.ServerReflectionStub(channel)
    answers = refl.ServerReflectionInfo(iter([reflection_pb2.ServerReflectionRequest(list_services="")]),
                                        timeout=5)
    names = {s.name for a in answers for s in a.list_services_response.service}
    assert {service_name, "grpc.health.v1.Health", "grpc.reflection.v1alpha.ServerReflection"} <= names
