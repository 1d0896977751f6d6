from __future__ import annotations

from dataclasses import dataclass

from services.core.config import ServiceConfig


@dataclass(frozen=True)
class RenderConfig(ServiceConfig):
    port: int = 50051
    renderer: str = "pyrender"  # entry point in cloudsketch.renderers
    platform: str = "egl"  # GL platform: egl (headless GPU or Mesa) or osmesa (software fallback)
    view_set: str = "polar-142"  # GetViewSet's and RenderViews' default: the retrieval index's
    line_mode: str = "contours+creases"  # or "silhouette"
    call_timeout_s: float = 120.0  # longest one request may hold the GL worker
