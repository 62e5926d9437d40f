//! The strict and the robust task-structured models against both Bayes
//! floors on the chair, with people who deviate at total rate `--rate` per
//! step (shared by the five kinds) in the test trajectories and
//! `--train-rate` in the training ones: errors per test trajectory on both
//! orders, 10 demos, and how well the robust model detects inserted frames.
//! `--open`: the robust model fitted on the training recordings read as
//! open (`Ending::Open`; otherwise complete, the default).
//!
//! `cargo run --release -p task-hmm --example deviations -- [--rate 0.1] [--train-rate 0.1] [--runs 3] [--test 100] [--open]`
#![allow(clippy::print_stdout)]

mod common;

use std::time::Instant;

use hmm_core::{Par, Sequence};
use labels::{BayesFloor, Decision, count_errors};
use obsgen::{Deviations, ObsConfig, Signatures, seed, simulate_many};
use task_hmm::{Behaviours, Pooling, Predictor, TaskFitConfig, TaskHmm, fit};

fn errors(pred: &[Vec<f64>], labels: &[Vec<bool>], delay: usize) -> usize {
    let offers: Vec<Vec<bool>> = pred.iter().map(|p| Decision::Threshold(0.5).decide(p)).collect();
    count_errors(&offers, &labels[delay..])
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |name: &str, default: f64| {
        args.iter()
            .position(|a| a == name)
            .and_then(|p| args.get(p + 1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    };
    let (rate, train_rate) = (value("--rate", 0.1), value("--train-rate", 0.1));
    let (runs, n_test) = (value("--runs", 3.0) as u64, value("--test", 100.0) as usize);
    let train = common::load("chair.toml");
    let other = common::load("chair_transfer.toml");
    let names = train.behaviours();
    let test_obs = ObsConfig::new(5).with_deviations(Deviations::uniform(rate));
    let train_obs = ObsConfig::new(5).with_deviations(Deviations::uniform(train_rate));
    let mut totals = [0.0; 8];
    // Per kind (repeat, pause, foreign, swap; then the three insertions
    // together): true positives, false positives, false negatives, for the
    // learned model and for the one with the true parameters.
    let kinds = ["repeat", "pause", "foreign", "swap"];
    let mut learned = [[0usize; 3]; 5];
    let mut oracle_counts = [[0usize; 3]; 5];
    let tally = |counts: &mut [[usize; 3]; 5], said: &str, truth: &str| {
        for (i, k) in kinds.iter().enumerate() {
            let (s, t) = (said == *k, truth == *k);
            counts[i][0] += usize::from(s && t);
            counts[i][1] += usize::from(s && !t);
            counts[i][2] += usize::from(!s && t);
        }
        let ins = |x: &str| matches!(x, "pause" | "repeat" | "foreign");
        let (s, t) = (ins(said), ins(truth));
        counts[4][0] += usize::from(s && t);
        counts[4][1] += usize::from(s && !t);
        counts[4][2] += usize::from(!s && t);
    };
    for run in 0..runs {
        let sigs = Signatures::for_tasks(&[&train, &other], 5, &mut seed::rng(seed::derive(run, &[0]))).expect("sigs");
        let data = simulate_many(&train, &sigs, &train_obs, 500, seed::derive(run, &[1])).expect("data");
        let seqs: Vec<Sequence> = data.iter().map(|t| Sequence::new(5, t.frames.clone()).expect("binary")).collect();
        let labels: Vec<Vec<Vec<bool>>> = data.iter().map(|t| t.labels(&train, &names)).collect();
        let demos: Vec<(&Sequence, &[Vec<bool>])> = (0..10).map(|i| (&seqs[i], labels[i].as_slice())).collect();
        let mut line = format!("run {run}:");
        let mut k = 0;
        for robust in [false, true] {
            let t0 = Instant::now();
            let mut cfg = TaskFitConfig::new().with_seed(run).with_deviations(robust);
            if args.iter().any(|a| a == "--open") {
                cfg = cfg.with_ending(task_hmm::Ending::Open);
            }
            let fitted = fit(&train, &seqs, &cfg).expect("fits");
            let secs = t0.elapsed().as_secs_f64();
            let b = Behaviours::estimate(&fitted.model, names.clone(), &demos, Default::default(), Default::default())
                .expect("behaviours");
            if robust {
                let r = fitted.model.leaves().deviations().expect("rates").per_step();
                let h = fitted.model.hmm();
                line += &format!(
                    " robust fit {secs:.2} s ({} states, {} silent, {} edges, {} iterations of the best restart, restarts {:?}), rates (pause repeat skip foreign swap) {r:.3?};",
                    h.n_states(),
                    h.n_states() - h.n_emitting(),
                    h.n_edges(),
                    fitted.iterations,
                    fitted.restart_objectives
                );
            } else {
                line += &format!(" strict fit {secs:.2} s;");
            }
            for (j, task) in [&other, &train].into_iter().enumerate() {
                let m = TaskHmm::new(task, fitted.model.leaves()).expect("transfer");
                let p = Predictor::new(m, &b, Pooling::Auto).expect("predictor");
                let test =
                    simulate_many(task, &sigs, &test_obs, n_test, seed::derive(run, &[2, j as u64])).expect("test");
                let mut e = 0;
                for t in &test {
                    let s = Sequence::new(5, t.frames.clone()).expect("binary");
                    e += errors(&p.predict(&s, 1).expect("predicts"), &t.labels(task, &names), 1);
                    if robust {
                        let d = &p.model().decode(std::slice::from_ref(&s), Par::Seq).expect("decodes")[0];
                        for (f, truth) in d.iter().zip(&t.frame_kind) {
                            tally(&mut learned, f.kind, truth.name());
                        }
                    }
                }
                totals[k] += e as f64 / n_test as f64;
                k += 1;
            }
        }
        for (dev, name) in [(test_obs.deviations, "aware"), (Deviations::NONE, "strict")] {
            for (j, task) in [&other, &train].into_iter().enumerate() {
                let floor = BayesFloor::new(
                    task,
                    &sigs.for_leaves(task).expect("sigs"),
                    &names,
                    &ObsConfig::new(5).with_deviations(dev),
                )
                .expect("floor");
                let test =
                    simulate_many(task, &sigs, &test_obs, n_test, seed::derive(run, &[2, j as u64])).expect("test");
                let mut e = 0;
                for t in &test {
                    let s = Sequence::new(5, t.frames.clone()).expect("binary");
                    e += errors(&floor.predict(&s, 1).expect("predicts"), &t.labels(task, &names), 1);
                }
                totals[k] += e as f64 / n_test as f64;
                k += 1;
                let _ = name;
            }
        }
        // Detection by the robust model with the true parameters: what the
        // frames allow at best, nearly.
        let truth_leaves = {
            let fitted = fit(&train, &seqs, &TaskFitConfig::new().with_max_iterations(0)).expect("fits");
            common::true_leaves(&train, &sigs, &test_obs.deviations, fitted.model.leaves().trained_on().clone())
        };
        let oracle = TaskHmm::new(&train, &truth_leaves).expect("model");
        let test = simulate_many(&train, &sigs, &test_obs, n_test, seed::derive(run, &[2, 1])).expect("test");
        for t in &test {
            let s = Sequence::new(5, t.frames.clone()).expect("binary");
            let d = &oracle.decode(std::slice::from_ref(&s), Par::Seq).expect("decodes")[0];
            for (f, truth) in d.iter().zip(&t.frame_kind) {
                tally(&mut oracle_counts, f.kind, truth.name());
            }
        }
        println!("{line}");
    }
    let n = runs as f64;
    let row = |a: usize| format!("{:.2} / {:.2}", totals[a] / n, totals[a + 1] / n);
    println!(
        "test rate {rate}, training rate {train_rate}, {runs} runs of {n_test} test trajectories, 10 demos (top-then-legs / legs-then-top):"
    );
    println!("  task_hmm strict: {}", row(0));
    println!("  task_hmm robust: {}", row(2));
    println!("  floor, deviation-aware: {}", row(4));
    println!("  floor, strict: {}", row(6));
    let prf = |c: [usize; 3]| {
        let (p, r) = (c[0] as f64 / (c[0] + c[1]).max(1) as f64, c[0] as f64 / (c[0] + c[2]).max(1) as f64);
        format!("P {p:.2} R {r:.2} F1 {:.2}", 2.0 * p * r / (p + r).max(1e-12))
    };
    println!(
        "  frames decoded offline (Viterbi) against the truth (learned: both orders; true parameters: legs-then-top):"
    );
    for (i, name) in kinds.iter().chain(&["inserted (pause, repeat, foreign)"]).enumerate() {
        println!("    {name:>34}: learned {}; true parameters {}", prf(learned[i]), prf(oracle_counts[i]));
    }
}
