"""How often the desktop client's automatic up axis is right, on scans of real PSB meshes.

    python -m bench.up_axis [--psb DIR] [--half tune|report|all]

Each labelled mesh (bench/splits/psb_up_labels.json: its up axis as its file has it) is turned so
that its up is +y, then +z, with a random heading about up, and scanned as the tests scan
(2,000 points, 1% noise, a 20% cap cut away). A rule is right when it names that axis with its
sign. Rules: the longest principal axis (the client's rule until 2026-12-16), and auto_up_axis
on the shape alone, given the frame's own format convention (+y: a mesh or PLY, +z: a scanner's
file), and given the other one (a file that breaks its format's habit). Tuned on the even ids;
the figures to report are the odd ids'.
"""

from __future__ import annotations

import argparse
import json
import os
from collections import defaultdict
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from clients.qt_client import camera_control
from clients.qt_client.camera_control import auto_up_axis
from simulation.scans import make_scan

ROOT = Path(__file__).resolve().parents[1]
LABELS = ROOT / "bench/splits/psb_up_labels.json"
AXES = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1), "-z": (0, 0, -1)}
OTHER = {"+y": "+z", "+z": "+y"}


def longest_principal_axis(points: np.ndarray) -> str:
    """The rule before: the world axis nearest the longest principal axis when it is 15% longer
    than the next, else +y."""
    q = points - points.mean(axis=0)
    values, vectors = np.linalg.eigh(np.cov(q.T))
    spread = np.sqrt(np.maximum(values, 0.0))
    if spread[2] / spread[1] < 1.15:
        return "+y"
    return "+" + "xyz"[int(np.argmax(np.abs(vectors[:, 2])))]


def geometry_only(points: np.ndarray) -> str:
    """auto_up_axis with no say for the format: its convention must win outright."""
    saved = camera_control.CONVENTION_MARGIN
    camera_control.CONVENTION_MARGIN = -1.0
    try:
        return auto_up_axis(points, "+y")
    finally:
        camera_control.CONVENTION_MARGIN = saved


RULES = {
    "longest principal axis (before)": lambda p, frame: longest_principal_axis(p),
    "auto_up_axis, geometry only": lambda p, frame: geometry_only(p),
    "auto_up_axis, the format's convention": lambda p, frame: auto_up_axis(p, frame),
    "auto_up_axis, the wrong convention": lambda p, frame: auto_up_axis(p, OTHER[frame]),
}


def scans(psb: Path, labels: dict, half: str):
    """(category, mesh id, frame, points) for every labelled mesh of the half, in both frames."""
    for category, meshes in labels.items():
        for mesh_id, up in meshes.items():
            if half != "all" and int(mesh_id) % 2 != (half == "report"):
                continue
            mesh = trimesh.load(psb / category / f"{mesh_id}.off", force="mesh")
            rng = np.random.default_rng(int(mesh_id))
            for frame in ("+y", "+z"):
                turn, _ = Rotation.align_vectors([AXES[frame]], [AXES[up]])
                heading = Rotation.from_rotvec(rng.uniform(0, 2 * np.pi) * np.asarray(AXES[frame], dtype=float))
                m = mesh.copy()
                m.vertices = (heading * turn).apply(mesh.vertices)
                scan = make_scan(m, 2000, 0.01, 0.2, seed=int(mesh_id), max_rotation_deg=0, scale_range=(1, 1))
                yield category, mesh_id, frame, scan.points


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default_psb = Path(os.environ.get("CLOUDSKETCH_SHARED_DATA", ROOT.parent / "shared/data")) / "psb_watertight"
    p.add_argument("--psb", type=Path, default=default_psb)
    p.add_argument("--half", choices=("tune", "report", "all"), default="report")
    args = p.parse_args(argv)
    labels = json.loads(LABELS.read_text())["up"]
    right = {rule: defaultdict(list) for rule in RULES}
    for category, _, frame, points in scans(args.psb, labels, args.half):
        for rule, fn in RULES.items():
            right[rule][category].append(fn(points, frame) == frame)
    categories = list(labels)
    print(f"| rule ({args.half} half) | " + " | ".join(categories) + " | all |")
    print("|---" * (len(categories) + 2) + "|")
    for rule, by in right.items():
        every = [ok for c in categories for ok in by[c]]
        cells = [f"{np.mean(by[c]):.2f}" for c in categories]
        print(f"| {rule} | " + " | ".join(cells) + f" | {np.mean(every):.3f} ({len(every)} scans) |")


if __name__ == "__main__":
    main()
