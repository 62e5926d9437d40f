//! Baum-Welch (EM) over many sequences.

use faer::{Mat, Par};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::engine;
use crate::exec::{Executor, plan_padded};
use crate::{BernoulliHmm, HmmError, Sequence, reference};

/// How EM starts.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Init {
    /// Random parameters from ChaCha8 seeded with `seed`, stream = restart
    /// index: start and transition rows uniform on the simplex
    /// (Dirichlet(1)), emissions uniform on (0, 1) then clamped to the floor.
    Random {
        /// The seed; restart `r` uses stream `r`, so each restart can be recomputed alone.
        seed: u64,
    },
    /// Like `Random`, but each state's emission row is centred on frames of
    /// the data: the mean of `frames` frames drawn uniformly from all frames,
    /// shrunk halfway towards 0.5 (`p = 0.25 + 0.5 * mean`). States start
    /// where the data are, which avoids many poor local optima.
    FromData {
        /// The seed; restart `r` uses stream `r`.
        seed: u64,
        /// Frames averaged per state (at least 1).
        frames: usize,
    },
    /// Uniform segmentation ("flat start"): every sequence is cut into
    /// `B = min(K, longest length)` segments of equal relative length, and the
    /// states are dealt out to the segments in order (`K / B` each, rounded).
    /// Each state's emissions are the frame mean of its segment over a random
    /// part of the sequences (the sequences are split at random among the
    /// states of a segment), shrunk by half a count towards 0.5; the chain
    /// starts in segment 0 and moves forward one segment at a time, staying in
    /// a segment for its expected dwell (frames per segment). Every other
    /// start and transition entry gets [`SEGMENT_LEAK`] before normalising, so
    /// EM can leave the banded structure wherever the data say so.
    ///
    /// For sequences that are aligned in time (every demonstration begins
    /// where the others begin), this starts EM from the time structure of the
    /// data and EM tends to keep it: states that stand for "what happens
    /// around step t". On the paper's chair data that predicts the next step
    /// far better than random starts, though its likelihood is higher only at
    /// some K (docs/RESULTS.md); such states do not carry over to a task whose
    /// steps come in another order.
    Segmental {
        /// The seed; restart `r` uses stream `r`.
        seed: u64,
    },
    /// Start from this model (one restart only).
    Model(Box<BernoulliHmm>),
}

/// Weight given by [`Init::Segmental`] to each start and transition entry
/// outside the banded structure, before the rows are normalised.
pub const SEGMENT_LEAK: f64 = 1e-3;

/// Which parameters the M-step updates; the others stay at their initial value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Learn {
    /// Start distribution.
    pub start: bool,
    /// Transition matrix.
    pub transitions: bool,
    /// Emission probabilities.
    pub emission: bool,
}

impl Default for Learn {
    fn default() -> Self {
        Self { start: true, transitions: true, emission: true }
    }
}

/// Settings of [`fit`]. Build with [`FitConfig::new`] and the `with_*` methods.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct FitConfig {
    /// Number of hidden states `K`.
    pub n_states: usize,
    /// Most M-steps per restart (default 200).
    pub max_iterations: usize,
    /// Stop when `|objective_i - objective_i-1| / |objective_i-1|` is below this (default 1e-6).
    pub tolerance: f64,
    /// Initialisation (default `Random { seed: 0 }`).
    pub init: Init,
    /// Number of random restarts; the best final objective wins, ties to the
    /// lowest restart index (default 1).
    pub restarts: usize,
    /// Emission probabilities are kept in `[floor, 1 - floor]` (default 1e-6;
    /// 0 allows exact 0 and 1).
    pub emission_floor: f64,
    /// Beta(1 + a, 1 + a) prior pseudocount on each emission probability (default 0).
    pub emission_pseudocount: f64,
    /// Dirichlet(1 + a) prior pseudocount on each transition row (default 0).
    pub transition_pseudocount: f64,
    /// Dirichlet(1 + a) prior pseudocount on the start vector (default 0).
    pub start_pseudocount: f64,
    /// Parameters to learn (default all).
    pub learn: Learn,
    /// Parallelism of the E-step (default all threads of the global rayon pool).
    pub parallelism: Par,
    /// How EM moves between iterations (default plain EM, as hmmlearn).
    pub acceleration: Acceleration,
}

