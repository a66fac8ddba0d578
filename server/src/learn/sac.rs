//! Soft Actor-Critic (Haarnoja et al., 2018), as pinned down in docs/algorithms.md §2.
//!
//! One [`Sac::update`] is one gradient step of SB3's `SAC.train`:
//! 1. entropy coefficient: `J(α) = -E[log α · (log π(ã|s) + H_target)]` (when automatic);
//! 2. critics: `J(Q) = ½ Σ_i E[(Q_i(s,a) - y)²]` with the target
//!    `y = r + γ (1 - terminated) (min_i Q'_i(s', ã') - α log π(ã'|s'))`, `ã' ~ π(·|s')`;
//! 3. actor: `J(π) = E[α log π(ã|s) - min_i Q_i(s, ã)]`, `ã ~ π(·|s)` (reparameterised);
//! 4. targets: `Q' ← (1-τ) Q' + τ Q`, matched by variable name.

use super::actor::Actor;
use super::polyak::polyak_update;
use super::replay::Sample;
use super::twin_q::TwinQ;
use crate::nn::checkpoint_error::CheckpointError;
use crate::nn::flat::FlatParams;
use crate::nn::optim::{copy_named, OptimConfig, Optimizer};
use crate::nn::random;
use std::collections::HashMap;
use tch::{nn, Device, Kind, Tensor};

/// SAC hyperparameters. Defaults are in `crate::spec`; this struct is the resolved set.
#[derive(Debug, Clone)]
pub struct SacConfig {
    /// Hidden widths of the actor and of each critic.
    pub hidden: Vec<i64>,
    /// Learning rate of actor, critics and α.
    pub lr: f64,
    /// Discount factor γ.
    pub gamma: f64,
    /// Polyak coefficient τ of the target critics.
    pub tau: f64,
    /// `Some(α)` fixes the entropy coefficient; `None` tunes it toward `target_entropy`.
    pub fixed_alpha: Option<f64>,
    /// Initial α when tuned automatically.
    pub initial_alpha: f64,
    /// Target entropy when tuned automatically, usually `-|A|`.
    pub target_entropy: f64,
}

/// Scalar losses of one update, for logging.
#[derive(Debug, Clone, Copy, Default)]
pub struct Losses {
    pub qf: f64,
    pub actor: f64,
    pub alpha_loss: f64,
    pub alpha: f64,
}

pub struct Sac {
    pub config: SacConfig,
    pub actor_vs: nn::VarStore,
    pub actor: Actor,
    pub critic_vs: nn::VarStore,
    pub critic: TwinQ,
    pub target_vs: nn::VarStore,
    pub target: TwinQ,
    /// The target critics' variables, packed for Polyak averaging.
    target_params: FlatParams,
    pub log_alpha: Tensor,
    act_dim: i64,
    device: Device,
    actor_opt: Optimizer,
    critic_opt: Optimizer,
    alpha_opt: Option<Optimizer>,
}

impl Sac {
    pub fn new(config: SacConfig, obs_dim: i64, act_dim: i64, device: Device) -> Self {
        let actor_vs = nn::VarStore::new(device);
        let actor = Actor::new(&actor_vs.root(), obs_dim, act_dim, &config.hidden);
        let critic_vs = nn::VarStore::new(device);
        let critic = TwinQ::new(&critic_vs.root(), obs_dim + act_dim, &config.hidden);
        let mut target_vs = nn::VarStore::new(device);
        let target = TwinQ::new(&target_vs.root(), obs_dim + act_dim, &config.hidden);
        target_vs.copy(&critic_vs).expect("target and online critics share one layout");
        target_vs.freeze();
        let target_params = FlatParams::pack(target_vs.variables());

        let initial_alpha = config.fixed_alpha.unwrap_or(config.initial_alpha);
        let log_alpha = Tensor::from_slice(&[initial_alpha.ln() as f32]).to_device(device).set_requires_grad(config.fixed_alpha.is_none());
        let adam = OptimConfig::adam(config.lr);
        let alpha_opt = config.fixed_alpha.is_none().then(|| Optimizer::over([("log_alpha".to_string(), log_alpha.shallow_clone())], adam));
        Self {
            actor_opt: Optimizer::new(&actor_vs, adam),
            critic_opt: Optimizer::new(&critic_vs, adam),
            alpha_opt,
            config,
            actor_vs,
            actor,
            critic_vs,
            critic,
            target_vs,
            target,
            target_params,
            log_alpha,
            act_dim,
            device,
        }
    }

