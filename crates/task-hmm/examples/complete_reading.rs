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

use hmm_core::{Par, Sequence};
use obsgen::{Deviations, ObsConfig, Signatures, seed, simulate_many};
use task_hmm::{TaskFitConfig, TaskHmm, deviations::Hidden, fit};
fn load(name: &str) -> htm::Task {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    let text = std::fs::read_to_string(dir.join(name)).unwrap();
    htm::load(&text, name, |inc, _| Ok((std::fs::read_to_string(dir.join(inc)).unwrap(), inc.to_owned()))).unwrap()
}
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
    let task = load("chair.toml");
    let obs = ObsConfig::new(5).with_deviations(Deviations::uniform(rate));
    for run in 0..3u64 {
        let sigs = Signatures::for_tasks(&[&task], 5, &mut seed::rng(seed::derive(run, &[0]))).unwrap();
        let data = simulate_many(&task, &sigs, &obs, 500, seed::derive(run, &[1])).unwrap();
        let seqs: Vec<Sequence> = data.iter().map(|t| Sequence::new(5, t.frames.clone()).unwrap()).collect();
        let fitted = fit(&task, &seqs, &TaskFitConfig::new().with_seed(run).with_deviations(true)).unwrap();
        let named = task
            .leaves()
            .iter()
            .map(|l| {
                (l.name.clone(), task_hmm::LeafParams { signature: sigs.get(&l.name).unwrap().to_vec(), stay: vec![] })
            })
            .collect();
        let d = obs.deviations;
        let done = 1.0 - d.skip - d.swap;
        let rates = task_hmm::deviations::DeviationRates {
            skip: d.skip,
            swap: d.swap,
            pause: d.pause / done,
            repeat: d.repeat / done,
            foreign: d.foreign / done,
            stay: [1e-6; 4],
            pause_signature: vec![obsgen::IDLE_PROBABILITY; 5],
            gaussian: None,
            foreign_rates: None,
        };
        let truth = task_hmm::Leaves::new(5, Some(vec![1e-3; 5]), 0, named, fitted.model.leaves().trained_on().clone())
            .unwrap()
            .with_deviations(Some(rates))
            .unwrap();
        let oracle = TaskHmm::new(&task, &truth).unwrap();
        let (lo, lc) = complete(&oracle, &seqs);
        let (fo, fc) = complete(&fitted.model, &seqs);
        println!(
            "run {run}: truth open {lo:.1} complete {lc:.1}; learned open {fo:.1} complete {fc:.1}; learned-truth open {:.1} complete {:.1}",
            fo - lo,
            fc - lc
        );
    }
}
