//! `stirl compare JOB...`: a table of final and best values of one metric per
//! job, and a PNG of the curves against env steps (the paper's Fig. 3/4).
//!
//! Each job's metrics come from its `metrics.jsonl` artifact, one
//! `{"step", "tag", "value", "wall_time"}` object per line.

use crate::{download_artifact, grpc, plot, state_name, Client};
use anyhow::Context;
use std::path::Path;
use stirl_proto::v1::GetJobRequest;

/// The tag used when the requested one was logged by none of the jobs.
pub const FALLBACK_TAG: &str = "eval/return";
/// The Wasserstein estimate W_est of ST-IRL jobs (docs/algorithms.md §4.1).
pub const W_TAG: &str = "irl/wasserstein";

/// One line of `metrics.jsonl`. A non-finite value is written as `null`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct MetricRow {
    pub step: u64,
    pub tag: String,
    #[serde(deserialize_with = "nan_for_null")]
    pub value: f64,
    pub wall_time: f64,
}

fn nan_for_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(<Option<f64> as serde::Deserialize>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Parses `metrics.jsonl`. A running job's file may end in a line still being
/// written: an unterminated last line that does not parse is skipped.
pub fn parse_metrics(text: &str) -> anyhow::Result<Vec<MetricRow>> {
    let complete = text.ends_with('\n');
    let lines: Vec<&str> = text.lines().collect();
    let mut rows = Vec::with_capacity(lines.len());
    for (i, line) in lines.iter().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<MetricRow>(line) {
            Ok(r) => rows.push(r),
            Err(_) if i + 1 == lines.len() && !complete => {}
            Err(e) => anyhow::bail!("metrics.jsonl line {}: {e}", i + 1),
        }
    }
    Ok(rows)
}

/// `(step, value)` of one tag, in logged order.
pub fn curve(rows: &[MetricRow], tag: &str) -> Vec<(u64, f64)> {
    rows.iter().filter(|r| r.tag == tag).map(|r| (r.step, r.value)).collect()
}

/// The requested tag if any job logged it, else [`FALLBACK_TAG`] if any job
/// logged that, else `None`.
pub fn pick_tag<'a>(jobs: &[&[MetricRow]], requested: &'a str) -> Option<&'a str> {
    let logged = |tag: &str| jobs.iter().any(|rows| rows.iter().any(|r| r.tag == tag));
    if logged(requested) {
        Some(requested)
    } else if logged(FALLBACK_TAG) {
        Some(FALLBACK_TAG)
    } else {
        None
    }
}

/// Lower is better for losses; higher for everything else (returns, ratios, scores).
pub fn lower_is_better(tag: &str) -> bool {
    tag.starts_with("losses/")
}

/// What the table shows for one job.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    pub final_value: Option<f64>,
    pub best_value: Option<f64>,
    pub final_w: Option<f64>,
    /// Seconds from the first to the last logged point.
    pub wall_s: Option<f64>,
}

pub fn summarize(rows: &[MetricRow], tag: &str) -> Summary {
    let values: Vec<f64> = curve(rows, tag).into_iter().map(|(_, v)| v).collect();
    let finite = values.iter().copied().filter(|v| v.is_finite());
    let best = if lower_is_better(tag) { finite.reduce(f64::min) } else { finite.reduce(f64::max) };
    let (first, last) = rows.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), r| (a.min(r.wall_time), b.max(r.wall_time)));
    Summary {
        final_value: values.last().copied(),
        best_value: best,
        final_w: curve(rows, W_TAG).last().map(|&(_, v)| v),
        wall_s: (last >= first).then_some(last - first),
    }
}

fn cell(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.4}")).unwrap_or_else(|| "-".into())
}

