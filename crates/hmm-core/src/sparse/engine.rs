//! The scaled engine of the sparse model: forward and backward over a batch
//! of `n` equal-length sequences ("lanes"), edge by edge.
//!
//! # Layout
//! Per-state arrays of a step are `K x n`, state-major with the lanes
//! contiguous (`[j * n + i]`), so that the loop over one edge's lanes
//! vectorises; a whole pass stacks `T` of them (`[(t * K + j) * n + i]`).
//! Emission terms are kept per group (`[(t * G + g) * n + i]`).
//!
//! # Long batches of the E-step
//! A batch whose stacked arrays would hold more than [`BATCH_VALUES`]
//! values ([`em_tile_steps`]; only EM's E-step takes such batches, with the
//! lanes [`em_batch_size`] allows) is not kept whole: its forward pass
//! ([`forward_checkpoints`]) keeps the normalisers, the flags and, per tile
//! of steps, the forward variables and support of the tile's last step (a
//! checkpoint); [`backward_tiles`] takes the tiles last to first, computes
//! each one's forward variables, supports and silent masses again from the
//! checkpoint before it (the same operations on the same inputs, so the
//! same bits), runs the backward recursion over it and hands its smoothed
//! marginals and edge terms to the caller, who sums EM's statistics from
//! them. So a long batch keeps as many lanes as a short one, its per-step
//! arrays stay within a tile, and the cost is a second forward recursion.
//!
//! # Silent states
//! Between the frames `t - 1` and `t`, mass passes through the silent
//! states (numbered after the emitting ones, edges between them going to
//! higher indices): the prediction of step `t` is first scattered from the
//! support of `t - 1`, then from each silent state it reached, in index
//! order, before the emission terms apply. The mass that passed through a
//! silent state `s` (in the scale of `alpha_t-1`) is kept as `sigma_t(s)`;
//! backward, `G_t(s) = sum_j a_sj G_t(j)` is computed from the highest
//! silent index down before `u = A G_t`, and the edge counts out of a
//! silent state are `sigma_t(s) a_sj h_t(j)`.
//!
//! # Sequences of different lengths
//! A batch may hold sequences of different lengths `T_i`; it runs for the
//! longest, `T`. Past its end a lane's emission terms are 1 (no evidence)
//! and nothing it computes there is used: its likelihood sums `t < T_i`
//! only, its backward variables are set to exactly 1 at `T_i - 1` (as a
//! sequence of its own would start them), and its smoothed marginals and
//! edge terms past the end are 0, so every lane gets the bits it would get
//! alone, and statistics summed over the batch leave the padding out.
//!
//! # Numerics
//! As in the dense engine (`crate::engine`): emission terms are shifted by
//! the frame's largest group log-emission, forward variables are
//! renormalised every step, backward variables are rescaled to a row
//! maximum of 1 every step, and masses below [`TINY`] are rounded to zero.
//! In rows whose total likelihood-ratio spread exceeds [`SAFE_SPREAD`]
//! ("strict" rows), a positive mass rounded away is watched. A forward loss
//! at `t0` is harmless if `-sum_{s >= t0} ln c_s` stays within
//! [`SAFE_GROWTH`] (the dense engine's bound, which grows with the length),
//! or if the row's *shadow* proves it: from the first loss on, every
//! rounded-away mass enters an upper bound of its own (`Shadow`: each at
//! 2.2e-308, carried forward by the same recursion with the kept
//! normalisers, its entries rounded up, never down), and at the row's last
//! step, where the backward variables are 1, the shadow's total bounds the
//! posterior weight of every path through a rounded-away mass; the row
//! passes if that is below `e^-108` (1e-47). Only rows that neither bound
//! clears are flagged; on long sequences the shadow clears almost all,
//! for the cost of a second forward recursion over the states it reaches.
//! A backward loss flags the row when `z_t = sum_j alpha_tj beta_tj`
//! falls below `e^-600`. The proof that kept masses stay below 1e-47 of the
//! posterior is the dense engine's: it uses only that transitions preserve
//! mass and that emission terms are at most 1, never the density of the
//! transition matrix. Flagged rows are recomputed by the caller, exactly
//! (`sparse::exact`: the log-space recursions in numbers of wide range).

use faer::Mat;

use crate::engine::{SAFE_GROWTH, SAFE_SPREAD, TINY};
use crate::scratch::Buf;
use crate::sparse::{SparseHmm, shift_and_scale};
use crate::{Frames, sparse};

/// `e^-SAFE_GROWTH`.
const Z_SAFE: f64 = 2.66e-261;

/// Most `f64` values of one stacked `T x K x n` array (128 MiB): the batch
/// size is chosen so that a batch stays within it (at least one sequence).
/// A batch holds three such arrays (forward variables, smoothed marginals,
/// edge terms); the per-step work of a state is shared by the batch's lanes,
/// so long sequences need as many lanes as the memory allows.
const BATCH_VALUES: usize = 1 << 24;

/// Most sequences per batch.
const BATCH_MAX: usize = 64;

/// Sequences per batch whose longest has `t_len` frames, for `model`: fixed
/// by the model's size and the length alone, so results never depend on
/// the thread count.
pub(crate) fn batch_size(model: &SparseHmm, t_len: usize) -> usize {
    (BATCH_VALUES / (t_len.max(1) * model.n_states().max(model.n_groups()))).clamp(1, BATCH_MAX)
}

/// Values of one `steps x K x n` array of a tile of an E-step batch not
/// kept whole (8 MiB; only the rows of each step's support are touched).
const TILE_VALUES: usize = 1 << 20;

/// Fewest steps of such a tile.
const TILE_MIN_STEPS: usize = 8;

/// Fewest lanes of an E-step batch kept whole: with fewer, the batch is
/// made of tiles instead (a second forward recursion, but more lanes).
/// At 1,177 frames and 1,123 states, 12 lanes kept whole cost a third less
/// per frame than 20 in tiles; at 1,958 frames, 7 lanes kept whole cost
/// more than 20 in tiles (docs/PERFORMANCE.md).
const EM_WHOLE_LANES: usize = 8;

/// Sequences per batch of EM's E-step whose longest has `t_len` frames:
/// [`batch_size`]'s, kept whole, when that is at least [`EM_WHOLE_LANES`];
/// otherwise a batch of tiles ([`em_tile_steps`]) that keeps its emission
/// terms (`T x G x n`) and normalisers whole but its forward variables at
/// checkpoints only, its lanes bounded by the emission terms and by tiles
/// of at least [`TILE_MIN_STEPS`] steps. Fixed by the sizes alone.
pub(crate) fn em_batch_size(model: &SparseHmm, t_len: usize) -> usize {
    let whole = batch_size(model, t_len);
    if whole >= EM_WHOLE_LANES {
        return whole;
    }
    let (t, g, k) = (t_len.max(1), model.n_groups().max(1), model.n_states().max(model.n_groups()).max(1));
    let frames = BATCH_VALUES / (t * g);
    let tiles = BATCH_VALUES / (TILE_MIN_STEPS * k);
    frames.min(tiles).max(whole).clamp(1, BATCH_MAX)
}

/// Steps per tile of an E-step batch of `n` lanes whose longest sequence
/// has `t_len` steps: `None` when the batch is kept whole (at most
/// [`BATCH_VALUES`] values per stacked array, as with [`batch_size`]).
pub(crate) fn em_tile_steps(model: &SparseHmm, n: usize, t_len: usize) -> Option<usize> {
    let step = model.n_states().max(model.n_groups()).max(1) * n.max(1);
    (t_len * step > BATCH_VALUES).then(|| (TILE_VALUES / step).max(TILE_MIN_STEPS))
}

/// Emission terms of a batch.
#[derive(Debug)]
pub(crate) struct Emissions {
    pub(crate) n: usize,
    /// The longest sequence of the batch.
    pub(crate) t_len: usize,
    /// Each lane's length.
    pub(crate) lens: Vec<usize>,
    /// `exp(l_tg - m_t)`, `[(t * G + g) * n + i]`.
    pub(crate) bg: Buf,
    /// `m_t`, `[t * n + i]`.
    pub(crate) shift: Buf,
    pub(crate) bad: Vec<bool>,
    pub(crate) strict: Vec<bool>,
}

