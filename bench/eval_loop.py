"""The modelling loop as the paper's user study (its Table 1), with a simulated user.

    python -m bench.eval_loop --models DIR --index DIR --regime in-database|leave-one-out \
        [--classes Cup,Chair,Table,Vase,FourLeg] [--limit N] [--seed S] [--out results.json]

Everything goes through the real services (clients.cli.up.running_stack: render, retrieval,
align and session over gRPC, session state in a private redis-server). For each target mesh:

1. a scan: make_scan (2,000 points, Gaussian noise 0.01, a 20% cap cut away, a random rigid pose
   and scale, all from the target's seed; `--scan hard`: HARD_SCAN's 500 points, 1.5% noise, 40% cut
   away, held to HARD_TARGETS; --points/--noise/--cut set each); CreateSession with it;
2. the user's view and sketch (simulation.user.sketch_scan): doodle() of the true mesh's line
   drawing from that view;
3. SubmitSketch; the user takes the top hit; ChooseModel (ICP);
4. if the chosen model is wrong, ExtractContours, edit them toward the target
   (simulation.user.edit_contours with the user's own sketch) and SubmitSketch again, up to
   `max_sketches` (5) sketches in all.

"Wrong" depends on the regime:
- in-database (the paper's setting): the chosen model is not the target itself;
- leave-one-out: the chosen model is not of the target's class. The target must not be
  retrievable, and building an index per target is too slow, so the user asks for k + 1 hits and
  takes the first hit that is not the target (ChooseModel's hit_index). The index's vocabulary
  and idf weights were still trained with the target's views in them: a slightly optimistic
  leave-one-out.

Figures, per run (Table 1 of the paper plus the targets in TARGETS):
- times of sketching: SubmitSketch calls per target (min / max / mean / std); a target that never
  succeeds counts max_sketches;
- sketch similarity: the final chosen hit's score (cosine similarity of its best view);
- ICP error: the final ChooseModel's inlier RMSE, in the cloud's normalised frame (the cloud
  centred and scaled to the unit bounding sphere, radius 1), i.e. unit-sphere units;
- success rate within max_sketches;
- the final model's Chamfer distance (and F-score at 0.02, watertightness) to the true mesh, both
  in the cloud's normalised frame: the true (normalised) mesh placed by the scan's true transform,
  the final model (the model store's normalised mesh) placed by the pose ListIterations reports
  for the session's current iteration. Chamfer: bench.geometry_metrics (exact point-to-surface,
  mean of the two directed means).
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from bench.progress import note, progress_bar
from bench.report import print_result, save_results

REGIMES = ("in-database", "leave-one-out")
PAPER_CLASSES = ("Cup", "Chair", "Table", "Vase", "FourLeg")
USER = "eval-loop"  # the subject of the evaluation's token
PAPER = {"times_mean": 1.67, "icp_error_mean": 0.0537}
# chamfer_mean: half of ball pivoting's 0.0303 on the same scans (exact distances, BENCHMARKS.md),
# which is below Poisson's half (0.0244).
TARGETS = {
    "in-database": {
        "success_rate": 0.95,
        "times_mean": 1.5,
        "icp_error_mean": 0.03,
        "chamfer_mean": 0.015,
        "f_score_mean": 0.9,
    },
    "leave-one-out": {"success_rate": 0.90},
}
# Scans a poor scanner makes: few points, much of the object unseen, more noise; held to its own bar.
HARD_SCAN = {"n_points": 500, "cap_fraction": 0.4, "noise": 0.015}
HARD_TARGETS = {
    "in-database": {"success_rate": 0.95, "chamfer_mean": 0.01, "f_score_mean": 0.9},
    "leave-one-out": {"success_rate": 0.95},
}


@dataclass(frozen=True)
class LoopSettings:
    regime: str = "in-database"
    max_sketches: int = 5
    n_points: int = 2000
    noise: float = 0.01
    cap_fraction: float = 0.2
    k: int = 5  # hits shown to the user per sketch (leave-one-out asks for k + 1)
    chamfer_samples: int = 10000
    seed: int = 0

    def __post_init__(self):
        if self.regime not in REGIMES:
            raise ValueError(f"regime must be one of {', '.join(REGIMES)}, got {self.regime!r}")
        if self.max_sketches < 1:
            raise ValueError(f"max_sketches must be >= 1, got {self.max_sketches}")
        if self.k < 1:
            raise ValueError(f"k must be >= 1, got {self.k}")
        if self.n_points < 10 or not 0 <= self.noise < 0.2 or not 0 <= self.cap_fraction < 0.9:
            raise ValueError(
                f"scan settings out of range: points {self.n_points} (>= 10), noise {self.noise} (0-0.2), "
                f"cut {self.cap_fraction} (0-0.9)"
            )

    @property
    def hard_scan(self) -> bool:
        return all(getattr(self, key) == value for key, value in HARD_SCAN.items())

    @property
    def targets(self) -> dict:
        """The bar this run is held to: the poor-scan one for HARD_SCAN's scans, else the standard one."""
        return (HARD_TARGETS if self.hard_scan else TARGETS)[self.regime]


