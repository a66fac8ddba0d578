//! The replay-based adversarial baselines f-MAX-RKL, GAIL and AIRL (docs/algorithms.md
//! §5): a discriminator trained with BCE (plus a gradient penalty) on expert data
//! against the SAC batch, one step before each SAC update; SAC's reward is read off
//! its logit. f-MAX-RKL and GAIL score states; AIRL scores transitions through
//! `f(s, s') = g(s) + γ h(s') - h(s)`, and its `g` is a reward net of §6 that a
//! transfer job can take.

use super::discriminator::{bce_loss, AdversarialReward};
use super::nets::{RewardNet, RewardShape, TanhMlp};
use super::obs_norm::{maybe_apply, ObsNorm};
use super::wasserstein::gradient_penalty;
use crate::nn::checkpoint_error::CheckpointError;
use crate::nn::optim::{copy_named, OptimConfig, Optimizer};
use crate::nn::random;
use crate::spec::{Algorithm, IrlSettings};
use crate::store::checkpoint::ObsNormStats;
use rand::Rng;
use std::collections::HashMap;
use tch::{nn, Device, Kind, Tensor};

/// What the discriminator's logit is a function of.
enum Logit {
    /// f-MAX-RKL and GAIL: `ℓ(s)`, of normalised `[n, d]` states.
    State(TanhMlp),
    /// AIRL: `f(s, s') = g(s) + γ (1 - done) h(s') - h(s)`, of `[n, 2d + 1]` rows
    /// `[s, s', 1 - done]` (one tensor, so the gradient penalty interpolates whole
    /// transitions). `g` is under `g.` in the var store, `h` under `h.`.
    Airl { g: RewardNet, h: TanhMlp, gamma: f64, obs_dim: i64 },
}

impl Logit {
    fn forward(&self, x: &Tensor) -> Tensor {
        match self {
            Self::State(net) => net.forward(x),
            Self::Airl { g, h, gamma, obs_dim } => {
                let (s, next, live) = (x.narrow(1, 0, *obs_dim), x.narrow(1, *obs_dim, *obs_dim), x.select(1, 2 * *obs_dim));
                airl_logit(&g.forward(&s), &h.forward(&s), &h.forward(&next), &live, *gamma)
            }
        }
    }
}

/// AIRL's `f = g(s) + γ (1 - done) h(s') - h(s)`, from the parts' `[n]` outputs.
/// `live` is `1 - done`: a terminal transition has no next state to shape with.
pub fn airl_logit(g: &Tensor, h: &Tensor, h_next: &Tensor, live: &Tensor, gamma: f64) -> Tensor {
    g + gamma * live * h_next - h
}

/// The part of a SAC batch the discriminator reads: `[n, d]` states and next states,
/// and `[n]` terminal flags.
pub struct Transitions<'a> {
    pub obs: &'a Tensor,
    pub next_obs: &'a Tensor,
    pub terminated: &'a Tensor,
}

pub struct AdversarialTrainer {
    vs: nn::VarStore,
    logit: Logit,
    opt: Optimizer,
    /// Expert rows the logit reads (normalised when `normalize_obs`): `[N, d]`
    /// states, or for AIRL `[M, 2d + 1]` transitions between consecutive states.
    expert: Tensor,
    norm: Option<ObsNorm>,
    reward: AdversarialReward,
    scale: f64,
    lambda: f64,
    device: Device,
}

