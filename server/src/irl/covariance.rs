//! Reward losses: the covariance form of the analytical IRL gradient (f-IRL's
//! theorem; ST-IRL's eq. 3 with `h = c_φ`) and MaxEnt IRL's mean difference.

use tch::{Kind, Tensor};

/// `L_r(θ) = (mean(t1·t2) - mean(t1)·mean(t2)) / T` with `t1_i = -Σ_t h(s_it)`
/// (detached) and `t2_i = Σ_t r_θ(s_it)`, over `N` trajectories of `T` states.
/// `h` and `rewards` are `[N, T]`.
pub fn covariance_loss(h: &Tensor, rewards: &Tensor) -> Tensor {
    let horizon = rewards.size()[1] as f64;
    let t1 = -h.detach().sum_dim_intlist(1, false, Kind::Float);
    let t2 = rewards.sum_dim_intlist(1, false, Kind::Float);
    ((&t1 * &t2).mean(Kind::Float) - t1.mean(Kind::Float) * t2.mean(Kind::Float)) / horizon
}

/// MaxEnt IRL: `L_r(θ) = T · (mean_agent r_θ(s) - mean_expert r_θ(s))`.
pub fn maxent_loss(agent_rewards: &Tensor, expert_rewards: &Tensor, horizon: i64) -> Tensor {
    (agent_rewards.mean(Kind::Float) - expert_rewards.mean(Kind::Float)) * horizon as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::irl::nets::RewardNet;
    use crate::nn::optim::{OptimConfig, Optimizer};
    use tch::{nn, Device};

    #[test]
    fn covariance_matches_a_hand_computed_value() {
        // N = 2, T = 2. t1 = -(1+2, 3+5) = (-3, -8); t2 = (0.5+0.5, 1+3) = (1, 4).
        // mean(t1 t2) = (-3 - 32)/2 = -17.5; mean t1 = -5.5; mean t2 = 2.5; cov = -17.5 + 13.75 = -3.75; / T = -1.875.
        let h = Tensor::from_slice(&[1.0f32, 2.0, 3.0, 5.0]).view([2, 2]);
        let r = Tensor::from_slice(&[0.5f32, 0.5, 1.0, 3.0]).view([2, 2]);
        assert!((f64::try_from(covariance_loss(&h, &r)).unwrap() + 1.875).abs() < 1e-6);
    }

    #[test]
    fn maxent_matches_a_hand_computed_value() {
        let agent = Tensor::from_slice(&[1.0f32, 2.0]);
        let expert = Tensor::from_slice(&[4.0f32]);
        assert_eq!(f64::try_from(maxent_loss(&agent, &expert, 100)).unwrap(), -250.0);
    }

    /// Trajectories the critic scores high (expert-like) end up with the higher reward.
    #[test]
    fn minimising_the_covariance_rewards_what_the_critic_scores_high() {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let reward =
            RewardNet::new(&vs.root(), 1, &crate::irl::nets::RewardShape { hidden: 16, bound: crate::store::checkpoint::RewardBound::Clamp, inputs: None });
        let mut opt = Optimizer::new(&vs, OptimConfig::adam(1e-2));
        // 4 trajectories of 5 states: two at s = +1 (critic 2), two at s = -1 (critic -2).
        let states = Tensor::from_slice(&[1.0f32, 1.0, -1.0, -1.0]).view([4, 1, 1]).expand([4, 5, 1], false).contiguous();
        let h = Tensor::from_slice(&[2.0f32, 2.0, -2.0, -2.0]).view([4, 1]).expand([4, 5], false);
        for _ in 0..200 {
            opt.minimize(&covariance_loss(&h, &reward.forward(&states)));
        }
        let r = reward.forward(&Tensor::from_slice(&[1.0f32, -1.0]).view([2, 1]));
        let r = Vec::<f32>::try_from(&r).unwrap();
        assert!(r[0] > r[1] + 1.0, "expert-like reward {} vs agent-like {}", r[0], r[1]);
    }
}
