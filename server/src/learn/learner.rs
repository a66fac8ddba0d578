//! The learner thread of one job. It owns every tensor: the SAC networks, their
//! optimisers and the replay ring. It talks to the rest of the server through
//! its message channel and the job's shared runtime only.

use super::replay::{ReplayRing, Rows};
use super::sac::{Losses, Sac, SacConfig};
use super::weights::to_safetensors;
use crate::jobs::runtime::{lock, DecodedBatch, EnvInfo, EvalOutcome, EvalRequest, JobRuntime, LearnerMsg, Policy};
use crate::jobs::service::Service;
use crate::jobs::spec::parse_device;
use crate::jobs::state::JobState;
use crate::metrics::run_log::RunLog;
use crate::store::checkpoint::{self, Manifest};
use rand::SeedableRng;
use std::collections::VecDeque;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, RecvTimeoutError, TryRecvError};
use std::sync::Arc;
use std::time::{Duration, Instant};
use stirl_proto::v1::Progress;

/// Log the losses every this many gradient steps.
const LOSS_EVERY: u64 = 100;
/// Publish progress to watchers and Prometheus this often.
const PUBLISH_EVERY: Duration = Duration::from_millis(500);
/// Keep this many checkpoints besides the best one.
const KEEP_CHECKPOINTS: usize = 3;

pub fn spawn(service: Arc<Service>, job: Arc<JobRuntime>, env: EnvInfo, rx: Receiver<LearnerMsg>) -> std::thread::JoinHandle<()> {
    std::thread::Builder::new()
        .name(format!("learner-{}", job.id))
        .spawn(move || {
            let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| Learner::new(&service, &job, &env).and_then(|mut l| l.run(&rx))));
            let (state, reason) = match result {
                Ok(Ok(Outcome::Succeeded)) => (JobState::Succeeded, String::new()),
                Ok(Ok(Outcome::Cancelled)) => (JobState::Cancelled, "cancelled by request".to_string()),
                Ok(Ok(Outcome::Interrupted(step))) => (JobState::Failed, format!("interrupted by server shutdown at env step {step} (checkpoint written)")),
                Ok(Err(e)) => (JobState::Failed, e),
                Err(panic) => (JobState::Failed, format!("learner crashed: {}", panic_message(&panic))),
            };
            service.metrics.updates_per_s.with_label_values(&[&job.id]).set(0.0);
            service.finish(&job.id, state, &reason);
        })
        .expect("the OS can start a thread")
}

fn panic_message(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string())).unwrap_or_else(|| "unknown panic".into())
}

enum Outcome {
    Succeeded,
    Cancelled,
    Interrupted(u64),
}

struct Learner<'a> {
    service: &'a Arc<Service>,
    job: &'a Arc<JobRuntime>,
    env: EnvInfo,
    sac: Sac,
    ring: ReplayRing,
    rng: rand::rngs::StdRng,
    device: tch::Device,
    log: RunLog,
    /// Rows pushed into the ring.
    steps: u64,
    updates: u64,
    version: u64,
    next_eval_at: u64,
    evals_requested: u64,
    final_version: Option<u64>,
    best_eval: Option<(f64, String)>,
    last_eval: Option<f64>,
    recent_returns: VecDeque<f64>,
    lags: Vec<u64>,
    last_losses: Losses,
    window: (Instant, u64, u64),
    last_publish: Instant,
}

