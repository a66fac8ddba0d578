//! Summaries over seeds: the mean with a percentile-bootstrap 95 % confidence
//! interval (docs/algorithms.md, "The transfer study").

use rand::{Rng, SeedableRng};

/// Bootstrap resamples per interval.
pub const RESAMPLES: usize = 10_000;

/// The mean of some per-seed values and its 95 % bootstrap interval.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MeanCi {
    pub n: usize,
    pub mean: f64,
    pub lo: f64,
    pub hi: f64,
}

/// The mean of `values` with the 2.5th and 97.5th percentiles of the means of
/// [`RESAMPLES`] resamples drawn with replacement (a fixed RNG seed, so the same
/// values always give the same interval). `None` without values. One value's
/// interval is the value itself: a single seed says nothing about the spread.
pub fn mean_ci(values: &[f64]) -> Option<MeanCi> {
    let n = values.len();
    if n == 0 {
        return None;
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    let mut rng = rand::rngs::StdRng::seed_from_u64(0);
    let mut means: Vec<f64> = (0..RESAMPLES).map(|_| (0..n).map(|_| values[rng.random_range(0..n)]).sum::<f64>() / n as f64).collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((q * (RESAMPLES - 1) as f64).round() as usize).min(RESAMPLES - 1)];
    Some(MeanCi { n, mean, lo: at(0.025), hi: at(0.975) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_value_is_its_own_interval_and_none_is_none() {
        assert_eq!(mean_ci(&[0.7]), Some(MeanCi { n: 1, mean: 0.7, lo: 0.7, hi: 0.7 }));
        assert_eq!(mean_ci(&[]), None);
    }

    #[test]
    fn equal_values_have_no_spread() {
        assert_eq!(mean_ci(&[1.0; 5]), Some(MeanCi { n: 5, mean: 1.0, lo: 1.0, hi: 1.0 }));
    }

    #[test]
    fn the_interval_brackets_the_mean_within_the_values_range() {
        // Successes of 5 seeds: 1, 1, 1, 1, 0. The mean is 0.8; a resample's mean is k/5,
        // and with P(a resample holds the 0) = 1 - 0.8^5 = 0.67 the 2.5th percentile is
        // 0.4 (P(mean <= 0.4) = P(at least 3 zeros) = 0.058 > 0.025 > P(at least 4) = 0.007),
        // and the 97.5th is 1.0 (P(no zero) = 0.33).
        let ci = mean_ci(&[1.0, 1.0, 1.0, 1.0, 0.0]).unwrap();
        assert_eq!((ci.n, ci.mean, ci.hi), (5, 0.8, 1.0));
        assert!((ci.lo - 0.4).abs() < 1e-12, "{ci:?}");
        // Deterministic: the same values give the same interval.
        assert_eq!(mean_ci(&[1.0, 1.0, 1.0, 1.0, 0.0]), Some(ci));
    }
}
