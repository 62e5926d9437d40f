//! Exact likelihood, filter and posterior of one sequence, for the
//! sequences that the scaled engine flags: the recursions of
//! [`super::reference`], term for term,
//! in numbers of wide range ([`crate::wide`]) instead of logarithms, so
//! that an edge of a step costs a product and a sum, not an exponential.
//! The posterior keeps the forward variables of every step (`T x K`) up
//! to [`EXACT_VALUES`] values, else those of every `ceil(sqrt(T))`-th step,
//! each tile of steps computed again in the backward recursion (the same
//! operations in the same order: the same bits); the backward variables of
//! two steps only, the smoothed marginals and edge counts summed as the
//! backward recursion goes. The likelihood and the filter keep the forward
//! variables of two steps.

use faer::Mat;

use crate::Frames;
use crate::sparse::{self, SparseHmm};
use crate::wide::Wide;

/// Each group's emission term of every step, `[t * G + g]`, and the
/// number of steps: with end states ([`SparseHmm::with_end_group`]) one
/// more than the frames, as in [`super::reference::log_emissions`]
/// (a sequence has at least one frame, so at least one step).
fn group_emissions<S: Frames>(model: &SparseHmm, seq: &S) -> (Vec<Wide>, usize) {
    let g_n = model.n_groups();
    let end = model.end_group();
    let t_len = seq.len() + usize::from(end.is_some());
    let mut out = Vec::with_capacity(t_len * g_n);
    let mut row = vec![0.0; g_n];
    let binary = seq.binary().filter(|_| model.cache.bernoulli);
    let mut per_group = Mat::zeros(0, 0);
    if binary.is_none() {
        model.emission().log_probs(seq.values().as_ref(), &mut per_group);
    }
    for t in 0..seq.len() {
        match binary {
            Some(b) => sparse::group_log_emissions(
                &model.cache.log_p,
                &model.cache.log_q,
                model.n_features(),
                b.frame(t),
                &mut row,
            ),
            None => {
                for (g, r) in row.iter_mut().enumerate() {
                    *r = per_group[(t, g)];
                }
            }
        }
        if let Some(e) = end {
            row[e] = f64::NEG_INFINITY;
        }
        out.extend(row.iter().map(|&l| Wide::from_ln(l)));
    }
    if let Some(e) = end {
        out.extend((0..g_n).map(|g| if g == e { Wide::ONE } else { Wide::ZERO }));
    }
    (out, t_len)
}

/// An exact pass keeps the forward variables of every step while they
/// are at most this many values (256 MiB); a longer sequence keeps those
/// of every `ceil(sqrt(T))`-th step and computes each tile of steps again
/// in the backward recursion, from its first step's (memory
/// `O(sqrt(T) K)`, a second forward recursion's work).
pub(crate) const EXACT_VALUES: usize = 1 << 24;

/// Each incoming entry's probability, in the order `in_src` lists them.
fn in_probs(model: &SparseHmm) -> Vec<Wide> {
    model.structure.in_edge.iter().map(|&e| Wide::from_f64(model.prob[e as usize])).collect()
}

/// The forward variables of the first step.
fn first_row(model: &SparseHmm, b: &[Wide]) -> Vec<Wide> {
    let s = &model.structure;
    let mut row = vec![Wide::ZERO; model.n_states()];
    for (j, a) in row.iter_mut().enumerate().take(s.n_emitting) {
        *a = Wide::from_f64(model.start()[j]).mul(b[s.group[j] as usize]);
    }
    row
}

/// One forward step: `cur` from the step before's `prev` and this step's
/// group emission terms `bt` (silent states' entries the mass passing
/// through them before the frame, as [`super::reference::log_forward`]'s).
fn step(model: &SparseHmm, in_prob: &[Wide], prev: &[Wide], cur: &mut [Wide], bt: &[Wide]) {
    let s = &model.structure;
    let (k, e_n) = (model.n_states(), s.n_emitting);
    // The silent states first (each one's silent sources before it), then
    // the emitting ones.
    for j in (e_n..k).chain(0..e_n) {
        let mut acc = Wide::ZERO;
        let r = s.in_ptr[j]..s.in_ptr[j + 1];
        for (&i, &p) in model.cache.in_src[r.clone()].iter().zip(&in_prob[r]) {
            let i = i as usize;
            let from = if i < e_n { prev[i] } else { cur[i] };
            acc = acc.add(from.mul(p));
        }
        cur[j] = if j < e_n { acc.mul(bt[s.group[j] as usize]) } else { acc };
    }
}

