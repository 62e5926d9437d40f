//! The integration tests of `labels`, one module per file, in one test binary
//! (one build and link of the test harness instead of one per file).

mod deviations;
mod families;
mod horizon;
#[path = "labels.rs"]
mod labels_tests;
mod pinned;
