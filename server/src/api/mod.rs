//! gRPC services. Thin: validate input, call into `jobs`, map errors to `Status`.

pub mod auth;
pub mod batch;
pub mod error;
pub mod job_api;
pub mod worker_api;
