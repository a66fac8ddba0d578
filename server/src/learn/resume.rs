//! What a learner needs to pick a job up again after the server stops or dies:
//! `resume.json` (counters and bookkeeping) and `replay.safetensors` (the newest
//! replay rows), written into every checkpoint folder beside the networks and
//! optimisers (`sac.safetensors`, `irl.safetensors`). A checkpoint folder is
//! renamed into place whole, so a folder with `resume.json` is always complete.

use crate::learn::replay::{ReplayRing, Rows};
use crate::nn::checkpoint_error::CheckpointError;
use crate::nn::weights::{read_safetensors, to_safetensors, WeightsError};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use tch::Tensor;

pub const STATE_FILE: &str = "resume.json";
pub const REPLAY_FILE: &str = "replay.safetensors";
/// Replay rows kept for resuming: the newest part of the buffer, so that a large
/// buffer does not make every checkpoint huge (Hopper rows are 108 bytes).
pub const REPLAY_ROWS: usize = 200_000;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResumeState {
    pub steps: u64,
    /// Rows of `metrics.jsonl` written (and flushed) when the checkpoint was taken.
    pub metrics_rows: u64,
    pub updates: u64,
    pub policy_version: u64,
    pub next_eval_at: u64,
    pub rollouts_requested: u64,
    /// ((success rate, return), folder) of the best checkpoint so far.
    pub best_eval: Option<((f64, f64), String)>,
    pub last_eval: Option<f64>,
    pub last_success_rate: Option<f64>,
    pub recent_returns: Vec<f64>,
    /// IRL jobs: iterations done, and the random policy's returns.
    pub irl_iteration: u32,
    pub random_returns: Vec<f64>,
}

/// The newest checkpoint folder of a run that can be resumed from.
pub fn latest(run_dir: &Path) -> Option<PathBuf> {
    let mut folders: Vec<PathBuf> = std::fs::read_dir(run_dir.join("checkpoints"))
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("step-")) && p.join(STATE_FILE).is_file())
        .collect();
    folders.sort();
    folders.pop()
}

pub fn read_state(folder: &Path) -> Result<ResumeState, CheckpointError> {
    let path = folder.join(STATE_FILE);
    let bytes = std::fs::read(&path).map_err(|e| CheckpointError::file(&path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| CheckpointError::file(&path, e))
}

/// The two files to add to a checkpoint folder: `STATE_FILE` and `REPLAY_FILE`.
pub fn files(state: &ResumeState, ring: &ReplayRing) -> Result<[(String, Vec<u8>); 2], WeightsError> {
    let rows = ring.newest(REPLAY_ROWS);
    let tensors = [("obs", rows.obs), ("actions", rows.actions), ("rewards", rows.rewards), ("next_obs", rows.next_obs), ("terminated", rows.terminated)];
    let named: Vec<(String, Tensor)> = tensors.into_iter().map(|(n, t)| (n.to_string(), t)).collect();
    Ok([
        (STATE_FILE.to_string(), serde_json::to_vec_pretty(state).expect("a ResumeState serialises: plain numbers and strings")),
        (REPLAY_FILE.to_string(), to_safetensors(&named, None)?),
    ])
}

/// Pushes the saved replay rows back into an empty ring.
pub fn restore_replay(folder: &Path, ring: &mut ReplayRing) -> Result<usize, CheckpointError> {
    let path = folder.join(REPLAY_FILE);
    let saved = read_safetensors(&path)?;
    let column = |name: &str| -> Result<Vec<f32>, CheckpointError> {
        let t = saved.get(name).ok_or_else(|| CheckpointError::file(&path, format!("lacks `{name}`")))?;
        Vec::<f32>::try_from(t.flatten(0, -1)).map_err(|e| CheckpointError::file(&path, format!("`{name}`: {e}")))
    };
    let (obs, actions, rewards, next_obs, terminated) = (column("obs")?, column("actions")?, column("rewards")?, column("next_obs")?, column("terminated")?);
    let n = rewards.len();
    if obs.len() != n * ring.obs_dim() || actions.len() != n * ring.act_dim() || next_obs.len() != obs.len() || terminated.len() != n {
        return Err(CheckpointError::file(&path, "the saved rows do not match the env's widths"));
    }
    ring.push(&Rows { obs: &obs, actions: &actions, rewards: &rewards, next_obs: &next_obs, terminated: &terminated });
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replay_and_state_round_trip_through_a_folder() {
        let mut ring = ReplayRing::new(4, 2, 1);
        for v in 0..6 {
            let v = v as f32;
            ring.push(&Rows { obs: &[v, -v], actions: &[v / 2.0], rewards: &[v], next_obs: &[v + 1.0, -v - 1.0], terminated: &[(v == 5.0) as u8 as f32] });
        }
        let state = ResumeState {
            steps: 6,
            metrics_rows: 12,
            updates: 3,
            policy_version: 2,
            next_eval_at: 10,
            rollouts_requested: 1,
            best_eval: Some(((1.0, -3.5), "step-0000000004".into())),
            last_eval: Some(-3.5),
            last_success_rate: Some(1.0),
            recent_returns: vec![-1.0, -2.0],
            irl_iteration: 4,
            random_returns: vec![-50.0],
        };
        let dir = tempfile::tempdir().unwrap();
        let folder = dir.path().join("checkpoints/step-0000000006");
        std::fs::create_dir_all(&folder).unwrap();
        for (name, bytes) in files(&state, &ring).unwrap() {
            std::fs::write(folder.join(name), bytes).unwrap();
        }
        assert_eq!(read_state(&folder).unwrap(), state);
        assert_eq!(latest(dir.path()), Some(folder.clone()));

        let mut back = ReplayRing::new(10, 2, 1);
        assert_eq!(restore_replay(&folder, &mut back).unwrap(), 4);
        let rows = back.newest(10);
        assert_eq!(Vec::<f32>::try_from(&rows.rewards).unwrap(), [2.0, 3.0, 4.0, 5.0]);
        assert_eq!(Vec::<f32>::try_from(&rows.terminated).unwrap(), [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(Vec::<f32>::try_from(rows.obs.flatten(0, -1)).unwrap(), [2.0, -2.0, 3.0, -3.0, 4.0, -4.0, 5.0, -5.0]);

        let mut narrow = ReplayRing::new(10, 3, 1);
        let err = restore_replay(&folder, &mut narrow).unwrap_err().to_string();
        assert_eq!(err, format!("{}: the saved rows do not match the env's widths", folder.join(REPLAY_FILE).display()));
    }
}
