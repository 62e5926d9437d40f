//! The fast engine: scaled forward-backward on a batch of sequences of
//! similar lengths, one matrix product per time step for the whole batch.
//!
//! # Layout
//! A batch of `n` sequences of `T` frames is stored "stacked" in tiles of
//! [`Stack::tile_steps`] consecutive steps (the last tile may be shorter).
//! A tile of `S` steps is one column-major `nS x K` matrix whose row
//! `s * n + i` is frame `t0 + s` of sequence `i`, and the tiles follow one
//! another in memory. Step `t` is the `n x K` block of rows
//! `s*n .. (s+1)*n` of its tile (a strided view), and sums over all frames
//! (expected transitions, emission counts) are matrix products tile by
//! tile. A tile holds at least [`TILE_MIN_STEPS`] steps and otherwise
//! about [`TILE_VALUES`] values, an odd number of steps (with 64 lanes, 16
//! steps put a step's `K` columns 8 KiB apart, in the same few sets of the
//! first-level cache), so that a step's `K` columns lie within a
//! few hundred kilobytes however long the sequences: with one
//! `nT x K` matrix, a step of a long batch read `K` blocks a whole array
//! apart, and the cost per frame grew with the length. A batch whose arrays
//! hold at most [`TILE_VALUES`] values each (the paper's) is a single
//! tile. Arrays with one value per frame (normalisers, shifts) are indexed
//! `t * n + i` either way.
//!
//! # Batches stored whole
//! A batch whose `K`-column arrays hold at most [`ONE_TILE_VALUES`] values
//! each ([`Stack::whole`]) keeps its emission terms and forward variables
//! whole, tile after tile, and the backward pass reads them tile by tile;
//! its smoothed marginals and transition terms are made, and summed, one
//! tile at a time, so that what a step touches stays in cache. (As one
//! tile, every array of a batch of 200 frames went to the last-level cache
//! and cost a fifth more per frame.)
//!
//! # Batches of several tiles, not stored whole
//! Their `K`-column arrays are never stored whole. The first pass over the
//! frames keeps each frame's shift, spread and flag only (looked up
//! without the terms where the model has a pattern table:
//! [`Dense::emission_summary`]). The forward pass keeps
//! the normalisers and, per tile, the forward variables of its last step
//! (a checkpoint); the backward pass takes the tiles last to first, and
//! for each computes its emission terms and forward variables again from
//! the checkpoint before it (the same operations on the same inputs, so
//! the same bits), runs the backward recursion over it, and hands the
//! tile's smoothed marginals to its caller ([`TileMarginals`]), which sums
//! EM's statistics or copies a sequence's posterior out while they are in
//! cache. This costs a second forward recursion; storing the arrays
//! instead sent them through main memory, read backwards, at about twice
//! the cost per frame of a batch held in cache.
//!
//! # Sequences of different lengths
//! A batch runs for its longest sequence, `T`. Past a row's end `T_i` its
//! emission terms are exactly 1 (no evidence) and nothing it computes there
//! is used: its likelihood sums `t < T_i` only, its backward variables are
//! set to exactly 1 at `T_i - 1` (as the sequence alone would start them),
//! and its smoothed marginals and transition terms past the end are 0, so
//! that every row gets the bits it would get alone (rows never mix in the
//! products) and sums over the batch leave the padding out.
//!
//! # Why it is exact, and when it is not used
//! Frame `t` of sequence `i` has log-emissions `l_tj`; the engine uses
//! `b_tj = exp(l_tj - m_t)` with `m_t = max_j l_tj`, so the largest is 1.
//! Forward variables are renormalised every step (`c_t` is the normaliser),
//! so `ln P(y) = sum_t (ln c_t + m_t)`; backward variables are rescaled to
//! a row maximum of 1 at every step and the smoothed marginals are
//! `alpha_t * beta_t` renormalised, algebraically identical to the
//! log-space recursions of [`crate::reference`]. The only way it can differ
//! from them by more than rounding is an underflow or overflow, so a
//! sequence is flagged, and recomputed in log space by the caller, when:
//! * an emission ratio `b_tj` underflows (`l_tj - m_t < -700` with `l_tj` finite),
//! * a normaliser `c_t` is zero, subnormal or not finite,
//! * a backward row has no normal positive maximum, or `alpha_t . beta_t`
//!   is not a normal positive number,
//! * in a *strict* row (below), a positive mass rounded away could matter.
//!
//! Masses below [`TINY`] (2.2e-308 relative to their row) are rounded to
//! zero, since subnormal arithmetic is about 100 times slower. How much can
//! such a mass matter? In path terms, the posterior weight of the paths
//! through a rounded-away forward mass `delta` at step `t0` (below
//! `TINY / c_t0` before normalising) is at most
//! `delta * prod_{s >= t0} 1 / c_s`: each later step multiplies those paths
//! by at most `max_j b_sj = 1` and the kept ones by `c_s` (transitions
//! preserve mass). For a backward mass `delta` (row maximum 1) rounded away
//! at step `t` the weight is at most `delta / z_t`, with
//! `z_t = sum_j alpha_tj beta_tj`. Both are checked, in strict rows only:
//! the forward pass notes each row's first loss and flags the row if
//! `-sum_{s >= t0} ln c_s` exceeds [`SAFE_GROWTH`] = 600 nats; the backward
//! pass flags a loss where `z_t < e^-600`. Either way every rounded-away
//! mass kept stays below 2.2e-308 * e^600 < 1e-47 of the posterior. Since
//! `c_s >= e^-(max_j l_sj - min_j l_sj)`, a sequence whose total spread
//! `sum_t (max_j l_tj - min_j l_tj)` is at most [`SAFE_SPREAD`] = 600 nats
//! always passes both checks, and is not checked (not strict). (The
//! paper's sequences, 13 frames of 5 features at an emission floor of 1e-3,
//! have a spread of at most 415.) Flushing masses of `G_t` and of the
//! smoothed marginals needs no check: they are absolute posterior
//! probabilities below 2.2e-308. Masses lost inside one product of two
//! numbers both below 1e-154 are not seen.
//!
//! Rows of a batch never mix in the per-step products, so a flagged row
//! cannot disturb the others; sums over rows are recomputed by the caller
//! without flagged rows.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};

use crate::BernoulliHmm;
use crate::scratch::Buf;

/// What the engine needs of a model with dense transitions: its sizes, its
/// start and transition probabilities, and each frame's shifted emission
/// terms. [`BernoulliHmm`] and [`crate::Hmm`] (any emission family) have it.
pub(crate) trait Dense: Sync {
    fn n_states(&self) -> usize;
    fn n_features(&self) -> usize;
    fn start(&self) -> &[f64];
    fn transitions(&self) -> MatRef<'_, f64>;
    /// Column `j` of the transition matrix.
    fn transition_col(&self, j: usize) -> &[f64];
    /// `ln p(frame | state)` for every state, exactly (the log-space
    /// steps of an online filter).
    fn log_emission_row(&self, frame: &[f64], out: &mut [f64]);
    /// The shifted emission terms of `rows` frames `y` (column-major
    /// `rows x F`) as [`emission_block`] writes them.
    fn emission_block(&self, y: &[f64], rows: usize, out: Terms<'_>);
    /// The shifts, spreads and flags of `rows` frames `y` as
    /// [`Dense::emission_block`] writes them, without the terms, if the
    /// model has them for less (else `false`, and the caller computes the
    /// terms).
    fn emission_summary(
        &self,
        _y: &[f64],
        _rows: usize,
        _shift: &mut [f64],
        _spread: &mut [f64],
        _bad: &mut [bool],
    ) -> bool {
        false
    }
}

/// Where a block's shifted emission terms go: `b` (`rows x K`), and per
/// row its shift (the largest log-emission), its spread (largest minus
/// smallest) and its flag (set where scaling cannot be trusted).
pub(crate) struct Terms<'a> {
    pub(crate) b: &'a mut [f64],
    pub(crate) shift: &'a mut [f64],
    pub(crate) spread: &'a mut [f64],
    pub(crate) bad: &'a mut [bool],
}