/// The forward recursion over the incoming probabilities `in_prob` (as
/// [`in_probs`] gives them), each step's variables handed to `each(t, row)`
/// in order, and the likelihood.
fn forward(
    model: &SparseHmm,
    in_prob: &[Wide],
    b: &[Wide],
    t_len: usize,
    mut each: impl FnMut(usize, &[Wide]),
) -> Wide {
    let g_n = model.n_groups();
    let mut prev = first_row(model, b);
    let mut cur = prev.clone();
    each(0, &prev);
    for t in 1..t_len {
        step(model, in_prob, &prev, &mut cur, &b[t * g_n..(t + 1) * g_n]);
        each(t, &cur);
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[..model.n_emitting()].iter().fold(Wide::ZERO, |a, &v| a.add(v))
}

/// `ln P(y)`, as [`super::reference::log_forward`]'s.
#[must_use]
pub(crate) fn log_likelihood<S: Frames>(model: &SparseHmm, seq: &S) -> f64 {
    let (b, t_len) = group_emissions(model, seq);
    forward(model, &in_probs(model), &b, t_len, |_, _| {}).ln()
}

/// Filtered marginals `T x K` (0 on silent states) and the
/// log-likelihood, as [`super::reference::filtered`]'s (NaN rows for an
/// impossible sequence).
#[must_use]
pub(crate) fn filtered<S: Frames>(model: &SparseHmm, seq: &S) -> (Mat<f64>, f64) {
    let k = model.n_states();
    let e_n = model.n_emitting();
    let (b, t_len) = group_emissions(model, seq);
    let mut out = Mat::zeros(seq.len(), k);
    let total = forward(model, &in_probs(model), &b, t_len, |t, row| {
        if t < seq.len() {
            let row = &row[..e_n];
            let inv = row.iter().fold(Wide::ZERO, |a, &v| a.add(v)).recip();
            for (j, &v) in row.iter().enumerate() {
                out[(t, j)] = v.mul(inv).to_f64();
            }
        }
    });
    if total.is_zero() {
        return (Mat::from_fn(seq.len(), k, |_, _| f64::NAN), total.ln());
    }
    (out, total.ln())
}

/// Smoothed marginals `T x K` (0 on silent states), expected count of every
/// edge (edge-index order) and the log-likelihood: what
/// [`super::reference::posterior`] gives, to rounding. NaN rows and counts
/// and a log-likelihood of `-inf` for an impossible sequence.
#[must_use]
pub(crate) fn posterior<S: Frames>(model: &SparseHmm, seq: &S) -> (Mat<f64>, Vec<f64>, f64) {
    let k = model.n_states();
    // Row-major as the rows come, then column-major.
    let mut rows = vec![0.0; seq.len() * model.n_emitting()];
    let (xi, ll) = posterior_rows(model, seq, |t, row| rows[t * row.len()..(t + 1) * row.len()].copy_from_slice(row));
    let e_n = model.n_emitting();
    let nan = ll == f64::NEG_INFINITY;
    let gamma = Mat::from_fn(seq.len(), k, |t, j| match () {
        () if nan => f64::NAN,
        () if j < e_n => rows[t * e_n + j],
        () => 0.0,
    });
    (gamma, xi, ll)
}

/// The smoothed marginals of the emitting states, handed to `row` a frame
/// at a time from the last to the first (`row(t, gamma_t)`), and the
/// expected count of every edge and the log-likelihood, as [`posterior`]'s
/// (for an impossible sequence: no row, NaN counts, `-inf`).
pub(crate) fn posterior_rows<S: Frames>(model: &SparseHmm, seq: &S, row: impl FnMut(usize, &[f64])) -> (Vec<f64>, f64) {
    let (b, t_len) = group_emissions(model, seq);
    posterior_rows_in(model, &b, t_len, seq.len(), EXACT_VALUES, row)
}

/// [`posterior_rows`] of the emission terms `b` of `t_len` steps (`frames`
/// of them frames), the forward variables kept whole if they are at most
/// `max_values` values, else in tiles ([`EXACT_VALUES`]).
fn posterior_rows_in(
    model: &SparseHmm,
    b: &[Wide],
    t_len: usize,
    frames: usize,
    max_values: usize,
    mut row: impl FnMut(usize, &[f64]),
) -> (Vec<f64>, f64) {
    let (k, g_n) = (model.n_states(), model.n_groups());
    let s = &model.structure;
    let e_n = s.n_emitting;
    let emit = |t: usize, j: usize| b[t * g_n + s.group[j] as usize];
    let prob: Vec<Wide> = model.prob.iter().map(|&p| Wide::from_f64(p)).collect();
    // The same probabilities in incoming order, for the forward steps.
    let in_prob: Vec<Wide> = s.in_edge.iter().map(|&e| prob[e as usize]).collect();
    let whole = t_len.saturating_mul(k) <= max_values;
    // Every step's forward variables, or those of each tile's first step.
    let steps = if whole { t_len } else { (t_len as f64).sqrt().ceil() as usize };
    let mut kept: Vec<Wide> = Vec::with_capacity(if whole { t_len * k } else { t_len.div_ceil(steps) * k });
    let total = forward(model, &in_prob, b, t_len, |t, r| {
        if whole || t % steps == 0 {
            kept.extend_from_slice(r);
        }
    });
    let ll = total.ln();
    if total.is_zero() {
        return (vec![f64::NAN; model.n_edges()], ll);
    }
    let inv = total.recip();
    let mut xi = vec![0.0; model.n_edges()];
    let mut gamma = vec![0.0; e_n];
    let mut smooth = |t: usize, alpha: &[Wide], beta: &[Wide]| {
        if t < frames {
            for ((g, &a), &bt) in gamma.iter_mut().zip(&alpha[..e_n]).zip(beta) {
                *g = a.mul(bt).mul_to_f64(inv);
            }
            row(t, &gamma);
        }
    };
    // Backward, as `reference::log_backward`; `into[j]`: what the frame at
    // `t + 1` and after give state `j` reached before it.
    let mut beta: Vec<Wide> = (0..k).map(|j| if j < e_n { Wide::ONE } else { Wide::ZERO }).collect();
    let mut into = vec![Wide::ZERO; k];
    let mut tile: Vec<Wide> = Vec::new();
    let mut cur = vec![Wide::ZERO; k];
    for n in (0..t_len.div_ceil(steps)).rev() {
        let (t0, t1) = (n * steps, ((n + 1) * steps).min(t_len));
        // The forward variables of steps `t0..t1`, and of `t1` (the next
        // tile's first step) where there is one.
        let (rows, after): (&[Wide], Option<&[Wide]>) = if whole {
            (&kept, None)
        } else {
            tile.clear();
            tile.extend_from_slice(&kept[n * k..(n + 1) * k]);
            for t in t0 + 1..t1 {
                step(model, &in_prob, &tile[(t - 1 - t0) * k..], &mut cur, &b[t * g_n..(t + 1) * g_n]);
                tile.extend_from_slice(&cur);
            }
            (&tile, (t1 < t_len).then(|| &kept[(n + 1) * k..(n + 2) * k]))
        };
        let alpha = |t: usize| if t < t1 { &rows[(t - t0) * k..(t - t0 + 1) * k] } else { after.expect("a next tile") };
        for t in (t0..t1).rev() {
            if t + 1 < t_len {
                for j in 0..e_n {
                    into[j] = emit(t + 1, j).mul(beta[j]);
                }
                // Each edge's term `p into[j]` serves its source's backward
                // sum and its count, `alpha inv p into[j]`: an emitting
                // source at frame `t`, a silent one between `t` and
                // `t + 1`. The silent states first, from the highest down
                // (their destinations come after them).
                let (now, next) = (alpha(t), alpha(t + 1));
                for i in (e_n..k).rev().chain(0..e_n) {
                    let from = if i < e_n { now[i] } else { next[i] }.mul(inv);
                    let mut acc = Wide::ZERO;
                    for e in s.row_ptr[i]..s.row_ptr[i + 1] {
                        let q = prob[e].mul(into[s.dest[e] as usize]);
                        acc = acc.add(q);
                        xi[e] += from.mul_to_f64(q);
                    }
                    if i < e_n {
                        beta[i] = acc;
                    } else {
                        into[i] = acc;
                    }
                }
            }
            smooth(t, alpha(t), &beta);
        }
    }
    (xi, ll)
}

#[cfg(test)]
mod tests {
    use faer::Mat;
    use proptest::prelude::*;

    use crate::sparse::{SparseHmm, reference};
    use crate::{Frames, Recording, Sequence};

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * a.abs().max(b.abs()).max(1.0)
    }

    /// [`super::posterior_rows`] with the forward variables in tiles: the
    /// rows, counts and likelihood of the whole pass, bit for bit.
    fn tiles_agree<S: Frames>(m: &SparseHmm, s: &S) -> Result<(), TestCaseError> {
        let (b, t_len) = super::group_emissions(m, s);
        let [tiled, whole] = [0, super::EXACT_VALUES].map(|max| {
            let mut rows: Vec<(usize, Vec<u64>)> = Vec::new();
            let (xi, ll) = super::posterior_rows_in(m, &b, t_len, s.len(), max, |t, r| {
                rows.push((t, r.iter().map(|v| v.to_bits()).collect()));
            });
            (rows, xi.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), ll.to_bits())
        });
        prop_assert!(tiled == whole, "tiles and whole differ over {} steps", t_len);
        prop_assert!(whole.0.iter().map(|r| r.0).eq((0..s.len()).rev()) || whole.2 == f64::NEG_INFINITY.to_bits());
        Ok(())
    }

    fn agree<S: Frames>(m: &SparseHmm, s: &S) -> Result<(), TestCaseError> {
        tiles_agree(m, s)?;
        let (g, x, ll) = super::posterior(m, s);
        let (rg, rx, rll) = reference::posterior(m, s);
        if rll == f64::NEG_INFINITY {
            // An impossible sequence (no end state reachable): NaN marginals.
            prop_assert_eq!(ll, rll);
            prop_assert!(g.nrows() == 0 || g[(0, 0)].is_nan());
            prop_assert_eq!(super::log_likelihood(m, s), rll);
            let (f, fll) = super::filtered(m, s);
            prop_assert!(fll == rll && (f.nrows() == 0 || f[(0, 0)].is_nan()));
            return Ok(());
        }
        prop_assert!(close(ll, rll, 1e-12), "{} against {}", ll, rll);
        prop_assert_eq!((g.nrows(), g.ncols()), (rg.nrows(), rg.ncols()));
        for t in 0..g.nrows() {
            for j in 0..g.ncols() {
                prop_assert!(
                    close(g[(t, j)], rg[(t, j)], 1e-9),
                    "gamma({}, {}) {} against {}",
                    t,
                    j,
                    g[(t, j)],
                    rg[(t, j)]
                );
            }
        }
        for (e, (a, b)) in x.iter().zip(&rx).enumerate() {
            prop_assert!(close(*a, *b, 1e-9), "edge {}: {} against {}", e, a, b);
        }
        let (f, fll) = super::filtered(m, s);
        let (rf, _) = reference::filtered(m, s);
        prop_assert!(close(fll, rll, 1e-12) && close(super::log_likelihood(m, s), rll, 1e-12));
        for t in 0..f.nrows() {
            for j in 0..f.ncols() {
                prop_assert!(
                    close(f[(t, j)], rf[(t, j)], 1e-9),
                    "filtered({}, {}) {} against {}",
                    t,
                    j,
                    f[(t, j)],
                    rf[(t, j)]
                );
            }
        }
        Ok(())
    }

    /// A model of `k` emitting states and `silent` silent ones, each state
    /// with edges to a few others drawn from `seed`, groups and Bernoulli
    /// emissions of three features drawn too; group `g_n - 1` the end
    /// group when `ended`.
    fn random_model(k: usize, silent: usize, ended: bool, seed: u64) -> SparseHmm {
        let mut x = seed | 1;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        let n = k + silent;
        let g_n = 3;
        let mut edges = Vec::with_capacity(n);
        for i in 0..n {
            // Emitting states reach any state; silent ones a higher silent
            // state or an emitting one (no cycle among them).
            let mut row: Vec<(usize, f64)> = Vec::new();
            for j in (0..n).filter(|&j| i < k || j < k || j > i) {
                if next() < 0.5 {
                    row.push((j, 0.05 + next()));
                }
            }
            if row.is_empty() {
                row.push((if i < k { i } else { 0 }, 1.0));
            }
            let total: f64 = row.iter().map(|e| e.1).sum();
            edges.push(row.into_iter().map(|(j, p)| (j, p / total)).collect());
        }
        // Every group is some state's; the end group (2) only state k - 1's.
        let groups: Vec<Option<usize>> = (0..n)
            .map(|i| match i {
                _ if i >= k => None,
                _ if i == k - 1 => Some(2),
                _ if i < 2 => Some(i),
                _ => Some(usize::from(next() < 0.5)),
            })
            .collect();
        let mut start: Vec<f64> = (0..n).map(|i| if i < k { 0.1 + next() } else { 0.0 }).collect();
        let total: f64 = start.iter().sum();
        start.iter_mut().for_each(|p| *p /= total);
        let emission = Mat::from_fn(g_n, 3, |_, _| 0.02 + 0.96 * next());
        let m = SparseHmm::with_silent_states(start, edges, groups, emission).expect("a valid model");
        if ended { m.with_end_group(2).expect("group 2 is state k - 1's") } else { m }
    }

    /// A chain with a silent state and self-loops whose features are so
    /// informative that the likelihood leaves `f64`'s range within a few
    /// hundred frames: every quantity as the log-space reference's.
    #[test]
    fn a_long_sequence_beyond_f64_matches_the_log_space_recursions() {
        let edges = vec![
            vec![(0, 0.6), (1, 0.3), (3, 0.1)],
            vec![(1, 0.7), (2, 0.3)],
            vec![(2, 0.5), (0, 0.5)],
            vec![(2, 1.0)],
        ];
        let emission = Mat::from_fn(3, 6, |g, f| if (f + g) % 3 == 0 { 0.999 } else { 1e-3 });
        let m = SparseHmm::with_silent_states(
            vec![1.0, 0.0, 0.0, 0.0],
            edges,
            vec![Some(0), Some(1), Some(2), None],
            emission,
        )
        .expect("valid");
        let frames: Vec<u8> = (0..1500 * 6).map(|x| u8::from(((x / 6) * 7 + x % 6) % 5 < 2)).collect();
        let s = Sequence::new(6, frames).expect("binary");
        let (_, _, ll) = super::posterior(&m, &s);
        assert!(ll < -1500.0, "{ll}");
        agree(&m, &s).unwrap();
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 96, rng_seed: proptest::test_runner::RngSeed::Fixed(27), ..ProptestConfig::default() })]

        /// Random sparse models with and without silent and end states, on
        /// 0/1 frames and on frames with missing values (the family's
        /// log-likelihoods): the posterior of the log-space reference.
        #[test]
        fn random_models_match_the_log_space_recursions(
            k in 3usize..7,
            silent in 0usize..3,
            ended in any::<bool>(),
            len in 1usize..30,
            seed in any::<u64>(),
        ) {
            let m = random_model(k, silent, ended, seed);
            let mut x = seed ^ 0x9e37_79b9_7f4a_7c15;
            let frames: Vec<u8> = (0..len * 3).map(|_| { x = x.wrapping_mul(6364136223846793005).wrapping_add(1); u8::from(x >> 62 == 0) }).collect();
            let s = Sequence::new(3, frames.clone()).expect("binary");
            agree(&m, &s)?;
            let values = frames.iter().enumerate().map(|(u, &y)| if u % 5 == 2 { f64::NAN } else { f64::from(y) }).collect();
            agree(&m, &Recording::new(3, values).expect("values"))?;
        }
    }
}
