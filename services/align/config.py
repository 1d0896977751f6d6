from __future__ import annotations

from dataclasses import dataclass

from services.core.config import ServiceConfig


@dataclass(frozen=True)
class AlignConfig(ServiceConfig):
    port: int = 50053
    aligner: str = "open3d-icp"  # entry point in cloudsketch.aligners
    model_samples: int = 10000  # surface points drawn from the model for ICP's dense side
