//! Demonstration datasets (ALGORITHMS.md §10): one `.npz` per dataset, readable
//! with plain numpy, plus a JSON sidecar with its metadata.
//!
//! Arrays: `obs (N, T+1, d)`, `acts (N, T, k)`, `rews (N, T)`, `terminated (N, T)`
//! and `lengths (N)`. State-only datasets (imported f-IRL style data) hold just
//! `obs`, as `(N, T, d)` states `s_1..s_T`.

use ndarray::{Array1, Array2, Array3, Axis};
use ndarray_npy::{NpzReader, NpzWriter};
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct DatasetMeta {
    pub id: String,
    pub env: String,
    pub horizon: u32,
    pub episodes: u32,
    pub obs_dim: u32,
    /// 0 for state-only data.
    pub act_dim: u32,
    pub returns: Vec<f64>,
    pub mean_return: Option<f64>,
    /// Where the data came from: `job <id> checkpoint <name>` or `imported from <file>`.
    pub source: String,
    pub seed: Option<u64>,
    pub state_only: bool,
    /// Fraction of episodes that ended in success, for envs that report it.
    #[serde(default)]
    pub success_rate: Option<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("dataset file: {0}")]
    Io(#[from] std::io::Error),
    #[error("dataset file: {0}")]
    Npz(String),
    #[error("dataset is empty: {0}")]
    Empty(String),
    #[error("dataset holds a non-finite value (NaN or inf) in `{array}` at episode {episode}, step {step}")]
    NonFinite { array: String, episode: usize, step: usize },
    #[error("dataset observation width {got} does not match {env}'s obs_dim {want}")]
    ObsWidth { got: usize, want: u32, env: String },
    #[error("dataset array `{0}` has the wrong shape: {1}")]
    Shape(String, String),
}

fn npz<E: std::fmt::Display>(e: E) -> DatasetError {
    DatasetError::Npz(e.to_string())
}

/// Full rollouts, as a `collect` job writes them.
pub struct Rollouts {
    pub obs: Array3<f32>,
    pub acts: Array3<f32>,
    pub rews: Array2<f32>,
    pub terminated: Array2<u8>,
    pub lengths: Array1<u32>,
}

/// Writes the `.npz` and its `.json` sidecar, each atomically.
pub fn write(dir: &Path, meta: &DatasetMeta, data: &Rollouts) -> Result<(), DatasetError> {
    std::fs::create_dir_all(dir)?;
    let tmp = dir.join(format!(".{}.npz.tmp", meta.id));
    {
        let mut w = NpzWriter::new(std::fs::File::create(&tmp)?);
        w.add_array("obs", &data.obs).map_err(npz)?;
        w.add_array("acts", &data.acts).map_err(npz)?;
        w.add_array("rews", &data.rews).map_err(npz)?;
        w.add_array("terminated", &data.terminated).map_err(npz)?;
        w.add_array("lengths", &data.lengths).map_err(npz)?;
        w.finish().map_err(npz)?.sync_all()?;
    }
    std::fs::rename(&tmp, dir.join(format!("{}.npz", meta.id)))?;
    write_meta(dir, meta)
}

pub fn write_meta(dir: &Path, meta: &DatasetMeta) -> Result<(), DatasetError> {
    let json = serde_json::to_vec_pretty(meta).map_err(std::io::Error::other)?;
    crate::store::atomic::write_atomic(&dir.join(format!("{}.json", meta.id)), &json)?;
    Ok(())
}

pub fn read_meta(dir: &Path, id: &str) -> Result<DatasetMeta, DatasetError> {
    let bytes = std::fs::read(dir.join(format!("{id}.json")))?;
    serde_json::from_slice(&bytes).map_err(npz)
}

/// Expert states for IRL, `(N, T, d)`: `s_1..s_T` (the first state dropped, §3).
pub fn read_states(dir: &Path, meta: &DatasetMeta) -> Result<Array3<f32>, DatasetError> {
    let mut r = NpzReader::new(std::fs::File::open(dir.join(format!("{}.npz", meta.id)))?).map_err(npz)?;
    let obs: Array3<f32> = r.by_name("obs").map_err(npz)?;
    if meta.state_only {
        return Ok(obs);
    }
    // Drop s_0 without ndarray's `s!` macro, which expands to unsafe code.
    let (n, t1, d) = obs.dim();
    let states = obs.axis_iter(Axis(0)).flat_map(|ep| ep.axis_iter(Axis(0)).skip(1).flat_map(|row| row.to_vec()).collect::<Vec<_>>()).collect();
    Array3::from_shape_vec((n, t1.saturating_sub(1), d), states).map_err(npz)
}

