//! Structure recovery of `htm::induce` on random task trees: the fraction
//! of trees whose induced task allows exactly the true trajectories, each
//! with its probability within sampling error (4 standard errors), from
//! logs of `N` sampled trajectories, clean and with a fraction of them
//! deviating (one of: a step skipped, a step repeated, two neighbours
//! swapped, uniformly). Also the mean induction time.
//!
//! `cargo run --release -p htm --example induce_bench -- [TREES] [N] [DEVIATING] [NOISE] [--dump FILE]`
//! (defaults 1000 trees, 2000 trajectories, 0 deviating, noise 0). With
//! `--dump`, every tree's log and true trajectories are written to FILE as
//! JSON lines (`{"log": [[leaf, ...], ...], "truth": [[leaf, ...], ...]}`),
//! for `docs/bench/induce_pm4py.py` to run pm4py's Inductive Miner on the
//! same logs.
//!
//! Random trees: nodes of 2 or 3 children, depth at most 3, at most 8
//! leaves, Sequential, Parallel and Alternative alike (Alternative weights
//! 1 to 3), leaves elsewhere; trees with more than 2,000 trajectories are
//! redrawn. Every draw is from ChaCha8 seeded by the tree's index.
#![allow(clippy::print_stdout)]

use std::collections::BTreeMap;
use std::time::Instant;

use rand::{Rng, SeedableRng};

/// Uniform in `lo..hi` (multiply-shift of 64 random bits).
fn range<R: Rng>(rng: &mut R, lo: usize, hi: usize) -> usize {
    lo + ((u128::from(rng.next_u64()) * (hi - lo) as u128) >> 64) as usize
}

/// Uniform in [0, 1).
fn unit<R: Rng>(rng: &mut R) -> f64 {
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

fn tree<R: Rng>(rng: &mut R) -> String {
    fn node<R: Rng>(rng: &mut R, depth: usize, leaves: &mut usize, nodes: &mut usize, out: &mut String) -> String {
        let kind = range(rng, 0, 4);
        if depth >= 3 || kind == 3 || *leaves >= 6 {
            *leaves += 1;
            let name = format!("l{leaves}");
            out.push_str(&format!("[leaves.{name}]\n"));
            return name;
        }
        *nodes += 1;
        let me = format!("n{nodes}");
        let n = range(rng, 2, 4);
        let kids: Vec<String> = (0..n).map(|_| node(rng, depth + 1, leaves, nodes, out)).collect();
        let quoted: Vec<String> = kids.iter().map(|k| format!("{k:?}")).collect();
        let name = ["sequential", "parallel", "alternative"][kind];
        out.push_str(&format!("[nodes.{me}]\n{name} = [{}]\n", quoted.join(", ")));
        if kind == 2 {
            let w: Vec<String> = (0..n).map(|_| format!("{:?}", range(rng, 1, 4) as f64)).collect();
            out.push_str(&format!("weights = [{}]\n", w.join(", ")));
        }
        me
    }
    let (mut leaves, mut nodes, mut out) = (0, 0, String::new());
    let root = node(rng, 0, &mut leaves, &mut nodes, &mut out);
    format!("root = {root:?}\n{out}")
}

fn deviate<R: Rng>(t: &mut Vec<usize>, rng: &mut R) {
    if t.len() < 2 {
        return;
    }
    let i = range(rng, 0, t.len() - 1);
    match range(rng, 0, 3) {
        0 => {
            t.remove(i);
        }
        1 => {
            let l = t[i];
            t.insert(i + 1, l);
        }
        _ => t.swap(i, i + 1),
    }
}

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let dump = args.iter().position(|a| a == "--dump").map(|i| {
        let path = args.get(i + 1).expect("--dump FILE").clone();
        args.drain(i..i + 2);
        std::io::BufWriter::new(std::fs::File::create(path).expect("the dump file"))
    });
    let mut dump = dump;
    let get = |i: usize, d: f64| args.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(d);
    let (trees, n, deviating, noise) = (get(0, 1000.0) as usize, get(1, 2000.0) as usize, get(2, 0.0), get(3, 0.0));
    let (mut exact, mut same_set, mut secs, mut done) = (0, 0, 0.0, 0);
    let mut seed = 0u64;
    while done < trees {
        seed += 1;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let toml = tree(&mut rng);
        let truth = htm::Task::from_toml(&toml, "random.toml").expect("a valid tree");
        let Ok(law) = truth.enumerate(2000) else { continue };
        if truth.n_leaves() < 2 {
            continue;
        }
        done += 1;
        let log: Vec<Vec<String>> = (0..n)
            .map(|_| {
                let mut t = truth.sample(&mut rng);
                if unit(&mut rng) < deviating {
                    deviate(&mut t, &mut rng);
                }
                t.iter().map(|&l| truth.leaves()[l].name.clone()).collect()
            })
            .collect();
        if let Some(w) = dump.as_mut() {
            use std::io::Write as _;
            let truth_names: Vec<Vec<&str>> =
                law.iter().map(|(t, _)| t.iter().map(|&l| truth.leaves()[l].name.as_str()).collect()).collect();
            let line = format!("{{\"log\": {:?}, \"truth\": {:?}}}", log, truth_names);
            writeln!(w, "{line}").expect("writing the dump");
        }
        let t0 = Instant::now();
        let got = htm::induce_with("induced", &log, noise).expect("a task");
        secs += t0.elapsed().as_secs_f64();
        let Ok(induced) = got.task.enumerate(100_000) else { continue };
        let name = |task: &htm::Task, t: &[usize]| -> Vec<String> {
            t.iter().map(|&l| task.leaves()[l].name.clone()).collect()
        };
        let a: BTreeMap<Vec<String>, f64> = law.iter().map(|(t, p)| (name(&truth, t), *p)).collect();
        let b: BTreeMap<Vec<String>, f64> = induced.iter().map(|(t, p)| (name(&got.task, t), *p)).collect();
        if a.keys().eq(b.keys()) {
            same_set += 1;
            let within = a.iter().all(|(t, &p)| (p - b[t]).abs() <= 4.0 * (p * (1.0 - p) / n as f64).sqrt() + 1e-9);
            exact += usize::from(within);
        }
    }
    println!(
        "{trees} trees, {n} trajectories each, {:.0} % deviating, noise {noise}: same trajectories {:.1} %, \
         exact (probabilities within 4 standard errors) {:.1} %; {:.2} ms per induction",
        100.0 * deviating,
        100.0 * same_set as f64 / trees as f64,
        100.0 * exact as f64 / trees as f64,
        1e3 * secs / trees as f64
    );
}
