//! Baum-Welch properties.
#![allow(clippy::needless_range_loop)]

use crate::common;

use common::*;
use hmm_core::{
    BernoulliHmm, FitConfig, HmmError, Learn, Par, SEGMENT_LEAK, Sequence, StopReason, fit, random_model,
    segmental_model,
};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn data(m: &BernoulliHmm, n: usize, len: usize, seed: u64) -> Vec<Sequence> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|i| m.sample(1 + (len + i) % (len + 1), &mut rng).observations).collect()
}

fn non_decreasing(trace: &[f64]) -> bool {
    trace.windows(2).all(|w| w[1] >= w[0] - 1e-10 * w[0].abs().max(1.0))
}

proptest! {
    #![proptest_config(config(40))]

    #[test]
    fn trace_never_decreases(truth in (1usize..=3, 1usize..=4).prop_flat_map(|(k, f)| model(k, f)),
                             k in 1usize..=6, seed in 0u64..1000, floor in prop::sample::select(vec![0.0, 1e-6, 0.05])) {
        let seqs = data(&truth, 40, 8, seed);
        let cfg = FitConfig::new(k).with_seed(seed).with_max_iterations(30).with_tolerance(0.0)
            .with_emission_floor(floor).with_parallelism(Par::Seq);
        let r = fit(&seqs, &cfg).unwrap();
        prop_assert!(non_decreasing(&r.trace), "{:?}", r.trace);
        prop_assert!(r.trace.iter().all(|v| v.is_finite()));
        prop_assert_eq!(r.trace.len(), r.iterations + 1);
        let ll: f64 = r.model.log_likelihoods(&seqs, Par::Seq).unwrap().iter().sum();
        prop_assert!((ll - r.log_likelihood).abs() < 1e-9 * ll.abs());
        prop_assert!((ll - r.trace[r.iterations]).abs() < 1e-9 * ll.abs());
        let e = r.model.emission();
        for i in 0..k { for j in 0..truth.n_features() {
            prop_assert!(e[(i, j)].is_finite() && e[(i, j)] >= floor && e[(i, j)] <= 1.0 - floor);
        }}
    }

    #[test]
    fn map_objective_never_decreases(seed in 0u64..1000) {
        let truth = hmm_core::random_model(3, 4, seed, 0, 0.0).unwrap();
        let seqs = data(&truth, 30, 6, seed);
        let cfg = FitConfig::new(4).with_seed(seed).with_max_iterations(25).with_tolerance(0.0)
            .with_pseudocounts(0.5, 0.3, 0.2).with_parallelism(Par::Seq);
        let r = fit(&seqs, &cfg).unwrap();
        prop_assert!(non_decreasing(&r.trace), "{:?}", r.trace);
    }

    #[test]
    fn thread_count_does_not_change_results(seed in 0u64..1000) {
        let truth = hmm_core::random_model(3, 5, seed, 1, 0.0).unwrap();
        let seqs = data(&truth, 300, 12, seed);
        let base = FitConfig::new(5).with_seed(seed).with_max_iterations(8).with_restarts(2);
        let a = fit(&seqs, &base.clone().with_parallelism(Par::Seq)).unwrap();
        let b = fit(&seqs, &base.clone().with_parallelism(Par::rayon(2))).unwrap();
        let c = fit(&seqs, &base.with_parallelism(Par::rayon(3))).unwrap();
        prop_assert_eq!(&a.trace, &b.trace);
        prop_assert_eq!(&a.trace, &c.trace);
        prop_assert!(a.model == b.model && a.model == c.model);
    }
}

#[test]
fn recovers_a_well_separated_model() {
    let truth = BernoulliHmm::from_rows(
        &[0.7, 0.3],
        &[vec![0.9, 0.1], vec![0.2, 0.8]],
        &[vec![0.95, 0.05, 0.9], vec![0.05, 0.9, 0.1]],
    )
    .unwrap();
    let seqs = data(&truth, 400, 30, 1);
    let r = fit(&seqs, &FitConfig::new(2).with_seed(3).with_restarts(3)).unwrap();
    assert!(matches!(r.stop, StopReason::Converged { .. }), "{:?}", r.stop);
    // Match states by their first emission.
    let e = r.model.emission();
    let (s0, s1) = if e[(0, 0)] > e[(1, 0)] { (0, 1) } else { (1, 0) };
    assert!((e[(s0, 0)] - 0.95).abs() < 0.03 && (e[(s1, 1)] - 0.9).abs() < 0.03);
    assert!((r.model.transitions()[(s0, s0)] - 0.9).abs() < 0.03);
    assert!((r.model.transitions()[(s1, s1)] - 0.8).abs() < 0.03);
    let truth_ll: f64 = truth.log_likelihoods(&seqs, Par::Seq).unwrap().iter().sum();
    assert!(r.log_likelihood >= truth_ll - 1.0);
}

