//! First-order optimisers with PyTorch's semantics, over named variables:
//! Adam (Kingma & Ba, 2015), RMSProp (Tieleman & Hinton, 2012) and plain SGD.
//!
//! Written out rather than taken from `tch::nn::Optimizer` so that their state
//! can be checkpointed by name next to the weights.

use super::checkpoint_error::CheckpointError;
use super::flat::FlatParams;
use std::collections::HashMap;
use tch::{nn::VarStore, Tensor};

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rule {
    Adam {
        beta1: f64,
        beta2: f64,
        eps: f64,
    },
    /// No momentum, not centred: what `torch.optim.RMSprop` does by default.
    RmsProp {
        alpha: f64,
        eps: f64,
    },
    Sgd,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OptimConfig {
    pub rule: Rule,
    pub lr: f64,
    /// L2 penalty added to the gradient (PyTorch's `weight_decay`).
    pub weight_decay: f64,
}

impl OptimConfig {
    /// Adam with PyTorch's default betas and eps.
    pub fn adam(lr: f64) -> Self {
        Self { rule: Rule::Adam { beta1: 0.9, beta2: 0.999, eps: 1e-8 }, lr, weight_decay: 0.0 }
    }

    /// RMSProp with PyTorch's default alpha and eps.
    pub fn rmsprop(lr: f64) -> Self {
        Self { rule: Rule::RmsProp { alpha: 0.99, eps: 1e-8 }, lr, weight_decay: 0.0 }
    }

    pub fn sgd(lr: f64) -> Self {
        Self { rule: Rule::Sgd, lr, weight_decay: 0.0 }
    }

    pub fn with_weight_decay(self, weight_decay: f64) -> Self {
        Self { weight_decay, ..self }
    }
}

/// Copies `saved[prefix.name]` into each named tensor in place (they share storage
/// with the live variables), checking that every one is there with its shape.
pub fn copy_named(targets: impl IntoIterator<Item = (String, Tensor)>, saved: &HashMap<String, Tensor>, prefix: &str) -> Result<(), CheckpointError> {
    tch::no_grad(|| {
        for (name, mut t) in targets {
            let key = if prefix.is_empty() { name } else { format!("{prefix}.{name}") };
            let src = saved.get(&key).ok_or_else(|| CheckpointError::Missing(key.clone()))?;
            if src.size() != t.size() {
                return Err(CheckpointError::Shape { key, got: src.size(), want: t.size() });
            }
            t.copy_(&src.to_device(t.device()).to_kind(t.kind()));
        }
        Ok(())
    })
}

pub struct Optimizer {
    config: OptimConfig,
    params: FlatParams,
    /// Adam's first moment (unused otherwise), laid out like `params`.
    exp_avg: Tensor,
    /// Adam's second moment, RMSProp's square average.
    exp_avg_sq: Tensor,
    steps: u64,
}

impl Optimizer {
    /// Optimises every variable of `vs`.
    pub fn new(vs: &VarStore, config: OptimConfig) -> Self {
        Self::over(vs.variables(), config)
    }

    /// Optimises the given named tensors (e.g. a lone `log_alpha`). They are
    /// packed into one buffer (`nn::flat`), so each step is a few kernels.
    pub fn over(params: impl IntoIterator<Item = (String, Tensor)>, config: OptimConfig) -> Self {
        let params = FlatParams::pack(params);
        let (exp_avg, exp_avg_sq) = (params.data().zeros_like(), params.data().zeros_like());
        Self { config, params, exp_avg, exp_avg_sq, steps: 0 }
    }

    /// The parameters, packed (for Polyak averaging and weight clipping).
    pub fn params(&self) -> &FlatParams {
        &self.params
    }

    /// Backpropagates `loss` into fresh gradients and applies one step.
    pub fn minimize(&mut self, loss: &Tensor) {
        self.params.zero_grad();
        loss.backward();
        self.step();
    }

    fn step(&mut self) {
        self.steps += 1;
        let (c, t) = (self.config, self.steps as i32);
        let grad = self.params.grad().map(Tensor::shallow_clone);
        tch::no_grad(|| match grad {
            Some(grad) => update(c, t, self.params.data(), &grad, &self.exp_avg, &self.exp_avg_sq),
            // Some parameter got no gradient from this loss: like PyTorch, step only
            // those that did, one by one. Only the first steps of a job can land here
            // (afterwards every gradient exists, if only as zeros).
            None => {
                for (slot, param) in self.params.slots().iter().zip(self.params.params()) {
                    let grad = param.grad();
                    if grad.defined() {
                        update(c, t, param, &grad, &slot.view_of(&self.exp_avg), &slot.view_of(&self.exp_avg_sq));
                    }
                }
            }
        });
    }

    fn moments(&self) -> Vec<(String, Tensor)> {
        self.params
            .slots()
            .iter()
            .flat_map(|s| [(format!("{}.exp_avg", s.name), s.view_of(&self.exp_avg)), (format!("{}.exp_avg_sq", s.name), s.view_of(&self.exp_avg_sq))])
            .collect()
    }

    /// The optimiser's state, named `<param>.exp_avg` / `<param>.exp_avg_sq`, plus
    /// `step` (the count Adam's bias correction needs), for checkpoints.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let mut state = self.moments();
        state.push(("step".into(), Tensor::from(self.steps as i64)));
        state
    }

    /// Loads what `state` saved under `prefix.` (moments in place, and the step count).
    pub fn load_state(&mut self, saved: &HashMap<String, Tensor>, prefix: &str) -> Result<(), CheckpointError> {
        copy_named(self.moments(), saved, prefix)?;
        let key = format!("{prefix}.step");
        let step = saved.get(&key).ok_or_else(|| CheckpointError::Missing(key.clone()))?;
        self.steps = i64::try_from(step).map_err(|source| CheckpointError::Tensor { key, source })? as u64;
        Ok(())
    }

    pub fn steps(&self) -> u64 {
        self.steps
    }
}

