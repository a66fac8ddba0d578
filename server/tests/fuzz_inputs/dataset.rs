//! Dataset import: the properties and strategies of this target (see the crate docs).

use super::*;

mod dataset_fuzz {
    use super::*;

    /// numpy dtypes: the four the import reads, and some it must refuse.
    pub const DTYPES: &[&str] = &["<f4", ">f4", "<f8", ">f8", "<f2", "<i4", "<i8", "|u1", "|b1", "<c8", "<U4", "|O", "f4", "=f8", "float32"];

    pub fn is_float(d: &str) -> Option<(usize, bool)> {
        match d {
            "<f4" => Some((4, false)),
            ">f4" => Some((4, true)),
            "<f8" => Some((8, false)),
            ">f8" => Some((8, true)),
            _ => None,
        }
    }

    /// One .npy file, as numpy writes it (header padded to 64 bytes).
    pub fn npy(descr: &str, fortran: bool, shape: &[u64], payload: &[u8], version: u8) -> Vec<u8> {
        let dims = match shape {
            [d] => format!("({d},)"),
            s => format!("({})", s.iter().map(u64::to_string).collect::<Vec<_>>().join(", ")),
        };
        let dict = format!("{{'descr': '{descr}', 'fortran_order': {}, 'shape': {dims}, }}", if fortran { "True" } else { "False" });
        let prefix = if version == 1 { 10 } else { 12 };
        let mut header = dict.into_bytes();
        let pad = (64 - (prefix + header.len() + 1) % 64) % 64;
        header.extend(std::iter::repeat_n(b' ', pad));
        header.push(b'\n');
        let mut out = b"\x93NUMPY".to_vec();
        out.extend([version, 0]);
        if version == 1 {
            out.extend((header.len() as u16).to_le_bytes());
        } else {
            out.extend((header.len() as u32).to_le_bytes());
        }
        out.extend(header);
        out.extend(payload);
        out
    }

    fn crc32(data: &[u8]) -> u32 {
        let mut crc = !0u32;
        for &b in data {
            crc ^= b as u32;
            for _ in 0..8 {
                crc = if crc & 1 != 0 { (crc >> 1) ^ 0xEDB8_8320 } else { crc >> 1 };
            }
        }
        !crc
    }

    /// A stored (uncompressed) zip, as `np.savez` writes it.
    pub fn zip(entries: &[(String, Vec<u8>)]) -> Vec<u8> {
        let mut out = Vec::new();
        let mut central = Vec::new();
        for (name, data) in entries {
            let offset = out.len() as u32;
            let flags: u16 = if name.is_ascii() { 0 } else { 1 << 11 };
            let (crc, size, nlen) = (crc32(data), data.len() as u32, name.len() as u16);
            out.extend(0x0403_4b50u32.to_le_bytes());
            out.extend(20u16.to_le_bytes());
            out.extend(flags.to_le_bytes());
            out.extend([0u8; 6]); // method 0 (stored), time, date
            out.extend(crc.to_le_bytes());
            out.extend(size.to_le_bytes());
            out.extend(size.to_le_bytes());
            out.extend(nlen.to_le_bytes());
            out.extend(0u16.to_le_bytes());
            out.extend(name.as_bytes());
            out.extend(data);
            central.extend(0x0201_4b50u32.to_le_bytes());
            central.extend(20u16.to_le_bytes());
            central.extend(20u16.to_le_bytes());
            central.extend(flags.to_le_bytes());
            central.extend([0u8; 6]);
            central.extend(crc.to_le_bytes());
            central.extend(size.to_le_bytes());
            central.extend(size.to_le_bytes());
            central.extend(nlen.to_le_bytes());
            central.extend([0u8; 12]); // extra, comment, disk, internal attrs, external attrs
            central.extend(offset.to_le_bytes());
            central.extend(name.as_bytes());
        }
        let cd_offset = out.len() as u32;
        out.extend(&central);
        out.extend(0x0605_4b50u32.to_le_bytes());
        out.extend([0u8; 4]);
        out.extend((entries.len() as u16).to_le_bytes());
        out.extend((entries.len() as u16).to_le_bytes());
        out.extend((central.len() as u32).to_le_bytes());
        out.extend(cd_offset.to_le_bytes());
        out.extend(0u16.to_le_bytes());
        out
    }

    /// A generated array file and what import must make of it: `Some(values)` in
    /// C order, or None when it must be refused.
    #[derive(Clone, Debug)]
    pub struct Npy {
        pub bytes: Vec<u8>,
        pub expect: Option<((usize, usize, usize), Vec<f32>)>,
    }

    fn dim() -> BoxedStrategy<u64> {
        prop_oneof![12 => 0u64..5, 1 => select(&[1u64 << 20, 1 << 31, 1 << 32, 1 << 40, 1 << 61, 1 << 62, u64::MAX][..])].boxed()
    }

