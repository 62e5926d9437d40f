//! The sparse, tied model against brute-force enumeration, against the
//! dense engine (the same model made dense), and its EM against statistics
//! pooled by hand from the dense engine's posteriors.
#![allow(clippy::needless_range_loop)]

use crate::common;

use common::*;
use hmm_core::sparse::{EmissionInit, SparseFitConfig, SparseLearn, TiedEdge, TransitionLearning};
use hmm_core::{HmmError, Mat, Par, Sequence, SparseHmm, StopReason, reference, sparse};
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

    /// With zeros (start, edges, emissions of 0 and 1), a state may be dead
    /// in one lane of a batch and alive in another: each lane still gets
    /// the bits it gets alone.
    #[test]
    fn lanes_with_dead_states_get_the_bits_they_get_alone((m, seqs) in (2usize..=6, 1usize..=3).prop_flat_map(|(k, f)| {
        (sparse_model(k, f, true, vec![0.0, 0.25, 0.5, 1.0]),
         prop::collection::vec((3usize..=4).prop_flat_map(move |t| sequence(t, f)), 1..=40))
    })) {
        let alone: Vec<_> = seqs.iter().filter_map(|s| m.posterior(s).ok().map(|p| (s.clone(), p))).collect();
        let possible: Vec<Sequence> = alone.iter().map(|(s, _)| s.clone()).collect();
        if possible.is_empty() {
            return Ok(());
        }
        let batch = m.posteriors(&possible, Par::Seq).unwrap();
        for ((_, p), b) in alone.iter().zip(&batch) {
            prop_assert_eq!(p, b);
        }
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
                let want = if occ[g] > 0.0 { ones[g][ff] / occ[g] } else { m.probabilities().unwrap()[(g, ff)] };
                prop_assert!((next.probabilities().unwrap()[(g, ff)] - want).abs() < 1e-9, "group {} feature {}", g, ff);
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
            let (got, want) = (r.model.probabilities().unwrap()[(g, ff)], truth.probabilities().unwrap()[(g, ff)]);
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

/// Two states and one feature; state 0 emits 1 and state 1 emits 0, both
/// with certainty, so the hidden path is the frames themselves and every
/// expected count of an E-step is an integer, counted by hand.
fn certain(rows: Vec<Vec<(usize, f64)>>) -> SparseHmm {
    SparseHmm::untied(vec![0.5, 0.5], rows, Mat::from_fn(2, 1, |g, _| if g == 0 { 1.0 } else { 0.0 })).unwrap()
}

fn full_rows() -> Vec<Vec<(usize, f64)>> {
    vec![vec![(0, 0.6), (1, 0.4)], vec![(0, 0.3), (1, 0.7)]]
}

fn seqs_of(frames: &[&[u8]]) -> Vec<Sequence> {
    frames.iter().map(|s| Sequence::from_rows(&s.iter().map(|&y| [y]).collect::<Vec<_>>()).unwrap()).collect()
}

/// Five sequences of the certain model, by hand: paths (state 0 = frame 1)
/// 00111, 100, 0, 11, 01. First states: 0, 1, 0, 1, 0 (start 3/5, 2/5).
/// Transitions 0->0: 2, 0->1: 2, 1->0: 1, 1->1: 3. Occupancies: state 0
/// six frames, state 1 seven. Log-likelihood (every emission is 1):
/// 5 ln .5 + 2 ln .6 + 2 ln .4 + 3 ln .7 + ln .3.
fn certain_data() -> Vec<Sequence> {
    seqs_of(&[&[1, 1, 0, 0, 0], &[0, 1, 1], &[1], &[0, 0], &[1, 0]])
}

fn seqs_of2(frames: &[&[[u8; 2]]]) -> Vec<Sequence> {
    frames.iter().map(|s| Sequence::from_rows(s).unwrap()).collect()
}

fn certain_ll() -> f64 {
    5.0 * 0.5f64.ln() + 2.0 * 0.6f64.ln() + 2.0 * 0.4f64.ln() + 3.0 * 0.7f64.ln() + 0.3f64.ln()
}

fn assert_near(got: &[f64], want: &[f64], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}");
    for (g, w) in got.iter().zip(want) {
        assert!((g - w).abs() < 1e-12, "{what}: {got:?} vs {want:?}");
    }
}

fn learn(start: bool, transitions: TransitionLearning, emission: bool) -> SparseFitConfig {
    SparseFitConfig::new().with_emission_floor(0.0).with_parallelism(Par::Seq).with_learn(SparseLearn {
        start,
        transitions,
        emission,
    })
}

