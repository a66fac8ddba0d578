"""Fault injection with real processes: workers SIGKILLed at random during a SAC job,
a server restart mid-job, workers that send garbage, oversized or wrong-shaped messages
or go silent, and a client that never reads its WatchJob streams. Each time the job must
end exactly on its budget, with every transition counted once, and the server must stay up.

The long runs (`-m slow`) kill workers STIRL_FAULT_KILLS times (default 100; the seed of
the kill schedule is STIRL_FAULT_SEED, default 1234) during one job, and keep 20 WatchJob
streams unread through a job that publishes ~800 events:

    STIRL_FAULT_KILLS=100 .venv/bin/python -m pytest -q tests/test_faults.py -m slow -s
"""

from __future__ import annotations

import os
import random
import re
import socket
import threading
import time
from pathlib import Path

import grpc
import numpy as np
import pytest
from stirl.v1 import jobs_pb2
from stirl_worker.proto.stirl.v1 import worker_pb2

from conftest import FINAL, Server, Worker, cli, connected_workers, get_job, metric_value, read_jsonl, wait_final, wait_for
from http2_frames import (
    ACK,
    DATA,
    END_HEADERS,
    END_STREAM,
    FRAME_HEADER_BYTES,
    GOAWAY,
    H2_PREFACE,
    HEADERS,
    METHOD_POST,
    PING,
    RST_STREAM,
    SCHEME_HTTP,
    SETTINGS,
    WINDOW_UPDATE,
    grpc_message,
    grpc_messages,
    h2_frame,
    hpack_indexed,
    hpack_literal,
    parse_frame_header,
)
from raw_session import POINT_MAZE, MiB, RawSession

# PointMaze is cheap to step; obs (x, y, vx, vy), 2 actions, 100-step episodes.
ENV, OBS_DIM, ACT_DIM, EPISODE_STEPS = POINT_MAZE.env_id, POINT_MAZE.obs_dim, POINT_MAZE.act_dim, POINT_MAZE.max_episode_steps
BATCH_STEPS = 200  # the rollout.batch_steps default: two whole episodes per batch
LEARNING_STARTS = 1000
UTD = 0.25
GRPC_LIMIT = 16 * MiB  # server.rs MAX_MESSAGE_BYTES
BATCH_LIMIT = 4 * MiB  # server.rs MAX_BATCH_BYTES, announced in Welcome.max_message_bytes

KILL_SEED = int(os.environ.get("STIRL_FAULT_SEED", "1234"))
LONG_KILLS = int(os.environ.get("STIRL_FAULT_KILLS", "100"))


def write_spec(tmp_path: Path, budget: int, every: int, name: str = "faults.toml") -> Path:
    assert budget % BATCH_STEPS == 0, "the exact-budget checks need whole batches"
    path = tmp_path / name
    path.write_text(f"""kind = "rl"
name = "faults"
env = "{ENV}"
seed = 7
total_env_steps = {budget}

[sac]
hidden = [32, 32]
batch_size = 64
learning_starts = {LEARNING_STARTS}
update_to_data = {UTD}
noise_correlation = 0.5

[eval]
every_steps = {every}
episodes = 2
""")
    return path


def submit(server: Server, spec: Path) -> str:
    done = cli(server, "submit", str(spec))
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def metric_sum(text: str, name: str) -> float:
    """The sum of every sample of `name`, whatever its labels."""
    total = 0.0
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == 2 and (parts[0] == name or parts[0].startswith(name + "{")):
            total += float(parts[1])
    return total


def vm_rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError(f"no VmRSS for pid {pid}")


def check_run_accounting(server: Server, job_id: str, budget: int, every: int, foreign_steps: int = 0, restarted: bool = False) -> dict:
    """The server's own counters agree with each other and with the budget exactly, and
    metrics.jsonl logged every eval once and every episode once (`foreign_steps`: accepted
    transitions from hand-made batches, which end no episode). Prometheus counters start
    from zero in a new process, so they are checked only for a job that ran in one.
    Returns the figures."""
    job = get_job(server, job_id)
    updates = int(UTD * (budget - LEARNING_STARTS))
    assert job.progress.env_steps == budget, f"GetJob counts {job.progress.env_steps} env steps, the budget is {budget}"
    assert job.progress.updates == updates
    if not restarted:
        text = server.metrics()
        assert metric_value(text, f'stirl_env_steps_total{{job="{job_id}"}}') == budget
        assert metric_value(text, f'stirl_updates_total{{job="{job_id}"}}') == updates

    rows = read_jsonl(server.data_dir / "runs" / job_id / "metrics.jsonl")
    by_tag: dict[str, list[dict]] = {}
    for r in rows:
        by_tag.setdefault(r["tag"], []).append(r)
    for tag, tagged in by_tag.items():
        steps = [r["step"] for r in tagged]
        assert steps == sorted(steps), f"{tag}: env steps go backwards in metrics.jsonl (logged twice?)"
    assert max(r["step"] for r in rows) == budget
    # One eval per `every` boundary below the budget, then the final one at the budget.
    evals = [r["step"] for r in by_tag.get("eval/return", [])]
    assert len(evals) == (budget - 1) // every + 1, f"eval/return logged at {evals}"
    assert evals[-1] == budget
    # Every accepted batch ends exactly two 100-step episodes, each logged once. A batch
    # applied twice would repeat its two returns (continuous values, distinct otherwise).
    returns = [r["value"] for r in by_tag.get("charts/episodic_return", [])]
    assert len(returns) == (budget - foreign_steps) // EPISODE_STEPS, f"{len(returns)} training episodes logged for {budget} env steps"
    assert len(set(returns)) == len(returns), "an episode return was logged twice: a batch was applied twice"
    assert all(r["value"] == EPISODE_STEPS for r in by_tag.get("charts/episodic_length", []))
    return {"env_steps": job.progress.env_steps, "updates": job.progress.updates, "evals": evals, "episodes": len(returns)}


