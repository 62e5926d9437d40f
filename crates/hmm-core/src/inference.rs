//! Inference on one or many sequences.

use faer::{Mat, Par};

use crate::engine::{self, Dense, Frames};
use crate::exec::{Executor, plan_padded};
use crate::simd::vectorised;
use crate::{BernoulliHmm, HmmError, Sequence, reference, viterbi};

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
        Ok(batched(self, seqs, par, |b| self.log_likelihood_batch(b)))
    }

    fn log_likelihood_batch(&self, seqs: &[&Sequence]) -> Vec<f64> {
        let fw = vectorised(
            #[inline(always)]
            || engine::forward(self, &engine::emissions(self, seqs), false),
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
        self.filter_batch(&[seq]).pop().flatten().ok_or(HmmError::ImpossibleSequence { sequence: 0 })
    }

    /// [`BernoulliHmm::filter`] of every sequence, batched and run with
    /// parallelism `par`.
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`] or [`HmmError::ImpossibleSequence`]
    /// naming the first bad sequence.
    pub fn filters(&self, seqs: &[Sequence], par: Par) -> Result<Vec<Filtered>, HmmError> {
        self.check_all(seqs)?;
        possible(batched(self, seqs, par, |b| self.filter_batch(b)))
    }

    /// Filtered marginals of a batch of sequences; `None` for an impossible one.
    fn filter_batch(&self, seqs: &[&Sequence]) -> Vec<Option<Filtered>> {
        filter_batch(self, seqs, |s| reference::filtered(self, s))
    }

    /// Smoothed marginals, expected transition counts and log-likelihood
    /// (forward-backward).
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`] or [`HmmError::ImpossibleSequence`].
    pub fn posterior(&self, seq: &Sequence) -> Result<Posterior, HmmError> {
        self.check_sequence(seq, 0)?;
        let p = self.posterior_batch(&[seq], true).pop().flatten();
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
        possible(batched(self, seqs, par, |b| self.posterior_batch(b, true)))
    }

    /// Posteriors of a batch of sequences; `None` for an impossible one. Without `transitions`, the expected transitions of
    /// the fast path are left empty (`0 x 0`).
    fn posterior_batch(&self, seqs: &[&Sequence], transitions: bool) -> Vec<Option<Posterior>> {
        vectorised(
            #[inline(always)]
            || self.posterior_batch_inner(seqs, transitions),
        )
    }

    #[inline(always)]
    fn posterior_batch_inner(&self, seqs: &[&Sequence], transitions: bool) -> Vec<Option<Posterior>> {
        posterior_batch(self, seqs, transitions, |s| reference::posterior(self, s))
    }

    /// The Viterbi path (computed in log space, ties to the lowest state
    /// index) and its joint log-probability.
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`] or [`HmmError::ImpossibleSequence`].
    pub fn viterbi(&self, seq: &Sequence) -> Result<ViterbiPath, HmmError> {
        self.check_sequence(seq, 0)?;
        let path = vectorised(
            #[inline(always)]
            || viterbi_path(self, seq),
        );
        path.ok_or(HmmError::ImpossibleSequence { sequence: 0 })
    }

    /// [`BernoulliHmm::viterbi`] of every sequence, run with parallelism
    /// `par`.
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`] or [`HmmError::ImpossibleSequence`]
    /// naming the first bad sequence.
    pub fn viterbi_paths(&self, seqs: &[Sequence], par: Par) -> Result<Vec<ViterbiPath>, HmmError> {
        self.check_all(seqs)?;
        possible(batched(self, seqs, par, |b| {
            // A plain loop: an iterator's `fold` would be compiled outside
            // the vectorised context.
            vectorised(
                #[inline(always)]
                || {
                    let mut out = Vec::with_capacity(b.len());
                    for s in b {
                        out.push(viterbi_path(self, s));
                    }
                    out
                },
            )
        }))
    }

    /// The posterior-decoded path: at each frame the state of largest
    /// smoothed probability (ties to the lowest index).
    ///
    /// # Errors
    /// As [`BernoulliHmm::posterior`].
    pub fn posterior_decode(&self, seq: &Sequence) -> Result<Vec<usize>, HmmError> {
        self.check_sequence(seq, 0)?;
        let p = self.posterior_batch(&[seq], false).pop().flatten();
        p.map(|p| decode(p.smoothed.as_ref())).ok_or(HmmError::ImpossibleSequence { sequence: 0 })
    }

    /// [`BernoulliHmm::posterior_decode`] of every sequence, batched and
    /// run with parallelism `par` (the expected transitions are not built).
    ///
    /// # Errors
    /// [`HmmError::FeatureMismatch`] or [`HmmError::ImpossibleSequence`]
    /// naming the first bad sequence.
    pub fn posterior_decodes(&self, seqs: &[Sequence], par: Par) -> Result<Vec<Vec<usize>>, HmmError> {
        self.check_all(seqs)?;
        let ps = batched(self, seqs, par, |b| {
            self.posterior_batch(b, false).into_iter().map(|p| p.map(|p| decode(p.smoothed.as_ref()))).collect()
        });
        possible(ps)
    }
}

