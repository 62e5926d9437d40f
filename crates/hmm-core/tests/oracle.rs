//! Properties against exact enumeration and between the engines.
#![allow(clippy::needless_range_loop)]

use crate::common;

use common::*;
use hmm_core::{BernoulliHmm, HmmError, Mat, Par, Sequence, reference};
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

    /// The exact log-space reference itself (the engines' fallback and the
    /// other tests' oracle) against enumeration: posterior, filter, Viterbi.
    #[test]
    fn the_reference_matches_enumeration((m, s) in tiny_case()) {
        let b = brute(&m, &s);
        let (gamma, xi, ll) = reference::posterior(&m, &s);
        prop_assert!((ll - b.loglik).abs() < 1e-10, "{} vs {}", ll, b.loglik);
        prop_assert!(max_abs_diff(&gamma, &b.gamma) < 1e-10);
        prop_assert!(max_abs_diff(&xi, &b.xi) < 1e-10);
        let (filtered, fl) = reference::filtered(&m, &s);
        prop_assert!((fl - b.loglik).abs() < 1e-10);
        for t in 0..s.len() {
            let prefix = Sequence::new(s.n_features(), s.as_slice()[..(t + 1) * s.n_features()].to_vec()).unwrap();
            let bp = brute(&m, &prefix);
            for j in 0..m.n_states() {
                prop_assert!((filtered[(t, j)] - bp.gamma[t][j]).abs() < 1e-10);
            }
        }
        let (path, score) = reference::viterbi(&m, &s);
        prop_assert!((score - b.best_logp).abs() < 1e-10);
        prop_assert!((path_logp(&m, &s, &path) - b.best_logp).abs() < 1e-10);
        let lb = reference::log_emissions(&m, &s);
        let e = m.emission();
        for t in 0..s.len() {
            for j in 0..m.n_states() {
                let p: f64 = s.frame(t).iter().enumerate().map(|(f, &y)| if y == 1 { e[(j, f)] } else { 1.0 - e[(j, f)] }).product();
                prop_assert!((lb[(t, j)] - p.ln()).abs() < 1e-12);
            }
        }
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

    /// The vectorised Viterbi gives the reference's path and score to the
    /// bit, on models full of exact ties (probabilities from a few
    /// fractions, zeros included) and of up to 20 states.
    #[test]
    fn viterbi_equals_the_reference_with_ties((m, seqs) in (1usize..=20, 1usize..=3).prop_flat_map(|(k, f)| {
        let row = move || prop::collection::vec(0u8..=2, k).prop_map(|c| {
            let total: u32 = c.iter().map(|&v| u32::from(v)).sum();
            if total == 0 { (0..c.len()).map(|j| if j == 0 { 1.0 } else { 0.0 }).collect::<Vec<f64>>() } else { c.iter().map(|&v| f64::from(v) / f64::from(total)).collect() }
        });
        let em = prop::collection::vec(prop::collection::vec(prop::sample::select(vec![0.0, 0.5, 1.0, 0.25]), f), k);
        let model = (row(), prop::collection::vec(row(), k), em)
            .prop_map(|(s, t, e)| BernoulliHmm::from_rows(&s, &t, &e).unwrap());
        (model, prop::collection::vec((1usize..=8).prop_flat_map(move |t| sequence(t, f)), 1..=20))
    })) {
        let all = m.viterbi_paths(&seqs, Par::Seq);
        let mut first_impossible = None;
        for (i, s) in seqs.iter().enumerate() {
            let (path, score) = reference::viterbi(&m, s);
            match m.viterbi(s) {
                Ok(v) => {
                    prop_assert_eq!(v.log_probability.to_bits(), score.to_bits());
                    prop_assert_eq!(&v.states, &path);
                }
                Err(e) => {
                    prop_assert_eq!(score, f64::NEG_INFINITY);
                    prop_assert_eq!(e, HmmError::ImpossibleSequence { sequence: 0 });
                    first_impossible.get_or_insert(i);
                }
            }
        }
        match (all, first_impossible) {
            (Ok(v), None) => prop_assert_eq!(v.len(), seqs.len()),
            (Err(e), Some(i)) => prop_assert_eq!(e, HmmError::ImpossibleSequence { sequence: i }),
            (r, i) => prop_assert!(false, "viterbi_paths gave {:?}, first impossible {:?}", r.map(|v| v.len()), i),
        }
    }

    #[test]
    fn posterior_decode_takes_the_argmax((m, s) in tiny_case()) {
        let b = brute(&m, &s);
        let d = m.posterior_decode(&s).unwrap();
        prop_assert_eq!(d.len(), s.len());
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

    #[test]
    fn every_batch_api_equals_its_single_form((m, seqs) in (1usize..=4, 1usize..=3).prop_flat_map(|(k, f)| {
        (model(k, f), prop::collection::vec((1usize..=5).prop_flat_map(move |t| sequence(t, f)), 1..=100))
    })) {
        let close = |a: &Mat<f64>, b: &Mat<f64>| {
            a.nrows() == b.nrows() && a.ncols() == b.ncols()
                && (0..a.nrows()).all(|i| (0..a.ncols()).all(|j| (a[(i, j)] - b[(i, j)]).abs() < 1e-12))
        };
        let filters = m.filters(&seqs, Par::Seq).unwrap();
        let posts = m.posteriors(&seqs, Par::Seq).unwrap();
        let paths = m.viterbi_paths(&seqs, Par::Seq).unwrap();
        let decodes = m.posterior_decodes(&seqs, Par::Seq).unwrap();
        prop_assert_eq!(filters.len(), seqs.len());
        for (i, s) in seqs.iter().enumerate() {
            let f = m.filter(s).unwrap();
            prop_assert!(close(&filters[i].filtered, &f.filtered), "filtered marginals of sequence {}", i);
            prop_assert!((filters[i].log_likelihood - f.log_likelihood).abs() < 1e-10 * f.log_likelihood.abs().max(1.0));
            let p = m.posterior(s).unwrap();
            prop_assert!(close(&posts[i].smoothed, &p.smoothed), "smoothed marginals of sequence {}", i);
            prop_assert!(close(&posts[i].expected_transitions, &p.expected_transitions));
            prop_assert_eq!(&paths[i], &m.viterbi(s).unwrap());
            // The same batch arithmetic as `posteriors`, so the same argmax.
            let want: Vec<usize> = (0..s.len())
                .map(|t| (0..m.n_states()).fold(0, |b, j| if posts[i].smoothed[(t, j)] > posts[i].smoothed[(t, b)] { j } else { b }))
                .collect();
            prop_assert_eq!(&decodes[i], &want);
        }
        prop_assert_eq!(filters, m.filters(&seqs, Par::rayon(2)).unwrap());
        prop_assert_eq!(posts, m.posteriors(&seqs, Par::rayon(2)).unwrap());
        prop_assert_eq!(paths, m.viterbi_paths(&seqs, Par::rayon(2)).unwrap());
        prop_assert_eq!(decodes, m.posterior_decodes(&seqs, Par::rayon(2)).unwrap());
    }
}

proptest! {
    #![proptest_config(config(200))]

    /// Padding is exact: in a batch of two, a sequence gets the same bits
    /// whether its partner is as long as it or up to four frames longer
    /// (the two batches have the same shape, so the same products run).
    #[test]
    fn padding_leaves_a_row_its_bits((m, a, b, c) in (1usize..=4, 1usize..=3, 1usize..=6, 0usize..=4).prop_flat_map(|(k, f, t, extra)| {
        (model(k, f), sequence(t, f), sequence(t + extra, f), sequence(t, f))
    })) {
        let padded = m.posteriors(&[a.clone(), b], Par::Seq).unwrap();
        let equal = m.posteriors(&[a.clone(), c], Par::Seq).unwrap();
        prop_assert_eq!(&padded[0], &equal[0]);
        let padded = m.filters(&[a.clone(), padded_partner(&a)], Par::Seq).unwrap();
        let equal = m.filters(&[a.clone(), a.clone()], Par::Seq).unwrap();
        prop_assert_eq!(&padded[0], &equal[0]);
    }

    /// Sequences of different lengths share padded batches; each gets what
    /// it gets alone (to rounding: faer picks its product kernels by the
    /// batch's shape), and EM's statistics leave the padding out (one EM
    /// step on the batch equals the step computed from each sequence's own
    /// posterior).
    #[test]
    fn padded_rows_get_the_bits_they_get_alone((m, seqs) in (1usize..=4, 1usize..=3).prop_flat_map(|(k, f)| {
        (model(k, f), prop::collection::vec((1usize..=9).prop_flat_map(move |t| sequence(t, f)), 2..=40))
    })) {
        let lls = m.log_likelihoods(&seqs, Par::Seq).unwrap();
        let filters = m.filters(&seqs, Par::Seq).unwrap();
        let posts = m.posteriors(&seqs, Par::Seq).unwrap();
        let close = |a: &Mat<f64>, b: &Mat<f64>| {
            a.nrows() == b.nrows() && a.ncols() == b.ncols()
                && (0..a.nrows()).all(|i| (0..a.ncols()).all(|j| (a[(i, j)] - b[(i, j)]).abs() < 1e-12))
        };
        for (i, s) in seqs.iter().enumerate() {
            let ll = m.log_likelihood(s).unwrap();
            prop_assert!((lls[i] - ll).abs() < 1e-12 * ll.abs().max(1.0));
            let f = m.filter(s).unwrap();
            prop_assert!(close(&filters[i].filtered, &f.filtered), "filtered marginals of sequence {}", i);
            prop_assert!((filters[i].log_likelihood - ll).abs() < 1e-12 * ll.abs().max(1.0));
            let p = m.posterior(s).unwrap();
            prop_assert!(close(&posts[i].smoothed, &p.smoothed), "smoothed marginals of sequence {}", i);
            prop_assert!(close(&posts[i].expected_transitions, &p.expected_transitions));
        }
        let cfg = hmm_core::FitConfig::new(m.n_states()).with_emission_floor(0.0).with_pseudocounts(0.0, 0.0, 0.0);
        let step = hmm_core::em_step(&m, &seqs, &cfg).unwrap();
        let (k, f) = (m.n_states(), m.n_features());
        let (mut start, mut trans, mut occ, mut ones) = (vec![0.0; k], vec![vec![0.0; k]; k], vec![0.0; k], vec![vec![0.0; f]; k]);
        let mut ll = 0.0;
        for (s, p) in seqs.iter().zip(&posts) {
            ll += p.log_likelihood;
            for j in 0..k {
                start[j] += p.smoothed[(0, j)];
                for t in 0..s.len() {
                    occ[j] += p.smoothed[(t, j)];
                    for (ff, &y) in s.frame(t).iter().enumerate() {
                        ones[j][ff] += p.smoothed[(t, j)] * f64::from(y);
                    }
                }
                for jj in 0..k {
                    trans[j][jj] += p.expected_transitions[(j, jj)];
                }
            }
        }
        prop_assert!((step.log_likelihood - ll).abs() < 1e-10 * ll.abs().max(1.0));
        let n = seqs.len() as f64;
        for j in 0..k {
            prop_assert!((step.model.start()[j] - start[j] / n).abs() < 1e-9);
            for ff in 0..f {
                if occ[j] > 1e-6 {
                    prop_assert!((step.model.emission()[(j, ff)] - ones[j][ff] / occ[j]).abs() < 1e-8);
                }
            }
            let out: f64 = trans[j].iter().sum();
            for jj in 0..k {
                if out > 1e-6 {
                    prop_assert!((step.model.transitions()[(j, jj)] - trans[j][jj] / out).abs() < 1e-8);
                }
            }
        }
    }
}

/// `s` with four more frames of zeros.
fn padded_partner(s: &Sequence) -> Sequence {
    let mut frames: Vec<u8> = s.frames().flatten().copied().collect();
    frames.extend(std::iter::repeat_n(0, 4 * s.n_features()));
    Sequence::new(s.n_features(), frames).unwrap()
}

/// The batch APIs name the first impossible sequence and the first of the
/// wrong width, and take an empty list.
/// `ln sum exp` by hand: empty and all `-inf` give `-inf`, `-inf` terms add
/// nothing, and large values do not overflow.
#[test]
fn log_sum_exp_by_hand() {
    let inf = f64::NEG_INFINITY;
    assert_eq!(reference::log_sum_exp(&[]), inf);
    assert_eq!(reference::log_sum_exp(&[inf, inf]), inf);
    assert_eq!(reference::log_sum_exp(&[inf, 0.5, inf]), 0.5);
    assert!((reference::log_sum_exp(&[1f64.ln(), 3f64.ln()]) - 4f64.ln()).abs() < 1e-15);
    assert!((reference::log_sum_exp(&[1000.0, 1000.0]) - (1000.0 + 2f64.ln())).abs() < 1e-12);
    assert!((reference::log_sum_exp(&[-1000.0, -1001.0]) - (-1000.0 + (1.0 + (-1f64).exp()).ln())).abs() < 1e-12);
}

#[test]
fn batch_apis_name_the_impossible_sequence() {
    // State 0 for ever, always emitting 1: any frame with a 0 is impossible.
    let m = BernoulliHmm::from_rows(&[1.0, 0.0], &[vec![1.0, 0.0], vec![0.0, 1.0]], &[vec![1.0], vec![0.0]]).unwrap();
    let ok = Sequence::from_rows(&[[1u8], [1]]).unwrap();
    let bad = Sequence::from_rows(&[[1u8], [0], [1]]).unwrap();
    let seqs = vec![ok.clone(), ok.clone(), bad, ok];
    let want = HmmError::ImpossibleSequence { sequence: 2 };
    for par in [Par::Seq, Par::rayon(2)] {
        assert_eq!(m.filters(&seqs, par).unwrap_err(), want);
        assert_eq!(m.posteriors(&seqs, par).unwrap_err(), want);
        assert_eq!(m.viterbi_paths(&seqs, par).unwrap_err(), want);
        assert_eq!(m.posterior_decodes(&seqs, par).unwrap_err(), want);
        assert_eq!(m.log_likelihoods(&seqs, par).unwrap()[2], f64::NEG_INFINITY);
        // A sequence of the wrong width is named before any work.
        let mut wide = seqs.clone();
        wide.insert(1, Sequence::from_rows(&[[1u8, 0]]).unwrap());
        let want = HmmError::FeatureMismatch { sequence: 1, expected: 1, found: 2 };
        assert_eq!(m.filters(&wide, par).unwrap_err(), want);
        assert_eq!(m.posteriors(&wide, par).unwrap_err(), want);
        assert_eq!(m.viterbi_paths(&wide, par).unwrap_err(), want);
        assert_eq!(m.posterior_decodes(&wide, par).unwrap_err(), want);
        assert_eq!(m.log_likelihoods(&wide, par).unwrap_err(), want);
        // No sequences: empty answers, no error.
        assert!(m.filters(&[], par).unwrap().is_empty());
        assert!(m.posteriors(&[], par).unwrap().is_empty());
        assert!(m.viterbi_paths(&[], par).unwrap().is_empty());
        assert!(m.posterior_decodes(&[], par).unwrap().is_empty());
        assert!(m.log_likelihoods(&[], par).unwrap().is_empty());
    }
}
