//! The replay-based adversarial baselines f-MAX-RKL and GAIL (docs/algorithms.md §5):
//! a state-only discriminator trained with BCE (plus a gradient penalty) on expert
//! states against the states of the SAC batch, one step before each SAC update;
//! SAC's reward is read off its logit.

use super::discriminator::{bce_loss, AdversarialReward};
use super::nets::TanhMlp;
use super::obs_norm::{maybe_apply, ObsNorm};
use super::wasserstein::gradient_penalty;
use crate::nn::optim::{copy_named, OptimConfig, Optimizer};
use crate::nn::random;
use crate::spec::{Algorithm, IrlSettings};
use rand::Rng;
use std::collections::HashMap;
use tch::{nn, Device, Kind, Tensor};

pub struct AdversarialTrainer {
    vs: nn::VarStore,
    net: TanhMlp,
    opt: Optimizer,
    /// `[N, d]` expert states, normalised when `normalize_obs`.
    expert: Tensor,
    norm: Option<ObsNorm>,
    reward: AdversarialReward,
    scale: f64,
    lambda: f64,
    device: Device,
}

impl AdversarialTrainer {
    /// `expert` holds `[N_E, T, d]` states.
    pub fn new(settings: &IrlSettings, expert: &Tensor, device: Device) -> Self {
        let flat = expert.flatten(0, 1).to_kind(Kind::Float).to_device(device);
        let norm = settings.normalize_obs.then(|| ObsNorm::from_expert(&flat));
        let vs = nn::VarStore::new(device);
        let net = TanhMlp::new(&vs.root(), flat.size()[1], settings.critic.hidden as i64, settings.critic.blocks as usize);
        let opt = Optimizer::new(&vs, OptimConfig::adam(settings.critic.lr).with_weight_decay(settings.critic.weight_decay));
        let reward = if settings.algorithm == Algorithm::Gail { AdversarialReward::Gail } else { AdversarialReward::FMaxRkl };
        let mut trainer = Self { vs, net, opt, expert: flat, norm, reward, scale: settings.reward_scale, lambda: settings.critic.lambda, device };
        trainer.expert = trainer.normalize(&trainer.expert);
        trainer
    }

    fn normalize(&self, obs: &Tensor) -> Tensor {
        maybe_apply(self.norm.as_ref(), obs)
    }

    /// One discriminator step on the SAC batch's states against as many expert
    /// states; returns the loss.
    pub fn step(&mut self, agent_obs: &Tensor, rng: &mut impl Rng) -> f64 {
        let agent = self.normalize(&agent_obs.to_device(self.device));
        let n = agent.size()[0];
        let len = self.expert.size()[0];
        let idx: Vec<i64> = (0..n).map(|_| rng.random_range(0..len)).collect();
        let expert = self.expert.index_select(0, &Tensor::from_slice(&idx).to_device(self.device));
        let eps = random::uniform(rng, &[n], self.device);
        let net = &self.net;
        let loss = bce_loss(&net.forward(&expert), &net.forward(&agent)) + self.lambda * gradient_penalty(|x| net.forward(x), &expert, &agent, &eps);
        self.opt.minimize(&loss);
        f64::try_from(&loss).unwrap_or(f64::NAN)
    }

    /// SAC's reward for `[n, d]` states.
    pub fn reward(&self, obs: &Tensor) -> Tensor {
        tch::no_grad(|| self.reward.reward(&self.net.forward(&self.normalize(obs)), self.scale))
    }

    /// The discriminator and its optimiser, by name, for checkpoints.
    pub fn named_state(&self) -> Vec<(String, Tensor)> {
        let mut v: Vec<_> = self.vs.variables().into_iter().map(|(n, t)| (format!("disc.{n}"), t)).collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v.extend(self.opt.state().into_iter().map(|(n, t)| (format!("optim.disc.{n}"), t)));
        v
    }

    pub fn restore(&mut self, saved: &HashMap<String, Tensor>) -> Result<(), String> {
        copy_named(self.vs.variables(), saved, "disc")?;
        self.opt.load_state(saved, "optim.disc")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::resolve;
    use rand::SeedableRng;
    use stirl_proto::v1::JobSpec;

    fn settings(algorithm: &str) -> IrlSettings {
        let text = format!("kind = \"irl\"\nenv = \"Hopper-v5\"\ndataset = \"d\"\nhorizon = 4\nalgorithm = \"{algorithm}\"\n[critic]\nlr = 0.003\nhidden = 16");
        let spec: JobSpec = crate::spec::parse_toml(&text).unwrap();
        resolve(&spec, None).unwrap().irl.unwrap()
    }

    #[test]
    fn the_discriminator_learns_to_score_expert_states_higher_and_the_rewards_follow() {
        tch::manual_seed(0);
        let mut rng = rand::rngs::StdRng::seed_from_u64(0);
        let expert = (Tensor::randn([2, 4, 2], (Kind::Float, Device::Cpu)) * 0.1 + 1.0).to_kind(Kind::Float);
        let agent = Tensor::randn([32, 2], (Kind::Float, Device::Cpu)) * 0.1 - 1.0;
        for algorithm in ["gail", "f-max-rkl"] {
            let s = settings(algorithm);
            let mut d = AdversarialTrainer::new(&s, &expert, Device::Cpu);
            for _ in 0..200 {
                d.step(&agent, &mut rng);
            }
            let r_expert = f64::try_from(d.reward(&expert.flatten(0, 1)).mean(Kind::Float)).unwrap();
            let r_agent = f64::try_from(d.reward(&agent).mean(Kind::Float)).unwrap();
            assert!(r_expert > r_agent + 0.1, "{algorithm}: expert {r_expert} vs agent {r_agent}");
            if algorithm == "gail" {
                // log D ≤ 0, scaled by 0.2.
                assert!(r_expert <= 0.0 && r_agent >= -0.2 * 10.0 - 1e-6, "{r_expert} {r_agent}");
            }
        }
    }

    #[test]
    fn normalisation_uses_the_expert_mean_and_std() {
        let expert = Tensor::from_slice(&[1.0f32, 10.0, 3.0, 30.0]).view([1, 2, 2]);
        let d = AdversarialTrainer::new(&settings("gail"), &expert, Device::Cpu);
        // mean (2, 20), population std (1, 10): the expert rows become (-1, -1) and (1, 1).
        assert_eq!(Vec::<f32>::try_from(d.expert.flatten(0, -1)).unwrap(), [-1.0, -1.0, 1.0, 1.0]);
    }

    #[test]
    fn a_restored_discriminator_scores_like_the_saved_one() {
        tch::manual_seed(1);
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let expert = Tensor::randn([1, 4, 2], (Kind::Float, Device::Cpu));
        let agent = Tensor::randn([8, 2], (Kind::Float, Device::Cpu));
        let mut a = AdversarialTrainer::new(&settings("f-max-rkl"), &expert, Device::Cpu);
        a.step(&agent, &mut rng);
        let saved: HashMap<String, Tensor> = a.named_state().into_iter().map(|(n, t)| (n, t.copy())).collect();
        let mut b = AdversarialTrainer::new(&settings("f-max-rkl"), &expert, Device::Cpu);
        b.restore(&saved).unwrap();
        assert!(a.reward(&agent).allclose(&b.reward(&agent), 0.0, 0.0, false));
    }
}
