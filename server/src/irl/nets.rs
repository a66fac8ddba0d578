//! The IRL networks, exactly as f-IRL defines them (docs/algorithms.md §4.1, §6).

use crate::nn::init::linear;
use crate::store::checkpoint::{RewardBound, RewardManifest};
use tch::{nn, Tensor};

/// Bound of the learned reward and of the discriminator logits.
pub const OUTPUT_CLAMP: f64 = 10.0;

/// `r_θ`'s bound (the enum lives with the manifest format, `store::checkpoint`).
impl RewardBound {
    /// `x` bounded to ±10.
    pub fn apply(self, x: &Tensor) -> Tensor {
        match self {
            Self::Clamp => x.clamp(-OUTPUT_CLAMP, OUTPUT_CLAMP),
            Self::Tanh => (x / OUTPUT_CLAMP).tanh() * OUTPUT_CLAMP,
        }
    }
}

/// The shape of `r_θ` beyond the observation width: what a checkpoint's
/// manifest records so that the reward can be rebuilt on its own.
#[derive(Debug, Clone, PartialEq)]
pub struct RewardShape {
    pub hidden: i64,
    pub bound: RewardBound,
    /// The observation coordinates `r_θ` reads (`reward.inputs`); `None`: all of them.
    pub inputs: Option<Vec<u32>>,
}

impl RewardShape {
    /// What rebuilding `r_θ` needs besides the observation width, from its manifest.
    pub fn of(reward: &RewardManifest) -> Self {
        Self { hidden: reward.hidden as i64, bound: reward.bound, inputs: reward.inputs.clone() }
    }
}

/// `r_θ(s)`: `Linear(d,h)` (no activation), `Linear(h,h)` + ReLU, `Linear(h,1)`,
/// bounded to ±10 by `bound`. `h` is 64, or 128 for Ant. With `inputs`, `d` is
/// their count and the net reads only those coordinates of the observation.
pub struct RewardNet {
    fc1: nn::Linear,
    fc2: nn::Linear,
    fc3: nn::Linear,
    bound: RewardBound,
    inputs: Option<Tensor>,
}

impl RewardNet {
    pub fn new(root: &nn::Path, obs_dim: i64, shape: &RewardShape) -> Self {
        let width = shape.inputs.as_ref().map_or(obs_dim, |i| i.len() as i64);
        let inputs = shape.inputs.as_ref().map(|i| Tensor::from_slice(&i.iter().map(|&k| k as i64).collect::<Vec<_>>()).to_device(root.device()));
        Self {
            fc1: linear(root / "fc1", width, shape.hidden),
            fc2: linear(root / "fc2", shape.hidden, shape.hidden),
            fc3: linear(root / "fc3", shape.hidden, 1),
            bound: shape.bound,
            inputs,
        }
    }

    /// Rewards of `[.., d]` states, shape `[..]`.
    pub fn forward(&self, obs: &Tensor) -> Tensor {
        let x = match &self.inputs {
            Some(i) => obs.index_select(-1, i),
            None => obs.shallow_clone(),
        };
        self.bound.apply(&x.apply(&self.fc1).apply(&self.fc2).relu().apply(&self.fc3).squeeze_dim(-1))
    }
}

/// f-IRL's "ResNet" MLP: `Linear(d,w)`, then `blocks-1` residual units
/// `x + tanh(Linear(x))`, then `Linear(w,1)`. Used unclamped as the Wasserstein
/// critic `c_φ` and clamped to ±10 as a discriminator logit.
pub struct ResNet {
    input: nn::Linear,
    blocks: Vec<nn::Linear>,
    output: nn::Linear,
    clamp: Option<f64>,
}

impl ResNet {
    pub fn new(root: &nn::Path, obs_dim: i64, width: i64, blocks: usize, clamp: Option<f64>) -> Self {
        Self {
            input: linear(root / "input", obs_dim, width),
            blocks: (0..blocks.saturating_sub(1)).map(|i| linear(root / "blocks" / i, width, width)).collect(),
            output: linear(root / "output", width, 1),
            clamp,
        }
    }

    /// Scores of `[.., d]` states, shape `[..]`.
    pub fn forward(&self, obs: &Tensor) -> Tensor {
        let x = self.blocks.iter().fold(obs.apply(&self.input), |x, b| &x + x.apply(b).tanh());
        let out = x.apply(&self.output).squeeze_dim(-1);
        match self.clamp {
            Some(c) => out.clamp(-c, c),
            None => out,
        }
    }
}

