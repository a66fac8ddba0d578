//! An IRL checkpoint's learned reward `r_θ(s)`, loaded here with the server's own
//! reward network code (docs/algorithms.md §6) and scored on the CPU: shared by
//! `stirl reward-report` and `stirl plot-maze --reward-heatmap`.

use crate::{download_artifact, Client};
use anyhow::Context;
use stirl_server::irl::nets::{RewardNet, RewardShape};
use stirl_server::irl::obs_norm::{maybe_apply, ObsNorm};
use stirl_server::store::checkpoint::{Manifest, RewardManifest};
use tch::{nn, Device, Tensor};

/// Loads `reward.safetensors` into the reward network of docs/algorithms.md §6.
pub fn load_reward(bytes: &[u8], obs_dim: i64, shape: &RewardShape) -> anyhow::Result<(nn::VarStore, RewardNet)> {
    let vs = nn::VarStore::new(Device::Cpu);
    let net = RewardNet::new(&vs.root(), obs_dim, shape);
    let tensors = stirl_server::nn::weights::from_safetensors(bytes).context("reward.safetensors")?;
    let vars = vs.variables();
    if let Some(extra) = tensors.keys().find(|k| !vars.contains_key(*k)) {
        anyhow::bail!("reward.safetensors holds `{extra}`, which the reward network (fc1, fc2, fc3) does not have");
    }
    for (name, var) in vars {
        let t = tensors.get(&name).with_context(|| format!("reward.safetensors has no `{name}`"))?;
        anyhow::ensure!(
            t.size() == var.size(),
            "reward.safetensors: `{name}` is {:?}, expected {:?} (obs_dim {obs_dim}, hidden {})",
            t.size(),
            var.size(),
            shape.hidden
        );
        let mut var = var;
        tch::no_grad(|| var.copy_(t));
    }
    Ok((vs, net))
}

/// `r_θ` of `M × d` flattened states, normalised first with `norm` when the
/// reward was learned on normalised states.
pub fn score(net: &RewardNet, norm: Option<&ObsNorm>, states: &[f32], obs_dim: usize) -> anyhow::Result<Vec<f64>> {
    if states.is_empty() {
        return Ok(vec![]);
    }
    let x = Tensor::from_slice(states).view([(states.len() / obs_dim) as i64, obs_dim as i64]);
    let out = tch::no_grad(|| net.forward(&maybe_apply(norm, &x)));
    Ok(Vec::<f32>::try_from(&out).context("reading r_θ")?.into_iter().map(f64::from).collect())
}

/// A checkpoint's reward, ready to score.
pub struct LearnedReward {
    pub manifest: Manifest,
    pub reward: RewardManifest,
    /// Owns `net`'s weights.
    pub vs: nn::VarStore,
    pub net: RewardNet,
    pub norm: Option<ObsNorm>,
}

impl LearnedReward {
    /// `r_θ` of `M × obs_dim` flattened states.
    pub fn score(&self, states: &[f32]) -> anyhow::Result<Vec<f64>> {
        score(&self.net, self.norm.as_ref(), states, self.manifest.obs_dim as usize)
    }
}

/// Downloads `checkpoints/<checkpoint>/{manifest.json, reward.safetensors}` of
/// `job_id` (the `DownloadArtifact` RPC) and loads the reward.
pub async fn fetch(client: &mut Client, job_id: &str, checkpoint: &str) -> anyhow::Result<LearnedReward> {
    let manifest: Manifest =
        serde_json::from_slice(&download_artifact(client, job_id, &format!("checkpoints/{checkpoint}/manifest.json")).await?).context("manifest.json")?;
    let reward = manifest.reward.clone().with_context(|| format!("checkpoint {checkpoint} has no reward section in its manifest"))?;
    let bytes = download_artifact(client, job_id, &format!("checkpoints/{checkpoint}/reward.safetensors")).await?;
    let (vs, net) = load_reward(&bytes, manifest.obs_dim as i64, &stirl_server::irl::nets::RewardShape::of(&reward))?;
    let norm = ObsNorm::for_reward(&reward, manifest.obs_dim, Device::Cpu).map_err(|e| anyhow::anyhow!("checkpoint {checkpoint}: {e}"))?;
    Ok(LearnedReward { manifest, reward, vs, net, norm })
}

#[cfg(test)]
mod tests {
    use super::*;
    use stirl_server::store::checkpoint::RewardBound;

    #[test]
    fn a_saved_reward_net_loads_and_scores_like_the_original() {
        let vs = nn::VarStore::new(Device::Cpu);
        let shape = |hidden| RewardShape { hidden, bound: RewardBound::Tanh, inputs: None };
        let net = RewardNet::new(&vs.root(), 3, &shape(8));
        let named: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
        let bytes = stirl_server::nn::weights::to_safetensors(&named, None).unwrap();
        let (_vs2, loaded) = load_reward(&bytes, 3, &shape(8)).unwrap();
        let states = [0.1f32, -0.2, 0.3, 1.0, 2.0, -3.0];
        let want: Vec<f64> =
            Vec::<f32>::try_from(&tch::no_grad(|| net.forward(&Tensor::from_slice(&states).view([2, 3])))).unwrap().into_iter().map(f64::from).collect();
        assert_eq!(score(&loaded, None, &states, 3).unwrap(), want);
        // A reward learned on normalised states is scored on normalised states.
        let stats = stirl_server::store::checkpoint::ObsNormStats { mean: vec![0.1, 0.0, 1.0], std: vec![0.5, 2.0, 4.0] };
        let norm = ObsNorm::from_stats(&stats, 3, Device::Cpu).unwrap();
        let by_hand = [0.0f32, -0.1, -0.175, 1.8, 1.0, -1.0];
        let want: Vec<f64> =
            Vec::<f32>::try_from(&tch::no_grad(|| net.forward(&Tensor::from_slice(&by_hand).view([2, 3])))).unwrap().into_iter().map(f64::from).collect();
        let got = score(&loaded, Some(&norm), &states, 3).unwrap();
        assert!(got.iter().zip(&want).all(|(g, w)| (g - w).abs() < 1e-6), "{got:?} vs {want:?}");
        let err = load_reward(&bytes, 3, &shape(16)).err().unwrap().to_string();
        assert!(
            err.contains("expected [16, 3]") || err.contains("expected [16, 16]") || err.contains("expected [1, 16]") || err.contains("expected [16]"),
            "{err}"
        );
    }
}
