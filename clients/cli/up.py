"""`cloudsketch up`: render, retrieval, align and session on one machine, until Ctrl-C.

The session store: the Redis at CLOUDSKETCH_REDIS_URL when set; else a private redis-server
when the binary exists; else the in-memory store (sessions then live in this process only).
`up`'s private Redis keeps its data (append-only file, fsync on every write) in --redis-dir,
default $XDG_DATA_HOME/cloudsketch/redis (~/.local/share/cloudsketch/redis), so sessions survive
a restart of `up`; one `up` at a time uses a directory (a lock file in it says which). The stacks
that tests, benchmarks and the demo start keep theirs in a temporary directory, removed afterwards.
Auth: the configured [auth] (e.g. CLOUDSKETCH_AUTH_SECRET) when it has a key, else a secret made
for this stack alone; `up` prints an admin token for it. --tls DIR serves every port with TLS
from a CA and certificate kept in DIR (made there when absent).
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import importlib
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from services.core.defaults import LOOPBACK

log = logging.getLogger("cloudsketch.up")

ORDER = ("render", "retrieval", "align", "session")
PR_SET_PDEATHSIG = 1  # linux/prctl.h


def free_port() -> int:
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def default_redis_dir() -> Path:
    """Where `cloudsketch up` keeps its private Redis's data: $XDG_DATA_HOME/cloudsketch/redis."""
    base = os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share"
    return Path(base) / "cloudsketch" / "redis"


@contextlib.contextmanager
def _locked(directory: Path):
    """Hold directory's lock file for the block: two Redis servers must not share one append-only file."""
    directory.mkdir(parents=True, exist_ok=True)
    with open(directory / "cloudsketch-up.lock", "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise RuntimeError(
                f"another `cloudsketch up` keeps its Redis data in {directory}; "
                "stop it or give --redis-dir another directory"
            ) from None
        yield directory


def die_with_parent() -> None:
    """In a child before exec (Linux): the kernel sends it SIGTERM when the thread that started it
    ends, so a parent killed outright (SIGKILL, a crash) leaves no private server behind. Elsewhere
    nothing: the parent's own SIGTERM handling stops the child on the way out."""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


