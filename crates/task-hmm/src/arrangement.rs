//! Transfer without the new arrangement's task file: its tree searched for
//! among rearrangements of a known tree, scored by the likelihood of a few
//! unlabeled recordings.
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

use hmm_core::{Frames, Par};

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
/// `name`; at most `max_moves` moves.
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
) -> Result<Arrangement, TaskHmmError> {
    if recordings.is_empty() {
        return Err(TaskHmmError::NoSequences);
    }
    let score = |t: &htm::Task| -> Result<f64, TaskHmmError> {
        let m = TaskHmm::new(t, leaves)?;
        Ok(m.log_likelihoods(recordings, Par::Seq)?.iter().sum::<f64>())
    };
    let mut current = start.renamed(name);
    let mut ll = score(&current)?;
    let mut out = Arrangement { task: current.clone(), moves: Vec::new(), log_likelihoods: vec![ll], evaluated: 1 };
    for _ in 0..max_moves {
        let mut best: Option<(f64, htm::Rearrangement)> = None;
        for r in current.rearrangements(name)? {
            let s = score(&r.task)?;
            out.evaluated += 1;
            if best.as_ref().is_none_or(|b| s > b.0) {
                best = Some((s, r));
            }
        }
        match best {
            Some((s, r)) if s > ll + MIN_GAIN => {
                ll = s;
                current = r.task;
                out.moves.push(r.description);
                out.log_likelihoods.push(s);
            }
            _ => break,
        }
    }
    out.task = current;
    Ok(out)
}
