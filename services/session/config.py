from __future__ import annotations

from dataclasses import dataclass, field

from services.core.config import ServiceConfig


@dataclass(frozen=True)
class SessionConfig(ServiceConfig):
    port: int = 50050
    # Unset: the in-memory store (sessions live in this process only).
    redis_url: str | None = field(default=None, metadata={"env": ("CLOUDSKETCH_REDIS_URL",)})
    namespace: str = "cloudsketch"
    ttl_seconds: int = 86400  # refreshed on every write
    render_address: str = "127.0.0.1:50051"
    retrieval_address: str = "127.0.0.1:50052"
    align_address: str = "127.0.0.1:50053"
    thumbnail_size: int = 128
    max_iterations: int = 200  # per session: bounds the state kept in the store
    export_formats: str = "obj,ply,glb"
    # ICP also fits the model's scale: the cloud's normalisation (its bounding sphere) is not the
    # model's when the scan misses a region; rigid ICP left a mean Chamfer of 0.018 from a good
    # start on the 100 paper-class meshes, scaled ICP 0.002 (bench: BENCHMARKS.md, loop-eval).
    estimate_scale: bool = True
    # Geometric re-ranking (sessions with a cloud): the top rerank_top hits are aligned to the cloud
    # and ordered by services.session.rerank's fused score with weight rerank_weight on the fit;
    # 0 turns it off (hits in sketch order, ICP at ChooseModel).
    rerank_top: int = 5
    rerank_weight: float = 0.5