impl AdversarialTrainer {
    /// `expert` holds `[N_E, T, d]` states; `gamma` is SAC's (AIRL's shaping uses it).
    pub fn new(settings: &IrlSettings, expert: &Tensor, gamma: f64, device: Device) -> Self {
        let expert = expert.to_kind(Kind::Float).to_device(device);
        let (n, t, d) = expert.size3().expect("expert states are [N, T, d]");
        let norm = settings.normalize_obs.then(|| ObsNorm::from_expert(&expert.flatten(0, 1)));
        let expert = maybe_apply(norm.as_ref(), &expert);
        let vs = nn::VarStore::new(device);
        let (width, blocks) = (settings.critic.hidden as i64, settings.critic.blocks as usize);
        let (logit, expert) = match settings.algorithm {
            Algorithm::Airl => {
                let shape = RewardShape { hidden: settings.reward_hidden as i64, bound: settings.reward_bound, inputs: settings.reward_inputs.clone() };
                let g = RewardNet::new(&(vs.root() / "g"), d, &shape);
                let h = TanhMlp::new(&(vs.root() / "h"), d, width, blocks);
                // Demonstrations are states only: consecutive stored states are the
                // expert's transitions, none of them terminal.
                let live = Tensor::ones([n, t - 1, 1], (Kind::Float, device));
                let pairs = Tensor::cat(&[expert.narrow(1, 0, t - 1), expert.narrow(1, 1, t - 1), live], 2);
                (Logit::Airl { g, h, gamma, obs_dim: d }, pairs.view([n * (t - 1), 2 * d + 1]))
            }
            _ => (Logit::State(TanhMlp::new(&vs.root(), d, width, blocks)), expert.view([n * t, d])),
        };
        let opt = Optimizer::new(&vs, OptimConfig::adam(settings.critic.lr).with_weight_decay(settings.critic.weight_decay));
        let reward = if settings.algorithm == Algorithm::Gail { AdversarialReward::Gail } else { AdversarialReward::Logit };
        Self { vs, logit, opt, expert, norm, reward, scale: settings.reward_scale, lambda: settings.critic.lambda, device }
    }

    /// The rows the logit reads for a SAC batch.
    fn rows(&self, batch: &Transitions) -> Tensor {
        let normalize = |t: &Tensor| maybe_apply(self.norm.as_ref(), &t.to_device(self.device));
        match self.logit {
            Logit::State(_) => normalize(batch.obs),
            Logit::Airl { .. } => {
                let live = (batch.terminated.to_device(self.device).neg() + 1.0).view([-1, 1]);
                Tensor::cat(&[normalize(batch.obs), normalize(batch.next_obs), live], 1)
            }
        }
    }

    /// One discriminator step on the SAC batch against as many expert rows, then
    /// SAC's reward for that batch from the updated discriminator: the loss and the
    /// `[n]` rewards. The batch is normalised once for both.
    pub fn update(&mut self, batch: &Transitions, rng: &mut impl Rng) -> (f64, Tensor) {
        let agent = self.rows(batch);
        let n = agent.size()[0];
        let len = self.expert.size()[0];
        let idx: Vec<i64> = (0..n).map(|_| rng.random_range(0..len)).collect();
        let expert = self.expert.index_select(0, &Tensor::from_slice(&idx).to_device(self.device));
        let eps = random::uniform(rng, &[n], self.device);
        let logit = &self.logit;
        let loss = bce_loss(&logit.forward(&expert), &logit.forward(&agent)) + self.lambda * gradient_penalty(|x| logit.forward(x), &expert, &agent, &eps);
        self.opt.minimize(&loss);
        (f64::try_from(&loss).unwrap_or(f64::NAN), self.reward_of_rows(&agent))
    }

    /// SAC's reward for a batch, `[n]`.
    pub fn reward(&self, batch: &Transitions) -> Tensor {
        self.reward_of_rows(&self.rows(batch))
    }

    fn reward_of_rows(&self, rows: &Tensor) -> Tensor {
        tch::no_grad(|| self.reward.reward(&self.logit.forward(rows), self.scale))
    }

    /// AIRL's transferable reward `g` as a PyTorch `state_dict` (`fc1.weight`, …);
    /// `None` for the state-only discriminators, whose logit is not a reward of §6.
    pub fn reward_state(&self) -> Option<Vec<(String, Tensor)>> {
        matches!(self.logit, Logit::Airl { .. }).then(|| {
            let mut v: Vec<_> = self.vs.variables().into_iter().filter_map(|(n, t)| n.strip_prefix("g.").map(|n| (n.to_string(), t))).collect();
            v.sort_by(|a, b| a.0.cmp(&b.0));
            v
        })
    }

    pub fn obs_norm(&self) -> Option<ObsNormStats> {
        self.norm.as_ref().map(ObsNorm::stats)
    }

    /// The discriminator and its optimiser, by name, for checkpoints.
    pub fn named_state(&self) -> Vec<(String, Tensor)> {
        let mut v: Vec<_> = self.vs.variables().into_iter().map(|(n, t)| (format!("disc.{n}"), t)).collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v.extend(self.opt.state().into_iter().map(|(n, t)| (format!("optim.disc.{n}"), t)));
        v
    }