impl FitConfig {
    /// Defaults for `n_states` hidden states.
    #[must_use]
    pub fn new(n_states: usize) -> Self {
        Self {
            n_states,
            max_iterations: 200,
            tolerance: 1e-6,
            init: Init::Random { seed: 0 },
            restarts: 1,
            emission_floor: 1e-6,
            emission_pseudocount: 0.0,
            transition_pseudocount: 0.0,
            start_pseudocount: 0.0,
            learn: Learn::default(),
            parallelism: Par::rayon(0),
            acceleration: Acceleration::None,
        }
    }
    /// Sets [`FitConfig::acceleration`].
    #[must_use]
    pub fn with_acceleration(mut self, v: Acceleration) -> Self {
        self.acceleration = v;
        self
    }
    /// Sets [`FitConfig::max_iterations`].
    #[must_use]
    pub fn with_max_iterations(mut self, v: usize) -> Self {
        self.max_iterations = v;
        self
    }
    /// Sets [`FitConfig::tolerance`].
    #[must_use]
    pub fn with_tolerance(mut self, v: f64) -> Self {
        self.tolerance = v;
        self
    }
    /// Data-centred initialisation ([`Init::FromData`]).
    #[must_use]
    pub fn with_data_init(mut self, seed: u64, frames: usize) -> Self {
        self.init = Init::FromData { seed, frames };
        self
    }
    /// Random initialisation from `seed`.
    #[must_use]
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.init = Init::Random { seed };
        self
    }
    /// Uniform-segmentation initialisation ([`Init::Segmental`]) from `seed`.
    #[must_use]
    pub fn with_segmental_init(mut self, seed: u64) -> Self {
        self.init = Init::Segmental { seed };
        self
    }
    /// Starts from `model`.
    #[must_use]
    pub fn with_initial_model(mut self, model: BernoulliHmm) -> Self {
        self.init = Init::Model(Box::new(model));
        self
    }
    /// Sets [`FitConfig::restarts`].
    #[must_use]
    pub fn with_restarts(mut self, v: usize) -> Self {
        self.restarts = v;
        self
    }
    /// Sets [`FitConfig::emission_floor`].
    #[must_use]
    pub fn with_emission_floor(mut self, v: f64) -> Self {
        self.emission_floor = v;
        self
    }
    /// Sets the three pseudocounts (emission, transition, start).
    #[must_use]
    pub fn with_pseudocounts(mut self, emission: f64, transition: f64, start: f64) -> Self {
        self.emission_pseudocount = emission;
        self.transition_pseudocount = transition;
        self.start_pseudocount = start;
        self
    }
    /// Sets [`FitConfig::learn`].
    #[must_use]
    pub fn with_learn(mut self, v: Learn) -> Self {
        self.learn = v;
        self
    }
    /// Sets [`FitConfig::parallelism`].
    #[must_use]
    pub fn with_parallelism(mut self, v: Par) -> Self {
        self.parallelism = v;
        self
    }

    fn validate(&self, n_features: usize) -> Result<(), HmmError> {
        let bad = |option, reason: &str| Err(HmmError::InvalidOption { option, reason: reason.to_owned() });
        if self.n_states == 0 {
            return bad("n_states", "must be at least 1");
        }
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            return bad("tolerance", "must be a finite number >= 0");
        }
        if self.restarts == 0 {
            return bad("restarts", "must be at least 1");
        }
        if !(0.0..0.5).contains(&self.emission_floor) {
            return bad("emission_floor", "must be in [0, 0.5)");
        }
        for (name, v) in [
            ("emission_pseudocount", self.emission_pseudocount),
            ("transition_pseudocount", self.transition_pseudocount),
            ("start_pseudocount", self.start_pseudocount),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, "must be a finite number >= 0");
            }
        }
        if let Init::Model(m) = &self.init {
            if m.n_states() != self.n_states {
                return bad("init", &format!("model has {} states, n_states is {}", m.n_states(), self.n_states));
            }
            if m.n_features() != n_features {
                return bad("init", &format!("model has {} features, the data {}", m.n_features(), n_features));
            }
            if self.restarts != 1 {
                return bad("restarts", "must be 1 when starting from a given model");
            }
        }
        Ok(())
    }
}

/// Why EM stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum StopReason {
    /// The relative change of the objective fell below the tolerance.
    Converged {
        /// The last relative change.
        relative_change: f64,
    },
    /// `max_iterations` M-steps were done.
    MaxIterations,
}

/// What [`fit`] returns.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct FitResult {
    /// The fitted model (of the best restart).
    pub model: BernoulliHmm,
    /// `ln P(data | model)` of the fitted model.
    pub log_likelihood: f64,
    /// `trace[i]` is the objective of the parameters after `i` M-steps
    /// (`trace[0]`: the initial model; the last entry: `model`). The objective
    /// is the log-likelihood plus the log-prior of the pseudocounts (the
    /// log-likelihood itself when all pseudocounts are 0). Never decreases
    /// beyond rounding.
    pub trace: Vec<f64>,
    /// M-steps done in the best restart (`trace.len() - 1`).
    pub iterations: usize,
    /// E-steps done in the best restart after its first: `iterations`
    /// plus, with [`Acceleration::Squarem`], the extrapolations it rejected.
    pub e_steps: usize,
    /// Why the best restart stopped.
    pub stop: StopReason,
    /// States that received no posterior mass in the last E-step; their
    /// parameters were left as they were.
    pub empty_states: Vec<usize>,
    /// Final objective of every restart, in order.
    pub restart_objectives: Vec<f64>,
    /// Sequences that the last E-step computed in exact log space because
    /// scaled arithmetic could have lost precision on them.
    pub log_space_sequences: usize,
}

/// Sufficient statistics of an E-step.
#[derive(Debug, Clone)]
pub(crate) struct Stats {
    pub(crate) loglik: f64,
    pub(crate) start: Vec<f64>,
    pub(crate) trans: Mat<f64>,
    pub(crate) occupancy: Vec<f64>,
    pub(crate) emit: Mat<f64>,
    pub(crate) log_space: usize,
}

impl Stats {
    fn zeros(k: usize, f: usize) -> Self {
        Self {
            loglik: 0.0,
            start: vec![0.0; k],
            trans: Mat::zeros(k, k),
            occupancy: vec![0.0; k],
            emit: Mat::zeros(k, f),
            log_space: 0,
        }
    }

    fn add(&mut self, o: &Stats) {
        self.loglik += o.loglik;
        self.log_space += o.log_space;
        for (a, b) in self.start.iter_mut().zip(&o.start) {
            *a += b;
        }
        for (a, b) in self.occupancy.iter_mut().zip(&o.occupancy) {
            *a += b;
        }
        self.trans += &o.trans;
        self.emit += &o.emit;
    }
}

/// The E-step over one batch of sequences of similar lengths.
fn batch_stats(model: &BernoulliHmm, seqs: &[Sequence], idx: &[usize]) -> Result<Stats, HmmError> {
    crate::simd::vectorised(
        #[inline(always)]
        || batch_stats_inner(model, seqs, idx),
    )
}

