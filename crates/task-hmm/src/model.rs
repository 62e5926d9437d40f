//! The learned leaves, the structured HMM built from them on any task, and
//! its fit.

use std::collections::BTreeMap;
use std::fmt;

use hmm_core::sparse::{EmissionInit, SparseFitConfig, SparseLearn, TransitionLearning};
use hmm_core::{HmmError, Mat, Par, Sequence, SparseHmm, StopReason};
use htm::Task;

use crate::{TaskHmmError, TaskStates};

/// What was learned about one leaf.
#[derive(Debug, Clone, PartialEq)]
pub struct LeafParams {
    /// P(feature = 1) while the leaf is executed, one per feature.
    pub signature: Vec<f64>,
    /// The probability that the leaf emits one more frame after each of its
    /// frames (0 with one frame per leaf).
    pub self_transition: f64,
}

/// The task a [`Leaves`] was learned on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TrainedOn {
    /// Its name.
    pub task: String,
    /// Its [`Task::canonical_form`].
    pub canonical: String,
    /// Its interchangeable leaves ([`Task::symmetries`], by name).
    pub symmetries: Vec<Vec<(String, String)>>,
}

/// The transferable part of a task-structured HMM: per leaf **name**, its
/// signature and self-transition, learned once on one task and reused on
/// any task built from the same leaves.
#[derive(Debug, Clone, PartialEq)]
pub struct Leaves {
    n_features: usize,
    start_row: Option<Vec<f64>>,
    self_transitions: bool,
    leaves: BTreeMap<String, LeafParams>,
    trained_on: TrainedOn,
}

fn check_probabilities(what: &str, v: &[f64], n: usize) -> Result<(), TaskHmmError> {
    if v.len() != n {
        return Err(TaskHmmError::BadLeaves { message: format!("{what}: {} values, expected {n}", v.len()) });
    }
    if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !(0.0..=1.0).contains(*x)) {
        return Err(TaskHmmError::BadLeaves { message: format!("{what}: value {i} = {x} is not a probability") });
    }
    Ok(())
}

impl Leaves {
    /// Learned leaves from their parts.
    ///
    /// * `start_row`: the signature of the start row (`None`: the data have no start row);
    /// * `self_transitions`: whether leaves may last several frames (when
    ///   `false`, every self-transition must be 0).
    ///
    /// # Errors
    /// [`TaskHmmError::BadLeaves`] for no features, no leaves, a signature
    /// of another length or a value that is not a probability.
    pub fn new(
        n_features: usize,
        start_row: Option<Vec<f64>>,
        self_transitions: bool,
        leaves: BTreeMap<String, LeafParams>,
        trained_on: TrainedOn,
    ) -> Result<Self, TaskHmmError> {
        if n_features == 0 {
            return Err(TaskHmmError::BadLeaves { message: "no features".into() });
        }
        if leaves.is_empty() {
            return Err(TaskHmmError::BadLeaves { message: "no leaves".into() });
        }
        if let Some(s) = &start_row {
            check_probabilities("start row signature", s, n_features)?;
        }
        for (name, p) in &leaves {
            check_probabilities(&format!("leaf `{name}` signature"), &p.signature, n_features)?;
            check_probabilities(&format!("leaf `{name}` self-transition"), &[p.self_transition], 1)?;
            if !self_transitions && p.self_transition != 0.0 {
                return Err(TaskHmmError::BadLeaves {
                    message: format!("leaf `{name}` has a self-transition but self-transitions are off"),
                });
            }
            if p.self_transition >= 1.0 {
                return Err(TaskHmmError::BadLeaves {
                    message: format!("leaf `{name}` has self-transition 1: it would never end"),
                });
            }
        }
        Ok(Self { n_features, start_row, self_transitions, leaves, trained_on })
    }

    /// Features per frame.
    #[must_use]
    pub fn n_features(&self) -> usize {
        self.n_features
    }

    /// The start row's signature, when the data have one.
    #[must_use]
    pub fn start_row(&self) -> Option<&[f64]> {
        self.start_row.as_deref()
    }

    /// Whether leaves may last several frames.
    #[must_use]
    pub fn self_transitions(&self) -> bool {
        self.self_transitions
    }

    /// The parameters of every leaf, by name.
    #[must_use]
    pub fn leaves(&self) -> &BTreeMap<String, LeafParams> {
        &self.leaves
    }

