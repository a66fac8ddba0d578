//! Job specs: the properties and strategies of this target (see the crate docs).

use super::*;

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
        ("reward", "input_noise", Ty::F64),
        ("reward", "background_slope", Ty::F64),
        ("reward", "gradient_penalty", Ty::F64),
        ("reward", "scale", Ty::F64),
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
            Err(msg) => return check_parse_error(&msg.to_string()),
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
        let proto = include_str!("../../../proto/stirl/v1/jobs.proto");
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
