//! The dispatcher: one loop that expires leases and hands out every task, credit
//! and policy update. Keeping all scheduling decisions here, under one lock of
//! the worker pool, makes them easy to reason about.

use super::runtime::JobRuntime;
use super::service::Service;
use super::workers::{CollectTask, Pending, Worker, WorkerPool};
use crate::learn::link::{lock, Policy, RolloutKind};
use crate::spec::JobKind;
use crate::store::job_state::JobState;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};
use stirl_proto::v1::{server_message::Msg, Assign, Credits, PolicyUpdate, TaskKind};

/// Batches a worker may have granted at once: one being collected, one queued,
/// so a worker never idles waiting for its next credit.
const CREDIT_WINDOW: u64 = 2;
const TICK: Duration = Duration::from_millis(20);

pub async fn run(service: Arc<Service>, mut shutdown: tokio::sync::watch::Receiver<bool>) {
    loop {
        dispatch(&service);
        tokio::select! {
            _ = service.wake.notified() => {}
            _ = tokio::time::sleep(TICK) => {}
            _ = shutdown.changed() => return,
        }
    }
}

/// One scheduling pass.
pub fn dispatch(service: &Arc<Service>) {
    let jobs = service.active_jobs();
    let mut pool = lock(&service.pool);
    expire_leases(service, &mut pool, &jobs);
    let unmakeable = describe_envs(&mut pool, &jobs);
    assign_collectors(&mut pool, &jobs);
    feed_collectors(&mut pool, &jobs);
    assign_rollouts(&mut pool, &jobs);
    service.metrics.workers_connected.set(pool.connected() as i64);
    drop(pool);
    for (id, env) in unmakeable {
        service.finish(&id, JobState::Failed, &format!("no connected worker can make `{env}`; start a worker that has it, then submit again"));
    }
}

fn expire_leases(service: &Service, pool: &mut WorkerPool, jobs: &[Arc<JobRuntime>]) {
    for gone in pool.expire(service.config.lease, Instant::now()) {
        let w = gone.worker;
        // Tell the session why it ends, if it still listens (a stalled worker does).
        let _ = w
            .outbox
            .try_send(Err(tonic::Status::deadline_exceeded(format!("worker lease expired after {} ms without a heartbeat; reconnect", gone.idle.as_millis()))));
        tracing::warn!(
            worker = %w.worker_id, incarnation = %w.incarnation,
            "worker lease expired after {} ms without a heartbeat; returning its tasks to the queue",
            gone.idle.as_millis()
        );
        if let Some(task) = w.collect {
            if let Some(job) = find(jobs, &task.job_id) {
                job.counters.in_flight.fetch_sub(task.outstanding, Ordering::Relaxed);
            }
        }
        for (_, pending) in w.pending {
            match pending {
                Pending::Describe { job_id } => {
                    if let Some(job) = find(jobs, &job_id) {
                        *lock(&job.describing) = None;
                    }
                }
                // Dropping the reply tells the waiting import that the worker went away.
                Pending::Probe { .. } => {}
                Pending::Rollout { job_id, request, .. } => {
                    if let Some(job) = find(jobs, &job_id) {
                        lock(&job.rollouts).push_front(request);
                    }
                }
            }
        }
    }
}

fn find<'a>(jobs: &'a [Arc<JobRuntime>], id: &str) -> Option<&'a Arc<JobRuntime>> {
    jobs.iter().find(|j| j.id == id)
}

/// Asks a worker that can make each new job's env for its dimensions. A job
/// whose env no worker can make waits while none is connected (workers may join
/// later) and is returned, as `(job id, env)`, to be failed once some are.
fn describe_envs(pool: &mut WorkerPool, jobs: &[Arc<JobRuntime>]) -> Vec<(String, String)> {
    let mut unmakeable = Vec::new();
    for job in jobs.iter().filter(|j| j.env_info().is_none()) {
        if lock(&job.describing).is_some() {
            continue;
        }
        let task_id = pool.task_id();
        let connected = pool.connected();
        let Some(w) = pool.workers.values_mut().find(|w| w.env_ids.contains(&job.spec.env)) else {
            if connected == 0 {
                *lock(&job.waiting) = format!("waiting for a worker that can make `{}`", job.spec.env);
            } else {
                unmakeable.push((job.id.clone(), job.spec.env.clone()));
            }
            continue;
        };
        lock(&job.waiting).clear();
        let assign = Assign { task_id, job_id: job.id.clone(), kind: TaskKind::Describe as i32, env_id: job.spec.env.clone(), ..Default::default() };
        if w.send(Msg::Assign(assign)) {
            w.pending.insert(task_id, Pending::Describe { job_id: job.id.clone() });
            *lock(&job.describing) = Some(task_id);
        }
    }
    unmakeable
}

