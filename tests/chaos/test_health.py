"""Health follows dependencies: session is NOT_SERVING while its Redis is down, render while its GL
worker is broken; both report SERVING again once healed, with no restart."""

from __future__ import annotations

import threading

import grpc
import pytest

from cloudsketch.v1 import common_pb2, render_pb2, render_pb2_grpc, session_pb2, session_pb2_grpc
from services.core import convert
from services.core.camera import Camera
from services.core.client import make_channel
from services.render import server as render_server
from services.render.pyrender_renderer import PyrenderRenderer
from services.render.server import RenderService
from services.render.worker import HEAL_RETRY_S
from services.session.server import HEALTH_PING_S, SessionService
from services.session.server import load_config as session_config
from tests.integration.conftest import running
from tests.redis_server import RedisServer

from .health import NOT_SERVING, SERVING, wait_for_status

WAIT_S = 60  # only ever reached when something is broken


def kill(server: RedisServer) -> None:
    """SIGKILL: no shutdown, no last write; the append-only file (fsync always) holds what was acknowledged."""
    proc, server.proc = server.proc, None
    proc.kill()
    proc.wait()


def test_session_is_not_serving_while_its_redis_is_down(figures):
    with (
        RedisServer() as redis,
        running(SessionService(session_config(port=0, redis_url=redis.url))) as address,
        make_channel(address) as ch,
    ):
        stub = session_pb2_grpc.SessionStub(ch)
        wait_for_status(address, SERVING, WAIT_S)
        sid = stub.CreateSession(session_pb2.CreateSessionRequest(), timeout=WAIT_S).session_id
        kill(redis)
        down_s = wait_for_status(address, NOT_SERVING, WAIT_S)
        with pytest.raises(grpc.RpcError) as e:
            stub.GetSession(session_pb2.GetSessionRequest(session_id=sid), timeout=WAIT_S)
        assert e.value.code() == grpc.StatusCode.UNAVAILABLE
        redis.start()
        up_s = wait_for_status(address, SERVING, WAIT_S)
        assert stub.GetSession(session_pb2.GetSessionRequest(session_id=sid), timeout=WAIT_S).session_id == sid
    assert down_s < 10 * HEALTH_PING_S and up_s < 10 * HEALTH_PING_S
    figures(not_serving_after_s=down_s, serving_again_after_s=up_s, session_survived=True)


class BreakableRenderer(PyrenderRenderer):
    """A renderer whose GL context dies while `failing` is set; a dead one stays dead (as a lost context)."""

    failing = threading.Event()
    made = 0

    def __init__(self, **kw):
        super().__init__(**kw)
        self.dead = False
        type(self).made += 1

    def render(self, mesh, camera, pose=None):
        if self.failing.is_set():
            self.dead = True
        if self.dead:
            raise RuntimeError("injected: the GL context is lost")
        return super().render(mesh, camera, pose)


def test_render_is_not_serving_while_its_renderer_is_broken_and_heals_with_a_new_one(models_dir, monkeypatch, figures):
    from services.core.model_store import ModelStore

    monkeypatch.setattr(render_server, "make_renderer_factory", lambda config: BreakableRenderer)
    model_id = ModelStore(models_dir).list_models()[0].id
    request = render_pb2.RenderViewsRequest(
        model=common_pb2.ModelRef(model_id=model_id),
        skip_shaded=True,
        cameras=[convert.camera_to_proto(Camera.from_direction([0, 0, 1]))],
    )
    # No view cache: every call must reach the renderer, or a kept view would hide the broken one.
    service = RenderService(render_server.load_config(port=0, model_dir=models_dir, view_cache_size=0))
    with running(service) as address, make_channel(address) as ch:
        stub = render_pb2_grpc.RenderStub(ch)
        assert stub.RenderViews(request, timeout=WAIT_S).views
        made = BreakableRenderer.made
        BreakableRenderer.failing.set()
        try:
            with pytest.raises(grpc.RpcError) as e:
                stub.RenderViews(request, timeout=WAIT_S)
            assert e.value.code() == grpc.StatusCode.INTERNAL
            down_s = wait_for_status(address, NOT_SERVING, WAIT_S)
        finally:
            BreakableRenderer.failing.clear()
        up_s = wait_for_status(address, SERVING, WAIT_S)
        assert stub.RenderViews(request, timeout=WAIT_S).views
    assert BreakableRenderer.made > made  # healed by a new renderer: the dead one never renders again
    assert up_s < 10 * HEAL_RETRY_S
    figures(not_serving_after_s=down_s, serving_again_after_s=up_s, renderers_made=BreakableRenderer.made - made)
