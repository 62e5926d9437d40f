//! The task itself from unlabeled frames: leaves and tree learned together,
//! with no task file ([`induce_task`]).
//!
//! The leaves are not known, so neither is the tree over them. Given how
//! many leaves a trajectory has, [`induce_task`] alternates two steps that
//! each raise the likelihood of the frames:
//! 1. fit the task-structured model ([`fit`]) on the current tree, which
//!    learns one signature (and duration) per leaf: first on the tree that
//!    allows every order of `n` leaves named `leaf_1`, `leaf_2`, ...
//!    ([`htm::Task::any_order`]; each leaf done once per trajectory, which
//!    alone tells the leaves apart better than single frames do), briefly
//!    ([`FIRST_FIT_ITERATIONS`] from each of [`FIRST_FIT_STARTS`] random
//!    starts, the most probable kept: the rounds refit);
//! 2. search the tree over the leaves just learned, from the best tree so
//!    far ([`induce_tree_from`]; the first round's from every order of the
//!    leaves, as [`induce_tree`]'s), with the moves of [`induce_tree`];
//!    where that search makes no move, from every order too ([`induce_tree`]:
//!    no move dissolves a block, so a search keeps every block of the tree
//!    it starts from, and new leaves may want other blocks), the better
//!    tree kept;
//!
//! and stops at the first round whose searches leave the tree as it was
//! (its refit would be the best fit again) or whose refitted model is not
//! more probable than the best so far by [`MIN_ROUND_GAIN`] nats per
//! trajectory, keeping the best. The searches from every order cost most
//! (the first trees they score have thousands of states); one from the
//! tree found starts from a few hundred states and mends what the new
//! leaves tell (on the chair, a round-one tree of 192 to 725,760
//! trajectories went to the chair's 48 in one to five moves). The searches
//! score their trees with the parallelism of `cfg`.
//! The leaves of a Parallel node whose children are interchangeable cannot
//! be told apart by any observer, so the names the task gets are one
//! labelling of them; which leaf is which of the person's actions is for
//! the user to say (the report of which frames each leaf explains is
//! [`crate::TaskHmm::decode`] of the fitted model).
//!
//! Every tree it builds has Sequential and Parallel nodes only, so every
//! trajectory holds every leaf. Recordings of people who choose between
//! steps (an Alternative node) it can explain only as unfinished, ending
//! before the task does (recordings may be prefixes); [`InducedTask`]
//! counts the recordings whose most probable path does so
//! ([`InducedTask::unfinished`], [`crate::TaskHmm::finished`]), so that such
//! data do not pass for a task learned.
//!
//! How many leaves: [`induce_leaf_count`] induces the task for each count
//! of a range, from the smallest up, and keeps the one of the highest
//! Bayesian information criterion, `ln P(data) - (p / 2) ln T` with `p`
//! the free parameters of the leaves (each one's signature, variances and
//! duration entries) and `T` the frames. The likelihood alone would prefer
//! more leaves: a model may leave its last leaves undone when a recording
//! ends (recordings may be prefixes, as they are online), and every leaf
//! more is a signature more to fit. A count whose model cannot produce the
//! recordings (with one frame per leaf, every count but the frames per
//! trajectory) is passed over; the scan stops once
//! [`LEAF_COUNT_PATIENCE`] counts in a row score below the best (each
//! leaf more about doubles the first fit's states).

use hmm_core::Frames;

use crate::{Arrangement, TaskFit, TaskFitConfig, TaskHmmError, fit, induce_tree, induce_tree_from};

/// A round of [`induce_task`] goes on only if its refitted model beats the
/// best so far by more than this many nats per trajectory.
pub const MIN_ROUND_GAIN: f64 = 1e-3;

/// The fit on every order of the leaves runs at most this many EM
/// iterations from each start: it only places the leaves for the first
/// tree search, on a model of about `n 2^(n-1)` states, where every later
/// fit is on a tree found (a few hundred states) with the caller's
/// restarts and iterations.
pub const FIRST_FIT_ITERATIONS: usize = 20;

