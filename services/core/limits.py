"""Size limits with safe defaults, and the two errors every input path raises.

LimitExceeded is a ResourceExhausted and InvalidInput an InvalidArgument (and a ValueError, which
callers catch for bad input), so both reach a client with their status and a message fit to show
it: the field and the limit, or the source and the problem.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from .errors import InvalidArgument, ResourceExhausted

MiB = 1024 * 1024
MIN_CLOUD_POINTS = 3  # fewest points a rigid fit is defined by; aligners and CreateSession refuse fewer
# gRPC's default is 4 MiB; real clouds and photographed sketches are larger.
DEFAULT_MAX_MESSAGE_BYTES = 64 * MiB


class LimitExceeded(ResourceExhausted):
    """A request is over a configured size limit."""

    def __init__(self, name: str, value, limit, detail: str = ""):
        self.name, self.value, self.limit, self.detail = name, value, limit, detail
        extra = f" ({detail})" if detail else ""
        super().__init__(f"{name}: {value} exceeds the limit of {limit}{extra}")

    def __reduce__(self):  # picklable: a decoder's child process raises it in the service's
        return type(self), (self.name, self.value, self.limit, self.detail)


class InvalidInput(InvalidArgument, ValueError):
    """Malformed data; the message names the source (file or field) and the problem."""

    def __init__(self, source: str, problem: str):
        self.source, self.problem = source, problem
        super().__init__(f"{source}: {problem}")

    def __reduce__(self):
        return type(self), (self.source, self.problem)


def check(name: str, value, limit, detail: str = "") -> None:
    """Raise LimitExceeded when value > limit; detail names the setting, e.g. "max_points"."""
    if value > limit:
        raise LimitExceeded(name, value, limit, detail)


@dataclass(frozen=True)
class Limits:
    max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES
    max_points: int = 2_000_000
    max_image_pixels: int = 4096 * 4096
    max_mesh_faces: int = 2_000_000
    max_k: int = 100
    max_views_per_request: int = 512
    max_models_per_add: int = 64  # models in one AddModels request
    # Models in one DescribeModels request: each is every view drawn and described (seconds of CPU,
    # and megabytes of answer: galif-cnn's inputs are about 9 MB for 142 views).
    max_models_per_describe: int = 8
    # Read from CLOUDSKETCH_LIMITS_* / [limits] by services.core.config.
    # Each side of a rendered image: GL drivers refuse renderbuffers past their own
    # maximum (8192-32768), so a thin image within max_image_pixels could still break a context.
    max_image_side: int = 4096
    # cv2.medianBlur pads the image by half the window on every side: a huge window costs minutes.
    max_median_ksize: int = 255
    # Stroke and contour thickness in pixels (OpenCV itself asserts at 32767).
    max_line_width: int = 64

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
                raise ValueError(f"limits.{f.name} must be a positive integer, got {value!r}")
