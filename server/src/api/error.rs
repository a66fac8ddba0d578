//! The one mapping from domain errors to gRPC statuses.

use crate::jobs::service::ServiceError;
use tonic::Status;

impl From<ServiceError> for Status {
    fn from(e: ServiceError) -> Self {
        let msg = e.to_string();
        match e {
            ServiceError::InvalidSpec(_) | ServiceError::UnknownEnv { .. } | ServiceError::InvalidDataset(_) => Status::invalid_argument(msg),
            ServiceError::EnvProbe { .. } => Status::unavailable(msg),
            ServiceError::NoSuchJob(_) | ServiceError::NoSuchArtifact(..) | ServiceError::NoSuchDataset(_) => Status::not_found(msg),
            ServiceError::AlreadyFinal { .. } => Status::failed_precondition(msg),
            ServiceError::Registry(_) | ServiceError::Io(_) => {
                tracing::error!("internal error: {msg}");
                Status::internal(msg)
            }
        }
    }
}
