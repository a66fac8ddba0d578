//! Live progress of a job (`stirl watch`, `stirl run`) and its closing summary.

use crate::{state_name, status_line, Client};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::time::{Duration, Instant};
use stirl_proto::v1::{Job, WatchJobRequest};

/// How often a plain (non-terminal) progress line is printed.
const PLAIN_EVERY: Duration = Duration::from_secs(5);

fn fmt_opt(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.1}")).unwrap_or_else(|| "-".into())
}

fn line(job: &Job) -> String {
    let p = job.progress.unwrap_or_default();
    format!(
        "{} | return {} | eval {} | {:.0} upd/s | {:.0} steps/s | {} workers",
        state_name(job),
        fmt_opt(p.episodic_return),
        fmt_opt(p.eval_return),
        p.updates_per_s,
        p.env_steps_per_s,
        p.workers
    )
}

/// Follows a job until it ends, drawing a progress bar (or plain lines when
/// stderr is not a terminal). Returns the job's final record.
pub async fn watch(client: &mut Client, id: &str) -> anyhow::Result<Job> {
    let mut stream = client.watch_job(WatchJobRequest { id: id.to_string() }).await.map_err(|s| anyhow::anyhow!(status_line(&s)))?.into_inner();
    let tty = std::io::stderr().is_terminal();
    let bar = if tty { ProgressBar::new(0) } else { ProgressBar::hidden() };
    bar.set_style(ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} steps  {msg}").expect("valid template"));
    bar.enable_steady_tick(Duration::from_millis(200));
    let mut last_plain = Instant::now() - PLAIN_EVERY;
    let mut last: Option<Job> = None;
    while let Some(event) = stream.message().await.map_err(|s| anyhow::anyhow!(status_line(&s)))? {
        let Some(job) = event.job else { continue };
        let p = job.progress.unwrap_or_default();
        bar.set_length(p.total_env_steps);
        bar.set_position(p.env_steps);
        bar.set_message(line(&job));
        if !tty && last_plain.elapsed() >= PLAIN_EVERY {
            eprintln!("[{}] {}/{} steps  {}", job.id, p.env_steps, p.total_env_steps, line(&job));
            last_plain = Instant::now();
        }
        last = Some(job);
    }
    bar.finish_and_clear();
    last.ok_or_else(|| anyhow::anyhow!("the server closed the watch of job {id} without a single event"))
}

/// The closing summary of a finished job.
pub fn summary(job: &Job, wall: Option<Duration>) -> String {
    let p = job.progress.unwrap_or_default();
    let mut out = format!("job {} ({}) {}", job.id, job.name, state_name(job));
    if let Some(w) = wall {
        out += &format!(" in {:.0} s", w.as_secs_f64());
    }
    if !job.reason.is_empty() {
        out += &format!(": {}", job.reason);
    }
    out += &format!("\n  env steps    {} / {}\n  updates      {}", p.env_steps, p.total_env_steps, p.updates);
    out += &format!("\n  eval return  {} (best {})", fmt_opt(p.eval_return), fmt_opt(job.best_eval_return));
    if let Some(r) = p.eval_success_rate {
        out += &format!("\n  success rate {:.0} %", 100.0 * r);
    }
    if let Some(r) = p.episodic_return {
        out += &format!("\n  train return {r:.1}");
    }
    out
}
