//! Cost of an EM iteration per frame of the task-structured model against
//! the frames per leaf (the chair, durations uniform on `MIN..=MAX` frames
//! per leaf), for profiling and for docs/bench/framerate.sh:
//!
//! `cargo run --release -p task-hmm --example framerate -- MIN MAX [TRAJECTORIES] [ITERATIONS] [DURATIONS] [THREADS]`
//!
//! `DURATIONS` as the CLI's `--durations`: a number of duration states per
//! leaf (16 unless given) or `phases:P`; `THREADS` for the E-step (1 unless
//! given).
//!
//! Prints the frames per trajectory, the model's states, the milliseconds
//! per EM iteration, the microseconds per frame and iteration, and how
//! many sequences the last E-step recomputed exactly (flagged by the scaled
//! engine).
#![allow(clippy::print_stdout)]

use std::time::Instant;

use hmm_core::Sequence;
use hmm_core::sparse::{SparseFitConfig, SparseLearn, TransitionLearning};
use obsgen::{Duration, ObsConfig, Signatures, seed, simulate_many};
use task_hmm::{Durations, TaskFitConfig, fit};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let number = |i: usize, default: usize| args.get(i).map_or(default, |a| a.parse::<usize>().expect("a number"));
    let min = number(0, 1);
    let max = number(1, 5);
    let count = number(2, 20);
    let iterations = number(3, 3);
    let durations: Durations =
        args.get(4).map_or(Ok(Durations::Learn { states: 16 }), |a| a.parse()).expect("durations");
    let threads = number(5, 1);
    let par = if threads > 1 { hmm_core::Par::rayon(threads) } else { hmm_core::Par::Seq };
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    let text = std::fs::read_to_string(dir.join("chair.toml")).expect("chair.toml");
    let task = htm::load(&text, "chair.toml", |inc, _| {
        Ok((std::fs::read_to_string(dir.join(inc)).expect("included file"), inc.to_owned()))
    })
    .expect("a valid task");
    let obs = ObsConfig::new(5).with_duration(Duration::Uniform { min, max });
    let sigs = Signatures::for_task(&task, 5, &mut seed::rng(1)).expect("signatures");
    let data = simulate_many(&task, &sigs, &obs, count, 2).expect("data");
    let seqs: Vec<Sequence> = data.iter().map(|t| Sequence::new(5, t.frames.clone()).expect("binary")).collect();
    let frames: usize = seqs.iter().map(Sequence::len).sum();
    // One EM iteration builds the model; then time the sparse engine alone.
    let cfg =
        TaskFitConfig::strict().with_durations(durations).with_restarts(1).with_max_iterations(1).with_tolerance(0.0);
    let r = fit(&task, &seqs, &cfg).expect("fits");
    let hmm = r.model.hmm();
    let sc = SparseFitConfig::new()
        .with_max_iterations(iterations)
        .with_tolerance(0.0)
        .with_restarts(1)
        .with_parallelism(par)
        .with_init(hmm_core::sparse::EmissionInit::Model)
        .with_learn(SparseLearn { start: false, transitions: TransitionLearning::Free, emission: true });
    let t0 = Instant::now();
    let f = hmm.fit(&seqs, &sc).expect("fits");
    let s = t0.elapsed().as_secs_f64() / f.iterations.max(1) as f64;
    println!(
        "frames/leaf {min}-{max}: {:.0} frames/trajectory, {} states, {:.1} ms/iteration, {:.2} us/frame, {} recomputed exactly",
        frames as f64 / count as f64,
        hmm.n_states(),
        1e3 * s,
        1e6 * s / frames as f64,
        f.log_space_sequences
    );
}