def select_targets(entries, classes, limit: int | None, seed: int) -> list:
    """Deterministic targets: each class's models in a seeded order, interleaved class by class,
    so that the first `limit` hold about limit / len(classes) of each class."""
    rng = np.random.default_rng(seed)
    per_class = []
    for cls in classes:
        members = [e for e in entries if e.category == cls]
        if not members:
            raise SystemExit(f"no models of class {cls!r} in the model store")
        per_class.append([members[i] for i in rng.permutation(len(members))])
    out = [group[i] for i in range(max(map(len, per_class))) for group in per_class if i < len(group)]
    return out[:limit] if limit else out


def pick_hit(hits, target_id: str, regime: str) -> int | None:
    """The user's choice: the top hit; in leave-one-out the top hit that is not the target."""
    for i, h in enumerate(hits):
        if regime == "in-database" or h.hit.model_id != target_id:
            return i
    return None


def is_success(model_id: str, category: str, target, regime: str) -> bool:
    return model_id == target.id if regime == "in-database" else category == target.category


def run_target(client, store, draw_truth, target, settings: LoopSettings, target_seed: int) -> dict:
    """One simulated user session on one target -> its record (JSON-ready)."""
    from bench.geometry_metrics import compare, is_watertight
    from services.core import convert, formats
    from services.core.geometry import Normalization
    from simulation.scans import make_scan
    from simulation.user import edit_contours, sketch_scan

    t0 = time.perf_counter()
    truth, _ = store.load(target.id)
    scan = make_scan(
        truth, n_points=settings.n_points, noise=settings.noise, cap_fraction=settings.cap_fraction, seed=target_seed
    )
    info = client.create(formats.export_point_cloud(scan.points, "ply"), "ply")
    sid = info.session_id
    # The session's own normalisation of the cloud defines the frame everything is measured in.
    cloud_norm = Normalization(
        center=(info.cloud_center.x, info.cloud_center.y, info.cloud_center.z), scale=info.cloud_scale
    )
    camera, true_pose, sketch = sketch_scan(draw_truth, scan, cloud_norm, seed=target_seed)
    k = settings.k + (1 if settings.regime == "leave-one-out" else 0)
    steps, current, success = [], sketch, False
    try:
        for attempt in range(1, settings.max_sketches + 1):
            hits = client.submit_sketch(sid, camera, png=formats.encode_png(current), k=k).hits
            idx = pick_hit(hits, target.id, settings.regime)
            if idx is None:
                raise RuntimeError(f"no usable hit for {target.id} (k={k})")
            chosen = client.choose(sid, idx)
            hit = hits[idx].hit
            ranks = [i for i, h in enumerate(hits) if h.hit.model_id == target.id]
            success = is_success(chosen.model_id, hit.category, target, settings.regime)
            steps.append(
                {
                    "sketch": attempt,
                    "hit_index": idx,
                    "model_id": chosen.model_id,
                    "category": hit.category,
                    "score": float(hit.score),
                    "fitness": float(chosen.fitness),
                    "icp_rmse": float(chosen.inlier_rmse),
                    "target_rank": ranks[0] if ranks else None,
                    # as shown to the user: enough to replay other re-ranking weights offline
                    "hits": [
                        {"model_id": h.hit.model_id, "score": float(h.hit.score), "fit_error": float(h.fit_error)}
                        for h in hits
                    ],
                }
            )
            if success or attempt == settings.max_sketches:
                break
            current = edit_contours(client.contours(sid), sketch, seed=target_seed + attempt)
        listing = client.iterations(sid)
        final_it = listing.iterations[listing.current_iteration]
        pose = convert.matrix_from_proto(final_it.pose)
        final_mesh, _ = store.load(final_it.chosen_model_id)
        final_mesh.apply_transform(pose)
        truth_placed = scan.mesh.copy()
        truth_placed.apply_transform(true_pose)
        cmp = compare(final_mesh, truth_placed, n=settings.chamfer_samples, seed=target_seed)
        pose_error = _pose_error(pose, true_pose) if final_it.chosen_model_id == target.id else None
        # Watertight as the user gets it: the exported file, against the database model itself.
        exported = formats.load_mesh(client.export(sid, "ply").mesh.data, "ply")
        watertight = is_watertight(exported)
        database_watertight = is_watertight(store.load(final_it.chosen_model_id)[0])
    finally:
        client.delete(sid)
    return {
        "target": target.id,
        "class": target.category,
        "seed": target_seed,
        "success": success,
        "times_of_sketching": len(steps),
        "final_model": final_it.chosen_model_id,
        "final_class": steps[-1]["category"],
        "sketch_similarity": float(final_it.chosen_score),
        "icp_error": float(final_it.inlier_rmse),
        "icp_fitness": float(final_it.fitness),
        # the target itself chosen: how far ICP's pose is from the truth (why a right model can fit badly)
        "pose_error": pose_error,
        "chamfer": cmp.chamfer,
        "f_score": cmp.f_score,
        "watertight": watertight,
        "database_watertight": database_watertight,
        "steps": steps,
        "wall_s": round(time.perf_counter() - t0, 2),
    }


