//! Behaviours per leaf (and per state of the training task), estimated
//! from labeled demonstrations, and delayed prediction.

use std::collections::BTreeMap;

use hmm_core::sparse::SparseOnlineFilter;
use hmm_core::{Frames, Par};
use labels::{BehaviourModel, Fallback, LabelError};

use crate::deviations::Hidden;
use crate::{StateKey, TaskHmm, TaskHmmError};

/// Mass below which a leaf (or state) counts as unvisited by the demos.
const UNVISITED: f64 = 1e-12;

/// Which estimate a prediction uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum Pooling {
    /// Per state on the task the behaviours were estimated on (the same
    /// [`htm::Task::canonical_form`]), per leaf on any other task.
    #[default]
    Auto,
    /// Per leaf: `P(u | leaf)`, pooled over every state in which the leaf
    /// runs. Transfers to any arrangement of the leaves.
    PerLeaf,
    /// Per state: `P(u | state)`, which keeps behaviours that depend on
    /// the place of a leaf in the task ("the first leg assembled", "the
    /// last step"). Only on the task the demos came from.
    PerState,
}

/// How a recording ends: what a prediction may assume of the frame it
/// predicts. It matters only for a robust model (one with deviation
/// states), whose end state stands for frames after the task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum Ending {
    /// A recording ends when the task does, as `obsgen` draws trajectories
    /// and the Bayes floor reads them: a frame predicted is one of the
    /// task, so the prediction leaves out the mass of the end state (the
    /// task over by then) and renormalises; the belief a horizon starts
    /// from leaves it out too. When every path has ended, the end state's
    /// row (nothing due) is the answer. The end state is absorbing, so
    /// this is exactly the model conditioned on the task going on at the
    /// frame predicted.
    #[default]
    WithTask,
    /// A recording may go on after the task (a person idle in front of
    /// the sensors): the end state counts as any other, its frames due
    /// nothing.
    Open,
}

impl Ending {
    /// Its name in files and settings: `task` or `open`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Ending::WithTask => "task",
            Ending::Open => "open",
        }
    }
}

impl std::str::FromStr for Ending {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "task" => Ok(Ending::WithTask),
            "open" => Ok(Ending::Open),
            other => Err(format!("{other:?}, expected \"task\" or \"open\"")),
        }
    }
}

/// How strongly per-state behaviour estimates lean on their leaf's.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[non_exhaustive]
pub enum StatePrior {
    /// Estimated from the demos, per leaf and behaviour (empirical Bayes):
    /// when the leaf's states differ no more than sampling noise explains,
    /// every state takes the leaf's estimate; the more they differ (a
    /// behaviour that depends on the leaf's place in the task), the less
    /// they are shrunk.
    #[default]
    Estimated,
    /// This many pseudo-visits at the leaf's estimate (0: the paper's
    /// estimator per state, the leaf's estimate only for unvisited states).
    Visits(f64),
}

/// Behaviour probabilities learned from labeled demonstrations.
///
/// * **Per leaf** (the paper's estimator, pooled): for leaf `l`,
///   `P(u | l) = sum_i sum_t g_t^i(l) 1[u_t^i] / sum_i sum_t g_t^i(l)`, with
///   `g_t^i(l)` the posterior probability that leaf `l` emitted frame `t`
///   of demo `i` (the sum of the smoothed marginals of its states). A leaf
///   no demo visits (total mass at most 1e-12) takes the [`Fallback`], as
///   in [`BehaviourModel::estimate`].
/// * **Per state**, for the task the demos came from: the paper's sums over
///   one state `k` (its duration states pooled), `num_k / den_k`, shrunk
///   towards the leaf's estimate `p_l`:
///   `P(u | k) = (num_k + c f_k p_l) / (den_k + c f_k)`, with `f_k` the
///   frames per visit of the state (`den_k` over its expected number of
///   entries) and `c` pseudo-visits ([`StatePrior`]). The estimated `c` is
///   a method-of-moments beta-binomial fit over the leaf's visited states:
///   the visit-weighted spread `S` of their estimates, less the spread
///   `p_l (1 - p_l) n / N` that `N` visits of `n` states would show by
///   chance, is the between-state variance `tau^2`; then
///   `c = p_l (1 - p_l) / tau^2 - 1` (at least 0), infinite when
///   `tau^2 <= 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct Behaviours {
    names: Vec<String>,
    /// The start row's probabilities.
    start: Vec<f64>,
    per_leaf: BTreeMap<String, Vec<f64>>,
    /// Leaves that took the fallback.
    unvisited: Vec<String>,
    per_state: Option<PerState>,
}

