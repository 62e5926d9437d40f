//! Times `task_hmm::fit` on the paper's chair data: 500 trajectories of the
//! chair, 5 features, one frame per leaf (or `--frames MIN MAX` frames per
//! leaf, uniformly), one thread.
//!
//! `cargo run --release -p task-hmm --example fit_time [-- --frames 1 5] [--restarts R] [--runs N] [--robust] [--open] [--plain] [--segmental] [--gaussian SD] [--observation TEXT]`
//!
//! `--robust`: the model with deviation states, on data deviating at 0.1
//! per step (`--open`: the recordings read as open, `Ending::Open`, rather
//! than as complete, the default); `--gaussian SD`: Gaussian features (each leaf's signature
//! plus normal noise of sd `SD`) and Gaussian signatures; `--observation
//! TEXT`: features as obsgen reads `TEXT` (`categorical:4:0.5`, `poisson:1.5`,
//! blocks `binary*2,gaussian:0.5*3`) and signatures of their family; `--plain`: EM
//! without acceleration (the robust model's
//! default is SQUAREM); `--segmental`: signatures from equal segments of
//! the task's most probable trajectory (`SignatureInit::Segmental`, one
//! restart) instead of random restarts.
#![allow(clippy::print_stdout)]

use std::time::Instant;

use hmm_core::{Recording, Sequence};
use obsgen::{Duration, Features, ObsConfig, Signatures, seed, simulate_many};

/// Signatures of each block of `features` (5 of them).
fn blocks(features: &Features) -> Vec<(SignatureKind, usize)> {
    (0..5)
        .map(|j| match features.family(j) {
            Features::Binary => (SignatureKind::Bernoulli, 1),
            Features::Categorical { .. } => (SignatureKind::Categorical, 1),
            Features::Poisson { .. } => (SignatureKind::Poisson, 1),
            _ => (SignatureKind::Gaussian, 1),
        })
        .collect()
}
use task_hmm::{SignatureKind, TaskFit, TaskFitConfig, fit};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |name: &str, i: usize| {
        args.iter().position(|a| a == name).and_then(|p| args.get(p + 1 + i)).and_then(|v| v.parse::<usize>().ok())
    };
    let (min, max) = (value("--frames", 0).unwrap_or(1), value("--frames", 1).unwrap_or(1));
    let restarts = value("--restarts", 0).unwrap_or(4);
    let runs = value("--runs", 0).unwrap_or(5);
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    let text = std::fs::read_to_string(dir.join("chair.toml")).expect("chair.toml");
    let task = htm::load(&text, "chair.toml", |inc, _| {
        Ok((std::fs::read_to_string(dir.join(inc)).expect("included file"), inc.to_owned()))
    })
    .expect("a valid task");
    let robust = args.iter().any(|a| a == "--robust");
    let mut obs = ObsConfig::new(5).with_duration(Duration::Uniform { min, max });
    if robust {
        obs = obs.with_deviations(obsgen::Deviations::uniform(0.1));
    }
    let sd = args.iter().position(|a| a == "--gaussian").and_then(|p| args.get(p + 1)).and_then(|v| v.parse().ok());
    let mut cfg = TaskFitConfig::new().with_restarts(restarts).with_deviations(robust);
    if args.iter().any(|a| a == "--open") {
        cfg = cfg.with_ending(task_hmm::Ending::Open);
    }
    if let Some(sd) = sd {
        obs = obs.with_features(Features::Gaussian { sd });
        cfg = cfg.with_signatures(SignatureKind::Gaussian);
    }
    let observation: Option<Features> = args
        .iter()
        .position(|a| a == "--observation")
        .and_then(|p| args.get(p + 1))
        .map(|v| v.parse().expect("features obsgen reads"));
    if let Some(f) = &observation {
        obs = obs.with_features(f.clone());
        cfg = cfg.with_signature_blocks(blocks(f));
    }
    if args.iter().any(|a| a == "--plain") {
        cfg = cfg.with_acceleration(hmm_core::Acceleration::None);
    }
    if args.iter().any(|a| a == "--segmental") {
        cfg = cfg.with_init(task_hmm::SignatureInit::Segmental);
    }
    for run in 0..runs as u64 {
        let sigs = Signatures::for_task(&task, 5, &mut seed::rng(seed::derive(run, &[0]))).expect("signatures");
        let data = simulate_many(&task, &sigs, &obs, 500, seed::derive(run, &[1])).expect("data");
        let cfg = cfg.clone().with_seed(run);
        let timed = |fitting: &dyn Fn() -> TaskFit| {
            let t0 = Instant::now();
            let r = fitting();
            (r, t0.elapsed().as_secs_f64())
        };
        let (r, s) = if sd.is_some() || observation.is_some() {
            let recs: Vec<Recording> =
                data.iter().map(|t| Recording::new(5, t.values.clone()).expect("values")).collect();
            timed(&|| fit(&task, &recs, &cfg).expect("fits"))
        } else {
            let seqs: Vec<Sequence> =
                data.iter().map(|t| Sequence::new(5, t.frames.clone()).expect("binary")).collect();
            timed(&|| fit(&task, &seqs, &cfg).expect("fits"))
        };
        println!(
            "run {run}: {:.3} s, {} hidden states, {} edges, {} iterations ({} E-steps, best restart), log-likelihood {:.3}, {:.2} ms per iteration",
            s,
            r.model.hmm().n_states(),
            r.model.hmm().n_edges(),
            r.iterations,
            r.e_steps,
            r.log_likelihood,
            1e3 * s / r.restart_objectives.len() as f64 / (r.iterations.max(1) as f64)
        );
    }
}
