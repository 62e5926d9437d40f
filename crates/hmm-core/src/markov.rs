//! [`HiddenMarkov`]: the one inference API of every model type.
//!
//! A model is two independent choices: its transition structure (dense,
//! [`Hmm`]; sparse edges with tied emission groups and silent states,
//! [`SparseHmm`]) and its emission family ([`crate::emission::Emission`]:
//! Bernoulli, categorical, Gaussian, Poisson, independent blocks).
//! [`BernoulliHmm`] is the dense structure with the Bernoulli family, kept
//! as a type of its own for its binary fast paths (its results equal those
//! of an [`Hmm`] with `Emission::Bernoulli`, tested). Each type implements
//! `HiddenMarkov`, so code written against the trait runs on any of them,
//! on either kind of [`Frames`].

use std::borrow::Cow;

use faer::{MatRef, Par};

use crate::inference::decode;
use crate::sparse::{SparseFitConfig, SparseFitResult, SparseOnlineFilter, SparsePosterior};
use crate::{
    BernoulliHmm, Filtered, FitConfig, FitResult, Frames, Hmm, HmmError, HmmFit, HmmFitConfig, HmmOnlineFilter,
    OnlineFilter, Posterior, Recording, Sequence, SparseHmm, StopReason, ViterbiPath,
};

/// Inference on a hidden Markov model of any transition structure and
/// emission family, on sequences of either kind of [`Frames`] (a
/// [`Sequence`] of 0/1 features is read as the values 0 and 1; a
/// [`Recording`] as it is, `NaN` missing).
///
/// Batched methods take many sequences of any lengths and run with
/// parallelism `par`; their results are bit-identical for any thread count.
/// The single-sequence methods are the batched ones on one sequence.
///
/// ```
/// use hmm_core::emission::{Bernoulli, Emission};
/// use hmm_core::{BernoulliHmm, HiddenMarkov, Hmm, Mat, Par, Sequence, SparseHmm};
///
/// // The most probable state of the last frame, for any model type.
/// fn last_state<M: HiddenMarkov>(model: &M, seq: &Sequence) -> Result<usize, hmm_core::HmmError> {
///     Ok(*model.posterior_decode(seq)?.last().expect("a frame"))
/// }
///
/// let (start, a) = (vec![0.5, 0.5], Mat::from_fn(2, 2, |i, j| if i == j { 0.9 } else { 0.1 }));
/// let b = Mat::from_fn(2, 2, |i, j| if i == j { 0.8 } else { 0.3 });
/// let bernoulli = BernoulliHmm::new(start.clone(), a.clone(), b.clone())?;
/// let dense = Hmm::new(start, a, Emission::Bernoulli(Bernoulli::new(b)?))?;
/// let sparse = SparseHmm::from_dense(&bernoulli);
/// let seq = Sequence::from_rows(&[[1, 0], [1, 0], [0, 1]])?;
/// assert_eq!(last_state(&bernoulli, &seq)?, 1);
/// assert_eq!(last_state(&dense, &seq)?, 1);
/// assert_eq!(last_state(&sparse, &seq)?, 1);
/// # Ok::<(), hmm_core::HmmError>(())
/// ```
pub trait HiddenMarkov: Sync {
    /// The smoothed marginals of one sequence with the expected
    /// transitions in the structure's own layout ([`Posterior`]: a `K x K`
    /// matrix; [`SparsePosterior`]: one count per edge).
    type Posterior: Marginals;
    /// The model's online filter.
    type Online<'m>: Online
    where
        Self: 'm;

    /// Hidden states `K` (a sparse model's silent states included).
    fn n_states(&self) -> usize;
    /// Values per frame `F`.
    fn n_features(&self) -> usize;
    /// `P(H_0 = k)`.
    fn start(&self) -> &[f64];