/// With end states ([`SparseHmm::with_end_group`]) each lane has one step
/// more than its frames: on every frame the end group's term is 0 (it
/// emits no frame), and on the step after the last frame it is the only
/// group's, 1 (the sequence ends by entering an end state). Every
/// recursion then runs unchanged over `len + 1` steps.
#[inline(always)]
pub(crate) fn emissions<S: Frames>(model: &SparseHmm, seqs: &[&S]) -> Emissions {
    let n = seqs.len();
    let end = model.structure.end_group.map(|g| g as usize);
    let lens: Vec<usize> = seqs.iter().map(|s| s.len() + usize::from(end.is_some())).collect();
    let t_len = lens.iter().copied().max().unwrap_or(0);
    let (g_n, f) = (model.n_groups(), model.n_features());
    let c = &model.cache;
    let mut bg = Buf::overwritten(t_len * g_n * n);
    let mut shift = Buf::overwritten(t_len * n);
    let mut bad = vec![false; n];
    let mut total = vec![0.0f64; n];
    let mut row = vec![0.0; g_n];
    let mut log_probs = Mat::zeros(0, 0);
    for (i, s) in seqs.iter().enumerate() {
        // 0/1 frames of Bernoulli emissions: the pattern table or the sums
        // of logarithms; any other family (missing values marginalised):
        // its log-likelihoods, all frames at once.
        let binary = s.binary().filter(|_| c.bernoulli);
        if binary.is_none() {
            model.emission.log_probs(s.values().as_ref(), &mut log_probs);
        }
        for t in 0..s.len() {
            let (m, spread, b) = match (binary, &c.table) {
                (Some(seq), Some(table)) => {
                    let code = seq.frame(t).iter().enumerate().fold(0usize, |a, (ff, &y)| a | usize::from(y) << ff);
                    row.copy_from_slice(&table.b[code * g_n..(code + 1) * g_n]);
                    (table.shift[code], table.spread[code], table.bad[code])
                }
                (Some(seq), None) => {
                    sparse::group_log_emissions(&c.log_p, &c.log_q, f, seq.frame(t), &mut row);
                    shift_and_scale(&mut row)
                }
                (None, _) => {
                    for (g, r) in row.iter_mut().enumerate() {
                        *r = log_probs[(t, g)];
                    }
                    shift_and_scale(&mut row)
                }
            };
            shift[t * n + i] = m;
            total[i] += spread;
            bad[i] |= b;
            if let Some(e) = end {
                row[e] = 0.0;
            }
            for (g, &v) in row.iter().enumerate() {
                bg[(t * g_n + g) * n + i] = v;
            }
        }
        let mut past = s.len();
        if let Some(e) = end {
            // The step after the last frame: only an end state takes it.
            shift[past * n + i] = 0.0;
            for g in 0..g_n {
                bg[(past * g_n + g) * n + i] = f64::from(u8::from(g == e));
            }
            past += 1;
        }
        // Past the end: no evidence.
        for t in past..t_len {
            shift[t * n + i] = 0.0;
            for g in 0..g_n {
                bg[(t * g_n + g) * n + i] = 1.0;
            }
        }
    }
    let strict = total.iter().map(|&s| s.is_nan() || s > SAFE_SPREAD).collect();
    Emissions { n, t_len, lens, bg, shift, bad, strict }
}

/// Forward pass of a batch.
#[derive(Debug)]
pub(crate) struct Forward {
    /// Filtered marginals, `[(t * K + j) * n + i]`; 0 outside the support
    /// ([`forward`]) or undefined there ([`forward_on_support`]).
    pub(crate) alpha: Buf,
    /// The states some lane can be in at each step (sorted): every other
    /// entry of that step is 0 in every lane.
    pub(crate) support: Vec<Vec<u32>>,
    /// The mass that passed through each silent state between `t - 1` and
    /// `t`, in the scale of `alpha_t-1`: `[(t * S + s - E) * n + i]` for `S`
    /// silent states after `E` emitting ones; only on `silent_support[t]`.
    pub(crate) sigma: Buf,
    /// The silent states some lane passed through between `t - 1` and `t`
    /// (sorted; empty at `t = 0` and without silent states).
    pub(crate) silent_support: Vec<Vec<u32>>,
    pub(crate) loglik: Vec<f64>,
    pub(crate) bad: Vec<bool>,
    /// Steps per tile: `t_len` for a pass that keeps every step (one tile).
    pub(crate) tile_steps: usize,
    /// Of a pass that keeps checkpoints only ([`forward_checkpoints`]; the
    /// arrays above are then empty): each tile's last forward variables
    /// (`K x n`, defined on its support) and support, in tile order.
    pub(crate) checkpoints: Vec<(Buf, Vec<u32>)>,
}

/// Replaces every value by its inverse; a value that is not a positive
/// normal number becomes 0 and flags its row.
#[inline(always)]
fn invert_or_flag(values: &mut [f64], bad: &mut [bool]) {
    for (v, bd) in values.iter_mut().zip(bad.iter_mut()) {
        if v.is_normal() && *v > 0.0 && v.is_finite() {
            *v = 1.0 / *v;
        } else {
            *bd = true;
            *v = 0.0;
        }
    }
}

/// A set of states as a bitmap, listed in increasing order.
#[derive(Debug, Clone)]
pub(crate) struct Marks(Vec<u64>);

impl Marks {
    pub(crate) fn new(k: usize) -> Self {
        Self(vec![0; k.div_ceil(64)])
    }

    /// The successors of the states of `from` (sorted), the marks cleared.
    #[inline(always)]
    fn successors(&mut self, model: &SparseHmm, from: &[u32]) -> Vec<u32> {
        let s = &model.structure;
        for &i in from {
            for &j in &s.dest[s.row_ptr[i as usize]..s.row_ptr[i as usize + 1]] {
                self.0[j as usize >> 6] |= 1 << (j & 63);
            }
        }
        let mut out = Vec::new();
        for (w, word) in self.0.iter_mut().enumerate() {
            let mut x = std::mem::take(word);
            while x != 0 {
                out.push((w as u32) << 6 | x.trailing_zeros());
                x &= x - 1;
            }
        }
        out
    }
}

