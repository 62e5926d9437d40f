//! The robust model's fit against the true parameters on 500 chair
//! trajectories deviating at `RATE` per step (3 data sets), scored two
//! ways: as EM reads the recordings (each may stop before the task is over
//! or go on after it: the open log-likelihood), and as the simulator draws
//! them (each ends with the task: the open log-likelihood plus
//! `ln P(the task ends right after the last frame | the frames)`, from the
//! filter at the last frame and one step of the model into its end state).
//!
//! `cargo run --release -p task-hmm --example complete_reading -- [RATE]`
#![allow(clippy::print_stdout)]

mod common;

use hmm_core::{Par, Sequence};
use obsgen::{Deviations, ObsConfig};
use task_hmm::{TaskHmm, deviations::Hidden};
/// The summed open and complete log-likelihoods of `seqs` under `m`.
fn complete(m: &TaskHmm, seqs: &[Sequence]) -> (f64, f64) {
    let h = m.hmm();
    let end = (0..h.n_states()).find(|&k| m.hidden(k) == Hidden::End).unwrap();
    let open: Vec<f64> = m.log_likelihoods(seqs, Par::Seq).unwrap();
    let mut c = 0.0;
    for (s, lo) in seqs.iter().zip(&open) {
        let f = h.filter(s).unwrap().filtered;
        let t = s.len() - 1;
        let b: Vec<f64> = (0..h.n_states()).map(|j| f[(t, j)]).collect();
        let p = h.propagate(&b, 1);
        // The end state is absorbing: the mass that enters it at the next
        // step, less what was there already, ends right after frame t.
        c += lo + (p[end] - b[end]).max(1e-300).ln();
    }
    (open.iter().sum(), c)
}
fn main() {
    let rate: f64 = std::env::args().nth(1).and_then(|v| v.parse().ok()).unwrap_or(0.2);
    let task = common::load("chair.toml");
    let obs = ObsConfig::new(5).with_deviations(Deviations::uniform(rate));
    for run in 0..3u64 {
        let (_, seqs, fitted, oracle) = common::robust_run(&task, &obs, run);
        let (lo, lc) = complete(&oracle, &seqs);
        let (fo, fc) = complete(&fitted.model, &seqs);
        println!(
            "run {run}: truth open {lo:.1} complete {lc:.1}; learned open {fo:.1} complete {fc:.1}; learned-truth open {:.1} complete {:.1}",
            fo - lo,
            fc - lc
        );
    }
}
