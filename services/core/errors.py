"""Exceptions that carry their gRPC status, and the one mapping from any exception to a status.

Each class names its status code (as google-api-core's exceptions do), and every domain error
derives from one of them: limits.InvalidInput is an InvalidArgument, limits.LimitExceeded a
ResourceExhausted, model_store.ModelExists an AlreadyExists, ... So status_for reads `code`
and needs to know no domain class. The server interceptor sends what it returns.
"""

from __future__ import annotations

import sys

import grpc


class ServiceError(Exception):
    """An error a client may see: its message, sent with `code` (INTERNAL unless a subclass says)."""

    code = grpc.StatusCode.INTERNAL


class InvalidArgument(ServiceError):
    code = grpc.StatusCode.INVALID_ARGUMENT


class NotFound(ServiceError):
    code = grpc.StatusCode.NOT_FOUND


class AlreadyExists(ServiceError):
    code = grpc.StatusCode.ALREADY_EXISTS


class PermissionDenied(ServiceError):
    code = grpc.StatusCode.PERMISSION_DENIED


class Unauthenticated(ServiceError):
    code = grpc.StatusCode.UNAUTHENTICATED


class ResourceExhausted(ServiceError):
    code = grpc.StatusCode.RESOURCE_EXHAUSTED
    retry_after_ms: int | None = None  # None: over a limit, which the same request would exceed again


class FailedPrecondition(ServiceError):
    code = grpc.StatusCode.FAILED_PRECONDITION


class Aborted(ServiceError):
    code = grpc.StatusCode.ABORTED


class DeadlineExceeded(ServiceError):
    code = grpc.StatusCode.DEADLINE_EXCEEDED


class Unavailable(ServiceError):
    code = grpc.StatusCode.UNAVAILABLE


# Library code (numpy, trimesh, our own helpers) signals bad input with a plain ValueError and
# an unknown key with a KeyError; both reach clients as their natural status.
_BUILTIN_CODES = ((ValueError, grpc.StatusCode.INVALID_ARGUMENT), (KeyError, grpc.StatusCode.NOT_FOUND))

# Downstream codes that pass through unchanged (the caller's problem is the same one).
_PASS_THROUGH = {
    grpc.StatusCode.INVALID_ARGUMENT,
    grpc.StatusCode.NOT_FOUND,
    grpc.StatusCode.RESOURCE_EXHAUSTED,
    grpc.StatusCode.DEADLINE_EXCEEDED,
    grpc.StatusCode.UNAVAILABLE,
    grpc.StatusCode.CANCELLED,
    grpc.StatusCode.FAILED_PRECONDITION,
    grpc.StatusCode.ABORTED,
}


def _message(exc: BaseException) -> str:
    if isinstance(exc, KeyError) and exc.args:
        return str(exc.args[0])  # str(KeyError) would quote it
    return str(exc) or type(exc).__name__


def status_for(exc: BaseException) -> tuple[grpc.StatusCode, str] | None:
    """The status for an exception a client may see; None for an internal error."""
    if isinstance(exc, ServiceError):
        return exc.code, _message(exc)
    code = next((code for cls, code in _BUILTIN_CODES if isinstance(exc, cls)), None)
    if code is not None:
        return code, _message(exc)
    if isinstance(exc, grpc.RpcError) and hasattr(exc, "code"):
        code = exc.code()
        if code in _PASS_THROUGH:
            return code, f"downstream: {exc.details()}"
        return None
    if _is_redis_down(exc):
        return grpc.StatusCode.UNAVAILABLE, f"state store unavailable: {exc}"
    return None


# Retry advice in a RESOURCE_EXHAUSTED's trailing metadata: ours, for any client to read, and the
# same for gRPC's retry policy (services.core.service_config), which waits that long before the next
# attempt and makes none when it is negative.
RETRY_AFTER_MS = "retry-after-ms"
RETRY_PUSHBACK_MS = "grpc-retry-pushback-ms"


def retry_advice(exc: BaseException, code: grpc.StatusCode) -> tuple[tuple[str, str], ...]:
    """Trailing metadata for exc's status: when to retry a RESOURCE_EXHAUSTED, or that a retry is futile."""
    if code != grpc.StatusCode.RESOURCE_EXHAUSTED:
        return ()
    ms = getattr(exc, "retry_after_ms", None)
    if ms is None:  # a limit, or a downstream refusal that its own caller retried already
        return ((RETRY_PUSHBACK_MS, "-1"),)
    if not getattr(exc, "retry_in_time", True):  # a retry could not finish before the call's deadline
        return ((RETRY_AFTER_MS, str(ms)), (RETRY_PUSHBACK_MS, "-1"))
    return ((RETRY_AFTER_MS, str(ms)), (RETRY_PUSHBACK_MS, str(ms)))


def _is_redis_down(exc: BaseException) -> bool:
    # Only redis raises its errors, so when it was never imported this one is not one of them.
    redis = sys.modules.get("redis")
    return redis is not None and isinstance(exc, (redis.ConnectionError, redis.TimeoutError))
