//! Property-based fuzzing of the three parsers that take untrusted input, through
//! the crate's public API only:
//!
//! 1. job specs: `spec::parse_toml` + `spec::resolve` (TOML from the CLI, and
//!    `JobSpec` messages from gRPC clients);
//! 2. worker messages: `batch::decode` (`TransitionBatch`) and
//!    `batch::decode_episode` (`Trajectory`), also from raw protobuf bytes;
//! 3. dataset import: `Service::import_dataset` (`.npy` / `.npz` bytes), which
//!    wraps `dataset::import_states`.
//!
//! Each property runs `PROPTEST_CASES` cases (a small per-property default keeps
//! the whole file at a few seconds in a debug build). Long run, see README "Fuzzing":
//! `PROPTEST_CASES=300000 cargo test -p stirl-server --test fuzz_inputs -- --nocapture`.
//! Each property prints its seed; a failure prints the shrunk input, and
//! `PROPTEST_RNG_SEED=<seed> PROPTEST_CASES=<n>` replays the run.

use proptest::prelude::*;
use proptest::sample::select;
use proptest::strategy::BoxedStrategy;
use proptest::test_runner::{Config, RngSeed, TestCaseError, TestRunner};
use std::collections::BTreeSet;
use std::fmt::Debug;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::time::Instant;

/// Cases for one property: `PROPTEST_CASES`, else `default`.
fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// Runs one property and prints how many cases ran, how long it took and the
/// counters `stats` names (shown with `--nocapture`).
fn check<S: Strategy>(name: &str, default_cases: u32, strategy: S, stats: &[(&str, &AtomicU64)], test: impl Fn(S::Value) -> Result<(), TestCaseError>)
where
    S::Value: Debug,
{
    // A fixed seed, printed, so that any run can be replayed with PROPTEST_RNG_SEED.
    let seed = std::env::var("PROPTEST_RNG_SEED").ok().and_then(|v| v.parse().ok()).unwrap_or_else(rand::random::<u64>);
    let config = Config { cases: cases(default_cases), failure_persistence: None, max_shrink_iters: 4096, rng_seed: RngSeed::Fixed(seed), ..Config::default() };
    let n = config.cases;
    let mut runner = TestRunner::new(config);
    let start = Instant::now();
    let result = runner.run(&strategy, test);
    let counts: Vec<String> = stats.iter().map(|(k, v)| format!("{k} {}", v.load(Relaxed))).collect();
    eprintln!("fuzz {name}: {n} cases in {:.2?} ({}), PROPTEST_RNG_SEED={seed}", start.elapsed(), counts.join(", "));
    if let Err(e) = result {
        panic!("{name} (PROPTEST_RNG_SEED={seed} PROPTEST_CASES={n} replays it): {e}");
    }
}

fn bump(c: &AtomicU64) {
    c.fetch_add(1, Relaxed);
}

// ---------------------------------------------------------------------------
// 1. Job specs
// ---------------------------------------------------------------------------

mod spec_fuzz {
    use super::*;
    use stirl_proto::v1::JobSpec;
    use stirl_server::spec::{parse_device, parse_toml, resolve, Algorithm, JobKind, ResolvedSpec, RewardSource, SpecError};

    /// How a field's value is plausibly written.
    #[derive(Clone, Copy, Debug)]
    enum Ty {
        Kind,
        Text,
        U32,
        U64,
        F64,
        Bool,
        Hidden,
        Algorithm,
        Device,
        Constraint,
        Divergence,
        Source,
        Optimizer,
        Bound,
        Floats,
    }

