//! Assembles and runs the server: gRPC (jobs, workers, health, reflection),
//! the dispatcher and the Prometheus endpoint, with graceful shutdown.

use crate::api::job_api::JobApi;
use crate::api::worker_api::WorkerApi;
use crate::jobs::dispatcher;
use crate::jobs::service::{Service, ServiceConfig};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use stirl_proto::v1::job_service_server::JobServiceServer;
use stirl_proto::v1::worker_service_server::WorkerServiceServer;
use tokio::net::TcpListener;
use tokio::sync::watch;
use tokio_stream::wrappers::TcpListenerStream;

/// Largest gRPC message accepted or sent. Workers keep batches under 4 MiB; the
/// extra room is for policy updates of wide networks. Documented in the README.
pub const MAX_MESSAGE_BYTES: usize = 16 << 20;
/// Largest transition batch a worker should send (it splits above this).
pub const MAX_BATCH_BYTES: usize = 4 << 20;

/// Server settings; the CLI maps flags and `STIRL_*` variables onto this.
#[derive(Debug, Clone, clap::Args)]
pub struct ServerArgs {
    /// gRPC listen address (port 0 picks a free port).
    #[arg(long, env = "STIRL_LISTEN", default_value = "127.0.0.1:50051")]
    pub listen: SocketAddr,
    /// Prometheus `/metrics` listen address; "off" disables it.
    #[arg(long, env = "STIRL_METRICS_LISTEN", default_value = "127.0.0.1:9464")]
    pub metrics_listen: String,
    /// Folder of the registry, run folders and datasets.
    #[arg(long, env = "STIRL_DATA_DIR", default_value = "./stirl-data")]
    pub data_dir: PathBuf,
    /// Workers must heartbeat this often (milliseconds).
    #[arg(long, env = "STIRL_HEARTBEAT_MS", default_value_t = 1000)]
    pub heartbeat_ms: u64,
    /// A worker silent for this long loses its lease and its tasks (milliseconds).
    #[arg(long, env = "STIRL_LEASE_MS", default_value_t = 5000)]
    pub lease_ms: u64,
    /// On SIGINT/SIGTERM, wait this long for learners to checkpoint (seconds).
    #[arg(long, env = "STIRL_SHUTDOWN_DEADLINE_S", default_value_t = 10)]
    pub shutdown_deadline_s: u64,
    /// Write `{"grpc": ADDR, "metrics": ADDR}` here once listening (for scripts and tests).
    #[arg(long, env = "STIRL_READY_FILE")]
    pub ready_file: Option<PathBuf>,
}

pub struct RunningServer {
    pub grpc_addr: SocketAddr,
    pub metrics_addr: Option<SocketAddr>,
    pub service: Arc<Service>,
    stop: watch::Sender<bool>,
    serve: tokio::task::JoinHandle<Result<(), tonic::transport::Error>>,
    deadline: Duration,
}

#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error("cannot listen on {addr}: {source}")]
    Bind { addr: String, source: std::io::Error },
    #[error("--metrics-listen: `{0}` is neither an address nor \"off\"")]
    MetricsAddr(String),
    #[error(transparent)]
    Service(#[from] crate::jobs::service::ServiceError),
    #[error("reflection: {0}")]
    Reflection(#[from] tonic_reflection::server::Error),
    #[error("ready file: {0}")]
    ReadyFile(std::io::Error),
}

async fn bind(addr: SocketAddr) -> Result<TcpListener, StartError> {
    TcpListener::bind(addr).await.map_err(|source| StartError::Bind { addr: addr.to_string(), source })
}

/// Binds every listener and starts serving in the background.
pub async fn start(args: &ServerArgs) -> Result<RunningServer, StartError> {
    let service = Service::open(ServiceConfig {
        data_dir: args.data_dir.clone(),
        heartbeat: Duration::from_millis(args.heartbeat_ms),
        lease: Duration::from_millis(args.lease_ms),
        max_message_bytes: MAX_BATCH_BYTES,
    })?;
    let (stop, stop_rx) = watch::channel(false);
    let listener = bind(args.listen).await?;
    let grpc_addr = listener.local_addr().map_err(|source| StartError::Bind { addr: args.listen.to_string(), source })?;

    let metrics_addr = match args.metrics_listen.as_str() {
        "off" => None,
        s => {
            let addr: SocketAddr = s.parse().map_err(|_| StartError::MetricsAddr(s.to_string()))?;
            let l = bind(addr).await?;
            let bound = l.local_addr().ok();
            let mut rx = stop_rx.clone();
            tokio::spawn(crate::metrics::prometheus::serve(service.metrics.clone(), l, async move {
                let _ = rx.changed().await;
            }));
            bound
        }
    };

    tokio::spawn(dispatcher::run(service.clone(), stop_rx.clone()));

    let (health, health_service) = tonic_health::server::health_reporter();
    health.set_serving::<JobServiceServer<JobApi>>().await;
    health.set_serving::<WorkerServiceServer<WorkerApi>>().await;
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(stirl_proto::v1::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()?;
    let jobs = JobServiceServer::new(JobApi { service: service.clone() }).max_decoding_message_size(MAX_MESSAGE_BYTES).max_encoding_message_size(MAX_MESSAGE_BYTES);
    let workers =
        WorkerServiceServer::new(WorkerApi { service: service.clone() }).max_decoding_message_size(MAX_MESSAGE_BYTES).max_encoding_message_size(MAX_MESSAGE_BYTES);
    let mut rx = stop_rx.clone();
    let serve = tokio::spawn(
        tonic::transport::Server::builder()
            .add_service(health_service)
            .add_service(reflection)
            .add_service(jobs)
            .add_service(workers)
            .serve_with_incoming_shutdown(TcpListenerStream::new(listener), async move {
                let _ = rx.changed().await;
            }),
    );

    if let Some(path) = &args.ready_file {
        let json = serde_json::json!({ "grpc": grpc_addr.to_string(), "metrics": metrics_addr.map(|a| a.to_string()) });
        crate::store::atomic::write_atomic(path, json.to_string().as_bytes()).map_err(StartError::ReadyFile)?;
    }
    tracing::info!(grpc = %grpc_addr, metrics = ?metrics_addr, data_dir = %args.data_dir.display(), "stirl server listening");
    Ok(RunningServer { grpc_addr, metrics_addr, service, stop, serve, deadline: Duration::from_secs(args.shutdown_deadline_s) })
}

impl RunningServer {
    /// Stops accepting RPCs, lets learners checkpoint (up to the deadline) and returns.
    pub async fn shutdown(self) {
        tracing::info!("shutting down: checkpointing running jobs (deadline {} s)", self.deadline.as_secs());
        let service = self.service.clone();
        let deadline = self.deadline;
        let _ = tokio::task::spawn_blocking(move || service.shutdown(deadline)).await;
        let _ = self.stop.send(true);
        let _ = tokio::time::timeout(Duration::from_secs(2), self.serve).await;
        tracing::info!("server stopped");
    }
}

/// Resolves on SIGINT or SIGTERM.
pub async fn termination_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).expect("can install a SIGTERM handler");
        tokio::select! {
            _ = ctrl_c => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    let _ = ctrl_c.await;
}