/// One forward step of `n` lanes into `cur` (`K x n`, 0 outside the
/// returned support on entry and on exit): the prediction `prev A` (from
/// the states `prev_support`, or the start distribution when `prev` is
/// `None`) goes to `pred` (on the successors only), then
/// `cur = normalise(pred .* b)`, normalisers to `c`. Returns the states
/// some lane can be in. In strict lanes, `lost[i]` is set when a positive
/// mass is rounded away; lanes without a usable normaliser are flagged in
/// `bad`.
///
/// Every sum runs over states in increasing order and skips only exact
/// zeros, so a lane gets the same bits whatever the other lanes are.
///
/// With silent states, `silent` receives the mass that passed through each
/// of them (`[(s - E) * n + i]`, `E` the emitting states; only on the
/// listed ones) and the list of those reached, in increasing order.
///
/// With `dropped`, the states at which some strict lane lost a mass are
/// listed (in increasing order) and, at those states only, the mask
/// (`K x n`) is 1 in the lanes that lost it and 0 in the others.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn forward_step(
    model: &SparseHmm,
    prev: Option<(&[f64], &[u32])>,
    bg: &[f64],
    pred: &mut [f64],
    cur: &mut [f64],
    c: &mut [f64],
    strict: &[bool],
    lost: &mut [bool],
    bad: &mut [bool],
    marks: &mut Marks,
    silent: Option<(&mut [f64], &mut Vec<u32>)>,
    mut dropped: Option<(&mut [f64], &mut Vec<u32>)>,
) -> Vec<u32> {
    let s = &model.structure;
    let n = c.len();
    let targets = match prev {
        None => {
            let t = model.cache.start_support.clone();
            for &j in &t {
                pred[j as usize * n..(j as usize + 1) * n].fill(model.start()[j as usize]);
            }
            t
        }
        Some((prev, from)) => {
            let t = marks.successors(model, from);
            for &j in &t {
                pred[j as usize * n..(j as usize + 1) * n].fill(0.0);
            }
            // Scattered from the sources in increasing order: each state's
            // prediction adds its incoming terms by increasing source.
            for &i in from {
                let i = i as usize;
                let r = s.row_ptr[i]..s.row_ptr[i + 1];
                if n == 1 {
                    let v = prev[i];
                    for (&j, &p) in s.dest[r.clone()].iter().zip(&model.prob[r]) {
                        pred[j as usize] += v * p;
                    }
                } else {
                    let src = &prev[i * n..(i + 1) * n];
                    for (&j, &p) in s.dest[r.clone()].iter().zip(&model.prob[r]) {
                        let j = j as usize;
                        for (a, &v) in pred[j * n..(j + 1) * n].iter_mut().zip(src) {
                            *a += v * p;
                        }
                    }
                }
            }
            match silent {
                Some((sigma, reached)) if s.has_silent() => silent_pass(model, t, pred, n, marks, sigma, reached),
                _ => t,
            }
        }
    };
    c.fill(0.0);
    for &j in &targets {
        let j = j as usize;
        let g = s.group[j] as usize;
        let b = &bg[g * n..(g + 1) * n];
        let r = j * n..(j + 1) * n;
        for (((cv, &pv), &bv), cs) in cur[r.clone()].iter_mut().zip(&pred[r]).zip(b).zip(c.iter_mut()) {
            let x = pv * bv;
            *cv = x;
            *cs += x;
        }
    }
    let mut inv = Buf::overwritten(n);
    inv.copy_from_slice(c);
    invert_or_flag(&mut inv, bad);
    let any_strict = strict.iter().any(|&st| st);
    // Branch-free, so that it vectorises: `seen[i]` becomes 1 where a
    // positive mass is rounded away.
    let mut seen = Buf::filled(if any_strict { n } else { 0 }, 0.0);
    let mut here = Buf::overwritten(if any_strict { n } else { 0 });
    if let Some((_, list)) = dropped.as_mut() {
        list.clear();
    }
    let mut support = Vec::with_capacity(targets.len());
    // Whether a lane keeps a positive mass (or loses one) is or-ed as a
    // byte: an `f64::max` reduction would be kept in order, one lane at a
    // time, and not vectorise.
    for &j in &targets {
        let ju = j as usize;
        let r = ju * n..(ju + 1) * n;
        let mut any = 0u8;
        if any_strict {
            let g = s.group[ju] as usize;
            let b = &bg[g * n..(g + 1) * n];
            let mut lost_any = 0u8;
            for (((((v, &pv), &bv), &m), l), h) in cur[r.clone()]
                .iter_mut()
                .zip(&pred[r.clone()])
                .zip(b)
                .zip(inv.iter())
                .zip(seen.iter_mut())
                .zip(here.iter_mut())
            {
                let x = *v * m;
                let small = x < TINY;
                let lost = small && pv > 0.0 && bv > 0.0;
                *h = if lost { 1.0 } else { 0.0 };
                *l = l.max(*h);
                lost_any |= u8::from(lost);
                *v = if small { 0.0 } else { x };
                any |= u8::from(*v > 0.0);
            }
            if let Some((mask, list)) = dropped.as_mut()
                && lost_any > 0
            {
                for ((mk, &h), &st) in mask[r].iter_mut().zip(here.iter()).zip(strict) {
                    *mk = if st { h } else { 0.0 };
                }
                list.push(j);
            }
        } else {
            for (v, &m) in cur[r].iter_mut().zip(inv.iter()) {
                let x = *v * m;
                *v = if x < TINY { 0.0 } else { x };
                any |= u8::from(*v > 0.0);
            }
        }
        if any > 0 {
            support.push(j);
        }
    }
    if any_strict {
        for ((l, &sn), &st) in lost.iter_mut().zip(seen.iter()).zip(strict) {
            if st && sn > 0.0 {
                *l = true;
            }
        }
    }
    support
}

/// The silent part of a forward step: `targets` (sorted) are the states
/// the emitting support scattered `pred` into; each silent one, in index
/// order, scatters its mass on (zeroing a new target before it receives
/// anything). Returns the emitting targets, sorted; the silent ones
/// reached go to `reached` and their masses to `sigma`.
#[inline(always)]
fn silent_pass(
    model: &SparseHmm,
    targets: Vec<u32>,
    pred: &mut [f64],
    n: usize,
    marks: &mut Marks,
    sigma: &mut [f64],
    reached: &mut Vec<u32>,
) -> Vec<u32> {
    let s = &model.structure;
    let e_n = s.n_emitting;
    let split = targets.partition_point(|&j| (j as usize) < e_n);
    for &j in &targets {
        marks.0[j as usize >> 6] |= 1 << (j & 63);
    }
    let mut emitting: Vec<u32> = targets[..split].to_vec();
    reached.clear();
    let mut w = e_n >> 6;
    while w < marks.0.len() {
        // The silent states of this word, in increasing order; a silent
        // target added in the same word lies above the current bit.
        let below = if w == e_n >> 6 { (1u64 << (e_n & 63)) - 1 } else { 0 };
        let mut x = marks.0[w] & !below;
        while x != 0 {
            let b = x.trailing_zeros();
            x &= x - 1;
            let i = (w << 6) | b as usize;
            reached.push(i as u32);
            let rel = (i - e_n) * n..(i - e_n + 1) * n;
            sigma[rel.clone()].copy_from_slice(&pred[i * n..(i + 1) * n]);
            let r = s.row_ptr[i]..s.row_ptr[i + 1];
            for (&j, &p) in s.dest[r.clone()].iter().zip(&model.prob[r]) {
                let ju = j as usize;
                let bit = 1u64 << (j & 63);
                let new = marks.0[ju >> 6] & bit == 0;
                marks.0[ju >> 6] |= bit;
                let dst = &mut pred[ju * n..(ju + 1) * n];
                if new {
                    dst.fill(0.0);
                    if ju < e_n {
                        emitting.push(j);
                    } else if ju >> 6 == w {
                        x |= bit;
                    }
                }
                for (a, &v) in dst.iter_mut().zip(&sigma[rel.clone()]) {
                    *a += v * p;
                }
            }
        }
        w += 1;
    }
    for &j in emitting.iter().chain(reached.iter()) {
        marks.0[j as usize >> 6] &= !(1 << (j & 63));
    }
    emitting.sort_unstable();
    emitting
}

/// `ln` of the most posterior weight that the paths through rounded-away
/// forward masses may carry, `e^-108` (below 1e-47, the bound of the
/// dense engine's check).
const LN_SHADOW_SAFE: f64 = -108.0;

/// The floor of the shadow's normalised entries: far above the subnormal
/// range, far below anything that counts (`K` of them add at most `K` x
/// 1e-200 to its total).
const SHADOW_FLOOR: f64 = 1e-200;

/// The shadow of a forward pass: an upper bound, state by state, on the
/// forward mass of the paths that went through a rounded-away mass (in the
/// scale of the kept, normalised forward variables). Every mass rounded
/// away at step `t` is below [`TINY`], so each enters at `TINY`; the shadow
/// then follows the forward recursion `shadow_t = (shadow_t-1 A) .* b_t /
/// c_t` (through the silent states, with the kept pass's normalisers `c_t`),
/// kept as normalised entries `norm` and a log scale `ls` per lane, every
/// entry reached rounded up to at least [`SHADOW_FLOOR`] (so it never
/// underflows and stays an upper bound). The true forward variables are the
/// kept ones plus the rounded-away part, and at a lane's last step the
/// backward variables are 1, so the total shadow there, `e^ls sum norm`,
/// bounds the posterior weight of every path through a rounded-away mass.
struct Shadow {
    norm: Buf,
    next: Buf,
    pred: Buf,
    sigma: Buf,
    reached: Vec<u32>,
    support: Vec<u32>,
    /// Per lane; `-inf`: no shadow yet.
    ls: Vec<f64>,
}

impl Shadow {
    fn new(model: &SparseHmm, n: usize) -> Self {
        let (k, e_n) = (model.n_states(), model.structure.n_emitting);
        Self {
            norm: Buf::filled(k * n, 0.0),
            next: Buf::filled(k * n, 0.0),
            pred: Buf::overwritten(k * n),
            sigma: Buf::overwritten((k - e_n) * n),
            reached: Vec::new(),
            support: Vec::new(),
            ls: vec![f64::NEG_INFINITY; n],
        }
    }