#[test]
fn more_states_than_frames_and_empty_states_stay_finite() {
    let truth = BernoulliHmm::from_rows(&[1.0], &[vec![1.0]], &[vec![0.5, 0.5]]).unwrap();
    let seqs = data(&truth, 3, 1, 0);
    let r = fit(&seqs, &FitConfig::new(64).with_seed(0).with_max_iterations(50)).unwrap();
    assert!(r.trace.iter().all(|v| v.is_finite()));
    assert!(non_decreasing(&r.trace));
    let e = r.model.emission();
    assert!((0..64).all(|i| (0..2).all(|j| e[(i, j)].is_finite())));
    // Sequences of length 1: nothing constrains the transitions, every row stays stochastic.
    for i in 0..64 {
        let s: f64 = (0..64).map(|j| r.model.transitions()[(i, j)]).sum();
        assert!((s - 1.0).abs() < 1e-12);
    }
    // A model that puts no start mass on some states leaves them empty, and says so.
    let mut start = vec![0.0; 4];
    start[0] = 1.0;
    let init = BernoulliHmm::from_rows(
        &start,
        &[vec![1.0, 0.0, 0.0, 0.0], vec![0.25; 4], vec![0.25; 4], vec![0.25; 4]],
        &vec![vec![0.5, 0.5]; 4],
    )
    .unwrap();
    let r = fit(&seqs, &FitConfig::new(4).with_initial_model(init.clone()).with_max_iterations(5)).unwrap();
    assert_eq!(r.empty_states, vec![1, 2, 3]);
    for i in 1..4 {
        for j in 0..2 {
            assert_eq!(r.model.emission()[(i, j)], init.emission()[(i, j)]);
        }
    }
}

#[test]
fn learn_flags_freeze_parameters() {
    let truth = hmm_core::random_model(3, 4, 1, 0, 0.0).unwrap();
    let seqs = data(&truth, 50, 10, 2);
    let init = hmm_core::random_model(3, 4, 7, 0, 1e-6).unwrap();
    let cfg = FitConfig::new(3)
        .with_initial_model(init.clone())
        .with_learn(Learn { start: false, transitions: true, emission: false })
        .with_max_iterations(10);
    let r = fit(&seqs, &cfg).unwrap();
    assert_eq!(r.model.start(), init.start());
    assert_eq!(r.model.emission(), init.emission());
    assert_ne!(r.model.transitions(), init.transitions());
    // Frozen transitions stay to the bit (no flush or renormalisation of
    // what is not learned), also from rows that do not sum to exactly 1.
    let rows: Vec<Vec<f64>> =
        (0..3).map(|i| (0..3).map(|j| [0.7, 0.2, 0.1][(i + j) % 3] * (1.0 + 1e-15)).collect()).collect();
    let odd = BernoulliHmm::from_rows(
        init.start(),
        &rows,
        &(0..3).map(|i| (0..4).map(|j| init.emission()[(i, j)]).collect()).collect::<Vec<_>>(),
    )
    .unwrap();
    let cfg = FitConfig::new(3)
        .with_initial_model(odd.clone())
        .with_learn(Learn { start: true, transitions: false, emission: true })
        .with_max_iterations(5);
    let r = fit(&seqs, &cfg).unwrap();
    assert_eq!(r.model.transitions(), odd.transitions());
    assert_ne!(r.model.start(), odd.start());
}

#[test]
fn restarts_keep_the_best() {
    let truth = hmm_core::random_model(4, 5, 3, 0, 0.0).unwrap();
    let seqs = data(&truth, 100, 10, 4);
    let mut best_not_first = 0;
    for seed in 1..=4 {
        let r = fit(&seqs, &FitConfig::new(4).with_seed(seed).with_restarts(4).with_max_iterations(20)).unwrap();
        assert_eq!(r.restart_objectives.len(), 4);
        let best = r.restart_objectives.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(*r.trace.last().unwrap(), best);
        best_not_first += usize::from(r.restart_objectives[0] < best);
    }
    assert!(best_not_first > 0, "some seed's best restart is a later one");
    let r = fit(&seqs, &FitConfig::new(4).with_seed(1).with_restarts(4).with_max_iterations(20)).unwrap();
    // Each restart can be recomputed alone: restart r of seed s is random_model(.., s, r, ..).
    let alone = fit(
        &seqs,
        &FitConfig::new(4)
            .with_initial_model(hmm_core::random_model(4, 5, 1, 2, 1e-6).unwrap())
            .with_max_iterations(20),
    )
    .unwrap();
    assert_eq!(*alone.trace.last().unwrap(), r.restart_objectives[2]);
}

