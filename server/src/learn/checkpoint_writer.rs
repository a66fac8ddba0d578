//! A learner's checkpoint folder: its files, the manifest that lists and describes
//! them, the registry's artifact rows, and the pruning of old folders.

use super::error::LearnError;
use super::host::LearnerHost;
use crate::store::checkpoint::{self, Manifest};
use std::path::Path;

/// Checkpoint folders kept besides the best one.
const KEEP_CHECKPOINTS: usize = 3;

/// The files of one checkpoint, each described in the manifest as it is added.
pub struct CheckpointFiles {
    manifest: Manifest,
    files: Vec<(String, Vec<u8>)>,
}

impl CheckpointFiles {
    /// `manifest.files` is filled by [`CheckpointFiles::add`].
    pub fn new(manifest: Manifest) -> Self {
        Self { manifest: Manifest { files: Vec::new(), ..manifest }, files: Vec::new() }
    }

    pub fn add(&mut self, name: &str, bytes: Vec<u8>, description: impl Into<String>) {
        self.files.push((name.to_string(), bytes));
        self.manifest.files.push((name.to_string(), description.into()));
    }

    pub fn manifest_mut(&mut self) -> &mut Manifest {
        &mut self.manifest
    }

    /// Writes the folder under `checkpoints` whole, registers its files as the job's
    /// artifacts, prunes all but the newest folders and `best`, and points
    /// `best.txt` at `best`.
    pub fn write(self, host: &dyn LearnerHost, job_id: &str, checkpoints: &Path, best: Option<&str>) -> Result<(), LearnError> {
        let folder = checkpoint::folder_name(self.manifest.env_steps);
        checkpoint::write(checkpoints, &self.manifest, &self.files)?;
        for file in self.files.iter().map(|(f, _)| f.as_str()).chain(["manifest.json"]) {
            let kind = match file {
                "manifest.json" => "manifest",
                "reward.safetensors" => "reward",
                _ => "checkpoint",
            };
            host.register_artifact(job_id, &format!("checkpoints/{folder}/{file}"), kind)?;
        }
        for gone in checkpoint::prune(checkpoints, KEEP_CHECKPOINTS, best)? {
            host.forget_artifacts_under(job_id, &format!("checkpoints/{gone}/"))?;
        }
        if let Some(best) = best {
            crate::store::atomic::write_atomic(&checkpoints.join("best.txt"), best.as_bytes())?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learn::test_host::TestHost;

    fn manifest(env_steps: u64) -> Manifest {
        Manifest {
            job_id: "j-1".into(),
            env: "Pendulum-v1".into(),
            obs_dim: 3,
            act_dim: 1,
            hidden: vec![8],
            env_steps,
            updates: 0,
            policy_version: 0,
            alpha: 0.2,
            eval_return: None,
            reward: None,
            files: vec![("stale.bin".into(), "not written".into())],
        }
    }

    /// Each added file is written, described once and registered; old folders
    /// beyond the newest three go, except the best, and their artifacts with them.
    #[test]
    fn a_checkpoint_lists_what_it_holds_and_keeps_the_newest_and_the_best() {
        let host = TestHost::default();
        let dir = host.dir.path().join("checkpoints");
        for steps in 1..=5 {
            let mut files = CheckpointFiles::new(manifest(steps));
            files.add("policy.safetensors", vec![1, 2], "the actor");
            files.add("reward.safetensors", vec![3], "the reward");
            files.write(&host, "j-1", &dir, Some("step-0000000001")).unwrap();
        }
        let written: Manifest = serde_json::from_slice(&std::fs::read(dir.join("step-0000000005/manifest.json")).unwrap()).unwrap();
        let names: Vec<&str> = written.files.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["policy.safetensors", "reward.safetensors"]);
        assert_eq!(std::fs::read(dir.join("step-0000000005/reward.safetensors")).unwrap(), [3]);
        let mut folders: Vec<String> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        folders.sort();
        assert_eq!(folders, ["best.txt", "step-0000000001", "step-0000000003", "step-0000000004", "step-0000000005"]);
        assert_eq!(std::fs::read_to_string(dir.join("best.txt")).unwrap(), "step-0000000001");
        let artifacts = host.artifacts.lock().unwrap();
        assert!(!artifacts.iter().any(|a| a.starts_with("checkpoints/step-0000000002/")), "{artifacts:?}");
        assert_eq!(artifacts.iter().filter(|a| a.starts_with("checkpoints/step-0000000005/")).count(), 3, "{artifacts:?}");
    }
}
