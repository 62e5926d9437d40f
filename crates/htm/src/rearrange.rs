//! The tasks one move away from a task over the same leaves: where a new
//! arrangement of known leaves is searched for (`task-hmm`'s
//! `rearrange`).
//!
//! A move changes one internal node: a Sequential node's children in
//! another order (every order for up to [`ALL_ORDERS_UP_TO`] children,
//! otherwise each exchange of two neighbours), a Sequential node made
//! Parallel, or a Parallel node made Sequential (every order of its
//! children for up to [`ALL_ORDERS_UP_TO`], otherwise the listed one).
//! Alternative nodes and their weights stay. The moved task keeps the
//! node names and the leaves' behaviours; it has no rules and no kinds of
//! parts (their behaviours and signatures are not the tree's).

use crate::task::Kind;
use crate::{HtmError, Task};

/// Children of a node up to which a move tries every order.
pub const ALL_ORDERS_UP_TO: usize = 4;

/// A task one move away ([`Task::rearrangements`]).
#[derive(Debug, Clone)]
pub struct Rearrangement {
    /// What moved, for a person: `"n: sequential [c, b, a]"`.
    pub description: String,
    /// The task after the move.
    pub task: Task,
}

/// What becomes of one node.
#[derive(Clone)]
struct Move {
    node: usize,
    kind: &'static str,
    order: Vec<usize>,
}

impl Task {
    /// Every task one move away from this one (module docs), named `name`,
    /// in a fixed order (by node, then by move).
    ///
    /// # Errors
    /// [`HtmError`] if a moved task does not validate (a node name that is
    /// not a bare TOML key, say).
    pub fn rearrangements(&self, name: &str) -> Result<Vec<Rearrangement>, HtmError> {
        let mut moves = Vec::new();
        for (n, node) in self.nodes.iter().enumerate() {
            let c = node.children.len();
            let listed: Vec<usize> = (0..c).collect();
            let orders = || -> Vec<Vec<usize>> {
                if c <= ALL_ORDERS_UP_TO {
                    permutations(c)
                } else {
                    (0..c - 1)
                        .map(|i| {
                            let mut o = listed.clone();
                            o.swap(i, i + 1);
                            o
                        })
                        .collect()
                }
            };
            match node.kind {
                Kind::Sequential if c > 1 => {
                    for order in orders().into_iter().filter(|o| *o != listed) {
                        moves.push(Move { node: n, kind: "sequential", order });
                    }
                    moves.push(Move { node: n, kind: "parallel", order: listed.clone() });
                }
                Kind::Parallel if c > 1 => {
                    let orders = if c <= ALL_ORDERS_UP_TO { permutations(c) } else { vec![listed.clone()] };
                    for order in orders {
                        moves.push(Move { node: n, kind: "sequential", order });
                    }
                }
                _ => {}
            }
        }
        moves
            .into_iter()
            .map(|m| {
                let text = self.write_with(name, Some(&m));
                let kids: Vec<&str> =
                    m.order.iter().map(|&i| self.nodes[self.nodes[m.node].children[i]].name.as_str()).collect();
                let description = format!("{}: {} [{}]", self.nodes[m.node].name, m.kind, kids.join(", "));
                Ok(Rearrangement { description, task: Task::from_toml(&text, &format!("rearranged `{name}`"))? })
            })
            .collect()
    }

    /// This task's tree as a task file (module docs: leaves with their
    /// behaviours, the nodes by name; no rules and no kinds of parts), which
    /// [`Task::from_toml`] reads back to the same trajectories with the same
    /// probabilities.
    #[must_use]
    pub fn to_toml(&self) -> String {
        self.write_with(self.name(), None)
    }

    /// The task file of this task named `name` with move `m` applied.
    fn write_with(&self, name: &str, m: Option<&Move>) -> String {
        let (mut owned, _) = self.owned();
        if let Some(m) = m {
            let node = &mut owned[m.node];
            node.children = m.order.iter().map(|&i| self.nodes[self.nodes[m.node].children[i]].name.clone()).collect();
            node.kind = m.kind;
        }
        owned.retain(|n| n.kind != "leaf");
        self.write_nodes(name, &owned)
    }
}

/// Every order of `0..c`, the listed one first.
fn permutations(c: usize) -> Vec<Vec<usize>> {
    fn rec(prefix: &mut Vec<usize>, rest: &mut Vec<usize>, out: &mut Vec<Vec<usize>>) {
        if rest.is_empty() {
            out.push(prefix.clone());
            return;
        }
        for i in 0..rest.len() {
            let x = rest.remove(i);
            prefix.push(x);
            rec(prefix, rest, out);
            prefix.pop();
            rest.insert(i, x);
        }
    }
    let mut out = Vec::new();
    rec(&mut Vec::new(), &mut (0..c).collect(), &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// By hand: `S(a, P(b, c))` has the moves: the root in the order (P, a),
    /// the root made parallel, the parallel made sequential in both orders.
    #[test]
    fn the_moves_of_a_small_tree() {
        let t = Task::from_toml(
            "root = \"r\"\n[leaves.a]\nbehaviours = [\"x\"]\n[leaves.b]\n[leaves.c]\n[nodes.r]\nsequential = [\"a\", \"p\"]\n\
             [nodes.p]\nparallel = [\"b\", \"c\"]\n",
            "t.toml",
        )
        .unwrap();
        let r = t.rearrangements("moved").unwrap();
        let got: Vec<(&str, String)> = r.iter().map(|m| (m.description.as_str(), m.task.canonical_form())).collect();
        assert_eq!(
            got,
            vec![
                ("r: sequential [p, a]", "S(P(\"b\",\"c\"),\"a\")".to_owned()),
                ("r: parallel [a, p]", "P(\"a\",P(\"b\",\"c\"))".to_owned()),
                // The nested Sequential spliced: the same trajectories.
                ("p: sequential [b, c]", "S(\"a\",\"b\",\"c\")".to_owned()),
                ("p: sequential [c, b]", "S(\"a\",\"c\",\"b\")".to_owned()),
            ]
        );
        for m in &r {
            let a = m.task.leaf_id("a").unwrap();
            assert_eq!((m.task.name(), m.task.leaves()[a].behaviours.as_slice()), ("moved", &["x".to_owned()][..]));
        }
        // Five children: each exchange of two neighbours, and the node made
        // parallel; a node of one child (either kind) has no move.
        let five = Task::from_toml(
            "root = \"r\"\n[leaves.a]\n[leaves.b]\n[leaves.c]\n[leaves.d]\n[leaves.e]\n[nodes.r]\n\
             sequential = [\"a\", \"b\", \"c\", \"d\", \"one\"]\n[nodes.one]\nparallel = [\"solo\"]\n\
             [nodes.solo]\nsequential = [\"e\"]\n",
            "five.toml",
        )
        .unwrap();
        let moves: Vec<String> = five.rearrangements("x").unwrap().into_iter().map(|m| m.description).collect();
        assert_eq!(
            moves,
            [
                "r: sequential [b, a, c, d, one]",
                "r: sequential [a, c, b, d, one]",
                "r: sequential [a, b, d, c, one]",
                "r: sequential [a, b, c, one, d]",
                "r: parallel [a, b, c, d, one]"
            ]
        );
        let back = Task::from_toml(&t.to_toml(), "back.toml").unwrap();
        assert_eq!((back.canonical_form(), back.name()), (t.canonical_form(), t.name()));
        assert_eq!(permutations(3).len(), 6);
        assert_eq!(permutations(3)[0], vec![0, 1, 2]);
    }
}
