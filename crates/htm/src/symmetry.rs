//! Canonical forms and leaf symmetries of a task tree.
//!
//! Two children of a Parallel node (or of an Alternative node, with equal
//! weights) whose subtrees have the same shape can be exchanged without
//! changing any trajectory's probability, up to the names of their leaves.
//! So an observer who learns leaves from unlabeled observations of the
//! task cannot tell which of them is which: their leaves are
//! *interchangeable*. [`Task::symmetries`] lists generators of that group
//! of exchanges; [`Task::is_invariant_under`] tells whether another task
//! treats the same leaves interchangeably too.

use std::collections::HashMap;

use crate::task::{Kind, LeafId, Task};

impl Task {
    /// A text that two tasks share exactly when they have the same
    /// trajectories with the same probabilities over leaves of the same
    /// names: the tree with Parallel children, and Alternative children with
    /// their weights, in a canonical order (node names, behaviours and
    /// signatures are left out), a node of one child written as that child
    /// and a Sequential node's Sequential children spliced into it. Tasks
    /// that differ only in how they nest Alternative nodes
    /// (`A(A(a, b), c)` against `A(a, b, c)` with the product weights) may
    /// still be told apart.
    #[must_use]
    pub fn canonical_form(&self) -> String {
        self.canon(self.root, &|l| Some(self.leaves()[l].name.clone()))
    }

    /// The shape of node `n`: leaves named by `name` (`None`: anonymous).
    /// A node of one child is that child; a Sequential child of a
    /// Sequential node is spliced into it (the same trajectories).
    fn canon(&self, n: usize, name: &dyn Fn(LeafId) -> Option<String>) -> String {
        let node = &self.nodes[self.through_single(n)];
        let kids = || node.children.iter().map(|&c| self.canon(c, name));
        match &node.kind {
            Kind::Leaf(l) => name(*l).map_or_else(|| "L".to_owned(), |s| format!("{s:?}")),
            Kind::Sequential => {
                let mut parts = Vec::new();
                self.sequence_parts(node.children.as_slice(), name, &mut parts);
                format!("S({})", parts.join(","))
            }
            Kind::Parallel => {
                let mut v: Vec<String> = kids().collect();
                v.sort();
                format!("P({})", v.join(","))
            }
            Kind::Alternative(w) => {
                let mut v: Vec<String> = kids().zip(w).map(|(c, x)| format!("{:016x}:{c}", x.to_bits())).collect();
                v.sort();
                format!("A({})", v.join(","))
            }
        }
    }

    /// `n`, or the node below it that a chain of one-child nodes leads to.
    fn through_single(&self, mut n: usize) -> usize {
        while self.nodes[n].children.len() == 1 {
            n = self.nodes[n].children[0];
        }
        n
    }

    /// The shapes of a Sequential node's `children`, each Sequential one's
    /// own children in its place.
    fn sequence_parts(&self, children: &[usize], name: &dyn Fn(LeafId) -> Option<String>, out: &mut Vec<String>) {
        for &c in children {
            let c = self.through_single(c);
            match self.nodes[c].kind {
                Kind::Sequential => self.sequence_parts(&self.nodes[c].children, name, out),
                _ => out.push(self.canon(c, name)),
            }
        }
    }

    /// The leaves below `n` in a canonical order: two subtrees of the same
    /// shape list corresponding leaves at the same positions.
    fn canonical_leaves(&self, n: usize, shapes: &[String], out: &mut Vec<LeafId>) {
        let node = &self.nodes[n];
        match &node.kind {
            Kind::Leaf(l) => out.push(*l),
            Kind::Sequential => node.children.iter().for_each(|&c| self.canonical_leaves(c, shapes, out)),
            Kind::Parallel | Kind::Alternative(_) => {
                let mut kids: Vec<usize> = node.children.clone();
                kids.sort_by(|&a, &b| shapes[a].cmp(&shapes[b]));
                kids.into_iter().for_each(|c| self.canonical_leaves(c, shapes, out));
            }
        }
    }

    /// Generators of the exchanges of interchangeable leaves: each is a
    /// list of leaf pairs swapped together (for the chair, one generator
    /// swaps `gather_leg_1` with `gather_leg_2` and `assemble_leg_1` with
    /// `assemble_leg_2`). Empty when every leaf can be told apart by its
    /// place in the tree.
    #[must_use]
    pub fn symmetries(&self) -> Vec<Vec<(LeafId, LeafId)>> {
        let shapes: Vec<String> = (0..self.nodes.len()).map(|n| self.canon(n, &|_| None)).collect();
        let mut out = Vec::new();
        for node in &self.nodes {
            let key = |ci: usize| match &node.kind {
                Kind::Alternative(w) => Some(format!("{:016x}:{}", w[ci].to_bits(), shapes[node.children[ci]])),
                Kind::Parallel => Some(shapes[node.children[ci]].clone()),
                _ => None,
            };
            let mut classes: Vec<(String, Vec<usize>)> = Vec::new();
            for ci in 0..node.children.len() {
                let Some(k) = key(ci) else { continue };
                match classes.iter_mut().find(|(x, _)| *x == k) {
                    Some((_, v)) => v.push(node.children[ci]),
                    None => classes.push((k, vec![node.children[ci]])),
                }
            }
            for (_, members) in classes {
                let mut first = Vec::new();
                self.canonical_leaves(members[0], &shapes, &mut first);
                for &other in &members[1..] {
                    let mut second = Vec::new();
                    self.canonical_leaves(other, &shapes, &mut second);
                    out.push(first.iter().copied().zip(second).collect());
                }
            }
        }
        out
    }

    /// Whether exchanging the leaves of each pair of `swaps` (by name; names
    /// this task lacks are ignored) leaves the task as it is, trajectories
    /// and probabilities alike.
    #[must_use]
    pub fn is_invariant_under(&self, swaps: &[(&str, &str)]) -> bool {
        let mut map: HashMap<&str, &str> = HashMap::new();
        for &(a, b) in swaps {
            map.insert(a, b);
            map.insert(b, a);
        }
        let renamed = self.canon(self.root, &|l| {
            let n = self.leaves()[l].name.as_str();
            Some(map.get(n).copied().unwrap_or(n).to_owned())
        });
        renamed == self.canonical_form()
    }

    /// The expected number of leaves of a trajectory (Alternative branches
    /// weighted by their probabilities).
    #[must_use]
    pub fn expected_length(&self) -> f64 {
        self.expected(self.root)
    }

    fn expected(&self, n: usize) -> f64 {
        let node = &self.nodes[n];
        match &node.kind {
            Kind::Leaf(_) => 1.0,
            Kind::Sequential | Kind::Parallel => node.children.iter().map(|&c| self.expected(c)).sum(),
            Kind::Alternative(w) => node.children.iter().zip(w).map(|(&c, x)| x * self.expected(c)).sum(),
        }
    }
}
