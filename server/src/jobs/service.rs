//! The job service: the registry, the active jobs and the worker pool, and every
//! operation the gRPC layer exposes. All methods are synchronous and short.

use super::runtime::JobRuntime;
use super::workers::WorkerPool;
use crate::irl::frozen::{self, RewardCheckpoint, REWARD_FILE};
use crate::learn::collect::{self, CollectEnd};
use crate::learn::host::{HostError, LearnerHost};
use crate::learn::learner::{self, Outcome};
use crate::learn::link::{lock, EnvInfo, LearnerMsg};
use crate::metrics::prometheus::ServerMetrics;
use crate::spec::{self, JobKind, SpecError};
use crate::store::atomic::write_atomic;
use crate::store::job_state::JobState;
use crate::store::registry::{now_ms, ArtifactRow, JobRow, Registry, RegistryError};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use stirl_proto::v1::{Artifact, Job, JobEvent, JobSpec, Progress};
use tokio::sync::{broadcast, Notify};

#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error("invalid job spec: {0}")]
    InvalidSpec(#[from] SpecError),
    /// `context` names what was refused: "invalid job spec" or "invalid dataset".
    #[error("{context}: env: no connected worker can make `{env}`{hint}")]
    UnknownEnv { context: &'static str, env: String, hint: String },
    #[error("no job with id `{0}`")]
    NoSuchJob(String),
    #[error("no dataset with id `{0}` (see `stirl datasets list`)")]
    NoSuchDataset(String),
    #[error("invalid dataset: {0}")]
    InvalidDataset(String),
    #[error("cannot check env `{env}`: {problem}")]
    EnvProbe { env: String, problem: String },
    #[error("job `{0}` has no artifact `{1}`")]
    NoSuchArtifact(String, String),
    #[error("job `{id}` is already {state}")]
    AlreadyFinal { id: String, state: &'static str },
    #[error(transparent)]
    Registry(#[from] RegistryError),
    #[error("data folder: {0}")]
    Io(#[from] std::io::Error),
}

fn tempfile_path(dir: &std::path::Path, ext: &str) -> PathBuf {
    dir.join(format!(".import-{}.{ext}", uuid::Uuid::new_v4().simple()))
}

#[derive(Debug, Clone)]
pub struct ServiceConfig {
    pub data_dir: PathBuf,
    pub heartbeat: Duration,
    pub lease: Duration,
    pub max_message_bytes: usize,
    /// What one job's learner may allocate (`--max-job-memory`), in bytes.
    pub max_job_memory: u64,
}

pub struct Service {
    pub config: ServiceConfig,
    pub registry: Registry,
    pub metrics: ServerMetrics,
    jobs: Mutex<HashMap<String, Arc<JobRuntime>>>,
    pub pool: Mutex<WorkerPool>,
    /// Wakes the dispatcher when something it acts on changed.
    pub wake: Notify,
    learner_threads: Mutex<Vec<std::thread::JoinHandle<()>>>,
}

impl Service {
    pub fn open(config: ServiceConfig) -> Result<Arc<Self>, ServiceError> {
        std::fs::create_dir_all(config.data_dir.join("runs"))?;
        let registry = Registry::open(&config.data_dir.join("registry.sqlite"))?;
        let service = Arc::new(Self {
            config,
            registry,
            metrics: ServerMetrics::new(),
            jobs: Mutex::new(HashMap::new()),
            pool: Mutex::new(WorkerPool::default()),
            wake: Notify::new(),
            learner_threads: Mutex::new(Vec::new()),
        });
        for row in service.registry.unfinished_jobs()? {
            if let Err(reason) = service.pick_up(&row) {
                tracing::warn!(job = %row.id, "cannot pick the job up again: {reason}");
                service.set_state(&row.id, JobState::Failed, &format!("the server restarted and could not resume the job: {reason}"))?;
            }
        }
        Ok(service)
    }

    /// Queues a job the server was running (or holding) when it stopped: from its
    /// newest checkpoint when it has one, else from the start.
    fn pick_up(&self, row: &JobRow) -> Result<(), String> {
        let wire: JobSpec = serde_json::from_str(&row.spec_json).map_err(|e| format!("stored spec: {e}"))?;
        let lookup = |id: &str| self.registry.dataset(id).ok().flatten();
        let spec = spec::resolve(&wire, Some(&lookup)).map_err(|e| e.to_string())?;
        let folder = (spec.kind != JobKind::Collect).then(|| crate::learn::resume::latest(&self.run_dir(&row.id))).flatten();
        let runtime = match folder {
            Some(folder) => {
                let state = crate::learn::resume::read_state(&folder).map_err(|e| e.to_string())?;
                tracing::info!(job = %row.id, env_steps = state.steps, "resuming from {}", folder.display());
                JobRuntime::resumed(row.id.clone(), spec, row.created_ms, folder, &state)
            }
            None => {
                tracing::info!(job = %row.id, "restarting from the beginning (no checkpoint yet)");
                JobRuntime::new(row.id.clone(), spec, row.created_ms)
            }
        };
        lock(&self.jobs).insert(row.id.clone(), Arc::new(runtime));
        Ok(())
    }

    pub fn run_dir(&self, id: &str) -> PathBuf {
        self.config.data_dir.join("runs").join(id)
    }

    /// A checkpoint folder of `job` holding `file`: the named folder, or the job's best.
    /// Errors start with the spec field they concern (`job: …` or `checkpoint: …`).
    /// Errors name the part at fault as their field: `job` or `checkpoint`.
    pub fn checkpoint_dir(&self, job: &str, folder: Option<&str>, file: &str) -> Result<PathBuf, SpecError> {
        let refuse = |field: &str, problem: String| SpecError { field: field.into(), problem };
        if job.is_empty() || job.contains(['/', '\\']) || job.contains("..") {
            return Err(refuse("job", format!("`{job}` is not a job id")));
        }
        let checkpoints = self.run_dir(job).join("checkpoints");
        let folder = match folder {
            Some(f) => f.to_string(),
            None => std::fs::read_to_string(checkpoints.join("best.txt"))
                .map(|s| s.trim().to_string())
                .map_err(|_| refuse("job", format!("job `{job}` has no evaluated checkpoint yet")))?,
        };
        let dir = checkpoints.join(&folder);
        if folder.contains(['/', '\\']) || folder.contains("..") || !dir.join(file).is_file() {
            return Err(refuse("checkpoint", format!("job `{job}` has no checkpoint `{folder}` with {file}")));
        }
        Ok(dir)
    }

    /// Jobs that are queued or running in this process.
    pub fn active_jobs(&self) -> Vec<Arc<JobRuntime>> {
        let mut jobs: Vec<_> = lock(&self.jobs).values().cloned().collect();
        jobs.sort_by(|a, b| a.id.cmp(&b.id));
        jobs
    }

    pub fn active_job(&self, id: &str) -> Option<Arc<JobRuntime>> {
        lock(&self.jobs).get(id).cloned()
    }

    /// Validates and queues a job. `target` is the env's description, needed (and
    /// given by the API) for transfer jobs, whose reward must fit it.
    pub fn submit(&self, wire: &JobSpec, target: Option<&EnvInfo>) -> Result<Job, ServiceError> {
        let lookup = |id: &str| self.registry.dataset(id).ok().flatten();
        let spec = spec::resolve(wire, Some(&lookup))?;
        self.check_env(&spec.env, "invalid job spec")?;
        // The env's widths are known here for transfer jobs only; 1 is a lower bound
        // for the rest, which the learner's start checks again with the real ones.
        let (obs_dim, act_dim) = target.map_or((1, 1), |t| (t.obs_dim, t.act_dim));
        spec::memory::check(&spec, obs_dim, act_dim, self.config.max_job_memory)?;
        if let Some(reference) = &spec.reward_checkpoint {
            let ckpt = self.reward_checkpoint(reference)?;
            let obs_dim = target.map(|t| t.obs_dim).ok_or_else(|| frozen::refuse("the target env's observation width is unknown".into()))?;
            frozen::check_fits(&ckpt, reference, &spec.env, obs_dim)?;
        }
        if let Some((c, source)) = spec.collect.as_ref().and_then(|c| c.job.as_ref().map(|j| (c, j))) {
            self.registry.job(source)?.ok_or_else(|| SpecError { field: "collect.job".into(), problem: format!("no job `{source}`") })?;
            crate::learn::collect::checkpoint_dir(self, source, c.checkpoint.as_deref())?;
        }
        let id = format!("j-{}", &uuid::Uuid::new_v4().simple().to_string()[..12]);
        let resolved = JobSpec::from(&spec);
        let run_dir = self.run_dir(&id);
        std::fs::create_dir_all(run_dir.join("checkpoints"))?;
        let toml = toml::to_string_pretty(&resolved).map_err(std::io::Error::other)?;
        write_atomic(&run_dir.join("spec.toml"), toml.as_bytes())?;
        let now = now_ms();
        let row = JobRow {
            id: id.clone(),
            name: spec.name.clone(),
            state: JobState::Queued,
            reason: String::new(),
            spec_json: serde_json::to_string(&resolved).map_err(std::io::Error::other)?,
            created_ms: now,
            updated_ms: now,
            env_steps: 0,
            updates: 0,
            best_eval: None,
            progress: None,
        };
        self.registry.insert_job(&row)?;
        self.registry.put_artifact(&ArtifactRow { job_id: id.clone(), name: "spec.toml".into(), kind: "spec".into(), size_bytes: toml.len() as u64 })?;
        tracing::info!(job = %id, env = %spec.env, "job submitted");
        lock(&self.jobs).insert(id.clone(), Arc::new(JobRuntime::new(id.clone(), spec, now)));
        self.wake.notify_one();
        self.job(&id)
    }

    /// Refuses an env no connected worker announced. With no worker connected the
    /// job is accepted and waits, since workers may join later (docker-compose).
    fn check_env(&self, env: &str, context: &'static str) -> Result<(), ServiceError> {
        let pool = lock(&self.pool);
        let known = pool.known_envs();
        if known.is_empty() || known.contains(env) {
            return Ok(());
        }
        let lower = env.to_lowercase();
        let stem = lower.split('-').next().unwrap_or(&lower).to_string();
        let mut close: Vec<&str> = known.iter().copied().filter(|k| k.to_lowercase().contains(&stem)).collect();
        close.sort();
        close.truncate(5);
        let hint = if close.is_empty() { String::new() } else { format!(" (similar: {})", close.join(", ")) };
        Err(ServiceError::UnknownEnv { context, env: env.to_string(), hint })
    }

    pub fn job(&self, id: &str) -> Result<Job, ServiceError> {
        let row = self.registry.job(id)?.ok_or_else(|| ServiceError::NoSuchJob(id.to_string()))?;
        Ok(self.to_wire(row))
    }

    pub fn jobs(&self) -> Result<Vec<Job>, ServiceError> {
        Ok(self.registry.jobs()?.into_iter().map(|r| self.to_wire(r)).collect())
    }

    fn to_wire(&self, row: JobRow) -> Job {
        let spec: Option<JobSpec> = serde_json::from_str(&row.spec_json).ok();
        let active = self.active_job(&row.id);
        let progress = match &active {
            Some(rt) => *lock(&rt.progress),
            // Finished (or not yet started) jobs: the last progress published,
            // with the live rates zeroed.
            None => match row.progress {
                Some(p) => Progress { updates_per_s: 0.0, env_steps_per_s: 0.0, workers: 0, ..p },
                None => Progress {
                    env_steps: row.env_steps,
                    updates: row.updates,
                    total_env_steps: spec.as_ref().and_then(|s| s.total_env_steps).unwrap_or(row.env_steps),
                    ..Default::default()
                },
            },
        };
        Job {
            id: row.id,
            name: row.name,
            state: row.state.to_wire() as i32,
            reason: match &active {
                Some(rt) if row.reason.is_empty() && row.state == JobState::Queued => lock(&rt.waiting).clone(),
                _ => row.reason,
            },
            spec,
            progress: Some(progress),
            created_unix_ms: row.created_ms,
            updated_unix_ms: row.updated_ms,
            best_eval_return: row.best_eval,
        }
    }

    pub fn cancel(&self, id: &str) -> Result<Job, ServiceError> {
        let row = self.registry.job(id)?.ok_or_else(|| ServiceError::NoSuchJob(id.to_string()))?;
        if row.state.is_final() {
            return Err(ServiceError::AlreadyFinal { id: id.to_string(), state: row.state.as_str() });
        }
        // Recorded here, so the reply already says `cancelled`; `finish` tells a
        // running learner to stop, and its own `finish` afterwards is a no-op.
        let started = self.active_job(id).is_some_and(|rt| rt.is_learning());
        self.finish(id, JobState::Cancelled, if started { "cancelled by request" } else { "cancelled before it started" });
        self.job(id)
    }

    /// Subscribes first and then reads the state, so no change is missed in between.
    pub fn watch(&self, id: &str) -> Result<(Job, Option<broadcast::Receiver<JobEvent>>), ServiceError> {
        let rx = self.active_job(id).map(|rt| rt.events.subscribe());
        Ok((self.job(id)?, rx))
    }

    /// A worker described the env: start the job's learner thread.
    pub fn start_learning(self: &Arc<Self>, job: &Arc<JobRuntime>, env: EnvInfo) {
        if let Err(e) = spec::memory::check(&job.spec, env.obs_dim, env.act_dim, self.config.max_job_memory) {
            self.finish(&job.id, JobState::Failed, &e.to_string());
            return;
        }
        *lock(&job.env) = Some(env.clone());
        let (tx, rx) = std::sync::mpsc::channel();
        *lock(&job.learner) = Some(tx);
        // A resumed job is still `running` in the registry.
        let recorded = self.registry.job(&job.id).ok().flatten().map(|r| r.state);
        if recorded != Some(JobState::Running) {
            if let Err(e) = self.set_state(&job.id, JobState::Running, "") {
                tracing::error!(job = %job.id, "cannot record the running state: {e}");
            }
        }
        self.metrics.jobs_running.inc();
        tracing::info!(job = %job.id, obs_dim = env.obs_dim, act_dim = env.act_dim, "learner starting");
        let handle = self.clone().spawn_learner(job.clone(), env, rx);
        lock(&self.learner_threads).push(handle);
    }

    /// The job's learner thread: it runs the job's kind of learner, catches a panic,
    /// and records how the job ended. An interrupted job stays `running`, so the
    /// next server start resumes it.
    fn spawn_learner(self: Arc<Self>, job: Arc<JobRuntime>, env: EnvInfo, rx: std::sync::mpsc::Receiver<LearnerMsg>) -> std::thread::JoinHandle<()> {
        std::thread::Builder::new()
            .name(format!("learner-{}", job.id))
            .spawn(move || {
                let host: &dyn LearnerHost = self.as_ref();
                let ended = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| match job.spec.kind {
                    JobKind::Collect => collect::run(host, &job.link, &env, &rx).map(|end| match end {
                        CollectEnd::Dataset(id) => Ended::Succeeded(format!("wrote dataset {id}")),
                        CollectEnd::Cancelled => Ended::Cancelled,
                        CollectEnd::Interrupted => Ended::Interrupted,
                    }),
                    JobKind::Rl | JobKind::Irl => learner::run(host, &job.link, &env, &rx).map(|outcome| match outcome {
                        Outcome::Succeeded => Ended::Succeeded(String::new()),
                        Outcome::Cancelled => Ended::Cancelled,
                        Outcome::Interrupted(step) => {
                            tracing::info!(job = %job.id, "checkpointed at env step {step}; the job resumes when the server starts again");
                            Ended::Interrupted
                        }
                    }),
                }));
                let (state, reason) = match ended {
                    Ok(Ok(Ended::Succeeded(reason))) => (JobState::Succeeded, reason),
                    Ok(Ok(Ended::Cancelled)) => (JobState::Cancelled, "cancelled by request".to_string()),
                    Ok(Ok(Ended::Interrupted)) => return,
                    Ok(Err(e)) => (JobState::Failed, e.to_string()),
                    Err(panic) => (JobState::Failed, format!("learner crashed: {}", panic_message(&panic))),
                };
                self.metrics.updates_per_s.with_label_values(&[&job.id]).set(0.0);
                self.finish(&job.id, state, &reason);
            })
            .expect("the OS can start a thread")
    }

    /// The one place a job's state changes; moves the state machine forbids are refused.
    fn set_state(&self, id: &str, state: JobState, reason: &str) -> Result<(), RegistryError> {
        let current = self.registry.job(id)?.map(|j| j.state);
        if let Some(from) = current.filter(|from| !from.can_become(state)) {
            return Err(RegistryError::Corrupt(id.to_string(), format!("refused state change {} -> {}", from.as_str(), state.as_str())));
        }
        self.registry.set_state(id, state, reason)
    }

    /// Moves a job to a final state, forgets its runtime and tells its watchers.
    /// Only the first call for a job counts; a running learner is told to stop.
    pub fn finish(&self, id: &str, state: JobState, reason: &str) {
        debug_assert!(state.is_final());
        let Some(rt) = lock(&self.jobs).remove(id) else { return };
        rt.to_learner(LearnerMsg::Cancel);
        if let Err(e) = self.set_state(id, state, reason) {
            tracing::error!(job = %id, "cannot record the final state: {e}");
        }
        if rt.is_learning() {
            self.metrics.jobs_running.dec();
        }
        if let Ok(job) = self.job(id) {
            let _ = rt.events.send(JobEvent { job: Some(job), metrics: vec![] });
        }
        match state {
            JobState::Failed => tracing::warn!(job = %id, "job failed: {reason}"),
            _ => tracing::info!(job = %id, "job {}", state.as_str()),
        }
        self.wake.notify_one();
    }

    /// How many connected workers are collecting for `job_id` now.
    pub fn workers_on(&self, job_id: &str) -> u32 {
        lock(&self.pool).workers.values().filter(|w| w.collect.as_ref().is_some_and(|c| c.job_id == job_id)).count() as u32
    }

    /// Records progress and sends an event to the job's watchers.
    pub fn publish(&self, id: &str, progress: Progress, metrics: Vec<stirl_proto::v1::MetricPoint>, best_eval: Option<f64>) {
        if let Err(e) = self.registry.set_progress(id, &progress, best_eval) {
            tracing::warn!(job = %id, "cannot record progress: {e}");
        }
        let Some(job) = self.active_job(id) else { return };
        *lock(&job.progress) = progress;
        if job.events.receiver_count() > 0 {
            if let Ok(wire) = self.job(id) {
                let _ = job.events.send(JobEvent { job: Some(wire), metrics });
            }
        }
    }

    pub fn datasets(&self) -> Result<Vec<crate::store::dataset::DatasetMeta>, ServiceError> {
        Ok(self.registry.datasets()?)
    }

    pub fn dataset(&self, id: &str) -> Result<crate::store::dataset::DatasetMeta, ServiceError> {
        self.registry.dataset(id)?.ok_or_else(|| ServiceError::NoSuchDataset(id.to_string()))
    }

    /// Asks a connected worker that can make `env` for its spaces.
    /// `context` prefixes the refusal of an env no worker announced.
    pub fn probe_env(&self, env: &str, context: &'static str) -> Result<tokio::sync::oneshot::Receiver<Result<EnvInfo, String>>, ServiceError> {
        self.check_env(env, context)?;
        let mut pool = lock(&self.pool);
        let task_id = pool.task_id();
        let (reply, rx) = tokio::sync::oneshot::channel();
        let worker = pool.workers.values_mut().find(|w| w.env_ids.contains(env));
        let Some(w) = worker else {
            return Err(ServiceError::EnvProbe { env: env.into(), problem: "no worker is connected; start one with `stirl-worker`".into() });
        };
        let assign = stirl_proto::v1::Assign { task_id, kind: stirl_proto::v1::TaskKind::Describe as i32, env_id: env.to_string(), ..Default::default() };
        if !w.send(stirl_proto::v1::server_message::Msg::Assign(assign)) {
            return Err(ServiceError::EnvProbe { env: env.into(), problem: "the worker's session is gone".into() });
        }
        w.pending.insert(task_id, super::workers::Pending::Probe { reply });
        Ok(rx)
    }

    /// Checks and registers imported `(N, T, d)` states as a state-only dataset.
    /// Nothing is written unless every check passes.
    pub fn import_dataset(&self, env: &str, file_name: &str, data: &[u8], info: &EnvInfo) -> Result<crate::store::dataset::DatasetMeta, ServiceError> {
        use crate::store::dataset;
        let ext = std::path::Path::new(file_name).extension().and_then(|e| e.to_str()).unwrap_or_default().to_string();
        if ext != "npy" && ext != "npz" {
            return Err(ServiceError::InvalidDataset(format!("`{file_name}`: expected a .npy or .npz file")));
        }
        let dir = self.config.data_dir.join("datasets");
        std::fs::create_dir_all(&dir)?;
        let tmp = tempfile_path(&dir, &ext);
        std::fs::write(&tmp, data)?;
        let imported = dataset::import_states(&tmp, info.obs_dim, env)
            .and_then(|states| dataset::align_with_actions(&tmp, states))
            .and_then(|(states, dropped)| Ok((dataset::import_returns(&tmp, states.dim().0)?, states, dropped)));
        let _ = std::fs::remove_file(&tmp);
        let (returns, states, dropped_initial) = imported.map_err(|e| ServiceError::InvalidDataset(e.to_string()))?;
        let (n, t, _) = states.dim();
        let mean_return = returns.as_ref().map(|r| r.iter().sum::<f64>() / r.len() as f64);
        let meta = dataset::DatasetMeta {
            id: format!("d-{}", &uuid::Uuid::new_v4().simple().to_string()[..10]),
            env: env.to_string(),
            horizon: t as u32,
            episodes: n as u32,
            obs_dim: info.obs_dim,
            act_dim: 0,
            returns: returns.unwrap_or_default(),
            mean_return,
            source: if dropped_initial {
                format!("imported from {file_name} (T + 1 states beside T actions: each episode's initial state dropped)")
            } else {
                format!("imported from {file_name}")
            },
            seed: None,
            state_only: true,
            success_rate: None,
        };
        dataset::write_states(&dir, &meta, &states).map_err(|e| ServiceError::InvalidDataset(e.to_string()))?;
        self.registry.put_dataset(&meta)?;
        tracing::info!(dataset = %meta.id, env, episodes = n, horizon = t, "dataset imported");
        Ok(meta)
    }

    /// Finds `<job>` (its best checkpoint) or `<job>/<folder>`, holding a learned
    /// reward. Errors are problems of `reward.checkpoint`.
    pub fn reward_checkpoint(&self, reference: &str) -> Result<RewardCheckpoint, SpecError> {
        let (job, folder) = match reference.split_once('/') {
            Some((job, folder)) => (job, Some(folder)),
            None => (reference, None),
        };
        let dir = self.checkpoint_dir(job, folder, REWARD_FILE).map_err(|e| {
            frozen::refuse(match self.registry.job(job) {
                Ok(None) => format!("no job `{job}`"),
                _ => format!("`{reference}`: {e} (only irl jobs write learned rewards)"),
            })
        })?;
        RewardCheckpoint::read(dir, reference)
    }

    pub fn register_artifact(&self, job_id: &str, name: &str, kind: &str) -> Result<(), HostError> {
        let size = std::fs::metadata(self.run_dir(job_id).join(name))?.len();
        self.registry.put_artifact(&ArtifactRow { job_id: job_id.into(), name: name.into(), kind: kind.into(), size_bytes: size })?;
        Ok(())
    }

    pub fn forget_artifacts_under(&self, job_id: &str, folder: &str) -> Result<(), HostError> {
        for a in self.registry.artifacts(job_id)? {
            if a.name.starts_with(folder) {
                self.registry.remove_artifact(job_id, &a.name)?;
            }
        }
        Ok(())
    }

    pub fn artifacts(&self, job_id: &str) -> Result<Vec<Artifact>, ServiceError> {
        self.job(job_id)?;
        Ok(self.registry.artifacts(job_id)?.into_iter().map(|a| Artifact { job_id: a.job_id, name: a.name, size_bytes: a.size_bytes, kind: a.kind }).collect())
    }

    /// The path of a registered artifact. Only registered names resolve, so a
    /// request cannot reach outside the run folder.
    pub fn artifact_path(&self, job_id: &str, name: &str) -> Result<PathBuf, ServiceError> {
        let known = self.artifacts(job_id)?.into_iter().any(|a| a.name == name);
        if !known {
            return Err(ServiceError::NoSuchArtifact(job_id.into(), name.into()));
        }
        Ok(self.run_dir(job_id).join(name))
    }

    /// Asks every learner to checkpoint and stop, and waits up to `deadline` for them.
    pub fn shutdown(&self, deadline: Duration) {
        for job in self.active_jobs() {
            job.to_learner(LearnerMsg::Shutdown);
        }
        let handles: Vec<_> = std::mem::take(&mut *lock(&self.learner_threads));
        let until = std::time::Instant::now() + deadline;
        for h in handles {
            while !h.is_finished() && std::time::Instant::now() < until {
                std::thread::sleep(Duration::from_millis(20));
            }
            if h.is_finished() {
                let _ = h.join();
            }
        }
    }
}

/// How a learner thread ended, short of failing.
enum Ended {
    Succeeded(String),
    Cancelled,
    Interrupted,
}

fn panic_message(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string())).unwrap_or_else(|| "unknown panic".into())
}

