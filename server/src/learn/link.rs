//! What a job's learner thread shares with the async side of the server: the
//! messages it receives, the rollouts it asks for, the policy it publishes and
//! the step counters the dispatcher reads. The jobs side wraps a [`JobLink`] in
//! its own runtime; the learner sees only this.

use super::rate_limiter::RateLimiter;
use crate::spec::ResolvedSpec;
use std::collections::VecDeque;
use std::sync::atomic::AtomicU64;
use std::sync::{Arc, Mutex};
use tokio::sync::watch;

/// What a worker reported about the env (`EnvDescription`).
#[derive(Debug, Clone, PartialEq)]
pub struct EnvInfo {
    pub obs_dim: u32,
    pub act_dim: u32,
    pub max_episode_steps: u32,
}

/// The newest actor weights of a job. Version 0 means "act uniformly at random".
#[derive(Debug, Clone, Default)]
pub struct Policy {
    pub version: u64,
    pub weights: Arc<Vec<u8>>,
}

/// Episodes a worker runs between collect batches, at the learner's request.
#[derive(Debug, Clone)]
pub struct RolloutRequest {
    /// The exact policy to run. A request re-queued after its worker died may reach a
    /// worker only after newer versions were pushed; it still runs this one.
    pub policy: Policy,
    pub episodes: u32,
    pub seed: u64,
    pub kind: RolloutKind,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RolloutKind {
    /// Deterministic episodes on the true reward, answered by one EvalResult.
    Eval,
    /// Fixed-horizon episodes, answered by one Trajectory each.
    Trajectories { deterministic: bool, horizon: u32 },
}

/// One fixed-horizon episode from a worker, checked. `obs` has `T + 1` rows.
#[derive(Debug, Clone)]
pub struct EpisodeData {
    pub policy_version: u64,
    pub obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub terminated: Vec<u8>,
    pub length: u32,
    pub episode_return: f64,
    pub success: Option<bool>,
}

/// A batch that passed validation, in the learner's layout.
#[derive(Debug, Clone)]
pub struct DecodedBatch {
    pub policy_version: u64,
    pub n: usize,
    pub obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub terminated: Vec<f32>,
    pub episode_returns: Vec<f64>,
    pub episode_lengths: Vec<u32>,
}

#[derive(Debug, Clone)]
pub struct EvalOutcome {
    pub policy_version: u64,
    pub returns: Vec<f64>,
    pub lengths: Vec<u32>,
    pub successes: Vec<bool>,
    /// Per episode, whether the goal was reached at any step (empty when the env does not say).
    pub reached: Vec<bool>,
}

/// Messages into a learner thread.
#[derive(Debug)]
pub enum LearnerMsg {
    Batch(DecodedBatch),
    Eval(EvalOutcome),
    Episode(EpisodeData),
    Cancel,
    /// The server is shutting down: checkpoint and stop.
    Shutdown,
}

/// Step counters, shared lock-free between the learner and the dispatcher.
#[derive(Debug, Default)]
pub struct Counters {
    /// Env steps accepted from workers.
    pub received: AtomicU64,
    /// Env steps granted to workers and not yet received.
    pub in_flight: AtomicU64,
    pub updates: AtomicU64,
    /// Env steps the job may collect so far: the whole budget for rl jobs, the
    /// current iteration's end for irl jobs.
    pub cap: AtomicU64,
}

/// One job's side of the link, shared by its learner and the dispatcher.
pub struct JobLink {
    pub id: String,
    pub spec: ResolvedSpec,
    pub limiter: RateLimiter,
    pub counters: Counters,
    /// The newest policy; the dispatcher sends it to the workers.
    pub policy: watch::Sender<Policy>,
    /// Rollouts the learner asked for, taken by the dispatcher.
    pub rollouts: Mutex<VecDeque<RolloutRequest>>,
    /// The checkpoint folder a restarted job resumes from.
    pub resume_from: Option<std::path::PathBuf>,
}

impl JobLink {
    pub fn new(id: String, spec: ResolvedSpec, resume_from: Option<std::path::PathBuf>) -> Self {
        let limiter = RateLimiter {
            ratio: spec.sac.update_to_data,
            learning_starts: spec.sac.learning_starts,
            tolerance: spec.sac.rate_tolerance,
            total_env_steps: spec.total_env_steps,
        };
        Self {
            id,
            limiter,
            counters: Counters { cap: AtomicU64::new(initial_cap(&spec)), ..Counters::default() },
            policy: watch::channel(Policy::default()).0,
            rollouts: Mutex::new(VecDeque::new()),
            spec,
            resume_from,
        }
    }

    /// Publishes a new policy.
    pub fn publish_policy(&self, policy: Policy) {
        self.policy.send_replace(policy);
    }

    pub fn request(&self, request: RolloutRequest) {
        lock(&self.rollouts).push_back(request);
    }
}

/// The first iteration's end for looped irl jobs; the whole budget otherwise.
pub fn initial_cap(spec: &ResolvedSpec) -> u64 {
    match spec.irl.as_ref().filter(|i| !i.algorithm.is_adversarial()) {
        Some(irl) => spec.sac.learning_starts + irl.sac_steps_per_iter,
        None => spec.total_env_steps,
    }
}

/// Locks a std mutex, recovering the data if a panicking thread poisoned it.
pub fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}