#[test]
fn bad_options_are_errors() {
    let truth = hmm_core::random_model(2, 2, 1, 0, 0.0).unwrap();
    let seqs = data(&truth, 5, 4, 0);
    let e = |c: FitConfig| match fit(&seqs, &c) {
        Err(HmmError::InvalidOption { option, .. }) => option,
        other => panic!("{other:?}"),
    };
    assert_eq!(e(FitConfig::new(0)), "n_states");
    for t in [f64::NAN, -1e-9, f64::INFINITY] {
        assert_eq!(e(FitConfig::new(2).with_tolerance(t)), "tolerance", "{t}");
    }
    assert_eq!(e(FitConfig::new(2).with_restarts(0)), "restarts");
    for floor in [0.5, -1e-9, f64::NAN] {
        assert_eq!(e(FitConfig::new(2).with_emission_floor(floor)), "emission_floor", "{floor}");
    }
    for bad in [-1.0, f64::NAN, f64::INFINITY] {
        assert_eq!(e(FitConfig::new(2).with_pseudocounts(bad, 0.0, 0.0)), "emission_pseudocount");
        assert_eq!(e(FitConfig::new(2).with_pseudocounts(0.0, bad, 0.0)), "transition_pseudocount");
        assert_eq!(e(FitConfig::new(2).with_pseudocounts(0.0, 0.0, bad)), "start_pseudocount");
    }
    assert_eq!(e(FitConfig::new(3).with_initial_model(truth.clone())), "init");
    let three = hmm_core::random_model(2, 3, 1, 0, 0.0).unwrap();
    assert_eq!(e(FitConfig::new(2).with_initial_model(three)), "init");
    assert_eq!(e(FitConfig::new(2).with_initial_model(truth.clone()).with_restarts(2)), "restarts");
    // The boundaries are accepted.
    let ok = FitConfig::new(2).with_tolerance(0.0).with_emission_floor(0.0).with_pseudocounts(0.0, 0.0, 0.0);
    assert!(fit(&seqs, &ok.with_max_iterations(2)).is_ok());
    assert_eq!(fit(&[], &FitConfig::new(2)).unwrap_err(), HmmError::NoSequences);
    let mixed = vec![seqs[0].clone(), Sequence::from_rows(&[[0u8, 1, 1]]).unwrap()];
    assert_eq!(
        fit(&mixed, &FitConfig::new(2)).unwrap_err(),
        HmmError::FeatureMismatch { sequence: 1, expected: 2, found: 3 }
    );
}

proptest! {
    #![proptest_config(config(40))]

    /// The flat start is a valid model for any sizes and lengths, every
    /// state is given to a segment, and fitting from it keeps the trace
    /// non-decreasing.
    #[test]
    fn segmental_init_is_valid_and_fits(k in 1usize..=20, len in 1usize..=9, seed in 0u64..1000) {
        let truth = random_model(3, 4, seed, 0, 0.05).unwrap();
        let seqs = data(&truth, 30, len, seed);
        let m = segmental_model(&seqs, k, seed, 0, 1e-3).unwrap();
        prop_assert_eq!(m.n_states(), k);
        prop_assert!((m.start().iter().sum::<f64>() - 1.0).abs() < 1e-12);
        for i in 0..k {
            let row: f64 = (0..k).map(|j| m.transitions()[(i, j)]).sum();
            prop_assert!((row - 1.0).abs() < 1e-12);
            for j in 0..4 {
                let e = m.emission()[(i, j)];
                prop_assert!((1e-3..=1.0 - 1e-3).contains(&e));
            }
        }
        prop_assert_eq!(&segmental_model(&seqs, k, seed, 0, 1e-3).unwrap(), &m);
        let cfg = FitConfig::new(k).with_segmental_init(seed).with_max_iterations(15).with_tolerance(0.0)
            .with_parallelism(Par::Seq);
        let r = fit(&seqs, &cfg).unwrap();
        prop_assert!(non_decreasing(&r.trace), "{:?}", r.trace);
        prop_assert!(r.trace.iter().all(|v| v.is_finite()));
    }
}

/// On sequences of 4 frames with K = 4, the flat start is the banded
/// left-to-right chain: state t emits the mean of frame t, starts are in
/// state 0, and each state moves on to the next one.
#[test]
fn segmental_init_follows_time() {
    let frames = [[1u8, 0], [0, 1], [1, 1], [0, 0]];
    let seqs: Vec<Sequence> = (0..10).map(|_| Sequence::new(2, frames.concat()).unwrap()).collect();
    let m = segmental_model(&seqs, 4, 3, 0, 1e-3).unwrap();
    let leak = SEGMENT_LEAK;
    assert!((m.start()[0] - 1.0 / (1.0 + 3.0 * leak)).abs() < 1e-12);
    for t in 0..4 {
        for j in 0..2 {
            let want = (10.0 * f64::from(frames[t][j]) + 0.5) / 11.0;
            assert!((m.emission()[(t, j)] - want).abs() < 1e-12, "state {t} feature {j}");
        }
        let next = (t + 1).min(3);
        let want = 1.0 / (1.0 + 3.0 * leak);
        assert!((m.transitions()[(t, next)] - want).abs() < 1e-12, "row {t}: {:?}", m.transitions().row(t));
    }
    // More states than frames: each frame's states share its segment, and
    // different restarts split the sequences differently.
    let a = segmental_model(&seqs, 8, 3, 0, 1e-3).unwrap();
    let b = segmental_model(&seqs, 8, 3, 1, 1e-3).unwrap();
    assert!(a.start()[0] + a.start()[1] > 0.99);
    assert_ne!(a, b);
    assert!(matches!(segmental_model(&[], 3, 0, 0, 0.0), Err(HmmError::NoSequences)));
    assert!(matches!(segmental_model(&seqs, 0, 0, 0, 0.0), Err(HmmError::NoStates)));
}

