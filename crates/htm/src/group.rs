//! Building a tree up from "any order": the task that allows every order of
//! a set of leaves ([`Task::any_order`]), and the tasks one grouping move
//! away from a task ([`Task::groupings`]), where `task-hmm`'s `induce_tree`
//! searches for the tree that recordings of people follow.
//!
//! A grouping move takes two children `a` and `b` of a Parallel node of at
//! least three children and makes them one child, done as one block: a
//! Sequential node `[a, b]` or `[b, a]` (a Sequential `a` or `b` spliced
//! into it, so that `[[x, y], b]` is written `[x, y, b]`: the same
//! trajectories), or a Parallel node of the two (a Parallel `a` or `b`
//! spliced into it likewise). A split ([`Task::splits`]) makes a Parallel
//! node of at least three children Sequential over one of them and a new
//! Parallel node of the others, the one first or last. Every move allows a
//! subset of the orders the task allowed; with [`Task::rearrangements`] (a
//! two-child Parallel node made Sequential, say) a chain of moves from
//! [`Task::any_order`] reaches a tree with the trajectories of any tree of
//! Sequential and Parallel nodes over the leaves. The new
//! node is named `g1`, `g2`, ... (the first name not taken); the moved task
//! keeps the other node names and the leaves' behaviours, and has no rules
//! and no kinds of parts. [`Task::exchanges`] lists the trees with two
//! leaves exchanged, which mends a block built from the wrong pair of
//! look-alike leaves.

use std::collections::BTreeSet;
use std::fmt::Write as _;

use crate::rearrange::Rearrangement;
use crate::task::Kind;
use crate::{HtmError, Task};

/// A node of a tree being written: its kind and its children (node names).
#[derive(Clone)]
pub(crate) struct Owned {
    pub(crate) name: String,
    pub(crate) kind: &'static str,
    pub(crate) children: Vec<String>,
    pub(crate) weights: Option<Vec<f64>>,
}

impl Task {
    /// The task named `name` that allows every order of `leaves`, each
    /// done once (one Parallel node `all` over them, or the leaf alone),
    /// with no behaviours.
    ///
    /// # Errors
    /// [`HtmError::Induce`] for no leaves, a repeated leaf, or a name that
    /// is not a bare TOML key or is `all`.
    pub fn any_order<S: AsRef<str>>(name: &str, leaves: &[S]) -> Result<Task, HtmError> {
        let bad = |m: String| HtmError::Induce(m);
        if leaves.is_empty() {
            return Err(bad("no leaves to order".into()));
        }
        let mut seen = BTreeSet::new();
        for l in leaves {
            let l = l.as_ref();
            if l == "all" || !crate::induce::is_bare_key(l) {
                return Err(bad(format!("leaf name {l:?} is not a bare TOML key other than `all`")));
            }
            if !seen.insert(l) {
                return Err(bad(format!("leaf `{l}` is given twice")));
            }
        }
        let names: Vec<&str> = leaves.iter().map(AsRef::as_ref).collect();
        let root = if names.len() == 1 { names[0] } else { "all" };
        let mut text = format!("name = {name:?}\nroot = {root:?}\n");
        for l in &names {
            let _ = writeln!(text, "\n[leaves.{l}]");
        }
        if names.len() > 1 {
            let kids: Vec<String> = names.iter().map(|l| format!("{l:?}")).collect();
            let _ = write!(text, "\n[nodes.all]\nparallel = [{}]\n", kids.join(", "));
        }
        Task::from_toml(&text, &format!("any order of `{name}`"))
    }