    /// The parameters of one leaf.
    #[must_use]
    pub fn get(&self, leaf: &str) -> Option<&LeafParams> {
        self.leaves.get(leaf)
    }

    /// The task they were learned on.
    #[must_use]
    pub fn trained_on(&self) -> &TrainedOn {
        &self.trained_on
    }

    /// Leaves that the training task made interchangeable (so unlabeled
    /// data could not tell them apart: their learned signatures and
    /// behaviours may belong to each other) but that `task` does not treat
    /// alike: one warning per broken exchange. Empty when `task` keeps
    /// every symmetry of the training task (as the chair's top-then-legs
    /// order does).
    #[must_use]
    pub fn transfer_warnings(&self, task: &Task) -> Vec<SymmetryWarning> {
        self.trained_on
            .symmetries
            .iter()
            .filter(|g| breaks(task, g))
            .map(|g| SymmetryWarning {
                trained_on: self.trained_on.task.clone(),
                task: task.name().to_owned(),
                swapped: g.clone(),
            })
            .collect()
    }
}

/// Whether `task` is not invariant under exchanging the leaves of `swapped`.
fn breaks(task: &Task, swapped: &[(String, String)]) -> bool {
    let swaps: Vec<(&str, &str)> = swapped.iter().map(|(a, b)| (a.as_str(), b.as_str())).collect();
    !task.is_invariant_under(&swaps)
}

/// [`Leaves::transfer_warnings`] before any fit: the exchanges of
/// interchangeable leaves of `train` that `task` breaks.
#[must_use]
pub fn symmetry_warnings(train: &Task, task: &Task) -> Vec<SymmetryWarning> {
    let leaves = train.leaves();
    train
        .symmetries()
        .into_iter()
        .map(|g| g.into_iter().map(|(a, b)| (leaves[a].name.clone(), leaves[b].name.clone())).collect::<Vec<_>>())
        .filter(|g| breaks(task, g))
        .map(|swapped| SymmetryWarning { trained_on: train.name().to_owned(), task: task.name().to_owned(), swapped })
        .collect()
}

/// Leaves that were interchangeable in the training task but are not in
/// the task a model is transferred to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SymmetryWarning {
    /// The training task.
    pub trained_on: String,
    /// The task transferred to.
    pub task: String,
    /// The leaf pairs exchanged together.
    pub swapped: Vec<(String, String)>,
}

impl fmt::Display for SymmetryWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let pairs: Vec<String> = self.swapped.iter().map(|(a, b)| format!("{a} <-> {b}")).collect();
        write!(
            f,
            "leaves {} are interchangeable in the training task `{}` but not in `{}`: unlabeled data of `{}` cannot \
             tell them apart, so their learned signatures and behaviours may be each other's",
            pairs.join(", "),
            self.trained_on,
            self.task,
            self.trained_on
        )
    }
}

/// The task-structured HMM of one task: its [`TaskStates`], transitions
/// from the task tree, each state emitting with its leaf's signature.
#[derive(Debug, Clone)]
pub struct TaskHmm {
    states: TaskStates,
    leaves: Leaves,
    hmm: SparseHmm,
    /// The stay group (leaf id) of each state, for EM.
    stay_groups: Vec<Option<usize>>,
}

