"""One WorkerService.Session stream: hello/welcome, heartbeats, and message dispatch."""

from __future__ import annotations

import enum
import logging
import queue
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field

import grpc

from stirl_worker import PROTOCOL_VERSION
from stirl_worker.encoding import CHANNEL_MAX_MESSAGE_BYTES, message_limit, trajectory_limit
from stirl_worker.envs import EnvPool
from stirl_worker.executor import Executor
from stirl_worker.policy import PolicyError, PolicyStore
from stirl_worker.proto.stirl.v1 import worker_pb2, worker_pb2_grpc

log = logging.getLogger(__name__)

CHANNEL_OPTIONS = [
    ("grpc.max_send_message_length", CHANNEL_MAX_MESSAGE_BYTES),
    ("grpc.max_receive_message_length", CHANNEL_MAX_MESSAGE_BYTES),
]
DEFAULT_HEARTBEAT_MS = 1000
# A bad, missing or revoked token won't fix itself: these end the worker, not the session.
AUTH_CODES = (grpc.StatusCode.UNAUTHENTICATED, grpc.StatusCode.PERMISSION_DENIED)


class Outcome(enum.Enum):
    STOPPED = "stopped"  # the server sent Stop
    DISCONNECTED = "disconnected"  # unreachable, stream broke, or no Welcome
    SHUTDOWN = "shutdown"  # this process was asked to exit
    UNAUTHORIZED = "unauthorized"  # the server refused the token (see AUTH_CODES)


@dataclass(frozen=True)
class Endpoint:
    """Where and how to connect: the one place that builds the channel and the call metadata."""

    target: str
    token: str | None = field(default=None, repr=False)  # a secret: kept out of repr and logs
    tls_ca: bytes | None = field(default=None, repr=False)  # PEM root certificates; None: plaintext
    tls_server_name: str | None = None  # the name to verify in the server's certificate

    def channel(self) -> grpc.Channel:
        if self.tls_ca is None:
            return grpc.insecure_channel(self.target, options=CHANNEL_OPTIONS)
        options = list(CHANNEL_OPTIONS)
        if self.tls_server_name:
            # For certificates that name another host than the one in the address.
            options.append(("grpc.ssl_target_name_override", self.tls_server_name))
        credentials = grpc.ssl_channel_credentials(root_certificates=self.tls_ca)
        return grpc.secure_channel(self.target, credentials, options=options)

    def metadata(self) -> tuple[tuple[str, str], ...] | None:
        """For every call; the service has one RPC, so passing it per call covers them all."""
        return (("authorization", f"Bearer {self.token}"),) if self.token else None


@dataclass(frozen=True)
class Identity:
    worker_id: str
    incarnation: str
    env_ids: tuple[str, ...]
    max_envs: int

    def hello(self) -> worker_pb2.WorkerMessage:
        return worker_pb2.WorkerMessage(
            hello=worker_pb2.Hello(
                worker_id=self.worker_id,
                incarnation=self.incarnation,
                env_ids=list(self.env_ids),
                protocol_version=PROTOCOL_VERSION,
                max_envs=self.max_envs,
            )
        )


