//! The robust task-structured HMM: the task's own states, and states for
//! people who deviate from it (pauses, repeats, foreign actions, skipped and
//! swapped steps), with the rates of each learned by EM and tied across the
//! whole task.
//!
//! # Layout
//! Emitting states, in this order: the start row (if any); every pair `p`
//! of the task (execution state and leaf, [`TaskStates`]) with its `D`
//! duration states (one with one frame per leaf); after each pair a repeat
//! of its leaf, a pause and a foreign action, one state each with a
//! self-transition (a geometric length); for each pair `p` and each pair `q`
//! that can follow it, the swapped steps "`q`, then `p`"; an end state after
//! the task. Then one silent state per execution state `x`, "the next step
//! begins in `x`", from which a step is done (`done`), skipped (`skip`: to
//! the silent state of the execution state after it), or swapped with the
//! one after it (`swap`), each times the tree's probability of the step. A
//! step that ends goes on (`none`) to its execution state's silent state,
//! or first through a repeat, a pause or a foreign action (`pause`,
//! `repeat`, `foreign`, given that the step was done).
//!
//! # Parameters
//! Every transition is a product of the tree's probabilities and these
//! categorical parameters (`hmm_core::sparse::TransitionLearning::Parametric`,
//! an exact EM), tied across the task so that they describe the person and
//! the sensors and transfer with the leaves: the step decision (done,
//! skip, swap), the insertion after a step (none, pause, repeat, foreign),
//! the stay of each insertion, of swapped steps (with durations), and each
//! leaf's continuation at each frame count (with durations). A swap drawn
//! where no step follows is a step done. The pause row (also the end
//! state's) is learned; the foreign row is fixed at 1/2 per feature, a
//! background model that explains any frame a little. With Gaussian
//! signatures the pause row has a mean and a variance per feature (both
//! learned) and the foreign row is the training data's marginal, each
//! feature's mean and variance over all its values ([`GaussianRows`]);
//! with categorical signatures the pause row is a distribution over each
//! feature's symbols (learned) and the foreign row is uniform over them
//! (as the Bernoulli background's 1/2 is over 0 and 1); with Poisson ones
//! the pause row is a rate per feature (learned) and the foreign row the
//! training data's mean count per feature (`foreign_rates`, fixed).

use hmm_core::sparse::{EdgeTerm, ParametricEdges};
use hmm_core::{Mat, SparseHmm};

use crate::family::{self, Feature};
use crate::{DurationKind, LeafParams, TaskHmmError, TaskStates};

/// The probability of each feature in a foreign frame (the background row).
pub const FOREIGN_PROBABILITY: f64 = 0.5;

/// What a hidden state of the task-structured HMM stands for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Hidden {
    /// The start row (state `pair` of [`TaskStates`]).
    Start {
        /// Its [`TaskStates`] index.
        pair: usize,
    },
    /// A step of the task: pair `pair` in its `frame`-th duration state.
    Step {
        /// Its [`TaskStates`] index.
        pair: usize,
        /// The duration state (0: the first frame).
        frame: usize,
    },
    /// The step of `pair` done again.
    Repeat {
        /// The pair repeated.
        pair: usize,
    },
    /// A pause after the step of `pair`.
    Pause {
        /// The pair before it.
        pair: usize,
    },
    /// A foreign action after the step of `pair`.
    Foreign {
        /// The pair before it.
        pair: usize,
    },
    /// The first of a swapped pair: the leaf of `next`, done before `pair`'s.
    SwapFirst {
        /// The step the tree would do first.
        pair: usize,
        /// The step done first instead.
        next: usize,
    },
    /// The second of a swapped pair: the leaf of `pair`, done after `next`'s.
    SwapSecond {
        /// The step done second.
        pair: usize,
        /// The step done before it.
        next: usize,
    },
    /// After the task is complete.
    End,
    /// Silent: the next step begins in execution state `exec`.
    Begin {
        /// The execution state.
        exec: usize,
    },
}

impl Hidden {
    /// The pair whose step (and behaviours) the state's frames are: steps
    /// and their repeats; `None` for the others.
    #[must_use]
    pub fn step_pair(self) -> Option<usize> {
        match self {
            Hidden::Start { pair } | Hidden::Step { pair, .. } | Hidden::Repeat { pair } => Some(pair),
            _ => None,
        }
    }

