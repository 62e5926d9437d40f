//! Inference on one or many sequences with the sparse model.

use faer::{Mat, Par};

use crate::exec::plan_lengths;
use crate::inference::{possible, run_batches};
use crate::simd::vectorised;
use crate::sparse::{SparseHmm, engine, exact, reference};
use crate::{Filtered, Frames, HmmError, ViterbiPath};

/// Smoothed marginals of one sequence under a [`SparseHmm`].
#[derive(Debug, Clone, PartialEq)]
pub struct SparsePosterior {
    /// `P(H_t = k | y_0..T-1)`, `T x K`; each row sums to 1.
    pub smoothed: Mat<f64>,
    /// `sum_t P(H_t = i, H_t+1 = j | y)` of every edge `i -> j`, in
    /// edge-index order ([`SparseHmm::edge_index`]); sums to `T - 1`.
    pub expected_transitions: Vec<f64>,
    /// `ln P(y_0..T-1)`.
    pub log_likelihood: f64,
}

impl SparseHmm {
    pub(crate) fn check_sequence<S: Frames>(&self, seq: &S, index: usize) -> Result<(), HmmError> {
        if seq.n_features() != self.n_features() {
            return Err(HmmError::FeatureMismatch {
                sequence: index,
                expected: self.n_features(),
                found: seq.n_features(),
            });
        }
        if seq.binary().is_some() && self.cache.bernoulli {
            // 0/1 frames, validated when the sequence was built.
            return Ok(());
        }
        self.emission().check_sequence(seq.values().as_ref(), index)
    }

    pub(crate) fn check_all<S: Frames>(&self, seqs: &[S]) -> Result<(), HmmError> {
        seqs.iter().enumerate().try_for_each(|(i, s)| self.check_sequence(s, i))
    }

    /// The fixed batching plan of this model for `seqs`: batches of
    /// similar lengths (the engine pads the shorter ones exactly).
    pub(crate) fn plan<S: Frames>(&self, seqs: &[S]) -> Vec<Vec<usize>> {
        plan_lengths(&seqs.iter().map(Frames::len).collect::<Vec<_>>(), |len| engine::batch_size(self, len))
    }

    /// The plan of EM's E-step, whose long batches keep their forward
    /// variables at checkpoints only and so take more lanes.
    pub(crate) fn plan_em<S: Frames>(&self, seqs: &[S]) -> Vec<Vec<usize>> {
        plan_lengths(&seqs.iter().map(Frames::len).collect::<Vec<_>>(), |len| engine::em_batch_size(self, len))
    }