impl Terms<'_> {
    /// The same places, for one more writer.
    pub(crate) fn reborrow(&mut self) -> Terms<'_> {
        Terms { b: self.b, shift: self.shift, spread: self.spread, bad: self.bad }
    }
}

impl Dense for BernoulliHmm {
    fn log_emission_row(&self, frame: &[f64], out: &mut [f64]) {
        let bits: Vec<u8> = frame.iter().map(|&v| u8::from(v == 1.0)).collect();
        self.log_emission_frame(&bits, out);
    }
    fn n_states(&self) -> usize {
        BernoulliHmm::n_states(self)
    }
    fn n_features(&self) -> usize {
        BernoulliHmm::n_features(self)
    }
    fn start(&self) -> &[f64] {
        BernoulliHmm::start(self)
    }
    fn transitions(&self) -> MatRef<'_, f64> {
        BernoulliHmm::transitions(self)
    }
    fn transition_col(&self, j: usize) -> &[f64] {
        BernoulliHmm::transition_col(self, j)
    }
    #[inline(always)]
    fn emission_block(&self, y: &[f64], rows: usize, out: Terms<'_>) {
        emission_block(self, y, rows, out);
    }
    fn emission_summary(
        &self,
        y: &[f64],
        rows: usize,
        shift: &mut [f64],
        spread: &mut [f64],
        bad: &mut [bool],
    ) -> bool {
        let Some(table) = &self.cache.table else { return false };
        table_summary(table, &pattern_codes(y, rows), shift, spread, bad);
        true
    }
}

/// Each frame's shift, spread and flag from the pattern table, by its code.
#[inline(always)]
fn table_summary(
    table: &crate::model::PatternTable,
    codes: &[usize],
    shift: &mut [f64],
    spread: &mut [f64],
    bad: &mut [bool],
) {
    for (i, &code) in codes.iter().enumerate() {
        shift[i] = table.shift[code];
        spread[i] = table.spread[code];
        bad[i] |= table.bad[code];
    }
}

/// The pattern of each of `rows` 0/1 frames `y` (column-major `rows x F`):
/// bit `f` set where feature `f` is 1.
#[inline(always)]
fn pattern_codes(y: &[f64], rows: usize) -> Vec<usize> {
    let mut codes = vec![0usize; rows];
    for (ff, col) in y.chunks_exact(rows).enumerate() {
        for (code, &v) in codes.iter_mut().zip(col) {
            *code |= usize::from(v == 1.0) << ff;
        }
    }
    codes
}

pub(crate) use crate::frames::Frames;

/// Normalised forward entries below this (subnormal numbers) have begun to
/// lose precision, and the sequence is recomputed in log space.
pub(crate) const TINY: f64 = f64::MIN_POSITIVE;
/// Shifted log-emissions below this would underflow `exp`.
pub(crate) const EXP_FLOOR: f64 = -700.0;

/// Most sequences processed together in one batch.
pub(crate) const BATCH: usize = 64;

/// Most `f64` values of one stacked array of a batch (128 MiB).
const BATCH_VALUES: usize = 1 << 24;

/// Sequences per batch whose longest has `t_len` frames, for a model of
/// `k` states, where every step's forward variables are kept (filtered
/// marginals; smoothed ones are the output's size anyway): fixed by the
/// sizes alone, so results never depend on the thread count.
pub(crate) fn batch_size(k: usize, t_len: usize) -> usize {
    (BATCH_VALUES / (t_len.max(1) * k.max(1))).clamp(1, BATCH)
}

/// Sequences per batch of EM's E-step for a model of `k` states and `f`
/// features. It keeps no `K`-column array of a batch of several tiles
/// whole, only its frames and three values per frame, and tiles of at
/// least [`TILE_MIN_STEPS`] steps: at most [`BATCH_VALUES`] of each.
/// Batches of up to `TILE_MIN_STEPS` frames get [`batch_size`]'s lanes.
pub(crate) fn em_batch_size(k: usize, f: usize, t_len: usize) -> usize {
    let t = t_len.max(1);
    let frames = BATCH_VALUES / (t * (f + 3));
    let tiles = BATCH_VALUES / (t.min(TILE_MIN_STEPS) * k.max(1));
    frames.min(tiles).clamp(1, BATCH)
}

/// Fewest steps of a tile (module docs): batches this short are one tile.
pub(crate) const TILE_MIN_STEPS: usize = 16;

/// Values of a `K`-column tile, beyond [`TILE_MIN_STEPS`] steps (256 KiB);
/// a batch whose arrays hold at most this many is one tile.
pub(crate) const TILE_VALUES: usize = 1 << 15;

/// Most values of a `K`-column array of a batch stored whole (4 MiB: the
/// emission terms and forward variables; module docs).
pub(crate) const ONE_TILE_VALUES: usize = 1 << 19;

/// Where each step of a batch lies in its stacked arrays (module docs).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Stack {
    /// Sequences (lanes) of the batch.
    pub(crate) n: usize,
    /// Steps of the batch (its longest sequence).
    pub(crate) t_len: usize,
    /// Steps per tile (all tiles but the last are full).
    pub(crate) tile_steps: usize,
}

impl Stack {
    /// The layout of a batch of `n` sequences of at most `t_len` frames for
    /// a model of `k` states: fixed by these sizes alone.
    pub(crate) fn new(n: usize, t_len: usize, k: usize) -> Self {
        let step_values = (n * k).max(1);
        let tile_steps = if t_len * step_values <= TILE_VALUES {
            t_len.max(1)
        } else {
            // An odd number of steps: with `n` lanes a multiple of 16,
            // an even one made a step's `K` columns lie a multiple of 8 KiB
            // apart, all in the same few sets of the first-level cache.
            ((TILE_VALUES / step_values).max(TILE_MIN_STEPS) | 1).min(t_len.max(1))
        };
        Self { n, t_len, tile_steps }
    }

    /// Whether the batch's `K`-column arrays (`k` columns) are stored
    /// whole: at most [`ONE_TILE_VALUES`] values each (module docs).
    pub(crate) fn whole(&self, k: usize) -> bool {
        self.n * self.t_len * k <= ONE_TILE_VALUES
    }

    /// Tiles of the batch.
    pub(crate) fn n_tiles(&self) -> usize {
        self.t_len.div_ceil(self.tile_steps)
    }

    /// Rows (`n` per step) of tile `tile`.
    pub(crate) fn tile_rows(&self, tile: usize) -> usize {
        let first = tile * self.tile_steps;
        self.n * (self.t_len - first).min(self.tile_steps)
    }

    /// The values of tile `tile` of an array of `width` columns: its offset
    /// and its rows (the tile is `rows x width`, column-major).
    pub(crate) fn tile(&self, tile: usize, width: usize) -> (usize, usize) {
        (tile * self.tile_steps * self.n * width, self.tile_rows(tile))
    }

    /// The offset of frame `t` of lane 0 in column `j` of an array of
    /// `width` columns (lane `i` follows at `+ i`), and the column stride
    /// there.
    #[inline(always)]
    pub(crate) fn at(&self, t: usize, j: usize, width: usize) -> (usize, usize) {
        let (tile, s) = (t / self.tile_steps, t % self.tile_steps);
        let (start, rows) = self.tile(tile, width);
        (start + j * rows + s * self.n, rows)
    }

    /// Lane `i`'s first `len` steps, `len x K`, out of a stacked array of
    /// `k` columns.
    pub(crate) fn extract(&self, buf: &[f64], k: usize, i: usize, len: usize) -> Mat<f64> {
        Mat::from_fn(len, k, |t, j| buf[self.at(t, j, k).0 + i])
    }
}