    /// Every task one grouping move away from this one (module docs), named
    /// `name`, in a fixed order (by node, then by pair, then Sequential
    /// `[a, b]`, `[b, a]`, Parallel).
    ///
    /// # Errors
    /// [`HtmError`] if a moved task does not validate.
    pub fn groupings(&self, name: &str) -> Result<Vec<Rearrangement>, HtmError> {
        let (owned, fresh) = self.owned();
        let mut out = Vec::new();
        for (p, node) in self.nodes.iter().enumerate() {
            if !matches!(node.kind, Kind::Parallel) || node.children.len() < 3 {
                continue;
            }
            let c = node.children.len();
            for i in 0..c {
                for j in i + 1..c {
                    let (a, b) = (node.children[i], node.children[j]);
                    for (kind, first, second) in [("sequential", a, b), ("sequential", b, a), ("parallel", a, b)] {
                        // The two children's own children, where they are
                        // of the new node's kind (spliced), else themselves.
                        let splice = |n: usize| -> Vec<String> {
                            let same = matches!(
                                (&self.nodes[n].kind, kind),
                                (Kind::Sequential, "sequential") | (Kind::Parallel, "parallel")
                            );
                            if same { owned[n].children.clone() } else { vec![owned[n].name.clone()] }
                        };
                        let mut kids = splice(first);
                        kids.extend(splice(second));
                        let group = Owned { name: fresh.clone(), kind, children: kids.clone(), weights: None };
                        // The parent lists the group where `a` was.
                        let parent: Vec<String> = node
                            .children
                            .iter()
                            .filter(|&&x| x != b)
                            .map(|&x| if x == a { fresh.clone() } else { self.nodes[x].name.clone() })
                            .collect();
                        let text = self.write_grouped(name, &owned, p, "parallel", parent, &group);
                        let description = format!("{}: {} [{}] as {}", node.name, kind, kids.join(", "), fresh);
                        let task = Task::from_toml(&text, &format!("grouped `{name}`"))?;
                        out.push(Rearrangement { description, task });
                    }
                }
            }
        }
        Ok(out)
    }

    /// The nodes as names, and the first node name `g1`, `g2`, ... not taken.
    pub(crate) fn owned(&self) -> (Vec<Owned>, String) {
        let owned: Vec<Owned> = self
            .nodes
            .iter()
            .map(|n| Owned {
                name: n.name.clone(),
                kind: match n.kind {
                    Kind::Leaf(_) => "leaf",
                    Kind::Sequential => "sequential",
                    Kind::Parallel => "parallel",
                    Kind::Alternative(_) => "alternative",
                },
                children: n.children.iter().map(|&c| self.nodes[c].name.clone()).collect(),
                weights: match &n.kind {
                    Kind::Alternative(w) => Some(w.clone()),
                    _ => None,
                },
            })
            .collect();
        let taken: BTreeSet<&str> = self.nodes.iter().map(|n| n.name.as_str()).collect();
        let fresh = (1..).map(|i| format!("g{i}")).find(|g| !taken.contains(g.as_str())).expect("a free name");
        (owned, fresh)
    }

    /// Every task one split away from this one (module docs), named `name`,
    /// in a fixed order (by node, then by child, first before last).
    ///
    /// # Errors
    /// [`HtmError`] if a moved task does not validate.
    pub fn splits(&self, name: &str) -> Result<Vec<Rearrangement>, HtmError> {
        let (owned, fresh) = self.owned();
        let mut out = Vec::new();
        for (p, node) in self.nodes.iter().enumerate() {
            if !matches!(node.kind, Kind::Parallel) || node.children.len() < 3 {
                continue;
            }
            for &x in &node.children {
                let rest: Vec<String> =
                    node.children.iter().filter(|&&y| y != x).map(|&y| self.nodes[y].name.clone()).collect();
                let group = Owned { name: fresh.clone(), kind: "parallel", children: rest, weights: None };
                let alone = match self.nodes[x].kind {
                    Kind::Sequential => owned[x].children.clone(),
                    _ => vec![owned[x].name.clone()],
                };
                for first in [true, false] {
                    let mut kids = alone.clone();
                    if first {
                        kids.push(fresh.clone());
                    } else {
                        kids.insert(0, fresh.clone());
                    }
                    let text = self.write_grouped(name, &owned, p, "sequential", kids.clone(), &group);
                    let description = format!(
                        "{}: sequential [{}] with {} parallel [{}]",
                        node.name,
                        kids.join(", "),
                        fresh,
                        group.children.join(", ")
                    );
                    let task = Task::from_toml(&text, &format!("grouped `{name}`"))?;
                    out.push(Rearrangement { description, task });
                }
            }
        }
        Ok(out)
    }