    /// Every key of the TOML job spec: (section, key, type).
    const FIELDS: &[(&str, &str, Ty)] = &[
        ("", "kind", Ty::Kind),
        ("", "name", Ty::Text),
        ("", "env", Ty::Text),
        ("", "seed", Ty::U64),
        ("", "total_env_steps", Ty::U64),
        ("", "algorithm", Ty::Algorithm),
        ("", "dataset", Ty::Text),
        ("", "expert_trajs", Ty::U32),
        ("", "horizon", Ty::U32),
        ("sac", "hidden", Ty::Hidden),
        ("sac", "lr", Ty::F64),
        ("sac", "batch_size", Ty::U32),
        ("sac", "buffer_size", Ty::U64),
        ("sac", "gamma", Ty::F64),
        ("sac", "tau", Ty::F64),
        ("sac", "alpha", Ty::F64),
        ("sac", "auto_alpha", Ty::Bool),
        ("sac", "noise_correlation", Ty::F64),
        ("sac", "initial_alpha", Ty::F64),
        ("sac", "target_entropy", Ty::F64),
        ("sac", "learning_starts", Ty::U64),
        ("sac", "update_to_data", Ty::F64),
        ("sac", "rate_tolerance", Ty::U64),
        ("sac", "push_every", Ty::U32),
        ("rollout", "envs_per_worker", Ty::U32),
        ("rollout", "batch_steps", Ty::U32),
        ("rollout", "max_workers", Ty::U32),
        ("eval", "every_steps", Ty::U64),
        ("eval", "episodes", Ty::U32),
        ("learner", "device", Ty::Device),
        ("learner", "threads", Ty::U32),
        ("irl", "iterations", Ty::U32),
        ("irl", "sac_steps_per_iter", Ty::U64),
        ("irl", "agent_trajs_per_iter", Ty::U32),
        ("irl", "disc_iters", Ty::U32),
        ("irl", "disc_batch", Ty::U32),
        ("irl", "reward_steps_per_iter", Ty::U32),
        ("irl", "reward_lr", Ty::F64),
        ("irl", "reward_weight_decay", Ty::F64),
        ("irl", "cov_with_expert", Ty::Bool),
        ("irl", "resample_episodes", Ty::U32),
        ("irl", "eval_every", Ty::U32),
        ("irl", "constraint", Ty::Constraint),
        ("irl", "divergence", Ty::Divergence),
        ("irl", "reward_source", Ty::Source),
        ("irl", "reward_scale", Ty::F64),
        ("irl", "normalize_obs", Ty::Bool),
        ("critic", "optimizer", Ty::Optimizer),
        ("critic", "lr", Ty::F64),
        ("critic", "weight_decay", Ty::F64),
        ("critic", "clip", Ty::F64),
        ("critic", "lambda", Ty::F64),
        ("critic", "blocks", Ty::U32),
        ("critic", "hidden", Ty::U32),
        ("reward", "hidden", Ty::U32),
        ("reward", "checkpoint", Ty::Text),
        ("reward", "bound", Ty::Bound),
        ("reward", "inputs", Ty::Hidden),
        ("reward", "background_low", Ty::Floats),
        ("reward", "background_high", Ty::Floats),
        ("reward", "background_weight", Ty::F64),
        ("reward", "background_states", Ty::U32),
        ("collect", "job", Ty::Text),
        ("collect", "checkpoint", Ty::Text),
        ("collect", "episodes", Ty::U32),
        ("collect", "deterministic", Ty::Bool),
        ("collect", "random", Ty::Bool),
    ];
    const SECTIONS: &[&str] = &["sac", "rollout", "eval", "learner", "irl", "critic", "reward", "collect"];

    /// FIELDS as the keys a spec writes (`section.key`, or `key` at the top).
    pub fn field_keys() -> BTreeSet<String> {
        FIELDS.iter().map(|(sec, key, _)| if sec.is_empty() { key.to_string() } else { format!("{sec}.{key}") }).collect()
    }

    /// The names a `SpecError` may give: every dotted key and every section.
    pub fn known() -> BTreeSet<String> {
        let mut s = field_keys();
        s.extend(SECTIONS.iter().map(|s| s.to_string()));
        s
    }

    pub fn toml_str(s: &str) -> String {
        let mut out = String::from("\"");
        for c in s.chars() {
            match c {
                '"' => out.push_str("\\\""),
                '\\' => out.push_str("\\\\"),
                c if c.is_control() => out.push_str(&format!("\\u{:04X}", c as u32)),
                c => out.push(c),
            }
        }
        out.push('"');
        out
    }

