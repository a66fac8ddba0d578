"""The task thread: runs DESCRIBE, EVAL, TRAJECTORIES and COLLECT work in priority order.

Order of work: describes first, then the oldest queued eval or trajectories task once its
policy is available (FIFO among the two kinds), then one collect batch per credit. So evals
and trajectories run between collect batches, never inside one.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable

from stirl_worker.encoding import EncodingError, encode_batch
from stirl_worker.envs import EnvError, EnvPool
from stirl_worker.policy import Policy, PolicyError, PolicyStore
from stirl_worker.proto.stirl.v1 import worker_pb2
from stirl_worker.tasks import (
    Cancelled,
    CollectTask,
    check_trajectories,
    describe,
    run_eval,
    run_trajectories,
)

log = logging.getLogger(__name__)

Send = Callable[[worker_pb2.WorkerMessage], None]
KIND = worker_pb2.TaskKind
# Failures that are the task's, not the worker's: reported as TaskFailed on one log line.
EXPECTED_ERRORS = (EnvError, PolicyError, EncodingError, LookupError, ValueError)


class Executor:
    def __init__(
        self,
        send: Send,
        pool: EnvPool,
        policies: PolicyStore,
        *,
        max_envs: int,
        max_message_bytes: int,
        trajectory_max_bytes: int | None = None,
        eval_policy_wait_s: float = 5.0,
    ) -> None:
        self._send = send
        self._pool = pool
        self._policies = policies
        self._max_envs = max(1, max_envs)
        self._max_bytes = max_message_bytes  # per TransitionBatch
        self._traj_max_bytes = trajectory_max_bytes or max_message_bytes  # per Trajectory
        self._eval_wait = eval_policy_wait_s
        self._cond = threading.Condition()
        self._describes: deque[worker_pb2.Assign] = deque()
        # EVAL and TRAJECTORIES tasks in arrival order, with their policy wait deadline and
        # their exact policy when it was held on arrival (newer pushes may evict it later).
        self._queued: deque[tuple[worker_pb2.Assign, float, Policy | None]] = deque()
        self._pending_collect: worker_pb2.Assign | None = None
        self._collect: CollectTask | None = None
        self._current_collect: int | None = None  # task id of the current COLLECT
        self._credits = 0
        self._closed = False
        self._thread = threading.Thread(target=self._loop, name="stirl-tasks", daemon=True)

    # --- called from the stream thread -------------------------------------------------

    def start(self) -> None:
        self._thread.start()

    def close(self, timeout: float = 5.0) -> bool:
        """Stops the thread (dropping all tasks); False if it did not end in time."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout)
        return not self._thread.is_alive()

    def assign(self, a: worker_pb2.Assign) -> None:
        with self._cond:
            if a.kind == KIND.TASK_KIND_DESCRIBE:
                self._describes.append(a)
            elif a.kind in (KIND.TASK_KIND_EVAL, KIND.TASK_KIND_TRAJECTORIES):
                if a.kind == KIND.TASK_KIND_TRAJECTORIES:
                    try:
                        check_trajectories(a)
                    except ValueError as e:
                        self._fail(a.task_id, str(e))
                        return
                held = self._policies.exact(a.job_id, a.policy_version)
                self._queued.append((a, time.monotonic() + self._eval_wait, held))
            elif a.kind == KIND.TASK_KIND_COLLECT:
                if self._current_collect is not None:
                    log.info("collect task %d replaced by %d", self._current_collect, a.task_id)
                self._pending_collect = a
                self._current_collect = a.task_id
                self._collect = None
                self._credits = 0
            else:
                self._fail(a.task_id, f"unknown task kind {a.kind}")
                return
            self._cond.notify_all()

    def add_credits(self, c: worker_pb2.Credits) -> None:
        with self._cond:
            if c.task_id != self._current_collect:
                log.debug("ignoring %d credits for task %d (not current)", c.batches, c.task_id)
                return
            self._credits += c.batches
            self._cond.notify_all()

    def wake(self) -> None:
        """A policy arrived: a waiting eval or trajectories task may be able to run now."""
        with self._cond:
            self._cond.notify_all()

    # --- the task thread ---------------------------------------------------------------

    def _fail(self, task_id: int, error: str) -> None:
        log.warning("task %d failed: %s", task_id, error)
        self._send(
            worker_pb2.WorkerMessage(
                task_failed=worker_pb2.TaskFailed(task_id=task_id, error=error)
            )
        )

    def _next(self):
        """Picks the next piece of work under the lock; returns (work, wait_timeout)."""
        if self._describes:
            return ("describe", self._describes.popleft()), None
        if self._pending_collect is not None:
            a, self._pending_collect = self._pending_collect, None
            return ("setup", a), None
        wait = 1.0
        if self._queued:
            a, deadline, policy = self._queued[0]
            trajectories = a.kind == KIND.TASK_KIND_TRAJECTORIES
            if trajectories and a.policy_version == 0:
                policy = Policy(a.job_id, 0, None)  # a random-policy dataset
            elif policy is None:
                policy = self._policies.at_least(a.job_id, a.policy_version)
            if policy is not None or time.monotonic() >= deadline:
                self._queued.popleft()
                return ("trajectories" if trajectories else "eval", a, policy), None
            wait = min(wait, max(0.0, deadline - time.monotonic()))
        task = self._collect
        if task is not None and self._credits > 0 and task.task_id == self._current_collect:
            self._credits -= 1
            return ("collect", task), None
        return None, wait

    def _loop(self) -> None:
        while True:
            with self._cond:
                while True:
                    if self._closed:
                        return
                    work, wait = self._next()
                    if work is not None:
                        break
                    self._cond.wait(wait)
            kind, task_id = work[0], work[1].task_id
            try:
                getattr(self, f"_do_{kind}")(*work[1:])
            except Cancelled:
                log.debug("%s task %d interrupted", kind, task_id)
            except Exception as e:
                if not isinstance(e, EXPECTED_ERRORS):  # a bug: keep the traceback
                    log.exception("%s task %d raised", kind, task_id)
                if kind in ("setup", "collect"):
                    self._drop_collect(task_id)
                self._fail(task_id, f"{type(e).__name__}: {e}")

    def _drop_collect(self, task_id: int) -> None:
        with self._cond:
            if self._current_collect == task_id:
                self._current_collect, self._collect, self._credits = None, None, 0

    def _do_describe(self, a: worker_pb2.Assign) -> None:
        desc = describe(a, self._pool.make)
        log.info("described %s: obs_dim=%d act_dim=%d", a.env_id, desc.obs_dim, desc.act_dim)
        self._send(worker_pb2.WorkerMessage(env_description=desc))

    def _do_setup(self, a: worker_pb2.Assign) -> None:
        task = CollectTask(a, self._pool, self._max_envs)
        with self._cond:
            if self._current_collect == a.task_id and self._pending_collect is None:
                self._collect = task
                self._cond.notify_all()
        log.info(
            "collect task %d: job %s, %s x%d, %d steps per batch",
            a.task_id,
            a.job_id,
            a.env_id,
            task.num_envs,
            a.batch_steps,
        )

    def _do_collect(self, task: CollectTask) -> None:
        a = task.assign
        policy = self._policies.latest(a.job_id)
        task.check_policy(policy)

        def should_stop() -> bool:
            return self._closed or self._current_collect != a.task_id

        raw = task.collect(policy, should_stop)
        msgs = encode_batch(
            raw,
            task_id=a.task_id,
            job_id=a.job_id,
            policy_version=policy.version,
            first_seq=task.next_seq,
            max_bytes=self._max_bytes,
        )
        with self._cond:
            if should_stop():
                raise Cancelled()
            task.next_seq += len(msgs)
        for m in msgs:
            self._send(worker_pb2.WorkerMessage(batch=m))
        log.debug(
            "task %d: sent %d transitions in %d message(s), policy v%d, %d episodes",
            a.task_id,
            raw.n,
            len(msgs),
            policy.version,
            len(raw.episodes),
        )

    def _require(self, a: worker_pb2.Assign, policy: Policy | None) -> Policy:
        if policy is None:
            latest = self._policies.latest(a.job_id)
            raise LookupError(
                f"policy version {a.policy_version} of job {a.job_id} did not arrive within "
                f"{self._eval_wait:g} s (latest held: {latest.version})"
            )
        return policy

    def _do_eval(self, a: worker_pb2.Assign, policy) -> None:
        policy = self._require(a, policy)
        result = run_eval(a, policy, lambda: self._closed, self._max_envs, self._pool.make)
        mean = sum(result.returns) / len(result.returns) if result.returns else float("nan")
        log.info(
            "eval task %d: job %s policy v%d, %d episodes, mean return %.2f",
            a.task_id,
            a.job_id,
            policy.version,
            len(result.returns),
            mean,
        )
        self._send(worker_pb2.WorkerMessage(eval_result=result))

    def _do_trajectories(self, a: worker_pb2.Assign, policy) -> None:
        policy = self._require(a, policy)
        returns = []
        for msg in run_trajectories(
            a, policy, lambda: self._closed, self._traj_max_bytes, self._pool.make
        ):
            self._send(worker_pb2.WorkerMessage(trajectory=msg))
            returns.append(msg.episode_return)
        mean = sum(returns) / len(returns) if returns else float("nan")
        log.info(
            "trajectories task %d: job %s policy v%d (%s), %d episodes of %d steps, "
            "mean return %.2f",
            a.task_id,
            a.job_id,
            policy.version,
            "deterministic" if a.deterministic else "stochastic",
            len(returns),
            a.horizon,
            mean,
        )
