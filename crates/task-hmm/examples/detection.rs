//! How well inserted frames (pauses, repeats, foreign actions) can be
//! found offline on the chair at 0.1 deviations per step (3 data sets of
//! 500 training and 200 test trajectories): F1 of the robust model's
//! Viterbi path, and of its exact posterior probability that a frame is
//! inserted against every threshold 0.01 to 0.99 (the best is reported), for
//! the learned model and for the same model with the true parameters.
//!
//! `cargo run --release -p task-hmm --example detection`
#![allow(clippy::print_stdout)]

mod common;

use hmm_core::{Par, Sequence};
use obsgen::{Deviations, ObsConfig, seed, simulate_many};
fn main() {
    let rate = 0.1;
    let task = common::load("chair.toml");
    let obs = ObsConfig::new(5).with_deviations(Deviations::uniform(rate));
    // (posterior probability that the frame is inserted, whether it is), per model.
    let mut scored: [Vec<(f64, bool)>; 2] = [Vec::new(), Vec::new()];
    let mut vit = [[0usize; 3]; 2];
    for run in 0..3u64 {
        let (sigs, _, fitted, oracle) = common::robust_run(&task, &obs, run);
        let test = simulate_many(&task, &sigs, &obs, 200, seed::derive(run, &[2, 1])).unwrap();
        for (mi, m) in [&fitted.model, &oracle].into_iter().enumerate() {
            let ins: Vec<bool> =
                (0..m.hmm().n_states()).map(|k| matches!(m.hidden(k).kind(), "pause" | "repeat" | "foreign")).collect();
            for t in &test {
                let s = Sequence::new(5, t.frames.clone()).unwrap();
                let p = m.hmm().posterior(&s).unwrap();
                let dec = &m.decode(std::slice::from_ref(&s), Par::Seq).unwrap()[0];
                for (f, kind) in t.frame_kind.iter().enumerate() {
                    let truth = matches!(kind.name(), "pause" | "repeat" | "foreign");
                    let q: f64 = (0..m.hmm().n_states()).filter(|&k| ins[k]).map(|k| p.smoothed[(f, k)]).sum();
                    scored[mi].push((q, truth));
                    let said = matches!(dec[f].kind, "pause" | "repeat" | "foreign");
                    vit[mi][0] += usize::from(said && truth);
                    vit[mi][1] += usize::from(said && !truth);
                    vit[mi][2] += usize::from(!said && truth);
                }
            }
        }
    }
    let f1 = |c: [usize; 3]| 2.0 * c[0] as f64 / (2 * c[0] + c[1] + c[2]).max(1) as f64;
    // True positives, false positives, false negatives above `th`.
    let counts = |all: &[(f64, bool)], th: f64| {
        all.iter().fold([0usize; 3], |mut c, &(q, t)| {
            let s = q > th;
            c[0] += usize::from(s && t);
            c[1] += usize::from(s && !t);
            c[2] += usize::from(!s && t);
            c
        })
    };
    println!("Viterbi F1: learned {:.3}, true parameters {:.3}", f1(vit[0]), f1(vit[1]));
    for (all, name) in scored.iter().zip(["learned", "true parameters"]) {
        let (best, th) = (1..100)
            .map(|i| (f1(counts(all, f64::from(i) / 100.0)), f64::from(i) / 100.0))
            .fold((0.0, 0.0), |b, x| if x.0 > b.0 { x } else { b });
        println!("{name}: posterior F1 at 0.5 {:.3}, best {best:.3} at threshold {th:.2}", f1(counts(all, 0.5)));
    }
}
