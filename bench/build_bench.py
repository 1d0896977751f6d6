"""The index build's throughput on render services over gRPC, and its time per stage and model.

    python -m bench.build_bench --models DIR [--renders 1,2] [--local] [--renderers A,B] [--passes N] [--out JSON]

For each count R of --renders, starts R render service processes (`cloudsketch serve render` on
loopback ports, a throwaway auth secret) and runs the build of every model of DIR through them
(services.retrieval.build.build_index with render_servers), with the index defaults unless told
otherwise. --local also runs the local build (worker processes, as many as the largest R). Per
run: the wall seconds of drawing + describing and of fit + encode, models per minute, the
core-seconds (CPU time of the build process, its workers and the render processes), the load
average, and per model the mean seconds of each stage (draw, describe: where they ran; fit,
encode: the whole database's, divided by the models). --renderers runs all of that once per
renderer plugin (the render service's `renderer`, through CLOUDSKETCH_RENDER_RENDERER), the
renderers alternated --passes times so that they are compared side by side at the same load.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

from clients.cli.up import free_port
from services.core.client import wait_healthy


def _cpu_s(proc: psutil.Process) -> float:
    """CPU seconds of a process and its (waited-for) children so far."""
    t = proc.cpu_times()
    return t.user + t.system + t.children_user + t.children_system


def _start_renders(n: int, models: Path, env: dict, logs: Path) -> list[tuple[str, subprocess.Popen]]:
    out = []
    for i in range(n):
        port = free_port()
        log = open(logs / f"render-{i}.log", "w")  # noqa: SIM115 - closed with the process
        proc = subprocess.Popen(
            [sys.executable, "-m", "clients.cli.main", "serve", "render", "--port", str(port), "--metrics-port", "0"],
            env={**env, "CLOUDSKETCH_RENDER_MODEL_DIR": str(models)},
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        out.append((f"127.0.0.1:{port}", proc))
    for address, _ in out:
        wait_healthy(address, timeout=120)
    return out


def _stop(renders) -> float:
    """Stop the render processes; their CPU seconds."""
    total = 0.0
    for _, proc in renders:
        total += _cpu_s(psutil.Process(proc.pid))
        proc.terminate()
    for _, proc in renders:
        proc.wait(timeout=60)
    return total


def run(models: Path, renders: int | None, workers: int, build: dict) -> dict:
    """One build: on `renders` render services, or locally in `workers` processes (renders None)."""
    from services.retrieval.build import build_index

    me = psutil.Process()
    with tempfile.TemporaryDirectory(prefix="build-bench-") as tmp:
        servers, env = [], os.environ.copy()
        if renders:
            servers = _start_renders(renders, models, env, Path(tmp))
        load = os.getloadavg()[0]
        cpu0, start = _cpu_s(me), time.perf_counter()
        try:
            built = build_index(
                models,
                Path(tmp) / "index",
                workers=workers,
                progress=False,
                render_servers=[a for a, _ in servers],
                **build,
            )
        finally:
            # The bench's own CPU (its local workers included) before the render processes are
            # reaped: once waited for, their CPU would count among its children's too.
            wall, cpu = time.perf_counter() - start, _cpu_s(me) - cpu0
            render_cpu = _stop(servers) if servers else 0.0
        cpu += render_cpu
    n = built.models
    return {
        "renderer": os.environ.get("CLOUDSKETCH_RENDER_RENDERER", "configured"),
        "where": f"{renders} render service(s) over gRPC" if renders else f"{workers} local worker process(es)",
        "models": n,
        "views_per_model": built.views_per_model,
        "wall_s": round(wall, 1),
        "draw_describe_wall_s": round(built.render_s, 1),
        "fit_encode_wall_s": round(built.train_s, 1),
        "models_per_min_drawing": round(60 * n / built.render_s, 2),
        "core_s": round(cpu, 1),
        "core_s_render_services": round(render_cpu, 1),
        "load_1min_at_start": round(load, 1),
        "load_1min_at_end": round(os.getloadavg()[0], 1),
        "per_model_s": {k: round(v / n, 3) for k, v in built.stages.items()},
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--models", type=Path, required=True)
    p.add_argument("--renders", default="1,2", help="render service counts, comma-separated")
    p.add_argument("--local", action="store_true", help="also the local build")
    p.add_argument("--renderers", default=None, help="renderer plugins to compare, comma-separated")
    p.add_argument("--passes", type=int, default=1, help="with --renderers: how often each runs, alternated")
    p.add_argument("--descriptor", default=None)
    p.add_argument("--view-set", default=None)
    p.add_argument("--out", type=Path, default=None, help="write the results as JSON here too")
    args = p.parse_args(argv)
    # The render processes and this client share a throwaway secret: the build calls as a service.
    os.environ.setdefault("CLOUDSKETCH_AUTH_SECRET", secrets.token_hex(32))
    os.environ.pop("CLOUDSKETCH_TOKEN", None)
    counts = [int(c) for c in args.renders.split(",") if c]
    build = {"descriptor": args.descriptor, "view_set": args.view_set}
    results = []
    renderers = args.renderers.split(",") if args.renderers else [None]
    for _ in range(args.passes if args.renderers else 1):
        for renderer in renderers:
            if renderer is not None:
                os.environ["CLOUDSKETCH_RENDER_RENDERER"] = renderer  # the render processes inherit it
            results += [run(args.models, r, r, build) for r in counts]
            if args.local:
                results.append(run(args.models, None, max(counts, default=2), build))
    out = {"date": time.strftime("%Y-%m-%d"), "cores": os.cpu_count(), "runs": results}
    text = json.dumps(out, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
