//! Worker messages: the properties and strategies of this target (see the crate docs).

use super::*;

mod batch_fuzz {
    use super::*;
    use stirl_proto::v1::{Trajectory, TransitionBatch};
    use stirl_server::api::batch::{BatchError, MAX_ROWS};
    use stirl_server::learn::link::EnvInfo;

    pub fn le(v: &[f32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    pub fn floats_of(b: &[u8]) -> Vec<f32> {
        b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
    }

    pub fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    pub fn finite() -> BoxedStrategy<f32> {
        prop_oneof![
            4 => -1e6f32..1e6,
            2 => any::<f32>().prop_filter("finite", |v| v.is_finite()),
            1 => select(&[0.0, -0.0, f32::MIN_POSITIVE, 1e-45, -1e-45, f32::MAX, f32::MIN, f32::EPSILON][..]),
        ]
        .boxed()
    }

    pub fn action() -> BoxedStrategy<f32> {
        prop_oneof![4 => -1.0f32..=1.0, 1 => select(&[1.0, -1.0, 0.0, -0.0, 1.0 + 1e-5, -1.0 - 1e-5][..])].boxed()
    }

    pub fn non_finite() -> BoxedStrategy<f32> {
        prop_oneof![
            Just(f32::NAN),
            Just(-f32::NAN),
            Just(f32::INFINITY),
            Just(f32::NEG_INFINITY),
            (0x7f80_0001u32..=0x7fff_ffff).prop_map(f32::from_bits),
            (0xff80_0001u32..=0xffff_ffff).prop_map(f32::from_bits)
        ]
        .boxed()
    }

    fn floats(len: usize, s: BoxedStrategy<f32>) -> impl Strategy<Value = Vec<f32>> {
        proptest::collection::vec(s, len)
    }

    /// A batch that `decode` must accept, and its env.
    pub fn good_batch() -> impl Strategy<Value = (TransitionBatch, EnvInfo)> {
        (1u32..7, 1u32..5, 1u32..40).prop_flat_map(|(od, ad, n)| {
            let (o, a, nn) = (od as usize, ad as usize, n as usize);
            (
                floats(nn * o, finite()),
                floats(nn * o, finite()),
                floats(nn * a, action()),
                floats(nn, finite()),
                proptest::collection::vec(any::<u8>(), nn),
                proptest::collection::vec((prop_oneof![-1e6f64..1e6, any::<f64>().prop_filter("finite", |v| v.is_finite())], any::<u32>()), 0..=nn.min(3)),
                any::<u64>(),
                any::<u64>(),
            )
                .prop_map(move |(obs, next_obs, actions, rewards, terminated, episodes, policy_version, seq)| {
                    let b = TransitionBatch {
                        task_id: 7,
                        job_id: "j-1".into(),
                        policy_version,
                        seq,
                        n,
                        obs_dim: od,
                        act_dim: ad,
                        obs: le(&obs),
                        actions: le(&actions),
                        rewards: le(&rewards),
                        next_obs: le(&next_obs),
                        terminated,
                        episode_returns: episodes.iter().map(|e| e.0).collect(),
                        episode_lengths: episodes.iter().map(|e| e.1).collect(),
                    };
                    (b, EnvInfo { obs_dim: od, act_dim: ad, max_episode_steps: 0 })
                })
        })
    }

    /// One way to break a good batch, with the error it must get.
    #[derive(Clone, Debug)]
    pub enum Break {
        NoRows,
        TooMany(u32),
        Rows(i64),
        ObsDim(u32),
        ActDim(u32),
        /// Field index into FLOAT_FIELDS (4 = terminated), bytes to add (>0) or cut (<0).
        Resize(usize, i32),
        NonFinite(usize, usize, f32),
        Action(usize, f32),
        Episodes(bool),
        BadReturn(usize, f64),
    }

    pub const FLOAT_FIELDS: [&str; 4] = ["obs", "next_obs", "actions", "rewards"];

    pub fn breaks() -> impl Strategy<Value = Break> {
        prop_oneof![
            Just(Break::NoRows),
            prop_oneof![Just(MAX_ROWS + 1), Just(u32::MAX), MAX_ROWS + 1..=u32::MAX].prop_map(Break::TooMany),
            prop_oneof![-3i64..=3, Just(i64::from(MAX_ROWS)), Just(i64::from(u32::MAX))].prop_filter("changes n", |d| *d != 0).prop_map(Break::Rows),
            prop_oneof![0u32..10, Just(u32::MAX)].prop_map(Break::ObsDim),
            prop_oneof![0u32..10, Just(u32::MAX)].prop_map(Break::ActDim),
            (0usize..5, prop_oneof![-8i32..=8, Just(1 << 20)]).prop_filter("changes size", |(_, d)| *d != 0).prop_map(|(f, d)| Break::Resize(f, d)),
            (0usize..4, any::<usize>(), non_finite()).prop_map(|(f, i, v)| Break::NonFinite(f, i, v)),
            (any::<usize>(), prop_oneof![1.0001f32..f32::MAX, -f32::MAX..-1.0001, Just(1.0 + 3e-5)]).prop_map(|(i, v)| Break::Action(i, v)),
            any::<bool>().prop_map(Break::Episodes),
            (any::<usize>(), prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)]).prop_map(|(i, v)| Break::BadReturn(i, v)),
        ]
    }

