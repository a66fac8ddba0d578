//! Holds the update-to-data ratio within a tolerance, whatever the number of
//! workers (the idea of Reverb's `SampleToInsertRatio`, docs/algorithms.md §2).
//!
//! Counted in env steps after `learning_starts`: the learner may run while
//! `updates < ratio · steps`, and the server grants a worker another batch only
//! while `ratio · (steps + in flight + batch) - updates <= tolerance`. Slow
//! learners therefore hold workers back, and slow workers hold the learner back.

#[derive(Debug, Clone, Copy)]
pub struct RateLimiter {
    pub ratio: f64,
    pub learning_starts: u64,
    /// Env steps the data may run ahead of the learner.
    pub tolerance: u64,
    pub total_env_steps: u64,
}

impl RateLimiter {
    /// Gradient steps the data collected so far pays for.
    pub fn updates_due(&self, received: u64) -> u64 {
        (self.ratio * received.saturating_sub(self.learning_starts) as f64).floor() as u64
    }

    /// Whether a worker may collect `batch` more env steps now.
    pub fn may_grant(&self, received: u64, in_flight: u64, updates: u64, batch: u64) -> bool {
        let collected = received + in_flight;
        if collected >= self.total_env_steps {
            return false;
        }
        let after = (collected + batch).min(self.total_env_steps);
        after <= self.learning_starts || self.updates_due(after) <= updates + self.tolerance_updates()
    }

    fn tolerance_updates(&self) -> u64 {
        (self.ratio * self.tolerance as f64).ceil() as u64
    }

    /// The last gradient step of the job.
    pub fn final_updates(&self) -> u64 {
        self.updates_due(self.total_env_steps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RL: RateLimiter = RateLimiter { ratio: 1.0, learning_starts: 1000, tolerance: 500, total_env_steps: 10_000 };

    #[test]
    fn random_phase_is_never_throttled() {
        assert!(RL.may_grant(0, 800, 0, 200));
    }

    #[test]
    fn data_may_run_ahead_only_by_the_tolerance() {
        // 1000 steps past learning_starts, 600 updates done: 400 behind.
        assert!(RL.may_grant(2000, 0, 600, 100)); // would be 500 ahead: allowed
        assert!(!RL.may_grant(2000, 0, 600, 101)); // 501 ahead: refused
        assert!(!RL.may_grant(2000, 100, 600, 1)); // in-flight steps count
        assert_eq!(RL.updates_due(2000), 1000);
    }

    #[test]
    fn stops_at_the_total_and_scales_with_the_ratio() {
        assert!(!RL.may_grant(9_900, 100, 10_000, 1));
        let half = RateLimiter { ratio: 0.5, ..RL };
        assert_eq!(half.updates_due(3000), 1000);
        assert_eq!(half.final_updates(), 4500);
    }
}
