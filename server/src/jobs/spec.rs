//! Job specs: defaults and validation.
//!
//! A [`JobSpec`] from the wire has every field optional. [`resolve`] fills the
//! defaults (this file is the only place they live) and checks every value, so a
//! bad spec is refused at submit with the offending field named.

use serde::Serialize;
use stirl_proto::v1::{EvalSpec, JobSpec, LearnerSpec, RolloutSpec, SacSpec};

/// A fully resolved `rl` job: SAC on the env's own reward.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RlSpec {
    pub name: String,
    pub env: String,
    pub seed: u64,
    pub total_env_steps: u64,
    pub sac: SacSettings,
    pub rollout: RolloutSettings,
    pub eval: EvalSettings,
    pub learner: LearnerSettings,
}

/// SAC settings; the SB3 / rl-zoo defaults (ALGORITHMS.md §2).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SacSettings {
    pub hidden: Vec<u32>,
    pub lr: f64,
    pub batch_size: u32,
    pub buffer_size: u64,
    pub gamma: f64,
    pub tau: f64,
    /// `None`: tune α automatically.
    pub alpha: Option<f64>,
    pub initial_alpha: f64,
    /// `None`: `-|A|`, known once a worker has described the env.
    pub target_entropy: Option<f64>,
    pub learning_starts: u64,
    pub update_to_data: f64,
    pub rate_tolerance: u64,
    pub push_every: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RolloutSettings {
    pub envs_per_worker: u32,
    pub batch_steps: u32,
    /// 0 = every worker that can make the env.
    pub max_workers: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalSettings {
    pub every_steps: u64,
    pub episodes: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LearnerSettings {
    pub device: String,
    pub threads: u32,
    pub checkpoint_every_steps: u64,
}

/// A spec value that cannot run. `field` is the dotted TOML path.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {problem}")]
pub struct SpecError {
    pub field: String,
    pub problem: String,
}

fn bad(field: &str, problem: impl Into<String>) -> SpecError {
    SpecError { field: field.to_string(), problem: problem.into() }
}

pub const JOB_KINDS: &[&str] = &["rl"];

/// Fills defaults and validates. The result is what the job runs with.
pub fn resolve(spec: &JobSpec) -> Result<RlSpec, SpecError> {
    if spec.kind != "rl" {
        let got = if spec.kind.is_empty() { "nothing".to_string() } else { format!("`{}`", spec.kind) };
        return Err(bad("kind", format!("unknown job kind {got}; expected one of: {}", JOB_KINDS.join(", "))));
    }
    if spec.env.trim().is_empty() {
        return Err(bad("env", "missing: name a Gymnasium env id such as \"Hopper-v5\""));
    }
    let sac = spec.sac.clone().unwrap_or_default();
    let rollout = spec.rollout.clone().unwrap_or_default();
    let eval = spec.eval.clone().unwrap_or_default();
    let learner = spec.learner.clone().unwrap_or_default();
    let total_env_steps = positive("total_env_steps", spec.total_env_steps.unwrap_or(1_000_000))?;
    let resolved = RlSpec {
        name: spec.name.clone().unwrap_or_else(|| spec.env.clone()),
        env: spec.env.clone(),
        seed: spec.seed.unwrap_or(0),
        total_env_steps,
        sac: resolve_sac(&sac)?,
        rollout: resolve_rollout(&rollout)?,
        eval: EvalSettings {
            every_steps: positive("eval.every_steps", eval.every_steps.unwrap_or(10_000))?,
            episodes: positive("eval.episodes", eval.episodes.unwrap_or(10) as u64)? as u32,
        },
        learner: resolve_learner(&learner)?,
    };
    if resolved.sac.learning_starts >= total_env_steps {
        return Err(bad("sac.learning_starts", format!("{} leaves no learning within total_env_steps = {total_env_steps}", resolved.sac.learning_starts)));
    }
    Ok(resolved)
}

fn resolve_sac(s: &SacSpec) -> Result<SacSettings, SpecError> {
    let hidden = if s.hidden.is_empty() { vec![256, 256] } else { s.hidden.clone() };
    if let Some(w) = hidden.iter().find(|&&w| w == 0 || w > 4096) {
        return Err(bad("sac.hidden", format!("layer width {w} is outside 1..=4096")));
    }
    let batch_size = positive("sac.batch_size", s.batch_size.unwrap_or(256) as u64)? as u32;
    let buffer_size = positive("sac.buffer_size", s.buffer_size.unwrap_or(1_000_000))?;
    if buffer_size < batch_size as u64 {
        return Err(bad("sac.buffer_size", format!("{buffer_size} is smaller than sac.batch_size = {batch_size}")));
    }
    Ok(SacSettings {
        hidden,
        lr: positive_real("sac.lr", s.lr.unwrap_or(3e-4))?,
        batch_size,
        buffer_size,
        gamma: in_range("sac.gamma", s.gamma.unwrap_or(0.99), "[0, 1)", |v| (0.0..1.0).contains(&v))?,
        tau: in_range("sac.tau", s.tau.unwrap_or(0.005), "(0, 1]", |v| v > 0.0 && v <= 1.0)?,
        alpha: s.alpha.map(|a| positive_real("sac.alpha", a)).transpose()?,
        initial_alpha: positive_real("sac.initial_alpha", s.initial_alpha.unwrap_or(1.0))?,
        target_entropy: s.target_entropy.map(|t| finite("sac.target_entropy", t)).transpose()?,
        learning_starts: s.learning_starts.unwrap_or(10_000),
        update_to_data: positive_real("sac.update_to_data", s.update_to_data.unwrap_or(1.0))?,
        rate_tolerance: s.rate_tolerance.unwrap_or(1_000),
        push_every: positive("sac.push_every", s.push_every.unwrap_or(100) as u64)? as u32,
    })
}

fn resolve_rollout(r: &RolloutSpec) -> Result<RolloutSettings, SpecError> {
    let envs_per_worker = positive("rollout.envs_per_worker", r.envs_per_worker.unwrap_or(1) as u64)? as u32;
    let batch_steps = positive("rollout.batch_steps", r.batch_steps.unwrap_or(200) as u64)? as u32;
    if batch_steps > 100_000 {
        return Err(bad("rollout.batch_steps", format!("{batch_steps} is above the limit of 100000")));
    }
    Ok(RolloutSettings { envs_per_worker, batch_steps, max_workers: r.max_workers.unwrap_or(0) })
}

fn resolve_learner(l: &LearnerSpec) -> Result<LearnerSettings, SpecError> {
    let device = l.device.clone().unwrap_or_else(|| "cpu".to_string());
    parse_device(&device).map_err(|p| bad("learner.device", p))?;
    Ok(LearnerSettings { device, threads: l.threads.unwrap_or(0), checkpoint_every_steps: l.checkpoint_every_steps.unwrap_or(0) })
}

/// `"cpu"`, `"cuda"` or `"cuda:N"`; CUDA must be visible to libtorch.
pub fn parse_device(s: &str) -> Result<tch::Device, String> {
    let device = match s {
        "cpu" => return Ok(tch::Device::Cpu),
        "cuda" => tch::Device::Cuda(0),
        other => match other.strip_prefix("cuda:").and_then(|n| n.parse().ok()) {
            Some(n) => tch::Device::Cuda(n),
            None => return Err(format!("unknown device `{s}`; expected \"cpu\", \"cuda\" or \"cuda:N\"")),
        },
    };
    let visible = tch::Cuda::device_count() as usize;
    match device {
        tch::Device::Cuda(n) if n >= visible => Err(format!("`{s}` requested but libtorch sees {visible} CUDA device(s); is this a GPU build?")),
        d => Ok(d),
    }
}

fn positive(field: &str, v: u64) -> Result<u64, SpecError> {
    if v == 0 { Err(bad(field, "must be at least 1")) } else { Ok(v) }
}

fn finite(field: &str, v: f64) -> Result<f64, SpecError> {
    if v.is_finite() { Ok(v) } else { Err(bad(field, format!("must be a finite number, got {v}"))) }
}

fn positive_real(field: &str, v: f64) -> Result<f64, SpecError> {
    if v.is_finite() && v > 0.0 { Ok(v) } else { Err(bad(field, format!("must be a positive number, got {v}"))) }
}

fn in_range(field: &str, v: f64, shown: &str, ok: impl Fn(f64) -> bool) -> Result<f64, SpecError> {
    if v.is_finite() && ok(v) { Ok(v) } else { Err(bad(field, format!("must be in {shown}, got {v}"))) }
}

impl From<&RlSpec> for JobSpec {
    /// The resolved spec with every field explicit, as echoed to `spec.toml` and `GetJob`.
    fn from(s: &RlSpec) -> Self {
        JobSpec {
            kind: "rl".into(),
            name: Some(s.name.clone()),
            env: s.env.clone(),
            seed: Some(s.seed),
            total_env_steps: Some(s.total_env_steps),
            sac: Some(SacSpec {
                hidden: s.sac.hidden.clone(),
                lr: Some(s.sac.lr),
                batch_size: Some(s.sac.batch_size),
                buffer_size: Some(s.sac.buffer_size),
                gamma: Some(s.sac.gamma),
                tau: Some(s.sac.tau),
                alpha: s.sac.alpha,
                initial_alpha: Some(s.sac.initial_alpha),
                target_entropy: s.sac.target_entropy,
                learning_starts: Some(s.sac.learning_starts),
                update_to_data: Some(s.sac.update_to_data),
                rate_tolerance: Some(s.sac.rate_tolerance),
                push_every: Some(s.sac.push_every),
            }),
            rollout: Some(RolloutSpec {
                envs_per_worker: Some(s.rollout.envs_per_worker),
                batch_steps: Some(s.rollout.batch_steps),
                max_workers: Some(s.rollout.max_workers),
            }),
            eval: Some(EvalSpec { every_steps: Some(s.eval.every_steps), episodes: Some(s.eval.episodes) }),
            learner: Some(LearnerSpec {
                device: Some(s.learner.device.clone()),
                threads: Some(s.learner.threads),
                checkpoint_every_steps: Some(s.learner.checkpoint_every_steps),
            }),
        }
    }
}

/// Parses a TOML job spec into the wire type; unknown keys are refused with their name.
pub fn parse_toml(text: &str) -> Result<JobSpec, String> {
    toml::from_str(text).map_err(|e| e.to_string().trim().replace('\n', " "))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(toml: &str) -> JobSpec {
        parse_toml(toml).unwrap()
    }

    #[test]
    fn defaults_are_the_sb3_values() {
        let s = resolve(&spec("kind = \"rl\"\nenv = \"Hopper-v5\"")).unwrap();
        assert_eq!(s.sac.hidden, [256, 256]);
        assert_eq!((s.sac.lr, s.sac.batch_size, s.sac.buffer_size, s.sac.gamma, s.sac.tau), (3e-4, 256, 1_000_000, 0.99, 0.005));
        assert_eq!((s.sac.alpha, s.sac.initial_alpha, s.sac.learning_starts, s.sac.update_to_data), (None, 1.0, 10_000, 1.0));
    }

    #[test]
    fn resolving_the_echoed_spec_is_idempotent() {
        let s = resolve(&spec("kind = \"rl\"\nenv = \"Hopper-v5\"\n[sac]\nalpha = 0.2")).unwrap();
        assert_eq!(resolve(&JobSpec::from(&s)).unwrap(), s);
    }

    #[test]
    fn a_negative_learning_rate_names_the_field() {
        let err = resolve(&spec("kind = \"rl\"\nenv = \"Hopper-v5\"\n[sac]\nlr = -0.001")).unwrap_err();
        assert_eq!(err.to_string(), "sac.lr: must be a positive number, got -0.001");
    }

    #[test]
    fn an_unknown_field_is_refused_by_name() {
        let err = parse_toml("kind = \"rl\"\nenv = \"Hopper-v5\"\n[sac]\nlearning_rate = 0.1").unwrap_err();
        assert!(err.contains("unknown field `learning_rate`"), "{err}");
    }

    #[test]
    fn an_unknown_kind_lists_the_known_ones() {
        let err = resolve(&spec("kind = \"dqn\"\nenv = \"Hopper-v5\"")).unwrap_err();
        assert_eq!(err.to_string(), "kind: unknown job kind `dqn`; expected one of: rl");
    }

    #[test]
    fn other_bad_values_are_refused() {
        for (toml, field) in [
            ("[sac]\ngamma = 1.0", "sac.gamma"),
            ("[sac]\nbatch_size = 0", "sac.batch_size"),
            ("[sac]\nhidden = [0]", "sac.hidden"),
            ("[learner]\ndevice = \"tpu\"", "learner.device"),
            ("total_env_steps = 100", "sac.learning_starts"),
        ] {
            let err = resolve(&spec(&format!("kind = \"rl\"\nenv = \"Hopper-v5\"\n{toml}"))).unwrap_err();
            assert_eq!(err.field, field, "{toml}: {err}");
        }
    }

    #[test]
    fn every_example_spec_parses_and_validates() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
        let mut seen = 0;
        let mut dirs = vec![root];
        while let Some(dir) = dirs.pop() {
            for entry in std::fs::read_dir(&dir).unwrap() {
                let path = entry.unwrap().path();
                if path.is_dir() {
                    dirs.push(path);
                } else if path.extension().is_some_and(|e| e == "toml") {
                    let text = std::fs::read_to_string(&path).unwrap();
                    let spec = parse_toml(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                    resolve(&spec).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                    seen += 1;
                }
            }
        }
        assert!(seen >= 2, "found only {seen} example specs");
    }
}
