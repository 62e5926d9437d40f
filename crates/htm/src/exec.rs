//! Execution states: what a perfect observer of the task knows.
//!
//! Because every leaf occurs at most once and children of a Parallel node
//! run as whole blocks, the set of leaves done so far determines everything
//! about the future: which blocks are finished, which one is in progress,
//! which alternative branch was taken. So the set of done leaves is an
//! exact Markov state of the task, and the next-leaf distribution is a
//! function of it, computed from the tree (never by enumerating
//! trajectories).

use std::collections::{BTreeMap, VecDeque};

use fixedbitset::FixedBitSet;

use crate::HtmError;
use crate::task::{Kind, LeafId, Task};

/// The leaves executed so far.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ExecState {
    done: FixedBitSet,
}

impl ExecState {
    /// Whether `leaf` has been executed.
    #[must_use]
    pub fn is_done(&self, leaf: LeafId) -> bool {
        self.done.contains(leaf)
    }

    /// Number of leaves executed.
    #[must_use]
    pub fn n_done(&self) -> usize {
        self.done.count_ones(..)
    }

    /// The leaves executed, in increasing id order.
    pub fn done(&self) -> impl Iterator<Item = LeafId> + '_ {
        self.done.ones()
    }
}

impl Task {
    /// The state before any leaf.
    #[must_use]
    pub fn initial_state(&self) -> ExecState {
        ExecState { done: FixedBitSet::with_capacity(self.n_leaves()) }
    }

    /// The state after executing `leaf` in `state` (no check that it may run).
    #[must_use]
    pub fn advance(&self, state: &ExecState, leaf: LeafId) -> ExecState {
        let mut s = state.clone();
        s.done.insert(leaf);
        s
    }

    fn started(&self, n: usize, s: &ExecState) -> bool {
        !self.nodes[n].mask.is_disjoint(&s.done)
    }

    fn complete(&self, n: usize, s: &ExecState) -> bool {
        let node = &self.nodes[n];
        match &node.kind {
            Kind::Leaf(l) => s.done.contains(*l),
            Kind::Sequential | Kind::Parallel => node.children.iter().all(|&c| self.complete(c, s)),
            Kind::Alternative(_) => node.children.iter().any(|&c| self.complete(c, s)),
        }
    }

    /// Whether the task has finished in `state`.
    #[must_use]
    pub fn is_complete(&self, state: &ExecState) -> bool {
        self.complete(self.root, state)
    }

    /// The distribution of the next leaf in `state`, as `(leaf, probability)`
    /// sorted by leaf; empty when the task is complete. Probabilities sum to 1.
    #[must_use]
    pub fn next_leaves(&self, state: &ExecState) -> Vec<(LeafId, f64)> {
        let mut out = Vec::new();
        self.options(self.root, state, 1.0, &mut out);
        out.sort_by_key(|&(l, _)| l);
        out
    }

    fn options(&self, n: usize, s: &ExecState, w: f64, out: &mut Vec<(LeafId, f64)>) {
        let node = &self.nodes[n];
        match &node.kind {
            Kind::Leaf(l) => {
                if !s.done.contains(*l) {
                    out.push((*l, w));
                }
            }
            Kind::Sequential => {
                if let Some(&c) = node.children.iter().find(|&&c| !self.complete(c, s)) {
                    self.options(c, s, w, out);
                }
            }
            Kind::Parallel => {
                // A block in progress must be finished first.
                if let Some(&c) = node.children.iter().find(|&&c| self.started(c, s) && !self.complete(c, s)) {
                    self.options(c, s, w, out);
                    return;
                }
                let rest: Vec<usize> = node.children.iter().copied().filter(|&c| !self.started(c, s)).collect();
                let share = w / rest.len().max(1) as f64;
                for c in rest {
                    self.options(c, s, share, out);
                }
            }
            Kind::Alternative(ws) => {
                if let Some(&c) = node.children.iter().find(|&&c| self.started(c, s)) {
                    if !self.complete(c, s) {
                        self.options(c, s, w, out);
                    }
                    return;
                }
                for (&c, &wc) in node.children.iter().zip(ws) {
                    self.options(c, s, w * wc, out);
                }
            }
        }
    }

