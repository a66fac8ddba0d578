//! `stirl plot-maze JOB[/CHECKPOINT]`: the maze of a PointMaze job's env with
//! rollouts of its policy (the paper's Fig. 9), and optionally the learned
//! reward of an IRL job as a heat map under them.
//!
//! The rollouts come from a `collect` job this command submits on the job's
//! env (its policy checkpoint, deterministic unless `--stochastic`), whose
//! dataset is downloaded through `DownloadDataset`; the heat map scores the
//! same checkpoint's `reward.safetensors` (`DownloadArtifact`) here.

use crate::maze::{self, Heat, Picture};
use crate::rollouts::{collect_spec, resolve_checkpoint, submit_collect, wait_dataset, Source};
use crate::{grpc, reward_net, Client};
use std::path::{Path, PathBuf};
use stirl_proto::v1::{GetJobRequest, Job, ListArtifactsRequest};
use stirl_server::store::checkpoint::RewardManifest;

/// Cells per side of the heat map's grid.
pub const HEAT_GRID: usize = 100;

pub struct Options<'a> {
    pub episodes: u32,
    pub stochastic: bool,
    pub reward_heatmap: bool,
    pub output: &'a Path,
}

/// `JOB` or `JOB/CHECKPOINT-FOLDER`.
pub fn parse_target(target: &str) -> anyhow::Result<(String, Option<String>)> {
    let (job, checkpoint) = match target.split_once('/') {
        Some((j, c)) => (j, Some(c.trim_end_matches('/'))),
        None => (target, None),
    };
    anyhow::ensure!(
        !job.is_empty() && checkpoint.is_none_or(|c| !c.is_empty() && !c.contains('/')),
        "`{target}`: expected JOB or JOB/CHECKPOINT (a folder such as step-0000012345)"
    );
    Ok((job.to_string(), checkpoint.map(str::to_string)))
}

/// The `(x, y, 0, 0)` observations of the heat map's cell centres, flattened.
pub fn heat_states(n: usize) -> Vec<f32> {
    Heat::centres(n).into_iter().flat_map(|(x, y)| [x as f32, y as f32, 0.0, 0.0]).collect()
}

/// What one picture shows, for the closing lines of `stirl plot-maze` (its
/// `Display`) and for `stirl demo`'s list of pictures.
#[derive(serde::Serialize)]
pub struct Drawn {
    pub job: String,
    pub job_name: String,
    pub env: String,
    pub checkpoint: String,
    /// The collect job that rolled the policy out, and its dataset.
    pub collect: String,
    pub dataset: String,
    pub stochastic: bool,
    pub episodes: usize,
    /// Episodes that end within [`maze::GOAL_RADIUS`] of the goal.
    pub reached: usize,
    pub heat: Option<HeatSummary>,
    pub output: PathBuf,
}

/// The learned reward under the rollouts: what it shows, its range, and where it comes from.
#[derive(serde::Serialize)]
pub struct HeatSummary {
    pub label: String,
    pub min: f64,
    pub max: f64,
    pub algorithm: String,
    pub iteration: u32,
}

impl std::fmt::Display for Drawn {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        let mode = mode(self.stochastic);
        writeln!(f, "plot-maze: job {} ({}) on {}, checkpoint {}", self.job, self.job_name, self.env, self.checkpoint)?;
        writeln!(f, "  rollouts  {} {mode} (collect job {}, dataset {})", self.episodes, self.collect, self.dataset)?;
        writeln!(f, "  success   {}/{} end inside the goal disc (radius {})", self.reached, self.episodes, maze::GOAL_RADIUS)?;
        if let Some(h) = &self.heat {
            writeln!(
                f,
                "  reward    {} on a {n}x{n} grid: min {:.4}, max {:.4} ({}, iteration {})",
                h.label,
                h.min,
                h.max,
                h.algorithm,
                h.iteration,
                n = HEAT_GRID
            )?;
        }
        write!(f, "wrote {} ({}x{})", self.output.display(), maze::WIDTH, maze::HEIGHT)
    }
}

fn mode(stochastic: bool) -> &'static str {
    if stochastic {
        "stochastic"
    } else {
        "deterministic"
    }
}

/// `stirl plot-maze`: draws, then prints what it drew.
pub async fn run(client: &mut Client, target: &str, opt: Options<'_>) -> anyhow::Result<i32> {
    println!("{}", draw(client, target, opt).await?);
    Ok(0)
}

