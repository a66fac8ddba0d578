//! Property-based fuzzing of the three parsers that take untrusted input, through
//! the crate's public API only:
//!
//! 1. job specs: `spec::parse_toml` + `spec::resolve` (TOML from the CLI, and
//!    `JobSpec` messages from gRPC clients);
//! 2. worker messages: `batch::decode` (`TransitionBatch`) and
//!    `batch::decode_episode` (`Trajectory`), also from raw protobuf bytes;
//! 3. dataset import: `Service::import_dataset` (`.npy` / `.npz` bytes), which
//!    wraps `dataset::import_states`.
//!
//! Each property runs `PROPTEST_CASES` cases (a small per-property default keeps
//! the whole file at a few seconds in a debug build). Long run, see README "Fuzzing":
//! `PROPTEST_CASES=300000 cargo test -p stirl-server --test fuzz_inputs -- --nocapture`.
//! Each property prints its seed; a failure prints the shrunk input, and
//! `PROPTEST_RNG_SEED=<seed> PROPTEST_CASES=<n>` replays the run.

use proptest::prelude::*;
use proptest::sample::select;
use proptest::strategy::BoxedStrategy;
use proptest::test_runner::{Config, RngSeed, TestCaseError, TestRunner};
use std::collections::BTreeSet;
use std::fmt::Debug;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::time::Instant;

/// Cases for one property: `PROPTEST_CASES`, else `default`.
fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// Runs one property and prints how many cases ran, how long it took and the
/// counters `stats` names (shown with `--nocapture`).
fn check<S: Strategy>(name: &str, default_cases: u32, strategy: S, stats: &[(&str, &AtomicU64)], test: impl Fn(S::Value) -> Result<(), TestCaseError>)
where
    S::Value: Debug,
{
    // A fixed seed, printed, so that any run can be replayed with PROPTEST_RNG_SEED.
    let seed = std::env::var("PROPTEST_RNG_SEED").ok().and_then(|v| v.parse().ok()).unwrap_or_else(rand::random::<u64>);
    let config = Config { cases: cases(default_cases), failure_persistence: None, max_shrink_iters: 4096, rng_seed: RngSeed::Fixed(seed), ..Config::default() };
    let n = config.cases;
    let mut runner = TestRunner::new(config);
    let start = Instant::now();
    let result = runner.run(&strategy, test);
    let counts: Vec<String> = stats.iter().map(|(k, v)| format!("{k} {}", v.load(Relaxed))).collect();
    eprintln!("fuzz {name}: {n} cases in {:.2?} ({}), PROPTEST_RNG_SEED={seed}", start.elapsed(), counts.join(", "));
    if let Err(e) = result {
        panic!("{name} (PROPTEST_RNG_SEED={seed} PROPTEST_CASES={n} replays it): {e}");
    }
}

fn bump(c: &AtomicU64) {
    c.fetch_add(1, Relaxed);
}

// One module per target, all in this one test binary.
#[path = "fuzz_inputs/batch.rs"]
mod batch;
#[path = "fuzz_inputs/dataset.rs"]
mod dataset;
#[path = "fuzz_inputs/spec.rs"]
mod spec;
