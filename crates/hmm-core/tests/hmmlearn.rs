//! Agreement with hmmlearn, the tool a Python user would pick instead:
//! eight Baum-Welch iterations from the same initial model on the same
//! sequences (40 of them, lengths 1 to 15) give the same log-likelihood
//! trace and the same final model. The fixture was written by
//! `docs/bench/hmmlearn_em.py --fixture` with hmmlearn 0.3.3 and a
//! Bernoulli emission subclass (its "log" and "scaling" implementations
//! agree to 1e-12 there).

#[rustfmt::skip]
#[path = "fixtures/hmmlearn.rs"]
mod fixture;

use faer::Mat;
use fixture::{
    EMISSION, F, FINAL_EMISSION, FINAL_START, FINAL_TRANSITIONS, FRAMES, K, LENGTHS, LOG_LIKELIHOODS, START,
    TRANSITIONS,
};
use hmm_core::{BernoulliHmm, FitConfig, Par, Sequence, em_step};

fn sequences() -> Vec<Sequence> {
    let mut at = 0;
    LENGTHS
        .iter()
        .map(|&len| {
            let frames = FRAMES[at * F..(at + len) * F].to_vec();
            at += len;
            Sequence::new(F, frames).expect("binary frames")
        })
        .collect()
}

#[test]
fn baum_welch_matches_hmmlearn() {
    let seqs = sequences();
    assert_eq!(seqs.iter().map(Sequence::len).sum::<usize>() * F, FRAMES.len());
    let model = BernoulliHmm::new(
        START.to_vec(),
        Mat::from_fn(K, K, |i, j| TRANSITIONS[i * K + j]),
        Mat::from_fn(K, F, |i, j| EMISSION[i * F + j]),
    )
    .expect("valid model");
    // The defaults (no pseudocounts; the 1e-6 emission floor never binds
    // here), on one thread and on two.
    for par in [Par::Seq, Par::rayon(2)] {
        let cfg = FitConfig::new(K).with_parallelism(par);
        let mut m = model.clone();
        for (i, &want) in LOG_LIKELIHOODS.iter().enumerate() {
            let step = em_step(&m, &seqs, &cfg).expect("fits");
            let err = (step.log_likelihood - want).abs() / want.abs();
            assert!(err < 1e-12, "iteration {i}: {} vs hmmlearn {want} (relative {err:e})", step.log_likelihood);
            m = step.model;
        }
        for j in 0..K {
            assert!((m.start()[j] - FINAL_START[j]).abs() < 1e-10, "start {j}");
            for l in 0..K {
                assert!((m.transitions()[(j, l)] - FINAL_TRANSITIONS[j * K + l]).abs() < 1e-10, "transition {j} {l}");
            }
            for f in 0..F {
                assert!((m.emission()[(j, f)] - FINAL_EMISSION[j * F + f]).abs() < 1e-10, "emission {j} {f}");
            }
        }
    }
}
