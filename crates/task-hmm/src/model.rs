//! The learned leaves, the structured HMM built from them on any task, and
//! its fit.

use std::collections::BTreeMap;
use std::fmt;

use hmm_core::sparse::{EmissionInit, SparseFitConfig, SparseLearn, TiedEdge, TransitionLearning};
use hmm_core::{Acceleration, Frames, HmmError, Mat, Par, SparseHmm, StopReason};
use htm::Task;

use crate::deviations::{self, DeviationRates, GaussianRows, Hidden};
use crate::family::{self, Family, Feature, MixedSignatures};
use crate::{Ending, TaskHmmError, TaskStates};

/// What was learned about one leaf.
#[derive(Debug, Clone, PartialEq)]
pub struct LeafParams {
    /// P(feature = 1) while the leaf is executed, one per feature.
    pub signature: Vec<f64>,
    /// How long the leaf lasts, `D` entries ([`Leaves::duration_states`]);
    /// what they mean depends on [`Leaves::duration_kind`]:
    ///
    /// * [`DurationKind::Counts`]: `stay[c - 1]` is the probability that
    ///   the leaf emits another frame after its `c`-th, for `c = 1 .. D`, the
    ///   last entry applying to every frame from the `D`-th on (a geometric
    ///   tail). Empty with one frame per leaf; one entry is a geometric
    ///   duration (a self-transition); `D` entries a duration of any shape
    ///   up to `D` frames.
    /// * [`DurationKind::Phases`]: the leaf runs through `D` phases in turn,
    ///   `stay[i]` the probability that phase `i` emits another frame (it
    ///   lasts a geometric number of frames, mean `1 / (1 - stay[i])`): a
    ///   phase-type duration of at least `D` frames whose cost does not
    ///   depend on its scale.
    pub stay: Vec<f64>,
}

impl LeafParams {
    /// The mean number of frames of the leaf (with a duration of
    /// [`DurationKind::Counts`] ending in a tail of 1, or a phase of 1:
    /// infinite; 1 without duration states).
    #[must_use]
    pub fn mean_frames(&self, kind: DurationKind) -> f64 {
        match kind {
            DurationKind::Phases => self.stay.iter().map(|&r| 1.0 / (1.0 - r)).sum(),
            DurationKind::Counts => {
                // sum over c >= 1 of P(at least c frames).
                let Some((&tail, head)) = self.stay.split_last() else { return 1.0 };
                let mut survive = 1.0;
                let mut mean = 1.0;
                for &r in head {
                    survive *= r;
                    mean += survive;
                }
                // From the `D`-th frame on, each further frame with probability `tail`.
                mean + survive * tail / (1.0 - tail)
            }
        }
    }
}

/// What a leaf's [`LeafParams::stay`] describes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum DurationKind {
    /// One continuation probability per frame count (a discrete hazard with
    /// a geometric tail): any shape up to `D` frames; for short leaves.
    #[default]
    Counts,
    /// A chain of phases, each with a self-transition: for long leaves.
    Phases,
}

impl DurationKind {
    /// Its name in files and settings: `counts` or `phases`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            DurationKind::Counts => "counts",
            DurationKind::Phases => "phases",
        }
    }

    /// Keeps a learned duration finite: a stay of 1 would never end, so
    /// the tail (counts) or every phase is kept just below 1.
    pub(crate) fn keep_ending(self, stay: &mut [f64]) {
        let n = if self == DurationKind::Phases { stay.len() } else { 1 };
        for s in stay.iter_mut().rev().take(n) {
            *s = s.min(1.0 - 1e-9);
        }
    }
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
/// signature and duration, learned once on one task and reused on any task
/// built from the same leaves.
#[derive(Debug, Clone, PartialEq)]
pub struct Leaves {
    n_features: usize,
    start_row: Option<Vec<f64>>,
    /// The signatures' family, with what it needs beside them.
    family: Family,
    duration_states: usize,
    duration_kind: DurationKind,
    leaves: BTreeMap<String, LeafParams>,
    trained_on: TrainedOn,
    /// The person's deviations from the task, when the model has states for them.
    deviations: Option<DeviationRates>,
}

/// The per-feature variances of Gaussian signatures (the signatures are
/// then the means): what a leaf looks like when its features are
/// continuous, each feature normal about its mean, independent given the
/// leaf.
#[derive(Debug, Clone, PartialEq)]
pub struct Variances {
    /// Per leaf name, one variance per feature.
    pub leaves: BTreeMap<String, Vec<f64>>,
    /// The start row's, when the data have one.
    pub start_row: Option<Vec<f64>>,
}

/// The family of the leaves' signatures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum SignatureKind {
    /// Independent 0/1 features: a signature is P(feature = 1) (the paper's).
    #[default]
    Bernoulli,
    /// Independent normal features: a signature is each feature's mean,
    /// with a variance per leaf and feature ([`Variances`]).
    Gaussian,
    /// Independent categorical features, feature `j` with `S_j` symbols: a
    /// signature is every feature's distribution over its symbols, one
    /// after the other (`sum_j S_j` probabilities; [`Leaves::symbols`]).
    Categorical,
    /// Independent counts: a signature is each feature's Poisson rate
    /// (events per frame).
    Poisson,
    /// Blocks of consecutive features of the other kinds, independent
    /// given the leaf ([`MixedSignatures`]; [`Leaves::mixed`],
    /// [`TaskFitConfig::with_signature_blocks`]): a signature is every
    /// feature's entries (as its kind lays them out) one after the other.
    Mixed,
}

impl SignatureKind {
    /// Its name in files and settings: `bernoulli`, `gaussian`, `categorical`
    /// or `poisson`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            SignatureKind::Bernoulli => "bernoulli",
            SignatureKind::Gaussian => "gaussian",
            SignatureKind::Categorical => "categorical",
            SignatureKind::Poisson => "poisson",
            SignatureKind::Mixed => "mixed",
        }
    }
}

impl std::str::FromStr for SignatureKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "bernoulli" | "binary" => Ok(SignatureKind::Bernoulli),
            "gaussian" => Ok(SignatureKind::Gaussian),
            "categorical" => Ok(SignatureKind::Categorical),
            "poisson" => Ok(SignatureKind::Poisson),
            other => Err(format!(
                "signatures `{other}`: expected `bernoulli`, `gaussian`, `categorical` or `poisson` (or blocks of them)"
            )),
        }
    }
}

fn check_finite(what: &str, v: &[f64], n: usize, positive: bool) -> Result<(), TaskHmmError> {
    if v.len() != n {
        return Err(TaskHmmError::BadLeaves { message: format!("{what}: {} values, expected {n}", v.len()) });
    }
    if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite() || (positive && **x <= 0.0)) {
        let need = if positive { "a positive number" } else { "a finite number" };
        return Err(TaskHmmError::BadLeaves { message: format!("{what}: value {i} = {x} is not {need}") });
    }
    Ok(())
}

/// `v` is one distribution per feature over its `symbols[j]` symbols, one
/// after the other.
fn check_distributions(what: &str, v: &[f64], symbols: &[usize]) -> Result<(), TaskHmmError> {
    check_probabilities(what, v, symbols.iter().sum())?;
    let mut at = 0;
    for (j, &n) in symbols.iter().enumerate() {
        let sum: f64 = v[at..at + n].iter().sum();
        if (sum - 1.0).abs() > 1e-6 {
            return Err(TaskHmmError::BadLeaves {
                message: format!("{what}: feature {j}'s probabilities sum to {sum}, not 1"),
            });
        }
        at += n;
    }
    Ok(())
}