def _stats(values) -> dict:
    v = np.asarray(list(values), dtype=float)
    if not len(v):
        return {"n": 0}
    return {
        "n": int(len(v)),
        "min": float(v.min()),
        "max": float(v.max()),
        "mean": float(v.mean()),
        "std": float(v.std()),
        "median": float(np.median(v)),
    }


def _pose_error(pose: np.ndarray, true_pose: np.ndarray) -> dict:
    """The fitted pose against the true one (both similarity transforms of the same model):
    the rotation between them in degrees, and the ratio of their scales."""
    from scipy.spatial.transform import Rotation

    a, b = np.asarray(pose)[:3, :3], np.asarray(true_pose)[:3, :3]
    sa, sb = np.cbrt(np.linalg.det(a)), np.cbrt(np.linalg.det(b))
    angle = np.degrees(Rotation.from_matrix((a / sa) @ (b / sb).T).magnitude())
    return {"rotation_deg": round(float(angle), 2), "scale_ratio": round(float(sa / sb), 4)}


def summarize(records: list[dict], settings: LoopSettings) -> dict:
    ok = [r for r in records if r["success"]]
    by_class = {}
    for r in records:
        c = by_class.setdefault(r["class"], {"n": 0, "success": 0})
        c["n"] += 1
        c["success"] += int(r["success"])

    def share(flags) -> float:
        flags = list(flags)
        return float(np.mean(flags)) if flags else 0.0

    summary = {
        "targets": len(records),
        "success_rate": share(r["success"] for r in records),
        "right_class_rate": share(r["final_class"] == r["class"] for r in records),
        "first_sketch_success_rate": share(r["success"] and r["times_of_sketching"] == 1 for r in records),
        "times_of_sketching": _stats(r["times_of_sketching"] for r in records),
        "times_of_sketching_successful": _stats(r["times_of_sketching"] for r in ok),
        "sketch_similarity": _stats(r["sketch_similarity"] for r in records),
        "icp_error": _stats(r["icp_error"] for r in records),
        "icp_error_successful": _stats(r["icp_error"] for r in ok),
        "chamfer": _stats(r["chamfer"] for r in records),
        "chamfer_successful": _stats(r["chamfer"] for r in ok),
        "f_score": _stats(r["f_score"] for r in records),
        "watertight_rate": share(r["watertight"] for r in records),
        "watertight_kept": all(r["watertight"] for r in records if r["database_watertight"]),
        "per_class_success": {c: v["success"] / v["n"] for c, v in by_class.items()},
    }
    t = settings.targets
    checks = {"success_rate": summary["success_rate"] >= t["success_rate"]}
    if "times_mean" in t:
        checks["times_mean"] = summary["times_of_sketching"].get("mean", np.inf) <= t["times_mean"]
        checks["icp_error_mean"] = summary["icp_error"].get("mean", np.inf) <= t["icp_error_mean"]
    if "chamfer_mean" in t:
        checks["chamfer_mean"] = summary["chamfer"].get("mean", np.inf) <= t["chamfer_mean"]
        checks["f_score_mean"] = summary["f_score"].get("mean", 0.0) >= t["f_score_mean"]
        checks["watertight_kept"] = summary["watertight_kept"]
    summary["targets_met"] = checks
    return summary


