//! Metrics: per-run `metrics.jsonl` and TensorBoard event files, and the
//! process-wide Prometheus registry served on `/metrics`.

pub mod jsonl;
pub mod prometheus;
pub mod rate;
pub mod run_log;
pub mod tensorboard;
pub mod timing;
