//! The learner side's test host: a run folder in a temp dir, and a record of what
//! the learner asked of it.

use crate::irl::frozen::{self, RewardCheckpoint};
use crate::learn::host::{HostError, LearnerHost};
use crate::spec::SpecError;
use crate::store::dataset::DatasetMeta;
use std::path::PathBuf;
use std::sync::Mutex;
use stirl_proto::v1::{MetricPoint, Progress};

/// A host with a run folder in a temp dir that records what the learner asks of it.
pub struct TestHost {
    pub dir: tempfile::TempDir,
    pub artifacts: Mutex<Vec<String>>,
    pub published: Mutex<Vec<Progress>>,
}

impl Default for TestHost {
    fn default() -> Self {
        Self { dir: tempfile::tempdir().unwrap(), artifacts: Mutex::default(), published: Mutex::default() }
    }
}

impl LearnerHost for TestHost {
    /// Made on first use, as the service makes it at submit.
    fn run_dir(&self, job: &str) -> PathBuf {
        let dir = self.dir.path().join("runs").join(job);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }
    fn datasets_dir(&self) -> PathBuf {
        self.dir.path().join("datasets")
    }
    fn reward_checkpoint(&self, reference: &str) -> Result<RewardCheckpoint, SpecError> {
        Err(frozen::refuse(format!("no job `{reference}`")))
    }
    fn checkpoint_dir(&self, job: &str, _: Option<&str>, _: &str) -> Result<PathBuf, SpecError> {
        Err(SpecError { field: "job".into(), problem: format!("no job `{job}`") })
    }
    fn register_artifact(&self, _: &str, name: &str, _: &str) -> Result<(), HostError> {
        self.artifacts.lock().unwrap().push(name.to_string());
        Ok(())
    }
    fn forget_artifacts_under(&self, _: &str, folder: &str) -> Result<(), HostError> {
        self.artifacts.lock().unwrap().retain(|a| !a.starts_with(folder));
        Ok(())
    }
    fn register_dataset(&self, _: &DatasetMeta) -> Result<(), HostError> {
        Ok(())
    }
    fn workers_on(&self, _: &str) -> u32 {
        1
    }
    fn wake(&self) {}
    fn publish(&self, _: &str, progress: Progress, _: Vec<MetricPoint>, _: Option<f64>) {
        self.published.lock().unwrap().push(progress);
    }
    fn record_throughput(&self, _: &str, _: u64, _: u64, _: f64) {}
}
