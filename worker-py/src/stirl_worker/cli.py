"""`stirl-worker` command line: flags, logging, signals."""

from __future__ import annotations

import argparse
import logging
import os
import signal
import socket
import sys
import threading
from pathlib import Path

from stirl_worker import __version__


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="stirl-worker",
        description="stirl rollout worker: steps Gymnasium MuJoCo envs for the stirl server.",
    )
    p.add_argument(
        "--server",
        default=os.environ.get("STIRL_SERVER"),
        help="server address HOST:PORT (default: $STIRL_SERVER)",
    )
    p.add_argument(
        "--worker-id",
        default=f"{socket.gethostname()}-{os.getpid()}",
        help="stable worker id (default: HOSTNAME-PID)",
    )
    p.add_argument("--max-envs", type=int, default=8, help="most envs stepped at once (default: 8)")
    p.add_argument(
        "--log-level",
        default="info",
        choices=["debug", "info", "warning", "error"],
        help="log level (default: info)",
    )
    p.add_argument(
        "--exit-after-disconnect",
        type=float,
        default=None,
        metavar="SECONDS",
        help="exit with code 1 once the server has been gone this long (default: retry forever)",
    )
    token = p.add_mutually_exclusive_group()
    token.add_argument(
        "--token",
        # Unset and empty both mean no token.
        default=os.environ.get("STIRL_WORKER_TOKEN") or None,
        help="bearer token sent to the server (default: $STIRL_WORKER_TOKEN; prefer the "
        "variable or --token-file, as other users can read argv with ps)",
    )
    token.add_argument(
        "--token-file",
        metavar="PATH",
        default=os.environ.get("STIRL_WORKER_TOKEN_FILE") or None,
        help="read the token from PATH, trailing whitespace stripped (e.g. a mounted secret; "
        "default: $STIRL_WORKER_TOKEN_FILE, as the server reads it)",
    )
    p.add_argument(
        "--tls-ca",
        metavar="PATH",
        default=os.environ.get("STIRL_TLS_CA") or None,
        help="connect with TLS, trusting the PEM CA certificate(s) in PATH "
        "(default: $STIRL_TLS_CA; without it: plaintext)",
    )
    p.add_argument(
        "--tls-server-name",
        metavar="NAME",
        default=os.environ.get("STIRL_TLS_SERVER_NAME") or None,
        help="name to verify in the server certificate when it differs from the --server "
        "host (default: $STIRL_TLS_SERVER_NAME)",
    )
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    args = p.parse_args(argv)
    if not args.server:
        p.error("--server HOST:PORT (or STIRL_SERVER) is required")
    if args.max_envs < 1:
        p.error("--max-envs must be at least 1")
    if args.token_file:
        args.token = read_file(p, "--token-file", args.token_file).decode(errors="replace").rstrip()
        if not args.token:
            p.error(f"--token-file {args.token_file} is empty")
    # As the server requires; gRPC itself fails every call with a bad header value, which
    # would look like a network error.
    if args.token is not None and not all("!" <= c <= "~" for c in args.token):
        p.error("the worker token must be printable ASCII without spaces")  # not echoed
    if args.token == "":
        p.error("--token is empty")
    args.tls_ca_pem = None
    if args.tls_ca:
        args.tls_ca_pem = read_file(p, "--tls-ca", args.tls_ca)
        if b"CERTIFICATE-----" not in args.tls_ca_pem:  # also "BEGIN TRUSTED CERTIFICATE"
            p.error(f"--tls-ca {args.tls_ca}: no PEM certificate in it")
    elif args.tls_server_name:
        p.error("--tls-server-name needs --tls-ca")
    return args


def read_file(p: argparse.ArgumentParser, flag: str, path: str) -> bytes:
    """The file's bytes, or a usage error naming the flag and the path."""
    try:
        return Path(path).read_bytes()
    except OSError as e:
        p.error(f"{flag} {path}: cannot read it: {e.strerror or e}")


def setup_logging(level: str, worker_id: str) -> None:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(
        logging.Formatter(f"%(asctime)s %(levelname)s [{worker_id}] %(name)s: %(message)s")
    )
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level.upper())


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    setup_logging(args.log_level, args.worker_id)
    from stirl_worker.worker import Worker, WorkerConfig  # after logging: imports gymnasium

    worker = Worker(
        WorkerConfig(
            server=args.server,
            worker_id=args.worker_id,
            max_envs=args.max_envs,
            exit_after_disconnect_s=args.exit_after_disconnect,
            token=args.token,
            tls_ca=args.tls_ca_pem,
            tls_server_name=args.tls_server_name,
        )
    )
    result: list[int] = []
    thread = threading.Thread(
        target=lambda: result.append(worker.run()), name="stirl-worker", daemon=True
    )

    def on_signal(signum, _frame) -> None:
        logging.getLogger(__name__).info("received %s, exiting", signal.Signals(signum).name)
        worker.request_shutdown()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    thread.start()
    while thread.is_alive() and not worker.shutdown.is_set():
        thread.join(0.2)
    if thread.is_alive():
        thread.join(1.0)  # shutdown requested: give the session a moment to close
    code = result[0] if result else 0
    logging.shutdown()
    if thread.is_alive():
        os._exit(code)  # the worker thread is stuck in an env step; don't wait for it
    return code


if __name__ == "__main__":
    sys.exit(main())
