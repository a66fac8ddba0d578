//! `stirl reward-report JOB`: how well an IRL job's learned reward `r_θ` tracks
//! the env's true per-step reward (ALGORITHMS.md §8, the paper's Fig. 6).
//!
//! States with their true rewards come from two `collect` jobs this command
//! submits, one with uniformly random actions and one rolling out the job's final
//! policy (its newest checkpoint); their datasets are downloaded and `r_θ` is
//! evaluated here with the server's own reward network code. Pearson and
//! Spearman correlations per state set, and a scatter PNG.

use crate::{download_artifact, download_dataset, grpc, plot, progress, state_name, Client};
use anyhow::Context;
use ndarray::{Array1, Array2, Array3};
use ndarray_npy::NpzReader;
use std::path::Path;
use stirl_proto::v1::{CollectSpec, GetJobRequest, Job, JobSpec, ListArtifactsRequest, SubmitJobRequest};
use stirl_server::irl::nets::RewardNet;
use stirl_server::store::checkpoint::Manifest;
use tch::{nn, Device, Tensor};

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

/// The arrays of a (non-state-only) dataset the report needs.
pub struct Rollouts {
    /// `(N, T+1, d)`.
    pub obs: Array3<f32>,
    /// `(N, T)`.
    pub rews: Array2<f32>,
    /// `(N)`: the steps before absorption.
    pub lengths: Array1<u32>,
}

pub fn read_rollouts(npz: Vec<u8>) -> anyhow::Result<Rollouts> {
    let mut r = NpzReader::new(std::io::Cursor::new(npz)).context("dataset: not an .npz file")?;
    let names = r.names().context("dataset: reading the .npz index")?;
    anyhow::ensure!(names.iter().any(|k| k.trim_end_matches(".npy") == "rews"), "dataset has no `rews` array (a state-only dataset has no true rewards)");
    let obs: Array3<f32> = r.by_name("obs").context("dataset: reading `obs`")?;
    let rews: Array2<f32> = r.by_name("rews").context("dataset: reading `rews`")?;
    let lengths: Array1<u32> = r.by_name("lengths").context("dataset: reading `lengths`")?;
    let (n, t1, _) = obs.dim();
    anyhow::ensure!(rews.dim() == (n, t1.saturating_sub(1)) && lengths.len() == n, "dataset: obs {:?}, rews {:?} and lengths {:?} do not fit together", obs.dim(), rews.dim(), lengths.len());
    Ok(Rollouts { obs, rews, lengths })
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

/// Loads `reward.safetensors` into the reward network of ALGORITHMS.md §6.
pub fn load_reward(bytes: &[u8], obs_dim: i64, hidden: i64) -> anyhow::Result<(nn::VarStore, RewardNet)> {
    let vs = nn::VarStore::new(Device::Cpu);
    let net = RewardNet::new(&vs.root(), obs_dim, hidden);
    let tensors = stirl_server::learn::weights::from_safetensors(bytes).context("reward.safetensors")?;
    let vars = vs.variables();
    if let Some(extra) = tensors.keys().find(|k| !vars.contains_key(*k)) {
        anyhow::bail!("reward.safetensors holds `{extra}`, which the reward network (fc1, fc2, fc3) does not have");
    }
    for (name, var) in vars {
        let t = tensors.get(&name).with_context(|| format!("reward.safetensors has no `{name}`"))?;
        anyhow::ensure!(t.size() == var.size(), "reward.safetensors: `{name}` is {:?}, expected {:?} (obs_dim {obs_dim}, hidden {hidden})", t.size(), var.size());
        let mut var = var;
        tch::no_grad(|| var.copy_(t));
    }
    Ok((vs, net))
}

/// `r_θ` of `M × d` flattened states.
pub fn score(net: &RewardNet, states: &[f32], obs_dim: usize) -> anyhow::Result<Vec<f64>> {
    if states.is_empty() {
        return Ok(vec![]);
    }
    let x = Tensor::from_slice(states).view([(states.len() / obs_dim) as i64, obs_dim as i64]);
    let out = tch::no_grad(|| net.forward(&x));
    Ok(Vec::<f32>::try_from(&out).context("reading r_θ")?.into_iter().map(f64::from).collect())
}

/// One scored state set.
pub struct Scored {
    pub label: String,
    pub collect_job: String,
    pub dataset: String,
    pub learned: Vec<f64>,
    pub truth: Vec<f64>,
}

/// The folder names of a job's checkpoints holding `file`, oldest first.
fn checkpoints_with(artifacts: &[stirl_proto::v1::Artifact], file: &str) -> Vec<String> {
    let mut out: Vec<String> = artifacts
        .iter()
        .filter_map(|a| a.name.strip_prefix("checkpoints/")?.strip_suffix(&format!("/{file}")).map(str::to_string))
        .filter(|f| !f.contains('/'))
        .collect();
    out.sort();
    out.dedup();
    out
}

/// Where a state set comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// Uniformly random actions (`collect.random = true`).
    Random,
    /// A checkpoint folder of the IRL job, rolled out by its policy.
    Policy { checkpoint: String, deterministic: bool },
}

