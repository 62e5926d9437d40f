//! [`Hmm`]: dense transitions and an emission of any family
//! ([`Emission`]), on recordings of real values with missing ones
//! ([`Recording`]), run by the same batched engine as [`crate::BernoulliHmm`].

use faer::{Mat, MatRef, Par};
use rand::Rng;

use crate::em::{Acceleration, StopReason, iterate, iterate_squarem};
use crate::emission::{Emission, EmissionLearn, Kind, Priors, Stats};
use crate::engine::{self, Dense, Terms};
use crate::exec::{Executor, plan_lengths};
use crate::inference::{filter_batch, posterior_batch, run_batches};
use crate::simd::vectorised;
use crate::{Filtered, HmmError, Posterior, ViterbiPath, reference};

/// A sequence of frames of `f64` values, `NaN` where a feature is missing.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    n_features: usize,
    values: Vec<f64>,
}

impl Recording {
    /// Frames of `n_features` values each, one after another.
    ///
    /// # Errors
    /// [`HmmError::NoFeatures`], [`HmmError::RaggedFrames`],
    /// [`HmmError::EmptySequence`].
    pub fn new(n_features: usize, values: Vec<f64>) -> Result<Self, HmmError> {
        if n_features == 0 {
            return Err(HmmError::NoFeatures);
        }
        if !values.len().is_multiple_of(n_features) {
            return Err(HmmError::RaggedFrames { len: values.len(), n_features });
        }
        if values.is_empty() {
            return Err(HmmError::EmptySequence { sequence: 0 });
        }
        Ok(Self { n_features, values })
    }

    /// Frames.
    #[must_use]
    pub fn len(&self) -> usize {
        self.values.len() / self.n_features
    }

    /// Never true (a recording has at least one frame).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// Features per frame.
    #[must_use]
    pub fn n_features(&self) -> usize {
        self.n_features
    }

    /// Frame `t`.
    #[must_use]
    pub fn frame(&self, t: usize) -> &[f64] {
        &self.values[t * self.n_features..(t + 1) * self.n_features]
    }

    /// All frames, `len x F`.
    #[must_use]
    pub fn frames(&self) -> MatRef<'_, f64> {
        MatRef::from_row_major_slice(&self.values, self.len(), self.n_features)
    }
}

/// A hidden Markov model with dense transitions and emissions of any
/// family.
///
/// ```
/// use hmm_core::emission::{Covariance, Emission, Gaussian, Kind};
/// use hmm_core::{Hmm, HmmFitConfig, Mat, Par, Recording};
/// use rand::SeedableRng;
///
/// // Two states, two continuous features, one of them often lost.
/// let means = Mat::from_fn(2, 2, |j, f| [[0.0, 1.0], [4.0, -2.0]][j][f]);
/// let truth = Hmm::new(
///     vec![0.5, 0.5],
///     Mat::from_fn(2, 2, |i, j| if i == j { 0.9 } else { 0.1 }),
///     Emission::Gaussian(Gaussian::diag(means, &Mat::from_fn(2, 2, |_, _| 1.0))?),
/// )?;
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
/// let recs: Vec<Recording> = (0..100)
///     .map(|_| {
///         let r = truth.sample(20, &mut rng).1;
///         let v = (0..40).map(|x| if x % 6 == 1 { f64::NAN } else { r.frame(x / 2)[x % 2] }).collect();
///         Recording::new(2, v)
///     })
///     .collect::<Result<_, _>>()?;
/// let kind = Kind::Gaussian { covariance: Covariance::Diag, features: 2, min_covar: 1e-3 };
/// let fit = Hmm::initial(&kind, 2, &recs, 7)?.fit(&recs, &HmmFitConfig::new())?;
/// // EM never lowers the observed-data likelihood.
/// assert!(fit.trace.windows(2).all(|w| w[1] >= w[0] - 1e-9 * w[0].abs()));
/// let paths = fit.model.viterbi_paths(&recs[..1], Par::Seq)?;
/// assert_eq!(paths[0].states.len(), 20);
/// # Ok::<(), hmm_core::HmmError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Hmm {
    start: Vec<f64>,
    transitions: Mat<f64>,
    emission: Emission,
}