/// Step `t` of rule `c.rule` on `param` in place, with its gradient and moments
/// (all of one shape: one parameter, or a whole packed buffer).
fn update(c: OptimConfig, t: i32, param: &Tensor, grad: &Tensor, exp_avg: &Tensor, exp_avg_sq: &Tensor) {
    let (mut param, mut exp_avg, mut exp_avg_sq) = (param.shallow_clone(), exp_avg.shallow_clone(), exp_avg_sq.shallow_clone());
    let grad = if c.weight_decay != 0.0 { grad + &param * c.weight_decay } else { grad.shallow_clone() };
    let delta = match c.rule {
        Rule::Adam { beta1, beta2, eps } => {
            // m ← lerp(m, g, 1-β1), v ← lerp(v, g², 1-β2); then the bias-corrected
            // step lr/(1-β1^t) · m / (√v/√(1-β2^t) + ε), rearranged to fewer kernels.
            let _ = exp_avg.lerp_(&grad, 1.0 - beta1);
            let _ = exp_avg_sq.lerp_(&grad.square(), 1.0 - beta2);
            let bias2_sqrt = (1.0 - beta2.powi(t)).sqrt();
            let denom = exp_avg_sq.sqrt() + eps * bias2_sqrt;
            &exp_avg / denom * (-c.lr * bias2_sqrt / (1.0 - beta1.powi(t)))
        }
        Rule::RmsProp { alpha, eps } => {
            let _ = exp_avg_sq.g_mul_scalar_(alpha);
            let _ = exp_avg_sq.addcmul_(&(&grad * (1.0 - alpha)), &grad);
            &grad / (exp_avg_sq.sqrt() + eps) * (-c.lr)
        }
        Rule::Sgd => grad * (-c.lr),
    };
    let _ = param.g_add_(&delta);
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Kind;

    /// Runs two steps on f(x) = sum(x^2) from x = (1, -2); `reference` is the same
    /// update written out by hand on (x, gradient, step).
    fn two_steps(config: OptimConfig, mut reference: impl FnMut(&mut [f64; 2], [f64; 2], i32)) {
        let x = Tensor::from_slice(&[1.0f32, -2.0]).set_requires_grad(true);
        let mut opt = Optimizer::over([("x".to_string(), x.shallow_clone())], config);
        let mut want = [1.0f64, -2.0];
        for t in 1..=2 {
            opt.minimize(&(&x * &x).sum(Kind::Float));
            let g = [2.0 * want[0], 2.0 * want[1]];
            reference(&mut want, g, t);
        }
        let got = Vec::<f32>::try_from(&x).unwrap();
        for i in 0..2 {
            assert!((got[i] as f64 - want[i]).abs() < 1e-5, "{config:?}: x[{i}] = {}, want {}", got[i], want[i]);
        }
        assert_eq!(opt.steps(), 2);
    }

    #[test]
    fn adam_matches_hand_computed_steps() {
        let (mut m, mut v) = ([0.0f64; 2], [0.0f64; 2]);
        two_steps(OptimConfig::adam(0.1), |x, g, t| {
            for i in 0..2 {
                m[i] = 0.9 * m[i] + 0.1 * g[i];
                v[i] = 0.999 * v[i] + 0.001 * g[i] * g[i];
                let (mhat, vhat) = (m[i] / (1.0 - 0.9f64.powi(t)), v[i] / (1.0 - 0.999f64.powi(t)));
                x[i] -= 0.1 * mhat / (vhat.sqrt() + 1e-8);
            }
        });
    }

    #[test]
    fn rmsprop_with_weight_decay_matches_hand_computed_steps() {
        let mut sq = [0.0f64; 2];
        two_steps(OptimConfig::rmsprop(0.01).with_weight_decay(0.5), |x, g, _| {
            for i in 0..2 {
                let g = g[i] + 0.5 * x[i];
                sq[i] = 0.99 * sq[i] + 0.01 * g * g;
                x[i] -= 0.01 * g / (sq[i].sqrt() + 1e-8);
            }
        });
    }

    #[test]
    fn sgd_matches_hand_computed_steps() {
        two_steps(OptimConfig::sgd(0.1), |x, g, _| {
            for i in 0..2 {
                x[i] -= 0.1 * g[i];
            }
        });
    }
}
