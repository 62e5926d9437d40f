//! Emission families beyond independent Bernoulli features, with missing
//! values: the likelihood of a frame given each hidden state, the expected
//! sufficient statistics of EM's E-step, the M-step (with hmmlearn's priors
//! where hmmlearn has them) and sampling.
//!
//! A frame is a row of `f64` values, `NaN` where a feature is missing: a
//! 0/1 value for a [`Bernoulli`] feature, a symbol `0..n` for a
//! [`Categorical`] one, a count for a [`Poisson`] one, any real for a
//! [`Gaussian`] one. [`Emission::Independent`] splits a frame's features
//! into consecutive blocks of different families (binary detectors beside
//! continuous positions); a frame's likelihood is the product of its
//! blocks'.
//!
//! # Missing values, exactly
//! The likelihood of a frame is the marginal over its observed features
//! (for a full covariance, the Gaussian of the observed sub-vector); a
//! frame with every feature missing has likelihood 1. The E-step's
//! statistics fill in what is missing by its conditional expectation
//! given the state and the observed features (for a Gaussian, the
//! conditional mean and covariance of the missing part; for the
//! independent families, the state's own expectation), so that the M-step
//! is EM's on the observed data: the observed-data likelihood never
//! decreases.
//!
//! # Where they run
//! [`crate::Hmm`] runs these families on the dense engine, and
//! [`crate::SparseHmm::with_family`] on the sparse one (tied groups: each
//! group is one state of the `Emission`), inference and Baum-Welch alike.

mod discrete;
pub(crate) mod flat;
mod gaussian;
mod init;

pub use discrete::{Bernoulli, Categorical, Poisson};
pub use gaussian::{Covariance, Gaussian, GaussianPriors};
pub use init::Kind;

use faer::{Mat, MatRef};
use rand::Rng;

use crate::HmmError;

/// An emission family with its parameters for every hidden state.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Emission {
    /// Independent 0/1 features.
    Bernoulli(Bernoulli),
    /// Independent categorical features, each with its own symbols.
    Categorical(Categorical),
    /// A multivariate normal.
    Gaussian(Gaussian),
    /// Independent counts.
    Poisson(Poisson),
    /// Consecutive blocks of features, each of its own family, independent
    /// given the state (every block has the same number of states).
    Independent(Vec<Emission>),
}

/// The M-step's priors, by family (hmmlearn's definitions and defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct Priors {
    /// Gaussian means and covariances.
    pub gaussian: GaussianPriors,
    /// Dirichlet parameter of every categorical row (hmmlearn's
    /// `emissionprob_prior`; 1 adds nothing).
    pub categorical: f64,
    /// Poisson rates: `(alpha + N y_j) / (beta + N)`, `N` the total
    /// occupancy and `y_j` state `j`'s mean (hmmlearn's `lambdas_prior`,
    /// `lambdas_weight`; 0 and 0 give the maximum-likelihood rate).
    pub poisson: (f64, f64),
    /// Bernoulli probabilities are kept within `[floor, 1 - floor]`.
    pub bernoulli_floor: f64,
}

impl Default for Priors {
    fn default() -> Self {
        Self { gaussian: GaussianPriors::default(), categorical: 1.0, poisson: (0.0, 0.0), bernoulli_floor: 0.0 }
    }
}

/// Which emission parameters an M-step updates (hmmlearn's `params`
/// letters: `m` and `c` of a Gaussian; `e` and `l`, the probabilities and
/// rates of the other families, are their means).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EmissionLearn {
    /// A Gaussian's means; the probabilities of a Bernoulli or categorical
    /// family; Poisson rates.
    pub means: bool,
    /// A Gaussian's covariances (no other family has any).
    pub covariances: bool,
}

impl EmissionLearn {
    /// Every parameter.
    pub const ALL: Self = Self { means: true, covariances: true };
    /// None.
    pub const NONE: Self = Self { means: false, covariances: false };
}

impl Default for EmissionLearn {
    fn default() -> Self {
        Self::ALL
    }
}

