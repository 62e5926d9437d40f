//! The observation simulator of the paper: each leaf of a task has a
//! *signature* of `F` probabilities, and every time the leaf is executed it
//! emits binary frames whose feature `j` is Bernoulli(`p_j`), independently.
//!
//! * [`Signatures`]: per-leaf probabilities keyed by leaf **name**, so two
//!   tasks built from the same leaves (the transfer task) share them.
//! * [`ObsConfig`], [`simulate`]: one noisy [`Trajectory`] from a task, with
//!   the paper's all-zero start row, optional multi-frame leaf durations and
//!   people who deviate from the task ([`Deviations`]: pauses, repeats,
//!   skipped steps, foreign actions, swapped steps; module [`deviation`]).
//! * [`Features`], [`Dropout`] (module [`sensor`]): Gaussian features (the
//!   signature as the mean), categorical ones (the signature's symbol, seen
//!   at an accuracy) or counts (Poisson, the signature times a scale)
//!   instead of binary ones, and features the sensors lose (`NaN` in
//!   [`Trajectory::values`]).
//! * [`Dataset`]: an unlabeled training set, a fresh test set, and labeled
//!   demonstrations drawn with replacement from the training set.
//! * [`seed`]: named, portable seeds. Every random draw comes from a
//!   ChaCha8 generator seeded by a value derived from a master seed and a
//!   path (`derive(master, &[run, purpose, index])`), never from a shared
//!   stream, so any trajectory of any run can be recomputed alone, and the
//!   same seed gives the same data on every platform and version.
//!
//! ```
//! use obsgen::{seed, simulate, ObsConfig, Signatures};
//! let task = htm::Task::from_toml(
//!     "root = \"s\"\n[leaves.a]\n[leaves.b]\n[nodes.s]\nparallel = [\"a\", \"b\"]\n",
//!     "two.toml",
//! )?;
//! let sigs = Signatures::for_task(&task, 5, &mut seed::rng(seed::derive(7, &[0])))?;
//! let cfg = ObsConfig::new(5);
//! let t = simulate(&task, &sigs, &cfg, &mut seed::rng(seed::derive(7, &[1])))?;
//! assert_eq!(t.n_frames(), 3); // the all-zero start row, then one frame per leaf
//! assert_eq!(t.frame(0), &[0, 0, 0, 0, 0]);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::collections::BTreeMap;

use htm::{LeafId, Task};
use rand::Rng;

pub mod deviation;
pub mod seed;
pub mod sensor;

pub use deviation::{Deviations, FOREIGN_PROBABILITY, FrameKind, IDLE_PROBABILITY, Kind as DeviationKind};
pub use sensor::{Dropout, Features};

/// Everything that can go wrong in `obsgen`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ObsError {
    /// Zero features were asked for.
    #[error("the number of features must be at least 1")]
    NoFeatures,
    /// A leaf has no signature.
    #[error("leaf `{leaf}` has no signature")]
    MissingSignature {
        /// The leaf.
        leaf: String,
    },
    /// A signature has the wrong length.
    #[error("leaf `{leaf}` has a signature of {found} features, expected {expected}")]
    SignatureLength {
        /// The leaf.
        leaf: String,
        /// Features expected.
        expected: usize,
        /// Features found.
        found: usize,
    },
    /// A signature entry is not a probability.
    #[error("leaf `{leaf}`: signature entry {index} = {value} is not in [0, 1]")]
    SignatureValue {
        /// The leaf.
        leaf: String,
        /// Index.
        index: usize,
        /// Value.
        value: f64,
    },
    /// A duration setting is out of range.
    #[error("duration: {0}")]
    BadDuration(String),
    /// A deviation rate is out of range.
    #[error("deviations: {0}")]
    BadDeviation(String),
    /// A feature family setting is out of range.
    #[error("features: {0}")]
    BadFeatures(String),
    /// A dropout setting is out of range.
    #[error("dropout: {0}")]
    BadDropout(String),
    /// Two tasks of a run give a leaf different kinds of part.
    #[error("leaf `{leaf}` is of kind `{}` in one task and `{}` in another", kinds.0, kinds.1)]
    KindConflict {
        /// The leaf.
        leaf: String,
        /// Its two kinds.
        kinds: (String, String),
    },
}

