//! `stirl reward-report JOB`: how well an IRL job's learned reward `r_θ` tracks
//! the env's true per-step reward (docs/algorithms.md §8, the paper's Fig. 6).
//!
//! States with their true rewards come from two `collect` jobs this command
//! submits, one with uniformly random actions and one rolling out the job's final
//! policy (its newest checkpoint); their datasets are downloaded and `r_θ` is
//! evaluated here with the server's own reward network code. Pearson and
//! Spearman correlations per state set, and a scatter PNG.

use crate::rollouts::{checkpoints_with, collect_spec, resolve_checkpoint, submit_collect, wait_dataset, Rollouts, Source};
use crate::{grpc, plot, reward_net, Client};
use anyhow::Context;
use std::path::Path;
use stirl_proto::v1::{GetJobRequest, ListArtifactsRequest};

/// Which state each true reward `r_t` (paid for the step `s_t → s_{t+1}`) is compared at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Pairing {
    /// `r_θ(s_{t+1})`: the state the reward is paid on arriving at (PointMaze's
    /// `-‖p_{t+1} - goal‖`; the agent states the critic sees are `s_1..s_T`).
    Next,
    /// `r_θ(s_t)`: the state the action was taken in (how SAC is relabelled).
    Current,
}

/// Pearson's correlation coefficient; NaN with fewer than two points or no variance.
pub fn pearson(x: &[f64], y: &[f64]) -> f64 {
    assert_eq!(x.len(), y.len(), "pearson: lengths differ");
    let n = x.len() as f64;
    if x.len() < 2 {
        return f64::NAN;
    }
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        let (dx, dy) = (a - mx, b - my);
        sxy += dx * dy;
        sxx += dx * dx;
        syy += dy * dy;
    }
    if sxx == 0.0 || syy == 0.0 {
        return f64::NAN;
    }
    sxy / (sxx * syy).sqrt()
}

/// 1-based ranks, ties sharing their average rank (as `scipy.stats.rankdata`).
pub fn ranks(x: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..x.len()).collect();
    order.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mut out = vec![0.0; x.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && x[order[j + 1]] == x[order[i]] {
            j += 1;
        }
        let rank = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            out[k] = rank;
        }
        i = j + 1;
    }
    out
}

/// Spearman's rank correlation: Pearson's on the (tie-averaged) ranks.
pub fn spearman(x: &[f64], y: &[f64]) -> f64 {
    pearson(&ranks(x), &ranks(y))
}

/// States (flattened `M × d`) and their true rewards, for every step before absorption.
pub fn pairs(data: &Rollouts, pairing: Pairing) -> (Vec<f32>, Vec<f64>) {
    let (n, t1, d) = data.obs.dim();
    let shift = if pairing == Pairing::Next { 1 } else { 0 };
    let (mut states, mut rewards) = (Vec::new(), Vec::new());
    for i in 0..n {
        for t in 0..(data.lengths[i] as usize).min(t1 - 1) {
            states.extend((0..d).map(|k| data.obs[[i, t + shift, k]]));
            rewards.push(data.rews[[i, t]] as f64);
        }
    }
    (states, rewards)
}

/// One scored state set.
pub struct Scored {
    pub label: String,
    pub collect_job: String,
    pub dataset: String,
    pub learned: Vec<f64>,
    pub truth: Vec<f64>,
}

pub struct Options<'a> {
    pub checkpoint: Option<String>,
    pub episodes: u32,
    pub deterministic: bool,
    pub pairing: Pairing,
    pub output: &'a Path,
}

