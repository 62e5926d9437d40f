//! The chair's task from unlabeled frames alone (`task_hmm::induce_task`):
//! `N` trajectories of the chair (legs, then top), 12 leaves to learn with
//! their tree. Prints, per run, each round and whether the task found,
//! its leaves named after the nearest true signatures, has exactly the
//! chair's trajectories with their probabilities.
//!
//! `cargo run --release -p task-hmm --example induce_task -- [RUNS] [N] [THREADS]` (3, 200 and 1 by default)
#![allow(clippy::print_stdout)]

mod common;

use std::time::Instant;

use common::{distribution, load, same_law};
use hmm_core::Sequence;
use obsgen::{ObsConfig, Signatures, seed, simulate_many};
use task_hmm::{TaskFitConfig, fit};

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).map(|a| a.parse().expect("a number")).collect();
    let (runs, n) = (args.first().copied().unwrap_or(3), args.get(1).copied().unwrap_or(200));
    let threads = args.get(2).copied().unwrap_or(1);
    let par = if threads > 1 { hmm_core::Par::rayon(threads) } else { hmm_core::Par::Seq };
    let chair = load("chair.toml");
    let truth = distribution(&chair);
    let mut exact = 0;
    for run in 0..runs as u64 {
        let sigs = Signatures::for_task(&chair, 5, &mut seed::rng(seed::derive(run, &[0]))).expect("signatures");
        let data: Vec<Sequence> = simulate_many(&chair, &sigs, &ObsConfig::new(5), n, seed::derive(run, &[1]))
            .expect("data")
            .iter()
            .map(|t| Sequence::new(5, t.frames.clone()).expect("binary"))
            .collect();
        let cfg = TaskFitConfig::strict().with_seed(run).with_parallelism(par);
        let t0 = Instant::now();
        let got = task_hmm::induce_task(12, "induced", &data, &cfg, 6).expect("induces");
        let secs = t0.elapsed().as_secs_f64();
        // Each learned leaf named after the nearest true signature (longest
        // names first, so that `leaf_1` never rewrites `leaf_10`).
        let mut text = got.task.to_toml();
        let mut learned: Vec<(&String, &task_hmm::LeafParams)> = got.fit.model.leaves().leaves().iter().collect();
        learned.sort_by_key(|(name, _)| std::cmp::Reverse(name.len()));
        for (name, p) in learned {
            let dist = |l: &htm::Leaf| -> f64 {
                sigs.get(&l.name).expect("a signature").iter().zip(&p.signature).map(|(x, y)| (x - y).powi(2)).sum()
            };
            let near = chair.leaves().iter().min_by(|x, y| dist(x).total_cmp(&dist(y))).expect("leaves");
            text = text.replace(&format!("\"{name}\""), &format!("\"{}\"", near.name));
            text = text.replace(&format!("[leaves.{name}]"), &format!("[leaves.{}]", near.name));
        }
        let same = htm::Task::from_toml(&text, "named").is_ok_and(|t| same_law(&distribution(&t), &truth));
        exact += usize::from(same);
        let true_fit = fit(&chair, &data, &cfg).expect("fits");
        let rounds: Vec<String> = got
            .rounds
            .iter()
            .map(|r| format!("{:.1} ({} trajectories)", r.log_likelihood, r.search.task.trajectory_count()))
            .collect();
        println!(
            "run {run}: {secs:.1} s; every order {:.1}, rounds {}; found {:.1} ({} trajectories, {} recordings unfinished), the chair's fit {:.1}; exact up to names: {same}",
            got.any_order_log_likelihood,
            rounds.join(", "),
            got.fit.log_likelihood,
            got.task.trajectory_count(),
            got.unfinished,
            true_fit.log_likelihood
        );
    }
    println!("exact in {exact} of {runs} runs, {n} trajectories each");
}