/// `rows x k` view with column stride `stride` starting at `buf[0]`.
fn view(buf: &[f64], rows: usize, k: usize, stride: usize) -> MatRef<'_, f64> {
    MatRef::from_column_major_slice_with_stride(buf, rows, k, stride)
}

fn view_mut(buf: &mut [f64], rows: usize, k: usize, stride: usize) -> MatMut<'_, f64> {
    MatMut::from_column_major_slice_with_stride_mut(buf, rows, k, stride)
}

/// Emission terms of a batch.
#[derive(Debug)]
pub(crate) struct Emissions {
    pub(crate) n: usize,
    /// The longest sequence of the batch.
    pub(crate) t_len: usize,
    /// Each row's length (past it, the row is padding).
    pub(crate) lens: Vec<usize>,
    /// Where each step lies in the stacked arrays.
    pub(crate) stack: Stack,
    /// Observations as f64, stacked `nT x F`.
    pub(crate) y: Buf,
    /// Shifted emission probabilities, stacked `nT x K`, of a batch stored
    /// whole; empty otherwise, where each tile's are computed again as
    /// needed ([`Emissions::tile_b`]), in cache, instead of being kept.
    pub(crate) b: Buf,
    /// Shifts `m_t`, index `t * n + i`.
    pub(crate) shift: Buf,
    pub(crate) bad: Vec<bool>,
    /// Rows whose total likelihood-ratio spread exceeds [`SAFE_SPREAD`]:
    /// for them, every rounded-away mass is treated as a loss.
    pub(crate) strict: Vec<bool>,
}

/// Above this total spread `sum_t (max_j l_tj - min_j l_tj)` (in nats), a
/// mass rounded away at 2.2e-308 could grow to matter; below it, it can
/// grow at most by `e^600`, to under 1e-47.
pub(crate) const SAFE_SPREAD: f64 = 600.0;

/// A mass below [`TINY`] may be rounded away where it can grow, relative to
/// what is kept, by at most `e^SAFE_GROWTH` (to under 1e-47).
pub(crate) const SAFE_GROWTH: f64 = 600.0;

/// `e^-SAFE_GROWTH`: backward masses below `TINY` may be rounded away at a
/// step whose `z_t = sum_j alpha_tj beta_tj` (row maximum of beta 1) is at
/// least this.
const Z_SAFE: f64 = 2.66e-261;

/// Computes the emission terms for a batch of sequences. Past a shorter
/// sequence's end its frames are all zero and its emission terms exactly 1
/// (no evidence: spread 0, never flagged; the shift is never read there).
#[inline(always)]
pub(crate) fn emissions<M: Dense, S: Frames>(model: &M, seqs: &[&S]) -> Emissions {
    let n = seqs.len();
    let lens: Vec<usize> = seqs.iter().map(|s| s.len()).collect();
    let t_len = lens.iter().copied().max().unwrap_or(0);
    let rows = n * t_len;
    let (k, f) = (model.n_states(), model.n_features());
    let stack = Stack::new(n, t_len, k);
    let mut y = Buf::overwritten(rows * f);
    for tile in 0..stack.n_tiles() {
        let (y0, tr) = stack.tile(tile, f);
        let first = tile * stack.tile_steps;
        for (i, s) in seqs.iter().enumerate() {
            for step in 0..tr / n {
                let t = first + step;
                let inside = t < s.len();
                for j in 0..f {
                    y[y0 + j * tr + step * n + i] = if inside { s.value(t, j) } else { 0.0 };
                }
            }
        }
    }
    let whole = stack.whole(k);
    let mut b = Buf::overwritten(if whole { rows * k } else { stack.tile_steps * n * k });
    let mut shift = Buf::overwritten(rows);
    let mut bad_rows = vec![false; rows];
    let mut spread = Buf::overwritten(rows);
    for tile in 0..stack.n_tiles() {
        let (r0, tr) = stack.tile(tile, 1);
        let r = r0..r0 + tr;
        // A batch not stored whole computes its terms again where it
        // needs them; here only the shifts, spreads and flags are kept.
        if !whole
            && tile_summary(
                model,
                &y,
                stack,
                &lens,
                tile,
                &mut shift[r.clone()],
                &mut spread[r.clone()],
                &mut bad_rows[r.clone()],
            )
        {
            continue;
        }
        let b0 = if whole { stack.tile(tile, k).0 } else { 0 };
        let out = Terms {
            b: &mut b[b0..b0 + tr * k],
            shift: &mut shift[r.clone()],
            spread: &mut spread[r.clone()],
            bad: &mut bad_rows[r],
        };
        tile_emissions(model, &y, stack, &lens, tile, out);
    }
    if !whole {
        b = Buf::overwritten(0);
    }
    let mut bad = vec![false; n];
    let mut total = vec![0.0; n];
    for (flags, sps) in bad_rows.chunks_exact(n).zip(spread.chunks_exact(n)) {
        for (((bd, tot), &flag), &sp) in bad.iter_mut().zip(total.iter_mut()).zip(flags).zip(sps) {
            *bd |= flag;
            *tot += sp;
        }
    }
    let strict = total.iter().map(|&s| s.is_nan() || s > SAFE_SPREAD).collect();
    Emissions { n, t_len, lens, stack, y, b, shift, bad, strict }
}

/// The emission terms of tile `tile` of a batch from its frames `y`
/// (stacked): `out` is the tile's `b` (`rows x K`), shifts, spreads and
/// flags. Past a row's end the terms are exactly 1 (spread 0, never
/// flagged).
#[inline(always)]
fn tile_emissions<M: Dense>(model: &M, y: &[f64], stack: Stack, lens: &[usize], tile: usize, mut out: Terms<'_>) {
    let (k, f) = (model.n_states(), model.n_features());
    let (y0, tr) = stack.tile(tile, f);
    model.emission_block(&y[y0..y0 + tr * f], tr, out.reborrow());
    let Terms { b, spread, bad, .. } = out;
    for r in padded_rows(stack, lens, tile) {
        (spread[r], bad[r]) = (0.0, false);
        for j in 0..k {
            b[j * tr + r] = 1.0;
        }
    }
}

/// The rows of tile `tile` past their sequence's end (padding).
#[inline(always)]
fn padded_rows(stack: Stack, lens: &[usize], tile: usize) -> impl Iterator<Item = usize> + '_ {
    let (n, first) = (stack.n, tile * stack.tile_steps);
    let steps = stack.tile_rows(tile) / n;
    lens.iter().enumerate().flat_map(move |(i, &len)| (len.max(first) - first..steps).map(move |s| s * n + i))
}

/// [`tile_emissions`] without the terms, if the model has them for less
/// ([`Dense::emission_summary`]); `false` (nothing written) otherwise.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn tile_summary<M: Dense>(
    model: &M,
    y: &[f64],
    stack: Stack,
    lens: &[usize],
    tile: usize,
    shift: &mut [f64],
    spread: &mut [f64],
    bad: &mut [bool],
) -> bool {
    let f = model.n_features();
    let (y0, tr) = stack.tile(tile, f);
    if !model.emission_summary(&y[y0..y0 + tr * f], tr, shift, spread, bad) {
        return false;
    }
    for r in padded_rows(stack, lens, tile) {
        (spread[r], bad[r]) = (0.0, false);
    }
    true
}

