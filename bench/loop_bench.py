"""The modelling loop's figures: per-step latency (p50) through the session service, demo wall time.

    python -m bench.loop_bench [--sessions 10] [--out BENCHMARKS.md]

On the demo's own database (built and cached as `cloudsketch demo` does): each session is a
fresh sparse scan (2,000 points, 1% noise, 20% cap cut, random pose) of a random model, sketched
by the simulated user, then create -> sketch -> choose (ICP) -> extract contours -> re-sketch
-> choose -> export, timed at the client.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .core_bench import ROOT
from .report import machine, write_section

STEPS = (
    "CreateSession",
    "SubmitSketch",
    "ChooseModel",
    "ExtractContours",
    "SubmitSketch (edited)",
    "ChooseModel (edited)",
    "Export",
)


def run_sessions(n: int, seed: int) -> dict:
    from clients.cli.up import running_stack
    from clients.session_client import SessionClient
    from services.core import formats
    from services.core.geometry import Normalization
    from services.core.model_store import ModelStore
    from simulation.demo_database import ensure_database
    from simulation.scans import make_scan
    from simulation.user import DEMO_USER, TruthDrawer, edit_contours, sketch_scan

    models, index = ensure_database(None, progress=lambda m: print(m, flush=True))
    store = ModelStore(models)
    entries = store.list_models()
    rng = np.random.default_rng(seed)
    times = {s: [] for s in STEPS}
    rmse, fitness, correct = [], [], 0

    def timed(step, fn, *args, **kw):
        t = time.perf_counter()
        result = fn(*args, **kw)
        times[step].append(time.perf_counter() - t)
        return result

    with (
        TruthDrawer() as draw_truth,
        running_stack(models, index) as stack,
        SessionClient(stack.addresses["session"], stack.token_for(DEMO_USER), tls=stack.tls) as client,
    ):
        for i in range(n):
            target = entries[rng.integers(len(entries))]
            mesh, _ = store.load(target.id)
            scan = make_scan(mesh, 2000, seed=seed + i)
            camera, _, sketch = sketch_scan(draw_truth, scan, Normalization.of(scan.points), seed=seed + i)
            cloud = formats.export_point_cloud(scan.points, "f32")
            sid = timed("CreateSession", client.create, cloud, "f32").session_id
            timed("SubmitSketch", client.submit_sketch, sid, camera, png=formats.encode_png(sketch))
            chosen = timed("ChooseModel", client.choose, sid, 0)
            contours = timed("ExtractContours", client.contours, sid)
            edited = formats.encode_png(edit_contours(contours, sketch, seed=i))
            timed("SubmitSketch (edited)", client.submit_sketch, sid, camera, png=edited)
            timed("ChooseModel (edited)", client.choose, sid, 0)
            timed("Export", client.export, sid, "obj")
            rmse.append(chosen.inlier_rmse)
            fitness.append(chosen.fitness)
            correct += chosen.model_id == target.id
    return {
        "sessions": n,
        "p50_ms": {s: round(float(np.median(v)) * 1e3, 1) for s, v in times.items()},
        "p95_ms": {s: round(float(np.percentile(v, 95)) * 1e3, 1) for s, v in times.items()},
        "top1_correct": correct,
        "icp_rmse_median": round(float(np.median(rmse)), 4),
        "fitness_median": round(float(np.median(fitness)), 4),
    }


def demo_wall_time() -> dict:
    """`cloudsketch demo` wall time with its database cached (as a user's second run)."""
    with tempfile.TemporaryDirectory() as out:
        t = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "clients.cli.main", "demo", "--out", out], capture_output=True, text=True, check=True
        )
        wall = time.perf_counter() - t
        summary = json.loads((Path(out) / "summary.json").read_text())
    return {"demo_wall_s": round(wall, 1), "demo_summary": summary}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sessions", type=int, default=10)
    p.add_argument("--seed", type=int, default=100)
    p.add_argument("--out", type=Path, default=ROOT / "BENCHMARKS.md")
    args = p.parse_args(argv)
    host = machine()  # before the run loads the machine itself
    r = {**run_sessions(args.sessions, args.seed), **demo_wall_time()}
    print(json.dumps(r))
    d = r["demo_summary"]
    final = d["iterations"][-1]
    rows = "\n".join(f"| {s} | {r['p50_ms'][s]} | {r['p95_ms'][s]} |" for s in STEPS)
    body = f"""## The modelling loop: per-step latency on the demo database

Machine: {host}, {os.getloadavg()[0]:.1f} when it ended.
Command: `python -m bench.loop_bench --sessions {args.sessions}` ({time.strftime("%Y-%m-%d")}).
Data: the demo's parametric database (30 models, 5 classes, the index build's defaults: 142 views,
galif-cnn); each session a fresh 2,000-point scan (1% noise, 20% cap cut, random pose and scale) of a
random model; the session store is a private redis-server; times at the client over loopback gRPC.
SubmitSketch includes the geometric re-ranking (quick scaled ICP of the top 5 hits, concurrently on
the align service), and ChooseModel fits the chosen hit fully and renders the two overlays; with
`rerank_top = 0` (the paper's loop) SubmitSketch took about 210 ms and ChooseModel about 250 ms on a
quiet machine (galif-bof on 102 views, 2026-12-14).

| step | p50 ms | p95 ms |
|---|---|---|
{rows}

Top hit was the scanned model in {r["top1_correct"]} of {r["sessions"]} sessions; ICP after the first choice:
median RMSE {r["icp_rmse_median"]} and fitness {r["fitness_median"]} (unit-sphere units).

`cloudsketch demo` (database cached, seed 7): wall time {r["demo_wall_s"]} s; target {d["target"]}, final model
{d["final_model"]}, ICP RMSE {final["icp_rmse"]}, fitness {final["fitness"]}, mean cloud-to-model distance
{d["cloud_to_model_mean_distance_rel"] * 100:.2f}% of the cloud's size. The first run also builds the database's
index (see the demo's own output for that time).
"""
    write_section(args.out, "loop-bench", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
