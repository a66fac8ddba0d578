//! Demonstration datasets (docs/algorithms.md §10): one `.npz` per dataset, readable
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

/// A zero-sized element that reads no data: reading an array of it makes
/// ndarray-npy parse the header and hand over the number of values the header
/// declares, before anything is allocated for them.
struct HeaderOnly;

#[derive(Debug)]
struct DeclaredLen(usize);

impl std::fmt::Display for DeclaredLen {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "the header declares {} values", self.0)
    }
}

impl std::error::Error for DeclaredLen {}

impl ndarray_npy::ReadableElement for HeaderOnly {
    fn read_to_end_exact_vec<R: std::io::Read>(_: R, _: &py_literal::Value, len: usize) -> Result<Vec<Self>, ndarray_npy::ReadDataError> {
        Err(ndarray_npy::ReadDataError::ParseData(Box::new(DeclaredLen(len))))
    }
}

/// Refuses a header that declares more values than the file can hold. ndarray-npy
/// allocates the declared length before reading, so a 100-byte file claiming
/// (2^40, 1, 1) would abort the whole server on the failed allocation. Arrays are
/// stored uncompressed (`.npy`, and the `.npz` entries this build can read), so
/// their data is never larger than the file.
fn check_declared<T, E: std::error::Error + 'static>(probe: Result<T, E>, file_bytes: u64, key: &str) -> Result<(), DatasetError> {
    let Err(e) = probe else { return Ok(()) };
    let mut cause: Option<&(dyn std::error::Error + 'static)> = Some(&e);
    while let Some(c) = cause {
        if let Some(&DeclaredLen(len)) = c.downcast_ref::<DeclaredLen>() {
            if len == 0 {
                // Refused here rather than after reading: ndarray-npy panics on an
                // empty shape whose other axes multiply past isize::MAX, e.g. (0, 2^62, 4).
                return Err(DatasetError::Empty(format!("`{key}` holds no values")));
            }
            if (len as u64).saturating_mul(4) > file_bytes {
                return Err(DatasetError::Shape(key.into(), format!("its header declares {len} values, more than a {file_bytes}-byte file holds")));
            }
            return Ok(());
        }
        cause = c.source();
    }
    // The header itself is bad; the real read refuses it the same way, before allocating.
    Ok(())
}

/// Reads user-supplied `(N, T, d)` states from `.npy`, or from `.npz` (key `obs`,
/// or its only array), and checks them. f64 data is converted to f32.
pub fn import_states(path: &Path, obs_dim: u32, env: &str) -> Result<Array3<f32>, DatasetError> {
    let is_npz = path.extension().is_some_and(|e| e == "npz");
    let file_bytes = std::fs::metadata(path)?.len();
    let states: Array3<f32> = if is_npz {
        let mut r = NpzReader::new(std::fs::File::open(path)?).map_err(npz)?;
        let names = r.names().map_err(npz)?;
        // `names` are numpy's (one `.npy` dropped); `by_name` adds it back when needed.
        let key = names.iter().find(|n| *n == "obs").or(if names.len() == 1 { names.first() } else { None });
        let key = key.ok_or_else(|| DatasetError::Shape("obs".into(), format!("the .npz holds {names:?}; name the states array `obs`")))?.clone();
        check_declared(r.by_name::<ndarray::OwnedRepr<HeaderOnly>, ndarray::Ix3>(&key), file_bytes, &key)?;
        r.by_name::<ndarray::OwnedRepr<f32>, ndarray::Ix3>(&key)
            .or_else(|_| r.by_name::<ndarray::OwnedRepr<f64>, ndarray::Ix3>(&key).map(|a| a.mapv(|v| v as f32)))
            .map_err(|e| DatasetError::Shape(key.clone(), format!("expected a float (N, T, d) array: {e}")))?
    } else {
        let read = |p: &Path| -> Result<Array3<f32>, DatasetError> {
            check_declared(<ndarray::Array3<HeaderOnly> as ndarray_npy::ReadNpyExt>::read_npy(std::fs::File::open(p)?), file_bytes, "obs")?;
            let f = std::fs::File::open(p)?;
            match ndarray_npy::ReadNpyExt::read_npy(f) {
                Ok(a) => Ok(a),
                Err(_) => {
                    let a: Array3<f64> = ndarray_npy::ReadNpyExt::read_npy(std::fs::File::open(p)?)
                        .map_err(|e| DatasetError::Shape("obs".into(), format!("expected a float (N, T, d) array: {e}")))?;
                    Ok(a.mapv(|v| v as f32))
                }
            }
        };
        read(path)?
    };
    check_states(&states, obs_dim, env)?;
    Ok(states)
}

