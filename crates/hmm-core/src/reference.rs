//! The exact log-space reference implementation.
//!
//! Every quantity here is computed with log-sum-exp on log-probabilities, one
//! sequence at a time, in `O(T K^2)` exponentials. It never underflows, and it
//! is slow. The fast engine falls back to it for any sequence on which scaled
//! arithmetic could lose precision, and the tests use it as an oracle. Callers
//! may use it directly when they want exactness guarantees at any cost.
//!
//! These functions assume the sequence's feature count matches the model
//! (the public [`BernoulliHmm`] methods check it first).

use faer::{Mat, MatRef};

use crate::{BernoulliHmm, Sequence};

/// `ln sum exp v`, exact for any mix of finite values and `-inf`.
#[must_use]
pub fn log_sum_exp(v: &[f64]) -> f64 {
    let m = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if m == f64::NEG_INFINITY {
        return m;
    }
    m + v.iter().map(|&x| (x - m).exp()).sum::<f64>().ln()
}

/// Log-emission of every frame in every state, `T x K`.
#[must_use]
pub fn log_emissions(model: &BernoulliHmm, seq: &Sequence) -> Mat<f64> {
    let k = model.n_states();
    let mut out = Mat::zeros(seq.len(), k);
    let mut row = vec![0.0; k];
    for (t, frame) in seq.frames().enumerate() {
        model.log_emission_frame(frame, &mut row);
        for (j, &v) in row.iter().enumerate() {
            out[(t, j)] = v;
        }
    }
    out
}

/// Log forward variables `ln P(y_0..t, H_t = k)`, `T x K`, and the log-likelihood.
#[must_use]
pub fn log_forward(model: &BernoulliHmm, seq: &Sequence) -> (Mat<f64>, f64) {
    let lb = log_emissions(model, seq);
    log_forward_from(&model.cache.log_start, model.cache.log_transitions.as_ref(), lb.as_ref())
}

/// [`log_forward`] of any model: from log start probabilities `ls`, log
/// transitions `lt` and log-emissions `lb` (`T x K`).
#[must_use]
pub fn log_forward_from(ls: &[f64], lt: MatRef<'_, f64>, lb: MatRef<'_, f64>) -> (Mat<f64>, f64) {
    let (t_len, k) = (lb.nrows(), lb.ncols());
    let mut la = Mat::zeros(t_len, k);
    for j in 0..k {
        la[(0, j)] = ls[j] + lb[(0, j)];
    }
    let mut terms = vec![0.0; k];
    for t in 1..t_len {
        for j in 0..k {
            for (i, term) in terms.iter_mut().enumerate() {
                *term = la[(t - 1, i)] + lt[(i, j)];
            }
            la[(t, j)] = log_sum_exp(&terms) + lb[(t, j)];
        }
    }
    let last: Vec<f64> = (0..k).map(|j| la[(t_len - 1, j)]).collect();
    let ll = log_sum_exp(&last);
    (la, ll)
}

/// Log backward variables `ln P(y_t+1..T-1 | H_t = k)`, `T x K`.
#[must_use]
pub fn log_backward(model: &BernoulliHmm, seq: &Sequence) -> Mat<f64> {
    let lb = log_emissions(model, seq);
    log_backward_from(model.cache.log_transitions.as_ref(), lb.as_ref())
}

/// [`log_backward`] of any model (arguments as [`log_forward_from`]).
#[must_use]
pub fn log_backward_from(lt: MatRef<'_, f64>, lb: MatRef<'_, f64>) -> Mat<f64> {
    let (t_len, k) = (lb.nrows(), lb.ncols());
    let mut lbeta = Mat::zeros(t_len, k);
    let mut terms = vec![0.0; k];
    for t in (0..t_len - 1).rev() {
        for i in 0..k {
            for (j, term) in terms.iter_mut().enumerate() {
                *term = lt[(i, j)] + lb[(t + 1, j)] + lbeta[(t + 1, j)];
            }
            lbeta[(t, i)] = log_sum_exp(&terms);
        }
    }
    lbeta
}

/// Logarithms of start probabilities and transitions.
fn logs(start: &[f64], a: MatRef<'_, f64>) -> (Vec<f64>, Mat<f64>) {
    (start.iter().map(|p| p.ln()).collect(), Mat::from_fn(a.nrows(), a.ncols(), |i, j| a[(i, j)].ln()))
}

/// [`posterior`] of any model from its start probabilities, transitions
/// and log-emissions `lb` (`T x K`).
#[must_use]
pub fn posterior_from_log_emissions(
    start: &[f64],
    a: MatRef<'_, f64>,
    lb: MatRef<'_, f64>,
) -> (Mat<f64>, Mat<f64>, f64) {
    let (ls, lt) = logs(start, a);
    let (la, ll) = log_forward_from(&ls, lt.as_ref(), lb);
    let lbeta = log_backward_from(lt.as_ref(), lb);
    smoothed_and_transitions(la.as_ref(), lbeta.as_ref(), lt.as_ref(), lb, ll)
}

