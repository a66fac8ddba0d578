//! What a job's learner may do to the world outside its own thread, and nothing
//! more. The jobs service implements it; the learner's unit tests use a small
//! host of their own.

use crate::irl::frozen::RewardCheckpoint;
use crate::spec::SpecError;
use crate::store::dataset::DatasetMeta;
use crate::store::registry::RegistryError;
use std::path::PathBuf;
use stirl_proto::v1::{MetricPoint, Progress};

pub trait LearnerHost: Send + Sync {
    /// The job's run folder (metrics, checkpoints).
    fn run_dir(&self, job: &str) -> PathBuf;
    /// Where datasets live, to read an expert's states or write a collected dataset.
    fn datasets_dir(&self) -> PathBuf;
    /// A reward checkpoint a transfer job names (`JOB` or `JOB/FOLDER`).
    fn reward_checkpoint(&self, reference: &str) -> Result<RewardCheckpoint, SpecError>;
    /// The checkpoint folder holding `file` of `job`: the named folder, or the job's best.
    fn checkpoint_dir(&self, job: &str, folder: Option<&str>, file: &str) -> Result<PathBuf, SpecError>;
    /// Records a file under the run folder as a downloadable artifact.
    fn register_artifact(&self, job: &str, name: &str, kind: &str) -> Result<(), HostError>;
    /// Forgets the artifacts under a folder the learner deleted.
    fn forget_artifacts_under(&self, job: &str, folder: &str) -> Result<(), HostError>;
    /// Registers a dataset the learner wrote into [`LearnerHost::datasets_dir`].
    fn register_dataset(&self, meta: &DatasetMeta) -> Result<(), HostError>;
    /// Connected workers collecting for `job` now.
    fn workers_on(&self, job: &str) -> u32;
    /// New rollouts were asked for, or a new policy published: wake the dispatcher.
    fn wake(&self);
    /// Progress and new metric rows, for the registry and the job's watchers.
    fn publish(&self, job: &str, progress: Progress, metrics: Vec<MetricPoint>, best_eval: Option<f64>);
    /// Throughput since the last call, for the Prometheus exporter.
    fn record_throughput(&self, job: &str, new_env_steps: u64, new_updates: u64, updates_per_s: f64);
}

/// Why the host could not record what a learner wrote.
#[derive(Debug, thiserror::Error)]
pub enum HostError {
    #[error(transparent)]
    Registry(#[from] RegistryError),
    /// A file the learner wrote is not where it said.
    #[error("data folder: {0}")]
    Io(#[from] std::io::Error),
}
