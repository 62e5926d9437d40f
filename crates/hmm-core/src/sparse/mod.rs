//! HMMs with **sparse transitions** and **tied emissions**.
//!
//! [`SparseHmm`] has `K` states whose transitions are a list of allowed
//! edges per state (every other entry is a structural zero), and whose
//! emissions come from `G <= K` emission *groups*: state `k` emits with the
//! parameters of group `group(k)`, and every state of a group shares them.
//! Groups emit independent Bernoulli features ([`SparseHmm::new`]) or any
//! family of [`crate::emission`] ([`SparseHmm::with_family`]: categorical,
//! Gaussian, Poisson, independent blocks), and every method takes frames
//! of either kind ([`crate::Frames`]: 0/1 [`crate::Sequence`]s, or
//! [`crate::Recording`]s of values with `NaN` where one is missing,
//! marginalised as by the dense [`crate::Hmm`]).
//! Forward, backward and expected transitions cost `O(T E)` for `E` edges
//! instead of `O(T K^2)`, and emissions `O(T G F)`: execution chains of real
//! tasks have thousands of states and a few edges each.
//!
//! * inference as for the dense [`BernoulliHmm`]: [`SparseHmm::log_likelihood`],
//!   [`SparseHmm::filter`], [`SparseHmm::posterior`] (smoothed marginals and
//!   expected transitions **per edge**), [`SparseHmm::viterbi`], each also on
//!   many sequences, batched and in parallel; [`SparseOnlineFilter`];
//!   [`SparseHmm::propagate`];
//! * Baum-Welch from a given structure ([`SparseHmm::fit`]): tied emission
//!   groups pool the statistics of their states (for another family than
//!   Bernoulli, the family's M-step with hmmlearn's priors,
//!   [`SparseFitConfig::priors`], lost values filled in by their
//!   conditional expectations); start and transitions may be
//!   fixed (EM leaves them alone), learned on the allowed edges, or learned
//!   as one **tied self-transition** per group of states
//!   ([`TransitionLearning`]);
//! * **end states** ([`SparseHmm::with_end_group`]): sequences read as
//!   complete, each path ending by entering one after the last frame, in
//!   every likelihood, posterior, Viterbi path and EM fit;
//! * [`SparseHmm::to_dense`] and [`SparseHmm::from_dense`], exact conversions.
//!
//! Numerics are those of the dense engine: scaled recursions with per-step
//! normalisation, masses below 2.2e-308 rounded to zero with the same
//! proof obligations (module docs of the dense engine), and an exact
//! recomputation of any sequence where the proof fails: the recursions of
//! the log-space reference ([`reference`](mod@reference)), term for term, in numbers
//! of wide range (an `f64` mantissa and an exponent per state and step), a
//! product and a sum per edge where the reference takes an exponential.
//!
//! ```
//! use hmm_core::{Mat, Sequence, sparse::SparseHmm};
//! // A left-to-right chain of three states; states 0 and 2 share one
//! // emission row (group 0), state 1 has its own (group 1).
//! let model = SparseHmm::new(
//!     vec![1.0, 0.0, 0.0],
//!     vec![vec![(0, 0.5), (1, 0.5)], vec![(1, 0.5), (2, 0.5)], vec![(2, 1.0)]],
//!     vec![0, 1, 0],
//!     Mat::from_fn(2, 2, |g, f| if g == f { 0.9 } else { 0.1 }),
//! )?;
//! assert_eq!((model.n_states(), model.n_edges(), model.n_groups()), (3, 5, 2));
//! let s = Sequence::from_rows(&[[1u8, 0], [0, 1], [1, 0]])?;
//! let p = model.posterior(&s)?;
//! // The only way to emit [1, 0] last is to be in state 0 or 2.
//! assert!(p.smoothed[(2, 1)] < 0.2);
//! // Expected transitions, one value per edge, sum to T - 1.
//! assert!((p.expected_transitions.iter().sum::<f64>() - 2.0).abs() < 1e-12);
//! // The same model as a dense one gives the same likelihood.
//! let dense = model.to_dense()?;
//! assert!((dense.log_likelihood(&s)? - p.log_likelihood).abs() < 1e-12);
//! # Ok::<(), hmm_core::HmmError>(())
//! ```

mod em;
mod engine;
mod exact;
mod inference;
mod online;
pub mod reference;

use std::sync::Arc;

use faer::Mat;

use crate::emission::{Bernoulli, Emission};

use crate::model::STOCHASTIC_TOL;
use crate::{BernoulliHmm, Hmm, HmmError};

pub use em::{
    EdgeTerm, EmissionInit, ParametricEdges, SparseFitConfig, SparseFitResult, SparseLearn, TiedEdge,
    TransitionLearning,
};
pub use inference::SparsePosterior;
pub use online::SparseOnlineFilter;

