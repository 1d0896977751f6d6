"""Orbit, zoom, pan and roll as a turntable camera around a target, in the cloud's normalised space.

Pure maths (no Qt), immutable: every gesture returns a new OrbitCamera, so a view can be kept
with the sketch drawn at it and compared later. The turntable turns about an up axis, one of the
six world axes (a scan's "up" is whatever its scanner used: +Y for the services' own models,
often +Z for scans), chosen by auto_up_axis from the cloud's shape and file format, or by hand. Azimuth
turns about that axis, elevation tilts towards it (up to the pole: the camera's up vector is
the turntable's own tangent, so a top view never degenerates), roll turns the picture about the
line of sight. With up +Y, azimuth 0, elevation 0 at the default distance is
services.core.camera's default camera (eye on +Z), so "reset view" and the services agree on
the front view.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from services.core.camera import DEFAULT_DISTANCE, DEFAULT_ORTHO_SCALE, Camera

DEG_PER_PX = 0.4
ZOOM_PER_STEP = 0.9  # one wheel notch (120 units) brings the camera 10% closer
MIN_DISTANCE, MAX_DISTANCE = 0.5, 25.0
MAX_ELEVATION = 90.0  # the top view itself: the up vector is explicit, so nothing degenerates
ROLL_STEP = 15.0
# up axis -> (up, front): the front view looks from +front towards the target, right = up x front.
UP_AXES = {
    "+y": ((0, 1, 0), (0, 0, 1)),
    "+z": ((0, 0, 1), (0, -1, 0)),
    "+x": ((1, 0, 0), (0, 0, 1)),
    "-y": ((0, -1, 0), (0, 0, 1)),
    "-z": ((0, 0, -1), (0, 1, 0)),
    "-x": ((-1, 0, 0), (0, 0, 1)),
}
# Preset views as (azimuth, elevation) about the up axis.
PRESETS = {"front": (0.0, 0.0), "side": (90.0, 0.0), "top": (0.0, 90.0)}
# auto_up_axis, tuned on scans of the even-numbered PSB meshes (bench/up_axis.py).
FLAT_RATIO = 0.35  # smallest principal spread over the next: below it the cloud is clearly flat
FLOOR_SLAB = 0.03  # the floor: this fraction of the cloud's height above its lowest points
CONVENTION_MARGIN = 0.1  # floor_support by which another axis must beat the format's convention
AUTO_UP_MAX_POINTS = 20_000


def _wrap(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


def basis(up_axis: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(right, up, front) of a turntable about `up_axis`."""
    up, front = (np.asarray(v, dtype=np.float64) for v in UP_AXES[up_axis])
    return np.cross(up, front), up, front


def floor_support(points: np.ndarray, up: np.ndarray) -> float:
    """How well the cloud would stand with `up` up: the area (across `up`) of the points within
    FLOOR_SLAB of its lowest, over the area of all of it. Legs, a base or a foot span most of
    an object's footprint; the side of a chair or of an animal lying down spans little of it."""
    height = points @ up
    low = np.quantile(height, 0.005)  # not the single lowest point: noise
    slab = points[height < low + FLOOR_SLAB * np.ptp(height)]
    return _area_across(slab, up) / max(_area_across(points, up), 1e-12)


def _area_across(points: np.ndarray, up: np.ndarray) -> float:
    from scipy.spatial import ConvexHull, QhullError

    side = np.cross(up, (1.0, 0.0, 0.0) if abs(up[0]) < 0.9 else (0.0, 1.0, 0.0))
    side /= np.linalg.norm(side)
    flat = np.c_[points @ side, points @ np.cross(up, side)]
    if len(flat) < 3:
        return 0.0
    try:
        return float(ConvexHull(flat).volume)  # a 2-D hull's volume is its area
    except QhullError:  # all on a line
        return 0.0


