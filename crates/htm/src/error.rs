//! The crate's error type.

use std::fmt;

/// Where something is in a task file: origin (usually a path), line and
/// column, both 1-based.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Loc {
    /// The name the caller gave the text (a path, or `<string>`).
    pub origin: String,
    /// 1-based line.
    pub line: usize,
    /// 1-based column (in characters).
    pub col: usize,
}

impl Loc {
    /// The location of byte `offset` in `text`.
    #[must_use]
    pub fn of(origin: &str, text: &str, offset: usize) -> Self {
        let mut offset = offset.min(text.len());
        while !text.is_char_boundary(offset) {
            offset -= 1;
        }
        let before = &text[..offset];
        let line = before.matches('\n').count() + 1;
        let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
        Self { origin: origin.to_owned(), line, col }
    }
}

impl fmt::Display for Loc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}:{}", self.origin, self.line, self.col)
    }
}

/// Everything that can go wrong in `htm`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum HtmError {
    /// Trajectories [`crate::induce`] cannot read (none, an empty one, a
    /// leaf name that is not a bare TOML key).
    #[error("inducing a task: {0}")]
    Induce(String),
    /// The text is not valid TOML, or not of the task-file schema.
    #[error("{loc}: {message}")]
    Parse {
        /// Where.
        loc: Loc,
        /// What the parser said.
        message: String,
    },
    /// A name is defined twice (as leaves, nodes, or across included files).
    #[error("{loc}: `{name}` is defined twice (first at {first})")]
    DuplicateName {
        /// The name.
        name: String,
        /// The second definition.
        loc: Loc,
        /// The first definition.
        first: Loc,
    },
    /// A node names a child that is neither a leaf nor a node.
    #[error("{loc}: `{name}` is not a defined leaf or node")]
    UnknownReference {
        /// The unknown name.
        name: String,
        /// The reference.
        loc: Loc,
    },
    /// The file has no `root`, or names a root that is not defined.
    #[error("{origin}: {message}")]
    Root {
        /// The file.
        origin: String,
        /// What is wrong.
        message: String,
    },
    /// A node is not exactly one of sequential, parallel, alternative, or is
    /// otherwise malformed.
    #[error("{loc}: node `{node}`: {message}")]
    BadNode {
        /// The node.
        node: String,
        /// Where it is defined.
        loc: Loc,
        /// What is wrong.
        message: String,
    },
    /// A combination has no children.
    #[error("{loc}: node `{node}` has no children")]
    EmptyCombination {
        /// The node.
        node: String,
        /// Where it is defined.
        loc: Loc,
    },
    /// An alternative weight is not a positive finite number.
    #[error("{loc}: node `{node}`: weight {index} is {value}; weights must be positive and finite")]
    BadWeight {
        /// The node.
        node: String,
        /// Where it is defined.
        loc: Loc,
        /// Index of the weight.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A leaf or node appears twice in the tree (a task model is a tree).
    #[error("{loc}: `{name}` is used twice in the task tree")]
    UsedTwice {
        /// The name.
        name: String,
        /// The second use.
        loc: Loc,
    },
    /// A node contains itself.
    #[error("{loc}: `{name}` contains itself")]
    Cycle {
        /// The name.
        name: String,
        /// Where the cycle closes.
        loc: Loc,
    },
    /// A leaf's signature is malformed.
    #[error("{loc}: leaf `{leaf}`: {message}")]
    BadSignature {
        /// The leaf.
        leaf: String,
        /// Where it is defined.
        loc: Loc,
        /// What is wrong.
        message: String,
    },
    /// A behaviour rule is malformed.
    #[error("{loc}: behaviour `{behaviour}`: {message}")]
    BadRule {
        /// The behaviour.
        behaviour: String,
        /// Where the rule is defined.
        loc: Loc,
        /// What is wrong.
        message: String,
    },
    /// A kind of part is malformed.
    #[error("{loc}: kind `{kind}`: {message}")]
    BadKind {
        /// The kind.
        kind: String,
        /// Where.
        loc: Loc,
        /// What is wrong.
        message: String,
    },
    /// A leaf name that the task does not have.
    #[error("task `{task}` has no leaf `{name}`")]
    UnknownLeaf {
        /// The task.
        task: String,
        /// The name asked for.
        name: String,
    },
    /// A leaf sequence that the task cannot produce (as a prefix).
    #[error("leaf {position} (`{leaf}`) cannot follow the leaves before it in task `{task}`")]
    InvalidPrefix {
        /// The task.
        task: String,
        /// Index of the first impossible leaf.
        position: usize,
        /// Its name.
        leaf: String,
    },
    /// Enumeration was asked for more trajectories than the limit.
    #[error("task `{task}` has {count} trajectories, more than the limit of {limit}")]
    TooManyTrajectories {
        /// The task.
        task: String,
        /// The exact count.
        count: String,
        /// The limit.
        limit: usize,
    },
}
