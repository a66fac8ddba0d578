//! Jobs: specs, the state machine, the rate limiter, the shared job runtime,
//! worker leases and the dispatcher that hands tasks to workers.

pub mod dispatcher;
pub mod rate_limiter;
pub mod runtime;
pub mod service;
pub mod spec;
pub mod state;
pub mod workers;
