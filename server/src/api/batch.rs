//! Validation and decoding of worker transition batches.
//!
//! A batch is accepted whole or refused whole, with a reason the worker logs.

use crate::learn::link::{DecodedBatch, EnvInfo, EpisodeData};
use stirl_proto::v1::{Trajectory, TransitionBatch};

/// Most transitions in one batch; with Ant's 105-wide observations that is far
/// beyond the message limit anyway.
pub const MAX_ROWS: u32 = 65_536;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BatchError {
    #[error("batch has no transitions")]
    Empty,
    #[error("batch has {0} transitions, above the limit of {MAX_ROWS}")]
    TooLarge(u32),
    #[error("batch observation width {got} does not match the env's obs_dim {want}")]
    ObsWidth { got: u32, want: u32 },
    #[error("batch action width {got} does not match the env's act_dim {want}")]
    ActWidth { got: u32, want: u32 },
    #[error("batch field `{field}` has {got} bytes, expected {want} for {n} transitions")]
    Length { field: &'static str, got: usize, want: u64, n: u64 },
    #[error("batch field `{field}` holds a non-finite value (NaN or inf) in transition {row}")]
    NonFinite { field: &'static str, row: usize },
    #[error("batch action {value} in transition {row} is outside the policy range [-1, 1]")]
    ActionRange { value: f32, row: usize },
    #[error("batch episode_lengths has {lengths} entries but episode_returns has {returns}")]
    Episodes { returns: usize, lengths: usize },
    #[error("batch ends {episodes} episodes in only {n} transitions")]
    TooManyEpisodes { episodes: usize, n: u32 },
    #[error("trajectory has {got} steps, expected the horizon {want}")]
    Horizon { got: u32, want: u32 },
    #[error("trajectory length {length} is longer than its {steps} steps")]
    EpisodeLength { length: u32, steps: u32 },
}

fn floats(field: &'static str, bytes: &[u8], n: u64, width: u32) -> Result<Vec<f32>, BatchError> {
    // Saturating: a trajectory header may claim (2^32 - 1) + 1 rows of 2^32 - 1 values.
    let want = n.saturating_mul(width as u64).saturating_mul(4);
    if bytes.len() as u64 != want {
        return Err(BatchError::Length { field, got: bytes.len(), want, n });
    }
    let values: Vec<f32> = bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(BatchError::NonFinite { field, row: i / width.max(1) as usize });
    }
    Ok(values)
}

/// Checks a batch against the env and decodes it into the learner's layout.
pub fn decode(b: &TransitionBatch, env: &EnvInfo) -> Result<DecodedBatch, BatchError> {
    let n = b.n;
    if n == 0 {
        return Err(BatchError::Empty);
    }
    if n > MAX_ROWS {
        return Err(BatchError::TooLarge(n));
    }
    if b.obs_dim != env.obs_dim {
        return Err(BatchError::ObsWidth { got: b.obs_dim, want: env.obs_dim });
    }
    if b.act_dim != env.act_dim {
        return Err(BatchError::ActWidth { got: b.act_dim, want: env.act_dim });
    }
    let obs = floats("obs", &b.obs, n as u64, env.obs_dim)?;
    let next_obs = floats("next_obs", &b.next_obs, n as u64, env.obs_dim)?;
    let actions = floats("actions", &b.actions, n as u64, env.act_dim)?;
    let rewards = floats("rewards", &b.rewards, n as u64, 1)?;
    if let Some(i) = actions.iter().position(|a| a.abs() > 1.0 + 1e-5) {
        return Err(BatchError::ActionRange { value: actions[i], row: i / env.act_dim as usize });
    }
    if b.terminated.len() != n as usize {
        return Err(BatchError::Length { field: "terminated", got: b.terminated.len(), want: n as u64, n: n as u64 });
    }
    if b.episode_returns.len() != b.episode_lengths.len() {
        return Err(BatchError::Episodes { returns: b.episode_returns.len(), lengths: b.episode_lengths.len() });
    }
    if b.episode_returns.len() > n as usize {
        return Err(BatchError::TooManyEpisodes { episodes: b.episode_returns.len(), n });
    }
    if let Some(i) = b.episode_returns.iter().position(|r| !r.is_finite()) {
        return Err(BatchError::NonFinite { field: "episode_returns", row: i });
    }
    Ok(DecodedBatch {
        policy_version: b.policy_version,
        n: n as usize,
        obs,
        actions,
        rewards,
        next_obs,
        terminated: b.terminated.iter().map(|&t| if t != 0 { 1.0 } else { 0.0 }).collect(),
        episode_returns: b.episode_returns.clone(),
        episode_lengths: b.episode_lengths.clone(),
    })
}

/// Checks one fixed-horizon episode against the env and the requested horizon.
pub fn decode_episode(t: &Trajectory, env: &EnvInfo, horizon: u32) -> Result<EpisodeData, BatchError> {
    if t.steps != horizon {
        return Err(BatchError::Horizon { got: t.steps, want: horizon });
    }
    if t.obs_dim != env.obs_dim {
        return Err(BatchError::ObsWidth { got: t.obs_dim, want: env.obs_dim });
    }
    if t.act_dim != env.act_dim {
        return Err(BatchError::ActWidth { got: t.act_dim, want: env.act_dim });
    }
    let steps = t.steps as u64;
    let obs = floats("obs", &t.obs, steps + 1, env.obs_dim)?;
    let actions = floats("actions", &t.actions, steps, env.act_dim)?;
    let rewards = floats("rewards", &t.rewards, steps, 1)?;
    if t.terminated.len() != t.steps as usize {
        return Err(BatchError::Length { field: "terminated", got: t.terminated.len(), want: steps, n: steps });
    }
    if t.length > t.steps {
        return Err(BatchError::EpisodeLength { length: t.length, steps: t.steps });
    }
    if !t.episode_return.is_finite() {
        return Err(BatchError::NonFinite { field: "episode_return", row: 0 });
    }
    Ok(EpisodeData {
        policy_version: t.policy_version,
        obs,
        actions,
        rewards,
        terminated: t.terminated.clone(),
        length: t.length,
        episode_return: t.episode_return,
        success: t.success,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const ENV: EnvInfo = EnvInfo { obs_dim: 2, act_dim: 1, max_episode_steps: 0 };

    fn le(v: &[f32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    fn good() -> TransitionBatch {
        TransitionBatch {
            n: 2,
            obs_dim: 2,
            act_dim: 1,
            obs: le(&[0.0, 1.0, 2.0, 3.0]),
            next_obs: le(&[1.0, 2.0, 3.0, 4.0]),
            actions: le(&[0.5, -1.0]),
            rewards: le(&[1.0, 2.0]),
            terminated: vec![0, 1],
            episode_returns: vec![3.0],
            episode_lengths: vec![2],
            ..Default::default()
        }
    }

    #[test]
    fn decodes_a_good_batch() {
        let d = decode(&good(), &ENV).unwrap();
        assert_eq!((d.n, d.obs[3], d.next_obs[0], d.terminated.clone()), (2, 3.0, 1.0, vec![0.0, 1.0]));
    }

    #[test]
    fn refuses_the_wrong_observation_width() {
        let b = TransitionBatch { obs_dim: 3, ..good() };
        assert_eq!(decode(&b, &ENV).unwrap_err().to_string(), "batch observation width 3 does not match the env's obs_dim 2");
    }

    #[test]
    fn refuses_nan_and_names_the_field_and_row() {
        let b = TransitionBatch { rewards: le(&[1.0, f32::NAN]), ..good() };
        assert_eq!(decode(&b, &ENV).unwrap_err().to_string(), "batch field `rewards` holds a non-finite value (NaN or inf) in transition 1");
        let b = TransitionBatch { next_obs: le(&[1.0, f32::INFINITY, 0.0, 0.0]), ..good() };
        assert!(matches!(decode(&b, &ENV), Err(BatchError::NonFinite { field: "next_obs", row: 0 })));
    }

    #[test]
    fn refuses_short_arrays_and_wild_actions() {
        let b = TransitionBatch { obs: le(&[0.0; 3]), ..good() };
        assert!(matches!(decode(&b, &ENV), Err(BatchError::Length { field: "obs", got: 12, want: 16, n: 2 })));
        let b = TransitionBatch { actions: le(&[0.5, 3.0]), ..good() };
        assert!(matches!(decode(&b, &ENV), Err(BatchError::ActionRange { row: 1, .. })));
    }

    #[test]
    fn refuses_a_trajectory_longer_than_its_steps() {
        // Found by tests/fuzz_inputs.rs: `length` (steps before absorption) past the
        // horizon was accepted and went into the dataset's `lengths`.
        let t = Trajectory {
            obs_dim: 2,
            act_dim: 1,
            steps: 2,
            obs: le(&[0.0; 6]),
            actions: le(&[0.0; 2]),
            rewards: le(&[0.0; 2]),
            terminated: vec![0, 0],
            length: 2,
            ..Default::default()
        };
        assert_eq!(decode_episode(&t, &ENV, 2).unwrap().length, 2);
        let t = Trajectory { length: 3, ..t };
        assert_eq!(decode_episode(&t, &ENV, 2).unwrap_err(), BatchError::EpisodeLength { length: 3, steps: 2 });
    }

    #[test]
    fn a_trajectory_claiming_u32_max_steps_and_width_is_refused() {
        // Found by tests/fuzz_inputs.rs: `steps + 1` and `rows × width × 4` overflowed
        // (a panic in debug builds; in release a wrapped length could match the bytes).
        let wide = EnvInfo { obs_dim: u32::MAX, act_dim: u32::MAX, max_episode_steps: 0 };
        let t = Trajectory { obs_dim: u32::MAX, act_dim: u32::MAX, steps: u32::MAX, ..Default::default() };
        assert!(matches!(decode_episode(&t, &wide, u32::MAX), Err(BatchError::Length { field: "obs", want: u64::MAX, n: 4_294_967_296, .. })));
    }
}