/// The structure of a model: which edges exist and which group each state
/// emits with. Shared (behind an `Arc`) by every model of one EM run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Structure {
    pub(crate) n_states: usize,
    /// States `0 .. n_emitting` emit a frame; the others are silent.
    pub(crate) n_emitting: usize,
    pub(crate) n_groups: usize,
    /// Edges of row `i`: `row_ptr[i] .. row_ptr[i + 1]` (CSR), sorted by destination.
    pub(crate) row_ptr: Vec<usize>,
    /// Destination of each edge.
    pub(crate) dest: Vec<u32>,
    /// Source of each edge.
    pub(crate) src: Vec<u32>,
    /// Incoming entries of state `j`: `in_ptr[j] .. in_ptr[j + 1]`, sorted by source.
    pub(crate) in_ptr: Vec<usize>,
    /// The edge (index into the CSR arrays) of each incoming entry.
    pub(crate) in_edge: Vec<u32>,
    /// Emission group of each state (`u32::MAX` for a silent state).
    pub(crate) group: Vec<u32>,
    /// The group of the end states ([`SparseHmm::with_end_group`]).
    pub(crate) end_group: Option<u32>,
}

impl Structure {
    pub(crate) fn n_edges(&self) -> usize {
        self.dest.len()
    }

    /// Whether the model has silent states.
    pub(crate) fn has_silent(&self) -> bool {
        self.n_emitting < self.n_states
    }
}

/// A hidden Markov model with sparse transitions and tied emissions of any
/// family.
///
/// * `start[k]` = P(H_0 = k)
/// * for each allowed edge `i -> j`, its probability P(H_t+1 = j | H_t = i);
///   every other transition is a structural zero;
/// * the emissions of `G` groups, an [`Emission`] of `G` states: every state
///   `k` of group `g` emits as its state `g`. Built by [`SparseHmm::new`]
///   from Bernoulli probabilities (`emission[(g, f)]` = P(y_t,f = 1 | H_t =
///   k)), by [`SparseHmm::with_family`] from any family.
///
/// Its methods take frames of either kind ([`Frames`](crate::Frames)): [`Sequence`](crate::Sequence)s of
/// 0/1 features, or [`Recording`](crate::Recording)s of `f64` values with
/// `NaN` where a value is missing (marginalised, as [`crate::Hmm`] does).
///
/// Built by a validating constructor (shapes, edge indices, probabilities in
/// [0, 1], rows and start summing to 1 within 1e-6, rescaled when off by
/// more than 1e-12); logarithms and emission tables are computed once.
#[derive(Debug, Clone)]
pub struct SparseHmm {
    pub(crate) structure: Arc<Structure>,
    start: Vec<f64>,
    /// Probability of each edge, CSR order.
    pub(crate) prob: Vec<f64>,
    /// `G` states.
    emission: Emission,
    pub(crate) cache: SparseCache,
}

/// Derived quantities, recomputed only when the parameters change.
#[derive(Debug, Clone)]
pub(crate) struct SparseCache {
    pub(crate) log_start: Vec<f64>,
    /// The states of positive start probability, sorted.
    pub(crate) start_support: Vec<u32>,
    /// `ln` of each edge's probability, CSR order.
    pub(crate) log_prob: Vec<f64>,
    /// The logarithm of each incoming entry's probability (CSC order).
    pub(crate) in_log_prob: Vec<f64>,
    /// Source of each incoming entry.
    pub(crate) in_src: Vec<u32>,
    /// A Bernoulli model's `ln p` and `ln (1 - p)`, row-major `G x F`
    /// (empty for other families).
    pub(crate) log_p: Vec<f64>,
    pub(crate) log_q: Vec<f64>,
    /// For few Bernoulli features: every frame pattern's group log-emissions.
    pub(crate) table: Option<GroupTable>,
    /// The emissions are Bernoulli (the fast paths over 0/1 frames apply).
    pub(crate) bernoulli: bool,
}

/// The emission terms of every frame pattern (code `sum_f y_f 2^f`) for
/// every group.
#[derive(Debug, Clone)]
pub(crate) struct GroupTable {
    /// `exp(l_pg - m_p)`, row-major `b[p * G + g]`.
    pub(crate) b: Vec<f64>,
    /// `m_p = max_g l_pg`.
    pub(crate) shift: Vec<f64>,
    /// The pattern is impossible in every group, or a ratio underflows.
    pub(crate) bad: Vec<bool>,
    /// `max_g l_pg - min_g l_pg`.
    pub(crate) spread: Vec<f64>,
}

const TABLE_MAX_FEATURES: usize = 10;
const TABLE_MAX_ENTRIES: usize = 1 << 20;

impl GroupTable {
    fn new(log_p: &[f64], log_q: &[f64], g_n: usize, f: usize) -> Option<Self> {
        if f > TABLE_MAX_FEATURES || (g_n << f) > TABLE_MAX_ENTRIES {
            return None;
        }
        let n_patterns = 1usize << f;
        let mut b = vec![0.0; n_patterns * g_n];
        let mut shift = vec![0.0; n_patterns];
        let mut bad = vec![false; n_patterns];
        let mut spread = vec![0.0; n_patterns];
        let mut frame = vec![0u8; f];
        for p in 0..n_patterns {
            for (ff, y) in frame.iter_mut().enumerate() {
                *y = u8::from(p >> ff & 1 == 1);
            }
            let row = &mut b[p * g_n..(p + 1) * g_n];
            group_log_emissions(log_p, log_q, f, &frame, row);
            (shift[p], spread[p], bad[p]) = shift_and_scale(row);
        }
        Some(Self { b, shift, bad, spread })
    }
}

