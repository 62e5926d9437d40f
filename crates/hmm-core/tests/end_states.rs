//! End states of the sparse model ([`SparseHmm::with_end_group`]) against
//! brute force: every path of emitting states (none an end state) for the
//! frames, every silent route between two frames, and every route from the
//! last frame's state into an end state, each weighed by its edges and the
//! frames' emissions; by the scaled engine, the log-space reference, the
//! filters (offline and online) and EM. And one model by hand.
#![allow(clippy::needless_range_loop)]

use crate::common::*;
use crate::silent::{paths, posterior_and_viterbi_as, silent_model};
use hmm_core::sparse::{SparseFitConfig, SparseLearn, TransitionLearning};
use hmm_core::{HmmError, Mat, Sequence, SparseHmm, sparse};
use proptest::prelude::*;

/// A random model with silent states whose last emitting state's group is
/// the end group, and a sequence.
fn ended() -> impl Strategy<Value = (SparseHmm, Sequence)> {
    (2usize..=3, 0usize..=2, 1usize..=2, 1usize..=4).prop_flat_map(|(e, s, f, t)| {
        let end = move |m: SparseHmm| {
            let g = m.emission_group(e - 1).unwrap();
            m.with_end_group(g).unwrap()
        };
        (silent_model(e, s, f).prop_map(end), sequence(t, f))
    })
}

struct Enumerated {
    total: f64,
    gamma: Vec<Vec<f64>>,
    xi: Vec<f64>,
    best: f64,
    /// `P(H_t = j, y_0..t)` over the paths of no end state so far.
    prefix: Vec<Vec<f64>>,
}

fn enumerate(m: &SparseHmm, s: &Sequence) -> Enumerated {
    let (e_n, t_len) = (m.n_emitting(), s.len());
    let end = m.end_group().unwrap();
    let is_end = |st: usize| m.emission_group(st) == Some(end);
    let emit = |st: usize, t: usize| -> f64 {
        if is_end(st) {
            return 0.0;
        }
        let g = m.emission_group(st).unwrap();
        let p = m.probabilities().unwrap();
        s.frame(t).iter().enumerate().map(|(f, &y)| if y == 1 { p[(g, f)] } else { 1.0 - p[(g, f)] }).product()
    };
    let prob = m.transition_values();
    let links: Vec<Vec<Vec<Vec<usize>>>> = (0..e_n).map(|i| (0..e_n).map(|j| paths(m, i, j)).collect()).collect();
    let (mut total, mut best) = (0.0, 0.0f64);
    let mut gamma = vec![vec![0.0; e_n]; t_len];
    let mut prefix = vec![vec![0.0; e_n]; t_len];
    let mut xi = vec![0.0; m.n_edges()];
    for code in 0..e_n.pow(t_len as u32 + 1) {
        // The frames' states, then the end state entered after them.
        let mut path = vec![0; t_len + 1];
        let mut c = code;
        for st in path.iter_mut().rev() {
            *st = c % e_n;
            c /= e_n;
        }
        if !is_end(path[t_len]) {
            continue;
        }
        let mut partial: Vec<(f64, Vec<usize>)> = vec![(m.start()[path[0]] * emit(path[0], 0), vec![])];
        for t in 1..=t_len {
            let mut next = Vec::new();
            for (p, used) in &partial {
                for route in &links[path[t - 1]][path[t]] {
                    let q: f64 = route.iter().map(|&e| prob[e]).product();
                    let mut u = used.clone();
                    u.extend(route);
                    next.push((p * q * if t < t_len { emit(path[t], t) } else { 1.0 }, u));
                }
            }
            partial = next;
        }
        for (p, used) in &partial {
            total += p;
            for t in 0..t_len {
                gamma[t][path[t]] += p;
            }
            for &e in used {
                xi[e] += p;
            }
            best = best.max(*p);
        }
    }
    // The filters' joint masses: prefixes only (the end not reached yet).
    for t in 0..t_len {
        for code in 0..e_n.pow(t as u32 + 1) {
            let mut path = vec![0; t + 1];
            let mut c = code;
            for st in path.iter_mut().rev() {
                *st = c % e_n;
                c /= e_n;
            }
            let mut p = m.start()[path[0]] * emit(path[0], 0);
            for u in 1..=t {
                let q: f64 =
                    links[path[u - 1]][path[u]].iter().map(|r| r.iter().map(|&e| prob[e]).product::<f64>()).sum();
                p *= q * emit(path[u], u);
            }
            prefix[t][path[t]] += p;
        }
    }
    if total > 0.0 {
        gamma.iter_mut().flatten().for_each(|v| *v /= total);
        xi.iter_mut().for_each(|v| *v /= total);
    }
    Enumerated { total, gamma, xi, best: best.ln(), prefix }
}