    /// `ln P(y)` of every sequence.
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`], [`HmmError::BadValue`] (a value the
    /// family cannot emit; a [`BernoulliHmm`] takes 0 and 1 only, no missing
    /// values) naming the first bad sequence.
    fn log_likelihoods<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<f64>, HmmError>;
    /// Filtered marginals `P(H_t | y_0..=t)` and the log-likelihood of every
    /// sequence.
    ///
    /// # Errors
    /// As [`HiddenMarkov::log_likelihoods`]; [`HmmError::ImpossibleSequence`].
    fn filters<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<Filtered>, HmmError>;
    /// Smoothed marginals, expected transitions and log-likelihood of every
    /// sequence.
    ///
    /// # Errors
    /// As [`HiddenMarkov::filters`].
    fn posteriors<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<Self::Posterior>, HmmError>;
    /// The most probable state path of every sequence (ties to the lowest
    /// state index) and its joint log-probability.
    ///
    /// # Errors
    /// As [`HiddenMarkov::filters`].
    fn viterbi_paths<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<ViterbiPath>, HmmError>;
    /// `p A^d`: a state distribution pushed `d` frames ahead.
    fn propagate(&self, p: &[f64], d: usize) -> Vec<f64>;
    /// `A v`: the expectation one frame ahead of a value on the states, the
    /// adjoint of [`HiddenMarkov::propagate`].
    ///
    /// # Panics
    /// If `v` has not one entry per state.
    fn expect_next(&self, v: &[f64]) -> Vec<f64>;
    /// A filter that has seen nothing yet.
    fn online(&self) -> Self::Online<'_>;

    /// `ln P(y)` of one sequence.
    ///
    /// # Errors
    /// As [`HiddenMarkov::log_likelihoods`].
    fn log_likelihood<S: Frames>(&self, seq: &S) -> Result<f64, HmmError> {
        one(self.log_likelihoods(std::slice::from_ref(seq), Par::Seq)?)
    }
    /// [`HiddenMarkov::filters`] of one sequence.
    ///
    /// # Errors
    /// As [`HiddenMarkov::filters`].
    fn filter<S: Frames>(&self, seq: &S) -> Result<Filtered, HmmError> {
        one(self.filters(std::slice::from_ref(seq), Par::Seq)?)
    }
    /// [`HiddenMarkov::posteriors`] of one sequence.
    ///
    /// # Errors
    /// As [`HiddenMarkov::filters`].
    fn posterior<S: Frames>(&self, seq: &S) -> Result<Self::Posterior, HmmError> {
        one(self.posteriors(std::slice::from_ref(seq), Par::Seq)?)
    }
    /// [`HiddenMarkov::viterbi_paths`] of one sequence.
    ///
    /// # Errors
    /// As [`HiddenMarkov::filters`].
    fn viterbi<S: Frames>(&self, seq: &S) -> Result<ViterbiPath, HmmError> {
        one(self.viterbi_paths(std::slice::from_ref(seq), Par::Seq)?)
    }
    /// At each frame of every sequence the state of largest smoothed
    /// probability (ties to the lowest index).
    ///
    /// # Errors
    /// As [`HiddenMarkov::filters`].
    fn posterior_decodes<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<Vec<usize>>, HmmError> {
        Ok(self.posteriors(seqs, par)?.iter().map(|p| decode(p.smoothed())).collect())
    }
    /// [`HiddenMarkov::posterior_decodes`] of one sequence.
    ///
    /// # Errors
    /// As [`HiddenMarkov::filters`].
    fn posterior_decode<S: Frames>(&self, seq: &S) -> Result<Vec<usize>, HmmError> {
        one(self.posterior_decodes(std::slice::from_ref(seq), Par::Seq)?)
    }
}

/// What every posterior type has: the smoothed marginals and the
/// log-likelihood.
pub trait Marginals {
    /// `P(H_t = k | y)`, `T x K`; each row sums to 1.
    fn smoothed(&self) -> MatRef<'_, f64>;
    /// `ln P(y)`.
    fn log_likelihood(&self) -> f64;
}

/// An online filter of any model type, fed one frame at a time.
pub trait Online {
    /// Consumes one frame of values (`NaN` where a value is missing, for
    /// the families that take missing values) and returns the new belief.
    ///
    /// # Errors
    /// [`HmmError::FrameLength`], [`HmmError::BadValue`] for a bad frame;
    /// [`HmmError::ImpossibleSequence`] when the frames seen so far have
    /// probability zero (the filter is then left as it was).
    fn update_values(&mut self, frame: &[f64]) -> Result<&[f64], HmmError>;
    /// `P(H_t | y_0..t)`; before any frame, the start distribution.
    fn belief(&self) -> &[f64];
    /// The state distribution `d` frames ahead (`d = 0`: the belief).
    fn predict(&self, d: usize) -> Vec<f64>;
    /// `ln P(y_0..t)` of the frames seen so far.
    fn log_likelihood(&self) -> f64;
    /// Frames seen since the last reset.
    fn steps(&self) -> usize;
    /// Forgets everything: the next frame is frame 0 of a new sequence.
    fn reset(&mut self);
}

/// Baum-Welch from a model of any type: EM that starts from this model's
/// parameters and keeps its structure (a sparse model's edges and tied
/// groups; the family of its emission), with the settings of its type.
///
/// ```
/// use hmm_core::{BaumWelch, BernoulliHmm, FitConfig, Fitted, HiddenMarkov, Par, SparseHmm};
/// use hmm_core::sparse::SparseFitConfig;
/// use rand::SeedableRng;
///
/// // The same EM, through the trait, on a dense and on a sparse model.
/// fn improves<M: BaumWelch>(m: &M, data: &[hmm_core::Sequence], cfg: &M::Config) -> bool {
///     let fit = m.baum_welch(data, cfg).expect("fits");
///     fit.trace().windows(2).all(|w| w[1] >= w[0] - 1e-9 * w[0].abs())
///         && fit.model().log_likelihoods(data, Par::Seq).expect("scores").iter().sum::<f64>()
///             >= m.log_likelihoods(data, Par::Seq).expect("scores").iter().sum::<f64>()
/// }
/// let m = BernoulliHmm::from_rows(&[0.5, 0.5], &[vec![0.9, 0.1], vec![0.2, 0.8]], &[vec![0.7, 0.4], vec![0.3, 0.6]])?;
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
/// let data: Vec<_> = (0..50).map(|_| m.sample(10, &mut rng).observations).collect();
/// assert!(improves(&m, &data, &FitConfig::new(2).with_max_iterations(20)));
/// assert!(improves(&SparseHmm::from_dense(&m), &data, &SparseFitConfig::new().with_max_iterations(20)));
/// # Ok::<(), hmm_core::HmmError>(())
/// ```
pub trait BaumWelch: HiddenMarkov + Sized {
    /// The settings of this type's EM ([`FitConfig`], [`HmmFitConfig`],
    /// [`SparseFitConfig`]).
    type Config;
    /// What its fit reports ([`FitResult`], [`HmmFit`], [`SparseFitResult`]).
    type Fit: Fitted<Model = Self>;

