//! Throughput over a trailing wall-clock window. Progress is published every
//! half second, but env steps arrive in batches of hundreds and the learner waits
//! for them, so a rate over one publish interval jumps between 0 and a burst.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

pub struct RateMeter {
    span: Duration,
    /// `(when, env steps, updates)`, oldest first; the first one is at least `span` old once there is history.
    samples: VecDeque<(Instant, u64, u64)>,
}

impl RateMeter {
    pub fn new(span: Duration) -> Self {
        Self { span, samples: VecDeque::new() }
    }

    /// Records the counters at `now`; returns `(env steps/s, updates/s)` since the
    /// newest sample that is at least `span` old (or the oldest one, early on).
    pub fn observe(&mut self, now: Instant, steps: u64, updates: u64) -> (f64, f64) {
        while self.samples.len() > 1 && now.duration_since(self.samples[1].0) >= self.span {
            self.samples.pop_front();
        }
        let rates = match self.samples.front() {
            Some(&(then, s0, u0)) if now > then => {
                let dt = now.duration_since(then).as_secs_f64();
                (steps.saturating_sub(s0) as f64 / dt, updates.saturating_sub(u0) as f64 / dt)
            }
            _ => (0.0, 0.0),
        };
        self.samples.push_back((now, steps, updates));
        rates
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bursts_are_averaged_over_the_span() {
        let t0 = Instant::now();
        let mut meter = RateMeter::new(Duration::from_secs(4));
        assert_eq!(meter.observe(t0, 0, 0), (0.0, 0.0));
        // A 200-step batch every 2 s, observed every 0.5 s: one publish interval
        // alone would read 400 steps/s or 0; the 4 s window reads the true 100.
        let mut last = (0.0, 0.0);
        for tick in 1..=40u64 {
            let steps = (tick / 4) * 200;
            last = meter.observe(t0 + Duration::from_millis(500 * tick), steps, tick * 50);
        }
        // At t = 20 s the window starts at t = 16 s: 2000 - 1600 steps over 4 s.
        assert_eq!(last, (100.0, 100.0));
    }

    #[test]
    fn early_rates_use_the_history_there_is() {
        let t0 = Instant::now();
        let mut meter = RateMeter::new(Duration::from_secs(5));
        meter.observe(t0, 0, 0);
        assert_eq!(meter.observe(t0 + Duration::from_secs(2), 300, 20), (150.0, 10.0));
    }
}
