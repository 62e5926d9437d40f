//! The Bayes floor: the exact predictor that knows the task and the signatures.

use hmm_core::Sequence;
use htm::{LeafId, Task};
use obsgen::{Duration, ObsConfig};

use crate::LabelError;

/// Most states the floor will lay out.
const MAX_STATES: usize = 2_000_000;

/// The best any observer can do: an exact forward filter over the task's
/// own states, with the true per-leaf Bernoulli signatures as emission
/// model, predicting the behaviours of the frame `d` steps ahead (the
/// leaves' own and the task's rules: a state knows the leaves done before
/// its leaf, so "the first of these leaves" and "the last leaf" are exact).
///
/// Its states are the task's execution states ([`htm::ExecChain`]) paired
/// with the leaf being executed and, for leaves that last several frames,
/// the number of frames the leaf has emitted so far: with that counter the
/// filter is exact for every [`obsgen::Duration`], `Fixed` and `Uniform`
/// by tracking the count up to the longest duration (a leaf in its `c`-th
/// frame ends with hazard `P(D = c) / P(D >= c)`), `Geometric` by its
/// memorylessness (one state per leaf, ending with probability `1 / mean`
/// each frame). The optional all-zero start row is the paper's.
///
/// Predictions are conditioned on the frame predicted being part of the
/// trajectory (mass of trajectories that end before it is left out), as
/// the errors are only counted on frames that exist. For the paper's
/// setting (one frame per leaf, every trajectory of the same length) this
/// makes no difference.
#[derive(Debug, Clone)]
pub struct BayesFloor {
    /// Execution states of the task (for reporting).
    n_chain: usize,
    /// Transitions between the floor's states, CSR; state 0 is "before the
    /// first leaf" (it emits the start row, if any).
    row_ptr: Vec<usize>,
    dest: Vec<usize>,
    prob: Vec<f64>,
    /// The leaf each state emits (`None` for state 0).
    leaf: Vec<Option<LeafId>>,
    /// `ln p` and `ln (1 - p)` per leaf and feature.
    log_p: Vec<Vec<f64>>,
    log_q: Vec<Vec<f64>>,
    /// The behaviours due in each (execution state, leaf) pair, one flag
    /// per behaviour (rules included: a pair knows the leaves done before).
    pair_behaviours: Vec<Vec<bool>>,
    /// The pair of each state (`None` for state 0).
    pair: Vec<Option<usize>>,
    n_behaviours: usize,
    start_row: bool,
}

/// `h(c) = P(D = c | D >= c)` for `c = 1 ..= longest`, or the one
/// memoryless hazard of a geometric duration.
fn hazards(d: &Duration) -> Result<Vec<f64>, LabelError> {
    d.validate().map_err(|e| LabelError::Floor(e.to_string()))?;
    if let Duration::Geometric { mean } = *d {
        return Ok(vec![1.0 / mean]);
    }
    let Some(longest) = d.longest() else {
        return Err(LabelError::Floor(format!("duration {d:?} is not supported")));
    };
    let mut survive = 1.0;
    let mut out = Vec::with_capacity(longest);
    for c in 1..=longest {
        let p = d.probability(c);
        out.push(if c == longest || survive <= 0.0 { 1.0 } else { (p / survive).clamp(0.0, 1.0) });
        survive -= p;
    }
    Ok(out)
}