    /// EM on `seqs` from this model. A [`BernoulliHmm`] runs [`crate::fit`]
    /// with `config`'s settings but one run from this model (its `init`
    /// and `restarts` give way, `n_states` is the model's); an [`Hmm`]
    /// and a [`SparseHmm`] run their `fit` (a sparse model's restarts
    /// draw their rows as `config.init` says; by default one, from the
    /// model).
    ///
    /// # Errors
    /// The type's `fit` errors: bad frames, an impossible sequence, an
    /// invalid option.
    fn baum_welch<S: Frames>(&self, seqs: &[S], config: &Self::Config) -> Result<Self::Fit, HmmError>;
}

/// What every fit reports.
pub trait Fitted {
    /// The model type fitted.
    type Model;
    /// The fitted model.
    fn model(&self) -> &Self::Model;
    /// The fitted model, taken out of the report.
    fn into_model(self) -> Self::Model;
    /// The objective (the log-likelihood, plus the log-prior where a prior
    /// is set) of the start and after each M-step: the last is the model's.
    fn trace(&self) -> &[f64];
    /// Why EM stopped.
    fn stop(&self) -> StopReason;
    /// E-steps run (the M-steps, plus the extrapolations SQUAREM rejected).
    fn e_steps(&self) -> usize;
}

impl BaumWelch for BernoulliHmm {
    type Config = FitConfig;
    type Fit = FitResult;
    fn baum_welch<S: Frames>(&self, seqs: &[S], config: &FitConfig) -> Result<FitResult, HmmError> {
        let mut config = config.clone().with_initial_model(self.clone()).with_restarts(1);
        config.n_states = BernoulliHmm::n_states(self);
        crate::fit(&as_sequences(seqs)?, &config)
    }
}

impl BaumWelch for Hmm {
    type Config = HmmFitConfig;
    type Fit = HmmFit;
    fn baum_welch<S: Frames>(&self, seqs: &[S], config: &HmmFitConfig) -> Result<HmmFit, HmmError> {
        Hmm::fit(self, &as_recordings(seqs), config)
    }
}

impl BaumWelch for SparseHmm {
    type Config = SparseFitConfig;
    type Fit = SparseFitResult;
    fn baum_welch<S: Frames>(&self, seqs: &[S], config: &SparseFitConfig) -> Result<SparseFitResult, HmmError> {
        SparseHmm::fit(self, seqs, config)
    }
}

/// [`Fitted`] of a report whose fields have its names.
macro_rules! fitted {
    ($report:ty, $model:ty) => {
        impl Fitted for $report {
            type Model = $model;
            fn model(&self) -> &$model {
                &self.model
            }
            fn into_model(self) -> $model {
                self.model
            }
            fn trace(&self) -> &[f64] {
                &self.trace
            }
            fn stop(&self) -> StopReason {
                self.stop
            }
            fn e_steps(&self) -> usize {
                self.e_steps
            }
        }
    };
}

fitted!(FitResult, BernoulliHmm);
fitted!(HmmFit, Hmm);
fitted!(SparseFitResult, SparseHmm);

fn one<T>(mut v: Vec<T>) -> Result<T, HmmError> {
    v.pop().ok_or(HmmError::NoSequences)
}

/// `seqs` as [`Sequence`]s, borrowed where they are.
pub(crate) fn as_sequences<S: Frames>(seqs: &[S]) -> Result<Cow<'_, [Sequence]>, HmmError> {
    if let Some(s) = S::as_sequences(seqs) {
        return Ok(Cow::Borrowed(s));
    }
    let owned: Result<Vec<Sequence>, HmmError> = seqs
        .iter()
        .enumerate()
        .map(|(i, s)| Sequence::from_values(s.values().as_ref()).map_err(|e| e.in_sequence(i)))
        .collect();
    owned.map(Cow::Owned)
}