/// `ln P(frame | group g)` for every group, summed feature by feature from
/// 0 (the dense model's order, so the two give the same bits).
#[inline(always)]
pub(crate) fn group_log_emissions(log_p: &[f64], log_q: &[f64], f: usize, frame: &[u8], out: &mut [f64]) {
    for (g, o) in out.iter_mut().enumerate() {
        let (lp, lq) = (&log_p[g * f..(g + 1) * f], &log_q[g * f..(g + 1) * f]);
        let mut s = 0.0;
        for ((&y, &a), &b) in frame.iter().zip(lp).zip(lq) {
            s += if y == 1 { a } else { b };
        }
        *o = s;
    }
}

/// Replaces log-emissions `l` by `exp(l - m)` with `m = max l`; returns
/// `(m, max l - min l, bad)` where `bad` says every entry is `-inf` or a
/// finite ratio underflows.
#[inline(always)]
pub(crate) fn shift_and_scale(row: &mut [f64]) -> (f64, f64, bool) {
    let m = row.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let lo = row.iter().copied().fold(f64::INFINITY, f64::min);
    let mut bad = m == f64::NEG_INFINITY;
    for v in row.iter_mut() {
        let d = *v - m;
        bad |= d < crate::engine::EXP_FLOOR && v.is_finite();
        *v = d.exp();
    }
    (m, m - lo, bad)
}

impl PartialEq for SparseHmm {
    fn eq(&self, other: &Self) -> bool {
        self.structure == other.structure
            && self.start == other.start
            && self.prob == other.prob
            && self.emission == other.emission
    }
}

/// Bernoulli emissions from their probabilities, each checked as the
/// constructors always have (`NotAProbability` naming "emission").
pub(crate) fn bernoulli_emission(emission: Mat<f64>) -> Result<Emission, HmmError> {
    for g in 0..emission.nrows() {
        for f in 0..emission.ncols() {
            check_probability("emission", g, f, emission[(g, f)])?;
        }
    }
    Ok(Emission::Bernoulli(Bernoulli::new(emission)?))
}

fn check_probability(what: &'static str, row: usize, col: usize, value: f64) -> Result<(), HmmError> {
    if (0.0..=1.0).contains(&value) { Ok(()) } else { Err(HmmError::NotAProbability { what, row, col, value }) }
}

/// Rescales values that sum to 1 within [`STOCHASTIC_TOL`] (kept bit for
/// bit when within 1e-12).
fn normalise(what: &'static str, row: usize, values: &mut [f64]) -> Result<(), HmmError> {
    let sum: f64 = values.iter().sum();
    if (sum - 1.0).abs() > STOCHASTIC_TOL {
        return Err(HmmError::NotStochastic { what, row, sum });
    }
    if (sum - 1.0).abs() > 1e-12 {
        values.iter_mut().for_each(|x| *x /= sum);
    }
    Ok(())
}

impl SparseHmm {
    /// Builds a model.
    ///
    /// * `start`: length `K`, a distribution;
    /// * `transitions[i]`: the allowed edges `(j, P(j | i))` of state `i`, in
    ///   any order, at least one per state (a final state needs an edge to
    ///   itself); an edge may have probability 0 (allowed, currently unused);
    /// * `groups[k] < G`: the emission group of state `k`;
    /// * `emission`: `G x F`.
    ///
    /// # Errors
    /// [`HmmError::NoStates`], [`HmmError::NoFeatures`], [`HmmError::Shape`]
    /// (`transitions` or `groups` not of length `K`, no emission rows),
    /// [`HmmError::EmptyRow`], [`HmmError::BadEdge`] (destination out of
    /// range, or given twice), [`HmmError::BadGroup`],
    /// [`HmmError::NotAProbability`], [`HmmError::NotStochastic`].
    pub fn new(
        start: Vec<f64>,
        transitions: Vec<Vec<(usize, f64)>>,
        groups: Vec<usize>,
        emission: Mat<f64>,
    ) -> Result<Self, HmmError> {
        Self::with_silent_states(start, transitions, groups.into_iter().map(Some).collect(), emission)
    }

    /// Builds a model with **silent states**: states that emit no frame and
    /// are passed through between two frames (`groups[k] = None`). A path
    /// from one frame's state to the next frame's may go through any number
    /// of silent states, each edge with its probability: a step that can be
    /// skipped, a shared "next step begins here" hub, any mixture of many
    /// destinations that many states share.
    ///
    /// The silent states must come after every emitting one, and edges
    /// between silent states must go to a higher index (so they form no
    /// cycle, and one pass in index order resolves them). The start
    /// distribution gives them no mass, and the model must have at least
    /// one emitting state. Otherwise as [`SparseHmm::new`].
    ///
    /// What changes with silent states: filtered and smoothed marginals
    /// are 0 on them (they are never at a frame); the expected count of an
    /// edge sums every passage through it between consecutive frames, so
    /// the counts no longer sum to `T - 1`; [`SparseHmm::propagate`] and
    /// the online filter step through them; Viterbi paths list the emitting
    /// states only; [`SparseHmm::to_dense`] eliminates them.
    ///
    /// # Errors
    /// As [`SparseHmm::new`], and [`HmmError::BadEdge`] for an edge from a
    /// silent state to itself or to a silent state of lower index,
    /// [`HmmError::InvalidOption`] (`groups`) for a silent state before an
    /// emitting one or no emitting state, [`HmmError::NotAProbability`] for
    /// start mass on a silent state.
    pub fn with_silent_states(
        start: Vec<f64>,
        transitions: Vec<Vec<(usize, f64)>>,
        groups: Vec<Option<usize>>,
        emission: Mat<f64>,
    ) -> Result<Self, HmmError> {
        let (g_n, f) = (emission.nrows(), emission.ncols());
        Self::assemble(start, transitions, groups, (g_n, f), || bernoulli_emission(emission))
    }

