//! A task tree induced from trajectories given as leaf names ([`induce`]).
//!
//! The tree is built top down: each step splits the leaves of the log (the
//! trajectories, each projected onto the leaves of the subtree being built)
//! by the first of these cuts that holds, and recurses on each part:
//!
//! 1. **Alternative**: the leaves fall into groups no trajectory mixes (the
//!    connected components of "some trajectory holds both"); the weights
//!    are the numbers of trajectories of each group.
//! 2. **Sequential**: groups in a fixed order. Two leaves are in the same
//!    group when no trajectory holds both, or when both orders are seen;
//!    the groups (connected components) must appear in one order in every
//!    trajectory, each trajectory the concatenation of its parts.
//! 3. **Parallel**, children run as blocks: two leaves are in the same
//!    child when no trajectory holds both, or when they are always seen in
//!    one order; and groups are merged when the smallest union of groups
//!    holding both that is contiguous in every trajectory is not every
//!    leaf (a block of siblings always run together). Each child must be
//!    contiguous in every trajectory.
//! 4. Otherwise (trajectories no tree of these nodes produces, as when
//!    people deviate), a **Sequential** of the leaves by their mean
//!    position.
//!
//! With every order the tree allows between siblings seen, the cuts find
//! the tree's own structure (up to how it nests nodes of one kind) and the
//! alternative weights its frequencies, so the induced task gives every
//! trajectory its relative frequency in the log. Where orders are missing
//! the rules prefer the simpler explanation: a pair seen in one order only
//! is taken to be in sequence, a block of siblings always seen together
//! stays one child. Leaves repeated in a trajectory count at their first
//! occurrence.
//!
//! # Deviating trajectories
//! [`induce_with`] takes a fraction `noise` (for example 0.05) of the
//! trajectories to be deviations (a step skipped, repeated or swapped):
//! a pair counts as co-occurring, or as seen in an order, only in more than
//! that fraction of the trajectories that could show it; a cut holds if all
//! but that fraction of the trajectories follow it (the Sequential cut in
//! its most common order of the groups), and the trajectories that do not
//! are left out of the subtrees below it; a group joins a block when more
//! than that fraction of the trajectories put it inside. Nothing else is
//! dropped: with `noise = 0` every trajectory counts.
//!
//! The result is a task file ([`Induced::toml`]) that [`crate::Task`] reads
//! back: leaves by name, nodes `n1`, `n2`, ... in the order they were
//! built.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

use crate::{HtmError, Task};

/// What [`induce`] found.
#[derive(Debug, Clone)]
pub struct Induced {
    /// The task file, readable by a person and by [`Task::from_toml`].
    pub toml: String,
    /// The task it defines.
    pub task: Task,
}