/// The Viterbi path of one sequence; `None` when it is impossible.
#[inline(always)]
fn viterbi_path(model: &BernoulliHmm, seq: &Sequence) -> Option<ViterbiPath> {
    let (states, log_probability) = viterbi::viterbi(model, seq);
    (log_probability > f64::NEG_INFINITY).then_some(ViterbiPath { states, log_probability })
}

/// At each frame, the state of largest probability (ties to the lowest
/// index).
pub(crate) fn decode(smoothed: faer::MatRef<'_, f64>) -> Vec<usize> {
    (0..smoothed.nrows())
        .map(|t| {
            let mut best = 0;
            for j in 1..smoothed.ncols() {
                if smoothed[(t, j)] > smoothed[(t, best)] {
                    best = j;
                }
            }
            best
        })
        .collect()
}

impl BernoulliHmm {
    /// The fixed batches of `seqs` (by length, then by index; similar
    /// lengths together, as many as [`engine::batch_size`] allows).
    pub(crate) fn plan(&self, seqs: &[Sequence]) -> Vec<Vec<usize>> {
        plan_padded(seqs, |len| engine::batch_size(self.n_states(), len))
    }
}

/// Filtered marginals of a batch of sequences of a dense model; `None` for
/// an impossible one; `log_space` gives a flagged sequence's exact ones.
pub(crate) fn filter_batch<M: Dense, S: Frames>(
    model: &M,
    seqs: &[&S],
    log_space: impl Fn(&S) -> (Mat<f64>, f64),
) -> Vec<Option<Filtered>> {
    let (n, k) = (seqs.len(), model.n_states());
    let fw = vectorised(
        #[inline(always)]
        || engine::forward(model, &engine::emissions(model, seqs), true),
    );
    (0..n)
        .map(|i| {
            let (filtered, log_likelihood) = if fw.bad[i] {
                log_space(seqs[i])
            } else {
                (fw.stack.extract(&fw.alpha, k, i, seqs[i].len()), fw.loglik[i])
            };
            (log_likelihood > f64::NEG_INFINITY).then_some(Filtered { filtered, log_likelihood })
        })
        .collect()
}

