//! The learner thread of one job. It owns every tensor: the SAC networks, their
//! optimisers and the replay ring. It talks to the rest of the server through
//! its message channel and the job's shared runtime only.

use super::replay::{ReplayRing, Rows};
use super::sac::{Losses, Sac, SacConfig};
use super::weights::{from_safetensors, to_safetensors};
use crate::irl::adversarial::AdversarialTrainer;
use crate::irl::frozen::{self, FrozenReward};
use crate::irl::trainer::{IrlLosses, IrlTrainer};
use crate::jobs::runtime::{lock, DecodedBatch, EnvInfo, EpisodeData, EvalOutcome, JobRuntime, LearnerMsg, Policy, RolloutKind, RolloutRequest};
use crate::jobs::service::Service;
use crate::jobs::spec::parse_device;
use crate::jobs::state::JobState;
use crate::learn::resume::{self, ResumeState};
use crate::metrics::rate::RateMeter;
use crate::metrics::run_log::RunLog;
use crate::metrics::timing::timed;
use crate::store::checkpoint::{self, Manifest, RewardManifest};
use rand::SeedableRng;
use std::collections::VecDeque;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, RecvTimeoutError, TryRecvError};
use std::sync::Arc;
use std::time::{Duration, Instant};
use stirl_proto::v1::Progress;
use tch::Tensor;

/// Log the losses every this many gradient steps.
const LOSS_EVERY: u64 = 100;
/// Publish progress to watchers and Prometheus this often.
const PUBLISH_EVERY: Duration = Duration::from_millis(500);
/// Published rates (env steps/s, updates/s) are averaged over this trailing window.
const RATE_WINDOW: Duration = Duration::from_secs(5);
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
                Ok(Ok(Outcome::Interrupted(step))) => {
                    // The job stays running in the registry: the next server start resumes it.
                    tracing::info!(job = %job.id, "checkpointed at env step {step}; the job resumes when the server starts again");
                    return;
                }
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
    rollouts_requested: u64,
    final_version: Option<u64>,
    /// The best evaluated checkpoint: ((success rate, return), folder), ranked by
    /// `checkpoint::outranks`: on goal-reaching envs by success rate where it is a
    /// majority, otherwise (and on other envs) by return.
    best_eval: Option<((f64, f64), String)>,
    last_eval: Option<f64>,
    last_success_rate: Option<f64>,
    /// Evaluations out on workers, by policy version.
    evals_out: std::collections::HashMap<u64, EvalOut>,
    recent_returns: VecDeque<f64>,
    lags: Vec<u64>,
    last_losses: Losses,
    rates: RateMeter,
    /// Env steps and updates already added to the Prometheus counters.
    published: (u64, u64),
    last_publish: Instant,
    irl: Option<IrlRun>,
    /// f-MAX-RKL and GAIL: the discriminator trained beside SAC, and its last loss.
    adversarial: Option<AdversarialTrainer>,
    last_disc_loss: f64,
    /// IRL jobs: returns of the uniformly random policy (version 0), for `normalized_score`.
    random_returns: Vec<f64>,
    /// Transfer jobs: the frozen learned reward SAC trains on instead of the env's.
    frozen_reward: Option<FrozenReward>,
}

/// An evaluation out on the workers.
struct EvalOut {
    /// The env step its policy was taken at.
    step: u64,
    /// Its actor weights: the workers evaluate exactly these, and the checkpoint keeps them.
    weights: Arc<Vec<u8>>,
    requested: Instant,
}

/// The IRL outer loop's state (docs/algorithms.md §4).
struct IrlRun {
    trainer: IrlTrainer,
    iteration: u32,
    /// Policy version of the agent trajectories requested and not yet all here.
    awaiting: Option<u64>,
    episodes: Vec<EpisodeData>,
    last: IrlLosses,
    clock: IterationClock,
}

/// Wall-clock time of the current IRL iteration's phases, logged as `time/*` when it
/// ends. Not saved in checkpoints: after a resume the first iteration counts from the restart.
struct IterationClock {
    /// When the iteration began: the previous one's end, or the learner's start.
    started: Instant,
    /// Seconds spent inside SAC updates in this iteration.
    sac_updates_s: f64,
    /// When the agent trajectories were requested (the end of the SAC phase).
    rollouts_from: Option<Instant>,
}