# --- random SIGKILLs of workers --------------------------------------------------------------

SENT = re.compile(r"task \d+: sent (\d+) transitions in (\d+) message\(s\), policy v\d+, (\d+) episodes")
INCARNATION = re.compile(r"worker \S+ \(incarnation (\S+)\) starting")
EXPIRED = re.compile(r"worker lease expired after \d+ ms without a heartbeat; returning its tasks to the queue worker=(\S+) incarnation=(\S+)")


def incarnation_of(w: Worker) -> str:
    return wait_for(lambda: (m := INCARNATION.search(w.own_log())) and m.group(1), 30, f"{w.worker_id} to log its incarnation")


def sent_in(log: str) -> tuple[int, int]:
    """(transitions, episodes) a worker process logged as sent (debug log)."""
    found = [(int(n), int(e)) for n, _, e in SENT.findall(log)]
    return sum(n for n, _ in found), sum(e for _, e in found)


def run_kill_job(server: Server, tmp_path: Path, kills_wanted: int, seed: int) -> None:
    budget = 2_000 * kills_wanted
    every = budget // 4
    ids = ["w0", "w1", "w2"]
    args = ("--log-level", "debug")
    current = {wid: Worker(server, wid, *args) for wid in ids}
    killed: list[tuple[str, str]] = []  # (incarnation, its whole log)
    started = time.time()
    try:
        wait_for(lambda: connected_workers(server) == 3, 60, "3 workers to connect")
        job_id = submit(server, write_spec(tmp_path, budget, every))
        rng = random.Random(seed)
        while len(killed) < kills_wanted:
            job = get_job(server, job_id)
            assert job.state not in FINAL, f"the job ended ({jobs_pb2.JobState.Name(job.state)} {job.reason!r}) after only {len(killed)} of {kills_wanted} kills; raise the budget"
            time.sleep(rng.uniform(0.05, 0.6))  # the random interval between kills
            # Only processes that hold a collect task: each kill lands mid-collection.
            collecting = [current[wid] for wid in ids if current[wid].proc.poll() is None and "collect task" in current[wid].own_log()]
            if not collecting:
                continue
            victim = rng.choice(collecting)
            incarnation = incarnation_of(victim)
            victim.kill()
            victim.stop()  # closes its log file
            killed.append((incarnation, victim.own_log()))  # before the next process appends
            current[victim.worker_id] = Worker(server, victim.worker_id, *args)
        kill_s = time.time() - started
        job = wait_final(server, job_id, 600)
        assert job.state == jobs_pb2.JOB_STATE_SUCCEEDED, job.reason
        assert server.alive()
        figures = check_run_accounting(server, job_id, budget, every)

        # No batch was refused: with one job, only a broken lease or a replayed seq would be.
        text = server.metrics()
        assert metric_sum(text, "stirl_batches_rejected_total") == 0, [l for l in text.splitlines() if "rejected" in l]
        assert "refused worker message" not in server.log()
        # Every killed process lost its lease, and no live one did.
        log = server.log()
        expired = {inc for _, inc in EXPIRED.findall(log)}
        assert expired == {inc for inc, _ in killed}, f"leases expired: {sorted(expired)}"

        # Cross-check with what the workers logged as sent. The survivors' batches all
        # arrived (the job ended on its budget after them); a killed process may have
        # logged up to CREDIT_WINDOW (2) granted batches that never arrived, and may have
        # sent one batch it did not live to log.
        survivors = [sent_in(w.own_log()) for w in current.values()]
        victims = [sent_in(log) for _, log in killed]
        sent = sum(n for n, _ in survivors) + sum(n for n, _ in victims)
        episodes = sum(e for _, e in survivors) + sum(e for _, e in victims)
        lost = sent - budget
        assert -BATCH_STEPS * kills_wanted <= lost <= 2 * BATCH_STEPS * kills_wanted, f"workers logged {sent} sent, the job counted {budget}"
        assert episodes * EPISODE_STEPS == sent, "a logged batch did not end exactly two episodes"
        print(
            f"\n{len(killed)} kills in {kill_s:.1f} s (seed {seed}), job {job_id} done {time.time() - started:.1f} s after the "
            f"first worker started: {figures['env_steps']} env steps == budget, {figures['updates']} updates, "
            f"evals at {figures['evals']}, {figures['episodes']} training episodes, all distinct; workers logged "
            f"{sent} transitions sent ({lost:+d} against the budget: logged by killed workers but never arrived, "
            f"or, when negative, sent by them unlogged); "
            f"{log.count('worker connected')} sessions, {len(expired)} leases expired"
        )
    finally:
        for w in current.values():
            w.stop()