impl Emissions {
    /// Tile `tile`'s emission terms, `rows x K`: the stored ones of a
    /// batch stored whole, else computed into `scratch` (the same bits).
    #[inline(always)]
    pub(crate) fn tile_b<'a, M: Dense>(&'a self, model: &M, tile: usize, scratch: &'a mut Buf) -> &'a [f64] {
        let (k, tr) = (model.n_states(), self.stack.tile_rows(tile));
        if !self.b.is_empty() {
            let b0 = self.stack.tile(tile, k).0;
            return &self.b[b0..b0 + tr * k];
        }
        let mut m = Buf::overwritten(3 * tr);
        let (shift, spread) = m.split_at_mut(tr);
        let mut bad = vec![false; tr];
        tile_emissions(
            model,
            &self.y,
            self.stack,
            &self.lens,
            tile,
            Terms { b: &mut scratch[..tr * k], shift, spread: &mut spread[..tr], bad: &mut bad },
        );
        &scratch[..tr * k]
    }
}

/// Shifted emission probabilities of `rows` frames `y` (column-major
/// `rows x F`): writes `b` (`rows x K`), the shifts `m` (`rows`) and the
/// spreads `max_j l - min_j l` (`rows`), flags rows in `bad`.
#[inline(always)]
pub(crate) fn emission_block(model: &BernoulliHmm, y: &[f64], rows: usize, out: Terms<'_>) {
    let Terms { b, shift: m, spread, bad } = out;
    let (k, f) = (model.n_states(), model.n_features());
    let c = &model.cache;
    if let Some(table) = &c.table {
        let codes = pattern_codes(y, rows);
        table_summary(table, &codes, m, spread, bad);
        // Codes are below 2^F, the length of each state's slice of `bt`.
        let mask = (1usize << f) - 1;
        for (col, terms) in b.chunks_exact_mut(rows).zip(table.bt.chunks_exact(mask + 1)) {
            for (v, &code) in col.iter_mut().zip(&codes) {
                *v = terms[code & mask];
            }
        }
        return;
    }
    if c.open {
        matmul(view_mut(b, rows, k, rows), Accum::Replace, view(y, rows, f, rows), c.logit_t.as_ref(), 1.0, Par::Seq);
        for (j, col) in b.chunks_exact_mut(rows).enumerate() {
            let bias = c.bias[j];
            col.iter_mut().for_each(|v| *v += bias);
        }
    } else {
        for j in 0..k {
            for i in 0..rows {
                let mut s = 0.0;
                for ff in 0..f {
                    s += if y[ff * rows + i] == 1.0 { c.log_p[(j, ff)] } else { c.log_q[(j, ff)] };
                }
                b[j * rows + i] = s;
            }
        }
    }
    shift_and_exp(Terms { b, shift: m, spread, bad }, rows);
}

/// Turns the log-emission terms `b` (`rows x K`, column-major) into
/// shifted emission probabilities: writes each row's shift `m` (its
/// maximum) and spread (maximum minus minimum), `b = exp(l - m)`, and flags
/// rows whose maximum is `-inf` or whose terms underflow.
#[inline(always)]
pub(crate) fn shift_and_exp(out: Terms<'_>, rows: usize) {
    let Terms { b, shift: m, spread, bad } = out;
    m.fill(f64::NEG_INFINITY);
    spread.fill(f64::INFINITY);
    for col in b.chunks_exact(rows) {
        for ((mi, lo), &v) in m.iter_mut().zip(spread.iter_mut()).zip(col) {
            *mi = mi.max(v);
            *lo = lo.min(v);
        }
    }
    for (lo, &mi) in spread.iter_mut().zip(m.iter()) {
        *lo = mi - *lo;
    }
    for (bd, &mi) in bad.iter_mut().zip(m.iter()) {
        *bd |= mi == f64::NEG_INFINITY;
    }
    for col in b.chunks_exact_mut(rows) {
        for ((v, &mi), bd) in col.iter_mut().zip(m.iter()).zip(bad.iter_mut()) {
            let d = *v - mi;
            *bd |= d < EXP_FLOOR && v.is_finite();
            *v = d.exp();
        }
    }
}

/// Forward pass of a batch.
#[derive(Debug)]
pub(crate) struct Forward {
    /// Normalised forward variables = filtered marginals, stacked `nT x K`:
    /// kept when asked or when the batch is stored whole; otherwise empty, and
    /// each tile's are computed again from the checkpoint before it.
    pub(crate) alpha: Buf,
    /// The forward variables of each tile's last step, `n x K` (contiguous)
    /// each, in tile order.
    pub(crate) checkpoints: Buf,
    /// Normalisers, index `t * n + i`.
    pub(crate) c: Buf,
    pub(crate) loglik: Vec<f64>,
    pub(crate) bad: Vec<bool>,
    /// Where each step lies in `alpha`.
    pub(crate) stack: Stack,
}

/// One forward step into the contiguous `n x K` buffer `cur`:
/// `cur = normalise((prev A) .* b_t)`, or `start .* b_t` when `prev` is
/// `None`. `b_t` is read from `b` (column stride `b_stride`); the
/// normalisers go to `c`. For strict rows, `lost[i]` is set to 1 when a
/// positive mass was rounded away (it is left alone otherwise); rows
/// without a usable normaliser are flagged in `bad`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn forward_step<M: Dense>(
    model: &M,
    prev: Option<MatRef<'_, f64>>,
    b: &[f64],
    b_stride: usize,
    cur: &mut [f64],
    c: &mut [f64],
    strict: &[bool],
    lost: &mut [f64],
    bad: &mut [bool],
) {
    let mut scratch = StepScratch::new(c.len(), model.n_states());
    let norm = Normalisers::Find { c, strict, lost, bad };
    forward_step_in(model, prev, b, b_stride, cur, norm, &mut scratch);
}

/// The working buffers of one forward step of `n` rows.
pub(crate) struct StepScratch {
    /// Predicted masses, `n x K`.
    pred: Buf,
    /// Inverse normalisers, `n`.
    inv: Buf,
    /// Rows that lost a mass at this step, `n`.
    seen: Buf,
    /// Flags of known normalisers, which nobody reads, `n`.
    unused: Vec<bool>,
}

impl StepScratch {
    pub(crate) fn new(n: usize, k: usize) -> Self {
        let (pred, inv, seen) = (Buf::overwritten(n * k), Buf::overwritten(n), Buf::overwritten(n));
        Self { pred, inv, seen, unused: vec![false; n] }
    }
}

/// Where a forward step's normalisers come from.
pub(crate) enum Normalisers<'a> {
    /// Summed from the step's masses into `c`, strict rows watched for
    /// rounded-away masses (`lost`), unusable sums flagged (`bad`), as in
    /// [`forward_step`].
    Find { c: &'a mut [f64], strict: &'a [bool], lost: &'a mut [f64], bad: &'a mut [bool] },
    /// Known from a pass over the same inputs (a tile computed again, no row
    /// watched): the same inverses, so the same bits, without the sums.
    Known(&'a [f64]),
}

