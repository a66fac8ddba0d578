//! Checkpoint folders: `runs/<job>/checkpoints/step-<N>/` holding safetensors
//! files and a `manifest.json`.
//!
//! A folder is written under a temporary name and renamed into place, so a
//! checkpoint on disk is always complete. Old ones are pruned, except the best.

use serde::Serialize;
use std::path::{Path, PathBuf};

/// The success rate from which an evaluation's success counts when ranking
/// checkpoints: the goal reached in most episodes. Below it, one success in ten
/// episodes is luck, and ranking on it made an early, poor checkpoint "best" in a
/// CI run (normalized 0.59 on fresh seeds, against 0.9 at other evaluations).
const MAJORITY_SUCCESS: f64 = 0.5;

/// Whether an evaluation `(success rate, return)` makes a better checkpoint than
/// `old`: the higher success rate wins where it reaches the goal in most episodes,
/// and the higher return decides between equal ones and among all that do not.
/// Envs without a success rate pass 0, so they rank by return alone.
pub fn outranks(new: (f64, f64), old: (f64, f64)) -> bool {
    let key = |(success, ret): (f64, f64)| (if success >= MAJORITY_SUCCESS { success } else { 0.0 }, ret);
    key(new) > key(old)
}

/// The JSON manifest next to the tensors.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct Manifest {
    pub job_id: String,
    pub env: String,
    pub obs_dim: u32,
    pub act_dim: u32,
    pub hidden: Vec<u32>,
    pub env_steps: u64,
    pub updates: u64,
    pub policy_version: u64,
    pub alpha: f64,
    pub eval_return: Option<f64>,
    /// Set for IRL jobs: what the learned reward is and where it came from.
    #[serde(default)]
    pub reward: Option<RewardManifest>,
    /// File name → what it holds.
    pub files: Vec<(String, String)>,
}

/// The learned reward of an IRL checkpoint (docs/algorithms.md §6): enough to load it
/// on its own for transfer, or in PyTorch.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct RewardManifest {
    pub algorithm: String,
    pub hidden: u32,
    pub dataset: String,
    pub expert_trajs: u32,
    pub iteration: u32,
    /// How `r_θ`'s output is bounded; checkpoints written before the field were clamped.
    #[serde(default)]
    pub bound: RewardBound,
    /// The observation coordinates `r_θ` reads (`reward.inputs`); absent: all of them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inputs: Option<Vec<u32>>,
    /// Present when the job normalised observations (`irl.normalize_obs`): `r_θ`
    /// scores `(s - mean) / std`, so every user of the reward must do the same.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub obs_norm: Option<ObsNormStats>,
}

/// How `r_θ`'s output is kept within ±10 (docs/algorithms.md, "The reward
/// bound"). `Clamp` is f-IRL's hard clamp, whose gradient is zero outside the
/// range; `Tanh` is `10 · tanh(x / 10)`, the same range with a gradient
/// everywhere. Checkpoints written before the choice existed were clamped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RewardBound {
    #[default]
    Clamp,
    Tanh,
}

impl RewardBound {
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "clamp" => Some(Self::Clamp),
            "tanh" => Some(Self::Tanh),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Clamp => "clamp",
            Self::Tanh => "tanh",
        }
    }
}

/// The expert's per-coordinate observation mean and std, `obs_dim` values each.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct ObsNormStats {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

/// Folder name of the checkpoint at `env_steps`.
pub fn folder_name(env_steps: u64) -> String {
    format!("step-{env_steps:010}")
}

/// Writes one checkpoint and returns its folder. `files` are (name, bytes).
pub fn write(checkpoints: &Path, manifest: &Manifest, files: &[(String, Vec<u8>)]) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(checkpoints)?;
    let name = folder_name(manifest.env_steps);
    let tmp = checkpoints.join(format!(".{name}.tmp-{}", uuid::Uuid::new_v4().simple()));
    std::fs::create_dir(&tmp)?;
    for (file, bytes) in files {
        std::fs::write(tmp.join(file), bytes)?;
    }
    let json = serde_json::to_vec_pretty(manifest).map_err(std::io::Error::other)?;
    std::fs::write(tmp.join("manifest.json"), json)?;
    std::fs::File::open(&tmp)?.sync_all()?;
    let dest = checkpoints.join(&name);
    if dest.exists() {
        std::fs::remove_dir_all(&dest)?;
    }
    std::fs::rename(&tmp, &dest)?;
    Ok(dest)
}

/// Deletes all but the newest `keep` checkpoint folders and `protect`. Returns the deleted names.
pub fn prune(checkpoints: &Path, keep: usize, protect: Option<&str>) -> std::io::Result<Vec<String>> {
    let mut names: Vec<String> =
        std::fs::read_dir(checkpoints)?.filter_map(|e| e.ok()).filter_map(|e| e.file_name().into_string().ok()).filter(|n| n.starts_with("step-")).collect();
    names.sort();
    let cut = names.len().saturating_sub(keep);
    let doomed: Vec<String> = names.into_iter().take(cut).filter(|n| Some(n.as_str()) != protect).collect();
    for n in &doomed {
        std::fs::remove_dir_all(checkpoints.join(n))?;
    }
    Ok(doomed)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn manifest(step: u64) -> Manifest {
        Manifest {
            job_id: "j".into(),
            env: "E".into(),
            obs_dim: 1,
            act_dim: 1,
            hidden: vec![4],
            env_steps: step,
            updates: step,
            policy_version: 1,
            alpha: 0.2,
            eval_return: None,
            reward: None,
            files: vec![("policy.safetensors".into(), "actor".into())],
        }
    }

    #[test]
    fn majority_success_ranks_first_and_return_decides_the_rest() {
        // A lucky 1-in-10 success does not beat a better return.
        assert!(!outranks((0.1, -60.0), (0.0, -30.0)));
        assert!(outranks((0.0, -30.0), (0.4, -60.0)));
        // Reaching the goal in most episodes beats any return below that, and
        // more often beats less often.
        assert!(outranks((0.5, -40.0), (0.4, -20.0)));
        assert!(outranks((1.0, -35.0), (0.8, -30.0)));
        // Equal success, and envs without one: return decides.
        assert!(outranks((1.0, -30.0), (1.0, -35.0)));
        assert!(outranks((0.0, 3100.0), (0.0, 2900.0)));
        assert!(!outranks((0.0, 2900.0), (0.0, 2900.0)));
    }

    #[test]
    fn writes_complete_folders_and_prunes_all_but_the_best() {
        let dir = tempfile::tempdir().unwrap();
        for step in [100, 200, 300, 400] {
            write(dir.path(), &manifest(step), &[("policy.safetensors".into(), vec![1, 2, 3])]).unwrap();
        }
        let back: Manifest = serde_json::from_slice(&std::fs::read(dir.path().join("step-0000000200/manifest.json")).unwrap()).unwrap();
        assert_eq!(back, manifest(200));
        let gone = prune(dir.path(), 2, Some("step-0000000100")).unwrap();
        assert_eq!(gone, ["step-0000000200"]);
        let mut left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        left.sort();
        assert_eq!(left, ["step-0000000100", "step-0000000300", "step-0000000400"]);
    }
}
