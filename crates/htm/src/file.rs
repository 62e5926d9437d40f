//! The task-file schema (see `docs/FORMATS.md`) and its parser.

use std::collections::BTreeMap;

use serde::Deserialize;
use toml::Spanned;

use crate::error::{HtmError, Loc};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    name: Option<String>,
    root: Option<Spanned<String>>,
    #[serde(default)]
    include: Vec<Spanned<String>>,
    #[serde(default)]
    leaves: BTreeMap<String, Spanned<RawLeaf>>,
    #[serde(default)]
    nodes: BTreeMap<String, Spanned<RawNode>>,
    #[serde(default)]
    behaviours: BTreeMap<String, Spanned<RawRule>>,
    #[serde(default)]
    kinds: BTreeMap<String, Spanned<Vec<Spanned<String>>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRule {
    first_of: Option<Vec<Spanned<String>>>,
    last_leaf: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLeaf {
    #[serde(default)]
    behaviours: Vec<String>,
    signature: Option<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNode {
    sequential: Option<Vec<Spanned<String>>>,
    parallel: Option<Vec<Spanned<String>>>,
    alternative: Option<Vec<Spanned<String>>>,
    weights: Option<Vec<f64>>,
}

/// A leaf as written in a file.
#[derive(Debug, Clone, PartialEq)]
pub struct LeafDef {
    /// Unique name.
    pub name: String,
    /// Supportive behaviours to offer while this leaf is executed.
    pub behaviours: Vec<String>,
    /// Optional fixed feature signature (probabilities in [0, 1]).
    pub signature: Option<Vec<f64>>,
    /// Where it is defined.
    pub loc: Loc,
}

/// How a node combines its children.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Combination {
    /// Children in the given order.
    Sequential,
    /// Children one after another in any order, each as a whole block.
    Parallel,
    /// Exactly one child.
    Alternative,
}

/// A combination node as written in a file.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeDef {
    /// Unique name.
    pub name: String,
    /// Its combination.
    pub kind: Combination,
    /// Child names, each with the location of the reference.
    pub children: Vec<(String, Loc)>,
    /// Alternative weights (`None`: equal).
    pub weights: Option<Vec<f64>>,
    /// Where it is defined.
    pub loc: Loc,
}

/// A behaviour that depends on where a leaf runs, as written in a file
/// (`[behaviours.NAME]`).
#[derive(Debug, Clone, PartialEq)]
pub struct RuleDef {
    /// The behaviour.
    pub behaviour: String,
    /// Due on the first of these leaves to be executed (whichever it is).
    pub first_of: Vec<(String, Loc)>,
    /// Due on the last leaf of the trajectory (whichever it is).
    pub last_leaf: bool,
    /// Where it is defined.
    pub loc: Loc,
}

/// Leaves of one kind of part, which share one signature (`[kinds]`).
#[derive(Debug, Clone, PartialEq)]
pub struct KindDef {
    /// The kind's name.
    pub name: String,
    /// Its leaves, each with the location of the reference.
    pub leaves: Vec<(String, Loc)>,
    /// Where it is defined.
    pub loc: Loc,
}

/// A parsed task file: definitions not yet checked against each other.
/// Combine files with [`TaskFile::merge`], then build a [`crate::Task`].
#[derive(Debug, Clone, PartialEq)]
pub struct TaskFile {
    /// The origin given to [`TaskFile::parse`].
    pub origin: String,
    /// Optional task name.
    pub name: Option<String>,
    /// Root node or leaf name, with its location.
    pub root: Option<(String, Loc)>,
    /// Files to include, relative to this one, as written.
    pub include: Vec<(String, Loc)>,
    /// Leaves, in name order.
    pub leaves: Vec<LeafDef>,
    /// Nodes, in name order.
    pub nodes: Vec<NodeDef>,
    /// Behaviour rules, in behaviour order.
    pub rules: Vec<RuleDef>,
    /// Kinds of parts, in name order.
    pub kinds: Vec<KindDef>,
}