/// `v` is `n` rates: finite and not negative.
fn check_rates(what: &str, v: &[f64], n: usize) -> Result<(), TaskHmmError> {
    check_finite(what, v, n, false)?;
    if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| **x < 0.0) {
        return Err(TaskHmmError::BadLeaves { message: format!("{what}: value {i} = {x} is not a rate >= 0") });
    }
    Ok(())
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
    /// * `duration_states`: the length `D` of every leaf's
    ///   [`LeafParams::stay`] (0: one frame per leaf).
    ///
    /// # Errors
    /// [`TaskHmmError::BadLeaves`] for no features, no leaves, a signature
    /// or duration of another length, a value that is not a probability,
    /// or a duration tail of 1 (the leaf would never end).
    pub fn new(
        n_features: usize,
        start_row: Option<Vec<f64>>,
        duration_states: usize,
        leaves: BTreeMap<String, LeafParams>,
        trained_on: TrainedOn,
    ) -> Result<Self, TaskHmmError> {
        Self::checked(n_features, start_row, duration_states, leaves, Family::Bernoulli, trained_on)
    }

    /// Learned leaves with Poisson signatures: each [`LeafParams::signature`]
    /// (and the start row's) is every feature's rate, a count's mean per
    /// frame. Otherwise as [`Leaves::new`].
    ///
    /// # Errors
    /// As [`Leaves::new`], with rates that are negative or not finite.
    pub fn poisson(
        n_features: usize,
        start_row: Option<Vec<f64>>,
        duration_states: usize,
        leaves: BTreeMap<String, LeafParams>,
        trained_on: TrainedOn,
    ) -> Result<Self, TaskHmmError> {
        Self::checked(n_features, start_row, duration_states, leaves, Family::Poisson, trained_on)
    }

    /// Learned leaves with categorical signatures: feature `j` takes the
    /// symbols `0 .. symbols[j]`, and each [`LeafParams::signature`] (and
    /// the start row's) is every feature's distribution over its symbols,
    /// one after the other (`sum_j symbols[j]` probabilities). Otherwise as
    /// [`Leaves::new`].
    ///
    /// # Errors
    /// As [`Leaves::new`], with a signature of another length, or a
    /// feature's probabilities that do not sum to 1; fewer than 2 symbols,
    /// or not one count per feature.
    pub fn categorical(
        n_features: usize,
        start_row: Option<Vec<f64>>,
        duration_states: usize,
        leaves: BTreeMap<String, LeafParams>,
        symbols: Vec<usize>,
        trained_on: TrainedOn,
    ) -> Result<Self, TaskHmmError> {
        Self::checked(n_features, start_row, duration_states, leaves, Family::Categorical(symbols), trained_on)
    }

    /// Learned leaves with Gaussian signatures: each [`LeafParams::signature`]
    /// is the features' means (any finite values), `variances` their
    /// variances (one per leaf and feature, and the start row's when there
    /// is one). Otherwise as [`Leaves::new`].
    ///
    /// # Errors
    /// As [`Leaves::new`], with means that are finite numbers; a missing or
    /// non-positive variance.
    pub fn gaussian(
        n_features: usize,
        start_row: Option<Vec<f64>>,
        duration_states: usize,
        leaves: BTreeMap<String, LeafParams>,
        variances: Variances,
        trained_on: TrainedOn,
    ) -> Result<Self, TaskHmmError> {
        Self::checked(n_features, start_row, duration_states, leaves, Family::Gaussian(variances), trained_on)
    }

    /// Learned leaves with mixed signatures: blocks of consecutive features
    /// of different families ([`MixedSignatures`]); each
    /// [`LeafParams::signature`] (and the start row's) holds every
    /// feature's entries one after the other: P(1) of a Bernoulli feature,
    /// the mean of a Gaussian one, the rate of a Poisson one, the
    /// distribution over its symbols of a categorical one. Otherwise as
    /// [`Leaves::new`].
    ///
    /// # Errors
    /// As [`Leaves::new`], with blocks that do not add up to `n_features`,
    /// an empty or mixed block, not one symbol count (at least 2) per
    /// categorical feature, variances given when no feature is Gaussian or
    /// missing when one is, and a signature entry that its feature's
    /// family does not allow (named by feature).
    pub fn mixed(
        n_features: usize,
        start_row: Option<Vec<f64>>,
        duration_states: usize,
        leaves: BTreeMap<String, LeafParams>,
        signatures: MixedSignatures,
        trained_on: TrainedOn,
    ) -> Result<Self, TaskHmmError> {
        Self::checked(n_features, start_row, duration_states, leaves, Family::Mixed(signatures), trained_on)
    }

    pub(crate) fn checked(
        n_features: usize,
        start_row: Option<Vec<f64>>,
        duration_states: usize,
        leaves: BTreeMap<String, LeafParams>,
        family: Family,
        trained_on: TrainedOn,
    ) -> Result<Self, TaskHmmError> {
        if n_features == 0 {
            return Err(TaskHmmError::BadLeaves { message: "no features".into() });
        }
        if leaves.is_empty() {
            return Err(TaskHmmError::BadLeaves { message: "no leaves".into() });
        }
        if let Family::Categorical(symbols) = &family
            && (symbols.len() != n_features || symbols.iter().any(|&s| s < 2))
        {
            return Err(TaskHmmError::BadLeaves {
                message: format!("categorical signatures need at least 2 symbols for each of {n_features} features"),
            });
        }
        family.check_blocks(n_features)?;
        // Every signature's length before the features are expanded (a
        // file may claim any number of them).
        let width = family.width(n_features);
        for (what, v) in start_row
            .iter()
            .map(|s| ("start row signature".to_owned(), s))
            .chain(leaves.iter().map(|(name, p)| (format!("leaf `{name}` signature"), &p.signature)))
        {
            if v.len() != width {
                return Err(TaskHmmError::BadLeaves {
                    message: format!("{what}: {} values, expected {width}", v.len()),
                });
            }
        }
        let features = family.features(n_features);
        let n_var = family::n_gaussian(&features);
        let signature = |what: &str, v: &[f64]| match &family {
            Family::Gaussian(_) => check_finite(what, v, n_features, false),
            Family::Categorical(sym) => check_distributions(what, v, sym),
            Family::Poisson => check_rates(what, v, n_features),
            Family::Bernoulli => check_probabilities(what, v, n_features),
            Family::Mixed(_) => family::check_row(what, v, &features),
        };
        if let Some(s) = &start_row {
            signature("start row signature", s)?;
        }
        if let Some(v) = family.variances() {
            match (&start_row, &v.start_row) {
                (Some(_), Some(sv)) => check_finite("start row variance", sv, n_var, true)?,
                (None, None) => {}
                _ => {
                    return Err(TaskHmmError::BadLeaves {
                        message: "a start row variance is given exactly when there is a start row".into(),
                    });
                }
            }
            for name in leaves.keys() {
                let Some(var) = v.leaves.get(name) else {
                    return Err(TaskHmmError::BadLeaves { message: format!("leaf `{name}` has no variance") });
                };
                check_finite(&format!("leaf `{name}` variance"), var, n_var, true)?;
            }
            if let Some(extra) = v.leaves.keys().find(|n| !leaves.contains_key(*n)) {
                return Err(TaskHmmError::BadLeaves { message: format!("variance of unknown leaf `{extra}`") });
            }
        }
        for (name, p) in &leaves {
            signature(&format!("leaf `{name}` signature"), &p.signature)?;
            check_probabilities(&format!("leaf `{name}` stay"), &p.stay, duration_states)?;
            if p.stay.last().is_some_and(|&x| x >= 1.0) {
                return Err(TaskHmmError::BadLeaves {
                    message: format!(
                        "leaf `{name}` stays with probability 1 from frame {duration_states} on: it would never end"
                    ),
                });
            }
        }
        Ok(Self {
            n_features,
            start_row,
            family,
            duration_states,
            duration_kind: DurationKind::Counts,
            leaves,
            trained_on,
            deviations: None,
        })
    }

    /// The same leaves with their [`LeafParams::stay`] read as `kind`
    /// (default [`DurationKind::Counts`]).
    ///
    /// # Errors
    /// [`TaskHmmError::BadLeaves`] for phases without duration states, or a
    /// phase that stays with probability 1 (the leaf would never end).
    pub fn with_duration_kind(mut self, kind: DurationKind) -> Result<Self, TaskHmmError> {
        if kind == DurationKind::Phases {
            if self.duration_states == 0 {
                return Err(TaskHmmError::BadLeaves { message: "phase-type durations need at least 1 phase".into() });
            }
            for (name, p) in &self.leaves {
                if let Some(i) = p.stay.iter().position(|&x| x >= 1.0) {
                    return Err(TaskHmmError::BadLeaves {
                        message: format!("leaf `{name}` stays in phase {i} with probability 1: it would never end"),
                    });
                }
            }
        }
        self.duration_kind = kind;
        Ok(self)
    }

    /// What [`LeafParams::stay`] describes.
    #[must_use]
    pub fn duration_kind(&self) -> DurationKind {
        self.duration_kind
    }

    /// The same leaves with deviation states at `rates` (`None`: the strict
    /// model, a person who follows the task exactly).
    ///
    /// # Errors
    /// [`TaskHmmError::BadLeaves`] for rates that are not valid
    /// ([`DeviationRates::validate`]).
    pub fn with_deviations(mut self, rates: Option<DeviationRates>) -> Result<Self, TaskHmmError> {
        if let (Some(r), Family::Mixed(_)) = (&rates, &self.family) {
            self.check_mixed_rows(r)?;
            self.deviations = rates;
            return Ok(self);
        }
        if let Some(r) = rates.as_ref().filter(|_| self.family == Family::Poisson) {
            r.validate_rates()?;
            let foreign = r.foreign_rates.as_deref().ok_or_else(|| TaskHmmError::BadLeaves {
                message: "deviation rates of Poisson signatures need the foreign row's rates (`foreign_rates`)".into(),
            })?;
            if r.gaussian.is_some() {
                return Err(TaskHmmError::BadLeaves {
                    message: "deviation rates with Gaussian rows for Poisson signatures".into(),
                });
            }
            check_rates("deviation rates: the pause signature", &r.pause_signature, self.n_features)?;
            check_rates("deviation rates: the foreign rates", foreign, self.n_features)?;
            self.deviations = rates;
            return Ok(self);
        }
        if rates.as_ref().is_some_and(|r| r.foreign_rates.is_some()) {
            return Err(TaskHmmError::BadLeaves {
                message: "`foreign_rates` belong to deviation rates of Poisson signatures".into(),
            });
        }
        if let (Some(r), Family::Categorical(sym)) = (&rates, &self.family) {
            if r.gaussian.is_some() {
                return Err(TaskHmmError::BadLeaves {
                    message: "deviation rates with Gaussian rows for categorical signatures".into(),
                });
            }
            r.validate_rates()?;
            check_distributions("deviation rates: the pause signature", &r.pause_signature, sym)?;
            self.deviations = rates;
            return Ok(self);
        }
        if let Some(r) = &rates {
            if self.variances().is_some() != r.gaussian.is_some() {
                return Err(TaskHmmError::BadLeaves {
                    message: if r.gaussian.is_some() {
                        "deviation rates with Gaussian rows for Bernoulli signatures".into()
                    } else {
                        "deviation rates of Gaussian signatures need the pause variances and the foreign row".into()
                    },
                });
            }
            r.validate(self.n_features)?;
        }
        self.deviations = rates;
        Ok(self)
    }

    /// The rows of deviation rates of mixed signatures: the pause
    /// signature laid out as the leaves', Gaussian rows over the Gaussian
    /// features exactly when there are some, foreign rates over the Poisson
    /// features exactly when there are some.
    fn check_mixed_rows(&self, r: &DeviationRates) -> Result<(), TaskHmmError> {
        r.validate_rates()?;
        let features = self.family.features(self.n_features);
        family::check_row("deviation rates: the pause signature", &r.pause_signature, &features)?;
        let n_gauss = family::n_gaussian(&features);
        let n_pois = features.iter().filter(|&&x| x == Feature::Poisson).count();
        match (&r.gaussian, n_gauss) {
            (None, 0) => {}
            (Some(g), n) if n > 0 => {
                check_finite("deviation rates: the pause variance", &g.pause_variance, n, true)?;
                check_finite("deviation rates: the foreign mean", &g.foreign_mean, n, false)?;
                check_finite("deviation rates: the foreign variance", &g.foreign_variance, n, true)?;
            }
            _ => {
                return Err(TaskHmmError::BadLeaves {
                    message:
                        "deviation rates of mixed signatures have Gaussian rows exactly when a feature is Gaussian"
                            .into(),
                });
            }
        }
        match (&r.foreign_rates, n_pois) {
            (None, 0) => Ok(()),
            (Some(rates), n) if n > 0 => check_rates("deviation rates: the foreign rates", rates, n),
            _ => Err(TaskHmmError::BadLeaves {
                message: "deviation rates of mixed signatures have foreign rates exactly when a feature is Poisson"
                    .into(),
            }),
        }
    }

    /// The deviation rates, when the model has deviation states.
    #[must_use]
    pub fn deviations(&self) -> Option<&DeviationRates> {
        self.deviations.as_ref()
    }

    /// Features per frame.
    #[must_use]
    pub fn n_features(&self) -> usize {
        self.n_features
    }

    /// The family of the signatures.
    #[must_use]
    pub fn signature_kind(&self) -> SignatureKind {
        match self.family {
            Family::Bernoulli => SignatureKind::Bernoulli,
            Family::Gaussian(_) => SignatureKind::Gaussian,
            Family::Categorical(_) => SignatureKind::Categorical,
            Family::Poisson => SignatureKind::Poisson,
            Family::Mixed(_) => SignatureKind::Mixed,
        }
    }

    /// The blocks of mixed signatures (`None` for one family).
    #[must_use]
    pub fn blocks(&self) -> Option<&[(SignatureKind, usize)]> {
        if let Family::Mixed(m) = &self.family { Some(&m.blocks) } else { None }
    }

    /// The symbols of each categorical feature: every feature's with
    /// categorical signatures, the categorical features' with mixed ones
    /// (`None` without categorical features).
    #[must_use]
    pub fn symbols(&self) -> Option<&[usize]> {
        self.family.symbols()
    }

    /// The variances of the Gaussian features: every feature's with
    /// Gaussian signatures, the Gaussian features' (in feature order) with
    /// mixed ones (`None` without Gaussian features).
    #[must_use]
    pub fn variances(&self) -> Option<&Variances> {
        self.family.variances()
    }

    /// The start row's signature, when the data have one.
    #[must_use]
    pub fn start_row(&self) -> Option<&[f64]> {
        self.start_row.as_deref()
    }

    /// The number `D` of duration states per leaf (0: one frame per leaf).
    #[must_use]
    pub fn duration_states(&self) -> usize {
        self.duration_states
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
///
/// With `D` duration states per leaf ([`Leaves::duration_states`]), every
/// state `(s, l)` of a leaf that is not final is expanded into `D` hidden
/// states `(s, l, c)`, "in the `c`-th frame of the leaf" (the `D`-th: from
/// the `D`-th frame on): from each, the leaf goes on with probability
/// `stay[c - 1]` (to `c + 1`, or staying at `D`) and otherwise moves on
/// as the tree says. A final state is one hidden state that lasts for ever
/// (its leaf ends with the task: conditioned on frames going on, it goes on).
#[derive(Debug, Clone)]
pub struct TaskHmm {
    states: TaskStates,
    leaves: Leaves,
    hmm: SparseHmm,
    /// What each hidden state stands for.
    hidden: Vec<Hidden>,
    /// The tied duration edge of each hidden state: group `leaf * D + c - 1`
    /// (the strict model).
    tied: Vec<Option<TiedEdge>>,
    /// The parameters of the robust model, with its pause and foreign groups.
    robust: Option<(hmm_core::sparse::ParametricEdges, usize, usize)>,
    /// How its likelihood reads a recording ([`TaskHmm::with_ending`]).
    ending: Ending,
}

impl TaskHmm {
    /// The model of `task` with learned `leaves` (learned on this task or
    /// on another built from the same leaves: transfer). No data are used.
    ///
    /// # Errors
    /// [`TaskHmmError::UnknownLeaf`] for a leaf of `task` that `leaves` has
    /// no parameters for; [`TaskHmmError::TooManyStates`].
    pub fn new(task: &Task, leaves: &Leaves) -> Result<Self, TaskHmmError> {
        Self::reading(task, leaves, Ending::Open)
    }

    /// The same leaves laid out on `task` (the training task or another
    /// built from the same leaves: transfer), reading recordings as this
    /// model does ([`TaskHmm::ending`]); [`TaskHmm::new`] reads them as
    /// open.
    ///
    /// # Errors
    /// As [`TaskHmm::new`].
    pub fn on(&self, task: &Task) -> Result<Self, TaskHmmError> {
        Self::reading(task, &self.leaves, self.ending)
    }

    /// [`TaskHmm::new`] with its likelihood reading recordings as `ending`
    /// says ([`TaskHmm::with_ending`]), built once.
    pub(crate) fn reading(task: &Task, leaves: &Leaves, ending: Ending) -> Result<Self, TaskHmmError> {
        let params = leaf_params(task.name(), task.leaves().iter().map(|l| &l.name), leaves)?;
        let states = TaskStates::new(task, leaves.start_row.is_some())?;
        Self::build(states, leaves.clone(), &params, ending)
    }

    /// The model with its likelihood reading recordings as `ending` says,
    /// for a robust model (the strict one has no state after the task, and
    /// is returned as it is: its [`TaskHmm::ending`] stays
    /// [`Ending::Open`]). [`Ending::Open`] (what [`TaskHmm::new`] builds): a
    /// recording may stop before the task is over or go on after
    /// it (the end state emits the pause row). [`Ending::WithTask`]: every
    /// recording ends with the task; its end state emits no frame, and
    /// every path ends by entering it after the last frame
    /// (hmm-core's end states), in the likelihood, EM and decoding: a
    /// recording cut before the task is over is then explained only by
    /// skipping the steps left. On recordings that each hold one whole
    /// task, EM learns each kind's rate near the truth, where the open
    /// reading lets the pause row take other kinds' frames.
    ///
    /// # Errors
    /// As [`TaskHmm::new`].
    pub fn with_ending(self, ending: Ending) -> Result<Self, TaskHmmError> {
        if self.robust.is_none() || ending == self.ending {
            return Ok(self);
        }
        let params = leaf_params(self.states.task(), self.states.leaf_names(), &self.leaves)?;
        Self::build(self.states, self.leaves, &params, ending)
    }

    /// How the likelihood reads a recording ([`TaskHmm::with_ending`]).
    #[must_use]
    pub fn ending(&self) -> Ending {
        self.ending
    }

    /// The sparse HMM of `states` with the per-leaf `params` (by leaf id):
    /// the robust layout when `leaves` has deviation rates (module
    /// `deviations`), the task's own states otherwise.
    fn build(states: TaskStates, leaves: Leaves, params: &[LeafParams], ending: Ending) -> Result<Self, TaskHmmError> {
        // The Gaussian features' variances by leaf id, and the start row's.
        let leaf_var = leaves.variances().map(|v| {
            let by_id: Vec<&[f64]> =
                states.leaf_names().iter().map(|n| v.leaves.get(n).map_or(&[][..], Vec::as_slice)).collect();
            (by_id, v.start_row.as_deref())
        });
        if let Some(dev) = &leaves.deviations {
            let lay = deviations::layout(
                &states,
                params,
                (leaves.duration_states, leaves.duration_kind),
                leaves.start_row.as_deref(),
                leaf_var.as_ref().map(|(l, s)| (l.as_slice(), *s)),
                &leaves.family.features(leaves.n_features),
                dev,
                ending == Ending::WithTask,
            )?;
            let robust = Some((lay.parameters, lay.pause_group, lay.foreign_group));
            return Ok(Self { states, leaves, hmm: lay.hmm, hidden: lay.hidden, tied: Vec::new(), robust, ending });
        }
        let n_leaves = params.len();
        let (f, d) = (leaves.n_features, leaves.duration_states);
        // Hidden states of each pair: `first[p] .. first[p + 1]`.
        let mut first = Vec::with_capacity(states.len() + 1);
        let mut pair = Vec::new();
        for p in 0..states.len() {
            first.push(pair.len());
            let n = if states.leaf(p).is_some() && !states.is_final(p) { d.max(1) } else { 1 };
            pair.extend(std::iter::repeat_n(p, n));
        }
        first.push(pair.len());
        let k = pair.len();
        if k > crate::MAX_STATES {
            return Err(TaskHmmError::TooManyStates {
                task: states.task().to_owned(),
                states: k,
                limit: crate::MAX_STATES,
            });
        }
        let mut start = vec![0.0; k];
        for &(p, prob) in states.first() {
            start[first[p]] = prob;
        }
        let mut rows = Vec::with_capacity(k);
        let mut groups = Vec::with_capacity(k);
        let mut tied = Vec::with_capacity(k);
        for (h, &p) in pair.iter().enumerate() {
            let leaf = states.leaf(p);
            groups.push(leaf.unwrap_or(n_leaves));
            if states.is_final(p) {
                rows.push(vec![(h, 1.0)]);
                tied.push(None);
                continue;
            }
            let moves = states.next(p).iter().map(|&(q, prob)| (first[q], prob));
            match leaf.filter(|_| d > 0) {
                Some(l) => {
                    let c = h - first[p];
                    let rho = params[l].stay[c];
                    let last = c + 1 == d;
                    let row = match leaves.duration_kind {
                        // On to the next count (the last: itself), or the leaf ends.
                        DurationKind::Counts => {
                            let mut row = vec![(if last { h } else { h + 1 }, rho)];
                            row.extend(moves.map(|(j, prob)| (j, (1.0 - rho) * prob)));
                            row
                        }
                        // The phase goes on, or the next begins (after the last: the leaf ends).
                        DurationKind::Phases if last => {
                            let mut row = vec![(h, rho)];
                            row.extend(moves.map(|(j, prob)| (j, (1.0 - rho) * prob)));
                            row
                        }
                        DurationKind::Phases => vec![(h, rho), (h + 1, 1.0 - rho)],
                    };
                    tied.push(Some(TiedEdge { group: l * d + c, to: row[0].0 }));
                    rows.push(row);
                }
                None => {
                    rows.push(moves.collect());
                    tied.push(None);
                }
            }
        }
        let n_groups = n_leaves + usize::from(states.start_row());
        let hmm = if leaves.family == Family::Bernoulli {
            let emission = Mat::from_fn(n_groups, f, |g, j| {
                if g < n_leaves { params[g].signature[j] } else { leaves.start_row.as_ref().map_or(0.5, |s| s[j]) }
            });
            SparseHmm::new(start, rows, groups, emission)?
        } else {
            let mut sigs: Vec<&[f64]> = params.iter().map(|p| p.signature.as_slice()).collect();
            sigs.extend(leaves.start_row.as_deref());
            let var: Vec<&[f64]> = match &leaf_var {
                Some((by_id, start)) => {
                    by_id.iter().copied().chain((n_groups > n_leaves).then(|| start.unwrap_or(&[]))).collect()
                }
                None => vec![&[]; n_groups],
            };
            let emission = family::emission_of(&leaves.family.features(f), &sigs, &var)?;
            SparseHmm::with_family(start, rows, groups.into_iter().map(Some).collect(), emission)?
        };
        let hidden = pair
            .iter()
            .enumerate()
            .map(|(h, &p)| {
                if states.leaf(p).is_none() {
                    Hidden::Start { pair: p }
                } else {
                    Hidden::Step { pair: p, frame: h - first[p] }
                }
            })
            .collect();
        Ok(Self { states, leaves, hmm, hidden, tied, robust: None, ending: Ending::Open })
    }

    /// The [`TaskStates`] index of hidden state `k` of [`TaskHmm::hmm`]
    /// when its frames are a step of the task or a repeat of one (`None`
    /// for the other deviation states, the end state and the silent ones).
    #[must_use]
    pub fn pair(&self, k: usize) -> Option<usize> {
        self.hidden[k].step_pair()
    }

    /// What hidden state `k` stands for.
    #[must_use]
    pub fn hidden(&self, k: usize) -> Hidden {
        self.hidden[k]
    }

    /// Whether the model has states for people who deviate from the task.
    #[must_use]
    pub fn is_robust(&self) -> bool {
        self.robust.is_some()
    }

    /// The task's states (execution state and leaf); with duration
    /// states, several hidden states of [`TaskHmm::hmm`] belong to one of
    /// them ([`TaskHmm::pair`]).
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
    pub(crate) fn explain_error<S: Frames>(&self, e: HmmError, seqs: &[S]) -> TaskHmmError {
        match e {
            HmmError::ImpossibleSequence { sequence } => {
                let frames = seqs.get(sequence).map_or(0, Frames::len);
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
    pub fn log_likelihoods<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<f64>, TaskHmmError> {
        Ok(self.hmm.log_likelihoods(seqs, par)?)
    }

    /// The most probable path of each sequence, read frame by frame: what
    /// each frame is (a step of a leaf, a repeat, a pause, a foreign action,
    /// a swapped step) and the leaves skipped just before it (Viterbi).
    ///
    /// # Errors
    /// As [`TaskHmm::viterbi_paths`].
    pub fn decode<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<Vec<DecodedFrame>>, TaskHmmError> {
        Ok(self.decode_paths(seqs, par)?.into_iter().map(|(_, frames)| frames).collect())
    }

    /// [`TaskHmm::viterbi_paths`] and [`TaskHmm::decode`] of the same paths
    /// together, from one Viterbi pass: each sequence's most probable path
    /// (states and log-probability) and what each of its frames is.
    ///
    /// # Errors
    /// As [`TaskHmm::viterbi_paths`].
    pub fn decode_paths<S: Frames>(
        &self,
        seqs: &[S],
        par: Par,
    ) -> Result<Vec<(hmm_core::ViterbiPath, Vec<DecodedFrame>)>, TaskHmmError> {
        let paths = self.viterbi_paths(seqs, par)?;
        Ok(paths
            .into_iter()
            .map(|p| {
                let frames = self.read_path(&p.states);
                (p, frames)
            })
            .collect())
    }

    /// [`TaskHmm::decode`] of one path of hidden states.
    fn read_path(&self, path: &[usize]) -> Vec<DecodedFrame> {
        let st = &self.states;
        let name = |k: usize| st.leaf_name(k).map(str::to_owned);
        // The leaves done once a state's action ends, and before a new step.
        let after = |h: Hidden| -> Option<&[String]> { h.pair_after().map(|pair| st.key(pair).done.as_slice()) };
        let mut out = Vec::with_capacity(path.len());
        for (t, &h) in path.iter().enumerate() {
            let hid = self.hidden[h];
            let (kind, leaf) = match hid {
                Hidden::Step { pair, .. } | Hidden::Repeat { pair } | Hidden::SwapSecond { pair, .. } => {
                    (hid.kind(), name(pair))
                }
                Hidden::SwapFirst { next, .. } => (hid.kind(), name(next)),
                _ => (hid.kind(), None),
            };
            let prev = (t > 0).then(|| self.hidden[path[t - 1]]);
            // A new step begins: its leaves done before, against those done
            // after the previous frame's action.
            let begins = match (prev, hid) {
                (Some(Hidden::Step { pair: a, .. }), Hidden::Step { pair: b, frame: 0 }) => a != b,
                (Some(p), Hidden::SwapFirst { .. }) => p != hid,
                (Some(_), Hidden::Step { frame: 0, .. }) => true,
                _ => false,
            };
            let before: Option<Vec<String>> = match hid {
                Hidden::Step { pair, .. } => {
                    let k = st.key(pair);
                    Some(k.done.iter().filter(|&n| Some(n) != k.leaf.as_ref()).cloned().collect())
                }
                Hidden::SwapFirst { pair, .. } => {
                    let k = st.key(pair);
                    Some(k.done.iter().filter(|&n| Some(n) != k.leaf.as_ref()).cloned().collect())
                }
                _ => None,
            };
            let skipped = match (begins, before, prev.and_then(after)) {
                (true, Some(before), Some(done)) => before.into_iter().filter(|n| !done.contains(n)).collect(),
                _ => Vec::new(),
            };
            out.push(DecodedFrame { kind, leaf, skipped });
        }
        out
    }

    /// Whether the most probable path of each sequence ends with the task
    /// complete: its last frame a step (or a deviation after a step) from
    /// which no step remains, or after the task. A recording the model
    /// explains only as unfinished ends before the task does; recordings
    /// are read as possible prefixes (online, a task is under way), so
    /// nothing else says so.
    ///
    /// # Errors
    /// As [`TaskHmm::viterbi_paths`].
    pub fn finished<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<bool>, TaskHmmError> {
        let paths = self.viterbi_paths(seqs, par)?;
        Ok(paths
            .iter()
            .map(|p| match p.states.last().map(|&h| self.hidden[h]) {
                Some(Hidden::End) => true,
                Some(h) => h.pair_after().is_some_and(|pair| self.states.is_final(pair)),
                None => false,
            })
            .collect())
    }

    /// The most probable state path of each sequence, as state indices
    /// (see [`TaskStates`]), with its log-probability.
    ///
    /// # Errors
    /// [`TaskHmmError::Impossible`] naming the first sequence that the task
    /// cannot produce.
    pub fn viterbi_paths<S: Frames>(&self, seqs: &[S], par: Par) -> Result<Vec<hmm_core::ViterbiPath>, TaskHmmError> {
        self.hmm.viterbi_paths(seqs, par).map_err(|e| self.explain_error(e, seqs))
    }
}

/// EM iterations of every restart of the robust model before only the best goes on.
const SCOUT_ITERATIONS: usize = 10;

/// One frame of a decoded sequence ([`TaskHmm::decode`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DecodedFrame {
    /// What the frame is: `start`, `step`, `repeat`, `pause`, `foreign`,
    /// `swap` (a step out of the tree's order) or `end` (after the task);
    /// as `obsgen`'s frame kinds.
    pub kind: &'static str,
    /// The leaf whose frame it is (steps, repeats, swapped steps).
    pub leaf: Option<String>,
    /// The leaves skipped just before this frame (sorted by name).
    pub skipped: Vec<String>,
}

/// How long leaves last.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum Durations {
    /// Chosen from the data, with `m` the mean frames per leaf (sequence
    /// lengths, less the start row, over the task's expected number of
    /// leaves):
    /// * [`Durations::OneFrame`] when the data have one frame per leaf
    ///   (`m` is 1 and no sequence is longer than the longest trajectory);
    /// * [`Durations::Learn`] with `ceil(2 m)` states (at least 2) when
    ///   `m <= 8`: short leaves, whose every frame count gets its own
    ///   continuation probability;
    /// * [`Durations::Phases`] otherwise, with `P = ceil(1 / cv^2)` phases
    ///   (at least 2, at most 8 and at most `m / 2`), `cv^2 = n var(L) /
    ///   mean(L)^2` the squared coefficient of variation of one leaf's
    ///   frames estimated from the sequence lengths `L` of `n` leaves each
    ///   (`n` the task's expected length): `P` phases reach any duration
    ///   whose `cv` is at least `1 / sqrt(P)`, whatever its scale.
    #[default]
    Auto,
    /// One frame per leaf (the paper's setting).
    OneFrame,
    /// Learned per leaf by EM, with this many duration states (at least 1):
    /// 1 is one self-transition per leaf (a geometric duration), `D` a
    /// duration of any shape up to `D` frames with a geometric tail
    /// ([`DurationKind::Counts`]). The cost grows with `D`.
    Learn {
        /// Duration states per leaf.
        states: usize,
    },
    /// Learned per leaf by EM as this many phases in turn, each with a
    /// self-transition ([`DurationKind::Phases`]): durations of any scale
    /// at the cost of `phases` states per leaf (a leaf lasts at least
    /// `phases` frames).
    Phases {
        /// Phases per leaf (at least 1).
        phases: usize,
    },
}

impl std::str::FromStr for Durations {
    type Err = String;

    /// `auto`, `0` (one frame per leaf), `N` (`N` duration states,
    /// [`Durations::Learn`]) or `phases:P` ([`Durations::Phases`]).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || format!("durations `{s}`: expected `auto`, a number of duration states, or `phases:P` (P >= 1)");
        match s.trim() {
            "auto" => Ok(Durations::Auto),
            t => match t.strip_prefix("phases:") {
                Some(p) => match p.trim().parse::<usize>() {
                    Ok(phases) if phases >= 1 => Ok(Durations::Phases { phases }),
                    _ => Err(bad()),
                },
                None => t.parse::<usize>().map(Durations::states).map_err(|_| bad()),
            },
        }
    }
}

impl fmt::Display for Durations {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Durations::Auto => write!(f, "auto"),
            Durations::OneFrame => write!(f, "0"),
            Durations::Learn { states } => write!(f, "{states}"),
            Durations::Phases { phases } => write!(f, "phases:{phases}"),
        }
    }
}

