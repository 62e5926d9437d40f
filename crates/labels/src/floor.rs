//! The Bayes floor: the exact predictor that knows the task and the signatures.

use hmm_core::Sequence;
use htm::{ExecChain, Task};

use crate::LabelError;

/// Most execution states the floor will lay out.
const MAX_STATES: usize = 2_000_000;

/// The best any observer can do: an exact forward filter over the task's
/// own execution states ([`htm::ExecChain`]), with the true per-leaf
/// Bernoulli signatures as emission model, predicting the behaviours of the
/// leaf `d` steps ahead. Assumes one frame per leaf execution (the paper's
/// setting), optionally after one all-zero start row.
#[derive(Debug, Clone)]
pub struct BayesFloor {
    chain: ExecChain,
    /// `ln p` and `ln (1 - p)` per leaf and feature.
    log_p: Vec<Vec<f64>>,
    log_q: Vec<Vec<f64>>,
    /// Behaviours of each leaf, one flag per behaviour.
    leaf_behaviours: Vec<Vec<bool>>,
    n_behaviours: usize,
    start_row: bool,
}

impl BayesFloor {
    /// A floor for `task`, with `signatures[leaf]` the true signature of
    /// each leaf (indexed by [`htm::LeafId`]) and the behaviours to predict.
    ///
    /// # Errors
    /// [`LabelError::Floor`] for missing or unequal signatures or too many
    /// execution states, [`LabelError::NoBehaviours`].
    pub fn new(task: &Task, signatures: &[&[f64]], behaviours: &[String], start_row: bool) -> Result<Self, LabelError> {
        if behaviours.is_empty() {
            return Err(LabelError::NoBehaviours);
        }
        if signatures.len() != task.n_leaves() {
            return Err(LabelError::Floor(format!("{} signatures for {} leaves", signatures.len(), task.n_leaves())));
        }
        let f = signatures.first().map_or(0, |s| s.len());
        if f == 0 || signatures.iter().any(|s| s.len() != f) {
            return Err(LabelError::Floor("signatures must be non-empty and of equal length".into()));
        }
        let chain = task.execution_chain(MAX_STATES).map_err(|e| LabelError::Floor(e.to_string()))?;
        let leaf_behaviours =
            task.leaves().iter().map(|l| behaviours.iter().map(|b| l.behaviours.contains(b)).collect()).collect();
        Ok(Self {
            chain,
            log_p: signatures.iter().map(|s| s.iter().map(|p| p.ln()).collect()).collect(),
            log_q: signatures.iter().map(|s| s.iter().map(|p| (-p).ln_1p()).collect()).collect(),
            leaf_behaviours,
            n_behaviours: behaviours.len(),
            start_row,
        })
    }

    /// Number of execution states of the task.
    #[must_use]
    pub fn n_states(&self) -> usize {
        self.chain.len()
    }

    /// Row `r` is `P(u at step r + delay | y_0..r)`, for `r = 0 .. T - delay`,
    /// exactly as [`crate::BehaviourModel::predict`] lays out its rows.
    ///
    /// # Errors
    /// [`LabelError::Floor`] when the frames have another feature count than
    /// the signatures.
    pub fn predict(&self, seq: &Sequence, delay: usize) -> Result<Vec<Vec<f64>>, LabelError> {
        let f = self.log_p[0].len();
        if seq.n_features() != f {
            return Err(LabelError::Floor(format!("frames have {} features, signatures {f}", seq.n_features())));
        }
        let n = self.chain.len();
        let mut belief = vec![0.0; n];
        belief[0] = 1.0;
        let mut out = Vec::new();
        let mut loglik = vec![0.0; self.log_p.len()];
        // Posterior of the leaf that emitted the current frame (for delay 0).
        let mut current = vec![0.0; self.log_p.len()];
        for t in 0..seq.len() {
            if !(self.start_row && t == 0) {
                self.observe(&mut belief, seq.frame(t), &mut loglik, &mut current);
            }
            if t + delay < seq.len() {
                out.push(if delay == 0 {
                    self.leaf_behaviours_of(&current)
                } else {
                    self.behaviours_ahead(&belief, delay)
                });
            }
        }
        Ok(out)
    }

    fn leaf_behaviours_of(&self, leaf_probs: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.n_behaviours];
        for (l, &p) in leaf_probs.iter().enumerate() {
            for (o, &on) in out.iter_mut().zip(&self.leaf_behaviours[l]) {
                if on {
                    *o += p;
                }
            }
        }
        out.iter_mut().for_each(|v| *v = v.clamp(0.0, 1.0));
        out
    }

    fn observe(&self, belief: &mut Vec<f64>, frame: &[u8], loglik: &mut [f64], current: &mut [f64]) {
        for (l, ll) in loglik.iter_mut().enumerate() {
            *ll =
                frame.iter().enumerate().map(|(j, &y)| if y == 1 { self.log_p[l][j] } else { self.log_q[l][j] }).sum();
        }
        let m = loglik.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let like: Vec<f64> = loglik.iter().map(|&v| (v - m).exp()).collect();
        let mut next = vec![0.0; belief.len()];
        current.fill(0.0);
        for (s, &b) in belief.iter().enumerate() {
            if b > 0.0 {
                for e in &self.chain.next[s] {
                    let w = b * e.probability * like[e.leaf];
                    next[e.to] += w;
                    current[e.leaf] += w;
                }
            }
        }
        let z: f64 = next.iter().sum();
        if z > 0.0 && z.is_finite() {
            next.iter_mut().for_each(|v| *v /= z);
            current.iter_mut().for_each(|v| *v /= z);
            *belief = next;
        } else {
            // The frame is impossible under every continuation (only with
            // exact 0/1 signatures): carry the prior forward instead.
            let prior = self.step(belief);
            let z: f64 = prior.iter().sum();
            if z > 0.0 {
                *belief = prior.into_iter().map(|v| v / z).collect();
            }
        }
    }

    fn step(&self, belief: &[f64]) -> Vec<f64> {
        let mut next = vec![0.0; belief.len()];
        for (s, &b) in belief.iter().enumerate() {
            if b > 0.0 {
                for e in &self.chain.next[s] {
                    next[e.to] += b * e.probability;
                }
            }
        }
        next
    }

    fn behaviours_ahead(&self, belief: &[f64], delay: usize) -> Vec<f64> {
        let mut q = belief.to_vec();
        for _ in 1..delay {
            q = self.step(&q);
        }
        let mut out = vec![0.0; self.n_behaviours];
        for (s, &b) in q.iter().enumerate() {
            if b > 0.0 {
                for e in &self.chain.next[s] {
                    for (o, &on) in out.iter_mut().zip(&self.leaf_behaviours[e.leaf]) {
                        if on {
                            *o += b * e.probability;
                        }
                    }
                }
            }
        }
        out.iter_mut().for_each(|v| *v = v.clamp(0.0, 1.0));
        out
    }
}
