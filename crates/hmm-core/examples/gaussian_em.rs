//! One Baum-Welch iteration of `Hmm` with Gaussian emissions on the paper's
//! shape (500 sequences x 13 frames x 5 continuous features), one thread,
//! for docs/PERFORMANCE.md beside `docs/bench/gaussian_em.py` (hmmlearn):
//! `cargo run --release -p hmm-core --example gaussian_em -- [diag|full] [K ...] [--missing 0.2]`
//! prints milliseconds per iteration (the median of 5 after one warm-up).
#![allow(clippy::print_stdout)]

use std::time::Instant;

use hmm_core::emission::{Emission, Gaussian};
use hmm_core::{Hmm, HmmFitConfig, Mat, Recording};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn model(k: usize, full: bool, seed: u64) -> Hmm {
    let f = 5;
    let mut x = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut u = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 11) as f64 / (1u64 << 53) as f64
    };
    let means = Mat::from_fn(k, f, |_, _| 4.0 * u() - 2.0);
    let g = if full {
        let covs = (0..k)
            .map(|_| {
                let c = 0.3 * u();
                Mat::from_fn(f, f, |a, b| if a == b { 0.5 + u() } else { c })
            })
            .collect();
        Gaussian::full(means, covs)
    } else {
        Gaussian::diag(means, &Mat::from_fn(k, f, |_, _| 0.5 + u()))
    }
    .expect("valid parameters");
    let a = Mat::from_fn(k, k, |i, j| if i == j { 0.5 } else { 0.5 / (k - 1) as f64 });
    Hmm::new(vec![1.0 / k as f64; k], a, Emission::Gaussian(g)).expect("a model")
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let full = args.iter().any(|a| a == "full");
    let missing: f64 = args.iter().position(|a| a == "--missing").map_or(0.0, |i| args[i + 1].parse().expect("a rate"));
    let ks: Vec<usize> = args.iter().filter_map(|a| a.parse().ok()).filter(|&k: &usize| k > 1).collect();
    let ks = if ks.is_empty() { vec![16, 128] } else { ks };
    let truth = model(8, full, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut drop = 0u64;
    let recs: Vec<Recording> = (0..500)
        .map(|_| {
            let r = truth.sample(13, &mut rng).1;
            let v = (0..r.len() * 5)
                .map(|x| {
                    drop = drop.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
                    if ((drop >> 11) as f64 / (1u64 << 53) as f64) < missing { f64::NAN } else { r.frame(x / 5)[x % 5] }
                })
                .collect();
            Recording::new(5, v).expect("frames")
        })
        .collect();
    for k in ks {
        let m = model(k, full, 3);
        let cfg = HmmFitConfig::new().with_max_iterations(1).with_tolerance(0.0);
        let mut times = Vec::new();
        for run in 0..6 {
            let t0 = Instant::now();
            let fit = m.fit(&recs, &cfg).expect("fits");
            let s = t0.elapsed().as_secs_f64();
            assert!(fit.trace.len() == 2);
            if run > 0 {
                times.push(s);
            }
        }
        times.sort_by(f64::total_cmp);
        // One E-step and M-step, then the E-step of the result: two E-steps.
        println!(
            "{} K = {k}, missing {missing}: {:.2} ms per iteration",
            if full { "full" } else { "diag" },
            1e3 * times[times.len() / 2] / 2.0
        );
    }
}