    /// The pair (of [`crate::TaskStates`]) whose execution state holds once
    /// this state's action ends: its step's, or the step's before a pause
    /// or a foreign action, or the later of a swapped pair; `None` for the
    /// first of a swapped pair, after the task and the silent states.
    #[must_use]
    pub fn pair_after(self) -> Option<usize> {
        match self {
            Hidden::Start { pair }
            | Hidden::Step { pair, .. }
            | Hidden::Repeat { pair }
            | Hidden::Pause { pair }
            | Hidden::Foreign { pair }
            | Hidden::SwapSecond { next: pair, .. } => Some(pair),
            Hidden::SwapFirst { .. } | Hidden::End | Hidden::Begin { .. } => None,
        }
    }

    /// Whether a frame of this state is off the task tree (a deviation).
    #[must_use]
    pub fn is_deviation(self) -> bool {
        !matches!(self, Hidden::Start { .. } | Hidden::Step { .. } | Hidden::End | Hidden::Begin { .. })
    }

    /// The kind of frame, as `obsgen` names it (`start`, `step`, `repeat`,
    /// `pause`, `foreign`, `swap`; `end` after the task, `silent` for the
    /// silent states).
    #[must_use]
    pub fn kind(self) -> &'static str {
        match self {
            Hidden::Start { .. } => "start",
            Hidden::Step { .. } => "step",
            Hidden::Repeat { .. } => "repeat",
            Hidden::Pause { .. } => "pause",
            Hidden::Foreign { .. } => "foreign",
            Hidden::SwapFirst { .. } | Hidden::SwapSecond { .. } => "swap",
            Hidden::End => "end",
            Hidden::Begin { .. } => "silent",
        }
    }
}

/// The deviation parameters of a robust model, learned by EM.
///
/// With the `serde` feature this is also the `deviations` object of a
/// leaves file (version 2); [`crate::Leaves::with_deviations`] validates it.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(deny_unknown_fields))]
pub struct DeviationRates {
    /// Per step: the step is skipped (no frame of it).
    pub skip: f64,
    /// Per step: the step and the next are swapped.
    pub swap: f64,
    /// Given a step done in order: a pause follows it.
    pub pause: f64,
    /// Given a step done in order: it is repeated.
    pub repeat: f64,
    /// Given a step done in order: a foreign action follows it.
    pub foreign: f64,
    /// Per frame of a pause, a repeat, a foreign action, a swapped step:
    /// the probability that it goes on (a geometric length).
    pub stay: [f64; 4],
    /// The pause row: P(feature = 1) while the person pauses (and after the
    /// task); with Gaussian signatures, each feature's mean.
    pub pause_signature: Vec<f64>,
    /// With Gaussian signatures: the pause row's variances and the foreign
    /// row ([`GaussianRows`]); `None` with Bernoulli ones.
    #[cfg_attr(feature = "serde", serde(default, skip_serializing_if = "Option::is_none"))]
    pub gaussian: Option<GaussianRows>,
    /// With Poisson signatures: the foreign row's rates, fixed at fit time
    /// to each feature's mean count over the training data (the data's
    /// marginal, a background); `None` with the other families.
    #[cfg_attr(feature = "serde", serde(default, skip_serializing_if = "Option::is_none"))]
    pub foreign_rates: Option<Vec<f64>>,
}

/// The rows of a robust model with Gaussian signatures that Bernoulli ones
/// do not need: the pause row's variances (learned, as its means are) and
/// the foreign row, the background that explains any frame a little. It is
/// fixed, like the Bernoulli background of 1/2 per feature: each feature's
/// mean and variance over every value of the training data (the data's
/// marginal, a filler model).
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(deny_unknown_fields))]
pub struct GaussianRows {
    /// The pause row's variance per feature.
    pub pause_variance: Vec<f64>,
    /// The foreign row's mean per feature.
    pub foreign_mean: Vec<f64>,
    /// The foreign row's variance per feature.
    pub foreign_variance: Vec<f64>,
}

impl GaussianRows {
    /// The foreign row of `sequences`: each feature's mean and variance over
    /// its observed values (lost ones left out; a feature never observed,
    /// or of variance below `min_variance`, gets 0 and 1, or `min_variance`);
    /// the pause row's variances start at `pause_variance`.
    #[must_use]
    pub fn background<S: hmm_core::Frames>(sequences: &[S], pause_variance: Vec<f64>, min_variance: f64) -> Self {
        let (foreign_mean, foreign_variance) = marginal(sequences, pause_variance.len(), min_variance);
        Self { pause_variance, foreign_mean, foreign_variance }
    }
}