    pub fn restore(&mut self, saved: &HashMap<String, Tensor>) -> Result<(), CheckpointError> {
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

    /// `states`, their next states (shifted by `step`) and their terminal flags.
    struct Batch(Tensor, Tensor, Tensor);

    impl Batch {
        fn view(&self) -> Transitions<'_> {
            Transitions { obs: &self.0, next_obs: &self.1, terminated: &self.2 }
        }
    }

    fn batch(states: &Tensor, step: f64, terminated: f32) -> Batch {
        let n = states.size()[0];
        Batch(states.shallow_clone(), states + step, Tensor::full([n], terminated as f64, (Kind::Float, Device::Cpu)))
    }

    #[test]
    fn airl_logit_matches_hand_values() {
        let t = |v: &[f32]| Tensor::from_slice(v);
        // 1 + 0.9·1·2 - 0.5 = 2.3; a terminal transition drops h(s'): 2 + 0 - 1 = 1.
        let f = airl_logit(&t(&[1.0, 2.0]), &t(&[0.5, 1.0]), &t(&[2.0, 4.0]), &t(&[1.0, 0.0]), 0.9);
        let got = Vec::<f32>::try_from(f).unwrap();
        assert!((got[0] - 2.3).abs() < 1e-6 && (got[1] - 1.0).abs() < 1e-6, "{got:?}");
    }

    /// The AIRL loss is the BCE of `g(s) + γ (1 - done) h(s') - h(s)` on expert
    /// transitions (consecutive stored states) against the batch's, computed here
    /// by hand from the two nets' outputs.
    #[test]
    fn the_airl_loss_is_bce_on_shaped_logits_of_expert_and_agent_transitions() {
        tch::manual_seed(4);
        let mut rng = rand::rngs::StdRng::seed_from_u64(4);
        let mut s = settings("airl");
        s.critic.lambda = 0.0;
        s.normalize_obs = false;
        // One expert trajectory of 2 states: its only transition is (e0 -> e1).
        let expert = Tensor::from_slice(&[0.5f32, -0.5, 1.0, 0.25]).view([1, 2, 2]);
        let mut d = AdversarialTrainer::new(&s, &expert, 0.9, Device::Cpu);
        let agent = batch(&Tensor::from_slice(&[-1.0f32, 0.0, 0.0, 2.0]).view([2, 2]), 0.5, 0.0);
        let Logit::Airl { g, h, .. } = &d.logit else { panic!("not airl") };
        let f = |s: &Tensor, next: &Tensor| -> Vec<f64> {
            let (gs, hs, hn) =
                (Vec::<f64>::try_from(g.forward(s)).unwrap(), Vec::<f64>::try_from(h.forward(s)).unwrap(), Vec::<f64>::try_from(h.forward(next)).unwrap());
            (0..gs.len()).map(|i| gs[i] + 0.9 * hn[i] - hs[i]).collect()
        };
        let fe = f(&expert.select(1, 0), &expert.select(1, 1))[0];
        let fa = f(&agent.0, &agent.1);
        let softplus = |x: f64| (1.0 + x.exp()).ln();
        // BCE with labels 1 (expert, drawn twice) and 0 (agent), averaged over 4 rows.
        let want = (2.0 * softplus(-fe) + softplus(fa[0]) + softplus(fa[1])) / 4.0;
        let (got, _) = d.update(&agent.view(), &mut rng);
        assert!((got - want).abs() < 1e-5, "loss {got}, by hand {want}");
    }

