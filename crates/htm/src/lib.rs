//! Hierarchical task models (HTMs): trees of **Sequential**, **Parallel**
//! and **Alternative** nodes over primitive **leaves**, read from TOML.
//!
//! * [`TaskFile::parse`] reads the schema of `docs/FORMATS.md`, keeping line
//!   and column of every definition for error messages; [`load`] follows
//!   `include`s through a caller-supplied reader (this crate does no file IO).
//! * [`Task`] is the validated tree: exact trajectory counts
//!   ([`Task::trajectory_count`], arbitrary precision), the probability of a
//!   leaf sequence ([`Task::probability`], by parsing it against the tree),
//!   enumeration when small, sampling from a caller's RNG.
//! * [`induce`]: a task tree induced from trajectories of leaf names
//!   (Sequential, Parallel and Alternative cuts, weights from counts).
//! * [`ExecState`] and [`Task::next_leaves`]: the exact next-leaf
//!   distribution, what a perfect observer of the task could predict;
//!   [`Task::execution_chain`] lays it out as a Markov chain, the basis of
//!   an exact filter over the task's own states.
//!
//! ```
//! let text = r#"
//!     root = "top"
//!     [leaves.a]
//!     [leaves.b]
//!     behaviours = ["hold"]
//!     [leaves.c]
//!     [nodes.top]
//!     sequential = ["ab", "c"]
//!     [nodes.ab]
//!     parallel = ["a", "b"]
//! "#;
//! let task = htm::Task::from_toml(text, "example.toml")?;
//! assert_eq!(task.trajectory_count(), 2u32.into());
//! assert_eq!(task.probability_of_names(&["b", "a", "c"])?, 0.5);
//! let a = task.leaf_id("a").unwrap();
//! let next = task.next_leaf_distribution(&[a])?;
//! assert_eq!(next, vec![(task.leaf_id("b").unwrap(), 1.0)]);
//! # Ok::<(), htm::HtmError>(())
//! ```

mod error;
mod exec;
mod file;
mod group;
mod induce;
mod rearrange;
mod symmetry;
mod task;

pub use error::{HtmError, Loc};
pub use exec::{Edge, ExecChain, ExecState};
pub use file::{Combination, KindDef, LeafDef, NodeDef, RuleDef, TaskFile};
pub use induce::{Induced, induce, induce_with, is_bare_key};
pub use num_bigint::BigUint;
pub use rearrange::{ALL_ORDERS_UP_TO, Rearrangement};
pub use task::{Leaf, LeafId, Rule, Task};

/// Most nested `include` levels followed by [`load`].
pub const MAX_INCLUDE_DEPTH: usize = 16;

/// Parses `text` and every file it includes, then builds the task.
///
/// `read(include, from)` must return `(text, origin)` of the file named
/// `include` as written in the file whose origin is `from`; it is the only
/// way this crate reaches files.
///
/// # Errors
/// Whatever `read` returns, the parse and build errors of the files, and
/// [`HtmError::Parse`] for includes nested deeper than [`MAX_INCLUDE_DEPTH`].
pub fn load<F>(text: &str, origin: &str, mut read: F) -> Result<Task, HtmError>
where
    F: FnMut(&str, &str) -> Result<(String, String), HtmError>,
{
    let file = load_file(text, origin, &mut read, 0)?;
    Task::from_file(&file)
}

fn load_file<F>(text: &str, origin: &str, read: &mut F, depth: usize) -> Result<TaskFile, HtmError>
where
    F: FnMut(&str, &str) -> Result<(String, String), HtmError>,
{
    let mut file = TaskFile::parse(text, origin)?;
    for (inc, loc) in std::mem::take(&mut file.include) {
        if depth >= MAX_INCLUDE_DEPTH {
            return Err(HtmError::Parse { loc, message: format!("includes nested deeper than {MAX_INCLUDE_DEPTH}") });
        }
        let (t, o) = read(&inc, origin)?;
        let sub = load_file(&t, &o, read, depth + 1)?;
        file.merge(sub)?;
    }
    Ok(file)
}