/// Each of `f` features' mean and variance over its observed values in
/// `sequences` (lost ones left out; a feature never observed gets 0 and 1,
/// a variance below `min_variance` becomes `min_variance`).
pub(crate) fn marginal<S: hmm_core::Frames>(sequences: &[S], f: usize, min_variance: f64) -> (Vec<f64>, Vec<f64>) {
    let mut acc = vec![(0.0f64, 0.0f64, 0.0f64); f];
    let mut frame = vec![0.0; f];
    for s in sequences {
        for t in 0..s.len() {
            s.frame_values(t, &mut frame);
            for (a, &y) in acc.iter_mut().zip(&frame) {
                if !y.is_nan() {
                    *a = (a.0 + 1.0, a.1 + y, a.2 + y * y);
                }
            }
        }
    }
    let mean: Vec<f64> = acc.iter().map(|&(c, s1, _)| if c > 0.0 { s1 / c } else { 0.0 }).collect();
    let variance = acc
        .iter()
        .zip(&mean)
        .map(|(&(c, _, s2), &m)| if c > 0.0 { (s2 / c - m * m).max(min_variance) } else { 1.0 })
        .collect();
    (mean, variance)
}

impl DeviationRates {
    /// Every rate per step (skip, swap, pause, repeat, foreign) at least
    /// `floor`.
    pub(crate) fn with_rates_at_least(mut self, floor: f64) -> Self {
        for r in [&mut self.skip, &mut self.swap, &mut self.pause, &mut self.repeat, &mut self.foreign] {
            *r = r.max(floor);
        }
        self
    }

    /// Where EM starts: 2 % for each kind, insertions of `mean` frames.
    #[must_use]
    pub fn initial(n_features: usize, mean: f64) -> Self {
        let stay = (1.0 - 1.0 / mean.max(1.0)).clamp(0.05, 0.95);
        Self {
            skip: 0.02,
            swap: 0.02,
            pause: 0.02,
            repeat: 0.02,
            foreign: 0.02,
            stay: [stay; 4],
            pause_signature: vec![0.02; n_features],
            gaussian: None,
            foreign_rates: None,
        }
    }

    /// The rates per step, as `obsgen` draws them (a step draws at most one
    /// deviation): `(pause, repeat, skip, foreign, swap)`.
    #[must_use]
    pub fn per_step(&self) -> [f64; 5] {
        let done = 1.0 - self.skip - self.swap;
        [done * self.pause, done * self.repeat, self.skip, done * self.foreign, self.swap]
    }

    /// Checks the values, with a pause signature of Bernoulli or Gaussian
    /// signatures of `n_features` features (categorical and Poisson ones
    /// are checked by [`crate::Leaves::with_deviations`], which knows the
    /// family).
    ///
    /// # Errors
    /// [`TaskHmmError::BadLeaves`] for a value that is not a probability,
    /// step or insertion rates above 1 together, or a stay of 1.
    pub fn validate(&self, n_features: usize) -> Result<(), TaskHmmError> {
        self.validate_rates()?;
        self.validate_rows(n_features)
    }

    /// The rates alone: probabilities, step and insertion rates within 1
    /// together, no stay of 1.
    pub(crate) fn validate_rates(&self) -> Result<(), TaskHmmError> {
        let bad = |m: String| Err(TaskHmmError::BadLeaves { message: format!("deviation rates: {m}") });
        let all = [self.skip, self.swap, self.pause, self.repeat, self.foreign];
        if all.iter().chain(&self.stay).any(|x| !(0.0..=1.0).contains(x)) {
            return bad("every rate must be a probability".into());
        }
        if self.skip + self.swap > 1.0 + 1e-9 || self.pause + self.repeat + self.foreign > 1.0 + 1e-9 {
            return bad(
                "the step rates (skip, swap) and the insertion rates (pause, repeat, foreign) each add up to at most 1"
                    .into(),
            );
        }
        if self.stay.iter().any(|&x| x >= 1.0) {
            return bad("a stay of 1 never ends".into());
        }
        Ok(())
    }

