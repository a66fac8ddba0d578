//! Writes a trace of stirl's SAC updates for `bench/sac_against_sb3.py`, which replays
//! them in Stable-Baselines3's own `SAC.train` and compares the weights.
//!
//! At Hopper-v5 shapes and the SB3 defaults (obs 11, act 3, hidden 256-256, lr 3e-4,
//! γ 0.99, τ 0.005, automatic α from 1.0 toward -3), it builds the networks, draws one
//! minibatch, and runs `--updates` [`Sac::update`]s on it. The safetensors file holds:
//! - `init.<name>` and `final.<name>`: every network variable and `log_alpha`, before the
//!   first update and after the last (names as in `Sac::named_state`);
//! - `batch.obs`, `batch.actions`, `batch.rewards`, `batch.next_obs`, `batch.terminated`;
//! - `eps.pi.<k>` and `eps.next.<k>`: the standard normal noise update `k` drew for the
//!   actor's sample at `s` and at `s′`, in that order (read from a copy of the job RNG
//!   just before the update, so the update itself draws exactly these).

use clap::Parser;
use rand::{rngs::StdRng, SeedableRng};
use std::path::PathBuf;
use stirl_server::learn::replay::Sample;
use stirl_server::learn::sac::{Sac, SacConfig};
use stirl_server::nn::random;
use stirl_server::nn::weights::to_safetensors;
use tch::{Device, Kind, Tensor};

const OBS_DIM: i64 = 11;
const ACT_DIM: i64 = 3;

#[derive(Parser, Debug)]
#[command(about = "Traces stirl's SAC updates on one minibatch, for bench/sac_against_sb3.py")]
struct Args {
    /// Where to write the trace (safetensors).
    #[arg(long)]
    out: PathBuf,
    /// Updates to run on the minibatch.
    #[arg(long, default_value_t = 5)]
    updates: usize,
    /// Minibatch size.
    #[arg(long, default_value_t = 256)]
    batch: i64,
    /// Seed of libtorch (initial weights, the minibatch) and of the job RNG (the noise).
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// The networks and α, without the optimiser state (all zeros before the first update).
fn networks(sac: &Sac, prefix: &str) -> Vec<(String, Tensor)> {
    sac.named_state().into_iter().filter(|(n, _)| !n.starts_with("optim.")).map(|(n, t)| (format!("{prefix}.{n}"), t.detach().copy())).collect()
}

fn main() {
    let args = Args::parse();
    tch::manual_seed(args.seed as i64);
    let config =
        SacConfig { hidden: vec![256, 256], lr: 3e-4, gamma: 0.99, tau: 0.005, fixed_alpha: None, initial_alpha: 1.0, target_entropy: -(ACT_DIM as f64) };
    let mut sac = Sac::new(config, OBS_DIM, ACT_DIM, Device::Cpu);
    let n = args.batch;
    let opts = (Kind::Float, Device::Cpu);
    let batch = Sample {
        obs: Tensor::randn([n, OBS_DIM], opts),
        actions: Tensor::rand([n, ACT_DIM], opts) * 2.0 - 1.0,
        rewards: Tensor::randn([n], opts),
        next_obs: Tensor::randn([n, OBS_DIM], opts),
        terminated: Tensor::rand([n], opts).lt(0.1).to_kind(Kind::Float),
    };
    let mut trace = networks(&sac, "init");
    for (name, t) in
        [("obs", &batch.obs), ("actions", &batch.actions), ("rewards", &batch.rewards), ("next_obs", &batch.next_obs), ("terminated", &batch.terminated)]
    {
        trace.push((format!("batch.{name}"), t.shallow_clone()));
    }
    let mut rng = StdRng::seed_from_u64(args.seed);
    for k in 0..args.updates {
        let mut probe = rng.clone();
        for which in ["pi", "next"] {
            trace.push((format!("eps.{which}.{k}"), random::normal(&mut probe, &[n, ACT_DIM], Device::Cpu)));
        }
        let losses = sac.update(&batch, &batch.rewards, &mut rng);
        println!("update {k}: {losses:?}");
    }
    trace.extend(networks(&sac, "final"));
    let bytes = to_safetensors(&trace, None).unwrap_or_else(|e| panic!("encoding the trace: {e}"));
    std::fs::write(&args.out, bytes).unwrap_or_else(|e| panic!("writing {}: {e}", args.out.display()));
    println!("wrote {} tensors for {} updates to {}", trace.len(), args.updates, args.out.display());
}
