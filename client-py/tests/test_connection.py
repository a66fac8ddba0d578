"""How the client finds the server: arguments, then the CLI's environment variables;
the token rule; and how gRPC failures become the error classes."""

from __future__ import annotations

import grpc
import pytest

import stirl
from stirl.connection import Connection
from stirl.errors import from_rpc_error

TOKEN = "0123456789abcdef0123"


@pytest.fixture(autouse=True)
def clean_environment(monkeypatch):
    for name in ("STIRL_SERVER", "STIRL_CLIENT_TOKEN", "STIRL_TLS_CA", "STIRL_TLS_SERVER_NAME"):
        monkeypatch.delenv(name, raising=False)


def test_arguments_win_over_the_environment_which_wins_over_the_default(monkeypatch):
    assert Connection.resolve().server == "127.0.0.1:50051"
    monkeypatch.setenv("STIRL_SERVER", "10.1.2.3:7000")
    monkeypatch.setenv("STIRL_CLIENT_TOKEN", TOKEN)
    conn = Connection.resolve()
    assert (conn.server, conn.token) == ("10.1.2.3:7000", TOKEN)
    assert conn.metadata() == (("authorization", f"Bearer {TOKEN}"),)
    assert Connection.resolve(server="h:1").server == "h:1"
    assert TOKEN not in repr(conn), "the token must never be printed"
    monkeypatch.setenv("STIRL_CLIENT_TOKEN", "")
    assert Connection.resolve().metadata() == (), "an empty variable means no token"


def test_urls_lose_their_scheme_and_tls_follows_the_ca(tmp_path):
    assert Connection.resolve(server="http://127.0.0.1:9/").target == "127.0.0.1:9"
    ca = tmp_path / "ca.pem"
    ca.write_text("not a certificate")
    with pytest.raises(ValueError, match="no PEM certificate"):
        Connection.resolve(tls_ca=ca).channel()
    with pytest.raises(ValueError, match="tls_server_name needs tls_ca"):
        Connection.resolve(tls_server_name="stirl.internal")


@pytest.mark.parametrize(
    "token, problem",
    [("short", "at least 16 characters"), ("has a space in it here", "printable ASCII")],
)
def test_tokens_follow_the_server_s_rule(token, problem):
    with pytest.raises(ValueError, match=problem):
        stirl.Client(token=token)


class FakeRpcError(grpc.RpcError):
    def __init__(self, code, details):
        self._code, self._details = code, details

    def code(self):
        return self._code

    def details(self):
        return self._details


@pytest.mark.parametrize(
    "code, family",
    [
        (grpc.StatusCode.INVALID_ARGUMENT, stirl.InvalidArgument),
        (grpc.StatusCode.NOT_FOUND, stirl.NotFound),
        (grpc.StatusCode.FAILED_PRECONDITION, stirl.FailedPrecondition),
        (grpc.StatusCode.UNAUTHENTICATED, stirl.Unauthenticated),
        (grpc.StatusCode.PERMISSION_DENIED, stirl.PermissionDenied),
        (grpc.StatusCode.UNAVAILABLE, stirl.Unavailable),
        (grpc.StatusCode.INTERNAL, stirl.ServerError),
    ],
)
def test_each_status_family_has_its_class_and_keeps_the_message(code, family):
    e = from_rpc_error(FakeRpcError(code, "the server's words"), "h:1")
    assert type(e) is family and isinstance(e, stirl.StirlError)
    assert (str(e), e.code) == ("the server's words", code)


def test_invalid_argument_takes_the_call_s_meaning_and_no_server_says_where():
    e = from_rpc_error(
        FakeRpcError(grpc.StatusCode.INVALID_ARGUMENT, "x"), "h:1", stirl.InvalidSpec
    )
    assert isinstance(e, stirl.InvalidSpec)
    down = FakeRpcError(
        grpc.StatusCode.UNAVAILABLE, "failed to connect to all addresses; last error"
    )
    assert str(from_rpc_error(down, "h:1")).startswith(
        "cannot reach the stirl server at h:1: failed"
    )


def test_a_server_that_is_not_there_is_unavailable():
    with (
        stirl.Client(server="127.0.0.1:1", timeout=10) as client,
        pytest.raises(stirl.Unavailable) as e,
    ):
        client.list()
    assert "cannot reach the stirl server at 127.0.0.1:1" in str(e.value)
