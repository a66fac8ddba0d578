//! Benchmark (a): SAC learner updates per second at Hopper-v5 shapes.
//!
//! Mirrors `bench/sb3_sac_updates.py`: obs 11, act 3, hidden 256-256, batch 256 (`--batch`),
//! lr 3e-4, γ 0.99, τ 0.005, automatic α from 1.0 toward entropy -3. The replay
//! ring (capacity 1e6) holds 10 000 random transitions; each timed update samples
//! its own minibatch from it, as SB3's `train` does, then runs [`Sac::update`].
//!
//! `--device cuda` runs the networks on a GPU (a CUDA build of libtorch; docs/operations.md,
//! "A GPU learner"): each sampled minibatch is copied to it, as the learner does.
//!
//! Prints one line: `stirl updates_per_s=… updates=… seconds=… threads=… batch=… device=…`.

use clap::Parser;
use rand::{rngs::StdRng, Rng, SeedableRng};
use std::time::Instant;
use stirl_server::learn::replay::{ReplayRing, Rows};
use stirl_server::learn::sac::{Sac, SacConfig};
use stirl_server::spec::parse_device;

const OBS_DIM: usize = 11;
const ACT_DIM: usize = 3;
const CAPACITY: usize = 1_000_000;
const TRANSITIONS: usize = 10_000;

#[derive(Parser, Debug)]
#[command(about = "Times stirl's SAC update at Hopper-v5 shapes (compare with bench/sb3_sac_updates.py)")]
struct Args {
    /// Timed updates.
    #[arg(long, default_value_t = 2000)]
    updates: usize,
    /// Untimed warm-up updates before the timed ones.
    #[arg(long, default_value_t = 50)]
    warmup: usize,
    /// libtorch intra-op threads; libtorch's default when left out.
    #[arg(long)]
    threads: Option<i32>,
    /// Minibatch size of each update.
    #[arg(long, default_value_t = 256)]
    batch: usize,
    /// Seed of the replay contents, the minibatch draws and libtorch.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Where the networks live: "cpu", "cuda" or "cuda:N".
    #[arg(long, default_value = "cpu")]
    device: String,
}

fn uniform(rng: &mut StdRng, n: usize, lo: f32, hi: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(lo..hi)).collect()
}

/// jemalloc, exported as the process's `malloc`, so libtorch uses it too
/// (bench/README.md: glibc's heap trimming made SAC updates up to 1.5x slower).
#[global_allocator]
static GLOBAL: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

fn main() {
    let args = Args::parse();
    let device = parse_device(&args.device).unwrap_or_else(|e| {
        eprintln!("sac_updates: --device: {e}");
        std::process::exit(2)
    });
    if let Some(n) = args.threads {
        tch::set_num_threads(n);
    }
    tch::manual_seed(args.seed as i64);
    let mut rng = StdRng::seed_from_u64(args.seed);

    let mut ring = ReplayRing::new(CAPACITY, OBS_DIM, ACT_DIM);
    let obs = uniform(&mut rng, TRANSITIONS * OBS_DIM, -1.0, 1.0);
    let next_obs = uniform(&mut rng, TRANSITIONS * OBS_DIM, -1.0, 1.0);
    let actions = uniform(&mut rng, TRANSITIONS * ACT_DIM, -1.0, 1.0);
    let rewards = uniform(&mut rng, TRANSITIONS, -1.0, 1.0);
    let terminated: Vec<f32> = (0..TRANSITIONS).map(|_| f32::from(u8::from(rng.random_bool(0.01)))).collect();
    ring.push(&Rows { obs: &obs, actions: &actions, rewards: &rewards, next_obs: &next_obs, terminated: &terminated });

    let config =
        SacConfig { hidden: vec![256, 256], lr: 3e-4, gamma: 0.99, tau: 0.005, fixed_alpha: None, initial_alpha: 1.0, target_entropy: -(ACT_DIM as f64) };
    let mut sac = Sac::new(config, OBS_DIM as i64, ACT_DIM as i64, device);

    // Each update reads its losses to the host, which waits for the GPU, so the clock
    // covers every kernel.
    let mut step = |rng: &mut StdRng| {
        let batch = ring.sample(args.batch, rng).to_device(device);
        let rewards = batch.rewards.shallow_clone();
        sac.update(&batch, &rewards, rng)
    };
    for _ in 0..args.warmup {
        step(&mut rng);
    }
    let start = Instant::now();
    let mut last = None;
    for _ in 0..args.updates {
        last = Some(step(&mut rng));
    }
    let seconds = start.elapsed().as_secs_f64();

    if let Some(l) = last {
        assert!(l.qf.is_finite() && l.actor.is_finite(), "non-finite losses: {l:?}");
    }
    println!(
        "stirl updates_per_s={:.1} updates={} seconds={:.3} threads={} batch={} device={}",
        args.updates as f64 / seconds,
        args.updates,
        seconds,
        tch::get_num_threads(),
        args.batch,
        args.device
    );
}
