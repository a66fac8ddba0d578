//! The learner of one rl or irl job: the SAC loop on its own thread. It owns
//! every tensor (the SAC networks, their optimisers, the replay ring) and talks
//! to the rest of the server only through its [`JobLink`], its message channel
//! and the [`LearnerHost`]. The IRL outer loop is [`super::irl_loop`], evaluation
//! bookkeeping [`super::evals`].

use super::checkpoint_writer::CheckpointFiles;
use super::error::{spec_error, LearnError};
use super::evals::{EvalOut, EvalSummary, Evaluations};
use super::host::LearnerHost;
use super::irl_loop::{IrlLoop, Phase};
use super::link::{DecodedBatch, EnvInfo, EpisodeData, EvalOutcome, JobLink, LearnerMsg, Policy, RolloutKind, RolloutRequest};
use super::replay::{ReplayRing, Rows};
use super::sac::{Losses, Sac, SacConfig};
use crate::irl::adversarial::{AdversarialTrainer, Transitions};
use crate::irl::frozen::{self, FrozenReward};
use crate::irl::trainer::IrlTrainer;
use crate::learn::resume::{self, ResumeState};
use crate::metrics::rate::RateMeter;
use crate::metrics::run_log::RunLog;
use crate::metrics::timing::timed;
use crate::nn::random;
use crate::nn::weights::{read_safetensors, to_safetensors};
use crate::spec::parse_device;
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

/// How a learner ended, short of failing.
#[derive(Debug)]
pub enum Outcome {
    Succeeded,
    Cancelled,
    /// The server is shutting down: checkpointed at this env step, and left
    /// `running` so that the next server start resumes it.
    Interrupted(u64),
}

struct Learner<'a> {
    host: &'a dyn LearnerHost,
    job: &'a JobLink,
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
    evals: Evaluations,
    recent_returns: VecDeque<f64>,
    lags: Vec<u64>,
    last_losses: Losses,
    rates: RateMeter,
    /// Env steps and updates already added to the Prometheus counters.
    published: (u64, u64),
    last_publish: Instant,
    /// IRL jobs with the outer loop (st-irl, maxent-irl, f-irl).
    irl: Option<IrlLoop>,
    /// f-MAX-RKL and GAIL: the discriminator trained beside SAC, and its last loss.
    adversarial: Option<AdversarialTrainer>,
    last_disc_loss: f64,
    /// IRL jobs: returns of the uniformly random policy (version 0), for `normalized_score`.
    random_returns: Vec<f64>,
    /// Transfer jobs: the frozen learned reward SAC trains on instead of the env's.
    frozen_reward: Option<FrozenReward>,
}

/// Runs an rl or irl job's learner to its end on the calling thread.
pub fn run(host: &dyn LearnerHost, job: &JobLink, env: &EnvInfo, rx: &Receiver<LearnerMsg>) -> Result<Outcome, LearnError> {
    Learner::new(host, job, env)?.run(rx)
}