def auto_up_axis(points: np.ndarray | None, convention: str = "+y") -> str:
    """The world axis the cloud most likely stands on, of the file's axes (files keep their
    maker's axes; only the heading about up is arbitrary):

    - clearly flat (smallest principal spread under FLAT_RATIO of the next: aeroplanes, boards,
      low tables): the axis nearest its thin direction;
    - else the axis with the widest floor (floor_support, from either end), the format's
      `convention` (+z for scanner formats, +y for meshes: cloud_io.conventional_up) winning
      when it stands within CONVENTION_MARGIN of it.

    Principal axes alone do not tell up: a chair is tallest along it, a table and an aeroplane
    are thinnest, a four-legged animal is neither. Which end is down is not told: + is taken
    (up axes are + in the formats' conventions). Measured on scans of PSB meshes: BENCHMARKS.md."""
    if points is None or len(points) < 10:
        return convention
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) > AUTO_UP_MAX_POINTS:  # the hulls' cost: a sample tells the shape as well
        pts = pts[np.random.default_rng(0).choice(len(pts), AUTO_UP_MAX_POINTS, replace=False)]
    pts = pts - pts.mean(axis=0)
    values, vectors = np.linalg.eigh(np.cov(pts.T))
    spread = np.sqrt(np.maximum(values, 0.0))  # ascending
    if spread[1] <= 0:
        return convention
    if spread[0] / spread[1] < FLAT_RATIO:
        return "+" + "xyz"[int(np.argmax(np.abs(vectors[:, 0])))]
    score = {a: max(floor_support(pts, e), floor_support(pts, -e)) for a, e in zip("xyz", np.eye(3), strict=True)}
    best = max(score, key=score.__getitem__)
    if score[convention[1]] >= score[best] - CONVENTION_MARGIN:
        return convention
    return "+" + best