/// Lines imported states up with the `.npz`'s actions, when it has an `acts` array
/// `(N, T, a)`. With `T + 1` states per episode (imitation's and Minari's layout, the
/// initial state included) the first is dropped, so the dataset holds `s_1..s_T` as
/// stirl's own files do (docs/algorithms.md §3); the flag says it happened. `T`
/// states beside `T` actions are kept as they are; any other pairing is refused.
pub fn align_with_actions(path: &Path, states: Array3<f32>) -> Result<(Array3<f32>, bool), DatasetError> {
    if path.extension().is_none_or(|e| e != "npz") {
        return Ok((states, false));
    }
    let file_bytes = std::fs::metadata(path)?.len();
    let mut r = NpzReader::new(std::fs::File::open(path)?).map_err(npz)?;
    if !r.names().map_err(npz)?.iter().any(|n| n == "acts") {
        return Ok((states, false));
    }
    check_declared(r.by_name::<ndarray::OwnedRepr<HeaderOnly>, ndarray::Ix3>("acts"), file_bytes, "acts")?;
    let acts = r
        .by_name::<ndarray::OwnedRepr<f32>, ndarray::Ix3>("acts")
        .map(|a| a.dim())
        .or_else(|_| r.by_name::<ndarray::OwnedRepr<f64>, ndarray::Ix3>("acts").map(|a| a.dim()))
        .map_err(|e| DatasetError::Shape("acts".into(), format!("expected a float (N, T, a) array: {e}")))?;
    let (n, t, _) = states.dim();
    if acts.0 != n {
        return Err(DatasetError::Shape("acts".into(), format!("{} episodes beside {n} of `obs`", acts.0)));
    }
    match t.checked_sub(acts.1) {
        Some(0) => Ok((states, false)),
        Some(1) => Ok((states.slice_axis(Axis(1), ndarray::Slice::from(1..)).to_owned(), true)),
        _ => Err(DatasetError::Shape(
            "acts".into(),
            format!("{} steps beside {t} states per episode of `obs`; expected T steps beside T or T + 1 states", acts.1),
        )),
    }
}

