//! The Bayes floor: the exact predictor that knows the task, the signatures,
//! the durations and how the person deviates.

use hmm_core::{Recording, Sequence};
use htm::Task;
use obsgen::Features;
use obsgen::{Duration, IDLE_PROBABILITY, ObsConfig};

use crate::{Horizon, LabelError};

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
/// With [`obsgen::Deviations`] (module `obsgen::deviation`), the states are
/// augmented with what kind of step is under way, each with its own frame
/// counter: a step of the tree; a repeat of the step just done; a pause or a
/// foreign action after a step (by the execution state they return to); the
/// first or second step of a swapped pair (by the two tree edges it
/// exchanges, so each knows the leaves done before it). Between two actions
/// the filter passes through one silent state per execution state, "the
/// next step begins here", from which a step is skipped (to the next
/// execution state's silent state), swapped with the one after it, or done;
/// so any number of consecutive skips is exact. The end of a step draws its
/// insertion (pause, repeat, foreign) with its probability given that the
/// step was done, which is why a swap drawn at the last step, no deviation,
/// is exact too.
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
    /// States that emit frames (`0 .. n_emitting`); the silent states after
    /// them, in an order in which every silent edge goes forward.
    n_emitting: usize,
    /// Transitions of every state, CSR; state 0 is "before the first leaf"
    /// (it emits the start row, if any).
    row_ptr: Vec<usize>,
    dest: Vec<usize>,
    prob: Vec<f64>,
    /// The emission row of each emitting state (index into `log_p`), `None`
    /// for state 0.
    emits: Vec<Option<usize>>,
    /// `ln p` and `ln (1 - p)` per emission row (the leaves, then the idle
    /// and the foreign rows) and feature.
    log_p: Vec<Vec<f64>>,
    log_q: Vec<Vec<f64>>,
    /// The signature of each emission row (the Gaussian means).
    means: Vec<Vec<f64>>,
    /// What the frames are (obsgen's `sensor`): binary or Gaussian.
    features: Features,
    /// The label rows of the states, one flag per behaviour.
    label_rows: Vec<Vec<bool>>,
    /// What each emitting state is due: `Some(row)` of `label_rows`, or
    /// `None` for state 0 (not a frame of the trajectory). Pauses and
    /// foreign actions point at the empty row.
    labels: Vec<Option<usize>>,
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

/// The floor's states and edges while they are laid out.
struct Layout {
    rows: Vec<Vec<(usize, f64)>>,
    emits: Vec<Option<usize>>,
    labels: Vec<Option<usize>>,
}

impl Layout {
    /// Adds an action: `counters` emitting states (one with a geometric
    /// duration) of emission row `emit` and label row `label`; returns the
    /// first. Their edges are filled by [`Layout::finish_action`].
    fn action(&mut self, counters: usize, emit: usize, label: usize) -> usize {
        let first = self.rows.len();
        for _ in 0..counters {
            self.rows.push(Vec::new());
            self.emits.push(Some(emit));
            self.labels.push(Some(label));
        }
        first
    }

    /// The edges of the action at `first`: in its `c`-th frame it goes on
    /// with `1 - h(c)` (to the next counter, or itself when geometric) and
    /// ends with `h(c)`, then goes where `end` says.
    fn finish_action(&mut self, first: usize, h: &[f64], geometric: bool, end: &[(usize, f64)]) {
        let counters = if geometric { 1 } else { h.len() };
        for (c, &hz) in h.iter().enumerate().take(counters) {
            let row = &mut self.rows[first + c];
            if hz < 1.0 {
                row.push((first + if geometric { 0 } else { c + 1 }, 1.0 - hz));
            }
            if hz > 0.0 {
                row.extend(end.iter().map(|&(d, p)| (d, hz * p)));
            }
        }
    }
}