/// [`forward_step`] with the caller's scratch and normalisers.
#[inline(always)]
pub(crate) fn forward_step_in<M: Dense>(
    model: &M,
    prev: Option<MatRef<'_, f64>>,
    b: &[f64],
    b_stride: usize,
    cur: &mut [f64],
    norm: Normalisers<'_>,
    scratch: &mut StepScratch,
) {
    let k = model.n_states();
    let n = cur.len() / k.max(1);
    // The predicted masses, kept to tell evidence-driven underflow (which
    // later evidence could reverse) from states the transitions make
    // negligible.
    let StepScratch { pred, inv, seen, unused } = scratch;
    let (pred, inv, seen) = (&mut pred[..n * k], &mut inv[..n], &mut seen[..n]);
    match prev {
        None => {
            for (j, col) in pred.chunks_exact_mut(n).enumerate() {
                col.fill(model.start()[j]);
            }
        }
        Some(prev) => {
            matmul(view_mut(pred, n, k, n), Accum::Replace, prev, model.transitions(), 1.0, Par::Seq);
        }
    }
    let (c, strict, lost, bad) = match norm {
        Normalisers::Known(c) => {
            // `x = (p b) / c` as the first pass computes it: the product
            // first, then times the inverse of the same sum.
            inv.copy_from_slice(c);
            invert_or_flag(inv, &mut unused[..n]);
            for (j, (col, pcol)) in cur.chunks_exact_mut(n).zip(pred.chunks_exact(n)).enumerate() {
                let bcol = &b[j * b_stride..j * b_stride + n];
                for (((v, &pv), &bv), &r) in col.iter_mut().zip(pcol.iter()).zip(bcol).zip(inv.iter()) {
                    let x = (pv * bv) * r;
                    *v = if x < TINY { 0.0 } else { x };
                }
            }
            return;
        }
        Normalisers::Find { c, strict, lost, bad } => (c, strict, lost, bad),
    };
    // The products and their row sums in one pass.
    c.fill(0.0);
    for (j, (col, pcol)) in cur.chunks_exact_mut(n).zip(pred.chunks_exact(n)).enumerate() {
        let bcol = &b[j * b_stride..j * b_stride + n];
        for (((v, &pv), &bv), sm) in col.iter_mut().zip(pcol.iter()).zip(bcol).zip(c.iter_mut()) {
            let x = pv * bv;
            *v = x;
            *sm += x;
        }
    }
    inv.copy_from_slice(c);
    invert_or_flag(inv, bad);
    // Masses below the normal range are rounded to zero (subnormal
    // arithmetic is ~100x slower). That is harmless unless the row is
    // strict (see the module docs); there, the caller is told.
    if strict.iter().any(|&st| st) {
        seen.fill(0.0);
        for (j, (col, pcol)) in cur.chunks_exact_mut(n).zip(pred.chunks_exact(n)).enumerate() {
            let bcol = &b[j * b_stride..j * b_stride + n];
            for ((((v, &r), &pv), &bv), l) in
                col.iter_mut().zip(inv.iter()).zip(pcol.iter()).zip(bcol).zip(seen.iter_mut())
            {
                let x = *v * r;
                let small = x < TINY;
                *l = l.max(if small && pv > 0.0 && bv > 0.0 { 1.0 } else { 0.0 });
                *v = if small { 0.0 } else { x };
            }
        }
        for ((l, &sn), &st) in lost.iter_mut().zip(seen.iter()).zip(strict) {
            if st && sn > 0.0 {
                *l = 1.0;
            }
        }
    } else {
        for col in cur.chunks_exact_mut(n) {
            scale_flush(col, inv);
        }
    }
}

/// `col[i] *= s[i]`, then entries below [`TINY`] become exactly 0
/// (branch-free, so that it vectorises).
#[inline(always)]
fn scale_flush(col: &mut [f64], s: &[f64]) {
    for (v, &m) in col.iter_mut().zip(s) {
        let x = *v * m;
        *v = if x < TINY { 0.0 } else { x };
    }
}

/// Replaces every value by its inverse; a value that is not a positive
/// normal number becomes 0 and flags its row.
#[inline(always)]
fn invert_or_flag(values: &mut [f64], bad: &mut [bool]) {
    for (v, bd) in values.iter_mut().zip(bad.iter_mut()) {
        if v.is_normal() && v.is_finite() {
            *v = 1.0 / *v;
        } else {
            *bd = true;
            *v = 0.0;
        }
    }
}

/// The working buffers of the forward recursion over a tile.
struct Recursion {
    /// The previous step's forward variables (`n x K`, contiguous), then
    /// the tile's last.
    prev: Buf,
    cur: Buf,
    lost: Buf,
    /// First step at which each strict row lost a mass (`t_len`: never).
    first_loss: Vec<usize>,
    bad: Vec<bool>,
    /// The rows whose rounded-away masses are watched: the strict ones in
    /// the forward pass, none when a tile is computed again (which gives
    /// the same forward variables either way).
    watched: Vec<bool>,
    scratch: StepScratch,
}

/// A tile's normalisers (`rows`): to be found, or known from the forward
/// pass when the tile is computed again.
enum TileNormalisers<'a> {
    Find(&'a mut [f64]),
    Known(&'a [f64]),
}

impl Recursion {
    fn new(em: &Emissions, k: usize, watch: bool) -> Self {
        let n = em.n;
        Self {
            watched: if watch { em.strict.clone() } else { vec![false; n] },
            prev: Buf::zeros(n * k),
            cur: Buf::zeros(n * k),
            lost: Buf::filled(n, 0.0),
            first_loss: vec![em.t_len; n],
            bad: em.bad.clone(),
            scratch: StepScratch::new(n, k),
        }
    }

    /// The forward recursion over tile `tile` (emission terms `b`), from
    /// `self.prev` (the step before the tile; unused for tile 0): the
    /// tile's forward variables go to `alpha` (`rows x K`) if given, its
    /// normalisers to `c` (`rows`) unless known.
    #[inline(always)]
    fn tile<M: Dense>(
        &mut self,
        model: &M,
        em: &Emissions,
        tile: usize,
        b: &[f64],
        mut alpha: Option<&mut [f64]>,
        mut c: TileNormalisers<'_>,
    ) {
        let (n, k, stack) = (em.n, model.n_states(), em.stack);
        let tr = stack.tile_rows(tile);
        let first = tile * stack.tile_steps;
        for s in 0..tr / n {
            let t = first + s;
            let prev_view = (t > 0).then(|| view(&self.prev, n, k, n));
            let norm = match &mut c {
                TileNormalisers::Find(c) => Normalisers::Find {
                    c: &mut c[s * n..(s + 1) * n],
                    strict: &self.watched,
                    lost: &mut self.lost,
                    bad: &mut self.bad,
                },
                TileNormalisers::Known(c) => Normalisers::Known(&c[s * n..(s + 1) * n]),
            };
            forward_step_in(model, prev_view, &b[s * n..], tr, &mut self.cur, norm, &mut self.scratch);
            for ((fl, l), &len) in self.first_loss.iter_mut().zip(self.lost.iter_mut()).zip(&em.lens) {
                if *l > 0.0 && *fl == em.t_len && t < len {
                    *fl = t;
                }
                *l = 0.0;
            }
            if let Some(alpha) = alpha.as_deref_mut() {
                for (j, col) in self.cur.chunks_exact(n).enumerate() {
                    alpha[j * tr + s * n..j * tr + (s + 1) * n].copy_from_slice(col);
                }
            }
            std::mem::swap(&mut self.prev, &mut self.cur);
        }
    }
}

/// The forward pass of a batch; `keep_all` keeps every step's forward
/// variables (else only a batch stored whole does).
#[inline(always)]
pub(crate) fn forward<M: Dense>(model: &M, em: &Emissions, keep_all: bool) -> Forward {
    let (n, t_len, k, stack) = (em.n, em.t_len, model.n_states(), em.stack);
    let rows = n * t_len;
    let keep = keep_all || stack.whole(k);
    let mut alpha = Buf::overwritten(if keep { rows * k } else { 0 });
    let mut b_scratch = Buf::overwritten(if em.b.is_empty() { stack.tile_steps * n * k } else { 0 });
    let mut checkpoints = Buf::overwritten(stack.n_tiles() * n * k);
    let mut c = Buf::overwritten(rows);
    let mut rec = Recursion::new(em, k, true);
    for (tile, checkpoint) in checkpoints.chunks_exact_mut(n * k).enumerate() {
        let (a0, tr) = stack.tile(tile, k);
        let (r0, _) = stack.tile(tile, 1);
        let b = em.tile_b(model, tile, &mut b_scratch);
        let dst = keep.then(|| &mut alpha[a0..a0 + tr * k]);
        rec.tile(model, em, tile, b, dst, TileNormalisers::Find(&mut c[r0..r0 + tr]));
        checkpoint.copy_from_slice(&rec.prev);
    }
    let (first_loss, mut bad) = (rec.first_loss, rec.bad);
    let loglik = log_likelihoods(&c, &em.shift, &em.lens);
    // A mass rounded away at step t0 (below TINY / c_t0 before
    // normalising) can grow, relative to the rest of its row, by at most
    // 1 / c_s at every later step s (module docs): harmless while
    // -sum_{s >= t0} ln c_s stays within SAFE_GROWTH.
    for (i, (&t0, &len)) in first_loss.iter().zip(&em.lens).enumerate() {
        if t0 < len && !bad[i] {
            let growth: f64 = (t0..len).map(|s| -c[s * n + i].ln()).sum();
            bad[i] = growth.is_nan() || growth > SAFE_GROWTH;
        }
    }
    Forward { alpha, checkpoints, c, loglik, bad, stack }
}

/// `ln P(y) = sum_{t < T_i} (ln c_t + m_t)` of each row `i` of a batch
/// (length `T_i` = `lens[i]`), from the normalisers `c` and shifts `m`
/// (index `t * n + i`), with one
/// logarithm per row instead of one per frame (`ln` was 3 % of an EM
/// iteration): the running product of the `c_t` is kept as a mantissa in
/// `[1, 2)` and a binary exponent. Exact to rounding wherever every `c_t`
/// is a positive normal number at most 1, as in every row not flagged bad
/// (for flagged rows the value is meaningless and never used).
#[inline(always)]
fn log_likelihoods(c: &[f64], shift: &[f64], lens: &[usize]) -> Vec<f64> {
    const MANTISSA: u64 = (1 << 52) - 1;
    const ONE: u64 = 1023 << 52;
    let n = lens.len();
    let mut mant = vec![1.0f64; n];
    let mut expo = vec![0i64; n];
    let mut shifts = vec![0.0f64; n];
    for (t, (cs, ms)) in c.chunks_exact(n).zip(shift.chunks_exact(n)).enumerate() {
        for (((((mt, ex), sh), &cv), &m), &len) in
            mant.iter_mut().zip(expo.iter_mut()).zip(shifts.iter_mut()).zip(cs).zip(ms).zip(lens)
        {
            // Past the row's end: a factor of exactly 1.
            let (cv, m) = if t < len { (cv, m) } else { (1.0, 0.0) };
            let bits = (*mt * cv).to_bits();
            // Biased exponent minus 1023 (the sign bit is 0 here).
            *ex += (bits >> 52) as i64 - 1023;
            *mt = f64::from_bits((bits & MANTISSA) | ONE);
            *sh += m;
        }
    }
    mant.iter()
        .zip(&expo)
        .zip(&shifts)
        .map(|((&mt, &ex), &sh)| mt.ln() + ex as f64 * std::f64::consts::LN_2 + sh)
        .collect()
}

/// The smoothed marginals of one tile of a batch, handed to the caller of
/// [`backward`] while they are in cache, the last tile first.
pub(crate) struct TileMarginals<'a> {
    /// The tile's index.
    pub(crate) tile: usize,
    /// Its first step.
    pub(crate) first: usize,
    /// Its rows (`n` per step).
    pub(crate) rows: usize,
    /// Forward variables (filtered marginals), `rows x K` (column-major).
    pub(crate) alpha: &'a [f64],
    /// Smoothed marginals, `rows x K` (column-major).
    pub(crate) gamma: &'a [f64],
    /// `G_t = b_t .* beta_t / c_t` of each step `t >= 1`, `rows x K` (the
    /// rows of step 0 unused): the expected transitions are
    /// `sum_t alpha_t-1^T G_t .* A`.
    pub(crate) g: &'a [f64],
}