    /// Builds a model whose groups emit with `emission`, an [`Emission`] of
    /// any family with one state per group (state `g` is group `g`'s
    /// emission); `groups[k] = None` makes state `k` silent. Otherwise as
    /// [`SparseHmm::with_silent_states`].
    ///
    /// ```
    /// use hmm_core::emission::{Emission, Gaussian};
    /// use hmm_core::{Mat, Recording, SparseHmm};
    /// // Two steps in turn, each lasting a geometric number of frames; the
    /// // first emits near 0, the second near 3 (one feature, variance 1).
    /// let emission = Emission::Gaussian(Gaussian::diag(
    ///     Mat::from_fn(2, 1, |g, _| 3.0 * g as f64),
    ///     &Mat::from_fn(2, 1, |_, _| 1.0),
    /// )?);
    /// let model = SparseHmm::with_family(
    ///     vec![1.0, 0.0],
    ///     vec![vec![(0, 0.8), (1, 0.2)], vec![(1, 1.0)]],
    ///     vec![Some(0), Some(1)],
    ///     emission,
    /// )?;
    /// // The second value is missing: it is marginalised.
    /// let r = Recording::new(1, vec![0.1, f64::NAN, 2.9, 3.2])?;
    /// let p = model.posterior(&r)?;
    /// assert!(p.smoothed[(3, 1)] > 0.99);
    /// # Ok::<(), hmm_core::HmmError>(())
    /// ```
    ///
    /// # Errors
    /// As [`SparseHmm::with_silent_states`] (a group index must be below
    /// the emission's number of states).
    pub fn with_family(
        start: Vec<f64>,
        transitions: Vec<Vec<(usize, f64)>>,
        groups: Vec<Option<usize>>,
        emission: Emission,
    ) -> Result<Self, HmmError> {
        let (g_n, f) = (emission.n_states(), emission.n_features());
        Self::assemble(start, transitions, groups, (g_n, f), || Ok(emission))
    }

    fn assemble(
        start: Vec<f64>,
        transitions: Vec<Vec<(usize, f64)>>,
        groups: Vec<Option<usize>>,
        (g_n, n_features): (usize, usize),
        emission: impl FnOnce() -> Result<Emission, HmmError>,
    ) -> Result<Self, HmmError> {
        let k = start.len();
        if k == 0 {
            return Err(HmmError::NoStates);
        }
        if n_features == 0 {
            return Err(HmmError::NoFeatures);
        }
        let shape = |what, rows, cols, found_rows, found_cols| HmmError::Shape {
            what,
            expected_rows: rows,
            expected_cols: cols,
            found_rows,
            found_cols,
        };
        if transitions.len() != k {
            return Err(shape("transitions", k, k, transitions.len(), k));
        }
        if groups.len() != k {
            return Err(shape("groups", k, 1, groups.len(), 1));
        }
        if g_n == 0 {
            return Err(shape("emission", 1, n_features, 0, n_features));
        }
        if let Some((state, group)) =
            groups.iter().enumerate().find_map(|(k, g)| g.filter(|&g| g >= g_n).map(|g| (k, g)))
        {
            return Err(HmmError::BadGroup { state, group, n_groups: g_n });
        }
        let n_emitting = groups.iter().take_while(|g| g.is_some()).count();
        if let Some(state) = (n_emitting..k).find(|&j| groups[j].is_some()) {
            return Err(HmmError::InvalidOption {
                option: "groups",
                reason: format!("state {state} emits after silent state {n_emitting}: silent states must come last"),
            });
        }
        if n_emitting == 0 {
            return Err(HmmError::InvalidOption { option: "groups", reason: "every state is silent".into() });
        }
        if let Some(col) = (n_emitting..k).find(|&j| start[j] != 0.0) {
            return Err(HmmError::NotAProbability {
                what: "start (of a silent state, which must be 0)",
                row: 0,
                col,
                value: start[col],
            });
        }
        if k > u32::MAX as usize || g_n > u32::MAX as usize {
            return Err(shape("transitions", u32::MAX as usize, 0, k, 0));
        }
        let mut row_ptr = Vec::with_capacity(k + 1);
        row_ptr.push(0);
        let mut dest = Vec::new();
        let mut prob = Vec::new();
        for (i, mut row) in transitions.into_iter().enumerate() {
            if row.is_empty() {
                return Err(HmmError::EmptyRow { row: i });
            }
            row.sort_by_key(|&(j, _)| j);
            for (e, &(j, p)) in row.iter().enumerate() {
                if j >= k {
                    return Err(HmmError::BadEdge { row: i, col: j, reason: format!("there are {k} states") });
                }
                if i >= n_emitting && j >= n_emitting && j <= i {
                    return Err(HmmError::BadEdge {
                        row: i,
                        col: j,
                        reason: "an edge between silent states must go to a higher index".to_owned(),
                    });
                }
                if e > 0 && row[e - 1].0 == j {
                    return Err(HmmError::BadEdge { row: i, col: j, reason: "given twice".to_owned() });
                }
                check_probability("transitions", i, j, p)?;
            }
            let mut values: Vec<f64> = row.iter().map(|&(_, p)| p).collect();
            normalise("transitions", i, &mut values)?;
            dest.extend(row.iter().map(|&(j, _)| j as u32));
            prob.extend(values);
            row_ptr.push(dest.len());
        }
        let group = groups.into_iter().map(|g| g.map_or(u32::MAX, |g| g as u32)).collect();
        let structure = Structure::new(k, n_emitting, g_n, row_ptr, dest, group);
        Self::with_structure(Arc::new(structure), start, prob, emission()?)
    }

