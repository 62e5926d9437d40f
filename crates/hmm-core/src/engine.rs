//! The fast engine: scaled forward-backward on a batch of equal-length
//! sequences, one matrix product per time step for the whole batch.
//!
//! Buffers are flat `Vec<f64>`s holding one `n x K` column-major block per
//! time step (`block(t)[j * n + i]` is sequence `i`, state `j`).
//!
//! # Why it is exact, and when it is not used
//! Frame `t` of sequence `i` has log-emissions `l_tj`; the engine uses
//! `b_tj = exp(l_tj - m_t)` with `m_t = max_j l_tj`, so the largest is 1.
//! Forward variables are renormalised every step (`c_t` is the normaliser),
//! so `ln P(y) = sum_t (ln c_t + m_t)` and the smoothed marginals are
//! `alpha_t * beta_t` (Rabiner's scaling), algebraically identical to the
//! log-space recursions of [`crate::reference`]. The only way it can differ
//! from them by more than rounding is an underflow or overflow, so a
//! sequence is flagged, and recomputed in log space by the caller, when:
//! * an emission ratio `b_tj` underflows (`l_tj - m_t < -700` with `l_tj` finite),
//! * a normaliser `c_t` is zero, subnormal or not finite,
//! * a normalised forward entry is positive but below [`TINY`],
//! * a backward entry is not finite, or a smoothed row does not sum to 1.
//!
//! Rows of a batch never mix in the per-step products, so a flagged row
//! cannot disturb the others; the sums over rows (expected transitions) are
//! recomputed without flagged rows.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};

use crate::{BernoulliHmm, Sequence};

/// Normalised forward entries below this are treated as a sign of possible
/// precision loss, and the sequence is recomputed in log space.
pub(crate) const TINY: f64 = 1e-250;
/// Shifted log-emissions below this would underflow `exp`.
const EXP_FLOOR: f64 = -700.0;

/// Number of sequences processed together in one batch. Fixed, so that
/// results never depend on the number of threads.
pub(crate) const BATCH: usize = 64;

fn view(buf: &[f64], n: usize, k: usize) -> MatRef<'_, f64> {
    MatRef::from_column_major_slice(buf, n, k)
}

fn view_mut(buf: &mut [f64], n: usize, k: usize) -> MatMut<'_, f64> {
    MatMut::from_column_major_slice_mut(buf, n, k)
}

/// Emission terms of a batch.
#[derive(Debug)]
pub(crate) struct Emissions {
    pub(crate) n: usize,
    pub(crate) t_len: usize,
    /// Observations as f64, `T` blocks of `n x F`.
    pub(crate) y: Vec<f64>,
    /// Shifted emission probabilities, `T` blocks of `n x K`.
    pub(crate) b: Vec<f64>,
    /// Shifts `m_t`, index `t * n + i`.
    pub(crate) shift: Vec<f64>,
    pub(crate) bad: Vec<bool>,
}

/// Computes the emission terms for a batch of sequences of equal length.
pub(crate) fn emissions(model: &BernoulliHmm, seqs: &[&Sequence]) -> Emissions {
    let n = seqs.len();
    let t_len = seqs[0].len();
    let (k, f) = (model.n_states(), model.n_features());
    let mut y = vec![0.0; t_len * n * f];
    let mut b = vec![0.0; t_len * n * k];
    let mut shift = vec![0.0; t_len * n];
    let mut bad = vec![false; n];
    for t in 0..t_len {
        let yt = &mut y[t * n * f..(t + 1) * n * f];
        for (i, s) in seqs.iter().enumerate() {
            for (j, &v) in s.frame(t).iter().enumerate() {
                yt[j * n + i] = f64::from(v);
            }
        }
        emission_block(model, yt, n, &mut b[t * n * k..(t + 1) * n * k], &mut shift[t * n..(t + 1) * n], &mut bad);
    }
    Emissions { n, t_len, y, b, shift, bad }
}