/// Every M-step of the certain model, from the counts by hand.
#[test]
fn em_step_of_the_certain_model_by_hand() {
    let m = certain(full_rows());
    let seqs = certain_data();
    let rows = |n: &SparseHmm| (0..2).map(|i| n.edges(i).map(|(_, p)| p).collect::<Vec<_>>()).collect::<Vec<_>>();
    let e_of = |n: &SparseHmm| vec![n.probabilities().unwrap()[(0, 0)], n.probabilities().unwrap()[(1, 0)]];

    let (objective, n) = m.em_step(&seqs, &learn(true, TransitionLearning::Free, true)).unwrap();
    assert!((objective - certain_ll()).abs() < 1e-12, "{objective} vs {}", certain_ll());
    assert_near(n.start(), &[0.6, 0.4], "start");
    let r = rows(&n);
    assert_near(&r[0], &[0.5, 0.5], "row 0");
    assert_near(&r[1], &[0.25, 0.75], "row 1");
    assert_near(&e_of(&n), &[1.0, 0.0], "emission");

    // The floor, and the Beta prior: (ones + a) / (occupancy + 2 a).
    let cfg = learn(true, TransitionLearning::Free, true).with_emission_floor(0.01);
    assert_near(&e_of(&m.em_step(&seqs, &cfg).unwrap().1), &[0.99, 0.01], "floor");
    let cfg = learn(true, TransitionLearning::Free, true).with_emission_pseudocount(1.0);
    let (objective, n) = m.em_step(&seqs, &cfg).unwrap();
    assert_near(&e_of(&n), &[7.0 / 8.0, 1.0 / 9.0], "pseudocount");
    // The prior of emissions 1 and 0 is ln 0.
    assert_eq!(objective, f64::NEG_INFINITY);
    // ... and of 7/8 and 1/9: ln 7/8 + ln 1/8 + ln 1/9 + ln 8/9, once.
    let (objective, _) = n.em_step(&seqs, &cfg).unwrap();
    let ll: f64 = seqs.iter().map(|s| n.log_likelihood(s).unwrap()).sum();
    let prior = (7.0f64 / 8.0).ln() + (1.0f64 / 8.0).ln() + (1.0f64 / 9.0).ln() + (8.0f64 / 9.0).ln();
    assert!((objective - ll - prior).abs() < 1e-12, "{objective} vs {ll} + {prior}");
    let (objective, _) = n.em_step(&seqs, &cfg.clone().with_emission_pseudocount(2.5)).unwrap();
    assert!((objective - ll - 2.5 * prior).abs() < 1e-12, "{objective} vs {ll} + 2.5 x {prior}");

    // Nothing learned: the model, to the bit.
    let (_, n) = m.em_step(&seqs, &learn(false, TransitionLearning::Fixed, false)).unwrap();
    assert!(n == m);

    // One stay probability for both states: (2 + 3) / (4 + 4).
    let both = TransitionLearning::TiedStay { groups: vec![Some(0), Some(0)] };
    let r = rows(&m.em_step(&seqs, &learn(false, both, false)).unwrap().1);
    assert_near(&r[0], &[5.0 / 8.0, 3.0 / 8.0], "tied row 0");
    assert_near(&r[1], &[3.0 / 8.0, 5.0 / 8.0], "tied row 1");
    // A group per state: 2 / 4 and 3 / 4. State 1 untied: its row stays.
    let each = TransitionLearning::TiedStay { groups: vec![Some(0), Some(1)] };
    let r = rows(&m.em_step(&seqs, &learn(false, each, false)).unwrap().1);
    assert_near(&r[0], &[0.5, 0.5], "own group 0");
    assert_near(&r[1], &[0.25, 0.75], "own group 1");
    let one = TransitionLearning::TiedStay { groups: vec![Some(1), None] };
    let r = rows(&m.em_step(&seqs, &learn(false, one, false)).unwrap().1);
    assert_near(&r[0], &[0.5, 0.5], "group 1 alone");
    assert_eq!(r[1], vec![0.3, 0.7]);
    // The switching edges tied: (2 + 1) / 8.
    let switch = TransitionLearning::TiedEdges {
        edges: vec![Some(TiedEdge { group: 0, to: 1 }), Some(TiedEdge { group: 0, to: 0 })],
    };
    let r = rows(&m.em_step(&seqs, &learn(false, switch, false)).unwrap().1);
    assert_near(&r[0], &[5.0 / 8.0, 3.0 / 8.0], "tied switch 0");
    assert_near(&r[1], &[3.0 / 8.0, 5.0 / 8.0], "tied switch 1");
}

/// A tied row of three edges keeps the initial proportions of the two it
/// does not tie: state 0 of `0 -> {0: .2, 1: .3, 2: .5}`.
#[test]
fn a_tied_row_keeps_the_proportions_of_its_other_edges() {
    // States 1 and 2 both emit 0 (one group), state 0 emits 1.
    let rows = vec![vec![(0, 0.2), (1, 0.3), (2, 0.5)], vec![(1, 1.0)], vec![(2, 1.0)]];
    let e = Mat::from_fn(2, 1, |g, _| if g == 0 { 1.0 } else { 0.0 });
    let m = SparseHmm::new(vec![1.0, 0.0, 0.0], rows, vec![0, 1, 1], e).unwrap();
    // Paths 000x and 0x, x = 1 or 2 (each the last frame, so split .3 : .5):
    // state 0 stays 2 of the 4 times it moves on.
    let seqs = seqs_of(&[&[1, 1, 1, 0], &[1, 0]]);
    let stay = TransitionLearning::TiedStay { groups: vec![Some(0), None, None] };
    let n = m.em_step(&seqs, &learn(false, stay, false)).unwrap().1;
    let r: Vec<f64> = n.edges(0).map(|(_, p)| p).collect();
    assert_near(&r, &[0.5, 0.5 * 0.375, 0.5 * 0.625], "row 0");
    // Tied on the edge to 2 instead: taken 2 x 5/8 of 4 times, and the
    // other two share the rest as .2 : .3.
    let to_2 = TransitionLearning::TiedEdges { edges: vec![Some(TiedEdge { group: 0, to: 2 }), None, None] };
    let n = m.em_step(&seqs, &learn(false, to_2, false)).unwrap().1;
    let r: Vec<f64> = n.edges(0).map(|(_, p)| p).collect();
    let rho = 1.25 / 4.0;
    assert_near(&r, &[(1.0 - rho) * 0.4, (1.0 - rho) * 0.6, rho], "row 0, tied on 0 -> 2");
}

