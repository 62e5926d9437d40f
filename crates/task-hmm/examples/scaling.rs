//! How one EM iteration of the sparse engine grows with the task: a
//! Parallel node of `n` leaves has `2^n` execution states and `n 2^(n-1)`
//! hidden (execution state, leaf) states, each with one edge per leaf not
//! yet done. Times one E-step + M-step (`SparseHmm::em_step`, emissions
//! tied per leaf) on 100 trajectories of 5 features, one thread, and the
//! dense engine (`hmm_core::em_step`) on the same model where `--dense`
//! is given and it fits in memory.
//!
//! `cargo run --release -p task-hmm --example scaling -- [--leaves 8,11,14] [--dense 8,11] [--repeat 3]`
#![allow(clippy::print_stdout)]

use std::fmt::Write as _;
use std::time::Instant;

use hmm_core::sparse::{SparseFitConfig, SparseLearn, TransitionLearning};
use hmm_core::{FitConfig, Par, Sequence};
use obsgen::{ObsConfig, Signatures, seed, simulate_many};
use task_hmm::{LeafParams, Leaves, TaskHmm, TrainedOn};

fn list(args: &[String], name: &str, default: &[usize]) -> Vec<usize> {
    args.iter()
        .position(|a| a == name)
        .and_then(|p| args.get(p + 1))
        .map_or_else(|| default.to_vec(), |v| v.split(',').filter_map(|x| x.trim().parse().ok()).collect())
}

/// The median of `repeat` timings of `f`, in seconds.
fn time(repeat: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..repeat)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let sizes = list(&args, "--leaves", &[8, 11, 14]);
    let dense = list(&args, "--dense", &[8]);
    let repeat = list(&args, "--repeat", &[3])[0].max(1);
    println!("leaves,execution_states,hidden_states,edges,sparse_ms,dense_ms");
    for n in sizes {
        let mut text = String::from("root = \"p\"\n");
        for i in 0..n {
            let _ = writeln!(text, "[leaves.l{i:02}]");
        }
        let names: Vec<String> = (0..n).map(|i| format!("\"l{i:02}\"")).collect();
        let _ = writeln!(text, "[nodes.p]\nparallel = [{}]", names.join(", "));
        let task = htm::Task::from_toml(&text, "parallel.toml").expect("a valid task");
        let sigs = Signatures::for_task(&task, 5, &mut seed::rng(1)).expect("signatures");
        let data = simulate_many(&task, &sigs, &ObsConfig::new(5), 100, 2).expect("data");
        let seqs: Vec<Sequence> = data.iter().map(|t| Sequence::new(5, t.frames.clone()).expect("binary")).collect();
        let params = task
            .leaves()
            .iter()
            .map(|l| (l.name.clone(), LeafParams { signature: vec![0.3, 0.6, 0.5, 0.2, 0.7], stay: Vec::new() }))
            .collect();
        let trained = TrainedOn { task: "p".into(), canonical: task.canonical_form(), symmetries: Vec::new() };
        let leaves = Leaves::new(5, Some(vec![0.01; 5]), 0, params, trained).expect("leaves");
        let model = TaskHmm::new(&task, &leaves).expect("model");
        let hmm = model.hmm();
        let cfg = SparseFitConfig::new()
            .with_learn(SparseLearn { start: false, transitions: TransitionLearning::Fixed, emission: true })
            .with_parallelism(Par::Seq);
        let sparse = time(repeat, || {
            hmm.em_step(&seqs, &cfg).expect("an EM step");
        });
        let dense_ms = if dense.contains(&n) {
            let d = hmm.to_dense().expect("dense");
            let dcfg = FitConfig::new(d.n_states()).with_parallelism(Par::Seq);
            let t = time(repeat, || {
                hmm_core::em_step(&d, &seqs, &dcfg).expect("an EM step");
            });
            format!("{:.1}", 1e3 * t)
        } else {
            String::new()
        };
        println!("{n},{},{},{},{:.2},{dense_ms}", 1usize << n, hmm.n_states(), hmm.n_edges(), 1e3 * sparse);
    }
}
