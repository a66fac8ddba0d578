//! `stirl sweep SPEC --set KEY=V1,V2 ...`: one job per point of the Cartesian
//! grid of the `--set` values (the paper's Fig. 3/4 sweeps as one command).
//!
//! Each `--set` names a dotted TOML key (`critic.clip`) and its values; a value is
//! read as a TOML scalar (`10`, `0.5`, `true`, `"adam"`), or as a plain string
//! when it is not valid TOML (`adam`). Every grid point is parsed with the CLI's
//! own parser and validated offline before the first job is submitted, so a bad
//! value or an unknown key submits nothing.

use crate::{grpc, progress, state_name, Client};
use anyhow::Context;
use stirl_proto::v1::{CancelJobRequest, JobSpec, SubmitJobRequest};
use stirl_server::spec::{parse_toml, resolve};

/// One `--set KEY=V1,V2,...`.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    pub key: String,
    pub values: Vec<String>,
}

/// Parses `KEY=V1,V2,...`: a dotted key of bare TOML names, and at least one value.
pub fn parse_set(arg: &str) -> anyhow::Result<Axis> {
    let (key, values) = arg.split_once('=').with_context(|| format!("--set {arg}: expected KEY=VALUE[,VALUE...], e.g. critic.clip=10,1,0.1"))?;
    let key = key.trim();
    let bare = |s: &str| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    anyhow::ensure!(key.split('.').all(bare), "--set {arg}: `{key}` is not a dotted key such as critic.clip");
    let values: Vec<String> = values.split(',').map(|v| v.trim().to_string()).collect();
    anyhow::ensure!(values.iter().all(|v| !v.is_empty()), "--set {arg}: empty value");
    Ok(Axis { key: key.to_string(), values })
}

/// The grid, first axis slowest: each point is one value index per axis.
pub fn expand(axes: &[Axis]) -> Vec<Vec<usize>> {
    let mut points = vec![vec![]];
    for axis in axes {
        points = points.into_iter().flat_map(|p| (0..axis.values.len()).map(move |i| [p.clone(), vec![i]].concat())).collect();
    }
    points
}

/// A `--set` value as TOML: a scalar when it parses as one, else a string.
pub fn scalar(raw: &str) -> toml::Value {
    match toml::from_str::<toml::Table>(&format!("v = {raw}")) {
        Ok(mut t) => t.remove("v").unwrap_or_else(|| toml::Value::String(raw.to_string())),
        Err(_) => toml::Value::String(raw.to_string()),
    }
}

/// Sets `a.b.c = value`, creating missing tables. A non-table on the way is an error.
pub fn set_dotted(table: &mut toml::Table, key: &str, value: toml::Value) -> anyhow::Result<()> {
    let parts: Vec<&str> = key.split('.').collect();
    let (last, path) = parts.split_last().context("empty key")?;
    let mut here = table;
    for (i, part) in path.iter().enumerate() {
        let entry = here.entry(part.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        here = match entry {
            toml::Value::Table(t) => t,
            other => anyhow::bail!("--set {key}: `{}` is a {}, not a table", parts[..=i].join("."), other.type_str()),
        };
    }
    here.insert(last.to_string(), value);
    Ok(())
}

/// The short names of the keys in job names: the last segment, or the whole key
/// when two keys end the same way (`sac.lr` and `critic.lr`).
pub fn labels(axes: &[Axis]) -> Vec<String> {
    let last = |k: &str| k.rsplit('.').next().unwrap_or(k).to_string();
    axes.iter().map(|a| if axes.iter().filter(|b| last(&b.key) == last(&a.key)).count() > 1 { a.key.clone() } else { last(&a.key) }).collect()
}

/// One job of the sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct GridPoint {
    /// `<name>-clip=10-optimizer=rmsprop`.
    pub name: String,
    /// (key, value as given), one per axis.
    pub settings: Vec<(String, String)>,
    pub spec: JobSpec,
}