/// Rows and groups without posterior mass are left as they were: a state
/// seen only at a sequence's last frame has no transitions out, and one
/// never seen has no occupancy (its group is reported empty).
#[test]
fn rows_and_groups_without_mass_are_kept() {
    let m = certain(full_rows());
    // Path 001: state 1 only at the end.
    let seqs = seqs_of(&[&[1, 1, 0]]);
    let (_, n) = m.em_step(&seqs, &learn(true, TransitionLearning::Free, true)).unwrap();
    assert_eq!(n.start(), &[1.0, 0.0]);
    assert_near(&n.edges(0).map(|(_, p)| p).collect::<Vec<_>>(), &[0.5, 0.5], "row 0");
    assert_eq!(n.edges(1).map(|(_, p)| p).collect::<Vec<_>>(), vec![0.3, 0.7]);
    // State 1 unreachable (start 0, no edge into it): its emission row
    // stays, its group is empty, and so is its stay group.
    let rows = vec![vec![(0, 1.0)], vec![(0, 0.3), (1, 0.7)]];
    let m = SparseHmm::untied(vec![1.0, 0.0], rows, Mat::from_fn(2, 1, |g, _| [0.8, 0.25][g])).unwrap();
    let seqs = seqs_of(&[&[1, 1], &[1, 0, 1]]);
    let stay = TransitionLearning::TiedStay { groups: vec![None, Some(0)] };
    let r = m.fit(&seqs, &learn(true, stay, true).with_max_iterations(1)).unwrap();
    assert_eq!(r.empty_groups, vec![1]);
    assert_eq!(r.model.probabilities().unwrap()[(1, 0)], 0.25);
    assert!((r.model.probabilities().unwrap()[(0, 0)] - 0.8).abs() < 1e-12, "4 ones in 5 frames");
    assert_eq!(r.model.edges(1).map(|(_, p)| p).collect::<Vec<_>>(), vec![0.3, 0.7]);
    assert_eq!(r.model.start(), &[1.0, 0.0]);
    let every = learn(true, TransitionLearning::Free, true).with_max_iterations(1);
    assert!(certain(full_rows()).fit(&certain_data(), &every).unwrap().empty_groups.is_empty());
}

/// The M-step's flush to 0 of probabilities below 1e-300, by hand (the
/// models of the dense engine's test of it, in tests/em.rs, where the
/// values before the flush are computed: start 1e-305, transition 2e-305,
/// emission below 1e-300).
#[test]
fn the_sparse_m_step_flushes_probabilities_below_1e_300_to_zero() {
    let cfg = learn(true, TransitionLearning::Free, true);
    let d = hmm_core::BernoulliHmm::from_rows(
        &[1.0, 1e-200],
        &[vec![1.0, 1e-200], vec![0.5, 0.5]],
        &[vec![0.5], vec![1e-105]],
    )
    .unwrap();
    let m = SparseHmm::from_dense(&d);
    let seqs = vec![Sequence::from_rows(&[[1u8], [1]]).unwrap()];
    let n = m.em_step(&seqs, &cfg).unwrap().1;
    assert_eq!(n.start(), &[1.0, 0.0]);
    assert_eq!((n.transition(0, 0), n.transition(0, 1)), (1.0, 0.0));
    // The flush is of the mean over sequences, 1e-305 of 400 copies, not
    // of their sum (4e-303) or of 400 times it.
    // The same of each transition: 2e-305 of the 400 leavings of state 0.
    let n = m.em_step(&vec![seqs[0].clone(); 400], &cfg).unwrap().1;
    assert_eq!(n.start(), &[1.0, 0.0]);
    assert_eq!((n.transition(0, 0), n.transition(0, 1)), (1.0, 0.0));
    // Tied, the same flush of rho: the edge 0 -> 1 tied alone.
    let tied = TransitionLearning::TiedEdges { edges: vec![Some(TiedEdge { group: 0, to: 1 }), None] };
    let n = m.em_step(&seqs, &learn(true, tied, true)).unwrap().1;
    assert_eq!((n.transition(0, 0), n.transition(0, 1)), (1.0, 0.0));

    let d = hmm_core::BernoulliHmm::from_rows(
        &[0.5, 0.5],
        &[vec![1.0, 0.0], vec![0.0, 1.0]],
        &[vec![0.5, 1e-305], vec![0.5, 0.5]],
    )
    .unwrap();
    let m = SparseHmm::from_dense(&d);
    let seqs = vec![Sequence::from_rows(&[[0u8, 1]]).unwrap(), Sequence::from_rows(&[[0u8, 0]]).unwrap()];
    let n = m.em_step(&seqs, &cfg).unwrap().1;
    assert_eq!(n.probabilities().unwrap()[(0, 1)], 0.0);
    // State 1 explains the first sequence alone, half of the second.
    let w = 0.25 / (0.25 + 0.5);
    assert!(
        (n.probabilities().unwrap()[(1, 1)] - 1.0 / (1.0 + w)).abs() < 1e-12,
        "{}",
        n.probabilities().unwrap()[(1, 1)]
    );
}