class Session:
    def __init__(
        self,
        endpoint: Endpoint,
        identity: Identity,
        pool: EnvPool,
        policies: PolicyStore,
        shutdown: threading.Event,
        *,
        welcome_timeout_s: float = 10.0,
        eval_policy_wait_s: float = 5.0,
    ) -> None:
        self._endpoint = endpoint
        self._target = endpoint.target  # for log lines
        self._identity = identity
        self._pool = pool
        self._policies = policies
        self._shutdown = shutdown
        self._welcome_timeout = welcome_timeout_s
        self._eval_wait = eval_policy_wait_s
        self._outbox: queue.Queue[worker_pb2.WorkerMessage | None] = queue.Queue()
        self._call = None
        self._lock = threading.Lock()
        self.welcomed = False
        self.executor_stuck = False  # the task thread outlived the session

    def cancel(self) -> None:
        """Breaks the stream from any thread (used on shutdown)."""
        with self._lock:
            call = self._call
        if call is not None:
            call.cancel()

    def send(self, msg: worker_pb2.WorkerMessage) -> None:
        self._outbox.put(msg)

    def _requests(self) -> Iterator[worker_pb2.WorkerMessage]:
        while True:
            msg = self._outbox.get()
            if msg is None:
                return
            yield msg

    def run(self) -> Outcome:
        channel = self._endpoint.channel()
        beat_stop = threading.Event()
        executor: Executor | None = None
        timed_out = threading.Event()
        try:
            self.send(self._identity.hello())
            call = worker_pb2_grpc.WorkerServiceStub(channel).Session(
                self._requests(), metadata=self._endpoint.metadata()
            )
            with self._lock:
                self._call = call
            if self._shutdown.is_set():
                call.cancel()

            def no_welcome() -> None:
                timed_out.set()
                call.cancel()

            timer = threading.Timer(self._welcome_timeout, no_welcome)
            timer.daemon = True
            timer.start()
            try:
                first = next(call, None)
            finally:
                timer.cancel()
            if first is None:
                log.warning("server %s closed the stream before Welcome", self._target)
                return Outcome.DISCONNECTED
            kind = first.WhichOneof("msg")
            if kind == "stop":
                log.info("server sent Stop before Welcome: %s", first.stop.reason)
                return Outcome.STOPPED
            if kind != "welcome":
                detail = first.rejected.reason if kind == "rejected" else kind
                log.error("expected Welcome from %s, got %s", self._target, detail)
                return Outcome.DISCONNECTED
            welcome = first.welcome
            self.welcomed = True
            max_bytes = message_limit(welcome.max_message_bytes)
            beat_ms = welcome.heartbeat_ms or DEFAULT_HEARTBEAT_MS
            log.info(
                "connected to %s (heartbeat %d ms, lease %d ms, batches <= %d bytes)",
                self._target,
                beat_ms,
                welcome.lease_ms,
                max_bytes,
            )
            threading.Thread(
                target=self._heartbeat,
                args=(beat_ms / 1000.0, beat_stop),
                name="stirl-heartbeat",
                daemon=True,
            ).start()
            executor = Executor(
                self.send,
                self._pool,
                self._policies,
                max_envs=self._identity.max_envs,
                max_message_bytes=max_bytes,
                trajectory_max_bytes=trajectory_limit(welcome.max_message_bytes),
                eval_policy_wait_s=self._eval_wait,
            )
            executor.start()
            for msg in call:
                if not self._dispatch(msg, executor):
                    return Outcome.STOPPED
            log.warning("server %s ended the stream", self._target)
            return Outcome.DISCONNECTED
        except grpc.RpcError as e:
            if self._shutdown.is_set():
                return Outcome.SHUTDOWN
            if e.code() in AUTH_CODES:
                log.error(
                    "server rejected the worker token (%s): check STIRL_WORKER_TOKEN",
                    e.code().name,
                )
                return Outcome.UNAUTHORIZED
            if timed_out.is_set():
                log.warning("no Welcome from %s within %g s", self._target, self._welcome_timeout)
            elif self.welcomed:
                log.warning("stream to %s broke: %s %s", self._target, e.code().name, e.details())
            else:
                log.warning("cannot reach %s: %s %s", self._target, e.code().name, e.details())
            return Outcome.DISCONNECTED
        finally:
            beat_stop.set()
            if executor is not None and not executor.close():
                self.executor_stuck = True
            self._outbox.put(None)  # half-close the request stream
            with self._lock:
                if self._call is not None:
                    self._call.cancel()
                self._call = None
            channel.close()

    def _heartbeat(self, interval: float, stop: threading.Event) -> None:
        beat = worker_pb2.WorkerMessage(heartbeat=worker_pb2.Heartbeat())
        while not stop.wait(interval):
            self.send(beat)

    def _dispatch(self, msg: worker_pb2.ServerMessage, executor: Executor) -> bool:
        """Handles one server message; False on Stop."""
        kind = msg.WhichOneof("msg")
        if kind == "assign":
            a = msg.assign
            log.debug(
                "assign %d: %s %s job %s",
                a.task_id,
                worker_pb2.TaskKind.Name(a.kind),
                a.env_id,
                a.job_id,
            )
            executor.assign(a)
        elif kind == "credits":
            executor.add_credits(msg.credits)
        elif kind == "policy":
            p = msg.policy
            try:
                self._policies.update(p.job_id, p.version, p.weights)
                log.debug("job %s: policy v%d (%d bytes)", p.job_id, p.version, len(p.weights))
            except PolicyError as e:
                log.error("job %s: unusable policy v%d: %s", p.job_id, p.version, e)
            executor.wake()
        elif kind == "stop":
            log.info("server sent Stop: %s", msg.stop.reason or "(no reason)")
            return False
        elif kind == "rejected":
            r = msg.rejected
            log.warning("server rejected a message for task %d: %s", r.task_id, r.reason)
        elif kind == "welcome":
            log.warning("ignoring a second Welcome")
        else:
            log.warning("ignoring an empty or unknown server message")
        return True
