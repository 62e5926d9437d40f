//! Transfer without the new arrangement's task file: its tree searched for
//! among rearrangements of a known tree ([`rearrange`]), or built up over
//! the learned leaves from no tree at all ([`induce_tree`]), scored by the
//! likelihood of a few unlabeled recordings.
//!
//! From a task the leaves were learned on (or any tree over the same
//! leaves), [`rearrange`] climbs: at each step it lays the learned leaves
//! out on every task one move away ([`htm::Task::rearrangements`]: a
//! Sequential node's children reordered or the node made Parallel, a
//! Parallel node made Sequential) and moves to the one under which the
//! recordings are most probable, while that beats the current tree by more
//! than [`MIN_GAIN`] nats; the first best move wins ties. A tree that allows
//! more orders than people show spreads its probability over them; one that
//! allows fewer cannot explain the frames of the orders it rules out; so
//! the likelihood itself prefers the tree the people follow. Every leaf of
//! the new arrangement must be one of the leaves learned; the trees reached
//! are those a chain of such moves leads to (a new arrangement of the
//! known subtrees, as the paper's transfer task is).
//!
//! [`induce_tree`] needs no tree: it starts from every order of the learned
//! leaves ([`htm::Task::any_order`]) and climbs the same way over moves that
//! each allow fewer orders (but a rearrangement that makes a Sequential
//! node Parallel; none dissolves a block), in tiers: first two children of a Parallel
//! node done as one block ([`htm::Task::groupings`]: Sequential in either
//! order, or Parallel), and only when no such move gains, the orders
//! between blocks ([`htm::Task::splits`]: one child first or last; and the
//! rearrangements), and last two leaves exchanged ([`htm::Task::exchanges`]:
//! a block built from the wrong one of two look-alike leaves). Blocks
//! first, because a move that fixes an order early
//! (a leaf first, the others after) can gain on a few recordings whose
//! frames are ambiguous and lead the climb away, where a block is seen in
//! every recording. The trees it reaches have Sequential and Parallel
//! nodes, never Alternative ones (every such tree is a chain of moves away
//! from every order; the climb takes the chain along which the likelihood
//! rises at each move, which it need not do). Each tree scored costs one forward
//! pass over the recordings; every order of `n` leaves is about
//! `n 2^(n-1)` states (24,577 for the chair's 12). [`induce_tree`] scores
//! with the strict model over the leaves even when they carry deviation
//! rates: laid out over every order, the robust model's skip edges reach
//! every later step of every subset (the chair's search took over 300 s
//! against about 1 s strict); the tree found is then used with the robust
//! leaves as they are. [`rearrange`] scores with the leaves as given. The trees one move away
//! are scored in parallel as `par` says; the move taken never depends on
//! the thread count (every score is computed alone, the best picked in the
//! moves' order).

use hmm_core::{Frames, Par};
use rayon::prelude::*;

use crate::{Leaves, TaskHmm, TaskHmmError};

/// A move is taken only if it raises the log-likelihood of the recordings
/// by more than this (nats), so that rounding never moves the search.
pub const MIN_GAIN: f64 = 1e-6;

/// What [`rearrange`] found.
#[derive(Debug, Clone)]
pub struct Arrangement {
    /// The tree kept (named as asked).
    pub task: htm::Task,
    /// The moves taken, in order ([`htm::Rearrangement::description`]).
    pub moves: Vec<String>,
    /// The log-likelihood of the recordings before the first move and
    /// after each.
    pub log_likelihoods: Vec<f64>,
    /// Trees scored.
    pub evaluated: usize,
}

/// The arrangement of `leaves` that `recordings` (unlabeled, of people
/// doing the new task) follow, searched from `start` (module docs), named
/// `name`; at most `max_moves` moves, the trees scored with parallelism
/// `par`.
///
/// # Errors
/// [`TaskHmmError::NoSequences`]; [`TaskHmmError::UnknownLeaf`] for a leaf
/// of `start` that `leaves` has no parameters for; [`TaskHmmError::Hmm`]
/// for recordings of another feature count; [`TaskHmmError::Task`] if a
/// moved tree does not validate.
pub fn rearrange<S: Frames>(
    leaves: &Leaves,
    start: &htm::Task,
    name: &str,
    recordings: &[S],
    max_moves: usize,
    par: Par,
) -> Result<Arrangement, TaskHmmError> {
    climb(leaves, start.renamed(name), recordings, max_moves, par, |t| Ok(vec![t.rearrangements(name)?]))
}