/// `seqs` as [`Recording`]s, borrowed where they are.
pub(crate) fn as_recordings<S: Frames>(seqs: &[S]) -> Cow<'_, [Recording]> {
    match S::as_recordings(seqs) {
        Some(r) => Cow::Borrowed(r),
        None => Cow::Owned(
            seqs.iter()
                .map(|s| {
                    let v = s.values();
                    let v = v.as_ref();
                    let values = (0..v.nrows()).flat_map(|t| (0..v.ncols()).map(move |j| v[(t, j)])).collect();
                    Recording::new(s.n_features(), values).expect("a sequence's frames are whole")
                })
                .collect(),
        ),
    }
}

impl Marginals for Posterior {
    fn smoothed(&self) -> MatRef<'_, f64> {
        self.smoothed.as_ref()
    }
    fn log_likelihood(&self) -> f64 {
        self.log_likelihood
    }
}

impl Marginals for SparsePosterior {
    fn smoothed(&self) -> MatRef<'_, f64> {
        self.smoothed.as_ref()
    }
    fn log_likelihood(&self) -> f64 {
        self.log_likelihood
    }
}

/// The methods whose bodies are the same in every implementation: each
/// calls the type's own method of that name.
macro_rules! forward_shape {
    ($ty:ty) => {
        fn n_states(&self) -> usize {
            <$ty>::n_states(self)
        }
        fn n_features(&self) -> usize {
            <$ty>::n_features(self)
        }
        fn start(&self) -> &[f64] {
            <$ty>::start(self)
        }
        fn propagate(&self, p: &[f64], d: usize) -> Vec<f64> {
            <$ty>::propagate(self, p, d)
        }
        fn expect_next(&self, v: &[f64]) -> Vec<f64> {
            <$ty>::expect_next(self, v)
        }
        fn online(&self) -> Self::Online<'_> {
            <$ty>::online(self)
        }
    };
}

