//! What the async side of the server keeps per active job: its [`JobLink`] with
//! the learner, the learner's channel, the env a worker described, progress and
//! the event channel for watchers.

use crate::learn::link::{initial_cap, lock, EnvInfo, JobLink, LearnerMsg};
use crate::learn::rate_limiter::RateLimiter;
use crate::spec::ResolvedSpec;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use stirl_proto::v1::{JobEvent, Progress};
use tokio::sync::broadcast;

pub struct JobRuntime {
    /// What the learner thread shares; the runtime derefs to it.
    pub link: Arc<JobLink>,
    pub env: Mutex<Option<EnvInfo>>,
    pub learner: Mutex<Option<std::sync::mpsc::Sender<LearnerMsg>>>,
    pub progress: Mutex<Progress>,
    pub events: broadcast::Sender<JobEvent>,
    /// Set when a describe task is out, so only one is sent.
    pub describing: Mutex<Option<u64>>,
    /// Why the job has not started yet, shown as its reason while it is queued.
    pub waiting: Mutex<String>,
    /// When the job was submitted (ms since the Unix epoch): the dispatcher serves
    /// the oldest job first among those with the fewest workers.
    pub submitted_ms: i64,
}

impl std::ops::Deref for JobRuntime {
    type Target = JobLink;
    fn deref(&self) -> &JobLink {
        &self.link
    }
}

impl JobRuntime {
    pub fn new(id: String, spec: ResolvedSpec, submitted_ms: i64) -> Self {
        Self::with_link(JobLink::new(id, spec, None), submitted_ms)
    }

    fn with_link(link: JobLink, submitted_ms: i64) -> Self {
        let progress = Progress { total_env_steps: link.spec.total_env_steps, ..Default::default() };
        Self {
            link: Arc::new(link),
            env: Mutex::new(None),
            learner: Mutex::new(None),
            progress: Mutex::new(progress),
            events: broadcast::channel(256).0,
            describing: Mutex::new(None),
            waiting: Mutex::new(String::new()),
            submitted_ms,
        }
    }

    /// A job picked up again from a checkpoint: the counters continue from it, so
    /// the dispatcher grants only the steps still missing.
    pub fn resumed(id: String, spec: ResolvedSpec, submitted_ms: i64, folder: std::path::PathBuf, state: &crate::learn::resume::ResumeState) -> Self {
        let job = Self::with_link(JobLink::new(id, spec, Some(folder)), submitted_ms);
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
