//! The summary of an experiment: each (test task, predictor, states, demos,
//! training and test deviation rates) group's values over the runs, with
//! their mean, spread and range. The tables, plots and the distance to the
//! paper all read it.

use std::collections::BTreeMap;

use super::run::CellResult;

/// One line of `summary.csv`.
#[derive(Debug, Clone)]
pub(crate) struct Summary {
    pub test_task: String,
    pub predictor: String,
    pub states: Option<usize>,
    pub demos: Option<usize>,
    /// The training trajectories' deviation rate (`None`: the baselines).
    pub train_deviation: Option<f64>,
    /// The test trajectories' deviation rate.
    pub test_deviation: f64,
    pub runs: usize,
    /// The value of every run, in run order.
    pub values: Vec<f64>,
    pub mean: f64,
    pub sd: f64,
    pub min: f64,
    pub max: f64,
}

impl Summary {
    /// Whether the row belongs to the condition of training rate `train`
    /// and test rate `test` (the baselines to every training rate).
    pub(crate) fn at(&self, train: f64, test: f64) -> bool {
        self.train_deviation.is_none_or(|t| t == train) && self.test_deviation == test
    }
}

/// Predictors that belong to a (run, K) cell: the HMM and its adapted
/// form, and the HMM on binarised features.
pub(crate) fn is_hmm(predictor: &str) -> bool {
    matches!(predictor, "hmm" | "hmm_adapted" | "hmm_binarised" | "hmm_binarised_adapted")
}

/// Groups per-run scores into summaries, in a fixed order (rates ordered as
/// numbers: they are never negative, so their bits order alike).
pub(crate) fn summarise(cells: &[CellResult]) -> Vec<Summary> {
    type Key = (String, String, Option<usize>, Option<usize>, Option<u64>, u64);
    let mut groups: BTreeMap<Key, Vec<(usize, f64)>> = BTreeMap::new();
    for c in cells {
        for s in &c.scores {
            let states = if is_hmm(&s.predictor) { c.states } else { None };
            let key = (
                s.test_task.clone(),
                s.predictor.clone(),
                states,
                s.demos,
                c.train_deviation.map(f64::to_bits),
                s.test_deviation.to_bits(),
            );
            groups.entry(key).or_default().push((c.run, s.errors));
        }
    }
    groups
        .into_iter()
        .map(|((test_task, predictor, states, demos, train, test), mut v)| {
            v.sort_by_key(|&(r, _)| r);
            let xs: Vec<f64> = v.into_iter().map(|(_, e)| e).collect();
            let n = xs.len();
            let mean = xs.iter().sum::<f64>() / n as f64;
            let sd =
                if n > 1 { (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt() } else { 0.0 };
            let min = xs.iter().copied().fold(f64::INFINITY, f64::min);
            let max = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            Summary {
                test_task,
                predictor,
                states,
                demos,
                train_deviation: train.map(f64::from_bits),
                test_deviation: f64::from_bits(test),
                runs: n,
                values: xs,
                mean,
                sd,
                min,
                max,
            }
        })
        .collect()
}
