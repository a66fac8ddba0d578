//! The `stirl` client: a small library over the `stirl.v1` job API, used by the CLI.
#![forbid(unsafe_code)]

pub mod compare;
pub mod embedded;
pub mod formats;
pub mod maze;
pub mod plot;
pub mod plot_maze;
pub mod progress;
pub mod reward_net;
pub mod reward_report;
pub mod rollouts;
pub mod stats;
pub mod study;
pub mod sweep;
pub mod transfer;

use std::path::PathBuf;
use stirl_proto::v1::job_service_client::JobServiceClient;
use stirl_proto::v1::{ArtifactChunk, DownloadArtifactRequest, DownloadDatasetRequest, Job, JobSpec};
use stirl_server::api::auth::Secret;
use tonic::metadata::{Ascii, MetadataValue};
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Certificate, Channel, ClientTlsConfig};

pub type Client = JobServiceClient<InterceptedService<Channel, Bearer>>;

/// Where the server is and how to authenticate to it: flags of `stirl` itself, given
/// before the subcommand (`stirl --server HOST:PORT list`), so that `stirl server
/// --help` lists only the server's own flags.
#[derive(Debug, Clone, clap::Args)]
pub struct Connection {
    /// Server address (`host:port` or a URL).
    #[arg(long, env = "STIRL_SERVER", default_value = "127.0.0.1:50051")]
    pub server: String,
    /// The server's client token (prefer the environment variable: flags show up in `ps`).
    #[arg(long, env = "STIRL_CLIENT_TOKEN", hide_env_values = true)]
    pub token: Option<Secret>,
    /// PEM CA certificate to verify the server's TLS certificate; switches to TLS.
    #[arg(long, env = "STIRL_TLS_CA")]
    pub tls_ca: Option<PathBuf>,
    /// Name to verify in the server's certificate, when it differs from the address's host.
    #[arg(long, env = "STIRL_TLS_SERVER_NAME")]
    pub tls_server_name: Option<String>,
}

impl Connection {
    pub fn plain(server: String, token: Option<Secret>) -> Self {
        Self { server, token, tls_ca: None, tls_server_name: None }
    }
}

/// Adds `authorization: Bearer <token>` to every call.
#[derive(Clone)]
pub struct Bearer(Option<MetadataValue<Ascii>>);

impl tonic::service::Interceptor for Bearer {
    fn call(&mut self, mut request: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        if let Some(value) = &self.0 {
            request.metadata_mut().insert("authorization", value.clone());
        }
        Ok(request)
    }
}

/// Connects to the server described by `conn`.
pub async fn connect(conn: &Connection) -> anyhow::Result<Client> {
    let addr = &conn.server;
    let scheme = if conn.tls_ca.is_some() { "https" } else { "http" };
    let url = if addr.contains("://") { addr.to_string() } else { format!("{scheme}://{addr}") };
    let mut endpoint = Channel::from_shared(url.clone()).map_err(|e| anyhow::anyhow!("bad server address `{addr}`: {e}"))?;
    if let Some(ca) = &conn.tls_ca {
        let pem = std::fs::read(ca).map_err(|e| anyhow::anyhow!("--tls-ca {}: {e}", ca.display()))?;
        let mut tls = ClientTlsConfig::new().ca_certificate(Certificate::from_pem(pem));
        if let Some(name) = &conn.tls_server_name {
            tls = tls.domain_name(name.clone());
        }
        endpoint = endpoint.tls_config(tls).map_err(|e| anyhow::anyhow!("TLS setup for {url}: {e}"))?;
    }
    let channel =
        endpoint.connect().await.map_err(|e| anyhow::anyhow!("cannot reach the stirl server at {url}: {} (start one with `stirl server`)", error_chain(&e)))?;
    let bearer = match &conn.token {
        Some(t) => Some(format!("Bearer {}", t.expose()).parse().map_err(|_| anyhow::anyhow!("the client token is not valid header text"))?),
        None => None,
    };
    Ok(JobServiceClient::with_interceptor(channel, Bearer(bearer)).max_decoding_message_size(16 << 20))
}

/// An error with its causes, as one line (TLS failures hide the reason in the source chain).
fn error_chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        let cause = s.to_string();
        if !text.contains(&cause) {
            text.push_str(": ");
            text.push_str(&cause);
        }
        source = s.source();
    }
    text
}

/// Reads and parses a TOML job spec; unknown keys are refused by name.
pub fn read_spec(path: &std::path::Path) -> anyhow::Result<JobSpec> {
    let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))?;
    stirl_server::spec::parse_toml(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// Writes `value` as pretty JSON, atomically.
pub fn write_json(path: &std::path::Path, value: &impl serde::Serialize) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    stirl_server::store::atomic::write_atomic(path, text.as_bytes()).map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))
}

/// A server error as one readable line.
pub fn status_line(s: &tonic::Status) -> String {
    let msg = s.message().trim();
    if msg.is_empty() {
        format!("server error: {:?}", s.code())
    } else {
        msg.to_string()
    }
}

pub fn state_name(job: &Job) -> &'static str {
    stirl_server::api::job_api::state_name(job.state)
}

/// Maps a gRPC error to one readable line.
pub fn grpc<T>(r: Result<tonic::Response<T>, tonic::Status>) -> anyhow::Result<T> {
    r.map(|r| r.into_inner()).map_err(|s| anyhow::anyhow!(status_line(&s)))
}

/// Gathers a chunked download (`DownloadArtifact`, `DownloadDataset`) into memory.
async fn gather(mut stream: tonic::Streaming<ArtifactChunk>) -> anyhow::Result<Vec<u8>> {
    let mut bytes = Vec::new();
    while let Some(chunk) = stream.message().await.map_err(|s| anyhow::anyhow!(status_line(&s)))? {
        bytes.extend_from_slice(&chunk.data);
    }
    Ok(bytes)
}

/// The bytes of one artifact of a job (e.g. `metrics.jsonl`, `checkpoints/best.txt`).
pub async fn download_artifact(client: &mut Client, job: &str, name: &str) -> anyhow::Result<Vec<u8>> {
    let stream = grpc(client.download_artifact(DownloadArtifactRequest { job_id: job.to_string(), name: name.to_string() }).await)?;
    gather(stream).await
}

/// The `.npz` bytes of a dataset.
pub async fn download_dataset(client: &mut Client, id: &str) -> anyhow::Result<Vec<u8>> {
    gather(grpc(client.download_dataset(DownloadDatasetRequest { id: id.to_string() }).await)?).await
}
