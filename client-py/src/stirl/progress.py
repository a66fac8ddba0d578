"""The progress bar of `Client.watch(job, progress=True)`: env steps against the budget,
with the line the CLI shows beside its bar (client/src/progress.rs). tqdm is optional;
without it, watching works the same and says once why there is no bar."""

from __future__ import annotations

import warnings

from stirl.jobs import Job


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def describe(job: Job) -> str:
    p = job.progress
    ret = p.episodic_return if p.HasField("episodic_return") else None
    ev = p.eval_return if p.HasField("eval_return") else None
    return f"{job.state} | return {_fmt(ret)} | eval {_fmt(ev)} | {p.workers} workers"


class Bar:
    """A tqdm bar over one job's env steps, or nothing when tqdm is not installed."""

    def __init__(self, job_id: str):
        try:
            from tqdm.auto import tqdm
        except ImportError:
            warnings.warn(
                "progress=True needs tqdm: pip install 'stirl-client[progress]'",
                stacklevel=3,
            )
            self._bar = None
        else:
            self._bar = tqdm(desc=job_id, unit="step", total=0)

    def update(self, job: Job) -> None:
        if self._bar is None:
            return
        p = job.progress
        self._bar.total = p.total_env_steps
        self._bar.n = p.env_steps
        self._bar.set_postfix_str(describe(job), refresh=False)
        self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