    fn field(b: &mut TransitionBatch, f: usize) -> &mut Vec<u8> {
        match f {
            0 => &mut b.obs,
            1 => &mut b.next_obs,
            2 => &mut b.actions,
            3 => &mut b.rewards,
            _ => &mut b.terminated,
        }
    }

    /// Applies `brk`; returns the batch and the error `decode` must give, or None
    /// when this break happened not to apply (e.g. changing a width to itself).
    pub fn apply(mut b: TransitionBatch, env: &EnvInfo, brk: &Break) -> Option<(TransitionBatch, BatchError)> {
        let n = b.n;
        let widths = [env.obs_dim, env.obs_dim, env.act_dim, 1, 1];
        let err = match *brk {
            Break::NoRows => {
                b.n = 0;
                BatchError::Empty
            }
            Break::TooMany(v) => {
                b.n = v;
                BatchError::TooLarge(v)
            }
            Break::Rows(d) => {
                let m = (i64::from(n) + d).clamp(0, i64::from(u32::MAX)) as u32;
                if m == n {
                    return None;
                }
                b.n = m;
                match m {
                    0 => BatchError::Empty,
                    m if m > MAX_ROWS => BatchError::TooLarge(m),
                    m => BatchError::Length { field: "obs", got: b.obs.len(), want: m as u64 * env.obs_dim as u64 * 4, n: m as u64 },
                }
            }
            Break::ObsDim(v) => {
                if v == env.obs_dim {
                    return None;
                }
                b.obs_dim = v;
                BatchError::ObsWidth { got: v, want: env.obs_dim }
            }
            Break::ActDim(v) => {
                if v == env.act_dim {
                    return None;
                }
                b.act_dim = v;
                BatchError::ActWidth { got: v, want: env.act_dim }
            }
            Break::Resize(f, d) => {
                let v = field(&mut b, f);
                let want = v.len();
                if d > 0 {
                    v.extend(std::iter::repeat_n(0u8, d as usize));
                } else {
                    v.truncate(want.saturating_sub((-d) as usize));
                }
                if v.len() == want {
                    return None;
                }
                let got = v.len();
                let name = if f == 4 { "terminated" } else { FLOAT_FIELDS[f] };
                BatchError::Length { field: name, got, want: n as u64 * widths[f] as u64 * if f == 4 { 1 } else { 4 }, n: n as u64 }
            }
            Break::NonFinite(f, i, x) => {
                let v = field(&mut b, f);
                if v.len() < 4 {
                    return None; // emptied by an earlier break
                }
                let i = i % (v.len() / 4);
                v[4 * i..4 * i + 4].copy_from_slice(&x.to_le_bytes());
                BatchError::NonFinite { field: FLOAT_FIELDS[f], row: i / widths[f] as usize }
            }
            Break::Action(i, x) => {
                if b.actions.len() < 4 {
                    return None;
                }
                let i = i % (b.actions.len() / 4);
                b.actions[4 * i..4 * i + 4].copy_from_slice(&x.to_le_bytes());
                // The first out-of-range action is reported; earlier ones may already be at the edge.
                let first = floats_of(&b.actions).iter().position(|a| a.abs() > 1.0 + 1e-5).unwrap();
                BatchError::ActionRange { value: floats_of(&b.actions)[first], row: first / env.act_dim as usize }
            }
            Break::Episodes(more_returns) => {
                if more_returns {
                    b.episode_returns.push(1.0);
                } else {
                    b.episode_lengths.push(1);
                }
                BatchError::Episodes { returns: b.episode_returns.len(), lengths: b.episode_lengths.len() }
            }
            Break::BadReturn(i, x) => {
                if b.episode_returns.is_empty() {
                    return None;
                }
                let i = i % b.episode_returns.len();
                b.episode_returns[i] = x;
                BatchError::NonFinite { field: "episode_returns", row: i }
            }
        };
        Some((b, err))
    }

