"""The gRPC service config every client channel gets: retries, and round-robin over replicas.

gRPC itself retries, with jittered exponential backoff, what the config allows:

- an idempotent call (IDEMPOTENT) on UNAVAILABLE (a replica went away, restarts, or cannot be
  reached), on CANCELLED (a stopping server cancels the calls no handler has taken yet; a call
  its client cancels is never retried) and on RESOURCE_EXHAUSTED;
- any other call on RESOURCE_EXHAUSTED only: a refusal by services.core.admission happens before
  the handler runs, so even a call with side effects is safe to send again.

A server's RESOURCE_EXHAUSTED carries `grpc-retry-pushback-ms` (services.core.errors): the wait an
admission refusal advises, which gRPC honours instead of its backoff, or -1 for a request over a
size limit, which gRPC then does not retry (the same request would be refused the same way).

loadBalancingConfig round_robin spreads calls over every address a target resolves to:
`dns:///render:50051` (a Kubernetes headless Service, a compose service with replicas) or a
static `ipv4:10.0.0.1:50051,10.0.0.2:50051`. A client resolves the name again when a connection
closes; servers close theirs after a while (server_options) so that clients find new replicas.
"""

from __future__ import annotations

import json

# Calls whose second run does what the first did: reads, pure functions of the request, and
# Revert (it sets the current iteration to a given one). Not CreateSession, SubmitSketch,
# ChooseModel, ExtractContours of a session (each records a new result), AddModels or
# DeleteSession (a second run answers ALREADY_EXISTS or NOT_FOUND).
IDEMPOTENT = {
    "cloudsketch.v1.Render": ("GetViewSet", "RenderViews", "ExtractContours", "RenderOverlay", "DescribeModels"),
    "cloudsketch.v1.Retrieval": ("Search", "GetIndexInfo"),
    "cloudsketch.v1.Align": ("Align",),
    "cloudsketch.v1.Session": ("GetSession", "GetProgress", "ListIterations", "Export", "Revert"),
    "grpc.health.v1.Health": ("Check",),
}

# gRPC caps maxAttempts at 5. Attempt n waits a random time up to
# min(initialBackoff * backoffMultiplier**(n-1), maxBackoff): here up to 0.25, 0.75, 2.25, 5 s,
# about 4 s in all on average, so that a replica's restart is ridden out, not reported.
BACKOFF = {"maxAttempts": 5, "initialBackoff": "0.25s", "maxBackoff": "5s", "backoffMultiplier": 3}

# Reconnecting to an address that went away: sooner than gRPC's default (1 s, growing to 120 s),
# so that a restarted replica takes calls again within a retry's backoff.
RECONNECT_BACKOFF_MS = {"initial": 250, "max": 5000}


def _retry(*codes: str) -> dict:
    return {**BACKOFF, "retryableStatusCodes": list(codes)}


def service_config() -> dict:
    idempotent = [{"service": s, "method": m} for s, methods in IDEMPOTENT.items() for m in methods]
    return {
        "loadBalancingConfig": [{"round_robin": {}}],
        "methodConfig": [
            {"name": idempotent, "retryPolicy": _retry("UNAVAILABLE", "CANCELLED", "RESOURCE_EXHAUSTED")},
            {"name": [{}], "retryPolicy": _retry("RESOURCE_EXHAUSTED")},  # every other method
        ],
    }


def client_options(max_message_bytes: int) -> list[tuple[str, int | str]]:
    """Channel options that turn the service config on; a retried request is kept for its next attempt
    (gRPC keeps 256 KiB by default, and does not retry a larger request)."""
    return [
        ("grpc.service_config", json.dumps(service_config())),
        ("grpc.enable_retries", 1),
        ("grpc.per_rpc_retry_buffer_size", max_message_bytes),
        ("grpc.initial_reconnect_backoff_ms", RECONNECT_BACKOFF_MS["initial"]),
        ("grpc.max_reconnect_backoff_ms", RECONNECT_BACKOFF_MS["max"]),
    ]


# A server closes each connection this long after it opened (its calls in flight still finish):
# the client then resolves the name again and spreads its calls over the replicas there are now.
MAX_CONNECTION_AGE_MS = 5 * 60 * 1000


def server_options() -> list[tuple[str, int]]:
    return [("grpc.max_connection_age_ms", MAX_CONNECTION_AGE_MS)]