/// Expected sufficient statistics of an [`Emission`], summed over frames.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Stats {
    /// Of a [`Bernoulli`], a [`Poisson`] or a diagonal or spherical
    /// [`Gaussian`]: per state, the occupancy and the sums of `E[x]` and
    /// `E[x^2]` per feature.
    Moments {
        /// Occupancy per state.
        occupancy: Vec<f64>,
        /// `sum_t gamma_tj E[x_tf]`, `K x F`.
        first: Mat<f64>,
        /// `sum_t gamma_tj E[x_tf^2]`, `K x F`.
        second: Mat<f64>,
    },
    /// Of a full or tied [`Gaussian`]: per state, the occupancy, the sum of
    /// `E[x]` and of `E[x x^T]`.
    Outer {
        /// Occupancy per state.
        occupancy: Vec<f64>,
        /// `sum_t gamma_tj E[x_t]`, `K x F`.
        first: Mat<f64>,
        /// `sum_t gamma_tj E[x_t x_t^T]`, one `F x F` per state.
        second: Vec<Mat<f64>>,
    },
    /// Of a [`Categorical`]: expected counts per feature, `K x symbols`.
    Counts(Vec<Mat<f64>>),
    /// Of each block of an [`Emission::Independent`].
    Blocks(Vec<Stats>),
}

impl Stats {
    /// Removes the statistics of the states `states`, so that an M-step
    /// keeps their parameters (a state without occupancy keeps its own).
    pub fn clear_states(&mut self, states: &[usize]) {
        for &j in states {
            match self {
                Stats::Moments { occupancy, first, second } => {
                    occupancy[j] = 0.0;
                    for f in 0..first.ncols() {
                        first[(j, f)] = 0.0;
                        second[(j, f)] = 0.0;
                    }
                }
                Stats::Outer { occupancy, first, second } => {
                    occupancy[j] = 0.0;
                    for f in 0..first.ncols() {
                        first[(j, f)] = 0.0;
                    }
                    second[j].fill(0.0);
                }
                Stats::Counts(counts) => {
                    for c in counts.iter_mut() {
                        for s in 0..c.ncols() {
                            c[(j, s)] = 0.0;
                        }
                    }
                }
                Stats::Blocks(parts) => parts.iter_mut().for_each(|p| p.clear_states(&[j])),
            }
        }
    }

    /// Adds `other` (statistics of the same family) to these.
    ///
    /// # Panics
    /// If `other` is of another family or shape.
    pub fn add(&mut self, other: &Stats) {
        let add_vec = |a: &mut Vec<f64>, b: &Vec<f64>| a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
        match (self, other) {
            (Stats::Moments { occupancy, first, second }, Stats::Moments { occupancy: o, first: f, second: s }) => {
                add_vec(occupancy, o);
                *first += f;
                *second += s;
            }
            (Stats::Outer { occupancy, first, second }, Stats::Outer { occupancy: o, first: f, second: s }) => {
                add_vec(occupancy, o);
                *first += f;
                for (a, b) in second.iter_mut().zip(s) {
                    *a += b;
                }
            }
            (Stats::Counts(a), Stats::Counts(b)) => {
                for (x, y) in a.iter_mut().zip(b) {
                    *x += y;
                }
            }
            (Stats::Blocks(a), Stats::Blocks(b)) => {
                for (x, y) in a.iter_mut().zip(b) {
                    x.add(y);
                }
            }
            _ => panic!("statistics of another family"),
        }
    }
}

impl Emission {
    /// Hidden states.
    #[must_use]
    pub fn n_states(&self) -> usize {
        match self {
            Self::Bernoulli(e) => e.n_states(),
            Self::Categorical(e) => e.n_states(),
            Self::Gaussian(e) => e.n_states(),
            Self::Poisson(e) => e.n_states(),
            Self::Independent(blocks) => blocks.first().map_or(0, Self::n_states),
        }
    }