    /// Whether a batch is consistent with its env, from the message's documented
    /// meaning (worker.proto) rather than from batch.rs.
    pub fn batch_ok(b: &TransitionBatch, env: &EnvInfo) -> bool {
        let n = b.n as u128;
        let fl = |bytes: &[u8], width: u32| bytes.len() as u128 == n * width as u128 * 4 && floats_of(bytes).iter().all(|v| v.is_finite());
        (1..=MAX_ROWS).contains(&b.n)
            && b.obs_dim == env.obs_dim
            && b.act_dim == env.act_dim
            && fl(&b.obs, env.obs_dim)
            && fl(&b.next_obs, env.obs_dim)
            && fl(&b.actions, env.act_dim)
            && floats_of(&b.actions).iter().all(|a| a.abs() <= 1.0 + 1e-5)
            && fl(&b.rewards, 1)
            && b.terminated.len() as u128 == n
            && b.episode_returns.len() == b.episode_lengths.len()
            && b.episode_returns.len() as u128 <= n
            && b.episode_returns.iter().all(|r| r.is_finite())
    }

    /// Checks `decode` on any batch: no panic, Ok exactly when consistent, and an
    /// accepted batch decodes to the declared shapes with bit-equal values.
    pub fn check_batch(b: &TransitionBatch, env: &EnvInfo) -> Result<bool, TestCaseError> {
        let got = stirl_server::api::batch::decode(b, env);
        let ok = batch_ok(b, env);
        match got {
            Ok(d) => {
                prop_assert!(ok, "accepted an inconsistent batch: {b:?} for {env:?}");
                let n = b.n as usize;
                prop_assert_eq!(d.n, n);
                prop_assert_eq!(d.policy_version, b.policy_version);
                prop_assert_eq!(d.obs.len(), n * env.obs_dim as usize);
                prop_assert_eq!(d.next_obs.len(), n * env.obs_dim as usize);
                prop_assert_eq!(d.actions.len(), n * env.act_dim as usize);
                prop_assert_eq!(d.rewards.len(), n);
                prop_assert_eq!(d.terminated.len(), n);
                prop_assert_eq!(bits(&d.obs), bits(&floats_of(&b.obs)));
                prop_assert_eq!(bits(&d.next_obs), bits(&floats_of(&b.next_obs)));
                prop_assert_eq!(bits(&d.actions), bits(&floats_of(&b.actions)));
                prop_assert_eq!(bits(&d.rewards), bits(&floats_of(&b.rewards)));
                prop_assert_eq!(d.terminated, b.terminated.iter().map(|&t| if t != 0 { 1.0 } else { 0.0 }).collect::<Vec<f32>>());
                prop_assert_eq!(
                    d.episode_returns.iter().map(|r| r.to_bits()).collect::<Vec<_>>(),
                    b.episode_returns.iter().map(|r| r.to_bits()).collect::<Vec<_>>()
                );
                prop_assert_eq!(&d.episode_lengths, &b.episode_lengths);
                Ok(true)
            }
            Err(e) => {
                prop_assert!(!ok, "refused a consistent batch ({e}): {b:?}");
                prop_assert!(!e.to_string().is_empty());
                Ok(false)
            }
        }
    }

    /// A trajectory `decode_episode` must accept: (message, env, horizon).
    pub fn good_trajectory() -> impl Strategy<Value = (Trajectory, EnvInfo, u32)> {
        (1u32..6, 1u32..4, 0u32..30).prop_flat_map(|(od, ad, steps)| {
            let (o, a, t) = (od as usize, ad as usize, steps as usize);
            (
                floats((t + 1) * o, finite()),
                floats(t * a, action()),
                floats(t, finite()),
                0..=steps,
                prop_oneof![-1e6f64..1e6, any::<f64>().prop_filter("finite", |v| v.is_finite())],
                proptest::option::of(any::<bool>()),
                any::<u64>(),
            )
                .prop_map(move |(obs, actions, rewards, length, episode_return, success, policy_version)| {
                    // Absorbing from the termination on, as the worker writes it.
                    let terminated = (0..steps).map(|i| u8::from(length < steps && i + 1 >= length)).collect();
                    let t = Trajectory {
                        task_id: 3,
                        job_id: "j-1".into(),
                        policy_version,
                        episode: 0,
                        obs_dim: od,
                        act_dim: ad,
                        steps,
                        obs: le(&obs),
                        actions: le(&actions),
                        rewards: le(&rewards),
                        terminated,
                        length,
                        episode_return,
                        success,
                    };
                    (t, EnvInfo { obs_dim: od, act_dim: ad, max_episode_steps: 0 }, steps)
                })
        })
    }

