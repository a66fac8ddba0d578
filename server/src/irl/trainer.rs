//! One job's IRL state and its per-iteration update (docs/algorithms.md §4, steps 3–4):
//! fit the critic (or discriminator) on expert against agent states, then take
//! gradient steps on the reward.

use super::covariance::{covariance_loss, maxent_loss};
use super::discriminator::bce_loss;
use super::nets::{ResNet, RewardNet, RewardShape, OUTPUT_CLAMP};
use super::obs_norm::{maybe_apply, ObsNorm};
use super::wasserstein::{clip_weights, critic_loss, gradient_penalty, unit_slope_penalty};
use crate::metrics::timing::timed;
use crate::nn::checkpoint_error::CheckpointError;
use crate::nn::optim::{copy_named, OptimConfig, Optimizer, Rule};
use crate::nn::random;
use crate::spec::{Algorithm, Background, Constraint, CriticOptimizer, IrlSettings, RewardSource};
use crate::store::checkpoint::ObsNormStats;
use rand::seq::index::sample;
use rand::Rng;
use tch::{nn, Device, Kind, Tensor};

/// Scalars of one IRL iteration, for logging.
#[derive(Debug, Clone, Copy, Default)]
pub struct IrlLosses {
    /// `W_est` (ST-IRL), on all agent states against all expert states.
    pub wasserstein: Option<f64>,
    /// Critic or discriminator loss of the last fitting step.
    pub critic: Option<f64>,
    pub reward: f64,
    /// Mean `r_θ` over the last step's background states, when they are on.
    pub background: Option<f64>,
    /// Where `r_θ` stands after the reward steps.
    pub probe: RewardProbe,
}

/// `r_θ` after an iteration's reward steps, on the states the iteration saw: whether
/// the reward tells the expert from the agent, and how much of it sits at its bound,
/// where it has no gradient (docs/algorithms.md §6).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RewardProbe {
    /// Mean `r_θ` over every expert state.
    pub expert: f64,
    /// Mean `r_θ` over this iteration's agent states.
    pub agent: f64,
    /// Fraction of those expert and agent states with `|r_θ| ≥ 0.99 · bound`.
    pub at_bound: f64,
}

/// Wall-clock seconds of one `iterate`: the critic fit (with `W_est`), then the reward steps.
#[derive(Debug, Clone, Copy, Default)]
pub struct IrlTimes {
    pub critic_s: f64,
    pub reward_s: f64,
}

pub struct IrlTrainer {
    settings: IrlSettings,
    pub reward_vs: nn::VarStore,
    pub reward: RewardNet,
    reward_opt: Optimizer,
    pub critic_vs: nn::VarStore,
    pub critic: ResNet,
    critic_opt: Optimizer,
    /// `[N_E, T, d]`, normalised when `normalize_obs`.
    expert: Tensor,
    /// The expert's statistics, when `normalize_obs`: the reward and the critic
    /// see normalised states only.
    norm: Option<ObsNorm>,
    device: Device,
}

fn critic_optimizer(s: &IrlSettings) -> OptimConfig {
    let c = &s.critic;
    let base = match c.optimizer {
        CriticOptimizer::RmsProp => OptimConfig::rmsprop(c.lr),
        CriticOptimizer::Sgd => OptimConfig::sgd(c.lr),
        // WGAN-GP's Adam uses betas (0, 0.9).
        CriticOptimizer::Adam if s.algorithm == Algorithm::StIrl && s.constraint == Constraint::GradientPenalty => {
            OptimConfig { rule: Rule::Adam { beta1: 0.0, beta2: 0.9, eps: 1e-8 }, ..OptimConfig::adam(c.lr) }
        }
        CriticOptimizer::Adam => OptimConfig::adam(c.lr),
    };
    base.with_weight_decay(c.weight_decay)
}