/// Submits the collect jobs, waits for them, scores `r_θ` and reports.
pub async fn run(client: &mut Client, job_id: &str, opt: Options<'_>) -> anyhow::Result<i32> {
    anyhow::ensure!(opt.episodes >= 1, "--episodes must be at least 1");
    tch::set_num_threads(1);
    let job = grpc(client.get_job(GetJobRequest { id: job_id.to_string() }).await)?;
    let kind = job.spec.as_ref().map(|s| s.kind.as_str()).unwrap_or_default();
    anyhow::ensure!(kind == "irl", "job {job_id} is a `{kind}` job; reward-report needs an irl job (it scores the learned reward)");
    let artifacts = grpc(client.list_artifacts(ListArtifactsRequest { job_id: job_id.to_string() }).await)?.artifacts;
    let checkpoint = resolve_checkpoint(client, job_id, &artifacts, opt.checkpoint, "reward.safetensors", "a reward").await?;
    let learned = reward_net::fetch(client, job_id, &checkpoint).await?;
    let (manifest, reward) = (&learned.manifest, &learned.reward);
    let final_policy = checkpoints_with(&artifacts, "policy.safetensors").last().cloned().with_context(|| format!("job {job_id} has no policy checkpoint"))?;

    let sources = [
        ("random policy", "random", Source::Random),
        ("final policy", "policy", Source::Policy { checkpoint: final_policy.clone(), deterministic: opt.deterministic }),
    ];
    // Both collect jobs are submitted before waiting, so they run side by side.
    let mut submitted = Vec::new();
    for (label, short, source) in &sources {
        let id = submit_collect(client, collect_spec(&job, format!("{}-reward-report-{short}", job.name), source, opt.episodes)).await?;
        eprintln!("collect job {id} ({label}, {} episodes)", opt.episodes);
        submitted.push((label.to_string(), id));
    }
    let mut scored = Vec::new();
    for (label, id) in submitted {
        let (dataset, data) = wait_dataset(client, &id, &label).await?;
        let (states, truth) = pairs(&data, opt.pairing);
        let learned = learned.score(&states)?;
        scored.push(Scored { label, collect_job: id, dataset, learned, truth });
    }

    let r_state = if opt.pairing == Pairing::Next { "r_θ(s_{t+1})" } else { "r_θ(s_t)" };
    println!("reward-report: job {} ({}) on {}", job.id, job.name, manifest.env);
    println!("  reward   checkpoint {checkpoint} ({}, iteration {}, {} x {} hidden)", reward.algorithm, reward.iteration, manifest.obs_dim, reward.hidden);
    println!("  policy   checkpoint {final_policy} ({})", if opt.deterministic { "deterministic" } else { "stochastic" });
    println!("  {r_state} against the true r_t, every step before absorption");
    println!("{:<14} {:<16} {:<14} {:>7} {:>9} {:>9}", "STATES", "COLLECT JOB", "DATASET", "N", "PEARSON", "SPEARMAN");
    let mut panels = Vec::new();
    for s in &scored {
        let (p, sp) = (pearson(&s.learned, &s.truth), spearman(&s.learned, &s.truth));
        println!("{:<14} {:<16} {:<14} {:>7} {:>9.4} {:>9.4}", s.label, s.collect_job, s.dataset, s.truth.len(), p, sp);
        panels.push(plot::Panel {
            title: format!("{}: Pearson {p:.3}, Spearman {sp:.3}", s.label),
            x_label: "true reward r_t".into(),
            y_label: format!("learned {r_state}"),
            points: s.truth.iter().copied().zip(s.learned.iter().copied()).collect(),
        });
    }
    plot::scatter_panels(opt.output, &panels)?;
    println!("wrote {} ({}x{})", opt.output.display(), plot::WIDTH, plot::HEIGHT);
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    // Reference values computed once with numpy (the venv has no scipy, so Spearman is
    // Pearson on ranks with ties averaged, as scipy.stats.spearmanr does):
    //   .venv/bin/python -c "
    //   import numpy as np
    //   x=np.array([1.,2.,2.,4.,7.,3.]); y=np.array([2.,1.,4.,3.,9.,3.])
    //   def rank(a):
    //       s=np.argsort(a,kind='stable'); o=np.empty(len(a)); o[s]=np.arange(1,len(a)+1)
    //       for v in np.unique(a): o[a==v]=o[a==v].mean()
    //       return o
    //   print(repr(np.corrcoef(x,y)[0,1]), repr(np.corrcoef(rank(x),rank(y))[0,1]))"
    // printed 0.8787003550655534 0.6470588235294118 (ranks of y: 2 1 5 3.5 6 3.5).
    const X: [f64; 6] = [1.0, 2.0, 2.0, 4.0, 7.0, 3.0];
    const Y: [f64; 6] = [2.0, 1.0, 4.0, 3.0, 9.0, 3.0];
    const PEARSON_XY: f64 = 0.8787003550655534;
    const SPEARMAN_XY: f64 = 0.6470588235294118;

    #[test]
    fn pearson_and_spearman_match_numpy() {
        assert!((pearson(&X, &Y) - PEARSON_XY).abs() < 1e-12, "{}", pearson(&X, &Y));
        assert!((spearman(&X, &Y) - SPEARMAN_XY).abs() < 1e-12, "{}", spearman(&X, &Y));
        assert_eq!(ranks(&X), [1.0, 2.5, 2.5, 5.0, 6.0, 4.0]);
        assert_eq!(ranks(&Y), [2.0, 1.0, 5.0, 3.5, 6.0, 3.5]);
        assert!((pearson(&X, &X) - 1.0).abs() < 1e-12);
        assert!(pearson(&X, &[1.0; 6]).is_nan());
        assert!(pearson(&[1.0], &[2.0]).is_nan());
    }

    fn rollouts() -> Rollouts {
        crate::rollouts::tests::rollouts()
    }

    #[test]
    fn pairs_skip_absorbed_steps_and_follow_the_pairing() {
        let data = rollouts();
        assert_eq!(pairs(&data, Pairing::Next), (vec![1.0, 2.0, 11.0], vec![-1.0, -2.0, -3.0]));
        assert_eq!(pairs(&data, Pairing::Current), (vec![0.0, 1.0, 10.0], vec![-1.0, -2.0, -3.0]));
    }
}