/// Per-state probabilities of the task the demos came from.
#[derive(Debug, Clone, PartialEq)]
pub struct PerState {
    /// That task's [`htm::Task::canonical_form`].
    pub canonical: String,
    /// Its name.
    pub task: String,
    /// Probabilities of every state, by key.
    pub rows: BTreeMap<StateKey, Vec<f64>>,
}

/// The pseudo-visits `c` of a leaf for one behaviour (see [`Behaviours`]):
/// `states` are `(estimate, visits)` of its visited states, `pooled` the
/// leaf's estimate.
pub(crate) fn estimated_prior(states: &[(f64, f64)], pooled: f64) -> f64 {
    let total: f64 = states.iter().map(|&(_, v)| v).sum();
    let var = pooled * (1.0 - pooled);
    if states.len() < 2 || total <= UNVISITED || var <= 0.0 {
        return f64::INFINITY;
    }
    let spread: f64 = states.iter().map(|&(p, v)| v * (p - pooled).powi(2)).sum::<f64>() / total;
    let tau2 = spread - var * states.len() as f64 / total;
    if tau2 <= 0.0 { f64::INFINITY } else { (var / tau2 - 1.0).max(0.0) }
}

impl Behaviours {
    /// Estimates behaviours from labeled demonstrations of the task of
    /// `model`: each demo is its frames and one label row per frame
    /// (`labels[t][u]` for behaviour `names[u]`).
    ///
    /// # Errors
    /// [`TaskHmmError::Labels`] ([`LabelError::NoDemos`],
    /// [`LabelError::NoBehaviours`], [`LabelError::LabelRows`],
    /// [`LabelError::LabelWidth`], [`LabelError::NotAProbability`] for a bad
    /// fallback or a negative state prior), [`TaskHmmError::Impossible`]
    /// for a demo the task cannot produce.
    pub fn estimate<S: Frames + Clone>(
        model: &TaskHmm,
        names: Vec<String>,
        demos: &[(&S, &[Vec<bool>])],
        fallback: Fallback,
        state_prior: StatePrior,
    ) -> Result<Self, TaskHmmError> {
        let u_n = names.len();
        if demos.is_empty() {
            return Err(LabelError::NoDemos.into());
        }
        if u_n == 0 {
            return Err(LabelError::NoBehaviours.into());
        }
        if let Fallback::Value(v) = fallback
            && !(0.0..=1.0).contains(&v)
        {
            return Err(LabelError::NotAProbability { what: "fallback", value: v }.into());
        }
        if let StatePrior::Visits(c) = state_prior
            && !(c.is_finite() && c >= 0.0)
        {
            return Err(LabelError::NotAProbability { what: "state prior (must be >= 0)", value: c }.into());
        }
        for (i, (s, l)) in demos.iter().enumerate() {
            if s.len() != l.len() {
                return Err(LabelError::LabelRows { demo: i, frames: s.len(), labels: l.len() }.into());
            }
            if let Some((frame, row)) = l.iter().enumerate().find(|(_, r)| r.len() != u_n) {
                return Err(LabelError::LabelWidth { demo: i, frame, expected: u_n, found: row.len() }.into());
            }
        }
        let seqs: Vec<S> = demos.iter().map(|(s, _)| (*s).clone()).collect();
        let posts = model.hmm().posteriors(&seqs, Par::Seq).map_err(|e| model.explain_error(e, &seqs))?;
        let states = model.states();
        let hmm = model.hmm();
        // Sums per task state (the duration states of a leaf pooled), and
        // its expected number of visits (entries from another state, or at
        // the first frame).
        let k_n = states.len();
        let mut num = vec![0.0; k_n * u_n];
        let mut den = vec![0.0; k_n];
        let mut visits = vec![0.0; k_n];
        let mut label_count = vec![0usize; u_n];
        let mut steps = 0usize;
        let entries: Vec<Option<usize>> =
            hmm.edge_list().map(|(i, j)| (model.pair(i) != model.pair(j)).then(|| model.pair(j)).flatten()).collect();
        for (post, (_, labels)) in posts.iter().zip(demos) {
            for h in 0..post.smoothed.ncols() {
                if let Some(k) = model.pair(h) {
                    visits[k] += post.smoothed[(0, h)];
                }
            }
            for (x, e) in post.expected_transitions.iter().zip(&entries) {
                if let Some(k) = *e {
                    visits[k] += x;
                }
            }
            for (t, row) in labels.iter().enumerate() {
                steps += 1;
                for (u, &on) in row.iter().enumerate() {
                    label_count[u] += usize::from(on);
                }
                for h in 0..post.smoothed.ncols() {
                    // Frames of pauses, foreign actions and swapped steps are
                    // left out: their labels are not their states'.
                    let Some(k) = model.pair(h) else { continue };
                    let g = post.smoothed[(t, h)];
                    den[k] += g;
                    for (u, &on) in row.iter().enumerate() {
                        if on {
                            num[k * u_n + u] += g;
                        }
                    }
                }
            }
        }
        let marginal: Vec<f64> = label_count.iter().map(|&c| c as f64 / steps as f64).collect();
        let fall = |u: usize| match fallback {
            Fallback::Value(v) => v,
            _ => marginal[u],
        };
        // Pool by leaf (index n_leaves: the start row).
        let n_leaves = states.leaf_names().len();
        let pool = |k: usize| states.leaf(k).unwrap_or(n_leaves);
        let mut lnum = vec![0.0; (n_leaves + 1) * u_n];
        let mut lden = vec![0.0; n_leaves + 1];
        for k in 0..k_n {
            let l = pool(k);
            lden[l] += den[k];
            for u in 0..u_n {
                lnum[l * u_n + u] += num[k * u_n + u];
            }
        }
        let mut unvisited = Vec::new();
        let leaf_rows: Vec<Vec<f64>> = (0..=n_leaves)
            .map(|l| {
                if lden[l] <= UNVISITED {
                    if l < n_leaves {
                        unvisited.push(states.leaf_names()[l].clone());
                    }
                    (0..u_n).map(fall).collect()
                } else {
                    (0..u_n).map(|u| (lnum[l * u_n + u] / lden[l]).clamp(0.0, 1.0)).collect()
                }
            })
            .collect();
        // Pseudo-visits per leaf and behaviour.
        let prior: Vec<f64> = (0..=n_leaves)
            .flat_map(|l| {
                let members: Vec<usize> =
                    (0..k_n).filter(|&k| pool(k) == l && den[k] > UNVISITED && visits[k] > UNVISITED).collect();
                let leaf_rows = &leaf_rows;
                let (num, den, visits) = (&num, &den, &visits);
                (0..u_n).map(move |u| match state_prior {
                    StatePrior::Visits(c) => c,
                    _ => {
                        let est: Vec<(f64, f64)> =
                            members.iter().map(|&k| (num[k * u_n + u] / den[k], visits[k])).collect();
                        estimated_prior(&est, leaf_rows[l][u])
                    }
                })
            })
            .collect();
        let mut rows = BTreeMap::new();
        for k in 0..k_n {
            let l = pool(k);
            let base = &leaf_rows[l];
            let frames_per_visit = if visits[k] > UNVISITED { den[k] / visits[k] } else { 1.0 };
            let row: Vec<f64> = (0..u_n)
                .map(|u| {
                    let c = prior[l * u_n + u] * frames_per_visit;
                    if c.is_infinite() || den[k] + c <= UNVISITED {
                        base[u]
                    } else {
                        ((num[k * u_n + u] + c * base[u]) / (den[k] + c)).clamp(0.0, 1.0)
                    }
                })
                .collect();
            rows.insert(states.key(k).clone(), row);
        }
        let per_leaf = states.leaf_names().iter().cloned().zip(leaf_rows.iter().cloned()).collect();
        Ok(Self {
            names,
            start: leaf_rows[n_leaves].clone(),
            per_leaf,
            unvisited,
            per_state: Some(PerState {
                canonical: states.canonical().to_owned(),
                task: states.task().to_owned(),
                rows,
            }),
        })
    }