#[inline(always)]
fn batch_stats_inner(model: &BernoulliHmm, seqs: &[Sequence], idx: &[usize]) -> Result<Stats, HmmError> {
    let (k, f) = (model.n_states(), model.n_features());
    let mut st = Stats::zeros(k, f);
    let mut members: Vec<usize> = idx.to_vec();
    let mut slow: Vec<usize> = Vec::new();
    while !members.is_empty() {
        let refs: Vec<&Sequence> = members.iter().map(|&i| &seqs[i]).collect();
        let em = engine::emissions(model, &refs);
        let fw = engine::forward(model, &em, false);
        let mut bad = fw.bad.clone();
        if bad.iter().all(|&b| !b) {
            // Statistics are gathered tile by tile as the backward pass
            // completes them, and kept only if no row is flagged.
            let (n, stack) = (em.n, em.stack);
            let mut part = Stats::zeros(k, f);
            let bw = engine::backward(model, &em, &fw, |tm| {
                let (y0, _) = stack.tile(tm.tile, f);
                for (j, col) in tm.gamma.chunks_exact(tm.rows).enumerate() {
                    part.occupancy[j] += engine::sum(col);
                    if tm.tile == 0 {
                        part.start[j] += engine::sum(&col[..n]);
                    }
                }
                faer::linalg::matmul::matmul(
                    part.emit.as_mut(),
                    faer::Accum::Add,
                    faer::MatRef::from_column_major_slice(tm.gamma, tm.rows, k).transpose(),
                    faer::MatRef::from_column_major_slice(&em.y[y0..y0 + tm.rows * f], tm.rows, f),
                    1.0,
                    Par::Seq,
                );
            });
            if bw.bad.iter().all(|&b| !b) {
                part.loglik = fw.loglik.iter().sum::<f64>();
                part.trans = bw.xi;
                st.add(&part);
                break;
            }
            bad = bw.bad;
        }
        let (keep, drop): (Vec<_>, Vec<_>) = members.iter().zip(&bad).partition(|(_, b)| !**b);
        slow.extend(drop.into_iter().map(|(&i, _)| i));
        members = keep.into_iter().map(|(&i, _)| i).collect();
    }
    for &i in &slow {
        let s = &seqs[i];
        let (gamma, xi, ll) = reference::posterior(model, s);
        if ll == f64::NEG_INFINITY {
            return Err(HmmError::ImpossibleSequence { sequence: i });
        }
        st.log_space += 1;
        st.loglik += ll;
        st.trans += &xi;
        for t in 0..s.len() {
            for j in 0..k {
                let g = gamma[(t, j)];
                st.occupancy[j] += g;
                if t == 0 {
                    st.start[j] += g;
                }
                for (ff, &y) in s.frame(t).iter().enumerate() {
                    if y == 1 {
                        st.emit[(j, ff)] += g;
                    }
                }
            }
        }
    }
    Ok(st)
}

/// The E-step over all sequences, batch results summed in a fixed order.
pub(crate) fn e_step(
    model: &BernoulliHmm,
    seqs: &[Sequence],
    batches: &[Vec<usize>],
    exec: &Executor,
) -> Result<Stats, HmmError> {
    let parts = exec.map(batches, |idx| batch_stats(model, seqs, idx));
    let mut total = Stats::zeros(model.n_states(), model.n_features());
    for p in parts {
        total.add(&p?);
    }
    Ok(total)
}

/// M-step probabilities below this are set to exactly 0.
pub(crate) const FLUSH: f64 = 1e-300;

/// Occupancy below this counts as "no posterior mass".
pub(crate) const EMPTY: f64 = 1e-300;

fn log_prior(model: &BernoulliHmm, cfg: &FitConfig) -> f64 {
    let mut lp = 0.0;
    let xlogy = |a: f64, p: f64| if a == 0.0 { 0.0 } else { a * p.ln() };
    if cfg.start_pseudocount > 0.0 {
        lp += model.start().iter().map(|&p| xlogy(cfg.start_pseudocount, p)).sum::<f64>();
    }
    let (k, f) = (model.n_states(), model.n_features());
    if cfg.transition_pseudocount > 0.0 {
        let a = model.transitions();
        for i in 0..k {
            for j in 0..k {
                lp += xlogy(cfg.transition_pseudocount, a[(i, j)]);
            }
        }
    }
    if cfg.emission_pseudocount > 0.0 {
        let e = model.emission();
        for i in 0..k {
            for j in 0..f {
                lp += xlogy(cfg.emission_pseudocount, e[(i, j)]) + xlogy(cfg.emission_pseudocount, 1.0 - e[(i, j)]);
            }
        }
    }
    lp
}

fn m_step(model: &BernoulliHmm, st: &Stats, cfg: &FitConfig, n_seqs: usize) -> Result<BernoulliHmm, HmmError> {
    let (k, f) = (model.n_states(), model.n_features());
    let mut start = model.start().to_vec();
    if cfg.learn.start {
        let a = cfg.start_pseudocount;
        let den = n_seqs as f64 + k as f64 * a;
        start = st.start.iter().map(|&s| (s + a) / den).collect();
    }
    let mut trans = model.transitions().to_owned();
    if cfg.learn.transitions {
        let a = cfg.transition_pseudocount;
        for i in 0..k {
            let row: f64 = (0..k).map(|j| st.trans[(i, j)]).sum::<f64>() + k as f64 * a;
            if row > EMPTY {
                for j in 0..k {
                    trans[(i, j)] = (st.trans[(i, j)] + a) / row;
                }
            }
        }
    }
    let mut emission = model.emission().to_owned();
    if cfg.learn.emission {
        let (a, lo) = (cfg.emission_pseudocount, cfg.emission_floor);
        for i in 0..k {
            let den = st.occupancy[i] + 2.0 * a;
            if den > EMPTY {
                for j in 0..f {
                    emission[(i, j)] = ((st.emit[(i, j)] + a) / den).clamp(lo, 1.0 - lo);
                }
            }
        }
    }
    // Probabilities below FLUSH become exactly 0: EM drives unused ones
    // towards 0 geometrically, and subnormal numbers would slow every
    // later matrix product ~100x while weighing nothing. Parameters that
    // are not learned are left as they are, to the bit.
    if cfg.learn.start {
        start.iter_mut().filter(|v| **v < FLUSH).for_each(|v| *v = 0.0);
        renormalise(&mut start);
    }
    if cfg.learn.transitions {
        for i in 0..k {
            for j in 0..k {
                if trans[(i, j)] < FLUSH {
                    trans[(i, j)] = 0.0;
                }
            }
            let s: f64 = (0..k).map(|j| trans[(i, j)]).sum();
            for j in 0..k {
                trans[(i, j)] /= s;
            }
        }
    }
    if cfg.learn.emission {
        for i in 0..k {
            for j in 0..f {
                // (No flush towards 1: a double below 1 is at most
                // 1 - 2^-53, far from 1 - FLUSH.)
                let e = &mut emission[(i, j)];
                if *e < FLUSH {
                    *e = 0.0;
                }
            }
        }
    }
    BernoulliHmm::new(start, trans, emission)
}

fn renormalise(v: &mut [f64]) {
    let s: f64 = v.iter().sum();
    v.iter_mut().for_each(|x| *x /= s);
}

