from __future__ import annotations

from dataclasses import dataclass

from services.core.config import ServiceConfig


@dataclass(frozen=True)
class AlignConfig(ServiceConfig):
    port: int = 50053
    aligner: str = "open3d-icp"  # entry point in cloudsketch.aligners
    model_samples: int = 10000  # surface points drawn from the model for ICP's dense side
    # ICP starts from a retrieval hit's view: "single" start; "flip" also starts turned 180 degrees
    # about the sketch camera's up (a contour cannot tell front from back); "flip+roll" also rolls
    # each by +-25 degrees. The best fit wins (fitness, then RMSE). "single" is the default: on the
    # 100 paper-class meshes "flip" left the loop's Chamfer and F-score unchanged at twice the ICP time.
    view_candidates: str = "single"