/// Parses a generated spec with the CLI's parser; on failure returns the parser's
/// message without its source excerpt (which would point into generated text).
fn parse(text: &str) -> Result<JobSpec, String> {
    parse_toml(text).map_err(|e| e.message().to_string())
}

/// Validates offline, as `stirl_server::spec::resolve` does at submit,
/// except what only the server knows: the dataset of an `irl` job and whether a
/// CUDA `learner.device` exists there (the check runs as if it were "cpu").
fn validate(spec: &JobSpec) -> Result<(), String> {
    let mut check = spec.clone();
    if let Some(l) = check.learner.as_mut().filter(|l| l.device.as_deref().is_some_and(|d| d.starts_with("cuda"))) {
        l.device = Some("cpu".into());
    }
    resolve(&check, None).map(|_| ()).map_err(|e| e.to_string())
}

fn with_settings(base: &toml::Table, settings: &[(&str, &str)], name: Option<&str>) -> anyhow::Result<Result<JobSpec, String>> {
    let mut table = base.clone();
    for (key, raw) in settings {
        set_dotted(&mut table, key, scalar(raw))?;
    }
    if let Some(n) = name {
        table.insert("name".into(), toml::Value::String(n.to_string()));
    }
    let text = toml::to_string(&table).context("serialising the spec")?;
    Ok(parse(&text).and_then(|spec| validate(&spec).map(|_| spec)))
}

/// Every grid point of `text` (the spec file, for error messages `path`), each
/// parsed and validated. The first bad value is an error naming its key and value;
/// a bad combination names the whole point.
pub fn build(path: &str, text: &str, axes: &[Axis]) -> anyhow::Result<Vec<GridPoint>> {
    anyhow::ensure!(!axes.is_empty(), "nothing to sweep: give at least one --set KEY=V1,V2");
    if let Some(dup) = axes.iter().enumerate().find(|(i, a)| axes[..*i].iter().any(|b| b.key == a.key)) {
        anyhow::bail!("--set {} is given twice", dup.1.key);
    }
    let base_spec = parse_toml(text).map_err(|e| anyhow::anyhow!("{path}: {e}"))?;
    validate(&base_spec).map_err(|e| anyhow::anyhow!("{path}: invalid job spec: {e}"))?;
    let base: toml::Table = toml::from_str(text).map_err(|e| anyhow::anyhow!("{path}: {e}"))?;
    let base_name = base_spec.name.clone().unwrap_or_else(|| format!("{}-{}", base_spec.kind, base_spec.env));
    // Each value alone first, so the error names the one that is wrong.
    for axis in axes {
        for value in &axis.values {
            if let Err(e) = with_settings(&base, &[(&axis.key, value)], None)? {
                anyhow::bail!("--set {}={value}: invalid job spec: {e} (nothing submitted)", axis.key);
            }
        }
    }
    let labels = labels(axes);
    expand(axes)
        .into_iter()
        .map(|idx| {
            let settings: Vec<(String, String)> = axes.iter().zip(&idx).map(|(a, &i)| (a.key.clone(), a.values[i].clone())).collect();
            let name = labels.iter().zip(&settings).fold(base_name.clone(), |n, (l, (_, v))| format!("{n}-{l}={v}"));
            let pairs: Vec<(&str, &str)> = settings.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
            let spec = with_settings(&base, &pairs, Some(&name))?
                .map_err(|e| anyhow::anyhow!("grid point {}: invalid job spec: {e} (nothing submitted)", describe(&settings)))?;
            Ok(GridPoint { name, settings, spec })
        })
        .collect()
}

/// `critic.clip=10 critic.optimizer=rmsprop`.
pub fn describe(settings: &[(String, String)]) -> String {
    settings.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(" ")
}

