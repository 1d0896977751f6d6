from __future__ import annotations

from dataclasses import dataclass

from services.core.config import ServiceConfig
from services.core.defaults import METRICS_PORTS, PORTS

# ICP's starts from a retrieval hit's view: (rolls about the sketch camera's view axis in degrees,
# turns about the camera's up in degrees).
VIEW_CANDIDATES = {
    "single": ((0.0,), (0.0,)),
    "flip": ((0.0,), (0.0, 180.0)),
    "flip+roll": ((0.0, -25.0, 25.0), (0.0, 180.0)),
    "quarter-turns": ((0.0,), (0.0, 90.0, 180.0, 270.0)),
}


@dataclass(frozen=True)
class AlignConfig(ServiceConfig):
    port: int = PORTS["align"]
    metrics_port: int | None = METRICS_PORTS["align"]
    aligner: str = "open3d-icp"  # entry point in cloudsketch.aligners
    model_samples: int = 10000  # surface points drawn from the model for ICP's dense side
    # ICP starts from a retrieval hit's view: "single" start; "flip" also starts turned 180 degrees
    # about the sketch camera's up (a contour cannot tell front from back); "flip+roll" also rolls
    # each by +-25 degrees; "quarter-turns" starts turned 0, 90, 180 and 270 degrees about the
    # camera's up (a sparse sketch of a chair or table from the front matches its side view).
    # The best fit wins (fitness, then RMSE); each start costs one more ICP.
    view_candidates: str = "single"
    # An Align whose caller leaves it less than this of its deadline is refused (DEADLINE_EXCEEDED)
    # before any work: reading the cloud alone takes longer.
    min_start_s: float = 0.05

    def __post_init__(self):
        super().__post_init__()
        if self.view_candidates not in VIEW_CANDIDATES:
            raise ValueError(
                f"align.view_candidates must be one of {', '.join(VIEW_CANDIDATES)}, got {self.view_candidates!r}"
            )
        if not 0 <= self.min_start_s < self.downstream_timeout_s:
            raise ValueError(f"align.min_start_s must be >= 0 and below downstream_timeout_s, got {self.min_start_s}")

    @property
    def start_turns(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(roll_deg, yaw_deg) for initial_pose_candidates."""
        return VIEW_CANDIDATES[self.view_candidates]
