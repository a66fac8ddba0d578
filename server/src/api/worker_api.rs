//! `stirl.v1.WorkerService`: one bidirectional session per worker process.

use super::batch;
use crate::jobs::runtime::JobRuntime;
use crate::jobs::service::Service;
use crate::jobs::workers::{Pending, Worker};
use crate::learn::link::{lock, EnvInfo, EvalOutcome, LearnerMsg, RolloutKind};
use crate::store::job_state::JobState;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};
use stirl_proto::v1::worker_service_server::WorkerService;
use stirl_proto::v1::{
    server_message, worker_message, EnvDescription, EvalResult, Rejected, ServerMessage, TaskFailed, Trajectory, TransitionBatch, Welcome, WorkerMessage,
};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};

/// How long a new session may take to say hello.
const HELLO_TIMEOUT: Duration = Duration::from_secs(10);
/// Outgoing messages buffered per session before the dispatcher skips it.
const OUTBOX: usize = 64;

pub struct WorkerApi {
    pub service: Arc<Service>,
}

#[tonic::async_trait]
impl WorkerService for WorkerApi {
    type SessionStream = ReceiverStream<Result<ServerMessage, Status>>;

    async fn session(&self, req: Request<Streaming<WorkerMessage>>) -> Result<Response<Self::SessionStream>, Status> {
        let mut inbound = req.into_inner();
        let first = tokio::time::timeout(HELLO_TIMEOUT, inbound.message())
            .await
            .map_err(|_| Status::deadline_exceeded("no Hello within 10 s of opening the session"))??;
        let Some(WorkerMessage { msg: Some(worker_message::Msg::Hello(hello)) }) = first else {
            return Err(Status::invalid_argument("the first message of a session must be Hello"));
        };
        if hello.protocol_version != stirl_proto::PROTOCOL_VERSION {
            return Err(Status::failed_precondition(format!(
                "worker speaks protocol version {} but this server speaks {}; upgrade the older side",
                hello.protocol_version,
                stirl_proto::PROTOCOL_VERSION
            )));
        }
        let cfg = &self.service.config;
        let (tx, rx) = mpsc::channel(OUTBOX);
        let welcome =
            Welcome { heartbeat_ms: cfg.heartbeat.as_millis() as u32, lease_ms: cfg.lease.as_millis() as u32, max_message_bytes: cfg.max_message_bytes as u32 };
        tx.send(Ok(ServerMessage { msg: Some(server_message::Msg::Welcome(welcome)) })).await.map_err(|_| Status::cancelled("worker went away"))?;
        if let Err(e) = self.service.registry.worker_seen(&hello.worker_id, &hello.incarnation, hello.env_ids.len()) {
            tracing::warn!("cannot record worker {}: {e}", hello.worker_id);
        }
        tracing::info!(worker = %hello.worker_id, incarnation = %hello.incarnation, envs = hello.env_ids.len(), "worker connected");
        let worker = Worker {
            worker_id: hello.worker_id,
            incarnation: hello.incarnation,
            env_ids: hello.env_ids.into_iter().collect(),
            max_envs: hello.max_envs,
            outbox: tx,
            last_seen: Instant::now(),
            collect: None,
            pending: Default::default(),
            sent_versions: Default::default(),
        };
        let session = lock(&self.service.pool).add(worker);
        self.service.wake.notify_one();
        tokio::spawn(serve_session(self.service.clone(), session, inbound));
        Ok(Response::new(ReceiverStream::new(rx)))
    }
}

async fn serve_session(service: Arc<Service>, session: u64, mut inbound: Streaming<WorkerMessage>) {
    loop {
        match inbound.message().await {
            Ok(Some(WorkerMessage { msg: Some(msg) })) => {
                lock(&service.pool).touch(session);
                handle(&service, session, msg);
            }
            Ok(Some(WorkerMessage { msg: None })) => reject(&service, session, 0, "empty worker message".into()),
            Ok(None) => break,
            Err(status) => {
                tracing::info!(session, "worker stream error: {}", status.message());
                // End the worker's side of the session with the reason, not a bare close.
                if let Some(w) = lock(&service.pool).workers.get(&session) {
                    let _ = w.outbox.try_send(Err(tonic::Status::invalid_argument(format!("cannot read the worker's message: {}", status.message()))));
                }
                break;
            }
        }
    }
    // The lease, not the stream, decides when the worker's tasks go back to the queue.
    if let Some(w) = lock(&service.pool).workers.get(&session) {
        tracing::info!(worker = %w.worker_id, incarnation = %w.incarnation, "worker session ended; its lease runs out in {} ms", service.config.lease.as_millis());
    }
}