/// The tree of Sequential and Parallel nodes over `leaves` (all of them,
/// each done once) that `recordings` (unlabeled) follow, named `name`,
/// built up from [`htm::Task::any_order`] (every order of the leaves) by at
/// most `max_moves` moves, each a grouping ([`htm::Task::groupings`]: two
/// children of a Parallel node done as one block, in an order or in
/// either) or a rearrangement ([`htm::Task::rearrangements`]), the one
/// under which the recordings are most probable, while that beats the
/// current tree by more than [`MIN_GAIN`] nats (module docs). Every move
/// but a Sequential node made Parallel allows fewer orders, so the
/// likelihood mostly rises where the recordings follow the narrower tree;
/// Alternative nodes are never made. The trees
/// are scored with parallelism `par`, by the strict model over the leaves
/// (their deviation rates, if any, left out: module docs), so a recording
/// with more frames than one-frame leaves allow is impossible under every
/// tree ([`TaskHmmError::Impossible`]).
///
/// # Errors
/// [`TaskHmmError::NoSequences`]; [`TaskHmmError::Task`] for leaf names
/// that no task can have; [`TaskHmmError::Hmm`] for recordings of another
/// feature count.
pub fn induce_tree<S: Frames>(
    leaves: &Leaves,
    name: &str,
    recordings: &[S],
    max_moves: usize,
    par: Par,
) -> Result<Arrangement, TaskHmmError> {
    let names: Vec<&str> = leaves.leaves().keys().map(String::as_str).collect();
    induce_tree_from(leaves, &htm::Task::any_order(name, &names)?, name, recordings, max_moves, par)
}

/// [`induce_tree`]'s search from the tree `start` (over the leaves of
/// `leaves`, renamed `name`) instead of from every order of the leaves:
/// for a tree found under other leaves, as [`crate::induce_task`]'s rounds
/// after the first do.
///
/// # Errors
/// As [`induce_tree`]; [`TaskHmmError::UnknownLeaf`] for a leaf of `start`
/// that `leaves` has no parameters for.
pub fn induce_tree_from<S: Frames>(
    leaves: &Leaves,
    start: &htm::Task,
    name: &str,
    recordings: &[S],
    max_moves: usize,
    par: Par,
) -> Result<Arrangement, TaskHmmError> {
    let strict = leaves.clone().with_deviations(None)?;
    climb(&strict, start.renamed(name), recordings, max_moves, par, |t| {
        let mut orders = t.splits(name)?;
        orders.extend(t.rearrangements(name)?);
        Ok(vec![t.groupings(name)?, orders, t.exchanges(name)?])
    })
}

/// The hill climb of [`rearrange`] and [`induce_tree`] from `start`, over
/// the moves `tiers` gives of a task: the best move of the first tier that
/// has one gaining more than [`MIN_GAIN`].
fn climb<S: Frames>(
    leaves: &Leaves,
    start: htm::Task,
    recordings: &[S],
    max_moves: usize,
    par: Par,
    tiers: impl Fn(&htm::Task) -> Result<Vec<Vec<htm::Rearrangement>>, TaskHmmError>,
) -> Result<Arrangement, TaskHmmError> {
    if recordings.is_empty() {
        return Err(TaskHmmError::NoSequences);
    }
    let score = |t: &htm::Task| -> Result<f64, TaskHmmError> {
        let m = TaskHmm::new(t, leaves)?;
        Ok(m.log_likelihoods(recordings, Par::Seq)?.iter().sum::<f64>())
    };
    // The trees of a tier scored on a private pool (none for one thread);
    // each score alone, in the tier's order, whatever the thread count.
    let threads = match par {
        Par::Seq => 1,
        Par::Rayon(n) => n.get(),
    };
    let pool = (threads > 1).then(|| rayon::ThreadPoolBuilder::new().num_threads(threads).build().ok()).flatten();
    let score_all = |tier: &[htm::Rearrangement]| -> Vec<Result<f64, TaskHmmError>> {
        match &pool {
            Some(pool) => pool.install(|| tier.par_iter().with_max_len(1).map(|r| score(&r.task)).collect()),
            None => tier.iter().map(|r| score(&r.task)).collect(),
        }
    };
    let mut current = start;
    let mut ll = score(&current)?;
    let mut out = Arrangement { task: current.clone(), moves: Vec::new(), log_likelihoods: vec![ll], evaluated: 1 };
    'moves: for _ in 0..max_moves {
        for tier in tiers(&current)? {
            let mut best: Option<(f64, htm::Rearrangement)> = None;
            let scores = score_all(&tier);
            for (r, s) in tier.into_iter().zip(scores) {
                let s = s?;
                out.evaluated += 1;
                if best.as_ref().is_none_or(|b| s > b.0) {
                    best = Some((s, r));
                }
            }
            if let Some((s, r)) = best.filter(|b| b.0 > ll + MIN_GAIN) {
                ll = s;
                current = r.task;
                out.moves.push(r.description);
                out.log_likelihoods.push(s);
                continue 'moves;
            }
        }
        break;
    }
    out.task = current;
    Ok(out)
}
