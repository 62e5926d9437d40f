//! Measures faer's single-thread matrix product throughput on the shapes the
//! engine uses: `cargo run --release -p hmm-core --example gemm_peak`.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};

fn main() {
    for &(m, k, n) in &[
        (1024, 1024, 1024),
        (256, 256, 256),
        (64, 128, 128),
        (500, 128, 128),
        (128, 768, 128),
        (64, 16, 16),
        (500, 16, 16),
        (16, 6000, 16),
    ] {
        let a = Mat::<f64>::from_fn(m, k, |i, j| ((i * 7 + j * 3) % 11) as f64 * 0.1);
        let b = Mat::<f64>::from_fn(k, n, |i, j| ((i * 5 + j) % 13) as f64 * 0.1);
        let mut c = Mat::<f64>::zeros(m, n);
        let reps = (2e9 / (2.0 * (m * k * n) as f64)).max(10.0) as usize;
        let t0 = std::time::Instant::now();
        for _ in 0..reps {
            matmul(c.as_mut(), Accum::Replace, a.as_ref(), b.as_ref(), 1.0, Par::Seq);
        }
        let s = t0.elapsed().as_secs_f64();
        #[allow(clippy::print_stdout)]
        {
            println!("{m}x{k} * {k}x{n}: {:.1} GFLOP/s", 2.0 * (m * k * n * reps) as f64 / s / 1e9);
        }
    }
}