    /// Every task with two of this one's leaves exchanged in the tree (each
    /// takes the other's place; the leaves keep their behaviours), named
    /// `name`, in a fixed order (by pair of leaves).
    ///
    /// # Errors
    /// [`HtmError`] if a moved task does not validate.
    pub fn exchanges(&self, name: &str) -> Result<Vec<Rearrangement>, HtmError> {
        let (owned, _) = self.owned();
        let n = self.leaves().len();
        let mut out = Vec::new();
        for a in 0..n {
            for b in a + 1..n {
                let (x, y) = (self.leaves()[a].name.as_str(), self.leaves()[b].name.as_str());
                let swap = |c: &String| -> String {
                    if c == x {
                        y.to_owned()
                    } else if c == y {
                        x.to_owned()
                    } else {
                        c.clone()
                    }
                };
                let nodes: Vec<Owned> = owned
                    .iter()
                    .filter(|o| o.kind != "leaf")
                    .map(|o| Owned { children: o.children.iter().map(swap).collect(), ..o.clone() })
                    .collect();
                let text = self.write_nodes(name, &nodes);
                let task = Task::from_toml(&text, &format!("exchanged `{name}`"))?;
                out.push(Rearrangement { description: format!("exchange {x} and {y}"), task });
            }
        }
        Ok(out)
    }

    /// The task file of this task named `name` with node `parent` made a
    /// `kind` node of `children` and node `group` added; nodes that
    /// the group spliced in and that nothing lists any more are left out.
    fn write_grouped(
        &self,
        name: &str,
        owned: &[Owned],
        parent: usize,
        kind: &'static str,
        children: Vec<String>,
        group: &Owned,
    ) -> String {
        let mut nodes: Vec<&Owned> = owned.iter().filter(|n| n.kind != "leaf").collect();
        let replaced = Owned { name: owned[parent].name.clone(), kind, children, weights: None };
        for n in &mut nodes {
            if n.name == owned[parent].name {
                *n = &replaced;
            }
        }
        nodes.push(group);
        // Keep only the nodes reachable from the root.
        let root = self.nodes[self.root].name.clone();
        let mut reach = BTreeSet::new();
        let mut stack = vec![root.clone()];
        while let Some(x) = stack.pop() {
            if let Some(n) = nodes.iter().find(|n| n.name == x)
                && reach.insert(x)
            {
                stack.extend(n.children.iter().cloned());
            }
        }
        let kept: Vec<Owned> = nodes.into_iter().filter(|n| reach.contains(&n.name)).cloned().collect();
        self.write_nodes(name, &kept)
    }