    pub fn alpha(&self) -> f64 {
        f64::try_from(self.log_alpha.exp()).unwrap_or(f64::NAN)
    }

    /// The critic target `y` of step 2, without gradients.
    pub fn target_values(&self, batch: &Sample, rewards: &Tensor, alpha: f64, eps: &Tensor) -> Tensor {
        tch::no_grad(|| {
            let (next_act, next_logp) = self.actor.sample(&batch.next_obs, eps);
            let next_q = self.target.forward(&batch.next_obs, &next_act).amin(0, false);
            soft_target(rewards, &batch.terminated, &next_q, &next_logp, alpha, self.config.gamma)
        })
    }

    /// One gradient step on a minibatch. `rewards` is the batch's reward column,
    /// or a relabelled one in IRL jobs. The actor's sampling noise comes from `rng`.
    pub fn update(&mut self, batch: &Sample, rewards: &Tensor, rng: &mut impl rand::Rng) -> Losses {
        let shape = [batch.obs.size()[0], self.act_dim];
        let (pi_eps, next_eps) = (random::normal(rng, &shape, self.device), random::normal(rng, &shape, self.device));
        let (pi_act, pi_logp) = self.actor.sample(&batch.obs, &pi_eps);

        // As in SB3, this step uses α from before its own α update.
        let alpha = self.alpha();
        let mut losses = Losses { alpha, ..Losses::default() };
        if let Some(opt) = self.alpha_opt.as_mut() {
            let loss = -(&self.log_alpha * (pi_logp.detach() + self.config.target_entropy)).mean(Kind::Float);
            opt.minimize(&loss);
            losses.alpha_loss = f64::try_from(&loss).unwrap_or(f64::NAN);
        }

        let y = self.target_values(batch, rewards, alpha, &next_eps);
        let q = self.critic.forward(&batch.obs, &batch.actions);
        let qf_loss = 0.5 * (q - y.unsqueeze(0)).square().mean_dim(-1, false, Kind::Float).sum(Kind::Float);
        self.critic_opt.minimize(&qf_loss);
        losses.qf = f64::try_from(&qf_loss).unwrap_or(f64::NAN);

        let q_pi = self.critic.forward_frozen(&batch.obs, &pi_act).amin(0, false);
        let actor_loss = (alpha * &pi_logp - q_pi).mean(Kind::Float);
        self.actor_opt.minimize(&actor_loss);
        losses.actor = f64::try_from(&actor_loss).unwrap_or(f64::NAN);

        polyak_update(&self.target_params, self.critic_opt.params(), self.config.tau).expect("target and online critics share one layout");
        losses
    }

    /// Everything a checkpoint needs, by name.
    pub fn named_state(&self) -> Vec<(String, Tensor)> {
        let prefixed = |prefix: &str, vs: &nn::VarStore| {
            let mut v: Vec<_> = vs.variables().into_iter().map(|(n, t)| (format!("{prefix}.{n}"), t)).collect();
            v.sort_by(|a, b| a.0.cmp(&b.0));
            v
        };
        let mut all = prefixed("actor", &self.actor_vs);
        all.extend(prefixed("qf", &self.critic_vs));
        all.extend(prefixed("qf_target", &self.target_vs));
        all.push(("log_alpha".into(), self.log_alpha.detach()));
        for (prefix, opt) in [("optim.actor", Some(&self.actor_opt)), ("optim.qf", Some(&self.critic_opt)), ("optim.alpha", self.alpha_opt.as_ref())] {
            if let Some(opt) = opt {
                all.extend(opt.state().into_iter().map(|(n, t)| (format!("{prefix}.{n}"), t)));
            }
        }
        all
    }

