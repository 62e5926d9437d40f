//! Baum-Welch for the sparse model: tied emissions, fixed or learned
//! transitions on the allowed edges, tied self-transitions.

use std::sync::Arc;

use faer::{Mat, MatRef, Par};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::em::{Acceleration, EMPTY, FLUSH, StopReason, below, chacha_key, iterate, iterate_squarem, unit_open};
use crate::emission::{self, Priors};
use crate::exec::Executor;
use crate::frames::sealed::Values;
use crate::sparse::{SparseHmm, engine, exact};
use crate::{Frames, HmmError};

/// How the transitions are learned.
#[derive(Debug, Clone, PartialEq, Default)]
#[non_exhaustive]
pub enum TransitionLearning {
    /// Left as they are.
    Fixed,
    /// Every allowed edge is learned (each row renormalised over its edges;
    /// structural zeros stay zero).
    #[default]
    Free,
    /// One self-transition probability `rho_s` per group `s` of states,
    /// learned by EM; the rest of each row keeps the proportions it has in
    /// the initial model, scaled to `1 - rho_s`:
    /// `a_ij = rho_s [i = j] + (1 - rho_s) b_ij`. `groups[k]` is the stay
    /// group of state `k` (`None`: the row is fixed). A state in a group
    /// needs an edge to itself and a positive probability of leaving in
    /// the initial model. The M-step is exact:
    /// `rho_s = sum_{i in s} E[i -> i] / sum_{i in s} E[i -> any]`.
    /// The same as [`TransitionLearning::TiedEdges`] with every tied edge
    /// a self-transition.
    TiedStay {
        /// The stay group of each state.
        groups: Vec<Option<usize>>,
    },
    /// One probability `rho_s` per group `s`, shared by one designated edge
    /// of every state of the group (a "continue" edge, to any
    /// destination); the rest of each row keeps its initial proportions,
    /// scaled to `1 - rho_s`. For instance, a chain of duration states
    /// `(leaf, 1) -> (leaf, 2) -> ...` whose continuation probabilities are
    /// tied per leaf and frame count. The M-step is exact:
    /// `rho_s = sum_{i in s} E[tied edge of i] / sum_{i in s} E[i -> any]`.
    /// A state with a tied edge needs another edge with positive initial
    /// probability.
    TiedEdges {
        /// For each state, its group and the destination of its tied edge.
        edges: Vec<Option<TiedEdge>>,
    },
    /// Edges whose probabilities are polynomials in a few shared
    /// parameters, each parameter one option of a categorical decision:
    /// `P(i -> j) = sum_terms c prod_m theta_m` ([`ParametricEdges`]). The
    /// complete data of this EM are the decisions behind each transition
    /// (which term was taken), so the M-step is exact:
    /// `theta_m = N_m / sum_{m' in its categorical} N_m'`, with `N_m` the
    /// expected number of times option `m` was taken (each edge's expected
    /// count shared among its terms in proportion to their values, each
    /// term counting its factors). For instance, per-step rates of
    /// skipping, swapping or inserting a step, shared by every state of a
    /// task, on edges whose other factors are the task's own
    /// probabilities. The states whose edges are not listed keep their
    /// transitions; the initial transitions of a fit are the terms at the
    /// initial values.
    Parametric(ParametricEdges),
}

/// One term of a parametric edge probability: `coefficient x` the product
/// of the parameters in `factors` (a parameter given twice is squared).
#[derive(Debug, Clone, PartialEq)]
pub struct EdgeTerm {
    /// A constant factor, at least 0.
    pub coefficient: f64,
    /// The parameters multiplied in (indices into [`ParametricEdges::values`]).
    pub factors: Vec<usize>,
}

/// The parametric edges of [`TransitionLearning::Parametric`].
#[derive(Debug, Clone, PartialEq)]
pub struct ParametricEdges {
    /// The categorical decisions: each lists the parameters that are its
    /// options (they sum to 1); every parameter belongs to exactly one.
    pub categoricals: Vec<Vec<usize>>,
    /// The initial value of every parameter.
    pub values: Vec<f64>,
    /// The parametric edges, `(from, to, terms)`: every edge of a state
    /// that has one here must be here, and its edges' terms must sum to 1
    /// for every value of the parameters (checked at the initial values and
    /// at uniform ones).
    pub edges: Vec<(usize, usize, Vec<EdgeTerm>)>,
}

impl ParametricEdges {
    /// The probability of every parametric edge at `values`, in the order of
    /// [`ParametricEdges::edges`].
    #[must_use]
    pub fn probabilities(&self, values: &[f64]) -> Vec<f64> {
        self.edges.iter().map(|(_, _, terms)| evaluate(terms, values)).collect()
    }
}

fn term_value(t: &EdgeTerm, values: &[f64]) -> f64 {
    t.factors.iter().fold(t.coefficient, |acc, &m| acc * values[m])
}

fn evaluate(terms: &[EdgeTerm], values: &[f64]) -> f64 {
    terms.iter().map(|t| term_value(t, values)).sum()
}

/// The tied edge of one state (see [`TransitionLearning::TiedEdges`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TiedEdge {
    /// The group whose probability the edge takes.
    pub group: usize,
    /// The destination of the edge.
    pub to: usize,
}

/// Which parameters the M-step updates.
#[derive(Debug, Clone, PartialEq)]
pub struct SparseLearn {
    /// Start distribution (zeros stay zero).
    pub start: bool,
    /// Transitions.
    pub transitions: TransitionLearning,
    /// Emission rows (one per group, pooling the statistics of its states).
    pub emission: bool,
}

impl Default for SparseLearn {
    fn default() -> Self {
        Self { start: true, transitions: TransitionLearning::Free, emission: true }
    }
}

/// Where the emissions of each restart start (start and transitions always
/// start from the model [`SparseHmm::fit`] is called on).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum EmissionInit {
    /// The model's own emissions (one restart only).
    Model,
    /// Uniform on (0, 1), clamped to the floor; ChaCha8 keyed by `seed`,
    /// stream = restart index.
    Random {
        /// The seed.
        seed: u64,
    },
    /// Each group's row is the mean of `frames` frames drawn uniformly from
    /// all frames, shrunk halfway towards 0.5 (`p = 0.25 + 0.5 * mean`).
    FromData {
        /// The seed; restart `r` uses stream `r`.
        seed: u64,
        /// Frames averaged per group (at least 1).
        frames: usize,
    },
}

