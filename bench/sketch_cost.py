"""What one sketch costs: SubmitSketch's stages (search, re-ranking, thumbnails) and Retrieval.Search alone.

    python -m bench.sketch_cost --models DIR --index DIR [--sketches 12] [--json out.json]

The four services run in this process (as `cloudsketch up` does), so the process's CPU time
around a call is what the call cost all of them (core-seconds; the client's share is small).
Each sketch is the simulated user's drawing of a fresh 2,000-point scan of one of the models
(1% noise, 20% cap cut, random pose), cycling through the store; the first two are warm-up.
Prints one JSON object: per-stage medians, CPU per sketch, and each sketch's hits and fit
errors, so two trees can be compared on the same sketches; then ChooseModel of the top hit (its ICP,
unless the re-ranking's fit is reused, and two overlays) is timed too. --passes 2 submits the same sketches
again after the first pass: the second pass shows what the services' caches (rendered views,
described refinement rings, ICP targets) save when a view comes back, the first what a sketch costs
when nothing of it was drawn before.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np

WARMUP = 2


def cpu_seconds() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def make_cases(store, n: int, seed: int) -> list[dict]:
    from services.core import formats
    from services.core.geometry import Normalization
    from simulation.scans import make_scan
    from simulation.user import TruthDrawer, sketch_scan

    entries = store.list_models()
    cases = []
    with TruthDrawer() as draw_truth:
        for i in range(n):
            target = entries[i % len(entries)]
            mesh, _ = store.load(target.id)
            scan = make_scan(mesh, 2000, seed=seed + i)
            camera, _, sketch = sketch_scan(draw_truth, scan, Normalization.of(scan.points), seed=seed + i)
            cases.append(
                {
                    "target": target.id,
                    "camera": camera,
                    "png": formats.encode_png(sketch),
                    "cloud": formats.export_point_cloud(scan.points, "f32"),
                }
            )
    return cases


def measure(models: Path, index: Path, n: int, seed: int, passes: int = 1) -> dict:
    from clients.cli.up import running_stack
    from clients.session_client import SessionClient
    from cloudsketch.v1 import common_pb2, retrieval_pb2, retrieval_pb2_grpc
    from services.core.client import make_channel
    from services.core.model_store import ModelStore

    cases = make_cases(ModelStore(models), n + WARMUP, seed)
    rows = []
    with running_stack(models, index) as stack:
        token = stack.token_for("bench")
        with (
            SessionClient(stack.addresses["session"], token, tls=stack.tls) as client,
            make_channel(stack.addresses["retrieval"], token=token, tls=stack.tls) as channel,
        ):
            retrieval = retrieval_pb2_grpc.RetrievalStub(channel)
            for i, case in [(i, c) for _ in range(passes) for i, c in enumerate(cases)]:
                sid = client.create(case["cloud"], "f32").session_id
                c0, t0 = cpu_seconds(), time.perf_counter()
                resp = client.submit_sketch(sid, case["camera"], png=case["png"])
                t1, c1 = time.perf_counter(), cpu_seconds()
                stages = dict(client.iterations(sid).iterations[-1].timings)
                c2, t2 = cpu_seconds(), time.perf_counter()
                retrieval.Search(retrieval_pb2.SearchRequest(sketch=common_pb2.Image(data=case["png"])), timeout=60)
                t3, c3 = time.perf_counter(), cpu_seconds()
                client.choose(sid, 0)
                t4, c4 = time.perf_counter(), cpu_seconds()
                client.delete(sid)
                if i < WARMUP:
                    continue
                rows.append(
                    {
                        "pass": len(rows) // n,
                        "target": case["target"],
                        "submit_s": t1 - t0,
                        "submit_cpu_s": c1 - c0,
                        "search_direct_s": t3 - t2,
                        "search_direct_cpu_s": c3 - c2,
                        "choose_s": t4 - t3,
                        "choose_cpu_s": c4 - c3,
                        **stages,
                        "hits": [h.hit.model_id for h in resp.hits],
                        "fit_errors": [round(h.fit_error, 5) for h in resp.hits if h.fit_error],
                    }
                )
    keys = (
        "submit_s",
        "submit_cpu_s",
        "search_s",
        "rerank_s",
        "thumbnails_s",
        "search_direct_s",
        "search_direct_cpu_s",
        "choose_s",
        "choose_cpu_s",
    )
    first = [r for r in rows if r["pass"] == 0]
    return {
        "sketches": len(first),
        "median": _medians(first, keys),
        "median_by_pass": [_medians([r for r in rows if r["pass"] == p], keys) for p in range(passes)],
        "top1_correct": sum(r["hits"][0] == r["target"] for r in first),
        "rows": rows,
    }


def _medians(rows: list[dict], keys) -> dict:
    return {k: round(float(np.median([r.get(k, 0.0) for r in rows])), 4) for k in keys}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--models", type=Path, required=True)
    p.add_argument("--index", type=Path, required=True)
    p.add_argument("--sketches", type=int, default=12)
    p.add_argument("--seed", type=int, default=100)
    p.add_argument("--passes", type=int, default=1, help="submit the same sketches this many times")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    result = measure(args.models, args.index, args.sketches, args.seed, args.passes)
    text = json.dumps(result)
    if args.json:
        args.json.write_text(text)
    print(json.dumps(result["median_by_pass"]), result["top1_correct"], flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
