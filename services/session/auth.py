"""Identity from a bearer token: `authorization: Bearer <token>` in the call's metadata.

The session service keeps no user database: an identity is a stable digest of the token, so
two callers share sessions exactly when they share a token. A deployment that needs real
accounts puts a token-issuing proxy (or TLS client certificates) in front.
"""
from __future__ import annotations

import hashlib

import grpc

from services.core.errors import Unauthenticated

HEADER = "authorization"
_MIN_TOKEN = 8


def token_from(metadata) -> str:
    values = [v for k, v in (metadata or ()) if k.lower() == HEADER]
    if not values:
        raise Unauthenticated("missing bearer token: send metadata 'authorization: Bearer <token>'")
    scheme, _, token = str(values[0]).partition(" ")
    if scheme.lower() != "bearer" or len(token.strip()) < _MIN_TOKEN:
        raise Unauthenticated(f"malformed authorization metadata: expected 'Bearer <token>' with a token "
                              f"of at least {_MIN_TOKEN} characters")
    return token.strip()


def identity_of(context) -> str:
    return hashlib.sha256(token_from(context.invocation_metadata()).encode()).hexdigest()[:32]


class AuthInterceptor(grpc.ServerInterceptor):
    """Rejects calls to `protected` services without a well-formed token, before any work."""

    def __init__(self, protected_prefix: str = "/cloudsketch.v1.Session/"):
        self.prefix = protected_prefix

    def intercept_service(self, continuation, handler_call_details):
        handler = continuation(handler_call_details)
        if handler is None or not handler_call_details.method.startswith(self.prefix):
            return handler
        try:
            token_from(handler_call_details.invocation_metadata)
        except Unauthenticated as exc:
            message = str(exc)

            def deny(request, context):
                context.abort(grpc.StatusCode.UNAUTHENTICATED, message)

            return grpc.unary_unary_rpc_method_handler(deny, request_deserializer=handler.request_deserializer,
                                                       response_serializer=handler.response_serializer)
        return handler
