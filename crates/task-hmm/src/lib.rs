//! The task-structured HMM: what transfers from one arrangement of a
//! task's blocks to another.
//!
//! An unstructured HMM learned on one order of a task's blocks (legs, then
//! top) encodes in its states where in *that* order a frame sits, so it
//! breaks on another order (top, then legs). Everything that transfers
//! lives at the level of leaves: what each leaf looks like (its Bernoulli
//! signature), how long it lasts, and which behaviours it calls for. This
//! crate learns those per leaf and takes the structure from whichever task
//! file the robot is given:
//!
//! * [`TaskStates`]: the hidden states of a task, its execution states
//!   ([`htm::ExecChain`]) paired with the leaf being executed, plus the
//!   start row; transitions are the tree's next-leaf probabilities, never
//!   learned;
//! * [`fit`]: EM on unlabeled trajectories of the training task, on
//!   `hmm_core`'s sparse engine, with one emission row **tied per leaf**
//!   (shared by every state in which the leaf runs) and, for recordings
//!   with several frames per leaf, one duration tied per leaf
//!   ([`Durations`]: a self-transition, or duration states with learned
//!   continuation probabilities); the result is [`Leaves`], keyed by leaf name;
//! * [`Behaviours::estimate`]: the paper's estimator from a few labeled
//!   demos, per leaf (pooled over the leaf's states) and per state of the
//!   training task ([`Pooling`]);
//! * [`TaskHmm::on`] **another task** built from the same leaves, and
//!   [`Predictor`] (delayed prediction, online or on whole sequences):
//!   transfer without any data of the new task. A leaf the training task
//!   never had is an error naming it; leaves that the training task made
//!   interchangeable but the new one does not are reported by
//!   [`Leaves::transfer_warnings`];
//! * without the task file: [`rearrange`] and [`induce_tree`] find a new
//!   arrangement's tree from a few unlabeled recordings of it (from a known
//!   tree, or from none), [`induce_task`] learns leaves and tree together
//!   from unlabeled frames alone, and [`induce_leaf_count`] chooses how many
//!   leaves too (by BIC).
//!
//! ```
//! use task_hmm::{Behaviours, Pooling, Predictor, TaskFitConfig, fit};
//! use obsgen::{ObsConfig, Signatures, seed, simulate_many};
//!
//! let parts = "[leaves.a]\nbehaviours = [\"hold\"]\n[leaves.b]\n[leaves.c]\nbehaviours = [\"clean\"]\n\
//!              [nodes.ab]\nparallel = [\"a\", \"b\"]\n";
//! let train = htm::Task::from_toml(&format!("root = \"r\"\n{parts}[nodes.r]\nsequential = [\"ab\", \"c\"]\n"), "train")?;
//! let other = htm::Task::from_toml(&format!("root = \"r\"\n{parts}[nodes.r]\nsequential = [\"c\", \"ab\"]\n"), "other")?;
//! // Unlabeled recordings of the training task.
//! let sigs = Signatures::for_tasks(&[&train, &other], 6, &mut seed::rng(1))?;
//! let data = simulate_many(&train, &sigs, &ObsConfig::new(6), 200, 2)?;
//! let seqs: Vec<_> = data.iter().map(|t| hmm_core::Sequence::new(6, t.frames.clone())).collect::<Result<_, _>>()?;
//! let fitted = fit(&train, &seqs, &TaskFitConfig::new())?;
//! // Three labeled demos.
//! let names = train.behaviours();
//! let labels: Vec<_> = data.iter().map(|t| t.labels(&train, &names)).collect();
//! let demos: Vec<_> = (0..3).map(|i| (&seqs[i], labels[i].as_slice())).collect();
//! let behaviours = Behaviours::estimate(&fitted.model, names, &demos, Default::default(), Default::default())?;
//! // Transfer: the other order of the blocks, no data of it.
//! let moved = fitted.model.on(&other)?;
//! let predictor = Predictor::new(moved, &behaviours, Pooling::Auto)?;
//! assert_eq!(predictor.pooling(), Pooling::PerLeaf);
//! let test = simulate_many(&other, &sigs, &ObsConfig::new(6), 1, 3)?;
//! let p = predictor.predict(&hmm_core::Sequence::new(6, test[0].frames.clone())?, 1)?;
//! assert_eq!(p.len(), 3); // steps 1, 2, 3 predicted from the frames before
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod arrangement;
mod behaviours;
pub mod deviations;
mod family;
mod induce;
#[cfg(feature = "serde")]
mod io;
mod model;
mod states;

