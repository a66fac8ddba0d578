//! PyTorch's default `nn.Linear` initialisation, for every network here.
//!
//! tch's `nn::linear` defaults to Kaiming-uniform with the ReLU gain, whose bound
//! is √6 times PyTorch's. The actor would then start with large, tanh-saturated
//! outputs, unlike SB3's and f-IRL's. PyTorch draws weight and bias from
//! `U(-1/√fan_in, 1/√fan_in)` (`kaiming_uniform_(a=√5)` for the weight).

use tch::nn;

/// The uniform init PyTorch gives a layer with `fan_in` inputs.
pub fn torch_uniform(fan_in: i64) -> nn::Init {
    let bound = 1.0 / (fan_in as f64).sqrt();
    nn::Init::Uniform { lo: -bound, up: bound }
}

/// `nn.Linear(in_dim, out_dim)` as PyTorch initialises it.
pub fn linear<'a>(path: impl std::borrow::Borrow<nn::Path<'a>>, in_dim: i64, out_dim: i64) -> nn::Linear {
    let init = torch_uniform(in_dim);
    nn::linear(path, in_dim, out_dim, nn::LinearConfig { ws_init: init, bs_init: Some(init), bias: true })
}

#[cfg(test)]
mod tests {
    #[test]
    fn weights_and_biases_stay_within_the_pytorch_bound() {
        let vs = tch::nn::VarStore::new(tch::Device::Cpu);
        let _layer = super::linear(vs.root() / "fc", 256, 64);
        let bound = 1.0 / 16.0;
        for (name, t) in vs.variables() {
            let max = f64::try_from(t.abs().max()).unwrap();
            assert!(max <= bound && max > 0.9 * bound, "{name}: max |w| = {max}, bound {bound}");
        }
    }
}
