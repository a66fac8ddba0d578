//! A learned reward checkpoint used frozen by a transfer job (docs/algorithms.md §9):
//! finding it, checking it fits the target env, and scoring states with it.

use crate::irl::nets::{RewardNet, RewardShape};
use crate::irl::obs_norm::{maybe_apply, ObsNorm};
use crate::nn::checkpoint_error::CheckpointError;
use crate::spec::SpecError;
use crate::store::checkpoint::{Manifest, RewardManifest};
use std::path::{Path, PathBuf};
use tch::{nn, Device, Tensor};

pub const REWARD_FILE: &str = "reward.safetensors";

/// A reward checkpoint on disk: its folder and manifest.
pub struct RewardCheckpoint {
    pub dir: PathBuf,
    pub manifest: Manifest,
    pub reward: RewardManifest,
}

impl RewardCheckpoint {
    /// Reads the manifest of the checkpoint folder `dir` that `reference` named.
    pub fn read(dir: PathBuf, reference: &str) -> Result<Self, SpecError> {
        let manifest: Manifest = std::fs::read(dir.join("manifest.json"))
            .map_err(|e| e.to_string())
            .and_then(|b| serde_json::from_slice(&b).map_err(|e| e.to_string()))
            .map_err(|e| refuse(format!("`{reference}`: unreadable manifest.json: {e}")))?;
        let reward = manifest.reward.clone().ok_or_else(|| refuse(format!("`{reference}`: the checkpoint's manifest describes no learned reward")))?;
        Ok(Self { dir, manifest, reward })
    }
}

/// The family an env id belongs to, for the transfer check: the id without its
/// namespace, version and variant suffix. `stirl/PointMazeIV-v0` → `PointMaze`,
/// `stirl/AntBroken2-v0` and `Ant-v5` → `Ant`.
pub fn env_family(id: &str) -> &str {
    let name = id.rsplit('/').next().unwrap_or(id);
    let name = name.rsplit_once("-v").filter(|(_, v)| v.chars().all(|c| c.is_ascii_digit())).map_or(name, |(n, _)| n);
    if let Some(base) = name.strip_prefix("PointMaze") {
        if base.chars().all(|c| matches!(c, 'I' | 'V')) {
            return "PointMaze";
        }
    }
    match name.find("Broken") {
        Some(i) if name[i + 6..].chars().all(|c| c.is_ascii_digit()) => &name[..i],
        _ => name,
    }
}

/// A problem of the spec's `reward.checkpoint`.
pub fn refuse(problem: String) -> SpecError {
    SpecError { field: "reward.checkpoint".into(), problem }
}

/// Refuses a reward that cannot apply to `env` with `obs_dim` observations.
pub fn check_fits(ckpt: &RewardCheckpoint, reference: &str, env: &str, obs_dim: u32) -> Result<(), SpecError> {
    let source = &ckpt.manifest.env;
    if ckpt.manifest.obs_dim != obs_dim {
        return Err(refuse(format!(
            "`{reference}` scores {}-wide observations (learned on `{source}`), but `{env}` observes {obs_dim}",
            ckpt.manifest.obs_dim
        )));
    }
    if env_family(source) != env_family(env) {
        return Err(refuse(format!(
            "`{reference}` was learned on `{source}` ({} family); it does not apply to `{env}` ({} family)",
            env_family(source),
            env_family(env)
        )));
    }
    Ok(())
}

/// The frozen `r_θ`, on the learner's device, with the observation
/// normalisation it was learned with.
pub struct FrozenReward {
    _vs: nn::VarStore,
    net: RewardNet,
    norm: Option<ObsNorm>,
}

impl FrozenReward {
    pub fn load(ckpt: &RewardCheckpoint, device: Device) -> Result<Self, CheckpointError> {
        let obs_dim = ckpt.manifest.obs_dim;
        let manifest = ckpt.dir.join("manifest.json");
        let norm = ObsNorm::for_reward(&ckpt.reward, obs_dim, device).map_err(|e| CheckpointError::file(&manifest, e))?;
        if let Some(bad) = ckpt.reward.inputs.iter().flatten().find(|&&k| k >= obs_dim) {
            return Err(CheckpointError::file(&manifest, format!("reward input {bad} is past the {obs_dim}-wide observation")));
        }
        Ok(Self { norm, ..Self::from_file(&ckpt.dir.join(REWARD_FILE), obs_dim as i64, &RewardShape::of(&ckpt.reward), device)? })
    }

    fn from_file(path: &Path, obs_dim: i64, shape: &RewardShape, device: Device) -> Result<Self, CheckpointError> {
        let mut vs = nn::VarStore::new(device);
        let net = RewardNet::new(&vs.root(), obs_dim, shape);
        vs.load(path).map_err(|e| CheckpointError::file(path, format!("cannot load the reward: {e}")))?;
        vs.freeze();
        Ok(Self { _vs: vs, net, norm: None })
    }