impl<'a> Learner<'a> {
    fn new(service: &'a Arc<Service>, job: &'a Arc<JobRuntime>, env: &EnvInfo) -> Result<Self, String> {
        let spec = &job.spec;
        let device = parse_device(&spec.learner.device).map_err(|e| format!("learner.device: {e}"))?;
        if spec.learner.threads > 0 {
            tch::set_num_threads(spec.learner.threads as i32);
        }
        tch::manual_seed(spec.seed as i64);
        let config = SacConfig {
            hidden: spec.sac.hidden.iter().map(|&h| h as i64).collect(),
            lr: spec.sac.lr,
            gamma: spec.sac.gamma,
            tau: spec.sac.tau,
            fixed_alpha: spec.sac.alpha,
            initial_alpha: spec.sac.initial_alpha,
            target_entropy: spec.sac.target_entropy.unwrap_or(-(env.act_dim as f64)),
        };
        let capacity = spec.sac.buffer_size.min(spec.total_env_steps + spec.rollout.batch_steps as u64) as usize;
        let log = RunLog::create(&service.run_dir(&job.id)).map_err(|e| format!("cannot create the metric files: {e}"))?;
        Ok(Self {
            service,
            job,
            env: env.clone(),
            sac: Sac::new(config, env.obs_dim as i64, env.act_dim as i64, device),
            ring: ReplayRing::new(capacity, env.obs_dim as usize, env.act_dim as usize),
            rng: rand::rngs::StdRng::seed_from_u64(spec.seed),
            device,
            log,
            steps: 0,
            updates: 0,
            version: 0,
            next_eval_at: spec.eval.every_steps,
            evals_requested: 0,
            final_version: None,
            best_eval: None,
            last_eval: None,
            recent_returns: VecDeque::new(),
            lags: Vec::new(),
            last_losses: Losses::default(),
            window: (Instant::now(), 0, 0),
            last_publish: Instant::now(),
        })
    }

    fn run(&mut self, rx: &Receiver<LearnerMsg>) -> Result<Outcome, String> {
        let limiter = self.job.limiter;
        let batch_size = self.job.spec.sac.batch_size as usize;
        loop {
            let can_update = self.updates < limiter.updates_due(self.steps) && self.ring.len() >= batch_size;
            let msg = if can_update {
                match rx.try_recv() {
                    Ok(m) => Some(m),
                    Err(TryRecvError::Empty) => None,
                    Err(TryRecvError::Disconnected) => return Err("the server dropped the job".into()),
                }
            } else {
                match rx.recv_timeout(Duration::from_millis(100)) {
                    Ok(m) => Some(m),
                    Err(RecvTimeoutError::Timeout) => None,
                    Err(RecvTimeoutError::Disconnected) => return Err("the server dropped the job".into()),
                }
            };
            match msg {
                Some(LearnerMsg::Batch(b)) => self.ingest(b).map_err(io)?,
                Some(LearnerMsg::Eval(e)) => {
                    if self.on_eval(e)? {
                        return Ok(Outcome::Succeeded);
                    }
                }
                Some(LearnerMsg::Cancel) => {
                    self.log.flush().map_err(io)?;
                    return Ok(Outcome::Cancelled);
                }
                Some(LearnerMsg::Shutdown) => {
                    self.checkpoint(None)?;
                    return Ok(Outcome::Interrupted(self.steps));
                }
                None if can_update => self.update()?,
                None => {}
            }
            self.schedule_evals()?;
            if self.last_publish.elapsed() >= PUBLISH_EVERY {
                self.publish().map_err(io)?;
            }
        }
    }

    fn ingest(&mut self, b: DecodedBatch) -> std::io::Result<()> {
        self.ring.push(&Rows { obs: &b.obs, actions: &b.actions, rewards: &b.rewards, next_obs: &b.next_obs, terminated: &b.terminated });
        self.steps += b.n as u64;
        self.lags.push(self.version.saturating_sub(b.policy_version));
        for (i, r) in b.episode_returns.iter().enumerate() {
            self.log.scalar("charts/episodic_return", self.steps, *r)?;
            if let Some(len) = b.episode_lengths.get(i) {
                self.log.scalar("charts/episodic_length", self.steps, *len as f64)?;
            }
            self.recent_returns.push_back(*r);
            if self.recent_returns.len() > 10 {
                self.recent_returns.pop_front();
            }
        }
        Ok(())
    }