    /// Features of a frame.
    #[must_use]
    pub fn n_features(&self) -> usize {
        match self {
            Self::Bernoulli(e) => e.n_features(),
            Self::Categorical(e) => e.n_features(),
            Self::Gaussian(e) => e.n_features(),
            Self::Poisson(e) => e.n_features(),
            Self::Independent(blocks) => blocks.iter().map(Self::n_features).sum(),
        }
    }

    /// Blocks of features side by side.
    ///
    /// # Errors
    /// [`HmmError::NoFeatures`] for no blocks, [`HmmError::InvalidOption`]
    /// for blocks with different numbers of states.
    pub fn independent(blocks: Vec<Emission>) -> Result<Self, HmmError> {
        let Some(k) = blocks.first().map(Self::n_states) else { return Err(HmmError::NoFeatures) };
        if let Some(b) = blocks.iter().position(|b| b.n_states() != k) {
            return Err(HmmError::InvalidOption {
                option: "blocks",
                reason: format!("block {b} has {} states, block 0 has {k}", blocks[b].n_states()),
            });
        }
        Ok(Self::Independent(blocks))
    }

    /// Checks every value of `frames` (`rows x F`) against its feature's
    /// family (NaN, missing, always passes).
    ///
    /// # Errors
    /// [`HmmError::FrameLength`] for the wrong number of features,
    /// [`HmmError::BadValue`] naming the first bad value.
    pub fn check_frames(&self, frames: MatRef<'_, f64>) -> Result<(), HmmError> {
        if frames.ncols() != self.n_features() {
            return Err(HmmError::FrameLength { expected: self.n_features(), found: frames.ncols() });
        }
        self.check_from(frames, 0)
    }

    /// [`Emission::check_frames`] of sequence `sequence`'s frames, the
    /// errors naming it ([`HmmError::FeatureMismatch`] for the wrong number
    /// of features).
    pub(crate) fn check_sequence(&self, frames: MatRef<'_, f64>, sequence: usize) -> Result<(), HmmError> {
        if frames.ncols() != self.n_features() {
            return Err(HmmError::FeatureMismatch { sequence, expected: self.n_features(), found: frames.ncols() });
        }
        self.check_from(frames, 0).map_err(|e| e.in_sequence(sequence))
    }