impl IrlTrainer {
    /// `expert` holds the expert states `s_1..s_T`, `[N_E, T, d]`.
    pub fn new(settings: IrlSettings, expert: Tensor, device: Device) -> Self {
        let obs_dim = expert.size()[2];
        let reward_vs = nn::VarStore::new(device);
        let reward = RewardNet::new(
            &reward_vs.root(),
            obs_dim,
            &RewardShape { hidden: settings.reward_hidden as i64, bound: settings.reward_bound, inputs: settings.reward_inputs.clone() },
        );
        let reward_opt = Optimizer::new(&reward_vs, OptimConfig::adam(settings.reward_lr).with_weight_decay(settings.reward_weight_decay));
        let critic_vs = nn::VarStore::new(device);
        // The Wasserstein critic is unclamped; discriminator logits are clamped to ±10.
        let clamp = (settings.algorithm != Algorithm::StIrl).then_some(OUTPUT_CLAMP);
        let critic = ResNet::new(&critic_vs.root(), obs_dim, settings.critic.hidden as i64, settings.critic.blocks as usize, clamp);
        let critic_opt = Optimizer::new(&critic_vs, critic_optimizer(&settings));
        let expert = expert.to_kind(Kind::Float).to_device(device);
        let norm = settings.normalize_obs.then(|| ObsNorm::from_expert(&expert.flatten(0, 1)));
        let expert = maybe_apply(norm.as_ref(), &expert);
        Self { reward_vs, reward, reward_opt, critic_vs, critic, critic_opt, expert, norm, settings, device }
    }

    /// The expert statistics the reward was learned with, for its manifest.
    pub fn obs_norm(&self) -> Option<ObsNormStats> {
        self.norm.as_ref().map(ObsNorm::stats)
    }

    /// The reward SAC trains on, for the states the actions were taken in.
    pub fn relabel(&self, obs: &Tensor) -> Tensor {
        let obs = maybe_apply(self.norm.as_ref(), obs);
        tch::no_grad(|| match self.settings.reward_source {
            RewardSource::Reward => self.reward.forward(&obs),
            RewardSource::Critic => self.critic.forward(&obs),
        })
    }

    fn flat_expert(&self) -> Tensor {
        self.expert.flatten(0, 1)
    }

    /// One IRL iteration on this iteration's agent states `[N, T, d]`.
    pub fn iterate(&mut self, agent: &Tensor, rng: &mut impl Rng) -> (IrlLosses, IrlTimes) {
        let agent = maybe_apply(self.norm.as_ref(), &agent.to_device(self.device));
        let mut losses = IrlLosses::default();
        let ((), critic_s) = timed(|| {
            if self.settings.algorithm != Algorithm::MaxEntIrl {
                losses.critic = Some(self.fit_critic(&agent.flatten(0, 1), rng));
            }
            if self.settings.algorithm == Algorithm::StIrl {
                let w = tch::no_grad(|| -critic_loss(&self.critic.forward(&agent), &self.critic.forward(&self.expert)));
                losses.wasserstein = Some(f64::try_from(w).unwrap_or(f64::NAN));
            }
        });
        let ((), reward_s) = timed(|| {
            for _ in 0..self.settings.reward_steps_per_iter {
                (losses.reward, losses.background) = self.reward_step(&agent, rng);
            }
        });
        losses.probe = self.probe(&agent);
        (losses, IrlTimes { critic_s, reward_s })
    }

    fn probe(&self, agent: &Tensor) -> RewardProbe {
        tch::no_grad(|| {
            let expert = self.reward.forward(&self.flat_expert());
            let agent = self.reward.forward(&agent.flatten(0, 1));
            let both = Tensor::cat(&[&expert, &agent], 0);
            let at_bound = both.abs().ge(0.99 * OUTPUT_CLAMP).to_kind(Kind::Float).mean(Kind::Float);
            // One read back to the host for the three figures.
            let figures = Tensor::stack(&[expert.mean(Kind::Float), agent.mean(Kind::Float), at_bound], 0);
            match Vec::<f64>::try_from(figures.to_kind(Kind::Double)).as_deref() {
                Ok(&[expert, agent, at_bound]) => RewardProbe { expert, agent, at_bound },
                _ => RewardProbe { expert: f64::NAN, agent: f64::NAN, at_bound: f64::NAN },
            }
        })
    }