/// The fit on every order of the leaves runs from this many random starts
/// (each [`FIRST_FIT_ITERATIONS`] iterations) and keeps the most probable:
/// from one, leaves whose true signatures are close could be learned as
/// blends of them, which no later round undoes (one run of ten of
/// `configs/figure1_induced.toml`, docs/RESULTS.md).
pub const FIRST_FIT_STARTS: usize = 2;

/// [`induce_leaf_count`] stops once this many counts in a row score below
/// the best.
pub const LEAF_COUNT_PATIENCE: usize = 2;

/// One round of [`induce_task`]: the tree built over the last fit's leaves
/// and the fit on it.
#[derive(Debug, Clone)]
pub struct InduceRound {
    /// The tree search over the previous fit's leaves.
    pub search: Arrangement,
    /// `ln P(data)` of the model fitted on the tree found (a search that
    /// leaves the tree as it was: the best fit's, which is that tree's).
    pub log_likelihood: f64,
}

/// What [`induce_task`] found.
#[derive(Debug, Clone)]
pub struct InducedTask {
    /// The task found: the best tree.
    pub task: htm::Task,
    /// The fit (leaves and model) on it.
    pub fit: TaskFit,
    /// `ln P(data)` of the fit on every order of the leaves.
    pub any_order_log_likelihood: f64,
    /// Every round, in order (the best one's tree is `fit`'s).
    pub rounds: Vec<InduceRound>,
    /// Recordings whose most probable path under `fit` ends before the
    /// task does ([`crate::TaskHmm::finished`]): a task whose trajectories
    /// differ in which leaves they hold (Alternative nodes, which the
    /// induction never makes) shows here.
    pub unfinished: usize,
}

/// The task of `n_leaves` leaves (`leaf_1`, ...) that `recordings` of
/// people follow, learned from the frames alone (module docs), named
/// `name`; each fit as `cfg` says; at most `max_rounds` rounds.
///
/// # Errors
/// [`TaskHmmError::NoSequences`]; [`TaskHmmError::Task`] for no leaves or
/// a name that is not a bare TOML key; whatever [`fit`] returns (a
/// recording longer than `n_leaves` frames with one frame per leaf, say:
/// [`TaskHmmError::Impossible`]).
pub fn induce_task<S: Frames>(
    n_leaves: usize,
    name: &str,
    recordings: &[S],
    cfg: &TaskFitConfig,
    max_rounds: usize,
) -> Result<InducedTask, TaskHmmError> {
    if recordings.is_empty() {
        return Err(TaskHmmError::NoSequences);
    }
    let names: Vec<String> = (1..=n_leaves).map(|i| format!("leaf_{i}")).collect();
    let start = htm::Task::any_order(name, &names)?;
    let first_cfg =
        cfg.clone().with_restarts(FIRST_FIT_STARTS).with_max_iterations(cfg.max_iterations.min(FIRST_FIT_ITERATIONS));
    let first = fit(&start, recordings, &first_cfg)?;
    let any_order_log_likelihood = first.log_likelihood;
    let min_gain = MIN_ROUND_GAIN * recordings.len() as f64;
    let (mut task, mut best) = (start, first);
    let mut rounds = Vec::new();
    for _ in 0..max_rounds {
        let leaves = best.model.leaves();
        let mut search = induce_tree_from(leaves, &task, name, recordings, 4 * n_leaves, cfg.parallelism)?;
        if search.moves.is_empty() && !rounds.is_empty() {
            // No move from the tree found (no move dissolves a block):
            // the search from every order, under these leaves, too.
            let wide = induce_tree(leaves, name, recordings, 4 * n_leaves, cfg.parallelism)?;
            let here = search.log_likelihoods[0];
            if wide.log_likelihoods.last().is_none_or(|&w| w <= here + crate::MIN_GAIN) {
                // The tree stays, and `best` is its fit with `cfg`: a refit
                // would be `best` again. (The first round's `best` is the
                // brief fit on every order, which the round refits.)
                rounds.push(InduceRound { search, log_likelihood: best.log_likelihood });
                break;
            }
            search = wide;
        }
        let next = fit(&search.task, recordings, cfg)?;
        let gain = next.log_likelihood - best.log_likelihood;
        let found = search.task.clone();
        rounds.push(InduceRound { search, log_likelihood: next.log_likelihood });
        if gain <= min_gain {
            break;
        }
        (task, best) = (found, next);
    }
    let unfinished = best.model.finished(recordings, cfg.parallelism)?.iter().filter(|&&f| !f).count();
    Ok(InducedTask { task, fit: best, any_order_log_likelihood, rounds, unfinished })
}

