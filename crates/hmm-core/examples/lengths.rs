//! Cost of a dense EM iteration per frame against the sequence length,
//! with mixed lengths (uniform within a quarter of each length either side):
//! `cargo run --release -p hmm-core --example lengths -- K LENGTHS [FRAMES] [ITERATIONS] [ROUNDS]`
//!
//! `LENGTHS` is one length or several separated by commas (`13,120,10000`);
//! `FRAMES` frames in all per length (200,000 by default; 5 features);
//! each round times `ITERATIONS` EM iterations (5 by default) at every
//! length in turn, after one untimed iteration, so that a slow spell of a
//! shared machine falls on all lengths alike; `ROUNDS` rounds (1 by
//! default). Prints each round's microseconds per frame and iteration, then
//! per length the median and, from the second length on, the median of the
//! rounds' ratios to the first length.
#![allow(clippy::print_stdout)]

use hmm_core::{BernoulliHmm, FitConfig, Par, Sequence, em_step, random_model};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn data(len: usize, total: usize) -> Vec<Sequence> {
    let truth = random_model(12, 5, 42, 0, 0.0).expect("valid sizes");
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (lo, hi) = ((len - len / 4).max(1), len + len / 4);
    let mut out = Vec::new();
    let mut frames = 0;
    while frames < total {
        let t = lo + (rng.next_u64() % (hi - lo + 1) as u64) as usize;
        frames += t;
        out.push(truth.sample(t, &mut rng).observations);
    }
    out
}

/// Microseconds per frame and EM iteration over `iters` iterations from
/// `m`, after one untimed iteration.
fn per_frame(m: &BernoulliHmm, data: &[Sequence], cfg: &FitConfig, iters: usize) -> f64 {
    let mut m = em_step(m, data, cfg).expect("fits").model;
    let t0 = std::time::Instant::now();
    for _ in 0..iters {
        m = em_step(&m, data, cfg).expect("fits").model;
    }
    let frames: usize = data.iter().map(Sequence::len).sum();
    t0.elapsed().as_secs_f64() * 1e6 / (iters * frames) as f64
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let h = v.len() / 2;
    if v.len() % 2 == 1 { v[h] } else { (v[h - 1] + v[h]) / 2.0 }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let num = |i: usize, default: usize| args.get(i).map_or(default, |a| a.parse::<usize>().expect("a number"));
    let k = num(0, 32);
    let lens: Vec<usize> = args
        .get(1)
        .map_or("13", String::as_str)
        .split(',')
        .map(|a| a.parse::<usize>().expect("a length").max(1))
        .collect();
    let (total, iters, rounds) = (num(2, 200_000), num(3, 5).max(1), num(4, 1).max(1));
    let sets: Vec<Vec<Sequence>> = lens.iter().map(|&l| data(l, total)).collect();
    let m = random_model(k, 5, 7, 0, 1e-6).expect("valid sizes");
    let cfg = FitConfig::new(k).with_parallelism(Par::Seq);
    let mut times = vec![Vec::new(); lens.len()];
    for round in 1..=rounds {
        let row: Vec<f64> = sets.iter().map(|d| per_frame(&m, d, &cfg, iters)).collect();
        let cells: Vec<String> = lens.iter().zip(&row).map(|(l, t)| format!("{l}: {t:.3}")).collect();
        println!("round {round}, us per frame: {}", cells.join(", "));
        for (t, x) in times.iter_mut().zip(row) {
            t.push(x);
        }
    }
    for (i, (&len, d)) in lens.iter().zip(&sets).enumerate() {
        let (lo, hi) = ((len - len / 4).max(1), len + len / 4);
        let frames: usize = d.iter().map(Sequence::len).sum();
        let ratio = if i == 0 {
            String::new()
        } else {
            let r: Vec<f64> = times[i].iter().zip(&times[0]).map(|(a, b)| a / b).collect();
            format!(", {:.2} times length {} (median of the rounds' ratios)", median(r), lens[0])
        };
        println!(
            "K = {k}, lengths {lo}-{hi}: {} sequences, {frames} frames, {:.3} us per frame (median){ratio}",
            d.len(),
            median(times[i].clone())
        );
    }
}
