//! Three SAC updates on fixed inputs, against the figures that the per-tensor optimiser
//! and Polyak loop (before flat parameter buffers) printed for the same seed: packing the
//! parameters must not change the maths.
//!
//! The figures follow libtorch's process-wide generator, from which the networks draw
//! their initial weights and the batch is drawn. Beside the unit tests, which build
//! networks on other threads of the same process, those draws could interleave with theirs
//! and change the figures. An integration test file is a process of its own, and this is
//! its only test.

use stirl_server::learn::replay::Sample;
use stirl_server::learn::sac::{Sac, SacConfig};
use tch::{nn, Device, Kind, Tensor};

#[test]
fn three_updates_match_the_per_tensor_implementation() {
    tch::manual_seed(7);
    let config = SacConfig { hidden: vec![32, 32], lr: 3e-3, gamma: 0.99, tau: 0.05, fixed_alpha: None, initial_alpha: 1.0, target_entropy: -2.0 };
    let mut sac = Sac::new(config, 3, 2, Device::Cpu);
    let batch = Sample {
        obs: Tensor::randn([16, 3], (Kind::Float, Device::Cpu)),
        actions: Tensor::rand([16, 2], (Kind::Float, Device::Cpu)) * 2.0 - 1.0,
        rewards: Tensor::randn([16], (Kind::Float, Device::Cpu)),
        next_obs: Tensor::randn([16, 3], (Kind::Float, Device::Cpu)),
        terminated: Tensor::from_slice(&[0.0f32, 1.0]).repeat([8]),
    };
    let rewards = batch.rewards.shallow_clone();
    let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(3);
    let mut got = vec![];
    for _ in 0..3 {
        let l = sac.update(&batch, &rewards, &mut rng);
        got.extend([l.qf, l.actor, l.alpha_loss, l.alpha]);
    }
    let abs_sum = |vs: &nn::VarStore| vs.variables().values().map(|t| f64::try_from(t.abs().sum(Kind::Double)).unwrap()).sum::<f64>();
    got.extend([abs_sum(&sac.actor_vs), abs_sum(&sac.critic_vs), abs_sum(&sac.target_vs)]);
    let per_update = [
        [1.3554421663284302, -1.2528307437896729, 0.0, 1.0],
        [1.435809850692749, -1.2523974180221558, -0.009634992107748985, 0.997004508972168],
        [1.1909401416778564, -1.1471567153930664, -0.01837165839970112, 0.9940192103385925],
    ];
    let abs_sums = [141.53805760852993, 281.2394365098444, 280.3865109794242];
    let want: Vec<f64> = per_update.iter().flatten().chain(&abs_sums).copied().collect();
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        assert!((g - w).abs() <= 1e-5 * w.abs().max(1.0), "figure {k}: {g} against {w}");
    }
}
