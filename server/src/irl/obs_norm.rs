//! Observation normalisation with the expert's per-coordinate mean and std
//! (`irl.normalize_obs`): the input transform of the adversarial discriminator
//! (docs/algorithms.md §5) and, when a job asks for it, of `r_θ` and the critic. A
//! learned reward stores its statistics in the checkpoint manifest (§6), so a
//! transfer job or a PyTorch user scores `r_θ((s - mean) / std)` as it was learned.

use crate::store::checkpoint::{ObsNormStats, RewardManifest};
use tch::{Device, Kind, Tensor};

/// Statistics that do not fit the observations they are to normalise.
#[derive(Debug, thiserror::Error)]
#[error("obs_norm holds {means} means and {stds} stds for {obs_dim}-wide observations")]
pub struct ObsNormWidth {
    pub means: usize,
    pub stds: usize,
    pub obs_dim: u32,
}

/// Floor on a coordinate's std: a coordinate the expert never moves would divide by zero.
const MIN_STD: f64 = 1e-6;

pub struct ObsNorm {
    mean: Tensor,
    std: Tensor,
}

impl ObsNorm {
    /// The statistics of `[M, d]` expert states.
    pub fn from_expert(flat: &Tensor) -> Self {
        let flat = flat.to_kind(Kind::Float);
        Self { mean: flat.mean_dim(0, false, Kind::Float), std: flat.std_dim(0, false, false).clamp_min(MIN_STD) }
    }

    /// Statistics read back from a checkpoint manifest, for `obs_dim`-wide observations.
    pub fn from_stats(stats: &ObsNormStats, obs_dim: u32, device: Device) -> Result<Self, ObsNormWidth> {
        if stats.mean.len() != obs_dim as usize || stats.std.len() != obs_dim as usize {
            return Err(ObsNormWidth { means: stats.mean.len(), stds: stats.std.len(), obs_dim });
        }
        let tensor = |v: &[f32]| Tensor::from_slice(v).to_device(device);
        Ok(Self { mean: tensor(&stats.mean), std: tensor(&stats.std).clamp_min(MIN_STD) })
    }

    /// The normalisation a learned reward's manifest asks for, if any.
    pub fn for_reward(reward: &RewardManifest, obs_dim: u32, device: Device) -> Result<Option<Self>, ObsNormWidth> {
        reward.obs_norm.as_ref().map(|s| Self::from_stats(s, obs_dim, device)).transpose()
    }

    pub fn stats(&self) -> ObsNormStats {
        let values = |t: &Tensor| Vec::<f32>::try_from(&t.to_device(Device::Cpu)).unwrap_or_default();
        ObsNormStats { mean: values(&self.mean), std: values(&self.std) }
    }

    /// `(obs - mean) / std` of `[.., d]` states.
    pub fn apply(&self, obs: &Tensor) -> Tensor {
        (obs - &self.mean) / &self.std
    }
}

/// `obs` through `norm` when there is one, as it is otherwise.
pub fn maybe_apply(norm: Option<&ObsNorm>, obs: &Tensor) -> Tensor {
    match norm {
        Some(n) => n.apply(obs),
        None => obs.shallow_clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalises_each_coordinate_with_the_population_std_and_floors_a_constant_one() {
        // Coordinate 0: 1, 3 → mean 2, population std 1. Coordinate 1: constant 5.
        let flat = Tensor::from_slice(&[1.0f32, 5.0, 3.0, 5.0]).view([2, 2]);
        let norm = ObsNorm::from_expert(&flat);
        assert_eq!(norm.stats(), ObsNormStats { mean: vec![2.0, 5.0], std: vec![1.0, MIN_STD as f32] });
        let out = Vec::<f32>::try_from(norm.apply(&Tensor::from_slice(&[4.0f32, 5.0]).view([1, 2])).flatten(0, 1)).unwrap();
        assert_eq!(out, vec![2.0, 0.0]);
    }

    #[test]
    fn statistics_round_trip_through_a_manifest() {
        let flat = Tensor::from_slice(&[0.5f32, -1.0, 2.5, 3.0, 1.0, 0.0]).view([3, 2]);
        let norm = ObsNorm::from_expert(&flat);
        let back = ObsNorm::from_stats(&norm.stats(), 2, Device::Cpu).unwrap();
        let probe = Tensor::from_slice(&[0.1f32, 0.2]).view([1, 2]);
        assert!(norm.apply(&probe).allclose(&back.apply(&probe), 0.0, 0.0, false));
        assert!(maybe_apply(None, &probe).equal(&probe));
        let err = ObsNorm::from_stats(&norm.stats(), 3, Device::Cpu).err().unwrap();
        assert_eq!(err.to_string(), "obs_norm holds 2 means and 2 stds for 3-wide observations");
    }
}