impl BayesFloor {
    /// A floor for `task` observed as `obs` says (start row, durations,
    /// deviations), with `signatures[leaf]` the true signature of each leaf
    /// (indexed by [`htm::LeafId`]) and the behaviours to predict.
    ///
    /// # Errors
    /// [`LabelError::Floor`] for missing or unequal signatures, an invalid
    /// duration or deviation rate, or too many states,
    /// [`LabelError::NoBehaviours`].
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
        obs.deviations.validate().map_err(|e| LabelError::Floor(e.to_string()))?;
        let h = hazards(&obs.duration)?;
        let geometric = matches!(obs.duration, Duration::Geometric { .. });
        let counters = if geometric { 1 } else { h.len() };
        let chain = task.execution_chain(MAX_STATES).map_err(|e| LabelError::Floor(e.to_string()))?;
        let (first_pair, pairs) = chain.flat_edges();
        let flags = |due: Vec<&str>| -> Vec<bool> { behaviours.iter().map(|b| due.contains(&b.as_str())).collect() };
        // The label row of pair `p`: the behaviours of its leaf after the
        // leaves done in the chain state it leaves.
        let mut label_rows = vec![Vec::new(); pairs.len()];
        for s in 0..chain.len() {
            for p in first_pair[s]..first_pair[s + 1] {
                label_rows[p] = flags(task.behaviours_of_step(&chain.states[s], pairs[p].leaf));
            }
        }
        let n_leaves = task.n_leaves();
        let mut rows_p: Vec<&[f64]> = signatures.to_vec();
        let idle = vec![IDLE_PROBABILITY; f];
        let noise = obs.features.foreign_row(f);
        if !obs.deviations.is_none() {
            // Pauses and foreign actions (so that a strict floor computes
            // exactly what it always has).
            rows_p.push(&idle);
            rows_p.push(&noise);
        }
        obs.features.validate_for(f).map_err(|e| LabelError::Floor(e.to_string()))?;
        let means = rows_p.iter().map(|s| s.to_vec()).collect();
        let log_p = rows_p.iter().map(|s| s.iter().map(|p| p.ln()).collect()).collect();
        let log_q = rows_p.iter().map(|s| s.iter().map(|p| (-p).ln_1p()).collect()).collect();
        let mut lay = Layout { rows: vec![Vec::new()], emits: vec![None], labels: vec![None] };
        let after = |s: usize| first_pair[s]..first_pair[s + 1];
        let dev = obs.deviations;
        let n_emitting;
        if dev.is_none() {
            // The task's own states, edges straight from one leaf to the next.
            let step: Vec<usize> = pairs.iter().enumerate().map(|(p, e)| lay.action(counters, e.leaf, p)).collect();
            lay.rows[0] = after(0).map(|q| (step[q], pairs[q].probability)).collect();
            for (p, e) in pairs.iter().enumerate() {
                let end: Vec<(usize, f64)> = after(e.to).map(|q| (step[q], pairs[q].probability)).collect();
                lay.finish_action(step[p], &h, geometric, &end);
            }
            n_emitting = lay.rows.len();
        } else {
            let empty = label_rows.len();
            label_rows.push(vec![false; behaviours.len()]);
            let final_state = |s: usize| first_pair[s] == first_pair[s + 1];
            let (idle_row, noise_row) = (n_leaves, n_leaves + 1);
            let step: Vec<usize> = pairs.iter().enumerate().map(|(p, e)| lay.action(counters, e.leaf, p)).collect();
            let repeat: Vec<Option<usize>> = pairs
                .iter()
                .enumerate()
                .map(|(p, e)| (dev.repeat > 0.0).then(|| lay.action(counters, e.leaf, p)))
                .collect();
            let pause: Vec<Option<usize>> =
                (0..chain.len()).map(|_| (dev.pause > 0.0).then(|| lay.action(counters, idle_row, empty))).collect();
            let foreign: Vec<Option<usize>> =
                (0..chain.len()).map(|_| (dev.foreign > 0.0).then(|| lay.action(counters, noise_row, empty))).collect();
            // Swapped pairs: the tree's edges p (leaf a) then q (leaf b), done b then a.
            let mut swaps = Vec::new();
            if dev.swap > 0.0 {
                for (p, e) in pairs.iter().enumerate() {
                    for q in after(e.to) {
                        let before = &chain.states[chain_state_of(&first_pair, p)];
                        let b = pairs[q].leaf;
                        label_rows.push(flags(task.behaviours_of_step(before, b)));
                        let first = lay.action(counters, b, label_rows.len() - 1);
                        label_rows.push(flags(task.behaviours_of_step(&task.advance(before, b), e.leaf)));
                        let second = lay.action(counters, e.leaf, label_rows.len() - 1);
                        swaps.push((p, q, first, second));
                    }
                }
            }
            n_emitting = lay.rows.len();
            // One silent state per execution state, in breadth-first (so
            // topological) order: "the next step begins here".
            let begin: Vec<usize> = (0..chain.len()).map(|s| n_emitting + s).collect();
            lay.rows.extend((0..chain.len()).map(|_| Vec::new()));
            lay.rows[0] = vec![(begin[0], 1.0)];
            // The probability that a step of pair p is done in the tree's order.
            let done = |p: usize| 1.0 - dev.skip - if final_state(pairs[p].to) { 0.0 } else { dev.swap };
            let mut swap_of = vec![Vec::new(); pairs.len()];
            for &(p, q, first, second) in &swaps {
                swap_of[p].push((q, first));
                lay.finish_action(first, &h, geometric, &[(second, 1.0)]);
                lay.finish_action(second, &h, geometric, &[(begin[pairs[q].to], 1.0)]);
            }
            for (p, e) in pairs.iter().enumerate() {
                let to = e.to;
                let d = done(p);
                let share = |r: f64| if d > 0.0 { r / d } else { 0.0 };
                let mut end = vec![(begin[to], 1.0 - share(dev.pause) - share(dev.repeat) - share(dev.foreign))];
                if let Some(r) = repeat[p] {
                    end.push((r, share(dev.repeat)));
                    lay.finish_action(r, &h, geometric, &[(begin[to], 1.0)]);
                }
                if let Some(x) = pause[to] {
                    end.push((x, share(dev.pause)));
                }
                if let Some(x) = foreign[to] {
                    end.push((x, share(dev.foreign)));
                }
                lay.finish_action(step[p], &h, geometric, &end);
            }
            for s in 0..chain.len() {
                for x in [pause[s], foreign[s]].into_iter().flatten() {
                    lay.finish_action(x, &h, geometric, &[(begin[s], 1.0)]);
                }
                let mut row = Vec::new();
                for p in after(s) {
                    let pr = pairs[p].probability;
                    row.push((step[p], pr * done(p)));
                    if dev.skip > 0.0 {
                        row.push((begin[pairs[p].to], pr * dev.skip));
                    }
                    for &(q, first) in &swap_of[p] {
                        row.push((first, pr * dev.swap * pairs[q].probability));
                    }
                }
                lay.rows[begin[s]] = row;
            }
        }
        let n = lay.rows.len();
        if n > MAX_STATES {
            return Err(LabelError::Floor(format!("{n} states, more than the limit of {MAX_STATES}")));
        }
        let mut row_ptr = vec![0];
        let (mut dest, mut prob) = (Vec::new(), Vec::new());
        for row in lay.rows {
            for (d, p) in row {
                dest.push(d);
                prob.push(p);
            }
            row_ptr.push(dest.len());
        }
        lay.emits.truncate(n_emitting);
        lay.labels.truncate(n_emitting);
        Ok(Self {
            n_chain: chain.len(),
            n_emitting,
            row_ptr,
            dest,
            prob,
            emits: lay.emits,
            log_p,
            log_q,
            means,
            features: obs.features.clone(),
            label_rows,
            labels: lay.labels,
            n_behaviours: behaviours.len(),
            start_row: obs.start_row,
        })
    }

    /// Number of execution states of the task.
    #[must_use]
    pub fn n_states(&self) -> usize {
        self.n_chain
    }

    /// Number of states the filter runs over (execution state, leaf, kind of
    /// step and frame count, plus the state before the first leaf; silent
    /// states not counted).
    #[must_use]
    pub fn n_filter_states(&self) -> usize {
        self.n_emitting
    }

    /// Row `r` is `P(u at step r + delay | y_0..r)`, for `r = 0 .. T - delay`,
    /// exactly as [`crate::BehaviourModel::predict`] lays out its rows.
    ///
    /// # Errors
    /// [`LabelError::Floor`] when the frames have another feature count than
    /// the signatures.
    pub fn predict(&self, seq: &Sequence, delay: usize) -> Result<Vec<Vec<f64>>, LabelError> {
        self.binary_frames()?;
        self.rows(
            seq.n_features(),
            seq.len(),
            seq.len().saturating_sub(delay),
            |b| self.behaviours_ahead(b, delay),
            |t, like| {
                self.binary_likelihoods(seq.frame(t), like);
            },
        )
    }

    /// [`BayesFloor::predict`] on frames as the sensors give them (obsgen's
    /// `Trajectory::values`: binary or Gaussian features, `NaN` where one is
    /// lost, marginalised exactly: losses do not depend on the task).
    ///
    /// # Errors
    /// As [`BayesFloor::predict`].
    pub fn predict_recording(&self, rec: &Recording, delay: usize) -> Result<Vec<Vec<f64>>, LabelError> {
        self.check_values(rec)?;
        let n = rec.len().saturating_sub(delay);
        self.rows(
            rec.n_features(),
            rec.len(),
            n,
            |b| self.behaviours_ahead(b, delay),
            |t, like| {
                self.value_likelihoods(rec.frame(t), like);
            },
        )
    }

    /// [`BayesFloor::predict_within`] on frames as the sensors give them.
    ///
    /// # Errors
    /// As [`BayesFloor::predict`].
    pub fn predict_within_recording(&self, rec: &Recording, horizon: &Horizon) -> Result<Vec<Vec<f64>>, LabelError> {
        self.check_values(rec)?;
        self.rows(
            rec.n_features(),
            rec.len(),
            rec.len().saturating_sub(1),
            |b| horizon.probabilities(b),
            |t, like| {
                self.value_likelihoods(rec.frame(t), like);
            },
        )
    }

    /// Binary features take 0, 1 or `NaN` only; categorical ones a symbol
    /// `0, 1, ..` below their count, Poisson ones a count, or `NaN`.
    fn check_values(&self, rec: &Recording) -> Result<(), LabelError> {
        // Feature `j`'s values: below `top`, and what they must be.
        let kind = |j: usize| match *self.features.family(j) {
            Features::Binary => Some((2, "binary features are 0, 1 or NaN".to_owned())),
            Features::Categorical { symbols, .. } => {
                Some((symbols, format!("categorical features are symbols 0 to {} or NaN", symbols - 1)))
            }
            Features::Poisson { .. } => {
                Some((usize::MAX, "Poisson features are counts 0, 1, 2, ... or NaN".to_owned()))
            }
            _ => None,
        };
        let kinds: Vec<_> = (0..rec.n_features()).map(kind).collect();
        let ok = |v: f64, top: usize| v.is_nan() || (v >= 0.0 && v.fract() == 0.0 && v < top as f64);
        for t in 0..rec.len() {
            for (j, &v) in rec.frame(t).iter().enumerate() {
                if let Some((top, what)) = &kinds[j]
                    && !ok(v, *top)
                {
                    return Err(LabelError::Floor(format!("frame {t}, feature {j} = {v}; {what}")));
                }
            }
        }
        Ok(())
    }

    fn binary_frames(&self) -> Result<(), LabelError> {
        if self.features.is_binary() {
            Ok(())
        } else {
            Err(LabelError::Floor("the floor's features are not binary: use predict_recording".into()))
        }
    }

    /// `ln P(frame | row)` of every emission row, for 0/1 frames.
    fn binary_likelihoods(&self, frame: &[u8], like: &mut [f64]) {
        for (l, lk) in like.iter_mut().enumerate() {
            *lk =
                frame.iter().enumerate().map(|(j, &y)| if y == 1 { self.log_p[l][j] } else { self.log_q[l][j] }).sum();
        }
    }

    /// `ln P(observed features | row)` of every emission row, up to a term
    /// every row shares, the lost (`NaN`) features left out.
    fn value_likelihoods(&self, frame: &[f64], like: &mut [f64]) {
        for (l, lk) in like.iter_mut().enumerate() {
            *lk = frame
                .iter()
                .enumerate()
                .filter(|(_, y)| !y.is_nan())
                .map(|(j, &y)| match self.features.family(j) {
                    Features::Binary if y == 1.0 => self.log_p[l][j],
                    Features::Binary => self.log_q[l][j],
                    other => other.log_likelihood(j, self.means[l][j], y),
                })
                .sum();
        }
    }

    /// `row(belief after frame t)` for `t = 0 .. n`, the exact filter run
    /// over `len` frames, `frame(t, like)` giving each frame's
    /// log-likelihood per emission row.
    fn rows(
        &self,
        n_features: usize,
        len: usize,
        n: usize,
        row: impl Fn(&[f64]) -> Vec<f64>,
        frame: impl Fn(usize, &mut [f64]),
    ) -> Result<Vec<Vec<f64>>, LabelError> {
        let f = self.log_p[0].len();
        if n_features != f {
            return Err(LabelError::Floor(format!("frames have {n_features} features, signatures {f}")));
        }
        let mut belief = vec![0.0; self.n_emitting];
        belief[0] = 1.0;
        let mut out = Vec::with_capacity(n);
        let mut like = vec![0.0; self.log_p.len()];
        for t in 0..len {
            if !(self.start_row && t == 0) {
                frame(t, &mut like);
                self.observe(&mut belief, &mut like);
            }
            if t < n {
                out.push(row(&belief));
            }
        }
        Ok(out)
    }

    /// The table of a prediction horizon of `frames` frames
    /// ([`Horizon`]): the behaviours due at any of the next `frames`
    /// frames (frames past the end of the trajectory are due nothing).
    #[must_use]
    pub fn horizon(&self, frames: usize) -> Horizon {
        let due = |i: usize, u: usize| self.labels[i].map_or(0.0, |r| f64::from(u8::from(self.label_rows[r][u])));
        // A trajectory that ends leaves the floor's states (its mass goes
        // nowhere); what would have come after it is due nothing, so each
        // state's chance of ending next counts as "none due" from then on.
        let goes_on = self.expect_next(&vec![1.0; self.n_emitting]);
        Horizon::new(frames, self.n_emitting, self.n_behaviours, due, |v| {
            self.expect_next(v).iter().zip(&goes_on).map(|(x, g)| x + (1.0 - g).max(0.0)).collect()
        })
    }

    /// Row `t` is `P(u due at one of frames t + 1 ..= t + h | y_0..t)`, for
    /// every frame but the last, `h` the horizon's frames.
    ///
    /// # Errors
    /// As [`BayesFloor::predict`].
    pub fn predict_within(&self, seq: &Sequence, horizon: &Horizon) -> Result<Vec<Vec<f64>>, LabelError> {
        self.binary_frames()?;
        self.rows(
            seq.n_features(),
            seq.len(),
            seq.len().saturating_sub(1),
            |b| horizon.probabilities(b),
            |t, like| {
                self.binary_likelihoods(seq.frame(t), like);
            },
        )
    }

    /// `E[v(x_t+1) | x_t = i]` for every emitting state (the silent states
    /// between frames passed through; their edges go to higher indices).
    fn expect_next(&self, v: &[f64]) -> Vec<f64> {
        let n = self.row_ptr.len() - 1;
        let mut val = vec![0.0; n];
        let pull = |val: &[f64], s: usize| -> f64 {
            (self.row_ptr[s]..self.row_ptr[s + 1])
                .map(|e| {
                    let j = self.dest[e];
                    self.prob[e] * if j < self.n_emitting { v[j] } else { val[j] }
                })
                .sum()
        };
        for s in (self.n_emitting..n).rev() {
            val[s] = pull(&val, s);
        }
        (0..self.n_emitting).map(|s| pull(&val, s)).collect()
    }

    /// One filter step: transition, then the evidence `like` (the frame's
    /// log-likelihood per emission row).
    fn observe(&self, belief: &mut Vec<f64>, like: &mut [f64]) {
        let m = like.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        like.iter_mut().for_each(|v| *v = (*v - m).exp());
        let prior = self.step(belief);
        let mut next: Vec<f64> = prior.iter().zip(&self.emits).map(|(&p, e)| e.map_or(0.0, |e| p * like[e])).collect();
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

    /// The distribution over the emitting states one frame later (mass of
    /// trajectories that end is lost), passing through the silent states.
    fn step(&self, belief: &[f64]) -> Vec<f64> {
        let n = self.row_ptr.len() - 1;
        let mut next = vec![0.0; n];
        for (s, &b) in belief.iter().enumerate() {
            if b > 0.0 {
                for e in self.row_ptr[s]..self.row_ptr[s + 1] {
                    next[self.dest[e]] += b * self.prob[e];
                }
            }
        }
        for s in self.n_emitting..n {
            let b = next[s];
            if b > 0.0 {
                for e in self.row_ptr[s]..self.row_ptr[s + 1] {
                    next[self.dest[e]] += b * self.prob[e];
                }
            }
        }
        next.truncate(self.n_emitting);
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
        for (&b, row) in q.iter().zip(&self.labels) {
            if b > 0.0
                && let Some(row) = row
            {
                total += b;
                for (o, &on) in out.iter_mut().zip(&self.label_rows[*row]) {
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

/// The chain state that pair `p` leaves (`first_pair` as
/// [`htm::ExecChain::flat_edges`] gives it).
fn chain_state_of(first_pair: &[usize], p: usize) -> usize {
    first_pair.partition_point(|&f| f <= p) - 1
}