pub use arrangement::{Arrangement, MIN_GAIN, induce_tree, induce_tree_from, rearrange};
pub use behaviours::{Behaviours, Ending, OnlinePredictor, PerState, Pooling, Predictor, StatePrior};
pub use family::MixedSignatures;
pub use induce::{
    FIRST_FIT_ITERATIONS, FIRST_FIT_STARTS, InduceRound, InducedTask, LEAF_COUNT_PATIENCE, LeafCountChoice,
    LeafCountScore, MIN_ROUND_GAIN, induce_leaf_count, induce_task,
};
#[cfg(feature = "serde")]
pub use io::{FORMAT, LeafModel, VERSION};
pub use model::{
    AUTO_COUNTS_UP_TO, AUTO_MAX_PHASES, DecodedFrame, DurationKind, Durations, LeafParams, Leaves, RATE_FLOOR,
    SignatureInit, SignatureKind, SymmetryWarning, TaskFit, TaskFitConfig, TaskHmm, TrainedOn, Variances, fit,
    symmetry_warnings,
};
pub use states::{MAX_STATES, StateKey, TaskStates};

use hmm_core::HmmError;
use htm::HtmError;
use labels::LabelError;

/// Everything that can go wrong in `task-hmm`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TaskHmmError {
    /// An error of the HMM engine (feature mismatch, bad option, ...).
    #[error(transparent)]
    Hmm(#[from] HmmError),
    /// An error of the task model.
    #[error(transparent)]
    Task(#[from] HtmError),
    /// An error of the labels (no demos, ragged label rows, ...).
    #[error(transparent)]
    Labels(#[from] LabelError),
    /// No sequences were given to fit.
    #[error("no sequences were given")]
    NoSequences,
    /// The task has a leaf that the learned leaves do not.
    #[error("task `{task}` has leaf `{leaf}`, which the model learned on `{trained_on}` does not have")]
    UnknownLeaf {
        /// The task.
        task: String,
        /// The leaf.
        leaf: String,
        /// The task the leaves were learned on.
        trained_on: String,
    },
    /// The task has too many hidden states to lay out.
    #[error("task `{task}` has {states} hidden states, more than the limit of {limit}")]
    TooManyStates {
        /// The task.
        task: String,
        /// Its states (or a lower bound).
        states: usize,
        /// The limit.
        limit: usize,
    },
    /// A sequence the task cannot produce.
    #[error("sequence {sequence} ({frames} frames) cannot come from task `{task}`: {hint}")]
    Impossible {
        /// Index of the sequence.
        sequence: usize,
        /// The task.
        task: String,
        /// Its frames.
        frames: usize,
        /// Why, as far as can be told.
        hint: String,
    },
    /// Learned leaves or behaviours that are not valid.
    #[error("learned leaves: {message}")]
    BadLeaves {
        /// What is wrong.
        message: String,
    },
    /// Per-state behaviours were asked for on a task other than the demos'.
    #[error(
        "per-state behaviours exist only for the task the demos came from (`{trained_on}`), not for `{task}`; use per-leaf pooling"
    )]
    PerStateUnavailable {
        /// The task asked for.
        task: String,
        /// The demos' task (empty when there are no per-state behaviours).
        trained_on: String,
    },
    /// A saved model file could not be read.
    #[error("model file: {message}")]
    Format {
        /// What is wrong, with line and column where the parser knows them.
        message: String,
    },
    /// A range of leaf counts to choose from that has none, or starts at 0.
    #[error("leaf counts {start}..={end}: give a range of at least one count, each at least 1")]
    LeafCounts {
        /// First count.
        start: usize,
        /// Last count.
        end: usize,
    },
    /// Deviation rates were to be adapted on a model without deviation
    /// states.
    #[error("the model of `{task}` has no deviation states (fit it with deviations) and has no rates to adapt")]
    NotRobust {
        /// The model's task.
        task: String,
    },
}
