//! What a job shares between its learner thread and the async side: counters,
//! the latest policy, pending evaluations and the event channel for watchers.

use super::rate_limiter::RateLimiter;
use super::spec::ResolvedSpec;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use stirl_proto::v1::{JobEvent, Progress};
use tokio::sync::{broadcast, watch};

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

pub struct JobRuntime {
    pub id: String,
    pub spec: ResolvedSpec,
    pub limiter: RateLimiter,
    pub counters: Counters,
    pub env: Mutex<Option<EnvInfo>>,
    pub policy: watch::Sender<Policy>,
    pub learner: Mutex<Option<std::sync::mpsc::Sender<LearnerMsg>>>,
    pub rollouts: Mutex<VecDeque<RolloutRequest>>,
    pub progress: Mutex<Progress>,
    pub events: broadcast::Sender<JobEvent>,
    /// Set when a describe task is out, so only one is sent.
    pub describing: Mutex<Option<u64>>,
    /// Why the job has not started yet, shown as its reason while it is queued.
    pub waiting: Mutex<String>,
    /// The checkpoint folder a restarted job resumes from.
    pub resume_from: Option<std::path::PathBuf>,
}

impl JobRuntime {
    pub fn new(id: String, spec: ResolvedSpec) -> Self {
        let limiter = RateLimiter {
            ratio: spec.sac.update_to_data,
            learning_starts: spec.sac.learning_starts,
            tolerance: spec.sac.rate_tolerance,
            total_env_steps: spec.total_env_steps,
        };
        let progress = Progress { total_env_steps: spec.total_env_steps, ..Default::default() };
        Self {
            id,
            limiter,
            counters: Counters { cap: AtomicU64::new(initial_cap(&spec)), ..Counters::default() },
            env: Mutex::new(None),
            policy: watch::channel(Policy::default()).0,
            learner: Mutex::new(None),
            rollouts: Mutex::new(VecDeque::new()),
            progress: Mutex::new(progress),
            events: broadcast::channel(256).0,
            describing: Mutex::new(None),
            waiting: Mutex::new(String::new()),
            spec,
            resume_from: None,
        }
    }

    /// A job picked up again from a checkpoint: the counters continue from it, so
    /// the dispatcher grants only the steps still missing.
    pub fn resumed(id: String, spec: ResolvedSpec, folder: std::path::PathBuf, state: &crate::learn::resume::ResumeState) -> Self {
        let mut job = Self::new(id, spec);
        job.counters.received.store(state.steps, Ordering::Relaxed);
        job.counters.updates.store(state.updates, Ordering::Relaxed);
        if let Some(irl) = job.spec.irl.as_ref().filter(|i| !i.algorithm.is_adversarial()) {
            job.counters.cap.store(initial_cap(&job.spec) + state.irl_iteration as u64 * irl.sac_steps_per_iter, Ordering::Relaxed);
        }
        let progress = Progress {
            env_steps: state.steps,
            updates: state.updates,
            eval_return: state.last_eval,
            eval_success_rate: state.last_success_rate,
            ..*lock(&job.progress)
        };
        *lock(&job.progress) = progress;
        job.resume_from = Some(folder);
        job
    }

    pub fn env_info(&self) -> Option<EnvInfo> {
        lock(&self.env).clone()
    }

    pub fn is_learning(&self) -> bool {
        lock(&self.learner).is_some()
    }

    /// Sends to the learner thread; false when it has stopped.
    pub fn to_learner(&self, msg: LearnerMsg) -> bool {
        lock(&self.learner).as_ref().is_some_and(|tx| tx.send(msg).is_ok())
    }

    pub fn received(&self) -> u64 {
        self.counters.received.load(Ordering::Relaxed)
    }

    /// Whether one more batch of `batch` steps may be granted now.
    pub fn may_grant(&self, batch: u64) -> bool {
        let c = &self.counters;
        let limiter = RateLimiter { total_env_steps: self.limiter.total_env_steps.min(c.cap.load(Ordering::Relaxed)), ..self.limiter };
        limiter.may_grant(c.received.load(Ordering::Relaxed), c.in_flight.load(Ordering::Relaxed), c.updates.load(Ordering::Relaxed), batch)
    }
}

/// The first iteration's end for looped irl jobs; the whole budget otherwise.
fn initial_cap(spec: &ResolvedSpec) -> u64 {
    match spec.irl.as_ref().filter(|i| !i.algorithm.is_adversarial()) {
        Some(irl) => spec.sac.learning_starts + irl.sac_steps_per_iter,
        None => spec.total_env_steps,
    }
}

/// Locks a std mutex, recovering the data if a panicking thread poisoned it.
pub fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}