/// Backward pass of a batch.
#[derive(Debug)]
pub(crate) struct Backward {
    /// Expected transition counts summed over time and over the batch, `K x K`.
    pub(crate) xi: Mat<f64>,
    pub(crate) bad: Vec<bool>,
}

/// The backward pass; each tile's smoothed marginals go to `sink` as soon
/// as they are complete (the last tile first), so that they are used while
/// in cache and never stored for the whole batch. Rows flagged in the
/// result's `bad` may have handed meaningless values to `sink`.
#[inline(always)]
pub(crate) fn backward<M: Dense>(
    model: &M,
    em: &Emissions,
    fw: &Forward,
    mut sink: impl FnMut(&TileMarginals<'_>),
) -> Backward {
    // Backward variables are kept up to a positive factor per row and step,
    // which cancels: gamma_t = alpha_t .* beta_t / z_t with
    // z_t = sum_j alpha_tj beta_tj, and G_t = b_t .* beta_t / (c_t z_t) makes
    // every step's expected transitions sum to exactly one. Then
    // beta_t-1 = A G_t has z_t-1 = 1 up to rounding, and its row maximum
    // grows by at most 1 / (c_t z_t) per step: by at most e^600 over a row
    // that is not strict, so such batches need no rescaling. Batches with
    // strict rows rescale every step to a row maximum of 1 (no overflow,
    // ever) and watch what is rounded away.
    let (n, t_len, k) = (em.n, em.t_len, model.n_states());
    let stack = em.stack;
    let a_mat = model.transitions();
    let tile_values = stack.tile_steps * n * k;
    let mut gamma = Buf::overwritten(tile_values);
    let mut g = Buf::overwritten(tile_values);
    // A batch of several tiles computes each tile's emission terms and
    // forward variables again, from the checkpoint before it.
    let again = fw.alpha.is_empty();
    let mut b_scratch = Buf::overwritten(if em.b.is_empty() { tile_values } else { 0 });
    let mut a_scratch = Buf::overwritten(if again { tile_values } else { 0 });
    let mut rec = again.then(|| Recursion::new(em, k, false));
    let mut beta = Buf::filled(n * k, 1.0);
    let mut bad = fw.bad.clone();
    let mut z = Buf::overwritten(n);
    let mut iv = Buf::overwritten(n);
    // A batch with strict rows rescales each step's backward variables to a
    // row maximum of 1; the factors found after a step's product are
    // applied in the next step's first pass (1: none pending).
    let mut scale = Buf::filled(n, 1.0);
    let any_strict = em.strict.iter().any(|&st| st);
    let mut lost = Buf::filled(n, 0.0);
    let padded = em.lens.iter().any(|&l| l < t_len);
    let mut xi = Mat::<f64>::zeros(k, k);
    let mut first_product = true;
    for tile in (0..stack.n_tiles()).rev() {
        let (a0, rows) = stack.tile(tile, k);
        let first = tile * stack.tile_steps;
        let b_tile = em.tile_b(model, tile, &mut b_scratch);
        let alpha: &[f64] = match rec.as_mut() {
            None => &fw.alpha[a0..a0 + rows * k],
            Some(rec) => {
                if tile > 0 {
                    rec.prev.copy_from_slice(&fw.checkpoints[(tile - 1) * n * k..tile * n * k]);
                }
                let (r0, _) = stack.tile(tile, 1);
                let known = TileNormalisers::Known(&fw.c[r0..r0 + rows]);
                rec.tile(model, em, tile, b_tile, Some(&mut a_scratch[..rows * k]), known);
                &a_scratch[..rows * k]
            }
        };
        for s in (0..rows / n).rev() {
            let t = first + s;
            // Step `t`'s rows of column `j` in the tile's arrays.
            let block = |j: usize| j * rows + s * n..j * rows + (s + 1) * n;
            if padded {
                // A row that ends at `t` (or has ended) starts from exactly
                // 1, as it would alone.
                for (i, &len) in em.lens.iter().enumerate() {
                    if t + 1 >= len {
                        for be in beta.chunks_exact_mut(n) {
                            be[i] = 1.0;
                        }
                        scale[i] = 1.0;
                    }
                }
            }
            z.fill(0.0);
            if any_strict {
                lost.fill(0.0);
            }
            for (j, be) in beta.chunks_exact_mut(n).enumerate() {
                let al = &alpha[block(j)];
                if any_strict {
                    // The pending rescaling; a positive mass rounded away
                    // is marked lost.
                    for ((((zi, &av), bv), &m), l) in
                        z.iter_mut().zip(al).zip(be.iter_mut()).zip(scale.iter()).zip(lost.iter_mut())
                    {
                        let x = *bv * m;
                        let small = x < TINY;
                        *l = if small && x > 0.0 { 1.0 } else { *l };
                        let x = if small { 0.0 } else { x };
                        *bv = x;
                        *zi += av * x;
                    }
                } else {
                    // Flushing here is harmless: such a mass carries at most
                    // TINY / z_t (about TINY) of the posterior.
                    for ((zi, &av), bv) in z.iter_mut().zip(al).zip(be.iter_mut()) {
                        let x = *bv;
                        let x = if x < TINY { 0.0 } else { x };
                        *bv = x;
                        *zi += av * x;
                    }
                }
            }
            if any_strict {
                for (l, &st) in lost.iter_mut().zip(&em.strict) {
                    if !st {
                        *l = 0.0;
                    }
                }
                // A backward mass below TINY (row maximum 1) rounded away at
                // this step carries at most TINY / z_t of the posterior.
                for ((bd, &l), &zi) in bad.iter_mut().zip(lost.iter()).zip(z.iter()) {
                    *bd |= l > 0.0 && (zi.is_nan() || zi < Z_SAFE);
                }
            }
            invert_or_flag(&mut z, &mut bad);
            if t == 0 {
                for j in 0..k {
                    for (((gv, &av), &bv), &zi) in
                        gamma[block(j)].iter_mut().zip(&alpha[block(j)]).zip(&beta[j * n..]).zip(z.iter())
                    {
                        let x = av * bv * zi;
                        *gv = if x < TINY { 0.0 } else { x };
                    }
                }
                continue;
            }
            // 1 / (c_t z_t), per row.
            for ((ivi, &zi), &cv) in iv.iter_mut().zip(z.iter()).zip(&fw.c[t * n..(t + 1) * n]) {
                *ivi = if cv > 0.0 { zi / cv } else { 0.0 };
            }
            // Smoothed marginals and G_t in one pass; masses below TINY in
            // either are absolute posterior probabilities and are dropped.
            for j in 0..k {
                let r = block(j);
                let be = &beta[j * n..(j + 1) * n];
                let (gam, gg) = (&mut gamma[r.clone()], &mut g[r.clone()]);
                for ((((((gv, ggv), &av), &bv), &bev), &zi), &ivi) in gam
                    .iter_mut()
                    .zip(gg.iter_mut())
                    .zip(&alpha[r.clone()])
                    .zip(&b_tile[r])
                    .zip(be)
                    .zip(z.iter())
                    .zip(iv.iter())
                {
                    let x = av * bev * zi;
                    *gv = if x < TINY { 0.0 } else { x };
                    let y = bv * bev * ivi;
                    *ggv = if y < TINY { 0.0 } else { y };
                }
            }
            matmul(
                view_mut(&mut beta, n, k, n),
                Accum::Replace,
                view(&g[s * n..], n, k, rows),
                a_mat.transpose(),
                1.0,
                Par::Seq,
            );
            if padded {
                // Past a row's end its marginals and transition terms are
                // 0, so that sums over the batch leave the padding out.
                for (i, &len) in em.lens.iter().enumerate() {
                    if t >= len {
                        for j in 0..k {
                            gamma[block(j).start + i] = 0.0;
                            g[block(j).start + i] = 0.0;
                        }
                    }
                }
            }
            if any_strict {
                // Row maxima (`f64::max`'s rule: a NaN is passed over; it
                // reaches z_t and flags its row there).
                scale.fill(0.0);
                for col in beta.chunks_exact(n) {
                    for (m, &v) in scale.iter_mut().zip(col) {
                        *m = if v > *m { v } else { *m };
                    }
                }
                invert_or_flag(&mut scale, &mut bad);
            }
        }
        // The tile is complete: its transition terms alpha_t-1^T G_t within
        // the tile, then across its first step; then the caller.
        let mut product = |alpha: MatRef<'_, f64>, g: MatRef<'_, f64>| {
            let accum = if first_product { Accum::Replace } else { Accum::Add };
            matmul(xi.as_mut(), accum, alpha.transpose(), g, 1.0, Par::Seq);
            first_product = false;
        };
        if rows > n {
            product(view(alpha, rows - n, k, rows), view(&g[n..], rows - n, k, rows));
        }
        if tile > 0 {
            product(view(&fw.checkpoints[(tile - 1) * n * k..], n, k, n), view(&g, n, k, rows));
        }
        sink(&TileMarginals { tile, first, rows, alpha, gamma: &gamma[..rows * k], g: &g[..rows * k] });
    }
    times_transitions(&mut xi, model);
    Backward { xi, bad }
}

/// `xi[(i, j)] *= a_ij`: sums of `alpha_t-1^T G_t` become expected
/// transition counts. Column by column, so that it vectorises.
#[inline(always)]
pub(crate) fn times_transitions<M: Dense>(xi: &mut Mat<f64>, model: &M) {
    for j in 0..model.n_states() {
        for (x, &a) in xi.col_as_slice_mut(j).iter_mut().zip(model.transition_col(j)) {
            *x *= a;
        }
    }
}

/// The sum of `x` in eight interleaved partial sums (added pairwise at the
/// end): a fixed order, so the same input always gives the same bits, and
/// eight independent chains instead of one, so that it vectorises.
#[inline(always)]
pub(crate) fn sum(x: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let mut chunks = x.chunks_exact(8);
    for c in &mut chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a += v;
        }
    }
    for (a, &v) in acc.iter_mut().zip(chunks.remainder()) {
        *a += v;
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Sequence;
    use faer::Mat;

    /// Two states, state 1 unreachable from state 0; `f` features at 0.9
    /// (state 0) and 0.1 (state 1).
    fn model(f: usize) -> BernoulliHmm {
        BernoulliHmm::new(
            vec![0.5, 0.5],
            Mat::from_fn(2, 2, |i, j| [[1.0, 0.0], [0.01, 0.99]][i][j]),
            Mat::from_fn(2, f, |i, _| if i == 0 { 0.9 } else { 0.1 }),
        )
        .unwrap()
    }

    fn frame(f: usize, ones: usize) -> Vec<u8> {
        (0..f).map(|j| u8::from(j < ones)).collect()
    }

    /// Batches spanning several tiles, with a last tile of one step (which
    /// pairs with no later step) and of a full tile, padded rows included,
    /// both kinds (stored whole, and computed again from checkpoints):
    /// every posterior equals the log-space one, and EM's statistics equal
    /// the sums of the sequences' own posteriors.
    #[test]
    fn tiled_batches_agree_with_log_space() {
        use crate::{FitConfig, Par, em_step, random_model, reference};
        use rand::SeedableRng;
        let (k, f) = (128, 5);
        // Tiles of an odd number of steps (16 would put a step's columns
        // 8 KiB apart with 64 lanes): 17 here, as for 64 lanes of 32 states.
        assert_eq!((Stack::new(64, 69, k).tile_steps, Stack::new(64, 69, k).n_tiles()), (17, 5));
        assert_eq!(Stack::new(64, 1000, 32).tile_steps, 17);
        assert_eq!(Stack::new(64, 69, k).tile_rows(4), 64);
        assert_eq!(Stack::new(64, 85, k).n_tiles(), 5);
        assert!(!Stack::new(64, 69, k).whole(k));
        // Up to TILE_VALUES per array, a batch is one tile; up to
        // ONE_TILE_VALUES it is stored whole.
        assert_eq!(Stack::new(16, 16, k).n_tiles(), 1);
        assert_eq!(Stack::new(64, 13, 32).n_tiles(), 1);
        assert_eq!(Stack::new(64, 64, k).n_tiles(), 4);
        assert!(Stack::new(64, 64, k).whole(k));
        assert_eq!((Stack::new(64, 36, k).n_tiles(), Stack::new(64, 36, k).tile_rows(2)), (3, 64 * 2));
        assert!(Stack::new(64, 36, k).whole(k));
        let truth = random_model(k, f, 4, 0, 1e-3).unwrap();
        let m = random_model(k, f, 9, 0, 1e-3).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let seqs: Vec<Sequence> =
            (0..192).map(|i| truth.sample([32, 65, 81][i / 64] + i % 5, &mut rng).observations).collect();
        assert_eq!(batch_size(k, 85), BATCH);
        let posts = m.posteriors(&seqs, Par::Seq).unwrap();
        let filters = m.filters(&seqs, Par::Seq).unwrap();
        let cfg = FitConfig::new(k).with_emission_floor(0.0).with_pseudocounts(0.0, 0.0, 0.0);
        let step = em_step(&m, &seqs, &cfg).unwrap();
        let (mut start, mut trans, mut occ, mut ones) =
            (vec![0.0; k], Mat::<f64>::zeros(k, k), vec![0.0; k], Mat::<f64>::zeros(k, f));
        let mut total = 0.0;
        for ((s, p), fl) in seqs.iter().zip(&posts).zip(&filters) {
            let (g, xi, ll) = reference::posterior(&m, s);
            let (alpha, _) = reference::filtered(&m, s);
            assert!((p.log_likelihood - ll).abs() < 1e-12 * ll.abs());
            for t in 0..s.len() {
                for j in 0..k {
                    assert!((p.smoothed[(t, j)] - g[(t, j)]).abs() < 1e-12, "smoothed, t {t}, state {j}");
                    assert!((fl.filtered[(t, j)] - alpha[(t, j)]).abs() < 1e-12, "filtered, t {t}, state {j}");
                    occ[j] += g[(t, j)];
                    for (ff, &y) in s.frame(t).iter().enumerate() {
                        ones[(j, ff)] += g[(t, j)] * f64::from(y);
                    }
                }
            }
            for i in 0..k {
                for j in 0..k {
                    assert!((p.expected_transitions[(i, j)] - xi[(i, j)]).abs() < 1e-12, "transitions {i} to {j}");
                }
            }
            for j in 0..k {
                start[j] += g[(0, j)];
            }
            trans += &xi;
            total += ll;
        }
        assert!((step.log_likelihood - total).abs() < 1e-12 * total.abs());
        // Every sequence takes the scaled engine (none is flagged and
        // recomputed in log space, which would hide a wrong tile), in three
        // batches of several tiles, the first stored whole.
        for (b, batch) in seqs.chunks(64).enumerate() {
            let refs: Vec<&Sequence> = batch.iter().collect();
            let em = emissions(&m, &refs);
            assert_eq!((em.stack.n_tiles() > 1, em.stack.whole(k)), (true, b == 0));
            let fw = forward(&m, &em, false);
            assert!(!fw.bad.iter().any(|&x| x));
            assert!(!backward(&m, &em, &fw, |_| ()).bad.iter().any(|&x| x));
        }
        for j in 0..k {
            assert!((step.model.start()[j] - start[j] / 192.0).abs() < 1e-12);
            let out: f64 = (0..k).map(|jj| trans[(j, jj)]).sum();
            for jj in 0..k {
                assert!((step.model.transitions()[(j, jj)] - trans[(j, jj)] / out).abs() < 1e-10);
            }
            for ff in 0..f {
                assert!((step.model.emission()[(j, ff)] - ones[(j, ff)] / occ[j]).abs() < 1e-10);
            }
        }
    }

    /// The mantissa-and-exponent product equals the sum of logarithms, over
    /// normalisers from 1 down to the smallest normal number, and over a
    /// product that would underflow many times over.
    #[test]
    fn log_likelihoods_match_a_sum_of_logs() {
        let n = 3;
        let t_len = 2000;
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let mut c = Vec::new();
        let mut m = Vec::new();
        for r in 0..n * t_len {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let u = (x >> 11) as f64 / (1u64 << 53) as f64;
            // Row 0: near 1; row 1: anywhere down to 1e-300; row 2: extremes.
            c.push(match r % n {
                0 => 1.0 - 0.5 * u,
                1 => (-690.0 * u).exp(),
                _ => [1.0, f64::MIN_POSITIVE, 0.5, 1e-200][r % 4],
            });
            m.push(-3.0 * u);
        }
        // Full rows, then rows that end early: what lies past a row's end
        // (here as extreme as the rest) is left out.
        for lens in [[t_len; 3], [t_len, 1, 777]] {
            let got = log_likelihoods(&c, &m, &lens);
            for (i, g) in got.iter().enumerate() {
                let want: f64 = (0..lens[i]).map(|t| c[t * n + i].ln() + m[t * n + i]).sum();
                assert!((g - want).abs() <= 1e-12 * want.abs(), "row {i} of {lens:?}: {g} vs {want}");
            }
        }
    }

    /// The backward pass alone: state 1 cannot leave itself. Two frames that
    /// favour state 1 by 351 nats each leave state 0 a forward mass of
    /// e^-703 (still normal); two frames that favour state 0 by 356 nats
    /// each leave state 1 a backward mass of e^-712, which is rounded away.
    /// That mass is e^-9 of the posterior at step 1, so the row must go to
    /// log space, and only the `z_t` check can see it.
    #[test]
    fn backward_flags_a_rounded_away_mass_that_weighs() {
        let f = 162;
        let m = BernoulliHmm::new(
            vec![0.5, 0.5],
            Mat::from_fn(2, 2, |i, j| [[0.99, 0.01], [0.0, 1.0]][i][j]),
            Mat::from_fn(2, f, |i, _| if i == 0 { 0.9 } else { 0.1 }),
        )
        .unwrap();
        let past = frame(f, 1);
        let future = frame(f, f);
        let frames = [past.clone(), past, future.clone(), future].concat();
        let s = Sequence::new(f, frames).unwrap();
        let em = emissions(&m, &[&s]);
        assert!(em.strict[0] && !em.bad[0]);
        let fw = forward(&m, &em, false);
        assert!(!fw.bad[0]);
        let bw = backward(&m, &em, &fw, |_| ());
        assert!(bw.bad[0]);
        // And the public result is the exact one.
        let (g, _, _) = crate::reference::posterior(&m, &s);
        let p = m.posterior(&s).unwrap();
        for t in 0..4 {
            for j in 0..2 {
                assert!((p.smoothed[(t, j)] - g[(t, j)]).abs() < 1e-12, "t {t} state {j}");
            }
        }
    }

    /// The forward pass alone: state 1's mass is rounded away after two
    /// frames that favour state 0 by 650 nats. Three later frames favouring
    /// state 1 by 300 nats each could make it grow by e^900, so the row is
    /// flagged; with only frames favouring state 0 afterwards it is kept.
    #[test]
    fn forward_flags_a_rounded_away_mass_only_if_it_could_grow() {
        let f = 296;
        let m = model(f);
        let strong = frame(f, f);
        let revive = frame(f, 80);
        for (tail, want) in [(&strong, false), (&revive, true)] {
            let frames = [strong.clone(), strong.clone(), tail.clone(), tail.clone(), tail.clone()].concat();
            let s = Sequence::new(f, frames).unwrap();
            let em = emissions(&m, &[&s]);
            assert!(em.strict[0] && !em.bad[0]);
            let fw = forward(&m, &em, false);
            assert_eq!(fw.bad[0], want);
        }
    }
}
