//! Silent states of the sparse model against brute force: every path of
//! emitting states and every silent path between two frames enumerated,
//! each weighed by its edges and the frames' emissions; against the same
//! model with its silent states eliminated (`to_dense`) run by the dense
//! engine; its EM against expected counts from that enumeration; its
//! online filter against the offline one.
#![allow(clippy::needless_range_loop)]

use crate::common;

use common::*;
use hmm_core::sparse::{SparseFitConfig, SparseLearn, TransitionLearning};
use hmm_core::{HmmError, Mat, Par, Sequence, SparseHmm, sparse};
use proptest::prelude::*;

/// A random model of `e` emitting and `s` silent states: every row a
/// random non-empty set of edges (silent rows only to emitting states or to
/// higher silent ones), weights 1 to 4, `g` emission groups, start on the
/// emitting states.
pub(crate) fn silent_model(e: usize, s: usize, f: usize) -> impl Strategy<Value = SparseHmm> {
    let k = e + s;
    let row = move |i: usize| {
        prop::collection::vec((any::<bool>(), 1u8..=4), k).prop_map(move |v| {
            let allowed = |j: usize| i < e || j < e || j > i;
            let mut edges: Vec<(usize, u8)> =
                v.iter().enumerate().filter(|&(j, (on, _))| *on && allowed(j)).map(|(j, &(_, w))| (j, w)).collect();
            if edges.is_empty() {
                edges.push((i % e, 1));
            }
            let total: f64 = edges.iter().map(|&(_, w)| f64::from(w)).sum();
            edges.into_iter().map(|(j, w)| (j, f64::from(w) / total)).collect::<Vec<_>>()
        })
    };
    let rows: Vec<_> = (0..k).map(row).collect();
    (1usize..=e).prop_flat_map(move |g| {
        (
            prop::collection::vec(1u8..=3, e),
            rows.clone(),
            prop::collection::vec(0..g, e),
            prop::collection::vec(prop::collection::vec(prop::sample::select(vec![0.1, 0.3, 0.5, 0.8, 0.95]), f), g),
        )
            .prop_map(move |(st, t, groups, em)| {
                let total: f64 = st.iter().map(|&x| f64::from(x)).sum();
                let mut start: Vec<f64> = st.iter().map(|&x| f64::from(x) / total).collect();
                start.resize(k, 0.0);
                let mut gr: Vec<Option<usize>> = groups.into_iter().map(Some).collect();
                gr.resize(k, None);
                let em = Mat::from_fn(em.len(), f, |i, j| em[i][j]);
                SparseHmm::with_silent_states(start, t, gr, em).unwrap()
            })
    })
}

fn tiny_silent() -> impl Strategy<Value = (SparseHmm, Sequence)> {
    (1usize..=3, 1usize..=3, 1usize..=3, 1usize..=5)
        .prop_flat_map(|(e, s, f, t)| (silent_model(e, s, f), sequence(t, f)))
}

/// Every silent path from emitting state `i` to emitting state `j`: the
/// edge indices along it (several silent states at most once each, in
/// increasing order).
pub(crate) fn paths(m: &SparseHmm, i: usize, j: usize) -> Vec<Vec<usize>> {
    let mut out = Vec::new();
    let mut stack: Vec<(usize, Vec<usize>)> = vec![(i, vec![])];
    while let Some((at, edges)) = stack.pop() {
        for (d, _) in m.edges(at) {
            let e = m.edge_index(at, d).unwrap();
            let mut next = edges.clone();
            next.push(e);
            if m.is_silent(d) {
                stack.push((d, next));
            } else if d == j {
                out.push(next);
            }
        }
    }
    out
}

struct Enumerated {
    loglik: f64,
    gamma: Vec<Vec<f64>>,
    xi: Vec<f64>,
    best: f64,
}

