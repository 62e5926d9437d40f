//! Inference on one or many sequences.

use faer::{Mat, Par};

use crate::engine::{self, extract_rows};
use crate::exec::{Executor, plan};
use crate::simd::vectorised;
use crate::{BernoulliHmm, HmmError, Sequence, reference};

/// Filtered marginals of one sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct Filtered {
    /// `P(H_t = k | y_0..t)`, `T x K`; each row sums to 1.
    pub filtered: Mat<f64>,
    /// `ln P(y_0..T-1)`.
    pub log_likelihood: f64,
}

/// Smoothed marginals of one sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct Posterior {
    /// `P(H_t = k | y_0..T-1)`, `T x K`; each row sums to 1.
    pub smoothed: Mat<f64>,
    /// `sum_t P(H_t = i, H_t+1 = j | y)`, `K x K`; sums to `T - 1`.
    pub expected_transitions: Mat<f64>,
    /// `ln P(y_0..T-1)`.
    pub log_likelihood: f64,
}

/// The most probable state path of one sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct ViterbiPath {
    /// One state per frame.
    pub states: Vec<usize>,
    /// `ln P(states, y)`, the joint log-probability of the path and the data.
    pub log_probability: f64,
}

impl BernoulliHmm {
    pub(crate) fn check_sequence(&self, seq: &Sequence, index: usize) -> Result<(), HmmError> {
        if seq.n_features() != self.n_features() {
            return Err(HmmError::FeatureMismatch {
                sequence: index,
                expected: self.n_features(),
                found: seq.n_features(),
            });
        }
        Ok(())
    }

    fn check_all(&self, seqs: &[Sequence]) -> Result<(), HmmError> {
        seqs.iter().enumerate().try_for_each(|(i, s)| self.check_sequence(s, i))
    }

