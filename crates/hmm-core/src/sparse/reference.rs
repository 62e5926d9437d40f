//! Exact log-space recursions of the sparse model, one sequence at a time,
//! in `O(T E)` log-sum-exps: the fallback for sequences that the scaled
//! engine flags, and an oracle for the tests. Viterbi is computed here
//! only (it is a max-sum, exact in log space and as fast).
//!
//! These functions assume the sequence's feature count matches the model
//! (the public [`SparseHmm`] methods check it first).

use faer::Mat;

use crate::reference::log_sum_exp;
use crate::{Sequence, sparse::SparseHmm};

/// Log-emission of every frame in every state, `T x K`.
#[must_use]
pub fn log_emissions(model: &SparseHmm, seq: &Sequence) -> Mat<f64> {
    let k = model.n_states();
    let mut out = Mat::zeros(seq.len(), k);
    let mut row = vec![0.0; k];
    for (t, frame) in seq.frames().enumerate() {
        model.log_emission_states(frame, &mut row);
        for (j, &v) in row.iter().enumerate() {
            out[(t, j)] = v;
        }
    }
    out
}

/// Log forward variables `ln P(y_0..t, H_t = k)`, `T x K`, and the log-likelihood.
#[must_use]
pub fn log_forward(model: &SparseHmm, seq: &Sequence) -> (Mat<f64>, f64) {
    let (t_len, k) = (seq.len(), model.n_states());
    let s = &model.structure;
    let c = &model.cache;
    let lb = log_emissions(model, seq);
    let mut la = Mat::zeros(t_len, k);
    for j in 0..k {
        la[(0, j)] = c.log_start[j] + lb[(0, j)];
    }
    let mut terms = Vec::new();
    for t in 1..t_len {
        for j in 0..k {
            terms.clear();
            for e in s.in_ptr[j]..s.in_ptr[j + 1] {
                terms.push(la[(t - 1, c.in_src[e] as usize)] + c.in_log_prob[e]);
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
pub fn log_backward(model: &SparseHmm, seq: &Sequence) -> Mat<f64> {
    let (t_len, k) = (seq.len(), model.n_states());
    let s = &model.structure;
    let lb = log_emissions(model, seq);
    let mut lbeta = Mat::zeros(t_len, k);
    let mut terms = Vec::new();
    for t in (0..t_len.saturating_sub(1)).rev() {
        for i in 0..k {
            terms.clear();
            for e in s.row_ptr[i]..s.row_ptr[i + 1] {
                let j = s.dest[e] as usize;
                terms.push(model.cache.log_prob[e] + lb[(t + 1, j)] + lbeta[(t + 1, j)]);
            }
            lbeta[(t, i)] = log_sum_exp(&terms);
        }
    }
    lbeta
}

/// Filtered marginals `P(H_t | y_0..t)`, `T x K`, and the log-likelihood.
/// Rows of an impossible sequence are NaN.
#[must_use]
pub fn filtered(model: &SparseHmm, seq: &Sequence) -> (Mat<f64>, f64) {
    let (la, ll) = log_forward(model, seq);
    (crate::reference::normalised_rows(&la), ll)
}

/// Smoothed marginals `T x K`, expected count of every edge (edge-index
/// order, summed over time) and the log-likelihood. NaN for an impossible
/// sequence.
#[must_use]
pub fn posterior(model: &SparseHmm, seq: &Sequence) -> (Mat<f64>, Vec<f64>, f64) {
    let (t_len, k) = (seq.len(), model.n_states());
    let s = &model.structure;
    let (la, ll) = log_forward(model, seq);
    let lbeta = log_backward(model, seq);
    let lb = log_emissions(model, seq);
    let gamma = Mat::from_fn(t_len, k, |t, j| (la[(t, j)] + lbeta[(t, j)] - ll).exp());
    let mut xi = vec![0.0; model.n_edges()];
    for t in 0..t_len.saturating_sub(1) {
        for (e, x) in xi.iter_mut().enumerate() {
            let (i, j) = (s.src[e] as usize, s.dest[e] as usize);
            *x += (la[(t, i)] + model.cache.log_prob[e] + lb[(t + 1, j)] + lbeta[(t + 1, j)] - ll).exp();
        }
    }
    (gamma, xi, ll)
}

/// The most probable state path and its joint log-probability
/// `ln P(path, y)`. Ties go to the lowest state index (at every step, the
/// lowest predecessor; at the end, the lowest final state), as in
/// [`crate::reference::viterbi`] on the same model made dense.
#[must_use]
pub fn viterbi(model: &SparseHmm, seq: &Sequence) -> (Vec<usize>, f64) {
    let (t_len, k) = (seq.len(), model.n_states());
    let s = &model.structure;
    let c = &model.cache;
    let mut lb = vec![0.0; k];
    model.log_emission_states(seq.frame(0), &mut lb);
    let mut delta: Vec<f64> = (0..k).map(|j| c.log_start[j] + lb[j]).collect();
    let mut back = vec![0u32; t_len * k];
    let mut next = vec![0.0; k];
    for t in 1..t_len {
        model.log_emission_states(seq.frame(t), &mut lb);
        for (j, nx) in next.iter_mut().enumerate() {
            let (mut best, mut arg) = (f64::NEG_INFINITY, 0u32);
            for e in s.in_ptr[j]..s.in_ptr[j + 1] {
                let i = c.in_src[e];
                let v = delta[i as usize] + c.in_log_prob[e];
                if v > best {
                    best = v;
                    arg = i;
                }
            }
            *nx = best + lb[j];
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
        path[t - 1] = back[t * k + path[t]] as usize;
    }
    (path, best)
}