    fn update(&mut self) -> Result<(), String> {
        let batch = self.ring.sample(self.job.spec.sac.batch_size as usize, &mut self.rng);
        let batch = super::replay::Sample {
            obs: batch.obs.to_device(self.device),
            actions: batch.actions.to_device(self.device),
            rewards: batch.rewards.to_device(self.device),
            next_obs: batch.next_obs.to_device(self.device),
            terminated: batch.terminated.to_device(self.device),
        };
        let rewards = batch.rewards.shallow_clone();
        self.last_losses = self.sac.update(&batch, &rewards);
        self.updates += 1;
        self.job.counters.updates.store(self.updates, Ordering::Relaxed);
        if !self.last_losses.qf.is_finite() || !self.last_losses.actor.is_finite() {
            return Err(format!("training diverged at update {}: qf loss {}, actor loss {}", self.updates, self.last_losses.qf, self.last_losses.actor));
        }
        if self.updates % LOSS_EVERY == 0 {
            let l = self.last_losses;
            for (tag, v) in [("losses/qf", l.qf), ("losses/actor", l.actor), ("losses/alpha", l.alpha_loss), ("losses/alpha_value", l.alpha)] {
                self.log.scalar(tag, self.steps, v).map_err(io)?;
            }
        }
        if self.updates % self.job.spec.sac.push_every as u64 == 0 {
            self.push_policy()?;
        }
        Ok(())
    }

    fn push_policy(&mut self) -> Result<u64, String> {
        let bytes = to_safetensors(&self.sac.actor_state(), None).map_err(|e| e.to_string())?;
        self.version += 1;
        self.job.policy.send_replace(Policy { version: self.version, weights: Arc::new(bytes) });
        self.service.wake.notify_one();
        Ok(self.version)
    }

    /// Requests the periodic evaluations, and the final one when the budget is spent.
    fn schedule_evals(&mut self) -> Result<(), String> {
        let spec = &self.job.spec;
        let done = self.steps >= spec.total_env_steps && self.updates >= self.job.limiter.final_updates();
        if done && self.final_version.is_none() {
            let v = self.push_policy()?;
            self.final_version = Some(v);
            self.request_eval(v);
        } else if self.steps < spec.total_env_steps && self.steps >= self.next_eval_at && self.updates > 0 {
            while self.next_eval_at <= self.steps {
                self.next_eval_at += spec.eval.every_steps;
            }
            let v = self.push_policy()?;
            self.request_eval(v);
        }
        Ok(())
    }

    fn request_eval(&mut self, policy_version: u64) {
        self.evals_requested += 1;
        let seed = self.job.spec.seed.wrapping_add(10_000_000 + self.evals_requested * 1_000);
        lock(&self.job.evals).push_back(EvalRequest { policy_version, episodes: self.job.spec.eval.episodes, seed });
        self.service.wake.notify_one();
    }

