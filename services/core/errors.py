"""Exceptions that carry a gRPC status, and the one mapping from any exception to a status.

Domain code raises plain ValueError (bad input), KeyError subclasses (unknown ids) or the
classes below; the server interceptor turns them into the status ARCHITECTURE.md names.
"""
from __future__ import annotations

import grpc

from .limits import InvalidInput, LimitExceeded
from .model_store import ModelExists


class ServiceError(Exception):
    code = grpc.StatusCode.INTERNAL


class InvalidArgument(ServiceError):
    code = grpc.StatusCode.INVALID_ARGUMENT


class NotFound(ServiceError):
    code = grpc.StatusCode.NOT_FOUND


class PermissionDenied(ServiceError):
    code = grpc.StatusCode.PERMISSION_DENIED


class Unauthenticated(ServiceError):
    code = grpc.StatusCode.UNAUTHENTICATED


class ResourceExhausted(ServiceError):
    code = grpc.StatusCode.RESOURCE_EXHAUSTED


class Aborted(ServiceError):
    code = grpc.StatusCode.ABORTED


class Unavailable(ServiceError):
    code = grpc.StatusCode.UNAVAILABLE


class FailedPrecondition(ServiceError):
    code = grpc.StatusCode.FAILED_PRECONDITION


# Downstream codes that pass through unchanged (the caller's problem is the same one).
_PASS_THROUGH = {
    grpc.StatusCode.INVALID_ARGUMENT, grpc.StatusCode.NOT_FOUND, grpc.StatusCode.RESOURCE_EXHAUSTED,
    grpc.StatusCode.DEADLINE_EXCEEDED, grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.CANCELLED,
    grpc.StatusCode.FAILED_PRECONDITION, grpc.StatusCode.ABORTED,
}


def _message(exc: BaseException) -> str:
    if isinstance(exc, KeyError) and exc.args:
        return str(exc.args[0])
    return str(exc) or type(exc).__name__


def status_for(exc: BaseException) -> tuple[grpc.StatusCode, str] | None:
    """The status for an exception a client may see; None for an internal error."""
    if isinstance(exc, ServiceError):
        return exc.code, _message(exc)
    if isinstance(exc, ModelExists):
        return grpc.StatusCode.ALREADY_EXISTS, _message(exc)
    if isinstance(exc, LimitExceeded):
        return grpc.StatusCode.RESOURCE_EXHAUSTED, _message(exc)
    if isinstance(exc, (InvalidInput, ValueError)):
        return grpc.StatusCode.INVALID_ARGUMENT, _message(exc)
    if isinstance(exc, KeyError):
        return grpc.StatusCode.NOT_FOUND, _message(exc)
    if isinstance(exc, grpc.RpcError) and hasattr(exc, "code"):
        code = exc.code()
        if code in _PASS_THROUGH:
            return code, f"downstream: {exc.details()}"
        return None
    if _is_redis_down(exc):
        return grpc.StatusCode.UNAVAILABLE, f"state store unavailable: {exc}"
    return None


def _is_redis_down(exc: BaseException) -> bool:
    try:
        import redis
    except ImportError:  # pragma: no cover - redis is a dependency
        return False
    return isinstance(exc, (redis.ConnectionError, redis.TimeoutError))