    /// One step: the shadow of step `t - 1` goes forward (emission terms
    /// `bg`, the kept normalisers `c`), then each lane's masses rounded
    /// away at `t` (`dropped` states, `mask` lanes) join it at [`TINY`].
    #[inline(always)]
    fn step(&mut self, model: &SparseHmm, bg: &[f64], c: &[f64], dropped: &[u32], mask: &[f64], marks: &mut Marks) {
        let st = &model.structure;
        let n = c.len();
        if self.support.is_empty() && dropped.is_empty() {
            return;
        }
        let targets = if self.support.is_empty() {
            Vec::new()
        } else {
            let t = marks.successors(model, &self.support);
            for &j in &t {
                self.pred[j as usize * n..(j as usize + 1) * n].fill(0.0);
            }
            for &i in &self.support {
                let i = i as usize;
                let src = &self.norm[i * n..(i + 1) * n];
                for e in st.row_ptr[i]..st.row_ptr[i + 1] {
                    let (j, p) = (st.dest[e] as usize, model.prob[e]);
                    for (a, &v) in self.pred[j * n..(j + 1) * n].iter_mut().zip(src) {
                        *a += v * p;
                    }
                }
            }
            if st.has_silent() {
                silent_pass(model, t, &mut self.pred, n, marks, &mut self.sigma, &mut self.reached)
            } else {
                t
            }
        };
        // Every lane's scale: the larger of what it carries forward and a
        // new loss, so that neither factor overflows.
        let mut lost_lane = vec![0.0f64; n];
        for &j in dropped {
            for (l, &m) in lost_lane.iter_mut().zip(&mask[j as usize * n..(j as usize + 1) * n]) {
                *l = l.max(m);
            }
        }
        let ln_tiny = TINY.ln();
        let mut f_old = vec![0.0; n];
        let mut f_new = vec![0.0; n];
        let mut scale = vec![f64::NEG_INFINITY; n];
        for i in 0..n {
            let old = self.ls[i] - c[i].ln();
            let new = if lost_lane[i] > 0.0 { ln_tiny } else { f64::NEG_INFINITY };
            let r = old.max(new);
            scale[i] = r;
            if r > f64::NEG_INFINITY {
                f_old[i] = (old - r).exp();
                f_new[i] = (new - r).exp();
            }
        }
        // The new support: the targets and the states that lost a mass.
        let mut all: Vec<u32> = targets.iter().chain(dropped).copied().collect();
        all.sort_unstable();
        all.dedup();
        for &j in &all {
            self.next[j as usize * n..(j as usize + 1) * n].fill(0.0);
        }
        for &j in &targets {
            let ju = j as usize;
            let r = ju * n..(ju + 1) * n;
            let g = st.group[ju] as usize;
            let b = &bg[g * n..(g + 1) * n];
            for (((v, &pv), &bv), &fo) in self.next[r.clone()].iter_mut().zip(&self.pred[r]).zip(b).zip(&f_old) {
                *v = pv * bv * fo;
            }
        }
        for &j in dropped {
            let r = j as usize * n..(j as usize + 1) * n;
            for ((v, &m), &fnw) in self.next[r.clone()].iter_mut().zip(&mask[r]).zip(&f_new) {
                *v += m * fnw;
            }
        }
        let mut sum = vec![0.0f64; n];
        for &j in &all {
            for (sm, &v) in sum.iter_mut().zip(&self.next[j as usize * n..(j as usize + 1) * n]) {
                *sm += v;
            }
        }
        // Normalise, and round every entry of a lane that has a shadow up
        // to the floor (an upper bound that never underflows). Rounding in
        // the sums is covered by a relative margin of 2^-46 per step.
        for i in 0..n {
            self.ls[i] = if sum[i] > 0.0 && scale[i] > f64::NEG_INFINITY {
                scale[i] + sum[i].ln() + 64.0 * f64::EPSILON
            } else {
                f64::NEG_INFINITY
            };
            sum[i] = if self.ls[i] > f64::NEG_INFINITY { 1.0 / sum[i] } else { 0.0 };
        }
        for &j in &all {
            let r = j as usize * n..(j as usize + 1) * n;
            for (v, &inv) in self.next[r].iter_mut().zip(&sum) {
                *v = if inv > 0.0 { (*v * inv).max(SHADOW_FLOOR) } else { 0.0 };
            }
        }
        // Entries off the support are never read.
        std::mem::swap(&mut self.norm, &mut self.next);
        self.support = all;
    }

    /// `ln` of the bound on the posterior weight of the rounded-away paths
    /// of each lane, at its current step.
    fn ln_total(&self, n: usize) -> Vec<f64> {
        let mut sum = vec![0.0f64; n];
        for &j in &self.support {
            for (sm, &v) in sum.iter_mut().zip(&self.norm[j as usize * n..(j as usize + 1) * n]) {
                *sm += v;
            }
        }
        self.ls.iter().zip(&sum).map(|(&l, &s)| if s > 0.0 { l + s.ln() } else { f64::NEG_INFINITY }).collect()
    }
}

/// The forward pass, its variables 0 outside the support (the public
/// outputs read every state).
#[inline(always)]
pub(crate) fn forward(model: &SparseHmm, em: &Emissions) -> Forward {
    forward_inner(model, em, true, None)
}

/// The forward pass whose variables are defined on the support only (the
/// rest of the stacked array is left as the scratch buffer held it): for
/// the E-step, which reads nothing else.
#[inline(always)]
pub(crate) fn forward_on_support(model: &SparseHmm, em: &Emissions) -> Forward {
    forward_inner(model, em, false, None)
}

/// The forward pass of a batch of [`em_tile_steps`]-step tiles that keeps
/// each tile's last step only (a checkpoint), the normalisers, the
/// likelihoods and the flags: [`backward_tiles`] computes each tile's
/// forward variables again from the checkpoint before it.
#[inline(always)]
pub(crate) fn forward_checkpoints(model: &SparseHmm, em: &Emissions, tile_steps: usize) -> Forward {
    forward_inner(model, em, false, Some(tile_steps.max(1)))
}