/// A `collect` job gathering `episodes` fixed-horizon episodes (the IRL job's
/// horizon) on the IRL job's env.
pub fn collect_spec(job: &Job, label: &str, source: &Source, episodes: u32) -> JobSpec {
    let spec = job.spec.clone().unwrap_or_default();
    let collect = match source {
        Source::Random => CollectSpec { random: Some(true), episodes: Some(episodes), ..Default::default() },
        Source::Policy { checkpoint, deterministic } => CollectSpec {
            job: Some(job.id.clone()),
            checkpoint: Some(checkpoint.clone()),
            episodes: Some(episodes),
            deterministic: Some(*deterministic),
            random: None,
        },
    };
    JobSpec {
        kind: "collect".into(),
        name: Some(format!("{}-reward-report-{label}", job.name)),
        env: spec.env.clone(),
        seed: spec.seed,
        horizon: spec.horizon,
        collect: Some(collect),
        ..Default::default()
    }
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
    let rewards = checkpoints_with(&artifacts, "reward.safetensors");
    let checkpoint = match opt.checkpoint {
        Some(c) => c,
        None => match download_artifact(client, job_id, "checkpoints/best.txt").await {
            Ok(b) => String::from_utf8_lossy(&b).trim().to_string(),
            Err(_) => rewards.last().cloned().with_context(|| format!("job {job_id} has no reward checkpoint yet"))?,
        },
    };
    anyhow::ensure!(rewards.contains(&checkpoint), "job {job_id} has no checkpoint `{checkpoint}` with a reward (it has: {})", if rewards.is_empty() { "none".into() } else { rewards.join(", ") });
    let manifest: Manifest = serde_json::from_slice(&download_artifact(client, job_id, &format!("checkpoints/{checkpoint}/manifest.json")).await?).context("manifest.json")?;
    let reward = manifest.reward.clone().with_context(|| format!("checkpoint {checkpoint} has no reward section in its manifest"))?;
    let bytes = download_artifact(client, job_id, &format!("checkpoints/{checkpoint}/reward.safetensors")).await?;
    let (_vs, net) = load_reward(&bytes, manifest.obs_dim as i64, reward.hidden as i64)?;
    let final_policy = checkpoints_with(&artifacts, "policy.safetensors").last().cloned().with_context(|| format!("job {job_id} has no policy checkpoint"))?;

    let sources = [("random policy", "random", Source::Random), ("final policy", "policy", Source::Policy { checkpoint: final_policy.clone(), deterministic: opt.deterministic })];
    // Both collect jobs are submitted before waiting, so they run side by side.
    let mut submitted = Vec::new();
    for (label, short, source) in &sources {
        let spec = collect_spec(&job, short, source, opt.episodes);
        let c = grpc(client.submit_job(SubmitJobRequest { spec: Some(spec) }).await)?.job.context("server returned no job")?;
        eprintln!("collect job {} ({label}, {} episodes)", c.id, opt.episodes);
        submitted.push((label.to_string(), c.id));
    }
    let mut scored = Vec::new();
    for (label, id) in submitted {
        let done = progress::watch(client, &id).await?;
        anyhow::ensure!(state_name(&done) == "succeeded", "collect job {id} ({label}) {}: {}", state_name(&done), done.reason);
        let dataset = done.reason.strip_prefix("wrote dataset ").with_context(|| format!("collect job {id} did not name its dataset: `{}`", done.reason))?.trim().to_string();
        let data = read_rollouts(download_dataset(client, &dataset).await?).with_context(|| format!("dataset {dataset}"))?;
        let (states, truth) = pairs(&data, opt.pairing);
        let learned = score(&net, &states, manifest.obs_dim as usize)?;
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
        // 2 episodes, T = 2, d = 1; the second is absorbed after 1 step.
        Rollouts {
            obs: Array3::from_shape_vec((2, 3, 1), vec![0.0, 1.0, 2.0, 10.0, 11.0, 11.0]).unwrap(),
            rews: Array2::from_shape_vec((2, 2), vec![-1.0, -2.0, -3.0, 0.0]).unwrap(),
            lengths: Array1::from(vec![2, 1]),
        }
    }

    #[test]
    fn pairs_skip_absorbed_steps_and_follow_the_pairing() {
        let data = rollouts();
        assert_eq!(pairs(&data, Pairing::Next), (vec![1.0, 2.0, 11.0], vec![-1.0, -2.0, -3.0]));
        assert_eq!(pairs(&data, Pairing::Current), (vec![0.0, 1.0, 10.0], vec![-1.0, -2.0, -3.0]));
    }

    #[test]
    fn datasets_round_trip_through_the_server_writer() {
        let dir = tempfile::tempdir().unwrap();
        let d = rollouts();
        let meta = stirl_server::store::dataset::DatasetMeta {
            id: "d-t".into(),
            env: "E".into(),
            horizon: 2,
            episodes: 2,
            obs_dim: 1,
            act_dim: 1,
            returns: vec![-3.0, -3.0],
            mean_return: Some(-3.0),
            source: "test".into(),
            seed: None,
            state_only: false,
            success_rate: None,
        };
        let data = stirl_server::store::dataset::Rollouts { obs: d.obs.clone(), acts: Array3::zeros((2, 2, 1)), rews: d.rews.clone(), terminated: Array2::zeros((2, 2)), lengths: d.lengths.clone() };
        stirl_server::store::dataset::write(dir.path(), &meta, &data).unwrap();
        let back = read_rollouts(std::fs::read(dir.path().join("d-t.npz")).unwrap()).unwrap();
        assert_eq!((back.obs, back.rews, back.lengths), (d.obs, d.rews, d.lengths));
        assert!(read_rollouts(b"nope".to_vec()).is_err());
    }

    #[test]
    fn a_saved_reward_net_loads_and_scores_like_the_original() {
        let vs = nn::VarStore::new(Device::Cpu);
        let net = RewardNet::new(&vs.root(), 3, 8);
        let named: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
        let bytes = stirl_server::learn::weights::to_safetensors(&named, None).unwrap();
        let (_vs2, loaded) = load_reward(&bytes, 3, 8).unwrap();
        let states = [0.1f32, -0.2, 0.3, 1.0, 2.0, -3.0];
        let want: Vec<f64> = Vec::<f32>::try_from(&tch::no_grad(|| net.forward(&Tensor::from_slice(&states).view([2, 3])))).unwrap().into_iter().map(f64::from).collect();
        assert_eq!(score(&loaded, &states, 3).unwrap(), want);
        let err = load_reward(&bytes, 3, 16).err().unwrap().to_string();
        assert!(err.contains("expected [16, 3]") || err.contains("expected [16, 16]") || err.contains("expected [1, 16]") || err.contains("expected [16]"), "{err}");
    }

    #[test]
    fn collect_specs_follow_the_irl_job_and_validate() {
        let irl = "kind = \"irl\"\nname = \"maze\"\nenv = \"stirl/PointMaze-v0\"\ndataset = \"d-1\"\nhorizon = 100\nseed = 4\n";
        let resolved = stirl_server::jobs::spec::resolve(&stirl_server::jobs::spec::parse_toml(irl).unwrap(), None).unwrap();
        let job = Job { id: "j-1".into(), name: "maze".into(), spec: Some(JobSpec::from(&resolved)), ..Default::default() };
        let random = collect_spec(&job, "random", &Source::Random, 3);
        let policy = collect_spec(&job, "policy", &Source::Policy { checkpoint: "step-0000000100".into(), deterministic: false }, 3);
        for (spec, name) in [(&random, "maze-reward-report-random"), (&policy, "maze-reward-report-policy")] {
            let r = stirl_server::jobs::spec::resolve(spec, None).unwrap();
            assert_eq!((r.name.as_str(), r.env.as_str(), r.horizon, r.seed), (name, "stirl/PointMaze-v0", 100, 4));
        }
        let c = policy.collect.unwrap();
        assert_eq!((c.job.as_deref(), c.checkpoint.as_deref(), c.deterministic, c.random), (Some("j-1"), Some("step-0000000100"), Some(false), None));
        let c = random.collect.unwrap();
        assert_eq!((c.job, c.random, c.episodes), (None, Some(true), Some(3)));
    }

    #[test]
    fn checkpoint_folders_come_from_artifact_names() {
        let a = |n: &str| stirl_proto::v1::Artifact { job_id: "j".into(), name: n.into(), size_bytes: 1, kind: "x".into() };
        let arts = [a("checkpoints/step-0000000200/reward.safetensors"), a("checkpoints/step-0000000100/reward.safetensors"), a("checkpoints/step-0000000200/policy.safetensors"), a("spec.toml"), a("checkpoints/best.txt")];
        assert_eq!(checkpoints_with(&arts, "reward.safetensors"), ["step-0000000100", "step-0000000200"]);
        assert_eq!(checkpoints_with(&arts, "policy.safetensors"), ["step-0000000200"]);
    }
}
