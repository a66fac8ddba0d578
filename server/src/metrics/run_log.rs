//! The metric log of one run: every scalar goes to `metrics.jsonl` and to the
//! TensorBoard event file, and is kept for the next `WatchJob` event.

use super::jsonl::JsonlWriter;
use super::tensorboard::EventWriter;
use std::path::Path;
use stirl_proto::v1::MetricPoint;

pub struct RunLog {
    jsonl: JsonlWriter,
    tb: EventWriter,
    pending: Vec<MetricPoint>,
    /// Rows in `metrics.jsonl`, counting this process's.
    rows: u64,
}

#[derive(serde::Deserialize)]
struct Row {
    step: u64,
    tag: String,
    value: f64,
    wall_time: f64,
}

/// Rewrites `metrics.jsonl` with its first `keep` rows (a line cut short by a
/// crash is dropped too) and returns them.
fn truncate(path: &Path, text: &str, keep: u64) -> std::io::Result<Vec<Row>> {
    let mut kept_text = String::new();
    let mut kept = Vec::new();
    for line in text.lines().take(keep as usize) {
        let Ok(row) = serde_json::from_str::<Row>(line) else { break };
        kept_text.push_str(line);
        kept_text.push('\n');
        kept.push(row);
    }
    crate::store::atomic::write_atomic(path, kept_text.as_bytes())?;
    Ok(kept)
}

fn wall_time() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

impl RunLog {
    /// Opens a run's log. A job that starts over after a restart first drops what
    /// it logged after the checkpoint it resumes from (`keep_rows`: the rows written
    /// by then, or `None` to drop everything), so nothing is logged twice; the
    /// TensorBoard file is rebuilt from what `metrics.jsonl` keeps. Rows, not env
    /// steps, mark the point: several things happen at one step in IRL jobs.
    pub fn open(run_dir: &Path, keep_rows: Option<u64>) -> std::io::Result<Self> {
        let path = run_dir.join("metrics.jsonl");
        let kept = match std::fs::read_to_string(&path) {
            Ok(text) => truncate(&path, &text, keep_rows.unwrap_or(0))?,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) => return Err(e),
        };
        for entry in std::fs::read_dir(run_dir)? {
            let p = entry?.path();
            if p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("events.out.tfevents.")) {
                std::fs::remove_file(&p)?;
            }
        }
        let mut tb = EventWriter::create(run_dir, wall_time())?;
        for row in &kept {
            tb.scalar(&row.tag, row.step, row.value, row.wall_time)?;
        }
        Ok(Self { jsonl: JsonlWriter::create(&path)?, tb, pending: Vec::new(), rows: kept.len() as u64 })
    }

    /// Logs one scalar against env steps. Non-finite values are written as they are
    /// (TensorBoard shows them), never dropped.
    pub fn scalar(&mut self, tag: &str, step: u64, value: f64) -> std::io::Result<()> {
        let now = wall_time();
        self.jsonl.scalar(tag, step, value, now)?;
        self.tb.scalar(tag, step, value, now)?;
        self.pending.push(MetricPoint { tag: tag.to_string(), step, value });
        self.rows += 1;
        Ok(())
    }

    /// Rows written so far; after `flush`, all of them are on disk.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Points logged since the last call, for watchers.
    pub fn take_pending(&mut self) -> Vec<MetricPoint> {
        std::mem::take(&mut self.pending)
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.jsonl.flush()?;
        self.tb.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reopening_keeps_the_rows_written_before_the_checkpoint_and_rebuilds_tensorboard() {
        let dir = tempfile::tempdir().unwrap();
        {
            let mut log = RunLog::open(dir.path(), None).unwrap();
            for step in [100, 200, 300] {
                log.scalar("eval/return", step, step as f64).unwrap();
            }
            log.flush().unwrap();
        }
        // A crash can leave half a line behind.
        let path = dir.path().join("metrics.jsonl");
        let mut text = std::fs::read_to_string(&path).unwrap();
        text.push_str("{\"step\":400,\"ta");
        std::fs::write(&path, text).unwrap();

        let mut log = RunLog::open(dir.path(), Some(2)).unwrap();
        log.scalar("eval/return", 300, 301.0).unwrap();
        log.flush().unwrap();
        let steps: Vec<(u64, f64)> =
            std::fs::read_to_string(&path).unwrap().lines().map(|l| serde_json::from_str::<Row>(l).map(|r| (r.step, r.value)).unwrap()).collect();
        assert_eq!(steps, [(100, 100.0), (200, 200.0), (300, 301.0)]);
        let events: Vec<_> =
            std::fs::read_dir(dir.path()).unwrap().filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.to_string_lossy().contains("tfevents")).collect();
        assert_eq!(events.len(), 1, "one event file after reopening");
        let tb = crate::metrics::tensorboard::read_scalars(&events[0]).unwrap();
        assert_eq!(tb.iter().map(|(_, s, v)| (*s, *v)).collect::<Vec<_>>(), [(100, 100.0), (200, 200.0), (300, 301.0)]);

        RunLog::open(dir.path(), None).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "", "a restart from scratch drops every row");
    }
}