/// Per-leaf feature probabilities, keyed by leaf name.
#[derive(Debug, Clone, PartialEq)]
pub struct Signatures {
    n_features: usize,
    by_leaf: BTreeMap<String, Vec<f64>>,
}

impl Signatures {
    /// Uniform [0, 1) signatures for `names`, drawn in sorted name order so
    /// that the same seed gives every leaf the same signature whatever task
    /// (or order) the names come from.
    ///
    /// # Errors
    /// [`ObsError::NoFeatures`].
    pub fn random<'a, R: Rng + ?Sized>(
        names: impl IntoIterator<Item = &'a str>,
        n_features: usize,
        rng: &mut R,
    ) -> Result<Self, ObsError> {
        if n_features == 0 {
            return Err(ObsError::NoFeatures);
        }
        let mut names: Vec<&str> = names.into_iter().collect();
        names.sort_unstable();
        names.dedup();
        let by_leaf = names.into_iter().map(|n| (n.to_owned(), (0..n_features).map(|_| unit(rng)).collect())).collect();
        Ok(Self { n_features, by_leaf })
    }

    /// Signatures for every leaf of `task`: the file's signature where one is
    /// given, a uniform draw otherwise (all leaves are drawn, in name order,
    /// so given signatures do not shift the others).
    ///
    /// # Errors
    /// [`ObsError::NoFeatures`], [`ObsError::SignatureLength`].
    pub fn for_task<R: Rng + ?Sized>(task: &Task, n_features: usize, rng: &mut R) -> Result<Self, ObsError> {
        Self::for_tasks(&[task], n_features, rng)
    }

    /// [`Signatures::for_task`] over the leaves of several tasks at once (a
    /// leaf shared by name gets one signature), as the transfer setting needs.
    ///
    /// # Errors
    /// [`ObsError::NoFeatures`], [`ObsError::SignatureLength`].
    pub fn for_tasks<R: Rng + ?Sized>(tasks: &[&Task], n_features: usize, rng: &mut R) -> Result<Self, ObsError> {
        let leaves = || tasks.iter().flat_map(|t| t.leaves());
        let mut s = Self::random(leaves().map(|l| l.name.as_str()), n_features, rng)?;
        for l in leaves() {
            if let Some(sig) = &l.signature {
                s.insert(&l.name, sig.clone())?;
            }
        }
        // Leaves of one kind share one signature: the fixed one of a member
        // if there is one, else the draw of the member first by name (so
        // that the other leaves' draws do not move).
        let mut kinds: BTreeMap<&str, Vec<&htm::Leaf>> = BTreeMap::new();
        let mut kind_of: BTreeMap<&str, &str> = BTreeMap::new();
        for l in leaves() {
            let Some(k) = &l.kind else { continue };
            match kind_of.insert(&l.name, k) {
                Some(other) if other != k => {
                    return Err(ObsError::KindConflict { leaf: l.name.clone(), kinds: (other.to_owned(), k.clone()) });
                }
                Some(_) => {}
                None => kinds.entry(k).or_default().push(l),
            }
        }
        for members in kinds.values_mut() {
            members.sort_by(|a, b| a.name.cmp(&b.name));
            let fixed = members.iter().find_map(|l| l.signature.clone());
            let shared = fixed.unwrap_or_else(|| s.by_leaf[&members[0].name].clone());
            for l in members.iter() {
                s.by_leaf.insert(l.name.clone(), shared.clone());
            }
        }
        Ok(s)
    }

    /// Sets (or replaces) one leaf's signature.
    ///
    /// # Errors
    /// [`ObsError::SignatureLength`] or [`ObsError::SignatureValue`].
    pub fn insert(&mut self, leaf: &str, signature: Vec<f64>) -> Result<(), ObsError> {
        if signature.len() != self.n_features {
            return Err(ObsError::SignatureLength {
                leaf: leaf.to_owned(),
                expected: self.n_features,
                found: signature.len(),
            });
        }
        if let Some((index, &value)) = signature.iter().enumerate().find(|(_, v)| !(0.0..=1.0).contains(*v)) {
            return Err(ObsError::SignatureValue { leaf: leaf.to_owned(), index, value });
        }
        self.by_leaf.insert(leaf.to_owned(), signature);
        Ok(())
    }

    /// Features per frame.
    #[must_use]
    pub fn n_features(&self) -> usize {
        self.n_features
    }

    /// The signature of a leaf.
    #[must_use]
    pub fn get(&self, leaf: &str) -> Option<&[f64]> {
        self.by_leaf.get(leaf).map(Vec::as_slice)
    }

    /// All signatures, in name order.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &[f64])> {
        self.by_leaf.iter().map(|(k, v)| (k.as_str(), v.as_slice()))
    }

    /// The signature of every leaf of `task`, indexed by [`LeafId`].
    ///
    /// # Errors
    /// [`ObsError::MissingSignature`] for a leaf without one.
    pub fn for_leaves(&self, task: &Task) -> Result<Vec<&[f64]>, ObsError> {
        task.leaves()
            .iter()
            .map(|l| self.get(&l.name).ok_or_else(|| ObsError::MissingSignature { leaf: l.name.clone() }))
            .collect()
    }
}

