//! Workspace-level tests of the whole pipeline: `properties.rs` (the
//! property suite of the experiment protocol) and `experiment.rs` (the
//! `cargo xtask experiment` runner end to end).
