"""Executing the task kinds: DESCRIBE, COLLECT (one batch per credit), EVAL and
TRAJECTORIES (one Trajectory message per fixed-horizon episode).

Fixed horizon (Assign.horizon = T > 0, COLLECT and TRAJECTORIES): envs are made with
max_episode_steps = T and every episode lasts exactly T steps. When the env terminates at
a step t < T, the episode goes on in an absorbing state without stepping the env: each
further step repeats the terminal observation as obs and next_obs, with the action the
policy chooses for it, reward 0 and terminated = 1. After step T the episode ends by
truncation and the env is reset.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import numpy as np

from stirl_worker.encoding import (
    EncodingError,
    RawBatch,
    RawTrajectory,
    encode_trajectory,
    trajectory_message_bytes,
)
from stirl_worker.envs import (
    EnvError,
    EnvInfo,
    EnvPool,
    EnvSlot,
    flat_obs,
    make_env,
    rescale_action,
)
from stirl_worker.noise import next_noise
from stirl_worker.policy import Policy
from stirl_worker.proto.stirl.v1 import worker_pb2

ShouldStop = Callable[[], bool]


class Cancelled(Exception):
    """The task was interrupted (stop, disconnect, or a replacing assignment)."""


def describe(assign: worker_pb2.Assign, make=make_env) -> worker_pb2.EnvDescription:
    """Makes the env once, reports its spaces, and closes it. Raises EnvError."""
    env, info = make(assign.env_id)
    env.close()
    return worker_pb2.EnvDescription(
        task_id=assign.task_id,
        env_id=assign.env_id,
        obs_dim=info.obs_dim,
        act_dim=info.act_dim,
        act_low=info.act_low.tolist(),
        act_high=info.act_high.tolist(),
        max_episode_steps=info.max_episode_steps,
    )


def choose_actions(
    policy: Policy, obs: np.ndarray, act_dim: int, rng: np.random.Generator, deterministic: bool
) -> np.ndarray:
    """Actions in [-1, 1], shape [len(obs), act_dim]; uniform random without an actor."""
    if policy.actor is None:
        return rng.uniform(-1.0, 1.0, size=(obs.shape[0], act_dim)).astype(np.float32)
    if deterministic:
        return policy.actor.deterministic(obs)
    return policy.actor.sample(obs, rng)


def explore(
    policy: Policy,
    slots: list[EnvSlot],
    obs: np.ndarray,
    act_dim: int,
    rng: np.random.Generator,
    rho: float,
) -> np.ndarray:
    """COLLECT's actions: sampled with each env's exploration noise carried on (`rho`)."""
    if policy.actor is None:
        return choose_actions(policy, obs, act_dim, rng, deterministic=False)
    noise = next_noise([slot.noise for slot in slots], rho, act_dim, rng)
    for slot, eps in zip(slots, noise, strict=True):
        slot.noise = eps
    return policy.actor.sample(obs, rng, noise)


def _env_action(env, info: EnvInfo, action: np.ndarray) -> np.ndarray:
    space = env.action_space
    return (
        rescale_action(action, info.act_low, info.act_high).astype(space.dtype).reshape(space.shape)
    )


class CollectTask:
    """A COLLECT assignment: its envs (from the pool), RNG and next batch sequence number."""

    def __init__(self, assign: worker_pb2.Assign, pool: EnvPool, max_envs: int) -> None:
        if assign.batch_steps == 0:
            raise ValueError(f"COLLECT task {assign.task_id} has batch_steps = 0")
        self.assign = assign
        self.horizon = assign.horizon  # 0: the env's own episode ends
        self.num_envs = max(1, min(assign.num_envs or 1, max_envs))
        self.slots, self.info = pool.get(
            assign.job_id, assign.env_id, self.num_envs, assign.seed, self.horizon or None
        )
        self.rng = np.random.default_rng(assign.seed)
        self.next_seq = 0

    @property
    def task_id(self) -> int:
        return self.assign.task_id

    def check_policy(self, policy: Policy) -> None:
        if policy.actor is not None:
            policy.actor.check_dims(self.info.obs_dim, self.info.act_dim, self.assign.env_id)

    def collect(self, policy: Policy, should_stop: ShouldStop) -> RawBatch:
        """Steps the envs round-robin until exactly batch_steps transitions are collected."""
        total = self.assign.batch_steps
        od, ad = self.info.obs_dim, self.info.act_dim
        obs = np.empty((total, od), np.float32)
        next_obs = np.empty((total, od), np.float32)
        actions = np.empty((total, ad), np.float32)
        rewards = np.empty(total, np.float32)
        terminated = np.zeros(total, bool)
        episodes: list[tuple[int, float, int]] = []
        row = 0
        for _ in range(math.ceil(total / self.num_envs)):
            if should_stop():
                raise Cancelled()
            active = self.slots[: min(self.num_envs, total - row)]
            current = np.stack([slot.ensure_reset() for slot in active])
            chosen = explore(policy, active, current, ad, self.rng, self.assign.noise_correlation)
            for slot, a in zip(active, chosen, strict=True):
                obs[row] = slot.obs
                actions[row] = a
                if self.horizon:
                    ended = self._step_fixed_horizon(slot, a, row, next_obs, rewards, terminated)
                else:
                    ended = self._step(slot, a, row, next_obs, rewards, terminated)
                if ended:
                    episodes.append((row, slot.episode_return, slot.episode_length))
                    slot.reset()
                row += 1
        return RawBatch(obs, actions, rewards, next_obs, terminated, episodes)

    def _step(self, slot: EnvSlot, a, row, next_obs, rewards, terminated) -> bool:
        """One env step into `row`; True when the episode ended (terminated or truncated)."""
        step_obs, reward, term, trunc, _ = slot.env.step(_env_action(slot.env, self.info, a))
        nxt = flat_obs(step_obs)
        next_obs[row], rewards[row], terminated[row] = nxt, reward, bool(term)
        slot.episode_return += float(reward)
        slot.episode_length += 1
        slot.horizon_steps += 1
        slot.obs = nxt
        return bool(term or trunc)

    def _step_fixed_horizon(self, slot: EnvSlot, a, row, next_obs, rewards, terminated) -> bool:
        """One step of a fixed-horizon episode: an env step, or an absorbing one after the
        env terminated. True when the episode ended (after `horizon` steps, or on an
        env-side truncation before that, which the worker cannot continue)."""
        if slot.absorbing:
            next_obs[row], rewards[row], terminated[row] = slot.obs, 0.0, True
            slot.horizon_steps += 1
            return slot.horizon_steps >= self.horizon
        ended = self._step(slot, a, row, next_obs, rewards, terminated)
        if slot.horizon_steps >= self.horizon:
            return True
        if terminated[row]:
            slot.absorbing = True  # slot.obs is the terminal observation
            return False
        return ended


def run_eval(
    assign: worker_pb2.Assign, policy: Policy, should_stop: ShouldStop, max_envs: int, make=make_env
) -> worker_pb2.EvalResult:
    """Runs `episodes` deterministic episodes (seeds seed + k) on fresh envs, in parallel
    over up to max_envs envs, and returns their true returns, lengths and successes."""
    episodes = assign.episodes
    returns = [0.0] * episodes
    lengths = [0] * episodes
    successes: list[bool | None] = [None] * episodes
    reached: list[bool | None] = [None] * episodes
    slots: list[EnvSlot] = []
    try:
        info = None
        for _ in range(max(0, min(episodes, max_envs))):
            env, info = make(assign.env_id)
            slots.append(EnvSlot(env, 0))
        if info is not None and policy.actor is not None:
            policy.actor.check_dims(info.obs_dim, info.act_dim, assign.env_id)
        rng = np.random.default_rng(assign.seed)
        running: dict[int, int] = {}  # slot index -> episode index
        next_episode = 0

        def start(i: int) -> None:
            nonlocal next_episode
            obs, _ = slots[i].env.reset(seed=assign.seed + next_episode)
            slots[i].obs = flat_obs(obs)
            running[i] = next_episode
            next_episode += 1

        for i in range(len(slots)):
            start(i)
        while running:
            if should_stop():
                raise Cancelled()
            idx = list(running)
            current = np.stack([slots[i].obs for i in idx])
            chosen = choose_actions(policy, current, info.act_dim, rng, deterministic=True)
            for i, a in zip(idx, chosen, strict=True):
                slot, k = slots[i], running[i]
                step_obs, reward, term, trunc, step_info = slot.env.step(
                    _env_action(slot.env, info, a)
                )
                slot.obs = flat_obs(step_obs)
                returns[k] += float(reward)
                lengths[k] += 1
                if term or trunc:
                    if "is_success" in step_info:
                        successes[k] = bool(np.asarray(step_info["is_success"]).item())
                    if "reached" in step_info:
                        reached[k] = bool(np.asarray(step_info["reached"]).item())
                    del running[i]
                    if next_episode < episodes:
                        start(i)
    finally:
        for slot in slots:
            slot.env.close()
    reported = episodes > 0 and all(s is not None for s in successes)
    reached_reported = episodes > 0 and all(r is not None for r in reached)
    return worker_pb2.EvalResult(
        task_id=assign.task_id,
        job_id=assign.job_id,
        policy_version=policy.version,
        returns=returns,
        lengths=lengths,
        successes=[bool(s) for s in successes] if reported else [],
        reached=[bool(r) for r in reached] if reached_reported else [],
    )


def check_trajectories(assign: worker_pb2.Assign) -> None:
    """Raises ValueError for a TRAJECTORIES assignment that cannot run."""
    if assign.horizon == 0:
        raise ValueError(
            f"TRAJECTORIES task {assign.task_id} has horizon = 0; it needs the episode "
            "length T (horizon > 0)"
        )


def run_trajectories(
    assign: worker_pb2.Assign,
    policy: Policy,
    should_stop: ShouldStop,
    max_bytes: int,
    make=make_env,
) -> Iterator[worker_pb2.Trajectory]:
    """Runs `episodes` fixed-horizon episodes (seeds seed + k), one after the other on one
    env made with max_episode_steps = horizon, and yields one Trajectory per episode.

    Actions are tanh(mu) when `assign.deterministic`, else sampled with a numpy Generator
    seeded with the task seed; uniform in [-1, 1] for version 0. Raises EncodingError
    before stepping anything when one Trajectory would not fit in `max_bytes`.
    """
    check_trajectories(assign)
    horizon = assign.horizon
    env, info = make(assign.env_id, horizon)
    try:
        if policy.actor is not None:
            policy.actor.check_dims(info.obs_dim, info.act_dim, assign.env_id)
        size = trajectory_message_bytes(
            horizon,
            info.obs_dim,
            info.act_dim,
            task_id=assign.task_id,
            job_id=assign.job_id,
            policy_version=policy.version,
            episode=max(0, assign.episodes - 1),
        )
        if size > max_bytes:
            raise EncodingError(
                f"one Trajectory of {assign.env_id} (horizon {horizon}, obs_dim "
                f"{info.obs_dim}, act_dim {info.act_dim}) takes up to {size} bytes, over the "
                f"{max_bytes}-byte message limit"
            )
        rng = np.random.default_rng(assign.seed)
        for k in range(assign.episodes):
            traj = _fixed_horizon_episode(
                env, info, policy, rng, assign.seed + k, horizon, assign.deterministic, should_stop
            )
            msg = encode_trajectory(
                traj,
                task_id=assign.task_id,
                job_id=assign.job_id,
                policy_version=policy.version,
                episode=k,
            )
            size = worker_pb2.WorkerMessage(trajectory=msg).ByteSize()
            if size > max_bytes:  # not expected after the bound above
                raise EncodingError(
                    f"Trajectory {k} takes {size} bytes, over the {max_bytes}-byte message limit"
                )
            yield msg
    finally:
        env.close()


def _fixed_horizon_episode(
    env,
    info: EnvInfo,
    policy: Policy,
    rng: np.random.Generator,
    seed: int,
    horizon: int,
    deterministic: bool,
    should_stop: ShouldStop,
) -> RawTrajectory:
    od, ad = info.obs_dim, info.act_dim
    obs = np.empty((horizon + 1, od), np.float32)
    actions = np.empty((horizon, ad), np.float32)
    rewards = np.zeros(horizon, np.float32)
    terminated = np.zeros(horizon, bool)
    first, _ = env.reset(seed=seed)
    current = flat_obs(first)
    obs[0] = current
    length, episode_return, success = 0, 0.0, None
    absorbing = False
    for t in range(horizon):
        if should_stop():
            raise Cancelled()
        a = choose_actions(policy, current[None], ad, rng, deterministic)[0]
        actions[t] = a
        if not absorbing:
            step_obs, reward, term, trunc, step_info = env.step(_env_action(env, info, a))
            current = flat_obs(step_obs)
            rewards[t] = reward
            episode_return += float(reward)
            length += 1
            absorbing = bool(term)
            last_real = absorbing or t == horizon - 1
            if trunc and not last_real:
                raise EnvError(
                    f"env {info.env_id!r} truncated its episode after {length} steps, before "
                    f"the horizon {horizon}"
                )
            if last_real and "is_success" in step_info:
                success = bool(np.asarray(step_info["is_success"]).item())
        terminated[t] = absorbing
        obs[t + 1] = current
    return RawTrajectory(obs, actions, rewards, terminated, length, episode_return, success)
