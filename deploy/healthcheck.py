#!/usr/bin/env python3
"""Probe a gRPC server through grpc.health.v1: exit 0 when it answers SERVING, 1 otherwise.

    python deploy/healthcheck.py HOST:PORT [--service NAME] [--timeout SECONDS]

The container health check of every cloudsketch service (docker-compose.yml). It imports only
grpc and grpc_health, not the services, so that it starts in a fraction of a second. --service
asks about one service (e.g. cloudsketch.v1.Render); the default "" is the server as a whole.
"""
from __future__ import annotations

import argparse
import sys

import grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc


def probe(address: str, service: str = "", timeout: float = 3.0) -> tuple[bool, str]:
    """(serving, what happened) for the health of `service` at `address`."""
    with grpc.insecure_channel(address) as channel:
        try:
            resp = health_pb2_grpc.HealthStub(channel).Check(health_pb2.HealthCheckRequest(service=service),
                                                             timeout=timeout)
        except grpc.RpcError as err:
            return False, f"{err.code().name}: {err.details()}"
    status = health_pb2.HealthCheckResponse.ServingStatus.Name(resp.status)
    return resp.status == health_pb2.HealthCheckResponse.SERVING, status


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("address", help="HOST:PORT of the gRPC server")
    ap.add_argument("--service", default="", help='service name to ask about (default "": the whole server)')
    ap.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for the answer")
    args = ap.parse_args(argv)
    serving, what = probe(args.address, args.service, args.timeout)
    print(f"{args.address} {args.service or '(server)'}: {what}", file=sys.stdout if serving else sys.stderr)
    return 0 if serving else 1


if __name__ == "__main__":
    sys.exit(main())