/// The brute force: every emitting path and every silent path between two frames.
fn enumerate(m: &SparseHmm, s: &Sequence) -> Enumerated {
    let (e_n, t_len) = (m.n_emitting(), s.len());
    let emit = |st: usize, t: usize| -> f64 {
        let g = m.emission_group(st).unwrap();
        s.frame(t)
            .iter()
            .enumerate()
            .map(
                |(f, &y)| {
                    if y == 1 { m.probabilities().unwrap()[(g, f)] } else { 1.0 - m.probabilities().unwrap()[(g, f)] }
                },
            )
            .product()
    };
    let prob = m.transition_values();
    let mut links = vec![vec![Vec::new(); e_n]; e_n];
    for i in 0..e_n {
        for j in 0..e_n {
            links[i][j] = paths(m, i, j);
        }
    }
    let (mut total, mut best) = (0.0, 0.0f64);
    let mut gamma = vec![vec![0.0; e_n]; t_len];
    let mut xi = vec![0.0; m.n_edges()];
    for code in 0..e_n.pow(t_len as u32) {
        let mut path = vec![0; t_len];
        let mut c = code;
        for st in path.iter_mut().rev() {
            *st = c % e_n;
            c /= e_n;
        }
        // Every choice of silent path between consecutive frames.
        let mut partial: Vec<(f64, Vec<usize>)> = vec![(m.start()[path[0]] * emit(path[0], 0), vec![])];
        for t in 1..t_len {
            let mut next = Vec::new();
            for (p, used) in &partial {
                for route in &links[path[t - 1]][path[t]] {
                    let q: f64 = route.iter().map(|&e| prob[e]).product();
                    let mut u = used.clone();
                    u.extend(route);
                    next.push((p * q * emit(path[t], t), u));
                }
            }
            partial = next;
        }
        let mut best_here = 0.0f64;
        for (p, used) in &partial {
            total += p;
            for t in 0..t_len {
                gamma[t][path[t]] += p;
            }
            for &e in used {
                xi[e] += p;
            }
            best_here = best_here.max(*p);
        }
        // The Viterbi path maximises over silent routes too.
        best = best.max(best_here);
    }
    for row in gamma.iter_mut() {
        row.iter_mut().for_each(|v| *v /= total);
    }
    xi.iter_mut().for_each(|v| *v /= total);
    Enumerated { loglik: total.ln(), gamma, xi, best: best.ln() }
}

/// The posterior (smoothed marginals and expected edge counts, by the
/// engine and by the log-space reference) and the Viterbi path's
/// log-probability of `s` under `m` against brute force: `gamma[t][j]` of
/// the emitting states (0 on the silent ones), `xi` per edge, `best`; the
/// path is one emitting state per frame.
pub(crate) fn posterior_and_viterbi_as(
    m: &SparseHmm,
    s: &Sequence,
    gamma: &[Vec<f64>],
    xi: &[f64],
    best: f64,
) -> Result<(), TestCaseError> {
    let e_n = m.n_emitting();
    let p = m.posterior(s).unwrap();
    let (g_ref, xi_ref, _) = sparse::reference::posterior(m, s);
    prop_assert_eq!(p.smoothed.nrows(), s.len());
    for t in 0..s.len() {
        for j in 0..m.n_states() {
            let want = if j < e_n { gamma[t][j] } else { 0.0 };
            prop_assert!((p.smoothed[(t, j)] - want).abs() < 1e-10, "gamma {t} {j}");
            prop_assert!((g_ref[(t, j)] - want).abs() < 1e-10, "reference gamma {t} {j}");
        }
    }
    for e in 0..m.n_edges() {
        prop_assert!(
            (p.expected_transitions[e] - xi[e]).abs() < 1e-10,
            "edge {e}: {} vs {}",
            p.expected_transitions[e],
            xi[e]
        );
        prop_assert!((xi_ref[e] - xi[e]).abs() < 1e-10, "reference edge {e}");
    }
    let v = m.viterbi(s).unwrap();
    prop_assert!((v.log_probability - best).abs() < 1e-10, "{} vs {best}", v.log_probability);
    prop_assert_eq!(v.states.len(), s.len());
    prop_assert!(v.states.iter().all(|&j| j < e_n));
    Ok(())
}