/// A uniform draw from 53 random bits, portable across platforms and
/// versions of `rand`: the midpoint of one of 2^53 equal cells of (0, 1).
/// The top cell's midpoint, `1 - 2^-54`, rounds to 1.0 (a chance of 2^-53).
pub(crate) fn unit_open<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    unit_of_bits(rng.next_u64())
}

/// [`unit_open`] of the bits drawn.
fn unit_of_bits(bits: u64) -> f64 {
    ((bits >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
}

/// A uniform integer in `0..n` (`n > 0`) from 64 random bits (multiply-shift).
pub(crate) fn below<R: Rng + ?Sized>(rng: &mut R, n: usize) -> usize {
    below_of_bits(rng.next_u64(), n)
}

/// [`below`] of the bits drawn: `floor(bits n / 2^64)`.
fn below_of_bits(bits: u64, n: usize) -> usize {
    ((u128::from(bits) * n as u128) >> 64) as usize
}

fn dirichlet_one<R: Rng + ?Sized>(rng: &mut R, k: usize) -> Vec<f64> {
    let mut v: Vec<f64> = (0..k).map(|_| -unit_open(rng).ln()).collect();
    renormalise(&mut v);
    v
}

/// The random initial model of restart `restart` (see [`Init::Random`]).
///
/// # Errors
/// [`HmmError::NoStates`] or [`HmmError::NoFeatures`] for zero sizes.
pub fn random_model(
    n_states: usize,
    n_features: usize,
    seed: u64,
    restart: u64,
    floor: f64,
) -> Result<BernoulliHmm, HmmError> {
    let mut rng = ChaCha8Rng::from_seed(chacha_key(seed));
    rng.set_stream(restart);
    let k = n_states;
    let start = dirichlet_one(&mut rng, k);
    let mut trans = Mat::zeros(k, k);
    for i in 0..k {
        for (j, v) in dirichlet_one(&mut rng, k).into_iter().enumerate() {
            trans[(i, j)] = v;
        }
    }
    let mut emission = Mat::zeros(k, n_features);
    for i in 0..k {
        for j in 0..n_features {
            emission[(i, j)] = unit_open(&mut rng).clamp(floor, 1.0 - floor);
        }
    }
    BernoulliHmm::new(start, trans, emission)
}

/// A ChaCha key from a `u64` by SplitMix64, fixed here so that random
/// initialisations do not depend on how a `rand_core` version expands seeds.
pub(crate) fn chacha_key(seed: u64) -> [u8; 32] {
    let mut key = [0u8; 32];
    for (i, chunk) in key.chunks_exact_mut(8).enumerate() {
        let mut z = seed.wrapping_add(i as u64).wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        chunk.copy_from_slice(&(z ^ (z >> 31)).to_le_bytes());
    }
    key
}

/// The initial model of [`Init::FromData`] for restart `restart`.
///
/// # Errors
/// [`HmmError::NoSequences`] for no data, [`HmmError::NoStates`].
pub fn data_model(
    sequences: &[Sequence],
    n_states: usize,
    seed: u64,
    restart: u64,
    frames: usize,
    floor: f64,
) -> Result<BernoulliHmm, HmmError> {
    let first = sequences.first().ok_or(HmmError::NoSequences)?;
    let f = first.n_features();
    let base = random_model(n_states, f, seed, restart, floor)?;
    let mut rng = ChaCha8Rng::from_seed(chacha_key(seed ^ 0x6a09_e667_f3bc_c908));
    rng.set_stream(restart);
    let total: usize = sequences.iter().map(Sequence::len).sum();
    let mut emission = Mat::zeros(n_states, f);
    for k in 0..n_states {
        let mut mean = vec![0.0; f];
        for _ in 0..frames {
            let mut pick = below(&mut rng, total);
            let s = sequences.iter().find(|s| {
                if pick < s.len() {
                    true
                } else {
                    pick -= s.len();
                    false
                }
            });
            let frame = s.expect("pick < total").frame(pick);
            for (m, &y) in mean.iter_mut().zip(frame) {
                *m += f64::from(y) / frames as f64;
            }
        }
        for (j, m) in mean.into_iter().enumerate() {
            emission[(k, j)] = (0.25 + 0.5 * m).clamp(floor, 1.0 - floor);
        }
    }
    BernoulliHmm::new(base.start().to_vec(), base.transitions().to_owned(), emission)
}

/// The initial model of [`Init::Segmental`] for restart `restart`.
///
/// # Errors
/// [`HmmError::NoSequences`] for no data, [`HmmError::NoStates`].
pub fn segmental_model(
    sequences: &[Sequence],
    n_states: usize,
    seed: u64,
    restart: u64,
    floor: f64,
) -> Result<BernoulliHmm, HmmError> {
    let first = sequences.first().ok_or(HmmError::NoSequences)?;
    if n_states == 0 {
        return Err(HmmError::NoStates);
    }
    let (k, f) = (n_states, first.n_features());
    let lens: Vec<usize> = sequences.iter().map(Sequence::len).collect();
    let mut layout = Segments::new(k, &lens, seed, restart);
    let mut sums = Mat::<f64>::zeros(k, f);
    let mut counts = vec![0.0; k];
    for s in sequences {
        let owners = layout.owners(s.len());
        for (t, &j) in owners.iter().enumerate() {
            counts[j] += 1.0;
            for (ff, &y) in s.frame(t).iter().enumerate() {
                sums[(j, ff)] += f64::from(y);
            }
        }
    }
    let emission = Mat::from_fn(k, f, |j, ff| ((sums[(j, ff)] + 0.5) / (counts[j] + 1.0)).clamp(floor, 1.0 - floor));
    let (start, trans) = layout.chain();
    BernoulliHmm::new(start, trans, emission)
}

/// The flat start's layout ([`Init::Segmental`]): `min(K, longest)` time
/// segments, each owned by a block of states; every sequence cut into
/// equal segments, each segment's frames given to one state of its block
/// drawn at random; a left-to-right chain over the blocks.
pub(crate) struct Segments {
    k: usize,
    segments: usize,
    /// States of segment `b`: `first_state[b] .. first_state[b + 1]`.
    first_state: Vec<usize>,
    mean_len: f64,
    rng: ChaCha8Rng,
}

impl Segments {
    pub(crate) fn new(k: usize, lens: &[usize], seed: u64, restart: u64) -> Self {
        let longest = lens.iter().copied().max().unwrap_or(1).max(1);
        let segments = k.min(longest);
        let first_state: Vec<usize> = (0..=segments).map(|b| (b * k).div_ceil(segments)).collect();
        let mut rng = ChaCha8Rng::from_seed(chacha_key(seed ^ 0xbb67_ae85_84ca_a73b));
        rng.set_stream(restart);
        let mean_len = lens.iter().sum::<usize>() as f64 / lens.len().max(1) as f64;
        Self { k, segments, first_state, mean_len, rng }
    }

    /// The state that takes each frame of the next sequence, of `t_len` frames.
    pub(crate) fn owners(&mut self, t_len: usize) -> Vec<usize> {
        let owner: Vec<usize> = (0..self.segments)
            .map(|b| {
                let m = self.first_state[b + 1] - self.first_state[b];
                self.first_state[b] + below(&mut self.rng, m)
            })
            .collect();
        (0..t_len).map(|t| owner[t * self.segments / t_len]).collect()
    }

    /// Start and transitions: the first block starts, each block stays or
    /// moves to the next at the rate the mean length implies, every other
    /// entry [`SEGMENT_LEAK`] (renormalised).
    pub(crate) fn chain(mut self) -> (Vec<f64>, Mat<f64>) {
        let (k, segments) = (self.k, self.segments);
        let segment_of_state = |j: usize| j * segments / k;
        let p_next = (segments as f64 / self.mean_len).min(1.0);
        let mut start: Vec<f64> = (0..k).map(|j| if segment_of_state(j) == 0 { 1.0 } else { SEGMENT_LEAK }).collect();
        renormalise(&mut start);
        let mut trans = Mat::zeros(k, k);
        for i in 0..k {
            let b = segment_of_state(i);
            let (stay, next) = if b + 1 == segments { (1.0, 0.0) } else { (1.0 - p_next, p_next) };
            let mut row = vec![SEGMENT_LEAK; k];
            for (target, mass) in [(b, stay), (b + 1, next)] {
                if target >= segments || mass == 0.0 {
                    continue;
                }
                let members = self.first_state[target]..self.first_state[target + 1];
                let w: Vec<f64> = members.clone().map(|_| 0.5 + unit_open(&mut self.rng)).collect();
                let total: f64 = w.iter().sum();
                for (j, wj) in members.zip(w) {
                    row[j] = mass * wj / total;
                }
            }
            renormalise(&mut row);
            for (j, v) in row.into_iter().enumerate() {
                trans[(i, j)] = v;
            }
        }
        (start, trans)
    }
}

struct Run {
    model: BernoulliHmm,
    stats: Stats,
    trace: Vec<f64>,
    stop: StopReason,
    e_steps: usize,
}

/// The EM loop shared by the dense and the sparse models: E-step (which
/// returns its statistics and the objective of the model it was given),
/// stop test on the relative change of the objective, M-step. Returns the
/// last model, its statistics, the trace and why it stopped.
pub(crate) fn iterate<M, S, E>(
    init: M,
    max_iterations: usize,
    tolerance: f64,
    mut e_step: impl FnMut(&M) -> Result<(S, f64), E>,
    mut m_step: impl FnMut(&M, &S) -> Result<M, E>,
) -> Result<(M, S, Vec<f64>, StopReason), E> {
    let mut model = init;
    let mut trace: Vec<f64> = Vec::new();
    loop {
        let (stats, objective) = e_step(&model)?;
        if let Some(&prev) = trace.last() {
            let relative_change = (objective - prev) / prev.abs().max(f64::MIN_POSITIVE);
            trace.push(objective);
            if relative_change.abs() < tolerance {
                return Ok((model, stats, trace, StopReason::Converged { relative_change }));
            }
        } else {
            trace.push(objective);
        }
        if trace.len() > max_iterations {
            return Ok((model, stats, trace, StopReason::MaxIterations));
        }
        model = m_step(&model, &stats)?;
    }
}

/// How EM moves between iterations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum Acceleration {
    /// Plain EM: each iteration is one E-step and one M-step (default).
    #[default]
    None,
    /// SQUAREM (Varadhan and Roland, Scand. J. Statist. 35, 2008; the
    /// "SqS3" step length): from two EM steps `x1 = F(x0)`, `x2 = F(x1)`,
    /// the extrapolation `x0 - 2 a r + a^2 v` with `r = x1 - x0`,
    /// `v = x2 - 2 x1 + x0` and `a = -|r| / |v|` (at most -1, at least
    /// -`step_max`; `step_max` starts at 4 and quadruples each time the
    /// step reaches it). Its every parameter is an affine combination of
    /// three models', so rows still sum to 1 and tied or parametric
    /// structure is kept; a step that leaves a bound is halved towards
    /// `x2` (`a = -1`) until it is inside. The extrapolated model is kept
    /// only if its objective is at least that of `x1`; otherwise EM goes on
    /// from `x2` (one more E-step). The objective therefore never
    /// decreases, and the stopping rule is plain EM's, on the change
    /// between consecutive E-steps; each E-step counts as one iteration.
    /// On slowly converging fits (long durations, many tied parameters) it
    /// reaches the same tolerance in several times fewer E-steps; the
    /// optimum it stops at may differ from plain EM's within the tolerance.
    Squarem,
}

/// The SQUAREM loop ([`Acceleration::Squarem`]): as [`iterate`], plus
/// `flat` (a model's parameters as one vector) and `unflat` (the model
/// with parameters `x`, given the vectors of the three models combined;
/// `None` when `x` leaves a bound), and `recoverable` (an E-step error of
/// an extrapolated model that means "go on with plain EM", such as a
/// sequence it cannot produce). The trace holds the objective of every
/// model the run moves through; `max_iterations` bounds the E-steps after
/// the first, rejected extrapolations included, whose number is returned
/// last.
#[allow(clippy::too_many_arguments)]
pub(crate) fn iterate_squarem<M, S, E>(
    init: M,
    max_iterations: usize,
    tolerance: f64,
    mut e_step: impl FnMut(&M) -> Result<(S, f64), E>,
    mut m_step: impl FnMut(&M, &S) -> Result<M, E>,
    flat: impl Fn(&M) -> Vec<f64>,
    unflat: impl Fn(&M, &[f64], [&[f64]; 3]) -> Option<M>,
    recoverable: impl Fn(&E) -> bool,
) -> Result<(M, S, Vec<f64>, StopReason, usize), E> {
    let converged = |prev: f64, next: f64| {
        let relative_change = (next - prev) / prev.abs().max(f64::MIN_POSITIVE);
        (relative_change.abs() < tolerance).then_some(StopReason::Converged { relative_change })
    };
    let norm = |x: &[f64]| x.iter().map(|y| y * y).sum::<f64>().sqrt();
    let (mut stats0, f0) = e_step(&init)?;
    let mut x0 = init;
    let mut trace = vec![f0];
    let mut e_steps = 0;
    let mut step_max = 4.0f64;
    loop {
        if e_steps >= max_iterations {
            return Ok((x0, stats0, trace, StopReason::MaxIterations, e_steps));
        }
        // One EM step: x1.
        let x1 = m_step(&x0, &stats0)?;
        let (stats1, f1) = e_step(&x1)?;
        e_steps += 1;
        let prev = *trace.last().expect("a trace");
        trace.push(f1);
        if let Some(stop) = converged(prev, f1) {
            return Ok((x1, stats1, trace, stop, e_steps));
        }
        if e_steps >= max_iterations {
            return Ok((x1, stats1, trace, StopReason::MaxIterations, e_steps));
        }
        // The second, x2 (not yet evaluated), and the extrapolation.
        let x2 = m_step(&x1, &stats1)?;
        let (p0, p1, p2) = (flat(&x0), flat(&x1), flat(&x2));
        let r: Vec<f64> = p1.iter().zip(&p0).map(|(a, b)| a - b).collect();
        let v: Vec<f64> = p2.iter().zip(&p1).zip(&p0).map(|((c, b), a)| c - 2.0 * b + a).collect();
        let (nr, nv) = (norm(&r), norm(&v));
        let mut alpha = if nv > 0.0 && nr.is_finite() { (-(nr / nv)).clamp(-step_max, -1.0) } else { -1.0 };
        if alpha <= -step_max {
            step_max *= 4.0;
        }
        let mut candidate = None;
        // Halved towards x2 (alpha = -1) until inside the bounds.
        while alpha < -1.0 - 1e-3 {
            let x: Vec<f64> =
                p0.iter().zip(&r).zip(&v).map(|((a, ri), vi)| a - 2.0 * alpha * ri + alpha * alpha * vi).collect();
            if let Some(m) = unflat(&x0, &x, [&p0, &p1, &p2]) {
                candidate = Some(m);
                break;
            }
            alpha = (alpha - 1.0) / 2.0;
        }
        let mut next = None;
        if let Some(m) = candidate {
            e_steps += 1;
            match e_step(&m) {
                Ok((st, fc)) if fc.is_finite() && fc >= f1 => next = Some((m, st, fc)),
                Ok(_) => {}
                Err(e) if recoverable(&e) => {}
                Err(e) => return Err(e),
            }
            if next.is_none() && e_steps >= max_iterations {
                return Ok((x1, stats1, trace, StopReason::MaxIterations, e_steps));
            }
        }
        let (x, st, fx) = match next {
            Some(n) => n,
            None => {
                e_steps += 1;
                let (st, f2) = e_step(&x2)?;
                (x2, st, f2)
            }
        };
        trace.push(fx);
        if let Some(stop) = converged(f1, fx) {
            return Ok((x, st, trace, stop, e_steps));
        }
        x0 = x;
        stats0 = st;
    }
}

/// The parameters `x` of an extrapolation, with every entry on which the
/// three combined vectors agree taken exactly from them (so that fixed
/// parameters and structural zeros stay bit for bit), or `None` when an
/// entry it moved leaves `[0, 1]`, or, in `floored` (the emissions),
/// `[floor, 1 - floor]`.
pub(crate) fn snap_extrapolation(
    x: &[f64],
    ps: [&[f64]; 3],
    floored: std::ops::Range<usize>,
    floor: f64,
) -> Option<Vec<f64>> {
    snap_within(x, ps, |i| if floored.contains(&i) { (floor, 1.0 - floor) } else { (0.0, 1.0) })
}

/// [`snap_extrapolation`] with the bounds of entry `i` given by `bounds(i)`
/// (closed; a value that is not a number is outside every bound).
pub(crate) fn snap_within(
    x: &[f64],
    [p0, p1, p2]: [&[f64]; 3],
    bounds: impl Fn(usize) -> (f64, f64),
) -> Option<Vec<f64>> {
    let mut out = Vec::with_capacity(x.len());
    for (i, &xi) in x.iter().enumerate() {
        let (lo, hi) = bounds(i);
        if p0[i] == p1[i] && p1[i] == p2[i] {
            out.push(p0[i]);
        } else if (lo..=hi).contains(&xi) {
            out.push(xi);
        } else {
            return None;
        }
    }
    Some(out)
}

fn run_em(
    init: BernoulliHmm,
    seqs: &[Sequence],
    batches: &[Vec<usize>],
    exec: &Executor,
    cfg: &FitConfig,
) -> Result<Run, HmmError> {
    let e = |m: &BernoulliHmm| {
        let stats = e_step(m, seqs, batches, exec)?;
        let objective = stats.loglik + log_prior(m, cfg);
        Ok((stats, objective))
    };
    let m = |m: &BernoulliHmm, stats: &Stats| m_step(m, stats, cfg, seqs.len());
    let (max, tol) = (cfg.max_iterations, cfg.tolerance);
    if cfg.acceleration == Acceleration::Squarem {
        let k = init.n_states();
        let unflat = |_: &BernoulliHmm, x: &[f64], ps: [&[f64]; 3]| dense_unflat(x, ps, k, cfg.emission_floor);
        let recoverable = |e: &HmmError| matches!(e, HmmError::ImpossibleSequence { .. });
        let (model, stats, trace, stop, e_steps) =
            iterate_squarem(init, max, tol, e, m, dense_flat, unflat, recoverable)?;
        return Ok(Run { model, stats, trace, stop, e_steps });
    }
    let (model, stats, trace, stop) = iterate(init, max, tol, e, m)?;
    let e_steps = trace.len() - 1;
    Ok(Run { model, stats, trace, stop, e_steps })
}

/// A dense model's parameters as one vector, for [`Acceleration::Squarem`]:
/// start, transitions and emissions, row-major.
fn dense_flat(m: &BernoulliHmm) -> Vec<f64> {
    let (a, e) = (m.transitions(), m.emission());
    let mut out = m.start().to_vec();
    for i in 0..a.nrows() {
        out.extend((0..a.ncols()).map(|j| a[(i, j)]));
    }
    for i in 0..e.nrows() {
        out.extend((0..e.ncols()).map(|j| e[(i, j)]));
    }
    out
}

/// The model of [`dense_flat`] parameters `x` (an extrapolation of `ps`),
/// or `None` when it leaves a bound (a probability outside `[0, 1]`, a
/// moved emission outside `[floor, 1 - floor]`).
fn dense_unflat(x: &[f64], ps: [&[f64]; 3], k: usize, floor: f64) -> Option<BernoulliHmm> {
    let at = k + k * k;
    let x = snap_extrapolation(x, ps, at..x.len(), floor)?;
    let f = (x.len() - at) / k;
    let a = Mat::from_fn(k, k, |i, j| x[k + i * k + j]);
    let e = Mat::from_fn(k, f, |i, j| x[at + i * f + j]);
    BernoulliHmm::new(x[..k].to_vec(), a, e).ok()
}

/// One EM iteration from `model`: what the E-step measured, and the model
/// after the M-step.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct EmStep {
    /// `ln P(data | model)` of the model given to [`em_step`].
    pub log_likelihood: f64,
    /// The same plus the log-prior of the pseudocounts.
    pub objective: f64,
    /// The model after the M-step.
    pub model: BernoulliHmm,
}

