//! Job specs: defaults and validation.
//!
//! A [`JobSpec`] from the wire has every field optional. [`resolve`] fills the
//! defaults (this file is the only place they live) and checks every value, so a
//! bad spec is refused at submit with the offending field named.

use crate::store::dataset::DatasetMeta;
pub mod memory;

use serde::Serialize;
use stirl_proto::v1::{CollectSpec, CriticSpec, EvalSpec, IrlSpec, JobSpec, LearnerSpec, RewardSpec, RolloutSpec, SacSpec};

/// The f-divergence f-IRL minimises (`irl.divergence`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Divergence {
    Fkl,
    Rkl,
    Js,
}

/// A fully resolved job. `rl` jobs use the SAC part; `irl` jobs add the IRL
/// loop on top of SAC; `collect` jobs roll out a checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResolvedSpec {
    pub kind: JobKind,
    pub name: String,
    pub env: String,
    pub seed: u64,
    pub total_env_steps: u64,
    pub sac: SacSettings,
    pub rollout: RolloutSettings,
    pub eval: EvalSettings,
    pub learner: LearnerSettings,
    /// Fixed episode length for irl and collect jobs; 0 = the env's own termination.
    pub horizon: u32,
    pub irl: Option<IrlSettings>,
    pub collect: Option<CollectSettings>,
    /// rl jobs only: the frozen learned reward to train on (a transfer job), as
    /// given in `reward.checkpoint`; checked against the target env at submit.
    pub reward_checkpoint: Option<String>,
    /// rl jobs with `reward_checkpoint`: SAC trains on `reward_scale · r_θ` (`reward.scale`, default 1).
    pub reward_scale: f64,
}

/// One table of spec names per enum: `NAMES`, `name()` and `parse()` read it, so a
/// name is spelled once and an unknown one is refused instead of falling through.
macro_rules! spec_names {
    ($ty:ty { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl $ty {
            pub const NAMES: &'static [&'static str] = &[$($name),+];

            pub fn name(self) -> &'static str {
                match self {
                    $(Self::$variant => $name),+
                }
            }

            pub fn parse(name: &str) -> Option<Self> {
                match name {
                    $($name => Some(Self::$variant),)+
                    _ => None,
                }
            }
        }
    };
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum JobKind {
    Rl,
    Collect,
    Irl,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Algorithm {
    StIrl,
    MaxEntIrl,
    FIrl,
    /// Replay-based adversarial baselines (docs/algorithms.md §5): no outer loop.
    FMaxRkl,
    Gail,
    /// State-only AIRL: its discriminator's `g(s)` is the transferable reward.
    Airl,
}

spec_names!(JobKind { Rl => "rl", Collect => "collect", Irl => "irl" });
spec_names!(Algorithm { StIrl => "st-irl", MaxEntIrl => "maxent-irl", FIrl => "f-irl", FMaxRkl => "f-max-rkl", Gail => "gail", Airl => "airl" });

/// `critic.optimizer`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CriticOptimizer {
    RmsProp,
    Adam,
    Sgd,
}
spec_names!(CriticOptimizer { RmsProp => "rmsprop", Adam => "adam", Sgd => "sgd" });

