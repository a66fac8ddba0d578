//! `stirl transfer`: a learned reward trained on in several envs, beside the two
//! references of docs/algorithms.md §9 (SAC on the true reward, a random policy), and
//! the report that compares them.

use crate::{download_artifact, state_name, status_line, Client};
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::HashMap;
use std::io::IsTerminal;
use std::time::Duration;
use stirl_proto::v1::{CollectSpec, GetDatasetRequest, GetJobRequest, Job, JobSpec, RewardSpec, SubmitJobRequest};
use stirl_server::api::job_api::is_final;
use stirl_server::irl::frozen::env_family;
use stirl_server::store::checkpoint::Manifest;

/// The default base spec: the PointMaze transfer example.
pub const DEFAULT_BASE: &str = include_str!("../../examples/transfer/point_maze_iv.toml");

/// The jobs submitted for one target env: the transfer job and the two references.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvJobs {
    pub env: String,
    pub transfer: JobSpec,
    /// `None` when the caller leaves the true-reward reference out (`stirl demo`).
    pub true_reward: Option<JobSpec>,
    pub random: JobSpec,
}

impl EnvJobs {
    /// The same plan without SAC on the true reward.
    pub fn without_true_reward(self) -> Self {
        Self { true_reward: None, ..self }
    }

    fn specs(&self) -> impl Iterator<Item = &JobSpec> {
        std::iter::once(&self.transfer).chain(&self.true_reward).chain([&self.random])
    }
}

/// The ids of one env's jobs, as [`EnvJobs`] names them.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvIds {
    pub transfer: String,
    pub true_reward: Option<String>,
    pub random: String,
}

impl EnvIds {
    fn all(&self) -> impl Iterator<Item = &String> {
        std::iter::once(&self.transfer).chain(&self.true_reward).chain([&self.random])
    }
}

/// An env id without its namespace: `stirl/PointMazeIV-v0` → `PointMazeIV-v0`.
pub fn short_name(env: &str) -> &str {
    env.rsplit('/').next().unwrap_or(env)
}

/// Derives the transfer job, the true-reward reference and the random reference
/// for `env` from an `rl` base spec.
pub fn plan(base: &JobSpec, reward: &str, env: &str) -> anyhow::Result<EnvJobs> {
    anyhow::ensure!(base.kind == "rl", "the base spec must be an rl job, not `{}`", base.kind);
    let short = short_name(env);
    let true_reward = JobSpec { env: env.to_string(), reward: None, name: Some(format!("true-reward-{short}")), ..base.clone() };
    let transfer = JobSpec {
        name: Some(format!("transfer-{short}")),
        reward: Some(RewardSpec { checkpoint: Some(reward.to_string()), ..Default::default() }),
        ..true_reward.clone()
    };
    let episodes = base.eval.as_ref().and_then(|e| e.episodes).unwrap_or(10);
    let random = JobSpec {
        kind: "collect".into(),
        name: Some(format!("random-{short}")),
        env: env.to_string(),
        seed: base.seed,
        collect: Some(CollectSpec { random: Some(true), episodes: Some(episodes), ..Default::default() }),
        ..Default::default()
    };
    Ok(EnvJobs { env: env.to_string(), transfer, true_reward: Some(true_reward), random })
}

/// One row of the report: (return, success rate) of the transfer job and each reference.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Row {
    pub env: String,
    pub transfer: Outcome,
    /// `None` when the true-reward reference was not run.
    pub true_reward: Option<Outcome>,
    pub random: Outcome,
}

#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Outcome {
    pub job: String,
    pub state: String,
    pub mean_return: Option<f64>,
    pub success_rate: Option<f64>,
}

/// Submits every job; returns the ids per env, in `plans` order.
pub async fn submit(client: &mut Client, plans: &[EnvJobs]) -> anyhow::Result<Vec<EnvIds>> {
    let mut ids = Vec::new();
    for p in plans {
        let mut submitted = Vec::new();
        for spec in p.specs() {
            let job = client
                .submit_job(SubmitJobRequest { spec: Some(spec.clone()) })
                .await
                .map_err(|s| anyhow::anyhow!("{} ({}): {}", p.env, spec.name.as_deref().unwrap_or_default(), status_line(&s)))?
                .into_inner()
                .job
                .ok_or_else(|| anyhow::anyhow!("server returned no job"))?;
            submitted.push(job.id);
        }
        let mut submitted = submitted.into_iter();
        let mut next = || submitted.next().expect("one id per spec");
        let transfer = next();
        let true_reward = p.true_reward.as_ref().map(|_| next());
        ids.push(EnvIds { transfer, true_reward, random: next() });
    }
    Ok(ids)
}