@contextlib.contextmanager
def private_redis(data_dir: Path | None = None, binary: str = "redis-server"):
    """A redis-server on a free loopback port -> its URL. Its append-only file (fsync on every write)
    lives in data_dir, which it reloads when started again; None: a temporary directory, removed at the end."""

    port = free_port()
    with contextlib.ExitStack() as stack:
        if data_dir is None:
            workdir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="cloudsketch-redis-")))
        else:
            workdir = stack.enter_context(_locked(Path(data_dir).expanduser()))
        proc = subprocess.Popen(
            [
                binary,
                "--port",
                str(port),
                "--bind",
                LOOPBACK,
                "--save",
                "",
                "--appendonly",
                "yes",
                "--appendfsync",
                "always",
                "--dir",
                str(workdir),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            preexec_fn=die_with_parent,
        )
        url = f"redis://{LOOPBACK}:{port}/0"
        try:
            _wait_for_redis(url, proc)
            yield url
        finally:
            proc.terminate()  # SIGTERM: Redis flushes its append-only file and exits
            proc.wait(timeout=30)


def _wait_for_redis(url: str, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    """Until Redis answers PING (a large append-only file takes a while to load)."""
    import redis

    client = redis.Redis.from_url(url, socket_connect_timeout=0.5)
    deadline = time.monotonic() + timeout
    while True:
        try:
            client.ping()
            return
        except (redis.ConnectionError, redis.BusyLoadingError):
            if proc.poll() is not None:
                raise RuntimeError(f"redis-server exited with {proc.returncode}") from None
            if time.monotonic() > deadline:
                raise RuntimeError(f"redis-server at {url} did not answer within {timeout:.0f} s") from None
            time.sleep(0.05)
        finally:
            client.close()


@contextlib.contextmanager
def session_store_url(redis_dir: Path | None = None):
    """The Redis URL to use (None: the in-memory store), following the rule in the module doc;
    redis_dir: where a private Redis keeps its data (None: a temporary directory)."""
    url = os.environ.get("CLOUDSKETCH_REDIS_URL")
    if url:
        yield url
    elif shutil.which("redis-server"):
        with private_redis(redis_dir) as url:
            log.info(
                "session store: private redis-server at %s (data in %s)", url, redis_dir or "a temporary directory"
            )
            yield url
    else:
        log.warning(
            "no CLOUDSKETCH_REDIS_URL and no redis-server binary: using the in-memory store; "
            "sessions live in this process only"
        )
        yield None


def stack_overrides(
    models: Path, index: Path, redis_url: str | None, ports: dict | None = None, auth=None, tls=None
) -> dict:
    """Config overrides that wire the four services to each other (ports 0: any free one); auth and
    tls (None: each service's own config) are the same for all four. A stack on free ports serves
    no /metrics (nothing would know where to scrape, and a second stack would collide)."""
    common = {"model_dir": Path(models), "auth": auth, "tls": tls, **({} if ports else {"metrics_port": 0})}
    ports = ports or {}
    return {
        "render": {**common, "port": ports.get("render", 0)},
        "retrieval": {
            **common,
            "port": ports.get("retrieval", 0),
            "index_dir": Path(index),
            "render_address": lambda s: s.addresses["render"],
        },
        "align": {**common, "port": ports.get("align", 0)},
        "session": {
            **common,
            "port": ports.get("session", 0),
            "redis_url": redis_url,
            "render_address": lambda s: s.addresses["render"],
            "retrieval_address": lambda s: s.addresses["retrieval"],
            "align_address": lambda s: s.addresses["align"],
        },
    }


def stack_auth(config_path=None):
    """The configured [auth] when it names a key (or mode "none"), else one with a fresh secret."""
    import dataclasses

    from services.core.auth import AuthConfig, TokenAuthority, new_secret
    from services.core.config import load

    auth = load(AuthConfig, "auth", config_path)
    if auth.disabled:
        return auth
    try:
        if TokenAuthority(auth).can_sign:
            return auth
    except RuntimeError:  # no key configured
        pass
    log.info("auth: a secret made for this stack")
    return dataclasses.replace(
        auth, mode="jwt", secret=new_secret(), secret_file=None, public_key_file=None, private_key_file=None
    )


@contextlib.contextmanager
def running_stack(
    models: Path,
    index: Path,
    config_path=None,
    ports: dict | None = None,
    tls_dir: Path | None = None,
    redis_dir: Path | None = None,
):
    """The four services, healthy; the Stack knows their auth (token_for) and the CA to trust.
    redis_dir: where a private Redis keeps its data (None: a temporary directory)."""
    from services.core.client import wait_healthy
    from services.core.tls import ClientTls, ensure_certificates

    from .stack import run_stack

    auth = stack_auth(config_path)
    certs = ensure_certificates(tls_dir) if tls_dir else None
    tls = certs.server_config() if certs else None
    with (
        session_store_url(redis_dir) as url,
        run_stack(
            ORDER, config_path, overrides=stack_overrides(models, index, url, ports, auth=auth, tls=tls)
        ) as stack,
    ):
        stack.auth, stack.tls = auth, certs.client() if certs else ClientTls()
        for address in stack.addresses.values():
            wait_healthy(address, timeout=30, tls=stack.tls)
        stack.redis_url = url
        yield stack


def configured_ports(config_path=None) -> dict:
    """Each service's configured port (env or TOML, else services.core.defaults.PORTS)."""
    from .services import SERVICES

    return {name: importlib.import_module(SERVICES[name][0]).load_config(config_path).port for name in ORDER}


def run_up(args) -> int:
    from services.retrieval.server import load_config

    cfg = load_config(args.config)
    models = args.models or cfg.model_dir
    index = args.index or cfg.index_dir
    if models is None or index is None:
        raise SystemExit(
            "cloudsketch up: give --models DIR and --index DIR (or set CLOUDSKETCH_RETRIEVAL_MODEL_DIR "
            "and CLOUDSKETCH_RETRIEVAL_INDEX_DIR); build an index with `cloudsketch index build`"
        )
    ports = {} if args.any_port else configured_ports(args.config)
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    redis_dir = args.redis_dir or default_redis_dir()
    with running_stack(models, index, args.config, ports, tls_dir=args.tls, redis_dir=redis_dir) as stack:
        for name in ORDER:
            print(f"{name:<10} {stack.addresses[name]}", flush=True)
        where = (
            f"{stack.redis_url} (data in {redis_dir})"
            if stack.redis_url and not os.environ.get("CLOUDSKETCH_REDIS_URL")
            else stack.redis_url or "in-memory (this process only)"
        )
        print(f"session store: {where}", flush=True)
        token = stack.token_for("admin", "admin")
        print(f"token: {token}" if token else 'auth: mode "none" (no tokens checked)', flush=True)
        if stack.tls.ca_file:
            print(f"ca: {stack.tls.ca_file}", flush=True)
        print("all services healthy; Ctrl-C stops them", flush=True)
        stop.wait()
    print("stopped", flush=True)
    return 0
