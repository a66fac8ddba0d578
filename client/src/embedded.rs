//! Embedded mode (`stirl run`): a server in this process, N local worker
//! processes, one job run to completion, then everything shut down.

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};
use stirl_server::jobs::runtime::lock;
use stirl_server::api::auth::Secret;
use stirl_server::server::{RunningServer, SecurityArgs, ServerArgs};
use tokio::process::{Child, Command};

/// How long workers get to start (importing MuJoCo takes a few seconds).
const WORKER_START_TIMEOUT: Duration = Duration::from_secs(90);

pub struct LocalWorkers {
    children: Vec<Child>,
    logs: Vec<PathBuf>,
}

impl LocalWorkers {
    /// Starts `n` copies of `worker_cmd --server ADDR`, logging to `log_dir/worker-<i>.log`.
    /// The worker token goes through the environment, not argv, so `ps` does not show it.
    pub fn spawn(worker_cmd: &str, n: usize, server: &str, token: &Secret, log_dir: &Path) -> anyhow::Result<Self> {
        std::fs::create_dir_all(log_dir)?;
        let mut children = Vec::new();
        let mut logs = Vec::new();
        for i in 0..n {
            let log = log_dir.join(format!("worker-{i}.log"));
            let file = std::fs::File::create(&log)?;
            let child = Command::new(worker_cmd)
                .args(["--server", server, "--worker-id", &format!("embedded-{i}")])
                .env("STIRL_WORKER_TOKEN", token.expose())
                .stdin(Stdio::null())
                .stdout(file.try_clone()?)
                .stderr(file)
                .kill_on_drop(true)
                .spawn()
                .map_err(|e| anyhow::anyhow!("cannot start the worker command `{worker_cmd}`: {e} (is the venv on PATH? see README)"))?;
            children.push(child);
            logs.push(log);
        }
        Ok(Self { children, logs })
    }

    /// Waits until `n` workers hold a session, failing early if one exits.
    pub async fn wait_connected(&mut self, server: &RunningServer) -> anyhow::Result<()> {
        let started = Instant::now();
        loop {
            if lock(&server.service.pool).connected() >= self.children.len() {
                return Ok(());
            }
            for (child, log) in self.children.iter_mut().zip(&self.logs) {
                if let Some(status) = child.try_wait()? {
                    let tail = std::fs::read_to_string(log).unwrap_or_default();
                    let tail: Vec<&str> = tail.lines().rev().take(15).collect();
                    let tail: Vec<&str> = tail.into_iter().rev().collect();
                    anyhow::bail!("worker exited with {status} before connecting; its log ({}):\n{}", log.display(), tail.join("\n"));
                }
            }
            if started.elapsed() > WORKER_START_TIMEOUT {
                anyhow::bail!("workers did not connect within {} s; see {}", WORKER_START_TIMEOUT.as_secs(), self.logs[0].display());
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    /// SIGTERM (through `kill`) and a short grace period, then SIGKILL.
    pub async fn stop(mut self) {
        for child in &mut self.children {
            if let Some(pid) = child.id() {
                let _ = std::process::Command::new("kill").args(["-TERM", &pid.to_string()]).status();
            }
        }
        for child in &mut self.children {
            if tokio::time::timeout(Duration::from_secs(5), child.wait()).await.is_err() {
                let _ = child.kill().await;
            }
        }
    }
}

/// Server settings for embedded mode: loopback, ephemeral ports, and fresh random
/// tokens, so other local users cannot use the embedded server while it runs.
pub fn server_args(data_dir: PathBuf) -> ServerArgs {
    ServerArgs {
        listen: "127.0.0.1:0".parse().expect("valid address"),
        metrics_listen: "127.0.0.1:0".into(),
        data_dir,
        heartbeat_ms: 1000,
        lease_ms: 5000,
        shutdown_deadline_s: 10,
        ready_file: None,
        security: SecurityArgs { client_token: Some(Secret::generate()), worker_token: Some(Secret::generate()), ..SecurityArgs::default() },
    }
}
