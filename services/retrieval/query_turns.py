"""Query turns: the sketch is also searched turned in the image plane, for models stored on their
side and for sketches drawn turned.

The database views are rendered with the camera's up along the model file's +Y, but meshes come in
arbitrary poses (PSB's ants stand on their tails, some chairs lie on their backs): no view of such a
model shows it upright, the way people draw. And a scan comes in any pose, so a person sketching
what the scan's camera shows draws the object turned by any angle against the database's views.
Searching the sketch turned by 90 and 270 degrees finds the first; turns evenly round the circle
(`evenly_spaced(n)`) the second, the descriptor bridging what lies between two turns. Quarter
turns are exact (np.rot90); other turns rotate the sketch about its centre onto a canvas that
holds all of it. A turned match scores its cosine minus `penalty`, so an upright match wins a near
tie (people draw upright). The hit says which turn matched (its roll), so ICP starts from the
database camera turned the same way. BENCHMARKS.md has what it changed and what it costs.

Turned for every category, the sketch also finds wrong models that happen to match it turned, so
`degrees` is off by default. `by_category` turns a category's views only, unpenalised, and `offsets`
add to a category's cosines (a category whose views people draw unlike its models, such as PSB's
flying birds against sitting ones, scores a little low): both are measured from people's sketches
(services.retrieval.category_calibration) and kept with the index, so a whole category stored on its
side is found without the others paying for it.

Turns every 30 degrees leave a sketch up to 15 degrees from the nearest one, more than the
descriptor tolerates for the exact model (about 5). `fine` offsets search coarse-to-fine instead of
finer everywhere: after the coarse search, the sketch is turned also by each offset around the turns
that the `fine_leaders` best hits matched at, and the search runs again with them (`finer`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

MAX_TURNS = 72  # every 5 degrees: each turn costs a descriptor and a scan of the index
MAX_OFFSET = 0.1  # a category offset moves cosines by at most this (calibrated ones are a few hundredths)


def quarter_turns(degrees: Sequence, what: str = "query turns") -> tuple[int, ...]:
    """degrees as distinct ints among 0, 90, 180, 270 (ValueError naming `what` otherwise)."""
    out = tuple(int(d) for d in degrees)
    if (
        any(d != float(x) for d, x in zip(out, degrees, strict=True))
        or any(d % 90 or not 0 <= d < 360 for d in out)
        or len(set(out)) != len(out)
    ):
        raise ValueError(f"{what} must be distinct quarter turns (0, 90, 180, 270), got {tuple(degrees)}")
    return out


def plane_turns(degrees: Sequence, what: str = "query turns") -> tuple[float, ...]:
    """degrees as distinct angles in [0, 360) (ValueError naming `what` otherwise); whole ones as ints."""
    try:
        out = tuple(float(d) for d in degrees)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be angles in degrees, got {tuple(degrees)}") from None
    if any(not (np.isfinite(d) and 0 <= d < 360) for d in out) or len(set(out)) != len(out):
        raise ValueError(f"{what} must be distinct angles in [0, 360) degrees, got {tuple(degrees)}")
    return tuple(int(d) if d.is_integer() else d for d in out)


def evenly_spaced(count: int) -> tuple[float, ...]:
    """count turns evenly round the circle, 0 first: evenly_spaced(12) is every 30 degrees."""
    if not isinstance(count, (int, np.integer)) or not 1 <= count <= MAX_TURNS:
        raise ValueError(f"the number of turns must be 1-{MAX_TURNS}, got {count!r}")
    return plane_turns([round(360.0 * i / count, 6) for i in range(count)])


def turn_image(image: np.ndarray, degrees: float) -> np.ndarray:
    """The image turned counter-clockwise on screen by `degrees` about its centre, on a canvas that
    holds all of it, the new corners filled with the image's background (its border's median)."""
    if degrees % 90 == 0:
        return np.ascontiguousarray(np.rot90(image, int(degrees) // 90 % 4))
    h, w = image.shape[:2]
    matrix = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), float(degrees), 1.0)
    c, s = abs(matrix[0, 0]), abs(matrix[0, 1])
    size = (int(np.ceil(w * c + h * s)), int(np.ceil(w * s + h * c)))
    matrix[:, 2] += ((size[0] - 1) / 2 - (w - 1) / 2, (size[1] - 1) / 2 - (h - 1) / 2)
    edge = np.concatenate([image[0], image[-1], image[:, 0], image[:, -1]])
    border = tuple(float(b) for b in np.atleast_1d(np.median(edge, axis=0)))
    return cv2.warpAffine(image, matrix, size, flags=cv2.INTER_LINEAR, borderValue=border)


@dataclass(frozen=True)
class QueryTurns:
    degrees: tuple = (0, 90, 270)  # counter-clockwise turns of the sketch, in degrees; () or (0,): off
    penalty: float = 0.03  # subtracted from a turned match's cosine
    by_category: tuple = ()  # ((category, (degrees, ...)), ...): turns for that category's views only
    offsets: tuple = ()  # ((category, offset), ...): added to that category's cosines
    fine: tuple = ()  # offsets (degrees) also searched around the leading hits' turns; (): none
    fine_leaders: int = 3  # how many of the best hits' turns the fine offsets go around

    def __post_init__(self):
        degrees = plane_turns(self.degrees)
        if len(degrees) > MAX_TURNS:
            raise ValueError(f"at most {MAX_TURNS} query turns, got {len(degrees)}")
        if degrees and degrees[0] != 0:
            raise ValueError(f"query turns must start with 0 (the sketch as drawn), got {self.degrees}")
        if not 0.0 <= self.penalty <= 1.0:
            raise ValueError(f"query turn penalty must be in [0, 1], got {self.penalty}")
        object.__setattr__(self, "degrees", degrees or (0,))
        by_category = tuple(
            sorted(
                (str(c), tuple(sorted(quarter_turns(d, f"category {c!r}'s turns"))))
                for c, d in dict(self.by_category).items()
            )
        )
        object.__setattr__(self, "by_category", tuple((c, d) for c, d in by_category if set(d) - {0}))
        offsets = tuple(sorted((str(c), float(o)) for c, o in dict(self.offsets).items() if float(o) != 0.0))
        for c, o in offsets:
            if not -MAX_OFFSET <= o <= MAX_OFFSET:
                raise ValueError(f"category {c!r}'s offset must be in [-{MAX_OFFSET}, {MAX_OFFSET}], got {o}")
        object.__setattr__(self, "offsets", offsets)
        try:
            fine = tuple(sorted({float(d) for d in self.fine}))
        except (TypeError, ValueError):
            raise ValueError(f"fine query turns must be offsets in degrees, got {self.fine!r}") from None
        if any(not (np.isfinite(d) and 0 < abs(d) < 180) for d in fine) or len(fine) > MAX_TURNS:
            raise ValueError(
                f"fine query turns must be at most {MAX_TURNS} offsets in (-180, 180) other than 0, got {self.fine!r}"
            )
        object.__setattr__(self, "fine", tuple(int(d) if d.is_integer() else d for d in fine))
        if not isinstance(self.fine_leaders, (int, np.integer)) or not 1 <= self.fine_leaders <= 64:
            raise ValueError(f"fine_leaders must be 1-64, got {self.fine_leaders!r}")

    def with_categories(
        self, turns: Mapping[str, Sequence[int]], offsets: Mapping[str, float] | None = None
    ) -> QueryTurns:
        """These turns with `turns` (and `offsets`) as the per-category ones, replacing any."""
        return QueryTurns(
            self.degrees,
            self.penalty,
            tuple(turns.items()),
            tuple((offsets or {}).items()),
            self.fine,
            self.fine_leaders,
        )

    def finer(self, leader_rolls: Sequence[float]) -> QueryTurns:
        """These turns plus the fine offsets around the turns the leading hits matched at (their
        rolls), with no fine stage of their own; the turns searched stay at most MAX_TURNS."""
        centres = [(360.0 - float(r)) % 360.0 for r in leader_rolls[: self.fine_leaders]]
        have = set(self.degrees)
        extra = []
        for centre in centres:
            for offset in self.fine:
                d = round((centre + offset) % 360.0, 3)
                d = 0.0 if d == 360.0 else d
                if d not in have and len(have) < MAX_TURNS:
                    have.add(d)
                    extra.append(d)
        return QueryTurns((*self.degrees, *extra), self.penalty, self.by_category, self.offsets, (), self.fine_leaders)

    @property
    def all_degrees(self) -> tuple[float, ...]:
        """Every turn some category is searched at, the sketch as drawn (0) first."""
        extra = {d for _, ds in self.by_category for d in ds} | set(self.degrees)
        return (0, *sorted(extra - {0}))

    @property
    def active(self) -> bool:
        """Whether a search must score views by turn and category (not plainly by cosine)."""
        return len(self.all_degrees) > 1 or bool(self.offsets)

    def turned(self, sketch: np.ndarray) -> list[np.ndarray]:
        """The sketch turned by each of all_degrees, in order."""
        return [turn_image(sketch, d) for d in self.all_degrees]

    def penalty_of(self, category: str, degree: float) -> float:
        """What a match of the sketch turned by `degree` with `category`'s views loses (less the
        category's offset); inf: not searched."""
        offset = dict(self.offsets).get(category, 0.0)
        if degree == 0 or degree in dict(self.by_category).get(category, ()):
            return -offset
        return self.penalty - offset if degree in self.degrees else np.inf

    def penalty_table(self, categories: Sequence[str]) -> np.ndarray:
        """(T, C): penalty_of for each of all_degrees and each category, in the order given."""
        return np.array([[self.penalty_of(c, d) for c in categories] for d in self.all_degrees])

    def roll_deg(self, turn: int) -> float:
        """The hit's roll when the sketch turned by all_degrees[turn] matched: the matched view turned
        counter-clockwise by this many degrees on screen looks like the sketch."""
        return float((360 - self.all_degrees[turn]) % 360)

    def penalty_for_roll(self, category: str, roll_deg: float) -> float:
        """penalty_of for the turn a hit's roll came from (the nearest of all_degrees)."""
        turn = (360.0 - float(roll_deg)) % 360.0
        gaps = [abs((d - turn + 180.0) % 360.0 - 180.0) for d in self.all_degrees]
        return self.penalty_of(category, self.all_degrees[int(np.argmin(gaps))])
