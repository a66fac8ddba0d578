//! The `stirl` client: a small library over the `stirl.v1` job API, used by the CLI.
#![forbid(unsafe_code)]

pub mod embedded;
pub mod progress;

use stirl_proto::v1::job_service_client::JobServiceClient;
use stirl_proto::v1::{Job, JobSpec};
use tonic::transport::Channel;

pub type Client = JobServiceClient<Channel>;

/// Connects to a server at `addr` (`host:port` or a full `http://` URL).
pub async fn connect(addr: &str) -> anyhow::Result<Client> {
    let url = if addr.contains("://") { addr.to_string() } else { format!("http://{addr}") };
    let channel = Channel::from_shared(url.clone())
        .map_err(|e| anyhow::anyhow!("bad server address `{addr}`: {e}"))?
        .connect()
        .await
        .map_err(|e| anyhow::anyhow!("cannot reach the stirl server at {url}: {e} (start one with `stirl server`)"))?;
    Ok(JobServiceClient::new(channel).max_decoding_message_size(16 << 20))
}

/// Reads and parses a TOML job spec; unknown keys are refused by name.
pub fn read_spec(path: &std::path::Path) -> anyhow::Result<JobSpec> {
    let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))?;
    stirl_server::jobs::spec::parse_toml(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// A server error as one readable line.
pub fn status_line(s: &tonic::Status) -> String {
    let msg = s.message().trim();
    if msg.is_empty() { format!("server error: {:?}", s.code()) } else { msg.to_string() }
}

pub fn state_name(job: &Job) -> &'static str {
    stirl_server::api::job_api::state_name(job.state)
}
