//! Runs EM iterations on the paper's workload, for profiling:
//! `cargo run --release -p hmm-core --example profile_em -- K ITERATIONS [FEATURES]`
//! (5 features by default, as in the paper; above 10 the emission terms are
//! computed per frame with `exp` instead of looked up).

use hmm_core::{FitConfig, Par, Sequence, em_step, random_model};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn main() {
    let mut args = std::env::args().skip(1);
    let k: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(16);
    let iters: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(100);
    let f: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(5);
    let truth = random_model(12, f, 42, 0, 0.0).expect("valid sizes");
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let data: Vec<Sequence> = (0..500).map(|_| truth.sample(13, &mut rng).observations).collect();
    let mut m = random_model(k, f, 7, 0, 1e-6).expect("valid sizes");
    let cfg = FitConfig::new(k).with_parallelism(Par::Seq);
    let t0 = std::time::Instant::now();
    for _ in 0..iters {
        m = em_step(&m, &data, &cfg).expect("fits").model;
    }
    let per = t0.elapsed().as_secs_f64() / iters as f64;
    #[allow(clippy::print_stdout)]
    {
        println!("K = {k}, F = {f}: {:.3} ms per EM iteration", per * 1e3);
    }
}