#[inline(always)]
fn forward_inner(model: &SparseHmm, em: &Emissions, dense: bool, tiles: Option<usize>) -> Forward {
    let (n, t_len, k, g_n) = (em.n, em.t_len, model.n_states(), model.n_groups());
    let step = k * n;
    // With checkpoints, two steps in turn (`t % 2`) and one step's silent
    // masses; the supports of the step before and of each tile's last.
    let kept = if tiles.is_some() { 2.min(t_len) } else { t_len };
    let mut alpha = if dense { Buf::filled(kept * step, 0.0) } else { Buf::overwritten(kept * step) };
    let mut checkpoints: Vec<(Buf, Vec<u32>)> = Vec::new();
    let mut c = Buf::overwritten(t_len * n);
    let mut bad = em.bad.clone();
    let mut pred = Buf::overwritten(step);
    let mut lost = vec![false; n];
    let mut first_loss = vec![t_len; n];
    let mut marks = Marks::new(k);
    let mut support: Vec<Vec<u32>> = Vec::with_capacity(kept);
    let s_n = k - model.structure.n_emitting;
    let mut sigma = Buf::overwritten(if tiles.is_some() { s_n * n } else { t_len * s_n * n });
    let mut silent_support: Vec<Vec<u32>> = Vec::with_capacity(kept);
    let any_strict = em.strict.iter().any(|&st| st);
    let mut shadow = any_strict.then(|| Shadow::new(model, n));
    let mut mask = Buf::overwritten(if any_strict { step } else { 0 });
    let mut dropped: Vec<u32> = Vec::new();
    let mut shadow_end = vec![f64::NEG_INFINITY; n];
    for t in 0..t_len {
        // Where step `t` goes in the kept arrays.
        let at = if tiles.is_some() { t % 2 } else { t };
        let sig = if tiles.is_some() { 0 } else { t };
        let (prev, cur) = if at == 0 {
            let (cur, rest) = alpha.split_at_mut(step);
            (rest.get(..step).filter(|_| t > 0), cur)
        } else {
            let (done, rest) = alpha.split_at_mut(at * step);
            (Some(&done[(at - 1) * step..]), &mut rest[..step])
        };
        let prev_support = if tiles.is_some() { support.last() } else { t.checked_sub(1).map(|u| &support[u]) };
        let prev = prev.map(|p| (p, prev_support.expect("a step before").as_slice()));
        let mut reached = Vec::new();
        let st = forward_step(
            model,
            prev,
            &em.bg[t * g_n * n..(t + 1) * g_n * n],
            &mut pred,
            cur,
            &mut c[t * n..(t + 1) * n],
            &em.strict,
            &mut lost,
            &mut bad,
            &mut marks,
            Some((&mut sigma[sig * s_n * n..(sig + 1) * s_n * n], &mut reached)),
            shadow.is_some().then_some((&mut mask[..], &mut dropped)),
        );
        match tiles {
            Some(steps) => {
                if (t + 1) % steps == 0 || t + 1 == t_len {
                    let mut kept = Buf::overwritten(step);
                    kept.copy_from_slice(&alpha[at * step..(at + 1) * step]);
                    checkpoints.push((kept, st.clone()));
                }
                support.clear();
                support.push(st);
            }
            None => {
                support.push(st);
                silent_support.push(reached);
            }
        }
        if let Some(sh) = shadow.as_mut() {
            sh.step(model, &em.bg[t * g_n * n..(t + 1) * g_n * n], &c[t * n..(t + 1) * n], &dropped, &mask, &mut marks);
            if em.lens.iter().any(|&len| len == t + 1) && !sh.support.is_empty() {
                let total = sh.ln_total(n);
                for ((e, &len), &v) in shadow_end.iter_mut().zip(&em.lens).zip(&total) {
                    if len == t + 1 {
                        *e = v;
                    }
                }
            }
        }
        for ((fl, l), &len) in first_loss.iter_mut().zip(lost.iter_mut()).zip(&em.lens) {
            if *l && *fl == t_len && t < len {
                *fl = t;
            }
            *l = false;
        }
    }
    let mut loglik = vec![0.0; n];
    for (i, (ll, &len)) in loglik.iter_mut().zip(&em.lens).enumerate() {
        for t in 0..len {
            *ll += c[t * n + i].ln() + em.shift[t * n + i];
        }
    }
    // A lane with a rounded-away mass passes if either bound proves it
    // harmless: its growth `-sum_{s >= t0} ln c_s` (module docs), or its
    // shadow at its last step.
    for (i, (&t0, &len)) in first_loss.iter().zip(&em.lens).enumerate() {
        if t0 < len && !bad[i] {
            let growth: f64 = (t0..len).map(|s| -c[s * n + i].ln()).sum();
            let crude = growth.is_nan() || growth > SAFE_GROWTH;
            // (A NaN shadow clears nothing.)
            let cleared = shadow_end[i] <= LN_SHADOW_SAFE;
            bad[i] = crude && !cleared;
        }
    }
    if tiles.is_some() {
        (alpha, sigma, support) = (Buf::overwritten(0), Buf::overwritten(0), Vec::new());
    }
    let tile_steps = tiles.unwrap_or(t_len).max(1);
    Forward { alpha, support, sigma, silent_support, loglik, bad, tile_steps, checkpoints }
}

/// Backward pass of a batch.
#[derive(Debug)]
pub(crate) struct Backward {
    /// Smoothed marginals, `[(t * K + j) * n + i]`; 0 outside the support
    /// ([`backward`]) or undefined there ([`backward_on_support`]).
    pub(crate) gamma: Buf,
    /// `h_t = b_t .* beta_t / z'_t` (block 0 unused), so that the expected
    /// count of edge `i -> j` between `t - 1` and `t` is
    /// `alpha_t-1,i p_ij h_tj`; they sum to 1 over the edges. 0 outside the
    /// support.
    pub(crate) h: Buf,
    pub(crate) bad: Vec<bool>,
}

/// Backward variables are needed, and computed, only where the forward
/// variables are not 0 (the support): elsewhere the smoothed marginals
/// and every edge term are 0 whatever they are. (A forward mass rounded
/// away is thereby left out of the backward pass too: the paths through
/// it carry at most `TINY / z_t` of the posterior, the bound the flush
/// itself is held to.)
#[inline(always)]
pub(crate) fn backward(model: &SparseHmm, em: &Emissions, fw: &Forward) -> Backward {
    backward_inner(model, em, fw, true)
}

/// The backward pass whose smoothed marginals are defined on the support
/// only (as [`forward_on_support`]). The edge terms `h` are defined, in
/// either pass, on the rows of each step's support and silent states
/// passed through, which are the rows [`edge_counts`] reads.
#[inline(always)]
pub(crate) fn backward_on_support(model: &SparseHmm, em: &Emissions, fw: &Forward) -> Backward {
    backward_inner(model, em, fw, false)
}

#[inline(always)]
fn backward_inner(model: &SparseHmm, em: &Emissions, fw: &Forward, dense: bool) -> Backward {
    let (n, t_len, step) = (em.n, em.t_len, model.n_states() * em.n);
    let mut gamma = if dense { Buf::filled(t_len * step, 0.0) } else { Buf::overwritten(t_len * step) };
    // Defined at step `t` on the rows `support[t]` and `silent_support[t]`
    // only, which are all that `edge_counts` reads of it.
    let mut h = Buf::overwritten(t_len * step);
    let mut state = BackState::new(model, fw, n);
    backward_span(model, em, &Span::whole(fw, t_len), &mut state, &mut gamma, &mut h);
    Backward { gamma, h, bad: state.bad }
}

/// The forward pass's values over the steps `t0..t1` of a batch (arrays
/// indexed from `t0`), and the forward variables and support of step
/// `t0 - 1` (for `t0 > 0`).
pub(crate) struct Span<'a> {
    pub(crate) t0: usize,
    pub(crate) t1: usize,
    alpha: &'a [f64],
    support: &'a [Vec<u32>],
    sigma: &'a [f64],
    silent_support: &'a [Vec<u32>],
    before: Option<(&'a [f64], &'a [u32])>,
}

impl<'a> Span<'a> {
    /// Every step of a pass that kept them all.
    fn whole(fw: &'a Forward, t_len: usize) -> Self {
        Span {
            t0: 0,
            t1: t_len,
            alpha: &fw.alpha,
            support: &fw.support,
            sigma: &fw.sigma,
            silent_support: &fw.silent_support,
            before: None,
        }
    }

    #[inline(always)]
    fn alpha(&self, t: usize, step: usize) -> &'a [f64] {
        match (t + 1 == self.t0, self.before) {
            (true, Some((a, _))) => a,
            _ => &self.alpha[(t - self.t0) * step..(t - self.t0 + 1) * step],
        }
    }

    #[inline(always)]
    pub(crate) fn support(&self, t: usize) -> &'a [u32] {
        match (t + 1 == self.t0, self.before) {
            (true, Some((_, sup))) => sup,
            _ => &self.support[t - self.t0],
        }
    }

    /// The silent masses of step `t`, `[(s - E) * n + i]`.
    #[inline(always)]
    fn sigma(&self, t: usize, s_n: usize, n: usize) -> &'a [f64] {
        &self.sigma[(t - self.t0) * s_n * n..(t - self.t0 + 1) * s_n * n]
    }

    #[inline(always)]
    fn silent_support(&self, t: usize) -> &'a [u32] {
        &self.silent_support[t - self.t0]
    }

    /// The supports of the span's steps, from `t0`.
    pub(crate) fn supports(&self) -> &'a [Vec<u32>] {
        self.support
    }
}

/// The backward recursion's state between spans of steps: the backward
/// variables of the first step done, its scratch and the flags.
pub(crate) struct BackState {
    beta: Buf,
    /// G_t = b_t .* beta_t on the support of step t, 0 elsewhere.
    big_g: Buf,
    u: Buf,
    z: Buf,
    zp: Buf,
    scale: Buf,
    lost: Vec<bool>,
    seen: Buf,
    acc: Buf,
    pub(crate) bad: Vec<bool>,
}