/// Fetches every job's metrics, prints the table and writes the chart to `output`.
pub async fn run(client: &mut Client, jobs: &[String], requested: &str, output: &Path) -> anyhow::Result<i32> {
    anyhow::ensure!(!jobs.is_empty(), "name at least one job");
    let mut fetched = Vec::new();
    for id in jobs {
        let job = grpc(client.get_job(GetJobRequest { id: id.clone() }).await)?;
        let text = match download_artifact(client, id, "metrics.jsonl").await {
            Ok(bytes) => String::from_utf8(bytes).with_context(|| format!("job {id}: metrics.jsonl is not UTF-8"))?,
            // A queued job has logged nothing yet: show it with empty cells.
            Err(_) if state_name(&job) == "queued" => String::new(),
            Err(e) => return Err(e.context(format!("job {id}: cannot fetch metrics.jsonl"))),
        };
        let rows = parse_metrics(&text).with_context(|| format!("job {id}"))?;
        fetched.push((job, rows));
    }
    let all: Vec<&[MetricRow]> = fetched.iter().map(|(_, r)| r.as_slice()).collect();
    let tag = pick_tag(&all, requested).with_context(|| format!("none of the jobs logged `{requested}` or `{FALLBACK_TAG}` yet"))?;
    if tag != requested {
        println!("({requested} was logged by none of these jobs; showing {tag})");
    }
    let best = if lower_is_better(tag) { "min" } else { "max" };
    println!("{:<16} {:<32} {:<10} {:>12} {:>12} {:>12} {:>9}", "JOB", "NAME", "STATE", format!("FINAL {tag}"), format!("BEST ({best})"), "W_EST", "WALL (s)");
    let mut series = Vec::new();
    for (job, rows) in &fetched {
        let s = summarize(rows, tag);
        let wall = s.wall_s.map(|w| format!("{w:.0}")).unwrap_or_else(|| "-".into());
        println!(
            "{:<16} {:<32} {:<10} {:>12} {:>12} {:>12} {:>9}",
            job.id,
            job.name,
            state_name(job),
            cell(s.final_value),
            cell(s.best_value),
            cell(s.final_w),
            wall
        );
        let points: Vec<(f64, f64)> = curve(rows, tag).into_iter().map(|(x, y)| (x as f64, y)).collect();
        series.push(plot::Series { label: format!("{} ({})", job.name, job.id), points });
    }
    plot::line_chart(output, &format!("{tag} by env step"), "env steps", tag, &series)?;
    println!("wrote {} ({}x{})", output.display(), plot::WIDTH, plot::HEIGHT);
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    const JSONL: &str = r#"{"step":0,"tag":"irl/wasserstein","value":0.5,"wall_time":100.0}
{"step":1000,"tag":"eval/return","value":-40.0,"wall_time":101.5}
{"step":1000,"tag":"irl/wasserstein","value":0.25,"wall_time":102.0}
{"step":2000,"tag":"eval/return","value":-55.5,"wall_time":110.0}
{"step":2000,"tag":"losses/critic","value":null,"wall_time":110.0}
"#;

    #[test]
    fn metrics_parse_with_nulls_as_nan() {
        let rows = parse_metrics(JSONL).unwrap();
        assert_eq!(rows.len(), 5);
        assert_eq!(rows[1], MetricRow { step: 1000, tag: "eval/return".into(), value: -40.0, wall_time: 101.5 });
        assert!(rows[4].value.is_nan());
        assert_eq!(curve(&rows, "eval/return"), [(1000, -40.0), (2000, -55.5)]);
    }

    #[test]
    fn a_partial_last_line_is_skipped_but_a_bad_middle_line_is_an_error() {
        let partial = format!("{JSONL}{{\"step\":3000,\"tag\":\"eval/ret");
        assert_eq!(parse_metrics(&partial).unwrap().len(), 5);
        let bad = JSONL.replacen("\"value\":0.25", "\"value\":\"x\"", 1);
        assert!(parse_metrics(&bad).unwrap_err().to_string().starts_with("metrics.jsonl line 3:"));
        assert!(parse_metrics("").unwrap().is_empty());
    }

    #[test]
    fn summary_has_final_best_w_and_wall_clock() {
        let rows = parse_metrics(JSONL).unwrap();
        let s = summarize(&rows, "eval/return");
        assert_eq!(s, Summary { final_value: Some(-55.5), best_value: Some(-40.0), final_w: Some(0.25), wall_s: Some(10.0) });
        let none = summarize(&[], "eval/return");
        assert_eq!(none, Summary { final_value: None, best_value: None, final_w: None, wall_s: None });
        // NaN losses are not "best"; losses are minimised.
        assert_eq!(summarize(&rows, "losses/critic").best_value, None);
        assert!(lower_is_better("losses/critic") && !lower_is_better("eval/expert_ratio"));
    }

    #[test]
    fn the_tag_falls_back_to_eval_return() {
        let rows = parse_metrics(JSONL).unwrap();
        assert_eq!(pick_tag(&[&rows], "eval/expert_ratio"), Some("eval/return"));
        assert_eq!(pick_tag(&[&[], &rows], "irl/wasserstein"), Some("irl/wasserstein"));
        assert_eq!(pick_tag(&[&[]], "eval/expert_ratio"), None);
    }
}
