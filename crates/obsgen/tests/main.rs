//! The integration tests of `obsgen`, one module per file, in one test binary
//! (one build and link of the test harness instead of one per file).

mod pinned;
mod sensor;
mod simulate;