impl Algorithm {
    /// f-MAX-RKL, GAIL and AIRL train a discriminator on the replay beside SAC,
    /// instead of the iterations of §4.
    pub fn is_adversarial(self) -> bool {
        matches!(self, Self::FMaxRkl | Self::Gail | Self::Airl)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Constraint {
    WeightClip,
    GradientPenalty,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum RewardSource {
    Reward,
    Critic,
}

/// Background states for the reward loss (docs/algorithms.md, "Background
/// states"): `states` draws per reward step, uniform in `[low, high]`, with the
/// penalty `weight · mean max(0, r_θ(u) - c(u))²`, `c(u)` the reward of the expert state nearest to `u`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Background {
    pub low: Vec<f32>,
    pub high: Vec<f32>,
    pub weight: f64,
    pub states: u32,
    /// How fast the cap falls with the distance to the nearest expert state.
    pub slope: f64,
    /// Weight of the gradient penalty on the background states; 0: off.
    pub gradient_penalty: f64,
}

/// The IRL loop (docs/algorithms.md §4), with f-IRL's defaults.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IrlSettings {
    pub algorithm: Algorithm,
    pub dataset: String,
    pub expert_trajs: u32,
    /// Mean true return of the expert trajectories used (from the dataset).
    pub expert_return: f64,
    pub iterations: u32,
    pub sac_steps_per_iter: u64,
    pub agent_trajs_per_iter: u32,
    pub disc_iters: u32,
    pub disc_batch: u32,
    pub reward_steps_per_iter: u32,
    pub reward_lr: f64,
    pub reward_weight_decay: f64,
    pub cov_with_expert: bool,
    pub resample_episodes: u32,
    pub eval_every: u32,
    pub constraint: Constraint,
    pub divergence: Option<Divergence>,
    pub reward_source: RewardSource,
    pub critic: CriticSettings,
    pub reward_hidden: u32,
    /// How `r_θ` is kept within ±10 (docs/algorithms.md, "The reward bound").
    pub reward_bound: crate::store::checkpoint::RewardBound,
    /// The observation coordinates `r_θ` reads (`reward.inputs`); `None`: all.
    pub reward_inputs: Option<Vec<u32>>,
    /// Uniform background states that hold `r_θ` near 0 off the data
    /// (`reward.background_*`); `None`: off.
    pub reward_background: Option<Background>,
    /// Std of the Gaussian noise on the states the reward loss scores
    /// (`reward.input_noise`); 0: off.
    pub reward_input_noise: f64,
    /// f-max-rkl and gail only.
    pub reward_scale: f64,
    /// Feed the reward and the critic or discriminator `(s - mean) / std` with the
    /// expert's statistics.
    pub normalize_obs: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CriticSettings {
    pub optimizer: CriticOptimizer,
    pub lr: f64,
    pub weight_decay: f64,
    pub clip: f64,
    pub lambda: f64,
    pub blocks: u32,
    pub hidden: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CollectSettings {
    /// The source job; `None` with `random`.
    pub job: Option<String>,
    pub checkpoint: Option<String>,
    pub episodes: u32,
    pub deterministic: bool,
    /// Uniformly random actions (policy version 0 on the workers).
    pub random: bool,
}

/// SAC settings; the SB3 / rl-zoo defaults (docs/algorithms.md §2).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SacSettings {
    pub hidden: Vec<u32>,
    pub lr: f64,
    pub batch_size: u32,
    pub buffer_size: u64,
    pub gamma: f64,
    pub tau: f64,
    /// `None`: tune α automatically.
    pub alpha: Option<f64>,
    pub initial_alpha: f64,
    /// `None`: `-|A|`, known once a worker has described the env.
    pub target_entropy: Option<f64>,
    pub learning_starts: u64,
    pub update_to_data: f64,
    pub rate_tolerance: u64,
    pub push_every: u32,
    /// Workers' exploration noise: `ε_t = ρ ε_{t-1} + √(1-ρ²) ξ_t` within an episode.
    pub noise_correlation: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RolloutSettings {
    pub envs_per_worker: u32,
    pub batch_steps: u32,
    /// 0 = every worker that can make the env.
    pub max_workers: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalSettings {
    pub every_steps: u64,
    pub episodes: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LearnerSettings {
    pub device: String,
    pub threads: u32,
}

/// A spec value that cannot run. `field` is the dotted TOML path.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {problem}")]
pub struct SpecError {
    pub field: String,
    pub problem: String,
}

fn bad(field: &str, problem: impl Into<String>) -> SpecError {
    SpecError { field: field.to_string(), problem: problem.into() }
}

/// Looks a dataset up by id; `resolve` uses it to check `irl` jobs against their data.
pub type DatasetLookup<'a> = &'a dyn Fn(&str) -> Option<DatasetMeta>;

/// Fills defaults and validates. The result is what the job runs with. Without
/// `datasets`, an `irl` job's dataset is not checked (used to validate files offline).
pub fn resolve(spec: &JobSpec, datasets: Option<DatasetLookup>) -> Result<ResolvedSpec, SpecError> {
    let kind = JobKind::parse(&spec.kind).ok_or_else(|| {
        let got = if spec.kind.is_empty() { "nothing".to_string() } else { format!("`{}`", spec.kind) };
        bad("kind", format!("unknown job kind {got}; expected one of: {}", JobKind::NAMES.join(", ")))
    })?;
    if spec.env.trim().is_empty() {
        return Err(bad("env", "missing: name a Gymnasium env id such as \"Hopper-v5\""));
    }
    let for_irl = kind == JobKind::Irl;
    let adversarial = kind == JobKind::Irl && spec.algorithm.as_deref().and_then(Algorithm::parse).is_some_and(Algorithm::is_adversarial);
    let sac = spec.sac.clone().unwrap_or_default();
    let rollout = spec.rollout.unwrap_or_default();
    let eval = spec.eval.unwrap_or_default();
    let learner = spec.learner.clone().unwrap_or_default();
    let irl = match kind {
        JobKind::Irl => Some(resolve_irl(spec, datasets)?),
        _ => {
            refuse_section(spec.algorithm.is_some(), "algorithm", kind)?;
            refuse_section(spec.irl.is_some(), "irl", kind)?;
            refuse_section(spec.critic.is_some(), "critic", kind)?;
            None
        }
    };
    let horizon = match (&irl, spec.horizon) {
        (_, Some(0)) => return Err(bad("horizon", "must be at least 1")),
        (_, Some(h)) => h,
        (Some(i), None) => i.horizon_from_dataset,
        (None, None) => 0,
    };
    let irl = irl.map(|i| i.settings(horizon));
    let total_env_steps = match (&irl, spec.total_env_steps) {
        (Some(i), _) if i.algorithm.is_adversarial() => positive("total_env_steps", spec.total_env_steps.unwrap_or(1_000_000))?,
        (Some(_), Some(_)) => return Err(bad("total_env_steps", "irl jobs derive it from irl.iterations × irl.sac_steps_per_iter; leave it unset")),
        (Some(i), None) => {
            let starts = sac.learning_starts.unwrap_or(1_000);
            (i.iterations as u64).checked_mul(i.sac_steps_per_iter).and_then(|s| s.checked_add(starts)).ok_or_else(|| {
                bad(
                    "irl.sac_steps_per_iter",
                    format!(
                        "{} × irl.iterations = {} (+ sac.learning_starts = {starts}) is more env steps than fit in 64 bits",
                        i.sac_steps_per_iter, i.iterations
                    ),
                )
            })?
        }
        (None, t) => positive("total_env_steps", t.unwrap_or(1_000_000))?,
    };
    let collect = match kind {
        JobKind::Collect => Some(resolve_collect(spec.collect.as_ref())?),
        _ => {
            refuse_section(spec.collect.is_some(), "collect", kind)?;
            None
        }
    };
    let reward = spec.reward.clone().unwrap_or_default();
    if kind != JobKind::Irl && reward.hidden.is_some() {
        return Err(bad("reward.hidden", "only applies to irl jobs (a transfer job takes the width from its checkpoint)"));
    }
    if kind != JobKind::Irl && reward.bound.is_some() {
        return Err(bad("reward.bound", "only applies to irl jobs (a transfer job takes the bound from its checkpoint)"));
    }
    if kind != JobKind::Irl && !reward.inputs.is_empty() {
        return Err(bad("reward.inputs", "only applies to irl jobs (a transfer job takes the inputs from its checkpoint)"));
    }
    if kind != JobKind::Irl && reward.input_noise.is_some() {
        return Err(bad("reward.input_noise", "only applies to irl jobs (the noise shapes the reward while it is learned)"));
    }
    if kind != JobKind::Irl {
        if let Some(key) = background_key_set(&reward) {
            return Err(bad(key, "only applies to irl jobs (background states shape the reward while it is learned)"));
        }
    }
    let reward_checkpoint = match (kind, reward.checkpoint) {
        (JobKind::Rl, Some(c)) if c.trim().is_empty() => {
            return Err(bad("reward.checkpoint", "empty: name an irl job id, optionally with /<checkpoint folder>"))
        }
        (JobKind::Rl, c) => c,
        (_, Some(_)) => return Err(bad("reward.checkpoint", "only applies to rl jobs (reward transfer)")),
        (_, None) => None,
    };
    let reward_scale = match (reward.scale, &reward_checkpoint) {
        (None, _) => 1.0,
        (Some(s), Some(_)) if s.is_finite() && s > 0.0 => s,
        (Some(s), Some(_)) => return Err(bad("reward.scale", format!("must be a finite number > 0, got {s}"))),
        (Some(_), None) => return Err(bad("reward.scale", "only applies to rl jobs with reward.checkpoint (it scales the frozen learned reward)")),
    };
    let resolved = ResolvedSpec {
        kind,
        name: spec.name.clone().unwrap_or_else(|| format!("{}-{}", spec.kind, spec.env)),
        env: spec.env.clone(),
        seed: spec.seed.unwrap_or(0),
        total_env_steps,
        sac: resolve_sac(&sac, for_irl, adversarial)?,
        rollout: resolve_rollout(&rollout)?,
        eval: EvalSettings {
            every_steps: positive("eval.every_steps", eval.every_steps.unwrap_or(10_000))?,
            episodes: positive("eval.episodes", eval.episodes.unwrap_or(10) as u64)? as u32,
        },
        learner: resolve_learner(&learner)?,
        horizon,
        irl,
        collect,
        reward_checkpoint,
        reward_scale,
    };
    if resolved.sac.rate_tolerance < resolved.rollout.batch_steps as u64 {
        // Below one batch the rate limiter could never grant a worker its next batch.
        return Err(bad(
            "sac.rate_tolerance",
            format!(
                "{} is below rollout.batch_steps = {}; the data must be allowed one batch ahead of the learner",
                resolved.sac.rate_tolerance, resolved.rollout.batch_steps
            ),
        ));
    }
    if kind != JobKind::Collect && resolved.sac.learning_starts >= total_env_steps {
        return Err(bad("sac.learning_starts", format!("{} leaves no learning within total_env_steps = {total_env_steps}", resolved.sac.learning_starts)));
    }
    Ok(resolved)
}

fn refuse_section(present: bool, field: &str, kind: JobKind) -> Result<(), SpecError> {
    if present {
        let kind = serde_json::to_value(kind).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default();
        return Err(bad(field, format!("only applies to irl jobs, not `{kind}`")));
    }
    Ok(())
}

/// IRL settings before the horizon is known.
struct IrlDraft {
    settings: IrlSettings,
    horizon_from_dataset: u32,
    sac_steps_set: bool,
}

impl IrlDraft {
    /// f-IRL trains SAC for 5 epochs of T steps per iteration.
    fn settings(mut self, horizon: u32) -> IrlSettings {
        if !self.sac_steps_set {
            self.settings.sac_steps_per_iter = 5 * horizon.max(1) as u64;
        }
        self.settings
    }
}

fn resolve_irl(spec: &JobSpec, datasets: Option<DatasetLookup>) -> Result<IrlDraft, SpecError> {
    let i = spec.irl.clone().unwrap_or_default();
    let c = spec.critic.clone().unwrap_or_default();
    let algorithm = match spec.algorithm.as_deref() {
        None => Algorithm::StIrl,
        Some(name) => {
            Algorithm::parse(name).ok_or_else(|| bad("algorithm", format!("unknown algorithm `{name}`; expected one of: {}", Algorithm::NAMES.join(", "))))?
        }
    };
    if matches!(algorithm, Algorithm::FMaxRkl | Algorithm::Gail) {
        let r = spec.reward.clone().unwrap_or_default();
        let set = [
            ("reward.hidden", r.hidden.is_some()),
            ("reward.bound", r.bound.is_some()),
            ("reward.inputs", !r.inputs.is_empty()),
            ("reward.input_noise", r.input_noise.is_some()),
        ];
        if let Some((key, _)) = set.iter().find(|(_, set)| *set) {
            return Err(bad(key, format!("does not apply to {} (its discriminator scores states; it learns no reward net)", algorithm.name())));
        }
    }
    let dataset = spec.dataset.clone().ok_or_else(|| bad("dataset", "missing: name an expert dataset id (see `stirl datasets list`)"))?;
    let expert_trajs = positive("expert_trajs", spec.expert_trajs.unwrap_or(1) as u64)? as u32;
    let (expert_return, horizon_from_dataset, obs_dim) = match datasets {
        None => (f64::NAN, spec.horizon.unwrap_or(1), None),
        Some(lookup) => {
            let meta = lookup(&dataset).ok_or_else(|| bad("dataset", format!("no dataset `{dataset}` (see `stirl datasets list`)")))?;
            if meta.env != spec.env {
                return Err(bad("dataset", format!("`{dataset}` was collected on `{}`, not `{}`", meta.env, spec.env)));
            }
            if expert_trajs > meta.episodes {
                return Err(bad("expert_trajs", format!("{expert_trajs} is more than the {} trajectories in dataset `{dataset}`", meta.episodes)));
            }
            if let Some(h) = spec.horizon.filter(|&h| h != meta.horizon) {
                return Err(bad("horizon", format!("{h} differs from dataset `{dataset}`'s horizon {}", meta.horizon)));
            }
            if algorithm == Algorithm::Airl && meta.horizon < 2 {
                return Err(bad("dataset", format!("`{dataset}` holds 1 state per trajectory; airl scores transitions between consecutive states")));
            }
            let used = &meta.returns[..(expert_trajs as usize).min(meta.returns.len())];
            let mean = if used.is_empty() { f64::NAN } else { used.iter().sum::<f64>() / used.len() as f64 };
            (mean, meta.horizon, Some(meta.obs_dim))
        }
    };
    let constraint = match i.constraint.as_deref() {
        Some("weight-clip") | None => Constraint::WeightClip,
        Some("gradient-penalty") => Constraint::GradientPenalty,
        Some(other) => return Err(bad("irl.constraint", format!("unknown constraint `{other}`; expected weight-clip or gradient-penalty"))),
    };
    let divergence = match (algorithm, i.divergence.as_deref()) {
        (Algorithm::FIrl, Some("fkl") | None) => Some(Divergence::Fkl),
        (Algorithm::FIrl, Some("rkl")) => Some(Divergence::Rkl),
        (Algorithm::FIrl, Some("js")) => Some(Divergence::Js),
        (Algorithm::FIrl, Some(other)) => return Err(bad("irl.divergence", format!("unknown divergence `{other}`; expected fkl, rkl or js"))),
        (_, Some(_)) => return Err(bad("irl.divergence", "only applies to algorithm = \"f-irl\"")),
        (_, None) => None,
    };
    let reward_source = match i.reward_source.as_deref() {
        Some("reward") | None => RewardSource::Reward,
        Some("critic") if algorithm == Algorithm::StIrl => RewardSource::Critic,
        Some(other) => return Err(bad("irl.reward_source", format!("`{other}` is not valid here; expected reward (or critic with st-irl)"))),
    };
    // Per-algorithm critic defaults (docs/algorithms.md §4.1, §4.3, §5).
    let wgan = algorithm == Algorithm::StIrl && constraint == Constraint::WeightClip;
    let adversarial = algorithm.is_adversarial();
    let (opt, lr, wd) = match (wgan, adversarial) {
        (true, _) => (CriticOptimizer::RmsProp, 5e-5, 0.0),
        (_, true) => (CriticOptimizer::Adam, 3e-4, 0.0),
        _ => (CriticOptimizer::Adam, 3e-4, 1e-4),
    };
    if adversarial {
        let loop_keys = [
            ("irl.iterations", i.iterations.is_some()),
            ("irl.sac_steps_per_iter", i.sac_steps_per_iter.is_some()),
            ("irl.agent_trajs_per_iter", i.agent_trajs_per_iter.is_some()),
            ("irl.disc_iters", i.disc_iters.is_some()),
            ("irl.reward_steps_per_iter", i.reward_steps_per_iter.is_some()),
            ("irl.reward_lr", i.reward_lr.is_some()),
            ("irl.eval_every", i.eval_every.is_some()),
            ("irl.constraint", i.constraint.is_some()),
        ];
        if let Some((key, _)) = loop_keys.iter().find(|(_, set)| *set) {
            return Err(bad(
                key,
                format!("does not apply to {} (replay-based: set total_env_steps and eval.every_steps)", spec.algorithm.as_deref().unwrap_or_default()),
            ));
        }
    } else if i.reward_scale.is_some() {
        return Err(bad("irl.reward_scale", "only applies to algorithm = \"f-max-rkl\", \"gail\" or \"airl\""));
    }
    let half_cheetah = spec.env.starts_with("HalfCheetah");
    let optimizer = match c.optimizer.as_deref() {
        None => opt,
        Some(name) => CriticOptimizer::parse(name)
            .ok_or_else(|| bad("critic.optimizer", format!("unknown optimizer `{name}`; expected one of: {}", CriticOptimizer::NAMES.join(", "))))?,
    };
    let critic = CriticSettings {
        optimizer,
        lr: positive_real("critic.lr", c.lr.unwrap_or(lr))?,
        weight_decay: non_negative("critic.weight_decay", c.weight_decay.unwrap_or(wd))?,
        clip: positive_real("critic.clip", c.clip.unwrap_or(1.0))?,
        lambda: non_negative("critic.lambda", c.lambda.unwrap_or(if adversarial { 4.0 } else { 0.5 }))?,
        blocks: positive("critic.blocks", c.blocks.unwrap_or(if adversarial { 2 } else { 3 }) as u64)? as u32,
        hidden: positive("critic.hidden", c.hidden.unwrap_or(128) as u64)? as u32,
    };
    let settings = IrlSettings {
        algorithm,
        dataset,
        expert_trajs,
        expert_return,
        iterations: positive("irl.iterations", i.iterations.unwrap_or(100) as u64)? as u32,
        sac_steps_per_iter: positive("irl.sac_steps_per_iter", i.sac_steps_per_iter.unwrap_or(1))?,
        agent_trajs_per_iter: positive("irl.agent_trajs_per_iter", i.agent_trajs_per_iter.unwrap_or(10) as u64)? as u32,
        disc_iters: positive("irl.disc_iters", i.disc_iters.unwrap_or(1_200) as u64)? as u32,
        disc_batch: positive("irl.disc_batch", i.disc_batch.unwrap_or(if adversarial { 256 } else { 800 }) as u64)? as u32,
        reward_steps_per_iter: positive("irl.reward_steps_per_iter", i.reward_steps_per_iter.unwrap_or(1) as u64)? as u32,
        reward_lr: positive_real("irl.reward_lr", i.reward_lr.unwrap_or(1e-4))?,
        reward_weight_decay: non_negative("irl.reward_weight_decay", i.reward_weight_decay.unwrap_or(1e-3))?,
        cov_with_expert: i.cov_with_expert.unwrap_or(true),
        resample_episodes: i.resample_episodes.unwrap_or(10),
        eval_every: positive("irl.eval_every", i.eval_every.unwrap_or(1) as u64)? as u32,
        constraint,
        divergence,
        reward_source,
        critic,
        reward_hidden: positive("reward.hidden", spec.reward.as_ref().and_then(|r| r.hidden).unwrap_or(64) as u64)? as u32,
        reward_bound: resolve_bound(algorithm, spec.reward.as_ref().and_then(|r| r.bound.as_deref()))?,
        reward_inputs: resolve_inputs(spec.reward.as_ref().map_or(&[][..], |r| &r.inputs), obs_dim)?,
        reward_background: resolve_background(&spec.reward.clone().unwrap_or_default(), algorithm, obs_dim)?,
        reward_input_noise: resolve_input_noise(spec.reward.as_ref().and_then(|r| r.input_noise), algorithm)?,
        reward_scale: positive_real("irl.reward_scale", i.reward_scale.unwrap_or(if half_cheetah { 2.0 } else { 0.2 }))?,
        // §5 normalises the replay-based baselines' inputs (not HalfCheetah's); the
        // f-IRL loop (§4) does not, unless the spec asks.
        normalize_obs: i.normalize_obs.unwrap_or(adversarial && !half_cheetah),
    };
    Ok(IrlDraft { settings, horizon_from_dataset, sac_steps_set: i.sac_steps_per_iter.is_some() })
}

/// `reward.inputs`: distinct observation coordinates, within the dataset's width
/// when it is known (offline validation does not know it; the learner checks
/// again when it starts). Empty means every coordinate.
fn resolve_inputs(inputs: &[u32], obs_dim: Option<u32>) -> Result<Option<Vec<u32>>, SpecError> {
    if inputs.is_empty() {
        return Ok(None);
    }
    let mut seen = std::collections::BTreeSet::new();
    for &k in inputs {
        if !seen.insert(k) {
            return Err(bad("reward.inputs", format!("coordinate {k} is listed twice")));
        }
        if let Some(d) = obs_dim.filter(|&d| k >= d) {
            return Err(bad("reward.inputs", format!("coordinate {k} is past the dataset's {d}-wide observations (0 to {})", d - 1)));
        }
    }
    Ok(Some(inputs.to_vec()))
}

/// `reward.background_*`: a box with one finite `low ≤ high` pair per observation
/// coordinate (checked against the dataset's width when it is known), a positive
/// weight and a state count. Its weight is relative to the covariance loss's
/// pull, so only the algorithms with that loss take it.
fn resolve_background(r: &RewardSpec, algorithm: Algorithm, obs_dim: Option<u32>) -> Result<Option<Background>, SpecError> {
    let Some(key) = background_key_set(r) else { return Ok(None) };
    if !matches!(algorithm, Algorithm::StIrl | Algorithm::FIrl) {
        return Err(bad(key, format!("does not apply to {}; only st-irl and f-irl (the covariance reward loss) take it", algorithm.name())));
    }
    let (low, high) = (r.background_low.clone(), r.background_high.clone());
    if low.is_empty() && high.is_empty() && r.gradient_penalty.is_some() {
        return Err(bad("reward.gradient_penalty", "is taken on background states: set reward.background_low and background_high too"));
    }
    if low.is_empty() || low.len() != high.len() {
        return Err(bad(
            "reward.background_low",
            format!("needs background_high beside it, one bound each per observation coordinate (got {} and {})", low.len(), high.len()),
        ));
    }
    if let Some(d) = obs_dim.filter(|&d| d as usize != low.len()) {
        return Err(bad("reward.background_low", format!("has {} bounds; the dataset's observations are {d} wide", low.len())));
    }
    if let Some(k) = (0..low.len()).find(|&k| !(low[k].is_finite() && high[k].is_finite() && low[k] <= high[k])) {
        return Err(bad("reward.background_low", format!("coordinate {k}: need finite bounds with low ≤ high, got [{}, {}]", low[k], high[k])));
    }
    let weight = positive_real("reward.background_weight", r.background_weight.unwrap_or(1.0))?;
    let states = positive("reward.background_states", r.background_states.unwrap_or(1_000) as u64)?;
    if states > MAX_BACKGROUND_STATES {
        return Err(bad("reward.background_states", format!("{states} is above the limit of {MAX_BACKGROUND_STATES}")));
    }
    let slope = r.background_slope.unwrap_or(0.0);
    if !(slope.is_finite() && slope >= 0.0) {
        return Err(bad("reward.background_slope", format!("must be a finite number ≥ 0, got {slope}")));
    }
    let gradient_penalty = r.gradient_penalty.unwrap_or(0.0);
    if !(gradient_penalty.is_finite() && gradient_penalty >= 0.0) {
        return Err(bad("reward.gradient_penalty", format!("must be a finite number ≥ 0, got {gradient_penalty}")));
    }
    // -0.0 is off as well; stored as 0.0 so that the echoed spec resolves to the same job.
    let (slope, gradient_penalty) = (slope + 0.0, gradient_penalty + 0.0);
    Ok(Some(Background { low, high, weight, states: states as u32, slope, gradient_penalty }))
}

/// `reward.input_noise`: a finite std ≥ 0, for the algorithms whose reward loss
/// scores states (AIRL's `g` is trained inside its discriminator).
fn resolve_input_noise(noise: Option<f64>, algorithm: Algorithm) -> Result<f64, SpecError> {
    let Some(std) = noise else { return Ok(0.0) };
    if algorithm == Algorithm::Airl {
        return Err(bad("reward.input_noise", "does not apply to airl (its reward g is trained inside the discriminator)"));
    }
    if !(std.is_finite() && std >= 0.0) {
        return Err(bad("reward.input_noise", format!("must be a finite number ≥ 0, got {std}")));
    }
    // -0.0 is off as well; stored as 0.0 so that the echoed spec resolves to the same job.
    Ok(if std == 0.0 { 0.0 } else { std })
}

/// The first `reward.background_*` (or `reward.gradient_penalty`) key the spec sets,
/// so that a refusal names a key the user actually wrote.
fn background_key_set(r: &RewardSpec) -> Option<&'static str> {
    [
        ("reward.background_low", !r.background_low.is_empty()),
        ("reward.background_high", !r.background_high.is_empty()),
        ("reward.background_weight", r.background_weight.is_some()),
        ("reward.background_states", r.background_states.is_some()),
        ("reward.background_slope", r.background_slope.is_some()),
        ("reward.gradient_penalty", r.gradient_penalty.is_some()),
    ]
    .into_iter()
    .find_map(|(key, set)| set.then_some(key))
}

/// Background states drawn per reward step, at most: a few times the expert and
/// agent states of a PointMaze step, far below anything that strains memory.
const MAX_BACKGROUND_STATES: u64 = 100_000;

/// `reward.bound`, or the algorithm's default: tanh for ST-IRL, whose reward
/// otherwise sat at the clamp with no gradient on PointMaze, and f-IRL's clamp
/// for the baselines (docs/algorithms.md, "The reward bound").
fn resolve_bound(algorithm: Algorithm, name: Option<&str>) -> Result<crate::store::checkpoint::RewardBound, SpecError> {
    use crate::store::checkpoint::RewardBound;
    match name {
        None if algorithm == Algorithm::StIrl => Ok(RewardBound::Tanh),
        None => Ok(RewardBound::Clamp),
        Some(n) => RewardBound::parse(n).ok_or_else(|| bad("reward.bound", format!("unknown bound `{n}`; expected clamp or tanh"))),
    }
}

fn resolve_collect(c: Option<&CollectSpec>) -> Result<CollectSettings, SpecError> {
    let c = c.cloned().unwrap_or_default();
    let random = c.random.unwrap_or(false);
    let job = c.job.clone().filter(|j| !j.is_empty());
    match (random, &job) {
        (false, None) => return Err(bad("collect.job", "missing: name the job whose policy checkpoint to roll out (or set collect.random = true)")),
        (true, Some(_)) => return Err(bad("collect.job", "leave it unset with collect.random = true")),
        (true, None) if c.checkpoint.is_some() => return Err(bad("collect.checkpoint", "leave it unset with collect.random = true")),
        _ => {}
    }
    Ok(CollectSettings {
        job,
        checkpoint: c.checkpoint.clone(),
        episodes: positive("collect.episodes", c.episodes.unwrap_or(16) as u64)? as u32,
        deterministic: c.deterministic.unwrap_or(true),
        random,
    })
}

/// SB3 defaults for forward RL; f-IRL's inside IRL jobs (docs/algorithms.md §2), with
/// the adversarial baselines' schedule (§5): 5 000 steps first, then 100 updates at
/// batch 256 per 1 000 env steps.
fn resolve_sac(s: &SacSpec, for_irl: bool, adversarial: bool) -> Result<SacSettings, SpecError> {
    let hidden = if s.hidden.is_empty() { vec![256, 256] } else { s.hidden.clone() };
    if let Some(w) = hidden.iter().find(|&&w| w == 0 || w > 4096) {
        return Err(bad("sac.hidden", format!("layer width {w} is outside 1..=4096")));
    }
    let batch_size = positive("sac.batch_size", s.batch_size.unwrap_or(if for_irl && !adversarial { 100 } else { 256 }) as u64)? as u32;
    let buffer_size = positive("sac.buffer_size", s.buffer_size.unwrap_or(1_000_000))?;
    if buffer_size < batch_size as u64 {
        return Err(bad("sac.buffer_size", format!("{buffer_size} is smaller than sac.batch_size = {batch_size}")));
    }
    Ok(SacSettings {
        hidden,
        lr: positive_real("sac.lr", s.lr.unwrap_or(if for_irl { 1e-3 } else { 3e-4 }))?,
        batch_size,
        buffer_size,
        gamma: in_range("sac.gamma", s.gamma.unwrap_or(0.99), "[0, 1)", |v| (0.0..1.0).contains(&v))?,
        tau: in_range("sac.tau", s.tau.unwrap_or(0.005), "(0, 1]", |v| v > 0.0 && v <= 1.0)?,
        alpha: resolve_alpha(s, for_irl)?,
        initial_alpha: positive_real("sac.initial_alpha", s.initial_alpha.unwrap_or(1.0))?,
        target_entropy: s.target_entropy.map(|t| finite("sac.target_entropy", t)).transpose()?,
        learning_starts: s.learning_starts.unwrap_or(match (for_irl, adversarial) {
            (_, true) => 5_000,
            (true, false) => 1_000,
            (false, false) => 10_000,
        }),
        update_to_data: positive_real("sac.update_to_data", s.update_to_data.unwrap_or(if adversarial { 0.1 } else { 1.0 }))?,
        rate_tolerance: s.rate_tolerance.unwrap_or(1_000),
        push_every: positive("sac.push_every", s.push_every.unwrap_or(100) as u64)? as u32,
        noise_correlation: in_range("sac.noise_correlation", s.noise_correlation.unwrap_or(0.0), "[0, 1)", |v| (0.0..1.0).contains(&v))?,
    })
}

/// `Some(α)` for a fixed entropy coefficient, `None` for automatic tuning: rl jobs
/// tune by default, irl jobs fix α = 0.2 unless `auto_alpha = true`.
fn resolve_alpha(s: &SacSpec, for_irl: bool) -> Result<Option<f64>, SpecError> {
    match (s.alpha, s.auto_alpha) {
        (Some(a), Some(true)) => Err(bad("sac.alpha", format!("a fixed α = {a} conflicts with sac.auto_alpha = true"))),
        (None, Some(false)) if !for_irl => Err(bad("sac.auto_alpha", "false needs a fixed sac.alpha")),
        (None, Some(true)) => Ok(None),
        (alpha, _) => alpha.or(for_irl.then_some(0.2)).map(|a| positive_real("sac.alpha", a)).transpose(),
    }
}

fn resolve_rollout(r: &RolloutSpec) -> Result<RolloutSettings, SpecError> {
    let envs_per_worker = positive("rollout.envs_per_worker", r.envs_per_worker.unwrap_or(1) as u64)? as u32;
    let batch_steps = positive("rollout.batch_steps", r.batch_steps.unwrap_or(200) as u64)? as u32;
    if batch_steps > 100_000 {
        return Err(bad("rollout.batch_steps", format!("{batch_steps} is above the limit of 100000")));
    }
    Ok(RolloutSettings { envs_per_worker, batch_steps, max_workers: r.max_workers.unwrap_or(0) })
}

fn resolve_learner(l: &LearnerSpec) -> Result<LearnerSettings, SpecError> {
    let device = l.device.clone().unwrap_or_else(|| "cpu".to_string());
    parse_device(&device).map_err(|p| bad("learner.device", p))?;
    // One intra-op thread by default: the workers share the machine, and libgomp's
    // spinning threads slow down badly (10x) when cores are oversubscribed.
    Ok(LearnerSettings { device, threads: l.threads.unwrap_or(1) })
}

/// `"cpu"`, `"cuda"` or `"cuda:N"`; CUDA must be visible to libtorch.
pub fn parse_device(s: &str) -> Result<tch::Device, String> {
    let device = match s {
        "cpu" => return Ok(tch::Device::Cpu),
        "cuda" => tch::Device::Cuda(0),
        other => match other.strip_prefix("cuda:").and_then(|n| n.parse().ok()) {
            Some(n) => tch::Device::Cuda(n),
            None => return Err(format!("unknown device `{s}`; expected \"cpu\", \"cuda\" or \"cuda:N\"")),
        },
    };
    let visible = tch::Cuda::device_count() as usize;
    match device {
        tch::Device::Cuda(n) if n >= visible => Err(format!("`{s}` requested but libtorch sees {visible} CUDA device(s); is this a GPU build?")),
        d => Ok(d),
    }
}

fn positive(field: &str, v: u64) -> Result<u64, SpecError> {
    if v == 0 {
        Err(bad(field, "must be at least 1"))
    } else {
        Ok(v)
    }
}

fn finite(field: &str, v: f64) -> Result<f64, SpecError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(bad(field, format!("must be a finite number, got {v}")))
    }
}

fn non_negative(field: &str, v: f64) -> Result<f64, SpecError> {
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(bad(field, format!("must be zero or positive, got {v}")))
    }
}

fn positive_real(field: &str, v: f64) -> Result<f64, SpecError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(bad(field, format!("must be a positive number, got {v}")))
    }
}

