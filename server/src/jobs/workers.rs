//! Connected worker sessions, their leases and the tasks they hold.

use std::collections::{HashMap, HashSet};
use std::time::{Duration, Instant};
use stirl_proto::v1::{server_message::Msg, ServerMessage};
use tokio::sync::mpsc;

use crate::learn::link::RolloutRequest;

pub type Outbox = mpsc::Sender<Result<ServerMessage, tonic::Status>>;

/// A COLLECT task a worker is running.
#[derive(Debug, Clone)]
pub struct CollectTask {
    pub task_id: u64,
    pub job_id: String,
    pub batch_steps: u64,
    /// Env steps granted and not yet received.
    pub outstanding: u64,
    /// Next expected batch `seq`.
    pub next_seq: u64,
    /// Batches granted on this task so far: the least-served worker is credited first.
    pub granted: u64,
    /// The job has more than its share of workers: no new credits, so the worker
    /// runs dry and can move to a job with fewer.
    pub draining: bool,
}

#[derive(Debug)]
pub enum Pending {
    Describe {
        job_id: String,
    },
    /// A describe asked for outside any job (dataset import), answered through `reply`.
    Probe {
        reply: tokio::sync::oneshot::Sender<Result<crate::learn::link::EnvInfo, String>>,
    },
    /// An EVAL or TRAJECTORIES task; `received` counts trajectories so far.
    Rollout {
        job_id: String,
        request: RolloutRequest,
        received: u32,
    },
}

pub struct Worker {
    pub worker_id: String,
    pub incarnation: String,
    pub env_ids: HashSet<String>,
    pub max_envs: u32,
    pub outbox: Outbox,
    pub last_seen: Instant,
    pub collect: Option<CollectTask>,
    /// Describe and eval tasks sent and not yet answered, by task id.
    pub pending: HashMap<u64, Pending>,
    /// Newest policy version sent, per job.
    pub sent_versions: HashMap<String, u64>,
}

impl Worker {
    /// A worker that makes `env` and sends into `outbox`, as the scheduling tests need.
    #[cfg(test)]
    pub fn for_test(env: &str, outbox: Outbox) -> Self {
        Self {
            worker_id: "w".into(),
            incarnation: "i".into(),
            env_ids: [env.to_string()].into(),
            max_envs: 1,
            outbox,
            last_seen: Instant::now(),
            collect: None,
            pending: HashMap::new(),
            sent_versions: HashMap::new(),
        }
    }

    /// Queues a message; false when the session is gone or too far behind.
    pub fn send(&self, msg: Msg) -> bool {
        self.outbox.try_send(Ok(ServerMessage { msg: Some(msg) })).is_ok()
    }

    pub fn has_eval(&self) -> bool {
        self.pending.values().any(|p| matches!(p, Pending::Rollout { .. }))
    }
}

/// Session id → worker. A session id is unique per connection.
#[derive(Default)]
pub struct WorkerPool {
    pub workers: HashMap<u64, Worker>,
    next_session: u64,
    next_task: u64,
}

/// What a worker held when its lease ran out.
pub struct Expired {
    pub worker: Worker,
    pub idle: Duration,
}

impl WorkerPool {
    pub fn add(&mut self, worker: Worker) -> u64 {
        self.next_session += 1;
        self.workers.insert(self.next_session, worker);
        self.next_session
    }

    pub fn task_id(&mut self) -> u64 {
        self.next_task += 1;
        self.next_task
    }

    pub fn touch(&mut self, session: u64) {
        if let Some(w) = self.workers.get_mut(&session) {
            w.last_seen = Instant::now();
        }
    }

    /// Removes and returns every worker not heard from within `lease`.
    pub fn expire(&mut self, lease: Duration, now: Instant) -> Vec<Expired> {
        let dead: Vec<u64> = self.workers.iter().filter(|(_, w)| now.duration_since(w.last_seen) > lease).map(|(&s, _)| s).collect();
        dead.into_iter().filter_map(|s| self.workers.remove(&s)).map(|worker| Expired { idle: now.duration_since(worker.last_seen), worker }).collect()
    }

    pub fn connected(&self) -> usize {
        self.workers.len()
    }

    /// Every env id some connected worker can make.
    pub fn known_envs(&self) -> HashSet<&str> {
        self.workers.values().flat_map(|w| w.env_ids.iter().map(String::as_str)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn worker() -> Worker {
        Worker::for_test("Hopper-v5", mpsc::channel(1).0)
    }

    #[test]
    fn leases_expire_only_after_the_timeout() {
        let mut pool = WorkerPool::default();
        let a = pool.add(worker());
        let b = pool.add(worker());
        let later = Instant::now() + Duration::from_millis(600);
        pool.workers.get_mut(&b).unwrap().last_seen = later;
        let gone = pool.expire(Duration::from_millis(500), later);
        assert_eq!(gone.len(), 1);
        assert!(gone[0].idle >= Duration::from_millis(600));
        assert!(!pool.workers.contains_key(&a) && pool.workers.contains_key(&b));
        assert!(pool.known_envs().contains("Hopper-v5"));
    }
}
