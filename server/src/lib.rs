//! The stirl server: job registry, worker sessions and the per-job SAC learner.
#![forbid(unsafe_code)]

pub mod api;
pub mod irl;
pub mod jobs;
pub mod learn;
pub mod metrics;
pub mod nn;
pub mod server;
pub mod spec;
pub mod store;

/// Logs to stderr, filtered by `RUST_LOG` (else `default`, e.g. "info").
pub fn init_tracing(default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_ansi(ansi).with_writer(std::io::stderr).try_init();
}
