//! Everything on disk under `--data-dir`: the SQLite registry, run folders and checkpoints.

pub mod atomic;
pub mod checkpoint;
pub mod dataset;
pub mod job_state;
pub mod registry;
