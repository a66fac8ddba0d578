//! Random tensors drawn from a job's own RNG. libtorch's generator is one per
//! process, so concurrent jobs drawing from it would take each other's numbers;
//! every draw a learner makes during training comes from here instead.

use rand::Rng;
use rand_distr::StandardNormal;
use std::sync::Mutex;
use tch::{Device, Tensor};

/// Guards libtorch's generator while a job seeds it and initialises its networks.
static TORCH_GENERATOR: Mutex<()> = Mutex::new(());

/// Runs `init` (network construction, whose initial weights libtorch draws) with
/// libtorch's generator seeded with `seed` and used by nobody else meanwhile, so a
/// job's initial weights depend on its seed alone, whatever other jobs are doing.
pub fn with_torch_seed<T>(seed: u64, init: impl FnOnce() -> T) -> T {
    let _held = TORCH_GENERATOR.lock().unwrap_or_else(|p| p.into_inner());
    tch::manual_seed(seed as i64);
    init()
}

/// Standard normal samples of `shape`, float32.
pub fn normal(rng: &mut impl Rng, shape: &[i64], device: Device) -> Tensor {
    let n = shape.iter().product::<i64>() as usize;
    let values: Vec<f32> = (0..n).map(|_| rng.sample(StandardNormal)).collect();
    Tensor::from_slice(&values).view(shape).to_device(device)
}

/// Uniform samples in [0, 1) of `shape`, float32.
pub fn uniform(rng: &mut impl Rng, shape: &[i64], device: Device) -> Tensor {
    let n = shape.iter().product::<i64>() as usize;
    let values: Vec<f32> = (0..n).map(|_| rng.random::<f32>()).collect();
    Tensor::from_slice(&values).view(shape).to_device(device)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use tch::Kind;

    #[test]
    fn draws_follow_the_seed_and_the_distribution() {
        let draw = |seed| normal(&mut rand::rngs::StdRng::seed_from_u64(seed), &[200, 50], Device::Cpu);
        assert!(draw(1).equal(&draw(1)) && !draw(1).equal(&draw(2)));
        let z = draw(3);
        let (mean, std) = (f64::try_from(z.mean(Kind::Float)).unwrap(), f64::try_from(z.std(true)).unwrap());
        assert!(mean.abs() < 0.03 && (std - 1.0).abs() < 0.03, "mean {mean}, std {std}");
        let u = uniform(&mut rand::rngs::StdRng::seed_from_u64(4), &[10_000], Device::Cpu);
        let (lo, hi) = (f64::try_from(u.min()).unwrap(), f64::try_from(u.max()).unwrap());
        assert!(lo >= 0.0 && hi < 1.0 && (f64::try_from(u.mean(Kind::Float)).unwrap() - 0.5).abs() < 0.02);
    }
}