/// Gives every idle worker to the learning job with the fewest workers. A worker
/// whose job has two or more workers more than another job it could serve is
/// drained (no new credits) and moves once its granted batches are in.
fn assign_collectors(pool: &mut WorkerPool, jobs: &[Arc<JobRuntime>]) {
    let learning: Vec<&Arc<JobRuntime>> =
        jobs.iter().filter(|j| j.spec.kind != JobKind::Collect && j.is_learning() && j.received() < j.spec.total_env_steps).collect();
    let count = |pool: &WorkerPool, id: &str| pool.workers.values().filter(|w| w.collect.as_ref().is_some_and(|c| c.job_id == id)).count();
    let sessions: Vec<u64> = pool.workers.keys().copied().collect();
    for session in sessions {
        let w = &pool.workers[&session];
        let current = w.collect.as_ref().map(|c| (c.job_id.clone(), c.outstanding));
        let candidates: Vec<&&Arc<JobRuntime>> = learning
            .iter()
            .filter(|j| w.env_ids.contains(&j.spec.env))
            .filter(|j| j.spec.rollout.max_workers == 0 || count(pool, &j.id) < j.spec.rollout.max_workers as usize)
            .collect();
        // The fewest workers first, then the oldest job: with more jobs than workers a
        // job waits only for those submitted before it, never for newer ones.
        let Some(best) = candidates.iter().min_by_key(|j| (count(pool, &j.id), j.submitted_ms, j.id.clone())) else { continue };
        let (movable, surplus) = match &current {
            None => (true, false),
            Some((job_id, _)) if !learning.iter().any(|j| &j.id == job_id) => (true, false),
            Some((job_id, outstanding)) => {
                let surplus = job_id != &best.id && count(pool, job_id) > count(pool, &best.id) + 1;
                (surplus && *outstanding == 0, surplus)
            }
        };
        if let Some(task) = pool.workers.get_mut(&session).and_then(|w| w.collect.as_mut()) {
            task.draining = surplus;
        }
        if movable {
            let task_id = pool.task_id();
            start_collect(pool.workers.get_mut(&session).expect("listed above"), best, task_id);
        }
    }
}

fn start_collect(w: &mut Worker, job: &JobRuntime, task_id: u64) {
    if let Some(old) = w.collect.take() {
        tracing::debug!(worker = %w.worker_id, from = %old.job_id, to = %job.id, "moving worker");
    }
    let assign = Assign {
        task_id,
        job_id: job.id.clone(),
        kind: TaskKind::Collect as i32,
        env_id: job.spec.env.clone(),
        seed: job.spec.seed.wrapping_add(task_id * 1_000),
        num_envs: job.spec.rollout.envs_per_worker.min(w.max_envs.max(1)),
        batch_steps: job.spec.rollout.batch_steps,
        horizon: job.spec.horizon,
        noise_correlation: job.spec.sac.noise_correlation,
        ..Default::default()
    };
    if w.send(Msg::Assign(assign)) {
        w.collect = Some(CollectTask {
            task_id,
            job_id: job.id.clone(),
            batch_steps: job.spec.rollout.batch_steps as u64,
            outstanding: 0,
            next_seq: 0,
            granted: 0,
            draining: false,
        });
    }
}

/// Sends collecting workers their job's newest policy, then credits as the rate
/// limiter allows: one batch per worker per round, least-served worker first, so
/// that when the limiter admits only a few batches they spread over all workers.
fn feed_collectors(pool: &mut WorkerPool, jobs: &[Arc<JobRuntime>]) {
    let mut collectors: Vec<(&mut Worker, &Arc<JobRuntime>)> = pool
        .workers
        .values_mut()
        .filter_map(|w| {
            let job = find(jobs, &w.collect.as_ref()?.job_id)?;
            Some((w, job))
        })
        .collect();
    for (w, job) in collectors.iter_mut() {
        send_policy(w, job);
    }
    let wants_credit = |w: &Worker, job: &JobRuntime| {
        w.collect.as_ref().is_some_and(|t| !t.draining && t.outstanding < CREDIT_WINDOW * t.batch_steps && job.may_grant(t.batch_steps))
    };
    loop {
        collectors.retain(|(w, job)| wants_credit(w, job));
        if collectors.is_empty() {
            return;
        }
        collectors.sort_by_key(|(w, _)| w.collect.as_ref().map(|t| (t.outstanding, t.granted)));
        // A worker whose outbox is full leaves the round (and gets credits next pass).
        collectors.retain_mut(|(w, job)| {
            let Some(task) = w.collect.as_mut() else { return false };
            if !job.may_grant(task.batch_steps) || w.outbox.try_send(Ok(credit(task.task_id))).is_err() {
                return false;
            }
            task.outstanding += task.batch_steps;
            task.granted += 1;
            job.counters.in_flight.fetch_add(task.batch_steps, Ordering::Relaxed);
            true
        });
    }
}