/// A sequence of the E-step that goes to exact log space is pooled like
/// the rest: in a batch of lengths with it, the step equals statistics
/// pooled by hand from the log-space posterior of every sequence.
#[test]
fn log_space_sequences_are_pooled_like_the_rest() {
    // The dense underflow test's model (tests/fixed.rs): the first frame
    // puts ~460 nats between the two states, which 1,000 frames reverse.
    let d = hmm_core::BernoulliHmm::from_rows(
        &[0.5, 0.5],
        &[vec![1.0, 0.0], vec![0.0, 1.0]],
        &[vec![1e-200, 1e-200], vec![0.5, 0.5]],
    )
    .unwrap();
    let long = |first: [u8; 2]| {
        let mut rows = vec![first];
        rows.extend(std::iter::repeat_n([0u8, 0], 1000));
        Sequence::from_rows(&rows).unwrap()
    };
    // In one batch with it, one of its length that needs no log space.
    let mut seqs = vec![long([0, 0]), long([1, 1])];
    seqs.extend(seqs_of2(&[&[[0, 1], [1, 0], [0, 0]], &[[0, 0], [0, 1]]]));
    check_pooled(&SparseHmm::from_dense(&d), &seqs);
    // States that switch (so that the expected transitions of the
    // log-space sequence count): its second frame's emission terms are
    // e^-921 apart, past what scaled arithmetic may shift.
    let d = hmm_core::BernoulliHmm::from_rows(
        &[0.5, 0.5],
        &[vec![0.6, 0.4], vec![0.3, 0.7]],
        &[vec![1e-200, 1e-200], vec![0.5, 0.5]],
    )
    .unwrap();
    let seqs = seqs_of2(&[&[[0, 0], [1, 1], [0, 0], [0, 1]], &[[0, 0], [0, 0], [0, 1], [1, 0]], &[[0, 1], [0, 0]]]);
    check_pooled(&SparseHmm::from_dense(&d), &seqs);
}

/// One E- and M-step of `m` (free transitions, no floor) against statistics
/// pooled from the log-space posteriors; exactly one sequence of `seqs`
/// must need log space.
fn check_pooled(m: &SparseHmm, seqs: &[Sequence]) {
    let count = m.fit(seqs, &learn(true, TransitionLearning::Free, true).with_max_iterations(0)).unwrap();
    assert_eq!(count.log_space_sequences, 1);
    let (k, f) = (m.n_states(), m.n_features());
    let (mut start, mut xi, mut occ, mut ones) =
        (vec![0.0; k], vec![0.0; m.n_edges()], vec![0.0; k], vec![vec![0.0; f]; k]);
    let mut ll = 0.0;
    for s in seqs {
        let (g, x, l) = sparse::reference::posterior(m, s);
        ll += l;
        for (a, b) in xi.iter_mut().zip(&x) {
            *a += b;
        }
        for t in 0..s.len() {
            for j in 0..k {
                if t == 0 {
                    start[j] += g[(t, j)];
                }
                occ[j] += g[(t, j)];
                for ff in 0..f {
                    if s.frame(t)[ff] == 1 {
                        ones[j][ff] += g[(t, j)];
                    }
                }
            }
        }
    }
    let (objective, n) = m.em_step(seqs, &learn(true, TransitionLearning::Free, true)).unwrap();
    assert!((objective - ll).abs() < 1e-9 * ll.abs(), "{objective} vs {ll}");
    let want_start: Vec<f64> = start.iter().map(|v| v / seqs.len() as f64).collect();
    assert_near(n.start(), &want_start, "start");
    for i in 0..k {
        let r: Vec<usize> = (0..m.n_edges()).filter(|&e| m.edge_list().nth(e).unwrap().0 == i).collect();
        let row: f64 = r.iter().map(|&e| xi[e]).sum();
        let want: Vec<f64> = r.iter().map(|&e| xi[e] / row).collect();
        assert!(n.edges(i).zip(&want).all(|((_, p), w)| (p - w).abs() < 1e-9), "row {i}: {want:?}");
        for ff in 0..f {
            let want = ones[i][ff] / occ[i];
            assert!((n.probabilities().unwrap()[(i, ff)] - want).abs() < 1e-9, "emission {i} {ff}: {want}");
        }
    }
}

/// A sequence that the fixed structure rules out is an error naming it,
/// from the log-space path that finds it.
#[test]
fn an_impossible_sequence_of_the_fit_is_named() {
    // No edge 0 -> 1: a 1 (state 0) can never be followed by a 0.
    let m = certain(vec![vec![(0, 1.0)], vec![(0, 0.5), (1, 0.5)]]);
    let seqs = seqs_of(&[&[0, 1], &[1, 1], &[1, 0], &[0]]);
    let cfg = learn(true, TransitionLearning::Fixed, true);
    assert_eq!(m.em_step(&seqs, &cfg).unwrap_err(), HmmError::ImpossibleSequence { sequence: 2 });
    assert_eq!(m.fit(&seqs, &cfg).unwrap_err(), HmmError::ImpossibleSequence { sequence: 2 });
    let ok = [seqs[0].clone(), seqs[1].clone(), seqs[3].clone()];
    assert!(m.em_step(&ok, &cfg).is_ok());
    // Every inference API names it too (the single forms as sequence 0);
    // its likelihood is 0.
    let one = HmmError::ImpossibleSequence { sequence: 0 };
    let third = HmmError::ImpossibleSequence { sequence: 2 };
    assert_eq!(m.log_likelihood(&seqs[2]).unwrap(), f64::NEG_INFINITY);
    assert_eq!(m.log_likelihoods(&seqs, Par::Seq).unwrap()[2], f64::NEG_INFINITY);
    assert_eq!(m.filter(&seqs[2]).unwrap_err(), one);
    assert_eq!(m.filters(&seqs, Par::Seq).unwrap_err(), third);
    assert_eq!(m.posterior(&seqs[2]).unwrap_err(), one);
    assert_eq!(m.posteriors(&seqs, Par::Seq).unwrap_err(), third);
    assert_eq!(m.viterbi(&seqs[2]).unwrap_err(), one);
    assert_eq!(m.viterbi_paths(&seqs, Par::Seq).unwrap_err(), third);
    assert_eq!(m.posterior_decode(&seqs[2]).unwrap_err(), one);
    assert_eq!(m.filters(&ok, Par::Seq).unwrap().len(), 3);
}