/// Reads the optional per-episode true returns `(N,)` of an imported `.npz` (key
/// `returns`), so that IRL jobs on the data can score against the demonstrations
/// (`eval/expert_ratio`, `eval/normalized_score`). A `.npy` holds states only.
pub fn import_returns(path: &Path, episodes: usize) -> Result<Option<Vec<f64>>, DatasetError> {
    if path.extension().is_none_or(|e| e != "npz") {
        return Ok(None);
    }
    let file_bytes = std::fs::metadata(path)?.len();
    let mut r = NpzReader::new(std::fs::File::open(path)?).map_err(npz)?;
    if !r.names().map_err(npz)?.iter().any(|n| n == "returns") {
        return Ok(None);
    }
    check_declared(r.by_name::<ndarray::OwnedRepr<HeaderOnly>, ndarray::Ix1>("returns"), file_bytes, "returns")?;
    let returns: Array1<f64> = r
        .by_name::<ndarray::OwnedRepr<f64>, ndarray::Ix1>("returns")
        .or_else(|_| r.by_name::<ndarray::OwnedRepr<f32>, ndarray::Ix1>("returns").map(|a| a.mapv(f64::from)))
        .map_err(|e| DatasetError::Shape("returns".into(), format!("expected a float (N,) array: {e}")))?;
    if returns.len() != episodes {
        return Err(DatasetError::Shape("returns".into(), format!("{} values for {episodes} episodes of `obs`", returns.len())));
    }
    if let Some(episode) = returns.iter().position(|v| !v.is_finite()) {
        return Err(DatasetError::Shape("returns".into(), format!("episode {episode}'s return is NaN or inf")));
    }
    Ok(Some(returns.to_vec()))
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

    /// An `.npz` of `obs` (1, 3, 2) = 0..6 beside `acts` of `steps` actions per episode.
    fn obs_beside_acts(dir: &Path, episodes: usize, steps: usize) -> (std::path::PathBuf, Array3<f32>) {
        let obs = Array3::from_shape_vec((1, 3, 2), (0..6).map(|v| v as f32).collect()).unwrap();
        let path = dir.join(format!("pair-{episodes}-{steps}.npz"));
        let mut w = NpzWriter::new(std::fs::File::create(&path).unwrap());
        w.add_array("obs", &obs).unwrap();
        w.add_array("acts", &Array3::<f32>::zeros((episodes, steps, 1))).unwrap();
        w.finish().unwrap();
        (path, obs)
    }

    #[test]
    fn states_beside_actions_keep_s1_to_st() {
        let dir = tempfile::tempdir().unwrap();
        // T + 1 = 3 states beside T = 2 actions: the initial state goes.
        let (path, obs) = obs_beside_acts(dir.path(), 1, 2);
        let (kept, dropped) = align_with_actions(&path, obs.clone()).unwrap();
        assert!(dropped);
        assert_eq!(kept.iter().copied().collect::<Vec<_>>(), [2.0, 3.0, 4.0, 5.0]);
        // T states beside T actions stay as they are.
        let (path, obs) = obs_beside_acts(dir.path(), 1, 3);
        assert_eq!(align_with_actions(&path, obs.clone()).unwrap(), (obs, false));
        // Anything else is refused, naming both lengths or both episode counts.
        let (path, obs) = obs_beside_acts(dir.path(), 1, 1);
        let err = align_with_actions(&path, obs).unwrap_err().to_string();
        assert!(err.contains("1 steps beside 3 states per episode"), "{err}");
        let (path, obs) = obs_beside_acts(dir.path(), 2, 2);
        let err = align_with_actions(&path, obs).unwrap_err().to_string();
        assert!(err.contains("2 episodes beside 1"), "{err}");
    }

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
        let data =
            Rollouts { obs, acts: Array3::zeros((1, 2, 1)), rews: Array2::ones((1, 2)), terminated: Array2::zeros((1, 2)), lengths: Array1::from(vec![2]) };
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

    #[test]
    fn imported_returns_are_optional_and_checked() {
        let dir = tempfile::tempdir().unwrap();
        let z = dir.path().join("x.npz");
        let write = |returns: Option<Array1<f64>>| {
            let mut w = NpzWriter::new(std::fs::File::create(&z).unwrap());
            w.add_array("obs", &Array3::<f32>::zeros((2, 3, 4))).unwrap();
            if let Some(r) = returns {
                w.add_array("returns", &r).unwrap();
            }
            w.finish().unwrap();
        };
        write(None);
        assert_eq!(import_returns(&z, 2).unwrap(), None);
        write(Some(Array1::from(vec![-19.5, -21.0])));
        assert_eq!(import_returns(&z, 2).unwrap(), Some(vec![-19.5, -21.0]));
        assert_eq!(import_states(&z, 4, "E").unwrap().dim(), (2, 3, 4));
        write(Some(Array1::from(vec![-19.5])));
        assert_eq!(import_returns(&z, 2).unwrap_err().to_string(), "dataset array `returns` has the wrong shape: 1 values for 2 episodes of `obs`");
        write(Some(Array1::from(vec![-19.5, f64::INFINITY])));
        assert_eq!(import_returns(&z, 2).unwrap_err().to_string(), "dataset array `returns` has the wrong shape: episode 1's return is NaN or inf");
    }

    /// An .npy whose header claims `shape` but which holds only 16 data bytes.
    fn npy_claiming(shape: &str) -> Vec<u8> {
        let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}").into_bytes();
        header.resize(117, b' ');
        header.push(b'\n');
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend((header.len() as u16).to_le_bytes());
        out.extend(header);
        out.extend([0u8; 16]);
        out
    }

    /// A one-entry uncompressed zip, as `np.savez` writes it.
    fn stored_zip(name: &str, data: &[u8]) -> Vec<u8> {
        let mut crc = !0u32;
        for &b in data {
            crc ^= b as u32;
            for _ in 0..8 {
                crc = if crc & 1 != 0 { (crc >> 1) ^ 0xEDB8_8320 } else { crc >> 1 };
            }
        }
        let (crc, size, n) = ((!crc).to_le_bytes(), (data.len() as u32).to_le_bytes(), (name.len() as u16).to_le_bytes());
        let mut local = [&0x0403_4b50u32.to_le_bytes()[..], &[20, 0, 0, 0, 0, 0, 0, 0, 0, 0], &crc, &size, &size, &n, &[0, 0], name.as_bytes(), data].concat();
        let central =
            [&0x0201_4b50u32.to_le_bytes()[..], &[20, 0, 20, 0, 0, 0, 0, 0, 0, 0, 0, 0], &crc, &size, &size, &n, &[0; 12], &[0; 4], name.as_bytes()].concat();
        let end =
            [&0x0605_4b50u32.to_le_bytes()[..], &[0, 0, 0, 0, 1, 0, 1, 0], &(central.len() as u32).to_le_bytes(), &(local.len() as u32).to_le_bytes(), &[0, 0]]
                .concat();
        local.extend(central);
        local.extend(end);
        local
    }

    #[test]
    fn a_header_claiming_more_than_the_file_holds_is_refused_before_allocating() {
        // Found by tests/fuzz_inputs.rs: ndarray-npy allocated the declared 4 TiB and
        // the failed allocation aborted the process (the server, on ImportDataset).
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.npy");
        std::fs::write(&p, npy_claiming("(1099511627776, 1, 1)")).unwrap();
        let err = import_states(&p, 1, "E").unwrap_err().to_string();
        assert!(err.contains("header declares 1099511627776 values, more than a 144-byte file holds"), "{err}");
        let z = dir.path().join("x.npz");
        std::fs::write(&z, stored_zip("obs.npy", &npy_claiming("(1099511627776, 1, 1)"))).unwrap();
        let err = import_states(&z, 1, "E").unwrap_err().to_string();
        assert!(err.contains("header declares 1099511627776 values"), "{err}");
        // Files that hold what their header says still read.
        std::fs::write(&p, npy_claiming("(1, 2, 2)")).unwrap();
        assert_eq!(import_states(&p, 2, "E").unwrap().dim(), (1, 2, 2));
        std::fs::write(&z, stored_zip("obs.npy", &npy_claiming("(1, 2, 2)"))).unwrap();
        assert_eq!(import_states(&z, 2, "E").unwrap().dim(), (1, 2, 2));
    }

    #[test]
    fn an_empty_shape_with_huge_axes_is_refused_without_a_panic() {
        // Found by tests/fuzz_inputs.rs: ndarray-npy panicked on (0, 2^62, 4), whose
        // non-zero axes overflow isize; the import then left its temporary file behind.
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.npy");
        std::fs::write(&p, npy_claiming("(0, 4611686018427387904, 4)")).unwrap();
        assert!(matches!(import_states(&p, 4, "E"), Err(DatasetError::Empty(_))));
    }

    #[test]
    fn a_lone_npz_array_is_found_by_its_numpy_name() {
        // Found by tests/fuzz_inputs.rs: the entry `obs.npy.npy` (numpy's `obs.npy`)
        // was looked up as `obs` and not found, although it is the only array.
        let dir = tempfile::tempdir().unwrap();
        let z = dir.path().join("x.npz");
        std::fs::write(&z, stored_zip("obs.npy.npy", &npy_claiming("(1, 2, 2)"))).unwrap();
        assert_eq!(import_states(&z, 2, "E").unwrap().dim(), (1, 2, 2));
    }
}
