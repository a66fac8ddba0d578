//! Evaluation bookkeeping of one learner: which evaluations are out on the
//! workers, the order their results are logged in, and which checkpoint is best.

use super::link::EvalOutcome;
use crate::store::checkpoint;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Instant;

/// An evaluation out on the workers.
pub struct EvalOut {
    /// The env step its policy was taken at.
    pub step: u64,
    /// Its actor weights: the workers evaluate exactly these, and the checkpoint keeps them.
    pub weights: Arc<Vec<u8>>,
    pub requested: Instant,
}

/// The figures of one evaluation's episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalSummary {
    pub mean: f64,
    /// Population standard deviation of the returns.
    pub std: f64,
    pub mean_length: f64,
    /// Goal-reaching envs only: the share of episodes that ended in the goal.
    pub success_rate: Option<f64>,
    /// Goal-reaching envs only: the share that were in the goal at any step.
    pub reached_rate: Option<f64>,
}

impl EvalSummary {
    pub fn of(e: &EvalOutcome) -> Self {
        let n = e.returns.len().max(1) as f64;
        let mean = e.returns.iter().sum::<f64>() / n;
        let share = |flags: &[bool]| (!flags.is_empty()).then(|| flags.iter().filter(|&&s| s).count() as f64 / flags.len() as f64);
        Self {
            mean,
            std: (e.returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt(),
            mean_length: e.lengths.iter().map(|&l| l as f64).sum::<f64>() / n,
            success_rate: share(&e.successes),
            reached_rate: share(&e.reached),
        }
    }
}

/// The evaluations of one job, by policy version.
#[derive(Default)]
pub struct Evaluations {
    out: BTreeMap<u64, EvalOut>,
    /// Results that came back before an evaluation asked for earlier. They wait,
    /// so that evaluation rows are logged in step order.
    back: BTreeMap<u64, EvalOutcome>,
    /// The policy version of the final evaluation, once asked for.
    pub final_version: Option<u64>,
    /// The best evaluated checkpoint: ((success rate, return), folder), ranked by
    /// `checkpoint::outranks`.
    pub best: Option<((f64, f64), String)>,
    pub last_return: Option<f64>,
    pub last_success_rate: Option<f64>,
}

impl Evaluations {
    pub fn asked(&mut self, version: u64, step: u64, weights: Arc<Vec<u8>>) {
        self.out.insert(version, EvalOut { step, weights, requested: Instant::now() });
    }

    /// Takes one result. Returns the evaluations complete now, in the order they
    /// were asked for (none while an earlier one is still out), or `None` for a
    /// result nobody asked for.
    pub fn back(&mut self, e: EvalOutcome) -> Option<Vec<(EvalOutcome, EvalOut)>> {
        if !self.out.contains_key(&e.policy_version) {
            return None;
        }
        self.back.insert(e.policy_version, e);
        let mut done = Vec::new();
        while let Some(entry) = self.out.first_entry() {
            let Some(e) = self.back.remove(entry.key()) else { break };
            done.push((e, entry.remove()));
        }
        Some(done)
    }

    pub fn is_final(&self, version: u64) -> bool {
        self.final_version.is_some_and(|v| version >= v)
    }

    /// Records a logged evaluation's figures and whether its checkpoint `folder` is the best so far.
    pub fn record(&mut self, summary: &EvalSummary, folder: &str) {
        if summary.success_rate.is_some() {
            self.last_success_rate = summary.success_rate;
        }
        self.last_return = Some(summary.mean);
        let key = (self.last_success_rate.unwrap_or(0.0), summary.mean);
        if self.best.as_ref().is_none_or(|(best, _)| checkpoint::outranks(key, *best)) {
            self.best = Some((key, folder.to_string()));
        }
    }

    pub fn best_folder(&self) -> Option<&str> {
        self.best.as_ref().map(|(_, f)| f.as_str())
    }

    pub fn best_return(&self) -> Option<f64> {
        self.best.as_ref().map(|((_, r), _)| *r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(version: u64, returns: &[f64], successes: &[bool]) -> EvalOutcome {
        EvalOutcome { policy_version: version, returns: returns.to_vec(), lengths: vec![10, 30], successes: successes.to_vec(), reached: vec![] }
    }

    #[test]
    fn a_summary_matches_hand_values() {
        // Returns 1 and 3: mean 2, population std 1; lengths 10 and 30.
        let s = EvalSummary::of(&outcome(1, &[1.0, 3.0], &[true, false]));
        assert_eq!(s, EvalSummary { mean: 2.0, std: 1.0, mean_length: 20.0, success_rate: Some(0.5), reached_rate: None });
    }

    #[test]
    fn results_are_released_in_the_order_asked_for() {
        let mut evals = Evaluations::default();
        for (version, step) in [(3, 300), (5, 500), (8, 800)] {
            evals.asked(version, step, Arc::new(vec![]));
        }
        assert!(evals.back(outcome(4, &[0.0], &[])).is_none(), "version 4 was never asked for");
        assert!(evals.back(outcome(8, &[8.0], &[])).unwrap().is_empty());
        assert!(evals.back(outcome(5, &[5.0], &[])).unwrap().is_empty());
        let steps: Vec<u64> = evals.back(outcome(3, &[3.0], &[])).unwrap().iter().map(|(_, out)| out.step).collect();
        assert_eq!(steps, [300, 500, 800]);
    }

    #[test]
    fn the_best_checkpoint_ranks_success_first_then_return() {
        let mut evals = Evaluations::default();
        let summary = |mean, success| EvalSummary { mean, std: 0.0, mean_length: 1.0, success_rate: Some(success), reached_rate: None };
        evals.record(&summary(-50.0, 0.0), "a");
        evals.record(&summary(-60.0, 0.9), "b");
        evals.record(&summary(-10.0, 0.2), "c");
        assert_eq!((evals.best_folder(), evals.best_return()), (Some("b"), Some(-60.0)));
        assert_eq!((evals.last_return, evals.last_success_rate), (Some(-10.0), Some(0.2)));
    }
}
