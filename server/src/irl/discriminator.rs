//! Binary discriminators: f-IRL's (FKL/RKL/JS, docs/algorithms.md §4.3) and the
//! replay-based ones of f-MAX-RKL, GAIL and AIRL (§5). Expert label 1, agent label 0,
//! so at the optimum the logit is `ℓ(s) ≈ log ρE(s)/ρθ(s)`.

use crate::spec::Divergence;
use tch::Tensor;

/// Mean binary cross-entropy over both samples, from logits.
pub fn bce_loss(expert_logits: &Tensor, agent_logits: &Tensor) -> Tensor {
    let logits = Tensor::cat(&[expert_logits, agent_logits], 0);
    let labels = Tensor::cat(&[expert_logits.ones_like(), agent_logits.zeros_like()], 0);
    logits.binary_cross_entropy_with_logits::<Tensor>(&labels, None, None, tch::Reduction::Mean)
}

/// `h` of the f-divergence `spec::Divergence`: f-IRL's `t1 = -Σ h(ℓ)`.
impl Divergence {
    pub fn h(self, logits: &Tensor) -> Tensor {
        match self {
            Self::Fkl => logits.exp(),
            Self::Rkl => logits.shallow_clone(),
            Self::Js => logits.softplus(),
        }
    }
}

/// Rewards of the replay-based adversarial baselines, from discriminator logits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AdversarialReward {
    /// f-MAX-RKL, `r = ℓ(s)`, and AIRL, `r = f(s, s')`: the logit itself.
    Logit,
    /// GAIL: `r = log D(s) = -softplus(-ℓ(s))`.
    Gail,
}

impl AdversarialReward {
    pub fn reward(self, logits: &Tensor, scale: f64) -> Tensor {
        match self {
            Self::Logit => logits * scale,
            Self::Gail => -(-logits).softplus() * scale,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::irl::nets::ResNet;
    use crate::nn::optim::{OptimConfig, Optimizer};
    use tch::{nn, Device, Kind};

    fn t(v: &[f32]) -> Tensor {
        Tensor::from_slice(v)
    }

    #[test]
    fn bce_matches_hand_values() {
        // -[log σ(2) + log(1 - σ(-1))] / 2 = [softplus(-2) + softplus(-1)] / 2.
        let got = f64::try_from(bce_loss(&t(&[2.0]), &t(&[-1.0]))).unwrap();
        let sp = |x: f64| (1.0 + x.exp()).ln();
        assert!((got - (sp(-2.0) + sp(-1.0)) / 2.0).abs() < 1e-6);
    }

    #[test]
    fn h_and_adversarial_rewards_match_hand_values() {
        let l = t(&[0.0, 1.0]);
        assert_eq!(Vec::<f32>::try_from(Divergence::Rkl.h(&l)).unwrap(), [0.0, 1.0]);
        let fkl = Vec::<f32>::try_from(Divergence::Fkl.h(&l)).unwrap();
        assert!((fkl[1] - std::f32::consts::E).abs() < 1e-6);
        let js = Vec::<f32>::try_from(Divergence::Js.h(&l)).unwrap();
        assert!((js[0] - 2f32.ln()).abs() < 1e-6);
        let gail = Vec::<f32>::try_from(AdversarialReward::Gail.reward(&l, 0.2)).unwrap();
        assert!((gail[0] + 0.2 * 2f32.ln()).abs() < 1e-6);
        assert_eq!(Vec::<f32>::try_from(AdversarialReward::Logit.reward(&l, 2.0)).unwrap(), [0.0, 2.0]);
    }

    #[test]
    fn a_trained_discriminator_gives_the_expert_the_higher_logit() {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let disc = ResNet::new(&vs.root(), 2, 16, 2, Some(10.0));
        let mut opt = Optimizer::new(&vs, OptimConfig::adam(3e-3));
        let expert = Tensor::randn([64, 2], (Kind::Float, Device::Cpu)) * 0.1 + 1.0;
        let agent = Tensor::randn([64, 2], (Kind::Float, Device::Cpu)) * 0.1 - 1.0;
        for _ in 0..200 {
            opt.minimize(&bce_loss(&disc.forward(&expert), &disc.forward(&agent)));
        }
        let (e, a) = (f64::try_from(disc.forward(&expert).mean(Kind::Float)).unwrap(), f64::try_from(disc.forward(&agent).mean(Kind::Float)).unwrap());
        assert!(e > 0.0 && a < 0.0, "expert logit {e}, agent logit {a}");
    }
}
