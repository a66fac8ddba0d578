"""Container health check for stirl-server: one gRPC `grpc.health.v1.Health/Check` call.

Exit 0 when the server answers SERVING, 1 otherwise. It needs only `grpcio` (Debian's
python3-grpcio in the server image): the request for the overall status is the empty
message, and the answer is decoded by hand (field 1, a varint), so no health stubs
or protobuf runtime are needed.

Address: argv[1] if given, else the port of $STIRL_LISTEN on this host (an unspecified
listen address such as 0.0.0.0 is reached through loopback). The health service needs
no token. When $STIRL_TLS_CERT is set the server speaks TLS: the check trusts
$STIRL_TLS_CA if set, else the server's own certificate (enough when it is
self-signed), and verifies the name $STIRL_TLS_SERVER_NAME if set.
"""

from __future__ import annotations

import os
import sys

import grpc

SERVING = 1
STATUS_NAMES = {0: "UNKNOWN", 1: "SERVING", 2: "NOT_SERVING", 3: "SERVICE_UNKNOWN"}
TIMEOUT_S = 3.0


def target_from_listen(listen: str) -> str:
    host, _, port = listen.rpartition(":")
    if host in ("", "0.0.0.0"):
        host = "127.0.0.1"
    elif host in ("[::]", "::"):
        host = "[::1]"
    return f"{host}:{port}"


def decode_status(message: bytes) -> int:
    """`HealthCheckResponse.status` (field 1, varint); 0 when absent, as proto3 omits it."""
    status, i = 0, 0
    while i < len(message):
        key, i = _varint(message, i)
        field, wire = key >> 3, key & 7
        if wire != 0:
            raise ValueError(f"unexpected wire type {wire} in HealthCheckResponse")
        value, i = _varint(message, i)
        if field == 1:
            status = value
    return status


def _varint(data: bytes, i: int) -> tuple[int, int]:
    value, shift = 0, 0
    while True:
        if i >= len(data):
            raise ValueError("truncated varint in HealthCheckResponse")
        byte = data[i]
        i += 1
        value |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return value, i
        shift += 7


def channel(target: str) -> grpc.Channel:
    cert = os.environ.get("STIRL_TLS_CERT")
    if not cert:
        return grpc.insecure_channel(target)
    with open(os.environ.get("STIRL_TLS_CA") or cert, "rb") as f:
        roots = f.read()
    options = []
    if os.environ.get("STIRL_TLS_SERVER_NAME"):
        options.append(("grpc.ssl_target_name_override", os.environ["STIRL_TLS_SERVER_NAME"]))
    return grpc.secure_channel(target, grpc.ssl_channel_credentials(root_certificates=roots), options)


def main(argv: list[str]) -> int:
    target = argv[1] if len(argv) > 1 else target_from_listen(os.environ.get("STIRL_LISTEN", "0.0.0.0:50051"))
    try:
        with channel(target) as ch:
            check = ch.unary_unary("/grpc.health.v1.Health/Check")  # bytes in, bytes out
            status = decode_status(check(b"", timeout=TIMEOUT_S))
    except (grpc.RpcError, OSError, ValueError) as e:
        detail = e.details() if isinstance(e, grpc.RpcError) else e
        print(f"unhealthy: {target}: {detail}", file=sys.stderr)
        return 1
    if status != SERVING:
        print(f"unhealthy: {target}: {STATUS_NAMES.get(status, status)}", file=sys.stderr)
        return 1
    print(f"{target}: SERVING")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