/// Settings of [`SparseHmm::fit`]. Build with [`SparseFitConfig::new`] and
/// the `with_*` methods.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct SparseFitConfig {
    /// Most M-steps per restart (default 200).
    pub max_iterations: usize,
    /// Stop when the relative change of the objective is below this (default 1e-6).
    pub tolerance: f64,
    /// Restarts; the best final objective wins, ties to the lowest index (default 1).
    pub restarts: usize,
    /// Initial emissions of each restart (default [`EmissionInit::Model`]).
    pub init: EmissionInit,
    /// Emission probabilities are kept in `[floor, 1 - floor]` (default 1e-6).
    pub emission_floor: f64,
    /// Beta(1 + a, 1 + a) prior pseudocount on each emission probability (default 0).
    pub emission_pseudocount: f64,
    /// What is learned (default: start, every edge, emissions).
    pub learn: SparseLearn,
    /// Emission groups kept as the model has them, by every restart's
    /// initialisation and every M-step (default none): a fixed background
    /// row beside learned ones.
    pub fixed_groups: Vec<usize>,
    /// Emission groups that every restart starts from the model's row (then
    /// learned as the others), whatever [`SparseFitConfig::init`] draws for
    /// the rest (default none): a row with a known starting point.
    pub model_start_groups: Vec<usize>,
    /// Parallelism of the E-step (default all threads of the global pool).
    pub parallelism: Par,
    /// How EM moves between iterations (default plain EM). SQUAREM
    /// extrapolates Bernoulli emissions, diagonal Gaussian ones (means, and
    /// variances in log space), Poisson ones (rates in log space),
    /// categorical ones (their rows linearly) and independent blocks of
    /// these; full, spherical and tied Gaussians are fitted by plain EM
    /// whatever this says.
    pub acceleration: Acceleration,
    /// The M-step's priors for emissions of another family than Bernoulli
    /// (hmmlearn's, [`Priors`]; default none beyond hmmlearn's defaults).
    /// Bernoulli emissions use [`SparseFitConfig::emission_floor`] and
    /// [`SparseFitConfig::emission_pseudocount`].
    pub priors: Priors,
}

impl Default for SparseFitConfig {
    fn default() -> Self {
        Self::new()
    }
}

impl SparseFitConfig {
    /// The defaults.
    #[must_use]
    pub fn new() -> Self {
        Self {
            max_iterations: 200,
            tolerance: 1e-6,
            restarts: 1,
            init: EmissionInit::Model,
            emission_floor: 1e-6,
            emission_pseudocount: 0.0,
            learn: SparseLearn::default(),
            fixed_groups: Vec::new(),
            model_start_groups: Vec::new(),
            parallelism: Par::rayon(0),
            acceleration: Acceleration::None,
            priors: Priors::default(),
        }
    }
    /// Sets [`SparseFitConfig::priors`].
    #[must_use]
    pub fn with_priors(mut self, v: Priors) -> Self {
        self.priors = v;
        self
    }
    /// Sets [`SparseFitConfig::acceleration`].
    #[must_use]
    pub fn with_acceleration(mut self, v: Acceleration) -> Self {
        self.acceleration = v;
        self
    }
    /// Sets [`SparseFitConfig::fixed_groups`].
    #[must_use]
    pub fn with_fixed_groups(mut self, v: Vec<usize>) -> Self {
        self.fixed_groups = v;
        self
    }
    /// Sets [`SparseFitConfig::model_start_groups`].
    #[must_use]
    pub fn with_model_start_groups(mut self, v: Vec<usize>) -> Self {
        self.model_start_groups = v;
        self
    }
    /// Sets [`SparseFitConfig::max_iterations`].
    #[must_use]
    pub fn with_max_iterations(mut self, v: usize) -> Self {
        self.max_iterations = v;
        self
    }
    /// Sets [`SparseFitConfig::tolerance`].
    #[must_use]
    pub fn with_tolerance(mut self, v: f64) -> Self {
        self.tolerance = v;
        self
    }
    /// Sets [`SparseFitConfig::restarts`].
    #[must_use]
    pub fn with_restarts(mut self, v: usize) -> Self {
        self.restarts = v;
        self
    }
    /// Sets [`SparseFitConfig::init`].
    #[must_use]
    pub fn with_init(mut self, v: EmissionInit) -> Self {
        self.init = v;
        self
    }
    /// Sets [`SparseFitConfig::emission_floor`].
    #[must_use]
    pub fn with_emission_floor(mut self, v: f64) -> Self {
        self.emission_floor = v;
        self
    }
    /// Sets [`SparseFitConfig::emission_pseudocount`].
    #[must_use]
    pub fn with_emission_pseudocount(mut self, v: f64) -> Self {
        self.emission_pseudocount = v;
        self
    }
    /// Sets [`SparseFitConfig::learn`].
    #[must_use]
    pub fn with_learn(mut self, v: SparseLearn) -> Self {
        self.learn = v;
        self
    }
    /// Sets [`SparseFitConfig::parallelism`].
    #[must_use]
    pub fn with_parallelism(mut self, v: Par) -> Self {
        self.parallelism = v;
        self
    }

    fn validate(&self, model: &SparseHmm) -> Result<(), HmmError> {
        let bad = |option, reason: String| Err(HmmError::InvalidOption { option, reason });
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            return bad("tolerance", "must be a finite number >= 0".into());
        }
        if self.restarts == 0 {
            return bad("restarts", "must be at least 1".into());
        }
        if self.init == EmissionInit::Model && self.restarts != 1 {
            return bad("restarts", "must be 1 when the emissions start from the model".into());
        }
        if !(0.0..0.5).contains(&self.emission_floor) {
            return bad("emission_floor", "must be in [0, 0.5)".into());
        }
        if !(self.emission_pseudocount.is_finite() && self.emission_pseudocount >= 0.0) {
            return bad("emission_pseudocount", "must be a finite number >= 0".into());
        }
        if let Some(&g) = self.fixed_groups.iter().find(|&&g| g >= model.n_groups()) {
            return bad("fixed_groups", format!("group {g} does not exist (there are {})", model.n_groups()));
        }
        if let Some(&g) = self.model_start_groups.iter().find(|&&g| g >= model.n_groups()) {
            return bad("model_start_groups", format!("group {g} does not exist (there are {})", model.n_groups()));
        }
        if !model.cache.bernoulli && self.init != EmissionInit::Model {
            return bad("init", "emissions of another family than Bernoulli start from the model's".into());
        }
        tied_edges(model, &self.learn.transitions)?;
        if let TransitionLearning::Parametric(p) = &self.learn.transitions {
            parametric_plan(model, p)?;
        }
        Ok(())
    }
}

/// What [`SparseHmm::fit`] returns.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct SparseFitResult {
    /// The fitted model (of the best restart).
    pub model: SparseHmm,
    /// `ln P(data | model)`.
    pub log_likelihood: f64,
    /// Objective after each M-step (`trace[0]`: the initial model); the
    /// log-likelihood plus the emission log-prior. Never decreases beyond rounding.
    pub trace: Vec<f64>,
    /// M-steps done in the best restart (`trace.len() - 1`).
    pub iterations: usize,
    /// E-steps done in the best restart after its first: `iterations`
    /// plus, with [`Acceleration::Squarem`], the extrapolations it rejected
    /// (the cost of the fit in E-steps).
    pub e_steps: usize,
    /// Why the best restart stopped.
    pub stop: StopReason,
    /// Emission groups that received no posterior mass in the last E-step
    /// (their rows were left as they were).
    pub empty_groups: Vec<usize>,
    /// Final objective of every restart, in order.
    pub restart_objectives: Vec<f64>,
    /// Sequences that the last E-step flagged and computed exactly outside
    /// the scaled engine (the log-space recursions in numbers of wide
    /// range; the name is the field's from when that was log space).
    pub log_space_sequences: usize,
    /// The fitted parameters of [`TransitionLearning::Parametric`] (empty
    /// for the other kinds of learning).
    pub parameters: Vec<f64>,
}