/// How [`Hmm::fit`] runs: Baum-Welch from the given model.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct HmmFitConfig {
    /// Most EM iterations (100).
    pub max_iterations: usize,
    /// Stop when the log-likelihood's relative gain is below this (1e-6).
    pub tolerance: f64,
    /// The emission M-step's priors (hmmlearn's defaults).
    pub priors: Priors,
    /// Dirichlet parameters of the start distribution (hmmlearn's
    /// `startprob_prior`, 1: none): `max(prior_j - 1 + expected count_j,
    /// 0)`, normalised; a probability that is 0 stays 0. One for every
    /// state, or one per state (a `1 x K` matrix).
    pub start_prior: Dirichlet,
    /// Dirichlet parameters of the transition rows (`transmat_prior`, 1),
    /// as `start_prior`: one for every entry, or one per entry (`K x K`,
    /// for example a heavier diagonal for states that stay).
    pub transition_prior: Dirichlet,
    /// Which parameters EM updates (all).
    pub learn: HmmLearn,
    /// Parallelism over batches (`Par::Seq`).
    pub parallelism: Par,
    /// How EM moves between iterations (default plain EM, as hmmlearn's).
    /// [`Acceleration::Squarem`] extrapolates start, transitions and the
    /// emissions of every family but full, spherical and tied Gaussians
    /// (those run plain EM whatever this says): the same fit in fewer
    /// E-steps where EM converges slowly.
    pub acceleration: Acceleration,
}

/// Dirichlet parameters of a distribution or of the rows of a matrix of
/// them ([`HmmFitConfig::start_prior`], [`HmmFitConfig::transition_prior`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Dirichlet {
    /// The same parameter for every entry (1: no prior).
    All(f64),
    /// One parameter per entry, in the shape of what it is the prior of
    /// (`1 x K` for the start, `K x K` for the transitions).
    Entries(Mat<f64>),
}

impl Dirichlet {
    /// Entry `(i, j)`.
    fn at(&self, i: usize, j: usize) -> f64 {
        match self {
            Dirichlet::All(v) => *v,
            Dirichlet::Entries(m) => m[(i, j)],
        }
    }

    /// Checks the shape (`rows x cols` where per entry) and that every
    /// parameter is finite.
    fn check(&self, what: &'static str, rows: usize, cols: usize) -> Result<(), HmmError> {
        let bad = |value: f64, state: usize| HmmError::BadParameter {
            what,
            state,
            reason: format!("Dirichlet parameter {value} is not finite"),
        };
        match self {
            Dirichlet::All(v) if !v.is_finite() => Err(bad(*v, 0)),
            Dirichlet::All(_) => Ok(()),
            Dirichlet::Entries(m) if (m.nrows(), m.ncols()) != (rows, cols) => Err(HmmError::Shape {
                what,
                expected_rows: rows,
                expected_cols: cols,
                found_rows: m.nrows(),
                found_cols: m.ncols(),
            }),
            Dirichlet::Entries(m) => {
                for i in 0..rows {
                    for j in 0..cols {
                        if !m[(i, j)].is_finite() {
                            return Err(bad(m[(i, j)], i));
                        }
                    }
                }
                Ok(())
            }
        }
    }
}

/// Which parameters of an [`Hmm`] EM updates; the others keep their
/// values (hmmlearn's `params` letters `s`, `t`, and the emission's).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HmmLearn {
    /// Start probabilities (`s`).
    pub start: bool,
    /// Transition probabilities (`t`).
    pub transitions: bool,
    /// Emission parameters (`m` and `c` of a Gaussian, `e`, `l`).
    pub emission: EmissionLearn,
}

impl Default for HmmLearn {
    fn default() -> Self {
        Self { start: true, transitions: true, emission: EmissionLearn::ALL }
    }
}

