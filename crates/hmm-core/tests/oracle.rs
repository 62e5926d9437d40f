//! Properties against exact enumeration and between the engines.
#![allow(clippy::needless_range_loop)]

mod common;

use common::*;
use hmm_core::{Par, reference};
use proptest::prelude::*;

proptest! {
    #![proptest_config(config(300))]

    #[test]
    fn likelihood_and_marginals_match_enumeration((m, s) in tiny_case()) {
        let b = brute(&m, &s);
        let post = m.posterior(&s).unwrap();
        prop_assert!((post.log_likelihood - b.loglik).abs() < 1e-10, "{} vs {}", post.log_likelihood, b.loglik);
        prop_assert!((m.log_likelihood(&s).unwrap() - b.loglik).abs() < 1e-10);
        prop_assert!(max_abs_diff(&post.smoothed, &b.gamma) < 1e-10);
        prop_assert!(max_abs_diff(&post.expected_transitions, &b.xi) < 1e-10);
        for t in 0..s.len() {
            let sum: f64 = (0..m.n_states()).map(|j| post.smoothed[(t, j)]).sum();
            prop_assert!((sum - 1.0).abs() < 1e-12);
        }
        let xi_sum: f64 = (0..m.n_states()).flat_map(|i| (0..m.n_states()).map(move |j| (i, j)))
            .map(|(i, j)| post.expected_transitions[(i, j)]).sum();
        prop_assert!((xi_sum - (s.len() as f64 - 1.0)).abs() < 1e-9);
    }

    #[test]
    fn forward_and_backward_agree((m, s) in tiny_case()) {
        let (_, ll_fwd) = reference::log_forward(&m, &s);
        let lbeta = reference::log_backward(&m, &s);
        let lb = reference::log_emissions(&m, &s);
        let terms: Vec<f64> = (0..m.n_states()).map(|j| m.start()[j].ln() + lb[(0, j)] + lbeta[(0, j)]).collect();
        let ll_bwd = reference::log_sum_exp(&terms);
        prop_assert!((ll_fwd - ll_bwd).abs() < 1e-10);
        prop_assert!((m.log_likelihood(&s).unwrap() - ll_fwd).abs() < 1e-10);
    }

    #[test]
    fn filter_matches_enumeration_of_prefixes((m, s) in tiny_case()) {
        let f = m.filter(&s).unwrap();
        for t in 0..s.len() {
            let prefix = hmm_core::Sequence::new(s.n_features(), s.as_slice()[..(t + 1) * s.n_features()].to_vec()).unwrap();
            let b = brute(&m, &prefix);
            for j in 0..m.n_states() {
                prop_assert!((f.filtered[(t, j)] - b.gamma[t][j]).abs() < 1e-10);
            }
        }
    }

    #[test]
    fn viterbi_is_the_best_path((m, s) in tiny_case()) {
        let b = brute(&m, &s);
        let v = m.viterbi(&s).unwrap();
        prop_assert!((v.log_probability - b.best_logp).abs() < 1e-10);
        // Ties may pick another path of the same probability.
        prop_assert!((path_logp(&m, &s, &v.states) - b.best_logp).abs() < 1e-10);
    }

    #[test]
    fn posterior_decode_takes_the_argmax((m, s) in tiny_case()) {
        let b = brute(&m, &s);
        let d = m.posterior_decode(&s).unwrap();
        for (t, &st) in d.iter().enumerate() {
            let best = b.gamma[t].iter().copied().fold(f64::NEG_INFINITY, f64::max);
            prop_assert!((b.gamma[t][st] - best).abs() < 1e-10);
        }
    }

    #[test]
    fn online_filter_equals_offline((m, s) in tiny_case()) {
        let off = m.filter(&s).unwrap();
        let mut on = m.online();
        for (t, frame) in s.frames().enumerate() {
            let belief = on.update(frame).unwrap().to_vec();
            for j in 0..m.n_states() {
                prop_assert_eq!(belief[j], off.filtered[(t, j)]);
            }
            // d-step prediction equals the belief pushed through A^d.
            let p2 = on.predict(2);
            let mut manual = belief.clone();
            for _ in 0..2 {
                manual = (0..m.n_states()).map(|j| (0..m.n_states()).map(|i| manual[i] * m.transitions()[(i, j)]).sum()).collect();
            }
            for j in 0..m.n_states() {
                prop_assert!((p2[j] - manual[j]).abs() < 1e-14);
            }
        }
        prop_assert!((on.log_likelihood() - off.log_likelihood).abs() < 1e-12);
    }

    #[test]
    fn batched_equals_single((m, seqs) in (1usize..=4, 1usize..=3).prop_flat_map(|(k, f)| {
        (model(k, f), prop::collection::vec((1usize..=5).prop_flat_map(move |t| sequence(t, f)), 1..=150))
    })) {
        let batched = m.log_likelihoods(&seqs, Par::Seq).unwrap();
        for (s, &ll) in seqs.iter().zip(&batched) {
            let single = reference::log_forward(&m, s).1;
            prop_assert!((ll - single).abs() < 1e-10 * single.abs().max(1.0));
        }
        let two = m.log_likelihoods(&seqs, Par::rayon(2)).unwrap();
        prop_assert_eq!(batched, two);
    }
}