proptest! {
    #![proptest_config(config(300))]

    /// Likelihood, filter, posterior, expected edge counts and Viterbi
    /// against enumeration, by the scaled engine and by the log-space
    /// reference; the eliminated dense model gives the same likelihood,
    /// filter and smoothed marginals.
    #[test]
    fn silent_states_are_exact((m, s) in tiny_silent()) {
        let b = enumerate(&m, &s);
        let e_n = m.n_emitting();
        let ll = m.log_likelihood(&s).unwrap();
        prop_assert!((ll - b.loglik).abs() < 1e-10, "{ll} vs {}", b.loglik);
        prop_assert!((sparse::reference::log_forward(&m, &s).1 - b.loglik).abs() < 1e-10);
        posterior_and_viterbi_as(&m, &s, &b.gamma, &b.xi, b.best)?;
        let dense = m.to_dense().unwrap();
        prop_assert_eq!(dense.n_states(), e_n);
        prop_assert!((dense.log_likelihood(&s).unwrap() - b.loglik).abs() < 1e-10);
        let f = m.filter(&s).unwrap().filtered;
        let fd = dense.filter(&s).unwrap().filtered;
        for t in 0..s.len() {
            for j in 0..m.n_states() {
                let want = if j < e_n { fd[(t, j)] } else { 0.0 };
                prop_assert!((f[(t, j)] - want).abs() < 1e-10, "filter {t} {j}");
            }
        }
        // (The eliminated model sums over the silent routes between two
        // frames, where Viterbi maximises over them: their paths differ.)
    }

    /// The online filter equals the offline one frame by frame, and
    /// `propagate` pushes a belief through the silent states as the
    /// eliminated dense model does.
    #[test]
    fn silent_states_online_and_ahead((m, s) in tiny_silent(), d in 0usize..3) {
        let off = m.filter(&s).unwrap().filtered;
        let mut on = m.online();
        for t in 0..s.len() {
            let b = on.update(s.frame(t)).unwrap().to_vec();
            for j in 0..m.n_states() {
                prop_assert!((b[j] - off[(t, j)]).abs() < 1e-12, "t {t} state {j}");
            }
        }
        let dense = m.to_dense().unwrap();
        let ahead = m.propagate(on.belief(), d);
        let dense_ahead = dense.propagate(&on.belief()[..m.n_emitting()], d);
        for j in 0..m.n_states() {
            let want = if j < m.n_emitting() { dense_ahead[j] } else { 0.0 };
            prop_assert!((ahead[j] - want).abs() < 1e-12, "ahead {j}");
        }
    }

    /// One EM step with every edge learned is the enumeration's expected
    /// counts, normalised per row; the objective never falls over a fit.
    #[test]
    fn silent_em_is_the_enumerations_m_step((m, s) in tiny_silent()) {
        let seqs = vec![s.clone(), s];
        let cfg = SparseFitConfig::new()
            .with_emission_floor(0.0)
            .with_learn(SparseLearn { start: true, transitions: TransitionLearning::Free, emission: true })
            .with_parallelism(Par::Seq);
        let (_, next) = m.em_step(&seqs, &cfg).unwrap();
        let b = enumerate(&m, &seqs[0]);
        for i in 0..m.n_states() {
            let r: Vec<usize> = m.edges(i).map(|(j, _)| m.edge_index(i, j).unwrap()).collect();
            let total: f64 = r.iter().map(|&e| b.xi[e]).sum();
            if total > 1e-9 {
                for &e in &r {
                    let want = b.xi[e] / total;
                    prop_assert!((next.transition_values()[e] - want).abs() < 1e-9, "edge {e}");
                }
            }
        }
        let fit = m.fit(&seqs, &cfg.clone().with_max_iterations(15)).unwrap();
        prop_assert!(fit.trace.windows(2).all(|w| w[1] >= w[0] - 1e-9 * w[0].abs() - 1e-12), "{:?}", fit.trace);
    }

    /// One frame ahead through the silent states: `expect_next` is the
    /// eliminated dense model's `A v` on the emitting states, and the
    /// adjoint of `propagate`.
    #[test]
    fn expect_next_passes_through_silent_states(m in silent_model(3, 3, 2), v in prop::collection::vec(0.0..1.0f64, 6), p in prop::collection::vec(0.01..1.0f64, 3)) {
        let e_n = m.n_emitting();
        let dense = m.to_dense().unwrap();
        let got = m.expect_next(&v);
        let want = dense.expect_next(&v[..e_n]);
        for i in 0..e_n {
            prop_assert!((got[i] - want[i]).abs() < 1e-12, "{} vs {}", got[i], want[i]);
        }
        let mut q = p.clone();
        q.resize(m.n_states(), 0.0);
        let ahead = m.propagate(&q, 1);
        let lhs: f64 = (0..e_n).map(|i| q[i] * got[i]).sum();
        let rhs: f64 = (0..e_n).map(|i| ahead[i] * v[i]).sum();
        prop_assert!((lhs - rhs).abs() < 1e-12);
    }

    /// A sequence gets the same bits alone and in a batch with others.
    #[test]
    fn silent_lanes_are_independent(m in silent_model(3, 3, 2), a in sequence(5, 2), b in sequence(3, 2), c in sequence(5, 2)) {
        let alone = m.posterior(&a).unwrap();
        let batch = m.posteriors(&[b, a.clone(), c], Par::Seq).unwrap();
        prop_assert_eq!(&alone.smoothed, &batch[1].smoothed);
        prop_assert_eq!(&alone.expected_transitions, &batch[1].expected_transitions);
        prop_assert_eq!(alone.log_likelihood.to_bits(), batch[1].log_likelihood.to_bits());
    }
}

