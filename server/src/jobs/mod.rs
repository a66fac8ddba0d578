//! Jobs: the service that owns every job's lifecycle, the shared job runtime,
//! worker leases and the dispatcher that hands tasks to workers.

pub mod dispatcher;
pub mod runtime;
pub mod service;
pub mod workers;