fn handle(service: &Arc<Service>, session: u64, msg: worker_message::Msg) {
    use worker_message::Msg;
    match msg {
        Msg::Heartbeat(_) => {}
        Msg::Hello(_) => reject(service, session, 0, "Hello is only valid as the first message".into()),
        Msg::EnvDescription(d) => on_description(service, session, d),
        Msg::Batch(b) => on_batch(service, session, b),
        Msg::EvalResult(r) => on_eval(service, session, r),
        Msg::TaskFailed(f) => on_task_failed(service, session, f),
        Msg::Trajectory(t) => on_trajectory(service, session, t),
    }
}

fn reject(service: &Service, session: u64, task_id: u64, reason: String) {
    let pool = lock(&service.pool);
    if let Some(w) = pool.workers.get(&session) {
        tracing::warn!(worker = %w.worker_id, task_id, "refused worker message: {reason}");
        w.send(server_message::Msg::Rejected(Rejected { task_id, reason }));
    }
}

fn take_pending(service: &Service, session: u64, task_id: u64) -> Option<(String, Pending)> {
    let mut pool = lock(&service.pool);
    let w = pool.workers.get_mut(&session)?;
    let p = w.pending.remove(&task_id)?;
    Some((w.worker_id.clone(), p))
}

fn on_description(service: &Arc<Service>, session: u64, d: EnvDescription) {
    let info = EnvInfo { obs_dim: d.obs_dim, act_dim: d.act_dim, max_episode_steps: d.max_episode_steps };
    let (worker, job_id) = match take_pending(service, session, d.task_id) {
        Some((_, Pending::Probe { reply })) => {
            let _ = reply.send(Ok(info));
            return;
        }
        Some((worker, Pending::Describe { job_id })) => (worker, job_id),
        _ => return reject(service, session, d.task_id, format!("no describe task {} is pending on this worker", d.task_id)),
    };
    let Some(job) = service.active_job(&job_id) else { return };
    *lock(&job.describing) = None;
    let problem = if d.obs_dim == 0 || d.act_dim == 0 {
        Some(format!("env `{}` reports obs_dim {} and act_dim {}; both must be at least 1", d.env_id, d.obs_dim, d.act_dim))
    } else if d.act_low.len() != d.act_dim as usize || d.act_high.len() != d.act_dim as usize {
        Some(format!("env `{}` reports action bounds of the wrong length", d.env_id))
    } else {
        None
    };
    match problem {
        Some(p) => service.finish(&job_id, JobState::Failed, &format!("worker {worker}: {p}")),
        None if job.env_info().is_none() => service.start_learning(&job, info),
        None => {}
    }
}

fn on_batch(service: &Arc<Service>, session: u64, b: TransitionBatch) {
    let Some(job) = service.active_job(&b.job_id) else {
        return reject(service, session, b.task_id, format!("job `{}` is not running", b.job_id));
    };
    let Some(env) = job.env_info() else {
        return reject(service, session, b.task_id, format!("job `{}` has not started learning", b.job_id));
    };
    let size = prost::Message::encoded_len(&b);
    let limit = service.config.max_message_bytes;
    let decoded = batch::decode(&b, &env).map_err(|e| e.to_string());
    let accepted = {
        let mut pool = lock(&service.pool);
        let Some(w) = pool.workers.get_mut(&session) else { return };
        let Some(task) = w.collect.as_mut().filter(|t| t.task_id == b.task_id && t.job_id == b.job_id) else {
            drop(pool);
            return reject(service, session, b.task_id, format!("task {} is not this worker's current collect task", b.task_id));
        };
        let claimed = (b.n as u64).clamp(1, task.batch_steps).min(task.outstanding);
        let result = match decoded {
            _ if size > limit => Err(format!("batch of {size} bytes is over the {limit}-byte limit the server announced; split it")),
            _ if b.seq != task.next_seq => Err(format!("batch seq {} is not the expected {} (duplicate or out of order)", b.seq, task.next_seq)),
            _ if b.n as u64 > task.outstanding => Err(format!("batch has {} transitions but only {} were granted", b.n, task.outstanding)),
            r => r,
        };
        // A refused batch still used up its credit, so the worker is not left waiting,
        // and its sequence number, which the worker has moved past.
        task.outstanding -= claimed;
        job.counters.in_flight.fetch_sub(claimed, Ordering::Relaxed);
        if b.seq == task.next_seq {
            task.next_seq += 1;
        }
        result
    };
    service.wake.notify_one();
    match accepted {
        Ok(d) => accept(&job, d),
        Err(reason) => {
            service.metrics.batches_rejected.with_label_values(&["invalid"]).inc();
            reject(service, session, b.task_id, reason);
        }
    }
}

fn accept(job: &JobRuntime, d: crate::learn::link::DecodedBatch) {
    let n = d.n as u64;
    if job.to_learner(LearnerMsg::Batch(d)) {
        job.counters.received.fetch_add(n, Ordering::Relaxed);
    } else {
        tracing::debug!(job = %job.id, "dropping a batch for a stopped learner");
    }
}