impl TaskFile {
    /// Parses task-file text. `origin` names the text in error messages.
    ///
    /// # Errors
    /// [`HtmError::Parse`] with line and column for invalid TOML or schema,
    /// [`HtmError::BadNode`] for a node that is not exactly one combination.
    pub fn parse(text: &str, origin: &str) -> Result<Self, HtmError> {
        let raw: RawFile = toml::from_str(text).map_err(|e| HtmError::Parse {
            loc: Loc::of(origin, text, e.span().map_or(0, |s| s.start)),
            message: e.message().trim().to_owned(),
        })?;
        let loc = |s: std::ops::Range<usize>| Loc::of(origin, text, s.start);
        let leaves = raw
            .leaves
            .into_iter()
            .map(|(name, l)| {
                let span = l.span();
                let l = l.into_inner();
                LeafDef { name, behaviours: l.behaviours, signature: l.signature, loc: loc(span) }
            })
            .collect();
        let mut nodes = Vec::new();
        for (name, n) in raw.nodes {
            let here = loc(n.span());
            let n = n.into_inner();
            let mut kinds = Vec::new();
            if let Some(c) = n.sequential {
                kinds.push((Combination::Sequential, c));
            }
            if let Some(c) = n.parallel {
                kinds.push((Combination::Parallel, c));
            }
            if let Some(c) = n.alternative {
                kinds.push((Combination::Alternative, c));
            }
            if kinds.len() != 1 {
                return Err(HtmError::BadNode {
                    node: name,
                    loc: here,
                    message: "must have exactly one of `sequential`, `parallel`, `alternative`".to_owned(),
                });
            }
            let (kind, children) = kinds.pop().expect("one kind");
            if n.weights.is_some() && kind != Combination::Alternative {
                return Err(HtmError::BadNode {
                    node: name,
                    loc: here,
                    message: "`weights` is only for `alternative` nodes".to_owned(),
                });
            }
            let children = children.into_iter().map(|c| (c.get_ref().clone(), loc(c.span()))).collect();
            nodes.push(NodeDef { name, kind, children, weights: n.weights, loc: here });
        }
        let refs = |v: Vec<Spanned<String>>| v.into_iter().map(|c| (c.get_ref().clone(), loc(c.span()))).collect();
        let mut rules = Vec::new();
        for (behaviour, r) in raw.behaviours {
            let here = loc(r.span());
            let r = r.into_inner();
            let first_of: Vec<(String, Loc)> = r.first_of.map(refs).unwrap_or_default();
            let last_leaf = r.last_leaf.unwrap_or(false);
            if first_of.is_empty() && !last_leaf {
                return Err(HtmError::BadRule {
                    behaviour,
                    loc: here,
                    message: "needs `first_of = [leaves...]` (non-empty) or `last_leaf = true`".to_owned(),
                });
            }
            rules.push(RuleDef { behaviour, first_of, last_leaf, loc: here });
        }
        let kinds = raw
            .kinds
            .into_iter()
            .map(|(name, v)| {
                let here = loc(v.span());
                KindDef { name, leaves: refs(v.into_inner()), loc: here }
            })
            .collect();
        Ok(Self {
            origin: origin.to_owned(),
            name: raw.name,
            root: raw.root.map(|r| (r.get_ref().clone(), loc(r.span()))),
            include: raw.include.into_iter().map(|i| (i.get_ref().clone(), loc(i.span()))).collect(),
            leaves,
            nodes,
            rules,
            kinds,
        })
    }

    /// Adds the definitions of an included file. This file's `name` and
    /// `root` win; the included file's root is used only when this one has none.
    ///
    /// # Errors
    /// [`HtmError::DuplicateName`] when both define the same name.
    pub fn merge(&mut self, other: TaskFile) -> Result<(), HtmError> {
        for l in other.leaves {
            if let Some(first) = self.find(&l.name) {
                return Err(HtmError::DuplicateName { name: l.name, loc: l.loc, first });
            }
            self.leaves.push(l);
        }
        for n in other.nodes {
            if let Some(first) = self.find(&n.name) {
                return Err(HtmError::DuplicateName { name: n.name, loc: n.loc, first });
            }
            self.nodes.push(n);
        }
        for r in other.rules {
            if let Some(first) = self.rules.iter().find(|x| x.behaviour == r.behaviour) {
                return Err(HtmError::DuplicateName { name: r.behaviour, loc: r.loc, first: first.loc.clone() });
            }
            self.rules.push(r);
        }
        for k in other.kinds {
            if let Some(first) = self.kinds.iter().find(|x| x.name == k.name) {
                return Err(HtmError::DuplicateName { name: k.name, loc: k.loc, first: first.loc.clone() });
            }
            self.kinds.push(k);
        }
        if self.root.is_none() {
            self.root = other.root;
        }
        if self.name.is_none() {
            self.name = other.name;
        }
        Ok(())
    }

    fn find(&self, name: &str) -> Option<Loc> {
        self.leaves
            .iter()
            .find(|l| l.name == name)
            .map(|l| l.loc.clone())
            .or_else(|| self.nodes.iter().find(|n| n.name == name).map(|n| n.loc.clone()))
    }
}