impl BackState {
    pub(crate) fn new(model: &SparseHmm, fw: &Forward, n: usize) -> Self {
        let s = &model.structure;
        let step = s.n_states * n;
        let s_n = s.n_states - s.n_emitting;
        Self {
            beta: Buf::filled(step, 1.0),
            big_g: Buf::filled(step, 0.0),
            u: Buf::overwritten(step),
            z: Buf::overwritten(n),
            zp: Buf::overwritten(n),
            scale: Buf::overwritten(n),
            lost: vec![false; n],
            seen: Buf::overwritten(n),
            acc: Buf::overwritten(if s_n > 0 { n } else { 0 }),
            bad: fw.bad.clone(),
        }
    }
}

/// The backward recursion over the steps of `span`, the last first, from
/// `state` (the step after the span's last, or the batch's end): smoothed
/// marginals and edge terms `h` of each step go to `gamma` and `h`
/// (indexed from the span's first step).
#[inline(always)]
fn backward_span(
    model: &SparseHmm,
    em: &Emissions,
    span: &Span<'_>,
    st: &mut BackState,
    gamma: &mut [f64],
    h: &mut [f64],
) {
    let s = &model.structure;
    let (n, t_len, k, g_n) = (em.n, em.t_len, s.n_states, s.n_groups);
    let (e_n, s_n) = (s.n_emitting, s.n_states - s.n_emitting);
    let step = k * n;
    let BackState { beta, big_g, u, z, zp, scale, lost, seen, acc, bad } = st;
    let any_strict = em.strict.iter().any(|&st| st);
    let padded = em.lens.iter().any(|&l| l < t_len);
    for t in (span.t0..span.t1).rev() {
        let alpha_t = span.alpha(t, step);
        let sup = span.support(t);
        if padded {
            // A lane that ends at `t` (or has ended) starts from exactly 1.
            for (i, &len) in em.lens.iter().enumerate() {
                if t + 1 >= len {
                    for &j in sup {
                        beta[j as usize * n + i] = 1.0;
                    }
                    lost[i] = false;
                }
            }
        }
        z.fill(0.0);
        for &j in sup {
            let r = j as usize * n..(j as usize + 1) * n;
            for ((zi, &av), &bv) in z.iter_mut().zip(&alpha_t[r.clone()]).zip(&beta[r]) {
                *zi += av * bv;
            }
        }
        if any_strict {
            for ((bd, &l), &zi) in bad.iter_mut().zip(lost.iter()).zip(z.iter()) {
                *bd |= l && (zi.is_nan() || zi < Z_SAFE);
            }
        }
        invert_or_flag(z, bad);
        let local = t - span.t0;
        let gamma_t = &mut gamma[local * step..(local + 1) * step];
        for &j in sup {
            let r = j as usize * n..(j as usize + 1) * n;
            for (((gv, &av), &bv), &zi) in
                gamma_t[r.clone()].iter_mut().zip(&alpha_t[r.clone()]).zip(&beta[r]).zip(z.iter())
            {
                let x = av * bv * zi;
                *gv = if x < TINY { 0.0 } else { x };
            }
        }
        if padded {
            zero_past_end(gamma_t, n, t, &em.lens, sup);
        }
        if t == 0 {
            break;
        }
        // Masked by the lane's own forward variables, so that a lane gets
        // the bits it gets alone whatever the other lanes' support adds.
        let bg = &em.bg[t * g_n * n..(t + 1) * g_n * n];
        for &j in sup {
            let j = j as usize;
            let g = s.group[j] as usize;
            let r = j * n..(j + 1) * n;
            for (((gv, &bv), &b), &av) in
                big_g[r.clone()].iter_mut().zip(&beta[r.clone()]).zip(&bg[g * n..(g + 1) * n]).zip(&alpha_t[r])
            {
                *gv = if av > 0.0 { b * bv } else { 0.0 };
            }
        }
        // G_t of the silent states passed through before frame t, from the
        // highest index down (their successors come first), masked by the
        // lane's own mass through them.
        let silent_sup = span.silent_support(t);
        let sigma_t = span.sigma(t, s_n, n);
        for &j in silent_sup.iter().rev() {
            let j = j as usize;
            let sg = &sigma_t[(j - e_n) * n..(j - e_n + 1) * n];
            let r = s.row_ptr[j]..s.row_ptr[j + 1];
            acc.fill(0.0);
            for (&d, &p) in s.dest[r.clone()].iter().zip(&model.prob[r]) {
                let d = d as usize;
                for (a, &v) in acc.iter_mut().zip(&big_g[d * n..(d + 1) * n]) {
                    *a += p * v;
                }
            }
            for ((gv, &a), &m) in big_g[j * n..(j + 1) * n].iter_mut().zip(acc.iter()).zip(sg) {
                *gv = if m > 0.0 { a } else { 0.0 };
            }
        }
        // u = A G_t (the unscaled beta_t-1) on the support of t - 1.
        let prev_sup = span.support(t - 1);
        for &i in prev_sup {
            let i = i as usize;
            let r = s.row_ptr[i]..s.row_ptr[i + 1];
            if n == 1 {
                let mut acc = 0.0;
                for (&j, &p) in s.dest[r.clone()].iter().zip(&model.prob[r]) {
                    acc += p * big_g[j as usize];
                }
                u[i] = acc;
            } else {
                // The first edge's term is stored, the others added (every
                // row has an edge; `0 + x` is `x` for these non-negative
                // terms, so the bits are those of a sum from 0).
                let ui = &mut u[i * n..(i + 1) * n];
                let (dest, prob) = (&s.dest[r.clone()], &model.prob[r]);
                let j0 = dest[0] as usize;
                for (a, &v) in ui.iter_mut().zip(&big_g[j0 * n..(j0 + 1) * n]) {
                    *a = prob[0] * v;
                }
                for (&j, &p) in dest[1..].iter().zip(&prob[1..]) {
                    let j = j as usize;
                    for (a, &v) in ui.iter_mut().zip(&big_g[j * n..(j + 1) * n]) {
                        *a += p * v;
                    }
                }
            }
        }
        // z' = alpha_t-1 . u; h_t = G_t / z'. (u masked as G is.)
        let alpha_prev = span.alpha(t - 1, step);
        zp.fill(0.0);
        for &i in prev_sup {
            let r = i as usize * n..(i as usize + 1) * n;
            for ((zi, &av), uv) in zp.iter_mut().zip(&alpha_prev[r.clone()]).zip(&mut u[r]) {
                *uv = if av > 0.0 { *uv } else { 0.0 };
                *zi += av * *uv;
            }
        }
        invert_or_flag(zp, bad);
        let ht = &mut h[local * step..(local + 1) * step];
        for &j in sup.iter().chain(silent_sup) {
            let r = j as usize * n..(j as usize + 1) * n;
            for ((hv, &gv), &m) in ht[r.clone()].iter_mut().zip(&big_g[r.clone()]).zip(zp.iter()) {
                let x = gv * m;
                *hv = if x < TINY { 0.0 } else { x };
            }
            big_g[r].fill(0.0);
        }
        if padded {
            zero_past_end(ht, n, t, &em.lens, sup);
            zero_past_end(ht, n, t, &em.lens, silent_sup);
        }
        // beta_t-1 = u rescaled to a row maximum of 1 (over the support).
        scale.fill(0.0);
        for &i in prev_sup {
            let r = i as usize * n..(i as usize + 1) * n;
            for (m, &v) in scale.iter_mut().zip(&u[r]) {
                *m = m.max(v);
            }
        }
        invert_or_flag(scale, bad);
        // Branch-free, so that it vectorises: `seen[i]` becomes 1 where a
        // positive mass is rounded away.
        seen.fill(0.0);
        for &i in prev_sup {
            let r = i as usize * n..(i as usize + 1) * n;
            for (((bv, &uv), &m), l) in beta[r.clone()].iter_mut().zip(&u[r]).zip(scale.iter()).zip(seen.iter_mut()) {
                let x = uv * m;
                let small = x < TINY;
                *l = l.max(if small && x > 0.0 { 1.0 } else { 0.0 });
                *bv = if small { 0.0 } else { x };
            }
        }
        for ((l, &sn), &st) in lost.iter_mut().zip(seen.iter()).zip(&em.strict) {
            *l = st && sn > 0.0;
        }
    }
}