    /// The pause row (and the Gaussian rows) of `n_features` features.
    fn validate_rows(&self, n_features: usize) -> Result<(), TaskHmmError> {
        let bad = |m: String| Err(TaskHmmError::BadLeaves { message: format!("deviation rates: {m}") });
        let Some(g) = &self.gaussian else {
            if self.pause_signature.len() != n_features || self.pause_signature.iter().any(|x| !(0.0..=1.0).contains(x))
            {
                return bad(format!("the pause signature must be {n_features} probabilities"));
            }
            return Ok(());
        };
        let rows = [
            ("the pause signature", &self.pause_signature, false),
            ("the pause variance", &g.pause_variance, true),
            ("the foreign mean", &g.foreign_mean, false),
            ("the foreign variance", &g.foreign_variance, true),
        ];
        for (what, v, positive) in rows {
            if v.len() != n_features || v.iter().any(|x| !x.is_finite() || (positive && *x <= 0.0)) {
                let need = if positive { "positive numbers" } else { "finite numbers" };
                return bad(format!("{what} must be {n_features} {need}"));
            }
        }
        Ok(())
    }
}

// Parameter indices.
const DONE: usize = 0;
const SKIP: usize = 1;
const SWAP: usize = 2;
const NONE: usize = 3;
const PAUSE: usize = 4;
const REPEAT: usize = 5;
const FOREIGN: usize = 6;
/// Stay and leave of the pause, the repeat, the foreign action, the swapped steps.
const STAY: usize = 7;
/// Continue and stop of leaf `l` at duration state `c`: `DURATION + 2 (l D + c)`.
const DURATION: usize = 15;

/// The robust model of `states`: its HMM, what each hidden state stands
/// for, and its parameters for EM.
pub(crate) struct Layout {
    pub(crate) hmm: SparseHmm,
    pub(crate) hidden: Vec<Hidden>,
    pub(crate) parameters: ParametricEdges,
    /// The emission group of the pause row and of the foreign row.
    pub(crate) pause_group: usize,
    pub(crate) foreign_group: usize,
}

fn t(coefficient: f64, factors: &[usize]) -> EdgeTerm {
    EdgeTerm { coefficient, factors: factors.to_vec() }
}

/// The variances of Gaussian signatures as [`layout`] takes them: by leaf
/// id, and the start row's.
pub(crate) type LeafVariances<'a> = (&'a [&'a [f64]], Option<&'a [f64]>);

