//! Running the engine's element-wise loops with the widest vector
//! instructions the CPU has, chosen at run time.
//!
//! The crate is built for the baseline of its target (on x86-64: SSE2, two
//! `f64` lanes), so that one binary runs everywhere. The engine's loops
//! (scaling, flushing, row sums, the emission look-up) are written so that
//! the compiler vectorises them; [`vectorised`] runs a closure inside a
//! function compiled for AVX2 + FMA or AVX-512 when the CPU has them (via
//! `pulp`'s runtime dispatch, which faer uses too). The engine functions it
//! reaches are `#[inline(always)]`, so their bodies are compiled in that
//! context. On the paper's workload at K = 16 this halves the time of an EM
//! iteration (`docs/PERFORMANCE.md`).
//!
//! # Same bits on every path
//! Rust never contracts `a * b + c` into a fused multiply-add nor reorders
//! floating-point sums unless asked, and the engine asks for neither, so
//! every path computes the same IEEE operations in the same order: results
//! are bit-identical whichever instruction set runs them (a test runs both).

use pulp::{Simd, WithSimd};

/// Runs `f`, compiled for the best instruction set of this CPU where the
/// code it reaches is inlined.
#[inline(always)]
pub(crate) fn vectorised<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(test)]
    if BASELINE.with(std::cell::Cell::get) {
        return f();
    }
    pulp::Arch::new().dispatch(Op(f))
}

struct Op<F>(F);

impl<R, F: FnOnce() -> R> WithSimd for Op<F> {
    type Output = R;

    #[inline(always)]
    fn with_simd<S: Simd>(self, _simd: S) -> R {
        (self.0)()
    }
}

#[cfg(test)]
thread_local! {
    /// When set, [`vectorised`] runs on this thread without dispatch, as
    /// the baseline build would.
    pub(crate) static BASELINE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

#[cfg(test)]
mod tests {
    use super::BASELINE;
    use crate::{BernoulliHmm, FitConfig, Par, Sequence, em_step, random_model};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn bits(m: crate::MatRef<'_, f64>) -> Vec<u64> {
        (0..m.nrows()).flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)].to_bits())).collect()
    }

    /// Everything the dispatched code computes, as bits.
    fn run(model: &BernoulliHmm, data: &[Sequence]) -> Vec<u64> {
        let cfg = FitConfig::new(model.n_states()).with_parallelism(Par::Seq);
        let step = em_step(model, data, &cfg).expect("fits");
        let mut out = vec![step.log_likelihood.to_bits()];
        out.extend(bits(step.model.transitions()));
        out.extend(bits(step.model.emission()));
        out.extend(step.model.start().iter().map(|v| v.to_bits()));
        for p in model.posteriors(data, Par::Seq).expect("possible") {
            out.extend(bits(p.smoothed.as_ref()));
            out.extend(bits(p.expected_transitions.as_ref()));
            out.push(p.log_likelihood.to_bits());
        }
        out.extend(model.log_likelihoods(data, Par::Seq).expect("possible").iter().map(|v| v.to_bits()));
        out.extend(bits(model.filter(&data[0]).expect("possible").filtered.as_ref()));
        out
    }

    /// The vector instructions chosen at run time give the same bits as the
    /// baseline build: with a pattern table (F = 5), with log-emissions from
    /// a product (F = 14) and with strict rows, some flagged to log space
    /// (F = 400), over lengths 1 to 20 and batches of up to 64 rows. (On a
    /// CPU without AVX2 both runs take the same path.)
    #[test]
    fn dispatched_code_gives_the_baseline_bits() {
        for (k, f) in [(3, 5), (16, 5), (7, 14), (4, 400)] {
            let truth = random_model(k, f, 11, 0, 1e-3).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            let data: Vec<Sequence> = (0..150).map(|i| truth.sample(1 + i % 20, &mut rng).observations).collect();
            let model = random_model(k, f, 3, 1, 1e-3).unwrap();
            let fast = run(&model, &data);
            BASELINE.with(|b| b.set(true));
            let base = run(&model, &data);
            BASELINE.with(|b| b.set(false));
            assert_eq!(fast.len(), base.len());
            let diff = fast.iter().zip(&base).filter(|(a, b)| a != b).count();
            assert_eq!(diff, 0, "K = {k}, F = {f}: {diff} of {} values differ", fast.len());
        }
    }
}