/// Uniform integer in `0..n` from 64 random bits (multiply-shift, portable).
fn below<R: Rng + ?Sized>(rng: &mut R, n: usize) -> usize {
    ((u128::from(rng.next_u64()) * n as u128) >> 64) as usize
}

/// Uniform in [0, 1) from 53 random bits (portable).
fn unit<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// How many frames one execution of a leaf emits.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum Duration {
    /// Always this many frames (the paper: 1).
    Fixed(usize),
    /// Uniform on `min..=max`.
    Uniform {
        /// Fewest frames (at least 1).
        min: usize,
        /// Most frames.
        max: usize,
    },
    /// Geometric on 1, 2, ... with this mean (at least 1): a constant
    /// per-frame probability `1 / mean` that the leaf ends.
    Geometric {
        /// Mean number of frames.
        mean: f64,
    },
}

impl Duration {
    /// `P(D = d)`: the probability that one execution of a leaf emits
    /// exactly `d` frames.
    #[must_use]
    pub fn probability(&self, d: usize) -> f64 {
        match *self {
            Duration::Fixed(f) => f64::from(u8::from(d == f)),
            Duration::Uniform { min, max } => {
                if (min..=max).contains(&d) {
                    1.0 / (max - min + 1) as f64
                } else {
                    0.0
                }
            }
            Duration::Geometric { mean } => {
                if d == 0 {
                    0.0
                } else {
                    let p = 1.0 / mean;
                    (1.0 - p).powi(i32::try_from(d - 1).unwrap_or(i32::MAX)) * p
                }
            }
        }
    }

    /// The longest possible duration; `None` when it is unbounded (geometric).
    #[must_use]
    pub fn longest(&self) -> Option<usize> {
        match *self {
            Duration::Fixed(d) => Some(d),
            Duration::Uniform { max, .. } => Some(max),
            Duration::Geometric { .. } => None,
        }
    }

    /// The mean number of frames.
    #[must_use]
    pub fn mean(&self) -> f64 {
        match *self {
            Duration::Fixed(d) => d as f64,
            Duration::Uniform { min, max } => (min + max) as f64 / 2.0,
            Duration::Geometric { mean } => mean,
        }
    }

