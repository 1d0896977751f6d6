"""The index build's per-model work sent to render services (Render.DescribeModels) instead of
local worker processes: `cloudsketch index build --render-server HOST:PORT`.

Each address gets one channel and `calls` calls in flight at a time (a render service draws on one
GL thread while its other calls describe), and takes the next model as soon as one is done, so a
fast server does more. An address may be a DNS name (`dns:///render:50051`): gRPC's round_robin
(services.core.service_config) spreads its calls over every replica the name resolves to. gRPC
retries a call that finds a replica gone; a server still UNAVAILABLE after that is dropped and
its model goes to the others; any other failure stops the build, naming the model and the server.
"""

from __future__ import annotations

import logging
import os
import threading
from collections import deque
from collections.abc import Callable, Sequence

import grpc
import numpy as np
from tqdm import tqdm

from cloudsketch.v1 import common_pb2, render_pb2, render_pb2_grpc
from services.core.auth import TOKEN_ENV
from services.core.client import make_channel, service_channel
from services.core.convert import LINE_MODE_ENUMS
from services.core.model_store import ModelEntry

from .view_inputs import DRAWING_SIZE, DescriptorSpec, ModelViews, model_from_proto

log = logging.getLogger("cloudsketch.index")

DEFAULT_CALLS = 2  # per address: one drawing on the GL thread while the other describes
DEFAULT_TIMEOUT_S = 900.0  # one model's call: 142 views take seconds, a loaded replica's queue longer


class RenderServiceError(ValueError):
    """A render service could not do a model's share of the build."""


class RenderPool:
    def __init__(
        self,
        addresses: Sequence[str],
        calls: int = DEFAULT_CALLS,
        send_meshes: bool = False,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        config=None,
    ):
        """send_meshes: the models' bytes travel in the calls; else their ids, read by each render
        service from its own model store (CLOUDSKETCH_RENDER_MODEL_DIR: the same shared store).
        config: the retrieval service's (RetrievalConfig): with a signing key and no CLOUDSKETCH_TOKEN,
        the build calls as a service does (its own signed token, the service's TLS files: a Job in
        the cluster); else as a client (CLOUDSKETCH_TOKEN, CLOUDSKETCH_CA)."""
        if not addresses:
            raise ValueError("render pool: no render service addresses")
        if calls < 1:
            raise ValueError(f"render pool: calls per server must be >= 1, got {calls}")
        self.addresses, self.calls, self.send_meshes, self.timeout_s = list(addresses), calls, send_meshes, timeout_s
        self.config = config

    def channel(self, address: str) -> grpc.Channel:
        auth = getattr(self.config, "auth", None)
        signs = auth is not None and not auth.disabled and (auth.secret or auth.secret_file or auth.private_key_file)
        if signs and not os.environ.get(TOKEN_ENV):
            return service_channel(address, self.config, "index-build")
        return make_channel(address)

    def describe(
        self,
        entries: Sequence[ModelEntry],
        view_set: str,
        directions: np.ndarray,
        line_mode: str,
        spec: DescriptorSpec,
        progress: bool = False,
        sink: Callable[[int, ModelViews], None] | None = None,
    ) -> list[ModelViews | None]:
        """Every entry's ModelViews, in the entries' order; with `sink`, each is handed to
        sink(position, views) as it arrives (one at a time) and not kept."""
        run = _Run(self, entries, view_set, directions, line_mode, spec, progress, sink)
        return run.wait()

    def request(self, entry: ModelEntry, view_set: str, line_mode: str, spec: DescriptorSpec):
        if self.send_meshes:
            ref = common_pb2.ModelRef(mesh=common_pb2.Mesh(data=entry.path.read_bytes(), format=entry.format))
        else:
            ref = common_pb2.ModelRef(model_id=entry.id)
        return render_pb2.DescribeModelsRequest(
            models=[ref],
            view_set=view_set,
            line_mode=LINE_MODE_ENUMS[line_mode],
            descriptor=spec.name,
            descriptor_params_json=spec.params_json,
            **DRAWING_SIZE,
        )


class _Run:
    """One describe(): a queue of models, `calls` threads per address taking from it."""

    def __init__(self, pool: RenderPool, entries, view_set, directions, line_mode, spec, progress, sink):
        self.pool, self.entries, self.directions = pool, list(entries), np.asarray(directions)
        self.args = (view_set, line_mode, spec)
        self.jobs: deque[int] = deque(range(len(self.entries)))
        self.results: list[ModelViews | None] = [None] * len(self.entries)
        self.sink = sink
        self.pending = len(self.entries)
        self.down: set[str] = set()
        self.error: Exception | None = None
        self.cv = threading.Condition()
        self.bar = tqdm(total=len(self.entries), unit="model", desc="render services", disable=not progress)

    def wait(self) -> list[ModelViews | None]:
        channels = [self.pool.channel(a) for a in self.pool.addresses]
        try:
            threads = [
                threading.Thread(target=self._serve, args=(render_pb2_grpc.RenderStub(ch), address), daemon=True)
                for address, ch in zip(self.pool.addresses, channels, strict=True)
                for _ in range(self.pool.calls)
            ]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
        finally:
            self.bar.close()
            for ch in channels:
                ch.close()
        if self.error is not None:
            raise self.error
        if self.pending:
            raise RenderServiceError(f"render services {', '.join(sorted(self.down))} are unavailable")
        return self.results

    def _next(self, address: str) -> int | None:
        with self.cv:
            while not self.jobs and self.pending and self.error is None and address not in self.down:
                self.cv.wait()
            if not self.jobs or self.error is not None or address in self.down:
                return None
            return self.jobs.popleft()

    def _serve(self, stub, address: str) -> None:
        while (position := self._next(address)) is not None:
            entry = self.entries[position]
            try:
                reply = stub.DescribeModels(self.pool.request(entry, *self.args), timeout=self.pool.timeout_s)
                views = self._check(reply, entry)
            except grpc.RpcError as exc:
                self._failed(position, address, exc)
                continue
            except ValueError as exc:
                self._fail(RenderServiceError(f"render service {address}, model {entry.id}: {exc}"))
                return
            with self.cv:
                if self.sink is None:
                    self.results[position] = views
                else:
                    self.sink(position, views)
                self.pending -= 1
                self.cv.notify_all()
            self.bar.update()

    def _check(self, reply, entry: ModelEntry) -> ModelViews:
        """The answer for the one model asked, drawn from the build's own view directions."""
        got = np.array([[d.x, d.y, d.z] for d in reply.directions], dtype=np.float64).reshape(-1, 3)
        if got.shape != self.directions.shape or not np.allclose(got, self.directions, atol=1e-6):
            raise ValueError(f"its view set {self.args[0]!r} has other directions than this build's")
        if len(reply.models) != 1:
            raise ValueError(f"answered {len(reply.models)} models for 1")
        return model_from_proto(reply.models[0], len(self.directions))

    def _failed(self, position: int, address: str, exc: grpc.RpcError) -> None:
        entry = self.entries[position]
        if exc.code() != grpc.StatusCode.UNAVAILABLE:
            self._fail(
                RenderServiceError(f"render service {address}, model {entry.id}: {exc.code().name}: {exc.details()}")
            )
            return
        log.warning("render service %s is unavailable (%s); its models go to the others", address, exc.details())
        with self.cv:
            self.down.add(address)
            self.jobs.appendleft(position)
            self.cv.notify_all()

    def _fail(self, error: Exception) -> None:
        with self.cv:
            if self.error is None:
                self.error = error
            self.cv.notify_all()
