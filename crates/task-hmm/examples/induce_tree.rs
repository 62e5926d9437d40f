//! Transfer without any tree: leaves learned on the chair (legs, then top;
//! 500 trajectories), then `N` unlabeled trajectories of the other order,
//! whose tree `task_hmm::induce_tree` builds up from every order of the
//! leaves. Prints, per run, the time, the moves, and whether the tree found
//! has exactly the true trajectories with their probabilities.
//!
//! `cargo run --release -p task-hmm --example induce_tree -- [RUNS] [N]` (5 and 50 by default)
#![allow(clippy::print_stdout)]

mod common;

use std::time::Instant;

use common::{distribution, load, same_law};
use hmm_core::{Par, Sequence};
use obsgen::{ObsConfig, Signatures, seed, simulate_many};
use task_hmm::{TaskFitConfig, TaskHmm, fit};

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).map(|a| a.parse().expect("a number")).collect();
    let (runs, n) = (args.first().copied().unwrap_or(5), args.get(1).copied().unwrap_or(50));
    let (train, test) = (load("chair.toml"), load("chair_transfer.toml"));
    let truth = distribution(&test);
    let seqs = |ts: &[obsgen::Trajectory]| -> Vec<Sequence> {
        ts.iter().map(|t| Sequence::new(5, t.frames.clone()).expect("binary")).collect()
    };
    let mut exact = 0;
    for run in 0..runs as u64 {
        let sigs = Signatures::for_task(&train, 5, &mut seed::rng(seed::derive(run, &[0]))).expect("signatures");
        let data = seqs(&simulate_many(&train, &sigs, &ObsConfig::new(5), 500, seed::derive(run, &[1])).expect("data"));
        let fitted = fit(&train, &data, &TaskFitConfig::strict().with_seed(run)).expect("fits");
        let new = seqs(&simulate_many(&test, &sigs, &ObsConfig::new(5), n, seed::derive(run, &[2])).expect("data"));
        let t0 = Instant::now();
        let found =
            task_hmm::induce_tree(fitted.model.leaves(), "induced", &new, 40, hmm_core::Par::Seq).expect("induces");
        let secs = t0.elapsed().as_secs_f64();
        let same = same_law(&distribution(&found.task), &truth);
        exact += usize::from(same);
        let ll = |t: &htm::Task| -> f64 {
            let m = TaskHmm::new(t, fitted.model.leaves()).expect("a model");
            m.log_likelihoods(&new, Par::Seq).expect("scores").iter().sum()
        };
        println!(
            "run {run}: {secs:.1} s, {} moves, {} trees scored, exact: {same}; log-likelihood {:.1} (the true tree's {:.1})",
            found.moves.len(),
            found.evaluated,
            found.log_likelihoods.last().expect("a score"),
            ll(&test)
        );
        if !same {
            println!("{}", found.task.to_toml());
        }
    }
    println!("exact in {exact} of {runs} runs, {n} unlabeled trajectories each");
}
