//! EM iterations of the robust task-structured model on 500 chair
//! trajectories deviating at 0.1 per step, for profiling.
//!
//! `cargo run --release -p task-hmm --example robust_profile -- [ITERATIONS]`
#![allow(clippy::print_stdout)]

use std::time::Instant;

use hmm_core::Sequence;
use obsgen::{Deviations, ObsConfig, Signatures, seed, simulate_many};
use task_hmm::{TaskFitConfig, fit};

fn main() {
    let iterations = std::env::args().nth(1).and_then(|v| v.parse().ok()).unwrap_or(30);
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    let text = std::fs::read_to_string(dir.join("chair.toml")).expect("chair.toml");
    let task = htm::load(&text, "chair.toml", |inc, _| {
        Ok((std::fs::read_to_string(dir.join(inc)).expect("included file"), inc.to_owned()))
    })
    .expect("a valid task");
    let obs = ObsConfig::new(5).with_deviations(Deviations::uniform(0.1));
    let sigs = Signatures::for_task(&task, 5, &mut seed::rng(1)).expect("signatures");
    let data = simulate_many(&task, &sigs, &obs, 500, 2).expect("data");
    let seqs: Vec<Sequence> = data.iter().map(|t| Sequence::new(5, t.frames.clone()).expect("binary")).collect();
    let cfg = TaskFitConfig::new().with_restarts(1).with_max_iterations(iterations).with_tolerance(0.0);
    let t0 = Instant::now();
    let r = fit(&task, &seqs, &cfg).expect("fits");
    let s = t0.elapsed().as_secs_f64();
    println!("{} iterations in {s:.2} s: {:.2} ms each", r.iterations, 1e3 * s / r.iterations as f64);
}