fn in_range(field: &str, v: f64, shown: &str, ok: impl Fn(f64) -> bool) -> Result<f64, SpecError> {
    if v.is_finite() && ok(v) {
        Ok(v)
    } else {
        Err(bad(field, format!("must be in {shown}, got {v}")))
    }
}

impl From<&ResolvedSpec> for JobSpec {
    /// The resolved spec with every field explicit, as echoed to `spec.toml` and `GetJob`.
    fn from(s: &ResolvedSpec) -> Self {
        let kind = serde_json::to_value(s.kind).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default();
        let irl = s.irl.as_ref();
        JobSpec {
            kind,
            name: Some(s.name.clone()),
            env: s.env.clone(),
            seed: Some(s.seed),
            // Derived for looped irl jobs, so not echoed there.
            total_env_steps: irl.is_none_or(|i| i.algorithm.is_adversarial()).then_some(s.total_env_steps),
            algorithm: irl.map(|i| i.algorithm.name().to_string()),
            dataset: irl.map(|i| i.dataset.clone()),
            expert_trajs: irl.map(|i| i.expert_trajs),
            horizon: (s.horizon > 0).then_some(s.horizon),
            irl: irl.map(|i| {
                // Echo only the keys that apply, so the echo resolves to the same job.
                let looped = !i.algorithm.is_adversarial();
                let lp = |v| looped.then_some(v);
                IrlSpec {
                    iterations: lp(i.iterations),
                    sac_steps_per_iter: looped.then_some(i.sac_steps_per_iter),
                    agent_trajs_per_iter: lp(i.agent_trajs_per_iter),
                    disc_iters: lp(i.disc_iters),
                    disc_batch: Some(i.disc_batch),
                    reward_steps_per_iter: lp(i.reward_steps_per_iter),
                    reward_lr: looped.then_some(i.reward_lr),
                    reward_weight_decay: Some(i.reward_weight_decay),
                    cov_with_expert: Some(i.cov_with_expert),
                    resample_episodes: Some(i.resample_episodes),
                    eval_every: lp(i.eval_every),
                    constraint: looped.then(|| {
                        match i.constraint {
                            Constraint::WeightClip => "weight-clip",
                            Constraint::GradientPenalty => "gradient-penalty",
                        }
                        .into()
                    }),
                    divergence: i.divergence.map(|d| serde_json::to_value(d).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default()),
                    reward_source: Some(
                        match i.reward_source {
                            RewardSource::Reward => "reward",
                            RewardSource::Critic => "critic",
                        }
                        .into(),
                    ),
                    reward_scale: (!looped).then_some(i.reward_scale),
                    normalize_obs: Some(i.normalize_obs),
                }
            }),
            critic: irl.map(|i| CriticSpec {
                optimizer: Some(i.critic.optimizer.name().to_string()),
                lr: Some(i.critic.lr),
                weight_decay: Some(i.critic.weight_decay),
                clip: Some(i.critic.clip),
                lambda: Some(i.critic.lambda),
                blocks: Some(i.critic.blocks),
                hidden: Some(i.critic.hidden),
            }),
            reward: match (irl, &s.reward_checkpoint) {
                // f-MAX-RKL and GAIL learn no reward net, so they have no reward section.
                (Some(i), _) if matches!(i.algorithm, Algorithm::FMaxRkl | Algorithm::Gail) => None,
                (Some(i), _) => {
                    let bg = i.reward_background.as_ref();
                    Some(RewardSpec {
                        hidden: Some(i.reward_hidden),
                        checkpoint: None,
                        bound: Some(i.reward_bound.name().into()),
                        inputs: i.reward_inputs.clone().unwrap_or_default(),
                        background_low: bg.map(|b| b.low.clone()).unwrap_or_default(),
                        background_high: bg.map(|b| b.high.clone()).unwrap_or_default(),
                        background_weight: bg.map(|b| b.weight),
                        background_states: bg.map(|b| b.states),
                        background_slope: bg.map(|b| b.slope),
                        gradient_penalty: bg.map(|b| b.gradient_penalty),
                        input_noise: (i.reward_input_noise > 0.0).then_some(i.reward_input_noise),
                        scale: None,
                    })
                }
                (None, Some(c)) => Some(RewardSpec { checkpoint: Some(c.clone()), scale: Some(s.reward_scale), ..Default::default() }),
                (None, None) => None,
            },
            collect: s.collect.as_ref().map(|c| CollectSpec {
                job: c.job.clone(),
                checkpoint: c.checkpoint.clone(),
                episodes: Some(c.episodes),
                deterministic: Some(c.deterministic),
                random: Some(c.random),
            }),
            sac: Some(SacSpec {
                hidden: s.sac.hidden.clone(),
                lr: Some(s.sac.lr),
                batch_size: Some(s.sac.batch_size),
                buffer_size: Some(s.sac.buffer_size),
                gamma: Some(s.sac.gamma),
                tau: Some(s.sac.tau),
                alpha: s.sac.alpha,
                initial_alpha: Some(s.sac.initial_alpha),
                target_entropy: s.sac.target_entropy,
                learning_starts: Some(s.sac.learning_starts),
                update_to_data: Some(s.sac.update_to_data),
                rate_tolerance: Some(s.sac.rate_tolerance),
                push_every: Some(s.sac.push_every),
                auto_alpha: Some(s.sac.alpha.is_none()),
                noise_correlation: Some(s.sac.noise_correlation),
            }),
            rollout: Some(RolloutSpec {
                envs_per_worker: Some(s.rollout.envs_per_worker),
                batch_steps: Some(s.rollout.batch_steps),
                max_workers: Some(s.rollout.max_workers),
            }),
            eval: Some(EvalSpec { every_steps: Some(s.eval.every_steps), episodes: Some(s.eval.episodes) }),
            learner: Some(LearnerSpec { device: Some(s.learner.device.clone()), threads: Some(s.learner.threads) }),
        }
    }
}