/// Posteriors of a batch of sequences of a dense model; `None` for an
/// impossible one; `log_space` gives a flagged sequence's exact smoothed
/// marginals, expected transitions and log-likelihood. Without
/// `transitions`, the expected transitions of the fast path are left empty
/// (`0 x 0`).
#[inline(always)]
pub(crate) fn posterior_batch<M: Dense, S: Frames>(
    model: &M,
    seqs: &[&S],
    transitions: bool,
    log_space: impl Fn(&S) -> (Mat<f64>, Mat<f64>, f64),
) -> Vec<Option<Posterior>> {
    let (n, k) = (seqs.len(), model.n_states());
    let em = engine::emissions(model, seqs);
    let fw = engine::forward(model, &em, false);
    // Each row's smoothed marginals and, for its own expected
    // transitions, its alpha_0..T-2 laid out K x (T-1) and G_1..T-1
    // laid out (T-1) x K (so that their product reads both column by
    // column), filled tile by tile.
    let per_row = transitions && n > 1;
    let mut smoothed: Vec<Mat<f64>> = seqs.iter().map(|s| Mat::zeros(s.len(), k)).collect();
    let inner = |s: &&S| if per_row { s.len().saturating_sub(1) } else { 0 };
    let mut a_prev: Vec<Mat<f64>> = seqs.iter().map(|s| Mat::zeros(k, inner(s))).collect();
    let mut g_next: Vec<Mat<f64>> = seqs.iter().map(|s| Mat::zeros(inner(s), k)).collect();
    let bw = engine::backward(model, &em, &fw, |tm| {
        let steps = tm.rows / n;
        for (i, seq) in seqs.iter().enumerate() {
            let last = seq.len().min(tm.first + steps);
            for j in 0..k {
                let col = j * tm.rows..(j + 1) * tm.rows;
                let (gam, gg, al) = (&tm.gamma[col.clone()], &tm.g[col.clone()], &tm.alpha[col]);
                for t in tm.first..last {
                    let r = (t - tm.first) * n + i;
                    smoothed[i][(t, j)] = gam[r];
                    if per_row && t > 0 {
                        g_next[i][(t - 1, j)] = gg[r];
                    }
                    if per_row && t + 1 < seq.len() {
                        a_prev[i][(j, t)] = al[r];
                    }
                }
            }
        }
    });
    // Plain loops: an iterator's `fold` would be compiled outside the
    // vectorised context.
    let mut out = Vec::with_capacity(n);
    for (i, (seq, smoothed)) in seqs.iter().zip(smoothed).enumerate() {
        if bw.bad[i] {
            let (smoothed, expected_transitions, log_likelihood) = log_space(seq);
            out.push((log_likelihood > f64::NEG_INFINITY).then_some(Posterior {
                smoothed,
                expected_transitions,
                log_likelihood,
            }));
            continue;
        }
        let expected_transitions = if !transitions {
            Mat::zeros(0, 0)
        } else if n == 1 {
            bw.xi.clone()
        } else {
            // sum_t alpha_t-1^T G_t for this row alone, times A
            // elementwise.
            let mut xi = Mat::zeros(k, k);
            if seq.len() > 1 {
                faer::linalg::matmul::matmul(
                    xi.as_mut(),
                    faer::Accum::Replace,
                    a_prev[i].as_ref(),
                    g_next[i].as_ref(),
                    1.0,
                    Par::Seq,
                );
            }
            engine::times_transitions(&mut xi, model);
            xi
        };
        out.push(Some(Posterior { smoothed, expected_transitions, log_likelihood: fw.loglik[i] }));
    }
    out
}

/// Runs `f` on the batches of `seqs` (in the fixed plan of
/// [`BernoulliHmm::plan`]) with parallelism `par`. `f` returns one result
/// per sequence of its batch, in batch order; they come back in the order
/// of `seqs`.
fn batched<T: Send>(
    model: &BernoulliHmm,
    seqs: &[Sequence],
    par: Par,
    f: impl Fn(&[&Sequence]) -> Vec<T> + Sync + Send,
) -> Vec<T> {
    run_batches(seqs, &model.plan(seqs), par, f)
}

/// Runs `f` on the given batches of `seqs` with parallelism `par`; results
/// come back in the order of `seqs` (every index must be in exactly one batch).
pub(crate) fn run_batches<S: Sync, T: Send>(
    seqs: &[S],
    batches: &[Vec<usize>],
    par: Par,
    f: impl Fn(&[&S]) -> Vec<T> + Sync + Send,
) -> Vec<T> {
    let results = Executor::new(par).map(batches, |idx| {
        let refs: Vec<&S> = idx.iter().map(|&i| &seqs[i]).collect();
        f(&refs)
    });
    let mut out: Vec<Option<T>> = (0..seqs.len()).map(|_| None).collect();
    for (idx, rs) in batches.iter().zip(results) {
        for (&i, r) in idx.iter().zip(rs) {
            out[i] = Some(r);
        }
    }
    // The plan holds every index once, so every slot is filled.
    out.into_iter().flatten().collect()
}

/// Every result, or [`HmmError::ImpossibleSequence`] naming the first
/// sequence without one.
pub(crate) fn possible<T>(results: Vec<Option<T>>) -> Result<Vec<T>, HmmError> {
    results.into_iter().enumerate().map(|(i, r)| r.ok_or(HmmError::ImpossibleSequence { sequence: i })).collect()
}