impl TaskHmm {
    /// The model of `task` with learned `leaves` (learned on this task or
    /// on another built from the same leaves: transfer). No data are used.
    ///
    /// # Errors
    /// [`TaskHmmError::UnknownLeaf`] for a leaf of `task` that `leaves` has
    /// no parameters for; [`TaskHmmError::TooManyStates`].
    pub fn new(task: &Task, leaves: &Leaves) -> Result<Self, TaskHmmError> {
        let params = task
            .leaves()
            .iter()
            .map(|l| {
                leaves.get(&l.name).cloned().ok_or_else(|| TaskHmmError::UnknownLeaf {
                    task: task.name().to_owned(),
                    leaf: l.name.clone(),
                    trained_on: leaves.trained_on.task.clone(),
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let states = TaskStates::new(task, leaves.start_row.is_some())?;
        Self::build(states, leaves.clone(), &params)
    }

    /// The sparse HMM of `states` with the per-leaf `params` (by leaf id).
    fn build(states: TaskStates, leaves: Leaves, params: &[LeafParams]) -> Result<Self, TaskHmmError> {
        let n_leaves = params.len();
        let f = leaves.n_features;
        let k = states.len();
        let mut start = vec![0.0; k];
        for &(s, p) in states.first() {
            start[s] = p;
        }
        let mut rows = Vec::with_capacity(k);
        let mut groups = Vec::with_capacity(k);
        let mut stay_groups = Vec::with_capacity(k);
        for s in 0..k {
            let leaf = states.leaf(s);
            groups.push(leaf.unwrap_or(n_leaves));
            if states.is_final(s) {
                rows.push(vec![(s, 1.0)]);
                stay_groups.push(None);
                continue;
            }
            let next = states.next(s);
            match leaf.filter(|_| leaves.self_transitions) {
                Some(l) => {
                    let rho = params[l].self_transition;
                    let mut row = vec![(s, rho)];
                    row.extend(next.iter().map(|&(j, p)| (j, (1.0 - rho) * p)));
                    rows.push(row);
                    stay_groups.push(Some(l));
                }
                None => {
                    rows.push(next.to_vec());
                    stay_groups.push(None);
                }
            }
        }
        let n_groups = n_leaves + usize::from(states.start_row());
        let emission = Mat::from_fn(n_groups, f, |g, j| {
            if g < n_leaves { params[g].signature[j] } else { leaves.start_row.as_ref().map_or(0.5, |s| s[j]) }
        });
        let hmm = SparseHmm::new(start, rows, groups, emission)?;
        Ok(Self { states, leaves, hmm, stay_groups })
    }

    /// The hidden states.
    #[must_use]
    pub fn states(&self) -> &TaskStates {
        &self.states
    }

    /// The learned leaves (all of them, including any this task lacks).
    #[must_use]
    pub fn leaves(&self) -> &Leaves {
        &self.leaves
    }

    /// The HMM itself (for inference: likelihoods, filtering, decoding).
    #[must_use]
    pub fn hmm(&self) -> &SparseHmm {
        &self.hmm
    }

    /// The name of the task.
    #[must_use]
    pub fn task(&self) -> &str {
        self.states.task()
    }

    /// Checks that `seqs` can come from this model and names the first
    /// that cannot.
    pub(crate) fn explain_error(&self, e: HmmError, seqs: &[Sequence]) -> TaskHmmError {
        match e {
            HmmError::ImpossibleSequence { sequence } => {
                let frames = seqs.get(sequence).map_or(0, Sequence::len);
                let hint = "no order of the task's leaves can produce its frames (a learned probability of \
                            exactly 0 or 1 rules one of them out)"
                    .to_owned();
                TaskHmmError::Impossible { sequence, task: self.task().to_owned(), frames, hint }
            }
            other => other.into(),
        }
    }

    /// `ln P(y)` of each sequence.
    ///
    /// # Errors
    /// [`TaskHmmError::Hmm`] for a feature mismatch.
    pub fn log_likelihoods(&self, seqs: &[Sequence], par: Par) -> Result<Vec<f64>, TaskHmmError> {
        Ok(self.hmm.log_likelihoods(seqs, par)?)
    }

    /// The most probable state path of each sequence, as state indices
    /// (see [`TaskStates`]), with its log-probability.
    ///
    /// # Errors
    /// [`TaskHmmError::Impossible`] naming the first sequence that the task
    /// cannot produce.
    pub fn viterbi_paths(&self, seqs: &[Sequence], par: Par) -> Result<Vec<hmm_core::ViterbiPath>, TaskHmmError> {
        self.hmm.viterbi_paths(seqs, par).map_err(|e| self.explain_error(e, seqs))
    }
}

/// Whether leaves may last several frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum SelfTransitions {
    /// Learned when the data have more frames than one per leaf (the mean
    /// sequence is longer than the start row plus the task's expected
    /// number of leaves, or some sequence is longer than the longest
    /// one-frame trajectory); off otherwise.
    #[default]
    Auto,
    /// One frame per leaf (the paper's setting).
    Off,
    /// One self-transition per leaf, learned by EM.
    Learn,
}

/// How a fit starts the leaf signatures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum SignatureInit {
    /// Uniform on (0, 1).
    #[default]
    Random,
    /// Each leaf's signature is the mean of a few frames drawn from the
    /// data, shrunk halfway towards 0.5.
    Data {
        /// Frames averaged per leaf.
        frames: usize,
    },
}

/// Settings of [`fit`]. Build with [`TaskFitConfig::new`] and the `with_*` methods.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct TaskFitConfig {
    /// Every sequence starts with one all-zero frame (default true, as in the paper).
    pub start_row: bool,
    /// Self-transitions (default [`SelfTransitions::Auto`]).
    pub self_transitions: SelfTransitions,
    /// Most EM iterations per restart (default 200).
    pub max_iterations: usize,
    /// Stop when the relative change of the log-likelihood is below this (default 1e-7).
    pub tolerance: f64,
    /// Restarts from different initial signatures; the best likelihood
    /// wins (default 4).
    pub restarts: usize,
    /// Seed of the initial signatures (default 0).
    pub seed: u64,
    /// Initial signatures (default random).
    pub init: SignatureInit,
    /// Signature probabilities are kept in `[floor, 1 - floor]` (default 1e-3).
    pub emission_floor: f64,
    /// Parallelism of the E-step (default one thread).
    pub parallelism: Par,
}

impl Default for TaskFitConfig {
    fn default() -> Self {
        Self::new()
    }
}

impl TaskFitConfig {
    /// The defaults.
    #[must_use]
    pub fn new() -> Self {
        Self {
            start_row: true,
            self_transitions: SelfTransitions::Auto,
            max_iterations: 200,
            tolerance: 1e-7,
            restarts: 4,
            seed: 0,
            init: SignatureInit::Random,
            emission_floor: 1e-3,
            parallelism: Par::Seq,
        }
    }
    /// Sets [`TaskFitConfig::start_row`].
    #[must_use]
    pub fn with_start_row(mut self, v: bool) -> Self {
        self.start_row = v;
        self
    }
    /// Sets [`TaskFitConfig::self_transitions`].
    #[must_use]
    pub fn with_self_transitions(mut self, v: SelfTransitions) -> Self {
        self.self_transitions = v;
        self
    }
    /// Sets [`TaskFitConfig::max_iterations`].
    #[must_use]
    pub fn with_max_iterations(mut self, v: usize) -> Self {
        self.max_iterations = v;
        self
    }
    /// Sets [`TaskFitConfig::tolerance`].
    #[must_use]
    pub fn with_tolerance(mut self, v: f64) -> Self {
        self.tolerance = v;
        self
    }
    /// Sets [`TaskFitConfig::restarts`].
    #[must_use]
    pub fn with_restarts(mut self, v: usize) -> Self {
        self.restarts = v;
        self
    }
    /// Sets [`TaskFitConfig::seed`].
    #[must_use]
    pub fn with_seed(mut self, v: u64) -> Self {
        self.seed = v;
        self
    }
    /// Sets [`TaskFitConfig::init`].
    #[must_use]
    pub fn with_init(mut self, v: SignatureInit) -> Self {
        self.init = v;
        self
    }
    /// Sets [`TaskFitConfig::emission_floor`].
    #[must_use]
    pub fn with_emission_floor(mut self, v: f64) -> Self {
        self.emission_floor = v;
        self
    }
    /// Sets [`TaskFitConfig::parallelism`].
    #[must_use]
    pub fn with_parallelism(mut self, v: Par) -> Self {
        self.parallelism = v;
        self
    }
}

/// What [`fit`] returns.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct TaskFit {
    /// The fitted model of the training task.
    pub model: TaskHmm,
    /// `ln P(data | model)`.
    pub log_likelihood: f64,
    /// Log-likelihood after each EM iteration of the best restart.
    pub trace: Vec<f64>,
    /// EM iterations of the best restart.
    pub iterations: usize,
    /// Why the best restart stopped.
    pub stop: StopReason,
    /// Final log-likelihood of every restart.
    pub restart_objectives: Vec<f64>,
    /// Leaves that no training frame was attributed to (their signatures
    /// are the initial ones), e.g. the branch of an alternative never taken.
    pub unseen_leaves: Vec<String>,
}

