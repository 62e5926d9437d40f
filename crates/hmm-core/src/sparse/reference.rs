//! Exact log-space recursions of the sparse model, one sequence at a time,
//! in `O(T E)` log-sum-exps: the oracle of the tests, and the definition
//! that the fallback for sequences the scaled engine flags (the same
//! recursions in numbers of wide range) follows term for term. Viterbi is
//! computed here only (it is a max-sum, exact in log space and as fast).
//!
//! These functions assume the sequence's feature count matches the model
//! (the public [`SparseHmm`] methods check it first).

use faer::Mat;

use crate::reference::log_sum_exp;
use crate::{Frames, sparse::SparseHmm};

/// Log-emission of every frame in every state, `T x K` (`-inf` for the
/// silent states; a frame's missing values marginalised). With end states
/// ([`SparseHmm::with_end_group`]) `T + 1` rows: the end states `-inf` on
/// every frame, and a last row in which they are 0 and every other state
/// `-inf` (the sequence ends by entering one).
#[must_use]
pub fn log_emissions<S: Frames>(model: &SparseHmm, seq: &S) -> Mat<f64> {
    let k = model.n_states();
    let end = model.end_group();
    let mut out = Mat::zeros(seq.len() + usize::from(end.is_some()), k);
    let mut row = vec![0.0; k];
    if let Some(seq) = seq.binary().filter(|_| model.cache.bernoulli) {
        for (t, frame) in seq.frames().enumerate() {
            model.log_emission_states(frame, &mut row);
            for (j, &v) in row.iter().enumerate() {
                out[(t, j)] = v;
            }
        }
    } else {
        let mut per_group = Mat::zeros(0, 0);
        model.emission().log_probs(seq.values().as_ref(), &mut per_group);
        for t in 0..seq.len() {
            for j in 0..k {
                out[(t, j)] = match model.emission_group(j) {
                    Some(g) if Some(g) != end => per_group[(t, g)],
                    _ => f64::NEG_INFINITY,
                };
            }
        }
    }
    if end.is_some() {
        let mut last = vec![0.0; k];
        end_step(model, &mut last);
        for (j, &v) in last.iter().enumerate() {
            out[(seq.len(), j)] = v;
        }
    }
    out
}

/// The log-emissions of the step after the last frame of a model with end
/// states: 0 for the end states, `-inf` for every other state.
fn end_step(model: &SparseHmm, out: &mut [f64]) {
    let end = model.end_group();
    for (j, v) in out.iter_mut().enumerate() {
        *v = if model.emission_group(j) == end { 0.0 } else { f64::NEG_INFINITY };
    }
}

/// Log forward variables `ln P(y_0..t, H_t = k)`, `T x K`, and the
/// log-likelihood. For a silent state `s`, entry `(t, s)` is the log of the
/// mass passing through it between frames `t - 1` and `t` (`-inf` at
/// `t = 0`): `ln P(y_0..t-1, s visited before frame t)`.
#[must_use]
pub fn log_forward<S: Frames>(model: &SparseHmm, seq: &S) -> (Mat<f64>, f64) {
    let lb = log_emissions(model, seq);
    let (t_len, k) = (lb.nrows(), model.n_states());
    let s = &model.structure;
    let c = &model.cache;
    let e_n = s.n_emitting;
    let mut la = Mat::from_fn(t_len, k, |_, _| f64::NEG_INFINITY);
    for j in 0..e_n {
        la[(0, j)] = c.log_start[j] + lb[(0, j)];
    }
    let mut terms = Vec::new();
    for t in 1..t_len {
        // Silent states first, in index order (each one's silent sources
        // come before it), then the emitting ones.
        for j in (e_n..k).chain(0..e_n) {
            terms.clear();
            for e in s.in_ptr[j]..s.in_ptr[j + 1] {
                let i = c.in_src[e] as usize;
                let from = if i < e_n { la[(t - 1, i)] } else { la[(t, i)] };
                terms.push(from + c.in_log_prob[e]);
            }
            let emit = if j < e_n { lb[(t, j)] } else { 0.0 };
            la[(t, j)] = log_sum_exp(&terms) + emit;
        }
    }
    let last: Vec<f64> = (0..e_n).map(|j| la[(t_len - 1, j)]).collect();
    let ll = log_sum_exp(&last);
    (la, ll)
}

/// Log backward variables `ln P(y_t+1..T-1 | H_t = k)`, `T x K`. For a
/// silent state `s`, entry `(t, s)` is `ln P(y_t..T-1 | s visited before
/// frame t)` (`-inf` at `t = 0`).
#[must_use]
pub fn log_backward<S: Frames>(model: &SparseHmm, seq: &S) -> Mat<f64> {
    let lb = log_emissions(model, seq);
    let (t_len, k) = (lb.nrows(), model.n_states());
    let s = &model.structure;
    let e_n = s.n_emitting;
    let mut lbeta = Mat::from_fn(t_len, k, |t, j| if j < e_n && t + 1 == t_len { 0.0 } else { f64::NEG_INFINITY });
    let mut terms = Vec::new();
    // `ln` of what the frame at `t` and after give state `j`, reached before it.
    let into = |lbeta: &Mat<f64>, t: usize, j: usize| {
        if j < e_n { lb[(t, j)] + lbeta[(t, j)] } else { lbeta[(t, j)] }
    };
    for t in (0..t_len.saturating_sub(1)).rev() {
        // The silent states between t and t + 1, from the highest index down.
        for i in (e_n..k).rev() {
            terms.clear();
            for e in s.row_ptr[i]..s.row_ptr[i + 1] {
                terms.push(model.cache.log_prob[e] + into(&lbeta, t + 1, s.dest[e] as usize));
            }
            lbeta[(t + 1, i)] = log_sum_exp(&terms);
        }
        for i in 0..e_n {
            terms.clear();
            for e in s.row_ptr[i]..s.row_ptr[i + 1] {
                terms.push(model.cache.log_prob[e] + into(&lbeta, t + 1, s.dest[e] as usize));
            }
            lbeta[(t, i)] = log_sum_exp(&terms);
        }
    }
    lbeta
}