/// The longest mean frames per leaf for which [`Durations::Auto`] learns a
/// continuation probability per frame count; longer leaves get phases.
pub const AUTO_COUNTS_UP_TO: f64 = 8.0;
/// The most phases [`Durations::Auto`] chooses.
pub const AUTO_MAX_PHASES: usize = 8;

impl Durations {
    /// `states` duration states per leaf: [`Durations::OneFrame`] for 0,
    /// [`Durations::Learn`] otherwise.
    #[must_use]
    pub fn states(states: usize) -> Durations {
        if states == 0 { Durations::OneFrame } else { Durations::Learn { states } }
    }

    /// What [`Durations::Auto`] picks for sequences of lengths `lens` (start
    /// row included when `start_row`) of a task of `expected_leaves` leaves
    /// on average, whose longest trajectory has `longest` frames; any other
    /// setting is returned as it is.
    #[must_use]
    pub fn resolve(self, lens: &[usize], start_row: bool, expected_leaves: f64, longest: usize) -> Durations {
        if self != Durations::Auto || lens.is_empty() {
            return self;
        }
        let offset = usize::from(start_row) as f64;
        let n = lens.len() as f64;
        let mean_len = lens.iter().sum::<usize>() as f64 / n;
        let per_leaf = (mean_len - offset) / expected_leaves;
        let too_long = lens.iter().any(|&l| l > longest);
        if !too_long && per_leaf <= 1.0 + 1e-9 {
            return Durations::OneFrame;
        }
        if per_leaf <= AUTO_COUNTS_UP_TO {
            return Durations::Learn { states: ((2.0 * per_leaf).ceil() as usize).clamp(2, 16) };
        }
        let var = lens.iter().map(|&l| (l as f64 - mean_len).powi(2)).sum::<f64>() / n;
        let body = mean_len - offset;
        let cv2 = expected_leaves * var / (body * body);
        let by_cv = if cv2 > 0.0 { (1.0 / cv2).ceil().min(AUTO_MAX_PHASES as f64) as usize } else { AUTO_MAX_PHASES };
        let by_mean = (per_leaf / 2.0).floor() as usize;
        Durations::Phases { phases: by_cv.min(by_mean).clamp(2, AUTO_MAX_PHASES) }
    }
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
    /// A flat start along the task: every sequence (after its start row)
    /// cut into equal segments, one per leaf of the task's most probable
    /// trajectory in its order, and each leaf's signature the mean of its
    /// segments' frames, shrunk a tenth towards 0.5 (one deterministic run:
    /// no restarts). Where the order varies (Parallel children), the
    /// leaves start from a blend that EM separates.
    Segmental,
}