/// Shifted emission probabilities of one `n x F` block of frames `yt`:
/// writes `bt` (`n x K`) and the shifts `m` (`n`), flags rows in `bad`.
pub(crate) fn emission_block(
    model: &BernoulliHmm,
    yt: &[f64],
    n: usize,
    bt: &mut [f64],
    m: &mut [f64],
    bad: &mut [bool],
) {
    let (k, f) = (model.n_states(), model.n_features());
    let c = &model.cache;
    if c.open {
        matmul(view_mut(bt, n, k), Accum::Replace, view(yt, n, f), c.logit_t.as_ref(), 1.0, Par::Seq);
        for (j, col) in bt.chunks_exact_mut(n).enumerate() {
            let bias = c.bias[j];
            col.iter_mut().for_each(|v| *v += bias);
        }
    } else {
        for j in 0..k {
            for i in 0..n {
                let mut s = 0.0;
                for ff in 0..f {
                    s += if yt[ff * n + i] == 1.0 { c.log_p[(j, ff)] } else { c.log_q[(j, ff)] };
                }
                bt[j * n + i] = s;
            }
        }
    }
    m.fill(f64::NEG_INFINITY);
    for col in bt.chunks_exact(n) {
        for (mi, &v) in m.iter_mut().zip(col) {
            *mi = mi.max(v);
        }
    }
    for (b, &mi) in bad.iter_mut().zip(m.iter()) {
        *b |= mi == f64::NEG_INFINITY;
    }
    for col in bt.chunks_exact_mut(n) {
        for ((v, &mi), b) in col.iter_mut().zip(m.iter()).zip(bad.iter_mut()) {
            let d = *v - mi;
            *b |= d < EXP_FLOOR && v.is_finite();
            *v = d.exp();
        }
    }
}

/// Forward pass of a batch.
#[derive(Debug)]
pub(crate) struct Forward {
    /// Normalised forward variables = filtered marginals, `T` blocks of `n x K`.
    pub(crate) alpha: Vec<f64>,
    /// Normalisers, index `t * n + i`.
    pub(crate) c: Vec<f64>,
    pub(crate) loglik: Vec<f64>,
    pub(crate) bad: Vec<bool>,
}

/// Normalises the rows of an `n x K` block; returns the row sums in `sums`.
fn normalise_rows(block: &mut [f64], n: usize, sums: &mut [f64], bad: &mut [bool]) {
    sums.fill(0.0);
    for col in block.chunks_exact(n) {
        for (s, &v) in sums.iter_mut().zip(col) {
            *s += v;
        }
    }
    let mut inv = vec![0.0; n];
    for i in 0..n {
        let s = sums[i];
        if !(s.is_normal() && s.is_finite()) {
            bad[i] = true;
            inv[i] = 0.0;
        } else {
            inv[i] = 1.0 / s;
        }
    }
    let mut tiny = vec![false; n];
    for col in block.chunks_exact_mut(n) {
        for ((v, &r), tn) in col.iter_mut().zip(&inv).zip(tiny.iter_mut()) {
            *v *= r;
            *tn |= *v > 0.0 && *v < TINY;
        }
    }
    for (b, t) in bad.iter_mut().zip(tiny) {
        *b |= t;
    }
}

/// One forward step on an `n x K` block: `cur = normalise((prev A) .* bt)`
/// (or `start .* bt` when `prev` is `None`); the normalisers go to `c`.
pub(crate) fn forward_block(
    model: &BernoulliHmm,
    prev: Option<&[f64]>,
    bt: &[f64],
    cur: &mut [f64],
    n: usize,
    c: &mut [f64],
    bad: &mut [bool],
) {
    let k = model.n_states();
    match prev {
        None => {
            for (j, (col, bcol)) in cur.chunks_exact_mut(n).zip(bt.chunks_exact(n)).enumerate() {
                let p = model.start()[j];
                for (v, &bv) in col.iter_mut().zip(bcol) {
                    *v = p * bv;
                }
            }
        }
        Some(prev) => {
            matmul(view_mut(cur, n, k), Accum::Replace, view(prev, n, k), model.transitions(), 1.0, Par::Seq);
            for (v, &bv) in cur.iter_mut().zip(bt) {
                *v *= bv;
            }
        }
    }
    normalise_rows(cur, n, c, bad);
}