    /// A model with one emission row per state (no tying).
    ///
    /// # Errors
    /// As [`SparseHmm::new`].
    pub fn untied(start: Vec<f64>, transitions: Vec<Vec<(usize, f64)>>, emission: Mat<f64>) -> Result<Self, HmmError> {
        let groups = (0..start.len()).collect();
        Self::new(start, transitions, groups, emission)
    }

    /// The same parameters on a shared structure: validates the values
    /// only. `prob` is in CSR order.
    pub(crate) fn with_structure(
        structure: Arc<Structure>,
        start: Vec<f64>,
        prob: Vec<f64>,
        emission: Emission,
    ) -> Result<Self, HmmError> {
        let k = structure.n_states;
        if start.len() != k {
            return Err(HmmError::Shape {
                what: "start",
                expected_rows: 1,
                expected_cols: k,
                found_rows: 1,
                found_cols: start.len(),
            });
        }
        if emission.n_states() != structure.n_groups || emission.n_features() == 0 {
            return Err(HmmError::Shape {
                what: "emission",
                expected_rows: structure.n_groups,
                expected_cols: emission.n_features().max(1),
                found_rows: emission.n_states(),
                found_cols: emission.n_features(),
            });
        }
        let mut start = start;
        for (col, &v) in start.iter().enumerate() {
            check_probability("start", 0, col, v)?;
        }
        normalise("start", 0, &mut start)?;
        let mut prob = prob;
        for i in 0..k {
            let r = structure.row_ptr[i]..structure.row_ptr[i + 1];
            for e in r.clone() {
                check_probability("transitions", i, structure.dest[e] as usize, prob[e])?;
            }
            normalise("transitions", i, &mut prob[r])?;
        }
        let cache = SparseCache::new(&structure, &start, &prob, &emission);
        Ok(Self { structure, start, prob, emission, cache })
    }

    /// The dense model's structure: one edge for every positive transition,
    /// one group per state.
    #[must_use]
    pub fn from_dense(model: &BernoulliHmm) -> Self {
        let k = model.n_states();
        let a = model.transitions();
        let rows = (0..k).map(|i| (0..k).filter(|&j| a[(i, j)] > 0.0).map(|j| (j, a[(i, j)])).collect()).collect();
        Self::untied(model.start().to_vec(), rows, model.emission().to_owned())
            .expect("a valid dense model is a valid sparse one")
    }

    /// The same model with a dense `K x K` transition matrix (structural
    /// zeros as 0) and a `K x F` emission matrix (each state its group's row).
    /// Silent states are eliminated: the dense model has the emitting states
    /// only (same indices), and `P(j | i)` sums every path from `i` to `j`
    /// through silent states.
    ///
    /// # Errors
    /// None for a valid model in practice; the dense constructor's errors are passed on.
    pub fn to_dense(&self) -> Result<BernoulliHmm, HmmError> {
        self.no_end_states()?;
        let (k, f) = (self.n_emitting(), self.n_features());
        let mut a = Mat::zeros(k, k);
        for i in 0..k {
            let row = self.propagate_unit(i);
            for (j, &p) in row.iter().enumerate().take(k) {
                a[(i, j)] = p;
            }
        }
        let Some(p) = self.probabilities() else {
            return Err(HmmError::InvalidOption {
                option: "emission",
                reason: "a BernoulliHmm needs Bernoulli emissions: use to_hmm".into(),
            });
        };
        let e = Mat::from_fn(k, f, |s, ff| p[(self.group(s), ff)]);
        BernoulliHmm::new(self.start[..k].to_vec(), a, e)
    }

    /// The same model as a dense [`Hmm`] of its emission family: dense
    /// transitions as [`SparseHmm::to_dense`] (silent states eliminated),
    /// each emitting state its group's emission.
    ///
    /// # Errors
    /// None for a valid model in practice; the dense constructor's errors are passed on.
    pub fn to_hmm(&self) -> Result<Hmm, HmmError> {
        self.no_end_states()?;
        let k = self.n_emitting();
        let mut a = Mat::zeros(k, k);
        for i in 0..k {
            let row = self.propagate_unit(i);
            for (j, &p) in row.iter().enumerate().take(k) {
                a[(i, j)] = p;
            }
        }
        let groups: Vec<usize> = (0..k).map(|s| self.group(s)).collect();
        Hmm::new(self.start[..k].to_vec(), a, self.emission.select(&groups)?)
    }

    /// A dense model has no end states: [`HmmError::InvalidOption`] naming
    /// them if this one has.
    fn no_end_states(&self) -> Result<(), HmmError> {
        match self.end_group() {
            Some(g) => Err(HmmError::InvalidOption {
                option: "end_group",
                reason: format!("a dense model has no end states (group {g} of this one): leave them out first"),
            }),
            None => Ok(()),
        }
    }