/// The options of the sparse fit, each checked, by both `fit` and
/// `em_step`; and bad data named.
#[test]
fn sparse_fit_options_are_checked() {
    let m = certain(full_rows());
    let seqs = certain_data();
    let option = |cfg: SparseFitConfig| match (m.fit(&seqs, &cfg), m.em_step(&seqs, &cfg)) {
        (Err(HmmError::InvalidOption { option, .. }), Err(HmmError::InvalidOption { option: step, .. })) => {
            assert_eq!(option, step);
            option
        }
        (Err(HmmError::InvalidOption { option, .. }), Ok(_)) => {
            // `em_step` ignores the restart options (its doc).
            assert_eq!(option, "restarts");
            "restarts (fit only)"
        }
        (a, b) => panic!("{:?} {:?}", a.map(|r| r.iterations), b.map(|r| r.0)),
    };
    let base = SparseFitConfig::new().with_parallelism(Par::Seq);
    for t in [-1e-9, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert_eq!(option(base.clone().with_tolerance(t)), "tolerance", "{t}");
    }
    assert_eq!(option(base.clone().with_restarts(0)), "restarts (fit only)");
    assert_eq!(option(base.clone().with_restarts(2)), "restarts (fit only)");
    for v in [-1e-9, 0.5, 0.7, f64::NAN] {
        assert_eq!(option(base.clone().with_emission_floor(v)), "emission_floor", "{v}");
    }
    for v in [-1e-9, f64::NAN, f64::INFINITY] {
        assert_eq!(option(base.clone().with_emission_pseudocount(v)), "emission_pseudocount", "{v}");
    }
    let tied = |edges| base.clone().with_learn(SparseLearn { start: true, transitions: edges, emission: true });
    // One entry per state, an allowed edge, and another way out.
    assert_eq!(option(tied(TransitionLearning::TiedStay { groups: vec![Some(0)] })), "transitions");
    assert_eq!(option(tied(TransitionLearning::TiedEdges { edges: vec![None; 3] })), "transitions");
    let one_way = certain(vec![vec![(0, 1.0)], vec![(0, 0.5), (1, 0.5)]]);
    let stay0 = tied(TransitionLearning::TiedStay { groups: vec![Some(0), None] });
    assert!(matches!(
        one_way.fit(&seqs_of(&[&[1]]), &stay0),
        Err(HmmError::InvalidOption { option: "transitions", .. })
    ));
    let never_leaves = certain(vec![vec![(0, 1.0), (1, 0.0)], vec![(0, 0.5), (1, 0.5)]]);
    assert!(matches!(
        never_leaves.fit(&seqs_of(&[&[1]]), &stay0),
        Err(HmmError::InvalidOption { option: "transitions", .. })
    ));
    let to_nowhere = tied(TransitionLearning::TiedEdges { edges: vec![None, Some(TiedEdge { group: 0, to: 1 })] });
    assert!(one_way.fit(&seqs_of(&[&[1]]), &to_nowhere).is_ok());
    assert!(matches!(
        one_way.fit(
            &seqs_of(&[&[1]]),
            &tied(TransitionLearning::TiedEdges { edges: vec![Some(TiedEdge { group: 0, to: 1 }), None] })
        ),
        Err(HmmError::InvalidOption { option: "transitions", .. })
    ));
    // The bounds themselves are allowed.
    let edge = base.clone().with_tolerance(0.0).with_emission_floor(0.0).with_emission_pseudocount(0.0);
    assert!(m.fit(&seqs, &edge.clone().with_max_iterations(1)).is_ok());
    assert!(m.fit(&seqs, &edge.with_emission_floor(0.499).with_max_iterations(1)).is_ok());
    let random = base.clone().with_init(EmissionInit::Random { seed: 1 }).with_restarts(2).with_max_iterations(1);
    assert_eq!(m.fit(&seqs, &random).unwrap().restart_objectives.len(), 2);
    // No data, and data of the wrong width.
    assert_eq!(m.fit::<Sequence>(&[], &base).unwrap_err(), HmmError::NoSequences);
    assert_eq!(m.em_step::<Sequence>(&[], &base).unwrap_err(), HmmError::NoSequences);
    let wide = vec![seqs[0].clone(), Sequence::from_rows(&[[1u8, 0]]).unwrap()];
    let mismatch = HmmError::FeatureMismatch { sequence: 1, expected: 1, found: 2 };
    assert_eq!(m.fit(&wide, &base).unwrap_err(), mismatch);
    assert_eq!(m.em_step(&wide, &base).unwrap_err(), mismatch);
}

/// One state: every E-step puts each frame in it, so the first M-step gives
/// the maximum-likelihood model whatever the start, and the objective then
/// repeats exactly. Features 0 and 1 are each 1 in 3 of the 4 frames.
fn one_state() -> SparseHmm {
    SparseHmm::untied(vec![1.0], vec![vec![(0, 1.0)]], Mat::from_fn(1, 2, |_, _| 0.5)).unwrap()
}

