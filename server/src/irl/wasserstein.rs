//! The ST-IRL Wasserstein critic (paper eq. 7, docs/algorithms.md §4.1).
//!
//! The critic maximises the Kantorovich–Rubinstein dual, so it minimises
//! `L_c = mean_agent c(s) - mean_expert c(s)`, and `W_est = -L_c` estimates
//! W1(ρE, ρθ). The Lipschitz constraint is either weight clipping (ST-IRL-WC) or
//! a gradient penalty on interpolates (ST-IRL-GP).

use crate::nn::flat::FlatParams;
use tch::{Kind, Tensor};

/// `L_c(φ)` without the constraint term, from critic scores of both samples.
pub fn critic_loss(agent_scores: &Tensor, expert_scores: &Tensor) -> Tensor {
    agent_scores.mean(Kind::Float) - expert_scores.mean(Kind::Float)
}

/// Clamps every critic parameter into `[-clip, clip]` (WGAN's weight clipping),
/// over the critic's packed parameters: one kernel per step.
pub fn clip_weights(params: &FlatParams, clip: f64) {
    tch::no_grad(|| {
        let _ = params.data().shallow_clone().clamp_(-clip, clip);
    });
}

/// `mean((‖∇_x c(x̂)‖₂ - 1)²)` on `x̂ = ε x_E + (1-ε) x_A`, one `ε ~ U(0,1)` per row.
/// `eps` is passed in so that tests can fix it.
pub fn gradient_penalty(critic: impl Fn(&Tensor) -> Tensor, expert: &Tensor, agent: &Tensor, eps: &Tensor) -> Tensor {
    let eps = eps.view([-1, 1]);
    unit_slope_penalty(critic, &(&eps * expert + (1.0 - &eps) * agent))
}

/// `mean((‖∇_x f(x)‖₂ - 1)²)` over the rows `x` of `points`, differentiable in
/// `f`'s parameters (WGAN-GP's term; also the reward's, docs/algorithms.md,
/// "A gradient penalty on the reward").
pub fn unit_slope_penalty(f: impl Fn(&Tensor) -> Tensor, points: &Tensor) -> Tensor {
    let x = points.detach().set_requires_grad(true);
    let grads = Tensor::run_backward(&[f(&x).sum(Kind::Float)], &[&x], true, true);
    let norm: Tensor = (grads[0].square().sum_dim_intlist(-1, false, Kind::Float) + 1e-12).sqrt();
    (norm - 1.0).square().mean(Kind::Float)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::irl::nets::ResNet;
    use tch::{nn, Device};

    #[test]
    fn critic_loss_is_agent_minus_expert_mean() {
        let agent = Tensor::from_slice(&[1.0f32, 3.0]);
        let expert = Tensor::from_slice(&[4.0f32, 6.0, 8.0]);
        // 2 - 6 = -4, so W_est = 4.
        assert_eq!(f64::try_from(critic_loss(&agent, &expert)).unwrap(), -4.0);
    }

    #[test]
    fn clipping_leaves_every_parameter_inside_the_box() {
        tch::manual_seed(1);
        let vs = nn::VarStore::new(Device::Cpu);
        let _critic = ResNet::new(&vs.root(), 3, 16, 3, None);
        tch::no_grad(|| {
            for (_, mut p) in vs.variables() {
                let _ = p.g_mul_scalar_(50.0);
            }
        });
        clip_weights(&FlatParams::pack(vs.variables()), 0.01);
        for (name, p) in vs.variables() {
            let max = f64::try_from(p.abs().max()).unwrap();
            assert!(max <= 0.01 + 1e-9, "{name}: {max}");
        }
    }

    #[test]
    fn unit_slope_penalty_of_a_linear_map_is_its_slope_error_squared() {
        // f(x) = 3 x0 + 4 x1 has slope 5 everywhere: (5 - 1)² = 16; f = 0.6 x0 + 0.8 x1 has slope 1.
        let points = Tensor::from_slice(&[0.0f32, 1.0, -2.0, 0.5, 7.0, 3.0]).view([3, 2]);
        let linear = |w: [f32; 2]| move |x: &Tensor| x.matmul(&Tensor::from_slice(&w));
        assert!((f64::try_from(unit_slope_penalty(linear([3.0, 4.0]), &points)).unwrap() - 16.0).abs() < 1e-4);
        assert!(f64::try_from(unit_slope_penalty(linear([0.6, 0.8]), &points)).unwrap() < 1e-8);
    }

    #[test]
    fn gradient_penalty_matches_finite_differences() {
        tch::manual_seed(2);
        let mut vs = nn::VarStore::new(Device::Cpu);
        let critic = ResNet::new(&vs.root(), 3, 8, 3, None);
        let expert = Tensor::randn([4, 3], (Kind::Float, Device::Cpu)).to_kind(Kind::Double);
        let agent = Tensor::randn([4, 3], (Kind::Float, Device::Cpu)).to_kind(Kind::Double);
        vs.double();
        let eps = Tensor::from_slice(&[0.1f64, 0.5, 0.7, 0.9]);
        let got = f64::try_from(gradient_penalty(|x| critic.forward(x), &expert, &agent, &eps)).unwrap();

        // Central differences of c at each interpolate, dimension by dimension.
        let x: Tensor = eps.view([-1, 1]) * &expert + (1.0 - eps.view([-1, 1])) * &agent;
        let h = 1e-6;
        let mut want = 0.0;
        for row in 0..4 {
            let mut sq = 0.0;
            for d in 0..3 {
                let bump = |sign: f64| {
                    let xr = x.get(row).copy();
                    let _ = xr.get(d).g_add_(&Tensor::from(sign * h).to_kind(Kind::Double));
                    f64::try_from(critic.forward(&xr.view([1, 3])).squeeze()).unwrap()
                };
                let g = (bump(1.0) - bump(-1.0)) / (2.0 * h);
                sq += g * g;
            }
            want += (sq.sqrt() - 1.0).powi(2) / 4.0;
        }
        assert!((got - want).abs() < 1e-6, "penalty {got}, finite differences {want}");
    }

    #[test]
    fn a_trained_critic_scores_the_expert_higher_and_estimates_a_positive_distance() {
        use crate::nn::optim::{OptimConfig, Optimizer};
        tch::manual_seed(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let critic = ResNet::new(&vs.root(), 2, 16, 3, None);
        let mut opt = Optimizer::new(&vs, OptimConfig::rmsprop(5e-3));
        let expert = Tensor::randn([64, 2], (Kind::Float, Device::Cpu)) * 0.1 + 1.0;
        let agent = Tensor::randn([64, 2], (Kind::Float, Device::Cpu)) * 0.1 - 1.0;
        for _ in 0..200 {
            opt.minimize(&critic_loss(&critic.forward(&agent), &critic.forward(&expert)));
            clip_weights(opt.params(), 1.0);
        }
        let w_est = -f64::try_from(critic_loss(&critic.forward(&agent), &critic.forward(&expert))).unwrap();
        assert!(w_est > 0.5, "W_est = {w_est}");
    }
}