    /// Checks the setting.
    ///
    /// # Errors
    /// [`ObsError::BadDuration`] for a fixed duration of 0, a uniform range
    /// that is empty or starts at 0, a geometric mean below 1 or not finite.
    pub fn validate(&self) -> Result<(), ObsError> {
        match *self {
            Duration::Fixed(0) => Err(ObsError::BadDuration("a fixed duration must be at least 1 frame".into())),
            Duration::Uniform { min, max } if min == 0 || max < min => {
                Err(ObsError::BadDuration(format!("uniform {min}..={max} must have 1 <= min <= max")))
            }
            Duration::Geometric { mean } if !(mean.is_finite() && mean >= 1.0) => {
                Err(ObsError::BadDuration(format!("geometric mean {mean} must be finite and at least 1")))
            }
            _ => Ok(()),
        }
    }

    fn draw<R: Rng + ?Sized>(&self, rng: &mut R) -> usize {
        match *self {
            Duration::Fixed(d) => d,
            Duration::Uniform { min, max } => min + below(rng, max - min + 1),
            Duration::Geometric { mean } => {
                let p = 1.0 / mean;
                let mut d = 1;
                while unit(rng) >= p {
                    d += 1;
                }
                d
            }
        }
    }
}

/// How trajectories are observed.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct ObsConfig {
    /// Features per frame.
    pub n_features: usize,
    /// Start every trajectory with one all-zero frame, "nothing has happened
    /// yet" (default true, as in the paper).
    pub start_row: bool,
    /// Frames per leaf execution (default `Fixed(1)`, as in the paper).
    pub duration: Duration,
    /// How the person deviates from the task, per step (default none, as in
    /// the paper; module `deviation`, [`Deviations`]).
    pub deviations: Deviations,
    /// The features' family (default binary, as in the paper; module
    /// [`sensor`]).
    pub features: Features,
    /// Features the sensors lose (default none; module [`sensor`]).
    pub dropout: Dropout,
}

impl ObsConfig {
    /// The paper's settings for `n_features` features.
    #[must_use]
    pub fn new(n_features: usize) -> Self {
        Self {
            n_features,
            start_row: true,
            duration: Duration::Fixed(1),
            deviations: Deviations::NONE,
            features: Features::Binary,
            dropout: Dropout::NONE,
        }
    }

    /// Sets [`ObsConfig::features`].
    #[must_use]
    pub fn with_features(mut self, f: Features) -> Self {
        self.features = f;
        self
    }

    /// Sets [`ObsConfig::dropout`].
    #[must_use]
    pub fn with_dropout(mut self, d: Dropout) -> Self {
        self.dropout = d;
        self
    }

    /// Whether frames are 0/1 with nothing lost ([`Trajectory::frames`]
    /// only; otherwise [`Trajectory::values`]).
    #[must_use]
    pub fn is_binary(&self) -> bool {
        self.features.is_binary() && self.dropout.is_none()
    }

    /// Sets [`ObsConfig::start_row`].
    #[must_use]
    pub fn with_start_row(mut self, on: bool) -> Self {
        self.start_row = on;
        self
    }

    /// Sets [`ObsConfig::duration`].
    #[must_use]
    pub fn with_duration(mut self, d: Duration) -> Self {
        self.duration = d;
        self
    }

    /// Sets [`ObsConfig::deviations`].
    #[must_use]
    pub fn with_deviations(mut self, d: Deviations) -> Self {
        self.deviations = d;
        self
    }
}

/// One observed execution of a task.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// The task's trajectory as the tree drew it (ids of the task that produced it).
    pub leaves: Vec<LeafId>,
    /// The steps in the order the person did them: `leaves` with swapped pairs
    /// exchanged, skipped steps included (the labels follow this order).
    pub executed: Vec<LeafId>,
    /// Which leaf emitted each frame (`None` for the start row, pauses and foreign actions).
    pub frame_leaf: Vec<Option<LeafId>>,
    /// What each frame shows.
    pub frame_kind: Vec<FrameKind>,
    /// The step of [`Trajectory::executed`] whose labels each frame carries
    /// (`None`: the start row, pauses and foreign actions carry none).
    pub frame_step: Vec<Option<usize>>,
    /// The steps nobody saw: `(frame, step)` with `frame` the index of the
    /// first frame after the skipped step (the trajectory's length if none
    /// follows) and `step` its index in [`Trajectory::executed`].
    pub skipped: Vec<(usize, usize)>,
    /// Frames, row-major, `n_frames x n_features`, values 0 or 1: binary
    /// features as drawn (before any dropout); empty for other families.
    pub frames: Vec<u8>,
    /// Frames as the sensors give them, row-major, `NaN` where a feature is
    /// lost: real values, or binary ones with dropouts; empty for binary
    /// features with nothing lost ([`ObsConfig::is_binary`]).
    pub values: Vec<f64>,
    /// Features per frame.
    pub n_features: usize,
}