pub(crate) fn forward(model: &BernoulliHmm, em: &Emissions) -> Forward {
    let (n, t_len, k) = (em.n, em.t_len, model.n_states());
    let nk = n * k;
    let mut alpha = vec![0.0; t_len * nk];
    let mut c = vec![0.0; t_len * n];
    let mut bad = em.bad.clone();
    for t in 0..t_len {
        let (before, rest) = alpha.split_at_mut(t * nk);
        let prev = if t == 0 { None } else { Some(&before[(t - 1) * nk..]) };
        forward_block(
            model,
            prev,
            &em.b[t * nk..(t + 1) * nk],
            &mut rest[..nk],
            n,
            &mut c[t * n..(t + 1) * n],
            &mut bad,
        );
    }
    let mut loglik = vec![0.0; n];
    for t in 0..t_len {
        for i in 0..n {
            loglik[i] += c[t * n + i].ln() + em.shift[t * n + i];
        }
    }
    Forward { alpha, c, loglik, bad }
}

/// Backward pass of a batch.
#[derive(Debug)]
pub(crate) struct Backward {
    /// Smoothed marginals, `T` blocks of `n x K`.
    pub(crate) gamma: Vec<f64>,
    /// Expected transition counts summed over time and over the batch, `K x K`.
    pub(crate) xi: Mat<f64>,
    pub(crate) bad: Vec<bool>,
}

pub(crate) fn backward(model: &BernoulliHmm, em: &Emissions, fw: &Forward) -> Backward {
    let (n, t_len, k) = (em.n, em.t_len, model.n_states());
    let nk = n * k;
    let a_mat = model.transitions();
    let mut gamma = vec![0.0; t_len * nk];
    let mut beta = vec![1.0; nk];
    let mut g = vec![0.0; nk];
    let mut xi_acc = Mat::<f64>::zeros(k, k);
    let mut bad = fw.bad.clone();
    let mut inv = vec![0.0; n];
    for t in (0..t_len).rev() {
        let at = &fw.alpha[t * nk..(t + 1) * nk];
        let gt = &mut gamma[t * nk..(t + 1) * nk];
        for ((gv, &av), &bv) in gt.iter_mut().zip(at).zip(&beta) {
            *gv = av * bv;
        }
        if t == 0 {
            break;
        }
        let bt = &em.b[t * nk..(t + 1) * nk];
        for (r, &cv) in inv.iter_mut().zip(&fw.c[t * n..(t + 1) * n]) {
            *r = if cv > 0.0 { 1.0 / cv } else { 0.0 };
        }
        for ((gcol, bcol), betacol) in g.chunks_exact_mut(n).zip(bt.chunks_exact(n)).zip(beta.chunks_exact(n)) {
            for (((gv, &bv), &be), &r) in gcol.iter_mut().zip(bcol).zip(betacol).zip(&inv) {
                *gv = bv * be * r;
            }
        }
        let aprev = &fw.alpha[(t - 1) * nk..t * nk];
        matmul(xi_acc.as_mut(), Accum::Add, view(aprev, n, k).transpose(), view(&g, n, k), 1.0, Par::Seq);
        matmul(view_mut(&mut beta, n, k), Accum::Replace, view(&g, n, k), a_mat.transpose(), 1.0, Par::Seq);
        for col in beta.chunks_exact(n) {
            for (b, &v) in bad.iter_mut().zip(col) {
                *b |= !v.is_finite();
            }
        }
    }
    // Every smoothed row must sum to 1; anything else means lost precision.
    for t in 0..t_len {
        let gt = &gamma[t * nk..(t + 1) * nk];
        for (i, b) in bad.iter_mut().enumerate() {
            let s: f64 = (0..k).map(|j| gt[j * n + i]).sum();
            *b |= !((s - 1.0).abs() <= 1e-6);
        }
    }
    let xi = Mat::from_fn(k, k, |i, j| xi_acc[(i, j)] * a_mat[(i, j)]);
    Backward { gamma, xi, bad }
}

/// Copies row `i` of every block into a `T x K` matrix.
pub(crate) fn extract_rows(buf: &[f64], n: usize, t_len: usize, k: usize, i: usize) -> Mat<f64> {
    Mat::from_fn(t_len, k, |t, j| buf[t * n * k + j * n + i])
}
