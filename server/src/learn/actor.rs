//! The SAC actor: a tanh-squashed diagonal Gaussian policy (docs/algorithms.md §2).
//!
//! Variable names follow PyTorch's `state_dict` (`fc1.weight`, …, `mu.bias`,
//! `log_std.bias`) because the Python worker evaluates these exact tensors in numpy.

use crate::nn::init::linear;
use tch::{nn, Tensor};

/// Bounds of the log standard deviation, as in SB3 and CleanRL.
const LOG_STD_MIN: f64 = -20.0;
const LOG_STD_MAX: f64 = 2.0;
/// Keeps `log(1 - tanh(u)^2)` finite when `|u|` is large.
const TANH_EPS: f64 = 1e-6;

pub struct Actor {
    hidden: Vec<nn::Linear>,
    mu: nn::Linear,
    log_std: nn::Linear,
}

impl Actor {
    pub fn new(root: &nn::Path, obs_dim: i64, act_dim: i64, hidden: &[i64]) -> Self {
        let mut layers = Vec::with_capacity(hidden.len());
        let mut width = obs_dim;
        for (i, &h) in hidden.iter().enumerate() {
            layers.push(linear(root / format!("fc{}", i + 1), width, h));
            width = h;
        }
        Self { hidden: layers, mu: linear(root / "mu", width, act_dim), log_std: linear(root / "log_std", width, act_dim) }
    }

    /// Mean and clamped log-std of the pre-squash Gaussian.
    pub fn gaussian(&self, obs: &Tensor) -> (Tensor, Tensor) {
        let latent = self.hidden.iter().fold(obs.shallow_clone(), |x, layer| x.apply(layer).relu());
        let log_std = latent.apply(&self.log_std).clamp(LOG_STD_MIN, LOG_STD_MAX);
        (latent.apply(&self.mu), log_std)
    }

    /// A reparameterised sample `a = tanh(mu + std * eps)` and its log-probability;
    /// `eps` is standard normal noise of the actions' shape, from the job's own RNG.
    pub fn sample(&self, obs: &Tensor, eps: &Tensor) -> (Tensor, Tensor) {
        let (mu, log_std) = self.gaussian(obs);
        let u = &mu + log_std.exp() * eps;
        let log_prob = squashed_log_prob(&u, &mu, &log_std);
        (u.tanh(), log_prob)
    }

    /// The deterministic action `tanh(mu)`, used for evaluation.
    pub fn deterministic(&self, obs: &Tensor) -> Tensor {
        self.gaussian(obs).0.tanh()
    }
}

/// `log π(a|s) = Σ_j [log N(u_j; mu_j, std_j) - log(1 - tanh(u_j)^2 + 1e-6)]`, summed over
/// the action dimensions; returns shape `[batch]`.
pub fn squashed_log_prob(u: &Tensor, mu: &Tensor, log_std: &Tensor) -> Tensor {
    let half_log_two_pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
    let z = (u - mu) / log_std.exp();
    let gaussian: Tensor = -0.5 * z.square() - log_std - half_log_two_pi;
    let correction: Tensor = (-u.tanh().square() + (1.0 + TANH_EPS)).log();
    (gaussian - correction).sum_dim_intlist(-1, false, tch::Kind::Float)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn squashed_log_prob_matches_hand_computed_value() {
        // One 2-D action: u = (0.5, -1.0), mu = (0.0, 0.0), log_std = (0.0, ln 2).
        let u = Tensor::from_slice(&[0.5f32, -1.0]).view([1, 2]);
        let mu = Tensor::zeros([1, 2], (tch::Kind::Float, tch::Device::Cpu));
        let log_std = Tensor::from_slice(&[0.0f32, 2f32.ln()]).view([1, 2]);
        let got = f64::try_from(squashed_log_prob(&u, &mu, &log_std).squeeze()).unwrap();

        let normal = |x: f64, s: f64| -0.5 * (x / s).powi(2) - s.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln();
        let corr = |x: f64| (1.0 - x.tanh().powi(2) + 1e-6).ln();
        let want = normal(0.5, 1.0) - corr(0.5) + normal(-1.0, 2.0) - corr(-1.0);
        assert!((got - want).abs() < 1e-5, "got {got}, want {want}");
    }

    #[test]
    fn state_dict_names_match_the_worker_contract() {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let _actor = Actor::new(&vs.root(), 11, 3, &[256, 256]);
        let mut names: Vec<_> = vs.variables().into_keys().collect();
        names.sort();
        assert_eq!(names, ["fc1.bias", "fc1.weight", "fc2.bias", "fc2.weight", "log_std.bias", "log_std.weight", "mu.bias", "mu.weight"]);
        assert_eq!(vs.variables()["fc1.weight"].size(), [256, 11]);
    }

    #[test]
    fn samples_stay_inside_the_action_box() {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let actor = Actor::new(&vs.root(), 4, 2, &[8]);
        let obs = Tensor::randn([64, 4], (tch::Kind::Float, tch::Device::Cpu)) * 100.0;
        let (a, logp) = actor.sample(&obs, &Tensor::randn([64, 2], (tch::Kind::Float, tch::Device::Cpu)));
        assert!(f64::try_from(a.abs().max()).unwrap() <= 1.0);
        assert_eq!(logp.size(), [64]);
        assert!(bool::try_from(logp.isfinite().all()).unwrap());
    }
}