proptest! {
    #![proptest_config(config(300))]

    /// Likelihood, posterior, expected edge counts (the routes into the end
    /// states included) and Viterbi against enumeration, by the scaled
    /// engine and by the log-space reference; the filters (offline and
    /// online) are the prefixes' marginals, with no mass on an end state.
    #[test]
    fn end_states_are_exact((m, s) in ended()) {
        let b = enumerate(&m, &s);
        let e_n = m.n_emitting();
        let ll = m.log_likelihood(&s).unwrap();
        prop_assert!((ll - b.total.ln()).abs() < 1e-10 || (b.total == 0.0 && ll == f64::NEG_INFINITY), "{ll} vs {}", b.total.ln());
        prop_assert!((sparse::reference::log_forward(&m, &s).1 - ll).abs() < 1e-10 || b.total == 0.0);
        if b.total == 0.0 {
            let impossible = matches!(m.posterior(&s), Err(HmmError::ImpossibleSequence { .. }));
            prop_assert!(impossible);
            return Ok(());
        }
        posterior_and_viterbi_as(&m, &s, &b.gamma, &b.xi, b.best)?;
        let v = m.viterbi(&s).unwrap();
        prop_assert!(v.states.iter().all(|&j| m.emission_group(j) != m.end_group()));
        let f = m.filter(&s).unwrap().filtered;
        let mut online = m.online();
        for t in 0..s.len() {
            let z: f64 = b.prefix[t].iter().sum();
            let row = online.update(s.frame(t)).unwrap().to_vec();
            for j in 0..m.n_states() {
                let want = if j < e_n { b.prefix[t][j] / z } else { 0.0 };
                prop_assert!((f[(t, j)] - want).abs() < 1e-10, "filter {t} {j}: {} vs {want}", f[(t, j)]);
                prop_assert!((row[j] - want).abs() < 1e-10, "online {t} {j}");
            }
        }
    }
}

/// By hand: state 0 emits one feature (P(1) = 0.8) and goes on or ends,
/// 1/2 each; state 1 is the end state. Two frames `1, 1` end in it with
/// probability `0.8 * 1/2 * 0.8 * 1/2 = 0.16`; each frame is state 0's,
/// the edge into the end is passed once and the self-loop once. EM with
/// learned transitions keeps them (the counts are 1 and 1), and on three
/// frames learns 2/3 for the self-loop (two passages, one end); a dense
/// model has no end states.
#[test]
fn end_states_by_hand() {
    let m = SparseHmm::new(
        vec![1.0, 0.0],
        vec![vec![(0, 0.5), (1, 0.5)], vec![(1, 1.0)]],
        vec![0, 1],
        Mat::from_fn(2, 1, |g, _| [0.8, 0.3][g]),
    )
    .unwrap();
    let ended = m.clone().with_end_group(1).unwrap();
    assert_eq!(ended.end_group(), Some(1));
    let two = Sequence::from_rows(&[[1u8], [1]]).unwrap();
    assert!((ended.log_likelihood(&two).unwrap() - 0.16f64.ln()).abs() < 1e-14);
    // Read as open, the second frame may be the end state's too.
    assert!((m.log_likelihood(&two).unwrap() - (0.8 * (0.5 * 0.8 + 0.5 * 0.3f64)).ln()).abs() < 1e-14);
    let p = ended.posterior(&two).unwrap();
    assert_eq!((p.smoothed[(1, 0)], p.smoothed[(1, 1)]), (1.0, 0.0));
    assert!((p.expected_transitions[0] - 1.0).abs() < 1e-14 && (p.expected_transitions[1] - 1.0).abs() < 1e-14);
    assert_eq!(ended.viterbi(&two).unwrap().states, vec![0, 0]);
    let three = Sequence::from_rows(&[[1u8], [0], [1]]).unwrap();
    let cfg = SparseFitConfig::new().with_max_iterations(1).with_learn(SparseLearn {
        start: false,
        transitions: TransitionLearning::Free,
        emission: false,
    });
    let fit = ended.fit(&[three], &cfg).unwrap();
    assert!((fit.model.transition(0, 0) - 2.0 / 3.0).abs() < 1e-12, "{}", fit.model.transition(0, 0));
    assert!(fit.empty_groups.is_empty());
    assert!(matches!(ended.to_dense(), Err(HmmError::InvalidOption { option: "end_group", .. })));
    assert!(matches!(m.clone().with_end_group(2), Err(HmmError::InvalidOption { option: "end_group", .. })));
}

proptest! {
    #![proptest_config(config(40))]

    /// With end states a sequence's likelihood and posterior are the same
    /// bits alone as in a batch of other lengths, and EM gives the same
    /// bits on any number of threads.
    #[test]
    fn end_states_keep_the_bits((m, seqs) in (2usize..=3, 0usize..=2).prop_flat_map(|(e, s)| {
        let end = move |m: SparseHmm| {
            let g = m.emission_group(e - 1).unwrap();
            m.with_end_group(g).unwrap()
        };
        (silent_model(e, s, 2).prop_map(end), prop::collection::vec((1usize..=6).prop_flat_map(|t| sequence(t, 2)), 2..8))
    })) {
        let together = m.log_likelihoods(&seqs, hmm_core::Par::Seq).unwrap();
        for (s, ll) in seqs.iter().zip(&together) {
            prop_assert_eq!(m.log_likelihood(s).unwrap().to_bits(), ll.to_bits());
        }
        let possible: Vec<Sequence> = seqs.iter().zip(&together).filter(|(_, ll)| ll.is_finite()).map(|(s, _)| s.clone()).collect();
        if possible.is_empty() {
            return Ok(());
        }
        let cfg = SparseFitConfig::new().with_max_iterations(3);
        let one = m.fit(&possible, &cfg).unwrap();
        let two = m.fit(&possible, &cfg.clone().with_parallelism(hmm_core::Par::rayon(2))).unwrap();
        prop_assert_eq!(one.model.transition_values(), two.model.transition_values());
        prop_assert_eq!(one.trace, two.trace);
    }
}