/// One MAP step of a hand-set model: the objective is the log-likelihood
/// plus `s ln pi_i + t ln a_ij + e (ln b + ln (1 - b))` summed, computed
/// here from the numbers; the M-step is `(counts + pseudocount) / (total +
/// n pseudocounts)` of the log-space reference's posteriors.
#[test]
fn map_step_of_a_hand_set_model() {
    let (pi, a, b) = ([0.6, 0.4], [[0.7, 0.3], [0.2, 0.8]], [0.9, 0.2]);
    let m = BernoulliHmm::from_rows(&pi, &[a[0].to_vec(), a[1].to_vec()], &[vec![b[0]], vec![b[1]]]).unwrap();
    let seqs =
        vec![Sequence::from_rows(&[[1u8], [1], [0], [1]]).unwrap(), Sequence::from_rows(&[[0u8], [0], [1]]).unwrap()];
    let (pe, pt, ps) = (0.5, 0.3, 0.2);
    let cfg = FitConfig::new(2).with_pseudocounts(pe, pt, ps).with_emission_floor(0.0).with_parallelism(Par::Seq);
    let step = hmm_core::em_step(&m, &seqs, &cfg).unwrap();
    let ln = f64::ln;
    let prior = ps * (ln(0.6) + ln(0.4))
        + pt * (ln(0.7) + ln(0.3) + ln(0.2) + ln(0.8))
        + pe * (ln(0.9) + ln(0.1) + ln(0.2) + ln(0.8));
    let ll: f64 = seqs.iter().map(|s| hmm_core::reference::log_forward(&m, s).1).sum();
    assert!((step.log_likelihood - ll).abs() < 1e-12);
    assert!((step.objective - (ll + prior)).abs() < 1e-12, "{} vs {}", step.objective, ll + prior);
    let (start, trans, emission) = reference_m_step(&m, &seqs, (pe, pt, ps));
    assert_model(&step.model, &start, &trans, &emission);
    // fit's objective is the same sum.
    let r = fit(&seqs, &cfg.clone().with_initial_model(m).with_max_iterations(0)).unwrap();
    assert_eq!(r.trace.len(), 1);
    assert!((r.trace[0] - (ll + prior)).abs() < 1e-12, "{} vs {}", r.trace[0], ll + prior);
}

/// The M-step `(counts + pseudocount) / (total + n pseudocounts)` of the
/// expected counts from the log-space reference's posteriors of each
/// sequence: start, transition and emission rows.
#[allow(clippy::type_complexity)]
fn reference_m_step(
    m: &BernoulliHmm,
    seqs: &[Sequence],
    (pe, pt, ps): (f64, f64, f64),
) -> (Vec<f64>, Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let (k, f) = (m.n_states(), m.n_features());
    let (mut start, mut trans, mut occ, mut on) =
        (vec![0.0; k], vec![vec![0.0; k]; k], vec![0.0; k], vec![vec![0.0; f]; k]);
    for s in seqs {
        let (g, xi, _) = hmm_core::reference::posterior(m, s);
        for i in 0..k {
            start[i] += g[(0, i)];
            for t in 0..s.len() {
                occ[i] += g[(t, i)];
                for ff in 0..f {
                    on[i][ff] += g[(t, i)] * f64::from(s.frame(t)[ff]);
                }
            }
            for j in 0..k {
                trans[i][j] += xi[(i, j)];
            }
        }
    }
    let total: f64 = start.iter().sum();
    let start = start.iter().map(|v| (v + ps) / (total + k as f64 * ps)).collect();
    let trans = trans
        .iter()
        .map(|row| {
            let n: f64 = row.iter().sum::<f64>() + k as f64 * pt;
            row.iter().map(|v| (v + pt) / n).collect()
        })
        .collect();
    let emission = (0..k).map(|i| on[i].iter().map(|v| (v + pe) / (occ[i] + 2.0 * pe)).collect()).collect();
    (start, trans, emission)
}

fn assert_model(n: &BernoulliHmm, start: &[f64], trans: &[Vec<f64>], emission: &[Vec<f64>]) {
    for i in 0..n.n_states() {
        assert!((n.start()[i] - start[i]).abs() < 1e-12, "start {i}: {} vs {}", n.start()[i], start[i]);
        for j in 0..n.n_states() {
            assert!((n.transitions()[(i, j)] - trans[i][j]).abs() < 1e-12, "transition {i} {j}");
        }
        for ff in 0..n.n_features() {
            let (got, want) = (n.emission()[(i, ff)], emission[i][ff]);
            assert!((got - want).abs() < 1e-12, "emission {i} {ff}: {got} vs {want}");
        }
    }
}

