"""Executing the three task kinds: DESCRIBE, COLLECT (one batch per credit) and EVAL."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from stirl_worker.encoding import RawBatch
from stirl_worker.envs import EnvInfo, EnvPool, EnvSlot, flat_obs, make_env, rescale_action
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
        self.num_envs = max(1, min(assign.num_envs or 1, max_envs))
        self.slots, self.info = pool.get(assign.job_id, assign.env_id, self.num_envs, assign.seed)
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
            chosen = choose_actions(policy, current, ad, self.rng, deterministic=False)
            for slot, a in zip(active, chosen, strict=True):
                obs[row] = slot.obs
                actions[row] = a
                step_obs, reward, term, trunc, _ = slot.env.step(
                    _env_action(slot.env, self.info, a)
                )
                nxt = flat_obs(step_obs)
                next_obs[row], rewards[row], terminated[row] = nxt, reward, bool(term)
                slot.episode_return += float(reward)
                slot.episode_length += 1
                if term or trunc:
                    episodes.append((row, slot.episode_return, slot.episode_length))
                    slot.reset()
                else:
                    slot.obs = nxt
                row += 1
        return RawBatch(obs, actions, rewards, next_obs, terminated, episodes)


def run_eval(
    assign: worker_pb2.Assign, policy: Policy, should_stop: ShouldStop, max_envs: int, make=make_env
) -> worker_pb2.EvalResult:
    """Runs `episodes` deterministic episodes (seeds seed + k) on fresh envs, in parallel
    over up to max_envs envs, and returns their true returns, lengths and successes."""
    episodes = assign.episodes
    returns = [0.0] * episodes
    lengths = [0] * episodes
    successes: list[bool | None] = [None] * episodes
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
                    del running[i]
                    if next_episode < episodes:
                        start(i)
    finally:
        for slot in slots:
            slot.env.close()
    reported = episodes > 0 and all(s is not None for s in successes)
    return worker_pb2.EvalResult(
        task_id=assign.task_id,
        job_id=assign.job_id,
        policy_version=policy.version,
        returns=returns,
        lengths=lengths,
        successes=[bool(s) for s in successes] if reported else [],
    )