@dataclass(frozen=True)
class OrbitCamera:
    azimuth: float = 0.0  # degrees
    elevation: float = 0.0
    distance: float = DEFAULT_DISTANCE
    target: tuple = (0.0, 0.0, 0.0)
    up_axis: str = "+y"
    roll: float = 0.0  # degrees, the picture turned about the line of sight

    # --- geometry ---------------------------------------------------------------------------
    def _ground(self) -> np.ndarray:
        right, _, front = basis(self.up_axis)
        az = np.radians(self.azimuth)
        return np.sin(az) * right + np.cos(az) * front

    @property
    def direction(self) -> np.ndarray:
        """Unit vector from the target towards the eye."""
        _, up, _ = basis(self.up_axis)
        el = np.radians(self.elevation)
        return np.cos(el) * self._ground() + np.sin(el) * up

    @property
    def up_vector(self) -> np.ndarray:
        """The camera's up: the turntable's tangent towards its axis, turned by the roll."""
        _, up, _ = basis(self.up_axis)
        el = np.radians(self.elevation)
        natural = -np.sin(el) * self._ground() + np.cos(el) * up
        right = np.cross(natural, self.direction)
        a = np.radians(self.roll)
        return np.cos(a) * natural + np.sin(a) * right

    @property
    def eye(self) -> np.ndarray:
        return np.asarray(self.target, dtype=np.float64) + self.direction * self.distance

    @property
    def ortho_scale(self) -> float:
        # Orthographic: distance alone would not change the picture, so zoom scales the view
        # volume with it; the default distance shows the unit sphere with a small margin.
        return DEFAULT_ORTHO_SCALE * self.distance / DEFAULT_DISTANCE

    def camera(self, width: int, height: int) -> Camera:
        return Camera(
            eye=tuple(self.eye.tolist()),
            target=tuple(float(t) for t in self.target),
            up=tuple(self.up_vector.tolist()),
            ortho_scale=self.ortho_scale,
            width=max(1, int(width)),
            height=max(1, int(height)),
        )

    # --- gestures ---------------------------------------------------------------------------
    def orbit(self, dx_px: float, dy_px: float) -> OrbitCamera:
        """Dragging right turns the object right (the eye moves left); dragging down tilts it down."""
        el = float(np.clip(self.elevation + dy_px * DEG_PER_PX, -MAX_ELEVATION, MAX_ELEVATION))
        return replace(self, azimuth=_wrap(self.azimuth - dx_px * DEG_PER_PX), elevation=el)

    def zoom(self, steps: float) -> OrbitCamera:
        """Positive steps (wheel forward) move closer."""
        d = float(np.clip(self.distance * ZOOM_PER_STEP**steps, MIN_DISTANCE, MAX_DISTANCE))
        return replace(self, distance=d)

    def pan(self, dx_px: float, dy_px: float, height_px: int) -> OrbitCamera:
        """Moves the target so that the scene follows the pointer."""
        view = self.camera(1, 1).view_matrix()[:3, :3]
        right, up = view[0], view[1]
        world_per_px = 2.0 * self.ortho_scale / max(1, height_px)
        shift = (-dx_px * right + dy_px * up) * world_per_px
        return replace(self, target=tuple((np.asarray(self.target) + shift).tolist()))

    def rolled(self, degrees: float) -> OrbitCamera:
        return replace(self, roll=_wrap(self.roll + degrees))

    def preset(self, name: str) -> OrbitCamera:
        """Front, side or top about the up axis, level, keeping distance and target."""
        az, el = PRESETS[name]
        return replace(self, azimuth=az, elevation=el, roll=0.0)

    def with_up(self, up_axis: str) -> OrbitCamera:
        """The front view about another up axis."""
        if up_axis not in UP_AXES:
            raise ValueError(f"up axis must be one of {', '.join(UP_AXES)}, got {up_axis!r}")
        return OrbitCamera(distance=self.distance, target=self.target, up_axis=up_axis)

    # --- comparison and display -----------------------------------------------------------------
    def same_direction(self, other: OrbitCamera | None, tol: float = 1e-6) -> bool:
        """Looking the same way with the same roll: the pictures differ by a zoom and a shift
        only (orthographic), so a sketch drawn at one maps onto the other exactly."""
        if other is None:
            return False
        return bool(
            np.allclose(self.direction, other.direction, atol=tol)
            and np.allclose(self.up_vector, other.up_vector, atol=tol)
        )

    def same_view(self, other: OrbitCamera | None, tol: float = 1e-6) -> bool:
        if other is None or not self.same_direction(other, tol):
            return False
        a = np.array([self.distance, *self.target])
        b = np.array([other.distance, *other.target])
        return bool(np.allclose(a, b, atol=tol))

    def describe(self) -> str:
        x, y, z = self.eye
        return (
            f"up {self.up_axis}  azimuth {self.azimuth:6.1f}°  elevation {self.elevation:5.1f}°  "
            f"roll {self.roll:5.1f}°  distance {self.distance:5.2f}  eye ({x:+.2f}, {y:+.2f}, {z:+.2f})"
        )

    @classmethod
    def from_camera(cls, camera: Camera, up_axis: str = "+y") -> OrbitCamera:
        """The turntable pose about `up_axis` nearest a Camera (e.g. an iteration's camera from the server)."""
        eye, target = np.asarray(camera.position), np.asarray(camera.target, dtype=np.float64)
        if camera.matrix is not None:  # no target in a matrix camera: look at the origin's depth
            target = eye - camera.direction * float(np.linalg.norm(eye))
        offset = eye - target
        distance = float(np.linalg.norm(offset)) or DEFAULT_DISTANCE
        d = offset / distance
        right, up, front = basis(up_axis)
        el = float(np.degrees(np.arcsin(np.clip(d @ up, -1, 1))))
        az = float(np.degrees(np.arctan2(d @ right, d @ front)))
        level = cls(az, el, distance, tuple(target.tolist()), up_axis)
        cam_up, natural = camera.view_matrix()[1, :3], level.up_vector
        roll = float(np.degrees(np.arctan2(cam_up @ np.cross(natural, d), cam_up @ natural)))
        return replace(level, roll=roll if abs(roll) > 1e-9 else 0.0)