/// Submits every point (stopping, and cancelling what this sweep already submitted,
/// if the server refuses one), prints `ID  NAME  SETTINGS` per job, and with
/// `watch` follows each job to its end. Exit code 1 if any job did not succeed.
pub async fn submit(client: &mut Client, points: &[GridPoint], watch: bool) -> anyhow::Result<i32> {
    let mut ids = Vec::new();
    for p in points {
        match grpc(client.submit_job(SubmitJobRequest { spec: Some(p.spec.clone()) }).await) {
            Ok(r) => {
                let job = r.job.context("server returned no job")?;
                println!("{}  {}  {}", job.id, p.name, describe(&p.settings));
                ids.push(job.id);
            }
            Err(e) => {
                for id in &ids {
                    let _ = client.cancel_job(CancelJobRequest { id: id.clone() }).await;
                }
                let undone = if ids.is_empty() { "nothing submitted".to_string() } else { format!("cancelled the {} jobs already submitted", ids.len()) };
                anyhow::bail!("grid point {}: {e} ({undone})", describe(&p.settings));
            }
        }
    }
    if !watch {
        return Ok(0);
    }
    let mut code = 0;
    for (i, id) in ids.iter().enumerate() {
        eprintln!("watching job {}/{}: {id}", i + 1, ids.len());
        let job = progress::watch(client, id).await?;
        println!("{}", progress::summary(&job, None));
        if state_name(&job) != "succeeded" {
            code = 1;
        }
    }
    Ok(code)
}

#[cfg(test)]
mod tests {
    use super::*;

    const IRL: &str = "kind = \"irl\"\nname = \"maze\"\nenv = \"stirl/PointMaze-v0\"\ndataset = \"d-1\"\n\n[critic]\noptimizer = \"rmsprop\"\n";

    fn axes(sets: &[&str]) -> Vec<Axis> {
        sets.iter().map(|s| parse_set(s).unwrap()).collect()
    }

    #[test]
    fn set_arguments_parse_and_bad_ones_are_refused() {
        assert_eq!(parse_set("critic.clip=10, 5,0.1").unwrap(), Axis { key: "critic.clip".into(), values: vec!["10".into(), "5".into(), "0.1".into()] });
        assert!(parse_set("critic.clip").unwrap_err().to_string().contains("expected KEY=VALUE"));
        assert!(parse_set("critic..clip=1").unwrap_err().to_string().contains("not a dotted key"));
        assert!(parse_set("critic.clip=1,,2").unwrap_err().to_string().contains("empty value"));
    }

    #[test]
    fn the_grid_is_the_cartesian_product_first_axis_slowest() {
        let a = axes(&["critic.clip=10,5,1,0.1,0.01", "critic.optimizer=rmsprop,adam,sgd"]);
        let g = expand(&a);
        assert_eq!(g.len(), 15);
        assert_eq!(&g[..4], &[vec![0, 0], vec![0, 1], vec![0, 2], vec![1, 0]]);
        assert_eq!(expand(&[]), vec![Vec::<usize>::new()]);
    }

    #[test]
    fn values_are_toml_scalars_or_strings() {
        assert_eq!(scalar("10"), toml::Value::Integer(10));
        assert_eq!(scalar("0.01"), toml::Value::Float(0.01));
        assert_eq!(scalar("1e-4"), toml::Value::Float(1e-4));
        assert_eq!(scalar("true"), toml::Value::Boolean(true));
        assert_eq!(scalar("adam"), toml::Value::String("adam".into()));
        assert_eq!(scalar("\"adam\""), toml::Value::String("adam".into()));
    }

    #[test]
    fn dotted_keys_create_tables_and_refuse_to_go_through_values() {
        let mut t: toml::Table = toml::from_str(IRL).unwrap();
        set_dotted(&mut t, "critic.clip", toml::Value::Float(0.1)).unwrap();
        set_dotted(&mut t, "irl.iterations", toml::Value::Integer(3)).unwrap();
        assert_eq!(t["critic"]["clip"].as_float(), Some(0.1));
        assert_eq!(t["critic"]["optimizer"].as_str(), Some("rmsprop"));
        assert_eq!(t["irl"]["iterations"].as_integer(), Some(3));
        let err = set_dotted(&mut t, "env.id", toml::Value::Integer(1)).unwrap_err();
        assert_eq!(err.to_string(), "--set env.id: `env` is a string, not a table");
    }

