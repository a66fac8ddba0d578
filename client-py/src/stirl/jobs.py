"""Jobs and watch events as the client hands them out: the `stirl.v1` messages, with the
state as the CLI's word ("running") instead of an enum number, and unset optional
numbers as None instead of 0."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

from stirl.v1 import jobs_pb2

# The CLI's names (server/src/jobs/state.rs, JobState::as_str).
STATES = {
    jobs_pb2.JOB_STATE_QUEUED: "queued",
    jobs_pb2.JOB_STATE_RUNNING: "running",
    jobs_pb2.JOB_STATE_SUCCEEDED: "succeeded",
    jobs_pb2.JOB_STATE_FAILED: "failed",
    jobs_pb2.JOB_STATE_CANCELLED: "cancelled",
}
FINAL = frozenset({"succeeded", "failed", "cancelled"})


class Job:
    """One job. `id`, `name`, `state`, `reason`, `best_eval_return` and `done` are read
    here; every other field of the `stirl.v1.Job` message (`progress`, `spec`,
    `created_unix_ms`, ...) is read through from `proto`."""

    def __init__(self, proto: jobs_pb2.Job):
        self.proto = proto

    @property
    def state(self) -> str:
        return STATES.get(self.proto.state, "unknown")

    @property
    def done(self) -> bool:
        """Whether the job has ended (succeeded, failed or cancelled)."""
        return self.state in FINAL

    @property
    def best_eval_return(self) -> float | None:
        return self.proto.best_eval_return if self.proto.HasField("best_eval_return") else None

    def __getattr__(self, name: str) -> Any:
        # Only reached for names not defined above: id, name, reason, progress, spec, ...
        # `proto` itself is missing only while copy or pickle rebuild the object, before
        # __init__ ran; looking it up on itself would recurse.
        if name == "proto":
            raise AttributeError(name)
        return getattr(self.proto, name)

    def __repr__(self) -> str:
        p = self.proto.progress
        steps = f"{p.env_steps}/{p.total_env_steps} steps"
        return f"Job({self.id!r}, {self.name!r}, {self.state}, {steps})"


class Metric(NamedTuple):
    """One logged point, as in the run's metrics.jsonl: e.g. ("eval/return", 5000, -31.2)."""

    tag: str
    step: int
    value: float


@dataclass(frozen=True)
class Event:
    """One message of `watch`: the job as it is now, and the metrics logged since the
    previous event."""

    job: Job
    metrics: list[Metric]

    @classmethod
    def from_proto(cls, event: jobs_pb2.JobEvent) -> Event:
        points = [Metric(m.tag, m.step, m.value) for m in event.metrics]
        return cls(Job(event.job), points)
