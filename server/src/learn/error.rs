//! Why a learner stops a job. The message becomes the failed job's reason, so each
//! names what a user can act on: the spec field, the dataset, the file.

use crate::learn::host::HostError;
use crate::nn::checkpoint_error::CheckpointError;
use crate::nn::weights::WeightsError;
use crate::spec::SpecError;

#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// A spec value that turned out unusable once the env was known.
    #[error("{0}")]
    Spec(#[from] SpecError),
    /// The job's expert dataset cannot be read or does not fit the env.
    #[error("dataset `{id}`: {problem}")]
    Dataset { id: String, problem: String },
    /// Writing metrics or checkpoints under the run folder failed.
    #[error("run folder: {0}")]
    RunFolder(#[from] std::io::Error),
    #[error("cannot open the metric files: {0}")]
    MetricFiles(std::io::Error),
    /// A checkpoint or resume file is unreadable or does not fit the job.
    #[error("{0}")]
    Checkpoint(#[from] CheckpointError),
    #[error("{0}")]
    Weights(#[from] WeightsError),
    /// A collect job's episodes came back with widths that do not fit its env.
    #[error("the collected episodes do not form a dataset: {0}")]
    Episodes(#[from] ndarray::ShapeError),
    /// The registry refused a write the learner asked the host for.
    #[error("{0}")]
    Host(#[from] HostError),
    #[error("training diverged at update {update}: qf loss {qf}, actor loss {actor}")]
    Diverged { update: u64, qf: f64, actor: f64 },
    #[error("the server dropped the job")]
    Dropped,
}

/// A [`LearnError::Spec`] for `field`.
pub fn spec_error(field: &str, problem: impl Into<String>) -> LearnError {
    LearnError::Spec(SpecError { field: field.into(), problem: problem.into() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_the_field_the_dataset_or_the_file() {
        assert_eq!(spec_error("reward.checkpoint", "no job `j-gone`").to_string(), "reward.checkpoint: no job `j-gone`");
        let dataset = LearnError::Dataset { id: "d-1".into(), problem: "3-wide states, but `E-v0` observes 4".into() };
        assert_eq!(dataset.to_string(), "dataset `d-1`: 3-wide states, but `E-v0` observes 4");
        let io = LearnError::from(std::io::Error::new(std::io::ErrorKind::StorageFull, "no space left"));
        assert_eq!(io.to_string(), "run folder: no space left");
        assert_eq!(LearnError::Diverged { update: 7, qf: f64::NAN, actor: 1.5 }.to_string(), "training diverged at update 7: qf loss NaN, actor loss 1.5");
    }
}
