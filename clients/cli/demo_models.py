"""The demo's own model database: parametric meshes in the paper's five categories.

A fresh clone has no data, so the out-of-the-box demo builds a small database from parametric
shapes: every (category, variant) gives the same trimesh.Trimesh on every machine.

Models are unions of overlapping closed parts (revolved profiles, boxes, limbs, tubes,
ellipsoids) concatenated without booleans: each part is closed with outward normals, so the
whole renders and samples like a solid. Convention: +Y up, the front towards +Z, resting on y = 0,
centred on the Y axis (x and z of the bounding box centred). Units are about metres; the system
normalises every model on entry anyway.

  make_model(category, variant, seed=0)    one mesh; variants past the presets (or a seed != 0)
                                           jitter a preset's proportions deterministically
  write_database(out_dir)                  <out_dir>/<Category>/<category>_<NN>.off, cached
  make_contact_sheet(items, out_png)       a labelled grid of tiles (images, meshes or files)

`python -m clients.cli.demo_models --out DIR [--sheet PNG]` builds the database and a sheet.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import trimesh
from scipy.interpolate import PchipInterpolator

GENERATOR_VERSION = 1  # bump when the output changes in a way the source hash would not show
CATEGORIES = ("Cup", "Chair", "Table", "Vase", "FourLeg")
STAMP_NAME = ".demo_models.json"  # dot-named: the model store skips it
FACE_RANGE = (1000, 20000)  # every model's face count lies in this range
DEFAULT_DIRECTION = (0.6, 0.4, 0.7)
_JITTER = 0.15  # relative jitter of a preset's float parameters (variant past the presets, or seed)


# --- primitives ---------------------------------------------------------------------------------
def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _concat(parts: Sequence[trimesh.Trimesh]) -> trimesh.Trimesh:
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    vertices = np.concatenate([p.vertices for p in parts])
    faces = np.concatenate([p.faces + off for p, off in zip(parts, offsets, strict=True)])
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=False)


def _transformed(mesh: trimesh.Trimesh, matrix: np.ndarray) -> trimesh.Trimesh:
    out = mesh.copy()
    out.apply_transform(matrix)
    return out


def _segment_transform(p0, p1) -> tuple[np.ndarray, float]:
    """The rigid transform taking the +Z segment [0, L] onto p0 -> p1, and L."""
    p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
    d = p1 - p0
    length = float(np.linalg.norm(d))
    m = np.eye(4)
    m[:3, :3] = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], d / length)[:3, :3]
    m[:3, 3] = p0
    return m, length


def _revolve_z(profile, sections: int) -> trimesh.Trimesh:
    """Revolves (r, z) points, axis point to axis point counter-clockwise, about +Z: a closed solid."""
    return trimesh.creation.revolve(np.asarray(profile, dtype=np.float64), sections=sections)


def _revolve_y(profile, sections: int = 48) -> trimesh.Trimesh:
    """As _revolve_z but about +Y, the profile given as (r, y)."""
    mesh = _revolve_z(profile, sections)
    v = mesh.vertices
    mesh.vertices = np.column_stack([v[:, 0], v[:, 2], -v[:, 1]])  # a rotation: Z -> Y, Y -> -Z
    return mesh


def _grid_faces(nu: int, nv: int) -> np.ndarray:
    """Two triangles per cell of an (nu+1) x (nv+1) vertex grid, counter-clockwise in (u, v)."""
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = (i * (nv + 1) + j).ravel()
    b, d = a + nv + 1, a + 1
    c = b + 1
    return np.concatenate([np.stack([a, b, c], axis=1), np.stack([a, c, d], axis=1)])


def _box(extents, center=(0.0, 0.0, 0.0), cell: float = 0.06, transform=None) -> trimesh.Trimesh:
    """A box whose sides are gridded to about `cell` (even sampling, well-shaped triangles)."""
    ext = np.asarray(extents, dtype=np.float64)
    n = np.clip(np.ceil(ext / cell).astype(int), 1, 24)
    vertices, faces, count = [], [], 0
    for axis in range(3):
        u, v = (axis + 1) % 3, (axis + 2) % 3  # (u, v, axis) is right-handed
        gu, gv = np.meshgrid(np.linspace(-0.5, 0.5, n[u] + 1), np.linspace(-0.5, 0.5, n[v] + 1),
                             indexing="ij")
        tri = _grid_faces(n[u], n[v])
        for sign in (-1.0, 1.0):
            pts = np.empty((gu.size, 3))
            pts[:, u], pts[:, v], pts[:, axis] = gu.ravel(), gv.ravel(), 0.5 * sign
            vertices.append(pts)
            faces.append((tri if sign > 0 else tri[:, ::-1]) + count)
            count += len(pts)
    mesh = trimesh.Trimesh(vertices=np.concatenate(vertices) * ext + np.asarray(center, dtype=np.float64),
                           faces=np.concatenate(faces), process=True)  # merges the shared edges
    return mesh if transform is None else _transformed(mesh, transform)


def _frustum(p0, p1, r0: float, r1: float, sections: int = 24, rings: int = 1) -> trimesh.Trimesh:
    """A (truncated) cone from p0 (radius r0) to p1 (radius r1), with flat ends cut in `rings` rings."""
    m, length = _segment_transform(p0, p1)
    f = np.linspace(0.0, 1.0, rings + 1)[:, None]
    profile = np.concatenate([f * [r0, 0.0], f[::-1] * [r1, 0.0] + [0.0, length]])
    return _transformed(_revolve_z(profile, sections), m)


def _limb(p0, p1, r0: float, r1: float, sections: int = 20, rings: int = 6) -> trimesh.Trimesh:
    """A capsule from p0 to p1 whose round ends have radii r0 and r1 (a tapered capsule)."""
    m, length = _segment_transform(p0, p1)
    a = np.linspace(-np.pi / 2, 0.0, rings + 1)
    b = np.linspace(0.0, np.pi / 2, rings + 1)[1:]
    profile = np.concatenate([np.column_stack([r0 * np.cos(a), r0 * np.sin(a)]),
                              np.column_stack([r1 * np.cos(b), length + r1 * np.sin(b)])])
    profile[[0, -1], 0] = 0.0  # exactly on the axis
    return _transformed(_revolve_z(profile, sections), m)


def _ellipsoid(center, radii, rotation=None, subdivisions: int = 3) -> trimesh.Trimesh:
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = mesh.vertices * np.asarray(radii, dtype=np.float64)
    if rotation is not None:
        v = v @ np.asarray(rotation, dtype=np.float64).T
    mesh.vertices = v + np.asarray(center, dtype=np.float64)
    return mesh


def _rot_x(deg: float) -> np.ndarray:
    return trimesh.transformations.rotation_matrix(np.radians(deg), [1.0, 0.0, 0.0])[:3, :3]


def _tube(path, radii, normal, sections: int = 16) -> trimesh.Trimesh:
    """A closed tube along a planar polyline (n, 3) with per-point radii, `normal` the plane's normal."""
    path = np.asarray(path, dtype=np.float64)
    n = len(path)
    r = np.broadcast_to(np.asarray(radii, dtype=np.float64), (n,))
    t = _unit(np.gradient(path, axis=0))
    b = _unit(np.asarray(normal, dtype=np.float64) - (t @ normal)[:, None] * t)
    nr = np.cross(b, t)  # (nr, b, t) is right-handed: the ring runs counter-clockwise about t
    theta = np.linspace(0.0, 2 * np.pi, sections, endpoint=False)
    rings = path[:, None, :] + r[:, None, None] * (np.cos(theta)[None, :, None] * nr[:, None, :]
                                                   + np.sin(theta)[None, :, None] * b[:, None, :])
    vertices = np.concatenate([rings.reshape(-1, 3), path[[0, -1]]])
    i, j = np.meshgrid(np.arange(n - 1), np.arange(sections), indexing="ij")
    a = (i * sections + j).ravel()
    a1 = (i * sections + (j + 1) % sections).ravel()
    side = np.concatenate([np.stack([a, a1, a1 + sections], 1),
                           np.stack([a, a1 + sections, a + sections], 1)])
    j = np.arange(sections)
    start = np.stack([np.full(sections, n * sections), (j + 1) % sections, j], 1)
    end = np.stack([np.full(sections, n * sections + 1), (n - 1) * sections + j,
                    (n - 1) * sections + (j + 1) % sections], 1)
    return trimesh.Trimesh(vertices=vertices, faces=np.concatenate([side, start, end]), process=False)


