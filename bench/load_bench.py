"""Many users at once through the session service: latency per step, errors, memory and CPU per sketch.

    python -m bench.load_bench --users N --think-s T --minutes M [--server HOST:PORT --token TOKEN]
                               [--models DIR --index DIR] [--separate] [--label NAME] [--out BENCHMARKS.md]

Without --server the bench starts the stack on --models and --index: `cloudsketch up` (the four
services in one process), or with --separate one `cloudsketch serve` process per service, so that
each one's memory and CPU are its own. Each simulated user loops: CreateSession with a scan,
SubmitSketch, ChooseModel, ListIterations, GetSession, DeleteSession, then thinks T seconds on
average (uniformly 0.5-1.5 T, and each user starts at a random moment of the first T, at least 2 s:
users in step would send their sketches in bursts that no lab sees).
Scans and sketches are the simulated user's (bench.sketch_cost.make_cases), each sketch shifted a
few pixels at random per submission so that no two submissions are the same drawing.

Every call has a deadline (expensive calls 30 s, cheap ones 5 s); a call counts as answered in
time when it succeeds or fails with any status other than DEADLINE_EXCEEDED. Reported: per step
p50/p95/p99 of the client's latency, success rate, errors by status code, each service process's
RSS (peak of samples taken every second) and its CPU, and the core-seconds of all the services'
CPU per successful SubmitSketch; SubmitSketch's percentiles also without the first minute
(WARMUP_S), once the services' caches hold the scans' views.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import os
import random
import secrets
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import grpc
import numpy as np

from .core_bench import ROOT
from .report import machine, write_section

STEPS = ("CreateSession", "SubmitSketch", "ChooseModel", "ListIterations", "GetSession", "DeleteSession")
EXPENSIVE = frozenset({"SubmitSketch", "ChooseModel"})
DEADLINE_S = {"expensive": 30.0, "cheap": 5.0}
SERVICES = ("render", "retrieval", "align", "session")
REPLICATED = ("render", "align")  # --replicas N starts N of each
CASES = 8
SHIFT_PX = 3
WARMUP_S = 60.0  # SubmitSketch is also reported without the calls that ended this early in the run


# --- the stack under test ------------------------------------------------------------------
def _python_env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


@contextlib.contextmanager
def up_stack(models: Path, index: Path):
    """`cloudsketch up --any-port` -> (session address, admin token, {"all four (one process)": pid})."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "clients.cli.main", "up", "--models", str(models), "--index", str(index), "--any-port"],
        stdout=subprocess.PIPE,
        text=True,
        env=_python_env(),
        start_new_session=True,
    )
    try:
        address = token = None
        for line in proc.stdout:
            words = line.split()  # "session  HOST:PORT", not "session store: ..."
            if len(words) == 2 and words[0] == "session":
                address = words[1]
            elif words[:1] == ["token:"]:
                token = words[1]
            elif line.startswith("all services healthy"):
                break
        if address is None or proc.poll() is not None:
            raise RuntimeError("cloudsketch up did not start (see its output above)")
        threading.Thread(target=proc.stdout.read, daemon=True).start()  # keep its pipe drained
        yield address, token, {"all four (one process)": proc.pid}
    finally:
        _stop(proc)