enum Tree {
    Leaf(usize),
    Node { kind: &'static str, children: Vec<Tree>, weights: Option<Vec<f64>> },
}

/// Induces a task named `name` from trajectories of leaf names (module
/// docs).
///
/// # Errors
/// [`HtmError::Induce`] for no trajectories, an empty one, or a leaf name
/// that is not a bare TOML key (letters, digits, `_` and `-`).
pub fn induce<S: AsRef<str>>(name: &str, trajectories: &[Vec<S>]) -> Result<Induced, HtmError> {
    induce_with(name, trajectories, 0.0)
}

/// [`induce`] that takes what fewer than a fraction `noise` of the
/// trajectories show for deviations (module docs, "Deviating
/// trajectories"); `noise = 0` is [`induce`].
///
/// # Errors
/// As [`induce`]; [`HtmError::Induce`] for `noise` outside `[0, 0.5)`.
pub fn induce_with<S: AsRef<str>>(name: &str, trajectories: &[Vec<S>], noise: f64) -> Result<Induced, HtmError> {
    if !(0.0..0.5).contains(&noise) {
        return Err(HtmError::Induce(format!("noise = {noise} must be in [0, 0.5)")));
    }
    let bad = HtmError::Induce;
    if trajectories.is_empty() {
        return Err(bad("no trajectories to induce a task from".into()));
    }
    let mut names: Vec<String> = Vec::new();
    let mut index: BTreeMap<String, usize> = BTreeMap::new();
    let mut log: Vec<Vec<usize>> = Vec::with_capacity(trajectories.len());
    for (i, t) in trajectories.iter().enumerate() {
        if t.is_empty() {
            return Err(bad(format!("trajectory {i} is empty")));
        }
        let mut seen = BTreeSet::new();
        let mut ids = Vec::with_capacity(t.len());
        for l in t {
            let l = l.as_ref();
            if !is_bare_key(l) {
                return Err(bad(format!("trajectory {i}: leaf name {l:?} is not a bare TOML key")));
            }
            let id = *index.entry(l.to_owned()).or_insert_with(|| {
                names.push(l.to_owned());
                names.len() - 1
            });
            if seen.insert(id) {
                ids.push(id);
            }
        }
        log.push(ids);
    }
    let all: BTreeSet<usize> = (0..names.len()).collect();
    let tree = split(&log, &all, noise);
    let mut text = format!("name = {name:?}\n");
    let mut nodes = String::new();
    let mut counter = 0;
    let root = write_tree(&tree, &names, &mut nodes, &mut counter);
    let _ = writeln!(text, "root = {root:?}\n");
    let mut sorted = names.clone();
    sorted.sort();
    for l in &sorted {
        let _ = writeln!(text, "[leaves.{l}]");
    }
    text.push_str(&nodes);
    let task = Task::from_toml(&text, &format!("induced `{name}`"))?;
    Ok(Induced { toml: text, task })
}

/// Whether `s` can be a bare TOML key (letters, digits, `_`, `-`; not
/// empty), as the names of tasks, nodes and leaves written into task files
/// must be.
///
/// ```
/// assert!(htm::is_bare_key("leaf_1"));
/// assert!(!htm::is_bare_key("a leaf") && !htm::is_bare_key(""));
/// ```
#[must_use]
pub fn is_bare_key(s: &str) -> bool {
    !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

/// Writes the nodes of `tree` (children first) and returns its name.
fn write_tree(tree: &Tree, names: &[String], out: &mut String, counter: &mut usize) -> String {
    match tree {
        Tree::Leaf(l) => names[*l].clone(),
        Tree::Node { kind, children, weights } => {
            *counter += 1;
            let me = format!("n{counter}");
            let kids: Vec<String> = children.iter().map(|c| write_tree(c, names, out, counter)).collect();
            let quoted: Vec<String> = kids.iter().map(|k| format!("{k:?}")).collect();
            let _ = write!(out, "\n[nodes.{me}]\n{kind} = [{}]\n", quoted.join(", "));
            if let Some(w) = weights {
                let w: Vec<String> = w.iter().map(|x| format!("{x:?}")).collect();
                let _ = writeln!(out, "weights = [{}]", w.join(", "));
            }
            me
        }
    }
}

/// The log projected onto `part`, empty projections dropped.
fn project(log: &[Vec<usize>], part: &BTreeSet<usize>) -> Vec<Vec<usize>> {
    log.iter()
        .map(|t| t.iter().copied().filter(|l| part.contains(l)).collect::<Vec<_>>())
        .filter(|t| !t.is_empty())
        .collect()
}

/// Connected components of `leaves` under `linked`, ordered by smallest
/// leaf.
fn components(leaves: &BTreeSet<usize>, linked: impl Fn(usize, usize) -> bool) -> Vec<BTreeSet<usize>> {
    let v: Vec<usize> = leaves.iter().copied().collect();
    let mut parent: Vec<usize> = (0..v.len()).collect();
    fn find(p: &mut [usize], i: usize) -> usize {
        let mut r = i;
        while p[r] != r {
            r = p[r];
        }
        p[i] = r;
        r
    }
    for i in 0..v.len() {
        for j in i + 1..v.len() {
            if linked(v[i], v[j]) {
                let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                parent[a.max(b)] = a.min(b);
            }
        }
    }
    let mut groups: BTreeMap<usize, BTreeSet<usize>> = BTreeMap::new();
    for (i, &leaf) in v.iter().enumerate() {
        let r = find(&mut parent, i);
        groups.entry(r).or_default().insert(leaf);
    }
    groups.into_values().collect()
}

/// Pairwise counts of a log: trajectories holding each leaf, each pair,
/// and each order of a pair.
struct Pairs {
    index: BTreeMap<usize, usize>,
    n: usize,
    single: Vec<usize>,
    both: Vec<usize>,
    before: Vec<usize>,
    noise: f64,
}

impl Pairs {
    fn new(log: &[Vec<usize>], leaves: &BTreeSet<usize>, noise: f64) -> Self {
        let index: BTreeMap<usize, usize> = leaves.iter().enumerate().map(|(i, &l)| (l, i)).collect();
        let n = leaves.len();
        let mut p = Self { index, n, single: vec![0; n], both: vec![0; n * n], before: vec![0; n * n], noise };
        for t in log {
            for (i, &x) in t.iter().enumerate() {
                let a = p.index[&x];
                p.single[a] += 1;
                for &y in &t[i + 1..] {
                    let b = p.index[&y];
                    p.both[a * n + b] += 1;
                    p.both[b * n + a] += 1;
                    p.before[a * n + b] += 1;
                }
            }
        }
        p
    }

    /// More than `noise` of the rarer leaf's trajectories hold both.
    fn co_occur(&self, x: usize, y: usize) -> bool {
        let (a, b) = (self.index[&x], self.index[&y]);
        let both = self.both[a * self.n + b] as f64;
        both > 0.0 && both > self.noise * self.single[a].min(self.single[b]) as f64
    }

    /// Each order in more than `noise` of the trajectories holding both.
    fn both_orders(&self, x: usize, y: usize) -> bool {
        let (a, b) = (self.index[&x], self.index[&y]);
        let both = self.both[a * self.n + b] as f64;
        let (ab, ba) = (self.before[a * self.n + b] as f64, self.before[b * self.n + a] as f64);
        ab > 0.0 && ba > 0.0 && ab.min(ba) > self.noise * both
    }
}

fn split(log: &[Vec<usize>], leaves: &BTreeSet<usize>, noise: f64) -> Tree {
    if leaves.len() == 1 {
        return Tree::Leaf(*leaves.iter().next().expect("one leaf"));
    }
    let pairs = Pairs::new(log, leaves, noise);
    let group_of = |groups: &[BTreeSet<usize>], l: usize| groups.iter().position(|g| g.contains(&l)).expect("a group");
    // 1. Alternative: trajectories that mix groups are deviations.
    let groups = components(leaves, |x, y| pairs.co_occur(x, y));
    if groups.len() > 1 {
        let pure: Vec<Vec<usize>> = log
            .iter()
            .filter(|t| t.iter().all(|&l| group_of(&groups, l) == group_of(&groups, t[0])))
            .cloned()
            .collect();
        if pure.len() as f64 >= (1.0 - noise) * log.len() as f64 {
            let weights = groups.iter().map(|g| pure.iter().filter(|t| g.contains(&t[0])).count() as f64).collect();
            let children = groups.iter().map(|g| split(&project(&pure, g), g, noise)).collect();
            return Tree::Node { kind: "alternative", children, weights: Some(weights) };
        }
    }
    // 2. Sequential: the trajectories in the most common order of the
    // groups, each the concatenation of its parts.
    let groups = components(leaves, |x, y| !pairs.co_occur(x, y) || pairs.both_orders(x, y));
    if groups.len() > 1
        && let Some((order, kept)) = sequence_order(log, &groups, noise)
    {
        let children = order.iter().map(|&g| split(&project(&kept, &groups[g]), &groups[g], noise)).collect();
        return Tree::Node { kind: "sequential", children, weights: None };
    }
    // 3. Parallel, children as blocks.
    let groups = components(leaves, |x, y| !pairs.co_occur(x, y) || !pairs.both_orders(x, y));
    let groups = merge_blocks(log, groups, leaves.len(), noise);
    let kept: Vec<Vec<usize>> = log.iter().filter(|t| groups.iter().all(|g| contiguous(t, g))).cloned().collect();
    if groups.len() > 1 && kept.len() as f64 >= (1.0 - noise) * log.len() as f64 && !kept.is_empty() {
        let children = groups.iter().map(|g| split(&project(&kept, g), g, noise)).collect();
        return Tree::Node { kind: "parallel", children, weights: None };
    }
    // 4. No tree of these nodes: the leaves by mean position.
    let mut pos: Vec<(f64, usize)> = leaves
        .iter()
        .map(|&l| {
            let (mut s, mut n) = (0.0, 0.0);
            for t in log {
                if let Some(i) = t.iter().position(|&x| x == l) {
                    s += i as f64 / t.len() as f64;
                    n += 1.0;
                }
            }
            (if n > 0.0 { s / n } else { 0.0 }, l)
        })
        .collect();
    pos.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    Tree::Node { kind: "sequential", children: pos.into_iter().map(|(_, l)| Tree::Leaf(l)).collect(), weights: None }
}

/// The most common order of `groups` over the trajectories that are the
/// concatenation of their parts (each part non-empty), and those
/// trajectories, if they are all but at most a fraction `noise`.
fn sequence_order(log: &[Vec<usize>], groups: &[BTreeSet<usize>], noise: f64) -> Option<(Vec<usize>, Vec<Vec<usize>>)> {
    let group_of = |l: usize| groups.iter().position(|g| g.contains(&l)).expect("a group");
    let mut orders: BTreeMap<Vec<usize>, Vec<&Vec<usize>>> = BTreeMap::new();
    for t in log {
        let mut seen: Vec<usize> = Vec::new();
        let mut ok = true;
        for &l in t {
            let g = group_of(l);
            match seen.last() {
                Some(&last) if last == g => {}
                _ if seen.contains(&g) => ok = false,
                _ => seen.push(g),
            }
        }
        if ok && seen.len() == groups.len() {
            orders.entry(seen).or_default().push(t);
        }
    }
    let (order, kept) = orders.into_iter().max_by(|a, b| a.1.len().cmp(&b.1.len()).then(b.0.cmp(&a.0)))?;
    if (kept.len() as f64) < (1.0 - noise) * log.len() as f64 {
        return None;
    }
    Some((order, kept.into_iter().cloned().collect()))
}

/// Merges groups that lie in one block of every trajectory: for each pair,
/// the smallest union of groups that holds both and is contiguous in every
/// trajectory (grown by the groups found between its members); if that is
/// not every leaf, its groups are one child.
fn merge_blocks(log: &[Vec<usize>], mut groups: Vec<BTreeSet<usize>>, all: usize, noise: f64) -> Vec<BTreeSet<usize>> {
    'again: loop {
        for i in 0..groups.len() {
            for j in i + 1..groups.len() {
                let mut members: BTreeSet<usize> = (i..=i).chain(j..=j).collect();
                loop {
                    let union: BTreeSet<usize> = members.iter().flat_map(|&g| groups[g].iter().copied()).collect();
                    // How many trajectories put each group inside the span.
                    let mut inside = vec![0usize; groups.len()];
                    for t in log {
                        let at: Vec<usize> =
                            t.iter().enumerate().filter(|(_, l)| union.contains(l)).map(|(p, _)| p).collect();
                        if let (Some(&lo), Some(&hi)) = (at.first(), at.last()) {
                            let mut here: BTreeSet<usize> = BTreeSet::new();
                            for l in &t[lo..=hi] {
                                here.insert(groups.iter().position(|g| g.contains(l)).expect("a group"));
                            }
                            for g in here {
                                inside[g] += 1;
                            }
                        }
                    }
                    let mut grown = members.clone();
                    for (g, &c) in inside.iter().enumerate() {
                        if c as f64 > noise * log.len() as f64 {
                            grown.insert(g);
                        }
                    }
                    if grown == members {
                        break;
                    }
                    members = grown;
                }
                let size: usize = members.iter().map(|&g| groups[g].len()).sum();
                if size < all {
                    let merged: BTreeSet<usize> = members.iter().flat_map(|&g| groups[g].iter().copied()).collect();
                    let mut rest: Vec<BTreeSet<usize>> = groups
                        .iter()
                        .enumerate()
                        .filter(|(g, _)| !members.contains(g))
                        .map(|(_, g)| g.clone())
                        .collect();
                    rest.push(merged);
                    rest.sort_by_key(|g| *g.iter().next().expect("non-empty"));
                    groups = rest;
                    continue 'again;
                }
            }
        }
        return groups;
    }
}

/// Whether the members of `g` in `t` are consecutive.
fn contiguous(t: &[usize], g: &BTreeSet<usize>) -> bool {
    let at: Vec<usize> = t.iter().enumerate().filter(|(_, l)| g.contains(l)).map(|(i, _)| i).collect();
    at.windows(2).all(|w| w[1] == w[0] + 1)
}
