"""The client against a real server and a real worker: submit, get, list, cancel and watch
round trips; metrics, artifacts and downloads; dataset import and listing; and each
refusal (a bad spec, an unknown job, a wrong token, a bad dataset) as its own exception
carrying the server's message."""

from __future__ import annotations

import numpy as np
import pytest

import stirl
from conftest import EXAMPLES, finish

PENDULUM = EXAMPLES / "sac" / "inverted_pendulum.toml"


def test_a_job_runs_to_the_end_through_the_client(client, rl_job, server, tmp_path, capsys):
    job, events = rl_job
    # watch: the current state first, progress on the way, the final record last.
    assert [e.job.id for e in events] == [job.id] * len(events) and len(events) >= 2
    steps = [e.job.progress.env_steps for e in events]
    assert steps == sorted(steps) and steps[-1] == 3000, steps
    assert events[-1].job.state == "succeeded" and not any(e.job.done for e in events[:-1])
    watched = [m for e in events for m in e.metrics]
    assert any(m.tag == "eval/return" for m in watched), {m.tag for m in watched}

    got = client.get(job.id)
    assert (got.id, got.state, got.done, got.name) == (
        job.id,
        "succeeded",
        True,
        "sac-inverted-pendulum",
    )
    assert got.best_eval_return is not None and got.spec.env == "InvertedPendulum-v5"
    assert job.id in [j.id for j in client.list()]
    # A finished job's watch is its one final record; with progress=True, a tqdm bar.
    again = list(client.watch(job.id, progress=True))
    assert [e.job.state for e in again] == ["succeeded"]
    assert job.id in capsys.readouterr().err

    rows = client.metrics(job)
    evals = [r for r in rows if r["tag"] == "eval/return"]
    assert len(evals) == 1 and evals[0]["value"] == pytest.approx(got.best_eval_return)
    frame = client.metrics(job, frame=True)
    assert list(frame.columns) == ["step", "tag", "value", "wall_time"] and len(frame) == len(rows)

    names = {a.name: a for a in client.artifacts(job)}
    best = client.read(job, "checkpoints/best.txt").decode().strip()
    assert {
        "metrics.jsonl",
        "checkpoints/best.txt",
        f"checkpoints/{best}/policy.safetensors",
    } <= set(names)
    path = client.download(job, f"checkpoints/{best}/policy.safetensors", tmp_path)
    on_server = server.data_dir / "runs" / job.id / "checkpoints" / best / "policy.safetensors"
    assert path == tmp_path / "policy.safetensors" and path.read_bytes() == on_server.read_bytes()
    assert names[f"checkpoints/{best}/policy.safetensors"].size_bytes == len(path.read_bytes())


def test_a_toml_spec_is_submitted_and_cancelled(client, worker):
    job = client.submit(PENDULUM)  # 30 000 steps: it is cancelled long before
    assert job.state in ("queued", "running") and job.spec.total_env_steps == 30000
    cancelled = client.cancel(job)
    assert (cancelled.id, cancelled.state) == (job.id, "cancelled")
    assert finish(client, job).state == "cancelled"
    with pytest.raises(stirl.FailedPrecondition) as e:
        client.cancel(job.id)
    assert str(e.value) == f"job `{job.id}` is already cancelled"


@pytest.mark.parametrize(
    "spec, message",
    [
        (
            {"kind": "rl", "env": "InvertedPendulum-v5", "sac": {"lr": -0.001}},
            "invalid job spec: sac.lr: must be a positive number, got -0.001",
        ),
        ({"kind": "dqn", "env": "InvertedPendulum-v5"}, "invalid job spec: kind: "),
        (
            {"kind": "irl", "env": "stirl/PointMaze-v0", "dataset": "d-missing"},
            "invalid job spec: dataset: no dataset `d-missing`",
        ),
    ],
)
def test_a_bad_spec_raises_invalid_spec_with_the_server_s_message(client, spec, message):
    before = len(client.list())
    with pytest.raises(stirl.InvalidSpec) as e:
        client.submit(spec)
    assert str(e.value).startswith(message), str(e.value)
    assert e.value.code is not None and e.value.code.name == "INVALID_ARGUMENT"
    assert len(client.list()) == before, "a refused spec left a job behind"


def test_a_bad_toml_value_is_the_server_s_refusal_too(client, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(PENDULUM.read_text().replace("lr = 0.001", "lr = -0.001"))
    with pytest.raises(stirl.InvalidSpec, match=r"^invalid job spec: sac.lr: must be a positive"):
        client.submit(bad)


def test_an_unknown_job_is_not_found_on_every_call(client):
    message = "no job with id `j-missing`"
    for call in (client.get, client.cancel, client.artifacts, lambda j: list(client.watch(j))):
        with pytest.raises(stirl.NotFound) as e:
            call("j-missing")
        assert str(e.value) == message
    with pytest.raises(stirl.NotFound, match="j-missing"):
        client.metrics("j-missing")


def test_a_wrong_token_is_refused_with_the_server_s_message(server):
    service = "stirl.v1.JobService"
    with server.client(token="not-the-token-0123456789") as wrong:
        with pytest.raises(stirl.Unauthenticated) as e:
            wrong.list()
        assert str(e.value) == f"{service}: wrong token"
        with pytest.raises(stirl.Unauthenticated):
            list(wrong.watch("j-any"))
    with server.client(token=None) as anonymous, pytest.raises(stirl.Unauthenticated) as e:
        anonymous.list()
    assert str(e.value).startswith(f"{service}: missing token")
    with (
        server.client(token=server.worker_token) as worker,
        pytest.raises(stirl.PermissionDenied) as e,
    ):
        worker.submit({"kind": "rl", "env": "InvertedPendulum-v5"})
    assert (
        str(e.value) == f"{service}: a worker token cannot call this service; use the client token"
    )
    assert isinstance(e.value, stirl.AuthError)


def test_datasets_are_imported_and_listed(client, dataset, tmp_path):
    listed = {d.id: d for d in client.datasets.list()}
    assert listed[dataset].env == "stirl/PointMaze-v0"
    assert (listed[dataset].episodes, listed[dataset].horizon, listed[dataset].obs_dim) == (
        1,
        100,
        4,
    )
    wide = tmp_path / "wide.npy"
    np.save(wide, np.zeros((1, 10, 3), np.float32))
    with pytest.raises(stirl.InvalidDataset) as e:
        client.datasets.import_(wide, env="stirl/PointMaze-v0")
    assert (
        str(e.value).startswith("invalid dataset: ") and "3" in str(e.value) and "4" in str(e.value)
    )
    assert len(client.datasets.list()) == len(listed), "a refused import stored something"
