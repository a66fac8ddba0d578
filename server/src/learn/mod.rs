//! The learner: SAC (docs/algorithms.md §2) and everything it owns.
//!
//! Every tensor lives on the job's learner thread ([`learner`]); the rest of the
//! server reaches it only through [`link`] and the learner reaches the server only
//! through [`host`] (docs/architecture.md).

pub mod actor;
pub mod checkpoint_writer;
pub mod collect;
pub mod error;
pub mod evals;
pub mod host;
pub mod irl_loop;
pub mod learner;
pub mod link;
pub mod polyak;
pub mod rate_limiter;
pub mod replay;
pub mod resume;
pub mod sac;
#[cfg(test)]
pub mod test_host;
pub mod twin_q;
