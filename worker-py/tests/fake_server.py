"""A tiny in-process WorkerService that plays the server's role in tests."""

from __future__ import annotations

import queue
import threading
import time
from concurrent import futures

import grpc

from stirl_worker.proto.stirl.v1 import worker_pb2, worker_pb2_grpc


class FakeServer(worker_pb2_grpc.WorkerServiceServicer):
    """With `token`, a call without `authorization: Bearer <token>` is answered `reject_code`;
    with `tls` (PEM key, PEM cert chain) the port speaks TLS."""

    def __init__(
        self,
        *,
        token: str | None = None,
        reject_code: grpc.StatusCode = grpc.StatusCode.UNAUTHENTICATED,
        tls: tuple[bytes, bytes] | None = None,
    ) -> None:
        self.inbox: queue.Queue = queue.Queue()  # WorkerMessage, or "closed" at stream end
        self.metadata: list[tuple[tuple[str, str], ...]] = []  # each call's, in order
        self._token = token
        self._reject_code = reject_code
        self._outbox: queue.Queue | None = None
        self._connected = threading.Event()
        self.server = grpc.server(futures.ThreadPoolExecutor(max_workers=4))
        worker_pb2_grpc.add_WorkerServiceServicer_to_server(self, self.server)
        if tls is None:
            self.port = self.server.add_insecure_port("127.0.0.1:0")
        else:
            self.port = self.server.add_secure_port(
                "127.0.0.1:0", grpc.ssl_server_credentials([tls])
            )
        self.server.start()

    @property
    def address(self) -> str:
        return f"127.0.0.1:{self.port}"

    def Session(self, request_iterator, context):  # noqa: N802 (gRPC method name)
        metadata = tuple((m.key, m.value) for m in context.invocation_metadata())
        self.metadata.append(metadata)
        if self._token is not None and ("authorization", f"Bearer {self._token}") not in metadata:
            context.abort(self._reject_code, "bad or missing worker token")
        outbox: queue.Queue = queue.Queue()
        self._outbox = outbox
        self._connected.set()

        def read() -> None:
            try:
                for msg in request_iterator:
                    self.inbox.put(msg)
            except grpc.RpcError:
                pass
            self.inbox.put("closed")

        threading.Thread(target=read, daemon=True).start()
        while context.is_active():
            try:
                msg = outbox.get(timeout=0.1)
            except queue.Empty:
                continue
            if msg is None:
                return
            yield msg

    def send(self, **kwargs) -> None:
        assert self._connected.wait(10), "worker never connected"
        self._outbox.put(worker_pb2.ServerMessage(**kwargs))

    def end_stream(self) -> None:
        self._connected.clear()
        self._outbox.put(None)

    def expect(self, kind: str, timeout: float = 10.0):
        """The next worker message of `kind`, skipping heartbeats; fails on anything else."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            assert left > 0, f"no {kind} within {timeout} s"
            try:
                msg = self.inbox.get(timeout=left)
            except queue.Empty:
                continue
            if msg == "closed":
                if kind == "closed":
                    return msg
                raise AssertionError(f"stream closed while waiting for {kind}")
            got = msg.WhichOneof("msg")
            if got == "heartbeat" and kind != "heartbeat":
                continue
            assert got == kind, f"expected {kind}, got {got}: {msg}"
            return getattr(msg, got)

    def assert_quiet(self, seconds: float) -> None:
        """Only heartbeats arrive for `seconds`."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                msg = self.inbox.get(timeout=left)
            except queue.Empty:
                return
            assert msg != "closed" and msg.WhichOneof("msg") == "heartbeat", msg

    def stop(self) -> None:
        self.server.stop(grace=None)
