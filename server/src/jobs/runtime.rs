//! What a job shares between its learner thread and the async side: counters,
//! the latest policy, pending evaluations and the event channel for watchers.

use super::rate_limiter::RateLimiter;
use super::spec::RlSpec;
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

/// An evaluation the learner asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalRequest {
    pub policy_version: u64,
    pub episodes: u32,
    pub seed: u64,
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
}

/// Messages into a learner thread.
#[derive(Debug)]
pub enum LearnerMsg {
    Batch(DecodedBatch),
    Eval(EvalOutcome),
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
}

pub struct JobRuntime {
    pub id: String,
    pub spec: RlSpec,
    pub limiter: RateLimiter,
    pub counters: Counters,
    pub env: Mutex<Option<EnvInfo>>,
    pub policy: watch::Sender<Policy>,
    pub learner: Mutex<Option<std::sync::mpsc::Sender<LearnerMsg>>>,
    pub evals: Mutex<VecDeque<EvalRequest>>,
    pub progress: Mutex<Progress>,
    pub events: broadcast::Sender<JobEvent>,
    /// Set when a describe task is out, so only one is sent.
    pub describing: Mutex<Option<u64>>,
}

impl JobRuntime {
    pub fn new(id: String, spec: RlSpec) -> Self {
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
            spec,
            counters: Counters::default(),
            env: Mutex::new(None),
            policy: watch::channel(Policy::default()).0,
            learner: Mutex::new(None),
            evals: Mutex::new(VecDeque::new()),
            progress: Mutex::new(progress),
            events: broadcast::channel(256).0,
            describing: Mutex::new(None),
        }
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
        self.limiter.may_grant(c.received.load(Ordering::Relaxed), c.in_flight.load(Ordering::Relaxed), c.updates.load(Ordering::Relaxed), batch)
    }
}

/// Locks a std mutex, recovering the data if a panicking thread poisoned it.
pub fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}