/// The state-only discriminator of f-MAX-RKL and GAIL (docs/algorithms.md §5): an MLP
/// of `blocks` tanh layers of width `w`, then `Linear(w,1)`, clamped to ±10.
pub struct TanhMlp {
    layers: Vec<nn::Linear>,
    output: nn::Linear,
}

impl TanhMlp {
    pub fn new(root: &nn::Path, obs_dim: i64, width: i64, blocks: usize) -> Self {
        let layers = (0..blocks.max(1)).map(|i| linear(root / "layers" / i, if i == 0 { obs_dim } else { width }, width)).collect();
        Self { layers, output: linear(root / "output", width, 1) }
    }

    /// Logits of `[.., d]` states, shape `[..]`.
    pub fn forward(&self, obs: &Tensor) -> Tensor {
        let x = self.layers.iter().fold(obs.shallow_clone(), |x, l| x.apply(l).tanh());
        x.apply(&self.output).squeeze_dim(-1).clamp(-OUTPUT_CLAMP, OUTPUT_CLAMP)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    fn set(vs: &nn::VarStore, name: &str, values: &[f32], shape: &[i64]) {
        let mut var = vs.variables()[name].shallow_clone();
        tch::no_grad(|| var.copy_(&Tensor::from_slice(values).view(shape)));
    }

    #[test]
    fn reward_net_matches_a_hand_computed_value() {
        let vs = nn::VarStore::new(Device::Cpu);
        let r = RewardNet::new(&vs.root(), 2, &RewardShape { hidden: 2, bound: RewardBound::Clamp, inputs: None });
        // fc1: identity, fc2: [[1, -1], [0, 2]] + b (0, -1), fc3: (1, 1) + 0.5.
        set(&vs, "fc1.weight", &[1.0, 0.0, 0.0, 1.0], &[2, 2]);
        set(&vs, "fc1.bias", &[0.0, 0.0], &[2]);
        set(&vs, "fc2.weight", &[1.0, -1.0, 0.0, 2.0], &[2, 2]);
        set(&vs, "fc2.bias", &[0.0, -1.0], &[2]);
        set(&vs, "fc3.weight", &[1.0, 1.0], &[1, 2]);
        set(&vs, "fc3.bias", &[0.5], &[1]);
        // s = (3, 1): h2 = relu((3-1, 2-1)) = (2, 1); r = 2 + 1 + 0.5 = 3.5. s = (100, 0): clamps to 10.
        let out = r.forward(&Tensor::from_slice(&[3.0f32, 1.0, 100.0, 0.0]).view([2, 2]));
        assert_eq!(Vec::<f32>::try_from(&out).unwrap(), [3.5, 10.0]);
    }

    #[test]
    fn a_reward_on_some_inputs_reads_only_those_coordinates() {
        let vs = nn::VarStore::new(Device::Cpu);
        let r = RewardNet::new(&vs.root(), 4, &RewardShape { hidden: 2, bound: RewardBound::Clamp, inputs: Some(vec![0, 2]) });
        assert_eq!(vs.variables()["fc1.weight"].size(), [2, 2]);
        // fc1 = identity, fc2 = identity, fc3 = (1, 1): r = relu(s_0) + relu(s_2).
        set(&vs, "fc1.weight", &[1.0, 0.0, 0.0, 1.0], &[2, 2]);
        set(&vs, "fc1.bias", &[0.0, 0.0], &[2]);
        set(&vs, "fc2.weight", &[1.0, 0.0, 0.0, 1.0], &[2, 2]);
        set(&vs, "fc2.bias", &[0.0, 0.0], &[2]);
        set(&vs, "fc3.weight", &[1.0, 1.0], &[1, 2]);
        set(&vs, "fc3.bias", &[0.0], &[1]);
        // s_1 and s_3 are ignored: (1, 50, 2, -50) and (1, -7, 2, 9) both score 1 + 2.
        let out = r.forward(&Tensor::from_slice(&[1.0f32, 50.0, 2.0, -50.0, 1.0, -7.0, 2.0, 9.0]).view([2, 4]));
        assert_eq!(Vec::<f32>::try_from(&out).unwrap(), [3.0, 3.0]);
    }

    #[test]
    fn tanh_bound_is_ten_tanh_x_over_ten_with_a_gradient_past_the_range() {
        let x = Tensor::from_slice(&[-30.0f64, -5.0, 0.0, 3.5, 10.0, 30.0]).set_requires_grad(true);
        let y = RewardBound::Tanh.apply(&x);
        let want = [-30.0f64, -5.0, 0.0, 3.5, 10.0, 30.0].map(|v| 10.0 * (v / 10.0).tanh());
        for (got, want) in Vec::<f64>::try_from(&y).unwrap().iter().zip(want) {
            assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        }
        y.sum(tch::Kind::Double).backward();
        // d/dx 10 tanh(x/10) = 1 - tanh²(x/10): 1 at 0, about 0.0099 at ±30 (a clamp gives 0 there).
        let grad = Vec::<f64>::try_from(x.grad()).unwrap();
        assert!((grad[2] - 1.0).abs() < 1e-12 && (grad[5] - (1.0 - 3f64.tanh().powi(2))).abs() < 1e-12, "{grad:?}");
        let c = Tensor::from_slice(&[30.0f64]).set_requires_grad(true);
        RewardBound::Clamp.apply(&c).sum(tch::Kind::Double).backward();
        assert_eq!(f64::try_from(c.grad()).unwrap(), 0.0);
        assert_eq!((RewardBound::parse("tanh"), RewardBound::parse("Tanh")), (Some(RewardBound::Tanh), None));
    }

    #[test]
    fn tanh_mlp_matches_a_hand_computed_value() {
        let vs = nn::VarStore::new(Device::Cpu);
        let net = TanhMlp::new(&vs.root(), 1, 1, 2);
        set(&vs, "layers.0.weight", &[2.0], &[1, 1]);
        set(&vs, "layers.0.bias", &[0.0], &[1]);
        set(&vs, "layers.1.weight", &[1.0], &[1, 1]);
        set(&vs, "layers.1.bias", &[0.5], &[1]);
        set(&vs, "output.weight", &[3.0], &[1, 1]);
        set(&vs, "output.bias", &[-1.0], &[1]);
        // s = 0.25: h1 = tanh 0.5, h2 = tanh(h1 + 0.5), out = 3 h2 - 1.
        let got = f64::try_from(net.forward(&Tensor::from_slice(&[0.25f32]).view([1, 1])).squeeze()).unwrap();
        let want = 3.0 * (0.5f64.tanh() + 0.5).tanh() - 1.0;
        assert!((got - want).abs() < 1e-5, "{got} vs {want}");
    }

    #[test]
    fn resnet_has_blocks_minus_one_residual_units() {
        let vs = nn::VarStore::new(Device::Cpu);
        let net = ResNet::new(&vs.root(), 4, 8, 3, None);
        let mut names: Vec<_> = vs.variables().into_keys().collect();
        names.sort();
        assert_eq!(
            names,
            ["blocks.0.bias", "blocks.0.weight", "blocks.1.bias", "blocks.1.weight", "input.bias", "input.weight", "output.bias", "output.weight"]
        );
        let x = Tensor::randn([5, 4], (Kind::Float, Device::Cpu));
        assert_eq!(net.forward(&x).size(), [5]);
    }

    #[test]
    fn resnet_residual_unit_matches_hand_value() {
        let vs = nn::VarStore::new(Device::Cpu);
        let net = ResNet::new(&vs.root(), 1, 1, 2, Some(10.0));
        set(&vs, "input.weight", &[2.0], &[1, 1]);
        set(&vs, "input.bias", &[0.0], &[1]);
        set(&vs, "blocks.0.weight", &[1.0], &[1, 1]);
        set(&vs, "blocks.0.bias", &[0.0], &[1]);
        set(&vs, "output.weight", &[3.0], &[1, 1]);
        set(&vs, "output.bias", &[1.0], &[1]);
        // x = 2s; x + tanh(x); out = 3 (x + tanh x) + 1. For s = 0.5: 3 (1 + tanh 1) + 1.
        let got = f64::try_from(net.forward(&Tensor::from_slice(&[0.5f32]).view([1, 1])).squeeze()).unwrap();
        let want = 3.0 * (1.0 + 1f64.tanh()) + 1.0;
        assert!((got - want).abs() < 1e-5, "{got} vs {want}");
    }
}
