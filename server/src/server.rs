//! Assembles and runs the server: gRPC (jobs, workers, health, reflection),
//! the dispatcher and the Prometheus endpoint, with graceful shutdown.

use crate::api::auth::{Guard, Role, Secret, Tokens};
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
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Identity, ServerTlsConfig};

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
    /// The most one job's learner may allocate (replay ring, networks, batches):
    /// bytes, or a number with KiB, MiB or GiB. A bigger job is refused at submit,
    /// naming the spec field that costs the most.
    #[arg(long, env = "STIRL_MAX_JOB_MEMORY", default_value = "4GiB", value_parser = crate::spec::memory::parse_size)]
    pub max_job_memory: u64,
    /// On SIGINT/SIGTERM, wait this long for learners to checkpoint (seconds).
    #[arg(long, env = "STIRL_SHUTDOWN_DEADLINE_S", default_value_t = 10)]
    pub shutdown_deadline_s: u64,
    /// Write `{"grpc": ADDR, "metrics": ADDR}` here once listening (for scripts and tests).
    #[arg(long, env = "STIRL_READY_FILE")]
    pub ready_file: Option<PathBuf>,
    #[command(flatten)]
    pub security: SecurityArgs,
}

/// Tokens and TLS. Prefer the environment or files to flags: flags show up in `ps`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct SecurityArgs {
    /// Token the `stirl` CLI and other job clients must send (Bearer).
    #[arg(long, env = "STIRL_CLIENT_TOKEN", hide_env_values = true, conflicts_with = "client_token_file")]
    pub client_token: Option<Secret>,
    /// File holding the client token (e.g. a mounted Kubernetes secret).
    #[arg(long, env = "STIRL_CLIENT_TOKEN_FILE")]
    pub client_token_file: Option<PathBuf>,
    /// Token workers must send (Bearer); it cannot submit or cancel jobs.
    #[arg(long, env = "STIRL_WORKER_TOKEN", hide_env_values = true, conflicts_with = "worker_token_file")]
    pub worker_token: Option<Secret>,
    /// File holding the worker token.
    #[arg(long, env = "STIRL_WORKER_TOKEN_FILE")]
    pub worker_token_file: Option<PathBuf>,
    /// Serve without tokens on a non-loopback address (anyone who can reach the port may
    /// submit jobs and feed transitions).
    #[arg(long, env = "STIRL_ALLOW_UNAUTHENTICATED")]
    pub allow_unauthenticated: bool,
    /// PEM certificate chain: serve gRPC over TLS (with --tls-key).
    #[arg(long, env = "STIRL_TLS_CERT", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// PEM private key of --tls-cert.
    #[arg(long, env = "STIRL_TLS_KEY", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
}

impl SecurityArgs {
    /// The tokens in force: both, or neither (then only on loopback unless allowed).
    pub fn tokens(&self, listen: &SocketAddr) -> Result<Tokens, StartError> {
        let client = token("client", &self.client_token, &self.client_token_file)?;
        let worker = token("worker", &self.worker_token, &self.worker_token_file)?;
        match (client, worker) {
            (Some(c), Some(w)) if c == w => Err(StartError::Auth("the client and worker tokens must differ, or a worker could submit jobs".into())),
            (Some(c), Some(w)) => Ok(Tokens { client: Some(c), worker: Some(w) }),
            (None, None) if listen.ip().is_loopback() || self.allow_unauthenticated => Ok(Tokens::default()),
            (None, None) => Err(StartError::Auth(format!(
                "--listen {listen} is reachable from other machines: set STIRL_CLIENT_TOKEN and STIRL_WORKER_TOKEN (or pass --allow-unauthenticated)"
            ))),
            _ => Err(StartError::Auth("set both STIRL_CLIENT_TOKEN and STIRL_WORKER_TOKEN (or their --*-token-file flags), or neither".into())),
        }
    }