/// Reads user-supplied `(N, T, d)` states from `.npy`, or from `.npz` (key `obs`,
/// or its only array), and checks them. f64 data is converted to f32.
pub fn import_states(path: &Path, obs_dim: u32, env: &str) -> Result<Array3<f32>, DatasetError> {
    let is_npz = path.extension().is_some_and(|e| e == "npz");
    let states: Array3<f32> = if is_npz {
        let mut r = NpzReader::new(std::fs::File::open(path)?).map_err(npz)?;
        let names = r.names().map_err(npz)?;
        let key = names.iter().find(|n| n.trim_end_matches(".npy") == "obs").or(if names.len() == 1 { names.first() } else { None });
        let key = key.ok_or_else(|| DatasetError::Shape("obs".into(), format!("the .npz holds {names:?}; name the states array `obs`")))?.clone();
        let key = key.trim_end_matches(".npy").to_string();
        r.by_name::<ndarray::OwnedRepr<f32>, ndarray::Ix3>(&key).or_else(|_| r.by_name::<ndarray::OwnedRepr<f64>, ndarray::Ix3>(&key).map(|a| a.mapv(|v| v as f32))).map_err(|e| DatasetError::Shape(key.clone(), format!("expected a float (N, T, d) array: {e}")))?
    } else {
        let read = |p: &Path| -> Result<Array3<f32>, DatasetError> {
            let f = std::fs::File::open(p)?;
            match ndarray_npy::ReadNpyExt::read_npy(f) {
                Ok(a) => Ok(a),
                Err(_) => {
                    let a: Array3<f64> = ndarray_npy::ReadNpyExt::read_npy(std::fs::File::open(p)?).map_err(|e| DatasetError::Shape("obs".into(), format!("expected a float (N, T, d) array: {e}")))?;
                    Ok(a.mapv(|v| v as f32))
                }
            }
        };
        read(path)?
    };
    check_states(&states, obs_dim, env)?;
    Ok(states)
}

pub fn check_states(states: &Array3<f32>, obs_dim: u32, env: &str) -> Result<(), DatasetError> {
    let (n, t, d) = states.dim();
    if n == 0 || t == 0 {
        return Err(DatasetError::Empty(format!("shape ({n}, {t}, {d})")));
    }
    if d != obs_dim as usize {
        return Err(DatasetError::ObsWidth { got: d, want: obs_dim, env: env.to_string() });
    }
    for (episode, ep) in states.axis_iter(Axis(0)).enumerate() {
        if let Some(step) = ep.axis_iter(Axis(0)).position(|row| row.iter().any(|v| !v.is_finite())) {
            return Err(DatasetError::NonFinite { array: "obs".into(), episode, step });
        }
    }
    Ok(())
}

/// Writes imported states as a state-only dataset.
pub fn write_states(dir: &Path, meta: &DatasetMeta, states: &Array3<f32>) -> Result<(), DatasetError> {
    std::fs::create_dir_all(dir)?;
    let tmp = dir.join(format!(".{}.npz.tmp", meta.id));
    {
        let mut w = NpzWriter::new(std::fs::File::create(&tmp)?);
        w.add_array("obs", states).map_err(npz)?;
        w.finish().map_err(npz)?.sync_all()?;
    }
    std::fs::rename(&tmp, dir.join(format!("{}.npz", meta.id)))?;
    write_meta(dir, meta)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta(id: &str, state_only: bool) -> DatasetMeta {
        DatasetMeta {
            id: id.into(),
            env: "E".into(),
            horizon: 2,
            episodes: 1,
            obs_dim: 2,
            act_dim: if state_only { 0 } else { 1 },
            returns: vec![1.0],
            mean_return: Some(1.0),
            source: "test".into(),
            seed: None,
            state_only,
            success_rate: None,
        }
    }

    #[test]
    fn rollouts_round_trip_and_drop_the_first_state() {
        let dir = tempfile::tempdir().unwrap();
        let obs = Array3::from_shape_vec((1, 3, 2), vec![0.0, 0.0, 1.0, 1.0, 2.0, 2.0]).unwrap();
        let data = Rollouts {
            obs,
            acts: Array3::zeros((1, 2, 1)),
            rews: Array2::ones((1, 2)),
            terminated: Array2::zeros((1, 2)),
            lengths: Array1::from(vec![2]),
        };
        write(dir.path(), &meta("d1", false), &data).unwrap();
        let m = read_meta(dir.path(), "d1").unwrap();
        assert_eq!(m, meta("d1", false));
        let s = read_states(dir.path(), &m).unwrap();
        assert_eq!(s.dim(), (1, 2, 2));
        assert_eq!(s[[0, 0, 0]], 1.0);
    }

    #[test]
    fn imports_are_checked() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.npy");
        let mut bad = Array3::<f64>::zeros((2, 3, 4));
        ndarray_npy::WriteNpyExt::write_npy(&bad, std::fs::File::create(&p).unwrap()).unwrap();
        assert_eq!(import_states(&p, 4, "E").unwrap().dim(), (2, 3, 4));
        assert_eq!(import_states(&p, 5, "E").unwrap_err().to_string(), "dataset observation width 4 does not match E's obs_dim 5");
        bad[[1, 2, 0]] = f64::NAN;
        ndarray_npy::WriteNpyExt::write_npy(&bad, std::fs::File::create(&p).unwrap()).unwrap();
        assert_eq!(import_states(&p, 4, "E").unwrap_err().to_string(), "dataset holds a non-finite value (NaN or inf) in `obs` at episode 1, step 2");
        let empty = Array3::<f32>::zeros((0, 3, 4));
        ndarray_npy::WriteNpyExt::write_npy(&empty, std::fs::File::create(&p).unwrap()).unwrap();
        assert!(matches!(import_states(&p, 4, "E"), Err(DatasetError::Empty(_))));
    }
}
