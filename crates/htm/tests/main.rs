//! The integration tests of `htm`, one module per file, in one test binary
//! (one build and link of the test harness instead of one per file).

mod induce;
mod pinned;
mod properties;
