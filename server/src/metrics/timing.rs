//! Wall-clock timing of training phases, for the `time/*` metrics.

use std::time::Instant;

/// Runs `f`; returns its value and the wall-clock seconds it took.
pub fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let start = Instant::now();
    let value = f();
    (value, start.elapsed().as_secs_f64())
}