    /// Behaviours from their parts (as read from a file).
    ///
    /// # Errors
    /// [`TaskHmmError::BadLeaves`] for rows of another width than `names`
    /// or values that are not probabilities.
    pub fn from_parts(
        names: Vec<String>,
        start: Vec<f64>,
        per_leaf: BTreeMap<String, Vec<f64>>,
        unvisited: Vec<String>,
        per_state: Option<PerState>,
    ) -> Result<Self, TaskHmmError> {
        let u_n = names.len();
        if u_n == 0 {
            return Err(LabelError::NoBehaviours.into());
        }
        let check = |what: String, row: &[f64]| -> Result<(), TaskHmmError> {
            if row.len() != u_n {
                return Err(TaskHmmError::BadLeaves {
                    message: format!("{what}: {} values for {u_n} behaviours", row.len()),
                });
            }
            if let Some(v) = row.iter().find(|v| !(0.0..=1.0).contains(*v)) {
                return Err(TaskHmmError::BadLeaves { message: format!("{what}: {v} is not a probability") });
            }
            Ok(())
        };
        check("start row behaviours".into(), &start)?;
        for (leaf, row) in &per_leaf {
            check(format!("behaviours of leaf `{leaf}`"), row)?;
        }
        if let Some(ps) = &per_state {
            for (key, row) in &ps.rows {
                check(format!("behaviours of state {key:?}"), row)?;
            }
        }
        Ok(Self { names, start, per_leaf, unvisited, per_state })
    }