impl HiddenMarkov for BernoulliHmm {
    type Posterior = Posterior;
    type Online<'m> = OnlineFilter<'m>;
    forward_shape!(BernoulliHmm);

    fn log_likelihoods<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<f64>, HmmError> {
        BernoulliHmm::log_likelihoods(self, &as_sequences(seqs)?, par)
    }
    fn filters<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<Filtered>, HmmError> {
        BernoulliHmm::filters(self, &as_sequences(seqs)?, par)
    }
    fn posteriors<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<Posterior>, HmmError> {
        BernoulliHmm::posteriors(self, &as_sequences(seqs)?, par)
    }
    fn viterbi_paths<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<ViterbiPath>, HmmError> {
        BernoulliHmm::viterbi_paths(self, &as_sequences(seqs)?, par)
    }
    fn posterior_decodes<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<Vec<usize>>, HmmError> {
        BernoulliHmm::posterior_decodes(self, &as_sequences(seqs)?, par)
    }
}

impl HiddenMarkov for Hmm {
    type Posterior = Posterior;
    type Online<'m> = HmmOnlineFilter<'m>;
    forward_shape!(Hmm);

    fn log_likelihoods<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<f64>, HmmError> {
        Hmm::log_likelihoods(self, &as_recordings(seqs), par)
    }
    fn filters<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<Filtered>, HmmError> {
        Hmm::filters(self, &as_recordings(seqs), par)
    }
    fn posteriors<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<Posterior>, HmmError> {
        Hmm::posteriors(self, &as_recordings(seqs), par)
    }
    fn viterbi_paths<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<ViterbiPath>, HmmError> {
        Hmm::viterbi_paths(self, &as_recordings(seqs), par)
    }
}

impl HiddenMarkov for SparseHmm {
    type Posterior = SparsePosterior;
    type Online<'m> = SparseOnlineFilter<'m>;
    forward_shape!(SparseHmm);

    fn log_likelihoods<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<f64>, HmmError> {
        SparseHmm::log_likelihoods(self, seqs, par)
    }
    fn filters<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<Filtered>, HmmError> {
        SparseHmm::filters(self, seqs, par)
    }
    fn posteriors<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<SparsePosterior>, HmmError> {
        SparseHmm::posteriors(self, seqs, par)
    }
    fn viterbi_paths<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<ViterbiPath>, HmmError> {
        SparseHmm::viterbi_paths(self, seqs, par)
    }
}

/// The methods every online filter has under the same names.
macro_rules! forward_online {
    () => {
        fn belief(&self) -> &[f64] {
            Self::belief(self)
        }
        fn predict(&self, d: usize) -> Vec<f64> {
            Self::predict(self, d)
        }
        fn log_likelihood(&self) -> f64 {
            Self::log_likelihood(self)
        }
        fn steps(&self) -> usize {
            Self::steps(self)
        }
        fn reset(&mut self) {
            Self::reset(self);
        }
    };
}

impl Online for OnlineFilter<'_> {
    forward_online!();
    fn update_values(&mut self, frame: &[f64]) -> Result<&[f64], HmmError> {
        let expected = self.n_features();
        if frame.len() != expected {
            return Err(HmmError::FrameLength { expected, found: frame.len() });
        }
        let bits = Sequence::from_values(MatRef::from_row_major_slice(frame, 1, frame.len()))?;
        self.update(bits.frame(0))
    }
}

impl Online for HmmOnlineFilter<'_> {
    forward_online!();
    fn update_values(&mut self, frame: &[f64]) -> Result<&[f64], HmmError> {
        self.update(frame)
    }
}

impl Online for SparseOnlineFilter<'_> {
    forward_online!();
    fn update_values(&mut self, frame: &[f64]) -> Result<&[f64], HmmError> {
        SparseOnlineFilter::update_values(self, frame)
    }
}