/// Smoothed marginals and summed expected transitions from log forward and
/// backward variables.
fn smoothed_and_transitions(
    la: MatRef<'_, f64>,
    lbeta: MatRef<'_, f64>,
    lt: MatRef<'_, f64>,
    lb: MatRef<'_, f64>,
    ll: f64,
) -> (Mat<f64>, Mat<f64>, f64) {
    let (t_len, k) = (la.nrows(), la.ncols());
    let gamma = Mat::from_fn(t_len, k, |t, j| (la[(t, j)] + lbeta[(t, j)] - ll).exp());
    let mut xi = Mat::zeros(k, k);
    for t in 0..t_len - 1 {
        for i in 0..k {
            for j in 0..k {
                xi[(i, j)] += (la[(t, i)] + lt[(i, j)] + lb[(t + 1, j)] + lbeta[(t + 1, j)] - ll).exp();
            }
        }
    }
    (gamma, xi, ll)
}

/// Filtered marginals `P(H_t | y_0..t)`, `T x K`, and the log-likelihood.
/// Rows of an impossible sequence are NaN.
#[must_use]
pub fn filtered(model: &BernoulliHmm, seq: &Sequence) -> (Mat<f64>, f64) {
    let (la, ll) = log_forward(model, seq);
    (normalised_rows(&la), ll)
}

/// [`filtered`] of any model (arguments as [`posterior_from_log_emissions`]).
#[must_use]
pub fn filtered_from_log_emissions(start: &[f64], a: MatRef<'_, f64>, lb: MatRef<'_, f64>) -> (Mat<f64>, f64) {
    let (ls, lt) = logs(start, a);
    let (la, ll) = log_forward_from(&ls, lt.as_ref(), lb);
    (normalised_rows(&la), ll)
}

/// Each row of log-values `la` exponentiated and normalised to sum to 1
/// (NaN for a row of `-inf`).
pub(crate) fn normalised_rows(la: &Mat<f64>) -> Mat<f64> {
    let (t_len, k) = (la.nrows(), la.ncols());
    let mut out = Mat::zeros(t_len, k);
    let mut row = vec![0.0; k];
    for t in 0..t_len {
        for (j, r) in row.iter_mut().enumerate() {
            *r = la[(t, j)];
        }
        let z = log_sum_exp(&row);
        for (j, &r) in row.iter().enumerate() {
            out[(t, j)] = (r - z).exp();
        }
    }
    out
}

/// Smoothed marginals `T x K`, expected transition counts `K x K` (summed over
/// time) and the log-likelihood. NaN for an impossible sequence.
#[must_use]
pub fn posterior(model: &BernoulliHmm, seq: &Sequence) -> (Mat<f64>, Mat<f64>, f64) {
    let (la, ll) = log_forward(model, seq);
    let lbeta = log_backward(model, seq);
    let lb = log_emissions(model, seq);
    smoothed_and_transitions(la.as_ref(), lbeta.as_ref(), model.cache.log_transitions.as_ref(), lb.as_ref(), ll)
}

/// The most probable state path and its joint log-probability
/// `ln P(path, y)`. Ties go to the lowest state index.
#[must_use]
pub fn viterbi(model: &BernoulliHmm, seq: &Sequence) -> (Vec<usize>, f64) {
    let (t_len, k) = (seq.len(), model.n_states());
    let lb = log_emissions(model, seq);
    let la_tr = &model.cache.log_transitions;
    let mut delta: Vec<f64> = (0..k).map(|j| model.cache.log_start[j] + lb[(0, j)]).collect();
    let mut back = vec![0usize; t_len * k];
    let mut next = vec![0.0; k];
    for t in 1..t_len {
        for (j, nx) in next.iter_mut().enumerate() {
            let (mut best, mut arg) = (f64::NEG_INFINITY, 0);
            for (i, &d) in delta.iter().enumerate() {
                let v = d + la_tr[(i, j)];
                if v > best {
                    best = v;
                    arg = i;
                }
            }
            *nx = best + lb[(t, j)];
            back[t * k + j] = arg;
        }
        std::mem::swap(&mut delta, &mut next);
    }
    let (mut best, mut arg) = (f64::NEG_INFINITY, 0);
    for (j, &d) in delta.iter().enumerate() {
        if d > best {
            best = d;
            arg = j;
        }
    }
    let mut path = vec![0; t_len];
    path[t_len - 1] = arg;
    for t in (1..t_len).rev() {
        path[t - 1] = back[t * k + path[t]];
    }
    (path, best)
}
