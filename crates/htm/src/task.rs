//! The compiled task tree: counts, probabilities, enumeration, sampling.

use std::collections::HashMap;
use std::fmt;

use fixedbitset::FixedBitSet;
use num_bigint::BigUint;
use rand::Rng;

use crate::error::{HtmError, Loc};
use crate::file::{Combination, TaskFile};

/// Index of a leaf within a [`Task`] (leaves are numbered in depth-first
/// order of the tree).
pub type LeafId = usize;

/// A leaf: one primitive action of the task.
#[derive(Debug, Clone, PartialEq)]
pub struct Leaf {
    /// Unique name; the identity of the leaf across tasks.
    pub name: String,
    /// Supportive behaviours to offer while this leaf is executed.
    pub behaviours: Vec<String>,
    /// Fixed feature signature from the file, if any.
    pub signature: Option<Vec<f64>>,
    /// The kind of part (`[kinds]`): leaves of one kind share one signature.
    pub kind: Option<String>,
}

/// A behaviour due by where a leaf runs rather than which leaf it is.
#[derive(Debug, Clone, PartialEq)]
pub struct Rule {
    /// The behaviour.
    pub behaviour: String,
    /// Due on the first of these leaves to be executed (empty: none).
    pub first_of: Vec<LeafId>,
    /// Due on the last leaf of the trajectory.
    pub last_leaf: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Kind {
    Leaf(LeafId),
    Sequential,
    Parallel,
    /// Normalised weights.
    Alternative(Vec<f64>),
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Node {
    pub(crate) name: String,
    pub(crate) kind: Kind,
    pub(crate) children: Vec<usize>,
    /// Leaves below this node.
    pub(crate) mask: FixedBitSet,
}

/// A validated hierarchical task model.
///
/// Semantics: a Sequential node runs its children in order; a Parallel node
/// runs all its children one after another in a uniformly random order,
/// each child as a whole block; an Alternative node runs exactly one child,
/// chosen with its (normalised) weight. Every leaf occurs at most once.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    name: String,
    leaves: Vec<Leaf>,
    rules: Vec<Rule>,
    pub(crate) nodes: Vec<Node>,
    pub(crate) root: usize,
    /// For each node, the child index that contains each leaf below it.
    pub(crate) owner: Vec<HashMap<LeafId, usize>>,
}

fn factorial(m: usize) -> BigUint {
    (1..=m).fold(BigUint::from(1u32), |acc, i| acc * BigUint::from(i))
}

/// Uniform integer in `0..n` from 64 random bits (multiply-shift), portable
/// across platforms and versions of `rand`.
pub(crate) fn below<R: Rng + ?Sized>(rng: &mut R, n: usize) -> usize {
    ((u128::from(rng.next_u64()) * n as u128) >> 64) as usize
}

/// Uniform in (0, 1) from 53 random bits, except that the top value rounds
/// to 1.0 (a chance of 2^-53; `sample_into` then picks the last alternative).
pub(crate) fn unit_open<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    ((rng.next_u64() >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
}

impl Task {
    /// Checks a parsed (and merged) file and builds the task.
    ///
    /// # Errors
    /// [`HtmError::Root`], [`HtmError::DuplicateName`],
    /// [`HtmError::UnknownReference`], [`HtmError::EmptyCombination`],
    /// [`HtmError::BadWeight`], [`HtmError::BadNode`], [`HtmError::UsedTwice`],
    /// [`HtmError::Cycle`] or [`HtmError::BadSignature`].
    pub fn from_file(file: &TaskFile) -> Result<Self, HtmError> {
        for l in &file.leaves {
            if let Some(n) = file.nodes.iter().find(|n| n.name == l.name) {
                return Err(HtmError::DuplicateName { name: n.name.clone(), loc: n.loc.clone(), first: l.loc.clone() });
            }
            if let Some(sig) = &l.signature {
                if let Some(v) = sig.iter().find(|v| !(0.0..=1.0).contains(*v)) {
                    return Err(HtmError::BadSignature {
                        leaf: l.name.clone(),
                        loc: l.loc.clone(),
                        message: format!("{v} is not a probability in [0, 1]"),
                    });
                }
                if sig.is_empty() {
                    return Err(HtmError::BadSignature {
                        leaf: l.name.clone(),
                        loc: l.loc.clone(),
                        message: "signature is empty".to_owned(),
                    });
                }
            }
        }
        let Some((root_name, root_loc)) = &file.root else {
            return Err(HtmError::Root { origin: file.origin.clone(), message: "no `root` is given".to_owned() });
        };
        let mut b = Builder { file, leaves: Vec::new(), nodes: Vec::new(), used: HashMap::new(), stack: Vec::new() };
        let root = b.visit(root_name, root_loc)?;
        let sig_len = b.leaves.iter().filter_map(|l| l.signature.as_ref().map(Vec::len)).next();
        if let Some(len) = sig_len
            && let Some(l) = b.leaves.iter().find(|l| l.signature.as_ref().is_some_and(|s| s.len() != len))
        {
            let loc = file.leaves.iter().find(|d| d.name == l.name).map(|d| d.loc.clone()).expect("defined");
            return Err(HtmError::BadSignature {
                leaf: l.name.clone(),
                loc,
                message: format!("signatures must all have the same length ({len})"),
            });
        }
        let n_leaves = b.leaves.len();
        let mut nodes = b.nodes;
        fill_masks(&mut nodes, root, n_leaves);
        let owner = nodes
            .iter()
            .map(|n| {
                let mut m = HashMap::new();
                for (ci, &c) in n.children.iter().enumerate() {
                    for l in nodes[c].mask.ones() {
                        m.insert(l, ci);
                    }
                }
                m
            })
            .collect();
        let name = file.name.clone().unwrap_or_else(|| root_name.clone());
        let mut leaves = b.leaves;
        let id_of = |n: &str, loc: &Loc, leaves: &[Leaf]| {
            leaves
                .iter()
                .position(|l| l.name == n)
                .ok_or_else(|| HtmError::UnknownReference { name: n.to_owned(), loc: loc.clone() })
        };
        let mut rules = Vec::with_capacity(file.rules.len());
        for r in &file.rules {
            let mut first_of = Vec::with_capacity(r.first_of.len());
            for (n, loc) in &r.first_of {
                let id = id_of(n, loc, &leaves)?;
                if first_of.contains(&id) {
                    return Err(HtmError::BadRule {
                        behaviour: r.behaviour.clone(),
                        loc: loc.clone(),
                        message: format!("`{n}` is listed twice"),
                    });
                }
                first_of.push(id);
            }
            first_of.sort_unstable();
            rules.push(Rule { behaviour: r.behaviour.clone(), first_of, last_leaf: r.last_leaf });
        }
        for k in &file.kinds {
            let mut signature: Option<Vec<f64>> = None;
            for (n, loc) in &k.leaves {
                let id = id_of(n, loc, &leaves)?;
                if let Some(other) = &leaves[id].kind {
                    let message = format!("leaf `{n}` is already of kind `{other}`");
                    return Err(HtmError::BadKind { kind: k.name.clone(), loc: loc.clone(), message });
                }
                if let Some(sig) = &leaves[id].signature {
                    if signature.as_ref().is_some_and(|s| s != sig) {
                        let message = "its leaves have different fixed signatures".to_owned();
                        return Err(HtmError::BadKind { kind: k.name.clone(), loc: loc.clone(), message });
                    }
                    signature = Some(sig.clone());
                }
                leaves[id].kind = Some(k.name.clone());
            }
        }
        Ok(Self { name, leaves, rules, nodes, root, owner })
    }

    /// Parses and builds a task from one self-contained text (no `include`).
    ///
    /// # Errors
    /// As [`TaskFile::parse`] and [`Task::from_file`]; a file with `include`
    /// gives [`HtmError::Parse`] (use [`load`](crate::load) for those).
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, HtmError> {
        let file = TaskFile::parse(text, origin)?;
        if let Some((_, loc)) = file.include.first() {
            return Err(HtmError::Parse {
                loc: loc.clone(),
                message: "`include` needs a loader: use htm::load".to_owned(),
            });
        }
        Self::from_file(&file)
    }

    /// The same task under another name.
    #[must_use]
    pub fn renamed(&self, name: &str) -> Task {
        Task { name: name.to_owned(), ..self.clone() }
    }

    /// The task's name.
    #[must_use]
    pub fn name(&self) -> &str {
        &self.name
    }

    /// All leaves, indexed by [`LeafId`].
    #[must_use]
    pub fn leaves(&self) -> &[Leaf] {
        &self.leaves
    }

    /// Number of leaves.
    #[must_use]
    pub fn n_leaves(&self) -> usize {
        self.leaves.len()
    }

    /// The id of the leaf called `name`.
    #[must_use]
    pub fn leaf_id(&self, name: &str) -> Option<LeafId> {
        self.leaves.iter().position(|l| l.name == name)
    }

    /// Every behaviour named by some leaf or rule, sorted and without repeats.
    #[must_use]
    pub fn behaviours(&self) -> Vec<String> {
        let mut v: Vec<String> = self.leaves.iter().flat_map(|l| l.behaviours.iter().cloned()).collect();
        v.extend(self.rules.iter().map(|r| r.behaviour.clone()));
        v.sort();
        v.dedup();
        v
    }

    /// The behaviour rules, in behaviour order.
    #[must_use]
    pub fn rules(&self) -> &[Rule] {
        &self.rules
    }

    /// The behaviours due while `leaf` runs after the leaves of `before`:
    /// the leaf's own, and each rule's that fires (`first_of`: `leaf` is
    /// one of its leaves and none of them is in `before`; `last_leaf`: the
    /// task is complete once `leaf` ends). Sorted, without repeats.
    #[must_use]
    pub fn behaviours_of_step(&self, before: &crate::ExecState, leaf: LeafId) -> Vec<&str> {
        let mut out: Vec<&str> = self.leaves[leaf].behaviours.iter().map(String::as_str).collect();
        let mut complete = None;
        for r in &self.rules {
            let first = r.first_of.contains(&leaf) && r.first_of.iter().all(|&l| !before.is_done(l));
            let last = r.last_leaf && *complete.get_or_insert_with(|| self.is_complete(&self.advance(before, leaf)));
            if first || last {
                out.push(r.behaviour.as_str());
            }
        }
        out.sort_unstable();
        out.dedup();
        out
    }

    /// [`Task::behaviours_of_step`] at each step of the trajectory `leaves`
    /// (each step after the leaves before it).
    #[must_use]
    pub fn behaviours_along(&self, leaves: &[LeafId]) -> Vec<Vec<&str>> {
        let mut before = self.initial_state();
        leaves
            .iter()
            .map(|&l| {
                let due = self.behaviours_of_step(&before, l);
                before = self.advance(&before, l);
                due
            })
            .collect()
    }

    /// The exact number of distinct trajectories (leaf sequences).
    #[must_use]
    pub fn trajectory_count(&self) -> BigUint {
        self.count(self.root)
    }

    fn count(&self, n: usize) -> BigUint {
        let node = &self.nodes[n];
        match &node.kind {
            Kind::Leaf(_) => BigUint::from(1u32),
            Kind::Sequential => node.children.iter().map(|&c| self.count(c)).product(),
            Kind::Parallel => {
                factorial(node.children.len()) * node.children.iter().map(|&c| self.count(c)).product::<BigUint>()
            }
            Kind::Alternative(_) => node.children.iter().map(|&c| self.count(c)).sum(),
        }
    }

    /// The probability that the task produces exactly `leaves` (0 when it
    /// cannot), computed from the tree without enumerating.
    #[must_use]
    pub fn probability(&self, leaves: &[LeafId]) -> f64 {
        if leaves.iter().any(|&l| l >= self.n_leaves()) {
            return 0.0;
        }
        self.prob(self.root, leaves)
    }

    /// [`Task::probability`] of a sequence of leaf names.
    ///
    /// # Errors
    /// [`HtmError::UnknownLeaf`] for a name the task does not have.
    pub fn probability_of_names<S: AsRef<str>>(&self, names: &[S]) -> Result<f64, HtmError> {
        let ids = self.ids(names)?;
        Ok(self.probability(&ids))
    }

    /// Leaf ids of names.
    ///
    /// # Errors
    /// [`HtmError::UnknownLeaf`].
    pub fn ids<S: AsRef<str>>(&self, names: &[S]) -> Result<Vec<LeafId>, HtmError> {
        names
            .iter()
            .map(|n| {
                self.leaf_id(n.as_ref())
                    .ok_or_else(|| HtmError::UnknownLeaf { task: self.name.clone(), name: n.as_ref().to_owned() })
            })
            .collect()
    }

    /// Splits `seq` into maximal runs of leaves owned by the same child of `n`.
    fn runs(&self, n: usize, seq: &[LeafId]) -> Option<Vec<(usize, std::ops::Range<usize>)>> {
        let mut out: Vec<(usize, std::ops::Range<usize>)> = Vec::new();
        for (i, l) in seq.iter().enumerate() {
            let &c = self.owner[n].get(l)?;
            match out.last_mut() {
                Some((lc, r)) if *lc == c => r.end = i + 1,
                _ => out.push((c, i..i + 1)),
            }
        }
        Some(out)
    }

    fn prob(&self, n: usize, seq: &[LeafId]) -> f64 {
        let node = &self.nodes[n];
        if let Kind::Leaf(l) = node.kind {
            return if seq == [l] { 1.0 } else { 0.0 };
        }
        let Some(runs) = self.runs(n, seq) else { return 0.0 };
        let m = node.children.len();
        match &node.kind {
            Kind::Leaf(_) => unreachable!("handled above"),
            Kind::Sequential => {
                if runs.len() != m || runs.iter().enumerate().any(|(i, (c, _))| *c != i) {
                    return 0.0;
                }
                runs.iter().map(|(c, r)| self.prob(node.children[*c], &seq[r.clone()])).product()
            }
            Kind::Parallel => {
                let mut seen = vec![false; m];
                for (c, _) in &runs {
                    if std::mem::replace(&mut seen[*c], true) {
                        return 0.0;
                    }
                }
                if runs.len() != m {
                    return 0.0;
                }
                let orderings: f64 = (1..=m).map(|i| i as f64).product();
                runs.iter().map(|(c, r)| self.prob(node.children[*c], &seq[r.clone()])).product::<f64>() / orderings
            }
            Kind::Alternative(w) => {
                if runs.len() != 1 {
                    return 0.0;
                }
                let (c, r) = &runs[0];
                w[*c] * self.prob(node.children[*c], &seq[r.clone()])
            }
        }
    }

    /// Every trajectory with its probability, when there are at most `limit`.
    /// Order: depth-first over the tree's choices (deterministic).
    ///
    /// # Errors
    /// [`HtmError::TooManyTrajectories`].
    pub fn enumerate(&self, limit: usize) -> Result<Vec<(Vec<LeafId>, f64)>, HtmError> {
        let count = self.trajectory_count();
        if count > BigUint::from(limit) {
            return Err(HtmError::TooManyTrajectories { task: self.name.clone(), count: count.to_string(), limit });
        }
        Ok(self.all(self.root))
    }

    fn all(&self, n: usize) -> Vec<(Vec<LeafId>, f64)> {
        let node = &self.nodes[n];
        let concat = |order: &[usize]| -> Vec<(Vec<LeafId>, f64)> {
            let mut acc: Vec<(Vec<LeafId>, f64)> = vec![(Vec::new(), 1.0)];
            for &c in order {
                let sub = self.all(node.children[c]);
                acc = acc
                    .iter()
                    .flat_map(|(a, pa)| {
                        sub.iter().map(move |(b, pb)| {
                            let mut v = a.clone();
                            v.extend_from_slice(b);
                            (v, pa * pb)
                        })
                    })
                    .collect();
            }
            acc
        };
        match &node.kind {
            Kind::Leaf(l) => vec![(vec![*l], 1.0)],
            Kind::Sequential => concat(&(0..node.children.len()).collect::<Vec<_>>()),
            Kind::Parallel => {
                let m = node.children.len();
                let orderings: f64 = (1..=m).map(|i| i as f64).product();
                let mut out = Vec::new();
                for perm in permutations(m) {
                    out.extend(concat(&perm).into_iter().map(|(v, p)| (v, p / orderings)));
                }
                out
            }
            Kind::Alternative(w) => node
                .children
                .iter()
                .zip(w)
                .flat_map(|(&c, &wi)| self.all(c).into_iter().map(move |(v, p)| (v, p * wi)))
                .collect(),
        }
    }

    /// Samples one trajectory with randomness from `rng` only (portable:
    /// built from `next_u64` bits, so a seeded ChaCha gives the same
    /// trajectory on every platform).
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> Vec<LeafId> {
        let mut out = Vec::new();
        self.sample_into(self.root, rng, &mut out);
        out
    }

    fn sample_into<R: Rng + ?Sized>(&self, n: usize, rng: &mut R, out: &mut Vec<LeafId>) {
        let node = &self.nodes[n];
        match &node.kind {
            Kind::Leaf(l) => out.push(*l),
            Kind::Sequential => node.children.iter().for_each(|&c| self.sample_into(c, rng, out)),
            Kind::Parallel => {
                // Fisher-Yates: a uniformly random order of the children.
                let mut order: Vec<usize> = node.children.clone();
                for i in (1..order.len()).rev() {
                    let j = below(rng, i + 1);
                    order.swap(i, j);
                }
                order.into_iter().for_each(|c| self.sample_into(c, rng, out));
            }
            Kind::Alternative(w) => {
                let u = unit_open(rng);
                let mut acc = 0.0;
                let mut pick = node.children.len() - 1;
                for (i, wi) in w.iter().enumerate() {
                    acc += wi;
                    if u < acc {
                        pick = i;
                        break;
                    }
                }
                self.sample_into(node.children[pick], rng, out);
            }
        }
    }
}

/// All permutations of `0..m` in lexicographic order.
fn permutations(m: usize) -> Vec<Vec<usize>> {
    let mut out = Vec::new();
    let mut cur: Vec<usize> = Vec::with_capacity(m);
    let mut used = vec![false; m];
    fn rec(m: usize, cur: &mut Vec<usize>, used: &mut [bool], out: &mut Vec<Vec<usize>>) {
        if cur.len() == m {
            out.push(cur.clone());
            return;
        }
        for i in 0..m {
            if !used[i] {
                used[i] = true;
                cur.push(i);
                rec(m, cur, used, out);
                cur.pop();
                used[i] = false;
            }
        }
    }
    rec(m, &mut cur, &mut used, &mut out);
    out
}

fn fill_masks(nodes: &mut [Node], n: usize, n_leaves: usize) {
    let children = nodes[n].children.clone();
    let mut mask = FixedBitSet::with_capacity(n_leaves);
    if let Kind::Leaf(l) = nodes[n].kind {
        mask.insert(l);
    }
    for c in children {
        fill_masks(nodes, c, n_leaves);
        mask.union_with(&nodes[c].mask);
    }
    nodes[n].mask = mask;
}

struct Builder<'f> {
    file: &'f TaskFile,
    leaves: Vec<Leaf>,
    nodes: Vec<Node>,
    used: HashMap<String, Loc>,
    stack: Vec<String>,
}

impl Builder<'_> {
    fn visit(&mut self, name: &str, at: &Loc) -> Result<usize, HtmError> {
        if self.stack.iter().any(|s| s == name) {
            return Err(HtmError::Cycle { name: name.to_owned(), loc: at.clone() });
        }
        if self.used.contains_key(name) {
            return Err(HtmError::UsedTwice { name: name.to_owned(), loc: at.clone() });
        }
        self.used.insert(name.to_owned(), at.clone());
        if let Some(l) = self.file.leaves.iter().find(|l| l.name == name) {
            let id = self.leaves.len();
            self.leaves.push(Leaf {
                name: l.name.clone(),
                behaviours: l.behaviours.clone(),
                signature: l.signature.clone(),
                kind: None,
            });
            self.nodes.push(Node {
                name: name.to_owned(),
                kind: Kind::Leaf(id),
                children: Vec::new(),
                mask: FixedBitSet::new(),
            });
            return Ok(self.nodes.len() - 1);
        }
        let Some(def) = self.file.nodes.iter().find(|n| n.name == name) else {
            return Err(HtmError::UnknownReference { name: name.to_owned(), loc: at.clone() });
        };
        if def.children.is_empty() {
            return Err(HtmError::EmptyCombination { node: name.to_owned(), loc: def.loc.clone() });
        }
        let kind = match def.kind {
            Combination::Sequential => Kind::Sequential,
            Combination::Parallel => Kind::Parallel,
            Combination::Alternative => {
                let w = def.weights.clone().unwrap_or_else(|| vec![1.0; def.children.len()]);
                if w.len() != def.children.len() {
                    return Err(HtmError::BadNode {
                        node: name.to_owned(),
                        loc: def.loc.clone(),
                        message: format!("{} weights for {} children", w.len(), def.children.len()),
                    });
                }
                if let Some((index, &value)) = w.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v > 0.0)) {
                    return Err(HtmError::BadWeight { node: name.to_owned(), loc: def.loc.clone(), index, value });
                }
                let s: f64 = w.iter().sum();
                Kind::Alternative(w.into_iter().map(|x| x / s).collect())
            }
        };
        self.stack.push(name.to_owned());
        let idx = self.nodes.len();
        self.nodes.push(Node { name: name.to_owned(), kind, children: Vec::new(), mask: FixedBitSet::new() });
        let mut children = Vec::with_capacity(def.children.len());
        for (c, loc) in &def.children {
            children.push(self.visit(c, loc)?);
        }
        self.nodes[idx].children = children;
        self.stack.pop();
        Ok(idx)
    }
}