    fn rows(&self, states: &Tensor, n: usize, rng: &mut impl Rng) -> Tensor {
        let len = states.size()[0];
        let idx: Vec<i64> = (0..n).map(|_| rng.random_range(0..len)).collect();
        states.index_select(0, &Tensor::from_slice(&idx).to_device(self.device))
    }

    /// `disc_iters` steps of the critic (or discriminator); returns the last step's loss.
    /// Each step scores agent and expert rows in one forward pass, and only the last
    /// loss is read back to the host.
    fn fit_critic(&mut self, agent: &Tensor, rng: &mut impl Rng) -> f64 {
        let expert = self.flat_expert();
        let batch = self.settings.disc_batch as usize;
        let mut loss = Tensor::from(f64::NAN);
        for _ in 0..self.settings.disc_iters {
            let e = self.rows(&expert, batch, rng);
            let a = self.rows(agent, batch, rng);
            let scores = self.critic.forward(&Tensor::cat(&[&a, &e], 0));
            let (agent_scores, expert_scores) = (scores.narrow(0, 0, batch as i64), scores.narrow(0, batch as i64, batch as i64));
            loss = match (self.settings.algorithm, self.settings.constraint) {
                (Algorithm::StIrl, Constraint::WeightClip) => critic_loss(&agent_scores, &expert_scores),
                (Algorithm::StIrl, Constraint::GradientPenalty) => {
                    let eps = random::uniform(rng, &[batch as i64], self.device);
                    let critic = &self.critic;
                    critic_loss(&agent_scores, &expert_scores) + self.settings.critic.lambda * gradient_penalty(|x| critic.forward(x), &e, &a, &eps)
                }
                _ => bce_loss(&expert_scores, &agent_scores),
            };
            self.critic_opt.minimize(&loss);
            if self.settings.algorithm == Algorithm::StIrl && self.settings.constraint == Constraint::WeightClip {
                clip_weights(self.critic_opt.params(), self.settings.critic.clip);
            }
        }
        f64::try_from(&loss).unwrap_or(f64::NAN)
    }

    /// The covariance sample: the agent's trajectories, plus (f-IRL's quirk)
    /// `resample_episodes` expert ones, with replacement when there are fewer.
    fn covariance_sample(&self, agent: &Tensor, rng: &mut impl Rng) -> Tensor {
        let n_expert = self.expert.size()[0] as usize;
        let k = self.settings.resample_episodes as usize;
        if !self.settings.cov_with_expert || k == 0 {
            return agent.shallow_clone();
        }
        let idx: Vec<i64> = if n_expert < k {
            (0..k).map(|_| rng.random_range(0..n_expert) as i64).collect()
        } else {
            sample(rng, n_expert, k).into_iter().map(|i| i as i64).collect()
        };
        let expert = self.expert.index_select(0, &Tensor::from_slice(&idx).to_device(self.device));
        Tensor::cat(&[agent, &expert], 0)
    }

    /// `states` plus Gaussian noise of std `reward.input_noise` (docs/algorithms.md,
    /// "Input noise"): the reward loss scores these, the critic the clean ones.
    fn jitter(&self, states: &Tensor, rng: &mut impl Rng) -> Tensor {
        let std = self.settings.reward_input_noise;
        if std == 0.0 {
            return states.shallow_clone();
        }
        states + random::normal(rng, &states.size(), self.device) * std
    }

