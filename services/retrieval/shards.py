"""A large index build in shards: each shard draws and describes its share of the models and
writes it to a shard directory; the merge fits the descriptor on them (at most fit_models of them:
fit_sample) and writes the index (into any backend). `cloudsketch index build --shard I/N --out
SHARDS`, then `cloudsketch index merge --shards SHARDS --out INDEX`; deploy/k8s/index-sharded runs
them as an indexed Job.

Shard I of N takes models I, I + N, I + 2N, ... of the store's listing (each shard a mix of the
categories); the merge puts them back in the listing's order, so the fit sees what one build
would: the same index. The merge reads the shard files one model's message at a time: it holds the
fit's sample and one model more, not the whole database. A shard is two files, written whole then
renamed (a retried pod overwrites its own): shard-I-of-N.json (what was drawn how, and its models)
and shard-I-of-N.pb (one length-prefixed DescribedModel message per model).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from services.core.model_store import ModelEntry

from .build import BuildPlan, BuildReport, ModelViews, stage_seconds
from .fit_sample import check_fit_models
from .model_records import ModelRecords, framed, record_spans
from .view_inputs import DescriptorSpec

FORMAT = 1


def parse_shard(text: str) -> tuple[int, int]:
    """ "I/N" -> (I, N), 0 <= I < N."""
    try:
        i, n = (int(part) for part in text.split("/"))
    except ValueError:
        raise ValueError(f"shard {text!r}: expected I/N, e.g. 0/8") from None
    if not 0 <= i < n:
        raise ValueError(f"shard {text!r}: need 0 <= I < N")
    return i, n


def _stem(i: int, n: int) -> str:
    return f"shard-{i:04d}-of-{n:04d}"


def _listing_digest(entries: list[ModelEntry]) -> str:
    """The store's listing the shards were cut from: every shard of one build has the same."""
    return hashlib.sha256("\n".join(e.id for e in entries).encode()).hexdigest()


@dataclass(frozen=True)
class ShardReport:
    path: Path
    models: int
    seconds: float
    stages: dict


def build_shard(
    plan: BuildPlan,
    out: Path,
    shard: tuple[int, int],
    workers=None,
    render_servers=(),
    send_meshes=False,
    progress=False,
) -> ShardReport:
    """Draw and describe shard `shard` = (I, N) of plan's models; write it into directory `out`."""
    i, n = shard
    start = time.perf_counter()
    positions = list(range(i, len(plan.entries), n))
    entries = [plan.entries[p] for p in positions]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stem = _stem(i, n)
    written: list[int] = []  # the models' order in the .pb file: as they are done
    stages = {"draw": 0.0, "describe": 0.0}
    tmp = out / f".{stem}.pb.{os.getpid()}.tmp"
    try:
        with open(tmp, "wb") as pb:

            def sink(k: int, views: ModelViews) -> None:  # each model written as it comes: bounded memory
                pb.write(framed(entries[k].id, views))
                written.append(k)
                stages["draw"] += views.draw_s
                stages["describe"] += views.describe_s

            if entries:
                plan.describe(entries, workers, render_servers, send_meshes, progress, sink)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, out / f"{stem}.pb")
    header = {
        "format": FORMAT,
        "shard": [i, n],
        "view_set": plan.view_set,
        "line_mode": plan.drawing.line_mode,
        "directions": np.asarray(plan.drawing.directions).tolist(),
        "camera_params": plan.drawing.camera_params,
        "descriptor": {"name": plan.spec.name, "params": plan.spec.params},
        "listing": {"models": len(plan.entries), "sha256": _listing_digest(plan.entries)},
        "models": [
            {
                "position": positions[k],
                "id": entries[k].id,
                "category": entries[k].category,
                "source": str(entries[k].path),
            }
            for k in written
        ],
    }
    _write_atomic(out / f"{stem}.json", json.dumps(header).encode())  # last: its presence marks the shard done
    return ShardReport(out / f"{stem}.json", len(entries), time.perf_counter() - start, stages)


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def missing_shards(shards: Path) -> tuple[int, list[int]]:
    """(N, the shard numbers not written yet); N = 0 when no shard is there."""
    headers = sorted(Path(shards).glob("shard-*-of-*.json"))
    if not headers:
        return 0, []
    n = int(headers[0].stem.rsplit("-", 1)[1])
    done = {int(h.stem.split("-")[1]) for h in headers if h.stem.endswith(f"-of-{n:04d}")}
    return n, [i for i in range(n) if i not in done]