def _arc(start, direction, normal, length: float, curl: float, n: int = 24) -> np.ndarray:
    """n points along a planar arc of constant curvature turning by `curl` radians (towards
    normal x direction when positive); a straight line when curl is 0."""
    d0, nrm = _unit(direction), _unit(normal)
    e = np.cross(nrm, d0)
    s = np.linspace(0.0, length, n)
    if abs(curl) < 1e-6:
        return np.asarray(start, dtype=np.float64) + s[:, None] * d0
    radius = length / curl
    phi = s / radius
    return (np.asarray(start, dtype=np.float64) + (radius * np.sin(phi))[:, None] * d0
            + (radius * (1.0 - np.cos(phi)))[:, None] * e)


def _finish(parts: Sequence[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Concatenated, resting on y = 0 and centred in x and z."""
    mesh = _concat(parts)
    lo, hi = mesh.bounds
    mesh.vertices = mesh.vertices - np.array([(lo[0] + hi[0]) / 2, lo[1], (lo[2] + hi[2]) / 2])
    return mesh


# --- Cup ----------------------------------------------------------------------------------------
_CUPS = (
    dict(height=0.95, r_bottom=0.40, r_top=0.42, wall=0.035, handle_top=0.80, handle_bottom=0.25,
         reach=0.30, squareness=2.0, asym=0.0, handle_r=0.045, saucer=False, belly=0.0),  # classic mug
    dict(height=0.62, r_bottom=0.26, r_top=0.46, wall=0.025, handle_top=0.85, handle_bottom=0.35,
         reach=0.30, squareness=2.0, asym=0.5, handle_r=0.032, saucer=True, belly=0.0),  # teacup on a saucer
    dict(height=1.45, r_bottom=0.32, r_top=0.37, wall=0.03, handle_top=0.82, handle_bottom=0.18,
         reach=0.24, squareness=4.0, asym=0.0, handle_r=0.04, saucer=False, belly=0.0),  # latte mug, D handle
    dict(height=0.72, r_bottom=0.56, r_top=0.56, wall=0.04, handle_top=0.78, handle_bottom=0.22,
         reach=0.34, squareness=5.0, asym=0.0, handle_r=0.05, saucer=False, belly=0.0),  # wide squat mug
    dict(height=0.48, r_bottom=0.25, r_top=0.30, wall=0.025, handle_top=0.80, handle_bottom=0.40,
         reach=0.22, squareness=2.0, asym=0.0, handle_r=0.03, saucer=True, belly=0.0),  # espresso + saucer
    dict(height=1.0, r_bottom=0.24, r_top=0.48, wall=0.03, handle_top=0.85, handle_bottom=0.15,
         reach=0.30, squareness=2.0, asym=-0.4, handle_r=0.04, saucer=False, belly=0.0),  # flared conical cup
    dict(height=1.0, r_bottom=0.48, r_top=0.36, wall=0.035, handle_top=0.80, handle_bottom=0.30,
         reach=0.26, squareness=3.0, asym=0.3, handle_r=0.045, saucer=True, belly=0.0),  # narrowing, saucer
    dict(height=0.95, r_bottom=0.34, r_top=0.34, wall=0.03, handle_top=0.75, handle_bottom=0.25,
         reach=0.32, squareness=2.0, asym=0.0, handle_r=0.045, saucer=False, belly=0.08),  # barrel mug
)


def _cup(p: dict) -> list[trimesh.Trimesh]:
    h, rb, rt, t = p["height"], p["r_bottom"], p["r_top"], p["wall"]
    base = max(0.06 * h, 1.5 * t)
    y0 = 0.05 * h  # the outer wall starts above a small bevel

    def outer(y):
        f = (np.asarray(y) - y0) / (h - y0)
        return rb + (rt - rb) * f + p["belly"] * np.sin(np.pi * np.clip(f, 0.0, 1.0))

    yo = np.linspace(y0, h - t / 2, 16)[:-1]
    yi = np.linspace(h - t / 2, base + 0.03 * h, 16)[1:]
    lip = np.linspace(0.0, np.pi, 7)
    lip_pts = np.column_stack([rt - t / 2 + t / 2 * np.cos(lip), h - t / 2 + t / 2 * np.sin(lip)])
    profile = np.concatenate([
        [(0.0, 0.0), (rb - 0.05 * h, 0.0)], np.column_stack([outer(yo), yo]), lip_pts,
        np.column_stack([outer(yi) - t, yi]), [(outer(base) - t - 0.03 * h, base), (0.0, base)],
    ])
    shift = 0.0
    parts = []
    if p["saucer"]:
        rs, hs = 1.55 * max(rt, rb), 0.12 * h
        parts.append(_revolve_y([(0.0, 0.0), (0.45 * rs, 0.0), (0.5 * rs, 0.15 * hs), (rs, 0.75 * hs),
                                 (rs, hs), (0.93 * rs, hs), (0.55 * rs, 0.45 * hs), (0.0, 0.4 * hs)],
                                sections=64))
        shift = 0.4 * hs
    parts.append(_revolve_y(profile, sections=48))
    # The handle: half a superellipse in the XY plane on the +X side, its ends inside the wall.
    yb, yt = p["handle_bottom"] * h, p["handle_top"] * h
    s = np.linspace(-np.pi / 2, np.pi / 2, 40)
    y = (yt + yb) / 2 + (yt - yb) / 2 * np.sin(s)
    power = 2.0 / p["squareness"]
    bulge = np.abs(np.cos(s)) ** power * p["reach"] * h * (1.0 + p["asym"] * np.sin(s))
    x = outer(y) - t / 2 + bulge
    parts.append(_tube(np.column_stack([x, y, np.zeros_like(x)]), p["handle_r"] * h, [0, 0, 1.0]))
    for m in parts[-2:]:
        m.vertices = m.vertices + [0.0, shift, 0.0]
    return parts


# --- Chair --------------------------------------------------------------------------------------
_CHAIRS = (
    dict(seat_w=0.46, seat_d=0.44, seat_h=0.46, seat_t=0.05, legs="box", leg_w=0.045, back_h=0.48,
         back="panel", slats=0, tilt=8.0, arms="none", stretchers=False),  # dining chair, solid back
    dict(seat_w=0.44, seat_d=0.42, seat_h=0.45, seat_t=0.04, legs="round", leg_w=0.04, back_h=0.50,
         back="vslats", slats=5, tilt=5.0, arms="none", stretchers=False),  # spindle back
    dict(seat_w=0.62, seat_d=0.56, seat_h=0.42, seat_t=0.08, legs="box", leg_w=0.06, back_h=0.50,
         back="panel", slats=0, tilt=10.0, arms="open", stretchers=False),  # armchair
    dict(seat_w=0.44, seat_d=0.42, seat_h=0.46, seat_t=0.04, legs="round", leg_w=0.035, back_h=0.80,
         back="hslats", slats=4, tilt=6.0, arms="none", stretchers=True),  # tall ladder back
    dict(seat_w=0.40, seat_d=0.40, seat_h=0.76, seat_t=0.05, legs="round", leg_w=0.035, back_h=0.26,
         back="panel", slats=0, tilt=4.0, arms="none", stretchers=True),  # bar chair
    dict(seat_w=0.72, seat_d=0.66, seat_h=0.36, seat_t=0.13, legs="tapered", leg_w=0.05, back_h=0.45,
         back="panel", slats=0, tilt=18.0, arms="panel", stretchers=False),  # low lounge chair
    dict(seat_w=0.56, seat_d=0.50, seat_h=0.44, seat_t=0.05, legs="tapered", leg_w=0.045, back_h=0.42,
         back="hslats", slats=2, tilt=10.0, arms="open", stretchers=False),  # slatted armchair
    dict(seat_w=0.36, seat_d=0.34, seat_h=0.30, seat_t=0.04, legs="box", leg_w=0.04, back_h=0.30,
         back="vslats", slats=3, tilt=3.0, arms="none", stretchers=True),  # child's chair
)


def _leg(style: str, top, bottom, w: float) -> trimesh.Trimesh:
    if style == "box":
        top, bottom = np.asarray(top, dtype=np.float64), np.asarray(bottom, dtype=np.float64)
        return _box([w, top[1] - bottom[1], w], (top + bottom) / 2, cell=0.05)
    r_top = w / 2
    return _frustum(bottom, top, r_top * (0.55 if style == "tapered" else 1.0), r_top)


def _chair(p: dict) -> list[trimesh.Trimesh]:
    w, d, h, t, lw = p["seat_w"], p["seat_d"], p["seat_h"], p["seat_t"], p["leg_w"]
    cell = 0.05
    parts = [_box([w, t, d], (0.0, h - t / 2, 0.0), cell)]
    xs, zs = w / 2 - lw / 2 - 0.01, d / 2 - lw / 2 - 0.01
    for x in (-xs, xs):
        for z in (-zs, zs):
            parts.append(_leg(p["legs"], (x, h - t / 2, z), (x, 0.0, z), lw))
    if p["stretchers"]:
        ys = 0.3 * h
        for x in (-xs, xs):
            parts.append(_box([lw * 0.6, lw * 0.6, 2 * zs], (x, ys, 0.0), cell))
        for z in (-zs, zs):
            parts.append(_box([2 * xs, lw * 0.6, lw * 0.6], (0.0, ys * (1.25 if z > 0 else 1.0), z), cell))
    # The back, built upright on the rear edge and tilted about it (top towards -Z).
    bh, zb = p["back_h"], -d / 2 + lw / 2
    tilt = trimesh.transformations.rotation_matrix(np.radians(-p["tilt"]), [1.0, 0.0, 0.0], [0.0, h, zb])
    back = [_box([lw, bh + t, lw], (x, h + (bh - t) / 2, zb), cell) for x in (-xs, xs)]  # posts
    inner = 2 * xs - lw
    if p["back"] == "panel":
        back.append(_box([inner + 0.004, bh * 0.62, lw * 0.6], (0.0, h + bh * 0.64, zb), cell))
    else:
        back.append(_box([inner + 0.004, 0.09 * bh + 0.03, lw * 0.8], (0.0, h + bh * 0.93, zb), cell))
        if p["back"] == "vslats":
            sx = np.linspace(-inner / 2, inner / 2, p["slats"] + 2)[1:-1]
            lo, hi = h + 0.06, h + bh * 0.9
            back += [_box([0.6 * lw, hi - lo, 0.5 * lw], (x, (lo + hi) / 2, zb), cell) for x in sx]
        else:
            sy = np.linspace(h + 0.12 * bh, h + 0.93 * bh, p["slats"] + 1)[:-1]
            back += [_box([inner + 0.004, 0.07 * bh, 0.5 * lw], (0.0, y, zb), cell) for y in sy]
    parts += [_transformed(m, tilt) for m in back]
    if p["arms"] != "none":
        ah = h + 0.22
        for x in (-xs, xs):
            if p["arms"] == "panel":
                parts.append(_box([lw * 1.6, ah - h + t, d - lw], (x, (ah + h - t) / 2, lw / 2), cell))
            else:
                parts.append(_box([lw, ah - h, lw], (x, (ah + h) / 2, zs), cell))
            parts.append(_box([lw * 1.6, 0.035, d - lw * 0.5], (x, ah, lw / 4), cell))
    return parts


# --- Table --------------------------------------------------------------------------------------
_TABLES = (
    dict(top="rect", width=1.60, depth=0.90, height=0.75, top_t=0.05, base="legs", legs="box",
         leg_w=0.07, splay=0.0, apron=True, shelf=False),  # dining table
    dict(top="round", width=1.10, depth=1.10, height=0.75, top_t=0.045, base="pedestal", legs="round",
         leg_w=0.12, splay=0.0, apron=False, shelf=False),  # round pedestal table, disc foot
    dict(top="rect", width=1.15, depth=0.62, height=0.42, top_t=0.06, base="legs", legs="round",
         leg_w=0.05, splay=0.0, apron=False, shelf=True),  # coffee table with a shelf
    dict(top="round", width=0.80, depth=0.80, height=0.72, top_t=0.035, base="legs", legs="round",
         leg_w=0.04, splay=0.09, apron=False, shelf=False),  # round bistro table, splayed legs
    dict(top="rect", width=0.90, depth=0.90, height=0.74, top_t=0.05, base="cross", legs="box",
         leg_w=0.10, splay=0.0, apron=False, shelf=False),  # square pedestal table, cross feet
    dict(top="rect", width=1.40, depth=0.70, height=0.74, top_t=0.03, base="legs", legs="tapered",
         leg_w=0.06, splay=0.0, apron=False, shelf=False),  # desk, tapered legs
    dict(top="round", width=0.62, depth=0.62, height=1.05, top_t=0.04, base="pedestal", legs="round",
         leg_w=0.07, splay=0.0, apron=False, shelf=False),  # tall bar table
    dict(top="rect", width=1.90, depth=0.45, height=0.46, top_t=0.07, base="legs", legs="box",
         leg_w=0.08, splay=0.0, apron=True, shelf=False),  # long low bench table
)


def _table(p: dict) -> list[trimesh.Trimesh]:
    w, d, h, t, lw = p["width"], p["depth"], p["height"], p["top_t"], p["leg_w"]
    cell = 0.06
    if p["top"] == "round":
        parts = [_frustum((0.0, h - t, 0.0), (0.0, h, 0.0), w / 2, w / 2, sections=64, rings=5)]
    else:
        parts = [_box([w, t, d], (0.0, h - t / 2, 0.0), cell)]
    under = h - t
    if p["base"] == "legs":
        if p["top"] == "round":
            ang = np.radians([45.0, 135.0, 225.0, 315.0])
            corners = np.column_stack([np.cos(ang), np.sin(ang)]) * (w / 2 * 0.62)
        else:
            corners = np.array([[sx * (w / 2 - lw / 2 - 0.04), sz * (d / 2 - lw / 2 - 0.04)]
                                for sx in (-1, 1) for sz in (-1, 1)])
        foot = corners * (1.0 + p["splay"] / max(np.linalg.norm(corners[0]), 1e-6))
        for (x, z), (fx, fz) in zip(corners, foot, strict=True):
            parts.append(_leg(p["legs"], (x, under + t / 2, z), (fx, 0.0, fz), lw))
        if p["apron"]:
            ah, x, z = 0.1, corners[:, 0].max(), corners[:, 1].max()
            parts += [_box([2 * x, ah, lw * 0.4], (0.0, under - ah / 2, s * z), cell) for s in (-1, 1)]
            parts += [_box([lw * 0.4, ah, 2 * z], (s * x, under - ah / 2, 0.0), cell) for s in (-1, 1)]
        if p["shelf"]:
            x, z = corners[:, 0].max(), corners[:, 1].max()
            parts.append(_box([2 * x + lw, 0.025, 2 * z + lw], (0.0, 0.3 * h, 0.0), cell))
    else:
        parts.append(_frustum((0.0, 0.03, 0.0), (0.0, under + t / 2, 0.0), lw / 2 * 1.2, lw / 2, sections=32))
        parts.append(_frustum((0.0, under - 0.04, 0.0), (0.0, under + t / 2, 0.0), lw, lw, sections=32))
        if p["base"] == "pedestal":
            rf = max(0.3 * w, 0.22)
            parts.append(_revolve_y([(0.0, 0.0), (rf, 0.0), (rf, 0.025), (0.35 * rf, 0.07), (0.0, 0.07)], 64))
        else:
            reach = 0.36 * max(w, d)
            for a in np.radians([45.0, 135.0, 225.0, 315.0]):
                rot = trimesh.transformations.rotation_matrix(a, [0.0, 1.0, 0.0])
                parts.append(_box([0.08, 0.06, reach], (0.0, 0.03, reach / 2), cell, transform=rot))
    return parts


# --- Vase ---------------------------------------------------------------------------------------
_VASES = (
    dict(height=1.0, wall=0.02, knots=((0, 0.16), (0.1, 0.30), (0.4, 0.42), (0.7, 0.30), (0.84, 0.11),
                                       (0.94, 0.10), (1.0, 0.15)), handles=False),  # bulbous
    dict(height=1.5, wall=0.018, knots=((0, 0.15), (0.3, 0.17), (0.7, 0.15), (0.9, 0.17), (1.0, 0.24)),
         handles=False),  # slender, flared mouth
    dict(height=1.3, wall=0.02, knots=((0, 0.14), (0.05, 0.13), (0.1, 0.10), (0.2, 0.22), (0.5, 0.36),
                                       (0.7, 0.22), (0.82, 0.09), (0.94, 0.09), (1.0, 0.16)),
         handles=True),  # amphora: foot, egg body, neck, lip, two handles
    dict(height=1.2, wall=0.02, knots=((0, 0.16), (0.2, 0.30), (0.38, 0.20), (0.52, 0.12), (0.68, 0.20),
                                       (0.82, 0.11), (0.92, 0.06), (1.0, 0.07)), handles=False),  # gourd
    dict(height=1.1, wall=0.02, knots=((0, 0.20), (0.04, 0.17), (0.12, 0.09), (0.5, 0.12), (0.85, 0.26),
                                       (1.0, 0.40)), handles=False),  # trumpet
    dict(height=0.9, wall=0.03, knots=((0, 0.26), (0.06, 0.24), (0.14, 0.12), (0.24, 0.12), (0.5, 0.42),
                                       (0.86, 0.44), (1.0, 0.47)), handles=False),  # urn on a foot
    dict(height=1.25, wall=0.02, knots=((0, 0.30), (0.25, 0.24), (0.5, 0.13), (0.75, 0.24), (1.0, 0.32)),
         handles=False),  # waisted hourglass
    dict(height=0.75, wall=0.025, knots=((0, 0.28), (0.35, 0.48), (0.7, 0.46), (0.86, 0.24), (0.95, 0.22),
                                         (1.0, 0.24)), handles=False),  # squat ginger jar
)


def _vase(p: dict) -> list[trimesh.Trimesh]:
    h, t = p["height"], p["wall"]
    knots = np.asarray(p["knots"], dtype=np.float64)
    outer = PchipInterpolator(knots[:, 0] * h, knots[:, 1])  # shape-preserving: no overshoot
    base = 0.05 * h
    yo = np.linspace(0.012 * h, h - t / 2, 56)
    yi = np.linspace(h - t / 2, base + 0.02 * h, 48)
    lip = np.linspace(0.0, np.pi, 7)
    r_lip = float(outer(h - t / 2))
    profile = np.concatenate([
        [(0.0, 0.0), (float(outer(0.0)) - 0.012 * h, 0.0)],
        np.column_stack([outer(yo), yo])[:-1],
        np.column_stack([r_lip - t / 2 + t / 2 * np.cos(lip), h - t / 2 + t / 2 * np.sin(lip)]),
        np.column_stack([np.maximum(outer(yi) - t, 0.25 * outer(yi)), yi])[1:],
        [(max(float(outer(base)) - t - 0.02 * h, 0.01), base), (0.0, base)],
    ])
    parts = [_revolve_y(profile, sections=48)]
    if p["handles"]:
        y_top, y_bot = 0.86 * h, 0.56 * h
        for sgn in (-1.0, 1.0):
            s = np.linspace(0.0, 1.0, 32)
            y = y_bot + (y_top - y_bot) * np.sin(s * np.pi / 2) ** 0.8
            # Out from the neck, over and down to the shoulder.
            r_wall = outer(np.clip(y, 0.0, h))
            x = r_wall - 0.6 * t + 0.16 * h * np.sin(np.pi * s) ** 0.7
            path = np.column_stack([sgn * x, y, np.zeros_like(x)])[::-1]
            parts.append(_tube(path, 0.022 * h, [0.0, 0.0, 1.0], sections=12))
    return parts


# --- FourLeg ------------------------------------------------------------------------------------
_ANIMALS = (
    dict(body=(0.17, 0.18, 0.44), leg_len=0.38, leg_r=(0.055, 0.04), neck_len=0.15, neck_angle=50.0,
         neck_r=0.085, head=(0.10, 0.10, 0.15), head_angle=0.0, snout=(0.17, 0.05, 0.0),
         ears="floppy", ear_size=0.12, tail=(0.32, 45.0, 0.6, 0.03), horns=0.0),  # dog
    dict(body=(0.22, 0.26, 0.62), leg_len=0.85, leg_r=(0.07, 0.045), neck_len=0.55, neck_angle=58.0,
         neck_r=0.11, head=(0.09, 0.10, 0.24), head_angle=-50.0, snout=(0.0, 0.0, 0.0),
         ears="up", ear_size=0.08, tail=(0.55, -60.0, -0.4, 0.05), horns=0.0),  # horse
    dict(body=(0.12, 0.12, 0.52), leg_len=0.14, leg_r=(0.045, 0.035), neck_len=0.12, neck_angle=45.0,
         neck_r=0.07, head=(0.08, 0.08, 0.11), head_angle=-5.0, snout=(0.13, 0.04, 0.0),
         ears="floppy", ear_size=0.12, tail=(0.30, 20.0, 0.3, 0.02), horns=0.0),  # dachshund
    dict(body=(0.42, 0.44, 0.70), leg_len=0.70, leg_r=(0.15, 0.14), neck_len=0.0, neck_angle=30.0,
         neck_r=0.25, head=(0.24, 0.26, 0.26), head_angle=-10.0, snout=(0.75, 0.08, 1.2),
         ears="big", ear_size=0.34, tail=(0.40, -70.0, 0.0, 0.03), horns=0.0),  # elephant, trunk
    dict(body=(0.20, 0.24, 0.50), leg_len=1.10, leg_r=(0.06, 0.04), neck_len=1.10, neck_angle=72.0,
         neck_r=0.09, head=(0.07, 0.08, 0.16), head_angle=-25.0, snout=(0.0, 0.0, 0.0),
         ears="up", ear_size=0.06, tail=(0.45, -65.0, 0.0, 0.025), horns=0.07),  # giraffe
    dict(body=(0.26, 0.25, 0.48), leg_len=0.18, leg_r=(0.07, 0.055), neck_len=0.0, neck_angle=20.0,
         neck_r=0.16, head=(0.16, 0.15, 0.16), head_angle=-5.0, snout=(0.08, 0.075, 0.0),
         ears="up", ear_size=0.08, tail=(0.16, 30.0, 2.4, 0.02), horns=0.0),  # pig
    dict(body=(0.12, 0.13, 0.34), leg_len=0.32, leg_r=(0.04, 0.03), neck_len=0.10, neck_angle=50.0,
         neck_r=0.065, head=(0.10, 0.09, 0.09), head_angle=0.0, snout=(0.04, 0.035, 0.0),
         ears="up", ear_size=0.08, tail=(0.55, 75.0, 1.6, 0.025), horns=0.0),  # cat, tail curled up
    dict(body=(0.28, 0.30, 0.62), leg_len=0.55, leg_r=(0.08, 0.06), neck_len=0.16, neck_angle=30.0,
         neck_r=0.16, head=(0.12, 0.14, 0.20), head_angle=-35.0, snout=(0.0, 0.0, 0.0),
         ears="side", ear_size=0.10, tail=(0.60, -75.0, 0.0, 0.03), horns=0.14),  # cow
)


def _animal(p: dict) -> list[trimesh.Trimesh]:
    bx, by, bz = p["body"]
    leg_len = p["leg_len"]
    cy = leg_len + 0.72 * by
    parts = [_ellipsoid((0.0, cy, 0.0), (bx, by, bz))]
    r_top, r_bot = p["leg_r"]
    for x in (-0.55 * bx, 0.55 * bx):
        for z in (-0.62 * bz, 0.62 * bz):
            parts.append(_limb((x, cy - 0.3 * by, z), (x, r_bot, z), r_top, r_bot))
    # Neck from the front of the body, then the head at its end.
    a = np.radians(p["neck_angle"])
    neck_dir = np.array([0.0, np.sin(a), np.cos(a)])
    neck0 = np.array([0.0, cy + 0.35 * by, 0.78 * bz])
    neck1 = neck0 + neck_dir * p["neck_len"]
    if p["neck_len"] > 0:
        parts.append(_limb(neck0, neck1, p["neck_r"], 0.8 * p["neck_r"]))
    ha = np.radians(p["head_angle"])
    head_dir = np.array([0.0, np.sin(ha), np.cos(ha)])
    hx, hy, hz = p["head"]
    head_c = neck1 + head_dir * hz * 0.55 + (np.array([0.0, 0.3 * hy, 0.0]) if p["neck_len"] > 0 else 0.0)
    rot = _rot_x(-p["head_angle"])
    parts.append(_ellipsoid(head_c, (hx, hy, hz), rot))
    s_len, s_r, s_curl = p["snout"]
    if s_len > 0:
        start = head_c + head_dir * hz * 0.6
        path = _arc(start, head_dir, [1.0, 0.0, 0.0], s_len + hz * 0.3, s_curl, n=28 if s_curl else 8)
        radii = np.linspace(s_r * 1.3, s_r * (0.6 if s_curl else 1.0), len(path))
        parts.append(_tube(path, radii, [1.0, 0.0, 0.0], sections=20))
    # Ears at the back of the head.
    es = p["ear_size"]
    back_top = head_c - head_dir * hz * 0.35 + np.array([0.0, 0.75 * hy, 0.0])
    for sgn in (-1.0, 1.0):
        side = np.array([sgn * 0.55 * hx, 0.0, 0.0])
        if p["ears"] == "up":
            base = back_top + side
            tip = base + es * _unit([sgn * 0.35, 1.0, -0.15])
            parts.append(_frustum(base - 0.2 * (tip - base), tip, 0.45 * es, 0.08 * es, sections=16))
        elif p["ears"] == "floppy":
            c = back_top + np.array([sgn * 0.95 * hx, -0.6 * hy - 0.3 * es, 0.0])
            parts.append(_ellipsoid(c, (0.02, es * 0.6, es * 0.35), _rot_x(-10.0), subdivisions=2))
        elif p["ears"] == "side":
            c = back_top + np.array([sgn * (hx + 0.5 * es), -0.3 * hy, 0.0])
            parts.append(_ellipsoid(c, (es * 0.6, es * 0.22, es * 0.3), subdivisions=2))
        else:  # "big": elephant ears, flat discs against the side of the head
            c = head_c + np.array([sgn * (0.9 * hx), 0.0, -0.45 * hz])
            parts.append(_ellipsoid(c, (0.035, es, 0.8 * es), subdivisions=2))
        if p["horns"] > 0:
            base = back_top + side * 0.8
            tip = base + p["horns"] * _unit([sgn * 0.7, 1.0, 0.1])
            parts.append(_limb(base - 0.3 * (tip - base), tip, 0.025, 0.015, sections=12, rings=3))
    # Tail from the rear: (length, angle above the horizontal, curl, radius).
    t_len, t_ang, t_curl, t_r = p["tail"]
    ta = np.radians(t_ang)
    t0 = np.array([0.0, cy + 0.35 * by, -0.88 * bz])
    path = _arc(t0, [0.0, np.sin(ta), -np.cos(ta)], [1.0, 0.0, 0.0], t_len, t_curl, n=24)
    path = path - _unit(path[1] - path[0]) * 0.05  # start inside the body
    parts.append(_tube(path, np.linspace(t_r, 0.45 * t_r, len(path)), [1.0, 0.0, 0.0], sections=12))
    return parts


_BUILDERS = {"Cup": (_cup, _CUPS), "Chair": (_chair, _CHAIRS), "Table": (_table, _TABLES),
             "Vase": (_vase, _VASES), "FourLeg": (_animal, _ANIMALS)}


# --- public API ---------------------------------------------------------------------------------
def variant_count(category: str) -> int:
    """How many hand-made presets a category has; variants past it are jittered presets."""
    return len(_BUILDERS[_category(category)][1])


def _category(category: str) -> str:
    for name in CATEGORIES:
        if name.lower() == str(category).lower():
            return name
    raise ValueError(f"unknown demo category {category!r} (known: {', '.join(CATEGORIES)})")


def _jittered(preset: dict, rng: np.random.Generator) -> dict:
    """Every float parameter (and float in a tuple) scaled by a factor in 1 +- _JITTER."""
    def scale(v):
        if isinstance(v, float):
            return v * float(rng.uniform(1.0 - _JITTER, 1.0 + _JITTER))
        if isinstance(v, tuple):
            return tuple(scale(x) for x in v)
        return v

    out = {k: scale(v) for k, v in preset.items() if k != "knots"}
    if "knots" in preset:  # a vase profile: jitter radii only, keeping the heights in order
        out["knots"] = tuple((y, scale(r)) for y, r in preset["knots"])
    return out


def model_params(category: str, variant: int, seed: int = 0) -> dict:
    """The parameters make_model builds from: a preset, jittered past the presets or for seed != 0."""
    name = _category(category)
    if variant < 0:
        raise ValueError(f"variant must be >= 0, got {variant}")
    presets = _BUILDERS[name][1]
    preset = dict(presets[variant % len(presets)])
    if variant < len(presets) and seed == 0:
        return preset
    rng = np.random.default_rng([CATEGORIES.index(name), int(variant), int(seed)])
    return _jittered(preset, rng)


def make_model(category: str, variant: int, seed: int = 0) -> trimesh.Trimesh:
    """The mesh of one (category, variant): the same vertices and faces on every call."""
    name = _category(category)
    mesh = _finish(_BUILDERS[name][0](model_params(name, variant, seed)))
    mesh.metadata["name"] = model_name(name, variant)
    return mesh


def model_name(category: str, variant: int) -> str:
    return f"{_category(category).lower()}_{int(variant):02d}"


def generator_version() -> str:
    """GENERATOR_VERSION plus a hash of this file, so any change to the generator rebuilds."""
    digest = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:16]
    return f"{GENERATOR_VERSION}-{digest}"


def _write_atomic(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), 0o644)
            fh.write(data)
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)


def _read_stamp(path: Path) -> dict:
    try:
        stamp = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return stamp if isinstance(stamp, dict) else {}


def write_database(out_dir: Path, variants_per_category: int = 6, fmt: str = "off",
                   categories: Sequence[str] = CATEGORIES) -> list[Path]:
    """Writes <out_dir>/<Category>/<category>_<NN>.<fmt> for every category and variant that is
    missing and returns all their paths (category order, then variant).

    A stamp file (<out_dir>/.demo_models.json) records the generator version and the files it
    wrote: when the generator changed, every file is rewritten; files it wrote before that are not
    asked for now (fewer variants, another format) are removed. Other files are never touched.
    """
    from services.core import formats

    if variants_per_category < 1:
        raise ValueError(f"variants_per_category must be >= 1, got {variants_per_category}")
    fmt = fmt.lower().lstrip(".")
    if fmt not in formats.export_formats(formats.MESH):
        raise ValueError(f"cannot write mesh format {fmt!r} (writable: "
                         f"{', '.join(formats.export_formats(formats.MESH))})")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stamp_path = out_dir / STAMP_NAME
    stamp = _read_stamp(stamp_path)
    version = generator_version()
    current = stamp.get("generator") == version
    wanted = [(_category(c), v) for c in categories for v in range(variants_per_category)]
    paths = [out_dir / c / f"{model_name(c, v)}.{fmt}" for c, v in wanted]
    rel = {p.relative_to(out_dir).as_posix() for p in paths}
    for old in stamp.get("files", []):  # ours, no longer asked for
        if isinstance(old, str) and old not in rel and "/" in old and ".." not in old:
            (out_dir / old).unlink(missing_ok=True)
    for (category, variant), path in zip(wanted, paths, strict=True):
        if current and path.is_file():
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        _write_atomic(path, formats.export_mesh(make_model(category, variant), fmt))
    stamp = {"generator": version, "format": fmt, "variants_per_category": variants_per_category,
             "files": sorted(rel)}
    _write_atomic(stamp_path, (json.dumps(stamp, indent=1) + "\n").encode())
    return paths


# --- contact sheets -----------------------------------------------------------------------------
def render_tile(renderer, mesh: trimesh.Trimesh, size: int = 256, direction=DEFAULT_DIRECTION,
                style: str = "lines") -> np.ndarray:
    """One mesh, normalised, seen from `direction`: its line drawing (HxW uint8), the shaded
    render (HxWx3, style="shaded") or both side by side (style="both")."""
    from services.core.camera import Camera
    from services.core.geometry import normalize_mesh
    from services.render.line_drawing import draw, line_drawing

    if style not in ("lines", "shaded", "both"):
        raise ValueError(f"tile style must be lines, shaded or both, got {style!r}")
    normalised, _ = normalize_mesh(mesh)
    camera = Camera.from_direction(direction, width=size, height=size)
    if style == "lines":
        return draw(renderer, normalised, camera)
    result = renderer.render(normalised, camera)
    if style == "shaded":
        return result.color
    lines = np.repeat(line_drawing(result)[..., None], 3, axis=2)
    return np.concatenate([result.color, lines], axis=1)


def _as_rgb(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype == bool:
        img = np.where(img, 255, 0).astype(np.uint8)
    elif img.dtype != np.uint8:
        img = np.clip(img, 0, 255).astype(np.uint8)
    if img.ndim == 2:
        return np.repeat(img[..., None], 3, axis=2)
    if img.ndim == 3 and img.shape[2] == 4:  # composite on white by alpha
        a = img[..., 3:].astype(np.float32) / 255.0
        return np.rint(img[..., :3] * a + 255.0 * (1.0 - a)).astype(np.uint8)
    if img.ndim == 3 and img.shape[2] == 3:
        return img
    raise ValueError(f"tile image must be (H,W), (H,W,3) or (H,W,4), got shape {img.shape}")


def _fit(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """image scaled to fit width x height (aspect kept), centred on white."""
    import cv2

    img = _as_rgb(image)
    scale = min(width / img.shape[1], height / img.shape[0])
    w, h = max(1, round(img.shape[1] * scale)), max(1, round(img.shape[0] * scale))
    if (w, h) != (img.shape[1], img.shape[0]):
        img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    out = np.full((height, width, 3), 255, dtype=np.uint8)
    y0, x0 = (height - h) // 2, (width - w) // 2
    out[y0:y0 + h, x0:x0 + w] = img
    return out


def _put_label(strip: np.ndarray, text: str, line_h: int) -> None:
    """Lines of text (split on newlines), each shrunk or cut to fit the strip's width."""
    import cv2

    font, width = cv2.FONT_HERSHEY_SIMPLEX, strip.shape[1] - 8
    for row, line in enumerate(text.split("\n")):
        line = line.encode("ascii", "replace").decode()  # Hershey fonts draw ASCII only
        scale = line_h / 32.0
        while scale > 0.3 and cv2.getTextSize(line, font, scale, 1)[0][0] > width:
            scale *= 0.9
        while len(line) > 1 and cv2.getTextSize(line, font, scale, 1)[0][0] > width:
            line = line[:-2] + "~"
        (tw, th), _ = cv2.getTextSize(line, font, scale, 1)
        org = ((strip.shape[1] - tw) // 2, row * line_h + (line_h + th) // 2)
        cv2.putText(strip, line, org, font, scale, (0, 0, 0), 1, cv2.LINE_AA)


def _tiles(items: Iterable, renderer, size: int, direction, style: str) -> list[tuple[str, np.ndarray]]:
    """(label, image) for every item: a tile, a mesh, a mesh file, or a (label, mesh/file) pair."""
    from services.core.formats import load_mesh

    tiles, own = [], None
    try:
        for i, item in enumerate(items):
            label, obj = item if isinstance(item, tuple) and len(item) == 2 else (None, item)
            if isinstance(obj, str | os.PathLike):
                path = Path(obj)
                label = label if label is not None else f"{path.parent.name}/{path.stem}"
                obj = load_mesh(path)
            if isinstance(obj, trimesh.Trimesh):
                if renderer is None:
                    if own is None:
                        from services.render.pyrender_renderer import PyrenderRenderer, default_platform

                        own = PyrenderRenderer(platform=default_platform())
                    rend = own
                else:
                    rend = renderer
                label = label if label is not None else obj.metadata.get("name", f"#{i}")
                obj = render_tile(rend, obj, size, direction, style)
            if not isinstance(obj, np.ndarray):
                raise TypeError(f"contact sheet item {i}: expected an image, a mesh or a mesh path, "
                                f"got {type(obj).__name__}")
            tiles.append((str(label if label is not None else f"#{i}"), obj))
    finally:
        if own is not None:
            own.close()
    return tiles


def make_contact_sheet(items: Iterable, out_png: Path | None = None, columns: int | None = None,
                       tile_size: int = 256, renderer=None, direction=DEFAULT_DIRECTION,
                       style: str = "lines", title: str | None = None) -> np.ndarray:
    """A grid of labelled tiles, written to out_png (when given) and returned as HxWx3 RGB uint8.

    items: (label, image) tiles (HxW, HxWx3 RGB or HxWx4 uint8; a label may hold newlines), or
    meshes, mesh paths, or (label, mesh-or-path) pairs, which are normalised and drawn from
    `direction` (style "lines", "shaded" or "both"; a path's label defaults to Category/name).
    columns: tiles per row (default: about square). A renderer is made (and closed) when a mesh
    needs one and none is given.
    """
    import cv2

    tiles = _tiles(items, renderer, tile_size, direction, style)
    if not tiles:
        raise ValueError("contact sheet: no items")
    aspect = max(t.shape[1] / t.shape[0] for _, t in tiles)  # keeps "both" tiles side by side
    cell_w, cell_h = round(tile_size * min(aspect, 4.0)), tile_size
    line_h = max(12, tile_size // 12)
    label_h = line_h * max(label.count("\n") + 1 for label, _ in tiles) + 4
    cols = columns or int(np.ceil(np.sqrt(len(tiles))))
    rows = int(np.ceil(len(tiles) / cols))
    pad, title_h = 4, (2 * line_h if title else 0)
    sheet = np.full((title_h + rows * (cell_h + label_h + pad) + pad, cols * (cell_w + pad) + pad, 3),
                    235, dtype=np.uint8)
    if title:
        _put_label(sheet[:title_h], title, title_h)
    for k, (label, image) in enumerate(tiles):
        r, c = divmod(k, cols)
        y, x = title_h + pad + r * (cell_h + label_h + pad), pad + c * (cell_w + pad)
        sheet[y:y + cell_h, x:x + cell_w] = _fit(image, cell_w, cell_h)
        strip = np.full((label_h, cell_w, 3), 255, dtype=np.uint8)
        _put_label(strip, label, line_h)
        sheet[y + cell_h:y + cell_h + label_h, x:x + cell_w] = strip
    if out_png is not None:
        out_png = Path(out_png)
        out_png.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(out_png), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR)):
            raise OSError(f"could not write {out_png}")
    return sheet


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m clients.cli.demo_models", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="database folder to write")
    ap.add_argument("--variants", type=int, default=6, help="variants per category")
    ap.add_argument("--format", default="off")
    ap.add_argument("--sheet", type=Path, default=None, help="also write a contact sheet PNG")
    ap.add_argument("--style", default="lines", choices=("lines", "shaded", "both"))
    args = ap.parse_args(argv)
    paths = write_database(args.out, args.variants, args.format)
    print(f"{len(paths)} models in {args.out}")
    if args.sheet:
        make_contact_sheet(paths, args.sheet, columns=args.variants, style=args.style)
        print(f"contact sheet: {args.sheet}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