    /// One reward step; returns the loss and, with background states, their mean reward.
    fn reward_step(&mut self, agent: &Tensor, rng: &mut impl Rng) -> (f64, Option<f64>) {
        let (mut loss, spread) = match self.settings.algorithm {
            Algorithm::MaxEntIrl => {
                let horizon = agent.size()[1];
                let (agent, expert) = (self.jitter(&agent.flatten(0, 1), rng), self.jitter(&self.flat_expert(), rng));
                (maxent_loss(&self.reward.forward(&agent), &self.reward.forward(&expert), horizon), None)
            }
            algorithm => {
                let states = self.covariance_sample(agent, rng);
                let scores = tch::no_grad(|| self.critic.forward(&states));
                let h = match (algorithm, self.settings.divergence) {
                    (Algorithm::FIrl, Some(d)) => d.h(&scores),
                    _ => scores,
                };
                (covariance_loss(&h, &self.reward.forward(&self.jitter(&states, rng))), Some(per_state_spread(&h)))
            }
        };
        let mut background = None;
        if let (Some(b), Some(spread)) = (self.settings.reward_background.clone(), spread) {
            // Drawn in raw units, then normalised like the agent's states.
            let raw = draw_background(&b, rng).to_device(self.device);
            let states = maybe_apply(self.norm.as_ref(), &raw);
            let expert = self.flat_expert();
            let expert_rewards = self.reward.forward(&expert);
            let caps = background_caps(&expert_rewards.detach(), &expert, &states, self.settings.reward_inputs.as_deref(), b.slope);
            let r = self.reward.forward(&states);
            background = Some(f64::try_from(r.mean(Kind::Float)).unwrap_or(f64::NAN));
            loss = background_penalty(&r, &caps, b.weight * spread) + &loss;
            if b.gradient_penalty > 0.0 {
                // The slope per raw unit, so that it is the same in every direction of
                // the observation space whatever the expert's spread along each axis.
                let slope = unit_slope_penalty(|u| self.reward.forward(&maybe_apply(self.norm.as_ref(), u)), &raw);
                loss = slope * (b.gradient_penalty * spread) + &loss;
            }
            loss = level_penalty(&expert_rewards, b.weight * spread) + &loss;
        }
        self.reward_opt.minimize(&loss);
        (f64::try_from(&loss).unwrap_or(f64::NAN), background)
    }

    /// Reward net, critic and their optimiser state, by name, for checkpoints.
    pub fn named_state(&self) -> Vec<(String, Tensor)> {
        let mut all: Vec<(String, Tensor)> = Vec::new();
        for (prefix, vs) in [("reward", &self.reward_vs), ("critic", &self.critic_vs)] {
            let mut v: Vec<_> = vs.variables().into_iter().map(|(n, t)| (format!("{prefix}.{n}"), t)).collect();
            v.sort_by(|a, b| a.0.cmp(&b.0));
            all.extend(v);
        }
        all.extend(self.reward_opt.state().into_iter().map(|(n, t)| (format!("optim.reward.{n}"), t)));
        all.extend(self.critic_opt.state().into_iter().map(|(n, t)| (format!("optim.critic.{n}"), t)));
        all
    }

    /// Loads what `named_state` saved.
    pub fn restore(&mut self, saved: &std::collections::HashMap<String, Tensor>) -> Result<(), CheckpointError> {
        copy_named(self.reward_vs.variables(), saved, "reward")?;
        copy_named(self.critic_vs.variables(), saved, "critic")?;
        self.reward_opt.load_state(saved, "optim.reward")?;
        self.critic_opt.load_state(saved, "optim.critic")
    }

    /// The reward net alone, as a PyTorch `state_dict` (`fc1.weight`, …).
    pub fn reward_state(&self) -> Vec<(String, Tensor)> {
        let mut v: Vec<_> = self.reward_vs.variables().into_iter().collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }
}

/// `b.states` states drawn uniformly from the box `[b.low, b.high]`, `[n, d]`.
fn draw_background(b: &Background, rng: &mut impl Rng) -> Tensor {
    let d = b.low.len();
    let u: Vec<f32> = (0..b.states as usize * d).map(|k| b.low[k % d] + rng.random::<f32>() * (b.high[k % d] - b.low[k % d])).collect();
    Tensor::from_slice(&u).view([b.states as i64, d as i64])
}

/// For each of the `[n, d]` background states `u`, its cap `r(e) - slope · ‖u - e‖`,
/// where `e` is the expert state nearest to it (Euclidean, over the coordinates the
/// reward reads) and `r(e)` its reward: `expert_rewards` are the `[m]` rewards of the
/// `[m, d]` expert states.
fn background_caps(expert_rewards: &Tensor, expert: &Tensor, background: &Tensor, inputs: Option<&[u32]>, slope: f64) -> Tensor {
    let read = |t: &Tensor| match inputs {
        Some(i) => t.index_select(1, &Tensor::from_slice(&i.iter().map(|&k| k as i64).collect::<Vec<_>>()).to_device(t.device())),
        None => t.shallow_clone(),
    };
    let (distance, nearest) = Tensor::cdist(&read(background), &read(expert), 2.0, None).min_dim(1, false);
    expert_rewards.index_select(0, &nearest) - distance * slope
}

