//! Prediction horizons: the behaviours due at any of the next `h` frames.
//!
//! At sensor rate, "the next frame" is a thirtieth of a second away; a
//! robot needs the behaviours due within the next second or two. For a
//! model with states `i`, transitions `A` and per-state behaviour
//! probabilities `P(u | i)` (behaviours independent given the states, as
//! the paper's estimator assumes), the probability that `u` is due at none
//! of the next `h` frames, from state `i`, is `w_h(i)` with
//!
//! ```text
//! w_0(i) = 1,    w_n(i) = sum_j A_ij (1 - P(u | j)) w_n-1(j),
//! ```
//!
//! computed once per model and horizon ([`Horizon::new`]); then
//! `P(u due within h frames | y_0..t) = 1 - sum_i P(H_t = i | y_0..t) w_h(i)`,
//! one dot product per frame and behaviour. Frames past the end of a
//! trajectory are due nothing. With `h = 1` this is the prediction of
//! delay 1.
//!
//! Errors at sensor rate are counted per leaf step ([`per_step_weights`]):
//! each frame's errors weighted by one over the frames of the step it
//! belongs to, so that a trajectory's total is the mean error per frame of
//! each step, summed over steps: the paper's count when every leaf lasts
//! one frame, and comparable across frame rates.

/// Per behaviour, the probability that it is due at none of the next
/// `frames` frames, from each state (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Horizon {
    frames: usize,
    /// `none[u][i]`.
    none: Vec<Vec<f64>>,
}

impl Horizon {
    /// The table of a model of `n_states` states and `n_behaviours`
    /// behaviours: `due(i, u) = P(u | state i)` (0 for a state that is due
    /// nothing, such as the end of a trajectory), `expect_next(v)` the
    /// expectation one frame ahead of a value on the states (`A v`, such as
    /// `hmm_core::BernoulliHmm::expect_next`).
    #[must_use]
    pub fn new(
        frames: usize,
        n_states: usize,
        n_behaviours: usize,
        due: impl Fn(usize, usize) -> f64,
        expect_next: impl Fn(&[f64]) -> Vec<f64>,
    ) -> Self {
        let none = (0..n_behaviours)
            .map(|u| {
                let not_due: Vec<f64> = (0..n_states).map(|i| 1.0 - due(i, u).clamp(0.0, 1.0)).collect();
                let mut w = vec![1.0; n_states];
                for _ in 0..frames {
                    let v: Vec<f64> = w.iter().zip(&not_due).map(|(&x, &q)| q * x).collect();
                    w = expect_next(&v);
                }
                w
            })
            .collect();
        Self { frames, none }
    }

    /// The horizon, in frames.
    #[must_use]
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// `P(u due at one of the next frames | belief)` for every behaviour,
    /// `belief` the filtered distribution over the states now (summing to 1).
    #[must_use]
    pub fn probabilities(&self, belief: &[f64]) -> Vec<f64> {
        self.none
            .iter()
            .map(|w| (1.0 - belief.iter().zip(w).map(|(b, x)| b * x).sum::<f64>()).clamp(0.0, 1.0))
            .collect()
    }
}

/// The truth a horizon of `h` frames is scored against: row `t` (for every
/// frame but the last) says which behaviours are due at any of frames
/// `t + 1 ..= t + h` that exist.
#[must_use]
pub fn due_within(labels: &[Vec<bool>], h: usize) -> Vec<Vec<bool>> {
    let t_len = labels.len();
    (0..t_len.saturating_sub(1))
        .map(|t| {
            let mut row = vec![false; labels[t].len()];
            for next in &labels[t + 1..(t + 1 + h).min(t_len)] {
                for (r, &x) in row.iter_mut().zip(next) {
                    *r |= x;
                }
            }
            row
        })
        .collect()
}

/// Each frame's weight in an error count per leaf step: one over the
/// number of frames of its step (`steps[t]`: the step of frame `t`, any
/// key; a run of equal keys is one step: with `obsgen`'s
/// `Trajectory::frame_step`, the start row, and each pause or foreign
/// action, count as a step of their own), so that the weights of a step
/// sum to 1.
#[must_use]
pub fn per_step_weights<T: PartialEq>(steps: &[T]) -> Vec<f64> {
    let mut out = vec![0.0; steps.len()];
    let mut a = 0;
    while a < steps.len() {
        let b = a + steps[a..].iter().take_while(|s| **s == steps[a]).count();
        out[a..b].fill(1.0 / (b - a) as f64);
        a = b;
    }
    out
}

/// [`crate::count_errors`] with each row's errors weighted by `weights`
/// (rows beyond the shortest input ignored).
#[must_use]
pub fn count_errors_weighted(predicted: &[Vec<bool>], truth: &[Vec<bool>], weights: &[f64]) -> f64 {
    predicted
        .iter()
        .zip(truth)
        .zip(weights)
        .map(|((p, t), w)| w * p.iter().zip(t).filter(|(a, b)| a != b).count() as f64)
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A three-state chain by hand: 0 -> 0 (1/2) or 1 (1/2), 1 -> 2, 2 -> 2;
    /// behaviour 0 is due in state 1 with probability 1, in state 2 with 1/4.
    #[test]
    fn by_hand() {
        let a = [[0.5, 0.5, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]];
        let p = |i: usize, _u: usize| [0.0, 1.0, 0.25][i];
        let next = |v: &[f64]| (0..3).map(|i| (0..3).map(|j| a[i][j] * v[j]).sum()).collect::<Vec<f64>>();
        let h2 = Horizon::new(2, 3, 1, p, next);
        // From 0: (0, 0) with 1/4 (none), (0, 1) 1/4 (due), (1, 2) 1/2 (due):
        // none = 1/4. From 1: (2, 2): none = (3/4)^2. From 2: the same.
        let want = [0.25, 0.5625, 0.5625];
        for (x, y) in h2.none[0].iter().zip(want) {
            assert!((x - y).abs() < 1e-15, "{x} vs {y}");
        }
        assert!((h2.probabilities(&[0.5, 0.5, 0.0])[0] - (1.0 - (0.125 + 0.28125))).abs() < 1e-15);
        let h0 = Horizon::new(0, 3, 1, p, next);
        assert_eq!(h0.probabilities(&[0.2, 0.3, 0.5]), vec![0.0]);
    }

    #[test]
    fn truth_and_weights_by_hand() {
        let l = |x: &[u8]| x.iter().map(|&b| b == 1).collect::<Vec<bool>>();
        let labels = vec![l(&[0, 0]), l(&[1, 0]), l(&[0, 0]), l(&[0, 1]), l(&[0, 0])];
        assert_eq!(due_within(&labels, 1), labels[1..].to_vec());
        assert_eq!(due_within(&labels, 2), vec![l(&[1, 0]), l(&[0, 1]), l(&[0, 1]), l(&[0, 0])]);
        assert_eq!(due_within(&labels, 9), vec![l(&[1, 1]), l(&[0, 1]), l(&[0, 1]), l(&[0, 0])]);
        assert!(due_within(&labels[..1], 3).is_empty());
        assert_eq!(per_step_weights(&[0, 1, 1, 1, 2, 2, 5]), vec![1.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0, 0.5, 0.5, 1.0]);
        let pred = vec![l(&[1, 1]), l(&[0, 0])];
        let truth = vec![l(&[0, 1]), l(&[1, 1])];
        assert_eq!(count_errors_weighted(&pred, &truth, &[0.5, 0.25]), 0.5 + 0.5);
    }
}