    #[test]
    fn the_discriminator_learns_to_score_expert_data_higher_and_the_rewards_follow() {
        tch::manual_seed(0);
        let mut rng = rand::rngs::StdRng::seed_from_u64(0);
        let expert = (Tensor::randn([2, 4, 2], (Kind::Float, Device::Cpu)) * 0.1 + 1.0).to_kind(Kind::Float);
        let agent = batch(&(Tensor::randn([32, 2], (Kind::Float, Device::Cpu)) * 0.1 - 1.0), 0.0, 0.0);
        let expert_batch = batch(&expert.narrow(1, 0, 3).flatten(0, 1), 0.0, 0.0);
        for algorithm in ["gail", "f-max-rkl", "airl"] {
            let s = settings(algorithm);
            let mut d = AdversarialTrainer::new(&s, &expert, 0.99, Device::Cpu);
            for _ in 0..200 {
                let _ = d.update(&agent.view(), &mut rng);
            }
            let r_expert = f64::try_from(d.reward(&expert_batch.view()).mean(Kind::Float)).unwrap();
            let r_agent = f64::try_from(d.reward(&agent.view()).mean(Kind::Float)).unwrap();
            assert!(r_expert > r_agent + 0.1, "{algorithm}: expert {r_expert} vs agent {r_agent}");
            if algorithm == "gail" {
                // log D ≤ 0, scaled by 0.2.
                assert!(r_expert <= 0.0 && r_agent >= -0.2 * 10.0 - 1e-6, "{r_expert} {r_agent}");
            }
            assert_eq!(d.reward_state().is_some(), algorithm == "airl", "{algorithm}");
        }
    }

    /// AIRL's `g` leaves as a reward net of §6 that scores as it did inside the
    /// discriminator, on the normalised states.
    #[test]
    fn airl_exports_g_as_a_reward_net_state_dict() {
        tch::manual_seed(2);
        let s = settings("airl");
        let expert = Tensor::randn([1, 5, 3], (Kind::Float, Device::Cpu));
        let d = AdversarialTrainer::new(&s, &expert, 0.99, Device::Cpu);
        let state = d.reward_state().unwrap();
        let names: Vec<&str> = state.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["fc1.bias", "fc1.weight", "fc2.bias", "fc2.weight", "fc3.bias", "fc3.weight"]);
        let vs = nn::VarStore::new(Device::Cpu);
        let shape = RewardShape { hidden: s.reward_hidden as i64, bound: s.reward_bound, inputs: None };
        let net = RewardNet::new(&vs.root(), 3, &shape);
        copy_named(vs.variables(), &state.into_iter().collect(), "").unwrap();
        let probe = Tensor::randn([4, 3], (Kind::Float, Device::Cpu));
        let normalised = maybe_apply(d.norm.as_ref(), &probe);
        let Logit::Airl { g, .. } = &d.logit else { panic!("not airl") };
        assert!(tch::no_grad(|| net.forward(&normalised).allclose(&g.forward(&normalised), 0.0, 0.0, false)));
    }

    #[test]
    fn normalisation_uses_the_expert_mean_and_std() {
        let expert = Tensor::from_slice(&[1.0f32, 10.0, 3.0, 30.0]).view([1, 2, 2]);
        let d = AdversarialTrainer::new(&settings("gail"), &expert, 0.99, Device::Cpu);
        // mean (2, 20), population std (1, 10): the expert rows become (-1, -1) and (1, 1).
        assert_eq!(Vec::<f32>::try_from(d.expert.flatten(0, -1)).unwrap(), [-1.0, -1.0, 1.0, 1.0]);
        // AIRL's one expert transition: [s, s', 1 - done].
        let airl = AdversarialTrainer::new(&settings("airl"), &expert, 0.99, Device::Cpu);
        assert_eq!(Vec::<f32>::try_from(airl.expert.flatten(0, -1)).unwrap(), [-1.0, -1.0, 1.0, 1.0, 1.0]);
    }

    #[test]
    fn a_restored_discriminator_scores_like_the_saved_one() {
        tch::manual_seed(1);
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let expert = Tensor::randn([1, 4, 2], (Kind::Float, Device::Cpu));
        let agent = batch(&Tensor::randn([8, 2], (Kind::Float, Device::Cpu)), 0.1, 0.0);
        for algorithm in ["f-max-rkl", "airl"] {
            let mut a = AdversarialTrainer::new(&settings(algorithm), &expert, 0.99, Device::Cpu);
            let _ = a.update(&agent.view(), &mut rng);
            let saved: HashMap<String, Tensor> = a.named_state().into_iter().map(|(n, t)| (n, t.copy())).collect();
            let mut b = AdversarialTrainer::new(&settings(algorithm), &expert, 0.99, Device::Cpu);
            b.restore(&saved).unwrap();
            assert!(a.reward(&agent.view()).allclose(&b.reward(&agent.view()), 0.0, 0.0, false), "{algorithm}");
        }
    }
}
