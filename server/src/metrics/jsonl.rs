//! `metrics.jsonl`: one JSON object per scalar, `{"step", "tag", "value", "wall_time"}`.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

pub struct JsonlWriter {
    out: BufWriter<File>,
}

impl JsonlWriter {
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let file = std::fs::OpenOptions::new().create(true).append(true).open(path)?;
        Ok(Self { out: BufWriter::new(file) })
    }

    pub fn scalar(&mut self, tag: &str, step: u64, value: f64, wall_time: f64) -> std::io::Result<()> {
        let line = serde_json::json!({ "step": step, "tag": tag, "value": value, "wall_time": wall_time });
        writeln!(self.out, "{line}")
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}