/// One iteration of Baum-Welch ([`Hmm::em_step`]).
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct HmmStep {
    /// The model after the M-step.
    pub model: Hmm,
    /// The observed-data log-likelihood of the model before it.
    pub log_likelihood: f64,
}

impl Default for HmmFitConfig {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            tolerance: 1e-6,
            priors: Priors::default(),
            start_prior: Dirichlet::All(1.0),
            transition_prior: Dirichlet::All(1.0),
            learn: HmmLearn::default(),
            parallelism: Par::Seq,
            acceleration: Acceleration::None,
        }
    }
}

impl HmmFitConfig {
    /// The defaults.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Sets [`HmmFitConfig::max_iterations`].
    #[must_use]
    pub fn with_max_iterations(mut self, v: usize) -> Self {
        self.max_iterations = v;
        self
    }

    /// Sets [`HmmFitConfig::acceleration`].
    #[must_use]
    pub fn with_acceleration(mut self, v: Acceleration) -> Self {
        self.acceleration = v;
        self
    }

    /// Sets [`HmmFitConfig::tolerance`].
    #[must_use]
    pub fn with_tolerance(mut self, v: f64) -> Self {
        self.tolerance = v;
        self
    }

    /// Sets [`HmmFitConfig::priors`].
    #[must_use]
    pub fn with_priors(mut self, v: Priors) -> Self {
        self.priors = v;
        self
    }

    /// Sets [`HmmFitConfig::learn`].
    #[must_use]
    pub fn with_learn(mut self, v: HmmLearn) -> Self {
        self.learn = v;
        self
    }

    /// Sets [`HmmFitConfig::start_prior`] and
    /// [`HmmFitConfig::transition_prior`].
    #[must_use]
    pub fn with_dirichlet_priors(mut self, start: f64, transitions: f64) -> Self {
        self.start_prior = Dirichlet::All(start);
        self.transition_prior = Dirichlet::All(transitions);
        self
    }

    /// Sets [`HmmFitConfig::start_prior`] and
    /// [`HmmFitConfig::transition_prior`] entry by entry (either may be
    /// [`Dirichlet::All`]).
    #[must_use]
    pub fn with_dirichlet_entries(mut self, start: Dirichlet, transitions: Dirichlet) -> Self {
        self.start_prior = start;
        self.transition_prior = transitions;
        self
    }

    /// Sets [`HmmFitConfig::parallelism`].
    #[must_use]
    pub fn with_parallelism(mut self, v: Par) -> Self {
        self.parallelism = v;
        self
    }
}

/// What [`Hmm::fit`] returns.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct HmmFit {
    /// The fitted model.
    pub model: Hmm,
    /// The observed-data log-likelihood before each M-step, and of the
    /// final model last.
    pub trace: Vec<f64>,
    /// Why EM stopped.
    pub stop: StopReason,
    /// E-steps run (the iterations, plus the extrapolations SQUAREM
    /// rejected).
    pub e_steps: usize,
}

/// EM's statistics over many recordings.
struct Totals {
    loglik: f64,
    start: Vec<f64>,
    trans: Mat<f64>,
    emission: Stats,
}

impl Hmm {
    /// # Errors
    /// [`HmmError::NoStates`], [`HmmError::Shape`],
    /// [`HmmError::NotAProbability`], [`HmmError::NotStochastic`] for the
    /// start and transitions; [`HmmError::InvalidOption`] if the emission
    /// has another number of states.
    pub fn new(start: Vec<f64>, transitions: Mat<f64>, emission: Emission) -> Result<Self, HmmError> {
        let (start, transitions) = crate::model::chain(start, transitions)?;
        if emission.n_states() != start.len() {
            return Err(HmmError::InvalidOption {
                option: "emission",
                reason: format!("has {} states, the transitions {}", emission.n_states(), start.len()),
            });
        }
        Ok(Self { start, transitions, emission })
    }