/// Fits the task-structured HMM of `task` to unlabeled sequences by EM:
/// transitions from the tree (never learned), one signature per leaf (and,
/// when on, one self-transition per leaf) learned, tied over every state
/// in which the leaf runs.
///
/// # Errors
/// [`TaskHmmError::NoSequences`], [`TaskHmmError::Hmm`] (feature
/// mismatch, bad options), [`TaskHmmError::Impossible`] naming a sequence
/// the task cannot produce (with one frame per leaf: a sequence longer
/// than the task, say).
pub fn fit(task: &Task, sequences: &[Sequence], cfg: &TaskFitConfig) -> Result<TaskFit, TaskHmmError> {
    let Some(first) = sequences.first() else {
        return Err(TaskHmmError::NoSequences);
    };
    let f = first.n_features();
    let states = TaskStates::new(task, cfg.start_row)?;
    let offset = usize::from(cfg.start_row);
    let mean_len = sequences.iter().map(Sequence::len).sum::<usize>() as f64 / sequences.len() as f64;
    let per_leaf = (mean_len - offset as f64) / task.expected_length();
    let too_long = sequences.iter().any(|s| s.len() > states.longest_one_frame_sequence());
    let learn_stay = match cfg.self_transitions {
        SelfTransitions::Off => false,
        SelfTransitions::Learn => true,
        _ => too_long || per_leaf > 1.0 + 1e-9,
    };
    let rho0 = if learn_stay { (1.0 - 1.0 / per_leaf.max(1.0)).clamp(0.05, 0.95) } else { 0.0 };
    let symmetries = task
        .symmetries()
        .into_iter()
        .map(|g| g.into_iter().map(|(a, b)| (task.leaves()[a].name.clone(), task.leaves()[b].name.clone())).collect())
        .collect();
    let trained_on = TrainedOn { task: task.name().to_owned(), canonical: task.canonical_form(), symmetries };
    let params: Vec<LeafParams> =
        task.leaves().iter().map(|_| LeafParams { signature: vec![0.5; f], self_transition: rho0 }).collect();
    let named = task.leaves().iter().map(|l| l.name.clone()).zip(params.iter().cloned()).collect();
    let start_sig = cfg.start_row.then(|| vec![0.5; f]);
    let leaves = Leaves::new(f, start_sig, learn_stay, named, trained_on)?;
    let init = TaskHmm::build(states, leaves, &params)?;
    let transitions = if learn_stay {
        TransitionLearning::TiedStay { groups: init.stay_groups.clone() }
    } else {
        TransitionLearning::Fixed
    };
    let sparse_cfg = SparseFitConfig::new()
        .with_max_iterations(cfg.max_iterations)
        .with_tolerance(cfg.tolerance)
        .with_restarts(cfg.restarts)
        .with_init(match cfg.init {
            SignatureInit::Data { frames } => EmissionInit::FromData { seed: cfg.seed, frames },
            _ => EmissionInit::Random { seed: cfg.seed },
        })
        .with_emission_floor(cfg.emission_floor)
        .with_learn(SparseLearn { start: false, transitions, emission: true })
        .with_parallelism(cfg.parallelism);
    let r = init.hmm.fit(sequences, &sparse_cfg).map_err(|e| init.explain_error(e, sequences))?;
    let n_leaves = task.n_leaves();
    let e = r.model.emission();
    let mut learned = BTreeMap::new();
    for (l, leaf) in task.leaves().iter().enumerate() {
        let stay =
            (0..init.states.len()).find(|&s| init.stay_groups[s] == Some(l)).map_or(rho0, |s| r.model.transition(s, s));
        learned.insert(
            leaf.name.clone(),
            LeafParams {
                signature: (0..f).map(|j| e[(l, j)]).collect(),
                self_transition: if learn_stay { stay.min(1.0 - 1e-9) } else { 0.0 },
            },
        );
    }
    let start_sig = cfg.start_row.then(|| (0..f).map(|j| e[(n_leaves, j)]).collect());
    let unseen_leaves =
        r.empty_groups.iter().filter(|&&g| g < n_leaves).map(|&g| task.leaves()[g].name.clone()).collect();
    let leaves = Leaves::new(f, start_sig, learn_stay, learned, init.leaves.trained_on.clone())?;
    let model = TaskHmm::new(task, &leaves)?;
    Ok(TaskFit {
        model,
        log_likelihood: r.log_likelihood,
        trace: r.trace,
        iterations: r.iterations,
        stop: r.stop,
        restart_objectives: r.restart_objectives,
        unseen_leaves,
    })
}