    fn toml_float(f: f64) -> String {
        if f.is_nan() {
            "nan".into()
        } else {
            format!("{f:?}")
        }
    }

    fn words(w: &'static [&'static str]) -> BoxedStrategy<String> {
        select(w).prop_map(toml_str).boxed()
    }

    /// Integers on and around the limits: u32/u64/i64 edges and beyond.
    fn edge_int() -> BoxedStrategy<String> {
        select(
            &[
                "0",
                "-1",
                "1",
                "4294967295",
                "4294967296",
                "9223372036854775807",
                "9223372036854775808",
                "18446744073709551615",
                "-9223372036854775808",
                "100000",
                "100001",
                "4096",
                "4097",
                "1_000",
                "0x10",
                "0o7",
                "0b1",
                "+5",
            ][..],
        )
        .prop_map(String::from)
        .boxed()
    }

    fn edge_float() -> BoxedStrategy<String> {
        prop_oneof![
            select(
                &[
                    "0.0",
                    "-0.0",
                    "1.0",
                    "-1.0",
                    "nan",
                    "+nan",
                    "-nan",
                    "inf",
                    "+inf",
                    "-inf",
                    "1e308",
                    "1.7976931348623157e308",
                    "5e-324",
                    "1e400",
                    "-1e400",
                    "0.99",
                    "0.999999999999",
                    "1e-3",
                    "3e-4",
                    "-0.001",
                    "1",
                    "0",
                    "6.02e+23",
                    "1_000.5"
                ][..]
            )
            .prop_map(String::from),
            any::<f64>().prop_map(toml_float),
        ]
        .boxed()
    }

    /// A value of the field's own type, mostly in range, sometimes on or past an edge.
    fn plausible(ty: Ty) -> BoxedStrategy<String> {
        match ty {
            Ty::Kind => prop_oneof![6 => words(&["rl", "irl", "collect"]), 1 => words(&["", "RL", "dqn", " rl", "rl\0"])].boxed(),
            Ty::Text => prop_oneof![4 => words(&["Hopper-v5", "d-1", "j-1", "x", "stirl/PointMaze-v0"]), 1 => words(&["", "   ", "\t", "ünïcødé-v0", "名前", "\u{202e}evil", "a\u{0}b"]), 1 => any::<String>().prop_map(|s| toml_str(&s))].boxed(),
            Ty::U32 => prop_oneof![6 => (1u32..3_000).prop_map(|v| v.to_string()), 1 => edge_int()].boxed(),
            Ty::U64 => prop_oneof![6 => (1u64..3_000_000).prop_map(|v| v.to_string()), 1 => edge_int()].boxed(),
            Ty::F64 => prop_oneof![6 => (1e-6f64..0.999).prop_map(toml_float), 1 => edge_float()].boxed(),
            Ty::Bool => prop_oneof![4 => select(&["true", "false"][..]).prop_map(String::from), 1 => select(&["1", "\"true\"", "True"][..]).prop_map(String::from)].boxed(),
            Ty::Hidden => prop_oneof![
                4 => proptest::collection::vec(1u32..600, 1..4).prop_map(|v| format!("[{}]", v.iter().map(u32::to_string).collect::<Vec<_>>().join(", "))),
                1 => select(&["[]", "[0]", "[4096]", "[4097]", "[-1]", "[1.5]", "[256, \"x\"]", "256", "[4294967296]"][..]).prop_map(String::from),
            ]
            .boxed(),
            Ty::Algorithm => prop_oneof![4 => words(&["st-irl", "maxent-irl", "f-irl"]), 1 => words(&["", "gail", "ST-IRL"])].boxed(),
            Ty::Device => prop_oneof![4 => words(&["cpu"]), 1 => words(&["cuda", "cuda:0", "cuda:1", "cuda:-1", "cuda:99999999999999999999", "cuda:", "tpu", "", "CPU"])].boxed(),
            Ty::Constraint => prop_oneof![4 => words(&["weight-clip", "gradient-penalty"]), 1 => words(&["", "clip"])].boxed(),
            Ty::Divergence => prop_oneof![4 => words(&["fkl", "rkl", "js"]), 1 => words(&["", "kl"])].boxed(),
            Ty::Source => prop_oneof![4 => words(&["reward", "critic"]), 1 => words(&["", "env"])].boxed(),
            Ty::Optimizer => prop_oneof![4 => words(&["rmsprop", "adam", "sgd"]), 1 => words(&["", "lbfgs"])].boxed(),
            Ty::Bound => prop_oneof![4 => words(&["clamp", "tanh"]), 1 => words(&["", "Tanh", "sigmoid"])].boxed(),
            Ty::Floats => prop_oneof![
                4 => proptest::collection::vec(-2.0f64..2.0, 1..6).prop_map(|v| format!("[{}]", v.into_iter().map(toml_float).collect::<Vec<_>>().join(", "))),
                1 => select(&["[]", "[nan]", "[inf, 0]", "[1e39]", "[\"x\"]", "0.5"][..]).prop_map(String::from),
            ]
            .boxed(),
        }
    }

    /// Any TOML value, of any type, including deep nesting.
    fn wild() -> BoxedStrategy<String> {
        let leaf = prop_oneof![
            edge_int(),
            any::<i64>().prop_map(|v| v.to_string()),
            edge_float(),
            select(&["true", "false", "1979-05-27T07:32:00Z", "1979-05-27", "07:32:00", "''", "'''multi\nline'''", "\"\"\"x\ny\"\"\""][..])
                .prop_map(String::from),
            any::<String>().prop_map(|s| toml_str(&s)),
        ];
        let nested = leaf.prop_recursive(4, 32, 6, |inner| {
            prop_oneof![
                proptest::collection::vec(inner.clone(), 0..6).prop_map(|v| format!("[{}]", v.join(", "))),
                proptest::collection::vec(("[a-z_]{1,6}", inner), 0..4)
                    .prop_map(|kv| format!("{{{}}}", kv.iter().map(|(k, v)| format!("{k} = {v}")).collect::<Vec<_>>().join(", "))),
            ]
        });
        prop_oneof![
            8 => nested,
            1 => (1usize..3_000).prop_map(|d| format!("{}{}", "[".repeat(d), "]".repeat(d))),
            1 => (1usize..3_000).prop_map(|d| format!("{}1{}", "{a = ".repeat(d), "}".repeat(d))),
        ]
        .boxed()
    }

    #[derive(Clone, Debug)]
    pub struct Entry {
        section: String,
        key: String,
        value: String,
        /// Written as `section.key = value` at the top level.
        dotted: bool,
    }

    fn entry() -> impl Strategy<Value = Entry> {
        (0..FIELDS.len(), 0u32..100, 0u32..100, any::<bool>()).prop_flat_map(|(i, value_roll, place_roll, dotted)| {
            let (section, key, ty) = FIELDS[i];
            let value = if value_roll < 88 { plausible(ty) } else { wild() };
            let key: BoxedStrategy<String> = if place_roll < 97 {
                Just(key.to_string()).boxed()
            } else {
                prop_oneof![Just(key.to_uppercase()), "[a-z_]{1,12}", any::<String>().prop_map(|s| toml_str(&s))].boxed()
            };
            let section: BoxedStrategy<String> = if place_roll < 94 {
                Just(section.to_string()).boxed()
            } else {
                prop_oneof![select(SECTIONS).prop_map(String::from), Just(String::new()), "[a-z]{1,8}", Just("sac.extra".to_string())].boxed()
            };
            (section, key, value).prop_map(move |(section, key, value)| Entry { section, key, value, dotted: dotted && place_roll % 3 == 0 })
        })
    }

    #[derive(Clone, Debug)]
    pub struct Doc {
        entries: Vec<Entry>,
        /// Drop later entries with the same key (else TOML refuses the duplicate).
        dedupe: bool,
    }

    impl Doc {
        pub fn render(&self) -> String {
            let mut seen = BTreeSet::new();
            let mut top = Vec::new();
            let mut sections: Vec<(String, Vec<String>)> = Vec::new();
            for e in &self.entries {
                if self.dedupe && !seen.insert((e.section.clone(), e.key.clone())) {
                    continue;
                }
                let line = format!("{} = {}", e.key, e.value);
                if e.section.is_empty() {
                    top.push(line);
                } else if e.dotted {
                    top.push(format!("{}.{line}", e.section));
                } else if let Some((_, lines)) = sections.iter_mut().find(|(s, _)| *s == e.section) {
                    lines.push(line);
                } else {
                    sections.push((e.section.clone(), vec![line]));
                }
            }
            let mut out = top.join("\n");
            for (s, lines) in sections {
                out.push_str(&format!("\n[{s}]\n{}", lines.join("\n")));
            }
            out
        }
    }

    /// A spec that starts out valid for its kind, plus random entries.
    pub fn doc() -> impl Strategy<Value = Doc> {
        let base = select(&["rl", "rl", "irl", "collect"][..]).prop_map(|kind| {
            let mut e = vec![
                Entry { section: String::new(), key: "kind".into(), value: toml_str(kind), dotted: false },
                Entry { section: String::new(), key: "env".into(), value: toml_str("Hopper-v5"), dotted: false },
            ];
            match kind {
                "irl" => e.push(Entry { section: String::new(), key: "dataset".into(), value: toml_str("d-1"), dotted: false }),
                "collect" => e.push(Entry { section: "collect".into(), key: "job".into(), value: toml_str("j-1"), dotted: false }),
                _ => {}
            }
            e
        });
        (base, proptest::collection::vec(entry(), 0..10), 0u32..10).prop_map(|(mut entries, more, roll)| {
            // Random entries first, so they override the base's kind / env under dedupe.
            let mut all = more;
            all.append(&mut entries);
            Doc { entries: all, dedupe: roll != 0 }
        })
    }

    /// Byte- and line-level damage to a rendered document.
    #[derive(Clone, Debug)]
    pub enum Damage {
        Insert(usize, char),
        Delete(usize, usize),
        DuplicateLine(usize),
        Truncate(usize),
    }

    pub fn damage() -> impl Strategy<Value = Damage> {
        prop_oneof![
            (any::<usize>(), prop_oneof![select(&['[', ']', '=', '"', '\'', '\n', '.', ',', '{', '}', '#', '\\', '\0', 'é'][..]), any::<char>()])
                .prop_map(|(i, c)| Damage::Insert(i, c)),
            (any::<usize>(), 1usize..20).prop_map(|(i, n)| Damage::Delete(i, n)),
            any::<usize>().prop_map(Damage::DuplicateLine),
            any::<usize>().prop_map(Damage::Truncate),
        ]
    }

    pub fn apply(text: &str, d: &Damage) -> String {
        let chars: Vec<char> = text.chars().collect();
        let at = |i: usize| if chars.is_empty() { 0 } else { i % (chars.len() + 1) };
        match *d {
            Damage::Insert(i, c) => {
                let mut v = chars.clone();
                v.insert(at(i), c);
                v.into_iter().collect()
            }
            Damage::Delete(i, n) => {
                let i = at(i);
                let j = (i + n).min(chars.len());
                chars[..i].iter().chain(&chars[j..]).collect()
            }
            Damage::DuplicateLine(i) => {
                let lines: Vec<&str> = text.lines().collect();
                if lines.is_empty() {
                    return text.to_string();
                }
                let i = i % lines.len();
                let mut v = lines.clone();
                v.insert(i, lines[i]);
                v.join("\n")
            }
            Damage::Truncate(i) => chars[..at(i).min(chars.len())].iter().collect(),
        }
    }

    /// Values a gRPC client can send but TOML cannot write (u64 above i64::MAX).
    type SetU64 = fn(&mut JobSpec, u64);

    pub const WIRE_U64: &[(&str, SetU64)] = &[
        ("seed", |s, v| s.seed = Some(v)),
        ("total_env_steps", |s, v| s.total_env_steps = Some(v)),
        ("sac.buffer_size", |s, v| s.sac.get_or_insert_with(Default::default).buffer_size = Some(v)),
        ("sac.learning_starts", |s, v| s.sac.get_or_insert_with(Default::default).learning_starts = Some(v)),
        ("sac.rate_tolerance", |s, v| s.sac.get_or_insert_with(Default::default).rate_tolerance = Some(v)),
        ("eval.every_steps", |s, v| s.eval.get_or_insert_with(Default::default).every_steps = Some(v)),
        ("irl.sac_steps_per_iter", |s, v| s.irl.get_or_insert_with(Default::default).sac_steps_per_iter = Some(v)),
    ];

    pub fn check_parse_error(msg: &str) -> Result<(), TestCaseError> {
        prop_assert!(!msg.is_empty(), "empty parse error");
        prop_assert!(!msg.contains('\n'), "parse error spans lines: {msg:?}");
        // toml's errors locate the problem (`TOML parse error at line L, column C`)
        // and then say what it is (a syntax problem, `unknown field`, `invalid type` ...).
        prop_assert!(msg.starts_with("TOML parse error at line "), "parse error does not locate the problem: {msg:?}");
        Ok(())
    }

    pub fn check_spec_error(e: &SpecError, known: &BTreeSet<String>) -> Result<(), TestCaseError> {
        prop_assert!(known.contains(&e.field), "error names no spec field: {e}");
        prop_assert!(!e.problem.trim().is_empty(), "error for `{}` has no problem", e.field);
        let prefix = format!("{}: ", e.field);
        prop_assert!(e.to_string().starts_with(&prefix), "{e}");
        Ok(())
    }

    /// What README and spec.rs promise of an accepted spec.
    pub fn check_resolved(wire: &JobSpec, r: &ResolvedSpec) -> Result<(), TestCaseError> {
        let s = &r.sac;
        prop_assert!(["rl", "collect", "irl"].contains(&wire.kind.as_str()));
        prop_assert_eq!(&r.env, &wire.env);
        prop_assert!(!r.env.trim().is_empty());
        prop_assert!(r.total_env_steps >= 1);
        if r.kind != JobKind::Collect {
            prop_assert!(s.learning_starts < r.total_env_steps, "learning_starts {} >= total_env_steps {}", s.learning_starts, r.total_env_steps);
        }
        prop_assert!(s.rate_tolerance >= r.rollout.batch_steps as u64, "rate_tolerance {} < batch_steps {}", s.rate_tolerance, r.rollout.batch_steps);
        prop_assert!(!s.hidden.is_empty() && s.hidden.iter().all(|&w| (1..=4096).contains(&w)), "hidden {:?}", s.hidden);
        let pos = |v: f64| v.is_finite() && v > 0.0;
        prop_assert!(pos(s.lr), "sac.lr {}", s.lr);
        prop_assert!(s.batch_size >= 1 && s.buffer_size >= s.batch_size as u64);
        prop_assert!(s.gamma.is_finite() && (0.0..1.0).contains(&s.gamma), "gamma {}", s.gamma);
        prop_assert!(s.tau.is_finite() && s.tau > 0.0 && s.tau <= 1.0, "tau {}", s.tau);
        prop_assert!(s.alpha.is_none_or(pos), "alpha {:?}", s.alpha);
        prop_assert!(pos(s.initial_alpha) && pos(s.update_to_data));
        prop_assert!(s.target_entropy.is_none_or(f64::is_finite));
        prop_assert!(s.push_every >= 1);
        prop_assert!(r.rollout.envs_per_worker >= 1 && (1..=100_000).contains(&r.rollout.batch_steps));
        prop_assert!(r.eval.every_steps >= 1 && r.eval.episodes >= 1);
        prop_assert!(parse_device(&r.learner.device).is_ok(), "device {}", r.learner.device);
        prop_assert_eq!(r.irl.is_some(), r.kind == JobKind::Irl);
        prop_assert_eq!(r.collect.is_some(), r.kind == JobKind::Collect);
        if let Some(i) = &r.irl {
            prop_assert!(r.horizon >= 1);
            prop_assert!([
                i.expert_trajs,
                i.iterations,
                i.agent_trajs_per_iter,
                i.disc_iters,
                i.disc_batch,
                i.reward_steps_per_iter,
                i.eval_every,
                i.reward_hidden,
                i.critic.blocks,
                i.critic.hidden
            ]
            .iter()
            .all(|&v| v >= 1));
            prop_assert!(i.sac_steps_per_iter >= 1);
            prop_assert!(pos(i.reward_lr) && pos(i.critic.lr) && pos(i.critic.clip));
            let nonneg = |v: f64| v.is_finite() && v >= 0.0;
            prop_assert!(nonneg(i.reward_weight_decay) && nonneg(i.critic.weight_decay) && nonneg(i.critic.lambda));
            prop_assert!(["rmsprop", "adam", "sgd"].contains(&i.critic.optimizer.as_str()));
            prop_assert_eq!(i.divergence.is_some(), i.algorithm == Algorithm::FIrl);
            prop_assert!(i.reward_source == RewardSource::Reward || i.algorithm == Algorithm::StIrl);
            // A looped irl job's budget is derived, never wrapped around.
            if !i.algorithm.is_adversarial() {
                let want = s.learning_starts as u128 + i.iterations as u128 * i.sac_steps_per_iter as u128;
                prop_assert_eq!(r.total_env_steps as u128, want);
            }
        }
        if let Some(c) = &r.collect {
            // A source job, or uniformly random actions: exactly one.
            prop_assert!(c.job.as_ref().is_some_and(|j| !j.is_empty()) != c.random && c.episodes >= 1);
        }
        // The resolved spec is echoed (GetJob) and written to runs/<job>/spec.toml;
        // both must resolve to the same job again.
        let echo = JobSpec::from(r);
        let again = resolve(&echo, None).map_err(|e| TestCaseError::fail(format!("the echoed spec is refused: {e}")))?;
        prop_assert_eq!(format!("{again:?}"), format!("{r:?}"));
        let text = toml::to_string_pretty(&echo).map_err(|e| TestCaseError::fail(format!("accepted spec cannot be written as spec.toml: {e}")))?;
        let back = parse_toml(&text).map_err(|e| TestCaseError::fail(format!("spec.toml does not parse: {e}\n{text}")))?;
        let back = resolve(&back, None).map_err(|e| TestCaseError::fail(format!("spec.toml is refused: {e}\n{text}")))?;
        prop_assert_eq!(format!("{back:?}"), format!("{r:?}"));
        Ok(())
    }

    pub struct Stats {
        pub parsed: AtomicU64,
        pub resolved: AtomicU64,
    }

    /// parse_toml + resolve on one text: no panic, errors name the problem, and an
    /// accepted spec keeps every invariant.
    pub fn run_text(text: &str, known: &BTreeSet<String>, stats: &Stats) -> Result<(), TestCaseError> {
        let wire = match parse_toml(text) {
            Ok(w) => w,
            Err(msg) => return check_parse_error(&msg),
        };
        bump(&stats.parsed);
        run_wire(&wire, known, stats)
    }

    pub fn run_wire(wire: &JobSpec, known: &BTreeSet<String>, stats: &Stats) -> Result<(), TestCaseError> {
        match resolve(wire, None) {
            Ok(r) => {
                bump(&stats.resolved);
                check_resolved(wire, &r)
            }
            Err(e) => check_spec_error(&e, known),
        }
    }

    /// Every key a TOML spec can hold, read off `jobs.proto` (the TOML deserializes into
    /// its `JobSpec`): JobSpec's scalar fields, and `section.key` for the fields of
    /// each sub-message JobSpec holds.
    pub fn proto_keys() -> BTreeSet<String> {
        let proto = include_str!("../../proto/stirl/v1/jobs.proto");
        let mut messages: Vec<(String, Vec<(String, String)>)> = Vec::new();
        for line in proto.lines().map(str::trim) {
            if let Some(name) = line.strip_prefix("message ").and_then(|l| l.strip_suffix(" {")) {
                messages.push((name.to_string(), Vec::new()));
            } else if let (Some((_, fields)), Some((decl, _))) = (messages.last_mut(), line.split_once(" = ")) {
                let words: Vec<&str> = decl.split_whitespace().filter(|w| !["optional", "repeated"].contains(w)).collect();
                if let [ty, name] = words[..] {
                    fields.push((ty.to_string(), name.to_string()));
                }
            }
        }
        let fields_of = |msg: &str| messages.iter().find(|(m, _)| m == msg).map(|(_, f)| f.clone()).unwrap_or_default();
        let mut keys = BTreeSet::new();
        for (ty, name) in fields_of("JobSpec") {
            let sub = fields_of(&ty);
            if sub.is_empty() {
                keys.insert(name);
            } else {
                keys.extend(sub.iter().map(|(_, key)| format!("{name}.{key}")));
            }
        }
        keys
    }
}