@contextlib.contextmanager
def separate_stack(models: Path, index: Path, replicas: int = 1):
    """One `cloudsketch serve` per service (`replicas` each of render and align, which their callers
    reach by round_robin over a static address list), wired by environment -> (session address,
    token, pids)."""
    from clients.cli.up import free_port
    from services.core.auth import AuthConfig, TokenAuthority
    from services.core.client import wait_healthy

    secret = secrets.token_urlsafe(48)
    counts = {name: replicas if name in REPLICATED else 1 for name in SERVICES}
    ports = {name: [free_port() for _ in range(counts[name])] for name in SERVICES}
    env = {**_python_env(), "CLOUDSKETCH_AUTH_SECRET": secret}
    targets = {name: _target(p) for name, p in ports.items()}
    for name in SERVICES:
        env[f"CLOUDSKETCH_{name.upper()}_MODEL_DIR"] = str(models)
    env["CLOUDSKETCH_RETRIEVAL_INDEX_DIR"] = str(index)
    env["CLOUDSKETCH_RETRIEVAL_RENDER_ADDRESS"] = targets["render"]
    for other in ("render", "retrieval", "align"):
        env[f"CLOUDSKETCH_SESSION_{other.upper()}_ADDRESS"] = targets[other]
    procs = {}
    try:
        for name in SERVICES:
            for i, port in enumerate(ports[name]):
                label = name if counts[name] == 1 else f"{name} {i + 1}"
                procs[label] = subprocess.Popen(
                    [sys.executable, "-m", "clients.cli.main", "serve", name],
                    env={  # each process its own metrics port, replicas too
                        **env,
                        f"CLOUDSKETCH_{name.upper()}_PORT": str(port),
                        f"CLOUDSKETCH_{name.upper()}_METRICS_PORT": str(free_port()),
                    },
                    stdout=subprocess.DEVNULL,
                    start_new_session=True,
                )
                wait_healthy(f"127.0.0.1:{port}", timeout=120)
        token = TokenAuthority(AuthConfig(mode="jwt", secret=secret)).issue("load-bench", "user")
        yield f"127.0.0.1:{ports['session'][0]}", token, {name: p.pid for name, p in procs.items()}
    finally:
        for p in procs.values():
            _stop(p)


def _target(ports: list[int]) -> str:
    """A gRPC target for the loopback ports: one address, or every one of them (round_robin)."""
    return f"127.0.0.1:{ports[0]}" if len(ports) == 1 else "ipv4:" + ",".join(f"127.0.0.1:{p}" for p in ports)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


class ProcessMeter:
    """Peak RSS (sampled every second) and CPU time of each process, with its children."""

    def __init__(self, pids: dict[str, int]):
        import psutil

        self.procs = {name: psutil.Process(pid) for name, pid in pids.items()}
        self.peak = dict.fromkeys(pids, 0)
        self._start = {name: self._cpu(p) for name, p in self.procs.items()}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()

    @staticmethod
    def _cpu(proc) -> float:
        t = proc.cpu_times()
        return t.user + t.system + sum(c.cpu_times().user + c.cpu_times().system for c in proc.children(True))

    def _sample(self) -> None:
        while not self._stop.wait(1.0):
            for name, p in self.procs.items():
                with contextlib.suppress(Exception):
                    self.peak[name] = max(self.peak[name], p.memory_info().rss)

    def stop(self) -> dict:
        self._stop.set()
        self._thread.join()
        return {
            name: {"rss_peak_mb": round(self.peak[name] / 2**20), "cpu_s": round(self._cpu(p) - self._start[name], 1)}
            for name, p in self.procs.items()
        }


# --- the users -------------------------------------------------------------------------------
class Recorder:
    def __init__(self):
        self.lock = threading.Lock()
        self.start = time.perf_counter()
        self.latency = collections.defaultdict(list)  # step -> seconds of the successful calls
        self.ended = collections.defaultdict(list)  # step -> when each of them ended, seconds into the run
        self.codes = collections.defaultdict(collections.Counter)  # step -> status name -> count
        self.late = collections.Counter()  # step -> DEADLINE_EXCEEDED count
        self.first_error: dict[str, str] = {}  # status name -> the first one's details (printed at the end)

    def call(self, step: str, fn, *args, **kw):
        timeout = DEADLINE_S["expensive" if step in EXPENSIVE else "cheap"]
        t = time.perf_counter()
        try:
            result = fn(*args, timeout=timeout, **kw)
        except grpc.RpcError as exc:
            code = exc.code().name
            with self.lock:
                self.codes[step][code] += 1
                self.late[step] += code == "DEADLINE_EXCEEDED"
                self.first_error.setdefault(code, f"{step}: {exc.details()}")
            return None
        with self.lock:
            now = time.perf_counter()
            self.latency[step].append(now - t)
            self.ended[step].append(now - self.start)
            self.codes[step]["OK"] += 1
        return result


def _shifted(png_image: np.ndarray, rng: random.Random) -> bytes:
    from services.core import formats

    dy, dx = rng.randint(-SHIFT_PX, SHIFT_PX), rng.randint(-SHIFT_PX, SHIFT_PX)
    return formats.encode_png(np.roll(png_image, (dy, dx), axis=(0, 1)))