/// Lays out the robust model of `states` with leaf parameters `params` (by
/// leaf id), `d` duration states per leaf (0: one frame per leaf) of a
/// kind, the start row's signature and the deviation rates, the
/// signatures laid out over `features` (module `family`); with Gaussian
/// features, their `variances` (the rates then carry [`GaussianRows`]);
/// the foreign row uniform over each categorical feature's symbols, the
/// rates' foreign rates for Poisson features. With `complete`, the end
/// state emits with a group of its own that hmm-core's engine reads as its
/// end states ([`hmm_core::SparseHmm::with_end_group`]: recordings end with
/// the task); otherwise with the pause row (frames after the task).
#[allow(clippy::too_many_arguments)]
pub(crate) fn layout(
    states: &TaskStates,
    params: &[LeafParams],
    (d, kind): (usize, DurationKind),
    start_sig: Option<&[f64]>,
    variances: Option<LeafVariances<'_>>,
    features: &[Feature],
    dev: &DeviationRates,
    complete: bool,
) -> Result<Layout, TaskHmmError> {
    let n_leaves = params.len();
    let f = features.len();
    let dd = d.max(1);
    let n_exec = states.n_exec_states();
    // Indices.
    let mut hidden = Vec::new();
    let start_row = states.start_row();
    if start_row {
        hidden.push(Hidden::Start { pair: 0 });
    }
    let pairs: Vec<usize> = (0..states.len()).filter(|&p| states.leaf(p).is_some()).collect();
    let mut step_first = vec![usize::MAX; states.len()];
    for &p in &pairs {
        step_first[p] = hidden.len();
        hidden.extend((0..dd).map(|frame| Hidden::Step { pair: p, frame }));
    }
    let mut ins = vec![[usize::MAX; 3]; states.len()];
    for &p in &pairs {
        let at = hidden.len();
        ins[p] = [at, at + 1, at + 2];
        hidden.extend([Hidden::Repeat { pair: p }, Hidden::Pause { pair: p }, Hidden::Foreign { pair: p }]);
    }
    let mut swaps: Vec<Vec<(usize, f64, usize)>> = vec![Vec::new(); states.len()];
    for &p in &pairs {
        for &(q, prob) in states.from_exec(states.exec_after(p)) {
            swaps[p].push((q, prob, hidden.len()));
            hidden.push(Hidden::SwapFirst { pair: p, next: q });
            hidden.push(Hidden::SwapSecond { pair: p, next: q });
        }
    }
    let end = hidden.len();
    hidden.push(Hidden::End);
    let n_emitting = hidden.len();
    let begin = |x: usize| n_emitting + x;
    hidden.extend((0..n_exec).map(|exec| Hidden::Begin { exec }));
    let k = hidden.len();
    if k > crate::MAX_STATES {
        return Err(TaskHmmError::TooManyStates {
            task: states.task().to_owned(),
            states: k,
            limit: crate::MAX_STATES,
        });
    }
    // Parameters and their starting values.
    let mut values = vec![0.0; DURATION + 2 * n_leaves * d];
    values[DONE] = 1.0 - dev.skip - dev.swap;
    values[SKIP] = dev.skip;
    values[SWAP] = dev.swap;
    values[NONE] = 1.0 - dev.pause - dev.repeat - dev.foreign;
    values[PAUSE] = dev.pause;
    values[REPEAT] = dev.repeat;
    values[FOREIGN] = dev.foreign;
    for (i, &s) in dev.stay.iter().enumerate() {
        values[STAY + 2 * i] = s;
        values[STAY + 2 * i + 1] = 1.0 - s;
    }
    let mut categoricals = vec![vec![DONE, SKIP, SWAP], vec![NONE, PAUSE, REPEAT, FOREIGN]];
    categoricals.extend((0..4).map(|i| vec![STAY + 2 * i, STAY + 2 * i + 1]));
    for (l, p) in params.iter().enumerate() {
        for c in 0..d {
            let at = DURATION + 2 * (l * d + c);
            values[at] = p.stay[c];
            values[at + 1] = 1.0 - p.stay[c];
            categoricals.push(vec![at, at + 1]);
        }
    }
    // Edges: `rows[i]` of (destination, terms); rows of one fixed edge get
    // probability 1 and no terms.
    let mut rows: Vec<Vec<(usize, Vec<EdgeTerm>)>> = vec![Vec::new(); k];
    if start_row {
        rows[0] = vec![(begin(0), vec![])];
    }
    // The end of a step (or of its last duration state): on, or an insertion.
    let ends = |p: usize, leave: &[usize]| -> Vec<(usize, Vec<EdgeTerm>)> {
        let with = |m: usize| [leave, &[m]].concat();
        let [r, pa, fo] = ins[p];
        vec![
            (begin(states.exec_after(p)), vec![t(1.0, &with(NONE))]),
            (r, vec![t(1.0, &with(REPEAT))]),
            (pa, vec![t(1.0, &with(PAUSE))]),
            (fo, vec![t(1.0, &with(FOREIGN))]),
        ]
    };
    for &p in &pairs {
        let l = states.leaf(p).expect("a pair has a leaf");
        let first = step_first[p];
        if d == 0 {
            rows[first] = ends(p, &[]);
        } else {
            for c in 0..d {
                let at = DURATION + 2 * (l * d + c);
                let last = c + 1 == d;
                rows[first + c] = match kind {
                    // On to the next count (the last: itself), or the step ends.
                    DurationKind::Counts => {
                        let on = if last { first + c } else { first + c + 1 };
                        let mut row = vec![(on, vec![t(1.0, &[at])])];
                        row.extend(ends(p, &[at + 1]));
                        row
                    }
                    // The phase goes on, or the next begins (after the last: the step ends).
                    DurationKind::Phases if last => {
                        let mut row = vec![(first + c, vec![t(1.0, &[at])])];
                        row.extend(ends(p, &[at + 1]));
                        row
                    }
                    DurationKind::Phases => {
                        vec![(first + c, vec![t(1.0, &[at])]), (first + c + 1, vec![t(1.0, &[at + 1])])]
                    }
                };
            }
        }
        let back = begin(states.exec_after(p));
        for (i, &h) in ins[p].iter().enumerate() {
            rows[h] = vec![(h, vec![t(1.0, &[STAY + 2 * i])]), (back, vec![t(1.0, &[STAY + 2 * i + 1])])];
        }
        for &(q, _, first) in &swaps[p] {
            let (second, after) = (first + 1, begin(states.exec_after(q)));
            if d == 0 {
                rows[first] = vec![(second, vec![])];
                rows[second] = vec![(after, vec![])];
            } else {
                let (stay, leave) = (STAY + 6, STAY + 7);
                rows[first] = vec![(first, vec![t(1.0, &[stay])]), (second, vec![t(1.0, &[leave])])];
                rows[second] = vec![(second, vec![t(1.0, &[stay])]), (after, vec![t(1.0, &[leave])])];
            }
        }
    }
    rows[end] = vec![(end, vec![])];
    for x in 0..n_exec {
        let out = states.from_exec(x);
        if out.is_empty() {
            rows[begin(x)] = vec![(end, vec![])];
            continue;
        }
        let mut row = Vec::new();
        for &(q, prob) in out {
            let last = states.from_exec(states.exec_after(q)).is_empty();
            let mut done = vec![t(prob, &[DONE])];
            if last {
                done.push(t(prob, &[SWAP]));
            }
            row.push((step_first[q], done));
            row.push((begin(states.exec_after(q)), vec![t(prob, &[SKIP])]));
            for &(_, prob2, first) in &swaps[q] {
                row.push((first, vec![t(prob * prob2, &[SWAP])]));
            }
        }
        rows[begin(x)] = row;
    }
    // Probabilities at the starting values, and the parametric edges.
    let value = |terms: &[EdgeTerm]| -> f64 {
        if terms.is_empty() {
            1.0
        } else {
            terms.iter().map(|x| x.factors.iter().fold(x.coefficient, |a, &m| a * values[m])).sum()
        }
    };
    let mut transitions = Vec::with_capacity(k);
    let mut edges = Vec::new();
    for (i, row) in rows.iter().enumerate() {
        let parametric = row.iter().any(|(_, terms)| !terms.is_empty());
        transitions.push(row.iter().map(|(j, terms)| (*j, value(terms))).collect::<Vec<_>>());
        if parametric {
            edges.extend(row.iter().map(|(j, terms)| (i, *j, terms.clone())));
        }
    }
    // Emission groups: the leaves, the start row, the pause row, the foreign
    // row; read as complete recordings, the end state's (its row never used:
    // the foreign row's values).
    let start_group = n_leaves;
    let pause_group = n_leaves + usize::from(start_row);
    let foreign_group = pause_group + 1;
    let end_group = if complete { foreign_group + 1 } else { pause_group };
    let n_groups = foreign_group + 1 + usize::from(complete);
    let groups: Vec<Option<usize>> = hidden
        .iter()
        .map(|h| match *h {
            Hidden::Start { .. } => Some(start_group),
            Hidden::Step { pair, .. } | Hidden::Repeat { pair } | Hidden::SwapSecond { pair, .. } => states.leaf(pair),
            Hidden::SwapFirst { next, .. } => states.leaf(next),
            Hidden::Pause { .. } => Some(pause_group),
            Hidden::End => Some(end_group),
            Hidden::Foreign { .. } => Some(foreign_group),
            Hidden::Begin { .. } => None,
        })
        .collect();
    let gaussian = match (variances, &dev.gaussian) {
        (None, None) if family::n_gaussian(features) == 0 => None,
        (Some(v), Some(rows)) if family::n_gaussian(features) > 0 => Some((v, rows)),
        _ => {
            return Err(TaskHmmError::BadLeaves {
                message: "Gaussian signatures and the deviation rates' Gaussian rows come together".into(),
            });
        }
    };
    let mut start = vec![0.0; k];
    if start_row {
        start[0] = 1.0;
    } else {
        // The first frame: "the first step begins" pushed through the silent
        // states, at the starting values (not learned).
        start[begin(0)] = 1.0;
        for i in n_emitting..k {
            let v = std::mem::take(&mut start[i]);
            if v != 0.0 {
                for &(j, a) in &transitions[i] {
                    start[j] += v * a;
                }
            }
        }
    }
    if features.iter().all(|&x| x == Feature::Bernoulli) {
        let means = Mat::from_fn(n_groups, f, |g, j| {
            if g < n_leaves {
                params[g].signature[j]
            } else if g >= foreign_group {
                FOREIGN_PROBABILITY
            } else if g == pause_group {
                dev.pause_signature[j]
            } else {
                start_sig.map_or(0.5, |s| s[j])
            }
        });
        let mut hmm = SparseHmm::with_silent_states(start, transitions, groups, means)?;
        if complete {
            hmm = hmm.with_end_group(end_group)?;
        }
        return Ok(Layout {
            hmm,
            hidden,
            parameters: ParametricEdges { categoricals, values, edges },
            pause_group,
            foreign_group,
        });
    }
    // The foreign row feature by feature: 1/2 (Bernoulli), the data's
    // marginal (Gaussian), the data's mean count (Poisson), uniform
    // (categorical).
    let mut foreign = Vec::new();
    let (mut gi, mut pi) = (0, 0);
    for &x in features {
        match x {
            Feature::Bernoulli => foreign.push(FOREIGN_PROBABILITY),
            Feature::Gaussian => {
                foreign.push(gaussian.map_or(0.0, |(_, rows)| rows.foreign_mean[gi]));
                gi += 1;
            }
            Feature::Poisson => {
                let rates = dev.foreign_rates.as_ref().ok_or_else(|| TaskHmmError::BadLeaves {
                    message: "deviation rates of Poisson features need the foreign row's rates (`foreign_rates`)"
                        .into(),
                })?;
                foreign.push(rates[pi]);
                pi += 1;
            }
            Feature::Categorical(n) => foreign.extend(std::iter::repeat_n(1.0 / n as f64, n)),
        }
    }
    let blank = family::blank(features);
    let mut rows: Vec<&[f64]> = params.iter().map(|p| p.signature.as_slice()).collect();
    if start_row {
        rows.push(start_sig.unwrap_or(&blank));
    }
    rows.push(&dev.pause_signature);
    rows.push(&foreign);
    if complete {
        rows.push(&foreign);
    }
    let ones = vec![1.0; family::n_gaussian(features)];
    let var: Vec<&[f64]> = match gaussian {
        None => vec![&[]; rows.len()],
        Some(((leaf_var, start_var), g)) => {
            let mut var: Vec<&[f64]> = leaf_var.to_vec();
            if start_row {
                var.push(start_var.unwrap_or(&ones));
            }
            var.push(&g.pause_variance);
            var.push(&g.foreign_variance);
            if complete {
                var.push(&g.foreign_variance);
            }
            var
        }
    };
    let emission = family::emission_of(features, &rows, &var)?;
    let mut hmm = SparseHmm::with_family(start, transitions, groups, emission)?;
    if complete {
        hmm = hmm.with_end_group(end_group)?;
    }
    Ok(Layout { hmm, hidden, parameters: ParametricEdges { categoricals, values, edges }, pause_group, foreign_group })
}

