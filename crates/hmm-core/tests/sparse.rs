//! The sparse, tied model against brute-force enumeration, against the
//! dense engine (the same model made dense), and its EM against statistics
//! pooled by hand from the dense engine's posteriors.
#![allow(clippy::needless_range_loop)]

mod common;

use common::*;
use hmm_core::sparse::{EmissionInit, SparseFitConfig, SparseLearn, TiedEdge, TransitionLearning};
use hmm_core::{HmmError, Mat, Par, Sequence, SparseHmm, reference, sparse};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A random sparse model: every row a random non-empty set of edges (some
/// of probability 0 when `zeros`), `G <= K` groups, emissions from `values`.
fn sparse_model(k: usize, f: usize, zeros: bool, values: Vec<f64>) -> impl Strategy<Value = SparseHmm> {
    let weight = if zeros { prop::sample::select(vec![0u8, 1, 2, 3]).boxed() } else { (1u8..=9).boxed() };
    let row = move || {
        prop::collection::vec((any::<bool>(), weight.clone()), k).prop_map(move |v| {
            let mut edges: Vec<(usize, u8)> =
                v.iter().enumerate().filter(|(_, (on, _))| *on).map(|(j, &(_, w))| (j, w)).collect();
            if edges.is_empty() {
                edges.push((v.iter().map(|x| x.1 as usize).sum::<usize>() % v.len(), 1));
            }
            if edges.iter().all(|&(_, w)| w == 0) {
                edges[0].1 = 1;
            }
            let total: f64 = edges.iter().map(|&(_, w)| f64::from(w)).sum();
            edges.into_iter().map(|(j, w)| (j, f64::from(w) / total)).collect::<Vec<_>>()
        })
    };
    let start = prop::collection::vec(0u8..=3, k).prop_map(|v| {
        let total: u32 = v.iter().map(|&x| u32::from(x)).sum();
        if total == 0 {
            (0..v.len()).map(|j| if j == 0 { 1.0 } else { 0.0 }).collect::<Vec<f64>>()
        } else {
            v.iter().map(|&x| f64::from(x) / f64::from(total)).collect()
        }
    });
    (1usize..=k).prop_flat_map(move |g| {
        (
            start.clone(),
            prop::collection::vec(row(), k),
            prop::collection::vec(0..g, k),
            prop::collection::vec(prop::collection::vec(prop::sample::select(values.clone()), f), g),
        )
            .prop_map(move |(s, t, groups, e)| {
                let e = Mat::from_fn(e.len(), f, |i, j| e[i][j]);
                SparseHmm::new(s, t, groups, e).unwrap()
            })
    })
}

/// Strictly positive emissions, for comparisons with enumeration.
fn tiny_sparse() -> impl Strategy<Value = (SparseHmm, Sequence)> {
    (1usize..=4, 1usize..=3, 1usize..=6)
        .prop_flat_map(|(k, f, t)| (sparse_model(k, f, true, vec![0.1, 0.3, 0.5, 0.8, 0.95]), sequence(t, f)))
}

fn close(a: &Mat<f64>, b: &Mat<f64>, tol: f64) -> bool {
    a.nrows() == b.nrows()
        && a.ncols() == b.ncols()
        && (0..a.nrows()).all(|i| (0..a.ncols()).all(|j| (a[(i, j)] - b[(i, j)]).abs() <= tol))
}

/// The dense expected-transition matrix of a sparse posterior.
fn xi_dense(m: &SparseHmm, xi: &[f64]) -> Mat<f64> {
    let k = m.n_states();
    let mut out = Mat::zeros(k, k);
    for (e, (i, j)) in m.edge_list().enumerate() {
        out[(i, j)] = xi[e];
    }
    out
}

proptest! {
    #![proptest_config(config(300))]

    #[test]
    fn matches_enumeration((m, s) in tiny_sparse()) {
        let dense = m.to_dense().unwrap();
        let b = brute(&dense, &s);
        let ll = m.log_likelihood(&s).unwrap();
        if b.loglik == f64::NEG_INFINITY {
            prop_assert_eq!(ll, f64::NEG_INFINITY);
            prop_assert_eq!(m.posterior(&s).unwrap_err(), HmmError::ImpossibleSequence { sequence: 0 });
            prop_assert_eq!(m.viterbi(&s).unwrap_err(), HmmError::ImpossibleSequence { sequence: 0 });
            return Ok(());
        }
        prop_assert!((ll - b.loglik).abs() < 1e-10, "{} vs {}", ll, b.loglik);
        let p = m.posterior(&s).unwrap();
        prop_assert!((p.log_likelihood - b.loglik).abs() < 1e-10);
        prop_assert!(max_abs_diff(&p.smoothed, &b.gamma) < 1e-10);
        prop_assert!(max_abs_diff(&xi_dense(&m, &p.expected_transitions), &b.xi) < 1e-10);
        prop_assert!((p.expected_transitions.iter().sum::<f64>() - (s.len() as f64 - 1.0)).abs() < 1e-9);
        // The log-space reference agrees too.
        let (g, xi, rl) = sparse::reference::posterior(&m, &s);
        prop_assert!((rl - b.loglik).abs() < 1e-10);
        prop_assert!(max_abs_diff(&g, &b.gamma) < 1e-10);
        prop_assert!(max_abs_diff(&xi_dense(&m, &xi), &b.xi) < 1e-10);
        // Filtered marginals are the smoothed ones of each prefix.
        let fl = m.filter(&s).unwrap();
        for t in 0..s.len() {
            let prefix = Sequence::new(s.n_features(), s.as_slice()[..(t + 1) * s.n_features()].to_vec()).unwrap();
            let bp = brute(&dense, &prefix);
            for j in 0..m.n_states() {
                prop_assert!((fl.filtered[(t, j)] - bp.gamma[t][j]).abs() < 1e-10);
            }
        }
        let v = m.viterbi(&s).unwrap();
        prop_assert!((v.log_probability - b.best_logp).abs() < 1e-10);
        prop_assert!((path_logp(&dense, &s, &v.states) - b.best_logp).abs() < 1e-10);
    }

    /// Up to 30 states, probabilities from a few fractions (exact ties,
    /// zero edges, emissions of exactly 0 and 1, impossible sequences):
    /// everything equals the dense engine on the same model, Viterbi paths
    /// and scores to the bit.
    #[test]
    fn equals_the_dense_engine((m, seqs) in (1usize..=30, 1usize..=4).prop_flat_map(|(k, f)| {
        (sparse_model(k, f, true, vec![0.0, 0.25, 0.5, 1.0]),
         prop::collection::vec((1usize..=8).prop_flat_map(move |t| sequence(t, f)), 1..=12))
    })) {
        let dense = m.to_dense().unwrap();
        for s in &seqs {
            let (ll_d, ll_s) = (dense.log_likelihood(s).unwrap(), m.log_likelihood(s).unwrap());
            prop_assert!(ll_d == ll_s || (ll_d - ll_s).abs() < 1e-10 * ll_d.abs().max(1.0), "{} vs {}", ll_d, ll_s);
            match (dense.posterior(s), m.posterior(s)) {
                (Ok(pd), Ok(ps)) => {
                    prop_assert!(close(&pd.smoothed, &ps.smoothed, 1e-10));
                    prop_assert!(close(&pd.expected_transitions, &xi_dense(&m, &ps.expected_transitions), 1e-10));
                    let fd = dense.filter(s).unwrap();
                    let fs = m.filter(s).unwrap();
                    prop_assert!(close(&fd.filtered, &fs.filtered, 1e-10));
                }
                (Err(a), Err(b)) => prop_assert_eq!(a, b),
                (a, b) => prop_assert!(false, "dense {:?} sparse {:?}", a.map(|p| p.log_likelihood), b.map(|p| p.log_likelihood)),
            }
            let (path, score) = reference::viterbi(&dense, s);
            match m.viterbi(s) {
                Ok(v) => {
                    prop_assert_eq!(v.log_probability.to_bits(), score.to_bits());
                    prop_assert_eq!(&v.states, &path);
                }
                Err(e) => {
                    prop_assert_eq!(score, f64::NEG_INFINITY);
                    prop_assert_eq!(e, HmmError::ImpossibleSequence { sequence: 0 });
                }
            }
        }
    }

    #[test]
    fn batch_apis_equal_single_forms_for_any_thread_count((m, seqs) in (1usize..=6, 1usize..=3).prop_flat_map(|(k, f)| {
        (sparse_model(k, f, false, vec![0.1, 0.4, 0.7, 0.9]),
         prop::collection::vec((1usize..=5).prop_flat_map(move |t| sequence(t, f)), 1..=100))
    })) {
        let lls = m.log_likelihoods(&seqs, Par::Seq).unwrap();
        let filters = m.filters(&seqs, Par::Seq).unwrap();
        let posts = m.posteriors(&seqs, Par::Seq).unwrap();
        let paths = m.viterbi_paths(&seqs, Par::Seq).unwrap();
        for (i, s) in seqs.iter().enumerate() {
            let p = m.posterior(s).unwrap();
            // A lane computes the same bits in any batch.
            prop_assert_eq!(&posts[i], &p);
            prop_assert_eq!(&filters[i], &m.filter(s).unwrap());
            prop_assert_eq!(lls[i], m.log_likelihood(s).unwrap());
            prop_assert_eq!(&paths[i], &m.viterbi(s).unwrap());
        }
        prop_assert_eq!(lls, m.log_likelihoods(&seqs, Par::rayon(2)).unwrap());
        prop_assert_eq!(filters, m.filters(&seqs, Par::rayon(2)).unwrap());
        prop_assert_eq!(posts, m.posteriors(&seqs, Par::rayon(2)).unwrap());
        prop_assert_eq!(paths, m.viterbi_paths(&seqs, Par::rayon(2)).unwrap());
    }

    #[test]
    fn online_filter_equals_offline((m, s) in tiny_sparse()) {
        let Ok(off) = m.filter(&s) else { return Ok(()) };
        let mut on = m.online();
        for (t, frame) in s.frames().enumerate() {
            let belief = on.update(frame).unwrap().to_vec();
            for j in 0..m.n_states() {
                prop_assert_eq!(belief[j].to_bits(), off.filtered[(t, j)].to_bits());
            }
            let p2 = on.predict(2);
            let mut manual = belief.clone();
            for _ in 0..2 {
                manual = (0..m.n_states()).map(|j| (0..m.n_states()).map(|i| manual[i] * m.transition(i, j)).sum()).collect();
            }
            for j in 0..m.n_states() {
                prop_assert!((p2[j] - manual[j]).abs() < 1e-14);
            }
        }
        prop_assert!((on.log_likelihood() - off.log_likelihood).abs() < 1e-12);
        on.reset();
        prop_assert_eq!(on.steps(), 0);
        prop_assert_eq!(on.belief(), m.start());
    }

    /// One EM step of the tied model equals statistics pooled by hand from
    /// the dense engine's posteriors: emission rows per group, transitions
    /// per edge (free), one self-transition per stay group (tied), start.
    #[test]
    fn em_step_pools_the_dense_statistics((m, seqs, stay) in (2usize..=6, 1usize..=3).prop_flat_map(|(k, f)| {
        (sparse_model(k, f, false, vec![0.1, 0.4, 0.7, 0.9]),
         prop::collection::vec((1usize..=6).prop_flat_map(move |t| sequence(t, f)), 1..=40),
         prop::collection::vec(prop::option::of(0usize..2), k))
    })) {
        let dense = m.to_dense().unwrap();
        let posts = dense.posteriors(&seqs, Par::Seq).unwrap();
        let (k, g_n, f) = (m.n_states(), m.n_groups(), m.n_features());
        let mut occ = vec![0.0; g_n];
        let mut ones = vec![vec![0.0; f]; g_n];
        let mut xi = Mat::<f64>::zeros(k, k);
        let mut start = vec![0.0; k];
        for (p, s) in posts.iter().zip(&seqs) {
            xi += &p.expected_transitions;
            for t in 0..s.len() {
                for j in 0..k {
                    let g = p.smoothed[(t, j)];
                    if t == 0 { start[j] += g; }
                    occ[m.group(j)] += g;
                    for ff in 0..f {
                        if s.frame(t)[ff] == 1 { ones[m.group(j)][ff] += g; }
                    }
                }
            }
        }
        let cfg = SparseFitConfig::new().with_emission_floor(0.0).with_parallelism(Par::Seq);
        let (ll, next) = m.em_step(&seqs, &cfg).unwrap();
        let want_ll: f64 = posts.iter().map(|p| p.log_likelihood).sum();
        prop_assert!((ll - want_ll).abs() < 1e-9 * want_ll.abs().max(1.0));
        for g in 0..g_n {
            for ff in 0..f {
                let want = if occ[g] > 0.0 { ones[g][ff] / occ[g] } else { m.emission()[(g, ff)] };
                prop_assert!((next.emission()[(g, ff)] - want).abs() < 1e-9, "group {} feature {}", g, ff);
            }
        }
        for j in 0..k {
            prop_assert!((next.start()[j] - start[j] / seqs.len() as f64).abs() < 1e-9);
        }
        for i in 0..k {
            let row: f64 = (0..k).map(|j| xi[(i, j)]).sum();
            for (j, p) in next.edges(i) {
                let want = if row > 1e-300 { xi[(i, j)] / row } else { m.transition(i, j) };
                prop_assert!((p - want).abs() < 1e-9, "edge {} -> {}", i, j);
            }
        }
        // Fixed transitions and start: unchanged, to the bit.
        let fixed = cfg.clone().with_learn(SparseLearn { start: false, transitions: TransitionLearning::Fixed, emission: true });
        let (_, same) = m.em_step(&seqs, &fixed).unwrap();
        prop_assert_eq!(same.transition_values(), m.transition_values());
        prop_assert_eq!(same.start(), m.start());
        // Tied self-transitions, where the structure allows them.
        let groups: Vec<Option<usize>> = (0..k)
            .map(|i| stay[i].filter(|_| m.edge_index(i, i).is_some() && m.edges(i).len() > 1 && m.transition(i, i) < 1.0))
            .collect();
        let tied = cfg.with_learn(SparseLearn { start: true, transitions: TransitionLearning::TiedStay { groups: groups.clone() }, emission: true });
        let tied_cfg = tied.clone();
        let (_, next) = m.em_step(&seqs, &tied).unwrap();
        for g in 0..2 {
            let members: Vec<usize> = (0..k).filter(|&i| groups[i] == Some(g)).collect();
            let stay: f64 = members.iter().map(|&i| xi[(i, i)]).sum();
            let out: f64 = members.iter().map(|&i| (0..k).map(|j| xi[(i, j)]).sum::<f64>()).sum();
            for &i in &members {
                let rho = if out > 1e-300 { stay / out } else { m.transition(i, i) };
                prop_assert!((next.transition(i, i) - rho).abs() < 1e-9, "stay of {} in group {}", i, g);
                let other = 1.0 - m.transition(i, i);
                for (j, p) in next.edges(i) {
                    if j != i && out > 1e-300 {
                        prop_assert!((p - (1.0 - rho) * m.transition(i, j) / other).abs() < 1e-9);
                    }
                }
            }
        }
        for i in (0..k).filter(|&i| groups[i].is_none()) {
            for (j, p) in next.edges(i) {
                prop_assert_eq!(p, m.transition(i, j));
            }
        }
        // Tied edges to any destination: each state's last edge.
        let last = |i: usize| m.edges(i).last().map(|(j, _)| j).unwrap();
        let edges: Vec<Option<TiedEdge>> = (0..k)
            .map(|i| stay[i].filter(|_| m.edges(i).len() > 1 && m.transition(i, last(i)) < 1.0).map(|group| TiedEdge { group, to: last(i) }))
            .collect();
        let tied = tied_cfg.with_learn(SparseLearn { start: true, transitions: TransitionLearning::TiedEdges { edges: edges.clone() }, emission: true });
        let (_, next) = m.em_step(&seqs, &tied).unwrap();
        for g in 0..2 {
            let members: Vec<usize> = (0..k).filter(|&i| edges[i].is_some_and(|t| t.group == g)).collect();
            let kept: f64 = members.iter().map(|&i| xi[(i, last(i))]).sum();
            let out: f64 = members.iter().map(|&i| (0..k).map(|j| xi[(i, j)]).sum::<f64>()).sum();
            for &i in &members {
                let rho = if out > 1e-300 { kept / out } else { m.transition(i, last(i)) };
                prop_assert!((next.transition(i, last(i)) - rho).abs() < 1e-9, "tied edge of {} in group {}", i, g);
                let other = 1.0 - m.transition(i, last(i));
                for (j, p) in next.edges(i) {
                    if j != last(i) && out > 1e-300 {
                        prop_assert!((p - (1.0 - rho) * m.transition(i, j) / other).abs() < 1e-9);
                    }
                }
            }
        }
    }
}

/// A left-to-right model of `k` states that stay with probability `stay`,
/// states `2i` and `2i + 1` sharing group `i`, emissions that separate the
/// groups.
fn chain(k: usize, stay: f64, f: usize) -> SparseHmm {
    let mut start = vec![0.0; k];
    start[0] = 1.0;
    let rows = (0..k).map(|i| if i + 1 < k { vec![(i, stay), (i + 1, 1.0 - stay)] } else { vec![(i, 1.0)] }).collect();
    let g_n = k.div_ceil(2);
    let e = Mat::from_fn(g_n, f, |g, ff| 0.1 + 0.8 * ((3 * g + 5 * ff) % 7) as f64 / 6.0);
    SparseHmm::new(start, rows, (0..k).map(|i| i / 2).collect(), e).unwrap()
}

/// Long sequences with large likelihood ratios: the engine must agree with
/// the log-space reference (the strict checks and the fallback), and the
/// dense engine, in batches of sequences of different lengths too.
#[test]
fn long_sequences_agree_with_log_space() {
    let m = chain(6, 0.995, 40);
    let dense = m.to_dense().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    // Lengths close enough to share padded batches, and far apart.
    let seqs: Vec<Sequence> =
        [500, 560, 620, 700, 2600, 4000].iter().map(|&t| dense.sample(t, &mut rng).observations).collect();
    let batch = m.posteriors(&seqs, Par::Seq).unwrap();
    for (s, pb) in seqs.iter().zip(&batch) {
        let p = m.posterior(s).unwrap();
        // A padded lane gets the bits it gets alone.
        assert_eq!(&p, pb);
        // The log-space recursions round more over thousands of steps.
        let (g, xi, ll) = sparse::reference::posterior(&m, s);
        assert!((p.log_likelihood - ll).abs() < 1e-12 * ll.abs());
        assert!(close(&p.smoothed, &g, 1e-8));
        for (a, b) in p.expected_transitions.iter().zip(&xi) {
            assert!((a - b).abs() < 1e-8 * b.abs().max(1.0));
        }
        let pd = dense.posterior(s).unwrap();
        assert!(close(&p.smoothed, &pd.smoothed, 1e-9));
    }
}

/// EM on the tied chain recovers the emission rows and the tied
/// self-transition from 300 sampled sequences, within sampling error.
#[test]
fn em_recovers_tied_parameters() {
    let truth = chain(8, 0.8, 6);
    let dense = truth.to_dense().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let seqs: Vec<Sequence> = (0..300).map(|_| dense.sample(40, &mut rng).observations).collect();
    // Start from the structure with stay 0.5 and random emissions.
    let init = chain(8, 0.5, 6);
    let groups = (0..8).map(|i| (i < 7).then_some(0)).collect();
    let cfg = SparseFitConfig::new()
        .with_init(EmissionInit::Random { seed: 5 })
        .with_restarts(3)
        .with_learn(SparseLearn { start: false, transitions: TransitionLearning::TiedStay { groups }, emission: true })
        .with_parallelism(Par::Seq);
    let r = init.fit(&seqs, &cfg).unwrap();
    assert!(r.trace.windows(2).all(|w| w[1] >= w[0] - 1e-9 * w[0].abs()), "{:?}", r.trace);
    for i in 0..7 {
        assert!((r.model.transition(i, i) - 0.8).abs() < 0.02, "stay of {i}: {}", r.model.transition(i, i));
    }
    for g in 0..4 {
        for ff in 0..6 {
            let (got, want) = (r.model.emission()[(g, ff)], truth.emission()[(g, ff)]);
            assert!((got - want).abs() < 0.05, "group {g} feature {ff}: {got} vs {want}");
        }
    }
    assert!(r.empty_groups.is_empty());
}

#[test]
fn constructor_names_what_is_wrong() {
    let e = Mat::from_fn(1, 1, |_, _| 0.5);
    let ok = |t: Vec<Vec<(usize, f64)>>| SparseHmm::new(vec![1.0, 0.0], t, vec![0, 0], e.clone());
    assert_eq!(ok(vec![vec![(0, 1.0)], vec![]]).unwrap_err(), HmmError::EmptyRow { row: 1 });
    assert!(matches!(ok(vec![vec![(2, 1.0)], vec![(0, 1.0)]]), Err(HmmError::BadEdge { row: 0, col: 2, .. })));
    assert!(matches!(
        ok(vec![vec![(1, 0.5), (1, 0.5)], vec![(0, 1.0)]]),
        Err(HmmError::BadEdge { row: 0, col: 1, .. })
    ));
    assert!(matches!(
        ok(vec![vec![(1, 0.5), (0, 0.4)], vec![(0, 1.0)]]),
        Err(HmmError::NotStochastic { what: "transitions", row: 0, .. })
    ));
    assert!(matches!(
        ok(vec![vec![(1, 1.5), (0, -0.5)], vec![(0, 1.0)]]),
        Err(HmmError::NotAProbability { what: "transitions", row: 0, col: 0, .. })
    ));
    assert!(matches!(
        SparseHmm::new(vec![1.0, 0.0], vec![vec![(0, 1.0)], vec![(1, 1.0)]], vec![0, 1], e.clone()),
        Err(HmmError::BadGroup { state: 1, group: 1, n_groups: 1 })
    ));
    assert!(matches!(
        SparseHmm::new(vec![1.0], vec![vec![(0, 1.0)]], vec![0, 0], e.clone()),
        Err(HmmError::Shape { what: "groups", .. })
    ));
    assert_eq!(SparseHmm::new(vec![], vec![], vec![], e.clone()).unwrap_err(), HmmError::NoStates);
    assert!(matches!(
        SparseHmm::new(vec![0.5, 0.6], vec![vec![(0, 1.0)], vec![(1, 1.0)]], vec![0, 0], e.clone()),
        Err(HmmError::NotStochastic { what: "start", .. })
    ));
    let m = ok(vec![vec![(1, 1.0)], vec![(0, 1.0)]]).unwrap();
    assert_eq!(m.edge_index(0, 1), Some(0));
    assert_eq!(m.edge_index(0, 0), None);
    assert_eq!(m.transition(1, 0), 1.0);
    let s = Sequence::from_rows(&[[1u8, 0]]).unwrap();
    assert_eq!(m.log_likelihood(&s).unwrap_err(), HmmError::FeatureMismatch { sequence: 0, expected: 1, found: 2 });
    // A stay group on a state without a way out.
    let bad = SparseFitConfig::new().with_learn(SparseLearn {
        start: false,
        transitions: TransitionLearning::TiedStay { groups: vec![Some(0), None] },
        emission: true,
    });
    let one = Sequence::from_rows(&[[1u8]]).unwrap();
    assert!(matches!(m.fit(&[one], &bad), Err(HmmError::InvalidOption { option: "transitions", .. })));
}

/// The dense model converted to sparse and back is the same model.
#[test]
fn dense_round_trip() {
    let d = hmm_core::random_model(7, 3, 1, 0, 1e-3).unwrap();
    let s = SparseHmm::from_dense(&d);
    assert_eq!(s.n_edges(), 49);
    assert_eq!(s.to_dense().unwrap(), d);
}

/// `em_step` steps the model it is given: the config's initial emissions and
/// restarts are not used (its doc), so they cannot make it fail (the model's
/// own emissions allow only one restart) or change its result.
#[test]
fn em_step_ignores_the_configs_init_and_restarts() {
    let m = chain(4, 0.7, 3);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let dense = m.to_dense().unwrap();
    let seqs: Vec<Sequence> = (0..5).map(|_| dense.sample(6, &mut rng).observations).collect();
    let base = SparseFitConfig::new().with_parallelism(Par::Seq);
    let plain = m.em_step(&seqs, &base).unwrap();
    for cfg in [
        base.clone().with_restarts(5),
        base.clone().with_init(EmissionInit::Random { seed: 9 }).with_restarts(3),
        base.clone().with_init(EmissionInit::FromData { seed: 9, frames: 2 }),
    ] {
        let step = m.em_step(&seqs, &cfg).unwrap();
        assert!(step.0 == plain.0 && step.1 == plain.1);
    }
}

/// The sparse model's accessors and constructors, by hand: an edge for each
/// positive dense transition only; the edge values in edge-index order;
/// `with_values` checks its length and replaces start and edge values;
/// emissions of the wrong number of groups, or of no features, are shape
/// errors of `with_emission`; a row within the tolerance of 1 (but not within 1e-12) is
/// rescaled to sum to 1.
#[test]
fn accessors_and_constructors_by_hand() {
    let dense =
        hmm_core::BernoulliHmm::from_rows(&[0.5, 0.5], &[vec![1.0, 0.0], vec![0.25, 0.75]], &[vec![0.9], vec![0.2]])
            .unwrap();
    let m = SparseHmm::from_dense(&dense);
    assert_eq!(m.n_edges(), 3);
    assert_eq!(m.edge_list().collect::<Vec<_>>(), vec![(0, 0), (1, 0), (1, 1)]);
    assert_eq!(m.transition_values(), &[1.0, 0.25, 0.75]);
    let v = m.with_values(vec![0.25, 0.75], vec![1.0, 0.5, 0.5]).unwrap();
    assert_eq!((v.start(), v.transition_values()), (&[0.25, 0.75][..], &[1.0, 0.5, 0.5][..]));
    assert_eq!(v.emission(), m.emission());
    assert_eq!(
        m.with_values(vec![0.5, 0.5], vec![1.0, 1.0]).unwrap_err(),
        HmmError::Shape { what: "transitions", expected_rows: 1, expected_cols: 3, found_rows: 1, found_cols: 2 }
    );
    assert!(matches!(
        m.with_emission(Mat::from_fn(3, 1, |_, _| 0.5)),
        Err(HmmError::Shape { what: "emission", expected_rows: 2, found_rows: 3, .. })
    ));
    assert!(matches!(
        m.with_emission(Mat::zeros(2, 0)),
        Err(HmmError::Shape { what: "emission", found_rows: 2, found_cols: 0, .. })
    ));
    let rows = || vec![vec![(0, 1.0)], vec![(1, 1.0)]];
    let e = Mat::from_fn(2, 1, |_, _| 0.5);
    let near = SparseHmm::untied(vec![0.5, 0.5000001], rows(), e).unwrap();
    assert!((near.start().iter().sum::<f64>() - 1.0).abs() < 1e-15);
    assert_ne!(near.start()[1], 0.5000001);
}