impl fmt::Display for Task {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fn rec(t: &Task, n: usize, depth: usize, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            let node = &t.nodes[n];
            let pad = "  ".repeat(depth);
            match &node.kind {
                Kind::Leaf(l) => {
                    let b = &t.leaves[*l].behaviours;
                    if b.is_empty() {
                        writeln!(f, "{pad}- {}", node.name)?;
                    } else {
                        writeln!(f, "{pad}- {}  [{}]", node.name, b.join(", "))?;
                    }
                }
                Kind::Sequential => writeln!(f, "{pad}{} (sequential)", node.name)?,
                Kind::Parallel => writeln!(f, "{pad}{} (parallel)", node.name)?,
                Kind::Alternative(w) => {
                    let ws: Vec<String> = w.iter().map(|x| format!("{x:.3}")).collect();
                    writeln!(f, "{pad}{} (alternative, weights {})", node.name, ws.join(" "))?;
                }
            }
            for &c in &node.children {
                rec(t, c, depth + 1, f)?;
            }
            Ok(())
        }
        rec(self, self.root, 0, f)?;
        for r in &self.rules {
            let mut on = Vec::new();
            if !r.first_of.is_empty() {
                let names: Vec<&str> = r.first_of.iter().map(|&l| self.leaves[l].name.as_str()).collect();
                on.push(format!("the first of {}", names.join(", ")));
            }
            if r.last_leaf {
                on.push("the last leaf".to_owned());
            }
            writeln!(f, "behaviour {}: on {}", r.behaviour, on.join(" and on "))?;
        }
        let mut kinds: Vec<(&str, Vec<&str>)> = Vec::new();
        for l in &self.leaves {
            if let Some(k) = &l.kind {
                match kinds.iter_mut().find(|(n, _)| n == k) {
                    Some((_, v)) => v.push(&l.name),
                    None => kinds.push((k, vec![&l.name])),
                }
            }
        }
        for (k, v) in kinds {
            writeln!(f, "kind {k} (one signature): {}", v.join(", "))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::{below, unit_open};

    /// A "generator" that always gives the same 64 bits.
    struct Fixed(u64);

    impl rand::TryRng for Fixed {
        type Error = std::convert::Infallible;
        fn try_next_u32(&mut self) -> Result<u32, Self::Error> {
            Ok(self.0 as u32)
        }
        fn try_next_u64(&mut self) -> Result<u64, Self::Error> {
            Ok(self.0)
        }
        fn try_fill_bytes(&mut self, dst: &mut [u8]) -> Result<(), Self::Error> {
            dst.fill(0);
            Ok(())
        }
    }

    /// By hand: `below` maps the 64 bits to `floor(x n / 2^64)`, `unit_open`
    /// the top 53 bits `k` to `(k + 1/2) / 2^53`.
    #[test]
    fn uniform_numbers_from_bits_by_hand() {
        assert_eq!(below(&mut Fixed(0), 7), 0);
        assert_eq!(below(&mut Fixed(u64::MAX), 7), 6);
        assert_eq!(below(&mut Fixed(1 << 63), 7), 3);
        assert_eq!(below(&mut Fixed(1 << 62), 4), 1);
        assert_eq!(unit_open(&mut Fixed(0)), 2f64.powi(-54));
        assert_eq!(unit_open(&mut Fixed(1 << 63)), 0.5 + 2f64.powi(-54));
        assert_eq!(unit_open(&mut Fixed(3 << 11)), 3.5 * 2f64.powi(-53));
        // The top value rounds to 1 (2^53 - 1/2 is a tie, rounded to even):
        // a chance of 2^-53, which sampling gives to the last alternative.
        assert_eq!(unit_open(&mut Fixed(u64::MAX)), 1.0);
    }

    /// An alternative of weights 1 and 3 (0.25 and 0.75): the first for the
    /// smallest draws, the second from 0.25 on, and for the top draw, 1.0,
    /// the last alternative.
    #[test]
    fn alternatives_by_fixed_draws() {
        let t = super::Task::from_toml(
            "root = \"s\"\n[leaves.a]\n[leaves.b]\n[nodes.s]\nalternative = [\"a\", \"b\"]\nweights = [1, 3]\n",
            "t.toml",
        )
        .unwrap();
        let (a, b) = (t.leaf_id("a").unwrap(), t.leaf_id("b").unwrap());
        assert_eq!(t.sample(&mut Fixed(0)), [a]);
        assert_eq!(t.sample(&mut Fixed((1 << 62) - (1 << 11))), [a], "just under 0.25");
        assert_eq!(t.sample(&mut Fixed(1 << 62)), [b], "0.25 + 2^-54");
        assert_eq!(t.sample(&mut Fixed(u64::MAX)), [b], "1.0");
        assert_eq!(t.enumerate(2).unwrap().len(), 2);
        assert!(t.enumerate(1).is_err(), "two trajectories over a limit of one");
    }

    /// A draw equal to a cumulative weight goes to the next alternative: with
    /// weights 1 and 2^54 (normalised: 2^-54, since 2^54 + 1 rounds to 2^54,
    /// and 1), the smallest draw, 2^-54, is not below the first.
    #[test]
    fn a_draw_at_a_cumulative_weight_goes_on() {
        let t = super::Task::from_toml(
            "root = \"s\"\n[leaves.a]\n[leaves.b]\n[nodes.s]\nalternative = [\"a\", \"b\"]\nweights = [1, 18014398509481984]\n",
            "t.toml",
        )
        .unwrap();
        assert_eq!(t.sample(&mut Fixed(0)), [t.leaf_id("b").unwrap()]);
        assert_eq!(t.probability(&[t.leaf_id("a").unwrap()]), 2f64.powi(-54));
    }
}
