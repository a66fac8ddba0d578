"""Where the server is and how to reach it, read the way the `stirl` CLI reads it
(client/src/lib.rs): the same environment variables, the same bearer token, TLS when a
CA is given, and the same 16 MiB message limit as the server."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import grpc

DEFAULT_SERVER = "127.0.0.1:50051"
# The server's MAX_MESSAGE_BYTES (server/src/server.rs): a dataset import of up to
# 15 MiB fits in one message, and so does any reply.
MAX_MESSAGE_BYTES = 16 << 20
# The server refuses shorter tokens (server/src/api/auth.rs, MIN_TOKEN_CHARS); the CLI
# refuses them before connecting, and so does this client.
MIN_TOKEN_CHARS = 16


@dataclass(frozen=True)
class Connection:
    server: str
    token: str | None = field(default=None, repr=False)  # never printed
    tls_ca: Path | None = None
    tls_server_name: str | None = None

    @classmethod
    def resolve(
        cls,
        server: str | None = None,
        token: str | None = None,
        tls_ca: str | os.PathLike | None = None,
        tls_server_name: str | None = None,
    ) -> Connection:
        """Arguments first, then STIRL_SERVER, STIRL_CLIENT_TOKEN, STIRL_TLS_CA and
        STIRL_TLS_SERVER_NAME. An empty variable counts as unset."""
        server = server or os.environ.get("STIRL_SERVER") or DEFAULT_SERVER
        token = token or os.environ.get("STIRL_CLIENT_TOKEN") or None
        ca = tls_ca or os.environ.get("STIRL_TLS_CA") or None
        name = tls_server_name or os.environ.get("STIRL_TLS_SERVER_NAME") or None
        if token is not None:
            check_token(token)
        if name is not None and ca is None:
            raise ValueError("tls_server_name needs tls_ca (STIRL_TLS_CA)")
        return cls(server, token, Path(ca) if ca is not None else None, name)

    @property
    def target(self) -> str:
        """The address as grpc wants it: `host:port`, the URL scheme dropped."""
        return self.server.split("://", 1)[-1].rstrip("/")

    def metadata(self) -> tuple[tuple[str, str], ...]:
        """`authorization: Bearer <token>` on every call, or nothing without a token."""
        return (("authorization", f"Bearer {self.token}"),) if self.token else ()

    def channel(self) -> grpc.Channel:
        options = [
            ("grpc.max_send_message_length", MAX_MESSAGE_BYTES),
            ("grpc.max_receive_message_length", MAX_MESSAGE_BYTES),
        ]
        if self.tls_ca is None and not self.server.startswith("https://"):
            return grpc.insecure_channel(self.target, options=options)
        if self.tls_server_name is not None:
            options.append(("grpc.ssl_target_name_override", self.tls_server_name))
        # An https:// address without a CA file trusts the system's roots.
        roots = _read_ca(self.tls_ca) if self.tls_ca is not None else None
        credentials = grpc.ssl_channel_credentials(root_certificates=roots)
        return grpc.secure_channel(self.target, credentials, options=options)


def check_token(token: str) -> None:
    """The server's rule for tokens: it travels in an HTTP/2 header."""
    if len(token) < MIN_TOKEN_CHARS:
        raise ValueError(f"the client token must be at least {MIN_TOKEN_CHARS} characters")
    if not all(33 <= ord(c) <= 126 for c in token):
        raise ValueError("the client token must be printable ASCII without spaces")


def _read_ca(path: Path) -> bytes:
    try:
        pem = path.read_bytes()
    except OSError as e:
        raise ValueError(f"tls_ca {path}: {e.strerror or e}") from e
    if b"-----BEGIN CERTIFICATE-----" not in pem:
        raise ValueError(f"tls_ca {path}: no PEM certificate in the file")
    return pem