/// The spec fuzzers draw keys from FIELDS, so a key missing there is never fuzzed
/// (and an error naming it is wrongly reported as naming no field).
#[test]
fn spec_fuzz_covers_every_spec_key() {
    let fields = spec_fuzz::field_keys();
    let proto = spec_fuzz::proto_keys();
    assert!(proto.len() > 50, "read only {} keys off jobs.proto: {proto:?}", proto.len());
    let missing: Vec<_> = proto.difference(&fields).collect();
    let stale: Vec<_> = fields.difference(&proto).collect();
    assert!(missing.is_empty() && stale.is_empty(), "spec_fuzz::FIELDS lacks {missing:?} and has {stale:?}, which jobs.proto does not");
}

#[test]
fn fuzz_spec_arbitrary_text() {
    let known = spec_fuzz::known();
    let stats = spec_fuzz::Stats { parsed: AtomicU64::new(0), resolved: AtomicU64::new(0) };
    let text = prop_oneof![
        any::<String>(),
        proptest::collection::vec(any::<u8>(), 0..400).prop_map(|b| String::from_utf8_lossy(&b).into_owned()),
        "[a-z_\\[\\]=\" .\n0-9{},]{0,200}",
    ];
    check("spec/arbitrary-text", 2_000, text, &[("parsed", &stats.parsed), ("resolved", &stats.resolved)], |t| spec_fuzz::run_text(&t, &known, &stats));
}

