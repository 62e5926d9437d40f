//! Hidden Markov models: exact, batched, parallel inference and Baum-Welch
//! learning on [`faer`], for independent Bernoulli features
//! ([`BernoulliHmm`]) and for any emission family of module [`emission`]
//! with missing values, with dense transitions ([`Hmm`]) or sparse ones and
//! tied emissions ([`SparseHmm`], whose methods take either kind of frames,
//! [`Frames`]).
//!
//! A [`BernoulliHmm`] has `K` hidden states and `F` binary features per
//! frame; given the state, features are independent Bernoulli variables.
//! The crate offers
//!
//! * [`BernoulliHmm`], built by a validating constructor;
//! * inference on one sequence: [`BernoulliHmm::log_likelihood`],
//!   [`BernoulliHmm::filter`], [`BernoulliHmm::posterior`] (smoothed
//!   marginals and expected transitions), [`BernoulliHmm::viterbi`],
//!   [`BernoulliHmm::posterior_decode`], [`BernoulliHmm::sample`];
//! * the same on many sequences of any lengths, batched and in parallel:
//!   [`BernoulliHmm::log_likelihoods`], [`BernoulliHmm::filters`],
//!   [`BernoulliHmm::posteriors`], [`BernoulliHmm::viterbi_paths`],
//!   [`BernoulliHmm::posterior_decodes`];
//! * [`OnlineFilter`], fed one frame at a time, with `d`-step-ahead prediction;
//! * [`fit`], Baum-Welch over many sequences of any lengths, with restarts,
//!   an emission floor, pseudocounts, a trace and a stop reason;
//! * [`SparseHmm`] (module [`sparse`]): transitions as a list of allowed
//!   edges per state and emission rows tied over groups of states, with the
//!   same inference API, cost growing with the edges and the states each
//!   frame can reach, and Baum-Welch that keeps the structure (tied
//!   emissions of any family, transitions fixed, free on the edges, or tied
//!   per group);
//! * with the `serde` feature, a versioned JSON model file (module `io`).
//! * module [`emission`]: Bernoulli, categorical, Gaussian (four covariance
//!   types), Poisson and mixed emission families for frames of real values
//!   with missing values (`NaN`): likelihoods, EM statistics and M-steps,
//!   sampling; [`Hmm`] runs them on [`Recording`]s with the dense engine
//!   (log-likelihoods, filtered and smoothed marginals, Viterbi, sampling,
//!   Baum-Welch from a data-driven start, [`HmmOnlineFilter`]).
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
//! negligible, so that they are not recomputed in log space. Not detected: a mass lost inside a single product of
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
//! # Example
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
mod model;
mod online;
pub mod reference;
mod sample;
mod scratch;
mod sequence;
mod simd;
pub mod sparse;
mod viterbi;

pub use em::{
    Acceleration, EmStep, FitConfig, FitResult, Init, Learn, SEGMENT_LEAK, StopReason, em_step, fit, random_model,
    segmental_model,
};
pub use error::HmmError;
pub use faer::{Mat, MatRef, Par};
pub use frames::Frames;
pub use hmm::{Hmm, HmmFit, HmmFitConfig, HmmLearn, HmmStep, Recording};
pub use inference::{Filtered, Posterior, ViterbiPath};
pub use model::BernoulliHmm;
pub use online::{HmmOnlineFilter, OnlineFilter};
pub use sample::Sample;
pub use sequence::Sequence;
pub use sparse::SparseHmm;