def user(address: str, token: str, cases: list[dict], think_s: float, until: float, seed: int, rec: Recorder):
    from clients.session_client import SessionClient
    from cloudsketch.v1 import common_pb2, session_pb2
    from services.core import convert

    rng = random.Random(seed)
    time.sleep(rng.uniform(0, max(think_s, 2.0)))  # users do not start in step
    with SessionClient(address, token) as client:
        while time.time() < until:
            case = rng.choice(cases)
            info = rec.call(
                "CreateSession",
                client.stub.CreateSession,
                session_pb2.CreateSessionRequest(cloud=common_pb2.PointCloud(data=case["cloud"], format="f32")),
            )
            if info is not None:
                sid = info.session_id
                sketch = session_pb2.SubmitSketchRequest(
                    session_id=sid,
                    camera=convert.camera_to_proto(case["camera"]),
                    sketch=common_pb2.Image(data=_shifted(case["image"], rng)),
                )
                if rec.call("SubmitSketch", client.stub.SubmitSketch, sketch) is not None:
                    rec.call(
                        "ChooseModel",
                        client.stub.ChooseModel,
                        session_pb2.ChooseModelRequest(session_id=sid, iteration=-1, hit_index=0),
                    )
                rec.call(
                    "ListIterations", client.stub.ListIterations, session_pb2.ListIterationsRequest(session_id=sid)
                )
                rec.call("GetSession", client.stub.GetSession, session_pb2.GetSessionRequest(session_id=sid))
                rec.call("DeleteSession", client.stub.DeleteSession, session_pb2.DeleteSessionRequest(session_id=sid))
            time.sleep(think_s * rng.uniform(0.5, 1.5))  # nor fall into step


def prepared_cases(models: Path, seed: int) -> list[dict]:
    from services.core import formats
    from services.core.model_store import ModelStore

    from .sketch_cost import make_cases

    cases = make_cases(ModelStore(models), CASES, seed)
    for c in cases:
        c["image"] = formats.load_image(c.pop("png"))
    return cases


def run(args) -> dict:
    cases = prepared_cases(args.models, args.seed)
    if args.server:
        stack = contextlib.nullcontext((args.server, args.token or os.environ.get("CLOUDSKETCH_TOKEN"), {}))
    else:
        stack = (
            separate_stack(args.models, args.index, args.replicas)
            if args.separate
            else up_stack(args.models, args.index)
        )
    with stack as (address, token, pids):
        meter = ProcessMeter(pids) if pids else None
        rec = Recorder()
        start = time.time()
        until = start + args.minutes * 60
        threads = [
            threading.Thread(target=user, args=(address, token, cases, args.think_s, until, args.seed + i, rec))
            for i in range(args.users)
        ]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        wall = time.time() - start
        processes = meter.stop() if meter else {}
    return summarize(rec, processes, wall)


def summarize(rec: Recorder, processes: dict, wall: float) -> dict:
    steps = {}
    for step in STEPS:
        lat = np.asarray(rec.latency[step]) * 1e3
        calls = sum(rec.codes[step].values())
        percentiles = {f"p{q}_ms": round(float(np.percentile(lat, q)), 1) for q in (50, 95, 99)} if len(lat) else {}
        steps[step] = {
            "calls": calls,
            "ok": rec.codes[step]["OK"],
            "late": rec.late[step],
            "errors": {c: n for c, n in rec.codes[step].items() if c != "OK"},
            **percentiles,
        }
    sketches = steps["SubmitSketch"]["ok"]
    warm = np.asarray(rec.latency["SubmitSketch"])[np.asarray(rec.ended["SubmitSketch"]) > WARMUP_S] * 1e3
    steps["SubmitSketch"]["warm"] = (
        {"calls": len(warm), **{f"p{q}_ms": round(float(np.percentile(warm, q)), 1) for q in (50, 95, 99)}}
        if len(warm)
        else {}
    )
    cpu = sum(p["cpu_s"] for p in processes.values())
    return {
        "wall_s": round(wall, 1),
        "first_errors": rec.first_error,
        "steps": steps,
        "processes": processes,
        "core_s_per_sketch": round(cpu / sketches, 2) if sketches and processes else None,
    }


def _warm_line(warm: dict | None) -> str:
    if not warm:
        return f"No SubmitSketch ended after the first {WARMUP_S:g} s."
    return (
        f"SubmitSketch after the first {WARMUP_S:g} s ({warm['calls']} calls): p50 {warm['p50_ms']} ms, "
        f"p95 {warm['p95_ms']} ms, p99 {warm['p99_ms']} ms."
    )