impl Trajectory {
    /// Number of frames.
    #[must_use]
    pub fn n_frames(&self) -> usize {
        self.frame_leaf.len()
    }

    /// Frame `t` of binary features (before any dropout).
    ///
    /// # Panics
    /// For features of another family (see [`Trajectory::value_frame`]).
    #[must_use]
    pub fn frame(&self, t: usize) -> &[u8] {
        &self.frames[t * self.n_features..(t + 1) * self.n_features]
    }

    /// Frame `t` as the sensors give it (`NaN` for a lost feature), for
    /// every family.
    #[must_use]
    pub fn value_frame(&self, t: usize) -> Vec<f64> {
        if self.values.is_empty() {
            self.frame(t).iter().map(|&b| f64::from(b)).collect()
        } else {
            self.values[t * self.n_features..(t + 1) * self.n_features].to_vec()
        }
    }

    /// The behaviour labels of every frame: `labels[t][u]` is whether
    /// behaviour `behaviours[u]` is due at frame `t`: the behaviours of its
    /// step (`htm::Task::behaviours_of_step` after the steps done before it,
    /// in the order done, skipped ones included: the leaf's own behaviours and
    /// the task's rules) on every frame of the step and of its repeats; none
    /// on the start row, pauses and foreign actions.
    #[must_use]
    pub fn labels(&self, task: &Task, behaviours: &[String]) -> Vec<Vec<bool>> {
        let rows: Vec<Vec<bool>> = task
            .behaviours_along(&self.executed)
            .iter()
            .map(|due| behaviours.iter().map(|b| due.contains(&b.as_str())).collect())
            .collect();
        self.frame_step.iter().map(|s| s.map_or_else(|| vec![false; behaviours.len()], |k| rows[k].clone())).collect()
    }

    /// Whether any step deviated (a frame off the tree, or a step unseen).
    #[must_use]
    pub fn deviates(&self) -> bool {
        !self.skipped.is_empty() || self.frame_kind.iter().any(|k| k.is_deviation())
    }
}

/// Samples a trajectory of `task` and its observations.
///
/// # Errors
/// [`ObsError::MissingSignature`], [`ObsError::SignatureLength`] (signatures
/// of another feature count than `cfg`), [`ObsError::BadDuration`],
/// [`ObsError::NoFeatures`].
pub fn simulate<R: Rng + ?Sized>(
    task: &Task,
    sigs: &Signatures,
    cfg: &ObsConfig,
    rng: &mut R,
) -> Result<Trajectory, ObsError> {
    let per_leaf = check(task, sigs, cfg)?;
    Ok(simulate_checked(task, &per_leaf, cfg, rng))
}

fn check<'s>(task: &Task, sigs: &'s Signatures, cfg: &ObsConfig) -> Result<Vec<&'s [f64]>, ObsError> {
    if cfg.n_features == 0 {
        return Err(ObsError::NoFeatures);
    }
    cfg.duration.validate()?;
    cfg.deviations.validate()?;
    cfg.features.validate_for(cfg.n_features)?;
    cfg.dropout.validate()?;
    let per_leaf = sigs.for_leaves(task)?;
    if sigs.n_features() != cfg.n_features {
        return Err(ObsError::SignatureLength {
            leaf: task.leaves().first().map(|l| l.name.clone()).unwrap_or_default(),
            expected: cfg.n_features,
            found: sigs.n_features(),
        });
    }
    Ok(per_leaf)
}