fn on_eval(service: &Arc<Service>, session: u64, r: EvalResult) {
    let Some((worker, Pending::Rollout { job_id, request, .. })) =
        take_pending(service, session, r.task_id).filter(|(_, p)| matches!(p, Pending::Rollout { request, .. } if request.kind == RolloutKind::Eval))
    else {
        return reject(service, session, r.task_id, format!("no eval task {} is pending on this worker", r.task_id));
    };
    let Some(job) = service.active_job(&job_id) else { return };
    let problem = if r.returns.len() != request.episodes as usize || r.lengths.len() != r.returns.len() {
        Some(format!("eval result has {} returns and {} lengths, expected {}", r.returns.len(), r.lengths.len(), request.episodes))
    } else if r.returns.iter().any(|x| !x.is_finite()) {
        Some("eval result holds a non-finite return".to_string())
    } else if r.policy_version != request.policy.version {
        // It would be logged and checkpointed as the step the asked-for policy was taken at.
        Some(format!("eval result is for policy v{}, the task asked for v{}", r.policy_version, request.policy.version))
    } else if !r.successes.is_empty() && r.successes.len() != r.returns.len() {
        Some("eval result has a success flag count that differs from its episodes".to_string())
    } else if !r.reached.is_empty() && r.reached.len() != r.returns.len() {
        Some("eval result has a reached flag count that differs from its episodes".to_string())
    } else {
        None
    };
    if let Some(p) = problem {
        // Ask another worker rather than trusting this one.
        lock(&job.rollouts).push_front(request);
        return reject(service, session, r.task_id, format!("{p} (from worker {worker}; the eval is re-queued)"));
    }
    job.to_learner(LearnerMsg::Eval(EvalOutcome {
        policy_version: r.policy_version,
        returns: r.returns,
        lengths: r.lengths,
        successes: r.successes,
        reached: r.reached,
    }));
}

fn on_trajectory(service: &Arc<Service>, session: u64, t: Trajectory) {
    // The task stays pending until its last episode arrives.
    let found = {
        let mut pool = lock(&service.pool);
        let Some(w) = pool.workers.get_mut(&session) else { return };
        match w.pending.get_mut(&t.task_id) {
            Some(Pending::Rollout { job_id, request, received }) if matches!(request.kind, RolloutKind::Trajectories { .. }) => {
                *received += 1;
                let done = *received >= request.episodes;
                let found = (job_id.clone(), request.clone(), done);
                if done {
                    w.pending.remove(&t.task_id);
                }
                Some(found)
            }
            _ => None,
        }
    };
    let Some((job_id, request, _done)) = found else {
        return reject(service, session, t.task_id, format!("no trajectories task {} is pending on this worker", t.task_id));
    };
    let Some(job) = service.active_job(&job_id) else { return };
    let Some(env) = job.env_info() else { return };
    let horizon = match request.kind {
        RolloutKind::Trajectories { horizon, .. } => horizon,
        RolloutKind::Eval => unreachable!("matched above"),
    };
    match batch::decode_episode(&t, &env, horizon) {
        Ok(e) => {
            job.to_learner(LearnerMsg::Episode(e));
        }
        Err(e) => {
            lock(&job.rollouts).push_front(request);
            reject(service, session, t.task_id, format!("{e} (the trajectories task is re-queued)"));
        }
    }
}

fn on_task_failed(service: &Arc<Service>, session: u64, f: TaskFailed) {
    let (worker, pending) = match take_pending(service, session, f.task_id) {
        Some((w, p)) => (w, Some(p)),
        None => {
            let mut pool = lock(&service.pool);
            let Some(w) = pool.workers.get_mut(&session) else { return };
            let Some(task) = w.collect.take_if(|t| t.task_id == f.task_id) else { return };
            if let Some(job) = service.active_job(&task.job_id) {
                job.counters.in_flight.fetch_sub(task.outstanding, Ordering::Relaxed);
            }
            let worker = w.worker_id.clone();
            drop(pool);
            let reason = format!("collect task failed on worker {worker}: {}", f.error);
            return service.finish(&task.job_id, JobState::Failed, &reason);
        }
    };
    let (job_id, what) = match pending {
        Some(Pending::Probe { reply }) => {
            let _ = reply.send(Err(format!("worker {worker} could not make the env: {}", f.error)));
            return;
        }
        Some(Pending::Describe { job_id }) => (job_id, "could not make the env"),
        Some(Pending::Rollout { job_id, .. }) => (job_id, "evaluation failed"),
        None => return,
    };
    service.finish(&job_id, JobState::Failed, &format!("worker {worker} {what}: {}", f.error));
}