/// Sufficient statistics of an E-step.
#[derive(Debug, Clone)]
struct Stats {
    loglik: f64,
    start: Vec<f64>,
    /// Expected count of every edge.
    xi: Vec<f64>,
    /// Occupancy of every group.
    occ: Vec<f64>,
    /// Expected ones, feature-major `F x G` (Bernoulli emissions).
    emit: Vec<f64>,
    /// Expected sufficient statistics of another family, per group.
    family: Option<emission::Stats>,
    log_space: usize,
}

impl Stats {
    fn zeros(m: &SparseHmm) -> Self {
        Self {
            loglik: 0.0,
            start: vec![0.0; m.n_states()],
            xi: vec![0.0; m.n_edges()],
            occ: vec![0.0; m.n_groups()],
            emit: vec![0.0; m.n_groups() * m.n_features()],
            family: (!m.cache.bernoulli).then(|| m.emission().new_stats()),
            log_space: 0,
        }
    }

    fn add(&mut self, o: &Stats) {
        self.loglik += o.loglik;
        self.log_space += o.log_space;
        for (a, b) in
            [(&mut self.start, &o.start), (&mut self.xi, &o.xi), (&mut self.occ, &o.occ), (&mut self.emit, &o.emit)]
        {
            for (x, y) in a.iter_mut().zip(b) {
                *x += y;
            }
        }
        if let (Some(a), Some(b)) = (&mut self.family, &o.family) {
            a.add(b);
        }
    }

    /// Adds one sequence's statistics from its frames (`T x F`) and its
    /// groups' posterior weights (`T x G`), missing values filled in by
    /// their conditional expectations ([`emission`] module docs).
    fn add_family(&mut self, model: &SparseHmm, frames: MatRef<'_, f64>, gg: MatRef<'_, f64>) {
        let g_n = model.n_groups();
        for g in 0..g_n {
            self.occ[g] += (0..gg.nrows()).map(|t| gg[(t, g)]).sum::<f64>();
        }
        match &mut self.family {
            Some(st) => model.emission().accumulate(st, frames, gg),
            None => {
                // Bernoulli: the expected ones are the first moments.
                let mut st = model.emission().new_stats();
                model.emission().accumulate(&mut st, frames, gg);
                if let emission::Stats::Moments { first, .. } = st {
                    for g in 0..g_n {
                        for ff in 0..first.ncols() {
                            self.emit[ff * g_n + g] += first[(g, ff)];
                        }
                    }
                }
            }
        }
    }

    /// Adds one state's posterior mass `w` at a frame to its group.
    #[inline(always)]
    fn add_frame(&mut self, g: usize, g_n: usize, frame: &[u8], w: f64) {
        self.occ[g] += w;
        for (ff, &y) in frame.iter().enumerate() {
            if y == 1 {
                self.emit[ff * g_n + g] += w;
            }
        }
    }
}

/// The statistics of the batch `idx`; its flagged sequences' exact passes
/// on the current rayon pool's threads when `parallel`.
fn batch_stats<S: Frames>(model: &SparseHmm, seqs: &[S], idx: &[usize], parallel: bool) -> Result<Stats, HmmError> {
    crate::simd::vectorised(
        #[inline(always)]
        || batch_stats_inner(model, seqs, idx, parallel),
    )
}

#[inline(always)]
fn batch_stats_inner<S: Frames>(
    model: &SparseHmm,
    seqs: &[S],
    idx: &[usize],
    parallel: bool,
) -> Result<Stats, HmmError> {
    let mut st = Stats::zeros(model);
    let mut members: Vec<usize> = idx.to_vec();
    let mut slow: Vec<usize> = Vec::new();
    while !members.is_empty() {
        let refs: Vec<&S> = members.iter().map(|&i| &seqs[i]).collect();
        let em = engine::emissions(model, &refs);
        let part = match engine::em_tile_steps(model, em.n, em.t_len) {
            Some(steps) => tiled_batch_stats(model, &refs, &em, steps),
            None => whole_batch_stats(model, &refs, &em),
        };
        match part {
            Ok(part) => {
                st.add(&part);
                break;
            }
            Err(bad) => {
                let (keep, drop): (Vec<_>, Vec<_>) = members.iter().zip(&bad).partition(|(_, b)| !**b);
                slow.extend(drop.into_iter().map(|(&i, _)| i));
                members = keep.into_iter().map(|(&i, _)| i).collect();
            }
        }
    }
    // Each flagged sequence's exact statistics alone, then added in their
    // order: the same bits whether they ran in turn or on several threads.
    let parts: Vec<Result<Stats, HmmError>> = if parallel && slow.len() > 1 {
        slow.par_iter().map(|&i| exact_stats(model, seqs, i)).collect()
    } else {
        slow.iter().map(|&i| exact_stats(model, seqs, i)).collect()
    };
    for p in parts {
        st.add(&p?);
    }
    Ok(st)
}

/// The statistics of sequence `i` from its exact posterior
/// ([`exact::posterior_rows`]): a sequence the scaled pass flagged.
fn exact_stats<S: Frames>(model: &SparseHmm, seqs: &[S], i: usize) -> Result<Stats, HmmError> {
    let g_n = model.n_groups();
    let group = &model.structure.group;
    let s = &seqs[i];
    let mut st = Stats::zeros(model);
    // Each frame's marginals summed per group; the first frame's kept per
    // state (the start counts).
    let mut per_group = vec![0.0; s.len() * g_n];
    let (xi, ll) = exact::posterior_rows(model, s, |t, row| {
        for (&g, &v) in group.iter().zip(row) {
            per_group[t * g_n + g as usize] += v;
        }
        if t == 0 {
            st.start[..row.len()].copy_from_slice(row);
        }
    });
    if ll == f64::NEG_INFINITY {
        return Err(HmmError::ImpossibleSequence { sequence: i });
    }
    st.log_space = 1;
    st.loglik = ll;
    st.xi = xi;
    match s.binary().filter(|_| model.cache.bernoulli) {
        Some(seq) => {
            for t in 0..s.len() {
                for (g, &w) in per_group[t * g_n..(t + 1) * g_n].iter().enumerate() {
                    st.add_frame(g, g_n, seq.frame(t), w);
                }
            }
        }
        None => {
            let gg = Mat::from_fn(s.len(), g_n, |t, g| per_group[t * g_n + g]);
            st.add_family(model, s.values().as_ref(), gg.as_ref());
        }
    }
    Ok(st)
}

