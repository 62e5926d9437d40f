//! The integration tests of `task-hmm`, one module per file, in one test binary
//! (one build and link of the test harness instead of one per file).

mod deviations;
mod mixed;
#[path = "task_hmm.rs"]
mod task_hmm_tests;