    fn tls(&self) -> Result<Option<ServerTlsConfig>, StartError> {
        let (Some(cert), Some(key)) = (&self.tls_cert, &self.tls_key) else { return Ok(None) };
        let read = |p: &PathBuf| std::fs::read(p).map_err(|e| StartError::Tls(format!("cannot read {}: {e}", p.display())));
        Ok(Some(ServerTlsConfig::new().identity(Identity::from_pem(read(cert)?, read(key)?))))
    }
}

/// A token from its flag/variable or its file (trailing newline ignored).
fn token(role: &str, direct: &Option<Secret>, file: &Option<PathBuf>) -> Result<Option<Secret>, StartError> {
    if let Some(path) = file {
        let text = std::fs::read_to_string(path).map_err(|e| StartError::Auth(format!("--{role}-token-file {}: {e}", path.display())))?;
        return Secret::new(text.trim_end()).map(Some).map_err(|e| StartError::Auth(format!("--{role}-token-file {}: the token {e}", path.display())));
    }
    Ok(direct.clone())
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
    #[error("authentication: {0}")]
    Auth(String),
    #[error("TLS: {0}")]
    Tls(String),
}

async fn bind(addr: SocketAddr) -> Result<TcpListener, StartError> {
    TcpListener::bind(addr).await.map_err(|source| StartError::Bind { addr: addr.to_string(), source })
}

/// Binds every listener and starts serving in the background.
pub async fn start(args: &ServerArgs) -> Result<RunningServer, StartError> {
    let tokens = Arc::new(args.security.tokens(&args.listen)?);
    let tls = args.security.tls()?;
    let service = Service::open(ServiceConfig {
        data_dir: args.data_dir.clone(),
        heartbeat: Duration::from_millis(args.heartbeat_ms),
        lease: Duration::from_millis(args.lease_ms),
        max_message_bytes: MAX_BATCH_BYTES,
        max_job_memory: args.max_job_memory,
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
    // Both reflection versions: grpcurl and grpcui ask for v1, while Python's
    // grpcio-reflection client, older grpcurl and Postman still ask for v1alpha.
    let reflection_builder = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(stirl_proto::v1::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    let reflection = reflection_builder().build_v1()?;
    let reflection_v1alpha = reflection_builder().build_v1alpha()?;
    let guard = |role, name| Guard::new(tokens.clone(), role, name);
    let jobs =
        JobServiceServer::new(JobApi { service: service.clone() }).max_decoding_message_size(MAX_MESSAGE_BYTES).max_encoding_message_size(MAX_MESSAGE_BYTES);
    let workers = WorkerServiceServer::new(WorkerApi { service: service.clone() })
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    let mut builder = tonic::transport::Server::builder();
    if let Some(tls) = tls {
        builder = builder.tls_config(tls).map_err(|e| StartError::Tls(e.to_string()))?;
    }
    let mut rx = stop_rx.clone();
    let serve = tokio::spawn(
        builder
            .add_service(health_service)
            .add_service(InterceptedService::new(reflection, guard(Role::Any, "grpc.reflection")))
            .add_service(InterceptedService::new(reflection_v1alpha, guard(Role::Any, "grpc.reflection")))
            .add_service(InterceptedService::new(jobs, guard(Role::Client, "stirl.v1.JobService")))
            .add_service(InterceptedService::new(workers, guard(Role::Worker, "stirl.v1.WorkerService")))
            .serve_with_incoming_shutdown(TcpListenerStream::new(listener), async move {
                let _ = rx.changed().await;
            }),
    );

    if let Some(path) = &args.ready_file {
        let json = serde_json::json!({ "grpc": grpc_addr.to_string(), "metrics": metrics_addr.map(|a| a.to_string()) });
        crate::store::atomic::write_atomic(path, json.to_string().as_bytes()).map_err(StartError::ReadyFile)?;
    }
    if !tokens.enabled() {
        tracing::warn!("authentication is off: anyone who can reach {grpc_addr} may submit jobs (set STIRL_CLIENT_TOKEN and STIRL_WORKER_TOKEN)");
    }
    tracing::info!(grpc = %grpc_addr, metrics = ?metrics_addr, data_dir = %args.data_dir.display(), tls = args.security.tls_cert.is_some(), auth = tokens.enabled(), "stirl server listening");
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