/// `weight · (mean r_θ(expert))²`. The covariance loss does not see the reward's
/// level, and the cap pushes background states down to the expert state beside
/// them (below it, with a slope), dragging the shared net (expert states included)
/// towards the bound; this holds the expert states' mean at 0 instead, which SAC
/// trained on the frozen reward also needs (docs/algorithms.md, "The level").
fn level_penalty(expert_rewards: &Tensor, weight: f64) -> Tensor {
    expert_rewards.mean(Kind::Float).square() * weight
}

/// `weight · mean max(0, r_θ(u) - cap(u))²` over the background states' rewards: an
/// unvisited state may score no more than `cap(u)`, the reward of the expert state
/// nearest to it (docs/algorithms.md, "Background states"). Below its cap the net's
/// own extrapolation stands.
fn background_penalty(rewards: &Tensor, caps: &Tensor, weight: f64) -> Tensor {
    (rewards - caps).relu().square().mean(Kind::Float) * weight
}

/// The spread of `h` between trajectories, per state: `std_i(Σ_t h_it) / T`.
/// The covariance loss pulls on `r_θ` in proportion to it, and a weight-clipped
/// critic's scale is arbitrary (it follows `critic.clip`), so the background
/// penalty is scaled by it to keep `reward.background_weight` meaningful.
fn per_state_spread(h: &Tensor) -> f64 {
    let horizon = h.size()[1] as f64;
    let sums = h.sum_dim_intlist(1, false, Kind::Float);
    f64::try_from(sums.std(false)).unwrap_or(0.0) / horizon
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::{parse_toml, resolve};
    use rand::SeedableRng;

    fn settings(extra: &str) -> IrlSettings {
        let text = format!("kind = \"irl\"\nenv = \"stirl/PointMaze-v0\"\ndataset = \"d\"\nhorizon = 3\n[irl]\ndisc_iters = 2\ndisc_batch = 4\n{extra}");
        resolve(&parse_toml(&text).unwrap(), None).unwrap().irl.unwrap()
    }

    #[test]
    fn background_penalty_and_spread_match_hand_values() {
        // Caps 0.5, 0, 1: weight 2 · mean(0.5², 0, 2²) = 2 · 4.25/3 = 17/6; below a cap, nothing.
        let r = Tensor::from_slice(&[1.0f32, -2.0, 3.0]);
        let caps = Tensor::from_slice(&[0.5f32, 0.0, 1.0]);
        assert!((f64::try_from(background_penalty(&r, &caps, 2.0)).unwrap() - 17.0 / 6.0).abs() < 1e-5);
        // Trajectory sums 3 and 8: population std 2.5, over T = 2 states.
        let h = Tensor::from_slice(&[1.0f32, 2.0, 3.0, 5.0]).view([2, 2]);
        assert!((per_state_spread(&h) - 1.25).abs() < 1e-6);
    }

    /// Each background state takes the reward of its nearest expert state, measured
    /// over the reward's inputs only: coordinate 1 is ignored with `inputs = [0]`.
    /// A slope lowers the cap by the distance to that state.
    #[test]
    fn a_background_state_is_capped_by_its_nearest_expert_state() {
        let expert = Tensor::from_slice(&[0.0f32, 0.0, 1.0, 9.0, 3.0, 0.0]).view([3, 2]);
        let rewards = Tensor::from_slice(&[-5.0f32, 2.0, 7.0]);
        let background = Tensor::from_slice(&[0.4f32, 9.0, 0.6, 0.0, 2.5, 0.0]).view([3, 2]);
        let caps = |inputs: Option<&[u32]>, slope: f64| Vec::<f32>::try_from(background_caps(&rewards, &expert, &background, inputs, slope)).unwrap();
        assert_eq!(caps(None, 0.0), vec![2.0, -5.0, 7.0]);
        assert_eq!(caps(Some(&[0]), 0.0), vec![-5.0, 2.0, 7.0]);
        // Distances 0.6, 0.6 and 0.5 to the nearest states; slope 2 lowers by 1.2, 1.2, 1.0.
        let sloped = caps(None, 2.0);
        for (got, want) in sloped.iter().zip([0.8f32, -6.2, 6.0]) {
            assert!((got - want).abs() < 1e-5, "{sloped:?}");
        }
        // Expert rewards -5, 2, 7: mean 4/3, so weight 3 gives 3 · 16/9 = 16/3.
        assert!((f64::try_from(level_penalty(&rewards, 3.0)).unwrap() - 16.0 / 3.0).abs() < 1e-5);
    }

    /// `r_θ(s) = clamp(5 · relu(s), ±10)`: expert states 1, 2, 3 score 5, 10, 10 and agent
    /// states -1, 0.5, 4 score 0, 2.5, 10; three of the six sit at the bound.
    #[test]
    fn the_reward_probe_reports_means_and_the_share_at_the_bound() {
        let s = settings("[reward]\nbound = \"clamp\"\nhidden = 1\n");
        let trainer = IrlTrainer::new(s, Tensor::from_slice(&[1.0f32, 2.0, 3.0]).view([1, 3, 1]), Device::Cpu);
        let vars = trainer.reward_vs.variables();
        for (name, value) in [("fc1.weight", 1.0), ("fc1.bias", 0.0), ("fc2.weight", 1.0), ("fc2.bias", 0.0), ("fc3.weight", 5.0), ("fc3.bias", 0.0)] {
            let mut var = vars[name].shallow_clone();
            let _ = tch::no_grad(|| var.fill_(value));
        }
        let p = trainer.probe(&Tensor::from_slice(&[-1.0f32, 0.5, 4.0]).view([1, 3, 1]));
        assert!((p.expert - 25.0 / 3.0).abs() < 1e-5 && (p.agent - 12.5 / 3.0).abs() < 1e-5, "{p:?}");
        assert_eq!(p.at_bound, 0.5);
    }

    /// Expert states at s = +1 and agent states at s = -1 say nothing about s = ±3.
    /// Without background states the covariance loss tilts `r_θ` and the
    /// extrapolation at s = +3 runs past the expert's own reward; with them, no
    /// state scores above the expert's, and the expert still scores above the agent.
    #[test]
    fn background_states_cap_the_reward_off_the_data_at_the_experts() {
        let expert_states = Tensor::from_slice(&[1.0f32]).view([1, 1]);
        let states = Tensor::from_slice(&[1.0f32, 1.0, -1.0, -1.0]).view([4, 1, 1]).expand([4, 5, 1], false).contiguous();
        let h = Tensor::from_slice(&[2.0f32, 2.0, -2.0, -2.0]).view([4, 1]).expand([4, 5], false);
        let probe = Tensor::from_slice(&[1.0f32, -1.0, 3.0, -3.0]).view([4, 1]);
        let fit = |background: Option<Background>| {
            tch::manual_seed(0);
            let mut rng = rand::rngs::StdRng::seed_from_u64(0);
            let vs = nn::VarStore::new(Device::Cpu);
            let reward =
                RewardNet::new(&vs.root(), 1, &crate::irl::nets::RewardShape { hidden: 16, bound: crate::store::checkpoint::RewardBound::Tanh, inputs: None });
            let mut opt = Optimizer::new(&vs, OptimConfig::adam(1e-2));
            for _ in 0..300 {
                let mut loss = covariance_loss(&h, &reward.forward(&states));
                if let Some(b) = &background {
                    let u = draw_background(b, &mut rng);
                    let caps = background_caps(&reward.forward(&expert_states).detach(), &expert_states, &u, None, b.slope);
                    loss = background_penalty(&reward.forward(&u), &caps, b.weight * per_state_spread(&h)) + &loss;
                }
                opt.minimize(&loss);
            }
            Vec::<f32>::try_from(reward.forward(&probe)).unwrap()
        };
        let plain = fit(None);
        let held = fit(Some(Background { low: vec![-3.0], high: vec![3.0], weight: 1.0, states: 200, slope: 0.0, gradient_penalty: 0.0 }));
        assert!(plain[2] > plain[0], "without background the tilt runs on past the expert: {plain:?}");
        assert!(held[0] > held[1] + 1.0, "the expert still scores above the agent: {held:?}");
        let gap = held[0] - held[1];
        assert!(held[2] < held[0] + 0.1 * gap && held[3] < held[0], "nothing off the data above the expert: held {held:?} vs plain {plain:?}");
    }

    /// With `normalize_obs`, the reward SAC sees and the manifest's statistics are
    /// those of the expert states, and an iteration trains on normalised states.
    #[test]
    fn normalize_obs_feeds_the_reward_expert_normalised_states() {
        tch::manual_seed(0);
        // Two 3-step expert trajectories of 2-d states; coordinate 0 is 1..6 (mean 3.5),
        // coordinate 1 is constant 2 (std floored).
        let expert = Tensor::from_slice(&[1.0f32, 2.0, 2.0, 2.0, 3.0, 2.0, 4.0, 2.0, 5.0, 2.0, 6.0, 2.0]).view([2, 3, 2]);
        let plain = IrlTrainer::new(settings(""), expert.shallow_clone(), Device::Cpu);
        assert!(plain.obs_norm().is_none());
        let trainer = IrlTrainer::new(settings("normalize_obs = true"), expert, Device::Cpu);
        let stats = trainer.obs_norm().unwrap();
        assert_eq!(stats.mean, vec![3.5, 2.0]);
        assert!((stats.std[0] - (17.5f32 / 6.0).sqrt()).abs() < 1e-6 && stats.std[1] <= 1e-6, "{stats:?}");

        let obs = Tensor::from_slice(&[3.5f32, 2.0, 6.0, 2.0]).view([2, 2]);
        let by_hand = Tensor::from_slice(&[0.0f32, 0.0, 2.5 / stats.std[0], 0.0]).view([2, 2]);
        let want = tch::no_grad(|| trainer.reward.forward(&by_hand));
        assert!(trainer.relabel(&obs).allclose(&want, 1e-5, 1e-5, false));

        let mut trainer = trainer;
        let agent = Tensor::from_slice(&[0.0f32; 12]).view([2, 3, 2]);
        let (losses, _) = trainer.iterate(&agent, &mut rand::rngs::StdRng::seed_from_u64(0));
        assert!(losses.wasserstein.is_some_and(f64::is_finite) && losses.reward.is_finite(), "{losses:?}");
    }

    /// `reward.input_noise` adds N(0, σ²) to each coordinate of the states the reward
    /// loss scores, drawn from the job's RNG (the same seed gives the same noise);
    /// at 0 the states pass through untouched.
    #[test]
    fn input_noise_jitters_the_reward_losss_states_by_its_std() {
        let expert = Tensor::zeros([1, 3, 2], (Kind::Float, Device::Cpu));
        let states = Tensor::full([5_000, 2], 1.5, (Kind::Float, Device::Cpu));
        let clean = IrlTrainer::new(settings(""), expert.shallow_clone(), Device::Cpu);
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        assert!(clean.jitter(&states, &mut rng).equal(&states));

        let noisy = IrlTrainer::new(settings("[reward]\ninput_noise = 0.3"), expert, Device::Cpu);
        let draw = |seed| noisy.jitter(&states, &mut rand::rngs::StdRng::seed_from_u64(seed));
        let noise = draw(7) - &states;
        let (mean, std) = (f64::try_from(noise.mean(Kind::Float)).unwrap(), f64::try_from(noise.std(true)).unwrap());
        assert!(mean.abs() < 0.02 && (std - 0.3).abs() < 0.01, "noise mean {mean}, std {std}");
        assert!(draw(7).equal(&draw(7)) && !draw(7).equal(&draw(8)));
    }
}
