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
}

fn wall_time() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

impl RunLog {
    pub fn create(run_dir: &Path) -> std::io::Result<Self> {
        Ok(Self { jsonl: JsonlWriter::create(&run_dir.join("metrics.jsonl"))?, tb: EventWriter::create(run_dir, wall_time())?, pending: Vec::new() })
    }

    /// Logs one scalar against env steps. Non-finite values are written as they are
    /// (TensorBoard shows them), never dropped.
    pub fn scalar(&mut self, tag: &str, step: u64, value: f64) -> std::io::Result<()> {
        let now = wall_time();
        self.jsonl.scalar(tag, step, value, now)?;
        self.tb.scalar(tag, step, value, now)?;
        self.pending.push(MetricPoint { tag: tag.to_string(), step, value });
        Ok(())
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
