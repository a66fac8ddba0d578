//! IRL: the learned state-only reward, the Wasserstein critic and the
//! discriminators, and their losses (docs/algorithms.md §4–§6).

pub mod adversarial;
pub mod covariance;
pub mod discriminator;
pub mod frozen;
pub mod nets;
pub mod obs_norm;
pub mod trainer;
pub mod wasserstein;