    /// Loads what `named_state` saved: networks, targets, α and optimiser state.
    pub fn restore(&mut self, saved: &HashMap<String, Tensor>) -> Result<(), CheckpointError> {
        for (prefix, vs) in [("actor", &self.actor_vs), ("qf", &self.critic_vs), ("qf_target", &self.target_vs)] {
            copy_named(vs.variables(), saved, prefix)?;
        }
        copy_named([("log_alpha".to_string(), self.log_alpha.shallow_clone())], saved, "")?;
        self.actor_opt.load_state(saved, "optim.actor")?;
        self.critic_opt.load_state(saved, "optim.qf")?;
        if let Some(opt) = self.alpha_opt.as_mut() {
            opt.load_state(saved, "optim.alpha")?;
        }
        Ok(())
    }

    /// The actor's variables under their `state_dict` names, sorted.
    pub fn actor_state(&self) -> Vec<(String, Tensor)> {
        let mut v: Vec<_> = self.actor_vs.variables().into_iter().collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }
}

/// `y = r + γ (1 - terminated) (min Q' - α log π)`.
pub fn soft_target(rewards: &Tensor, terminated: &Tensor, next_q_min: &Tensor, next_logp: &Tensor, alpha: f64, gamma: f64) -> Tensor {
    rewards + gamma * (1.0 - terminated) * (next_q_min - alpha * next_logp)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(v: &[f32]) -> Tensor {
        Tensor::from_slice(v)
    }

    #[test]
    fn soft_target_matches_hand_values_and_ignores_truncation() {
        // r=1, not terminal: 1 + 0.99 * (2 - 0.5 * -1) = 3.475; terminal: just r = -1.
        let y = soft_target(&t(&[1.0, -1.0]), &t(&[0.0, 1.0]), &t(&[2.0, 5.0]), &t(&[-1.0, 3.0]), 0.5, 0.99);
        let y = Vec::<f32>::try_from(&y).unwrap();
        assert!((y[0] - 3.475).abs() < 1e-6, "{y:?}");
        assert!((y[1] + 1.0).abs() < 1e-6, "{y:?}");
    }

    #[test]
    fn fixed_alpha_stays_fixed_and_losses_are_finite() {
        tch::manual_seed(0);
        let config = SacConfig { hidden: vec![16], lr: 1e-3, gamma: 0.99, tau: 0.005, fixed_alpha: Some(0.2), initial_alpha: 1.0, target_entropy: -1.0 };
        let mut sac = Sac::new(config, 3, 1, Device::Cpu);
        let batch = Sample {
            obs: Tensor::randn([8, 3], (Kind::Float, Device::Cpu)),
            actions: Tensor::rand([8, 1], (Kind::Float, Device::Cpu)) * 2.0 - 1.0,
            rewards: Tensor::ones([8], (Kind::Float, Device::Cpu)),
            next_obs: Tensor::randn([8, 3], (Kind::Float, Device::Cpu)),
            terminated: Tensor::zeros([8], (Kind::Float, Device::Cpu)),
        };
        let rewards = batch.rewards.shallow_clone();
        let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(0);
        for _ in 0..3 {
            let l = sac.update(&batch, &rewards, &mut rng);
            assert!(l.qf.is_finite() && l.actor.is_finite());
        }
        assert!((sac.alpha() - 0.2).abs() < 1e-6);
        let names: Vec<_> = sac.named_state().into_iter().map(|(n, _)| n).collect();
        assert!(names.contains(&"qf_target.fc1.weight".to_string()));
        assert!(names.contains(&"optim.actor.mu.weight.exp_avg".to_string()));
        assert!(!names.iter().any(|n| n.starts_with("optim.alpha")));
    }
}