    /// `ln P(y)`; `-inf` when the model cannot produce the sequence.
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`].
    pub fn log_likelihood(&self, seq: &Sequence) -> Result<f64, HmmError> {
        self.check_sequence(seq, 0)?;
        Ok(self.log_likelihood_batch(&[seq])[0])
    }

    /// `ln P(y)` of each sequence, batched and run with parallelism `par`.
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`] naming the first bad sequence.
    pub fn log_likelihoods(&self, seqs: &[Sequence], par: Par) -> Result<Vec<f64>, HmmError> {
        self.check_all(seqs)?;
        let batches = plan(seqs);
        let results = Executor::new(par).map(&batches, |idx| {
            let refs: Vec<&Sequence> = idx.iter().map(|&i| &seqs[i]).collect();
            self.log_likelihood_batch(&refs)
        });
        let mut out = vec![0.0; seqs.len()];
        for (idx, lls) in batches.iter().zip(results) {
            for (&i, ll) in idx.iter().zip(lls) {
                out[i] = ll;
            }
        }
        Ok(out)
    }

    fn log_likelihood_batch(&self, seqs: &[&Sequence]) -> Vec<f64> {
        let fw = vectorised(
            #[inline(always)]
            || engine::forward(self, &engine::emissions(self, seqs)),
        );
        (0..seqs.len())
            .map(|i| if fw.bad[i] { reference::log_forward(self, seqs[i]).1 } else { fw.loglik[i] })
            .collect()
    }

    /// Filtered marginals `P(H_t | y_0..t)` (the forward pass).
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`], or [`HmmError::ImpossibleSequence`]
    /// when the model gives the sequence probability zero.
    pub fn filter(&self, seq: &Sequence) -> Result<Filtered, HmmError> {
        self.check_sequence(seq, 0)?;
        let fw = vectorised(
            #[inline(always)]
            || engine::forward(self, &engine::emissions(self, &[seq])),
        );
        let (filtered, log_likelihood) = if fw.bad[0] {
            reference::filtered(self, seq)
        } else {
            (extract_rows(&fw.alpha, 1, seq.len(), self.n_states(), 0), fw.loglik[0])
        };
        if log_likelihood == f64::NEG_INFINITY {
            return Err(HmmError::ImpossibleSequence { sequence: 0 });
        }
        Ok(Filtered { filtered, log_likelihood })
    }

    /// Smoothed marginals, expected transition counts and log-likelihood
    /// (forward-backward).
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`] or [`HmmError::ImpossibleSequence`].
    pub fn posterior(&self, seq: &Sequence) -> Result<Posterior, HmmError> {
        self.check_sequence(seq, 0)?;
        let p = self.posterior_batch(&[seq]).pop().flatten();
        p.ok_or(HmmError::ImpossibleSequence { sequence: 0 })
    }

    /// [`BernoulliHmm::posterior`] of every sequence, batched and run with
    /// parallelism `par`.
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`] or [`HmmError::ImpossibleSequence`]
    /// naming the first bad sequence.
    pub fn posteriors(&self, seqs: &[Sequence], par: Par) -> Result<Vec<Posterior>, HmmError> {
        self.check_all(seqs)?;
        let batches = plan(seqs);
        let results = Executor::new(par).map(&batches, |idx| {
            let refs: Vec<&Sequence> = idx.iter().map(|&i| &seqs[i]).collect();
            self.posterior_batch(&refs)
        });
        let mut out: Vec<Option<Posterior>> = vec![None; seqs.len()];
        for (idx, ps) in batches.iter().zip(results) {
            for (&i, p) in idx.iter().zip(ps) {
                out[i] = p;
            }
        }
        out.into_iter().enumerate().map(|(i, p)| p.ok_or(HmmError::ImpossibleSequence { sequence: i })).collect()
    }

    /// Posteriors of a batch of equal-length sequences; `None` for an
    /// impossible one.
    fn posterior_batch(&self, seqs: &[&Sequence]) -> Vec<Option<Posterior>> {
        let (n, t_len, k) = (seqs.len(), seqs[0].len(), self.n_states());
        let (fw, bw) = vectorised(
            #[inline(always)]
            || {
                let em = engine::emissions(self, seqs);
                let fw = engine::forward(self, &em);
                let bw = engine::backward(self, &em, &fw);
                (fw, bw)
            },
        );
        (0..n)
            .map(|i| {
                if bw.bad[i] {
                    let (smoothed, expected_transitions, log_likelihood) = reference::posterior(self, seqs[i]);
                    return (log_likelihood > f64::NEG_INFINITY).then_some(Posterior {
                        smoothed,
                        expected_transitions,
                        log_likelihood,
                    });
                }
                let expected_transitions = if n == 1 {
                    bw.xi.clone()
                } else {
                    // sum_t alpha_t-1^T G_t for this row alone, times A elementwise
                    // (alpha laid out K x (T-1), so the product reads both operands
                    // column by column).
                    let mut xi = Mat::zeros(k, k);
                    if t_len > 1 {
                        let rows = n * t_len;
                        let a_prev = Mat::from_fn(k, t_len - 1, |j, t| fw.alpha[j * rows + t * n + i]);
                        let g_next = Mat::from_fn(t_len - 1, k, |t, j| bw.g[j * rows + (t + 1) * n + i]);
                        faer::linalg::matmul::matmul(
                            xi.as_mut(),
                            faer::Accum::Replace,
                            a_prev.as_ref(),
                            g_next.as_ref(),
                            1.0,
                            Par::Seq,
                        );
                    }
                    let a = self.transitions();
                    for c in 0..k {
                        for r in 0..k {
                            xi[(r, c)] *= a[(r, c)];
                        }
                    }
                    xi
                };
                Some(Posterior {
                    smoothed: extract_rows(&bw.gamma, n, t_len, k, i),
                    expected_transitions,
                    log_likelihood: fw.loglik[i],
                })
            })
            .collect()
    }

    /// The Viterbi path (computed in log space) and its joint log-probability.
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`] or [`HmmError::ImpossibleSequence`].
    pub fn viterbi(&self, seq: &Sequence) -> Result<ViterbiPath, HmmError> {
        self.check_sequence(seq, 0)?;
        let (states, log_probability) = reference::viterbi(self, seq);
        if log_probability == f64::NEG_INFINITY {
            return Err(HmmError::ImpossibleSequence { sequence: 0 });
        }
        Ok(ViterbiPath { states, log_probability })
    }

    /// The posterior-decoded path: at each frame the state of largest
    /// smoothed probability (ties to the lowest index).
    ///
    /// # Errors
    /// As [`BernoulliHmm::posterior`].
    pub fn posterior_decode(&self, seq: &Sequence) -> Result<Vec<usize>, HmmError> {
        let p = self.posterior(seq)?;
        Ok((0..seq.len())
            .map(|t| {
                let mut best = 0;
                for j in 1..self.n_states() {
                    if p.smoothed[(t, j)] > p.smoothed[(t, best)] {
                        best = j;
                    }
                }
                best
            })
            .collect())
    }
}