fn simulate_checked<R: Rng + ?Sized>(task: &Task, per_leaf: &[&[f64]], cfg: &ObsConfig, rng: &mut R) -> Trajectory {
    let leaves = task.sample(rng);
    let f = cfg.n_features;
    let mut t = Trajectory {
        executed: Vec::with_capacity(leaves.len()),
        frame_leaf: Vec::new(),
        frame_kind: Vec::new(),
        frame_step: Vec::new(),
        skipped: Vec::new(),
        frames: Vec::new(),
        values: Vec::new(),
        n_features: f,
        leaves,
    };
    let mut lost = vec![false; f];
    // One frame of signature `probs` (module `sensor`): binary draws as the
    // paper's (no other draw for binary features with nothing lost), then
    // the sensors' losses.
    let frame = |t: &mut Trajectory, probs: &[f64], lost: &mut [bool], rng: &mut R| {
        let at = t.frames.len();
        if cfg.features.is_binary() {
            t.frames.extend(probs.iter().map(|&p| u8::from(unit(rng) < p)));
            if !cfg.dropout.is_none() {
                t.values.extend(t.frames[at..].iter().map(|&b| f64::from(b)));
            }
        } else {
            t.values.extend(probs.iter().enumerate().map(|(j, &p)| cfg.features.draw(j, p, rng)));
        }
        if !cfg.dropout.is_none() {
            cfg.dropout.step(lost, t.frame_leaf.is_empty(), rng);
            let row = t.values.len() - f;
            for (v, &l) in t.values[row..].iter_mut().zip(lost.iter()) {
                if l {
                    *v = f64::NAN;
                }
            }
        }
    };
    if cfg.start_row {
        if cfg.is_binary() {
            t.frames.extend(std::iter::repeat_n(0u8, f));
        } else {
            frame(&mut t, &vec![0.0; f], &mut lost, rng);
        }
        t.frame_leaf.push(None);
        t.frame_kind.push(FrameKind::Start);
        t.frame_step.push(None);
    }
    let idle = vec![IDLE_PROBABILITY; f];
    let noise = cfg.features.foreign_row(f);
    // One action: a duration's frames of `probs`.
    let emit = |t: &mut Trajectory, probs: &[f64], leaf, kind, step, lost: &mut Vec<bool>, rng: &mut R| {
        for _ in 0..cfg.duration.draw(rng) {
            frame(t, probs, lost, rng);
            t.frame_leaf.push(leaf);
            t.frame_kind.push(kind);
            t.frame_step.push(step);
        }
    };
    let deviates = !cfg.deviations.is_none();
    let mut i = 0;
    while i < t.leaves.len() {
        let l = t.leaves[i];
        // Without deviations no draw is made, so such data are the paper's, bit for bit.
        let kind = if deviates { cfg.deviations.pick(unit(rng)) } else { None };
        let step = t.executed.len();
        match kind {
            Some(DeviationKind::Skip) => {
                t.executed.push(l);
                let at = t.frame_leaf.len();
                t.skipped.push((at, step));
            }
            Some(DeviationKind::Swap) if i + 1 < t.leaves.len() => {
                let next = t.leaves[i + 1];
                t.executed.extend([next, l]);
                emit(&mut t, per_leaf[next], Some(next), FrameKind::Swapped, Some(step), &mut lost, rng);
                emit(&mut t, per_leaf[l], Some(l), FrameKind::Swapped, Some(step + 1), &mut lost, rng);
                i += 1;
            }
            _ => {
                t.executed.push(l);
                emit(&mut t, per_leaf[l], Some(l), FrameKind::Step, Some(step), &mut lost, rng);
                match kind {
                    Some(DeviationKind::Pause) => emit(&mut t, &idle, None, FrameKind::Pause, None, &mut lost, rng),
                    Some(DeviationKind::Repeat) => {
                        emit(&mut t, per_leaf[l], Some(l), FrameKind::Repeat, Some(step), &mut lost, rng)
                    }
                    Some(DeviationKind::Foreign) => {
                        emit(&mut t, &noise, None, FrameKind::Foreign, None, &mut lost, rng)
                    }
                    _ => {}
                }
            }
        }
        i += 1;
    }
    t
}

