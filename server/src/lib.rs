//! The stirl server: job registry, worker sessions and the per-job SAC learner.
#![forbid(unsafe_code)]

pub mod learn;