/// One leaf count tried by [`induce_leaf_count`].
#[derive(Debug, Clone, PartialEq)]
pub struct LeafCountScore {
    /// The number of leaves.
    pub n_leaves: usize,
    /// `ln P(data)` of the task induced with that many leaves (`None`: its
    /// model cannot produce every recording).
    pub log_likelihood: Option<f64>,
    /// Free parameters of its leaves (signatures, variances, durations).
    pub parameters: usize,
    /// `ln P(data) - (parameters / 2) ln(frames)`; `-inf` when impossible.
    pub bic: f64,
}

/// What [`induce_leaf_count`] found.
#[derive(Debug, Clone)]
pub struct LeafCountChoice {
    /// The task induced with the count chosen.
    pub chosen: InducedTask,
    /// Every count tried, in order.
    pub scores: Vec<LeafCountScore>,
}

/// The task that `recordings` follow, its number of leaves chosen from
/// `n_leaves` (a range, smallest first) by the Bayesian information
/// criterion (module docs), each count's task by [`induce_task`].
///
/// # Errors
/// [`TaskHmmError::NoSequences`]; [`TaskHmmError::LeafCounts`] for an
/// empty range or one from 0; [`TaskHmmError::Impossible`] (of the largest count) when
/// no count of the range can produce the recordings; whatever
/// [`induce_task`] returns otherwise.
pub fn induce_leaf_count<S: Frames>(
    n_leaves: std::ops::RangeInclusive<usize>,
    name: &str,
    recordings: &[S],
    cfg: &TaskFitConfig,
    max_rounds: usize,
) -> Result<LeafCountChoice, TaskHmmError> {
    if recordings.is_empty() {
        return Err(TaskHmmError::NoSequences);
    }
    if n_leaves.is_empty() || *n_leaves.start() == 0 {
        return Err(TaskHmmError::LeafCounts { start: *n_leaves.start(), end: *n_leaves.end() });
    }
    let frames: usize = recordings.iter().map(Frames::len).sum();
    let penalty = 0.5 * (frames.max(2) as f64).ln();
    let mut best: Option<(f64, InducedTask)> = None;
    let mut scores = Vec::new();
    let mut last_error = None;
    let mut behind = 0;
    for n in n_leaves {
        match induce_task(n, name, recordings, cfg, max_rounds) {
            Ok(got) => {
                let parameters = free_parameters(got.fit.model.leaves());
                let bic = got.fit.log_likelihood - penalty * parameters as f64;
                scores.push(LeafCountScore {
                    n_leaves: n,
                    log_likelihood: Some(got.fit.log_likelihood),
                    parameters,
                    bic,
                });
                if best.as_ref().is_none_or(|b| bic > b.0) {
                    best = Some((bic, got));
                    behind = 0;
                } else {
                    behind += 1;
                }
            }
            Err(e @ TaskHmmError::Impossible { .. }) => {
                scores.push(LeafCountScore {
                    n_leaves: n,
                    log_likelihood: None,
                    parameters: 0,
                    bic: f64::NEG_INFINITY,
                });
                last_error = Some(e);
                behind += usize::from(best.is_some());
            }
            Err(e) => return Err(e),
        }
        if behind >= LEAF_COUNT_PATIENCE {
            break;
        }
    }
    match best {
        Some((_, chosen)) => Ok(LeafCountChoice { chosen, scores }),
        None => Err(last_error.unwrap_or(TaskHmmError::NoSequences)),
    }
}

/// Free parameters of learned leaves: per leaf, its signature's entries,
/// its variances (Gaussian features) and its duration entries.
fn free_parameters(leaves: &crate::Leaves) -> usize {
    let variances = leaves.variances().map_or(0, |v| v.leaves.values().map(Vec::len).sum());
    leaves.leaves().values().map(|l| l.signature.len() + l.stay.len()).sum::<usize>() + variances
}