/// A sequence on which scaled arithmetic would lose a state's mass (as in
/// `fixed.rs`) takes the E-step's log-space path; its expected counts are
/// the reference posteriors' all the same, beside a sequence of the fast path.
#[test]
fn m_step_of_the_log_space_path() {
    let m = BernoulliHmm::from_rows(&[0.5, 0.5], &[vec![1.0, 0.0], vec![0.0, 1.0]], &[vec![0.6, 0.5], vec![0.4, 0.5]])
        .unwrap();
    let mut rows = vec![[1u8, 0]; 2000];
    rows.extend(std::iter::repeat_n([0u8, 0], 4000));
    let seqs = vec![Sequence::from_rows(&rows).unwrap(), Sequence::from_rows(&[[0u8, 1], [1, 1], [1, 0]]).unwrap()];
    let (pe, pt, ps) = (0.5, 0.3, 0.2);
    let cfg = FitConfig::new(2).with_pseudocounts(pe, pt, ps).with_emission_floor(0.0).with_parallelism(Par::Seq);
    let step = hmm_core::em_step(&m, &seqs, &cfg).unwrap();
    let ll: f64 = seqs.iter().map(|s| hmm_core::reference::log_forward(&m, s).1).sum();
    assert!((step.log_likelihood - ll).abs() < 1e-9 * ll.abs(), "{} vs {ll}", step.log_likelihood);
    let (start, trans, emission) = reference_m_step(&m, &seqs, (pe, pt, ps));
    assert_model(&step.model, &start, &trans, &emission);
    // No M-step: the reported E-step is the given model's, which took the
    // log-space path for the long sequence alone.
    let cfg = cfg.with_initial_model(m).with_max_iterations(0);
    assert_eq!(fit(&seqs, &cfg).unwrap().log_space_sequences, 1);
}

/// `max_iterations` M-steps are done when the tolerance is never met, and
/// the fitted model is that many `em_step`s from the initial model.
#[test]
fn max_iterations_is_the_number_of_m_steps() {
    let truth = random_model(3, 4, 7, 0, 0.0).unwrap();
    let seqs = data(&truth, 20, 6, 7);
    let init = random_model(3, 4, 8, 0, 0.0).unwrap();
    for n in [1, 4] {
        let cfg = FitConfig::new(3)
            .with_initial_model(init.clone())
            .with_max_iterations(n)
            .with_tolerance(0.0)
            .with_parallelism(Par::Seq);
        let r = fit(&seqs, &cfg).unwrap();
        assert_eq!((r.iterations, r.trace.len()), (n, n + 1));
        assert!(matches!(r.stop, StopReason::MaxIterations));
        let mut m = init.clone();
        for _ in 0..n {
            m = hmm_core::em_step(&m, &seqs, &cfg).unwrap().model;
        }
        assert!(m == r.model, "{n} steps");
    }
}

/// Probabilities the M-step makes smaller than 1e-300 become exactly 0 (and
/// their rows sum to 1 again): here state 1 is entered with a chance of
/// 1e-200 and emits the frames seen with 1e-105, so its start and entry
/// probabilities come out near 1e-305; and state 0 emits feature 1 with
/// 1e-305 in the one frame where it is on, which state 1 explains.
#[test]
fn the_m_step_flushes_probabilities_below_1e_300_to_zero() {
    let cfg = FitConfig::new(2).with_pseudocounts(0.0, 0.0, 0.0).with_emission_floor(0.0).with_parallelism(Par::Seq);
    let m = BernoulliHmm::from_rows(&[1.0, 1e-200], &[vec![1.0, 1e-200], vec![0.5, 0.5]], &[vec![0.5], vec![1e-105]])
        .unwrap();
    let seqs = vec![Sequence::from_rows(&[[1u8], [1]]).unwrap()];
    // Without the flush, by hand (P(y) = 0.5 * 0.5 to 1e-300):
    // start[1] = gamma_0(1) = 1e-200 1e-105 (0.5 0.5 + 0.5 1e-105) / P(y) = 1e-305,
    // trans[0][1] = xi_01 / gamma_0(0) = 0.5 1e-200 1e-105 / P(y) = 2e-305.
    let (start, trans, _) = reference_m_step(&m, &seqs, (0.0, 0.0, 0.0));
    assert!((start[1] / 1e-305 - 1.0).abs() < 1e-9 && (trans[0][1] / 2e-305 - 1.0).abs() < 1e-9, "{start:?} {trans:?}");
    let n = hmm_core::em_step(&m, &seqs, &cfg).unwrap().model;
    assert_eq!((n.start()[0], n.start()[1]), (1.0, 0.0));
    assert_eq!((n.transitions()[(0, 0)], n.transitions()[(0, 1)]), (1.0, 0.0));

    let m =
        BernoulliHmm::from_rows(&[0.5, 0.5], &[vec![1.0, 0.0], vec![0.0, 1.0]], &[vec![0.5, 1e-305], vec![0.5, 0.5]])
            .unwrap();
    let seqs = vec![Sequence::from_rows(&[[0u8, 1]]).unwrap(), Sequence::from_rows(&[[0u8, 0]]).unwrap()];
    let (_, _, emission) = reference_m_step(&m, &seqs, (0.0, 0.0, 0.0));
    assert!(emission[0][1] > 0.0 && emission[0][1] < 1e-300, "{emission:?}");
    let n = hmm_core::em_step(&m, &seqs, &cfg).unwrap().model;
    assert_eq!(n.emission()[(0, 1)], 0.0);
    assert!((n.emission()[(1, 1)] - emission[1][1]).abs() < 1e-12);
}

