//! Supervision for supportive behaviours, after Grigore et al. (AAMAS 2018).
//!
//! An HMM learned from unlabeled observations (`hmm-core`) has states with no
//! meaning; a few labeled demonstrations give them one:
//!
//! ```text
//! P(U = u | H = k) = sum_i sum_t gamma_t^i(k) 1[u_t^i = u] / sum_i sum_t gamma_t^i(k)
//! ```
//!
//! with `gamma_t^i(k) = P(H_t = k | y^i)` the smoothed marginals of demo `i`
//! ([`BehaviourModel::estimate`]). Behaviours are independent given the
//! state. A state that no labeled step visits (zero denominator) takes the
//! [`Fallback`], by default the behaviour's overall frequency in the demos.
//!
//! Prediction with delay `d` ([`BehaviourModel::predict`]): filter to step
//! `t`, push the belief `d` steps through the transitions, and
//! `P(u at t + d | y_0..t) = sum_k P(u | k) P(H_t+d = k | y_0..t)`.
//! [`Decision`] turns probabilities into offers; [`count_errors`] counts
//! false positives plus false negatives.
//!
//! [`BayesFloor`] is the predictor that knows the task tree and the true
//! signatures: an exact filter over the task's execution states. No learned
//! model can beat it on average.

mod floor;
mod horizon;
mod model;
mod state_model;

pub use floor::BayesFloor;
pub use horizon::{Horizon, count_errors_weighted, due_within, per_step_weights};
pub use model::{BehaviourModel, Fallback, OnlinePredictor};
pub use state_model::{OnlineBelief, StateModel};

use hmm_core::HmmError;

/// Everything that can go wrong in `labels`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LabelError {
    /// An error of the HMM (feature mismatch, impossible sequence, ...).
    #[error(transparent)]
    Hmm(#[from] HmmError),
    /// No labeled demonstrations were given.
    #[error("no labeled demonstrations were given")]
    NoDemos,
    /// No behaviours were named.
    #[error("no behaviours were named")]
    NoBehaviours,
    /// A demonstration's labels do not match its frames.
    #[error("demo {demo}: {frames} frames but {labels} label rows")]
    LabelRows {
        /// Index of the demo.
        demo: usize,
        /// Frames.
        frames: usize,
        /// Label rows.
        labels: usize,
    },
    /// A label row has the wrong number of behaviours.
    #[error("demo {demo}, frame {frame}: {found} labels, expected one per behaviour ({expected})")]
    LabelWidth {
        /// Index of the demo.
        demo: usize,
        /// Frame.
        frame: usize,
        /// Behaviours.
        expected: usize,
        /// Found.
        found: usize,
    },
    /// A behaviour model has another number of states than the HMM.
    #[error("the behaviour model has {found} states, the HMM {expected}")]
    StateMismatch {
        /// HMM states.
        expected: usize,
        /// Behaviour-model states.
        found: usize,
    },
    /// A probability or threshold is out of range.
    #[error("{what} = {value} is not in [0, 1]")]
    NotAProbability {
        /// What.
        what: &'static str,
        /// Value.
        value: f64,
    },
    /// The Bayes floor needs a signature for every leaf, of equal lengths.
    #[error("Bayes floor: {0}")]
    Floor(String),
    /// A task error.
    #[error(transparent)]
    Task(#[from] htm::HtmError),
    /// A saved behaviour model could not be read.
    #[error("behaviour file: {message}")]
    Format {
        /// What is wrong.
        message: String,
    },
}

/// How probabilities become offers.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum Decision {
    /// Offer every behaviour whose probability is above the threshold
    /// (the paper: 0.5).
    Threshold(f64),
    /// Offer only the most probable behaviour (ties to the first), and only
    /// if its probability is above the threshold.
    Argmax(f64),
}

impl Default for Decision {
    fn default() -> Self {
        Decision::Threshold(0.5)
    }
}

impl Decision {
    /// Which behaviours to offer.
    #[must_use]
    pub fn decide(&self, probs: &[f64]) -> Vec<bool> {
        match *self {
            Decision::Threshold(th) => probs.iter().map(|&p| p > th).collect(),
            Decision::Argmax(th) => {
                let mut out = vec![false; probs.len()];
                let best = probs.iter().enumerate().fold(None, |b: Option<(usize, f64)>, (i, &p)| match b {
                    Some((_, bp)) if bp >= p => b,
                    _ => Some((i, p)),
                });
                if let Some((i, p)) = best {
                    out[i] = p > th;
                }
                out
            }
        }
    }
}

/// False positives plus false negatives, summed over steps and behaviours.
/// Rows beyond the shorter of the two inputs are ignored.
#[must_use]
pub fn count_errors(predicted: &[Vec<bool>], truth: &[Vec<bool>]) -> usize {
    predicted.iter().zip(truth).map(|(p, t)| p.iter().zip(t).filter(|(a, b)| a != b).count()).sum()
}
