//! What the analysis commands (`stirl reward-report`, `stirl plot-maze`) share
//! about rollouts: a job's checkpoint folders, the `collect` jobs that roll a
//! checkpoint (or random actions) out, waiting for their datasets and reading
//! them after the `DownloadDataset` RPC.

use crate::{download_artifact, download_dataset, grpc, progress, state_name, Client};
use anyhow::Context;
use ndarray::{Array1, Array2, Array3};
use ndarray_npy::NpzReader;
use stirl_proto::v1::{Artifact, CollectSpec, Job, JobSpec, SubmitJobRequest};

/// The arrays of a (non-state-only) dataset the analysis commands need.
pub struct Rollouts {
    /// `(N, T+1, d)`.
    pub obs: Array3<f32>,
    /// `(N, T)`.
    pub rews: Array2<f32>,
    /// `(N)`: the steps before absorption.
    pub lengths: Array1<u32>,
}

/// Reads a collect job's `.npz` (as `DownloadDataset` sends it).
pub fn read_rollouts(npz: Vec<u8>) -> anyhow::Result<Rollouts> {
    let mut r = NpzReader::new(std::io::Cursor::new(npz)).context("dataset: not an .npz file")?;
    let names = r.names().context("dataset: reading the .npz index")?;
    anyhow::ensure!(names.iter().any(|k| k.trim_end_matches(".npy") == "rews"), "dataset has no `rews` array (a state-only dataset has no true rewards)");
    let obs: Array3<f32> = r.by_name("obs").context("dataset: reading `obs`")?;
    let rews: Array2<f32> = r.by_name("rews").context("dataset: reading `rews`")?;
    let lengths: Array1<u32> = r.by_name("lengths").context("dataset: reading `lengths`")?;
    let (n, t1, _) = obs.dim();
    anyhow::ensure!(
        rews.dim() == (n, t1.saturating_sub(1)) && lengths.len() == n,
        "dataset: obs {:?}, rews {:?} and lengths {:?} do not fit together",
        obs.dim(),
        rews.dim(),
        lengths.len()
    );
    Ok(Rollouts { obs, rews, lengths })
}

/// The folder names of a job's checkpoints holding `file`, oldest first.
pub fn checkpoints_with(artifacts: &[Artifact], file: &str) -> Vec<String> {
    let mut out: Vec<String> = artifacts
        .iter()
        .filter_map(|a| a.name.strip_prefix("checkpoints/")?.strip_suffix(&format!("/{file}")).map(str::to_string))
        .filter(|f| !f.contains('/'))
        .collect();
    out.sort();
    out.dedup();
    out
}

/// The checkpoint folder to use: `requested`, or the job's best
/// (`checkpoints/best.txt`), or else its newest folder holding `file`. It must
/// hold `file`; `what` names it in the error ("a reward", "a policy").
pub async fn resolve_checkpoint(
    client: &mut Client,
    job_id: &str,
    artifacts: &[Artifact],
    requested: Option<String>,
    file: &str,
    what: &str,
) -> anyhow::Result<String> {
    let have = checkpoints_with(artifacts, file);
    let checkpoint = match requested {
        Some(c) => c,
        None => match download_artifact(client, job_id, "checkpoints/best.txt").await {
            Ok(b) => String::from_utf8_lossy(&b).trim().to_string(),
            Err(_) => have.last().cloned().with_context(|| format!("job {job_id} has no checkpoint with {what} yet"))?,
        },
    };
    anyhow::ensure!(
        have.contains(&checkpoint),
        "job {job_id} has no checkpoint `{checkpoint}` with {what} (it has: {})",
        if have.is_empty() { "none".into() } else { have.join(", ") }
    );
    Ok(checkpoint)
}

/// Where a collect job's states come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// Uniformly random actions (`collect.random = true`).
    Random,
    /// A checkpoint folder of the job, rolled out by its policy.
    Policy { checkpoint: String, deterministic: bool },
}

/// A `collect` job named `name` gathering `episodes` fixed-horizon episodes on
/// `job`'s env, with its horizon (the env's time limit when it has none) and seed.
pub fn collect_spec(job: &Job, name: String, source: &Source, episodes: u32) -> JobSpec {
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
        name: Some(name),
        env: spec.env.clone(),
        seed: spec.seed,
        horizon: spec.horizon,
        collect: Some(collect),
        ..Default::default()
    }
}

