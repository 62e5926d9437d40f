//! Measures faer's single-thread matrix product throughput on the shapes the
//! engine uses, and the core's ceiling for any f64 code: fused multiply-adds
//! on registers only, in the widest SIMD the CPU offers (runtime dispatch by
//! `pulp`, as faer does): `cargo run --release -p hmm-core --example gemm_peak`.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};
use pulp::{Arch, Simd, WithSimd};

/// Twelve independent chains of `acc = acc * x + y`, enough to cover the
/// latency of the FMA units of current x86 and ARM cores.
struct FmaPeak {
    reps: usize,
}

impl WithSimd for FmaPeak {
    /// (flops done, a checksum that keeps the work observable)
    type Output = (f64, f64);

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) -> Self::Output {
        let x = simd.splat_f64s(1.000_000_1);
        let y = simd.splat_f64s(-0.000_000_1);
        let mut acc = [simd.splat_f64s(1.0); 12];
        for (i, a) in acc.iter_mut().enumerate() {
            *a = simd.splat_f64s(i as f64);
        }
        for _ in 0..self.reps {
            for a in &mut acc {
                *a = simd.mul_add_e_f64s(*a, x, y);
            }
        }
        let sum = acc.iter().fold(simd.splat_f64s(0.0), |s, &a| simd.add_f64s(s, a));
        (2.0 * 12.0 * (S::F64_LANES * self.reps) as f64, simd.reduce_sum_f64s(sum))
    }
}

fn main() {
    let t0 = std::time::Instant::now();
    let (flops, check) = Arch::new().dispatch(FmaPeak { reps: 100_000_000 });
    let s = t0.elapsed().as_secs_f64();
    #[allow(clippy::print_stdout)]
    {
        println!("FMA on registers (the core's ceiling): {:.1} GFLOP/s (checksum {check:.3e})", flops / s / 1e9);
    }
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