    /// Logs and checkpoints an evaluation; true when it was the final one.
    fn on_eval(&mut self, e: EvalOutcome) -> Result<bool, String> {
        let n = e.returns.len().max(1) as f64;
        let mean = e.returns.iter().sum::<f64>() / n;
        let std = (e.returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
        self.log.scalar("eval/return", self.steps, mean).map_err(io)?;
        self.log.scalar("eval/return_std", self.steps, std).map_err(io)?;
        self.log.scalar("eval/length", self.steps, e.lengths.iter().map(|&l| l as f64).sum::<f64>() / n).map_err(io)?;
        if !e.successes.is_empty() {
            let rate = e.successes.iter().filter(|&&s| s).count() as f64 / e.successes.len() as f64;
            self.log.scalar("eval/success_rate", self.steps, rate).map_err(io)?;
        }
        tracing::info!(job = %self.job.id, env_steps = self.steps, policy = e.policy_version, "eval return {mean:.1} ± {std:.1}");
        self.last_eval = Some(mean);
        self.checkpoint(Some(mean))?;
        let is_final = self.final_version.is_some_and(|v| e.policy_version >= v);
        self.publish().map_err(io)?;
        Ok(is_final)
    }

    fn checkpoint(&mut self, eval_return: Option<f64>) -> Result<(), String> {
        let actor = to_safetensors(&self.sac.actor_state(), None).map_err(|e| e.to_string())?;
        let full = to_safetensors(&self.sac.named_state(), None).map_err(|e| e.to_string())?;
        let manifest = Manifest {
            job_id: self.job.id.clone(),
            env: self.job.spec.env.clone(),
            obs_dim: self.env.obs_dim,
            act_dim: self.env.act_dim,
            hidden: self.job.spec.sac.hidden.clone(),
            env_steps: self.steps,
            updates: self.updates,
            policy_version: self.version,
            alpha: self.sac.alpha(),
            eval_return,
            files: vec![
                ("policy.safetensors".into(), "actor state_dict (fc*, mu, log_std)".into()),
                ("sac.safetensors".into(), "actor, qf, qf_target, log_alpha and Adam moments".into()),
            ],
        };
        let dir = self.service.run_dir(&self.job.id).join("checkpoints");
        let written = checkpoint::write(&dir, &manifest, &[("policy.safetensors".into(), actor), ("sac.safetensors".into(), full)]).map_err(io)?;
        let folder = written.file_name().and_then(|n| n.to_str()).unwrap_or_default().to_string();
        if let Some(r) = eval_return {
            if self.best_eval.as_ref().is_none_or(|(best, _)| r > *best) {
                self.best_eval = Some((r, folder.clone()));
            }
        }
        for file in ["policy.safetensors", "sac.safetensors", "manifest.json"] {
            let kind = if file == "manifest.json" { "manifest" } else { "checkpoint" };
            self.service.register_artifact(&self.job.id, &format!("checkpoints/{folder}/{file}"), kind).map_err(|e| e.to_string())?;
        }
        let best = self.best_eval.as_ref().map(|(_, f)| f.as_str());
        for gone in checkpoint::prune(&dir, KEEP_CHECKPOINTS, best).map_err(io)? {
            self.service.forget_artifacts_under(&self.job.id, &format!("checkpoints/{gone}/")).map_err(|e| e.to_string())?;
        }
        if let Some((_, best)) = &self.best_eval {
            crate::store::atomic::write_atomic(&dir.join("best.txt"), best.as_bytes()).map_err(io)?;
        }
        Ok(())
    }

    fn publish(&mut self) -> std::io::Result<()> {
        let (since, steps0, updates0) = self.window;
        let dt = since.elapsed().as_secs_f64().max(1e-9);
        let updates_per_s = (self.updates - updates0) as f64 / dt;
        let env_steps_per_s = (self.steps - steps0) as f64 / dt;
        self.window = (Instant::now(), self.steps, self.updates);
        self.last_publish = Instant::now();

        let workers = {
            let pool = lock(&self.service.pool);
            pool.workers.values().filter(|w| w.collect.as_ref().is_some_and(|c| c.job_id == self.job.id)).count() as u32
        };
        self.log.scalar("perf/updates_per_s", self.steps, updates_per_s)?;
        self.log.scalar("perf/env_steps_per_s", self.steps, env_steps_per_s)?;
        self.log.scalar("workers/connected", self.steps, workers as f64)?;
        if !self.lags.is_empty() {
            let lags = std::mem::take(&mut self.lags);
            let mean = lags.iter().sum::<u64>() as f64 / lags.len() as f64;
            self.log.scalar("workers/policy_lag", self.steps, mean)?;
            self.log.scalar("workers/policy_lag_min", self.steps, *lags.iter().min().unwrap() as f64)?;
            self.log.scalar("workers/policy_lag_max", self.steps, *lags.iter().max().unwrap() as f64)?;
        }
        self.log.flush()?;

        let m = &self.service.metrics;
        m.updates_per_s.with_label_values(&[&self.job.id]).set(updates_per_s);
        m.env_steps.with_label_values(&[&self.job.id]).inc_by(self.steps - steps0);
        m.updates.with_label_values(&[&self.job.id]).inc_by(self.updates - updates0);
        let progress = Progress {
            env_steps: self.steps,
            total_env_steps: self.job.spec.total_env_steps,
            updates: self.updates,
            updates_per_s,
            env_steps_per_s,
            episodic_return: (!self.recent_returns.is_empty()).then(|| self.recent_returns.iter().sum::<f64>() / self.recent_returns.len() as f64),
            eval_return: self.last_eval,
            workers,
            policy_version: self.version,
        };
        let metrics = self.log.take_pending();
        self.service.publish(self.job, progress, metrics, self.best_eval.as_ref().map(|(r, _)| *r));
        Ok(())
    }
}

fn io(e: std::io::Error) -> String {
    format!("run folder: {e}")
}