    /// `r_θ(s)` of `[n, d]` states, shape `[n]`.
    pub fn score(&self, obs: &Tensor) -> Tensor {
        tch::no_grad(|| self.net.forward(&maybe_apply(self.norm.as_ref(), obs)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::weights::to_safetensors;
    use crate::store::checkpoint::RewardBound;

    #[test]
    fn families_ignore_namespace_version_and_variant() {
        assert_eq!(env_family("stirl/PointMaze-v0"), "PointMaze");
        assert_eq!(env_family("stirl/PointMazeIV-v0"), "PointMaze");
        assert_eq!(env_family("stirl/PointMazeIII-v0"), "PointMaze");
        assert_eq!(env_family("stirl/AntBroken2-v0"), "Ant");
        assert_eq!(env_family("Ant-v5"), "Ant");
        assert_eq!(env_family("Hopper-v5"), "Hopper");
        assert_ne!(env_family("Walker2d-v5"), env_family("Hopper-v5"));
    }

    #[test]
    fn a_loaded_reward_scores_like_the_network_it_was_saved_from() {
        let vs = nn::VarStore::new(Device::Cpu);
        let shape = RewardShape { hidden: 8, bound: RewardBound::Clamp, inputs: None };
        let net = RewardNet::new(&vs.root(), 3, &shape);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(REWARD_FILE);
        let named: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
        std::fs::write(&path, to_safetensors(&named, None).unwrap()).unwrap();
        let frozen = FrozenReward::from_file(&path, 3, &shape, Device::Cpu).unwrap();
        let obs = Tensor::from_slice(&[0.1f32, -0.2, 0.3, 1.0, 2.0, -3.0]).view([2, 3]);
        let want = tch::no_grad(|| net.forward(&obs));
        assert!(frozen.score(&obs).allclose(&want, 0.0, 0.0, false));
        assert!(FrozenReward::from_file(&path, 4, &shape, Device::Cpu).is_err(), "a wrong width must not load");
    }

    /// A reward learned on normalised states scores `r_θ((s - mean) / std)`, with
    /// the statistics its manifest carries; statistics of the wrong width refuse to load.
    #[test]
    fn a_normalised_reward_scores_the_states_it_was_learned_on() {
        use crate::store::checkpoint::ObsNormStats;
        let vs = nn::VarStore::new(Device::Cpu);
        let net = RewardNet::new(&vs.root(), 2, &RewardShape { hidden: 8, bound: RewardBound::Tanh, inputs: None });
        let dir = tempfile::tempdir().unwrap();
        let named: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
        std::fs::write(dir.path().join(REWARD_FILE), to_safetensors(&named, None).unwrap()).unwrap();
        let stats = ObsNormStats { mean: vec![1.0, -2.0], std: vec![0.5, 4.0] };
        let reward = RewardManifest {
            algorithm: "st-irl".into(),
            hidden: 8,
            dataset: "d-1".into(),
            expert_trajs: 1,
            iteration: 3,
            bound: RewardBound::Tanh,
            inputs: None,
            obs_norm: Some(stats),
        };
        let manifest = Manifest {
            job_id: "j-1".into(),
            env: "stirl/PointMaze-v0".into(),
            obs_dim: 2,
            act_dim: 2,
            hidden: vec![8],
            env_steps: 1,
            updates: 0,
            policy_version: 0,
            alpha: 0.2,
            eval_return: None,
            reward: Some(reward.clone()),
            files: vec![],
        };
        let ckpt = RewardCheckpoint { dir: dir.path().to_path_buf(), manifest, reward };
        let frozen = FrozenReward::load(&ckpt, Device::Cpu).unwrap();
        // (2, 2) normalises to ((2-1)/0.5, (2+2)/4) = (2, 1).
        let got = frozen.score(&Tensor::from_slice(&[2.0f32, 2.0]).view([1, 2]));
        let want = tch::no_grad(|| net.forward(&Tensor::from_slice(&[2.0f32, 1.0]).view([1, 2])));
        assert!(got.allclose(&want, 1e-6, 1e-6, false), "{got:?} vs {want:?}");

        let mut narrow = ckpt;
        narrow.reward.obs_norm = Some(ObsNormStats { mean: vec![0.0], std: vec![1.0] });
        let err = FrozenReward::load(&narrow, Device::Cpu).err().unwrap().to_string();
        assert!(err.ends_with("manifest.json: obs_norm holds 1 means and 1 stds for 2-wide observations"), "{err}");
    }
}
