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
