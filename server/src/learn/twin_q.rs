//! SAC's twin Q critics, stored as one two-member ensemble.
//!
//! Both critics are evaluated with a single batched matmul per layer (`baddbmm`
//! over a leading member axis) instead of two separate networks. The maths is
//! that of two independent MLPs `Q_i([s, a])`; only the memory layout differs.
//! Variables are `fc{k}.weight` of shape `[2, in, out]` and `fc{k}.bias` of shape
//! `[2, 1, out]`.

use tch::{nn, Tensor};

const MEMBERS: i64 = 2;

pub struct TwinQ {
    layers: Vec<(Tensor, Tensor)>,
}

impl TwinQ {
    pub fn new(root: &nn::Path, input_dim: i64, hidden: &[i64]) -> Self {
        let widths: Vec<i64> = std::iter::once(input_dim).chain(hidden.iter().copied()).chain([1]).collect();
        let layers = widths
            .windows(2)
            .enumerate()
            .map(|(k, w)| {
                let init = crate::nn::init::torch_uniform(w[0]);
                let p = root / format!("fc{}", k + 1);
                (p.var("weight", &[MEMBERS, w[0], w[1]], init), p.var("bias", &[MEMBERS, 1, w[1]], init))
            })
            .collect();
        Self { layers }
    }

    /// Q-values of both members, shape `[2, batch]`.
    pub fn forward(&self, obs: &Tensor, act: &Tensor) -> Tensor {
        self.run(obs, act, false)
    }

    /// Like [`forward`](Self::forward) but with the weights detached, so the actor's
    /// loss backpropagates into the actions only and leaves the critic's gradients alone.
    pub fn forward_frozen(&self, obs: &Tensor, act: &Tensor) -> Tensor {
        self.run(obs, act, true)
    }

    fn run(&self, obs: &Tensor, act: &Tensor, frozen: bool) -> Tensor {
        let x = Tensor::cat(&[obs, act], -1).unsqueeze(0).expand([MEMBERS, -1, -1], false);
        let last = self.layers.len() - 1;
        let mut x = x;
        for (k, (w, b)) in self.layers.iter().enumerate() {
            let (w, b) = if frozen { (w.detach(), b.detach()) } else { (w.shallow_clone(), b.shallow_clone()) };
            x = b.baddbmm(&x, &w, 1.0, 1.0);
            if k != last {
                x = x.relu();
            }
        }
        x.squeeze_dim(-1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_member_is_an_independent_mlp() {
        tch::manual_seed(3);
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let q = TwinQ::new(&vs.root(), 3, &[5]);
        let obs = Tensor::randn([4, 2], (tch::Kind::Float, tch::Device::Cpu));
        let act = Tensor::randn([4, 1], (tch::Kind::Float, tch::Device::Cpu));
        let got = q.forward(&obs, &act);
        assert_eq!(got.size(), [2, 4]);

        let v = vs.variables();
        let x = Tensor::cat(&[&obs, &act], -1);
        for m in 0..2 {
            let h = (x.matmul(&v["fc1.weight"].get(m)) + v["fc1.bias"].get(m)).relu();
            let want = (h.matmul(&v["fc2.weight"].get(m)) + v["fc2.bias"].get(m)).squeeze_dim(-1);
            let diff = f64::try_from((got.get(m) - want).abs().max()).unwrap();
            assert!(diff < 1e-6, "member {m} differs by {diff}");
        }
    }
}