    pub fn trajectory_ok(t: &Trajectory, env: &EnvInfo, horizon: u32) -> bool {
        let steps = t.steps as u128;
        let fl = |bytes: &[u8], rows: u128, width: u32| bytes.len() as u128 == rows * width as u128 * 4 && floats_of(bytes).iter().all(|v| v.is_finite());
        t.steps == horizon
            && t.obs_dim == env.obs_dim
            && t.act_dim == env.act_dim
            && fl(&t.obs, steps + 1, env.obs_dim)
            && fl(&t.actions, steps, env.act_dim)
            && fl(&t.rewards, steps, 1)
            && t.terminated.len() as u128 == steps
            // "Steps before absorption (T when the env never terminated)".
            && t.length <= t.steps
            && t.episode_return.is_finite()
    }

    pub fn check_trajectory(t: &Trajectory, env: &EnvInfo, horizon: u32) -> Result<bool, TestCaseError> {
        let got = stirl_server::api::batch::decode_episode(t, env, horizon);
        let ok = trajectory_ok(t, env, horizon);
        match got {
            Ok(e) => {
                prop_assert!(ok, "accepted an inconsistent trajectory: {t:?} for {env:?}, horizon {horizon}");
                let steps = t.steps as usize;
                prop_assert_eq!(e.obs.len(), (steps + 1) * env.obs_dim as usize);
                prop_assert_eq!(e.actions.len(), steps * env.act_dim as usize);
                prop_assert_eq!(e.rewards.len(), steps);
                prop_assert_eq!(bits(&e.obs), bits(&floats_of(&t.obs)));
                prop_assert_eq!(bits(&e.actions), bits(&floats_of(&t.actions)));
                prop_assert_eq!(bits(&e.rewards), bits(&floats_of(&t.rewards)));
                prop_assert_eq!(&e.terminated, &t.terminated);
                prop_assert_eq!(
                    (e.length, e.episode_return.to_bits(), e.success, e.policy_version),
                    (t.length, t.episode_return.to_bits(), t.success, t.policy_version)
                );
                Ok(true)
            }
            Err(err) => {
                prop_assert!(!ok, "refused a consistent trajectory ({err}): {t:?}");
                prop_assert!(!err.to_string().is_empty());
                Ok(false)
            }
        }
    }

    /// Protobuf-level damage to an encoded message.
    #[derive(Clone, Debug)]
    pub enum Mangle {
        Flip(usize, u8),
        Cut(usize),
        Splice(usize, Vec<u8>),
    }

    pub fn mangles() -> impl Strategy<Value = Vec<Mangle>> {
        proptest::collection::vec(
            prop_oneof![
                (any::<usize>(), 1u8..=255).prop_map(|(i, x)| Mangle::Flip(i, x)),
                any::<usize>().prop_map(Mangle::Cut),
                (any::<usize>(), proptest::collection::vec(any::<u8>(), 1..12)).prop_map(|(i, v)| Mangle::Splice(i, v)),
            ],
            1..4,
        )
    }

    pub fn mangle(mut bytes: Vec<u8>, ms: &[Mangle]) -> Vec<u8> {
        for m in ms {
            let at = |i: usize, len: usize| if len == 0 { 0 } else { i % len };
            match m {
                Mangle::Flip(i, x) if !bytes.is_empty() => {
                    let i = at(*i, bytes.len());
                    bytes[i] ^= x;
                }
                Mangle::Flip(..) => {}
                Mangle::Cut(i) => bytes.truncate(at(*i, bytes.len() + 1)),
                Mangle::Splice(i, v) => {
                    let i = at(*i, bytes.len() + 1);
                    bytes.splice(i..i, v.iter().copied());
                }
            }
        }
        bytes
    }
}