impl<'a> Learner<'a> {
    fn new(host: &'a dyn LearnerHost, job: &'a JobLink, env: &EnvInfo) -> Result<Self, LearnError> {
        let spec = &job.spec;
        let device = parse_device(&spec.learner.device).map_err(|e| spec_error("learner.device", e))?;
        if spec.learner.threads > 0 {
            tch::set_num_threads(spec.learner.threads as i32);
        }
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
        let log = RunLog::open(&host.run_dir(&job.id), keep_rows).map_err(LearnError::MetricFiles)?;
        let expert = spec.irl.as_ref().map(|s| expert_states(&host.datasets_dir(), s, env)).transpose()?;
        // Training draws its noise from the job's own RNG (`nn::random`); only the
        // initial weights come from libtorch's process-wide generator, seeded here.
        let reward_checkpoint = match &spec.reward_checkpoint {
            Some(reference) => {
                let ckpt = host.reward_checkpoint(reference)?;
                frozen::check_fits(&ckpt, reference, &spec.env, env.obs_dim)?;
                Some(ckpt)
            }
            None => None,
        };
        // A frozen reward's net is made (then overwritten) inside too, as any
        // network made while another job seeds would shift that job's draws.
        let (sac, irl, adversarial, frozen) = random::with_torch_seed(spec.seed, || {
            let sac = Sac::new(config, env.obs_dim as i64, env.act_dim as i64, device);
            let (irl, adversarial) = match (&spec.irl, expert) {
                (Some(settings), Some(expert)) if settings.algorithm.is_adversarial() => {
                    (None, Some(AdversarialTrainer::new(settings, &expert, spec.sac.gamma, device)))
                }
                (Some(settings), Some(expert)) => {
                    let trainer = IrlTrainer::new(settings.clone(), expert, device);
                    (Some(IrlLoop::new(trainer, settings.agent_trajs_per_iter, spec.horizon, env.obs_dim)), None)
                }
                _ => (None, None),
            };
            let frozen = reward_checkpoint.map(|ckpt| FrozenReward::load(&ckpt, device)).transpose();
            (sac, irl, adversarial, frozen)
        });
        let frozen_reward = frozen?;
        let mut learner = Self {
            host,
            job,
            env: env.clone(),
            sac,
            ring: ReplayRing::new(capacity, env.obs_dim as usize, env.act_dim as usize),
            rng: rand::rngs::StdRng::seed_from_u64(spec.seed),
            device,
            log,
            steps: 0,
            updates: 0,
            version: 0,
            next_eval_at: spec.eval.every_steps,
            rollouts_requested: 0,
            evals: Evaluations::default(),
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
    fn restore(&mut self, folder: &std::path::Path, state: ResumeState) -> Result<(), LearnError> {
        let read = |file: &str| read_safetensors(&folder.join(file));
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
        self.evals.best = state.best_eval;
        self.evals.last_return = state.last_eval;
        self.evals.last_success_rate = state.last_success_rate;
        self.recent_returns = state.recent_returns.into();
        // The RNG streams are not saved; they restart from the seed and the step,
        // so a resumed run is as reproducible as an uninterrupted one.
        let reseed = self.job.spec.seed ^ state.steps.rotate_left(32);
        self.rng = rand::rngs::StdRng::seed_from_u64(reseed);
        let weights = to_safetensors(&self.sac.actor_state(), None)?;
        self.job.publish_policy(Policy { version: self.version, weights: Arc::new(weights) });
        self.job.counters.updates.store(self.updates, Ordering::Relaxed);
        let name = folder.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        tracing::info!(job = %self.job.id, env_steps = self.steps, updates = self.updates, replay_rows = rows, "resumed from checkpoint {name}");
        Ok(())
    }

    fn run(&mut self, rx: &Receiver<LearnerMsg>) -> Result<Outcome, LearnError> {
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
                    Err(TryRecvError::Disconnected) => return Err(LearnError::Dropped),
                }
            } else {
                match rx.recv_timeout(Duration::from_millis(100)) {
                    Ok(m) => Some(m),
                    Err(RecvTimeoutError::Timeout) => None,
                    Err(RecvTimeoutError::Disconnected) => return Err(LearnError::Dropped),
                }
            };
            match msg {
                Some(LearnerMsg::Batch(b)) => self.ingest(b)?,
                Some(LearnerMsg::Eval(e)) => {
                    let was_final = self.on_eval(e)?;
                    if was_final {
                        return Ok(Outcome::Succeeded);
                    }
                }
                Some(LearnerMsg::Episode(e)) => self.on_episode(e)?,
                Some(LearnerMsg::Cancel) => {
                    self.log.flush()?;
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
                self.publish()?;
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

    fn update(&mut self) -> Result<(), LearnError> {
        let batch = self.ring.sample(self.job.spec.sac.batch_size as usize, &mut self.rng).to_device(self.device);
        // IRL and transfer jobs relabel with the learned reward, scoring the state the
        // action was taken in (f-IRL's `prev_obs` convention); the env's reward is unused.
        let rewards = match (&self.irl, &mut self.adversarial, &self.frozen_reward) {
            (Some(irl), _, _) => irl.trainer.relabel(&batch.obs),
            // §5: one discriminator step on the batch, then SAC on its reward.
            (None, Some(disc), _) => {
                let transitions = Transitions { obs: &batch.obs, next_obs: &batch.next_obs, terminated: &batch.terminated };
                let (loss, rewards) = disc.update(&transitions, &mut self.rng);
                self.last_disc_loss = loss;
                rewards
            }
            (None, None, Some(reward)) => reward.score(&batch.obs) * self.job.spec.reward_scale,
            (None, None, None) => batch.rewards.shallow_clone(),
        };
        let (losses, update_s) = timed(|| self.sac.update(&batch, &rewards, &mut self.rng));
        self.last_losses = losses;
        if let Some(irl) = self.irl.as_mut() {
            irl.add_sac_time(update_s);
        }
        self.updates += 1;
        self.job.counters.updates.store(self.updates, Ordering::Relaxed);
        if !self.last_losses.qf.is_finite() || !self.last_losses.actor.is_finite() {
            return Err(LearnError::Diverged { update: self.updates, qf: self.last_losses.qf, actor: self.last_losses.actor });
        }
        if self.updates.is_multiple_of(LOSS_EVERY) {
            let l = self.last_losses;
            for (tag, v) in [("losses/qf", l.qf), ("losses/actor", l.actor), ("losses/alpha", l.alpha_loss), ("losses/alpha_value", l.alpha)] {
                self.log.scalar(tag, self.steps, v)?;
            }
            if self.adversarial.is_some() {
                self.log.scalar("losses/discriminator", self.steps, self.last_disc_loss)?;
            }
        }
        if self.updates.is_multiple_of(self.job.spec.sac.push_every as u64) {
            self.push_policy()?;
        }
        Ok(())
    }

    fn push_policy(&mut self) -> Result<Policy, LearnError> {
        let bytes = to_safetensors(&self.sac.actor_state(), None)?;
        self.version += 1;
        let policy = Policy { version: self.version, weights: Arc::new(bytes) };
        self.job.publish_policy(policy.clone());
        self.host.wake();
        Ok(policy)
    }

    /// Requests the periodic evaluations, and the final one when the budget is spent.
    fn schedule_evals(&mut self) -> Result<(), LearnError> {
        let spec = &self.job.spec;
        let done = self.steps >= spec.total_env_steps && self.updates >= self.job.limiter.final_updates();
        if done && self.evals.final_version.is_none() {
            let policy = self.push_policy()?;
            self.evals.final_version = Some(policy.version);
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
        self.evals.asked(policy.version, self.steps, policy.weights.clone());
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
        self.job.request(RolloutRequest { policy, episodes, seed, kind });
        self.host.wake();
    }

    /// Ends the SAC phase of an IRL iteration once its env steps are in and paid for.
    fn schedule_irl(&mut self) -> Result<(), LearnError> {
        let cap = self.job.counters.cap.load(Ordering::Relaxed);
        let ready = self.steps >= cap && self.updates >= self.job.limiter.updates_due(cap);
        let Some(irl) = self.irl.as_ref() else { return Ok(()) };
        if ready && irl.phase == Phase::Sac && self.evals.final_version.is_none() {
            let policy = self.push_policy()?;
            let v = policy.version;
            let n = self.job.spec.irl.as_ref().map_or(10, |s| s.agent_trajs_per_iter);
            self.request_trajectories(policy, n, false);
            if let Some(irl) = self.irl.as_mut() {
                irl.rollouts_asked(v);
            }
        }
        Ok(())
    }

    fn on_episode(&mut self, e: EpisodeData) -> Result<(), LearnError> {
        if e.policy_version == 0 {
            self.random_returns.push(e.episode_return);
            return Ok(());
        }
        let Some(settings) = self.job.spec.irl.clone() else { return Ok(()) };
        let Some(irl) = self.irl.as_mut() else { return Ok(()) };
        let Some(agent) = irl.take(e) else { return Ok(()) };
        let report = irl.iterate(&agent, &mut self.rng);
        let (iteration, last) = (report.iteration, report.losses);
        self.log.scalar("irl/iteration", self.steps, iteration as f64)?;
        for (tag, seconds) in report.times {
            self.log.scalar(tag, self.steps, seconds)?;
        }
        if let Some(w) = last.wasserstein {
            self.log.scalar("irl/wasserstein", self.steps, w)?;
        }
        if let Some(c) = last.critic {
            self.log.scalar("losses/critic", self.steps, c)?;
        }
        if let Some(b) = last.background {
            self.log.scalar("irl/background_reward", self.steps, b)?;
        }
        self.log.scalar("losses/reward", self.steps, last.reward)?;
        self.log.scalar("irl/reward_expert", self.steps, last.probe.expert)?;
        self.log.scalar("irl/reward_agent", self.steps, last.probe.agent)?;
        self.log.scalar("irl/reward_at_bound", self.steps, last.probe.at_bound)?;
        if iteration >= settings.iterations {
            let policy = self.push_policy()?;
            self.evals.final_version = Some(policy.version);
            self.request_eval(policy);
        } else {
            self.job.counters.cap.fetch_add(settings.sac_steps_per_iter, Ordering::Relaxed);
            self.host.wake();
            if iteration % settings.eval_every == 0 {
                let policy = self.push_policy()?;
                self.request_eval(policy);
            }
        }
        Ok(())
    }

    /// Takes an evaluation's result; true when the final one has been logged.
    /// Results are logged in the order their evaluations were asked for (workers
    /// may finish them in any order, or die and have them re-run).
    fn on_eval(&mut self, e: EvalOutcome) -> Result<bool, LearnError> {
        // The server forwards only results for a pending eval task of the exact
        // version, so every result has its request; one without would have no step.
        let version = e.policy_version;
        let Some(done) = self.evals.back(e) else {
            tracing::warn!(job = %self.job.id, policy = version, "ignoring an evaluation that was not asked for");
            return Ok(false);
        };
        let mut is_final = false;
        for (e, out) in done {
            is_final |= self.evals.is_final(e.policy_version);
            self.log_eval(&e, out)?;
        }
        Ok(is_final)
    }

    /// Logs and checkpoints an evaluation.
    fn log_eval(&mut self, e: &EvalOutcome, out: EvalOut) -> Result<(), LearnError> {
        // Logged at the env step the evaluated policy was taken at, and checkpointed
        // with that policy: training goes on while the workers evaluate.
        let step = out.step;
        let s = EvalSummary::of(e);
        self.log.scalar("eval/return", step, s.mean)?;
        self.log.scalar("eval/return_std", step, s.std)?;
        self.log.scalar("eval/length", step, s.mean_length)?;
        self.log.scalar("time/eval_s", step, out.requested.elapsed().as_secs_f64())?;
        if let Some(rate) = s.success_rate {
            self.log.scalar("eval/success_rate", step, rate)?;
        }
        if let Some(rate) = s.reached_rate {
            self.log.scalar("eval/reached_rate", step, rate)?;
        }
        if let Some(settings) = &self.job.spec.irl {
            let expert = settings.expert_return;
            if expert.is_finite() && expert > 0.0 {
                self.log.scalar("eval/expert_ratio", step, (s.mean / expert).min(1.0))?;
            }
            if !self.random_returns.is_empty() {
                let random = self.random_returns.iter().sum::<f64>() / self.random_returns.len() as f64;
                if (expert - random).abs() > 1e-9 {
                    self.log.scalar("eval/normalized_score", step, (s.mean - random) / (expert - random))?;
                }
            }
        }
        tracing::info!(job = %self.job.id, env_steps = step, policy = e.policy_version, "eval return {:.1} ± {:.1}", s.mean, s.std);
        self.checkpoint(Some((&s, out.weights)))?;
        self.publish()?;
        Ok(())
    }

    fn resume_state(&self) -> ResumeState {
        ResumeState {
            steps: self.steps,
            metrics_rows: self.log.rows(),
            updates: self.updates,
            policy_version: self.version,
            next_eval_at: self.next_eval_at,
            rollouts_requested: self.rollouts_requested,
            best_eval: self.evals.best.clone(),
            last_eval: self.evals.last_return,
            last_success_rate: self.evals.last_success_rate,
            recent_returns: self.recent_returns.iter().copied().collect(),
            irl_iteration: self.irl.as_ref().map_or(0, |i| i.iteration),
            random_returns: self.random_returns.clone(),
        }
    }

    /// Writes a checkpoint of the training state at the current step. With an
    /// evaluation, `policy.safetensors` is the evaluated policy (what "best" means).
    fn checkpoint(&mut self, eval: Option<(&EvalSummary, Arc<Vec<u8>>)>) -> Result<(), LearnError> {
        let (summary, weights) = eval.unzip();
        let eval_return = summary.map(|s| s.mean);
        let actor = match weights {
            Some(weights) => weights.as_ref().clone(),
            None => to_safetensors(&self.sac.actor_state(), None)?,
        };
        let mut ckpt = CheckpointFiles::new(Manifest {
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
            files: vec![],
        });
        ckpt.add("policy.safetensors", actor, "actor state_dict (fc*, mu, log_std); at an evaluation, the evaluated actor");
        ckpt.add("sac.safetensors", to_safetensors(&self.sac.named_state(), None)?, "actor, qf, qf_target, log_alpha and Adam moments");
        // The learned reward, when the job has one of §6: r_θ, or AIRL's g.
        let learned = match (&self.irl, &self.adversarial) {
            (Some(irl), _) => Some((irl.trainer.reward_state(), irl.iteration, irl.trainer.obs_norm())),
            (None, Some(disc)) => disc.reward_state().map(|state| (state, 0, disc.obs_norm())),
            (None, None) => None,
        };
        if let Some(disc) = &self.adversarial {
            ckpt.add("disc.safetensors", to_safetensors(&disc.named_state(), None)?, "the f-MAX-RKL / GAIL / AIRL discriminator and its Adam moments");
        }
        if let (Some(s), Some((state, iteration, obs_norm))) = (self.job.spec.irl.as_ref(), learned) {
            ckpt.add(
                frozen::REWARD_FILE,
                to_safetensors(&state, None)?,
                "learned reward r_θ state_dict (fc1, fc2, fc3), bounded to ±10 as `reward.bound` says",
            );
            ckpt.manifest_mut().reward = Some(RewardManifest {
                algorithm: s.algorithm.name().to_string(),
                hidden: s.reward_hidden,
                dataset: s.dataset.clone(),
                expert_trajs: s.expert_trajs,
                iteration,
                bound: s.reward_bound,
                inputs: s.reward_inputs.clone(),
                obs_norm,
            });
        }
        if let Some(irl) = &self.irl {
            ckpt.add("irl.safetensors", to_safetensors(&irl.trainer.named_state(), None)?, "reward, critic and their optimiser moments");
        }
        if let Some(s) = summary {
            self.evals.record(s, &checkpoint::folder_name(self.steps));
        }
        // Flushed first, so the rows `resume.json` counts are all on disk.
        self.log.flush()?;
        let [(state_name, state), (replay_name, replay)] = resume::files(&self.resume_state(), &self.ring)?;
        ckpt.add(&state_name, state, "counters and bookkeeping to resume the job");
        ckpt.add(&replay_name, replay, format!("the newest replay rows (up to {}) to resume the job", resume::REPLAY_ROWS));
        ckpt.write(self.host, &self.job.id, &self.host.run_dir(&self.job.id).join("checkpoints"), self.evals.best_folder())
    }

    fn publish(&mut self) -> std::io::Result<()> {
        let (env_steps_per_s, updates_per_s) = self.rates.observe(Instant::now(), self.steps, self.updates);
        let (steps0, updates0) = std::mem::replace(&mut self.published, (self.steps, self.updates));
        self.last_publish = Instant::now();

        let workers = self.host.workers_on(&self.job.id);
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

        self.host.record_throughput(&self.job.id, self.steps - steps0, self.updates - updates0, updates_per_s);
        let progress = Progress {
            env_steps: self.steps,
            total_env_steps: self.job.spec.total_env_steps,
            updates: self.updates,
            updates_per_s,
            env_steps_per_s,
            episodic_return: (!self.recent_returns.is_empty()).then(|| self.recent_returns.iter().sum::<f64>() / self.recent_returns.len() as f64),
            eval_return: self.evals.last_return,
            eval_success_rate: self.evals.last_success_rate,
            workers,
            policy_version: self.version,
        };
        let metrics = self.log.take_pending();
        self.host.publish(&self.job.id, progress, metrics, self.evals.best_return());
        Ok(())
    }
}

/// The first `expert_trajs` trajectories of the job's dataset, `[N, T, d]`.
fn expert_states(dir: &std::path::Path, settings: &crate::spec::IrlSettings, env: &EnvInfo) -> Result<Tensor, LearnError> {
    let bad = |e: crate::store::dataset::DatasetError| LearnError::Dataset { id: settings.dataset.clone(), problem: e.to_string() };
    let meta = crate::store::dataset::read_meta(dir, &settings.dataset).map_err(bad)?;
    let states = crate::store::dataset::read_states(dir, &meta).map_err(bad)?;
    crate::store::dataset::check_states(&states, env.obs_dim, &meta.env).map_err(bad)?;
    let (_, t, d) = states.dim();
    let n = settings.expert_trajs as usize;
    let flat: Vec<f32> = states.iter().take(n * t * d).copied().collect();
    Ok(Tensor::from_slice(&flat).view([n as i64, t as i64, d as i64]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learn::test_host::TestHost;
    use crate::spec::{parse_toml, resolve};
    use std::sync::mpsc::{channel, Sender};

    const ENV: EnvInfo = EnvInfo { obs_dim: 2, act_dim: 1, max_episode_steps: 10 };

    /// A small rl job: 400 env steps, updates from step 100, an evaluation every 100.
    fn link() -> JobLink {
        link_with("j-test", 3)
    }

    fn link_with(id: &str, seed: u64) -> JobLink {
        let text = format!(
            "kind = \"rl\"\nenv = \"Pendulum-v1\"\ntotal_env_steps = 400\nseed = {seed}\n\
                    [sac]\nhidden = [8, 8]\nbatch_size = 16\nlearning_starts = 100\n\
                    [eval]\nevery_steps = 100\nepisodes = 2\n[learner]\nthreads = 1\n"
        );
        JobLink::new(id.into(), resolve(&parse_toml(&text).unwrap(), None).unwrap(), None)
    }

    /// `n` transitions of a made-up env whose reward is the first coordinate.
    fn batch(n: usize, start: usize) -> LearnerMsg {
        let obs: Vec<f32> = (0..2 * n).map(|i| ((start * 2 + i) % 7) as f32 / 7.0).collect();
        LearnerMsg::Batch(DecodedBatch {
            policy_version: 0,
            n,
            rewards: obs.iter().step_by(2).copied().collect(),
            next_obs: obs.iter().rev().copied().collect(),
            obs,
            actions: (0..n).map(|i| (i % 3) as f32 - 1.0).collect(),
            terminated: vec![0.0; n],
            episode_returns: vec![],
            episode_lengths: vec![],
        })
    }

    /// Sends `batches` of 100 steps as the dispatcher grants them: the next only once
    /// the learner has made the updates the rate limiter asks for.
    fn feed(tx: &Sender<LearnerMsg>, link: &JobLink, batches: usize) {
        for k in 0..batches {
            tx.send(batch(100, 100 * k)).unwrap();
            let due = link.limiter.updates_due(100 * (k as u64 + 1));
            let started = Instant::now();
            while link.counters.updates.load(Ordering::Relaxed) < due {
                assert!(started.elapsed() < Duration::from_secs(60), "the learner stopped updating");
                std::thread::sleep(Duration::from_millis(2));
            }
        }
    }

    fn eval_result(version: u64, ret: f64) -> LearnerMsg {
        LearnerMsg::Eval(EvalOutcome { policy_version: version, returns: vec![ret, ret], lengths: vec![10, 10], successes: vec![], reached: vec![] })
    }

    /// Waits until the learner has asked for `n` rollouts in all; returns the new ones.
    fn rollouts(link: &JobLink, n: usize) -> Vec<RolloutRequest> {
        let started = Instant::now();
        loop {
            let queue: Vec<RolloutRequest> = crate::learn::link::lock(&link.rollouts).iter().cloned().collect();
            if queue.len() >= n {
                return queue;
            }
            assert!(started.elapsed() < Duration::from_secs(60), "the learner asked for {} rollouts, not {n}", queue.len());
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// (step, value) of the `tag` rows of `job`'s metrics, or of every `losses/*` row with `losses/`.
    fn rows(host: &TestHost, job: &str, tag: &str) -> Vec<(u64, f64)> {
        let text = std::fs::read_to_string(host.run_dir(job).join("metrics.jsonl")).unwrap();
        text.lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
            .filter(|r| r["tag"].as_str().is_some_and(|t| t == tag || (tag.ends_with('/') && t.starts_with(tag))))
            .map(|r| (r["step"].as_u64().unwrap(), r["value"].as_f64().unwrap()))
            .collect()
    }

    fn eval_rows(host: &TestHost) -> Vec<(u64, f64)> {
        rows(host, "j-test", "eval/return")
    }

    /// Runs `link`'s job to its end on `host`: 4 batches as granted, every evaluation answered.
    fn run_to_end(host: std::sync::Arc<TestHost>, link: std::sync::Arc<JobLink>) {
        let (tx, learner) = run_on_thread(&host, &link);
        feed(&tx, &link, 4);
        for r in rollouts(&link, 3) {
            tx.send(eval_result(r.policy.version, 0.0)).unwrap();
        }
        let ended = learner.join().unwrap();
        assert!(matches!(ended, Ok(Outcome::Succeeded)), "{ended:?}");
    }

    /// A job's randomness is its own: run beside another job, with its own seed, it
    /// logs the same losses, to the bit, as when it runs alone.
    #[test]
    fn a_job_beside_another_learns_exactly_as_alone() {
        let alone = std::sync::Arc::new(TestHost::default());
        run_to_end(alone.clone(), std::sync::Arc::new(link_with("j-a", 3)));
        let beside = std::sync::Arc::new(TestHost::default());
        let other = {
            let host = beside.clone();
            std::thread::spawn(move || run_to_end(host, std::sync::Arc::new(link_with("j-b", 9))))
        };
        run_to_end(beside.clone(), std::sync::Arc::new(link_with("j-a", 3)));
        other.join().unwrap();
        let losses = rows(&alone, "j-a", "losses/");
        assert_eq!(losses.len(), 12, "losses/{{qf, actor, alpha, alpha_value}} at updates 100, 200 and 300: {losses:?}");
        assert_eq!(losses, rows(&beside, "j-a", "losses/"));
        assert_ne!(losses, rows(&beside, "j-b", "losses/"), "another seed learns otherwise");
    }

    fn run_on_thread(
        host: &std::sync::Arc<TestHost>,
        link: &std::sync::Arc<JobLink>,
    ) -> (Sender<LearnerMsg>, std::thread::JoinHandle<Result<Outcome, LearnError>>) {
        let (tx, rx) = channel();
        let (host, link) = (host.clone(), link.clone());
        (tx, std::thread::spawn(move || run(host.as_ref(), &link, &ENV, &rx)))
    }

    /// The whole life of an rl job against the test host: batches in, the updates
    /// the rate limiter allows, evaluations asked for at every 100 steps, and the
    /// final one ending the job, with the checkpoints registered as artifacts.
    #[test]
    fn an_rl_job_trains_evaluates_and_succeeds() {
        let (host, link) = (std::sync::Arc::new(TestHost::default()), std::sync::Arc::new(link()));
        let (tx, learner) = run_on_thread(&host, &link);
        feed(&tx, &link, 4);
        // Evaluations at steps 200 and 300 (none at 100: no update yet), then the final one at 400.
        let asked = rollouts(&link, 3);
        assert!(asked.iter().all(|r| r.kind == RolloutKind::Eval && r.episodes == 2), "{asked:?}");
        for (i, r) in asked.iter().enumerate() {
            tx.send(eval_result(r.policy.version, -(i as f64))).unwrap();
        }
        let ended = learner.join().unwrap();
        assert!(matches!(ended, Ok(Outcome::Succeeded)), "{ended:?}");
        assert_eq!(link.counters.updates.load(Ordering::Relaxed), link.limiter.final_updates());
        let rows = eval_rows(&host);
        assert_eq!(rows.iter().map(|r| r.1).collect::<Vec<_>>(), [0.0, -1.0, -2.0], "{rows:?}");
        let artifacts = host.artifacts.lock().unwrap();
        assert!(artifacts.iter().any(|a| a.ends_with("/policy.safetensors")), "{artifacts:?}");
        assert!(host.published.lock().unwrap().last().is_some_and(|p| p.env_steps == 400 && p.eval_return == Some(-2.0)));
    }

    /// Workers can return evaluations out of order; the rows still go in step order,
    /// each at the step of its own policy.
    #[test]
    fn evaluations_back_out_of_order_are_logged_in_step_order() {
        let (host, link) = (std::sync::Arc::new(TestHost::default()), std::sync::Arc::new(link()));
        let (tx, learner) = run_on_thread(&host, &link);
        feed(&tx, &link, 4);
        let asked = rollouts(&link, 3);
        for (i, r) in asked.iter().enumerate().rev() {
            tx.send(eval_result(r.policy.version, i as f64)).unwrap();
        }
        let ended = learner.join().unwrap();
        assert!(matches!(ended, Ok(Outcome::Succeeded)), "{ended:?}");
        let rows = eval_rows(&host);
        let steps: Vec<u64> = rows.iter().map(|r| r.0).collect();
        assert!(steps.windows(2).all(|w| w[0] <= w[1]), "{rows:?}");
        assert_eq!(rows.iter().map(|r| r.1).collect::<Vec<_>>(), [0.0, 1.0, 2.0], "{rows:?}");
    }

    #[test]
    fn cancel_ends_the_job_as_cancelled() {
        let (host, link) = (std::sync::Arc::new(TestHost::default()), std::sync::Arc::new(link()));
        let (tx, learner) = run_on_thread(&host, &link);
        tx.send(batch(150, 0)).unwrap();
        tx.send(LearnerMsg::Cancel).unwrap();
        let ended = learner.join().unwrap();
        assert!(matches!(ended, Ok(Outcome::Cancelled)), "{ended:?}");
    }

    /// Shutdown checkpoints the job where it is, so the next server start resumes it.
    #[test]
    fn shutdown_checkpoints_and_reports_the_step() {
        let (host, link) = (std::sync::Arc::new(TestHost::default()), std::sync::Arc::new(link()));
        let (tx, learner) = run_on_thread(&host, &link);
        tx.send(batch(150, 0)).unwrap();
        tx.send(LearnerMsg::Shutdown).unwrap();
        let ended = learner.join().unwrap();
        assert!(matches!(ended, Ok(Outcome::Interrupted(150))), "{ended:?}");
        assert!(host.artifacts.lock().unwrap().iter().any(|a| a.ends_with(resume::STATE_FILE)));
    }

    #[test]
    fn a_missing_reward_checkpoint_fails_the_job_naming_the_field() {
        let text = "kind = \"rl\"\nenv = \"stirl/PointMazeI-v0\"\n[reward]\ncheckpoint = \"j-gone\"\n";
        let link = JobLink::new("j-test".into(), resolve(&parse_toml(text).unwrap(), None).unwrap(), None);
        let (_tx, rx) = channel();
        let err = run(&TestHost::default(), &link, &EnvInfo { obs_dim: 4, act_dim: 2, max_episode_steps: 100 }, &rx).err().unwrap();
        assert_eq!(err.to_string(), "reward.checkpoint: no job `j-gone`");
    }
}