fn one_state_data() -> Vec<Sequence> {
    seqs_of2(&[&[[1, 0], [1, 1], [0, 1]], &[[1, 1]]])
}

/// The fit's loop by hand: `max_iterations` M-steps, the objective of each
/// model in the trace, a tolerance of 0 never met, an exact repeat met by
/// any positive tolerance.
#[test]
fn the_sparse_fit_counts_its_steps_by_hand() {
    let cfg = SparseFitConfig::new().with_tolerance(0.0).with_max_iterations(5).with_parallelism(Par::Seq);
    let r = one_state().fit(&one_state_data(), &cfg).unwrap();
    assert_eq!((r.trace.len(), r.iterations, r.stop), (6, 5, StopReason::MaxIterations));
    let (half, best) = (8.0 * 0.5f64.ln(), 2.0 * (3.0 * 0.75f64.ln() + 0.25f64.ln()));
    assert!((r.trace[0] - half).abs() < 1e-12, "{:?}", r.trace);
    assert!(r.trace[1..].iter().all(|&o| o == r.trace[1]) && (r.trace[1] - best).abs() < 1e-12, "{:?}", r.trace);
    assert_eq!(r.log_likelihood, r.trace[5]);
    let e = r.model.probabilities().unwrap();
    assert!((e[(0, 0)] - 0.75).abs() < 1e-12 && (e[(0, 1)] - 0.75).abs() < 1e-12);
    assert_eq!(r.restart_objectives, vec![r.trace[5]]);
    assert_eq!(r.log_space_sequences, 0);

    let r = one_state().fit(&one_state_data(), &cfg.clone().with_tolerance(1e-300)).unwrap();
    assert_eq!((r.trace.len(), r.iterations), (3, 2));
    assert_eq!(r.stop, StopReason::Converged { relative_change: 0.0 });

    let r = one_state().fit(&one_state_data(), &cfg.clone().with_max_iterations(0)).unwrap();
    assert_eq!((r.trace.len(), r.iterations, r.stop), (1, 0, StopReason::MaxIterations));
    assert!(r.model == one_state());
    assert_eq!(r.log_likelihood, r.trace[0]);
}

/// `fit` is `em_step` iterated: the same models, bit for bit, and each
/// model's objective in the trace; the result's log-likelihood is the final
/// model's, without the prior.
#[test]
fn the_sparse_fit_is_em_step_iterated() {
    let m = chain(4, 0.7, 3);
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let dense = m.to_dense().unwrap();
    let seqs: Vec<Sequence> = (0..6).map(|_| dense.sample(8, &mut rng).observations).collect();
    let cfg = SparseFitConfig::new()
        .with_tolerance(0.0)
        .with_max_iterations(4)
        .with_emission_pseudocount(0.5)
        .with_parallelism(Par::Seq);
    let r = m.fit(&seqs, &cfg).unwrap();
    let mut cur = m.clone();
    for i in 0..4 {
        let (objective, next) = cur.em_step(&seqs, &cfg).unwrap();
        assert_eq!(objective, r.trace[i], "step {i}");
        cur = next;
    }
    assert!(cur == r.model);
    assert_eq!(cur.em_step(&seqs, &cfg).unwrap().0, r.trace[4]);
    let ll: f64 = seqs.iter().map(|s| cur.log_likelihood(s).unwrap()).sum();
    assert!((r.log_likelihood - ll).abs() < 1e-12 * ll.abs(), "{} vs {ll}", r.log_likelihood);
    assert!(r.trace[4] < r.log_likelihood, "the prior of emissions in (0, 1) is negative");
}

/// EM stops at the first M-step whose relative change of the objective,
/// `(new - old) / |old|`, is below the tolerance, and reports it.
#[test]
fn the_sparse_fit_stops_at_the_first_small_relative_change() {
    let truth = chain(6, 0.6, 4);
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let dense = truth.to_dense().unwrap();
    let seqs: Vec<Sequence> = (0..20).map(|_| dense.sample(10, &mut rng).observations).collect();
    let base = SparseFitConfig::new().with_init(EmissionInit::Random { seed: 2 }).with_parallelism(Par::Seq);
    for tol in [1e-2, 1e-4, 1e-6] {
        let r = chain(6, 0.5, 4).fit(&seqs, &base.clone().with_tolerance(tol).with_max_iterations(500)).unwrap();
        let rel: Vec<f64> = r.trace.windows(2).map(|w| (w[1] - w[0]) / w[0].abs()).collect();
        let (last, before) = rel.split_last().unwrap();
        assert!(last.abs() < tol, "{tol}: {rel:?}");
        assert!(!before.is_empty() && before.iter().all(|c| c.abs() >= tol), "{tol}: {rel:?}");
        assert_eq!(r.stop, StopReason::Converged { relative_change: *last });
        assert_eq!(r.iterations, rel.len());
    }
}