/// A chain whose middle step may be skipped through a silent state:
/// `a -> skip? -> b -> c` by hand. From `a`, a silent state `s` goes to `b`
/// with 1/2 or past it to `c` with 1/2; `a` has no other edge. With exact
/// emissions (each state shows its own feature), the frames a, c say the
/// step was skipped: the edge `s -> c` is used once, `s -> b` never.
#[test]
fn a_skipped_step_by_hand() {
    let start = vec![1.0, 0.0, 0.0, 0.0];
    let rows = vec![vec![(3, 1.0)], vec![(2, 1.0)], vec![(2, 1.0)], vec![(1, 0.5), (2, 0.5)]];
    let groups = vec![Some(0), Some(1), Some(2), None];
    let e = Mat::from_fn(3, 3, |g, f| if g == f { 0.999 } else { 0.001 });
    let m = SparseHmm::with_silent_states(start, rows, groups, e).unwrap();
    assert_eq!((m.n_states(), m.n_emitting(), m.group(3), m.emission_group(3)), (4, 3, usize::MAX, None));
    let s = Sequence::from_rows(&[[1u8, 0, 0], [0, 0, 1]]).unwrap();
    let p = m.posterior(&s).unwrap();
    let edge = |i, j| p.expected_transitions[m.edge_index(i, j).unwrap()];
    // b shows the frame 0, 0, 1 with 0.999 x 0.001 x 0.001, c with 0.999^3.
    let (pb, pc) = (0.999 * 0.001 * 0.001, 0.999f64.powi(3));
    let via_b = pb / (pb + pc);
    assert!((edge(0, 3) - 1.0).abs() < 1e-12);
    assert!((edge(3, 1) - via_b).abs() < 1e-12 && (edge(3, 2) - (1.0 - via_b)).abs() < 1e-12);
    assert!((p.smoothed[(1, 2)] - (1.0 - via_b)).abs() < 1e-12 && (p.smoothed[(1, 1)] - via_b).abs() < 1e-12);
    // The eliminated model: a goes to b or c with one half each.
    let d = m.to_dense().unwrap();
    assert_eq!((d.transitions()[(0, 1)], d.transitions()[(0, 2)]), (0.5, 0.5));
    // Two frames ahead of a: b then c (1/2), or c (1/2) staying.
    assert_eq!(m.propagate(&[1.0, 0.0, 0.0, 0.0], 2), vec![0.0, 0.0, 1.0, 0.0]);
}

/// Bad layouts of silent states are named.
#[test]
fn silent_layouts_are_checked() {
    let e = Mat::from_fn(1, 1, |_, _| 0.5);
    let build = |start: Vec<f64>, rows: Vec<Vec<(usize, f64)>>, groups: Vec<Option<usize>>| {
        SparseHmm::with_silent_states(start, rows, groups, e.clone())
    };
    // A silent state before an emitting one.
    let r = build(vec![0.0, 1.0], vec![vec![(1, 1.0)], vec![(1, 1.0)]], vec![None, Some(0)]);
    assert!(matches!(r, Err(HmmError::InvalidOption { option: "groups", .. })), "{r:?}");
    // Every state silent.
    let r = build(vec![0.0], vec![vec![(0, 1.0)]], vec![None]);
    assert!(matches!(r, Err(HmmError::InvalidOption { option: "groups", .. })));
    // A silent self-loop, and a silent edge back to a lower silent state.
    let r = build(vec![1.0, 0.0], vec![vec![(1, 1.0)], vec![(1, 1.0)]], vec![Some(0), None]);
    assert!(matches!(r, Err(HmmError::BadEdge { row: 1, col: 1, .. })), "{r:?}");
    let r = build(vec![1.0, 0.0, 0.0], vec![vec![(1, 1.0)], vec![(2, 1.0)], vec![(1, 1.0)]], vec![Some(0), None, None]);
    assert!(matches!(r, Err(HmmError::BadEdge { row: 2, col: 1, .. })), "{r:?}");
    // Start mass on a silent state.
    let r = build(vec![0.5, 0.5], vec![vec![(1, 1.0)], vec![(0, 1.0)]], vec![Some(0), None]);
    assert!(matches!(r, Err(HmmError::NotAProbability { col: 1, .. })), "{r:?}");
    // Fine: a silent hub.
    assert!(build(vec![1.0, 0.0], vec![vec![(1, 1.0)], vec![(0, 1.0)]], vec![Some(0), None]).is_ok());
}

