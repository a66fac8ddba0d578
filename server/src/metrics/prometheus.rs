//! Process-wide Prometheus metrics and the `/metrics` HTTP endpoint.

use prometheus::{Encoder, GaugeVec, IntCounterVec, IntGauge, Opts, Registry, TextEncoder};

#[derive(Clone)]
pub struct ServerMetrics {
    registry: Registry,
    pub workers_connected: IntGauge,
    pub jobs_running: IntGauge,
    pub updates_per_s: GaugeVec,
    pub env_steps: IntCounterVec,
    pub updates: IntCounterVec,
    pub batches_rejected: IntCounterVec,
}

impl ServerMetrics {
    pub fn new() -> Self {
        let registry = Registry::new();
        let workers_connected = IntGauge::new("stirl_workers_connected", "Workers with a live session").unwrap();
        let jobs_running = IntGauge::new("stirl_jobs_running", "Jobs in the running state").unwrap();
        let updates_per_s = GaugeVec::new(Opts::new("stirl_updates_per_second", "SAC gradient steps per second"), &["job"]).unwrap();
        let env_steps = IntCounterVec::new(Opts::new("stirl_env_steps_total", "Env steps accepted from workers"), &["job"]).unwrap();
        let updates = IntCounterVec::new(Opts::new("stirl_updates_total", "SAC gradient steps"), &["job"]).unwrap();
        let batches_rejected = IntCounterVec::new(Opts::new("stirl_batches_rejected_total", "Worker batches refused"), &["reason"]).unwrap();
        for m in [
            Box::new(workers_connected.clone()) as Box<dyn prometheus::core::Collector>,
            Box::new(jobs_running.clone()),
            Box::new(updates_per_s.clone()),
            Box::new(env_steps.clone()),
            Box::new(updates.clone()),
            Box::new(batches_rejected.clone()),
        ] {
            registry.register(m).expect("metric names are unique");
        }
        Self { registry, workers_connected, jobs_running, updates_per_s, env_steps, updates, batches_rejected }
    }

    pub fn render(&self) -> String {
        let mut buf = Vec::new();
        TextEncoder::new().encode(&self.registry.gather(), &mut buf).expect("text encoding cannot fail");
        String::from_utf8(buf).unwrap_or_default()
    }
}

impl Default for ServerMetrics {
    fn default() -> Self {
        Self::new()
    }
}

/// Serves `/metrics` on `listener` until `shutdown` resolves.
pub async fn serve(
    metrics: ServerMetrics,
    listener: tokio::net::TcpListener,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let app = axum::Router::new().route(
        "/metrics",
        axum::routing::get(move || {
            let m = metrics.clone();
            async move { ([("content-type", "text/plain; version=0.0.4")], m.render()) }
        }),
    );
    axum::serve(listener, app).with_graceful_shutdown(shutdown).await
}
