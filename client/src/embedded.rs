//! Embedded mode (`stirl run`, `stirl demo`): a server in this process, N local
//! worker processes, the command's jobs run to completion, then everything shut down.

use crate::{connect, grpc, Client, Connection};
use anyhow::Context;
use std::collections::HashSet;
use std::future::Future;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};
use stirl_proto::v1::{CancelJobRequest, GetJobRequest, Job, ListJobsRequest};
use stirl_server::api::auth::Secret;
use stirl_server::api::job_api::is_final;
use stirl_server::learn::link::lock;
use stirl_server::server::{RunningServer, SecurityArgs, ServerArgs};
use tokio::process::{Child, Command};

/// How long workers get to start (importing MuJoCo takes a few seconds).
const WORKER_START_TIMEOUT: Duration = Duration::from_secs(90);

/// The local worker flags that `stirl run` and `stirl demo` share.
#[derive(Debug, Clone, clap::Args)]
pub struct LocalArgs {
    /// Local worker processes to start.
    #[arg(long, default_value_t = 2)]
    pub workers: usize,
    /// The worker executable.
    #[arg(long, env = "STIRL_WORKER_CMD", default_value = "stirl-worker")]
    pub worker_cmd: String,
}

/// A server in this process, its local workers, and a client connected to it.
pub struct Embedded {
    server: RunningServer,
    workers: LocalWorkers,
    pub client: Client,
    /// The jobs the data folder already held at start (an earlier run's); the
    /// others are this command's.
    earlier: HashSet<String>,
}

impl Embedded {
    /// Starts the server on `data_dir` and the workers, and waits until every
    /// worker holds a session. If the workers fail, what started is stopped again.
    pub async fn start(data_dir: &Path, local: &LocalArgs) -> anyhow::Result<Self> {
        anyhow::ensure!(local.workers >= 1, "--workers must be at least 1");
        let args = server_args(data_dir.to_path_buf());
        let security = args.security.clone();
        let server = stirl_server::server::start(&args).await?;
        let addr = server.grpc_addr.to_string();
        let metrics = server.metrics_addr.map(|a| a.to_string()).unwrap_or_default();
        eprintln!("embedded server on {addr} (metrics http://{metrics}/metrics); starting {} workers", local.workers);
        let worker_token = security.worker_token.context("embedded mode has a worker token")?;
        let mut workers = match LocalWorkers::spawn(&local.worker_cmd, local.workers, &addr, &worker_token, &data_dir.join("logs")) {
            Ok(w) => w,
            Err(e) => {
                server.shutdown().await;
                return Err(e);
            }
        };
        let ready = async {
            workers.wait_connected(&server).await?;
            let mut client = connect(&Connection::plain(addr, security.client_token)).await?;
            let earlier = grpc(client.list_jobs(ListJobsRequest {}).await)?.jobs.into_iter().map(|j| j.id).collect();
            anyhow::Ok((client, earlier))
        }
        .await;
        match ready {
            Ok((client, earlier)) => Ok(Self { server, workers, client, earlier }),
            Err(e) => {
                workers.stop().await;
                server.shutdown().await;
                Err(e)
            }
        }
    }

    /// Runs `work` to its end, or until SIGINT/SIGTERM: then cancels this
    /// command's unfinished jobs, waits until they have ended, and returns `None`.
    pub async fn interruptible<T>(&self, work: impl Future<Output = anyhow::Result<T>>) -> anyhow::Result<Option<T>> {
        tokio::select! {
            r = work => r.map(Some),
            _ = stirl_server::server::termination_signal() => {
                let ids = self.cancel_unfinished(|j| !self.earlier.contains(&j.id)).await?;
                eprintln!("interrupted: cancelled {}", if ids.is_empty() { "nothing (no job was running)".into() } else { ids.join(", ") });
                Ok(None)
            }
        }
    }

    /// Cancels the unfinished jobs that the data folder held at start: after a
    /// crash or a SIGKILL they resume with the server and would share the CPUs.
    pub async fn cancel_earlier(&self) -> anyhow::Result<Vec<String>> {
        self.cancel_unfinished(|j| self.earlier.contains(&j.id)).await
    }

    /// Cancels every unfinished job that `pick` selects and waits until they
    /// have all ended; returns their ids.
    async fn cancel_unfinished(&self, pick: impl Fn(&Job) -> bool) -> anyhow::Result<Vec<String>> {
        let mut client = self.client.clone();
        let unfinished = |jobs: Vec<Job>| jobs.into_iter().filter(|j| !is_final(j) && pick(j)).map(|j| j.id).collect::<Vec<_>>();
        let mut ids = Vec::new();
        for id in unfinished(grpc(client.list_jobs(ListJobsRequest {}).await)?.jobs) {
            match grpc(client.cancel_job(CancelJobRequest { id: id.clone() }).await) {
                Ok(_) => ids.push(id),
                // It ended by itself since the listing.
                Err(_) if is_final(&grpc(client.get_job(GetJobRequest { id: id.clone() }).await)?) => {}
                Err(e) => return Err(e),
            }
        }
        while !unfinished(grpc(client.list_jobs(ListJobsRequest {}).await)?.jobs).is_empty() {
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
        Ok(ids)
    }

    /// Stops the workers, then the server (which checkpoints any job still running).
    pub async fn stop(self) {
        self.workers.stop().await;
        self.server.shutdown().await;
    }
}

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
        max_job_memory: 4 << 30,
        shutdown_deadline_s: 10,
        ready_file: None,
        security: SecurityArgs { client_token: Some(Secret::generate()), worker_token: Some(Secret::generate()), ..SecurityArgs::default() },
    }
}
