//! Why a saved state cannot be loaded back: a tensor missing or of the wrong shape,
//! or a file that cannot be read. Each message names the key or the file.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint lacks `{0}`")]
    Missing(String),
    #[error("checkpoint `{key}` has shape {got:?}, expected {want:?}")]
    Shape { key: String, got: Vec<i64>, want: Vec<i64> },
    #[error("checkpoint `{key}`: {source}")]
    Tensor { key: String, source: tch::TchError },
    /// Unreadable, unparsable or not what the job needs.
    #[error("{}: {problem}", path.display())]
    File { path: PathBuf, problem: String },
}

impl CheckpointError {
    pub fn file(path: &Path, problem: impl ToString) -> Self {
        Self::File { path: path.to_path_buf(), problem: problem.to_string() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_the_key_or_the_file() {
        assert_eq!(CheckpointError::Missing("optim.qf.step".into()).to_string(), "checkpoint lacks `optim.qf.step`");
        let shape = CheckpointError::Shape { key: "actor.fc1.weight".into(), got: vec![64, 3], want: vec![64, 4] };
        assert_eq!(shape.to_string(), "checkpoint `actor.fc1.weight` has shape [64, 3], expected [64, 4]");
        assert_eq!(CheckpointError::file(Path::new("run/step-1/state.json"), "EOF").to_string(), "run/step-1/state.json: EOF");
    }
}