/// One E-step and one M-step, with the settings of `config` (its `init`,
/// `restarts`, `max_iterations` and `tolerance` are not used). For callers
/// who drive EM themselves.
///
/// # Errors
/// As [`fit`].
pub fn em_step(model: &BernoulliHmm, sequences: &[Sequence], config: &FitConfig) -> Result<EmStep, HmmError> {
    if sequences.is_empty() {
        return Err(HmmError::NoSequences);
    }
    sequences.iter().enumerate().try_for_each(|(i, s)| model.check_sequence(s, i))?;
    let cfg = FitConfig {
        n_states: model.n_states(),
        init: Init::Model(Box::new(model.clone())),
        restarts: 1,
        ..config.clone()
    };
    cfg.validate(model.n_features())?;
    let batches = plan_padded(sequences, |len| engine::em_batch_size(model.n_states(), model.n_features(), len));
    let exec = Executor::new(config.parallelism);
    let stats = e_step(model, sequences, &batches, &exec)?;
    let objective = stats.loglik + log_prior(model, &cfg);
    Ok(EmStep { log_likelihood: stats.loglik, objective, model: m_step(model, &stats, &cfg, sequences.len())? })
}

/// Fits a Bernoulli HMM to `sequences` by Baum-Welch.
///
/// Sequences may have different lengths; sequences of similar lengths share
/// one matrix product per step (the shorter ones padded exactly). The E-step runs on `config.parallelism`
/// threads and gives bit-identical results for any thread count.
///
/// # Errors
/// [`HmmError::NoSequences`], [`HmmError::FeatureMismatch`] (sequences must
/// share the first one's feature count), [`HmmError::InvalidOption`], or
/// [`HmmError::ImpossibleSequence`] when the initial model cannot produce a
/// sequence (possible only with exact 0/1 parameters).
pub fn fit(sequences: &[Sequence], config: &FitConfig) -> Result<FitResult, HmmError> {
    let first = sequences.first().ok_or(HmmError::NoSequences)?;
    let f = first.n_features();
    for (i, s) in sequences.iter().enumerate() {
        if s.n_features() != f {
            return Err(HmmError::FeatureMismatch { sequence: i, expected: f, found: s.n_features() });
        }
    }
    config.validate(f)?;
    let batches = plan_padded(sequences, |len| engine::em_batch_size(config.n_states, f, len));
    let exec = Executor::new(config.parallelism);
    let mut best: Option<Run> = None;
    let mut restart_objectives = Vec::with_capacity(config.restarts);
    for r in 0..config.restarts {
        let init = match &config.init {
            Init::Random { seed } => random_model(config.n_states, f, *seed, r as u64, config.emission_floor)?,
            Init::FromData { seed, frames } => {
                data_model(sequences, config.n_states, *seed, r as u64, (*frames).max(1), config.emission_floor)?
            }
            Init::Segmental { seed } => {
                segmental_model(sequences, config.n_states, *seed, r as u64, config.emission_floor)?
            }
            Init::Model(m) => (**m).clone(),
        };
        let run = run_em(init, sequences, &batches, &exec, config)?;
        let obj = *run.trace.last().expect("trace has the initial objective");
        restart_objectives.push(obj);
        if best.as_ref().is_none_or(|b| obj > *b.trace.last().expect("non-empty")) {
            best = Some(run);
        }
    }
    let run = best.expect("at least one restart");
    let empty_states = (0..config.n_states).filter(|&k| run.stats.occupancy[k] <= EMPTY).collect();
    Ok(FitResult {
        log_likelihood: run.stats.loglik,
        iterations: run.trace.len() - 1,
        e_steps: run.e_steps,
        stop: run.stop,
        empty_states,
        restart_objectives,
        log_space_sequences: run.stats.log_space,
        trace: run.trace,
        model: run.model,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const STAR: [f64; 3] = [0.3, 0.6, 0.5];

    /// A slow linear "EM" map `x -> x* + c (x - x*)` per coordinate, whose
    /// objective `-|x - x*|^2` (less 1) rises at every step, inside `[0, 1]`.
    fn run(c: [f64; 3], squarem: bool, bound: f64) -> (Vec<f64>, Vec<f64>, StopReason, usize) {
        let e = |x: &Vec<f64>| Ok::<_, ()>(((), -(0..3).map(|i| (x[i] - STAR[i]).powi(2)).sum::<f64>() - 1.0));
        let m = |x: &Vec<f64>, _: &()| Ok((0..3).map(|i| STAR[i] + c[i] * (x[i] - STAR[i])).collect::<Vec<f64>>());
        let x0 = vec![0.9, 0.1, 0.95];
        if squarem {
            let unflat = |_: &Vec<f64>, x: &[f64], ps: [&[f64]; 3]| {
                snap_extrapolation(x, ps, 0..0, 0.0).filter(|v| v.iter().all(|&y| y <= bound))
            };
            let (x, (), trace, stop, e_steps) =
                iterate_squarem(x0, 10_000, 1e-12, e, m, |x: &Vec<f64>| x.clone(), unflat, |_| false).unwrap();
            (x, trace, stop, e_steps)
        } else {
            let (x, (), trace, stop) = iterate(x0, 10_000, 1e-12, e, m).unwrap();
            let n = trace.len() - 1;
            (x, trace, stop, n)
        }
    }

    /// SQUAREM on a slow contraction: the same fixed point in a few
    /// E-steps where plain EM takes thousands (a scalar linear map is
    /// solved exactly by one extrapolation of step `-1 / (1 - c)`; the
    /// step bound grows 4, 16, 64, 256 to reach it); the objective never
    /// decreases; a bound that cuts the extrapolation still converges.
    #[test]
    fn squarem_solves_a_slow_contraction_in_few_steps() {
        let c = [0.99, 0.99, 0.99];
        let (xp, _, sp, np) = run(c, false, 1.0);
        let (xs, trace, ss, ns) = run(c, true, 1.0);
        assert!(matches!(sp, StopReason::Converged { .. }) && matches!(ss, StopReason::Converged { .. }));
        assert!(np > 1000, "{np}");
        assert!(ns < 20, "{ns}");
        for (a, b) in xp.iter().zip(&xs) {
            assert!((a - b).abs() < 1e-4, "{xp:?} {xs:?}");
        }
        assert!((xs[0] - 0.3).abs() < 1e-9 && (xs[1] - 0.6).abs() < 1e-9, "{xs:?}");
        assert!(trace.windows(2).all(|w| w[1] >= w[0]), "{trace:?}");
        // Different rates per coordinate: not exact, still fast.
        let (_, trace, ss, ns) = run([0.99, 0.9, 0.995], true, 1.0);
        assert!(matches!(ss, StopReason::Converged { .. }) && ns < 200, "{ns}");
        assert!(trace.windows(2).all(|w| w[1] >= w[0]));
        // Extrapolations past 0.92 are out of bounds: halved back until inside.
        let (x, _, ss, ns) = run(c, true, 0.92);
        assert!(matches!(ss, StopReason::Converged { .. }) && ns < 1000, "{ns}");
        assert!(x.iter().all(|&y| y <= 0.92));
    }

    /// Entries equal in the three vectors are taken from them exactly, the
    /// rest must be probabilities.
    #[test]
    fn extrapolations_snap_fixed_entries_and_respect_bounds() {
        let (p0, p1, p2) = ([0.5, 0.0, 0.2], [0.5, 0.0, 0.3], [0.5, 0.0, 0.35]);
        let x = [0.5 + 1e-16, 1e-17, 0.4];
        assert_eq!(snap_extrapolation(&x, [&p0, &p1, &p2], 0..0, 0.0), Some(vec![0.5, 0.0, 0.4]));
        assert_eq!(snap_extrapolation(&[0.5, 0.0, 1.2], [&p0, &p1, &p2], 0..0, 0.0), None);
        assert_eq!(snap_extrapolation(&[0.5, 0.0, -0.1], [&p0, &p1, &p2], 0..0, 0.0), None);
        // A floored entry that moved must stay within the floor; a fixed one is kept.
        assert_eq!(snap_extrapolation(&x, [&p0, &p1, &p2], 0..3, 0.45), None);
        assert_eq!(snap_extrapolation(&x, [&p0, &p1, &p2], 0..2, 0.45), Some(vec![0.5, 0.0, 0.4]));
    }

    /// Each 8-byte chunk `i` of the key is the first output of SplitMix64
    /// seeded `seed + i` (Vigna's reference: 0xe220a8397b1dcdaf for seed 0;
    /// the others from an independent implementation in Python).
    #[test]
    fn chacha_keys_are_splitmix64() {
        let words = |seed| {
            let key = chacha_key(seed);
            let w: Vec<u64> = key.chunks_exact(8).map(|c| u64::from_le_bytes(c.try_into().unwrap())).collect();
            w
        };
        assert_eq!(
            words(0),
            [0xe220_a839_7b1d_cdaf, 0x910a_2dec_8902_5cc1, 0x9758_35de_1c97_56ce, 0x1d0b_14e4_db01_8fed]
        );
        assert_eq!(
            words(12345),
            [0x2211_8258_a9d1_11a0, 0xcb7e_37b4_889c_6fe7, 0x51b0_5987_a27f_ba4d, 0x8a65_039e_081a_0299]
        );
    }

    /// The top 53 bits pick a cell of width 2^-53, the draw is its midpoint.
    #[test]
    fn unit_draws_from_bits() {
        let cell = 1.0 / 9_007_199_254_740_992.0; // 2^-53
        assert_eq!(unit_of_bits(0), 0.5 * cell);
        assert_eq!(unit_of_bits((1 << 11) - 1), 0.5 * cell, "the low 11 bits are dropped");
        assert_eq!(unit_of_bits(1 << 11), 1.5 * cell);
        assert_eq!(unit_of_bits(1 << 63), 0.5 + 0.5 * cell);
        assert_eq!(unit_of_bits(3 << 62), 0.75 + 0.5 * cell);
        assert_eq!(unit_of_bits(u64::MAX - (1 << 11)), 1.0 - 1.5 * cell);
        assert_eq!(unit_of_bits(u64::MAX), 1.0, "1 - 2^-54 rounds to 1 (documented)");
    }

    /// `floor(bits n / 2^64)`, by hand.
    #[test]
    fn integers_below_n_from_bits() {
        assert_eq!(below_of_bits(0, 10), 0);
        assert_eq!(below_of_bits(u64::MAX, 10), 9);
        assert_eq!(below_of_bits(1 << 63, 10), 5);
        assert_eq!(below_of_bits((1 << 63) - 1, 10), 4);
        assert_eq!(below_of_bits(u64::MAX / 3 + 1, 3), 1);
        assert_eq!(below_of_bits(u64::MAX, 1), 0);
        assert_eq!(below_of_bits(u64::MAX, usize::MAX), usize::MAX - 1);
    }
}