impl BayesFloor {
    /// A floor for `task` observed as `obs` says (start row, durations),
    /// with `signatures[leaf]` the true signature of each leaf (indexed by
    /// [`htm::LeafId`]) and the behaviours to predict.
    ///
    /// # Errors
    /// [`LabelError::Floor`] for missing or unequal signatures, an invalid
    /// duration or too many states, [`LabelError::NoBehaviours`].
    pub fn new(task: &Task, signatures: &[&[f64]], behaviours: &[String], obs: &ObsConfig) -> Result<Self, LabelError> {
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
        let h = hazards(&obs.duration)?;
        let geometric = matches!(obs.duration, Duration::Geometric { .. });
        let counters = if geometric { 1 } else { h.len() };
        let chain = task.execution_chain(MAX_STATES).map_err(|e| LabelError::Floor(e.to_string()))?;
        // Pair states (execution state after the leaf, the leaf) are the
        // chain's edges; pair `p` in its `c`-th frame is floor state
        // `1 + p * counters + (c - 1)`.
        let (first_pair, pairs) = chain.flat_edges();
        let n = 1 + pairs.len() * counters;
        if n > MAX_STATES {
            return Err(LabelError::Floor(format!("{n} states, more than the limit of {MAX_STATES}")));
        }
        let state = |p: usize, c: usize| 1 + p * counters + c;
        // The pairs that can follow a leaf that ends in execution state `s`.
        let after = |s: usize| first_pair[s]..first_pair[s + 1];
        let mut row_ptr = vec![0];
        let mut dest = Vec::new();
        let mut prob = Vec::new();
        let mut leaf = vec![None];
        let mut pair = vec![None];
        for p in after(0) {
            dest.push(state(p, 0));
            prob.push(pairs[p].probability);
        }
        row_ptr.push(dest.len());
        for (p, e) in pairs.iter().enumerate() {
            for (c, &hz) in h.iter().enumerate().take(counters) {
                if hz < 1.0 {
                    dest.push(state(p, if geometric { 0 } else { c + 1 }));
                    prob.push(1.0 - hz);
                }
                if hz > 0.0 {
                    for q in after(e.to) {
                        dest.push(state(q, 0));
                        prob.push(hz * pairs[q].probability);
                    }
                }
                row_ptr.push(dest.len());
                leaf.push(Some(e.leaf));
                pair.push(Some(p));
            }
        }
        // The leaves done before pair `p`: those of the chain state it leaves.
        let mut pair_behaviours = vec![Vec::new(); pairs.len()];
        for s in 0..chain.len() {
            for p in after(s) {
                let due = task.behaviours_of_step(&chain.states[s], pairs[p].leaf);
                pair_behaviours[p] = behaviours.iter().map(|b| due.contains(&b.as_str())).collect();
            }
        }
        Ok(Self {
            n_chain: chain.len(),
            row_ptr,
            dest,
            prob,
            leaf,
            log_p: signatures.iter().map(|s| s.iter().map(|p| p.ln()).collect()).collect(),
            log_q: signatures.iter().map(|s| s.iter().map(|p| (-p).ln_1p()).collect()).collect(),
            pair_behaviours,
            pair,
            n_behaviours: behaviours.len(),
            start_row: obs.start_row,
        })
    }

    /// Number of execution states of the task.
    #[must_use]
    pub fn n_states(&self) -> usize {
        self.n_chain
    }

    /// Number of states the filter runs over (execution state, leaf and
    /// frame count, plus the state before the first leaf).
    #[must_use]
    pub fn n_filter_states(&self) -> usize {
        self.leaf.len()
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
        let mut belief = vec![0.0; self.leaf.len()];
        belief[0] = 1.0;
        let mut out = Vec::new();
        let mut like = vec![0.0; self.log_p.len()];
        for t in 0..seq.len() {
            if !(self.start_row && t == 0) {
                self.observe(&mut belief, seq.frame(t), &mut like);
            }
            if t + delay < seq.len() {
                out.push(self.behaviours_ahead(&belief, delay));
            }
        }
        Ok(out)
    }

    /// One filter step: transition, then the evidence of `frame`.
    fn observe(&self, belief: &mut Vec<f64>, frame: &[u8], like: &mut [f64]) {
        for (l, lk) in like.iter_mut().enumerate() {
            *lk =
                frame.iter().enumerate().map(|(j, &y)| if y == 1 { self.log_p[l][j] } else { self.log_q[l][j] }).sum();
        }
        let m = like.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        like.iter_mut().for_each(|v| *v = (*v - m).exp());
        let prior = self.step(belief);
        let mut next: Vec<f64> = prior.iter().zip(&self.leaf).map(|(&p, l)| l.map_or(0.0, |l| p * like[l])).collect();
        let z: f64 = next.iter().sum();
        if z > 0.0 && z.is_finite() {
            next.iter_mut().for_each(|v| *v /= z);
            *belief = next;
        } else {
            // The frame is impossible under every continuation (only with
            // exact 0/1 signatures): carry the prior forward instead.
            let z: f64 = prior.iter().sum();
            if z > 0.0 {
                *belief = prior.into_iter().map(|v| v / z).collect();
            }
        }
    }

    /// The state distribution one step later (mass of trajectories that
    /// end is lost).
    fn step(&self, belief: &[f64]) -> Vec<f64> {
        let mut next = vec![0.0; belief.len()];
        for (s, &b) in belief.iter().enumerate() {
            if b > 0.0 {
                for e in self.row_ptr[s]..self.row_ptr[s + 1] {
                    next[self.dest[e]] += b * self.prob[e];
                }
            }
        }
        next
    }

    /// `P(u at t + delay | y_0..t, the trajectory lasts that long)`.
    fn behaviours_ahead(&self, belief: &[f64], delay: usize) -> Vec<f64> {
        let mut q = belief.to_vec();
        for _ in 0..delay {
            q = self.step(&q);
        }
        let mut out = vec![0.0; self.n_behaviours];
        let mut total = 0.0;
        for (&b, p) in q.iter().zip(&self.pair) {
            if b > 0.0
                && let Some(p) = p
            {
                total += b;
                for (o, &on) in out.iter_mut().zip(&self.pair_behaviours[*p]) {
                    if on {
                        *o += b;
                    }
                }
            }
        }
        if total > 0.0 {
            out.iter_mut().for_each(|v| *v = (*v / total).clamp(0.0, 1.0));
        }
        out
    }
}