    fn check_from(&self, frames: MatRef<'_, f64>, offset: usize) -> Result<(), HmmError> {
        let check = |ok: &dyn Fn(usize, f64) -> bool, expected: &'static str, width: usize| {
            for t in 0..frames.nrows() {
                for f in 0..width {
                    let v = frames[(t, offset + f)];
                    if !v.is_nan() && !ok(f, v) {
                        return Err(HmmError::BadValue {
                            sequence: 0,
                            frame: t,
                            feature: offset + f,
                            value: v,
                            expected,
                        });
                    }
                }
            }
            Ok(())
        };
        match self {
            Self::Bernoulli(e) => check(&|_, v| v == 0.0 || v == 1.0, "a Bernoulli feature is 0 or 1", e.n_features()),
            Self::Categorical(e) => check(
                &|f, v| v >= 0.0 && v.fract() == 0.0 && (v as usize) < e.n_symbols()[f],
                "a categorical feature is a symbol 0, 1, ... below its number of symbols",
                e.n_features(),
            ),
            Self::Poisson(e) => check(
                &|_, v| v >= 0.0 && v.fract() == 0.0 && v.is_finite(),
                "a Poisson feature is a count",
                e.n_features(),
            ),
            Self::Gaussian(e) => check(&|_, v| v.is_finite(), "a Gaussian feature is a finite number", e.n_features()),
            Self::Independent(blocks) => {
                let mut at = offset;
                for b in blocks {
                    b.check_from(frames, at)?;
                    at += b.n_features();
                }
                Ok(())
            }
        }
    }

    /// `out[(t, j)] = ln p(frame t | state j)`, each frame's missing
    /// features marginalised (`frames`: `rows x F`, checked by
    /// [`Emission::check_frames`]; `out`: `rows x K`).
    pub fn log_probs(&self, frames: MatRef<'_, f64>, out: &mut Mat<f64>) {
        *out = Mat::zeros(frames.nrows(), self.n_states());
        self.add_log_probs(frames, 0, out);
    }

    fn add_log_probs(&self, frames: MatRef<'_, f64>, offset: usize, out: &mut Mat<f64>) {
        let block = frames.subcols(offset, self.n_features());
        match self {
            Self::Bernoulli(e) => e.add_log_probs(block, out),
            Self::Categorical(e) => e.add_log_probs(block, out),
            Self::Gaussian(e) => e.add_log_probs(block, out),
            Self::Poisson(e) => e.add_log_probs(block, out),
            Self::Independent(blocks) => {
                let mut at = offset;
                for b in blocks {
                    b.add_log_probs(frames, at, out);
                    at += b.n_features();
                }
            }
        }
    }

    /// Empty statistics for this family.
    #[must_use]
    pub fn new_stats(&self) -> Stats {
        let (k, f) = (self.n_states(), self.n_features());
        let moments = || Stats::Moments { occupancy: vec![0.0; k], first: Mat::zeros(k, f), second: Mat::zeros(k, f) };
        match self {
            Self::Bernoulli(_) | Self::Poisson(_) => moments(),
            Self::Gaussian(g) if !g.covariance().is_full() => moments(),
            Self::Gaussian(_) => Stats::Outer {
                occupancy: vec![0.0; k],
                first: Mat::zeros(k, f),
                second: (0..k).map(|_| Mat::zeros(f, f)).collect(),
            },
            Self::Categorical(c) => Stats::Counts(c.n_symbols().iter().map(|&s| Mat::zeros(k, s)).collect()),
            Self::Independent(blocks) => Stats::Blocks(blocks.iter().map(Self::new_stats).collect()),
        }
    }

    /// Adds to `stats` the expected sufficient statistics of `frames`
    /// (`rows x F`) under state weights `gamma` (`rows x K`), the missing
    /// values filled in by their conditional expectations (module docs).
    ///
    /// # Panics
    /// If `stats` is not this family's ([`Emission::new_stats`]).
    pub fn accumulate(&self, stats: &mut Stats, frames: MatRef<'_, f64>, gamma: MatRef<'_, f64>) {
        self.accumulate_from(stats, frames, 0, gamma);
    }

    fn accumulate_from(&self, stats: &mut Stats, frames: MatRef<'_, f64>, offset: usize, gamma: MatRef<'_, f64>) {
        let block = frames.subcols(offset, self.n_features());
        match (self, stats) {
            (Self::Bernoulli(e), Stats::Moments { occupancy, first, second }) => {
                // x^2 = x for 0/1 values.
                let p = e.probabilities();
                discrete::moments(block, gamma, occupancy, first, second, |j, f| p[(j, f)], |j, f| p[(j, f)]);
            }
            (Self::Poisson(e), Stats::Moments { occupancy, first, second }) => {
                // E[x^2] = lambda + lambda^2.
                let l = e.rates();
                discrete::moments(
                    block,
                    gamma,
                    occupancy,
                    first,
                    second,
                    |j, f| l[(j, f)],
                    |j, f| l[(j, f)] * (1.0 + l[(j, f)]),
                );
            }
            (Self::Gaussian(e), stats) => e.accumulate(stats, block, gamma),
            (Self::Categorical(e), Stats::Counts(counts)) => e.accumulate(counts, block, gamma),
            (Self::Independent(blocks), Stats::Blocks(parts)) => {
                let mut at = offset;
                for (b, st) in blocks.iter().zip(parts) {
                    b.accumulate_from(st, frames, at, gamma);
                    at += b.n_features();
                }
            }
            _ => panic!("statistics of another family"),
        }
    }

    /// The M-step: the parameters that maximise the expected complete-data
    /// log-likelihood (plus the log-priors) given `stats`. A state without
    /// occupancy keeps its parameters.
    ///
    /// # Errors
    /// [`HmmError::BadParameter`] if a covariance comes out not positive
    /// definite (too little data for a full covariance, with no prior).
    ///
    /// # Panics
    /// If `stats` is not this family's ([`Emission::new_stats`]).
    pub fn m_step(&self, stats: &Stats, priors: &Priors) -> Result<Self, HmmError> {
        self.m_step_with(stats, priors, EmissionLearn::ALL)
    }

    /// The M-step of the parameters `learn` names, the others kept (a
    /// Gaussian's covariances learned with its means kept are those about
    /// the kept means, as hmmlearn's `params="c"`).
    ///
    /// # Errors
    /// As [`Emission::m_step`].
    ///
    /// # Panics
    /// As [`Emission::m_step`].
    pub fn m_step_with(&self, stats: &Stats, priors: &Priors, learn: EmissionLearn) -> Result<Self, HmmError> {
        if !learn.means && !learn.covariances {
            return Ok(self.clone());
        }
        if !learn.means && !matches!(self, Self::Gaussian(_) | Self::Independent(_)) {
            return Ok(self.clone());
        }
        Ok(match (self, stats) {
            (Self::Bernoulli(e), Stats::Moments { occupancy, first, .. }) => {
                Self::Bernoulli(e.m_step(occupancy, first, priors.bernoulli_floor)?)
            }
            (Self::Poisson(e), Stats::Moments { occupancy, first, .. }) => {
                Self::Poisson(e.m_step(occupancy, first, priors.poisson)?)
            }
            (Self::Gaussian(e), stats) => Self::Gaussian(e.m_step(stats, &priors.gaussian, learn)?),
            (Self::Categorical(e), Stats::Counts(counts)) => Self::Categorical(e.m_step(counts, priors.categorical)?),
            (Self::Independent(blocks), Stats::Blocks(parts)) => Self::Independent(
                blocks.iter().zip(parts).map(|(b, st)| b.m_step_with(st, priors, learn)).collect::<Result<_, _>>()?,
            ),
            _ => panic!("statistics of another family"),
        })
    }

    /// The emissions of the states `states` (in that order, repeats
    /// allowed): state `i` of the result has the parameters of state
    /// `states[i]` of this one. A tied Gaussian stays tied.
    ///
    /// # Errors
    /// [`HmmError::InvalidOption`] (`states`) for no state or an index out
    /// of range.
    pub fn select(&self, states: &[usize]) -> Result<Self, HmmError> {
        let k = self.n_states();
        if states.is_empty() || states.iter().any(|&j| j >= k) {
            return Err(HmmError::InvalidOption {
                option: "states",
                reason: format!("{} states picked, every one must be below {k}", states.len()),
            });
        }
        Ok(self.select_unchecked(states))
    }

    fn select_unchecked(&self, states: &[usize]) -> Self {
        let rows = |m: MatRef<'_, f64>| Mat::from_fn(states.len(), m.ncols(), |i, f| m[(states[i], f)]);
        let rebuilt = "the parameters of valid states are valid";
        match self {
            Self::Bernoulli(e) => Self::Bernoulli(Bernoulli::new(rows(e.probabilities())).expect(rebuilt)),
            Self::Categorical(e) => Self::Categorical(
                Categorical::new(e.probabilities().iter().map(|m| rows(m.as_ref())).collect()).expect(rebuilt),
            ),
            Self::Gaussian(e) => Self::Gaussian(e.select(states)),
            Self::Poisson(e) => Self::Poisson(Poisson::new(rows(e.rates())).expect(rebuilt)),
            Self::Independent(blocks) => Self::Independent(blocks.iter().map(|b| b.select_unchecked(states)).collect()),
        }
    }

    /// A frame drawn from state `state`'s distribution.
    pub fn sample<R: Rng + ?Sized>(&self, state: usize, rng: &mut R) -> Vec<f64> {
        match self {
            Self::Bernoulli(e) => e.sample(state, rng),
            Self::Categorical(e) => e.sample(state, rng),
            Self::Gaussian(e) => e.sample(state, rng),
            Self::Poisson(e) => e.sample(state, rng),
            Self::Independent(blocks) => blocks.iter().flat_map(|b| b.sample(state, rng)).collect(),
        }
    }
}

#[cfg(test)]
mod tests;