/// Filtered marginals `P(H_t | y_0..t)`, `T x K` (0 on silent states), and
/// the log-likelihood. Rows of an impossible sequence are NaN.
#[must_use]
pub fn filtered<S: Frames>(model: &SparseHmm, seq: &S) -> (Mat<f64>, f64) {
    let (la, ll) = log_forward(model, seq);
    // The frames' rows only (with end states, not the step after them).
    let la =
        Mat::from_fn(seq.len(), la.ncols(), |t, j| if j < model.n_emitting() { la[(t, j)] } else { f64::NEG_INFINITY });
    (crate::reference::normalised_rows(&la), ll)
}

/// Smoothed marginals `T x K` (0 on silent states), expected count of every
/// edge (edge-index order, summed over time and over every passage between
/// two frames) and the log-likelihood. NaN for an impossible sequence.
#[must_use]
pub fn posterior<S: Frames>(model: &SparseHmm, seq: &S) -> (Mat<f64>, Vec<f64>, f64) {
    let k = model.n_states();
    let s = &model.structure;
    let e_n = s.n_emitting;
    let (la, ll) = log_forward(model, seq);
    let lbeta = log_backward(model, seq);
    let lb = log_emissions(model, seq);
    // With end states, one step after the frames (its transitions counted,
    // its row not a frame's).
    let t_len = lb.nrows();
    let gamma = Mat::from_fn(seq.len(), k, |t, j| if j < e_n { (la[(t, j)] + lbeta[(t, j)] - ll).exp() } else { 0.0 });
    let mut xi = vec![0.0; model.n_edges()];
    for t in 0..t_len.saturating_sub(1) {
        for (e, x) in xi.iter_mut().enumerate() {
            let (i, j) = (s.src[e] as usize, s.dest[e] as usize);
            // An emitting source is at frame t, a silent one between t and t + 1.
            let from = if i < e_n { la[(t, i)] } else { la[(t + 1, i)] };
            let to = if j < e_n { lb[(t + 1, j)] + lbeta[(t + 1, j)] } else { lbeta[(t + 1, j)] };
            *x += (from + model.cache.log_prob[e] + to - ll).exp();
        }
    }
    (gamma, xi, ll)
}

/// The most probable state path (of the emitting states, one per frame:
/// the silent states between two frames are maximised over) and its joint
/// log-probability `ln P(path, y)`. Ties go to the lowest state index (at
/// every step, the lowest predecessor; at the end, the lowest final
/// state), as in [`crate::reference::viterbi`] on the same model made dense.
#[must_use]
pub fn viterbi<S: Frames>(model: &SparseHmm, seq: &S) -> (Vec<usize>, f64) {
    let end = model.end_group();
    let (t_len, k) = (seq.len() + usize::from(end.is_some()), model.n_states());
    let s = &model.structure;
    let c = &model.cache;
    let e_n = s.n_emitting;
    let mut lb = vec![0.0; k];
    let binary = seq.binary().filter(|_| model.cache.bernoulli);
    let mut frame = vec![0.0; seq.n_features()];
    let mut emit = |t: usize, lb: &mut [f64]| match binary {
        // With end states, the step after the last frame: an end state.
        _ if t == seq.len() => end_step(model, lb),
        Some(b) => model.log_emission_states(b.frame(t), lb),
        None => {
            seq.frame_values(t, &mut frame);
            model.log_emission_values(&frame, lb);
        }
    };
    emit(0, &mut lb);
    let mut delta: Vec<f64> =
        (0..k).map(|j| if j < e_n { c.log_start[j] + lb[j] } else { f64::NEG_INFINITY }).collect();
    let mut back = vec![0u32; t_len * k];
    let mut next = vec![0.0; k];
    // For a silent state between two frames: the best log-probability of
    // reaching it, and the emitting state of the frame before it on that path.
    let mut via = vec![0u32; k];
    for t in 1..t_len {
        emit(t, &mut lb);
        for j in (e_n..k).chain(0..e_n) {
            let (mut best, mut arg) = (f64::NEG_INFINITY, 0u32);
            for e in s.in_ptr[j]..s.in_ptr[j + 1] {
                let i = c.in_src[e] as usize;
                let (v, from) = if i < e_n { (delta[i], i as u32) } else { (next[i], via[i]) };
                let v = v + c.in_log_prob[e];
                if v > best || (v == best && best > f64::NEG_INFINITY && from < arg) {
                    best = v;
                    arg = from;
                }
            }
            if j < e_n {
                next[j] = best + lb[j];
                back[t * k + j] = arg;
            } else {
                next[j] = best;
                via[j] = arg;
            }
        }
        std::mem::swap(&mut delta, &mut next);
    }
    let (mut best, mut arg) = (f64::NEG_INFINITY, 0);
    for (j, &d) in delta.iter().enumerate().take(e_n) {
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
    // The frames' states (not the end state entered after them).
    path.truncate(seq.len());
    (path, best)
}
