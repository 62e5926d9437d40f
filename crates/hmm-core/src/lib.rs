//! Hidden Markov models: exact, batched, parallel inference and Baum-Welch
//! learning on [`faer`], for any emission family with missing values.
//!
//! # One shape
//! A model is two independent choices:
//!
//! * its **transition structure**: dense ([`Hmm`], a `K x K` matrix) or
//!   sparse ([`SparseHmm`], module [`sparse`]: a list of allowed edges per
//!   state, emission rows tied over groups of states, silent states, end
//!   states for sequences read as complete; cost
//!   growing with the edges and the states each frame can reach, and
//!   Baum-Welch that keeps the structure: transitions fixed, free on the
//!   edges, tied per group, or parametric);
//! * its **emission family** (module [`emission`]): Bernoulli, categorical,
//!   Gaussian (four covariance types), Poisson, and independent blocks of
//!   these, each with its likelihood (missing values, `NaN`, marginalised),
//!   EM statistics, M-step with hmmlearn's priors, and sampling.
//!
//! Every model type has one inference API, the trait [`HiddenMarkov`]
//! (log-likelihoods, filtered and smoothed marginals, Viterbi, posterior
//! decoding, pushes of a belief through the transitions, an [`Online`]
//! filter fed a frame at a time with `d`-step-ahead prediction), and one
//! fitting API, the trait [`BaumWelch`] (EM from the model, its report
//! [`Fitted`]: trace, stop reason, E-steps), both on either kind of
//! [`Frames`]: a [`Sequence`] of 0/1 features or a [`Recording`] of values.
//! Code written against the traits runs on any model type.
//!
//! [`BernoulliHmm`] is the dense structure with the Bernoulli family, a type
//! of its own for the paper's workload: binary frames, no missing values,
//! table-driven emission terms, and [`fit`] from scratch (random, data-driven
//! or segmental starts, restarts, an emission floor, pseudocounts). Its
//! results are those of an [`Hmm`] with a Bernoulli emission and of the
//! [`SparseHmm`] with every edge (tested against brute force through the
//! traits, `tests/markov.rs`).
//!
//! Each type also keeps its own methods under the same names (taking its
//! own kind of frames), and what only its structure has (a sparse model's
//! edges and groups, [`SparseHmm::to_dense`], [`SparseHmm::from_dense`]).
//! With the `serde` feature, a versioned JSON model file (module `io`).
//!
//! # Numerics
//! Results equal the log-space recursions (module [`reference`](mod@reference)) up to
//! rounding. The fast engine scales each step (per-frame max shift of the
//! log-emissions, then normalisation; backward variables rescaled to a row
//! maximum of 1) and flags a sequence for exact log-space recomputation
//! when a normaliser or backward row leaves the normal range, an emission
//! ratio underflows, or a positive mass rounded away could matter. Masses
//! below 2.2e-308 of their row are rounded to zero (subnormal arithmetic is
//! ~100x slower); the engine bounds how much each could have weighed in the
//! posterior from the normalisers it computes, and keeps the sequence only
//! while every such mass provably stays below 1e-47 (sequences whose total
//! likelihood-ratio spread `sum_t (max_k l_tk - min_k l_tk)` is at most 600
//! nats always do and are not checked). That bound grows with the length;
//! the sparse engine also carries, from the first loss on, an upper bound
//! on the forward mass of every path through a rounded-away mass (its
//! "shadow"), which clears long sequences where those paths stay
//! negligible, so that they are not recomputed. The sparse model recomputes
//! a flagged sequence with the same recursions in numbers of wide range (an
//! `f64` mantissa and an exponent of its own per state and step: no
//! exponential per edge), the dense one in log space. Not detected: a mass lost inside a single product of
//! two numbers that are both below 1e-154. Nothing underflows, whatever the
//! sequence length (tested at 1,000,000 frames) or the number of features
//! (tested at 2,000).
//!
//! # Parallelism and determinism
//! Sequences of similar lengths (within a quarter, or 4 frames) are processed
//! in batches of up to 64 with one matrix product per step, the shorter ones
//! padded exactly; long sequences make smaller batches (a batch's stacked
//! arrays hold at most 2^24 values each). Batches run in parallel (parameter
//! [`Par`]); batches are formed from the lengths and model sizes alone and
//! summed in a fixed order, so results are bit-identical for any number of
//! threads.
//!
//! # Example: the two choices, one API
//! ```
//! use hmm_core::emission::{Emission, Gaussian};
//! use hmm_core::sparse::SparseFitConfig;
//! use hmm_core::{BaumWelch, Fitted, HiddenMarkov, Hmm, HmmFitConfig, Mat, Par, Recording, SparseHmm};
//!
//! // Two steps of one Gaussian feature (means 0 and 3, variance 1), first
//! // with dense transitions, then as a left-to-right chain.
//! let emission = || Gaussian::diag(Mat::from_fn(2, 1, |g, _| 3.0 * g as f64), &Mat::from_fn(2, 1, |_, _| 1.0));
//! let dense = Hmm::new(
//!     vec![0.9, 0.1],
//!     Mat::from_fn(2, 2, |i, j| if i == j { 0.8 } else { 0.2 }),
//!     Emission::Gaussian(emission()?),
//! )?;
//! let chain = SparseHmm::with_family(
//!     vec![1.0, 0.0],
//!     vec![vec![(0, 0.8), (1, 0.2)], vec![(1, 1.0)]],
//!     vec![Some(0), Some(1)],
//!     Emission::Gaussian(emission()?),
//! )?;
//! // A recording with a missing value (marginalised).
//! let data = vec![Recording::new(1, vec![0.1, f64::NAN, 2.9, 3.2])?; 20];
//!
//! // The same generic code scores and fits either.
//! fn gain<M: BaumWelch>(m: &M, data: &[Recording], cfg: &M::Config) -> f64 {
//!     let before: f64 = m.log_likelihoods(data, Par::Seq).expect("scores").iter().sum();
//!     let fit = m.baum_welch(data, cfg).expect("fits");
//!     *fit.trace().last().expect("a trace") - before
//! }
//! assert!(gain(&dense, &data, &HmmFitConfig::new()) > 0.0);
//! assert!(gain(&chain, &data, &SparseFitConfig::new()) > 0.0);
//! // The missing frame is most probably in the second step already: moving
//! // on before it (0.2, then 1) beats moving on after it (0.8 x 0.2).
//! assert_eq!(chain.viterbi(&data[0])?.states, vec![0, 1, 1, 1]);
//! # Ok::<(), hmm_core::HmmError>(())
//! ```
//!
//! # Example: the paper's binary workload
//! ```
//! use hmm_core::{fit, BernoulliHmm, FitConfig, Par};
//! use rand::SeedableRng;
//!
//! // A two-state model: state 0 mostly emits [1, 0], state 1 mostly [0, 1].
//! let truth = BernoulliHmm::from_rows(
//!     &[0.5, 0.5],
//!     &[vec![0.9, 0.1], vec![0.2, 0.8]],
//!     &[vec![0.9, 0.1], vec![0.1, 0.9]],
//! )?;
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
//! let data: Vec<_> = (0..200).map(|_| truth.sample(20, &mut rng).observations).collect();
//!
//! // Fit many sequences.
//! let result = fit(&data, &FitConfig::new(2).with_seed(1).with_restarts(3))?;
//! assert!(result.trace.windows(2).all(|w| w[1] >= w[0] - 1e-9 * w[0].abs()));
//! let model = result.model;
//!
//! // Score and decode.
//! let ll = model.log_likelihoods(&data, Par::Seq)?;
//! assert!(ll.iter().all(|l| l.is_finite()));
//! let path = model.viterbi(&data[0])?;
//! assert_eq!(path.states.len(), 20);
//!
//! // Filter online, frame by frame, and look one step ahead.
//! let mut online = model.online();
//! for frame in data[0].frames() {
//!     online.update(frame)?;
//! }
//! let offline = model.filter(&data[0])?;
//! assert_eq!(online.belief()[0], offline.filtered[(19, 0)]);
//! let next = online.predict(1);
//! assert!((next.iter().sum::<f64>() - 1.0).abs() < 1e-12);
//! # Ok::<(), hmm_core::HmmError>(())
//! ```

mod em;
pub mod emission;
mod engine;
mod error;
mod exec;
mod frames;
mod hmm;
mod inference;
#[cfg(feature = "serde")]
pub mod io;
mod markov;
mod model;
mod online;
pub mod reference;
mod sample;
mod scratch;
mod sequence;
mod simd;
pub mod sparse;
mod viterbi;
mod wide;

pub use em::{
    Acceleration, EmStep, FitConfig, FitResult, Init, Learn, SEGMENT_LEAK, StopReason, em_step, fit, random_model,
    segmental_model,
};
pub use error::HmmError;
pub use faer::{Mat, MatRef, Par};
pub use frames::Frames;
pub use hmm::{Dirichlet, Hmm, HmmFit, HmmFitConfig, HmmLearn, HmmStep, Recording};
pub use inference::{Filtered, Posterior, ViterbiPath};
pub use markov::{BaumWelch, Fitted, HiddenMarkov, Marginals, Online};
pub use model::BernoulliHmm;
pub use online::{HmmOnlineFilter, OnlineFilter};
pub use sample::Sample;
pub use sequence::Sequence;
pub use sparse::SparseHmm;