    #[test]
    fn points_are_named_set_and_validated() {
        let pts = build("s.toml", IRL, &axes(&["critic.clip=10,0.01", "critic.optimizer=rmsprop,adam"])).unwrap();
        let names: Vec<_> = pts.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(
            names,
            ["maze-clip=10-optimizer=rmsprop", "maze-clip=10-optimizer=adam", "maze-clip=0.01-optimizer=rmsprop", "maze-clip=0.01-optimizer=adam"]
        );
        let c = pts[1].spec.critic.clone().unwrap();
        assert_eq!((c.clip, c.optimizer.as_deref()), (Some(10.0), Some("adam")));
        assert_eq!(pts[1].spec.name.as_deref(), Some("maze-clip=10-optimizer=adam"));
        assert_eq!(describe(&pts[2].settings), "critic.clip=0.01 critic.optimizer=rmsprop");
        // Without a name the default `<kind>-<env>` is the stem; clashing last segments keep the whole key.
        let rl = "kind = \"rl\"\nenv = \"Hopper-v5\"\n";
        let pts = build("s.toml", rl, &axes(&["sac.lr=0.001", "rollout.batch_steps=100"])).unwrap();
        assert_eq!(pts[0].name, "rl-Hopper-v5-lr=0.001-batch_steps=100");
        assert_eq!(labels(&axes(&["sac.lr=1", "critic.lr=1"])), ["sac.lr", "critic.lr"]);
    }

    #[test]
    fn a_bad_value_or_unknown_key_is_named() {
        let err = build("s.toml", IRL, &axes(&["critic.clip=1,0", "critic.optimizer=adam"])).unwrap_err().to_string();
        assert_eq!(err, "--set critic.clip=0: invalid job spec: critic.clip: must be a positive number, got 0 (nothing submitted)");
        let err = build("s.toml", IRL, &axes(&["critic.optimizer=adam,lbfgs"])).unwrap_err().to_string();
        assert!(err.starts_with("--set critic.optimizer=lbfgs: invalid job spec: critic.optimizer: unknown optimizer `lbfgs`"), "{err}");
        let err = build("s.toml", IRL, &axes(&["critic.cilp=1"])).unwrap_err().to_string();
        assert!(err.starts_with("--set critic.cilp=1: invalid job spec: unknown field `cilp`"), "{err}");
        let err = build("s.toml", IRL, &axes(&["sac.batch_size=big"])).unwrap_err().to_string();
        assert!(err.starts_with("--set sac.batch_size=big: invalid job spec: invalid type: string \"big\""), "{err}");
        let err = build("s.toml", IRL, &axes(&["critic.clip=1", "critic.clip=2"])).unwrap_err().to_string();
        assert_eq!(err, "--set critic.clip is given twice");
        // A critic section on an rl job is refused by resolve, which names it.
        let err = build("s.toml", "kind = \"rl\"\nenv = \"Hopper-v5\"\n", &axes(&["critic.clip=1"])).unwrap_err().to_string();
        assert!(err.contains("critic: only applies to irl jobs"), "{err}");
    }

    #[test]
    fn a_cuda_device_is_left_to_the_server_to_check() {
        let spec = "kind = \"rl\"\nenv = \"Hopper-v5\"\n[learner]\ndevice = \"cuda\"\n";
        let pts = build("s.toml", spec, &axes(&["sac.lr=0.001"])).unwrap();
        assert_eq!(pts[0].spec.learner.clone().unwrap().device.as_deref(), Some("cuda"));
    }
}