    /// The exact next-leaf distribution after the leaves of `prefix`.
    ///
    /// # Errors
    /// [`HtmError::InvalidPrefix`] naming the first leaf that cannot follow
    /// the ones before it.
    pub fn next_leaf_distribution(&self, prefix: &[LeafId]) -> Result<Vec<(LeafId, f64)>, HtmError> {
        let mut s = self.initial_state();
        for (position, &l) in prefix.iter().enumerate() {
            if !self.next_leaves(&s).iter().any(|&(c, _)| c == l) {
                let leaf = self.leaves().get(l).map_or_else(|| format!("#{l}"), |x| x.name.clone());
                return Err(HtmError::InvalidPrefix { task: self.name().to_owned(), position, leaf });
            }
            s = self.advance(&s, l);
        }
        Ok(self.next_leaves(&s))
    }

    /// Every reachable execution state with its transitions, when there are
    /// at most `limit` states.
    ///
    /// # Errors
    /// [`HtmError::TooManyTrajectories`] (reused for states) past the limit.
    pub fn execution_chain(&self, limit: usize) -> Result<ExecChain, HtmError> {
        let mut index: BTreeMap<ExecState, usize> = BTreeMap::new();
        let mut states = Vec::new();
        let mut next = Vec::new();
        let start = self.initial_state();
        index.insert(start.clone(), 0);
        states.push(start);
        let mut queue = VecDeque::from([0usize]);
        while let Some(i) = queue.pop_front() {
            let s = states[i].clone();
            let mut edges = Vec::new();
            for (l, p) in self.next_leaves(&s) {
                let t = self.advance(&s, l);
                let j = match index.get(&t) {
                    Some(&j) => j,
                    None => {
                        let j = states.len();
                        if j >= limit {
                            return Err(HtmError::TooManyTrajectories {
                                task: self.name().to_owned(),
                                count: format!("more than {limit} execution states"),
                                limit,
                            });
                        }
                        index.insert(t.clone(), j);
                        states.push(t);
                        queue.push_back(j);
                        j
                    }
                };
                edges.push(Edge { leaf: l, to: j, probability: p });
            }
            if next.len() <= i {
                next.resize_with(i + 1, Vec::new);
            }
            next[i] = edges;
        }
        next.resize_with(states.len(), Vec::new);
        Ok(ExecChain { states, next })
    }
}

/// One step of the execution chain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// The leaf executed.
    pub leaf: LeafId,
    /// The state reached.
    pub to: usize,
    /// Its probability from the current state.
    pub probability: f64,
}

/// The task as an explicit Markov chain over its reachable execution states
/// (state 0 is the initial state; a state without edges is complete).
#[derive(Debug, Clone, PartialEq)]
pub struct ExecChain {
    /// The states, in breadth-first order from the initial state.
    pub states: Vec<ExecState>,
    /// Outgoing edges of each state, sorted by leaf.
    pub next: Vec<Vec<Edge>>,
}

impl ExecChain {
    /// Number of states.
    #[must_use]
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// Never true: the initial state is always there.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// Every edge, state by state (`edges[first[s] .. first[s + 1]]` leave
    /// state `s`): the (execution state, leaf) pairs of the task, each the
    /// leaf executed and the state it leads to.
    #[must_use]
    pub fn flat_edges(&self) -> (Vec<usize>, Vec<Edge>) {
        let mut first = Vec::with_capacity(self.len() + 1);
        let mut edges = Vec::new();
        for out in &self.next {
            first.push(edges.len());
            edges.extend(out.iter().copied());
        }
        first.push(edges.len());
        (first, edges)
    }
}
