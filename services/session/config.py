from __future__ import annotations

from dataclasses import dataclass, field

from services.core.config import ServiceConfig
from services.core.defaults import METRICS_PORTS, PORTS, local_address

from .rerank import check_weight

DEFAULT_TTL_SECONDS = 86400  # a session (document and blobs) lives this long after its last write


@dataclass(frozen=True)
class SessionConfig(ServiceConfig):
    port: int = PORTS["session"]
    metrics_port: int | None = METRICS_PORTS["session"]
    # Unset: the in-memory store (sessions live in this process only).
    redis_url: str | None = field(default=None, metadata={"env": ("CLOUDSKETCH_REDIS_URL",)})
    namespace: str = "cloudsketch"
    ttl_seconds: int = DEFAULT_TTL_SECONDS  # refreshed on every write
    render_address: str = local_address("render")
    retrieval_address: str = local_address("retrieval")
    align_address: str = local_address("align")
    thumbnail_size: int = 128
    max_iterations: int = 200  # per session: bounds the state kept in the store
    export_formats: str = "obj,ply,glb"
    # ICP also fits the model's scale (AlignParameters.estimate_scale): the cloud is normalised by
    # its own bounding sphere, which is not the model's when the scan misses a region.
    estimate_scale: bool = True
    # Geometric re-ranking (sessions with a cloud): the top rerank_top hits are aligned to the cloud
    # and ordered by services.session.rerank's fused score with weight rerank_weight on the fit;
    # 0 turns it off (hits in sketch order, ICP at ChooseModel).
    rerank_top: int = 5
    rerank_weight: float = 0.5
    # Re-ranking's fits are quick: ICP on rerank_control_points of the cloud's points for at most
    # rerank_iterations (the full fit: 2,000 points, 100 iterations), enough to order the hits and
    # about a sixth of the cost; ChooseModel then fits the chosen hit fully, as it does without
    # re-ranking. rerank_control_points = 0: full fits, kept for ChooseModel.
    rerank_control_points: int = 500
    rerank_iterations: int = 30
    # ... and their fit errors measured on this many of the model's surface samples (0: all, 10,000)
    rerank_fit_samples: int = 2500

    def __post_init__(self):
        super().__post_init__()
        check_weight(self.rerank_weight)
        if self.rerank_top < 0:
            raise ValueError(f"session.rerank_top must be >= 0, got {self.rerank_top}")
        if not 0 <= self.rerank_control_points <= 1_000_000 or self.rerank_control_points in (1, 2):
            raise ValueError(f"session.rerank_control_points must be 0 or 3-1000000, got {self.rerank_control_points}")
        if not 0 <= self.rerank_fit_samples <= 1_000_000:
            raise ValueError(f"session.rerank_fit_samples must be in 0-1000000, got {self.rerank_fit_samples}")
        if not 1 <= self.rerank_iterations <= 10000:
            raise ValueError(f"session.rerank_iterations must be in 1-10000, got {self.rerank_iterations}")
