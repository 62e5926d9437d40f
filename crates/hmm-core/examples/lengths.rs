//! Cost of a dense EM iteration per frame against the sequence length,
//! with mixed lengths (uniform within a quarter of `LENGTH` either side):
//! `cargo run --release -p hmm-core --example lengths -- K LENGTH [FRAMES] [ITERATIONS]`
//! (`FRAMES` in all, 200,000 by default; 5 features).
#![allow(clippy::print_stdout)]

use hmm_core::{FitConfig, Par, Sequence, em_step, random_model};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn main() {
    let mut args = std::env::args().skip(1).map(|a| a.parse::<usize>().expect("a number"));
    let k = args.next().unwrap_or(32);
    let len = args.next().unwrap_or(13).max(1);
    let total = args.next().unwrap_or(200_000);
    let iters = args.next().unwrap_or(5);
    let truth = random_model(12, 5, 42, 0, 0.0).expect("valid sizes");
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (lo, hi) = ((len - len / 4).max(1), len + len / 4);
    let mut data: Vec<Sequence> = Vec::new();
    let mut frames = 0;
    while frames < total {
        let t = lo + (rng.next_u64() % (hi - lo + 1) as u64) as usize;
        frames += t;
        data.push(truth.sample(t, &mut rng).observations);
    }
    let mut m = random_model(k, 5, 7, 0, 1e-6).expect("valid sizes");
    let cfg = FitConfig::new(k).with_parallelism(Par::Seq);
    let t0 = std::time::Instant::now();
    for _ in 0..iters {
        m = em_step(&m, &data, &cfg).expect("fits").model;
    }
    let per = t0.elapsed().as_secs_f64() / iters as f64;
    println!(
        "K = {k}, lengths {lo}-{hi}: {} sequences, {frames} frames, {:.1} ms per EM iteration, {:.3} us per frame",
        data.len(),
        per * 1e3,
        per * 1e6 / frames as f64
    );
}