    /// The model with **end states**: the states of emission group `g`
    /// emit no frame; a sequence of `T` frames is a path of emitting states
    /// for its frames that enters an end state right after the last one
    /// (through silent states, as between two frames). Every likelihood,
    /// posterior, Viterbi path and EM fit then reads each sequence as
    /// complete: `P(y) = sum over paths of P(path, y, an end state entered
    /// after frame T - 1)`, and EM counts the transitions into the end
    /// states (one passage per sequence: the expected transitions of a
    /// posterior sum to `T`, not `T - 1`). Group `g`'s emission row is never
    /// used and never learned. Filters ([`SparseHmm::filter`], the online
    /// one) read the frames seen so far: an end state takes no mass there
    /// (it emits no frame), and the end is not known yet.
    ///
    /// # Errors
    /// [`HmmError::InvalidOption`] (`end_group`) for a group that does not
    /// exist or that no state emits with.
    pub fn with_end_group(mut self, g: usize) -> Result<Self, HmmError> {
        let s = &self.structure;
        if g >= s.n_groups || !s.group.contains(&(g as u32)) {
            return Err(HmmError::InvalidOption {
                option: "end_group",
                reason: format!("group {g} is not one of the {} groups that states emit with", s.n_groups),
            });
        }
        let mut s = (**s).clone();
        s.end_group = Some(g as u32);
        self.structure = Arc::new(s);
        Ok(self)
    }

    /// The group of the end states ([`SparseHmm::with_end_group`]), if any.
    #[must_use]
    pub fn end_group(&self) -> Option<usize> {
        self.structure.end_group.map(|g| g as usize)
    }

    /// The distribution one frame after emitting state `i` (silent states
    /// passed through).
    fn propagate_unit(&self, i: usize) -> Vec<f64> {
        let mut p = vec![0.0; self.n_states()];
        p[i] = 1.0;
        self.propagate(&p, 1)
    }

    /// Number of states `K` (silent states included).
    #[must_use]
    pub fn n_states(&self) -> usize {
        self.structure.n_states
    }

    /// Number of states that emit frames: states `0 .. n_emitting()`; the
    /// others are silent ([`SparseHmm::with_silent_states`]).
    #[must_use]
    pub fn n_emitting(&self) -> usize {
        self.structure.n_emitting
    }

    /// Whether state `k` is silent.
    #[must_use]
    pub fn is_silent(&self, k: usize) -> bool {
        k >= self.structure.n_emitting
    }

    /// Number of features `F`.
    #[must_use]
    pub fn n_features(&self) -> usize {
        self.emission.n_features()
    }

    /// Number of emission groups `G`.
    #[must_use]
    pub fn n_groups(&self) -> usize {
        self.structure.n_groups
    }

    /// Number of allowed transitions `E`.
    #[must_use]
    pub fn n_edges(&self) -> usize {
        self.structure.n_edges()
    }

    /// Start distribution, length `K`.
    #[must_use]
    pub fn start(&self) -> &[f64] {
        &self.start
    }

