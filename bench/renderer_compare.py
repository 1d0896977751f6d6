"""Two renderer plugins side by side: how far their database drawings differ, and what a view costs.

    python -m bench.renderer_compare --models DIR [--renderers pyrender,raycast] [--per-class 1]
        [--view-set polar-142] [--sheet PNG] [--out JSON]

For the first --per-class meshes (by file name) of every class of DIR, normalised as the index
build does, every view of the view set at the database's camera is rendered by both renderers, one
after the other per view (so both see the same load), and line-drawn (services.render.line_drawing,
contours+creases). Reported: the share of pixels whose line drawing differs, against the share the
lines cover; the share of pixels one silhouette covers and the other not; the median depth and
normal differences where both cover; and the CPU milliseconds a view costs each renderer (median,
render only). --sheet writes a picture: one row per class, the two shaded renders, the two line
drawings, and their overlay (black: both, red: the first only, blue: the second only).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from services.core import plugins
from services.core.camera import Camera
from services.core.formats import load_mesh
from services.core.geometry import normalize_mesh
from services.core.views import view_set
from services.render.line_drawing import line_drawing
from services.render.renderer import Renderer
from services.retrieval.view_inputs import DRAWING_SIZE


def _renderer(name: str) -> Renderer:
    from services.render.pyrender_renderer import default_platform

    return plugins.load_class(plugins.RENDERERS, name, Renderer)(platform=default_platform())


def _overlay(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.full((*a.shape, 3), 255, dtype=np.uint8)
    out[(a == 0) & (b != 0)] = (0, 0, 255)  # BGR: red, the first renderer's only
    out[(b == 0) & (a != 0)] = (255, 0, 0)
    out[(a == 0) & (b == 0)] = 0
    return out


def compare(paths: list[Path], names: tuple[str, str], directions: np.ndarray, sheet_view: int = 40):
    renderers = [_renderer(n) for n in names]
    rows, per_view, cpu = [], [], {n: [] for n in names}
    for path in paths:
        mesh, _ = normalize_mesh(load_mesh(path))
        for r in renderers:  # a first render builds each renderer's per-mesh state, not timed
            r.render(mesh, Camera.from_direction(directions[0], **DRAWING_SIZE))
        for i, d in enumerate(directions):
            cam = Camera.from_direction(d, **DRAWING_SIZE)
            results = []
            for name, r in zip(names, renderers, strict=True):
                start = time.process_time()
                results.append(r.render(mesh, cam))
                cpu[name].append(time.process_time() - start)
            a, b = results
            la, lb = line_drawing(a), line_drawing(b)
            fa, fb = a.depth > 0, b.depth > 0
            both = fa & fb
            per_view.append(
                {
                    "lines_differ": float(np.mean(la != lb)),
                    "ink": float(np.mean((la == 0) | (lb == 0))),
                    "silhouette_differs": float(np.mean(fa != fb)),
                    "depth_median_abs": float(np.median(np.abs(a.depth[both] - b.depth[both]))),
                    "normal_median_deg": float(
                        np.degrees(np.arccos(np.clip(np.median(np.sum(a.normals[both] * b.normals[both], -1)), -1, 1)))
                    ),
                }
            )
            if i == sheet_view % len(directions):
                gray = [cv2.cvtColor(x, cv2.COLOR_GRAY2BGR) for x in (la, lb)]
                rows.append(np.hstack([a.color[..., ::-1], b.color[..., ::-1], *gray, _overlay(la, lb)]))
    for r in renderers:
        r.close()
    summary = {k: float(np.mean([v[k] for v in per_view])) for k in per_view[0]}
    summary.update({f"cpu_ms_per_view_{n}": round(1000 * float(np.median(t)), 2) for n, t in cpu.items()})
    return summary, per_view, (np.vstack(rows) if rows else None)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--models", type=Path, required=True)
    p.add_argument("--renderers", default="pyrender,raycast", help="two renderer plugins, comma-separated")
    p.add_argument("--per-class", type=int, default=1)
    p.add_argument("--view-set", default="polar-142")
    p.add_argument("--sheet", type=Path, default=None, help="PNG: renders, drawings and their overlay")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    names = tuple(args.renderers.split(","))
    if len(names) != 2:
        p.error("--renderers takes two names")
    paths = [
        path
        for cls in sorted(d for d in args.models.iterdir() if d.is_dir())
        for path in sorted(cls.glob("*.off"), key=lambda q: (len(q.stem), q.stem))[: args.per_class]
    ]
    summary, _, sheet = compare(paths, names, view_set(args.view_set))
    out = {
        "date": time.strftime("%Y-%m-%d"),
        "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count()},
        "renderers": names,
        "meshes": [str(q.relative_to(args.models)) for q in paths],
        "views_per_mesh": len(view_set(args.view_set)),
        "mean_over_views": summary,
        "command": "python -m bench.renderer_compare " + " ".join(argv if argv is not None else sys.argv[1:]),
    }
    text = json.dumps(out, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    if args.sheet is not None and sheet is not None:
        cv2.imwrite(str(args.sheet), sheet)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
