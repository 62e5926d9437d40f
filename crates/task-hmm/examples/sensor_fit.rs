//! `fit` with its defaults on the chair at sensor rate (durations uniform on
//! `MIN..=MAX` frames per leaf), for docs/PERFORMANCE.md:
//!
//! `cargo run --release -p task-hmm --example sensor_fit -- MIN MAX [TRAJECTORIES] [RESTARTS]`
//!
//! Prints the durations `Durations::Auto` chose, the model's states, the
//! EM iterations of every restart, the seconds the fit took, and the
//! learned mean frames per leaf against the true mean. With `TRACE` set in
//! the environment, the objective after each iteration and its relative
//! change; with `PLAIN`, EM without acceleration; with `STRICT`, the strict
//! model (no deviation states); with `COMPLETE`, the recordings read as
//! holding one whole task each.
#![allow(clippy::print_stdout)]

use std::time::Instant;

use hmm_core::Sequence;
use obsgen::{Duration, ObsConfig, Signatures, seed, simulate_many};
use task_hmm::{TaskFitConfig, fit};

fn main() {
    let mut args = std::env::args().skip(1).map(|a| a.parse::<usize>().expect("a number"));
    let min = args.next().unwrap_or(30);
    let max = args.next().unwrap_or(300);
    let count = args.next().unwrap_or(50);
    let restarts = args.next().unwrap_or(4);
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
    let t0 = Instant::now();
    let mut cfg = TaskFitConfig::new().with_restarts(restarts);
    if std::env::var_os("PLAIN").is_some() {
        cfg = cfg.with_acceleration(hmm_core::Acceleration::None);
    }
    if std::env::var_os("STRICT").is_some() {
        cfg = cfg.with_deviations(false);
    }
    if std::env::var_os("COMPLETE").is_some() {
        cfg = cfg.with_ending(task_hmm::Ending::WithTask);
    }
    let r = fit(&task, &seqs, &cfg).expect("fits");
    let seconds = t0.elapsed().as_secs_f64();
    if std::env::var_os("TRACE").is_some() {
        for (i, w) in r.trace.windows(2).enumerate() {
            println!("{i} {:.3} {:.3e}", w[1], (w[1] - w[0]) / w[0].abs());
        }
    }
    let leaves = r.model.leaves();
    let mut means: Vec<f64> = leaves.leaves().values().map(|p| p.mean_frames(leaves.duration_kind())).collect();
    means.sort_by(f64::total_cmp);
    println!(
        "frames/leaf {min}-{max}: {count} trajectories, {frames} frames; {} x {} ({} states); \
         {} iterations ({} E-steps) of the best restart ({:?}), {seconds:.2} s; mean frames per leaf {:.1} to {:.1}, median {:.1} \
         (true {:.1})",
        leaves.duration_states(),
        leaves.duration_kind().name(),
        r.model.hmm().n_states(),
        r.iterations,
        r.e_steps,
        r.stop,
        means[0],
        means[means.len() - 1],
        means[means.len() / 2],
        (min + max) as f64 / 2.0
    );
}