impl IterationClock {
    fn start() -> Self {
        Self { started: Instant::now(), sac_updates_s: 0.0, rollouts_from: None }
    }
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
        let resume = match &job.resume_from {
            Some(folder) => Some((folder.clone(), resume::read_state(folder)?)),
            None => None,
        };
        let keep_rows = resume.as_ref().map(|(_, s)| s.metrics_rows);
        let log = RunLog::open(&service.run_dir(&job.id), keep_rows).map_err(|e| format!("cannot open the metric files: {e}"))?;
        let expert = spec.irl.as_ref().map(|s| expert_states(service, s, env)).transpose()?;
        let (irl, adversarial) = match (&spec.irl, expert) {
            (Some(settings), Some(expert)) if settings.algorithm.is_adversarial() => (None, Some(AdversarialTrainer::new(settings, &expert, device))),
            (Some(settings), Some(expert)) => {
                let run = IrlRun {
                    trainer: IrlTrainer::new(settings.clone(), expert, device),
                    iteration: 0,
                    awaiting: None,
                    episodes: Vec::new(),
                    last: IrlLosses::default(),
                    clock: IterationClock::start(),
                };
                (Some(run), None)
            }
            _ => (None, None),
        };
        let frozen_reward = match &spec.reward_checkpoint {
            Some(reference) => {
                let ckpt = frozen::locate(service, reference).map_err(|e| format!("reward.checkpoint: {e}"))?;
                frozen::check_fits(&ckpt, reference, &spec.env, env.obs_dim).map_err(|e| format!("reward.checkpoint: {e}"))?;
                Some(FrozenReward::load(&ckpt, device)?)
            }
            None => None,
        };
        let mut learner = Self {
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
            rollouts_requested: 0,
            final_version: None,
            best_eval: None,
            last_eval: None,
            last_success_rate: None,
            evals_out: Default::default(),
            recent_returns: VecDeque::new(),
            lags: Vec::new(),
            last_losses: Losses::default(),
            rates: RateMeter::new(RATE_WINDOW),
            published: (0, 0),
            last_publish: Instant::now(),
            irl,
            adversarial,
            last_disc_loss: f64::NAN,
            random_returns: Vec::new(),
            frozen_reward,
        };
        if let Some((folder, state)) = resume {
            learner.restore(&folder, state)?;
        }
        Ok(learner)
    }

    /// Picks the job up where `folder` left it (see `resume`).
    fn restore(&mut self, folder: &std::path::Path, state: ResumeState) -> Result<(), String> {
        let read = |file: &str| -> Result<std::collections::HashMap<String, Tensor>, String> {
            let bytes = std::fs::read(folder.join(file)).map_err(|e| format!("{}: {e}", folder.join(file).display()))?;
            from_safetensors(&bytes).map_err(|e| format!("{}: {e}", folder.join(file).display()))
        };
        self.sac.restore(&read("sac.safetensors")?)?;
        if let Some(irl) = self.irl.as_mut() {
            irl.trainer.restore(&read("irl.safetensors")?)?;
            irl.iteration = state.irl_iteration;
        }
        if let Some(adversarial) = self.adversarial.as_mut() {
            adversarial.restore(&read("disc.safetensors")?)?;
        }
        self.random_returns = state.random_returns.clone();
        let rows = resume::restore_replay(folder, &mut self.ring)?;
        self.steps = state.steps;
        self.updates = state.updates;
        self.version = state.policy_version;
        self.next_eval_at = state.next_eval_at;
        self.rollouts_requested = state.rollouts_requested;
        self.best_eval = state.best_eval;
        self.last_eval = state.last_eval;
        self.last_success_rate = state.last_success_rate;
        self.recent_returns = state.recent_returns.into();
        // The RNG streams are not saved; they restart from the seed and the step,
        // so a resumed run is as reproducible as an uninterrupted one.
        let reseed = self.job.spec.seed ^ state.steps.rotate_left(32);
        self.rng = rand::rngs::StdRng::seed_from_u64(reseed);
        tch::manual_seed(reseed as i64);
        let weights = to_safetensors(&self.sac.actor_state(), None).map_err(|e| e.to_string())?;
        self.job.policy.send_replace(Policy { version: self.version, weights: Arc::new(weights) });
        self.job.counters.updates.store(self.updates, Ordering::Relaxed);
        let name = folder.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        tracing::info!(job = %self.job.id, env_steps = self.steps, updates = self.updates, replay_rows = rows, "resumed from checkpoint {name}");
        Ok(())
    }

    fn run(&mut self, rx: &Receiver<LearnerMsg>) -> Result<Outcome, String> {
        let limiter = self.job.limiter;
        if self.job.spec.irl.is_some() && self.random_returns.is_empty() {
            // The uniformly random policy's return, the zero of `normalized_score`.
            self.request_trajectories(Policy::default(), self.job.spec.eval.episodes, false);
        }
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
                    let was_final = self.on_eval(e)?;
                    if was_final {
                        return Ok(Outcome::Succeeded);
                    }
                }
                Some(LearnerMsg::Episode(e)) => self.on_episode(e)?,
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
            if self.irl.is_some() {
                self.schedule_irl()?;
            } else {
                self.schedule_evals()?;
            }
            if self.last_publish.elapsed() >= PUBLISH_EVERY {
                self.publish().map_err(io)?;
            }
        }
    }

    fn ingest(&mut self, b: DecodedBatch) -> std::io::Result<()> {
        // Credits come in whole batches, so the last one can reach past the budget
        // (after a short batch); the rows beyond it are not used.
        let room = self.job.spec.total_env_steps.saturating_sub(self.steps) as usize;
        let n = b.n.min(room);
        let (o, a) = (self.env.obs_dim as usize, self.env.act_dim as usize);
        let rows = Rows {
            obs: &b.obs[..n * o],
            actions: &b.actions[..n * a],
            rewards: &b.rewards[..n],
            next_obs: &b.next_obs[..n * o],
            terminated: &b.terminated[..n],
        };
        self.ring.push(&rows);
        self.steps += n as u64;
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
        // IRL and transfer jobs relabel with the learned reward, scoring the state the
        // action was taken in (f-IRL's `prev_obs` convention); the env's reward is unused.
        let rewards = match (&self.irl, &mut self.adversarial, &self.frozen_reward) {
            (Some(irl), _, _) => irl.trainer.relabel(&batch.obs),
            // §5: one discriminator step on the batch's states, then SAC on its reward.
            (None, Some(disc), _) => {
                self.last_disc_loss = disc.step(&batch.obs, &mut self.rng);
                disc.reward(&batch.obs)
            }
            (None, None, Some(reward)) => reward.score(&batch.obs),
            (None, None, None) => batch.rewards.shallow_clone(),
        };
        let (losses, update_s) = timed(|| self.sac.update(&batch, &rewards));
        self.last_losses = losses;
        if let Some(irl) = self.irl.as_mut() {
            irl.clock.sac_updates_s += update_s;
        }
        self.updates += 1;
        self.job.counters.updates.store(self.updates, Ordering::Relaxed);
        if !self.last_losses.qf.is_finite() || !self.last_losses.actor.is_finite() {
            return Err(format!("training diverged at update {}: qf loss {}, actor loss {}", self.updates, self.last_losses.qf, self.last_losses.actor));
        }
        if self.updates.is_multiple_of(LOSS_EVERY) {
            let l = self.last_losses;
            for (tag, v) in [("losses/qf", l.qf), ("losses/actor", l.actor), ("losses/alpha", l.alpha_loss), ("losses/alpha_value", l.alpha)] {
                self.log.scalar(tag, self.steps, v).map_err(io)?;
            }
            if self.adversarial.is_some() {
                self.log.scalar("losses/discriminator", self.steps, self.last_disc_loss).map_err(io)?;
            }
        }
        if self.updates.is_multiple_of(self.job.spec.sac.push_every as u64) {
            self.push_policy()?;
        }
        Ok(())
    }

    fn push_policy(&mut self) -> Result<Policy, String> {
        let bytes = to_safetensors(&self.sac.actor_state(), None).map_err(|e| e.to_string())?;
        self.version += 1;
        let policy = Policy { version: self.version, weights: Arc::new(bytes) };
        self.job.policy.send_replace(policy.clone());
        self.service.wake.notify_one();
        Ok(policy)
    }

    /// Requests the periodic evaluations, and the final one when the budget is spent.
    fn schedule_evals(&mut self) -> Result<(), String> {
        let spec = &self.job.spec;
        let done = self.steps >= spec.total_env_steps && self.updates >= self.job.limiter.final_updates();
        if done && self.final_version.is_none() {
            let policy = self.push_policy()?;
            self.final_version = Some(policy.version);
            self.request_eval(policy);
        } else if self.steps < spec.total_env_steps && self.steps >= self.next_eval_at && self.updates > 0 {
            while self.next_eval_at <= self.steps {
                self.next_eval_at += spec.eval.every_steps;
            }
            let policy = self.push_policy()?;
            self.request_eval(policy);
        }
        Ok(())
    }

    fn request_eval(&mut self, policy: Policy) {
        self.evals_out.insert(policy.version, EvalOut { step: self.steps, weights: policy.weights.clone(), requested: Instant::now() });
        self.request_rollout(policy, self.job.spec.eval.episodes, RolloutKind::Eval);
    }

    fn request_trajectories(&mut self, policy: Policy, episodes: u32, deterministic: bool) {
        self.request_rollout(policy, episodes, RolloutKind::Trajectories { deterministic, horizon: self.job.spec.horizon });
    }

    /// Queues episodes for the dispatcher, each request on seeds of its own, apart from training's.
    fn request_rollout(&mut self, policy: Policy, episodes: u32, kind: RolloutKind) {
        self.rollouts_requested += 1;
        let base = if kind == RolloutKind::Eval { 10_000_000 } else { 20_000_000 };
        let seed = self.job.spec.seed.wrapping_add(base + self.rollouts_requested * 1_000);
        lock(&self.job.rollouts).push_back(RolloutRequest { policy, episodes, seed, kind });
        self.service.wake.notify_one();
    }

    /// Ends the SAC phase of an IRL iteration once its env steps are in and paid for.
    fn schedule_irl(&mut self) -> Result<(), String> {
        let cap = self.job.counters.cap.load(Ordering::Relaxed);
        let ready = self.steps >= cap && self.updates >= self.job.limiter.updates_due(cap);
        let Some(irl) = self.irl.as_ref() else { return Ok(()) };
        if ready && irl.awaiting.is_none() && self.final_version.is_none() {
            let policy = self.push_policy()?;
            let v = policy.version;
            let n = self.job.spec.irl.as_ref().map_or(10, |s| s.agent_trajs_per_iter);
            self.request_trajectories(policy, n, false);
            if let Some(irl) = self.irl.as_mut() {
                irl.awaiting = Some(v);
                irl.clock.rollouts_from = Some(Instant::now());
            }
        }
        Ok(())
    }

    fn on_episode(&mut self, e: EpisodeData) -> Result<(), String> {
        if e.policy_version == 0 {
            self.random_returns.push(e.episode_return);
            return Ok(());
        }
        let Some(settings) = self.job.spec.irl.clone() else { return Ok(()) };
        let Some(irl) = self.irl.as_mut() else { return Ok(()) };
        if irl.awaiting.is_none_or(|v| e.policy_version < v) {
            return Ok(());
        }
        irl.episodes.push(e);
        if irl.episodes.len() < settings.agent_trajs_per_iter as usize {
            return Ok(());
        }
        // States s_1..s_T of each trajectory, as the expert data holds them.
        let (n, t, d) = (irl.episodes.len() as i64, self.job.spec.horizon as i64, self.env.obs_dim as i64);
        let states: Vec<f32> = irl.episodes.iter().flat_map(|ep| ep.obs[d as usize..].iter().copied()).collect();
        let agent = Tensor::from_slice(&states).view([n, t, d]);
        irl.episodes.clear();
        irl.awaiting = None;
        let rollouts_to = Instant::now();
        let (last, times) = irl.trainer.iterate(&agent, &mut self.rng);
        irl.last = last;
        irl.iteration += 1;
        let iteration = irl.iteration;
        let clock = std::mem::replace(&mut irl.clock, IterationClock::start());
        self.log.scalar("irl/iteration", self.steps, iteration as f64).map_err(io)?;
        let sac_to = clock.rollouts_from.unwrap_or(rollouts_to);
        for (tag, seconds) in [
            ("time/iteration_s", clock.started.elapsed().as_secs_f64()),
            ("time/sac_phase_s", sac_to.saturating_duration_since(clock.started).as_secs_f64()),
            ("time/sac_updates_s", clock.sac_updates_s),
            ("time/rollouts_s", rollouts_to.saturating_duration_since(sac_to).as_secs_f64()),
            ("time/critic_s", times.critic_s),
            ("time/reward_s", times.reward_s),
        ] {
            self.log.scalar(tag, self.steps, seconds).map_err(io)?;
        }
        if let Some(w) = last.wasserstein {
            self.log.scalar("irl/wasserstein", self.steps, w).map_err(io)?;
        }
        if let Some(c) = last.critic {
            self.log.scalar("losses/critic", self.steps, c).map_err(io)?;
        }
        if let Some(b) = last.background {
            self.log.scalar("irl/background_reward", self.steps, b).map_err(io)?;
        }
        self.log.scalar("losses/reward", self.steps, last.reward).map_err(io)?;
        if iteration >= settings.iterations {
            let policy = self.push_policy()?;
            self.final_version = Some(policy.version);
            self.request_eval(policy);
        } else {
            self.job.counters.cap.fetch_add(settings.sac_steps_per_iter, Ordering::Relaxed);
            self.service.wake.notify_one();
            if iteration % settings.eval_every == 0 {
                let policy = self.push_policy()?;
                self.request_eval(policy);
            }
        }
        Ok(())
    }

    /// Logs and checkpoints an evaluation; true when it was the final one.
    fn on_eval(&mut self, e: EvalOutcome) -> Result<bool, String> {
        // Logged at the env step the evaluated policy was taken at, and checkpointed
        // with that policy: training goes on while the workers evaluate.
        // The server forwards only results for a pending eval task of the exact
        // version, so every result has its request; one without would have no step.
        let Some(out) = self.evals_out.remove(&e.policy_version) else {
            tracing::warn!(job = %self.job.id, policy = e.policy_version, "ignoring an evaluation that was not asked for");
            return Ok(false);
        };
        let step = out.step;
        let n = e.returns.len().max(1) as f64;
        let mean = e.returns.iter().sum::<f64>() / n;
        let std = (e.returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
        self.log.scalar("eval/return", step, mean).map_err(io)?;
        self.log.scalar("eval/return_std", step, std).map_err(io)?;
        self.log.scalar("eval/length", step, e.lengths.iter().map(|&l| l as f64).sum::<f64>() / n).map_err(io)?;
        self.log.scalar("time/eval_s", step, out.requested.elapsed().as_secs_f64()).map_err(io)?;
        if !e.successes.is_empty() {
            let rate = e.successes.iter().filter(|&&s| s).count() as f64 / e.successes.len() as f64;
            self.log.scalar("eval/success_rate", step, rate).map_err(io)?;
            self.last_success_rate = Some(rate);
        }
        if !e.reached.is_empty() {
            let rate = e.reached.iter().filter(|&&s| s).count() as f64 / e.reached.len() as f64;
            self.log.scalar("eval/reached_rate", step, rate).map_err(io)?;
        }
        if let Some(settings) = &self.job.spec.irl {
            let expert = settings.expert_return;
            if expert.is_finite() && expert > 0.0 {
                self.log.scalar("eval/expert_ratio", step, (mean / expert).min(1.0)).map_err(io)?;
            }
            if !self.random_returns.is_empty() {
                let random = self.random_returns.iter().sum::<f64>() / self.random_returns.len() as f64;
                if (expert - random).abs() > 1e-9 {
                    self.log.scalar("eval/normalized_score", step, (mean - random) / (expert - random)).map_err(io)?;
                }
            }
        }
        tracing::info!(job = %self.job.id, env_steps = step, policy = e.policy_version, "eval return {mean:.1} ± {std:.1}");
        self.last_eval = Some(mean);
        self.checkpoint(Some((mean, out.weights)))?;
        let is_final = self.final_version.is_some_and(|v| e.policy_version >= v);
        self.publish().map_err(io)?;
        Ok(is_final)
    }

    fn resume_state(&self) -> ResumeState {
        ResumeState {
            steps: self.steps,
            metrics_rows: self.log.rows(),
            updates: self.updates,
            policy_version: self.version,
            next_eval_at: self.next_eval_at,
            rollouts_requested: self.rollouts_requested,
            best_eval: self.best_eval.clone(),
            last_eval: self.last_eval,
            last_success_rate: self.last_success_rate,
            recent_returns: self.recent_returns.iter().copied().collect(),
            irl_iteration: self.irl.as_ref().map_or(0, |i| i.iteration),
            random_returns: self.random_returns.clone(),
        }
    }

    /// Writes a checkpoint of the training state at the current step. With an
    /// evaluation, `policy.safetensors` is the evaluated policy (what "best" means).
    fn checkpoint(&mut self, eval: Option<(f64, Arc<Vec<u8>>)>) -> Result<(), String> {
        let eval_return = eval.as_ref().map(|(r, _)| *r);
        let actor = match eval.map(|(_, w)| w) {
            Some(weights) => weights.as_ref().clone(),
            None => to_safetensors(&self.sac.actor_state(), None).map_err(|e| e.to_string())?,
        };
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
            reward: None,
            files: vec![
                ("policy.safetensors".into(), "actor state_dict (fc*, mu, log_std); at an evaluation, the evaluated actor".into()),
                ("sac.safetensors".into(), "actor, qf, qf_target, log_alpha and Adam moments".into()),
            ],
        };
        let mut files = vec![("policy.safetensors".to_string(), actor), ("sac.safetensors".to_string(), full)];
        let mut manifest = manifest;
        if let Some(disc) = &self.adversarial {
            files.push(("disc.safetensors".into(), to_safetensors(&disc.named_state(), None).map_err(|e| e.to_string())?));
            manifest.files.push(("disc.safetensors".into(), "the f-MAX-RKL / GAIL discriminator and its Adam moments".into()));
        }
        if let Some(irl) = &self.irl {
            files.push(("reward.safetensors".into(), to_safetensors(&irl.trainer.reward_state(), None).map_err(|e| e.to_string())?));
            files.push(("irl.safetensors".into(), to_safetensors(&irl.trainer.named_state(), None).map_err(|e| e.to_string())?));
            manifest.files.push(("reward.safetensors".into(), "learned reward r_θ state_dict (fc1, fc2, fc3), bounded to ±10 as `reward.bound` says".into()));
            manifest.files.push(("irl.safetensors".into(), "reward, critic and their optimiser moments".into()));
            manifest.reward = self.job.spec.irl.as_ref().map(|s| RewardManifest {
                algorithm: crate::jobs::spec::algorithm_name(s.algorithm).to_string(),
                hidden: s.reward_hidden,
                dataset: s.dataset.clone(),
                expert_trajs: s.expert_trajs,
                iteration: irl.iteration,
                bound: s.reward_bound,
                inputs: s.reward_inputs.clone(),
                obs_norm: irl.trainer.obs_norm(),
            });
        }
        let folder = checkpoint::folder_name(self.steps);
        if let Some(r) = eval_return {
            let key = (self.last_success_rate.unwrap_or(0.0), r);
            if self.best_eval.as_ref().is_none_or(|(best, _)| checkpoint::outranks(key, *best)) {
                self.best_eval = Some((key, folder.clone()));
            }
        }
        // Flushed first, so the rows `resume.json` counts are all on disk.
        self.log.flush().map_err(io)?;
        files.extend(resume::files(&self.resume_state(), &self.ring)?);
        manifest.files.push((resume::STATE_FILE.into(), "counters and bookkeeping to resume the job".into()));
        manifest.files.push((resume::REPLAY_FILE.into(), format!("the newest replay rows (up to {}) to resume the job", resume::REPLAY_ROWS)));
        let dir = self.service.run_dir(&self.job.id).join("checkpoints");
        checkpoint::write(&dir, &manifest, &files).map_err(io)?;
        for file in files.iter().map(|(f, _)| f.as_str()).chain(["manifest.json"]) {
            let kind = match file {
                "manifest.json" => "manifest",
                "reward.safetensors" => "reward",
                _ => "checkpoint",
            };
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
        let (env_steps_per_s, updates_per_s) = self.rates.observe(Instant::now(), self.steps, self.updates);
        let (steps0, updates0) = std::mem::replace(&mut self.published, (self.steps, self.updates));
        self.last_publish = Instant::now();

        let workers = self.service.workers_on(&self.job.id);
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
            eval_success_rate: self.last_success_rate,
            workers,
            policy_version: self.version,
        };
        let metrics = self.log.take_pending();
        self.service.publish(self.job, progress, metrics, self.best_eval.as_ref().map(|((_, r), _)| *r));
        Ok(())
    }
}

/// The first `expert_trajs` trajectories of the job's dataset, `[N, T, d]`.
fn expert_states(service: &Service, settings: &crate::jobs::spec::IrlSettings, env: &EnvInfo) -> Result<Tensor, String> {
    let dir = service.config.data_dir.join("datasets");
    let meta = crate::store::dataset::read_meta(&dir, &settings.dataset).map_err(|e| format!("dataset `{}`: {e}", settings.dataset))?;
    let states = crate::store::dataset::read_states(&dir, &meta).map_err(|e| format!("dataset `{}`: {e}", settings.dataset))?;
    crate::store::dataset::check_states(&states, env.obs_dim, &meta.env).map_err(|e| format!("dataset `{}`: {e}", settings.dataset))?;
    let (_, t, d) = states.dim();
    let n = settings.expert_trajs as usize;
    let flat: Vec<f32> = states.iter().take(n * t * d).copied().collect();
    Ok(Tensor::from_slice(&flat).view([n as i64, t as i64, d as i64]))
}

fn io(e: std::io::Error) -> String {
    format!("run folder: {e}")
}