def run_loop(
    models: Path,
    index: Path,
    settings: LoopSettings,
    classes=PAPER_CLASSES,
    limit: int | None = None,
    config_path=None,
    progress: bool = True,
) -> dict:
    """Run the simulated user on every selected target through a fresh stack -> the results dict
    (progress: a bar and a line per target on stderr)."""
    from clients.cli.up import running_stack
    from clients.session_client import SessionClient
    from services.core.model_store import ModelStore
    from simulation.user import TruthDrawer

    store = ModelStore(models)
    targets = select_targets(store.list_models(), classes, limit, settings.seed)
    records = []
    start = time.perf_counter()
    with (
        TruthDrawer() as draw_truth,
        running_stack(models, index, config_path) as stack,
        SessionClient(stack.addresses["session"], stack.token_for(USER), tls=stack.tls) as client,
    ):
        for i, target in enumerate(progress_bar(targets, unit="target", desc="loop", enabled=progress)):
            rec = run_target(client, store, draw_truth, target, settings, settings.seed * 100_003 + i)
            records.append(rec)
            if progress:
                note(
                    f"[{i + 1}/{len(targets)}] {rec['target']:<14} -> {rec['final_model']:<14} "
                    f"sketches {rec['times_of_sketching']} {'ok ' if rec['success'] else 'FAIL'} "
                    f"score {rec['sketch_similarity']:.3f} icp {rec['icp_error']:.4f} "
                    f"chamfer {rec['chamfer']:.4f} ({rec['wall_s']:.1f} s)"
                )
    return {
        "settings": asdict(settings),
        "classes": list(classes),
        "limit": limit,
        "models": str(models),
        "index": str(index),
        "units": "ICP error and Chamfer in the cloud's normalised frame (unit bounding sphere, radius 1)",
        "machine": {"platform": platform.platform(), "python": platform.python_version()},
        "wall_s": round(time.perf_counter() - start, 1),
        "summary": summarize(records, settings),
        "paper": PAPER,
        "targets": settings.targets,
        "records": records,
    }


