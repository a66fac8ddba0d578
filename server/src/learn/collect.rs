//! The `collect` job: roll a policy checkpoint out on workers for N fixed-horizon
//! episodes and write the demonstrations as a dataset (docs/algorithms.md §10).

use super::error::{spec_error, LearnError};
use super::host::LearnerHost;
use super::link::{EnvInfo, EpisodeData, JobLink, LearnerMsg, Policy, RolloutKind, RolloutRequest};
use crate::nn::checkpoint_error::CheckpointError;
use crate::spec::{CollectSettings, SpecError};
use crate::store::checkpoint::Manifest;
use crate::store::dataset::{self, DatasetMeta, Rollouts};
use ndarray::{Array1, Array2, Array3};
use std::path::PathBuf;
use std::sync::mpsc::Receiver;
use std::sync::Arc;
use stirl_proto::v1::Progress;

/// How a collect job ended, short of failing.
pub enum CollectEnd {
    /// The dataset's id.
    Dataset(String),
    Cancelled,
    /// The server is shutting down; the job stays `running` and starts again with it.
    Interrupted,
}

/// The checkpoint folder a collect job rolls out: the named one, or the source job's best.
pub fn checkpoint_dir(host: &dyn LearnerHost, job: &str, checkpoint: Option<&str>) -> Result<PathBuf, SpecError> {
    host.checkpoint_dir(job, checkpoint, "policy.safetensors").map_err(|e| SpecError { field: format!("collect.{}", e.field), ..e })
}

/// Pushes the source checkpoint's policy as version 1; returns the dataset's source line.
fn push_checkpoint(host: &dyn LearnerHost, job: &JobLink, c: &CollectSettings, source: &str, env: &EnvInfo) -> Result<String, LearnError> {
    let dir = checkpoint_dir(host, source, c.checkpoint.as_deref())?;
    let manifest_path = dir.join("manifest.json");
    let bytes = std::fs::read(&manifest_path).map_err(|e| CheckpointError::file(&manifest_path, e))?;
    let manifest: Manifest = serde_json::from_slice(&bytes).map_err(|e| CheckpointError::file(&manifest_path, e))?;
    if (manifest.obs_dim, manifest.act_dim) != (env.obs_dim, env.act_dim) {
        return Err(spec_error(
            "collect.job",
            format!(
                "the checkpoint's policy has obs/act dims {}/{} but `{}` has {}/{}",
                manifest.obs_dim, manifest.act_dim, job.spec.env, env.obs_dim, env.act_dim
            ),
        ));
    }
    let policy_path = dir.join("policy.safetensors");
    let weights = std::fs::read(&policy_path).map_err(|e| CheckpointError::file(&policy_path, e))?;
    job.publish_policy(Policy { version: 1, weights: Arc::new(weights) });
    let folder = dir.file_name().and_then(|f| f.to_str()).unwrap_or_default();
    Ok(format!("job {source} checkpoint {folder} ({})", if c.deterministic { "deterministic" } else { "stochastic" }))
}

/// Progress in env steps of the episodes asked for (`episodes × horizon`), so that
/// `stirl watch` counts a collect job's real work, not the spec's nominal RL budget.
fn publish_progress(host: &dyn LearnerHost, job: &JobLink, done: &[EpisodeData], episodes: u32, horizon: u32) {
    let returns = done.iter().map(|e| e.episode_return);
    let progress = Progress {
        env_steps: done.len() as u64 * horizon as u64,
        total_env_steps: episodes as u64 * horizon as u64,
        episodic_return: (!done.is_empty()).then(|| returns.sum::<f64>() / done.len() as f64),
        workers: host.workers_on(&job.id),
        policy_version: job.policy.borrow().version,
        ..Progress::default()
    };
    host.publish(&job.id, progress, Vec::new(), None);
}

/// Runs a collect job to its end on the learner thread.
pub fn run(host: &dyn LearnerHost, job: &JobLink, env: &EnvInfo, rx: &Receiver<LearnerMsg>) -> Result<CollectEnd, LearnError> {
    let c = job.spec.collect.clone().ok_or_else(|| spec_error("collect", "a collect job needs its collect settings"))?;
    let horizon = match (job.spec.horizon, env.max_episode_steps) {
        (0, 0) => return Err(spec_error("horizon", format!("`{}` has no time limit; set horizon in the spec", job.spec.env))),
        (0, h) | (h, _) => h,
    };
    // Workers act uniformly at random under policy version 0.
    let source = match &c.job {
        Some(source) => push_checkpoint(host, job, &c, source, env)?,
        None => "uniformly random actions".to_string(),
    };
    let kind = RolloutKind::Trajectories { deterministic: c.deterministic, horizon };
    let policy = job.policy.borrow().clone();
    job.request(RolloutRequest { policy, episodes: c.episodes, seed: job.spec.seed, kind });
    host.wake();

    let mut episodes: Vec<EpisodeData> = Vec::new();
    publish_progress(host, job, &episodes, c.episodes, horizon);
    while episodes.len() < c.episodes as usize {
        match rx.recv().map_err(|_| LearnError::Dropped)? {
            LearnerMsg::Episode(e) => {
                episodes.push(e);
                publish_progress(host, job, &episodes, c.episodes, horizon);
            }
            LearnerMsg::Cancel => return Ok(CollectEnd::Cancelled),
            // Left `running`: the next server start rolls the episodes out again.
            LearnerMsg::Shutdown => return Ok(CollectEnd::Interrupted),
            LearnerMsg::Batch(_) | LearnerMsg::Eval(_) => {}
        }
    }
    let id = format!("d-{}", &uuid::Uuid::new_v4().simple().to_string()[..10]);
    let (n, t, d, k) = (episodes.len(), horizon as usize, env.obs_dim as usize, env.act_dim as usize);
    let cat = |f: &dyn Fn(&EpisodeData) -> &[f32]| episodes.iter().flat_map(|e| f(e).iter().copied()).collect::<Vec<f32>>();
    let data = Rollouts {
        obs: Array3::from_shape_vec((n, t + 1, d), cat(&|e| &e.obs))?,
        acts: Array3::from_shape_vec((n, t, k), cat(&|e| &e.actions))?,
        rews: Array2::from_shape_vec((n, t), cat(&|e| &e.rewards))?,
        terminated: Array2::from_shape_vec((n, t), episodes.iter().flat_map(|e| e.terminated.iter().copied()).collect())?,
        lengths: Array1::from(episodes.iter().map(|e| e.length).collect::<Vec<_>>()),
    };
    let returns: Vec<f64> = episodes.iter().map(|e| e.episode_return).collect();
    let successes: Option<Vec<bool>> = episodes.iter().map(|e| e.success).collect();
    let meta = DatasetMeta {
        id: id.clone(),
        env: job.spec.env.clone(),
        horizon,
        episodes: n as u32,
        obs_dim: env.obs_dim,
        act_dim: env.act_dim,
        mean_return: Some(returns.iter().sum::<f64>() / n as f64),
        returns,
        source,
        seed: Some(job.spec.seed),
        state_only: false,
        success_rate: successes.map(|s| s.iter().filter(|&&x| x).count() as f64 / n as f64),
    };
    dataset::write(&host.datasets_dir(), &meta, &data).map_err(|e| LearnError::Dataset { id: id.clone(), problem: e.to_string() })?;
    host.register_dataset(&meta)?;
    Ok(CollectEnd::Dataset(id))
}