/// `n` trajectories, trajectory `i` drawn from its own generator seeded with
/// `seed::derive(seed, &[i])`, so each can be recomputed alone.
///
/// # Errors
/// As [`simulate`].
pub fn simulate_many(
    task: &Task,
    sigs: &Signatures,
    cfg: &ObsConfig,
    n: usize,
    seed: u64,
) -> Result<Vec<Trajectory>, ObsError> {
    let per_leaf = check(task, sigs, cfg)?;
    Ok((0..n)
        .map(|i| simulate_checked(task, &per_leaf, cfg, &mut seed::rng(seed::derive(seed, &[i as u64]))))
        .collect())
}

/// `count` indices drawn uniformly with replacement from `0..n` (`n > 0`).
pub fn draw_with_replacement<R: Rng + ?Sized>(n: usize, count: usize, rng: &mut R) -> Vec<usize> {
    (0..count).map(|_| below(rng, n)).collect()
}

/// Seeds of the parts of a [`Dataset`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DatasetSeeds {
    /// Signatures.
    pub signatures: u64,
    /// Training trajectories.
    pub train: u64,
    /// Test trajectories.
    pub test: u64,
}

impl DatasetSeeds {
    /// Seeds derived from one run seed: paths `[0]`, `[1]`, `[2]`.
    #[must_use]
    pub fn from_run(run_seed: u64) -> Self {
        Self {
            signatures: seed::derive(run_seed, &[0]),
            train: seed::derive(run_seed, &[1]),
            test: seed::derive(run_seed, &[2]),
        }
    }

    /// The seed for the labeled demonstrations of size `count`: path `[3, count]`.
    #[must_use]
    pub fn demos(run_seed: u64, count: usize) -> u64 {
        seed::derive(run_seed, &[3, count as u64])
    }
}

/// The data of one run: signatures, unlabeled training set, test set.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Signatures of every leaf of the training task (and of the test task).
    pub signatures: Signatures,
    /// Unlabeled training trajectories (from the training task).
    pub train: Vec<Trajectory>,
    /// Test trajectories (from the test task, same signatures).
    pub test: Vec<Trajectory>,
}

impl Dataset {
    /// Generates the data of one run. Signatures are drawn for the leaves of
    /// both tasks together (file signatures win), so a test task built from
    /// the same leaves sees the same signatures.
    ///
    /// # Errors
    /// As [`simulate`].
    pub fn generate(
        train_task: &Task,
        test_task: &Task,
        cfg: &ObsConfig,
        n_train: usize,
        n_test: usize,
        seeds: DatasetSeeds,
    ) -> Result<Self, ObsError> {
        Self::generate_with(train_task, test_task, cfg, cfg, n_train, n_test, seeds)
    }

    /// [`Dataset::generate`] with the training and the test trajectories
    /// observed differently (people who deviate at other rates, say); the
    /// signatures are drawn for `train_cfg`'s feature count.
    ///
    /// # Errors
    /// As [`simulate`], and [`ObsError::SignatureLength`] when the two
    /// configs have other feature counts.
    pub fn generate_with(
        train_task: &Task,
        test_task: &Task,
        train_cfg: &ObsConfig,
        test_cfg: &ObsConfig,
        n_train: usize,
        n_test: usize,
        seeds: DatasetSeeds,
    ) -> Result<Self, ObsError> {
        let signatures =
            Signatures::for_tasks(&[train_task, test_task], train_cfg.n_features, &mut seed::rng(seeds.signatures))?;
        let train = simulate_many(train_task, &signatures, train_cfg, n_train, seeds.train)?;
        let test = simulate_many(test_task, &signatures, test_cfg, n_test, seeds.test)?;
        Ok(Self { signatures, train, test })
    }
}