def test_random_worker_kills_during_a_sac_job(server, tmp_path):
    """20 SIGKILLs of 3 workers, each restarted at once, during one SAC job."""
    run_kill_job(server, tmp_path, 20, KILL_SEED)


@pytest.mark.slow
def test_many_random_worker_kills_during_a_long_sac_job(server, tmp_path):
    """STIRL_FAULT_KILLS (default 100) SIGKILLs during one longer SAC job."""
    run_kill_job(server, tmp_path, LONG_KILLS, KILL_SEED)


# --- workers that send garbage, oversized or wrong-shaped messages, or go silent --------------


def varint(n: int) -> bytes:
    out = bytearray()
    while True:
        byte, n = n & 0x7F, n >> 7
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


def batch(assign: worker_pb2.Assign, seq: int, n: int = 10, seed: int = 0, **fields) -> worker_pb2.TransitionBatch:
    """A valid PointMaze batch for `assign`, with `fields` replaced."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform(0, 1, (n, OBS_DIM)).astype("<f4")
    values = dict(
        task_id=assign.task_id,
        job_id=assign.job_id,
        policy_version=0,
        seq=seq,
        n=n,
        obs_dim=OBS_DIM,
        act_dim=ACT_DIM,
        obs=obs.tobytes(),
        next_obs=obs.tobytes(),
        actions=rng.uniform(-1, 1, (n, ACT_DIM)).astype("<f4").tobytes(),
        rewards=(-rng.uniform(0, 1, n)).astype("<f4").tobytes(),
        terminated=bytes(n),
    )
    values.update(fields)
    return worker_pb2.TransitionBatch(**values)


def as_message(b: worker_pb2.TransitionBatch) -> worker_pb2.WorkerMessage:
    return worker_pb2.WorkerMessage(batch=b)


def padded_batch_message(b: worker_pb2.TransitionBatch, size: int) -> bytes:
    """A WorkerMessage carrying `b` plus an unknown field (number 1000) of `size` bytes:
    valid in every respect but its size (protobuf readers skip unknown fields)."""
    inner = b.SerializeToString() + varint((1000 << 3) | 2) + varint(size) + bytes(size)
    return varint((4 << 3) | 2) + varint(len(inner)) + inner


def tcp_garbage(server: Server, payload: bytes, timeout: float = 10) -> bytes:
    """Writes `payload` on a raw TCP connection to the gRPC port; returns what the server
    answered before it closed the connection (an AssertionError if it kept it open)."""
    host, port = server.addr.rsplit(":", 1)
    got = b""
    with socket.create_connection((host, int(port)), timeout=timeout) as sock:
        try:
            sock.sendall(payload)
            while chunk := sock.recv(65536):
                got += chunk
        except (ConnectionResetError, BrokenPipeError):
            pass
        except TimeoutError:
            raise AssertionError(f"the server kept a garbage connection open for {timeout} s") from None
    return got


def test_bad_sessions_get_errors_while_a_real_job_runs(tmp_path):
    """A session that says hello and goes silent (holding the job's DESCRIBE task), one that
    sends wrong-shaped and replayed batches, undecodable bytes, messages over the 16 MiB
    gRPC limit, and raw TCP garbage; two real workers run the job meanwhile."""
    server = Server(tmp_path / "data", lease_ms=2000)
    workers: list[Worker] = []
    sessions: list[RawSession] = []
    budget, every = 40_000, 20_000
    try:
        # 1. The only worker gets the job's DESCRIBE task and goes silent: its lease expires
        #    and the task goes to a real worker.
        stall = RawSession(server, "stall", describe=False)
        sessions.append(stall)
        wait_for(lambda: connected_workers(server) == 1, 30, "the stalling session to connect")
        job_id = submit(server, write_spec(tmp_path, budget, every))
        stall.expect("assign", 30, lambda a: a.kind == worker_pb2.TASK_KIND_DESCRIBE)
        stall.go_silent()
        workers += [Worker(server, "w0"), Worker(server, "w1")]
        wait_for(lambda: ("stall", stall.incarnation) in EXPIRED.findall(server.log()), 30, "the silent session's lease to expire")
        wait_for(lambda: any(f"described {ENV}" in w.own_log() for w in workers), 60, "a real worker to take the DESCRIBE task over")
        wait_for(lambda: get_job(server, job_id).progress.env_steps > 0, 60, "the job to collect")
        # The server ends the silent session once its lease is gone.
        stall.wait_end(30)

        # 2. Wrong-shaped batches are refused one by one with the problem named; the session
        #    lives on, and a batch sent twice is applied once.
        bad = RawSession(server, "shapes")
        sessions.append(bad)
        a = bad.collect_assign()
        assert a.batch_steps == BATCH_STEPS
        used = 0

        def send_expecting(b: worker_pb2.TransitionBatch, reason: str | None) -> None:
            """Sends `b` once the session holds credit for it, so the server charges it
            exactly min(max(n, 1), batch_steps) transitions and checks its shape, not its
            size against the credit, then expects its rejection, if any."""
            nonlocal used
            charge = min(max(b.n, 1), BATCH_STEPS)
            wait_for(lambda: bad.credits * BATCH_STEPS - used >= charge, 60, f"credit for {charge} more transitions")
            used += charge
            bad.send(as_message(b))
            if reason is not None:
                assert bad.expect("rejected", 30).reason == reason

        # A whole valid batch first; sent again, it is refused.
        good = batch(a, 0, n=BATCH_STEPS, seed=1)
        send_expecting(good, None)
        send_expecting(good, "batch seq 0 is not the expected 1 (duplicate or out of order)")
        floats = lambda k: np.zeros(k, "<f4").tobytes()  # noqa: E731
        # A refused batch uses up its seq, as stirl-worker numbers every batch it sends.
        cases = [
            (batch(a, 1, obs=floats(39)), "batch field `obs` has 156 bytes, expected 160 for 10 transitions"),
            (batch(a, 2, next_obs=floats(41)), "batch field `next_obs` has 164 bytes, expected 160 for 10 transitions"),
            (batch(a, 3, act_dim=3, actions=floats(30)), "batch action width 3 does not match the env's act_dim 2"),
            (batch(a, 4, terminated=bytes(9)), "batch field `terminated` has 9 bytes, expected 10 for 10 transitions"),
            (batch(a, 5, n=0, obs=b"", next_obs=b"", actions=b"", rewards=b"", terminated=b""), "batch has no transitions"),
            (batch(a, 6, actions=np.full(20, 1.5, "<f4").tobytes()), "batch action 1.5 in transition 0 is outside the policy range [-1, 1]"),
            (batch(a, 7, rewards=np.array([0, 0, 0, np.inf, 0, 0, 0, 0, 0, 0], "<f4").tobytes()), "batch field `rewards` holds a non-finite value (NaN or inf) in transition 3"),
            (batch(a, 8, episode_returns=[1.0, 2.0], episode_lengths=[100]), "batch episode_lengths has 1 entries but episode_returns has 2"),
            (batch(a, 15), "batch seq 15 is not the expected 9 (duplicate or out of order)"),
        ]
        for b, reason in cases:
            send_expecting(b, reason)
        refused = len(cases) + 1  # and the replayed one
        # Refused outside the batch checks (not counted in stirl_batches_rejected_total today).
        bad.send(as_message(batch(a, 9, task_id=a.task_id + 10_000)))
        assert bad.expect("rejected", 30).reason == f"task {a.task_id + 10_000} is not this worker's current collect task"
        bad.send(as_message(batch(a, 9, job_id="j-000000000000")))
        assert bad.expect("rejected", 30).reason == "job `j-000000000000` is not running"
        bad.close()  # what it was granted and did not send returns when its lease runs out

        # 3. Undecodable bytes and a message over the gRPC limit, as the first message (the
        #    session is refused with a status) and after Hello (the stream ends; the test
        #    below checks the status names the problem).
        first_garbage = RawSession(server, "garbage-first", hello=False, heartbeat=False)
        sessions.append(first_garbage)
        first_garbage.send(b"\xff\xff\xff\xff not a protobuf message")
        code, details = first_garbage.wait_end(30)
        assert code == grpc.StatusCode.INTERNAL and "failed to decode Protobuf message" in details, (code, details)

        first_huge = RawSession(server, "huge-first", hello=False, heartbeat=False)
        sessions.append(first_huge)
        first_huge.send(bytes(GRPC_LIMIT + MiB))
        code, details = first_huge.wait_end(30)
        assert code == grpc.StatusCode.OUT_OF_RANGE and f"the limit is: {GRPC_LIMIT} bytes" in details, (code, details)

        late_garbage = RawSession(server, "garbage-late")
        sessions.append(late_garbage)
        late_garbage.expect("welcome", 30)
        late_garbage.send(b"\xff\xff\xff\xff not a protobuf message")
        wait_for(lambda: "worker stream error: failed to decode Protobuf message" in server.log(), 30, "the server to log the undecodable message")

        late_huge = RawSession(server, "huge-late")
        sessions.append(late_huge)
        late_huge.expect("welcome", 30)
        late_huge.send(padded_batch_message(batch(worker_pb2.Assign(task_id=1, job_id=job_id), 0), GRPC_LIMIT))
        wait_for(lambda: f"the limit is: {GRPC_LIMIT} bytes session=" in server.log(), 30, "the server to log the oversized message")

        # 4. Garbage that is not even HTTP/2, and an HTTP/2 preface followed by garbage frames.
        junk = random.Random(7).randbytes(64 * 1024)
        tcp_garbage(server, junk)
        tcp_garbage(server, H2_PREFACE + junk)

        job = wait_final(server, job_id, 300)
        assert job.state == jobs_pb2.JOB_STATE_SUCCEEDED, job.reason
        assert server.alive()
        check_run_accounting(server, job_id, budget, every, foreign_steps=BATCH_STEPS)
        text = server.metrics()
        assert metric_sum(text, "stirl_batches_rejected_total") == refused
        assert server.jobs.ListJobs(jobs_pb2.ListJobsRequest()).jobs[0].id == job_id
    finally:
        for s in sessions:
            s.close()
        for w in workers:
            w.stop()
        server.stop()


@pytest.mark.parametrize("fault", ["undecodable", "over-16-MiB", "silent"])
def test_a_bad_session_is_ended_with_a_status_naming_the_problem(tmp_path, fault):
    server = Server(tmp_path / "data", lease_ms=1000)
    session = RawSession(server, fault, heartbeat=fault != "silent")
    try:
        session.expect("welcome", 30)
        if fault == "undecodable":
            session.send(b"\xff\xff\xff\xff not a protobuf message")
        elif fault == "over-16-MiB":
            session.send(padded_batch_message(batch(worker_pb2.Assign(task_id=1, job_id="j-000000000000"), 0), GRPC_LIMIT))
        code, details = session.wait_end(30)
        assert server.alive()
        want = {"undecodable": "failed to decode Protobuf message", "over-16-MiB": f"the limit is: {GRPC_LIMIT} bytes", "silent": "lease"}[fault]
        assert code != grpc.StatusCode.OK and want in details, f"the session ended with {code.name} {details!r}"
    finally:
        session.close()
        server.stop()


@pytest.fixture
def rogue(tmp_path):
    """(server, session, assign, job id): a server running a PointMaze job whose only
    worker is a hand-driven session that holds its collect task and at least one
    credit. Both are closed after the test."""
    server = Server(tmp_path / "data", lease_ms=2000)
    session = RawSession(server, "rogue")
    try:
        welcome = session.expect("welcome", 30)
        assert welcome.max_message_bytes == BATCH_LIMIT
        wait_for(lambda: connected_workers(server) == 1, 30, "the session to connect")
        job_id = submit(server, write_spec(tmp_path, 2_000, 1_000))
        assign = session.collect_assign()
        wait_for(lambda: session.credits > 0, 30, "a credit")
        yield server, session, assign, job_id
    finally:
        session.close()
        server.stop()


def refused_in_order(server: Server, session: RawSession, assign, first) -> tuple[str, str]:
    """Sends `first` (seq 0), then an always-refused empty batch (seq 1), and returns the
    two Rejected reasons; fails when `first` was accepted (the empty one is then the only
    one refused)."""
    session.send(first)
    session.send(as_message(batch(assign, 1, n=0, obs=b"", next_obs=b"", actions=b"", rewards=b"", terminated=b"")))
    one = session.expect("rejected", 30).reason
    assert one != "batch has no transitions", "the first batch was accepted and counted"
    return one, session.expect("rejected", 30).reason


def test_the_collect_task_carries_the_jobs_exploration_noise(rogue):
    """The spec's sac.noise_correlation reaches the worker with its COLLECT task."""
    _, _, assign, _ = rogue
    assert assign.noise_correlation == 0.5


def test_a_batch_over_the_4_mib_batch_limit_is_refused(rogue):
    server, session, a, _ = rogue
    # Real rows (45 bytes each on PointMaze), enough to pass the announced limit.
    rows = BATCH_LIMIT // 45 + 1000
    zeros = lambda k: np.zeros(k, "<f4").tobytes()  # noqa: E731
    big = as_message(batch(a, 0, n=rows, obs=zeros(4 * rows), next_obs=zeros(4 * rows), actions=zeros(2 * rows), rewards=zeros(rows), terminated=bytes(rows)))
    assert BATCH_LIMIT < big.ByteSize() < GRPC_LIMIT
    reason, then = refused_in_order(server, session, a, big)
    assert reason.startswith("batch of ") and f"over the {BATCH_LIMIT}-byte limit the server announced" in reason, reason
    assert then == "batch has no transitions", then
    assert server.alive()


def test_a_batch_cannot_end_more_episodes_than_it_has_transitions(rogue):
    server, session, a, _ = rogue
    too_many = as_message(batch(a, 0, episode_returns=[-1.0] * 11, episode_lengths=[EPISODE_STEPS] * 11))
    reason, then = refused_in_order(server, session, a, too_many)
    assert "episode" in reason, reason
    assert then == "batch has no transitions", then
    assert server.alive()


def test_a_refused_batch_does_not_throw_the_next_seq_off(rogue):
    _, session, a, _ = rogue
    wait_for(lambda: session.credits >= 2, 30, "two credits")
    session.send(as_message(batch(a, 0, rewards=np.full(10, np.nan, "<f4").tobytes())))
    assert session.expect("rejected", 30).reason == "batch field `rewards` holds a non-finite value (NaN or inf) in transition 0"
    # As stirl-worker numbers them: the next batch is seq 1. An always-refused empty
    # seq-2 batch follows, so one Rejected arrives either way.
    session.send(as_message(batch(a, 1)))
    session.send(as_message(batch(a, 2, n=0, obs=b"", next_obs=b"", actions=b"", rewards=b"", terminated=b"")))
    assert session.expect("rejected", 30).reason == "batch has no transitions"


def test_a_short_batch_does_not_push_the_job_past_its_budget(rogue):
    server, session, a, job_id = rogue
    session.send(as_message(batch(a, 0, n=10)))
    session.send(as_message(batch(a, 1, n=0, obs=b"", next_obs=b"", actions=b"", rewards=b"", terminated=b"")))
    assert session.expect("rejected", 30).reason == "batch has no transitions"  # so seq 0 was accepted
    session.close()  # its remaining credit returns with its lease; a real worker finishes the job
    worker = Worker(server, "w0")
    try:
        job = wait_final(server, job_id, 120)
        assert job.state == jobs_pb2.JOB_STATE_SUCCEEDED, job.reason
        assert job.progress.env_steps == 2_000
    finally:
        worker.stop()


def test_an_eval_of_another_policy_version_is_refused_and_runs_again_on_the_one_asked_for(rogue):
    """An evaluation is logged at the env step its policy was taken at, so its result must
    be for that version. The rogue session answers its eval task for another version: the
    result is refused and the eval re-queued. By then the learner has pushed newer
    versions, yet the eval comes back with its own version, and that version's weights
    are sent again before it. A real worker then takes over and the job finishes with
    each evaluation logged once, in step order."""
    server, session, a, job_id = rogue
    sent = 0

    def feed(batches: int) -> None:
        nonlocal sent
        for _ in range(batches):
            wait_for(lambda: session.credits > sent, 60, f"credit for batch {sent}")
            session.send(as_message(batch(a, sent, n=BATCH_STEPS, seed=sent)))
            sent += 1

    is_eval = lambda t: t.kind == worker_pb2.TASK_KIND_EVAL  # noqa: E731
    # 1 200 steps: past learning_starts (1 000) and 50 updates in, so the eval due at
    # every_steps = 1 000 is asked for, and this session is the only worker to run it.
    feed(6)
    task = session.expect("assign", 60, is_eval)
    asked = task.policy_version
    feed(2)  # 100 more updates: push_every (100) pushes a newer policy
    session.expect("policy", 60, lambda p: p.version > asked)

    session.send(
        worker_pb2.WorkerMessage(
            eval_result=worker_pb2.EvalResult(task_id=task.task_id, job_id=job_id, policy_version=asked + 1, returns=[-50.0] * task.episodes, lengths=[EPISODE_STEPS] * task.episodes)
        )
    )
    reason = session.expect("rejected", 30).reason
    assert reason == f"eval result is for policy v{asked + 1}, the task asked for v{asked} (from worker rogue; the eval is re-queued)", reason
    resent = session.expect("policy", 30, lambda p: p.version == asked)
    assert resent.weights, "the asked-for version came without its weights"
    again = session.expect("assign", 30, is_eval)
    assert (again.policy_version, again.task_id != task.task_id) == (asked, True)

    session.close()  # its eval and credits return with its lease; a real worker finishes
    worker = Worker(server, "w0", "--log-level", "debug")
    try:
        job = wait_final(server, job_id, 120)
        assert job.state == jobs_pb2.JOB_STATE_SUCCEEDED, job.reason
        assert f"policy v{asked} (" in worker.own_log(), "the real worker was never sent the asked-for version"
        evals = [r["step"] for r in read_jsonl(server.data_dir / "runs" / job_id / "metrics.jsonl") if r["tag"] == "eval/return"]
        assert evals == sorted(evals) and len(evals) == 2 and evals[-1] == 2_000, evals
        assert server.log().count("eval result is for policy") == 1
    finally:
        worker.stop()


# --- a client that never reads its WatchJob streams ------------------------------------------

WATCHERS = 20
RSS_HEADROOM_MIB = 200


class UnreadWatchClient:
    """WatchJob streams on a hand-made HTTP/2 connection (frames from http2_frames.py)
    that stops reading its socket once the requests are out: it never grants more than
    HTTP/2's initial 64 KiB window, so whatever the server has for these streams beyond
    that stays in the server. (grpcio is no good for this: its transport keeps reading,
    and growing its windows, while the application reads nothing.) `drain` reads
    everything at last."""

    def __init__(self, server: Server, job_id: str, streams: int):
        host, port = server.addr.rsplit(":", 1)
        self.sock = socket.create_connection((host, int(port)), timeout=10)
        self.sock.sendall(H2_PREFACE + h2_frame(SETTINGS, 0, 0))
        self.buffer = b""
        while True:  # acknowledge the server's SETTINGS, then stop reading
            kind, flags, _, _ = self._frame()
            if kind == SETTINGS and not flags & ACK:
                self.sock.sendall(h2_frame(SETTINGS, ACK, 0))
                break
        request = jobs_pb2.WatchJobRequest(id=job_id).SerializeToString()
        block = (
            hpack_indexed(METHOD_POST)
            + hpack_indexed(SCHEME_HTTP)
            + b"".join(
                hpack_literal(k, v)
                for k, v in [
                    (":path", "/stirl.v1.JobService/WatchJob"),
                    (":authority", server.addr),
                    ("content-type", "application/grpc"),
                    ("te", "trailers"),
                    ("authorization", f"Bearer {server.client_token}"),
                ]
            )
        )
        self.ids = [1 + 2 * i for i in range(streams)]
        for sid in self.ids:
            self.sock.sendall(h2_frame(HEADERS, END_HEADERS, sid, block) + h2_frame(DATA, END_STREAM, sid, grpc_message(request)))

    def _frame(self) -> tuple[int, int, int, bytes]:
        while len(self.buffer) < FRAME_HEADER_BYTES or len(self.buffer) < FRAME_HEADER_BYTES + parse_frame_header(self.buffer)[0]:
            chunk = self.sock.recv(1 << 16)
            if not chunk:
                raise ConnectionError("the server closed the connection")
            self.buffer += chunk
        size, kind, flags, sid = parse_frame_header(self.buffer)
        end = FRAME_HEADER_BYTES + size
        payload, self.buffer = self.buffer[FRAME_HEADER_BYTES:end], self.buffer[end:]
        return kind, flags, sid, payload

    def drain(self, timeout: float) -> dict[int, list[jobs_pb2.JobEvent]]:
        """Opens the windows wide and reads until every stream has ended; the events of each."""
        grant = (1 << 31) - 1 - 65_535
        self.sock.sendall(h2_frame(WINDOW_UPDATE, 0, 0, grant.to_bytes(4, "big")) + b"".join(h2_frame(WINDOW_UPDATE, 0, sid, grant.to_bytes(4, "big")) for sid in self.ids))
        self.sock.settimeout(timeout)
        data = {sid: b"" for sid in self.ids}
        ended: set[int] = set()
        while len(ended) < len(self.ids):
            kind, flags, sid, payload = self._frame()
            if kind == DATA and sid in data:
                data[sid] += payload
            if kind in (DATA, HEADERS) and flags & END_STREAM:
                ended.add(sid)
            if kind == RST_STREAM:
                raise AssertionError(f"the server reset watch stream {sid}")
            if kind == GOAWAY:
                raise AssertionError("the server sent GOAWAY")
            if kind == PING and not flags & ACK:
                self.sock.sendall(h2_frame(PING, ACK, 0, payload))
        return {sid: [jobs_pb2.JobEvent.FromString(m) for m in grpc_messages(raw)] for sid, raw in data.items()}

    def close(self) -> None:
        self.sock.close()


def run_watch_job(server: Server, start_worker, budget: int, every: int) -> tuple[int, list[int]]:
    """Runs a job while WATCHERS WatchJob streams stay unread and one more is read as it
    goes; checks the job, the server's VmRSS (sampled every second) and that every unread
    stream, read at last, ends on the job's final record. Returns how many events the read
    stream got and how many each unread one delivered."""
    start_worker("w0")
    start_worker("w1")
    wait_for(lambda: connected_workers(server) == 2, 60, "2 workers to connect")
    job_id = submit(server, write_spec(server.data_dir.parent, budget, every))
    wait_for(lambda: get_job(server, job_id).progress.updates > 0, 120, "the learner to start updating")
    pid = server.proc.pid
    baseline = vm_rss_mib(pid)

    unread = UnreadWatchClient(server, job_id, WATCHERS)
    read: list = []
    reader = threading.Thread(target=lambda: read.extend(server.jobs.WatchJob(jobs_pb2.WatchJobRequest(id=job_id), timeout=3600)), daemon=True)
    reader.start()
    samples = [baseline]
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(1.0):
            samples.append(vm_rss_mib(pid))

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    started = time.time()
    try:
        job = wait_final(server, job_id, 3000)
        took = time.time() - started
        stop.set()
        sampler.join(5)
        samples.append(vm_rss_mib(pid))
        assert job.state == jobs_pb2.JOB_STATE_SUCCEEDED, job.reason
        assert job.progress.env_steps == budget
        assert server.alive()
        peak = max(samples)
        print(
            f"\nserver VmRSS with {WATCHERS} unread WatchJob streams: baseline {baseline:.0f} MiB, peak {peak:.0f} MiB "
            f"(+{peak - baseline:.0f}), at the end {samples[-1]:.0f} MiB; {len(samples)} samples over {took:.1f} s"
        )
        assert peak < baseline + RSS_HEADROOM_MIB, f"VmRSS samples (MiB): {[round(s) for s in samples]}"

        # Read now, each unread stream gives what the server held for it, then the job's
        # final record, and ends; so does the one read all along.
        events = unread.drain(60)
        reader.join(60)
        assert not reader.is_alive(), "the watch stream read all along did not end with the job"
        for sid, evs in [(0, read), *events.items()]:
            assert evs and evs[-1].job.state == jobs_pb2.JOB_STATE_SUCCEEDED, f"watch stream {sid} ended on {evs[-1:]}"
        counts = [len(e) for e in events.values()]
        held = max(sum(ev.ByteSize() + 5 for ev in e) for e in events.values())
        print(f"the stream read all along got {len(read)} events; the unread ones, read at the end, {min(counts)}..{max(counts)} (at most {held / 1024:.0f} KiB each)")
        return len(read), counts
    finally:
        stop.set()
        unread.close()


def test_unread_watch_streams_neither_stall_the_job_nor_grow_the_server(server, start_worker):
    run_watch_job(server, start_worker, 40_000, 20_000)


@pytest.mark.slow
def test_unread_watch_streams_during_a_long_job(server, start_worker):
    """Long enough, and with an eval (each one an event) every 250 env steps, that the job
    publishes more events than an unread stream can hold (the job's broadcast ring of 256,
    the stream's queue of 16, HTTP/2 buffers): the server drops what a watcher lags behind
    by instead of queueing it."""
    read, unread = run_watch_job(server, start_worker, 200_000, 250)
    assert max(unread) < read, "an unread stream was sent every event: the server queued them all"


# --- a server restart mid-job ----------------------------------------------------------------


def test_a_server_restart_mid_job_resumes_and_completes(server, start_worker, tmp_path):
    """SIGTERM mid-job, then the server starts again on the same data folder and address;
    the same two workers reconnect and the job finishes on its budget, keeping what it had
    logged and logging no step twice."""
    budget, every = 30_000, 5_000
    start_worker("w0")
    start_worker("w1")
    wait_for(lambda: connected_workers(server) == 2, 60, "2 workers to connect")
    job_id = submit(server, write_spec(tmp_path, budget, every))
    metrics = server.data_dir / "runs" / job_id / "metrics.jsonl"

    def evals_so_far() -> list[dict]:
        return [r for r in read_jsonl(metrics) if r["tag"] == "eval/return"] if metrics.exists() else []

    wait_for(lambda: get_job(server, job_id).progress.env_steps >= 12_000 and len(evals_so_far()) >= 2, 300, "the job to pass 12000 env steps and 2 evals")
    before = get_job(server, job_id)
    assert before.state == jobs_pb2.JOB_STATE_RUNNING and before.progress.env_steps < budget
    evals_before = evals_so_far()
    assert server.restart() == 0, "the server did not exit cleanly on SIGTERM"
    restarted_at = time.time()
    wait_for(lambda: connected_workers(server) == 2, 60, "the workers to reconnect")
    job = wait_final(server, job_id, 300)
    assert job.state == jobs_pb2.JOB_STATE_SUCCEEDED, f"{jobs_pb2.JobState.Name(job.state)}: {job.reason}"
    figures = check_run_accounting(server, job_id, budget, every, restarted=True)
    # It resumed rather than started over: the evals logged before the restart are kept.
    kept = [r for r in read_jsonl(metrics) if r["tag"] == "eval/return" and r["wall_time"] < restarted_at]
    assert [(r["step"], r["value"]) for r in kept] == [(r["step"], r["value"]) for r in evals_before]
    assert server.alive()
    print(f"\nrestarted at env step {before.progress.env_steps}; evals at {figures['evals']}")