    /// Behaviour names, in column order.
    #[must_use]
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// `P(u | leaf)` of every leaf.
    #[must_use]
    pub fn per_leaf(&self) -> &BTreeMap<String, Vec<f64>> {
        &self.per_leaf
    }

    /// The start row's probabilities.
    #[must_use]
    pub fn start(&self) -> &[f64] {
        &self.start
    }

    /// Per-state probabilities of the task the demos came from.
    #[must_use]
    pub fn per_state(&self) -> Option<&PerState> {
        self.per_state.as_ref()
    }

    /// Leaves no demo visited (they took the fallback).
    #[must_use]
    pub fn unvisited(&self) -> &[String] {
        &self.unvisited
    }

    /// The pooling that [`Pooling::Auto`] chooses for `model`.
    #[must_use]
    pub fn resolve(&self, model: &TaskHmm, pooling: Pooling) -> Pooling {
        match pooling {
            Pooling::Auto => {
                if self.per_state.as_ref().is_some_and(|p| p.canonical == model.states().canonical()) {
                    Pooling::PerState
                } else {
                    Pooling::PerLeaf
                }
            }
            other => other,
        }
    }

    /// The `K x U` table `P(u | state)` of the hidden states of `model`'s
    /// HMM, with the pooling used.
    ///
    /// # Errors
    /// [`TaskHmmError::UnknownLeaf`] for a leaf without behaviours,
    /// [`TaskHmmError::PerStateUnavailable`] when per-state behaviours are
    /// asked for on a task other than the demos'.
    pub fn table(&self, model: &TaskHmm, pooling: Pooling) -> Result<(BehaviourModel, Pooling), TaskHmmError> {
        let pooling = self.resolve(model, pooling);
        let states = model.states();
        let per_state = match pooling {
            Pooling::PerState => match &self.per_state {
                Some(p) if p.canonical == states.canonical() => Some(p),
                _ => {
                    return Err(TaskHmmError::PerStateUnavailable {
                        task: states.task().to_owned(),
                        trained_on: self.per_state.as_ref().map_or_else(String::new, |p| p.task.clone()),
                    });
                }
            },
            _ => None,
        };
        let n_hidden = model.hmm().n_states();
        let mut table = Vec::with_capacity(n_hidden);
        let leaf_row = |leaf: &str| {
            self.per_leaf.get(leaf).ok_or_else(|| TaskHmmError::UnknownLeaf {
                task: states.task().to_owned(),
                leaf: leaf.to_owned(),
                trained_on: model.leaves().trained_on().task.clone(),
            })
        };
        let none = vec![0.0; self.names.len()];
        for h in 0..n_hidden {
            let Some(k) = model.pair(h) else {
                // A swapped step carries its leaf's behaviours; a pause, a
                // foreign action, the end and the silent states none.
                let row = match model.hidden(h) {
                    Hidden::SwapFirst { next: k, .. } | Hidden::SwapSecond { pair: k, .. } => {
                        leaf_row(states.leaf_name(k).expect("a swapped step has a leaf"))?
                    }
                    _ => &none,
                };
                table.push(row.clone());
                continue;
            };
            let row = match (per_state, states.leaf_name(k)) {
                (Some(p), _) => p.rows.get(states.key(k)).ok_or_else(|| TaskHmmError::BadLeaves {
                    message: format!("per-state behaviours lack state {:?}", states.key(k)),
                })?,
                (None, None) => &self.start,
                (None, Some(leaf)) => leaf_row(leaf)?,
            };
            table.push(row.clone());
        }
        Ok((BehaviourModel::from_table(self.names.clone(), &table)?, pooling))
    }
}

