//! The hidden states of a task: execution states paired with the leaf
//! being executed, plus the start row.

use std::sync::OnceLock;

use htm::{ExecState, LeafId, Task};

use crate::TaskHmmError;

/// Most hidden states laid out for one task.
pub const MAX_STATES: usize = 4_000_000;

/// Identifies a hidden state across tasks: the leaves done so far (sorted
/// names, the current leaf included) and the leaf being executed; `None`
/// leaf for the start row.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct StateKey {
    /// Names of the leaves executed so far, sorted, the current one included.
    pub done: Vec<String>,
    /// The leaf being executed; `None` for the start row.
    pub leaf: Option<String>,
}

/// The hidden states of the task-structured HMM of one task.
///
/// State `(s, l)` means "leaf `l` is being executed, and `s` is the set of
/// leaves done once it ends" ([`htm::ExecChain`] edges, one state each):
/// since every leaf runs at most once, `s` minus `l` is the state before,
/// so the pair is a Markov state of the task that also tells which leaf
/// emits. With a start row, state 0 is "nothing has happened yet", which
/// emits the all-zero first frame. A state after which the task is
/// complete is *final*.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskStates {
    task: String,
    canonical: String,
    start_row: bool,
    /// The leaf of each state (`None`: the start row).
    leaf: Vec<Option<LeafId>>,
    /// The execution states, by [`htm::ExecChain`] index.
    exec: Vec<ExecState>,
    /// Each state's key, made when first asked for (most uses, scoring a
    /// tree among many, never ask: a key is a few names per state).
    keys: OnceLock<Vec<StateKey>>,
    /// The states a trajectory can begin with, and their probabilities.
    first: Vec<(usize, f64)>,
    leaf_names: Vec<String>,
    /// The execution state ([`htm::ExecChain`] index) each state leads to
    /// (the start row: the initial one).
    to: Vec<usize>,
    /// The states that can follow each execution state, with their
    /// probabilities (empty for the complete task).
    chain_out: Vec<Vec<(usize, f64)>>,
}

impl TaskStates {
    /// Lays out the states of `task`, with a start row or without.
    ///
    /// # Errors
    /// [`TaskHmmError::Task`] when the task has more than [`MAX_STATES`]
    /// execution states.
    pub fn new(task: &Task, start_row: bool) -> Result<Self, TaskHmmError> {
        let chain = task.execution_chain(MAX_STATES)?;
        let names: Vec<String> = task.leaves().iter().map(|l| l.name.clone()).collect();
        let offset = usize::from(start_row);
        // Pair state of each chain edge, in chain order.
        let (first_pair, pairs) = chain.flat_edges();
        let k = offset + pairs.len();
        if k > MAX_STATES {
            return Err(TaskHmmError::TooManyStates { task: task.name().to_owned(), states: k, limit: MAX_STATES });
        }
        let mut leaf = Vec::with_capacity(k);
        let after = |s: usize| (first_pair[s]..first_pair[s + 1]).map(|q| (offset + q, pairs[q].probability)).collect();
        let first: Vec<(usize, f64)> = after(0);
        let chain_out: Vec<Vec<(usize, f64)>> = (0..chain.len()).map(after).collect();
        let mut to = Vec::with_capacity(k);
        if start_row {
            leaf.push(None);
            to.push(0);
        }
        for e in &pairs {
            leaf.push(Some(e.leaf));
            to.push(e.to);
        }
        let first = if start_row { vec![(0, 1.0)] } else { first };
        Ok(Self {
            task: task.name().to_owned(),
            canonical: task.canonical_form(),
            start_row,
            leaf,
            exec: chain.states,
            keys: OnceLock::new(),
            first,
            leaf_names: names,
            to,
            chain_out,
        })
    }

    /// Number of execution states of the task.
    #[must_use]
    pub fn n_exec_states(&self) -> usize {
        self.chain_out.len()
    }

    /// The execution state that state `k` leads to (the start row: the
    /// initial one, 0).
    #[must_use]
    pub fn exec_after(&self, k: usize) -> usize {
        self.to[k]
    }

    /// The states that can run next in execution state `x`, with their
    /// probabilities (empty when the task is complete).
    #[must_use]
    pub fn from_exec(&self, x: usize) -> &[(usize, f64)] {
        &self.chain_out[x]
    }

    /// Number of hidden states.
    #[must_use]
    pub fn len(&self) -> usize {
        self.leaf.len()
    }

    /// Never true: a task has at least one leaf.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.leaf.is_empty()
    }

    /// The task's name.
    #[must_use]
    pub fn task(&self) -> &str {
        &self.task
    }

    /// The task's [`Task::canonical_form`].
    #[must_use]
    pub fn canonical(&self) -> &str {
        &self.canonical
    }

    /// Whether state 0 is the start row.
    #[must_use]
    pub fn start_row(&self) -> bool {
        self.start_row
    }

    /// The leaf of state `k` (`None` for the start row).
    #[must_use]
    pub fn leaf(&self, k: usize) -> Option<LeafId> {
        self.leaf[k]
    }

    /// The name of the leaf of state `k` (`None` for the start row).
    #[must_use]
    pub fn leaf_name(&self, k: usize) -> Option<&str> {
        self.leaf[k].map(|l| self.leaf_names[l].as_str())
    }

    /// Names of the task's leaves, by [`LeafId`].
    #[must_use]
    pub fn leaf_names(&self) -> &[String] {
        &self.leaf_names
    }

    /// The key of state `k`.
    #[must_use]
    pub fn key(&self, k: usize) -> &StateKey {
        &self.keys.get_or_init(|| {
            (0..self.len())
                .map(|k| {
                    let mut done: Vec<String> =
                        self.exec[self.to[k]].done().map(|l| self.leaf_names[l].clone()).collect();
                    done.sort();
                    StateKey { done, leaf: self.leaf_name(k).map(str::to_owned) }
                })
                .collect()
        })[k]
    }

    /// The states that can follow state `k`, with their probabilities
    /// (those of the execution state it leads to).
    #[must_use]
    pub fn next(&self, k: usize) -> &[(usize, f64)] {
        &self.chain_out[self.to[k]]
    }

    /// Whether the task is complete after state `k`.
    #[must_use]
    pub fn is_final(&self, k: usize) -> bool {
        self.next(k).is_empty()
    }

    /// The states a sequence can begin in, with their probabilities.
    #[must_use]
    pub fn first(&self) -> &[(usize, f64)] {
        &self.first
    }

    /// The most frames a sequence can have when every leaf emits one frame.
    #[must_use]
    pub fn longest_one_frame_sequence(&self) -> usize {
        let leaves = self.exec.iter().map(ExecState::n_done).max().unwrap_or(0);
        leaves + usize::from(self.start_row)
    }
}
