//! The paper's published curves (read off its figures, +-0.1;
//! shared/reference/protocol.md) and the distance of an experiment's to them.

use super::summary::Summary;

/// K values of both figures.
pub(crate) const STATES: [usize; 8] = [1, 2, 4, 8, 16, 32, 64, 128];

/// Figure 1: mean errors, rows K, columns 3, 5, 10, 20 demos.
pub(crate) const FIGURE1_DEMOS: [usize; 4] = [3, 5, 10, 20];
pub(crate) const FIGURE1: [[f64; 4]; 8] = [
    [8.0, 8.0, 8.0, 8.0],
    [8.0, 8.0, 8.0, 8.0],
    [4.0, 4.0, 4.0, 4.0],
    [4.0, 4.0, 4.0, 4.0],
    [2.2, 2.5, 2.2, 3.0],
    [3.0, 2.8, 2.7, 2.7],
    [3.0, 2.1, 3.0, 2.7],
    [4.4, 3.6, 2.8, 3.3],
];

/// Figure 2: transfer and baseline, by K (its demo count is not given).
pub(crate) const FIGURE2_TRANSFER: [f64; 8] = [8.0, 8.0, 8.6, 4.0, 4.0, 4.0, 4.2, 4.9];
pub(crate) const FIGURE2_BASELINE: [f64; 8] = [8.0, 8.0, 3.9, 3.4, 3.4, 2.4, 2.2, 3.3];

/// The root-mean-square difference between an experiment's `hmm` means and
/// the paper's over the cells both have, and how many cells there were.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub(crate) struct Distance {
    pub rms: f64,
    pub cells: usize,
}

fn hmm_mean(s: &[Summary], task: &str, k: usize, d: usize) -> Option<f64> {
    s.iter()
        .find(|x| x.test_task == task && x.predictor == "hmm" && x.states == Some(k) && x.demos == Some(d))
        .map(|x| x.mean)
}

fn rms(pairs: impl Iterator<Item = (f64, f64)>) -> Option<Distance> {
    let (mut sum, mut cells) = (0.0, 0usize);
    for (a, b) in pairs {
        sum += (a - b).powi(2);
        cells += 1;
    }
    (cells > 0).then(|| Distance { rms: (sum / cells as f64).sqrt(), cells })
}

/// Distance to Figure 1 of the test task `task` (every K and demo count of both).
pub(crate) fn figure1(s: &[Summary], task: &str) -> Option<Distance> {
    rms(STATES.iter().enumerate().flat_map(|(i, &k)| {
        FIGURE1_DEMOS.iter().enumerate().filter_map(move |(j, &d)| hmm_mean(s, task, k, d).map(|m| (m, FIGURE1[i][j])))
    }))
}

/// Distance to Figure 2, both curves (`transfer` against the transfer
/// curve, `baseline` against the baseline) at `demos` demos.
pub(crate) fn figure2(s: &[Summary], transfer: &str, baseline: &str, demos: usize) -> Option<Distance> {
    rms(STATES.iter().enumerate().flat_map(|(i, &k)| {
        [
            hmm_mean(s, transfer, k, demos).map(|m| (m, FIGURE2_TRANSFER[i])),
            hmm_mean(s, baseline, k, demos).map(|m| (m, FIGURE2_BASELINE[i])),
        ]
        .into_iter()
        .flatten()
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(task: &str, k: usize, d: usize, mean: f64) -> Summary {
        Summary {
            test_task: task.into(),
            predictor: "hmm".into(),
            states: Some(k),
            demos: Some(d),
            train_deviation: Some(0.0),
            test_deviation: 0.0,
            runs: 1,
            values: vec![mean],
            mean,
            sd: 0.0,
            min: mean,
            max: mean,
        }
    }

    /// By hand: the paper's own values are at distance 0; one cell off by 3
    /// of two gives sqrt(9 / 2).
    #[test]
    fn distances_by_hand() {
        let s = vec![row("a", 1, 3, 8.0), row("a", 4, 10, 7.0)];
        let d = figure1(&s, "a").unwrap();
        assert_eq!(d.cells, 2);
        assert!((d.rms - (4.5f64).sqrt()).abs() < 1e-12);
        let s = vec![row("t", 4, 10, 8.6), row("b", 4, 10, 3.9), row("b", 8, 10, 4.4)];
        let d = figure2(&s, "t", "b", 10).unwrap();
        assert_eq!(d.cells, 3);
        assert!((d.rms - (1.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!(figure1(&s, "nothing").is_none());
    }
}