/// Polls until every job has ended, with one progress bar over all their env
/// steps; without a terminal, a plain line starting with `label` every 10 s.
pub async fn wait_all(client: &mut Client, ids: &[String], label: &str) -> anyhow::Result<HashMap<String, Job>> {
    let tty = std::io::stderr().is_terminal();
    let bar = if tty { ProgressBar::new(0) } else { ProgressBar::hidden() };
    bar.set_style(ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} steps  {msg}").expect("valid template"));
    let mut polls = 0u64;
    loop {
        let mut jobs = HashMap::new();
        for id in ids {
            let job = client.get_job(GetJobRequest { id: id.clone() }).await.map_err(|s| anyhow::anyhow!(status_line(&s)))?.into_inner();
            jobs.insert(id.clone(), job);
        }
        let (done, steps, total) = jobs.values().fold((0, 0, 0), |(d, s, t), j| {
            // A collect job counts no env steps against its (unused) budget of 1e6.
            let p = if j.spec.as_ref().is_some_and(|s| s.kind == "collect") { Default::default() } else { j.progress.unwrap_or_default() };
            (d + is_final(j) as usize, s + p.env_steps, t + p.total_env_steps)
        });
        bar.set_length(total);
        bar.set_position(steps);
        bar.set_message(format!("{done}/{} jobs finished", ids.len()));
        // Without a terminal, a plain line every 10 s.
        if !tty && polls.is_multiple_of(5) {
            eprintln!("{label}: {done}/{} jobs finished, {steps}/{total} env steps", ids.len());
        }
        if done == ids.len() {
            bar.finish_and_clear();
            return Ok(jobs);
        }
        polls += 1;
        tokio::time::sleep(Duration::from_secs(2)).await;
    }
}

/// Refuses, before anything is submitted, a reward learned in another env family
/// than a target's (the server refuses it too, but only job by job, after the
/// earlier targets' jobs have started).
pub async fn check_reward_family(client: &mut Client, reward: &str, plans: &[EnvJobs]) -> anyhow::Result<()> {
    let (job, folder) = match reward.split_once('/') {
        Some((job, folder)) => (job, folder.to_string()),
        None => (reward, String::from_utf8_lossy(&download_artifact(client, reward, "checkpoints/best.txt").await?).trim().to_string()),
    };
    let manifest: Manifest = serde_json::from_slice(&download_artifact(client, job, &format!("checkpoints/{folder}/manifest.json")).await?)
        .with_context(|| format!("`{reward}`: unreadable manifest.json"))?;
    anyhow::ensure!(manifest.reward.is_some(), "`{reward}`: checkpoint {folder} holds no learned reward (only irl jobs write one)");
    for p in plans {
        let (from, to) = (env_family(&manifest.env), env_family(&p.env));
        anyhow::ensure!(
            from == to,
            "the reward `{reward}` was learned on {} ({from} family) and does not apply to {} ({to} family); nothing was submitted",
            manifest.env,
            p.env
        );
    }
    Ok(())
}

/// Submits every plan's jobs, names them on stderr, follows them to their end
/// and reports on them.
pub async fn run(client: &mut Client, plans: &[EnvJobs]) -> anyhow::Result<Report> {
    let ids = submit(client, plans).await?;
    for (p, id) in plans.iter().zip(&ids) {
        let reference = id.true_reward.as_deref().map(|s| format!("true-reward SAC {s}")).unwrap_or_else(|| "no true-reward SAC".into());
        eprintln!("{}: transfer {}, {reference}, random {}", p.env, id.transfer, id.random);
    }
    let all: Vec<String> = ids.iter().flat_map(EnvIds::all).cloned().collect();
    let jobs = wait_all(client, &all, "transfer").await?;
    let rows = report(client, plans, &ids, &jobs).await?;
    Ok(Report { rows, all_succeeded: jobs.values().all(|j| state_name(j) == "succeeded") })
}

/// What [`run`] found.
pub struct Report {
    /// In `plans` order.
    pub rows: Vec<Row>,
    pub all_succeeded: bool,
}

fn learner_outcome(job: &Job) -> Outcome {
    let p = job.progress.unwrap_or_default();
    Outcome { job: job.id.clone(), state: state_name(job).into(), mean_return: p.eval_return, success_rate: p.eval_success_rate }
}

/// The random reference: the mean return and success rate of its dataset.
async fn random_outcome(client: &mut Client, job: &Job) -> anyhow::Result<Outcome> {
    let mut out = Outcome { job: job.id.clone(), state: state_name(job).into(), ..Default::default() };
    if let Some(dataset) = job.reason.strip_prefix("wrote dataset ") {
        let d = client.get_dataset(GetDatasetRequest { id: dataset.to_string() }).await.map_err(|s| anyhow::anyhow!(status_line(&s)))?.into_inner();
        out.mean_return = d.mean_return;
        out.success_rate = d.success_rate;
    }
    Ok(out)
}