impl LearnerHost for Service {
    fn run_dir(&self, job: &str) -> PathBuf {
        Service::run_dir(self, job)
    }

    fn datasets_dir(&self) -> PathBuf {
        self.config.data_dir.join("datasets")
    }

    fn reward_checkpoint(&self, reference: &str) -> Result<RewardCheckpoint, SpecError> {
        Service::reward_checkpoint(self, reference)
    }

    fn checkpoint_dir(&self, job: &str, folder: Option<&str>, file: &str) -> Result<PathBuf, SpecError> {
        Service::checkpoint_dir(self, job, folder, file)
    }

    fn register_artifact(&self, job: &str, name: &str, kind: &str) -> Result<(), HostError> {
        Service::register_artifact(self, job, name, kind)
    }

    fn forget_artifacts_under(&self, job: &str, folder: &str) -> Result<(), HostError> {
        Service::forget_artifacts_under(self, job, folder)
    }

    fn register_dataset(&self, meta: &crate::store::dataset::DatasetMeta) -> Result<(), HostError> {
        Ok(self.registry.put_dataset(meta)?)
    }

    fn workers_on(&self, job: &str) -> u32 {
        Service::workers_on(self, job)
    }

    fn wake(&self) {
        self.wake.notify_one();
    }

    fn publish(&self, job: &str, progress: Progress, metrics: Vec<stirl_proto::v1::MetricPoint>, best_eval: Option<f64>) {
        Service::publish(self, job, progress, metrics, best_eval)
    }

    fn record_throughput(&self, job: &str, new_env_steps: u64, new_updates: u64, updates_per_s: f64) {
        self.metrics.updates_per_s.with_label_values(&[job]).set(updates_per_s);
        self.metrics.env_steps.with_label_values(&[job]).inc_by(new_env_steps);
        self.metrics.updates.with_label_values(&[job]).inc_by(new_updates);
    }
}
