//! The integration tests of `hmm-core`, one module per file, in one test binary
//! (one build and link of the test harness instead of one per file).

mod common;
mod em;
mod end_states;
mod families;
mod fixed;
mod hmmlearn;
mod markov;
mod oracle;
mod silent;
mod sparse;
mod sparse_families;
