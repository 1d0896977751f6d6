"""Query turns: the sketch is also searched turned by quarter turns, for models stored on their side.

The database views are rendered with the camera's up along the model file's +Y, but meshes come in
arbitrary poses (PSB's ants stand on their tails, some chairs lie on their backs): no view of such a
model shows it upright, the way people draw. Searching the sketch turned by 90 and 270 degrees
(exact quarter turns, np.rot90) finds them; a turned match scores its cosine minus `penalty`, so an
upright match wins a near tie (people draw upright). The hit says which turn matched (its roll), so
ICP starts from the database camera turned the same way. BENCHMARKS.md has what it changed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class QueryTurns:
    degrees: tuple = (0, 90, 270)  # counter-clockwise quarter turns of the sketch; () or (0,): off
    penalty: float = 0.03  # subtracted from a turned match's cosine

    def __post_init__(self):
        degrees = tuple(int(d) for d in self.degrees)
        if any(d != float(x) for d, x in zip(degrees, self.degrees, strict=True)) \
                or any(d % 90 or not 0 <= d < 360 for d in degrees) or len(set(degrees)) != len(degrees):
            raise ValueError(f"query turns must be distinct quarter turns (0, 90, 180, 270), got {self.degrees}")
        if degrees and degrees[0] != 0:
            raise ValueError(f"query turns must start with 0 (the sketch as drawn), got {self.degrees}")
        if not 0.0 <= self.penalty <= 1.0:
            raise ValueError(f"query turn penalty must be in [0, 1], got {self.penalty}")
        object.__setattr__(self, "degrees", degrees or (0,))

    @property
    def active(self) -> bool:
        return len(self.degrees) > 1

    def turned(self, sketch: np.ndarray) -> list[np.ndarray]:
        """The sketch turned by each of the degrees, in order."""
        return [np.ascontiguousarray(np.rot90(sketch, d // 90)) for d in self.degrees]

    def penalties(self) -> np.ndarray:
        """(T,) what each turn's cosine loses: 0 for the sketch as drawn."""
        return np.array([0.0 if d == 0 else self.penalty for d in self.degrees])

    def roll_deg(self, turn: int) -> float:
        """The hit's roll when the sketch turned by degrees[turn] matched: the matched view turned
        counter-clockwise by this many degrees on screen looks like the sketch."""
        return float((360 - self.degrees[turn]) % 360)