#[test]
fn fuzz_spec_structured_toml() {
    let known = spec_fuzz::known();
    let stats = spec_fuzz::Stats { parsed: AtomicU64::new(0), resolved: AtomicU64::new(0) };
    let input = (spec_fuzz::doc(), proptest::option::weighted(0.2, spec_fuzz::damage()));
    check("spec/structured-toml", 6_000, input, &[("parsed", &stats.parsed), ("resolved", &stats.resolved)], |(doc, damage)| {
        let text = doc.render();
        let text = match &damage {
            Some(d) => spec_fuzz::apply(&text, d),
            None => text,
        };
        spec_fuzz::run_text(&text, &known, &stats)
    });
}

/// gRPC clients send `JobSpec` messages, which can hold u64s TOML cannot.
#[test]
fn fuzz_spec_wire_values() {
    let known = spec_fuzz::known();
    let stats = spec_fuzz::Stats { parsed: AtomicU64::new(0), resolved: AtomicU64::new(0) };
    let big = prop_oneof![Just(u64::MAX), Just(i64::MAX as u64), Just(i64::MAX as u64 + 1), (i64::MAX as u64..=u64::MAX), any::<u64>(), 1u64..10_000_000];
    let input = (spec_fuzz::doc(), proptest::collection::vec((0..spec_fuzz::WIRE_U64.len(), big), 1..3));
    check("spec/wire-u64", 3_000, input, &[("parsed", &stats.parsed), ("resolved", &stats.resolved)], |(doc, sets)| {
        let Ok(mut wire) = stirl_server::spec::parse_toml(&doc.render()) else { return Ok(()) };
        bump(&stats.parsed);
        for (i, v) in sets {
            (spec_fuzz::WIRE_U64[i].1)(&mut wire, v);
        }
        spec_fuzz::run_wire(&wire, &known, &stats)
    });
}

// ---------------------------------------------------------------------------
// 2. Worker messages
// ---------------------------------------------------------------------------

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

// ---------------------------------------------------------------------------
// 3. Dataset import
// ---------------------------------------------------------------------------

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
