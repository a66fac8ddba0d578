"""A WorkerService.Session spoken by hand, for tests that send what a real worker never
would: raw bytes, bad batches, wrong answers, or nothing at all."""

from __future__ import annotations

import queue
import threading
import time
import uuid
from dataclasses import dataclass

import grpc
from stirl_worker.proto.stirl.v1 import worker_pb2

SESSION = "/stirl.v1.WorkerService/Session"
MiB = 1 << 20


@dataclass(frozen=True)
class EnvShape:
    """What the session claims it can make, and answers to DESCRIBE tasks with."""

    env_id: str
    obs_dim: int
    act_dim: int
    act_bound: float
    max_episode_steps: int


POINT_MAZE = EnvShape("stirl/PointMaze-v0", obs_dim=4, act_dim=2, act_bound=1.0, max_episode_steps=100)
INVERTED_PENDULUM = EnvShape("InvertedPendulum-v5", obs_dim=4, act_dim=1, act_bound=3.0, max_episode_steps=1000)


def encode(msg) -> bytes:
    """Messages are serialized; raw bytes go out as they are."""
    return msg if isinstance(msg, bytes) else msg.SerializeToString()


class RawSession:
    """Counts the credits it is granted and answers DESCRIBE tasks for `env` (unless
    `describe` is off); every server message also lands in the inbox for `expect`."""

    def __init__(self, server, worker_id: str, *, env: EnvShape = POINT_MAZE, hello: bool = True, heartbeat: bool = True, describe: bool = True):
        self.worker_id = worker_id
        self.env = env
        self.incarnation = str(uuid.uuid4())
        self.describe = describe
        # Room for the oversized messages some tests send: the server must be the one to refuse them.
        self.channel = server.open_channel(options=[("grpc.max_send_message_length", 64 * MiB), ("grpc.max_receive_message_length", 64 * MiB)])
        self.outbox: queue.Queue = queue.Queue()
        self.inbox: queue.Queue = queue.Queue()
        self.credits = 0  # batches granted
        self.ended = threading.Event()
        self.closed = threading.Event()
        self.status: tuple[grpc.StatusCode, str] | None = None
        self.quiet = threading.Event()
        if hello:
            self.send(worker_pb2.WorkerMessage(hello=worker_pb2.Hello(worker_id=worker_id, incarnation=self.incarnation, env_ids=[env.env_id], protocol_version=1, max_envs=1)))
        call = self.channel.stream_stream(SESSION, request_serializer=encode, response_deserializer=worker_pb2.ServerMessage.FromString)
        self.responses = call(iter(self.outbox.get, None), metadata=[("authorization", f"Bearer {server.worker_token}")])
        threading.Thread(target=self._read, daemon=True).start()
        if heartbeat:
            threading.Thread(target=self._heartbeat, daemon=True).start()

    def send(self, msg) -> None:
        self.outbox.put(msg)

    def go_silent(self) -> None:
        """No more heartbeats; the stream stays open."""
        self.quiet.set()

    def _heartbeat(self) -> None:
        while not self.quiet.wait(0.3):
            self.send(worker_pb2.WorkerMessage(heartbeat=worker_pb2.Heartbeat()))

    def _describe(self, task_id: str) -> worker_pb2.WorkerMessage:
        e = self.env
        return worker_pb2.WorkerMessage(
            env_description=worker_pb2.EnvDescription(
                task_id=task_id, env_id=e.env_id, obs_dim=e.obs_dim, act_dim=e.act_dim, act_low=[-e.act_bound] * e.act_dim, act_high=[e.act_bound] * e.act_dim, max_episode_steps=e.max_episode_steps
            )
        )

    def _read(self) -> None:
        try:
            for m in self.responses:
                kind = m.WhichOneof("msg")
                if kind == "credits":
                    self.credits += m.credits.batches
                if kind == "assign" and m.assign.kind == worker_pb2.TASK_KIND_DESCRIBE and self.describe:
                    self.send(self._describe(m.assign.task_id))
                self.inbox.put(m)
            self.status = (grpc.StatusCode.OK, "")
        except grpc.RpcError as e:
            # close() cancels the stream itself; that end is not the server's answer.
            self.status = None if self.closed.is_set() else (e.code(), e.details() or "")
        finally:
            self.ended.set()

    def expect(self, kind: str, timeout: float = 60, where=lambda m: True):
        """The next server message of `kind` (skipping others) that satisfies `where`."""
        deadline = time.time() + timeout
        skipped = []
        while True:
            try:
                msg = self.inbox.get(timeout=max(0.01, deadline - time.time()))
            except queue.Empty:
                raise AssertionError(f"{self.worker_id}: no {kind} within {timeout} s (skipped {skipped}, stream status {self.status})") from None
            got = msg.WhichOneof("msg")
            if got == kind and where(getattr(msg, kind)):
                return getattr(msg, kind)
            skipped.append(got)

    def collect_assign(self, timeout: float = 60) -> worker_pb2.Assign:
        return self.expect("assign", timeout, lambda a: a.kind == worker_pb2.TASK_KIND_COLLECT)

    def wait_end(self, timeout: float) -> tuple[grpc.StatusCode, str]:
        assert self.ended.wait(timeout), f"{self.worker_id}: the server did not end the session within {timeout} s"
        return self.status

    def close(self) -> None:
        self.closed.set()
        self.quiet.set()
        self.outbox.put(None)
        self.channel.close()
