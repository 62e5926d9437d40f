//! The Viterbi recursion, arranged so that it vectorises.
//!
//! [`crate::reference::viterbi`] takes, for each state `j`, the best
//! predecessor `i` in a loop over `i` (a dependent chain of compares,
//! scalar). Here the loops are swapped: for each predecessor `i`, in
//! ascending order, every state `j` compares `delta_i + ln a_ij` with its
//! best so far, along a row of the transition logarithms (the model's row-major copy),
//! lane by lane. A candidate replaces the best only when strictly larger,
//! so each state keeps the first (lowest) best predecessor, as the reference
//! does; the candidates are the very same sums, so scores and paths are the
//! reference's to the bit (a proptest compares them, ties included).
//! Predecessors with `delta_i = -inf` cannot win and are skipped.

use crate::{BernoulliHmm, Sequence};

/// The most probable path of `seq` and `ln P(path, y)`; ties go to the
/// lowest state index.
#[inline(always)]
pub(crate) fn viterbi(model: &BernoulliHmm, seq: &Sequence) -> (Vec<usize>, f64) {
    let c = &model.cache;
    viterbi_from(&c.log_start, &c.log_transition_rows, seq.len(), |t, lb| model.log_emission_frame(seq.frame(t), lb))
}

/// The recursion of any model: log start probabilities `log_start`, log
/// transitions row-major in `rows` (`ln a_ij` at `i * K + j`), `t_len`
/// frames whose log-emissions `emit(t, out)` writes.
#[inline(always)]
pub(crate) fn viterbi_from(
    log_start: &[f64],
    rows: &[f64],
    t_len: usize,
    mut emit: impl FnMut(usize, &mut [f64]),
) -> (Vec<usize>, f64) {
    let k = log_start.len();
    let mut lb = vec![0.0; k];
    emit(0, &mut lb);
    let mut delta: Vec<f64> = log_start.iter().zip(&lb).map(|(s, b)| s + b).collect();
    let mut back = vec![0usize; t_len * k];
    let mut best = vec![0.0; k];
    for t in 1..t_len {
        best.fill(f64::NEG_INFINITY);
        let arg = &mut back[t * k..(t + 1) * k];
        for (i, (&d, row)) in delta.iter().zip(rows.chunks_exact(k)).enumerate() {
            if d == f64::NEG_INFINITY {
                continue;
            }
            for ((bj, aj), &l) in best.iter_mut().zip(arg.iter_mut()).zip(row) {
                let c = d + l;
                let take = c > *bj;
                *bj = if take { c } else { *bj };
                *aj = if take { i } else { *aj };
            }
        }
        emit(t, &mut lb);
        for ((dj, &bj), &l) in delta.iter_mut().zip(&best).zip(&lb) {
            *dj = bj + l;
        }
    }
    let (mut score, mut last) = (f64::NEG_INFINITY, 0);
    for (j, &d) in delta.iter().enumerate() {
        if d > score {
            score = d;
            last = j;
        }
    }
    let mut path = vec![0; t_len];
    path[t_len - 1] = last;
    for t in (1..t_len).rev() {
        path[t - 1] = back[t * k + path[t]];
    }
    (path, score)
}