fn credit(task_id: u64) -> stirl_proto::v1::ServerMessage {
    stirl_proto::v1::ServerMessage { msg: Some(Msg::Credits(Credits { task_id, batches: 1 })) }
}

fn send_policy(w: &mut Worker, job: &JobRuntime) {
    let policy = job.policy.borrow().clone();
    let sent = w.sent_versions.get(&job.id).copied();
    if sent.is_some_and(|v| v >= policy.version) {
        return;
    }
    let update = PolicyUpdate { job_id: job.id.clone(), version: policy.version, weights: policy.weights.as_ref().clone() };
    if w.send(Msg::Policy(update)) {
        w.sent_versions.insert(job.id.clone(), policy.version);
    }
}

/// A rollout runs the version it asked for. When that is older than the newest the
/// worker was sent (a request re-queued after its worker died), the worker gets that
/// version too; it keeps a few versions per job and runs the exact one it is assigned.
/// Version 0 needs no weights: it means uniformly random actions.
fn send_requested_policy(w: &mut Worker, job: &JobRuntime, policy: &Policy) {
    if policy.version == 0 || w.sent_versions.get(&job.id) == Some(&policy.version) {
        return;
    }
    w.send(Msg::Policy(PolicyUpdate { job_id: job.id.clone(), version: policy.version, weights: policy.weights.as_ref().clone() }));
}

fn assign_rollouts(pool: &mut WorkerPool, jobs: &[Arc<JobRuntime>]) {
    for job in jobs {
        loop {
            let Some(request) = lock(&job.rollouts).front().cloned() else { break };
            let task_id = pool.task_id();
            // Prefer a worker already collecting for this job: it has the envs made.
            let mut able: Vec<&mut Worker> = pool.workers.values_mut().filter(|w| w.env_ids.contains(&job.spec.env) && !w.has_eval()).collect();
            able.sort_by_key(|w| w.collect.as_ref().is_none_or(|c| c.job_id != job.id));
            let Some(w) = able.into_iter().next() else { break };
            send_policy(w, job);
            send_requested_policy(w, job, &request.policy);
            let (kind, horizon, deterministic) = match request.kind {
                RolloutKind::Eval => (TaskKind::Eval, 0, true),
                RolloutKind::Trajectories { deterministic, horizon } => (TaskKind::Trajectories, horizon, deterministic),
            };
            let assign = Assign {
                task_id,
                job_id: job.id.clone(),
                kind: kind as i32,
                env_id: job.spec.env.clone(),
                seed: request.seed,
                episodes: request.episodes,
                policy_version: request.policy.version,
                horizon,
                deterministic,
                ..Default::default()
            };
            if !w.send(Msg::Assign(assign)) {
                break;
            }
            w.pending.insert(task_id, Pending::Rollout { job_id: job.id.clone(), request, received: 0 });
            lock(&job.rollouts).pop_front();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::{parse_toml, resolve};

    /// A learning rl job on Pendulum-v1 submitted at `submitted_ms`; the receiver stands
    /// for its learner thread.
    fn learning_job(id: &str, submitted_ms: i64) -> (Arc<JobRuntime>, std::sync::mpsc::Receiver<crate::learn::link::LearnerMsg>) {
        let spec = resolve(&parse_toml("kind = \"rl\"\nenv = \"Pendulum-v1\"\n").unwrap(), None).unwrap();
        let job = Arc::new(JobRuntime::new(id.into(), spec, submitted_ms));
        let (tx, rx) = std::sync::mpsc::channel();
        *lock(&job.learner) = Some(tx);
        (job, rx)
    }

    /// With more jobs than workers, a job must not wait behind one submitted after it
    /// (job ids are random, so ordering by id let a late job jump the queue).
    #[test]
    fn a_free_worker_goes_to_the_oldest_job_whatever_the_ids() {
        let (older, _a) = learning_job("j-ffff", 1_000);
        let (newer, _b) = learning_job("j-0000", 2_000);
        let mut pool = WorkerPool::default();
        let (tx, _outbox) = tokio::sync::mpsc::channel(8);
        pool.add(Worker::for_test("Pendulum-v1", tx));
        assign_collectors(&mut pool, &[newer.clone(), older.clone()]);
        let [w] = pool.workers.values().collect::<Vec<_>>()[..] else { panic!("one worker") };
        assert_eq!(w.collect.as_ref().map(|c| c.job_id.as_str()), Some("j-ffff"));
        // A second worker then goes to the job that has none.
        let (tx2, _outbox2) = tokio::sync::mpsc::channel(8);
        pool.add(Worker::for_test("Pendulum-v1", tx2));
        assign_collectors(&mut pool, &[newer, older]);
        let mut held: Vec<_> = pool.workers.values().filter_map(|w| w.collect.as_ref().map(|c| c.job_id.clone())).collect();
        held.sort();
        assert_eq!(held, ["j-0000", "j-ffff"]);
    }
}