def wait_for_shards(shards: Path, wait_s: float, poll_s: float = 5.0) -> None:
    """Until every shard of the build in `shards` is written (an indexed Job's pods finish in any
    order); raises after wait_s seconds, naming those still missing."""
    deadline = time.monotonic() + wait_s
    while True:
        n, missing = missing_shards(shards)
        if n and not missing:
            return
        if time.monotonic() >= deadline:
            what = f"shards {missing} of {n}" if n else "any shard"
            raise ValueError(f"{shards}: {what} not written after {wait_s:.0f} s")
        time.sleep(poll_s)


def merge_shards(
    shards: Path, out: Path, backend: str | None = None, config_path=None, fit_models: int | None = None
) -> BuildReport:
    """Fit the descriptor on the shards' models (at most fit_models, None: the retrieval service's
    cap; fit_sample), encode every one into `backend` (None: the retrieval service's), reading
    them from the shard files one at a time, and write the index to `out`."""
    check_fit_models(fit_models)
    n, missing = missing_shards(shards)
    if not n or missing:
        raise ValueError(
            f"{shards}: " + (f"shards {missing} of {n} are missing" if n else "no shards (shard-I-of-N.json)")
        )
    headers = [json.loads((Path(shards) / f"{_stem(i, n)}.json").read_text()) for i in range(n)]
    first = headers[0]
    for key in ("format", "view_set", "line_mode", "directions", "camera_params", "descriptor", "listing"):
        differ = [h["shard"][0] for h in headers if h[key] != first[key]]
        if differ:
            raise ValueError(f"{shards}: shards {differ} differ from shard 0 in {key} (not one build's shards)")
    rows = []
    for h in headers:
        path = Path(shards) / f"{_stem(h['shard'][0], n)}.pb"
        spans = record_spans(path)
        if len(spans) != len(h["models"]):
            raise ValueError(f"{path}: {len(spans)} models, its header lists {len(h['models'])}")
        rows += [(m, path, span) for m, span in zip(h["models"], spans, strict=True)]
    rows.sort(key=lambda row: row[0]["position"])
    if [m["position"] for m, _, _ in rows] != list(range(first["listing"]["models"])):
        raise ValueError(f"{shards}: the shards do not hold every model of the listing once")
    entries = [
        ModelEntry(m["id"], m["category"], Path(m["source"]), Path(m["source"]).suffix.lstrip(".")) for m, _, _ in rows
    ]
    records = ModelRecords([(m["id"], path, span) for m, path, span in rows], len(first["directions"]))
    plan = _plan_of(first, entries, config_path)
    start = time.perf_counter()
    timings: dict = {}
    index = plan.index(entries, records, backend, timings, fit_models)
    trained = time.perf_counter() - start
    index.save(out)
    return BuildReport(
        index, len(entries), len(plan.drawing.directions), 0.0, trained, stage_seconds(records.described(), timings)
    )


def _plan_of(header: dict, entries: list[ModelEntry], config_path) -> BuildPlan:
    from .build import ViewDrawing
    from .server import load_config

    drawing = ViewDrawing("", "", np.asarray(header["directions"], dtype=np.float64), header["line_mode"])
    spec = DescriptorSpec(header["descriptor"]["name"], header["descriptor"]["params"])
    return BuildPlan(entries, header["view_set"], drawing, spec, load_config(config_path))