    /// `ln P(y)`; `-inf` when the model cannot produce the sequence.
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`].
    pub fn log_likelihood<S: Frames>(&self, seq: &S) -> Result<f64, HmmError> {
        self.check_sequence(seq, 0)?;
        Ok(self.log_likelihood_batch(&[seq])[0])
    }

    /// `ln P(y)` of each sequence, batched and run with parallelism `par`.
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`] naming the first bad sequence.
    pub fn log_likelihoods<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<f64>, HmmError> {
        self.check_all(seqs)?;
        Ok(run_batches(seqs, &self.plan(seqs), par, |b| self.log_likelihood_batch(b)))
    }

    fn log_likelihood_batch<S: Frames>(&self, seqs: &[&S]) -> Vec<f64> {
        // Only the normalisers are read: the forward variables off the
        // support are never set (zeroing `T x K` values per lane cost more
        // than the pass itself on large models).
        let fw = vectorised(
            #[inline(always)]
            || engine::forward_on_support(self, &engine::emissions(self, seqs)),
        );
        (0..seqs.len()).map(|i| if fw.bad[i] { exact::log_likelihood(self, seqs[i]) } else { fw.loglik[i] }).collect()
    }

    /// Filtered marginals `P(H_t | y_0..t)` (the forward pass).
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`], or [`HmmError::ImpossibleSequence`]
    /// when the model gives the sequence probability zero.
    pub fn filter<S: Frames>(&self, seq: &S) -> Result<Filtered, HmmError> {
        self.check_sequence(seq, 0)?;
        self.filter_batch(&[seq]).pop().flatten().ok_or(HmmError::ImpossibleSequence { sequence: 0 })
    }

    /// [`SparseHmm::filter`] of every sequence, batched and run with
    /// parallelism `par`.
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`] or [`HmmError::ImpossibleSequence`]
    /// naming the first bad sequence.
    pub fn filters<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<Filtered>, HmmError> {
        self.check_all(seqs)?;
        possible(run_batches(seqs, &self.plan(seqs), par, |b| self.filter_batch(b)))
    }

    fn filter_batch<S: Frames>(&self, seqs: &[&S]) -> Vec<Option<Filtered>> {
        let (n, k) = (seqs.len(), self.n_states());
        let fw = vectorised(
            #[inline(always)]
            || engine::forward(self, &engine::emissions(self, seqs)),
        );
        (0..n)
            .map(|i| {
                let (filtered, log_likelihood) = if fw.bad[i] {
                    exact::filtered(self, seqs[i])
                } else {
                    (Mat::from_fn(seqs[i].len(), k, |t, j| fw.alpha[(t * k + j) * n + i]), fw.loglik[i])
                };
                (log_likelihood > f64::NEG_INFINITY).then_some(Filtered { filtered, log_likelihood })
            })
            .collect()
    }

    /// Smoothed marginals, expected edge counts and log-likelihood
    /// (forward-backward).
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`] or [`HmmError::ImpossibleSequence`].
    pub fn posterior<S: Frames>(&self, seq: &S) -> Result<SparsePosterior, HmmError> {
        self.check_sequence(seq, 0)?;
        self.posterior_batch(&[seq]).pop().flatten().ok_or(HmmError::ImpossibleSequence { sequence: 0 })
    }

    /// [`SparseHmm::posterior`] of every sequence, batched and run with
    /// parallelism `par`.
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`] or [`HmmError::ImpossibleSequence`]
    /// naming the first bad sequence.
    pub fn posteriors<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<SparsePosterior>, HmmError> {
        self.check_all(seqs)?;
        possible(run_batches(seqs, &self.plan(seqs), par, |b| self.posterior_batch(b)))
    }

    fn posterior_batch<S: Frames>(&self, seqs: &[&S]) -> Vec<Option<SparsePosterior>> {
        vectorised(
            #[inline(always)]
            || self.posterior_batch_inner(seqs),
        )
    }

    #[inline(always)]
    fn posterior_batch_inner<S: Frames>(&self, seqs: &[&S]) -> Vec<Option<SparsePosterior>> {
        let (n, k) = (seqs.len(), self.n_states());
        let em = engine::emissions(self, seqs);
        let t_len = em.t_len;
        let fw = engine::forward(self, &em);
        let bw = engine::backward(self, &em, &fw);
        let xi_lanes = engine::edge_counts(self, &fw, &bw, n, t_len);
        let mut out = Vec::with_capacity(n);
        for (i, seq) in seqs.iter().enumerate() {
            if bw.bad[i] {
                let (smoothed, expected_transitions, log_likelihood) = exact::posterior(self, *seq);
                out.push((log_likelihood > f64::NEG_INFINITY).then_some(SparsePosterior {
                    smoothed,
                    expected_transitions,
                    log_likelihood,
                }));
                continue;
            }
            let xi = xi_lanes.chunks_exact(n).map(|x| x[i]).collect();
            out.push(Some(SparsePosterior {
                smoothed: Mat::from_fn(seq.len(), k, |t, j| bw.gamma[(t * k + j) * n + i]),
                expected_transitions: xi,
                log_likelihood: fw.loglik[i],
            }));
        }
        out
    }

    /// The Viterbi path (in log space, ties to the lowest state index) and
    /// its joint log-probability.
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`] or [`HmmError::ImpossibleSequence`].
    pub fn viterbi<S: Frames>(&self, seq: &S) -> Result<ViterbiPath, HmmError> {
        self.check_sequence(seq, 0)?;
        viterbi_path(self, seq).ok_or(HmmError::ImpossibleSequence { sequence: 0 })
    }

    /// [`SparseHmm::viterbi`] of every sequence, run with parallelism `par`.
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`] or [`HmmError::ImpossibleSequence`]
    /// naming the first bad sequence.
    pub fn viterbi_paths<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<ViterbiPath>, HmmError> {
        self.check_all(seqs)?;
        possible(run_batches(seqs, &self.plan(seqs), par, |b| b.iter().map(|s| viterbi_path(self, *s)).collect()))
    }

    /// At each frame the state of largest smoothed probability (ties to the
    /// lowest index).
    ///
    /// # Errors
    /// As [`SparseHmm::posterior`].
    pub fn posterior_decode<S: Frames>(&self, seq: &S) -> Result<Vec<usize>, HmmError> {
        let p = self.posterior(seq)?;
        Ok(crate::inference::decode(p.smoothed.as_ref()))
    }
}

fn viterbi_path<S: Frames>(model: &SparseHmm, seq: &S) -> Option<ViterbiPath> {
    let (states, log_probability) = reference::viterbi(model, seq);
    (log_probability > f64::NEG_INFINITY).then_some(ViterbiPath { states, log_probability })
}