def format_table(results: dict) -> str:
    s, regime = results["summary"], results["settings"]["regime"]
    t = LoopSettings(**results["settings"]).targets

    def row(name, st, fmt="{:.4f}", target="", paper=""):
        if not st.get("n"):
            return f"{name:<34}{'-':>8}"
        vals = "".join(f"{fmt.format(st[key]):>9}" for key in ("min", "max", "mean", "std"))
        return f"{name:<34}{vals}{target:>12}{paper:>9}"

    lines = [
        f"loop evaluation, regime {regime}: {s['targets']} targets, seed {results['settings']['seed']}, "
        f"up to {results['settings']['max_sketches']} sketches, {results['wall_s']} s; scans of "
        f"{results['settings']['n_points']} points, noise {results['settings']['noise']}, "
        f"{results['settings']['cap_fraction']:.0%} cut away",
        f"{'':<34}{'min':>9}{'max':>9}{'mean':>9}{'std':>9}{'target':>12}{'paper':>9}",
        row(
            "times of sketching",
            s["times_of_sketching"],
            "{:.2f}",
            f"<= {t['times_mean']}" if "times_mean" in t else "",
            str(PAPER["times_mean"]),
        ),
        row("  (successful targets)", s["times_of_sketching_successful"], "{:.2f}"),
        row("sketch similarity (chosen hit)", s["sketch_similarity"]),
        row(
            "ICP error (inlier RMSE, unit sph.)",
            s["icp_error"],
            "{:.4f}",
            f"<= {t['icp_error_mean']}" if "icp_error_mean" in t else "",
            str(PAPER["icp_error_mean"]),
        ),
        row(
            "Chamfer to true mesh (unit sph.)",
            s["chamfer"],
            "{:.4f}",
            f"<= {t['chamfer_mean']}" if "chamfer_mean" in t else "",
        ),
        row("  (successful targets)", s["chamfer_successful"]),
        row("F-score @0.02", s["f_score"], "{:.3f}", f">= {t['f_score_mean']}" if "f_score_mean" in t else ""),
        f"{'success within ' + str(results['settings']['max_sketches']) + ' sketches':<34}"
        f"{s['success_rate'] * 100:>8.1f}%{'>= ' + str(int(t['success_rate'] * 100)) + '%':>39}",
        f"{'right class (final model)':<34}{s['right_class_rate'] * 100:>8.1f}%",
        f"{'watertight exports':<34}{s['watertight_rate'] * 100:>8.1f}%"
        f"  (every one whose database model is: {'yes' if s['watertight_kept'] else 'NO'})",
        f"{'success with the first sketch':<34}{s['first_sketch_success_rate'] * 100:>8.1f}%",
        "per class success: " + ", ".join(f"{c} {v * 100:.0f}%" for c, v in s["per_class_success"].items()),
        "targets met: " + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in s["targets_met"].items()),
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.eval_loop", description=__doc__.split("\n\n")[0])
    p.add_argument("--models", type=Path, required=True, help="model store folder (<Class>/<model>.<ext>)")
    p.add_argument("--index", type=Path, required=True, help="the index of exactly those models")
    p.add_argument("--regime", choices=REGIMES, default="in-database")
    p.add_argument("--classes", default=",".join(PAPER_CLASSES), help="comma-separated target classes")
    p.add_argument("--limit", type=int, default=None, help="at most N targets (interleaved by class)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--scan",
        choices=("standard", "hard"),
        default="standard",
        help=f"standard: 2,000 points, noise 0.01, a 20%% cap cut; hard: {HARD_SCAN}",
    )
    p.add_argument("--points", type=int, default=None, help="points per scan (overrides --scan)")
    p.add_argument(
        "--noise", type=float, default=None, help="Gaussian noise sigma, unit-sphere units (overrides --scan)"
    )
    p.add_argument(
        "--cut", type=float, default=None, help="fraction of the surface cut away as a cap (overrides --scan)"
    )
    p.add_argument("--max-sketches", type=int, default=5)
    p.add_argument("--k", type=int, default=5)
    p.add_argument("--config", default=None, help="TOML config for the services")
    p.add_argument("--out", type=Path, default=None, help="write the results (every target's record) as JSON")
    p.add_argument("--json", action="store_true", help="print the results as JSON, not the table; no progress")
    args = p.parse_args(argv)
    scan = dict(HARD_SCAN) if args.scan == "hard" else {}
    for key, value in (("n_points", args.points), ("noise", args.noise), ("cap_fraction", args.cut)):
        if value is not None:
            scan[key] = value
    try:
        settings = LoopSettings(regime=args.regime, max_sketches=args.max_sketches, k=args.k, seed=args.seed, **scan)
    except ValueError as exc:
        p.error(str(exc))
    classes = [c.strip() for c in args.classes.split(",") if c.strip()]
    results = run_loop(args.models, args.index, settings, classes, args.limit, args.config, progress=not args.json)
    results["command"] = "python -m bench.eval_loop " + " ".join(sys.argv[1:] if argv is None else argv)
    print_result(results, args.json, format_table)
    save_results(args.out, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