/// Each lane's values, where the emission statistics go through the
/// family's ([`add_emission_stats`]): any family but Bernoulli, or frames
/// with missing values; `None` for 0/1 frames of Bernoulli emissions.
fn family_values<'a, S: Frames>(model: &SparseHmm, refs: &[&'a S]) -> Option<Vec<Values<'a>>> {
    (!(model.cache.bernoulli && refs.iter().all(|s| s.binary().is_some())))
        .then(|| refs.iter().map(|s| s.values()).collect())
}

/// Adds the emission statistics of the steps `t0..t1` of a batch: `gamma`
/// holds each step's `K x n` smoothed marginals from `t0` on, defined on
/// its support (`supports`, from `t0`); `values` as [`family_values`].
#[inline(always)]
fn add_emission_stats<S: Frames>(
    model: &SparseHmm,
    refs: &[&S],
    values: Option<&[Values<'_>]>,
    st: &mut Stats,
    (t0, t1): (usize, usize),
    gamma: &[f64],
    supports: &[Vec<u32>],
) {
    let (k, g_n, n) = (model.n_states(), model.n_groups(), refs.len());
    let group = &model.structure.group;
    if let Some(values) = values {
        // Any family, or frames with missing values: each lane's group
        // weights, then its statistics.
        for (i, (s, v)) in refs.iter().zip(values).enumerate() {
            let end = s.len().min(t1);
            if end <= t0 {
                continue;
            }
            let mut gg = Mat::zeros(end - t0, g_n);
            for t in t0..end {
                let block = &gamma[(t - t0) * k * n..(t - t0 + 1) * k * n];
                for &j in &supports[t - t0] {
                    let j = j as usize;
                    gg[(t - t0, group[j] as usize)] += block[j * n + i];
                }
            }
            st.add_family(model, v.as_ref().subrows(t0, end - t0), gg.as_ref());
        }
        return;
    }
    // Group occupancies of each lane at each frame (`[g * n + i]`), then
    // the emission counts as dot products over the lanes.
    let f = model.n_features();
    let mut gg = vec![0.0; g_n * n];
    let mut y = vec![0.0; f * n];
    // (With end states, the step after each lane's frames holds the end
    // states only: they emit no frame and get no statistics.)
    let end = model.structure.end_group;
    for t in t0..t1 {
        gg.fill(0.0);
        let block = &gamma[(t - t0) * k * n..(t - t0 + 1) * k * n];
        for &j in &supports[t - t0] {
            let j = j as usize;
            if Some(group[j]) == end {
                continue;
            }
            let g = group[j] as usize;
            for (a, &v) in gg[g * n..(g + 1) * n].iter_mut().zip(&block[j * n..(j + 1) * n]) {
                *a += v;
            }
        }
        for (i, s) in refs.iter().enumerate() {
            // Past a sequence's end its occupancies are 0 anyway.
            if let Some(seq) = s.binary().filter(|_| t < s.len()) {
                for (ff, &v) in seq.frame(t).iter().enumerate() {
                    y[ff * n + i] = f64::from(v);
                }
            }
        }
        for (g, col) in gg.chunks_exact(n).enumerate() {
            st.occ[g] += crate::engine::sum(col);
            for (ff, yc) in y.chunks_exact(n).enumerate() {
                st.emit[ff * g_n + g] += engine::dot(col, yc);
            }
        }
    }
}

/// The statistics of a batch kept whole; `Err` with the flags when a lane
/// is flagged (the caller recomputes it exactly, [`exact`]).
#[inline(always)]
fn whole_batch_stats<S: Frames>(model: &SparseHmm, refs: &[&S], em: &engine::Emissions) -> Result<Stats, Vec<bool>> {
    // Only the support is read below.
    let fw = engine::forward_on_support(model, em);
    if fw.bad.iter().any(|&b| b) {
        return Err(fw.bad);
    }
    let bw = engine::backward_on_support(model, em, &fw);
    if bw.bad.iter().any(|&b| b) {
        return Err(bw.bad);
    }
    let (n, t_len) = (em.n, em.t_len);
    let mut part = Stats::zeros(model);
    part.loglik = fw.loglik.iter().sum::<f64>();
    for &j in &fw.support[0] {
        let j = j as usize;
        part.start[j] += crate::engine::sum(&bw.gamma[j * n..(j + 1) * n]);
    }
    let xi = engine::edge_counts(model, &fw, &bw, n, t_len);
    for (x, lanes) in part.xi.iter_mut().zip(xi.chunks_exact(n)) {
        *x += crate::engine::sum(lanes);
    }
    let values = family_values(model, refs);
    add_emission_stats(model, refs, values.as_deref(), &mut part, (0, t_len), &bw.gamma, &fw.support);
    Ok(part)
}

/// The statistics of a batch too long to keep whole, tile by tile
/// ([`engine::backward_tiles`]); `Err` with the flags when a lane is
/// flagged (the caller recomputes it exactly, [`exact`]).
#[inline(always)]
fn tiled_batch_stats<S: Frames>(
    model: &SparseHmm,
    refs: &[&S],
    em: &engine::Emissions,
    steps: usize,
) -> Result<Stats, Vec<bool>> {
    let fw = engine::forward_checkpoints(model, em, steps);
    if fw.bad.iter().any(|&b| b) {
        return Err(fw.bad);
    }
    let n = em.n;
    let mut part = Stats::zeros(model);
    part.loglik = fw.loglik.iter().sum::<f64>();
    let values = family_values(model, refs);
    let mut xi = crate::scratch::Buf::filled(model.n_edges() * n, 0.0);
    let bad = engine::backward_tiles(model, em, &fw, |tile| {
        let span = &tile.span;
        if span.t0 == 0 {
            for &j in span.support(0) {
                let j = j as usize;
                part.start[j] += crate::engine::sum(&tile.gamma[j * n..(j + 1) * n]);
            }
        }
        engine::add_edge_terms(model, span, tile.h, n, &mut xi);
        add_emission_stats(model, refs, values.as_deref(), &mut part, (span.t0, span.t1), tile.gamma, span.supports());
    });
    if bad.iter().any(|&b| b) {
        return Err(bad);
    }
    engine::times_edge_probabilities(model, &mut xi, n);
    for (x, lanes) in part.xi.iter_mut().zip(xi.chunks_exact(n)) {
        *x += crate::engine::sum(lanes);
    }
    Ok(part)
}

fn e_step<S: Frames>(
    model: &SparseHmm,
    seqs: &[S],
    batches: &[Vec<usize>],
    exec: &Executor,
) -> Result<Stats, HmmError> {
    let parallel = !matches!(exec, Executor::Sequential);
    let parts = exec.map(batches, |idx| batch_stats(model, seqs, idx, parallel));
    let mut total = Stats::zeros(model);
    for p in parts {
        total.add(&p?);
    }
    Ok(total)
}

fn log_prior(model: &SparseHmm, cfg: &SparseFitConfig) -> f64 {
    let a = cfg.emission_pseudocount;
    let Some(e) = model.probabilities().filter(|_| a > 0.0) else {
        return 0.0;
    };
    let xlogy = |p: f64| if p == 0.0 { f64::NEG_INFINITY } else { a * p.ln() };
    let mut lp = 0.0;
    for g in 0..e.nrows() {
        for f in 0..e.ncols() {
            lp += xlogy(e[(g, f)]) + xlogy(1.0 - e[(g, f)]);
        }
    }
    lp
}

/// The tied edge of every state as (group, edge index); `None` for a state
/// without one.
type TiedList = Vec<Option<(usize, usize)>>;

/// The tied edges of every state, checked; `None` when the transitions are
/// not tied.
fn tied_edges(model: &SparseHmm, learning: &TransitionLearning) -> Result<Option<TiedList>, HmmError> {
    let bad = |reason: String| Err(HmmError::InvalidOption { option: "transitions", reason });
    let spec: Vec<Option<TiedEdge>> = match learning {
        TransitionLearning::TiedStay { groups } => {
            groups.iter().enumerate().map(|(k, g)| g.map(|group| TiedEdge { group, to: k })).collect()
        }
        TransitionLearning::TiedEdges { edges } => edges.clone(),
        _ => return Ok(None),
    };
    if spec.len() != model.n_states() {
        return bad(format!("{} tied edges for {} states", spec.len(), model.n_states()));
    }
    let mut out = Vec::with_capacity(spec.len());
    for (k, t) in spec.iter().enumerate() {
        let Some(t) = t else {
            out.push(None);
            continue;
        };
        let Some(e) = model.edge_index(k, t.to) else {
            return bad(format!("state {k} ties the edge {k} -> {}, which is not allowed", t.to));
        };
        if model.edges(k).len() < 2 || model.prob[e] >= 1.0 {
            return bad(format!("state {k} has a tied edge but no other way to go in the initial model"));
        }
        out.push(Some((t.group, e)));
    }
    Ok(Some(out))
}

/// The part of each tied row of `initial` outside its tied edge,
/// normalised to sum to 1 (edge-index order; 0 elsewhere).
fn tied_bases(initial: &SparseHmm, tied: &[Option<(usize, usize)>]) -> Vec<f64> {
    let s = &initial.structure;
    let mut base = vec![0.0; initial.n_edges()];
    for (i, t) in tied.iter().enumerate() {
        let Some((_, tied_e)) = *t else { continue };
        let r = s.row_ptr[i]..s.row_ptr[i + 1];
        let other: f64 = r.clone().filter(|&e| e != tied_e).map(|e| initial.prob[e]).sum();
        for e in r {
            if e != tied_e {
                base[e] = initial.prob[e] / other;
            }
        }
    }
    base
}

/// The parametric edges resolved against a model: the terms of each edge
/// (by edge index, `None`: kept) and the categorical of each parameter.
struct Parametric {
    terms: Vec<Option<Vec<EdgeTerm>>>,
    categoricals: Vec<Vec<usize>>,
    initial: Vec<f64>,
}

impl Parametric {
    /// `prob` with the parametric edges at `values`.
    fn probabilities(&self, prob: &[f64], values: &[f64]) -> Vec<f64> {
        prob.iter().zip(&self.terms).map(|(&p, t)| t.as_ref().map_or(p, |t| evaluate(t, values))).collect()
    }
}

/// Checks `spec` against `model` and resolves it.
fn parametric_plan(model: &SparseHmm, spec: &ParametricEdges) -> Result<Parametric, HmmError> {
    let bad = |reason: String| Err(HmmError::InvalidOption { option: "transitions", reason });
    let n_params = spec.values.len();
    let mut owner = vec![None; n_params];
    for (c, members) in spec.categoricals.iter().enumerate() {
        if members.is_empty() {
            return bad(format!("categorical {c} has no option"));
        }
        for &m in members {
            if m >= n_params {
                return bad(format!("categorical {c} names parameter {m}; there are {n_params}"));
            }
            if owner[m].replace(c).is_some() {
                return bad(format!("parameter {m} belongs to two categoricals"));
            }
        }
        let total: f64 = members.iter().map(|&m| spec.values[m]).sum();
        if members.iter().any(|&m| !(0.0..=1.0).contains(&spec.values[m])) || (total - 1.0).abs() > 1e-9 {
            return bad(format!("the initial values of categorical {c} are not probabilities summing to 1"));
        }
    }
    if let Some(m) = owner.iter().position(Option::is_none) {
        return bad(format!("parameter {m} belongs to no categorical"));
    }
    let mut terms: Vec<Option<Vec<EdgeTerm>>> = vec![None; model.n_edges()];
    for (i, j, t) in &spec.edges {
        let Some(e) = model.edge_index(*i, *j) else {
            return bad(format!("the parametric edge {i} -> {j} is not an edge of the model"));
        };
        if terms[e].is_some() {
            return bad(format!("the parametric edge {i} -> {j} is given twice"));
        }
        if let Some(x) = t.iter().find(|x| !(x.coefficient.is_finite() && x.coefficient >= 0.0)) {
            return bad(format!("the edge {i} -> {j} has a term with coefficient {}", x.coefficient));
        }
        if t.iter().flat_map(|x| &x.factors).any(|&m| m >= n_params) {
            return bad(format!("the edge {i} -> {j} names a parameter beyond the {n_params} given"));
        }
        terms[e] = Some(t.clone());
    }
    // Whole rows, summing to 1 at the initial values and at uniform ones.
    let mut uniform = vec![0.0; n_params];
    for members in &spec.categoricals {
        for &m in members {
            uniform[m] = 1.0 / members.len() as f64;
        }
    }
    let s = &model.structure;
    for i in 0..model.n_states() {
        let r = s.row_ptr[i]..s.row_ptr[i + 1];
        let listed = r.clone().filter(|&e| terms[e].is_some()).count();
        if listed == 0 {
            continue;
        }
        if listed != r.len() {
            return bad(format!("state {i} has {listed} of its {} edges parametric: all or none", r.len()));
        }
        for values in [&spec.values, &uniform] {
            let total: f64 = r.clone().map(|e| evaluate(terms[e].as_ref().expect("listed"), values)).sum();
            if (total - 1.0).abs() > 1e-9 {
                return bad(format!("the parametric edges of state {i} sum to {total}, not 1"));
            }
        }
    }
    Ok(Parametric { terms, categoricals: spec.categoricals.clone(), initial: spec.values.clone() })
}

/// How the M-step updates the transitions (resolved once per fit).
enum Plan {
    Fixed,
    Free,
    Tied { tied: TiedList, base: Vec<f64> },
    Parametric(Parametric),
}

impl Plan {
    fn new(model: &SparseHmm, learning: &TransitionLearning) -> Result<Self, HmmError> {
        if let TransitionLearning::Parametric(p) = learning {
            return Ok(Plan::Parametric(parametric_plan(model, p)?));
        }
        Ok(match tied_edges(model, learning)? {
            Some(tied) => {
                let base = tied_bases(model, &tied);
                Plan::Tied { tied, base }
            }
            None if *learning == TransitionLearning::Fixed => Plan::Fixed,
            None => Plan::Free,
        })
    }

    /// The parameters a fit starts from (empty unless parametric).
    fn initial_parameters(&self) -> Vec<f64> {
        match self {
            Plan::Parametric(p) => p.initial.clone(),
            _ => Vec::new(),
        }
    }

    /// `model` with its parametric edges at `values` (itself otherwise).
    fn at(&self, model: SparseHmm, values: &[f64]) -> Result<SparseHmm, HmmError> {
        match self {
            Plan::Parametric(p) => {
                let prob = p.probabilities(&model.prob, values);
                SparseHmm::with_structure(
                    Arc::clone(&model.structure),
                    model.start().to_vec(),
                    prob,
                    model.emission().to_owned(),
                )
            }
            _ => Ok(model),
        }
    }
}

/// The parameters after an M-step: each option's expected count over its
/// categorical's (kept where the categorical got no mass).
fn parametric_m_step(p: &Parametric, st: &Stats, values: &[f64]) -> Vec<f64> {
    let mut counts = vec![0.0; values.len()];
    for (e, t) in p.terms.iter().enumerate() {
        let (Some(terms), x) = (t, st.xi[e]) else { continue };
        if x <= 0.0 {
            continue;
        }
        let total = evaluate(terms, values);
        if total <= 0.0 {
            continue;
        }
        for term in terms {
            let w = x * term_value(term, values) / total;
            for &m in &term.factors {
                counts[m] += w;
            }
        }
    }
    let mut out = values.to_vec();
    for members in &p.categoricals {
        let total: f64 = members.iter().map(|&m| counts[m]).sum();
        if total > EMPTY {
            for &m in members {
                let v = counts[m] / total;
                out[m] = if v < FLUSH { 0.0 } else { v };
            }
            let kept: f64 = members.iter().map(|&m| out[m]).sum();
            for &m in members {
                out[m] /= kept;
            }
        }
    }
    out
}

fn m_step(
    model: &SparseHmm,
    st: &Stats,
    cfg: &SparseFitConfig,
    n_seqs: usize,
    plan: &Plan,
    values: &[f64],
) -> Result<(SparseHmm, Vec<f64>), HmmError> {
    let s = &model.structure;
    let (k, g_n, f) = (model.n_states(), model.n_groups(), model.n_features());
    let mut start = model.start().to_vec();
    if cfg.learn.start {
        start = st.start.iter().map(|&v| v / n_seqs as f64).collect();
        start.iter_mut().filter(|v| **v < FLUSH).for_each(|v| *v = 0.0);
        let total: f64 = start.iter().sum();
        start.iter_mut().for_each(|v| *v /= total);
    }
    let mut prob = model.prob.clone();
    let mut new_values = values.to_vec();
    match plan {
        Plan::Fixed => {}
        Plan::Parametric(p) => {
            new_values = parametric_m_step(p, st, values);
            prob = p.probabilities(&prob, &new_values);
        }
        Plan::Free => {
            for i in 0..k {
                let r = s.row_ptr[i]..s.row_ptr[i + 1];
                let row: f64 = st.xi[r.clone()].iter().sum();
                if row > EMPTY {
                    for e in r.clone() {
                        let p = st.xi[e] / row;
                        prob[e] = if p < FLUSH { 0.0 } else { p };
                    }
                    let total: f64 = prob[r.clone()].iter().sum();
                    prob[r].iter_mut().for_each(|v| *v /= total);
                }
            }
        }
        Plan::Tied { tied, base } => {
            let n_groups = tied.iter().flatten().map(|&(g, _)| g + 1).max().unwrap_or(0);
            let (mut kept, mut out) = (vec![0.0; n_groups], vec![0.0; n_groups]);
            for (i, t) in tied.iter().enumerate() {
                if let Some((g, tied_e)) = *t {
                    out[g] += st.xi[s.row_ptr[i]..s.row_ptr[i + 1]].iter().sum::<f64>();
                    kept[g] += st.xi[tied_e];
                }
            }
            for (i, t) in tied.iter().enumerate() {
                let Some((g, tied_e)) = *t else { continue };
                if out[g] <= EMPTY {
                    continue;
                }
                let rho = kept[g] / out[g];
                let rho = if rho < FLUSH { 0.0 } else { rho.min(1.0) };
                for e in s.row_ptr[i]..s.row_ptr[i + 1] {
                    prob[e] = if e == tied_e { rho } else { (1.0 - rho) * base[e] };
                }
            }
        }
    }
    if let Some(fam) = st.family.as_ref().filter(|_| cfg.learn.emission) {
        let mut fam = fam.clone();
        fam.clear_states(&cfg.fixed_groups);
        let emission = model.emission().m_step(&fam, &cfg.priors)?;
        return Ok((SparseHmm::with_structure(Arc::clone(&model.structure), start, prob, emission)?, new_values));
    }
    let Some(probabilities) = model.probabilities() else {
        return Ok((SparseHmm::with_structure(Arc::clone(s), start, prob, model.emission().clone())?, new_values));
    };
    let mut emission = probabilities.to_owned();
    if cfg.learn.emission {
        let (a, lo) = (cfg.emission_pseudocount, cfg.emission_floor);
        for g in 0..g_n {
            let den = st.occ[g] + 2.0 * a;
            if den > EMPTY && !cfg.fixed_groups.contains(&g) {
                for ff in 0..f {
                    let mut p = ((st.emit[ff * g_n + g] + a) / den).clamp(lo, 1.0 - lo);
                    // (No flush towards 1, as in the dense M-step.)
                    if p < FLUSH {
                        p = 0.0;
                    }
                    emission[(g, ff)] = p;
                }
            }
        }
    }
    let emission = crate::sparse::bernoulli_emission(emission)?;
    Ok((SparseHmm::with_structure(Arc::clone(&model.structure), start, prob, emission)?, new_values))
}

/// Whether [`Acceleration::Squarem`] extrapolates `model`'s emissions
/// (`emission::flat::extrapolates`).
fn extrapolates(model: &SparseHmm) -> bool {
    emission::flat::extrapolates(model.emission())
}

/// A model's parameters as one vector, for [`Acceleration::Squarem`]:
/// start, edge probabilities, emission parameters
/// (`emission::flat::push`), parametric values.
fn flat((m, values): &(SparseHmm, Vec<f64>)) -> Vec<f64> {
    let mut out = Vec::with_capacity(m.n_states() + m.prob.len() + 2 * m.n_groups() * m.n_features() + values.len());
    out.extend_from_slice(m.start());
    out.extend_from_slice(&m.prob);
    emission::flat::push(m.emission(), &mut out, &mut Vec::new());
    out.extend_from_slice(values);
    out
}

/// The model of [`flat`] parameters `x` (an extrapolation of the vectors
/// `ps`), or `None` when it leaves a bound: a probability outside `[0, 1]`,
/// a learned Bernoulli emission outside `[floor, 1 - floor]` (the model's
/// own Bernoulli emissions: `floor`; Bernoulli blocks of independent ones:
/// `block_floor`, their M-step's), a mean or logarithm that is not finite,
/// a categorical row that its family refuses. Parametric edges are
/// recomputed from their values.
fn unflat(
    m0: &SparseHmm,
    x: &[f64],
    ps: [&[f64]; 3],
    plan: &Plan,
    (floor, block_floor): (f64, f64),
) -> Option<(SparseHmm, Vec<f64>)> {
    let (k, n_e) = (m0.n_states(), m0.prob.len());
    let at = k + n_e;
    let mut bounds = Vec::new();
    emission::flat::push(m0.emission(), &mut Vec::new(), &mut bounds);
    let n_em = bounds.len();
    let top_floor = if matches!(m0.emission(), emission::Emission::Bernoulli(_)) { floor } else { block_floor };
    let x = crate::em::snap_within(x, ps, |i| match (at..at + n_em).contains(&i) {
        true => bounds[i - at].range(top_floor),
        false => (0.0, 1.0),
    })?;
    let (start, rest) = x.split_at(k);
    let (prob, rest) = rest.split_at(n_e);
    let (em, values) = rest.split_at(n_em);
    let same = |i: usize| ps[0][at + i] == ps[1][at + i] && ps[1][at + i] == ps[2][at + i];
    let emission = emission::flat::rebuild(m0.emission(), em, &mut 0, &same)?;
    let model = SparseHmm::with_structure(Arc::clone(&m0.structure), start.to_vec(), prob.to_vec(), emission).ok()?;
    Some((plan.at(model, values).ok()?, values.to_vec()))
}

/// The initial emissions of restart `restart`.
fn initial_emission<S: Frames>(
    model: &SparseHmm,
    seqs: &[S],
    cfg: &SparseFitConfig,
    restart: u64,
) -> Result<SparseHmm, HmmError> {
    let (g_n, f, floor) = (model.n_groups(), model.n_features(), cfg.emission_floor);
    let Some(probabilities) = model.probabilities() else {
        // Checked by `validate`: another family starts from the model.
        return Ok(model.clone());
    };
    let mut emission = match cfg.init {
        EmissionInit::Model => return Ok(model.clone()),
        EmissionInit::Random { seed } => {
            let mut rng = ChaCha8Rng::from_seed(chacha_key(seed));
            rng.set_stream(restart);
            Mat::from_fn(g_n, f, |_, _| unit_open(&mut rng).clamp(floor, 1.0 - floor))
        }
        EmissionInit::FromData { seed, frames } => {
            let frames = frames.max(1);
            let mut rng = ChaCha8Rng::from_seed(chacha_key(seed ^ 0x3c6e_f372_fe94_f82b));
            rng.set_stream(restart);
            let total: usize = seqs.iter().map(Frames::len).sum();
            let mut e = Mat::zeros(g_n, f);
            for g in 0..g_n {
                let mut mean = vec![0.0; f];
                for _ in 0..frames {
                    let mut pick = below(&mut rng, total);
                    let s = seqs.iter().find(|s| {
                        if pick < s.len() {
                            true
                        } else {
                            pick -= s.len();
                            false
                        }
                    });
                    let s = s.expect("pick < total");
                    for (ff, m) in mean.iter_mut().enumerate() {
                        // A missing value counts as 1/2.
                        let y = s.value(pick, ff);
                        *m += if y.is_nan() { 0.5 } else { y } / frames as f64;
                    }
                }
                for (ff, m) in mean.into_iter().enumerate() {
                    e[(g, ff)] = (0.25 + 0.5 * m).clamp(floor, 1.0 - floor);
                }
            }
            e
        }
    };
    for &g in cfg.fixed_groups.iter().chain(&cfg.model_start_groups) {
        for ff in 0..f {
            emission[(g, ff)] = probabilities[(g, ff)];
        }
    }
    model.with_emission(emission)
}

impl SparseHmm {
    /// Fits the model to `sequences` by Baum-Welch, keeping its structure
    /// (edges and emission groups): start and transitions start from this
    /// model's values, emissions as `config.init` says.
    ///
    /// Equal-length sequences are batched; the E-step runs on
    /// `config.parallelism` threads with bit-identical results for any
    /// thread count.
    ///
    /// # Errors
    /// [`HmmError::NoSequences`], [`HmmError::FeatureMismatch`],
    /// [`HmmError::InvalidOption`], or [`HmmError::ImpossibleSequence`] when
    /// a model of the run cannot produce a sequence (with fixed structural
    /// zeros, a sequence that the structure rules out).
    pub fn fit<S: Frames>(&self, sequences: &[S], config: &SparseFitConfig) -> Result<SparseFitResult, HmmError> {
        if sequences.is_empty() {
            return Err(HmmError::NoSequences);
        }
        self.check_all(sequences)?;
        config.validate(self)?;
        let batches = self.plan_em(sequences);
        let exec = Executor::new(config.parallelism);
        let plan = Plan::new(self, &config.learn.transitions)?;
        type Run = ((SparseHmm, Vec<f64>), Stats, Vec<f64>, StopReason, usize);
        let mut best: Option<Run> = None;
        let mut restart_objectives = Vec::with_capacity(config.restarts);
        let values = plan.initial_parameters();
        for r in 0..config.restarts {
            let init = plan.at(initial_emission(self, sequences, config, r as u64)?, &values)?;
            let e = |(m, _): &(SparseHmm, Vec<f64>)| {
                let st = e_step(m, sequences, &batches, &exec)?;
                let objective = st.loglik + log_prior(m, config);
                Ok((st, objective))
            };
            let m = |(m, v): &(SparseHmm, Vec<f64>), st: &Stats| m_step(m, st, config, sequences.len(), &plan, v);
            let (init, tol, max) = ((init, values.clone()), config.tolerance, config.max_iterations);
            let (model, stats, trace, stop, e_steps) = match config.acceleration {
                Acceleration::Squarem if extrapolates(self) => iterate_squarem(
                    init,
                    max,
                    tol,
                    e,
                    m,
                    flat,
                    |(m0, _), x, ps| unflat(m0, x, ps, &plan, (config.emission_floor, config.priors.bernoulli_floor)),
                    |e| matches!(e, HmmError::ImpossibleSequence { .. }),
                )?,
                _ => {
                    let (model, stats, trace, stop) = iterate(init, max, tol, e, m)?;
                    let e_steps = trace.len() - 1;
                    (model, stats, trace, stop, e_steps)
                }
            };
            let run = (model, stats, trace, stop, e_steps);
            let obj = *run.2.last().expect("the trace has the initial objective");
            restart_objectives.push(obj);
            if best.as_ref().is_none_or(|b| obj > *b.2.last().expect("non-empty")) {
                best = Some(run);
            }
        }
        let ((model, parameters), stats, trace, stop, e_steps) = best.expect("at least one restart");
        // (The end states' group emits no frame: never empty.)
        let empty_groups =
            (0..model.n_groups()).filter(|&g| stats.occ[g] <= EMPTY && model.end_group() != Some(g)).collect();
        Ok(SparseFitResult {
            log_likelihood: stats.loglik,
            iterations: trace.len() - 1,
            e_steps,
            stop,
            empty_groups,
            restart_objectives,
            log_space_sequences: stats.log_space,
            parameters,
            trace,
            model,
        })
    }

    /// One E-step and one M-step with the settings of `config` (its `init`,
    /// `restarts`, `max_iterations` and `tolerance` are not used): the
    /// objective of this model and the model after the M-step. For callers
    /// who drive EM themselves, and for tests. With
    /// [`TransitionLearning::Parametric`], the model's parametric edges are
    /// first set to the config's values, and the new values are those the
    /// returned model's edges have (a fit of one iteration returns them, in
    /// [`SparseFitResult::parameters`]).
    ///
    /// # Errors
    /// As [`SparseHmm::fit`].
    pub fn em_step<S: Frames>(&self, sequences: &[S], config: &SparseFitConfig) -> Result<(f64, SparseHmm), HmmError> {
        if sequences.is_empty() {
            return Err(HmmError::NoSequences);
        }
        self.check_all(sequences)?;
        // One restart, so that the check of `restarts` against `init` passes
        // (neither is used here).
        let cfg = SparseFitConfig { restarts: 1, ..config.clone() };
        cfg.validate(self)?;
        let plan = Plan::new(self, &cfg.learn.transitions)?;
        let values = plan.initial_parameters();
        let model = plan.at(self.clone(), &values)?;
        let st = e_step(&model, sequences, &model.plan_em(sequences), &Executor::new(cfg.parallelism))?;
        let objective = st.loglik + log_prior(&model, &cfg);
        Ok((objective, m_step(&model, &st, &cfg, sequences.len(), &plan, &values)?.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Recording, Sequence};

    /// Five emitting states (state 4 alone in group 3, the end group when
    /// one is asked for) and two silent ones (5 and 6), three features.
    fn model(ended: bool) -> SparseHmm {
        let edges = vec![
            vec![(0, 0.6), (1, 0.2), (5, 0.2)],
            vec![(1, 0.5), (2, 0.3), (6, 0.2)],
            vec![(2, 0.7), (0, 0.1), (4, 0.2)],
            vec![(3, 0.6), (2, 0.2), (4, 0.2)],
            vec![(4, 1.0)],
            vec![(2, 0.5), (6, 0.5)],
            vec![(3, 0.7), (0, 0.3)],
        ];
        let groups = vec![Some(0), Some(1), Some(2), Some(1), Some(3), None, None];
        let p = [[0.99, 0.01, 0.5], [0.01, 0.99, 0.1], [0.3, 0.2, 0.99], [0.5, 0.5, 0.5]];
        let emission = Mat::from_fn(4, 3, |g, f| p[g][f]);
        let m = SparseHmm::with_silent_states(vec![0.5, 0.3, 0.2, 0.0, 0.0, 0.0, 0.0], edges, groups, emission)
            .expect("a valid model");
        if ended { m.with_end_group(3).expect("group 3 exists") } else { m }
    }

    /// Frames drawn by a fixed rule (no model needed: every frame is
    /// possible), of mixed lengths, the longest strict (spread over 600).
    fn frames(lens: &[usize]) -> Vec<Vec<u8>> {
        let mut x: u64 = 7;
        lens.iter()
            .map(|&len| {
                (0..len * 3)
                    .map(|_| {
                        x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                        u8::from((x >> 33).is_multiple_of(3))
                    })
                    .collect()
            })
            .collect()
    }

    fn close(a: &[f64], b: &[f64]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-11 * x.abs().max(y.abs()).max(1.0))
    }

    fn same_stats(a: &Stats, b: &Stats) -> bool {
        let family = match (&a.family, &b.family) {
            (None, None) => true,
            (
                Some(emission::Stats::Moments { occupancy: o1, first: f1, second: s1 }),
                Some(emission::Stats::Moments { occupancy: o2, first: f2, second: s2 }),
            ) => {
                let flat = |m: &Mat<f64>| {
                    (0..m.ncols()).flat_map(|j| (0..m.nrows()).map(move |i| m[(i, j)])).collect::<Vec<_>>()
                };
                close(o1, o2) && close(&flat(f1), &flat(f2)) && close(&flat(s1), &flat(s2))
            }
            _ => false,
        };
        family
            && close(&[a.loglik], &[b.loglik])
            && close(&a.start, &b.start)
            && close(&a.xi, &b.xi)
            && close(&a.occ, &b.occ)
            && close(&a.emit, &b.emit)
            && a.log_space == 0
            && b.log_space == 0
    }

    /// A batch too long to keep whole gets, tile by tile (every tile size
    /// from one step to the whole batch, a last tile of one step among
    /// them), the statistics of the batch kept whole: with silent states,
    /// with and without end states, padded lanes, a strict lane, 0/1
    /// frames and frames with missing values (the family's statistics).
    #[test]
    fn tiled_batches_give_the_statistics_of_whole_ones() {
        let lens = [300, 97, 129, 64, 1, 118];
        for ended in [false, true] {
            let m = model(ended);
            let seqs: Vec<Sequence> = frames(&lens).into_iter().map(|v| Sequence::new(3, v).unwrap()).collect();
            let recs: Vec<Recording> = seqs
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    let v = (0..s.len() * 3)
                        .map(|u| if (u + i) % 7 == 0 { f64::NAN } else { f64::from(s.frame(u / 3)[u % 3]) })
                        .collect();
                    Recording::new(3, v).unwrap()
                })
                .collect();
            let idx: Vec<usize> = (0..lens.len()).collect();
            let check = |name: &str, whole: Stats, tiled: &dyn Fn(usize) -> Result<Stats, Vec<bool>>| {
                let t_len = lens.iter().max().unwrap() + usize::from(ended);
                for steps in [1, 2, 3, 7, 16, t_len - 1, t_len] {
                    let part = tiled(steps).unwrap_or_else(|_| panic!("{name}: no lane flagged"));
                    assert!(same_stats(&whole, &part), "{name}, ended {ended}, {steps} steps a tile");
                }
            };
            let whole = batch_stats_inner(&m, &seqs, &idx, false).unwrap();
            let refs: Vec<&Sequence> = seqs.iter().collect();
            let em = engine::emissions(&m, &refs);
            assert!(em.strict.iter().any(|&s| s) && em.strict.iter().any(|&s| !s));
            check("0/1 frames", whole, &|steps| tiled_batch_stats(&m, &refs, &em, steps));
            let whole = batch_stats_inner(&m, &recs, &idx, false).unwrap();
            let refs: Vec<&Recording> = recs.iter().collect();
            let em = engine::emissions(&m, &refs);
            check("missing values", whole, &|steps| tiled_batch_stats(&m, &refs, &em, steps));
        }
    }
}