/// A mass rounded away in scaled arithmetic that later frames could bring
/// back sends the sequence to exact log space, through a silent state as
/// through an edge (the engine's own test of the same name, with the edge
/// `1 -> 0` routed through a silent hub): the public posterior is the
/// log-space reference's.
#[test]
fn a_rounded_away_mass_through_a_silent_state_is_recomputed_exactly() {
    let f = 296;
    let rows = vec![vec![(0, 1.0)], vec![(1, 0.99), (2, 0.01)], vec![(0, 1.0)]];
    let e = Mat::from_fn(2, f, |g, _| if g == 0 { 0.9 } else { 0.1 });
    let m = SparseHmm::with_silent_states(vec![0.5, 0.5, 0.0], rows, vec![Some(0), Some(1), None], e).unwrap();
    let frame = |ones: usize| (0..f).map(|j| u8::from(j < ones)).collect::<Vec<u8>>();
    let (strong, revive) = (frame(f), frame(80));
    for tail in [&strong, &revive] {
        let frames = [strong.clone(), strong.clone(), tail.clone(), tail.clone(), tail.clone()].concat();
        let s = Sequence::new(f, frames).unwrap();
        let (g, xi, ll) = sparse::reference::posterior(&m, &s);
        let p = m.posterior(&s).unwrap();
        assert!((p.log_likelihood - ll).abs() < 1e-9 * ll.abs());
        for t in 0..5 {
            for j in 0..3 {
                assert!((p.smoothed[(t, j)] - g[(t, j)]).abs() < 1e-12, "t {t} state {j}");
            }
        }
        for (a, b) in p.expected_transitions.iter().zip(&xi) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
    }
}

use hmm_core::sparse::{EdgeTerm, ParametricEdges};

fn term(coefficient: f64, factors: &[usize]) -> EdgeTerm {
    EdgeTerm { coefficient, factors: factors.to_vec() }
}

/// Every row its own categorical, one parameter per edge: parametric
/// learning is free learning, iteration by iteration.
#[test]
fn one_parameter_per_edge_is_free_learning() {
    use proptest::strategy::{Strategy, ValueTree};
    let mut runner = proptest::test_runner::TestRunner::new(config(1));
    for _ in 0..20 {
        let (m, s) = tiny_silent().new_tree(&mut runner).unwrap().current();
        let seqs = vec![s.clone(), s];
        let mut categoricals = Vec::new();
        let mut values = Vec::new();
        let mut edges = Vec::new();
        for i in 0..m.n_states() {
            let mut members = Vec::new();
            for (j, p) in m.edges(i) {
                members.push(values.len());
                edges.push((i, j, vec![term(1.0, &[values.len()])]));
                values.push(p);
            }
            categoricals.push(members);
        }
        let base = SparseFitConfig::new().with_emission_floor(0.0).with_max_iterations(4).with_parallelism(Par::Seq);
        let learn = |transitions| SparseLearn { start: true, transitions, emission: true };
        let free = m.fit(&seqs, &base.clone().with_learn(learn(TransitionLearning::Free))).unwrap();
        let spec = ParametricEdges { categoricals, values, edges };
        let para = m.fit(&seqs, &base.with_learn(learn(TransitionLearning::Parametric(spec.clone())))).unwrap();
        for (a, b) in free.trace.iter().zip(&para.trace) {
            assert!((a - b).abs() < 1e-9 * a.abs().max(1.0), "{:?} vs {:?}", free.trace, para.trace);
        }
        for (e, (&a, &b)) in free.model.transition_values().iter().zip(para.model.transition_values()).enumerate() {
            assert!((a - b).abs() < 1e-9, "edge {e}: {a} vs {b}");
        }
        // The parameters are the edges' probabilities.
        let at = spec.probabilities(&para.parameters);
        for ((i, j, _), p) in spec.edges.iter().zip(at) {
            assert!((para.model.transition(*i, *j) - p).abs() < 1e-12);
        }
    }
}

