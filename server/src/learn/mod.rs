//! The learner: SAC (docs/algorithms.md §2) and everything it owns.
//!
//! Every tensor lives on the job's learner thread ([`learner`]); async code only
//! talks to it through channels.

pub mod actor;
pub mod collect;
pub mod init;
pub mod learner;
pub mod optim;
pub mod polyak;
pub mod replay;
pub mod resume;
pub mod sac;
pub mod twin_q;
pub mod weights;
