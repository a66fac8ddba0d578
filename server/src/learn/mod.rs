//! The learner: SAC (docs/algorithms.md §2) and everything it owns.
//!
//! Every tensor lives on the job's learner thread ([`learner`]); async code only
//! talks to it through channels.

pub mod actor;
pub mod collect;
pub mod host;
pub mod learner;
pub mod link;
pub mod polyak;
pub mod rate_limiter;
pub mod replay;
pub mod resume;
pub mod sac;
pub mod twin_q;