/// A task of three steps a, b, c after a start row `r`, each step skipped
/// with one shared probability through a silent "next step begins" state:
/// `begin_k -> step k` with `done`, `-> begin_k+1` with `skip` (and
/// `begin_3`, after the task, to an end state). Exact emissions make every
/// decision visible: the frames r a c skip b once in three decisions, r b c
/// skip a once in three, so `skip = 2 / 6`; r a b c (three kept) brings it
/// to 2 / 9.
#[test]
fn a_shared_skip_rate_by_hand() {
    // States: r 0, a 1, b 2, c 3, end 4 (emitting); begin_0 5, begin_1 6, begin_2 7 (silent).
    let (done, skip) = (0, 1);
    let start = vec![1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let rows = vec![
        vec![(5, 1.0)],
        vec![(6, 1.0)],
        vec![(7, 1.0)],
        vec![(4, 1.0)],
        vec![(4, 1.0)],
        vec![(1, 0.5), (6, 0.5)],
        vec![(2, 0.5), (7, 0.5)],
        vec![(3, 0.5), (4, 0.5)],
    ];
    let groups = vec![Some(0), Some(1), Some(2), Some(3), Some(4), None, None, None];
    let e = Mat::from_fn(5, 5, |g, f| if g == f { 0.999 } else { 0.001 });
    let m = SparseHmm::with_silent_states(start, rows, groups, e).unwrap();
    let spec = ParametricEdges {
        categoricals: vec![vec![done, skip]],
        values: vec![0.5, 0.5],
        edges: vec![
            (5, 1, vec![term(1.0, &[done])]),
            (5, 6, vec![term(1.0, &[skip])]),
            (6, 2, vec![term(1.0, &[done])]),
            (6, 7, vec![term(1.0, &[skip])]),
            (7, 3, vec![term(1.0, &[done])]),
            (7, 4, vec![term(1.0, &[skip])]),
        ],
    };
    let onehot = |rows: &[usize]| {
        Sequence::new(5, rows.iter().flat_map(|&r| (0..5).map(move |f| u8::from(f == r))).collect()).unwrap()
    };
    let cfg = |spec: &ParametricEdges| {
        SparseFitConfig::new()
            .with_emission_floor(0.0)
            .with_max_iterations(1)
            .with_learn(SparseLearn {
                start: false,
                transitions: TransitionLearning::Parametric(spec.clone()),
                emission: false,
            })
            .with_parallelism(Par::Seq)
    };
    let two = [onehot(&[0, 1, 3]), onehot(&[0, 2, 3])];
    let r = m.fit(&two, &cfg(&spec)).unwrap();
    assert!((r.parameters[skip] - 2.0 / 6.0).abs() < 1e-3, "{:?}", r.parameters);
    let three = [onehot(&[0, 1, 3]), onehot(&[0, 2, 3]), onehot(&[0, 1, 2, 3])];
    let r = m.fit(&three, &cfg(&spec)).unwrap();
    assert!((r.parameters[skip] - 2.0 / 9.0).abs() < 1e-3, "{:?}", r.parameters);
    assert!((r.model.transition(5, 6) - 2.0 / 9.0).abs() < 1e-3 && (r.model.transition(7, 3) - 7.0 / 9.0).abs() < 1e-3);
    // Fitted to the end, the rate stays put (the decisions are certain).
    let cfg20 = cfg(&spec).with_max_iterations(20);
    let r = m.fit(&three, &cfg20).unwrap();
    assert!((r.parameters[skip] - 2.0 / 9.0).abs() < 1e-3, "{:?}", r.parameters);
    assert!(r.trace.windows(2).all(|w| w[1] >= w[0] - 1e-12));
    // Bad specifications are named.
    let mut partial = spec.clone();
    partial.edges.pop();
    let e = m.fit(&three, &cfg(&partial)).unwrap_err().to_string();
    assert!(e.contains("state 7 has 1 of its 2 edges parametric"), "{e}");
    let mut off = spec.clone();
    off.edges[0].2 = vec![term(0.5, &[done])];
    assert!(m.fit(&three, &cfg(&off)).unwrap_err().to_string().contains("sum to"));
    let mut missing = spec.clone();
    missing.edges.push((0, 3, vec![term(1.0, &[done])]));
    assert!(m.fit(&three, &cfg(&missing)).unwrap_err().to_string().contains("not an edge"));
    let mut orphan = spec;
    orphan.values.push(0.0);
    assert!(m.fit(&three, &cfg(&orphan)).unwrap_err().to_string().contains("belongs to no categorical"));
}