/// Restarts: each starts from its own emissions (restart `r` on stream `r`,
/// so restart 0 is the one-restart fit), the best final objective wins,
/// and a tie keeps the first.
#[test]
fn sparse_restarts_keep_the_best_and_the_first_of_a_tie() {
    let base = SparseFitConfig::new().with_init(EmissionInit::Random { seed: 3 }).with_parallelism(Par::Seq);
    // No M-step: each restart's objective is that of its initial model.
    let starts = one_state().fit(&one_state_data(), &base.clone().with_restarts(3).with_max_iterations(0)).unwrap();
    let o = &starts.restart_objectives;
    assert!(o.len() == 3 && o[0] != o[1] && o[1] != o[2] && o[0] != o[2], "{o:?}");
    assert_eq!(starts.trace, vec![o.iter().copied().fold(f64::NEG_INFINITY, f64::max)]);
    let alone = one_state().fit(&one_state_data(), &base.clone().with_max_iterations(0)).unwrap();
    assert_eq!(alone.trace[0], o[0]);
    // One M-step later all three are the same model: the first is kept.
    let cfg = base.clone().with_max_iterations(3).with_tolerance(0.0);
    let r = one_state().fit(&one_state_data(), &cfg.clone().with_restarts(3)).unwrap();
    assert!(r.restart_objectives.iter().all(|&v| v == r.restart_objectives[0]), "{:?}", r.restart_objectives);
    assert_eq!(r.trace, one_state().fit(&one_state_data(), &cfg).unwrap().trace);
    // Restarts that end apart: the best is returned.
    let m = chain(6, 0.5, 4);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let dense = chain(6, 0.8, 4).to_dense().unwrap();
    let seqs: Vec<Sequence> = (0..10).map(|_| dense.sample(12, &mut rng).observations).collect();
    let r = m.fit(&seqs, &base.with_restarts(4).with_max_iterations(3)).unwrap();
    let best = r.restart_objectives.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!(r.restart_objectives.iter().any(|&v| v < best), "{:?}", r.restart_objectives);
    assert_eq!(*r.trace.last().unwrap(), best);
}

/// The initial emissions: uniform draws clamped to the floor, their own for
/// each seed; or `0.25 + 0.5 m`, `m` the mean of `frames` frames drawn
/// uniformly from all frames.
#[test]
fn sparse_initial_emissions_by_hand() {
    let m = chain(4, 0.7, 50);
    let seqs: Vec<Sequence> = vec![Sequence::from_rows(&[[0u8; 50], [1; 50]]).unwrap()];
    let init = |model: &SparseHmm, seqs: &[Sequence], init, floor| {
        let cfg = SparseFitConfig::new().with_init(init).with_emission_floor(floor).with_max_iterations(0);
        model.fit(seqs, &cfg.with_parallelism(Par::Seq)).unwrap().model
    };
    for floor in [0.0, 0.3, 0.45] {
        let e = init(&m, &seqs, EmissionInit::Random { seed: 9 }, floor);
        let all: Vec<f64> = (0..2)
            .flat_map(|g| (0..50).map(move |f| (g, f)))
            .map(|(g, f)| e.probabilities().unwrap()[(g, f)])
            .collect();
        assert!(all.iter().all(|&v| v >= floor && v <= 1.0 - floor), "floor {floor}");
        assert!(all.iter().any(|&v| v != all[0]));
        if floor == 0.45 {
            assert!(all.iter().filter(|&&v| v == 1.0 - floor).count() > 25, "clamped above");
            assert!(all.iter().filter(|&&v| v == floor).count() > 25, "clamped below");
        }
        // Start and transitions are the model's.
        assert!(e.start() == m.start() && e.transition_values() == m.transition_values());
    }
    let a = init(&m, &seqs, EmissionInit::Random { seed: 9 }, 0.0);
    assert!(a != init(&m, &seqs, EmissionInit::Random { seed: 10 }, 0.0), "each seed its own");

    // Every frame alike: m is that frame whatever is drawn.
    let one = SparseHmm::untied(vec![1.0, 0.0], vec![vec![(0, 1.0)], vec![(1, 1.0)]], Mat::from_fn(2, 2, |_, _| 0.5))
        .unwrap();
    let same = seqs_of2(&[&[[1, 0]], &[[1, 0], [1, 0], [1, 0]]]);
    let data = |seed, frames| EmissionInit::FromData { seed, frames };
    let e = init(&one, &same, data(5, 4), 0.0);
    assert_eq!(e.probabilities().unwrap()[(0, 0)], 0.75);
    assert_eq!(e.probabilities().unwrap()[(1, 1)], 0.25);
    assert_eq!(init(&one, &same, data(5, 4), 0.3).probabilities().unwrap()[(0, 1)], 0.3, "the floor");
    assert_eq!(init(&one, &same, data(5, 4), 0.4).probabilities().unwrap()[(0, 0)], 0.6, "the floor from above");
    // Frames [1] and [0, 0, 0]: the 1 is drawn a quarter of the time; with
    // `frames` 2, means 0, 1/2, 1 (p = .25, .5, .75). 0 frames means 1.
    let k = 400;
    let many = SparseHmm::untied(
        vec![1.0 / k as f64; k],
        (0..k).map(|i| vec![(i, 1.0)]).collect(),
        Mat::from_fn(k, 1, |_, _| 0.5),
    )
    .unwrap();
    let quarter = seqs_of(&[&[1], &[0, 0, 0]]);
    let values = |frames| {
        let e = init(&many, &quarter, data(7, frames), 0.0);
        (0..k).map(|g| e.probabilities().unwrap()[(g, 0)]).collect::<Vec<f64>>()
    };
    let v = values(1);
    let high = v.iter().filter(|&&p| p == 0.75).count();
    assert_eq!(high + v.iter().filter(|&&p| p == 0.25).count(), k);
    // 100 expected, sd 8.7.
    assert!((60..=140).contains(&high), "{high} of {k}");
    assert_eq!(values(0), v);
    let v = values(2);
    let (lo, mid, hi) = (0.25, 0.5, 0.75);
    let count = |x: f64| v.iter().filter(|&&p| p == x).count();
    assert_eq!(count(lo) + count(mid) + count(hi), k);
    // P(two 0s) = 9/16, P(one 1) = 6/16, P(two 1s) = 1/16.
    assert!((180..=270).contains(&count(lo)) && (110..=190).contains(&count(mid)) && count(hi) <= 50, "{v:?}");
    // Each seed its own draws (seeds that differ in one low bit).
    let by_seed: Vec<SparseHmm> =
        [0, 1, 4, 7, 8].iter().map(|&seed| init(&many, &quarter, data(seed, 1), 0.0)).collect();
    for (i, a) in by_seed.iter().enumerate() {
        assert!(by_seed[i + 1..].iter().all(|b| a != b), "seed {i}");
    }
}