/// Settings of [`fit`]. Build with [`TaskFitConfig::new`] and the `with_*` methods.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct TaskFitConfig {
    /// Every sequence starts with one all-zero frame (default true, as in the paper).
    pub start_row: bool,
    /// Durations (default [`Durations::Auto`]).
    pub durations: Durations,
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
    /// States for people who deviate from the task, their rates learned by
    /// EM (module `deviations`; default true: the robust model, which on
    /// clean recordings learns rates near 0 and predicts as the strict one;
    /// false, or [`TaskFitConfig::strict`]: the strict model, one path per
    /// trajectory the tree allows).
    pub deviations: bool,
    /// How the robust model's likelihood reads the recordings
    /// ([`TaskHmm::with_ending`]; default [`Ending::WithTask`], as
    /// predictions read them): every recording holds one whole task, as
    /// simulated ones do, and EM fits them as they were drawn (each kind's
    /// rate near the truth, and in fewer iterations than the open reading).
    /// [`Ending::Open`] for recordings that may stop before the task is over
    /// or go on after it.
    pub ending: Ending,
    /// The family of the signatures (default Bernoulli, the paper's binary
    /// features). [`SignatureKind::Gaussian`] fits a mean and a variance
    /// per leaf and feature (hmmlearn's default priors on the variances),
    /// [`SignatureKind::Categorical`] each leaf's distribution over each
    /// feature's symbols (their counts from the data, a Dirichlet prior of
    /// `1 + emission_floor`), [`SignatureKind::Poisson`] a rate per leaf and
    /// feature (hmmlearn's rate prior at `emission_floor`); all three from
    /// [`SignatureInit::Segmental`] whatever [`TaskFitConfig::init`] says.
    /// Deviation states work with every family (module `deviations`).
    pub signatures: SignatureKind,
    /// The blocks of [`SignatureKind::Mixed`] signatures, `(kind,
    /// features)` in feature order (empty for one family): each block's
    /// family fitted as above, the blocks independent given the leaf.
    pub blocks: Vec<(SignatureKind, usize)>,
    /// How EM moves between iterations (default `None`: plain EM for the
    /// strict model with one frame per leaf or per-count durations;
    /// [`hmm_core::Acceleration::Squarem`] for the robust model and for
    /// phase-type durations, whose tied rates and stays converge slowly:
    /// 2 to 3 times fewer E-steps to the same tolerance, docs/PERFORMANCE.md).
    pub acceleration: Option<Acceleration>,
}