/// Checks everything it can before submitting the collect job, then draws.
pub async fn draw(client: &mut Client, target: &str, opt: Options<'_>) -> anyhow::Result<Drawn> {
    anyhow::ensure!(opt.episodes >= 1, "--episodes must be at least 1");
    let (job_id, requested) = parse_target(target)?;
    let job = grpc(client.get_job(GetJobRequest { id: job_id.clone() }).await)?;
    let spec = job.spec.clone().unwrap_or_default();
    let layout = maze::layout_of(&job_id, &spec.env)?;
    if opt.reward_heatmap {
        anyhow::ensure!(spec.kind == "irl", "--reward-heatmap draws the learned reward of an irl job; job {job_id} is a `{}` job", spec.kind);
    }
    let checkpoint = policy_checkpoint(client, &job_id, requested).await?;
    let heat = if opt.reward_heatmap { Some(reward_heat(client, &job_id, &checkpoint).await?) } else { None };
    let Rollout { checkpoint, collect, dataset, paths } = rollouts_of(client, &job, checkpoint, opt.episodes, opt.stochastic).await?;
    let mode = mode(opt.stochastic);
    let reached = maze::successes(&paths);

    let notes = vec![format!("{reached}/{} end in the goal", paths.len()), format!("{mode} policy")];
    let title = format!("{}: {} / {checkpoint}, {} rollouts", spec.env, job.id, paths.len());
    maze::write_png(opt.output, &Picture { layout, title, paths: &paths, heat: heat.as_ref().map(|h| &h.0), notes })?;

    Ok(Drawn {
        job: job.id,
        job_name: job.name,
        env: spec.env,
        checkpoint,
        collect,
        dataset,
        stochastic: opt.stochastic,
        episodes: paths.len(),
        reached,
        heat: heat.map(|(h, r)| {
            let (min, max) = h.range();
            HeatSummary { label: h.label, min, max, algorithm: r.algorithm, iteration: r.iteration }
        }),
        output: opt.output.to_path_buf(),
    })
}

/// `requested`, or `job_id`'s best checkpoint holding a policy.
async fn policy_checkpoint(client: &mut Client, job_id: &str, requested: Option<String>) -> anyhow::Result<String> {
    let artifacts = grpc(client.list_artifacts(ListArtifactsRequest { job_id: job_id.to_string() }).await)?.artifacts;
    resolve_checkpoint(client, job_id, &artifacts, requested, "policy.safetensors", "a policy").await
}

/// The learned reward of `job_id`'s `checkpoint` over the arena at rest, as a heat map.
pub async fn reward_heat(client: &mut Client, job_id: &str, checkpoint: &str) -> anyhow::Result<(Heat, RewardManifest)> {
    tch::set_num_threads(1);
    let learned = reward_net::fetch(client, job_id, checkpoint).await?;
    anyhow::ensure!(
        learned.manifest.obs_dim == 4,
        "checkpoint {checkpoint}'s reward scores {}-wide observations; PointMaze observes (x, y, vx, vy)",
        learned.manifest.obs_dim
    );
    let values = learned.score(&heat_states(HEAT_GRID))?;
    Ok((Heat { n: HEAT_GRID, values, label: "r_θ(x, y, 0, 0)".into() }, learned.reward))
}

/// Rollouts of one checkpoint's policy, gathered by a collect job on its job's env.
pub struct Rollout {
    pub checkpoint: String,
    pub collect: String,
    pub dataset: String,
    /// The `(x, y)` path of each episode.
    pub paths: Vec<Vec<(f64, f64)>>,
}

/// `episodes` rollouts of `job`'s best policy.
pub async fn rollouts(client: &mut Client, job: &Job, episodes: u32, stochastic: bool) -> anyhow::Result<Rollout> {
    let checkpoint = policy_checkpoint(client, &job.id, None).await?;
    rollouts_of(client, job, checkpoint, episodes, stochastic).await
}

async fn rollouts_of(client: &mut Client, job: &Job, checkpoint: String, episodes: u32, stochastic: bool) -> anyhow::Result<Rollout> {
    let source = Source::Policy { checkpoint: checkpoint.clone(), deterministic: !stochastic };
    let collect = submit_collect(client, collect_spec(job, format!("{}-plot-maze", job.name), &source, episodes)).await?;
    eprintln!("collect job {collect} ({episodes} {} episodes of {} {checkpoint})", mode(stochastic), job.id);
    let (dataset, data) = wait_dataset(client, &collect, "rollouts").await?;
    Ok(Rollout { checkpoint, collect, dataset, paths: maze::positions(&data) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_are_a_job_or_a_job_and_a_folder() {
        assert_eq!(parse_target("j-1").unwrap(), ("j-1".into(), None));
        assert_eq!(parse_target("j-1/step-0000000100").unwrap(), ("j-1".into(), Some("step-0000000100".into())));
        assert_eq!(parse_target("j-1/step-0000000100/").unwrap(), ("j-1".into(), Some("step-0000000100".into())));
        for bad in ["", "/step-1", "j-1/", "j-1/a/b"] {
            assert!(parse_target(bad).unwrap_err().to_string().contains("expected JOB or JOB/CHECKPOINT"), "{bad}");
        }
    }

    #[test]
    fn heat_states_are_cell_centres_at_rest() {
        let s = heat_states(2);
        assert_eq!(s, [0.25, 0.25, 0.0, 0.0, 0.75, 0.25, 0.0, 0.0, 0.25, 0.75, 0.0, 0.0, 0.75, 0.75, 0.0, 0.0]);
    }
}