/// A task-structured HMM with its behaviour table: delayed prediction on
/// whole sequences and online.
#[derive(Debug, Clone)]
pub struct Predictor {
    model: TaskHmm,
    table: BehaviourModel,
    pooling: Pooling,
    /// The end state left out of predictions ([`Ending::WithTask`] on a
    /// robust model), `None` otherwise.
    end: Option<usize>,
    ending: Ending,
}

/// `belief` without the mass of state `end` (if any), renormalised; as it
/// was if nothing else has mass.
fn condition(end: Option<usize>, belief: &mut [f64]) {
    let Some(e) = end else { return };
    let rest: f64 = belief.iter().enumerate().filter(|&(i, _)| i != e).map(|(_, &v)| v).sum();
    if rest > 0.0 && belief[e] > 0.0 {
        belief[e] = 0.0;
        belief.iter_mut().for_each(|v| *v /= rest);
    }
}

impl Predictor {
    /// The predictor of `model` (of any task built from the learned leaves)
    /// with `behaviours`, pooled as `pooling` says.
    ///
    /// Predictions read recordings as ending with the task
    /// ([`Ending::WithTask`]; [`Predictor::with_ending`]).
    ///
    /// # Errors
    /// As [`Behaviours::table`].
    pub fn new(model: TaskHmm, behaviours: &Behaviours, pooling: Pooling) -> Result<Self, TaskHmmError> {
        let (table, pooling) = behaviours.table(&model, pooling)?;
        Ok(Self { model, table, pooling, end: None, ending: Ending::Open }.with_ending(Ending::WithTask))
    }

    /// The predictor with recordings read as `ending` says.
    #[must_use]
    pub fn with_ending(mut self, ending: Ending) -> Self {
        self.end = match ending {
            Ending::WithTask => (0..self.model.hmm().n_states()).find(|&h| self.model.hidden(h) == Hidden::End),
            Ending::Open => None,
        };
        self.ending = ending;
        self
    }

    /// How recordings are read to end.
    #[must_use]
    pub fn ending(&self) -> Ending {
        self.ending
    }

    /// The model.
    #[must_use]
    pub fn model(&self) -> &TaskHmm {
        &self.model
    }

    /// The pooling in use.
    #[must_use]
    pub fn pooling(&self) -> Pooling {
        self.pooling
    }

    /// The behaviour table, `P(u | state)`.
    #[must_use]
    pub fn table(&self) -> &BehaviourModel {
        &self.table
    }