def report(args, result: dict, host: str) -> str:
    rows = []
    for step, s in result["steps"].items():
        rate = f"{100 * s['ok'] / s['calls']:.1f}%" if s["calls"] else "-"
        errors = ", ".join(f"{c} {n}" for c, n in sorted(s["errors"].items())) or "none"
        rows.append(
            f"| {step} | {s['calls']} | {rate} | {s.get('p50_ms', '-')} | {s.get('p95_ms', '-')} | "
            f"{s.get('p99_ms', '-')} | {errors} |"
        )
    procs = "; ".join(
        f"{name}: RSS {p['rss_peak_mb']} MB, CPU {p['cpu_s']} s" for name, p in result["processes"].items()
    )
    late = sum(s["late"] for s in result["steps"].values())
    where = (
        f"the server at {args.server}"
        if args.server
        else f"one `cloudsketch serve` process per service ({args.replicas} each of render and align)"
        if args.separate
        else "`cloudsketch up` (one process)"
    )
    command = f"python -m bench.load_bench --users {args.users} --think-s {args.think_s:g} --minutes {args.minutes:g}"
    command += " --separate" if args.separate else ""
    command += f" --replicas {args.replicas}" if args.replicas != 1 else ""
    command += f" --server {args.server}" if args.server else f" --models {args.models} --index {args.index}"
    command += f" --label {args.label}" if args.label else ""
    title = f"{args.users} users, {args.think_s:g} s think time, {args.minutes:g} min"
    title += f", {args.replicas} render and {args.replicas} align processes" if args.separate else ""
    title += f", {args.label}" if args.label else ""
    return f"""### {title}

Machine: {host}, {os.getloadavg()[0]:.1f} when it ended.
Command: `{command}` ({time.strftime("%Y-%m-%d")}); stack: {where}.
Deadlines: expensive calls {DEADLINE_S["expensive"]:g} s, cheap ones {DEADLINE_S["cheap"]:g} s;
{late} calls ran past theirs.

| step | calls | success | p50 ms | p95 ms | p99 ms | errors |
|---|---|---|---|---|---|---|
{chr(10).join(rows)}

{_warm_line(result["steps"]["SubmitSketch"].get("warm"))}

Processes (peak RSS, CPU over the run): {procs or "not measured (a given server)"}.
Core-seconds of the services' CPU per successful sketch (every call of the loop included):
{result["core_s_per_sketch"]}.
"""


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--users", type=int, default=8)
    p.add_argument("--think-s", type=float, default=10.0)
    p.add_argument("--minutes", type=float, default=5.0)
    p.add_argument("--server", default=None, help="a running session service HOST:PORT (else the bench starts one)")
    p.add_argument("--token", default=None, help="a user token for --server (default CLOUDSKETCH_TOKEN)")
    p.add_argument("--models", type=Path, required=True, help="the model store (the scans are of its models)")
    p.add_argument("--index", type=Path, default=None, help="the index for the stack the bench starts")
    p.add_argument("--separate", action="store_true", help="one process per service instead of `cloudsketch up`")
    p.add_argument("--replicas", type=int, default=1, help="with --separate: render and align processes each")
    p.add_argument("--seed", type=int, default=100)
    p.add_argument(
        "--label", default=None, help="a name for the database (e.g. I300): in the section's title and marker"
    )
    p.add_argument("--out", type=Path, default=ROOT / "BENCHMARKS.md")
    args = p.parse_args(argv)
    if not args.server and args.index is None:
        p.error("--index is needed unless --server is given")
    if args.label is not None and not args.label.replace("-", "").replace("_", "").isalnum():
        p.error("--label: letters, digits, '-' and '_' only (it names the section's marker)")
    if args.replicas < 1 or (args.replicas > 1 and not args.separate):
        p.error("--replicas must be >= 1, and more than 1 needs --separate")
    host = machine()
    result = run(args)
    print(json.dumps(result), flush=True)
    stack = f"-separate-{args.replicas}" if args.separate else ""
    stack += f"-{args.label}" if args.label else ""
    write_section(args.out, f"load-bench-{args.users}u-{args.think_s:g}s{stack}", report(args, result, host))
    return 0


if __name__ == "__main__":
    sys.exit(main())
