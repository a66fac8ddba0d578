//! Adam (Kingma & Ba, 2015) with PyTorch's semantics, over named variables.
//!
//! Written out rather than taken from `tch::nn::Optimizer` so that its moment
//! estimates can be checkpointed by name next to the weights.

use std::collections::BTreeMap;
use tch::{nn::VarStore, Tensor};

#[derive(Debug, Clone, Copy)]
pub struct AdamConfig {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// L2 penalty added to the gradient (PyTorch `Adam(weight_decay=…)`).
    pub weight_decay: f64,
}

impl AdamConfig {
    pub fn with_lr(lr: f64) -> Self {
        Self { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.0 }
    }
}

struct Slot {
    param: Tensor,
    exp_avg: Tensor,
    exp_avg_sq: Tensor,
}

pub struct Adam {
    config: AdamConfig,
    slots: BTreeMap<String, Slot>,
    steps: u64,
}

impl Adam {
    /// Optimises every variable of `vs`.
    pub fn new(vs: &VarStore, config: AdamConfig) -> Self {
        Self::over(vs.variables(), config)
    }

    /// Optimises the given named tensors (e.g. a lone `log_alpha`).
    pub fn over(params: impl IntoIterator<Item = (String, Tensor)>, config: AdamConfig) -> Self {
        let slots = params
            .into_iter()
            .map(|(name, param)| {
                let slot = Slot { exp_avg: param.zeros_like(), exp_avg_sq: param.zeros_like(), param };
                (name, slot)
            })
            .collect();
        Self { config, slots, steps: 0 }
    }

    /// Backpropagates `loss` into fresh gradients and applies one Adam step.
    pub fn minimize(&mut self, loss: &Tensor) {
        for slot in self.slots.values_mut() {
            slot.param.zero_grad();
        }
        loss.backward();
        self.step();
    }

    fn step(&mut self) {
        self.steps += 1;
        let c = self.config;
        let t = self.steps as i32;
        let bias1 = 1.0 - c.beta1.powi(t);
        let bias2_sqrt = (1.0 - c.beta2.powi(t)).sqrt();
        tch::no_grad(|| {
            for slot in self.slots.values_mut() {
                let mut grad = slot.param.grad();
                if !grad.defined() {
                    continue;
                }
                if c.weight_decay != 0.0 {
                    grad = grad + &slot.param * c.weight_decay;
                }
                let _ = slot.exp_avg.lerp_(&grad, 1.0 - c.beta1);
                let _ = slot.exp_avg_sq.g_mul_scalar_(c.beta2);
                let _ = slot.exp_avg_sq.addcmul_(&(&grad * (1.0 - c.beta2)), &grad);
                let denom = slot.exp_avg_sq.sqrt() / bias2_sqrt + c.eps;
                let _ = slot.param.g_add_(&(&slot.exp_avg / &denom * (-c.lr / bias1)));
            }
        });
    }

    /// The optimiser's state, named `<param>.exp_avg` / `<param>.exp_avg_sq`, for checkpoints.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        self.slots
            .iter()
            .flat_map(|(name, s)| {
                [(format!("{name}.exp_avg"), s.exp_avg.shallow_clone()), (format!("{name}.exp_avg_sq"), s.exp_avg_sq.shallow_clone())]
            })
            .collect()
    }

    pub fn steps(&self) -> u64 {
        self.steps
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Kind;

    /// Two steps on f(x) = sum(x^2) from x = (1, -2) against the Adam update written out by hand.
    #[test]
    fn matches_hand_computed_adam_steps() {
        let x = Tensor::from_slice(&[1.0f32, -2.0]).set_requires_grad(true);
        let mut adam = Adam::over([("x".to_string(), x.shallow_clone())], AdamConfig::with_lr(0.1));
        let (mut m, mut v, mut want) = ([0.0f64; 2], [0.0f64; 2], [1.0f64, -2.0]);
        for t in 1..=2 {
            adam.minimize(&(&x * &x).sum(Kind::Float));
            for i in 0..2 {
                let g = 2.0 * want[i];
                m[i] = 0.9 * m[i] + 0.1 * g;
                v[i] = 0.999 * v[i] + 0.001 * g * g;
                let mhat = m[i] / (1.0 - 0.9f64.powi(t));
                let vhat = v[i] / (1.0 - 0.999f64.powi(t));
                want[i] -= 0.1 * mhat / (vhat.sqrt() + 1e-8);
            }
        }
        let got = Vec::<f32>::try_from(&x).unwrap();
        for i in 0..2 {
            assert!((got[i] as f64 - want[i]).abs() < 1e-5, "x[{i}] = {}, want {}", got[i], want[i]);
        }
        assert_eq!(adam.steps(), 2);
    }
}
