//! A TensorBoard event-file writer for scalars.
//!
//! The format is TFRecord framing around `tensorflow.Event` protos:
//! `u64 len | u32 masked_crc32c(len) | Event bytes | u32 masked_crc32c(bytes)`,
//! little-endian. The first record carries `file_version = "brain.Event:2"`.

use prost::Message;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

#[derive(Clone, PartialEq, Message)]
pub struct Event {
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    #[prost(int64, tag = "2")]
    pub step: i64,
    #[prost(string, optional, tag = "3")]
    pub file_version: Option<String>,
    #[prost(message, optional, tag = "5")]
    pub summary: Option<Summary>,
}

#[derive(Clone, PartialEq, Message)]
pub struct Summary {
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<SummaryValue>,
}

#[derive(Clone, PartialEq, Message)]
pub struct SummaryValue {
    #[prost(string, tag = "1")]
    pub tag: String,
    #[prost(float, optional, tag = "2")]
    pub simple_value: Option<f32>,
}

pub struct EventWriter {
    out: BufWriter<File>,
    path: PathBuf,
}

/// CRC32-C masked as TFRecord requires, so that CRCs of CRCs stay distinct.
pub fn masked_crc(bytes: &[u8]) -> u32 {
    let crc = crc32c::crc32c(bytes);
    (crc.rotate_right(15)).wrapping_add(0xa282_ead8)
}

impl EventWriter {
    /// Creates `events.out.tfevents.<unix seconds>.stirl` in `dir`.
    pub fn create(dir: &Path, wall_time: f64) -> std::io::Result<Self> {
        let path = dir.join(format!("events.out.tfevents.{}.stirl", wall_time as u64));
        let mut w = Self { out: BufWriter::new(File::create(&path)?), path };
        w.record(&Event { wall_time, step: 0, file_version: Some("brain.Event:2".into()), summary: None })?;
        Ok(w)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn scalar(&mut self, tag: &str, step: u64, value: f64, wall_time: f64) -> std::io::Result<()> {
        let value = SummaryValue { tag: tag.to_string(), simple_value: Some(value as f32) };
        self.record(&Event { wall_time, step: step as i64, file_version: None, summary: Some(Summary { value: vec![value] }) })
    }

    fn record(&mut self, event: &Event) -> std::io::Result<()> {
        let data = event.encode_to_vec();
        let len = (data.len() as u64).to_le_bytes();
        self.out.write_all(&len)?;
        self.out.write_all(&masked_crc(&len).to_le_bytes())?;
        self.out.write_all(&data)?;
        self.out.write_all(&masked_crc(&data).to_le_bytes())
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

/// Reads back every scalar `(tag, step, value)` of an event file, checking the CRCs.
pub fn read_scalars(path: &Path) -> std::io::Result<Vec<(String, i64, f32)>> {
    let bytes = std::fs::read(path)?;
    let corrupt = |what: &str| std::io::Error::new(std::io::ErrorKind::InvalidData, format!("{}: {what}", path.display()));
    let mut out = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let header = bytes.get(at..at + 12).ok_or_else(|| corrupt("truncated header"))?;
        let len = u64::from_le_bytes(header[..8].try_into().unwrap()) as usize;
        if masked_crc(&header[..8]) != u32::from_le_bytes(header[8..12].try_into().unwrap()) {
            return Err(corrupt("bad length crc"));
        }
        let data = bytes.get(at + 12..at + 12 + len).ok_or_else(|| corrupt("truncated record"))?;
        let crc = bytes.get(at + 12 + len..at + 16 + len).ok_or_else(|| corrupt("truncated crc"))?;
        if masked_crc(data) != u32::from_le_bytes(crc.try_into().unwrap()) {
            return Err(corrupt("bad data crc"));
        }
        let event = Event::decode(data).map_err(|e| corrupt(&e.to_string()))?;
        for v in event.summary.map(|s| s.value).unwrap_or_default() {
            out.push((v.tag, event.step, v.simple_value.unwrap_or(f32::NAN)));
        }
        at += 16 + len;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masked_crc_matches_tensorflow_reference() {
        // crc32c("") = 0 masks to the constant; crc32c("123456789") = 0xE3069283 (RFC 3720).
        assert_eq!(masked_crc(b""), 0xa282_ead8);
        assert_eq!(crc32c::crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(masked_crc(b"123456789"), 0xE306_9283u32.rotate_right(15).wrapping_add(0xa282_ead8));
    }

    #[test]
    fn scalars_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = EventWriter::create(dir.path(), 1.0).unwrap();
        w.scalar("eval/return", 1000, 12.5, 2.0).unwrap();
        w.scalar("losses/qf", 2000, -0.25, 3.0).unwrap();
        w.flush().unwrap();
        let back = read_scalars(w.path()).unwrap();
        assert_eq!(back, [("eval/return".to_string(), 1000, 12.5), ("losses/qf".to_string(), 2000, -0.25)]);
    }
}