/// The report rows, in `plans` order.
pub async fn report(client: &mut Client, plans: &[EnvJobs], ids: &[EnvIds], jobs: &HashMap<String, Job>) -> anyhow::Result<Vec<Row>> {
    let mut rows = Vec::new();
    for (p, id) in plans.iter().zip(ids) {
        rows.push(Row {
            env: p.env.clone(),
            transfer: learner_outcome(&jobs[&id.transfer]),
            true_reward: id.true_reward.as_ref().map(|s| learner_outcome(&jobs[s])),
            random: random_outcome(client, &jobs[&id.random]).await?,
        });
    }
    Ok(rows)
}

fn cell(o: Option<&Outcome>) -> String {
    let Some(o) = o else { return format!("{:>15}", "not run") };
    let ret = o.mean_return.map(|r| format!("{r:.1}")).unwrap_or_else(|| "-".into());
    let success = o.success_rate.map(|s| format!("{:.0} %", 100.0 * s)).unwrap_or_else(|| "-".into());
    let failed = if o.state == "succeeded" { "" } else { " (!)" };
    format!("{ret:>8} {success:>6}{failed}")
}

/// The report as a table: per env, the final eval return and success rate of the
/// transfer job and the references. `(!)` marks a job that did not succeed.
pub fn table(rows: &[Row]) -> String {
    let env_w = rows.iter().map(|r| r.env.len()).max().unwrap_or(3).max(3);
    let mut out = format!("{:<env_w$}  {:>15}  {:>15}  {:>15}\n", "ENV", "TRANSFER", "TRUE-REWARD SAC", "RANDOM");
    out += &format!("{:<env_w$}  {:>15}  {:>15}  {:>15}\n", "", "return success", "return success", "return success");
    for r in rows {
        out += &format!("{:<env_w$}  {:>15}  {:>15}  {:>15}\n", r.env, cell(Some(&r.transfer)), cell(r.true_reward.as_ref()), cell(Some(&r.random)));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plans_three_jobs_that_differ_only_where_they_must() {
        let base = stirl_server::spec::parse_toml(DEFAULT_BASE).unwrap();
        let p = plan(&base, "j-abc", "stirl/PointMazeII-v0").unwrap();
        assert_eq!(p.transfer.env, "stirl/PointMazeII-v0");
        assert_eq!(p.transfer.reward.as_ref().and_then(|r| r.checkpoint.as_deref()), Some("j-abc"));
        let true_reward = p.true_reward.clone().unwrap();
        assert_eq!(true_reward.reward, None);
        assert_eq!(JobSpec { reward: None, name: None, ..p.transfer.clone() }, JobSpec { name: None, ..true_reward.clone() });
        assert_eq!((p.transfer.name.as_deref(), true_reward.name.as_deref()), (Some("transfer-PointMazeII-v0"), Some("true-reward-PointMazeII-v0")));
        assert_eq!(p.random.kind, "collect");
        assert_eq!(p.random.collect.as_ref().and_then(|c| c.random), Some(true));
        assert_eq!(p.random.collect.as_ref().and_then(|c| c.episodes), Some(10));
        // Every planned spec passes the server's own validation.
        for spec in p.specs() {
            stirl_server::spec::resolve(spec, None).unwrap();
        }
        let without = p.clone().without_true_reward();
        assert_eq!(without.specs().map(|s| s.name.as_deref().unwrap()).collect::<Vec<_>>(), ["transfer-PointMazeII-v0", "random-PointMazeII-v0"]);
        let collect = JobSpec { kind: "collect".into(), ..base };
        assert!(plan(&collect, "j", "e").unwrap_err().to_string().contains("must be an rl job"));
    }

    #[test]
    fn the_table_shows_returns_success_and_failures() {
        let o = |r: Option<f64>, s: Option<f64>, state: &str| Outcome { job: "j".into(), state: state.into(), mean_return: r, success_rate: s };
        let rows = [Row {
            env: "stirl/PointMazeIV-v0".into(),
            transfer: o(Some(-12.34), Some(0.9), "succeeded"),
            true_reward: Some(o(Some(-10.0), Some(1.0), "succeeded")),
            random: o(Some(-55.5), None, "failed"),
        }];
        let without = Row { env: "stirl/PointMazeI-v0".into(), true_reward: None, ..rows[0].clone() };
        let t = table(&[rows[0].clone(), without]);
        let line = t.lines().nth(2).unwrap();
        assert!(line.starts_with("stirl/PointMazeIV-v0"), "{t}");
        assert!(line.contains("-12.3   90 %") && line.contains("-10.0  100 %") && line.contains("-55.5      - (!)"), "{t}");
        assert!(t.lines().nth(3).unwrap().contains("-12.3   90 %          not run"), "{t}");
    }
}