/// The rates and each leaf's duration (`stay` per frame count or phase) at
/// parameter values `values` of a layout with `n_leaves` leaves and `d`
/// duration states of `kind`; the pause signature is `pause_signature`
/// (with Gaussian signatures, the rows `gaussian`).
pub(crate) fn read_back(
    values: &[f64],
    n_leaves: usize,
    (d, kind): (usize, DurationKind),
    pause_signature: Vec<f64>,
    gaussian: Option<GaussianRows>,
) -> (DeviationRates, Vec<Vec<f64>>) {
    let mut stay = [0.0; 4];
    for (i, s) in stay.iter_mut().enumerate() {
        // A stay of 1 would never end; keep it just below.
        *s = values[STAY + 2 * i].min(1.0 - 1e-9);
    }
    let rates = DeviationRates {
        skip: values[SKIP],
        swap: values[SWAP],
        pause: values[PAUSE],
        repeat: values[REPEAT],
        foreign: values[FOREIGN],
        stay,
        pause_signature,
        gaussian,
        foreign_rates: None,
    };
    let durations = (0..n_leaves)
        .map(|l| {
            let mut s: Vec<f64> = (0..d).map(|c| values[DURATION + 2 * (l * d + c)]).collect();
            kind.keep_ending(&mut s);
            s
        })
        .collect();
    (rates, durations)
}