/// Random initial emissions lie in `[floor, 1 - floor]`, and with a floor
/// near 1/2 most are clamped to one of the bounds.
#[test]
fn random_initial_emissions_respect_the_floor() {
    for floor in [0.0, 0.3, 0.45] {
        let m = random_model(4, 50, 9, 1, floor).unwrap();
        let e = m.emission();
        let all: Vec<f64> = (0..4).flat_map(|i| (0..50).map(move |j| e[(i, j)])).collect();
        assert!(all.iter().all(|&v| v >= floor && v <= 1.0 - floor), "floor {floor}");
        if floor == 0.45 {
            assert!(all.iter().filter(|&&v| v == 1.0 - floor).count() > 50, "clamped above");
            assert!(all.iter().filter(|&&v| v == floor).count() > 50, "clamped below");
        }
    }
}

/// The initial model of `Init::FromData` (no M-step is done).
fn data_init(seqs: &[Sequence], k: usize, seed: u64, frames: usize, floor: f64) -> BernoulliHmm {
    let cfg = FitConfig::new(k).with_data_init(seed, frames).with_emission_floor(floor).with_max_iterations(0);
    fit(seqs, &cfg.with_parallelism(Par::Seq)).unwrap().model
}

/// `Init::FromData`: each state's emissions are `0.25 + 0.5 m`, `m` the mean
/// of `frames` frames drawn uniformly from all sequences' frames.
#[test]
fn data_initial_emissions_are_means_of_drawn_frames() {
    // Every frame alike: m is the frame whatever is drawn.
    let same: Vec<Sequence> = (1..4).map(|t| Sequence::from_rows(&vec![[1u8, 0]; t]).unwrap()).collect();
    let m = data_init(&same, 3, 5, 4, 0.0);
    for k in 0..3 {
        assert_eq!((m.emission()[(k, 0)], m.emission()[(k, 1)]), (0.75, 0.25));
    }
    assert_eq!(data_init(&same, 3, 5, 4, 0.3).emission()[(0, 1)], 0.3, "the floor");
    // A floor above 1/4 caps 0.75 at 1 - floor too.
    assert_eq!(data_init(&same, 3, 5, 4, 0.4).emission()[(0, 0)], 0.6, "the floor from above");
    // Two one-frame sequences, one frame drawn per state: each of 400
    // states takes either (0.75 from [1]) or (0.25 from [0]), about half each
    // (binomial: 200 +- 10).
    let two = vec![Sequence::from_rows(&[[1u8]]).unwrap(), Sequence::from_rows(&[[0u8]]).unwrap()];
    let m = data_init(&two, 400, 5, 1, 0.0);
    let ones = (0..400).filter(|&k| m.emission()[(k, 0)] == 0.75).count();
    let zeros = (0..400).filter(|&k| m.emission()[(k, 0)] == 0.25).count();
    assert_eq!(ones + zeros, 400);
    assert!((150..=250).contains(&ones), "{ones}");
    // Frames from a sequence of 3 frames and one of 1: a quarter of the
    // draws hit the short one.
    let uneven = vec![Sequence::from_rows(&[[0u8], [0], [0]]).unwrap(), Sequence::from_rows(&[[1u8]]).unwrap()];
    let m = data_init(&uneven, 400, 6, 1, 0.0);
    let ones = (0..400).filter(|&k| m.emission()[(k, 0)] == 0.75).count();
    assert!((60..=140).contains(&ones), "{ones}");
}

/// Seeds 0..=8 (differing in each of the low four bits) give nine different
/// data-drawn emissions and nine different segmental models: the seed
/// reaches the generator of each initialisation.
#[test]
fn each_seed_gives_its_own_initial_model() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let truth = random_model(3, 8, 1, 0, 0.0).unwrap();
    let seqs: Vec<Sequence> = (0..10).map(|_| truth.sample(3, &mut rng).observations).collect();
    let emissions: Vec<_> = (0..=8).map(|s| data_init(&seqs, 4, s, 1, 0.0).emission().to_owned()).collect();
    // K = 6 states over sequences of 3 frames: two states a segment, picked at random.
    let segmental: Vec<_> = (0..=8).map(|s| segmental_model(&seqs, 6, s, 0, 0.0).unwrap()).collect();
    for a in 0..=8 {
        for b in a + 1..=8 {
            assert!(emissions[a] != emissions[b], "data_model, seeds {a} and {b}");
            assert!(segmental[a] != segmental[b], "segmental_model, seeds {a} and {b}");
        }
    }
}