    fn value() -> BoxedStrategy<f64> {
        prop_oneof![
            8 => -1e3f64..1e3,
            1 => select(&[f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e300, -1e300, f32::MAX as f64, 3.5e38, 1e-320, -0.0][..]),
            1 => any::<f64>(),
        ]
        .boxed()
    }

    /// A numpy array file whose header is valid but whose dtype, shape, length and
    /// values are varied; `obs_dim` is the width the env wants.
    pub fn npy_file(obs_dim: usize) -> impl Strategy<Value = Npy> {
        let shape = prop_oneof![8 => proptest::collection::vec(dim(), 3), 1 => proptest::collection::vec(dim(), 0..6)];
        let shape = prop_oneof![3 => (1u64..5, 1u64..5).prop_map(move |(n, t)| vec![n, t, obs_dim as u64]), 2 => shape];
        (
            shape,
            prop_oneof![6 => select(&DTYPES[..4]), 1 => select(DTYPES)],
            any::<bool>(),
            prop_oneof![8 => Just(0i64), 1 => -9i64..9],
            prop_oneof![4 => Just(1u8), 1 => Just(2u8), 1 => Just(3u8)],
        )
            .prop_flat_map(move |(shape, descr, fortran, extra, version)| {
                let count = shape.iter().try_fold(1u64, |a, &d| a.checked_mul(d)).filter(|&c| c <= 256).unwrap_or(0) as usize;
                (Just((shape, descr, fortran, extra, version)), proptest::collection::vec(value(), count))
            })
            .prop_map(move |((shape, descr, fortran, extra, version), values)| {
                // (Every axis bounded too: an empty (0, 2^62, 2^62) must not be walked.)
                let small = shape.iter().all(|&d| d <= 256) && shape.iter().try_fold(1u64, |a, &d| a.checked_mul(d)).is_some_and(|c| c <= 256);
                let float = is_float(descr);
                let (size, big) = float.unwrap_or((4, false));
                // The data in file order: C order, or Fortran order (first axis fastest).
                let file_order: Vec<f64> = if small && fortran && shape.len() == 3 {
                    let (n, t, d) = (shape[0] as usize, shape[1] as usize, shape[2] as usize);
                    let mut v = Vec::with_capacity(values.len());
                    for k in 0..d {
                        for j in 0..t {
                            for i in 0..n {
                                v.push(values[(i * t + j) * d + k]);
                            }
                        }
                    }
                    v
                } else {
                    values.clone()
                };
                let mut payload: Vec<u8> = Vec::new();
                for x in &file_order {
                    match (size, big) {
                        (4, false) => payload.extend((*x as f32).to_le_bytes()),
                        (4, true) => payload.extend((*x as f32).to_be_bytes()),
                        (_, false) => payload.extend(x.to_le_bytes()),
                        (_, true) => payload.extend(x.to_be_bytes()),
                    }
                }
                if !small {
                    payload = vec![0u8; 64];
                }
                if extra > 0 {
                    payload.extend(std::iter::repeat_n(0u8, extra as usize));
                } else {
                    payload.truncate(payload.len().saturating_sub((-extra) as usize));
                }
                let bytes = npy(descr, fortran, &shape, &payload, version);
                let as_f32: Vec<f32> = values.iter().map(|&v| v as f32).collect();
                let well_formed = float.is_some()
                    && small
                    && extra == 0
                    && shape.len() == 3
                    && shape[0] > 0
                    && shape[1] > 0
                    && shape[2] as usize == obs_dim
                    && as_f32.iter().all(|v| v.is_finite());
                let expect = well_formed.then(|| ((shape[0] as usize, shape[1] as usize, shape[2] as usize), as_f32));
                Npy { bytes, expect }
            })
    }

    /// numpy's name for a zip entry: one `.npy` suffix dropped.
    pub fn numpy_name(entry: &str) -> &str {
        entry.strip_suffix(".npy").unwrap_or(entry)
    }

    /// An .npz of one to three arrays; the import reads the one numpy calls `obs`,
    /// else the only one.
    pub fn npz_file(obs_dim: usize) -> impl Strategy<Value = Npy> {
        let name = prop_oneof![
            4 => select(&["obs.npy", "obs", "states.npy", "actions.npy", "x", "obs.npy.npy", "x.npy.npy", "OBS.npy", "obs.npz", "dir/obs.npy"][..]).prop_map(String::from),
            1 => "\\PC{0,12}",
        ];
        proptest::collection::vec((name, npy_file(obs_dim)), 0..4).prop_map(|entries| {
            // Zip names must differ, and so must numpy's names (as in np.savez).
            let mut seen = BTreeSet::new();
            // No `acts`: beside `obs` it decides the horizon (T or T + 1 states per
            // T actions), which these expectations do not model; tests/test_datasets.py
            // and the unit tests of `store::dataset` cover that pairing.
            let entries: Vec<(String, Npy)> = entries.into_iter().filter(|(n, _)| numpy_name(n) != "acts" && seen.insert(numpy_name(n).to_string())).collect();
            let chosen = entries.iter().find(|(n, _)| numpy_name(n) == "obs").or(if entries.len() == 1 { entries.first() } else { None });
            let expect = chosen.and_then(|(_, f)| f.expect.clone());
            let raw: Vec<(String, Vec<u8>)> = entries.into_iter().map(|(n, f)| (n, f.bytes)).collect();
            Npy { bytes: zip(&raw), expect }
        })
    }