    /// The allowed edges of state `i` as `(destination, probability)`,
    /// sorted by destination.
    ///
    /// # Panics
    /// If `i >= K`, like slice indexing.
    pub fn edges(&self, i: usize) -> impl ExactSizeIterator<Item = (usize, f64)> + '_ {
        let r = self.structure.row_ptr[i]..self.structure.row_ptr[i + 1];
        self.structure.dest[r.clone()].iter().zip(&self.prob[r]).map(|(&j, &p)| (j as usize, p))
    }

    /// Index of edge `i -> j` (the position of its value in
    /// [`SparseHmm::transition_values`] and in
    /// [`SparsePosterior::expected_transitions`]), if it is allowed.
    #[must_use]
    pub fn edge_index(&self, i: usize, j: usize) -> Option<usize> {
        if i >= self.n_states() {
            return None;
        }
        let r = self.structure.row_ptr[i]..self.structure.row_ptr[i + 1];
        self.structure.dest[r.clone()].binary_search(&(j as u32)).ok().map(|p| r.start + p)
    }

    /// `(source, destination)` of every edge, in edge-index order (by
    /// source, then destination).
    pub fn edge_list(&self) -> impl ExactSizeIterator<Item = (usize, usize)> + '_ {
        self.structure.src.iter().zip(&self.structure.dest).map(|(&i, &j)| (i as usize, j as usize))
    }

    /// The probability of every edge, in edge-index order.
    #[must_use]
    pub fn transition_values(&self) -> &[f64] {
        &self.prob
    }

    /// P(H_t+1 = j | H_t = i): the edge's probability, 0 for a structural zero.
    #[must_use]
    pub fn transition(&self, i: usize, j: usize) -> f64 {
        self.edge_index(i, j).map_or(0.0, |e| self.prob[e])
    }

    /// The emission group of state `k` (`usize::MAX` for a silent state:
    /// see [`SparseHmm::emission_group`]).
    ///
    /// # Panics
    /// If `k >= K`.
    #[must_use]
    pub fn group(&self, k: usize) -> usize {
        self.emission_group(k).unwrap_or(usize::MAX)
    }

    /// The emission group of state `k`, `None` for a silent state.
    ///
    /// # Panics
    /// If `k >= K`.
    #[must_use]
    pub fn emission_group(&self, k: usize) -> Option<usize> {
        let g = self.structure.group[k];
        (g != u32::MAX).then_some(g as usize)
    }

    /// The groups' emissions (an [`Emission`] of `G` states).
    #[must_use]
    pub fn emission(&self) -> &Emission {
        &self.emission
    }

    /// A Bernoulli model's emission probabilities P(feature = 1 | group),
    /// `G x F`; `None` for another family.
    #[must_use]
    pub fn probabilities(&self) -> Option<faer::MatRef<'_, f64>> {
        match &self.emission {
            Emission::Bernoulli(b) => Some(b.probabilities()),
            _ => None,
        }
    }

    /// The same structure and transitions with other Bernoulli emissions
    /// (`G x F`).
    ///
    /// # Errors
    /// [`HmmError::Shape`], [`HmmError::NotAProbability`].
    pub fn with_emission(&self, emission: Mat<f64>) -> Result<Self, HmmError> {
        if emission.nrows() != self.n_groups() || emission.ncols() == 0 {
            return Err(HmmError::Shape {
                what: "emission",
                expected_rows: self.n_groups(),
                expected_cols: emission.ncols().max(1),
                found_rows: emission.nrows(),
                found_cols: emission.ncols(),
            });
        }
        self.replace_emission(bernoulli_emission(emission)?)
    }

    /// The same structure and transitions with other emissions, of any
    /// family (`G` states).
    ///
    /// # Errors
    /// [`HmmError::Shape`].
    pub fn replace_emission(&self, emission: Emission) -> Result<Self, HmmError> {
        Self::with_structure(Arc::clone(&self.structure), self.start.clone(), self.prob.clone(), emission)
    }

    /// The same structure with other start and edge probabilities (`values`
    /// in edge-index order).
    ///
    /// # Errors
    /// [`HmmError::Shape`], [`HmmError::NotAProbability`],
    /// [`HmmError::NotStochastic`].
    pub fn with_values(&self, start: Vec<f64>, values: Vec<f64>) -> Result<Self, HmmError> {
        if values.len() != self.n_edges() {
            return Err(HmmError::Shape {
                what: "transitions",
                expected_rows: 1,
                expected_cols: self.n_edges(),
                found_rows: 1,
                found_cols: values.len(),
            });
        }
        Self::with_structure(Arc::clone(&self.structure), start, values, self.emission.clone())
    }

    /// Pushes a state distribution `d` frames through the transitions
    /// (through the silent states between frames, which end with no mass).
    #[must_use]
    pub fn propagate(&self, p: &[f64], d: usize) -> Vec<f64> {
        let s = &self.structure;
        let k = self.n_states();
        let mut cur = p.to_vec();
        let mut next = vec![0.0; k];
        let scatter = |next: &mut [f64], i: usize, pi: f64| {
            let r = s.row_ptr[i]..s.row_ptr[i + 1];
            for (&j, &a) in s.dest[r.clone()].iter().zip(&self.prob[r]) {
                next[j as usize] += pi * a;
            }
        };
        for _ in 0..d {
            next.fill(0.0);
            for (i, &pi) in cur.iter().enumerate().take(s.n_emitting) {
                if pi != 0.0 {
                    scatter(&mut next, i, pi);
                }
            }
            for i in s.n_emitting..k {
                let pi = std::mem::take(&mut next[i]);
                if pi != 0.0 {
                    scatter(&mut next, i, pi);
                }
            }
            std::mem::swap(&mut cur, &mut next);
        }
        cur
    }

    /// The expectation one frame ahead of a value `v` on the states:
    /// `out[i] = E[v(x_t+1) | x_t = i] = sum_j A_ij v_j` for every emitting
    /// state `i`, the silent states between two frames passed through
    /// (their entries of `v` are not read; theirs in `out` are the value on
    /// entering them). The adjoint of [`SparseHmm::propagate`]: `p . (A v)
    /// = (p A) . v`. For quantities over a horizon, such as the probability
    /// that something happens in the next frames, by backward recursion.
    ///
    /// # Panics
    /// If `v` has not one entry per state.
    #[must_use]
    pub fn expect_next(&self, v: &[f64]) -> Vec<f64> {
        let s = &self.structure;
        let k = self.n_states();
        assert_eq!(v.len(), k, "one value per state");
        let mut out = vec![0.0; k];
        let pull = |out: &[f64], i: usize| -> f64 {
            let r = s.row_ptr[i]..s.row_ptr[i + 1];
            s.dest[r.clone()]
                .iter()
                .zip(&self.prob[r])
                .map(|(&j, &a)| a * if (j as usize) < s.n_emitting { v[j as usize] } else { out[j as usize] })
                .sum()
        };
        // Silent edges go to higher indices: the last silent state first.
        for i in (s.n_emitting..k).rev() {
            out[i] = pull(&out, i);
        }
        for i in 0..s.n_emitting {
            out[i] = pull(&out, i);
        }
        out
    }

    /// `ln P(frame | state)` of every state of `frame` (length `F`, values
    /// 0 or 1; not checked), written into `out` (length `K`; `-inf` for the
    /// silent states, which emit nothing).
    pub(crate) fn log_emission_states(&self, frame: &[u8], out: &mut [f64]) {
        let mut per_group = vec![0.0; self.n_groups()];
        group_log_emissions(&self.cache.log_p, &self.cache.log_q, self.n_features(), frame, &mut per_group);
        self.spread_to_states(&per_group, out);
    }

    /// `ln P(frame | state)` of every state of a frame of values (`NaN`
    /// missing; checked by [`Emission::check_frames`]), as
    /// [`SparseHmm::log_emission_states`].
    pub(crate) fn log_emission_values(&self, frame: &[f64], out: &mut [f64]) {
        let mut per_group = Mat::zeros(1, self.n_groups());
        self.emission.log_probs(faer::MatRef::from_row_major_slice(frame, 1, frame.len()), &mut per_group);
        let row: Vec<f64> = (0..self.n_groups()).map(|g| per_group[(0, g)]).collect();
        self.spread_to_states(&row, out);
    }

    /// Per-state log-emissions of a frame from its groups' (`-inf` for the
    /// silent states and the end states, which emit no frame).
    fn spread_to_states(&self, per_group: &[f64], out: &mut [f64]) {
        let end = self.structure.end_group;
        for (o, &g) in out.iter_mut().zip(&self.structure.group) {
            *o = if g == u32::MAX || Some(g) == end { f64::NEG_INFINITY } else { per_group[g as usize] };
        }
    }
}