/// K = 2 over sequences of 4 frames: two segments of two frames each; the
/// chance of moving on is segments / mean length = 2 / 4 (by hand: row 0 is
/// [1/2, 1/2] before the leak, which renormalising leaves as it is; the last
/// row stays with the leak back). Emissions clamp to `[floor, 1 - floor]`.
#[test]
fn segmental_init_moves_on_at_segments_over_mean_length() {
    let frames = [[1u8], [1], [0], [0]];
    let seqs: Vec<Sequence> = (0..10).map(|_| Sequence::from_rows(&frames).unwrap()).collect();
    let m = segmental_model(&seqs, 2, 3, 0, 0.0).unwrap();
    let leak = SEGMENT_LEAK;
    assert_eq!(m.transitions()[(0, 0)], 0.5);
    assert_eq!(m.transitions()[(0, 1)], 0.5);
    assert!((m.transitions()[(1, 0)] - leak / (1.0 + leak)).abs() < 1e-15);
    // State 0 saw 20 frames on, state 1 twenty off: (20 + 0.5) / 21 and 0.5 / 21.
    assert!((m.emission()[(0, 0)] - 20.5 / 21.0).abs() < 1e-15);
    assert!((m.emission()[(1, 0)] - 0.5 / 21.0).abs() < 1e-15);
    let clamped = segmental_model(&seqs, 2, 3, 0, 0.2).unwrap();
    assert_eq!((clamped.emission()[(0, 0)], clamped.emission()[(1, 0)]), (0.8, 0.2));
    // Sequences of 3 and 5 frames: the mean is 4 all the same.
    let mixed: Vec<Sequence> =
        (0..10).map(|i| Sequence::from_rows(&vec![[1u8]; if i % 2 == 0 { 3 } else { 5 }]).unwrap()).collect();
    assert_eq!(segmental_model(&mixed, 2, 3, 0, 0.0).unwrap().transitions()[(0, 1)], 0.5);
}

/// With more states than frames, each segment's states share its sequences
/// at random: every state gets frames (an unvisited state's emissions would
/// be exactly 1/2).
#[test]
fn segmental_states_of_a_segment_share_its_sequences() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let truth = random_model(3, 8, 2, 0, 0.0).unwrap();
    let seqs: Vec<Sequence> = (0..40).map(|_| truth.sample(3, &mut rng).observations).collect();
    let m = segmental_model(&seqs, 6, 1, 0, 0.0).unwrap();
    for j in 0..6 {
        assert!((0..8).any(|f| m.emission()[(j, f)] != 0.5), "state {j} got no frames");
    }
    // The two states of a segment split its mass in weights drawn from
    // [0.5, 1.5): ratios within [1/3, 3].
    for seed in 0..20 {
        let a = segmental_model(&seqs, 6, seed, 0, 0.0).unwrap().transitions().to_owned();
        for i in 0..6 {
            for b in [0, 2, 4] {
                let r = a[(i, b)] / a[(i, b + 1)];
                if a[(i, b)] > 1e-3 {
                    assert!((1.0 / 3.0..=3.0).contains(&r), "seed {seed} row {i} segment {b}: {r}");
                }
            }
        }
    }
}

/// EM stops at the first M-step whose relative change of the objective,
/// `(new - old) / |old|`, is below the tolerance, and reports it.
#[test]
fn tolerance_stops_at_the_first_small_relative_change() {
    let truth = random_model(3, 4, 7, 0, 0.0).unwrap();
    let seqs = data(&truth, 20, 6, 7);
    for tol in [1e-2, 1e-4, 1e-6] {
        let r = fit(&seqs, &FitConfig::new(3).with_tolerance(tol).with_max_iterations(500).with_parallelism(Par::Seq))
            .unwrap();
        let rel: Vec<f64> = r.trace.windows(2).map(|w| (w[1] - w[0]) / w[0].abs()).collect();
        let (last, before) = rel.split_last().unwrap();
        assert!(last.abs() < tol, "{tol}: {rel:?}");
        assert!(before.iter().all(|c| c.abs() >= tol), "{tol}: {rel:?}");
        match r.stop {
            StopReason::Converged { relative_change } => assert_eq!(relative_change, *last),
            other => panic!("{other:?}"),
        }
        assert_eq!(r.iterations, rel.len());
    }
}

/// With one state every E-step is the same (each frame in the state), so
/// the model after the first M-step is the maximum-likelihood one, bit for
/// bit whatever it started from: the objective then repeats exactly.
fn one_state_data() -> Vec<Sequence> {
    vec![Sequence::from_rows(&[[1u8, 0], [1, 1], [0, 1]]).unwrap(), Sequence::from_rows(&[[1u8, 1]]).unwrap()]
}

/// A relative change of exactly 0 is not below a tolerance of 0: with
/// tolerance 0 the fit runs every iteration it is given.
#[test]
fn a_tolerance_of_zero_runs_every_iteration() {
    let cfg = FitConfig::new(1).with_tolerance(0.0).with_max_iterations(5).with_parallelism(Par::Seq);
    let r = fit(&one_state_data(), &cfg).unwrap();
    assert_eq!(r.trace.len(), 6);
    assert!(r.trace[1..].iter().all(|&o| o == r.trace[1]), "{:?}", r.trace);
    assert_eq!(r.stop, StopReason::MaxIterations);
    // The emission means by hand: feature 0 is 1 in 3 of 4 frames, feature 1 in 3 of 4.
    let e = r.model.emission();
    assert!((e[(0, 0)] - 0.75).abs() < 1e-6 && (e[(0, 1)] - 0.75).abs() < 1e-6, "{e:?}");
    let r = fit(&one_state_data(), &cfg.with_tolerance(1e-300)).unwrap();
    assert_eq!(r.trace.len(), 3);
    assert_eq!(r.stop, StopReason::Converged { relative_change: 0.0 });
}