/// More than 64 states (the successor marks span several words): a chain
/// of 130 states that moves on at every frame (stay 0), so that the path
/// is state t at frame t, with posterior 1 by hand and a likelihood that is
/// the sum of its emissions' logarithms. One state carries all the mass
/// at each frame, so nothing can be rounded away and no log space is needed.
#[test]
fn a_chain_longer_than_one_word_of_marks_by_hand() {
    let k = 130;
    let m = chain(k, 0.0, 3);
    let t_len = 120;
    let frames: Vec<[u8; 3]> = (0..t_len).map(|t| [(t % 2) as u8, (t % 3 == 0) as u8, 1]).collect();
    let s = Sequence::from_rows(&frames).unwrap();
    let mut want = 0.0;
    for (t, y) in frames.iter().enumerate() {
        for ff in 0..3 {
            let p = m.probabilities().unwrap()[(m.group(t), ff)];
            want += if y[ff] == 1 { p.ln() } else { (1.0 - p).ln() };
        }
    }
    let p = m.posterior(&s).unwrap();
    assert!((p.log_likelihood - want).abs() < 1e-12 * want.abs(), "{} vs {want}", p.log_likelihood);
    for t in 0..t_len {
        assert!((p.smoothed[(t, t)] - 1.0).abs() < 1e-12, "t {t}");
    }
    let cfg = SparseFitConfig::new().with_max_iterations(0).with_parallelism(Par::Seq);
    assert_eq!(m.fit(std::slice::from_ref(&s), &cfg).unwrap().log_space_sequences, 0);
}

/// SQUAREM on a fit whose tied stays converge slowly (a chain of long,
/// tied phases with weak emissions): the objective never falls, the tying
/// is kept exactly, and it stops at plain EM's optimum in far fewer
/// E-steps; a structural zero stays zero.
#[test]
fn squarem_reaches_plain_em_in_fewer_e_steps() {
    let sharp = chain(6, 0.97, 4);
    let truth = sharp
        .with_emission(Mat::from_fn(3, 4, |g, f| 0.5 + 0.4 * (sharp.probabilities().unwrap()[(g, f)] - 0.5)))
        .unwrap();
    let dense = truth.to_dense().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let seqs: Vec<Sequence> = (0..8).map(|_| dense.sample(200, &mut rng).observations).collect();
    // Start from stays of 0.6, emissions blurred towards 1/2.
    let e = Mat::from_fn(3, 4, |g, f| 0.5 + 0.5 * (truth.probabilities().unwrap()[(g, f)] - 0.5));
    let rows = (0..6).map(|i| if i + 1 < 6 { vec![(i, 0.6), (i + 1, 0.4)] } else { vec![(i, 1.0)] }).collect();
    let mut start = vec![0.0; 6];
    start[0] = 1.0;
    let init = SparseHmm::new(start, rows, (0..6).map(|i| i / 2).collect(), e).unwrap();
    let stays = TransitionLearning::TiedStay { groups: (0..6).map(|i| (i + 1 < 6).then_some(i / 2)).collect() };
    let cfg = learn(false, stays, true).with_tolerance(1e-12).with_max_iterations(5000);
    let plain = init.fit(&seqs, &cfg).unwrap();
    let fast = init.fit(&seqs, &cfg.clone().with_acceleration(hmm_core::Acceleration::Squarem)).unwrap();
    assert!(matches!(plain.stop, StopReason::Converged { .. }) && matches!(fast.stop, StopReason::Converged { .. }));
    assert_eq!(plain.e_steps, plain.iterations);
    assert!(fast.e_steps >= fast.iterations);
    // 34 against 64 E-steps.
    assert!(3 * fast.e_steps < 2 * plain.e_steps, "{} vs {}", fast.e_steps, plain.e_steps);
    assert!(fast.trace.windows(2).all(|w| w[1] >= w[0]), "{:?}", fast.trace);
    let (a, b) = (plain.log_likelihood, fast.log_likelihood);
    assert!((a - b).abs() < 1e-6 * a.abs(), "{a} vs {b}");
    for g in 0..3 {
        let (s0, s1) = (fast.model.transition(2 * g, 2 * g), fast.model.transition(2 * g + 1, 2 * g + 1));
        if 2 * g + 1 < 5 {
            assert_eq!(s0, s1, "group {g}");
        }
        assert!((s0 - plain.model.transition(2 * g, 2 * g)).abs() < 1e-3);
    }
    assert_eq!(fast.model.transition(0, 2), 0.0);
    assert_eq!(fast.model.start()[1], 0.0);
}
