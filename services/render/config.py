from __future__ import annotations

from dataclasses import dataclass

from services.core.config import ServiceConfig
from services.core.defaults import LINE_MODE, METRICS_PORTS, PORTS, VIEW_SET


@dataclass(frozen=True)
class RenderConfig(ServiceConfig):
    port: int = PORTS["render"]
    metrics_port: int | None = METRICS_PORTS["render"]
    # Entry point in cloudsketch.renderers. raycast: Embree on the CPU, no GL, about half pyrender's
    # time a view without a GPU; pyrender: OpenGL, which a GPU draws fastest (EGL).
    renderer: str = "raycast"
    platform: str = "egl"  # pyrender's GL platform: egl (headless GPU or Mesa) or osmesa (software fallback)
    view_set: str = VIEW_SET  # GetViewSet's and RenderViews' default
    line_mode: str = LINE_MODE  # or "silhouette"
    call_timeout_s: float = 120.0  # longest one request may hold the GL worker
    # One GL thread: a second call in flight prepares its mesh and encodes its images while the
    # first renders; the others wait their turn (RenderViews of view refinement come in bursts).
    max_expensive_in_flight: int = 2
    max_expensive_queued: int = 32
    # Rendered views kept (encoded, by mesh, camera, pose and mode): thumbnails and refinement
    # rings of the same database views are drawn once. About 20 KB each with the shaded image.
    view_cache_size: int = 4096

    def __post_init__(self):
        super().__post_init__()
        if self.view_cache_size < 0:
            raise ValueError(f"render.view_cache_size must be >= 0, got {self.view_cache_size}")