/// Submits a collect job; returns its id.
pub async fn submit_collect(client: &mut Client, spec: JobSpec) -> anyhow::Result<String> {
    Ok(grpc(client.submit_job(SubmitJobRequest { spec: Some(spec) }).await)?.job.context("server returned no job")?.id)
}

/// Follows collect job `id` (`label` names it in errors) to its end and
/// downloads its dataset: `(dataset id, rollouts)`.
pub async fn wait_dataset(client: &mut Client, id: &str, label: &str) -> anyhow::Result<(String, Rollouts)> {
    let done = progress::watch(client, id).await?;
    anyhow::ensure!(state_name(&done) == "succeeded", "collect job {id} ({label}) {}: {}", state_name(&done), done.reason);
    let dataset =
        done.reason.strip_prefix("wrote dataset ").with_context(|| format!("collect job {id} did not name its dataset: `{}`", done.reason))?.trim().to_string();
    let data = read_rollouts(download_dataset(client, &dataset).await?).with_context(|| format!("dataset {dataset}"))?;
    Ok((dataset, data))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn rollouts() -> Rollouts {
        // 2 episodes, T = 2, d = 1; the second is absorbed after 1 step.
        Rollouts {
            obs: Array3::from_shape_vec((2, 3, 1), vec![0.0, 1.0, 2.0, 10.0, 11.0, 11.0]).unwrap(),
            rews: Array2::from_shape_vec((2, 2), vec![-1.0, -2.0, -3.0, 0.0]).unwrap(),
            lengths: Array1::from(vec![2, 1]),
        }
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
        let data = stirl_server::store::dataset::Rollouts {
            obs: d.obs.clone(),
            acts: Array3::zeros((2, 2, 1)),
            rews: d.rews.clone(),
            terminated: Array2::zeros((2, 2)),
            lengths: d.lengths.clone(),
        };
        stirl_server::store::dataset::write(dir.path(), &meta, &data).unwrap();
        let back = read_rollouts(std::fs::read(dir.path().join("d-t.npz")).unwrap()).unwrap();
        assert_eq!((back.obs, back.rews, back.lengths), (d.obs, d.rews, d.lengths));
        assert!(read_rollouts(b"nope".to_vec()).is_err());
    }

    #[test]
    fn collect_specs_follow_the_job_and_validate() {
        let irl = "kind = \"irl\"\nname = \"maze\"\nenv = \"stirl/PointMaze-v0\"\ndataset = \"d-1\"\nhorizon = 100\nseed = 4\n";
        let resolved = stirl_server::spec::resolve(&stirl_server::spec::parse_toml(irl).unwrap(), None).unwrap();
        let job = Job { id: "j-1".into(), name: "maze".into(), spec: Some(JobSpec::from(&resolved)), ..Default::default() };
        let random = collect_spec(&job, "maze-random".into(), &Source::Random, 3);
        let policy = collect_spec(&job, "maze-policy".into(), &Source::Policy { checkpoint: "step-0000000100".into(), deterministic: false }, 3);
        for (spec, name) in [(&random, "maze-random"), (&policy, "maze-policy")] {
            let r = stirl_server::spec::resolve(spec, None).unwrap();
            assert_eq!((r.name.as_str(), r.env.as_str(), r.horizon, r.seed), (name, "stirl/PointMaze-v0", 100, 4));
        }
        let c = policy.collect.unwrap();
        assert_eq!((c.job.as_deref(), c.checkpoint.as_deref(), c.deterministic, c.random), (Some("j-1"), Some("step-0000000100"), Some(false), None));
        let c = random.collect.unwrap();
        assert_eq!((c.job, c.random, c.episodes), (None, Some(true), Some(3)));
    }

    #[test]
    fn checkpoint_folders_come_from_artifact_names() {
        let a = |n: &str| Artifact { job_id: "j".into(), name: n.into(), size_bytes: 1, kind: "x".into() };
        let arts = [
            a("checkpoints/step-0000000200/reward.safetensors"),
            a("checkpoints/step-0000000100/reward.safetensors"),
            a("checkpoints/step-0000000200/policy.safetensors"),
            a("spec.toml"),
            a("checkpoints/best.txt"),
        ];
        assert_eq!(checkpoints_with(&arts, "reward.safetensors"), ["step-0000000100", "step-0000000200"]);
        assert_eq!(checkpoints_with(&arts, "policy.safetensors"), ["step-0000000200"]);
    }
}