    /// A starting model for [`Hmm::fit`] with `k` states: start and
    /// transition probabilities uniform (as hmmlearn's), emissions drawn
    /// from every frame of `recs` by [`Kind::initial`], seeded by `seed`.
    ///
    /// # Errors
    /// [`HmmError::NoSequences`], [`HmmError::NoStates`], a recording's
    /// [`HmmError::FeatureMismatch`], or [`Kind::initial`]'s.
    pub fn initial(kind: &Kind, k: usize, recs: &[Recording], seed: u64) -> Result<Self, HmmError> {
        if recs.is_empty() {
            return Err(HmmError::NoSequences);
        }
        let f = kind.n_features();
        if let Some(i) = recs.iter().position(|r| r.n_features() != f) {
            return Err(HmmError::FeatureMismatch { sequence: i, expected: f, found: recs[i].n_features() });
        }
        let all: Vec<f64> = recs.iter().flat_map(|r| r.values.iter().copied()).collect();
        let frames = MatRef::from_row_major_slice(&all, all.len() / f, f);
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::from_seed(crate::em::chacha_key(seed));
        let emission = kind.initial(k, frames, &mut rng)?;
        let u = 1.0 / k as f64;
        Hmm::new(vec![u; k], Mat::from_fn(k, k, |_, _| u), emission)
    }

    /// The flat start ([`crate::Init::Segmental`], for sequences aligned
    /// in time) of `k` states for a family: the same segments, owners and
    /// left-to-right chain as [`crate::segmental_model`] (seeded by `seed`
    /// and `restart`), the emissions the M-step of `priors` from those hard
    /// assignments (a state no frame went to keeps [`Kind::initial`]'s
    /// parameters, drawn from stream `restart` of `seed`).
    ///
    /// # Errors
    /// As [`Hmm::initial`]; an M-step's [`HmmError::BadParameter`].
    pub fn segmental(
        kind: &Kind,
        k: usize,
        recs: &[Recording],
        seed: u64,
        restart: u64,
        priors: &Priors,
    ) -> Result<Self, HmmError> {
        let base = Self::initial(kind, k, recs, seed ^ restart.wrapping_mul(0x9e37_79b9_7f4a_7c15))?;
        let lens: Vec<usize> = recs.iter().map(Recording::len).collect();
        let mut layout = crate::em::Segments::new(k, &lens, seed, restart);
        let mut stats = base.emission.new_stats();
        for r in recs {
            let owners = layout.owners(r.len());
            let gamma = Mat::from_fn(r.len(), k, |t, j| if owners[t] == j { 1.0 } else { 0.0 });
            base.emission.accumulate(&mut stats, r.frames(), gamma.as_ref());
        }
        let emission = base.emission.m_step(&stats, priors)?;
        let (start, transitions) = layout.chain();
        Hmm::new(start, transitions, emission)
    }

    /// Start probabilities.
    #[must_use]
    pub fn start(&self) -> &[f64] {
        &self.start
    }