    /// The task file of this task's leaves named `name`, with `nodes` (the
    /// root's name kept).
    pub(crate) fn write_nodes(&self, name: &str, nodes: &[Owned]) -> String {
        let root = &self.nodes[self.root].name;
        let mut text = format!("name = {name:?}\nroot = {root:?}\n");
        for l in self.leaves() {
            let _ = writeln!(text, "\n[leaves.{}]", l.name);
            if !l.behaviours.is_empty() {
                let b: Vec<String> = l.behaviours.iter().map(|x| format!("{x:?}")).collect();
                let _ = writeln!(text, "behaviours = [{}]", b.join(", "));
            }
        }
        for n in nodes {
            let kids: Vec<String> = n.children.iter().map(|k| format!("{k:?}")).collect();
            let _ = write!(text, "\n[nodes.{}]\n{} = [{}]\n", n.name, n.kind, kids.join(", "));
            if let Some(w) = &n.weights {
                let w: Vec<String> = w.iter().map(|x| format!("{x:?}")).collect();
                let _ = writeln!(text, "weights = [{}]", w.join(", "));
            }
        }
        text
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use crate::{HtmError, Task};

    /// The trajectories of `t`, as strings of leaf names, with their
    /// probabilities (to 1e-12).
    fn trajectories(t: &Task) -> BTreeMap<String, i64> {
        t.enumerate(1000)
            .unwrap()
            .into_iter()
            .map(|(ls, p)| {
                (ls.iter().map(|&l| t.leaves()[l].name.as_str()).collect::<String>(), (p * 1e12).round() as i64)
            })
            .collect()
    }

    fn counted(pairs: &[(&str, f64)]) -> BTreeMap<String, i64> {
        pairs.iter().map(|&(s, p)| (s.to_owned(), (p * 1e12).round() as i64)).collect()
    }

    #[test]
    fn any_order_allows_every_order_once() {
        let t = Task::any_order("t", &["a", "b", "c"]).unwrap();
        let sixth = 1.0 / 6.0;
        let all = [("abc", sixth), ("acb", sixth), ("bac", sixth), ("bca", sixth), ("cab", sixth), ("cba", sixth)];
        assert_eq!(trajectories(&t), counted(&all));
        assert_eq!(trajectories(&Task::any_order("t", &["a"]).unwrap()), counted(&[("a", 1.0)]));
        for bad in [&[][..], &["a", "a"][..], &["all", "b"][..], &["a b"][..]] {
            assert!(matches!(Task::any_order("t", bad), Err(HtmError::Induce(_))), "{bad:?}");
        }
    }

    /// Every grouping of `P(a, b, c)`, by hand: each pair as a Sequential
    /// block (both orders) or a Parallel one, with the third child before
    /// or after it.
    #[test]
    fn groupings_of_three_children() {
        let t = Task::any_order("t", &["a", "b", "c"]).unwrap();
        let moves = t.groupings("u").unwrap();
        let got: Vec<(String, BTreeMap<String, i64>)> =
            moves.iter().map(|m| (m.description.clone(), trajectories(&m.task))).collect();
        let h = 0.5;
        let q = 0.25;
        let want = [
            ("all: sequential [a, b] as g1", counted(&[("abc", h), ("cab", h)])),
            ("all: sequential [b, a] as g1", counted(&[("bac", h), ("cba", h)])),
            ("all: parallel [a, b] as g1", counted(&[("abc", q), ("bac", q), ("cab", q), ("cba", q)])),
            ("all: sequential [a, c] as g1", counted(&[("acb", h), ("bac", h)])),
            ("all: sequential [c, a] as g1", counted(&[("cab", h), ("bca", h)])),
            ("all: parallel [a, c] as g1", counted(&[("acb", q), ("cab", q), ("bac", q), ("bca", q)])),
            ("all: sequential [b, c] as g1", counted(&[("bca", h), ("abc", h)])),
            ("all: sequential [c, b] as g1", counted(&[("cba", h), ("acb", h)])),
            ("all: parallel [b, c] as g1", counted(&[("bca", q), ("cba", q), ("abc", q), ("acb", q)])),
        ];
        let want: Vec<(String, BTreeMap<String, i64>)> = want.into_iter().map(|(d, c)| (d.to_owned(), c)).collect();
        assert_eq!(got, want);
        assert!(moves.iter().all(|m| m.task.name() == "u"));
        // Two children: no grouping (the two-child node's orders are
        // rearrangements).
        assert!(Task::any_order("t", &["a", "b"]).unwrap().groupings("u").unwrap().is_empty());
    }

    /// A Sequential child joins a new Sequential node as its children, a
    /// Parallel child a new Parallel node; the old node is dropped.
    #[test]
    fn groupings_splice_children_of_the_same_kind() {
        let t = Task::from_toml(
            "name = \"t\"\nroot = \"all\"\n[leaves.a]\nbehaviours = [\"x\"]\n[leaves.b]\n[leaves.c]\n[leaves.d]\n\
             [nodes.ab]\nsequential = [\"a\", \"b\"]\n[nodes.g1]\nparallel = [\"c\", \"d\"]\n\
             [nodes.all]\nparallel = [\"ab\", \"g1\", \"e\"]\n[leaves.e]\n",
            "t",
        )
        .unwrap();
        let moves = t.groupings("u").unwrap();
        let seq = moves.iter().find(|m| m.description == "all: sequential [a, b, e] as g2").unwrap();
        assert!(seq.task.to_toml().contains("sequential = [\"a\", \"b\", \"e\"]"), "{}", seq.task.to_toml());
        assert!(!seq.task.to_toml().contains("[nodes.ab]"));
        assert!(seq.task.to_toml().contains("behaviours = [\"x\"]"));
        let par = moves.iter().find(|m| m.description == "all: parallel [c, d, e] as g2").unwrap();
        assert!(!par.task.to_toml().contains("[nodes.g1]"), "{}", par.task.to_toml());
        // A Parallel child is not spliced into a Sequential node, nor a
        // Sequential one into a Parallel node.
        assert!(moves.iter().any(|m| m.description == "all: sequential [a, b, g1] as g2"));
        assert!(moves.iter().any(|m| m.description == "all: parallel [ab, e] as g2"));
    }

    /// Every exchange of two leaves of `S(a, P(b, c))`, by hand.
    #[test]
    fn exchanges_of_three_leaves() {
        let t = Task::any_order("t", &["a", "b", "c"]).unwrap().splits("t").unwrap().remove(0).task;
        let h = 0.5;
        let got: Vec<(String, BTreeMap<String, i64>)> =
            t.exchanges("u").unwrap().into_iter().map(|m| (m.description, trajectories(&m.task))).collect();
        let want = [
            ("exchange a and b", counted(&[("bac", h), ("bca", h)])),
            ("exchange a and c", counted(&[("cba", h), ("cab", h)])),
            ("exchange b and c", counted(&[("abc", h), ("acb", h)])),
        ];
        assert_eq!(got, want.iter().map(|(d, c)| ((*d).to_owned(), c.clone())).collect::<Vec<_>>());
    }

    /// Every split of `P(a, b, c)`, by hand: one child first or last.
    #[test]
    fn splits_of_three_children() {
        let t = Task::any_order("t", &["a", "b", "c"]).unwrap();
        let moves = t.splits("u").unwrap();
        let h = 0.5;
        let got: Vec<(&str, BTreeMap<String, i64>)> =
            moves.iter().map(|m| (m.description.as_str(), trajectories(&m.task))).collect();
        let want = [
            ("all: sequential [a, g1] with g1 parallel [b, c]", counted(&[("abc", h), ("acb", h)])),
            ("all: sequential [g1, a] with g1 parallel [b, c]", counted(&[("bca", h), ("cba", h)])),
            ("all: sequential [b, g1] with g1 parallel [a, c]", counted(&[("bac", h), ("bca", h)])),
            ("all: sequential [g1, b] with g1 parallel [a, c]", counted(&[("acb", h), ("cab", h)])),
            ("all: sequential [c, g1] with g1 parallel [a, b]", counted(&[("cab", h), ("cba", h)])),
            ("all: sequential [g1, c] with g1 parallel [a, b]", counted(&[("abc", h), ("bac", h)])),
        ];
        assert_eq!(got, want.iter().map(|(d, c)| (*d, c.clone())).collect::<Vec<_>>());
        assert!(Task::any_order("t", &["a", "b"]).unwrap().splits("u").unwrap().is_empty());
    }
}