#[test]
fn fuzz_batch_good_and_broken() {
    use batch_fuzz::*;
    let (accepted, refused) = (AtomicU64::new(0), AtomicU64::new(0));
    let input = (good_batch(), proptest::collection::vec(breaks(), 0..3));
    check("batch/good+broken", 6_000, input, &[("accepted", &accepted), ("refused", &refused)], |((b, env), brks)| {
        // A good batch, or one with a single break: exact error. With several, the oracle decides.
        match brks.as_slice() {
            [] => {
                prop_assert!(check_batch(&b, &env)?, "good batch refused");
                bump(&accepted);
            }
            [one] => {
                let Some((broken, want)) = apply(b, &env, one) else { return Ok(()) };
                let got = stirl_server::api::batch::decode(&broken, &env).map(|_| ()).map_err(|e| e.to_string());
                prop_assert_eq!(got, Err(want.to_string()));
                check_batch(&broken, &env)?;
                bump(&refused);
            }
            many => {
                let mut b = b;
                for brk in many {
                    if let Some((next, _)) = apply(b.clone(), &env, brk) {
                        b = next;
                    }
                }
                bump(if check_batch(&b, &env)? { &accepted } else { &refused });
            }
        }
        Ok(())
    });
}

#[test]
fn fuzz_batch_protobuf_bytes() {
    use batch_fuzz::*;
    use prost::Message;
    let (decoded, accepted) = (AtomicU64::new(0), AtomicU64::new(0));
    let raw = proptest::collection::vec(any::<u8>(), 0..600).prop_map(|b| (b, None));
    let mangled = (good_batch(), mangles()).prop_map(|((b, env), ms)| (mangle(b.encode_to_vec(), &ms), Some(env)));
    let input = (prop_oneof![1 => raw, 3 => mangled], 0u32..8, 0u32..5);
    check("batch/protobuf-bytes", 6_000, input, &[("prost-decoded", &decoded), ("accepted", &accepted)], |((bytes, env), od, ad)| {
        let Ok(b) = stirl_proto::v1::TransitionBatch::decode(bytes.as_slice()) else { return Ok(()) };
        bump(&decoded);
        let env = env.unwrap_or(stirl_server::learn::link::EnvInfo { obs_dim: od, act_dim: ad, max_episode_steps: 0 });
        if check_batch(&b, &env)? {
            bump(&accepted);
        }
        Ok(())
    });
}

#[test]
fn fuzz_trajectory() {
    use batch_fuzz::*;
    use prost::Message;
    use stirl_server::learn::link::EnvInfo;
    let (accepted, refused) = (AtomicU64::new(0), AtomicU64::new(0));
    // Good trajectories, damaged ones, and wild headers (huge steps and widths).
    let good = (good_trajectory(), Just(Vec::new())).boxed();
    let mangled = (good_trajectory(), mangles()).boxed();
    let huge = prop_oneof![Just(u32::MAX), Just(u32::MAX - 1), Just(1u32 << 31), Just(1u32 << 30), 0u32..100];
    let wild = (huge.clone(), huge.clone(), huge, proptest::collection::vec(any::<u8>(), 0..64), any::<u32>(), any::<f64>())
        .prop_map(|(steps, od, ad, bytes, length, ret)| {
            let t = stirl_proto::v1::Trajectory {
                steps,
                obs_dim: od,
                act_dim: ad,
                obs: bytes.clone(),
                actions: bytes.clone(),
                rewards: bytes.clone(),
                terminated: bytes,
                length,
                episode_return: ret,
                ..Default::default()
            };
            ((t, EnvInfo { obs_dim: od, act_dim: ad, max_episode_steps: 0 }, steps), Vec::new())
        })
        .boxed();
    let input = (prop_oneof![2 => good, 2 => mangled, 1 => wild], any::<u32>(), 0u32..8);
    check("trajectory", 6_000, input, &[("accepted", &accepted), ("refused", &refused)], |(((t, env, horizon), ms), length, roll)| {
        let t = if ms.is_empty() {
            // Now and then a length past the horizon.
            if roll == 0 {
                stirl_proto::v1::Trajectory { length, ..t }
            } else {
                t
            }
        } else {
            match stirl_proto::v1::Trajectory::decode(mangle(t.encode_to_vec(), &ms).as_slice()) {
                Ok(t) => t,
                Err(_) => return Ok(()),
            }
        };
        bump(if check_trajectory(&t, &env, horizon)? { &accepted } else { &refused });
        Ok(())
    });
}