    /// Row `r` is `P(u at step r + delay | y_0..r)`, for `r = 0 .. T - delay`,
    /// as [`BehaviourModel::predict`] lays out its rows.
    ///
    /// # Errors
    /// [`TaskHmmError::Impossible`] for a sequence the task cannot produce,
    /// [`TaskHmmError::Hmm`] for a feature mismatch.
    pub fn predict<S: Frames>(&self, seq: &S, delay: usize) -> Result<Vec<Vec<f64>>, TaskHmmError> {
        let hmm = self.model.hmm();
        let filtered = hmm.filter(seq).map_err(|e| self.model.explain_error(e, std::slice::from_ref(seq)))?.filtered;
        let k = hmm.n_states();
        let steps = seq.len().saturating_sub(delay);
        Ok((0..steps)
            .map(|t| {
                let belief: Vec<f64> = (0..k).map(|j| filtered[(t, j)]).collect();
                let mut ahead = hmm.propagate(&belief, delay);
                condition(self.end, &mut ahead);
                self.table.behaviour_probabilities(&ahead)
            })
            .collect())
    }

    /// The table of a prediction horizon of `frames` frames
    /// ([`labels::Horizon`]): the behaviours due at any of the next
    /// `frames` frames.
    #[must_use]
    pub fn horizon(&self, frames: usize) -> labels::Horizon {
        let hmm = self.model.hmm();
        let t = &self.table;
        labels::Horizon::new(
            frames,
            hmm.n_states(),
            t.behaviours().len(),
            |i, u| t.probability(i, u),
            |v| hmm.expect_next(v),
        )
    }

    /// Row `t` is `P(u due at one of frames t + 1 ..= t + h | y_0..t)`, for
    /// every frame but the last, `h` the frames of `horizon` (built by
    /// [`Predictor::horizon`]).
    ///
    /// # Errors
    /// As [`Predictor::predict`].
    pub fn predict_within<S: Frames>(&self, seq: &S, horizon: &labels::Horizon) -> Result<Vec<Vec<f64>>, TaskHmmError> {
        let hmm = self.model.hmm();
        let filtered = hmm.filter(seq).map_err(|e| self.model.explain_error(e, std::slice::from_ref(seq)))?.filtered;
        let k = hmm.n_states();
        Ok((0..seq.len().saturating_sub(1))
            .map(|t| {
                let mut belief: Vec<f64> = (0..k).map(|j| filtered[(t, j)]).collect();
                condition(self.end, &mut belief);
                horizon.probabilities(&belief)
            })
            .collect())
    }

    /// A streaming predictor, frame by frame.
    #[must_use]
    pub fn online(&self, delay: usize) -> OnlinePredictor<'_> {
        OnlinePredictor {
            filter: self.model.hmm().online(),
            table: &self.table,
            delay,
            model: &self.model,
            horizon: None,
            end: self.end,
        }
    }

    /// A streaming predictor of the behaviours due within `frames`
    /// frames: [`Predictor::predict_within`] on the frames seen so far (to
    /// rounding: the online filter scales its belief its own way).
    #[must_use]
    pub fn online_within(&self, frames: usize) -> OnlinePredictor<'_> {
        let horizon = Some(self.horizon(frames));
        OnlinePredictor {
            filter: self.model.hmm().online(),
            table: &self.table,
            delay: 0,
            model: &self.model,
            horizon,
            end: self.end,
        }
    }
}

/// Frame-by-frame prediction, identical to [`Predictor::predict`] (or,
/// with a horizon, [`Predictor::predict_within`]) on the frames seen so far.
#[derive(Debug, Clone)]
pub struct OnlinePredictor<'m> {
    filter: SparseOnlineFilter<'m>,
    table: &'m BehaviourModel,
    delay: usize,
    model: &'m TaskHmm,
    horizon: Option<labels::Horizon>,
    end: Option<usize>,
}