/// A TOML job spec that does not parse. It shows as the parser's whole report on one
/// line (the message and the excerpt of the source it points at); `message` is the
/// message alone, for text the user did not write (a generated sweep point).
#[derive(Debug, thiserror::Error)]
#[error("{}", .0.to_string().trim().replace('\n', " "))]
pub struct TomlSpecError(#[from] toml::de::Error);

impl TomlSpecError {
    pub fn message(&self) -> &str {
        self.0.message()
    }
}

/// Parses a TOML job spec into the wire type; unknown keys are refused with their name.
pub fn parse_toml(text: &str) -> Result<JobSpec, TomlSpecError> {
    Ok(toml::from_str(text)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(toml: &str) -> JobSpec {
        parse_toml(toml).unwrap()
    }

    fn resolve_offline(s: &JobSpec) -> Result<ResolvedSpec, SpecError> {
        resolve(s, None)
    }

    #[test]
    fn defaults_are_the_sb3_values() {
        let s = resolve_offline(&spec("kind = \"rl\"\nenv = \"Hopper-v5\"")).unwrap();
        assert_eq!(s.sac.hidden, [256, 256]);
        assert_eq!((s.sac.lr, s.sac.batch_size, s.sac.buffer_size, s.sac.gamma, s.sac.tau), (3e-4, 256, 1_000_000, 0.99, 0.005));
        assert_eq!((s.sac.alpha, s.sac.initial_alpha, s.sac.learning_starts, s.sac.update_to_data), (None, 1.0, 10_000, 1.0));
    }

    #[test]
    fn the_reward_net_keys_are_refused_where_no_reward_net_is_learned() {
        let irl = |algorithm: &str, reward: &str| {
            let text = format!("kind = \"irl\"\nenv = \"Hopper-v5\"\ndataset = \"d\"\nhorizon = 10\nalgorithm = \"{algorithm}\"\n[reward]\n{reward}");
            resolve(&parse_toml(&text).unwrap(), None)
        };
        let err = irl("gail", "hidden = 32").unwrap_err().to_string();
        assert_eq!(err, "reward.hidden: does not apply to gail (its discriminator scores states; it learns no reward net)");
        assert!(irl("f-max-rkl", "inputs = [0]").unwrap_err().to_string().starts_with("reward.inputs: does not apply to f-max-rkl"));
        let airl = irl("airl", "hidden = 32\nbound = \"tanh\"\ninputs = [0, 1]").unwrap().irl.unwrap();
        assert_eq!((airl.reward_hidden, airl.reward_bound, airl.reward_inputs), (32, crate::store::checkpoint::RewardBound::Tanh, Some(vec![0, 1])));
    }

    #[test]
    fn reward_bound_defaults_to_tanh_for_st_irl_and_clamp_otherwise() {
        use crate::store::checkpoint::RewardBound;
        let irl = |algo: &str, extra: &str| format!("kind = \"irl\"\nenv = \"Hopper-v5\"\ndataset = \"d\"\nhorizon = 1000\nalgorithm = \"{algo}\"\n{extra}");
        let bound = |text: &str| resolve_offline(&spec(text)).map(|s| s.irl.unwrap().reward_bound);
        assert_eq!(bound(&irl("st-irl", "")).unwrap(), RewardBound::Tanh);
        assert_eq!(bound(&irl("f-irl", "")).unwrap(), RewardBound::Clamp);
        assert_eq!(bound(&irl("st-irl", "[reward]\nbound = \"clamp\"")).unwrap(), RewardBound::Clamp);
        assert_eq!(bound(&irl("airl", "[reward]\nbound = \"tanh\"")).unwrap(), RewardBound::Tanh);
        let err = bound(&irl("st-irl", "[reward]\nbound = \"sigmoid\"")).unwrap_err();
        assert_eq!(err.to_string(), "reward.bound: unknown bound `sigmoid`; expected clamp or tanh");
        let transfer = resolve_offline(&spec("kind = \"rl\"\nenv = \"stirl/PointMazeIV-v0\"\n[reward]\ncheckpoint = \"j-1\"\nbound = \"tanh\""));
        assert!(transfer.unwrap_err().to_string().starts_with("reward.bound: only applies to irl jobs"));
    }

    /// A one-trajectory PointMaze dataset `d-1` (4-wide observations), for lookups.
    fn point_maze_dataset() -> DatasetMeta {
        DatasetMeta {
            id: "d-1".into(),
            env: "stirl/PointMaze-v0".into(),
            horizon: 100,
            episodes: 1,
            obs_dim: 4,
            act_dim: 0,
            returns: vec![],
            mean_return: None,
            source: String::new(),
            seed: None,
            state_only: true,
            success_rate: None,
        }
    }

    #[test]
    fn reward_inputs_are_distinct_coordinates_within_the_datasets_width() {
        let irl = |extra: &str| spec(&format!("kind = \"irl\"\nenv = \"stirl/PointMaze-v0\"\ndataset = \"d-1\"\n[reward]\n{extra}"));
        let lookup = |_: &str| Some(point_maze_dataset());
        let inputs = |text: &str| resolve(&irl(text), Some(&lookup)).map(|s| s.irl.unwrap().reward_inputs);
        assert_eq!(inputs("").unwrap(), None);
        assert_eq!(inputs("inputs = [0, 1]").unwrap(), Some(vec![0, 1]));
        assert_eq!(inputs("inputs = [1, 1]").unwrap_err().to_string(), "reward.inputs: coordinate 1 is listed twice");
        let noise = |algorithm: &str, text: &str| {
            let spec = spec(&format!("kind = \"irl\"\nenv = \"stirl/PointMaze-v0\"\ndataset = \"d-1\"\nalgorithm = \"{algorithm}\"\n[reward]\n{text}"));
            resolve(&spec, Some(&lookup)).map(|s| s.irl.unwrap().reward_input_noise).map_err(|e| e.to_string())
        };
        assert_eq!(noise("st-irl", ""), Ok(0.0));
        assert_eq!(noise("maxent-irl", "input_noise = 0.5"), Ok(0.5));
        assert_eq!(noise("st-irl", "input_noise = -0.0").map(f64::to_bits), Ok(0.0f64.to_bits()), "-0.0 is stored as 0.0");
        assert_eq!(noise("st-irl", "input_noise = -0.1"), Err("reward.input_noise: must be a finite number ≥ 0, got -0.1".into()));
        assert_eq!(
            noise("airl", "input_noise = 0.5"),
            Err("reward.input_noise: does not apply to airl (its reward g is trained inside the discriminator)".into())
        );
        assert!(noise("gail", "input_noise = 0.5").unwrap_err().starts_with("reward.input_noise: does not apply to gail"));
        let scaled = |extra: &str| resolve_offline(&spec(&format!("kind = \"rl\"\nenv = \"stirl/PointMazeIV-v0\"\n[reward]\n{extra}"))).map(|s| s.reward_scale);
        assert_eq!(scaled("checkpoint = \"j-1\"").unwrap(), 1.0);
        assert_eq!(scaled("checkpoint = \"j-1\"\nscale = 0.1").unwrap(), 0.1);
        assert_eq!(scaled("checkpoint = \"j-1\"\nscale = 0").unwrap_err().to_string(), "reward.scale: must be a finite number > 0, got 0");
        assert_eq!(
            scaled("scale = 0.1").unwrap_err().to_string(),
            "reward.scale: only applies to rl jobs with reward.checkpoint (it scales the frozen learned reward)"
        );
        let transfer = resolve_offline(&spec("kind = \"rl\"\nenv = \"stirl/PointMazeIV-v0\"\n[reward]\ncheckpoint = \"j-1\"\ninput_noise = 0.5"));
        assert!(transfer.unwrap_err().to_string().starts_with("reward.input_noise: only applies to irl jobs"));
        assert_eq!(inputs("inputs = [0, 4]").unwrap_err().to_string(), "reward.inputs: coordinate 4 is past the dataset's 4-wide observations (0 to 3)");
        let transfer = resolve_offline(&spec("kind = \"rl\"\nenv = \"stirl/PointMazeIV-v0\"\n[reward]\ncheckpoint = \"j-1\"\ninputs = [0]"));
        assert!(transfer.unwrap_err().to_string().starts_with("reward.inputs: only applies to irl jobs"));
    }

    #[test]
    fn airl_needs_two_states_per_trajectory() {
        let airl = spec("kind = \"irl\"\nenv = \"stirl/PointMaze-v0\"\ndataset = \"d-1\"\nalgorithm = \"airl\"");
        let one_state = |_: &str| Some(DatasetMeta { horizon: 1, ..point_maze_dataset() });
        let err = resolve(&airl, Some(&one_state)).unwrap_err().to_string();
        assert_eq!(err, "dataset: `d-1` holds 1 state per trajectory; airl scores transitions between consecutive states");
        let lookup = |_: &str| Some(point_maze_dataset());
        assert!(resolve(&airl, Some(&lookup)).is_ok());
    }

    #[test]
    fn reward_background_is_a_box_as_wide_as_the_observations() {
        let irl = |algorithm: &str, extra: &str| {
            spec(&format!("kind = \"irl\"\nenv = \"stirl/PointMaze-v0\"\ndataset = \"d-1\"\nalgorithm = \"{algorithm}\"\n[reward]\n{extra}"))
        };
        let lookup = |_: &str| Some(point_maze_dataset());
        let background = |algorithm: &str, text: &str| resolve(&irl(algorithm, text), Some(&lookup)).map(|s| s.irl.unwrap().reward_background);
        let err = |algorithm: &str, text: &str| background(algorithm, text).unwrap_err().to_string();
        assert_eq!(background("st-irl", "").unwrap(), None);
        let box4 = "background_low = [0, 0, 0, 0]\nbackground_high = [1, 1, 0, 0]";
        assert_eq!(
            background("st-irl", box4).unwrap(),
            Some(Background { low: vec![0.0; 4], high: vec![1.0, 1.0, 0.0, 0.0], weight: 1.0, states: 1_000, slope: 0.0, gradient_penalty: 0.0 })
        );
        assert_eq!(
            background("f-irl", &format!("{box4}\nbackground_weight = 5\nbackground_states = 10")).unwrap().map(|b| (b.weight, b.states)),
            Some((5.0, 10))
        );
        assert_eq!(
            err("st-irl", "background_weight = 2"),
            "reward.background_low: needs background_high beside it, one bound each per observation coordinate (got 0 and 0)"
        );
        assert_eq!(
            err("st-irl", "background_low = [0, 0]\nbackground_high = [1, 1]"),
            "reward.background_low: has 2 bounds; the dataset's observations are 4 wide"
        );
        assert_eq!(
            err("st-irl", "background_low = [0, 0, 2, 0]\nbackground_high = [1, 1, 1, 0]"),
            "reward.background_low: coordinate 2: need finite bounds with low ≤ high, got [2, 1]"
        );
        assert_eq!(err("st-irl", &format!("{box4}\nbackground_weight = 0")), "reward.background_weight: must be a positive number, got 0");
        assert_eq!(err("st-irl", &format!("{box4}\nbackground_states = 100001")), "reward.background_states: 100001 is above the limit of 100000");
        assert_eq!(background("st-irl", &format!("{box4}\nbackground_slope = 3")).unwrap().map(|b| b.slope), Some(3.0));
        assert_eq!(err("st-irl", &format!("{box4}\nbackground_slope = -1")), "reward.background_slope: must be a finite number ≥ 0, got -1");
        assert_eq!(background("st-irl", &format!("{box4}\ngradient_penalty = 10")).unwrap().map(|b| b.gradient_penalty), Some(10.0));
        assert_eq!(err("st-irl", &format!("{box4}\ngradient_penalty = nan")), "reward.gradient_penalty: must be a finite number ≥ 0, got NaN");
        assert_eq!(
            err("st-irl", "gradient_penalty = 10"),
            "reward.gradient_penalty: is taken on background states: set reward.background_low and background_high too"
        );
        assert_eq!(err("gail", box4), "reward.background_low: does not apply to gail; only st-irl and f-irl (the covariance reward loss) take it");
        // The refusal names a key the spec sets, not one it left out.
        assert_eq!(
            err("maxent-irl", "background_slope = 0.2"),
            "reward.background_slope: does not apply to maxent-irl; only st-irl and f-irl (the covariance reward loss) take it"
        );
        let transfer = resolve_offline(&spec(&format!("kind = \"rl\"\nenv = \"stirl/PointMazeIV-v0\"\n[reward]\ncheckpoint = \"j-1\"\n{box4}")));
        assert!(transfer.unwrap_err().to_string().starts_with("reward.background_low: only applies to irl jobs"));
        let transfer = resolve_offline(&spec("kind = \"rl\"\nenv = \"stirl/PointMazeIV-v0\"\n[reward]\ncheckpoint = \"j-1\"\nbackground_weight = 200"));
        assert!(transfer.unwrap_err().to_string().starts_with("reward.background_weight: only applies to irl jobs"));
    }

    #[test]
    fn alpha_is_automatic_for_rl_and_fixed_for_irl_unless_asked() {
        let irl = "kind = \"irl\"\nenv = \"Hopper-v5\"\ndataset = \"d\"\nhorizon = 1000\n";
        let alpha = |text: &str| resolve_offline(&spec(text)).map(|s| s.sac.alpha);
        assert_eq!(alpha("kind = \"rl\"\nenv = \"Hopper-v5\"").unwrap(), None);
        assert_eq!(alpha(irl).unwrap(), Some(0.2));
        assert_eq!(alpha(&format!("{irl}[sac]\nauto_alpha = true")).unwrap(), None);
        assert_eq!(alpha(&format!("{irl}[sac]\nauto_alpha = false")).unwrap(), Some(0.2));
        assert_eq!(alpha("kind = \"rl\"\nenv = \"Hopper-v5\"\n[sac]\nalpha = 0.1\nauto_alpha = false").unwrap(), Some(0.1));
        let err = alpha(&format!("{irl}[sac]\nalpha = 0.1\nauto_alpha = true")).unwrap_err();
        assert_eq!((err.field.as_str(), err.problem.as_str()), ("sac.alpha", "a fixed α = 0.1 conflicts with sac.auto_alpha = true"));
        let err = alpha("kind = \"rl\"\nenv = \"Hopper-v5\"\n[sac]\nauto_alpha = false").unwrap_err();
        assert_eq!((err.field.as_str(), err.problem.as_str()), ("sac.auto_alpha", "false needs a fixed sac.alpha"));
    }

    #[test]
    fn resolving_the_echoed_spec_is_idempotent() {
        // A restarted server re-resolves the stored echo, so every kind must survive it.
        let irl = "kind = \"irl\"\nenv = \"Hopper-v5\"\ndataset = \"d\"\nhorizon = 1000\n";
        for text in [
            "kind = \"rl\"\nenv = \"Hopper-v5\"\n[sac]\nalpha = 0.2".to_string(),
            "kind = \"rl\"\nenv = \"stirl/PointMazeIV-v0\"\n[reward]\ncheckpoint = \"j-1\"".to_string(),
            "kind = \"collect\"\nenv = \"Hopper-v5\"\n[collect]\nrandom = true".to_string(),
            format!("{irl}algorithm = \"st-irl\""),
            format!("{irl}algorithm = \"f-irl\"\n[irl]\ndivergence = \"js\""),
            format!("{irl}algorithm = \"gail\"\ntotal_env_steps = 20000"),
            format!("{irl}algorithm = \"f-max-rkl\""),
            format!("{irl}algorithm = \"st-irl\"\n[sac]\nauto_alpha = true"),
        ] {
            // Offline, the expert return is NaN (no dataset), which never equals itself.
            let offline = |spec: &JobSpec| {
                let mut r = resolve_offline(spec).unwrap();
                if let Some(i) = r.irl.as_mut() {
                    i.expert_return = 0.0;
                }
                r
            };
            let s = offline(&spec(&text));
            assert_eq!(offline(&JobSpec::from(&s)), s, "{text}");
        }
    }

    #[test]
    fn the_adversarial_baselines_take_the_schedule_of_section_5() {
        let s = resolve_offline(&spec("kind = \"irl\"\nenv = \"Hopper-v5\"\ndataset = \"d\"\nhorizon = 1000\nalgorithm = \"gail\"")).unwrap();
        let i = s.irl.as_ref().unwrap();
        assert_eq!((s.sac.learning_starts, s.sac.update_to_data, s.sac.batch_size, s.total_env_steps), (5_000, 0.1, 256, 1_000_000));
        assert_eq!((i.disc_batch, i.critic.lambda, i.critic.lr, i.critic.blocks, i.critic.hidden), (256, 4.0, 3e-4, 2, 128));
        assert_eq!((i.reward_scale, i.normalize_obs), (0.2, true));
        let cheetah = resolve_offline(&spec("kind = \"irl\"\nenv = \"HalfCheetah-v5\"\ndataset = \"d\"\nhorizon = 1000\nalgorithm = \"f-max-rkl\"")).unwrap();
        assert_eq!(cheetah.irl.as_ref().map(|i| (i.reward_scale, i.normalize_obs)), Some((2.0, false)));
        let looped =
            resolve_offline(&spec("kind = \"irl\"\nenv = \"Hopper-v5\"\ndataset = \"d\"\nhorizon = 1000\nalgorithm = \"gail\"\n[irl]\niterations = 5"));
        assert_eq!(looped.unwrap_err().to_string(), "irl.iterations: does not apply to gail (replay-based: set total_env_steps and eval.every_steps)");
        let scale = resolve_offline(&spec("kind = \"irl\"\nenv = \"Hopper-v5\"\ndataset = \"d\"\nhorizon = 1000\n[irl]\nreward_scale = 1.0"));
        assert!(scale.unwrap_err().to_string().starts_with("irl.reward_scale: only applies"));
    }

    #[test]
    fn the_irl_loop_normalises_observations_only_when_asked() {
        let base = "kind = \"irl\"\nenv = \"Hopper-v5\"\ndataset = \"d\"\nhorizon = 1000\n";
        let plain = resolve_offline(&spec(base)).unwrap();
        assert!(!plain.irl.unwrap().normalize_obs);
        let asked = resolve_offline(&spec(&format!("{base}[irl]\nnormalize_obs = true"))).unwrap();
        assert!(asked.irl.unwrap().normalize_obs);
    }

    #[test]
    fn a_negative_learning_rate_names_the_field() {
        let err = resolve_offline(&spec("kind = \"rl\"\nenv = \"Hopper-v5\"\n[sac]\nlr = -0.001")).unwrap_err();
        assert_eq!(err.to_string(), "sac.lr: must be a positive number, got -0.001");
    }

    #[test]
    fn noise_correlation_defaults_to_independent_noise_and_must_stay_below_one() {
        let base = "kind = \"rl\"\nenv = \"Hopper-v5\"\n";
        assert_eq!(resolve_offline(&spec(base)).unwrap().sac.noise_correlation, 0.0);
        assert_eq!(resolve_offline(&spec(&format!("{base}[sac]\nnoise_correlation = 0.9"))).unwrap().sac.noise_correlation, 0.9);
        for bad in ["1.0", "-0.1", "nan"] {
            let err = resolve_offline(&spec(&format!("{base}[sac]\nnoise_correlation = {bad}"))).unwrap_err();
            assert!(err.to_string().starts_with("sac.noise_correlation: must be in [0, 1), got"), "{err}");
        }
    }

    #[test]
    fn an_unknown_field_is_refused_by_name() {
        let err = parse_toml("kind = \"rl\"\nenv = \"Hopper-v5\"\n[sac]\nlearning_rate = 0.1").unwrap_err();
        assert!(err.message().starts_with("unknown field `learning_rate`"), "{err}");
        let shown = err.to_string();
        assert!(!shown.contains('\n') && shown.contains("learning_rate = 0.1"), "one line with the excerpt: {shown}");
    }

    #[test]
    fn an_unknown_kind_lists_the_known_ones() {
        let err = resolve_offline(&spec("kind = \"dqn\"\nenv = \"Hopper-v5\"")).unwrap_err();
        assert_eq!(err.to_string(), "kind: unknown job kind `dqn`; expected one of: rl, collect, irl");
    }

    #[test]
    fn other_bad_values_are_refused() {
        for (toml, field) in [
            ("[sac]\ngamma = 1.0", "sac.gamma"),
            ("[sac]\nbatch_size = 0", "sac.batch_size"),
            ("[sac]\nhidden = [0]", "sac.hidden"),
            ("[learner]\ndevice = \"tpu\"", "learner.device"),
            ("total_env_steps = 100", "sac.learning_starts"),
            ("[sac]\nrate_tolerance = 50\n[rollout]\nbatch_steps = 100", "sac.rate_tolerance"),
        ] {
            let err = resolve_offline(&spec(&format!("kind = \"rl\"\nenv = \"Hopper-v5\"\n{toml}"))).unwrap_err();
            assert_eq!(err.field, field, "{toml}: {err}");
        }
    }

    #[test]
    fn an_irl_budget_past_64_bits_is_refused() {
        // Found by tests/fuzz_inputs.rs: iterations × sac_steps_per_iter overflowed
        // (a panic in debug builds, a wrapped-around budget in release).
        let toml = "kind = \"irl\"\nenv = \"Hopper-v5\"\ndataset = \"d-1\"\n[irl]\niterations = 4294967295\nsac_steps_per_iter = 9223372036854775807";
        let err = resolve_offline(&spec(toml)).unwrap_err();
        assert_eq!(err.field, "irl.sac_steps_per_iter", "{err}");
        let toml = "kind = \"irl\"\nenv = \"Hopper-v5\"\ndataset = \"d-1\"\n[irl]\niterations = 2\nsac_steps_per_iter = 9223372036854775807";
        // 2 × (2^63 - 1) still fits; adding the default 1 000 learning_starts does not.
        assert_eq!(resolve_offline(&spec(toml)).unwrap_err().field, "irl.sac_steps_per_iter");
    }

    #[test]
    fn every_example_spec_parses_and_validates() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
        let mut seen: Vec<String> = Vec::new();
        let mut dirs = vec![root];
        while let Some(dir) = dirs.pop() {
            for entry in std::fs::read_dir(&dir).unwrap() {
                let path = entry.unwrap().path();
                if path.is_dir() {
                    dirs.push(path);
                } else if path.extension().is_some_and(|e| e == "toml") {
                    let text = std::fs::read_to_string(&path).unwrap();
                    let spec = parse_toml(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                    resolve_offline(&spec).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                    seen.push(path.file_name().unwrap().to_string_lossy().to_string());
                }
            }
        }
        // One per algorithm at f-IRL's MuJoCo settings, and the transfer example, at least.
        for expected in [
            "hopper_st_irl.toml",
            "hopper_maxent_irl.toml",
            "hopper_f_irl.toml",
            "hopper_gail.toml",
            "hopper_f_max_rkl.toml",
            "ant_st_irl.toml",
            "point_maze_iv.toml",
            "ant_expert.toml",
            "ant.toml",
            "ant_broken.toml",
        ] {
            assert!(seen.iter().any(|c| c == expected), "{expected} missing from {seen:?}");
        }
    }
}