impl Structure {
    fn new(
        n_states: usize,
        n_emitting: usize,
        n_groups: usize,
        row_ptr: Vec<usize>,
        dest: Vec<u32>,
        group: Vec<u32>,
    ) -> Self {
        let e_n = dest.len();
        let mut src = vec![0u32; e_n];
        for i in 0..n_states {
            src[row_ptr[i]..row_ptr[i + 1]].fill(i as u32);
        }
        let mut count = vec![0usize; n_states + 1];
        for &j in &dest {
            count[j as usize + 1] += 1;
        }
        for j in 0..n_states {
            count[j + 1] += count[j];
        }
        let in_ptr = count.clone();
        let mut fill = count;
        let mut in_edge = vec![0u32; e_n];
        // Edges are visited by source, so each state's incoming entries come
        // out sorted by source.
        for (e, &j) in dest.iter().enumerate() {
            let slot = &mut fill[j as usize];
            in_edge[*slot] = e as u32;
            *slot += 1;
        }
        Self { n_states, n_emitting, n_groups, row_ptr, dest, src, in_ptr, in_edge, group, end_group: None }
    }
}

impl SparseCache {
    fn new(s: &Structure, start: &[f64], prob: &[f64], emission: &Emission) -> Self {
        let (log_p, log_q, table) = match emission {
            Emission::Bernoulli(b) => {
                let e = b.probabilities();
                let (g_n, f) = (e.nrows(), e.ncols());
                let log_p: Vec<f64> = (0..g_n * f).map(|x| e[(x / f, x % f)].ln()).collect();
                let log_q: Vec<f64> = (0..g_n * f).map(|x| (-e[(x / f, x % f)]).ln_1p()).collect();
                let table = GroupTable::new(&log_p, &log_q, g_n, f);
                (log_p, log_q, table)
            }
            _ => (Vec::new(), Vec::new(), None),
        };
        let log_prob: Vec<f64> = prob.iter().map(|p| p.ln()).collect();
        let in_log_prob = s.in_edge.iter().map(|&e| log_prob[e as usize]).collect();
        let in_src = s.in_edge.iter().map(|&e| s.src[e as usize]).collect();
        Self {
            log_start: start.iter().map(|p| p.ln()).collect(),
            start_support: (0..start.len() as u32).filter(|&j| start[j as usize] > 0.0).collect(),
            log_prob,
            in_log_prob,
            in_src,
            log_p,
            log_q,
            table,
            bernoulli: matches!(emission, Emission::Bernoulli(_)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pattern table is built for at most `TABLE_MAX_FEATURES`
    /// features and `TABLE_MAX_ENTRIES` entries (`G 2^F`), and holds each
    /// pattern's terms (by hand: one feature of probability 1/4 in group 0
    /// and 1/2 in group 1).
    #[test]
    fn the_pattern_table_stays_within_its_bounds() {
        let table = |g_n: usize, f: usize| {
            let (lp, lq) = (vec![0.5f64.ln(); g_n * f], vec![0.5f64.ln(); g_n * f]);
            GroupTable::new(&lp, &lq, g_n, f)
        };
        assert!(table(1024, 10).is_some());
        assert!(table(1025, 10).is_none());
        assert!(table(1, 11).is_none());
        let t = GroupTable::new(&[0.25f64.ln(), 0.5f64.ln()], &[0.75f64.ln(), 0.5f64.ln()], 2, 1).unwrap();
        // Pattern 0 (unseen): ln 3/4 and ln 1/2; pattern 1 (seen): ln 1/4 and ln 1/2.
        assert_eq!(t.shift, vec![0.75f64.ln(), 0.5f64.ln()]);
        assert!((t.b[1] - 2.0 / 3.0).abs() < 1e-15 && t.b[0] == 1.0);
        assert!((t.b[2] - 0.5).abs() < 1e-15 && t.b[3] == 1.0);
        assert!((t.spread[0] - 1.5f64.ln()).abs() < 1e-15 && (t.spread[1] - 2f64.ln()).abs() < 1e-15);
        assert_eq!(t.bad, vec![false, false]);
    }
}