/// Restarts that end on the same objective (one state: every start leads
/// to the same model) keep the first of them: its trace, not a later
/// restart's (each starts from its own random model, so their first
/// objectives differ).
#[test]
fn tied_restarts_keep_the_first() {
    let cfg = FitConfig::new(1).with_seed(3).with_max_iterations(4).with_parallelism(Par::Seq);
    let r = fit(&one_state_data(), &cfg.clone().with_restarts(3)).unwrap();
    assert!(r.restart_objectives.iter().all(|&o| o == r.restart_objectives[0]), "{:?}", r.restart_objectives);
    let first = fit(&one_state_data(), &cfg).unwrap();
    assert_eq!(r.trace, first.trace);
    let third = fit(
        &one_state_data(),
        &FitConfig::new(1)
            .with_initial_model(random_model(1, 2, 3, 2, 1e-6).unwrap())
            .with_max_iterations(4)
            .with_parallelism(Par::Seq),
    )
    .unwrap();
    assert_ne!(third.trace[0], first.trace[0], "the restarts start apart");
}

/// `em_step` steps the model it is given: the config's state count, initial
/// model and restarts are not used (its doc), so they cannot make it fail.
#[test]
fn em_step_ignores_the_configs_init() {
    let m = random_model(2, 3, 1, 0, 0.0).unwrap();
    let other = random_model(3, 3, 2, 0, 0.0).unwrap();
    let seqs = data(&m, 5, 4, 1);
    let plain = hmm_core::em_step(&m, &seqs, &FitConfig::new(2)).unwrap();
    for cfg in [FitConfig::new(3), FitConfig::new(3).with_initial_model(other), FitConfig::new(2).with_restarts(5)] {
        let step = hmm_core::em_step(&m, &seqs, &cfg).unwrap();
        assert!(step.model == plain.model && step.objective == plain.objective);
    }
}

/// Pseudocounts as large as the counts (one sequence, K = 2, a start
/// pseudocount of 1 and a transition pseudocount of 2 against 3
/// transitions): the M-step is still `(counts + a) / (total + K a)`.
#[test]
fn m_step_with_pseudocounts_as_large_as_the_counts() {
    let m = BernoulliHmm::from_rows(&[0.6, 0.4], &[vec![0.7, 0.3], vec![0.2, 0.8]], &[vec![0.9], vec![0.2]]).unwrap();
    let seqs = vec![Sequence::from_rows(&[[1u8], [0], [0], [1]]).unwrap()];
    let (pe, pt, ps) = (0.5, 2.0, 1.0);
    let cfg = FitConfig::new(2).with_pseudocounts(pe, pt, ps).with_emission_floor(0.0).with_parallelism(Par::Seq);
    let step = hmm_core::em_step(&m, &seqs, &cfg).unwrap();
    let (start, trans, emission) = reference_m_step(&m, &seqs, (pe, pt, ps));
    assert_model(&step.model, &start, &trans, &emission);
}

/// SQUAREM on the dense engine: a slowly converging fit (sticky states,
/// weak emissions) reaches plain EM's optimum in fewer E-steps (149
/// against 879), its objective never falling, every row a distribution.
#[test]
fn squarem_reaches_plain_em_in_fewer_e_steps() {
    let a = hmm_core::Mat::from_fn(3, 3, |i, j| if i == j { 0.96 } else { 0.02 });
    let e = hmm_core::Mat::from_fn(3, 4, |i, j| 0.5 + 0.12 * (((i + 2 * j) % 3) as f64 - 1.0));
    let truth = BernoulliHmm::new(vec![0.4, 0.3, 0.3], a, e).unwrap();
    let seqs = data(&truth, 10, 300, 4);
    let cfg = FitConfig::new(3).with_tolerance(1e-10).with_max_iterations(5000).with_parallelism(hmm_core::Par::Seq);
    let plain = fit(&seqs, &cfg).unwrap();
    let fast = fit(&seqs, &cfg.clone().with_acceleration(hmm_core::Acceleration::Squarem)).unwrap();
    assert!(matches!(plain.stop, StopReason::Converged { .. }) && matches!(fast.stop, StopReason::Converged { .. }));
    assert_eq!(plain.e_steps, plain.iterations);
    assert!(2 * fast.e_steps < plain.e_steps, "{} vs {}", fast.e_steps, plain.e_steps);
    assert!(non_decreasing(&fast.trace));
    assert!((plain.log_likelihood - fast.log_likelihood).abs() < 1e-6 * plain.log_likelihood.abs());
    let t = fast.model.transitions();
    for i in 0..3 {
        let row: f64 = (0..3).map(|j| t[(i, j)]).sum();
        assert!((row - 1.0).abs() < 1e-12 && (0..3).all(|j| t[(i, j)] >= 0.0));
    }
}