    /// Transition matrix, `K x K`.
    #[must_use]
    pub fn transitions(&self) -> MatRef<'_, f64> {
        self.transitions.as_ref()
    }

    /// The emission family and its parameters.
    #[must_use]
    pub fn emission(&self) -> &Emission {
        &self.emission
    }

    /// Hidden states.
    #[must_use]
    pub fn n_states(&self) -> usize {
        self.start.len()
    }

    /// Features per frame.
    #[must_use]
    pub fn n_features(&self) -> usize {
        self.emission.n_features()
    }

    fn check_all(&self, recs: &[Recording]) -> Result<(), HmmError> {
        recs.iter().enumerate().try_for_each(|(i, r)| self.emission.check_sequence(r.frames(), i))
    }

    fn plan(&self, recs: &[Recording]) -> Vec<Vec<usize>> {
        let lens: Vec<usize> = recs.iter().map(Recording::len).collect();
        plan_lengths(&lens, |len| engine::batch_size(self.n_states(), len))
    }

    /// Batches of EM's E-step, which keeps no long batch's forward
    /// variables whole and so takes more lanes than [`Hmm::plan`].
    fn plan_em(&self, recs: &[Recording]) -> Vec<Vec<usize>> {
        let lens: Vec<usize> = recs.iter().map(Recording::len).collect();
        plan_lengths(&lens, |len| engine::em_batch_size(self.n_states(), self.n_features(), len))
    }

    /// The exact log-space recursions on one recording: smoothed
    /// marginals, expected transitions and the log-likelihood (`-inf`, and
    /// empty marginals, if it is impossible).
    #[must_use]
    pub fn log_space_posterior(&self, rec: &Recording) -> (Mat<f64>, Mat<f64>, f64) {
        reference::posterior_from_log_emissions(
            &self.start,
            self.transitions.as_ref(),
            self.log_emissions(rec).as_ref(),
        )
    }

    /// `ln p(frame t | state j)`, `T x K`.
    fn log_emissions(&self, rec: &Recording) -> Mat<f64> {
        let mut lb = Mat::zeros(0, 0);
        self.emission.log_probs(rec.frames(), &mut lb);
        lb
    }

    /// Log-likelihood of every recording, batched and run with parallelism
    /// `par`.
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`], [`HmmError::BadValue`] naming the
    /// first bad recording.
    pub fn log_likelihoods(&self, recs: &[Recording], par: Par) -> Result<Vec<f64>, HmmError> {
        self.check_all(recs)?;
        Ok(run_batches(recs, &self.plan(recs), par, |b| {
            let fw = vectorised(
                #[inline(always)]
                || engine::forward(self, &engine::emissions(self, b), false),
            );
            b.iter()
                .enumerate()
                .map(|(i, r)| if fw.bad[i] { self.log_space_posterior(r).2 } else { fw.loglik[i] })
                .collect()
        }))
    }

    /// Filtered marginals `P(H_t | frames 0..=t)` and the log-likelihood of
    /// every recording.
    ///
    /// # Errors
    /// As [`Hmm::posteriors`].
    pub fn filters(&self, recs: &[Recording], par: Par) -> Result<Vec<Filtered>, HmmError> {
        self.check_all(recs)?;
        let out = run_batches(recs, &self.plan(recs), par, |b| {
            filter_batch(self, b, |r| {
                reference::filtered_from_log_emissions(
                    &self.start,
                    self.transitions.as_ref(),
                    self.log_emissions(r).as_ref(),
                )
            })
        });
        out.into_iter().enumerate().map(|(i, p)| p.ok_or(HmmError::ImpossibleSequence { sequence: i })).collect()
    }

    /// Smoothed marginals, expected transitions and log-likelihood of every
    /// recording.
    ///
    /// # Errors
    /// As [`Hmm::log_likelihoods`]; [`HmmError::ImpossibleSequence`].
    pub fn posteriors(&self, recs: &[Recording], par: Par) -> Result<Vec<Posterior>, HmmError> {
        self.check_all(recs)?;
        let out = run_batches(recs, &self.plan(recs), par, |b| {
            vectorised(
                #[inline(always)]
                || posterior_batch(self, b, true, |r| self.log_space_posterior(r)),
            )
        });
        out.into_iter().enumerate().map(|(i, p)| p.ok_or(HmmError::ImpossibleSequence { sequence: i })).collect()
    }

    /// The most probable state path of every recording (ties to the
    /// lowest state index) and its joint log-probability, in log space.
    ///
    /// # Errors
    /// As [`Hmm::posteriors`].
    pub fn viterbi_paths(&self, recs: &[Recording], par: Par) -> Result<Vec<ViterbiPath>, HmmError> {
        self.check_all(recs)?;
        let k = self.n_states();
        let log_start: Vec<f64> = self.start.iter().map(|p| p.ln()).collect();
        let rows: Vec<f64> = (0..k * k).map(|r| self.transitions[(r / k, r % k)].ln()).collect();
        let paths = Executor::new(par).map(recs, |r| {
            let lb = self.log_emissions(r);
            let (states, log_probability) = crate::viterbi::viterbi_from(&log_start, &rows, r.len(), |t, out| {
                for (j, o) in out.iter_mut().enumerate() {
                    *o = lb[(t, j)];
                }
            });
            ViterbiPath { states, log_probability }
        });
        paths
            .into_iter()
            .enumerate()
            .map(|(i, p)| {
                if p.log_probability > f64::NEG_INFINITY {
                    Ok(p)
                } else {
                    Err(HmmError::ImpossibleSequence { sequence: i })
                }
            })
            .collect()
    }

    /// A state path of `len` frames (at least one) and its frames.
    pub fn sample<R: Rng + ?Sized>(&self, len: usize, rng: &mut R) -> (Vec<usize>, Recording) {
        let len = len.max(1);
        let k = self.n_states();
        let mut states = Vec::with_capacity(len);
        let mut values = Vec::with_capacity(len * self.n_features());
        let mut s = crate::sample::categorical(rng, self.start.iter().copied());
        for t in 0..len {
            if t > 0 {
                s = crate::sample::categorical(rng, (0..k).map(|j| self.transitions[(s, j)]));
            }
            states.push(s);
            values.extend(self.emission.sample(s, rng));
        }
        (states, Recording::new(self.n_features(), values).expect("whole frames"))
    }

    /// Baum-Welch from this model: the E-step by the batched engine, the
    /// emission M-step of its family (missing values filled in by their
    /// conditional expectations), start and transitions re-estimated.
    ///
    /// # Errors
    /// As [`Hmm::posteriors`]; [`HmmError::NoSequences`];
    /// [`HmmError::BadParameter`] from an M-step.
    pub fn fit(&self, recs: &[Recording], cfg: &HmmFitConfig) -> Result<HmmFit, HmmError> {
        if recs.is_empty() {
            return Err(HmmError::NoSequences);
        }
        self.check_all(recs)?;
        self.check_priors(cfg)?;
        let batches = self.plan_em(recs);
        let exec = Executor::new(cfg.parallelism);
        let e_step = |m: &Hmm| {
            let t = m.totals(recs, &batches, &exec)?;
            let ll = t.loglik;
            Ok((t, ll))
        };
        let m_step = |m: &Hmm, st: &Totals| m.m_step(st, cfg);
        let (max, tol) = (cfg.max_iterations, cfg.tolerance);
        if cfg.acceleration == Acceleration::Squarem && crate::emission::flat::extrapolates(&self.emission) {
            let (model, _, trace, stop, e_steps) = iterate_squarem(
                self.clone(),
                max,
                tol,
                e_step,
                m_step,
                Hmm::flat,
                |m0, x, ps| m0.unflat(x, ps, cfg.priors.bernoulli_floor),
                |e| matches!(e, HmmError::ImpossibleSequence { .. }),
            )?;
            return Ok(HmmFit { model, trace, stop, e_steps });
        }
        let (model, _, trace, stop) = iterate(self.clone(), max, tol, e_step, m_step)?;
        let e_steps = trace.len() - 1;
        Ok(HmmFit { model, trace, stop, e_steps })
    }

    /// The parameters as one vector, for SQUAREM: start, transitions row
    /// by row, the emission's (`emission::flat::push`).
    fn flat(&self) -> Vec<f64> {
        let k = self.n_states();
        let mut out = self.start.clone();
        for i in 0..k {
            out.extend((0..k).map(|j| self.transitions[(i, j)]));
        }
        crate::emission::flat::push(&self.emission, &mut out, &mut Vec::new());
        out
    }

    /// The model of [`Hmm::flat`] parameters `x` (an extrapolation of the
    /// vectors `ps`), or `None` when it leaves a bound: a probability
    /// outside `[0, 1]` (a Bernoulli one outside `[floor, 1 - floor]`), a
    /// mean or logarithm that is not finite, rows that are not
    /// distributions.
    fn unflat(&self, x: &[f64], ps: [&[f64]; 3], floor: f64) -> Option<Hmm> {
        let k = self.n_states();
        let at = k + k * k;
        let mut bounds = Vec::new();
        crate::emission::flat::push(&self.emission, &mut Vec::new(), &mut bounds);
        let x = crate::em::snap_within(x, ps, |i| if i < at { (0.0, 1.0) } else { bounds[i - at].range(floor) })?;
        let same = |i: usize| ps[0][at + i] == ps[1][at + i] && ps[1][at + i] == ps[2][at + i];
        let emission = crate::emission::flat::rebuild(&self.emission, &x[at..], &mut 0, &same)?;
        let transitions = Mat::from_fn(k, k, |i, j| x[k + i * k + j]);
        Hmm::new(x[..k].to_vec(), transitions, emission).ok()
    }

    /// One iteration of Baum-Welch: the E-step on `recs`, then the M-step
    /// of `cfg` (its iteration limit and tolerance play no part). A loop of
    /// these with its own stopping rule is hmmlearn's `fit`.
    ///
    /// # Errors
    /// As [`Hmm::fit`].
    pub fn em_step(&self, recs: &[Recording], cfg: &HmmFitConfig) -> Result<HmmStep, HmmError> {
        if recs.is_empty() {
            return Err(HmmError::NoSequences);
        }
        self.check_all(recs)?;
        self.check_priors(cfg)?;
        let st = self.totals(recs, &self.plan_em(recs), &Executor::new(cfg.parallelism))?;
        Ok(HmmStep { model: self.m_step(&st, cfg)?, log_likelihood: st.loglik })
    }

    /// The Dirichlet priors' shapes and values, before any E-step.
    fn check_priors(&self, cfg: &HmmFitConfig) -> Result<(), HmmError> {
        let k = self.n_states();
        cfg.start_prior.check("start prior", 1, k)?;
        cfg.transition_prior.check("transition prior", k, k)
    }

    /// EM's statistics summed over every batch.
    fn totals(&self, recs: &[Recording], batches: &[Vec<usize>], exec: &Executor) -> Result<Totals, HmmError> {
        let mut parts = exec.map(batches, |idx| self.batch_totals(recs, idx)).into_iter();
        let mut total = parts.next().expect("at least one batch")?;
        for p in parts {
            total.add(&p?);
        }
        Ok(total)
    }

    /// The M-step: the emission's, and the start and transitions' with
    /// their Dirichlet priors (hmmlearn's rule: a row whose counts are all
    /// 0 keeps its values).
    fn m_step(&self, st: &Totals, cfg: &HmmFitConfig) -> Result<Hmm, HmmError> {
        let emission = self.emission.m_step_with(&st.emission, &cfg.priors, cfg.learn.emission)?;
        let k = self.n_states();
        let row = |old: &[f64], counts: &[f64], prior: &dyn Fn(usize) -> f64| -> Vec<f64> {
            let v: Vec<f64> = old
                .iter()
                .zip(counts)
                .enumerate()
                .map(|(j, (&o, &c))| if o == 0.0 { 0.0 } else { (prior(j) - 1.0 + c).max(0.0) })
                .collect();
            let total: f64 = v.iter().sum();
            if total > 0.0 { v.iter().map(|x| x / total).collect() } else { old.to_vec() }
        };
        let start = if cfg.learn.start {
            row(&self.start, &st.start, &|j| cfg.start_prior.at(0, j))
        } else {
            self.start.clone()
        };
        let transitions = if cfg.learn.transitions {
            let rows: Vec<Vec<f64>> = (0..k)
                .map(|i| {
                    let old: Vec<f64> = (0..k).map(|j| self.transitions[(i, j)]).collect();
                    let counts: Vec<f64> = (0..k).map(|j| st.trans[(i, j)]).collect();
                    row(&old, &counts, &|j| cfg.transition_prior.at(i, j))
                })
                .collect();
            Mat::from_fn(k, k, |i, j| rows[i][j])
        } else {
            self.transitions.clone()
        };
        Hmm::new(start, transitions, emission)
    }

    /// EM's statistics of one batch: by the engine, tile by tile; a
    /// recording it flags, in log space.
    fn batch_totals(&self, recs: &[Recording], idx: &[usize]) -> Result<Totals, HmmError> {
        let (k, f) = (self.n_states(), self.n_features());
        let mut tot = Totals::zeros(self);
        let refs: Vec<&Recording> = idx.iter().map(|&i| &recs[i]).collect();
        let slow: Vec<usize> = vectorised(
            #[inline(always)]
            || {
                let em = engine::emissions(self, &refs);
                let fw = engine::forward(self, &em, false);
                if fw.bad.iter().all(|&b| !b) {
                    let mut part = Totals::zeros(self);
                    let bw = engine::backward(self, &em, &fw, |tm| {
                        let (y0, _) = em.stack.tile(tm.tile, f);
                        let y = MatRef::from_column_major_slice(&em.y[y0..y0 + tm.rows * f], tm.rows, f);
                        let gamma = MatRef::from_column_major_slice(tm.gamma, tm.rows, k);
                        self.emission.accumulate(&mut part.emission, y, gamma);
                        if tm.tile == 0 {
                            for j in 0..k {
                                part.start[j] += engine::sum(&tm.gamma[j * tm.rows..j * tm.rows + em.n]);
                            }
                        }
                    });
                    if bw.bad.iter().all(|&b| !b) {
                        part.loglik = fw.loglik.iter().sum();
                        part.trans = bw.xi;
                        tot.add(&part);
                        return Vec::new();
                    }
                    return (0..refs.len()).collect();
                }
                (0..refs.len()).collect()
            },
        );
        // A flagged batch is done in log space, recording by recording.
        for &i in &slow {
            let r = refs[i];
            let (gamma, xi, ll) = self.log_space_posterior(r);
            if ll == f64::NEG_INFINITY {
                return Err(HmmError::ImpossibleSequence { sequence: idx[i] });
            }
            tot.loglik += ll;
            tot.trans += &xi;
            for j in 0..k {
                tot.start[j] += gamma[(0, j)];
            }
            self.emission.accumulate(&mut tot.emission, r.frames(), gamma.as_ref());
        }
        Ok(tot)
    }
}

impl Totals {
    fn zeros(m: &Hmm) -> Self {
        let k = m.n_states();
        Self { loglik: 0.0, start: vec![0.0; k], trans: Mat::zeros(k, k), emission: m.emission.new_stats() }
    }

    fn add(&mut self, o: &Totals) {
        self.loglik += o.loglik;
        for (a, b) in self.start.iter_mut().zip(&o.start) {
            *a += b;
        }
        self.trans += &o.trans;
        self.emission.add(&o.emission);
    }
}

impl Dense for Hmm {
    fn log_emission_row(&self, frame: &[f64], out: &mut [f64]) {
        let mut lb = Mat::zeros(0, 0);
        self.emission.log_probs(MatRef::from_row_major_slice(frame, 1, frame.len()), &mut lb);
        for (j, o) in out.iter_mut().enumerate() {
            *o = lb[(0, j)];
        }
    }
    fn n_states(&self) -> usize {
        self.start.len()
    }
    fn n_features(&self) -> usize {
        self.emission.n_features()
    }
    fn start(&self) -> &[f64] {
        &self.start
    }
    fn transitions(&self) -> MatRef<'_, f64> {
        self.transitions.as_ref()
    }
    fn transition_col(&self, j: usize) -> &[f64] {
        self.transitions.col_as_slice(j)
    }
    fn emission_block(&self, y: &[f64], rows: usize, out: Terms<'_>) {
        let k = self.start.len();
        let mut lb = Mat::zeros(0, 0);
        self.emission.log_probs(MatRef::from_column_major_slice(y, rows, self.emission.n_features()), &mut lb);
        for (j, col) in out.b.chunks_exact_mut(rows).enumerate().take(k) {
            col.copy_from_slice(lb.col_as_slice(j));
        }
        engine::shift_and_exp(out, rows);
    }
}
