"""The exceptions of the client: one class per family of gRPC status, so that a caller
can catch what it can act on (a bad spec, a missing job, a wrong token, a server that
is down) without reading status codes. Each carries the server's message as it is."""

from __future__ import annotations

import grpc


class StirlError(Exception):
    """Anything the stirl server (or the way to it) refused. `code` is the gRPC status
    (None for a refusal made here, before anything was sent); `str()` is the message."""

    def __init__(self, message: str, code: grpc.StatusCode | None = None):
        super().__init__(message)
        self.message = message
        self.code = code


class InvalidArgument(StirlError):
    """INVALID_ARGUMENT or OUT_OF_RANGE: the request itself is wrong."""


class InvalidSpec(InvalidArgument):
    """A job spec the server (or the TOML/dict conversion here) refused; the message
    names the key, e.g. `invalid job spec: sac.lr: must be a positive number, got -0.001`."""


class InvalidDataset(InvalidArgument):
    """A dataset file the server refused to import (wrong width, NaN, empty, ...)."""


class NotFound(StirlError):
    """NOT_FOUND: no such job, artifact or dataset."""


class FailedPrecondition(StirlError):
    """FAILED_PRECONDITION: the job is in the wrong state, e.g. cancelling one that ended."""


class AuthError(StirlError):
    """The server refused the token: the base of Unauthenticated and PermissionDenied."""


class Unauthenticated(AuthError):
    """UNAUTHENTICATED: no token, or a wrong one (check STIRL_CLIENT_TOKEN)."""


class PermissionDenied(AuthError):
    """PERMISSION_DENIED: a valid token of the wrong role (a worker token, say)."""


class Unavailable(StirlError):
    """UNAVAILABLE or DEADLINE_EXCEEDED: the server cannot be reached, or cannot answer
    now (e.g. no worker to check an env); trying again later may work."""


class ServerError(StirlError):
    """Any other status (INTERNAL, UNKNOWN, ...): a problem on the server's side."""


_FAMILIES: dict[grpc.StatusCode, type[StirlError]] = {
    grpc.StatusCode.INVALID_ARGUMENT: InvalidArgument,
    grpc.StatusCode.OUT_OF_RANGE: InvalidArgument,
    grpc.StatusCode.NOT_FOUND: NotFound,
    grpc.StatusCode.FAILED_PRECONDITION: FailedPrecondition,
    grpc.StatusCode.UNAUTHENTICATED: Unauthenticated,
    grpc.StatusCode.PERMISSION_DENIED: PermissionDenied,
    grpc.StatusCode.UNAVAILABLE: Unavailable,
    grpc.StatusCode.DEADLINE_EXCEEDED: Unavailable,
}

# What grpc-core (not the server) says when nothing answers at the address.
_NO_SERVER = "failed to connect to all addresses"


def from_rpc_error(
    e: grpc.RpcError, server: str, invalid: type[InvalidArgument] = InvalidArgument
) -> StirlError:
    """The exception for a failed call. `invalid` is what INVALID_ARGUMENT means for
    this call (InvalidSpec for a submit, InvalidDataset for an import)."""
    code = e.code()
    message = (e.details() or "").strip() or f"server error: {code.name}"
    if code == grpc.StatusCode.UNAVAILABLE and _NO_SERVER in message:
        # The Rust CLI's wording, so that both clients point at the same fix.
        message = (
            f"cannot reach the stirl server at {server}: {message} (start one with `stirl server`)"
        )
    family = _FAMILIES.get(code, ServerError)
    if family is InvalidArgument:
        family = invalid
    return family(message, code)