impl Default for TaskFitConfig {
    fn default() -> Self {
        Self::new()
    }
}

impl TaskFitConfig {
    /// The defaults: the robust model (deviation states), Bernoulli
    /// signatures, durations chosen by the data, 4 restarts.
    #[must_use]
    pub fn new() -> Self {
        Self {
            start_row: true,
            durations: Durations::Auto,
            max_iterations: 200,
            tolerance: 1e-7,
            restarts: 4,
            seed: 0,
            init: SignatureInit::Random,
            emission_floor: 1e-3,
            parallelism: Par::Seq,
            deviations: true,
            ending: Ending::WithTask,
            acceleration: None,
            signatures: SignatureKind::Bernoulli,
            blocks: Vec::new(),
        }
    }
    /// The defaults without deviation states: the strict model, whose
    /// paths are exactly the trajectories the tree allows (a fortieth of
    /// the robust model's cost per EM iteration).
    #[must_use]
    pub fn strict() -> Self {
        Self { deviations: false, ..Self::new() }
    }
    /// Sets [`TaskFitConfig::signatures`] (one family for every feature;
    /// [`TaskFitConfig::with_signature_blocks`] for mixed ones).
    #[must_use]
    pub fn with_signatures(mut self, v: SignatureKind) -> Self {
        self.signatures = v;
        self.blocks.clear();
        self
    }
    /// Mixed signatures: blocks of consecutive features of different
    /// families, `(kind, features)` in feature order
    /// ([`TaskFitConfig::blocks`]); neighbouring blocks of one kind are
    /// merged, and one block is that family alone.
    #[must_use]
    pub fn with_signature_blocks(mut self, blocks: Vec<(SignatureKind, usize)>) -> Self {
        let mut merged: Vec<(SignatureKind, usize)> = Vec::with_capacity(blocks.len());
        for (kind, n) in blocks {
            match merged.last_mut() {
                Some(last) if last.0 == kind && kind != SignatureKind::Mixed => last.1 += n,
                _ => merged.push((kind, n)),
            }
        }
        let blocks = merged;
        if let [(kind, _)] = blocks.as_slice() {
            return self.with_signatures(*kind);
        }
        self.signatures = SignatureKind::Mixed;
        self.blocks = blocks;
        self
    }

    /// The family of the signatures a fit of `sequences` (of `f` features)
    /// learns, before any variance is known: each categorical feature's
    /// symbols from the data.
    fn family_of<S: Frames>(&self, sequences: &[S], f: usize) -> Result<Family, TaskHmmError> {
        let placeholder = || Variances { leaves: BTreeMap::new(), start_row: None };
        Ok(match self.signatures {
            SignatureKind::Bernoulli => Family::Bernoulli,
            SignatureKind::Gaussian => Family::Gaussian(placeholder()),
            SignatureKind::Categorical => Family::Categorical(data_symbols(sequences, f)?),
            SignatureKind::Poisson => Family::Poisson,
            SignatureKind::Mixed => {
                let mut m = MixedSignatures { blocks: self.blocks.clone(), symbols: Vec::new(), variances: None };
                family::check_shapes(&m.blocks, f)?;
                let mut at = 0;
                for &(kind, count) in &self.blocks {
                    if kind == SignatureKind::Categorical {
                        m.symbols.extend(data_symbols_of(sequences, f, at..at + count)?);
                    }
                    at += count;
                }
                if self.blocks.iter().any(|b| b.0 == SignatureKind::Gaussian) {
                    m.variances = Some(placeholder());
                }
                Family::Mixed(m)
            }
        })
    }
    /// Sets [`TaskFitConfig::acceleration`].
    #[must_use]
    pub fn with_acceleration(mut self, v: Acceleration) -> Self {
        self.acceleration = Some(v);
        self
    }