    /// Byte damage for the header region (or anywhere).
    pub fn damage(mut bytes: Vec<u8>, at: usize, x: u8) -> Vec<u8> {
        if !bytes.is_empty() {
            let i = at % bytes.len().min(128);
            bytes[i] ^= x;
        }
        bytes
    }
}

/// The file names in `dir`, sorted.
fn listing(dir: &std::path::Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).map(|r| r.filter_map(|e| e.ok()).map(|e| e.file_name().to_string_lossy().into_owned()).collect()).unwrap_or_default();
    v.sort();
    v
}

#[test]
fn fuzz_dataset_import() {
    use dataset_fuzz::*;
    use stirl_server::jobs::service::{Service, ServiceConfig};
    use stirl_server::learn::link::EnvInfo;
    let data = tempfile::tempdir().unwrap();
    let service = Service::open(ServiceConfig {
        max_job_memory: 4 << 30,
        data_dir: data.path().to_path_buf(),
        heartbeat: std::time::Duration::from_secs(1),
        lease: std::time::Duration::from_secs(5),
        max_message_bytes: 4 << 20,
    })
    .unwrap();
    let dir = data.path().join("datasets");
    let (accepted, refused) = (AtomicU64::new(0), AtomicU64::new(0));
    // (file name, bytes, expected) for obs_dim 1..4.
    let files = (1usize..4).prop_flat_map(|obs_dim| {
        let npy = npy_file(obs_dim).prop_map(|f| ("x.npy".to_string(), f));
        let npz = npz_file(obs_dim).prop_map(|f| ("x.npz".to_string(), f));
        let damaged = (
            prop_oneof![npy_file(obs_dim).prop_map(|f| ("x.npy".to_string(), f)), npz_file(obs_dim).prop_map(|f| ("x.npz".to_string(), f))],
            any::<usize>(),
            1u8..=255,
        )
            .prop_map(|((name, f), at, x)| (name, Npy { bytes: damage(f.bytes, at, x), expect: None }));
        let junk = (select(&["x.npy", "x.npz", "x.txt", "x", ".npy"][..]), proptest::collection::vec(any::<u8>(), 1..300))
            .prop_map(|(n, b)| (n.to_string(), Npy { bytes: b, expect: None }));
        (Just(obs_dim), prop_oneof![4 => npy, 3 => npz, 1 => damaged, 1 => junk])
    });
    check("dataset/import", 1_500, files, &[("accepted", &accepted), ("refused", &refused)], |(obs_dim, (name, file))| {
        std::fs::create_dir_all(&dir).unwrap();
        let before = listing(&dir);
        let env = EnvInfo { obs_dim: obs_dim as u32, act_dim: 1, max_episode_steps: 0 };
        let got = service.import_dataset("E-v0", &name, &file.bytes, &env);
        let after = listing(&dir);
        match got {
            Ok(meta) => {
                bump(&accepted);
                // Damaged files may still be well-formed; only the generated ones know their values.
                let damaged_or_junk = file.expect.is_none();
                let states =
                    stirl_server::store::dataset::read_states(&dir, &meta).map_err(|e| TestCaseError::fail(format!("stored dataset unreadable: {e}")))?;
                let mut want_files = before.clone();
                want_files.extend([format!("{}.json", meta.id), format!("{}.npz", meta.id)]);
                want_files.sort();
                prop_assert_eq!(&after, &want_files);
                prop_assert!(meta.state_only && meta.obs_dim == obs_dim as u32);
                prop_assert_eq!((meta.episodes as usize, meta.horizon as usize, obs_dim), states.dim());
                prop_assert!(!states.is_empty() && states.iter().all(|v| v.is_finite()));
                if damaged_or_junk {
                    // Still must be exactly a well-formed array of the right width.
                    prop_assert!(name.ends_with(".npy") || name.ends_with(".npz"));
                } else {
                    let (shape, values) = file.expect.clone().unwrap();
                    prop_assert_eq!(states.dim(), shape);
                    prop_assert_eq!(states.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), values.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
                }
                for f in [format!("{}.json", meta.id), format!("{}.npz", meta.id)] {
                    std::fs::remove_file(dir.join(f)).unwrap();
                }
            }
            Err(e) => {
                bump(&refused);
                prop_assert!(file.expect.is_none(), "refused a well-formed file ({e})");
                prop_assert_eq!(&after, &before, "a refused import left files behind");
                let msg = e.to_string();
                prop_assert!(msg.starts_with("invalid dataset: ") && msg.len() > "invalid dataset: ".len(), "{msg}");
            }
        }
        Ok(())
    });
}