impl OnlinePredictor<'_> {
    /// Consumes a frame; returns `P(u at t + delay | y_0..t)` (with a
    /// horizon: `P(u due at one of the next frames | y_0..t)`).
    ///
    /// # Errors
    /// [`TaskHmmError::Hmm`] for a bad frame, or when the frames seen so far
    /// are impossible under the task (the predictor is then left as it was).
    pub fn update(&mut self, frame: &[u8]) -> Result<Vec<f64>, TaskHmmError> {
        self.filter.update(frame)?;
        Ok(self.answer())
    }

    /// [`OnlinePredictor::update`] with a frame of values (`NaN` where a
    /// value is missing), for models of any signature family.
    ///
    /// # Errors
    /// As [`OnlinePredictor::update`]; [`TaskHmmError::Hmm`] for a value
    /// the signatures cannot emit.
    pub fn update_values(&mut self, frame: &[f64]) -> Result<Vec<f64>, TaskHmmError> {
        self.filter.update_values(frame)?;
        Ok(self.answer())
    }

    fn answer(&self) -> Vec<f64> {
        match &self.horizon {
            Some(h) => {
                let mut belief = self.filter.belief().to_vec();
                condition(self.end, &mut belief);
                h.probabilities(&belief)
            }
            None => {
                let mut ahead = self.filter.predict(self.delay);
                condition(self.end, &mut ahead);
                self.table.behaviour_probabilities(&ahead)
            }
        }
    }

    /// Starts a new sequence.
    pub fn reset(&mut self) {
        self.filter.reset();
    }

    /// The task-structured model it filters with.
    #[must_use]
    pub fn model(&self) -> &TaskHmm {
        self.model
    }

    /// Frames seen in the current sequence.
    #[must_use]
    pub fn steps(&self) -> usize {
        self.filter.steps()
    }

    /// After a frame: the probability that it is off the task tree (a
    /// repeat, a pause, a foreign action or a step out of order, given the
    /// frames so far) and the most probable of those kinds, `None` before
    /// any frame and for the strict model (no deviation states).
    #[must_use]
    pub fn deviation(&self) -> Option<(f64, &'static str)> {
        if !self.model.is_robust() || self.filter.steps() == 0 {
            return None;
        }
        let mut by_kind: Vec<(&'static str, f64)> = Vec::new();
        for (h, &b) in self.filter.belief().iter().enumerate() {
            let hid = self.model.hidden(h);
            if b > 0.0 && hid.is_deviation() {
                match by_kind.iter_mut().find(|(k, _)| *k == hid.kind()) {
                    Some((_, v)) => *v += b,
                    None => by_kind.push((hid.kind(), b)),
                }
            }
        }
        let total = by_kind.iter().fold(0.0, |a, &(_, v)| a + v).min(1.0);
        let kind = by_kind.iter().fold(("step", 0.0), |best, &(k, v)| if v > best.1 { (k, v) } else { best }).0;
        Some((total, kind))
    }
}

#[cfg(test)]
mod tests {
    use super::estimated_prior;

    /// Hand-computed: four states of a leaf whose pooled estimate is 1/4.
    #[test]
    fn estimated_prior_by_hand() {
        // One visit each: the spread 3/16 is what chance gives; no evidence.
        assert_eq!(estimated_prior(&[(1.0, 1.0), (0.0, 1.0), (0.0, 1.0), (0.0, 1.0)], 0.25), f64::INFINITY);
        // Two visits each: chance explains 3/32 of the spread 3/16, so
        // tau^2 = 3/32 and c = (3/16) / (3/32) - 1 = 1.
        let c = estimated_prior(&[(1.0, 2.0), (0.0, 2.0), (0.0, 2.0), (0.0, 2.0)], 0.25);
        assert!((c - 1.0).abs() < 1e-12, "{c}");
        // Many visits: c goes to 0 (trust each state).
        let c = estimated_prior(&[(1.0, 1e6), (0.0, 1e6), (0.0, 1e6), (0.0, 1e6)], 0.25);
        assert!(c < 1e-5, "{c}");
        // One state, or a leaf whose label never varies: the leaf's estimate.
        assert_eq!(estimated_prior(&[(0.3, 5.0)], 0.3), f64::INFINITY);
        assert_eq!(estimated_prior(&[(1.0, 5.0), (1.0, 3.0)], 1.0), f64::INFINITY);
    }
}