    /// The acceleration a fit uses: the one set, or the default for a
    /// model with (`phases`) or without phase-type durations.
    fn acceleration_for(&self, phases: bool) -> Acceleration {
        self.acceleration.unwrap_or(if phases || self.deviations { Acceleration::Squarem } else { Acceleration::None })
    }
    /// Sets [`TaskFitConfig::deviations`].
    #[must_use]
    pub fn with_deviations(mut self, v: bool) -> Self {
        self.deviations = v;
        self
    }
    /// Sets [`TaskFitConfig::start_row`].
    #[must_use]
    pub fn with_start_row(mut self, v: bool) -> Self {
        self.start_row = v;
        self
    }
    /// Sets [`TaskFitConfig::durations`].
    #[must_use]
    pub fn with_durations(mut self, v: Durations) -> Self {
        self.durations = v;
        self
    }
    /// Sets [`TaskFitConfig::max_iterations`].
    #[must_use]
    pub fn with_max_iterations(mut self, v: usize) -> Self {
        self.max_iterations = v;
        self
    }
    /// Sets [`TaskFitConfig::ending`].
    #[must_use]
    pub fn with_ending(mut self, v: Ending) -> Self {
        self.ending = v;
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
    /// E-steps of the best restart after its first (more than `iterations`
    /// when an accelerated run rejected extrapolations).
    pub e_steps: usize,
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
/// for multi-frame data, one duration per leaf) learned, tied over every
/// state in which the leaf runs.
///
/// # Errors
/// [`TaskHmmError::NoSequences`], [`TaskHmmError::Hmm`] (feature
/// mismatch, bad options), [`TaskHmmError::Impossible`] naming a sequence
/// the task cannot produce (with one frame per leaf: a sequence longer
/// than the task, say).
pub fn fit<S: Frames>(task: &Task, sequences: &[S], cfg: &TaskFitConfig) -> Result<TaskFit, TaskHmmError> {
    let Some(first) = sequences.first() else {
        return Err(TaskHmmError::NoSequences);
    };
    let f = first.n_features();
    // The family, its categorical features' symbols from the data (the
    // Gaussian variances come from the start and then from EM).
    let base = cfg.family_of(sequences, f)?;
    let features = base.features(f);
    let non_bernoulli = base != Family::Bernoulli;
    // A signature nothing is known about: 1/2 per feature, or uniform
    // over each categorical feature's symbols.
    let blank = family::blank(&features);
    let states = TaskStates::new(task, cfg.start_row)?;
    let offset = usize::from(cfg.start_row);
    let lens: Vec<usize> = sequences.iter().map(Frames::len).collect();
    let mean_len = lens.iter().sum::<usize>() as f64 / lens.len() as f64;
    let per_leaf = (mean_len - offset as f64) / task.expected_length();
    let durations = match cfg.durations {
        // The robust model explains a few frames too many by insertions.
        Durations::Auto if cfg.deviations && per_leaf <= 1.5 => Durations::OneFrame,
        other => other.resolve(&lens, cfg.start_row, task.expected_length(), states.longest_one_frame_sequence()),
    };
    let (d, kind) = match durations {
        Durations::Learn { states } => (states.max(1), DurationKind::Counts),
        Durations::Phases { phases } => (phases.max(1), DurationKind::Phases),
        _ => (0, DurationKind::Counts),
    };
    // A geometric duration of the data's mean to start from (phases: the
    // mean shared among them).
    let rho0 = match kind {
        _ if d == 0 => 0.0,
        DurationKind::Counts => (1.0 - 1.0 / per_leaf.max(1.0)).clamp(0.05, 0.95),
        DurationKind::Phases => (1.0 - d as f64 / per_leaf.max(d as f64 + 1.0)).clamp(0.05, 0.999),
    };
    let symmetries = task
        .symmetries()
        .into_iter()
        .map(|g| g.into_iter().map(|(a, b)| (task.leaves()[a].name.clone(), task.leaves()[b].name.clone())).collect())
        .collect();
    let trained_on = TrainedOn { task: task.name().to_owned(), canonical: task.canonical_form(), symmetries };
    // Phase-type durations (strict model): from random signatures, EM on
    // long leaves lands in poor optima (the durations, not the frames, then
    // place the leaves). A fit with geometric durations (one state per
    // leaf, a fraction of the cost) from the segmental start (with the
    // default random init; any other init as given) finds the signatures;
    // the phases start from its signatures and mean durations.
    let warm = (kind == DurationKind::Phases && d > 1 && !cfg.deviations)
        .then(|| {
            let geometric = cfg.clone().with_durations(Durations::Learn { states: 1 }).with_init(
                if cfg.init == SignatureInit::Random || non_bernoulli { SignatureInit::Segmental } else { cfg.init },
            );
            fit(task, sequences, &geometric)
        })
        .transpose()?;
    // The robust model (random init): its restarts cost 40 times the
    // strict model's. The strict model with the same durations, fitted with
    // its restarts, gives the signatures and durations to start from; the
    // robust model then runs once from there.
    let strict_warm = (cfg.deviations && cfg.init == SignatureInit::Random && warm.is_none())
        .then(|| fit(task, sequences, &cfg.clone().with_deviations(false).with_durations(durations)))
        .transpose()?;
    let params: Vec<LeafParams> = task
        .leaves()
        .iter()
        .map(|l| {
            let of = |w: &Option<TaskFit>| w.as_ref().and_then(|w| w.model.leaves().get(&l.name).cloned());
            // The strict model's leaf as it is; the geometric fit's signature
            // with its mean duration shared by the phases.
            of(&strict_warm).unwrap_or_else(|| match of(&warm) {
                Some(p) => {
                    let mean = p.mean_frames(DurationKind::Counts).max(d as f64 + 1.0);
                    LeafParams { signature: p.signature, stay: vec![(1.0 - d as f64 / mean).clamp(0.05, 0.999); d] }
                }
                None => LeafParams { signature: blank.clone(), stay: vec![rho0; d] },
            })
        })
        .collect();
    let warm = warm.or(strict_warm);
    let start_sig = cfg.start_row.then(|| {
        warm.as_ref().and_then(|w| w.model.leaves().start_row().map(<[f64]>::to_vec)).unwrap_or_else(|| blank.clone())
    });
    let segmental = warm.is_none() && (cfg.init == SignatureInit::Segmental || non_bernoulli);
    let mut variances = warm.as_ref().and_then(|w| w.model.leaves().variances().cloned());
    let (params, start_sig) = if segmental {
        let seg = segmental_signatures(&states, sequences, &features);
        let params = params.into_iter().zip(seg.means).map(|(p, signature)| LeafParams { signature, ..p }).collect();
        if family::n_gaussian(&features) > 0 {
            let names = states.leaf_names();
            variances = Some(Variances {
                leaves: names.iter().cloned().zip(seg.variances).collect(),
                start_row: cfg.start_row.then(|| seg.start_variance.clone()),
            });
        }
        (params, start_sig.map(|_| seg.start))
    } else {
        (params, start_sig)
    };
    let named: BTreeMap<String, LeafParams> =
        task.leaves().iter().map(|l| l.name.clone()).zip(params.iter().cloned()).collect();
    let restarts = if warm.is_some() || segmental { 1 } else { cfg.restarts };
    let rates0 = cfg.deviations.then(|| {
        initial_rates(
            DeviationRates::initial(f, if d > 0 { per_leaf } else { 1.0 }),
            &features,
            &params,
            start_sig.as_deref().unwrap_or(&blank),
            variances.as_ref(),
            sequences,
        )
    });
    let family = match variances {
        Some(v) => base.with_variances(v),
        None => base,
    };
    let leaves = Leaves::checked(f, start_sig, d, named, family, trained_on)?;
    let leaves = leaves.with_duration_kind(kind)?.with_deviations(rates0)?;
    let init = TaskHmm::build(states, leaves, &params, cfg.ending)?;
    // The robust model's foreign row stays at its background value; its
    // pause row starts from "a pause shows little" (then is learned).
    let (transitions, fixed, from_model) = match &init.robust {
        Some((spec, pause, foreign)) => (TransitionLearning::Parametric(spec.clone()), vec![*foreign], vec![*pause]),
        None if d > 0 => (TransitionLearning::TiedEdges { edges: init.tied.clone() }, vec![], vec![]),
        None => (TransitionLearning::Fixed, vec![], vec![]),
    };
    // Categorical rows: a Dirichlet prior of `1 + emission_floor`, so that
    // no symbol becomes impossible (the Bernoulli floor's counterpart).
    let mut priors = hmm_core::emission::Priors::default();
    priors.categorical = 1.0 + cfg.emission_floor;
    // Poisson rates: `(floor + N y_j) / N`, never 0 (hmmlearn's
    // `lambdas_prior`, with `lambdas_weight` 0).
    priors.poisson = (cfg.emission_floor, 0.0);
    // Bernoulli blocks of mixed signatures: kept in `[floor, 1 - floor]`.
    priors.bernoulli_floor = cfg.emission_floor;
    let sparse_cfg = SparseFitConfig::new()
        .with_priors(priors)
        .with_max_iterations(cfg.max_iterations)
        .with_tolerance(cfg.tolerance)
        .with_restarts(restarts)
        .with_init(match cfg.init {
            _ if warm.is_some() || segmental => EmissionInit::Model,
            SignatureInit::Data { frames } => EmissionInit::FromData { seed: cfg.seed, frames },
            _ => EmissionInit::Random { seed: cfg.seed },
        })
        .with_emission_floor(cfg.emission_floor)
        .with_learn(SparseLearn { start: false, transitions, emission: true })
        .with_fixed_groups(fixed)
        .with_model_start_groups(from_model)
        .with_parallelism(cfg.parallelism)
        .with_acceleration(cfg.acceleration_for(kind == DurationKind::Phases && d > 0));
    // The robust model costs about 40 times the strict one per iteration,
    // and phase-type durations come with long sequences: every restart runs
    // a few iterations, and only the best goes on to convergence.
    let scouted = init.robust.is_some() || kind == DurationKind::Phases;
    let mut r = if scouted && restarts > 1 && cfg.max_iterations > SCOUT_ITERATIONS {
        let scout = init
            .hmm
            .fit(sequences, &sparse_cfg.clone().with_max_iterations(SCOUT_ITERATIONS))
            .map_err(|e| init.explain_error(e, sequences))?;
        let transitions = match &init.robust {
            Some((spec, _, _)) => TransitionLearning::Parametric(hmm_core::sparse::ParametricEdges {
                values: scout.parameters.clone(),
                ..spec.clone()
            }),
            // Tied edges keep the proportions of the rest of each row, which
            // the scout's M-steps left as they were.
            None => sparse_cfg.learn.transitions.clone(),
        };
        let rest = sparse_cfg
            .with_max_iterations(cfg.max_iterations - SCOUT_ITERATIONS)
            .with_restarts(1)
            .with_init(EmissionInit::Model)
            .with_learn(SparseLearn { start: false, transitions, emission: true });
        let mut r = scout.model.fit(sequences, &rest).map_err(|e| init.explain_error(e, sequences))?;
        // The whole run of the best restart, and every restart's final objective.
        let mut trace = scout.trace;
        trace.extend(r.trace.drain(1..));
        r.iterations = trace.len() - 1;
        r.e_steps += scout.e_steps;
        r.trace = trace;
        let mut objectives = scout.restart_objectives;
        let best = objectives.iter().copied().enumerate().fold(0, |b, (i, o)| if o > objectives[b] { i } else { b });
        objectives[best] = *r.trace.last().expect("a trace");
        r.restart_objectives = objectives;
        r
    } else {
        init.hmm.fit(sequences, &sparse_cfg).map_err(|e| init.explain_error(e, sequences))?
    };
    if let Some(w) = &warm {
        // Its restarts are the warm start's; its cost includes them.
        r.restart_objectives = w.restart_objectives.clone();
        r.e_steps += w.e_steps;
    }
    let n_leaves = task.n_leaves();
    let (e, var) = family::rows_of(r.model.emission())?;
    let row = |g: usize| group_row(&e, g);
    let (rates, stays) = match &init.robust {
        Some((_, pause, _)) => {
            let rows = pause_rows(init.leaves.deviations.as_ref(), var.as_ref(), *pause);
            let (mut rates, stays) = deviations::read_back(&r.parameters, n_leaves, (d, kind), row(*pause), rows);
            rates.foreign_rates = init.leaves.deviations.as_ref().and_then(|d| d.foreign_rates.clone());
            (Some(rates.with_rates_at_least(RATE_FLOOR)), stays)
        }
        None => (None, strict_stays(&init, &r.model, n_leaves, d, rho0, kind)),
    };
    let mut learned = BTreeMap::new();
    for ((l, leaf), stay) in task.leaves().iter().enumerate().zip(stays) {
        learned.insert(leaf.name.clone(), LeafParams { signature: row(l), stay });
    }
    let start_sig = cfg.start_row.then(|| row(n_leaves));
    let unseen_leaves =
        r.empty_groups.iter().filter(|&&g| g < n_leaves).map(|&g| task.leaves()[g].name.clone()).collect();
    let trained_on = init.leaves.trained_on.clone();
    // The family of the leaves fitted from: the Gaussian variances learned.
    let family = match var {
        Some(var) => {
            let vrow = |g: usize| group_row(&var, g);
            init.leaves.family.with_variances(Variances {
                leaves: task.leaves().iter().enumerate().map(|(l, leaf)| (leaf.name.clone(), vrow(l))).collect(),
                start_row: cfg.start_row.then(|| vrow(n_leaves)),
            })
        }
        None => init.leaves.family.clone(),
    };
    let leaves = Leaves::checked(f, start_sig, d, learned, family, trained_on)?;
    let leaves = leaves.with_duration_kind(kind)?.with_deviations(rates)?;
    Ok(TaskFit::of_run(TaskHmm::reading(task, &leaves, cfg.ending)?, r, unseen_leaves))
}

impl TaskFit {
    /// The fit of `model` from the sparse engine's run `r`.
    fn of_run(model: TaskHmm, r: hmm_core::sparse::SparseFitResult, unseen_leaves: Vec<String>) -> Self {
        Self {
            model,
            log_likelihood: r.log_likelihood,
            trace: r.trace,
            iterations: r.iterations,
            e_steps: r.e_steps,
            stop: r.stop,
            restart_objectives: r.restart_objectives,
            unseen_leaves,
        }
    }
}

/// The parameters in `leaves` of the leaves `names` of task `task` (by
/// leaf id).
///
/// # Errors
/// [`TaskHmmError::UnknownLeaf`] for a leaf `leaves` has none for.
fn leaf_params<'a>(
    task: &str,
    names: impl IntoIterator<Item = &'a String>,
    leaves: &Leaves,
) -> Result<Vec<LeafParams>, TaskHmmError> {
    names
        .into_iter()
        .map(|name| {
            leaves.get(name).cloned().ok_or_else(|| TaskHmmError::UnknownLeaf {
                task: task.to_owned(),
                leaf: name.clone(),
                trained_on: leaves.trained_on.task.clone(),
            })
        })
        .collect()
}

/// The least value each deviation rate and stay starts from when a robust
/// model is adapted to another person ([`TaskHmm::adapt_deviations`]).
const ADAPT_FLOOR: f64 = 1e-3;

/// The least value of each deviation rate per step that a fit or an
/// adaptation returns. EM (with acceleration) can land on exactly 0 for a
/// kind the training recordings never show (skips, on clean recordings read
/// as complete), and a recording that needs one, say a test recording with
/// a step missing, would then be impossible: the robust model is there to
/// explain every recording. At 1e-6 a rate costs a recording that does not
/// need it about 1e-6 nats per step.
pub const RATE_FLOOR: f64 = 1e-6;

impl TaskHmm {
    /// Re-fits a robust model's deviation rates to unlabeled `sequences` of
    /// another person doing the same task (`task`, the model's own): the
    /// rates, the pause signature and each leaf's duration are learned by
    /// EM from the model's own values; every leaf's signature, the start
    /// row and the foreign background are kept. `cfg` gives the iterations,
    /// tolerance, emission floor, parallelism and acceleration (one run, no
    /// restarts; by default SQUAREM, as for any robust fit).
    /// A few dozen trajectories suffice: the rates are shared by the whole
    /// task.
    ///
    /// # Errors
    /// [`TaskHmmError::NotRobust`] for a strict model,
    /// [`TaskHmmError::NoSequences`], [`TaskHmmError::Impossible`] and
    /// [`TaskHmmError::Hmm`] as for [`fit`]; [`TaskHmmError::BadLeaves`]
    /// if `task` is not the model's task.
    ///
    /// # Example
    /// ```
    /// # fn main() -> Result<(), Box<dyn std::error::Error>> {
    /// use hmm_core::Sequence;
    /// use obsgen::{Deviations, ObsConfig, Signatures, seed, simulate_many};
    /// use task_hmm::{TaskFitConfig, fit};
    ///
    /// let text = "root = \"top\"\n[leaves.a]\n[leaves.b]\n[leaves.c]\n[nodes.top]\nsequential = [\"a\", \"b\", \"c\"]\n";
    /// let task = htm::Task::from_toml(text, "abc.toml")?;
    /// let sigs = Signatures::for_task(&task, 4, &mut seed::rng(1))?;
    /// let to_seqs = |obs: &ObsConfig, n, s| -> Vec<Sequence> {
    ///     let data = simulate_many(&task, &sigs, obs, n, s).unwrap();
    ///     data.iter().map(|t| Sequence::new(4, t.frames.clone()).unwrap()).collect()
    /// };
    /// let cfg = TaskFitConfig::new().with_restarts(1).with_max_iterations(30);
    /// let clean = fit(&task, &to_seqs(&ObsConfig::new(4), 200, 2), &cfg)?;
    /// let pauser = ObsConfig::new(4).with_deviations("pause=0.3".parse()?);
    /// let adapted = clean.model.adapt_deviations(&task, &to_seqs(&pauser, 50, 3), &cfg)?;
    /// let pause = adapted.model.leaves().deviations().unwrap().pause;
    /// assert!(pause > clean.model.leaves().deviations().unwrap().pause);
    /// # Ok(())
    /// # }
    /// ```
    pub fn adapt_deviations<S: Frames>(
        &self,
        task: &Task,
        sequences: &[S],
        cfg: &TaskFitConfig,
    ) -> Result<TaskFit, TaskHmmError> {
        let Some(dev) = self.leaves.deviations.as_ref().filter(|_| self.robust.is_some()) else {
            return Err(TaskHmmError::NotRobust { task: self.task().to_owned() });
        };
        if sequences.is_empty() {
            return Err(TaskHmmError::NoSequences);
        }
        // The model's own task: its name and its canonical form (the same
        // trajectories with the same probabilities).
        if task.name() != self.task() || task.canonical_form() != self.states.canonical() {
            return Err(TaskHmmError::BadLeaves {
                message: format!(
                    "rates are adapted on the model's own task `{}`, not on `{}`",
                    self.task(),
                    task.name()
                ),
            });
        }
        // A rate EM drove to 0 on the training data (skips, on clean
        // recordings read as complete) would stay 0 under EM, and a frame
        // that needs it would be impossible: the adaptation starts every rate
        // and every stay at least at `ADAPT_FLOOR`.
        let mut floored = dev.clone().with_rates_at_least(ADAPT_FLOOR);
        for s in &mut floored.stay {
            *s = s.clamp(ADAPT_FLOOR, 1.0 - ADAPT_FLOOR);
        }
        let start = TaskHmm::reading(task, &self.leaves.clone().with_deviations(Some(floored))?, self.ending)?;
        let Some((spec, pause, _)) = &start.robust else {
            return Err(TaskHmmError::NotRobust { task: self.task().to_owned() });
        };
        let fixed: Vec<usize> = (0..start.hmm.n_groups()).filter(|g| g != pause).collect();
        let sparse_cfg = SparseFitConfig::new()
            .with_max_iterations(cfg.max_iterations)
            .with_tolerance(cfg.tolerance)
            .with_restarts(1)
            .with_init(EmissionInit::Model)
            .with_emission_floor(cfg.emission_floor)
            .with_learn(SparseLearn {
                start: false,
                transitions: TransitionLearning::Parametric(spec.clone()),
                emission: true,
            })
            .with_fixed_groups(fixed)
            .with_parallelism(cfg.parallelism)
            .with_acceleration(cfg.acceleration.unwrap_or(Acceleration::Squarem));
        let r = start.hmm.fit(sequences, &sparse_cfg).map_err(|e| start.explain_error(e, sequences))?;
        // Emission group `l` is the model's leaf `l`.
        let names = self.states.leaf_names();
        let (f, d) = (self.leaves.n_features, self.leaves.duration_states);
        let (e, var) = family::rows_of(r.model.emission())?;
        let pause_row = group_row(&e, *pause);
        let rows = pause_rows(self.leaves.deviations.as_ref(), var.as_ref(), *pause);
        let (mut rates, stays) =
            deviations::read_back(&r.parameters, names.len(), (d, self.leaves.duration_kind), pause_row, rows);
        rates.foreign_rates = self.leaves.deviations.as_ref().and_then(|d| d.foreign_rates.clone());
        let rates = rates.with_rates_at_least(RATE_FLOOR);
        let mut learned = self.leaves.leaves.clone();
        for (name, stay) in names.iter().zip(stays) {
            if let Some(p) = learned.get_mut(name) {
                p.stay = stay;
            }
        }
        let leaves = Leaves::checked(
            f,
            self.leaves.start_row.clone(),
            d,
            learned,
            self.leaves.family.clone(),
            self.leaves.trained_on.clone(),
        )?
        .with_duration_kind(self.leaves.duration_kind)?
        .with_deviations(Some(rates))?;
        Ok(TaskFit::of_run(TaskHmm::reading(task, &leaves, self.ending)?, r, Vec::new()))
    }
}

/// Each leaf's continuation probabilities, read off the strict model's tied
/// duration edges.
fn strict_stays(
    init: &TaskHmm,
    fitted: &SparseHmm,
    n_leaves: usize,
    d: usize,
    rho0: f64,
    kind: DurationKind,
) -> Vec<Vec<f64>> {
    (0..n_leaves)
        .map(|l| {
            let mut stay = (0..d)
                .map(|c| {
                    // Any hidden state of the leaf at this frame count holds it;
                    // a leaf that is only ever last keeps its start.
                    let g = l * d + c;
                    init.tied
                        .iter()
                        .position(|t| t.is_some_and(|t| t.group == g))
                        .map_or(rho0, |h| fitted.transition(h, init.tied[h].expect("tied").to))
                })
                .collect::<Vec<f64>>();
            kind.keep_ending(&mut stay);
            stay
        })
        .collect()
}

/// The starting signatures of [`SignatureInit::Segmental`].
struct Segmental {
    /// By leaf id.
    means: Vec<Vec<f64>>,
    /// By leaf id, the Gaussian features' variances.
    variances: Vec<Vec<f64>>,
    start: Vec<f64>,
    start_variance: Vec<f64>,
}

/// Smallest starting variance of a Gaussian signature (hmmlearn's
/// `min_covar`; also the smallest starting Poisson rate).
const MIN_VARIANCE: f64 = 1e-3;

/// The signatures of [`SignatureInit::Segmental`] (by leaf id) and of the
/// start row, each feature as its kind wants: a Bernoulli one the
/// segment's mean shrunk a tenth towards 0.5, a Gaussian one its mean (and
/// variance), a Poisson one its mean (at least [`MIN_VARIANCE`], so that
/// no count is impossible), a categorical one its symbol frequencies plus
/// one of each symbol; lost values left out.
fn segmental_signatures<S: Frames>(states: &TaskStates, sequences: &[S], features: &[Feature]) -> Segmental {
    let f = features.len();
    // The most probable trajectory, greedily.
    let mut order = Vec::new();
    let mut next = states.first();
    while let Some(&(k, _)) = next.iter().max_by(|a, b| a.1.total_cmp(&b.1)) {
        order.extend(states.leaf(k));
        next = states.next(k);
    }
    let n = states.leaf_names().len();
    let offset = usize::from(states.start_row());
    // Where each feature's entries begin in a signature.
    let at: Vec<usize> = features.iter().scan(0, |a, x| Some(std::mem::replace(a, *a + x.width()))).collect();
    let width: usize = features.iter().map(|x| x.width()).sum();
    // Per segment (the leaf ids along `order`, the start row `n`): per
    // feature the count of observed values, their sum and sum of squares;
    // per categorical symbol its count.
    let mut acc = vec![vec![(0.0f64, 0.0f64, 0.0f64); f]; n + 1];
    let mut counts = vec![vec![0.0f64; width]; n + 1];
    let mut frame = vec![0.0; f];
    for s in sequences {
        let body = s.len().saturating_sub(offset);
        for t in 0..s.len() {
            let l = if t < offset { n } else { order[((t - offset) * order.len() / body.max(1)).min(order.len() - 1)] };
            s.frame_values(t, &mut frame);
            for (j, &y) in frame.iter().enumerate() {
                if y.is_nan() {
                    continue;
                }
                if let Feature::Categorical(_) = features[j] {
                    counts[l][at[j] + y as usize] += 1.0;
                } else {
                    let a = &mut acc[l][j];
                    *a = (a.0 + 1.0, a.1 + y, a.2 + y * y);
                }
            }
        }
    }
    let row = |l: usize| -> Vec<f64> {
        let mut out = Vec::with_capacity(width);
        for (j, &x) in features.iter().enumerate() {
            let (c, s1, _) = acc[l][j];
            match x {
                Feature::Bernoulli => out.push(if c > 0.0 { 0.05 + 0.9 * s1 / c } else { 0.5 }),
                Feature::Gaussian => out.push(if c > 0.0 { s1 / c } else { 0.0 }),
                Feature::Poisson => out.push((if c > 0.0 { s1 / c } else { 0.0 }).max(MIN_VARIANCE)),
                Feature::Categorical(k) => {
                    let c = &counts[l][at[j]..at[j] + k];
                    let total: f64 = c.iter().sum::<f64>() + k as f64;
                    out.extend(c.iter().map(|x| (x + 1.0) / total));
                }
            }
        }
        out
    };
    let var = |l: usize| -> Vec<f64> {
        features
            .iter()
            .zip(&acc[l])
            .filter(|(x, _)| **x == Feature::Gaussian)
            .map(|(_, &(c, s1, s2))| if c > 0.0 { (s2 / c - (s1 / c).powi(2)).max(MIN_VARIANCE) } else { 1.0 })
            .collect()
    };
    Segmental {
        means: (0..n).map(row).collect(),
        variances: (0..n).map(var).collect(),
        start: row(n),
        start_variance: var(n),
    }
}

/// The deviation rates EM starts from: `r`'s rates and, feature by
/// feature, the pause row where the leaves' means are lowest ("a pause
/// shows little"; Bernoulli features keep `r`'s, categorical ones start as
/// `start` looks: the person before the task), the Gaussian features'
/// pause variance the leaves' mean variance, and the foreign row, fixed,
/// the data's marginal (the Gaussian features' mean and variance, the
/// Poisson features' mean count).
fn initial_rates<S: Frames>(
    mut r: DeviationRates,
    features: &[Feature],
    params: &[LeafParams],
    start: &[f64],
    variances: Option<&Variances>,
    sequences: &[S],
) -> DeviationRates {
    if features.iter().all(|&x| x == Feature::Bernoulli) {
        return r;
    }
    let (mean, var) = deviations::marginal(sequences, features.len(), MIN_VARIANCE);
    let lowest = |at: usize| params.iter().map(|p| p.signature[at]).fold(f64::INFINITY, f64::min);
    let (mut pause, mut gaussian, mut poisson) = (Vec::new(), Vec::new(), Vec::new());
    let mut at = 0;
    for (j, &x) in features.iter().enumerate() {
        match x {
            Feature::Bernoulli => pause.push(r.pause_signature[j]),
            Feature::Gaussian => {
                pause.push(lowest(at));
                gaussian.push(j);
            }
            Feature::Poisson => {
                pause.push(lowest(at).max(MIN_VARIANCE));
                poisson.push(j);
            }
            Feature::Categorical(k) => pause.extend_from_slice(&start[at..at + k]),
        }
        at += x.width();
    }
    r.pause_signature = pause;
    if let Some(v) = variances.filter(|_| !gaussian.is_empty()) {
        let n = params.len() as f64;
        r.gaussian = Some(GaussianRows {
            pause_variance: (0..gaussian.len()).map(|i| v.leaves.values().map(|var| var[i]).sum::<f64>() / n).collect(),
            foreign_mean: gaussian.iter().map(|&j| mean[j]).collect(),
            foreign_variance: gaussian.iter().map(|&j| var[j]).collect(),
        });
    }
    if !poisson.is_empty() {
        r.foreign_rates = Some(poisson.iter().map(|&j| mean[j].max(MIN_VARIANCE)).collect());
    }
    r
}

/// The symbols of each feature of `sequences` for categorical signatures:
/// its largest value plus one (at least 2).
///
/// # Errors
/// [`HmmError::BadValue`] (as [`TaskHmmError::Hmm`]) for a value that is
/// not a symbol `0, 1, ..` (lost values, `NaN`, are allowed).
fn data_symbols<S: Frames>(sequences: &[S], f: usize) -> Result<Vec<usize>, TaskHmmError> {
    data_symbols_of(sequences, f, 0..f)
}

/// [`data_symbols`] of the features `columns` of frames of `f` features.
fn data_symbols_of<S: Frames>(
    sequences: &[S],
    f: usize,
    columns: std::ops::Range<usize>,
) -> Result<Vec<usize>, TaskHmmError> {
    let mut top = vec![2usize; columns.len()];
    let mut frame = vec![0.0; f];
    for (i, s) in sequences.iter().enumerate() {
        for t in 0..s.len() {
            s.frame_values(t, &mut frame);
            for (j, &y) in frame.iter().enumerate().skip(columns.start).take(columns.len()) {
                if y.is_nan() {
                    continue;
                }
                if !(y >= 0.0 && y.fract() == 0.0 && y < 1e6) {
                    return Err(TaskHmmError::Hmm(HmmError::BadValue {
                        sequence: i,
                        frame: t,
                        feature: j,
                        value: y,
                        expected: "a symbol 0, 1, 2, ... (or NaN, lost)",
                    }));
                }
                top[j - columns.start] = top[j - columns.start].max(y as usize + 1);
            }
        }
    }
    Ok(top)
}

/// The Gaussian rows of a fitted robust model's rates: the pause group's
/// variances from the fit, the foreign row kept from the rates it started
/// from (`None` for Bernoulli signatures).
fn pause_rows(start: Option<&DeviationRates>, var: Option<&Mat<f64>>, pause: usize) -> Option<GaussianRows> {
    let (kept, var) = (start?.gaussian.as_ref()?, var?);
    Some(GaussianRows { pause_variance: (0..var.ncols()).map(|j| var[(pause, j)]).collect(), ..kept.clone() })
}

/// Group `g`'s row of [`signatures`] (its whole signature: for
/// categorical ones every feature's distribution, wider than the features).
fn group_row(e: &Mat<f64>, g: usize) -> Vec<f64> {
    (0..e.ncols()).map(|j| e[(g, j)]).collect()
}