/// One tile of a batch whose forward pass kept checkpoints only
/// ([`forward_checkpoints`]), handed to the caller of [`backward_tiles`]
/// (the last tile first): its forward values, smoothed marginals and edge
/// terms, indexed from its first step.
pub(crate) struct TileSpan<'a> {
    pub(crate) span: Span<'a>,
    /// `[((t - t0) * K + j) * n + i]`, defined on the support.
    pub(crate) gamma: &'a [f64],
    /// As [`Backward::h`], from `t0`.
    pub(crate) h: &'a [f64],
}

/// The backward pass of a batch whose forward pass kept checkpoints only:
/// the tiles last to first, each one's forward variables computed again
/// from the checkpoint before it (the same operations on the same inputs,
/// so the same bits), then its backward recursion, then `sink`. Returns the
/// flags (rows flagged may have handed meaningless values to `sink`).
#[inline(always)]
pub(crate) fn backward_tiles(
    model: &SparseHmm,
    em: &Emissions,
    fw: &Forward,
    mut sink: impl FnMut(&TileSpan<'_>),
) -> Vec<bool> {
    let (n, t_len, k, g_n) = (em.n, em.t_len, model.n_states(), model.n_groups());
    let step = k * n;
    let s_n = k - model.structure.n_emitting;
    let steps = fw.tile_steps;
    let mut alpha = Buf::overwritten(steps * step);
    let mut sigma = Buf::overwritten(steps * s_n * n);
    let mut gamma = Buf::overwritten(steps * step);
    let mut h = Buf::overwritten(steps * step);
    let mut pred = Buf::overwritten(step);
    let mut c = Buf::overwritten(n);
    let (no_strict, mut lost, mut flags) = (vec![false; n], vec![false; n], vec![false; n]);
    let mut marks = Marks::new(k);
    let mut state = BackState::new(model, fw, n);
    for tile in (0..t_len.div_ceil(steps)).rev() {
        let (t0, t1) = (tile * steps, ((tile + 1) * steps).min(t_len));
        let before = tile.checked_sub(1).map(|b| (&fw.checkpoints[b].0[..], fw.checkpoints[b].1.as_slice()));
        let mut support: Vec<Vec<u32>> = Vec::with_capacity(t1 - t0);
        let mut silent_support: Vec<Vec<u32>> = Vec::with_capacity(t1 - t0);
        for t in t0..t1 {
            let local = t - t0;
            let (done, rest) = alpha.split_at_mut(local * step);
            let prev = match local {
                0 => before,
                _ => Some((&done[(local - 1) * step..], support[local - 1].as_slice())),
            };
            let mut reached = Vec::new();
            let st = forward_step(
                model,
                prev,
                &em.bg[t * g_n * n..(t + 1) * g_n * n],
                &mut pred,
                &mut rest[..step],
                &mut c,
                &no_strict,
                &mut lost,
                &mut flags,
                &mut marks,
                Some((&mut sigma[local * s_n * n..(local + 1) * s_n * n], &mut reached)),
                None,
            );
            support.push(st);
            silent_support.push(reached);
        }
        let span =
            Span { t0, t1, alpha: &alpha, support: &support, sigma: &sigma, silent_support: &silent_support, before };
        backward_span(model, em, &span, &mut state, &mut gamma, &mut h);
        sink(&TileSpan { span, gamma: &gamma, h: &h });
    }
    state.bad
}

/// Zeroes the lanes of a `K x n` step block (on the states `sup`) that have
/// ended by step `t`.
#[inline(always)]
fn zero_past_end(block: &mut [f64], n: usize, t: usize, lens: &[usize], sup: &[u32]) {
    for (i, &len) in lens.iter().enumerate() {
        if t >= len {
            for &j in sup {
                block[j as usize * n + i] = 0.0;
            }
        }
    }
}

/// The expected count of every edge in every lane,
/// `p_ij sum_{t >= 1} alpha_t-1,i h_t,j`, as `[e * n + lane]`, over the
/// edges out of each step's support. Lane by lane (no sum across lanes),
/// so that it vectorises and every lane gets the bits it would get alone.
#[inline(always)]
pub(crate) fn edge_counts(model: &SparseHmm, fw: &Forward, bw: &Backward, n: usize, t_len: usize) -> Buf {
    let mut xi = Buf::filled(model.structure.n_edges() * n, 0.0);
    add_edge_terms(model, &Span::whole(fw, t_len), &bw.h, n, &mut xi);
    times_edge_probabilities(model, &mut xi, n);
    xi
}

/// `xi[e * n + lane] += sum_t alpha_t-1,i h_t,j` over the steps `t >= 1`
/// of `span` (`h` indexed from its first step): [`edge_counts`] before its
/// edge probabilities.
#[inline(always)]
pub(crate) fn add_edge_terms(model: &SparseHmm, span: &Span<'_>, h_span: &[f64], n: usize, xi: &mut [f64]) {
    let s = &model.structure;
    let step = s.n_states * n;
    let (e_n, s_n) = (s.n_emitting, s.n_states - s.n_emitting);
    // `h` at step t is defined on the rows the backward pass wrote (the
    // support and the silent states passed through); elsewhere it is 0 by
    // definition, and such a term adds exactly 0, so it is skipped.
    let mut written = vec![usize::MAX; s.n_states];
    for t in span.t0.max(1)..span.t1 {
        let a = span.alpha(t - 1, step);
        let local = t - span.t0;
        let h = &h_span[local * step..(local + 1) * step];
        for &j in span.support(t).iter().chain(span.silent_support(t)) {
            written[j as usize] = t;
        }
        // Out of the silent states passed through before frame t.
        let sigma_t = span.sigma(t, s_n, n);
        for &i in span.silent_support(t) {
            let i = i as usize;
            let sg = &sigma_t[(i - e_n) * n..(i - e_n + 1) * n];
            for e in s.row_ptr[i]..s.row_ptr[i + 1] {
                let j = s.dest[e] as usize;
                if written[j] != t {
                    continue;
                }
                for ((xv, &p), &q) in xi[e * n..(e + 1) * n].iter_mut().zip(sg).zip(&h[j * n..(j + 1) * n]) {
                    *xv += p * q;
                }
            }
        }
        for &i in span.support(t - 1) {
            let i = i as usize;
            for e in s.row_ptr[i]..s.row_ptr[i + 1] {
                let j = s.dest[e] as usize;
                if written[j] != t {
                    continue;
                }
                if n == 1 {
                    xi[e] += a[i] * h[j];
                } else {
                    for ((xv, &p), &q) in
                        xi[e * n..(e + 1) * n].iter_mut().zip(&a[i * n..(i + 1) * n]).zip(&h[j * n..(j + 1) * n])
                    {
                        *xv += p * q;
                    }
                }
            }
        }
    }
}

/// `xi[e * n + lane] *= p_e`: sums of [`add_edge_terms`] become expected
/// edge counts.
#[inline(always)]
pub(crate) fn times_edge_probabilities(model: &SparseHmm, xi: &mut [f64], n: usize) {
    for (x, &p) in xi.chunks_exact_mut(n).zip(&model.prob) {
        x.iter_mut().for_each(|v| *v *= p);
    }
}

/// `sum_i a_i b_i` in eight interleaved partial sums (a fixed order, so
/// the same input gives the same bits; eight chains, so that it vectorises).
#[inline(always)]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for ((s, &p), &q) in acc.iter_mut().zip(x).zip(y) {
            *s += p * q;
        }
    }
    for ((s, &p), &q) in acc.iter_mut().zip(ra).zip(rb) {
        *s += p * q;
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Sequence;
    use faer::Mat;

    fn frame(f: usize, ones: usize) -> Vec<u8> {
        (0..f).map(|j| u8::from(j < ones)).collect()
    }

    fn model(rows: [[f64; 2]; 2], f: usize) -> SparseHmm {
        let edges = rows
            .iter()
            .map(|r| r.iter().enumerate().filter(|&(_, &p)| p > 0.0).map(|(j, &p)| (j, p)).collect())
            .collect();
        SparseHmm::untied(vec![0.5, 0.5], edges, Mat::from_fn(2, f, |i, _| if i == 0 { 0.9 } else { 0.1 })).unwrap()
    }

    /// Batch sizes by hand: `2^24 / (T max(K, G))` values, between 1 and 64.
    #[test]
    fn batch_sizes_by_hand() {
        let m = model([[0.5, 0.5], [0.5, 0.5]], 1);
        assert_eq!(batch_size(&m, 10), 64);
        assert_eq!(batch_size(&m, 0), 64);
        assert_eq!(batch_size(&m, 1 << 20), 8);
        assert_eq!(batch_size(&m, (1 << 20) + 1), 7);
        assert_eq!(batch_size(&m, 1 << 24), 1);
        // Three emission groups for two states: the groups count.
        let g3 =
            SparseHmm::untied(vec![0.5, 0.5], vec![vec![(0, 1.0)], vec![(1, 1.0)]], Mat::from_fn(3, 1, |_, _| 0.5))
                .unwrap();
        assert_eq!(g3.n_groups(), 3);
        assert_eq!(batch_size(&g3, 1 << 20), 5);
    }

    /// As the dense engine's test of the same name: a backward mass of
    /// e^-712 is rounded away, weighs e^-9 of the posterior at step 1, and
    /// only the `z_t` check can see it; the public result is the exact one.
    #[test]
    fn backward_flags_a_rounded_away_mass_that_weighs() {
        let f = 162;
        let m = model([[0.99, 0.01], [0.0, 1.0]], f);
        let (past, future) = (frame(f, 1), frame(f, f));
        let s = Sequence::new(f, [past.clone(), past, future.clone(), future].concat()).unwrap();
        let em = emissions(&m, &[&s]);
        assert!(em.strict[0] && !em.bad[0]);
        let fw = forward(&m, &em);
        assert!(!fw.bad[0]);
        let bw = backward(&m, &em, &fw);
        assert!(bw.bad[0]);
        let (g, _, _) = crate::sparse::reference::posterior(&m, &s);
        let p = m.posterior(&s).unwrap();
        for t in 0..4 {
            for j in 0..2 {
                assert!((p.smoothed[(t, j)] - g[(t, j)]).abs() < 1e-12, "t {t} state {j}");
            }
        }
    }

    /// As the dense engine's test: a forward mass rounded away after two
    /// frames favouring state 0 by 650 nats flags the row only when later
    /// frames could make it grow past e^600.
    #[test]
    fn forward_flags_a_rounded_away_mass_only_if_it_could_grow() {
        let f = 296;
        let m = model([[1.0, 0.0], [0.01, 0.99]], f);
        let strong = frame(f, f);
        let revive = frame(f, 80);
        for (tail, want) in [(&strong, false), (&revive, true)] {
            let frames = [strong.clone(), strong.clone(), tail.clone(), tail.clone(), tail.clone()].concat();
            let s = Sequence::new(f, frames).unwrap();
            let em = emissions(&m, &[&s]);
            assert!(em.strict[0] && !em.bad[0]);
            let fw = forward(&m, &em);
            assert_eq!(fw.bad[0], want);
            let (g, _, _) = crate::sparse::reference::posterior(&m, &s);
            let p = m.posterior(&s).unwrap();
            for t in 0..5 {
                for j in 0..2 {
                    assert!((p.smoothed[(t, j)] - g[(t, j)]).abs() < 1e-12, "t {t} state {j}");
                }
            }
        }
    }

    /// Three absorbing states, 162 features: state 0 emits 1 with 0.5,
    /// state 1 with 0.2, state 2 (never started, so never reached) with
    /// 0.95. On a frame of ones state 2 emits best, so the kept mass pays
    /// 110.7 nats a frame against it and the growth bound fails after six
    /// frames past a loss.
    fn phantom() -> SparseHmm {
        let e = Mat::from_fn(3, 162, |g, _| [0.5, 0.2, 0.95][g]);
        SparseHmm::untied(vec![0.5, 0.5, 0.0], vec![vec![(0, 1.0)], vec![(1, 1.0)], vec![(2, 1.0)]], e).unwrap()
    }

    /// Frames of ones leave state 1 148.4 nats a frame behind state 0:
    /// below 2.2e-308 at step 4, rounded away. Ten more frames of ones take
    /// the growth bound `-sum ln c_s` to over 1,100 nats, yet state 1 only
    /// falls further behind; its shadow proves the loss harmless and the
    /// row is not recomputed. Ten frames of zeros instead (state 1 gains
    /// 76.2 nats a frame on state 0) bring it back to dominate: its shadow
    /// grows with it, the row is flagged, and the public result is the
    /// exact one.
    #[test]
    fn the_shadow_passes_a_loss_that_stays_negligible_and_flags_one_that_returns() {
        let m = phantom();
        let (ones, zeros) = (frame(162, 162), frame(162, 0));
        for (tail, want_bad) in [(&ones, false), (&zeros, true)] {
            let mut frames = Vec::new();
            for t in 0..15 {
                frames.extend_from_slice(if t < 5 { &ones } else { tail });
            }
            let s = Sequence::new(162, frames).unwrap();
            let em = emissions(&m, &[&s]);
            assert!(em.strict[0] && !em.bad[0]);
            let fw = forward(&m, &em);
            // The loss at step 4, and the growth bound that fails after it:
            // from then on the kept mass is state 0's alone, so `c_t` is its
            // emission term `bg[t G + 0]`.
            assert!(fw.support[3].contains(&1) && !fw.support[4].contains(&1));
            let growth: f64 = (4..15).map(|t| -em.bg[t * 3].ln()).sum();
            assert!(growth > SAFE_GROWTH, "growth {growth}");
            assert_eq!(fw.bad[0], want_bad);
            let (g, _, ll) = crate::sparse::reference::posterior(&m, &s);
            let p = m.posterior(&s).unwrap();
            assert!((p.log_likelihood - ll).abs() < 1e-12 * ll.abs());
            for t in 0..15 {
                for j in 0..3 {
                    assert!((p.smoothed[(t, j)] - g[(t, j)]).abs() < 1e-12, "t {t} state {j}");
                }
            }
        }
    }

    /// The shadow's entries are rounded up to its floor: two states are
    /// rounded away together (four frames favour state 0 by 220 nats
    /// each), then five frames leave state 2 1,100 nats behind state 1
    /// inside the shadow (below anything a float holds, relative to it),
    /// then ten frames favour state 2 by 220 nats each on every other
    /// state, so that it dominates. Only the floor keeps state 2 in the
    /// shadow; the row is flagged and the public result is the exact one.
    #[test]
    fn the_shadow_keeps_a_state_that_would_underflow_inside_it() {
        let f = 300;
        let p = |g: usize, ff: usize| -> f64 {
            let block = ff / 100;
            let favoured = match block {
                0 => g == 0,
                1 => g != 2,
                _ => g == 2,
            };
            if favoured { 0.9 } else { 0.1 }
        };
        let m = SparseHmm::untied(
            vec![1.0 / 3.0; 3],
            vec![vec![(0, 1.0)], vec![(1, 1.0)], vec![(2, 1.0)]],
            Mat::from_fn(3, f, p),
        )
        .unwrap();
        // All ones in one block, alternating elsewhere (neutral between
        // emission probabilities of 0.9 and 0.1).
        let frame = |full: usize| -> Vec<u8> {
            (0..f).map(|ff| if ff / 100 == full { 1 } else { u8::from(ff % 2 == 0) }).collect()
        };
        let mut frames = Vec::new();
        for (block, count) in [(0, 4), (1, 5), (2, 10)] {
            for _ in 0..count {
                frames.extend(frame(block));
            }
        }
        let s = Sequence::new(f, frames).unwrap();
        let em = emissions(&m, &[&s]);
        assert!(em.strict[0] && !em.bad[0]);
        let fw = forward(&m, &em);
        assert!(fw.support[2].contains(&2) && !fw.support[3].contains(&2) && !fw.support[3].contains(&1));
        assert!(fw.bad[0]);
        let (g, _, ll) = crate::sparse::reference::posterior(&m, &s);
        assert!(g[(18, 2)] > 0.99);
        let post = m.posterior(&s).unwrap();
        assert!((post.log_likelihood - ll).abs() < 1e-12 * ll.abs());
        // The log-space reference rounds each marginal to about `eps |ll|`
        // (1.5e-12 here); the flagged row's exact recomputation does not.
        for t in 0..19 {
            for j in 0..3 {
                assert!((post.smoothed[(t, j)] - g[(t, j)]).abs() < 1e-10, "t {t} state {j}");
            }
        }
    }
}
