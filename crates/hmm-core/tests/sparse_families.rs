//! The sparse engine with emissions of every family and missing values:
//! against enumeration of every state path on a tiny tied model with a
//! silent state (densities written out here), against the dense `Hmm` of
//! the same family on many sequences of mixed lengths, and its EM step
//! against the posteriors of enumeration pooled by hand.
#![allow(clippy::needless_range_loop)] // indices mirror the formulas

use hmm_core::emission::{Bernoulli, Categorical, Emission, Gaussian, Poisson};
use hmm_core::sparse::{SparseFitConfig, SparseFitResult, SparseLearn, TransitionLearning};
use hmm_core::{HmmError, Mat, Par, Recording, Sequence, SparseHmm};
use rand::SeedableRng;

const NAN: f64 = f64::NAN;

/// Three emitting states and one silent one: 0 -> {0, 1, silent}, 1 ->
/// {1, 2}, 2 -> {2, silent}, silent -> {0, 2}; states 0 and 2 share group 0.
fn tiny(emission: Emission) -> SparseHmm {
    let (start, rows, groups) = tiny_structure();
    SparseHmm::with_family(start, rows, groups, emission).unwrap()
}

/// A sparse model's start, edges (per state) and emission groups.
type Structure = (Vec<f64>, Vec<Vec<(usize, f64)>>, Vec<Option<usize>>);

/// The start, edges and groups of [`tiny`].
fn tiny_structure() -> Structure {
    (
        vec![0.7, 0.3, 0.0, 0.0],
        vec![
            vec![(0, 0.5), (1, 0.3), (3, 0.2)],
            vec![(1, 0.6), (2, 0.4)],
            vec![(2, 0.9), (3, 0.1)],
            vec![(0, 0.25), (2, 0.75)],
        ],
        vec![Some(0), Some(1), Some(0), None],
    )
}

/// The transitions between emitting states, the silent state eliminated by hand.
fn effective() -> [[f64; 3]; 3] {
    [[0.5 + 0.2 * 0.25, 0.3, 0.2 * 0.75], [0.0, 0.6, 0.4], [0.1 * 0.25, 0.0, 0.9 + 0.1 * 0.75]]
}

const START: [f64; 3] = [0.7, 0.3, 0.0];
const GROUP: [usize; 3] = [0, 1, 0];

/// Two features: the means and variances of groups 0 and 1.
const MEANS: [[f64; 2]; 2] = [[0.0, 1.0], [2.0, -1.0]];
const VARS: [[f64; 2]; 2] = [[1.0, 0.5], [2.0, 1.5]];

fn gaussian() -> Emission {
    Emission::Gaussian(
        Gaussian::diag(Mat::from_fn(2, 2, |g, f| MEANS[g][f]), &Mat::from_fn(2, 2, |g, f| VARS[g][f])).unwrap(),
    )
}

/// ln N(x; mean, var) of the observed values of a frame.
fn gaussian_density(g: usize, frame: &[f64]) -> f64 {
    frame
        .iter()
        .enumerate()
        .filter(|(_, x)| !x.is_nan())
        .map(|(f, &x)| {
            let (m, v) = (MEANS[g][f], VARS[g][f]);
            -0.5 * ((x - m) * (x - m) / v + (2.0 * std::f64::consts::PI * v).ln())
        })
        .sum()
}

/// Every path's joint probability: (paths, probabilities, total).
fn enumerate(frames: &[&[f64]], log_density: impl Fn(usize, &[f64]) -> f64) -> (Vec<Vec<usize>>, Vec<f64>, f64) {
    enumerate_with(effective(), frames, log_density)
}

/// As [`enumerate`] with transitions `a` between emitting states.
fn enumerate_with(
    a: [[f64; 3]; 3],
    frames: &[&[f64]],
    log_density: impl Fn(usize, &[f64]) -> f64,
) -> (Vec<Vec<usize>>, Vec<f64>, f64) {
    let t_len = frames.len();
    let mut paths = Vec::new();
    let mut probs = Vec::new();
    for code in 0..3usize.pow(t_len as u32) {
        let path: Vec<usize> = (0..t_len).map(|t| code / 3usize.pow(t as u32) % 3).collect();
        let mut p = START[path[0]];
        for t in 1..t_len {
            p *= a[path[t - 1]][path[t]];
        }
        for (t, &j) in path.iter().enumerate() {
            p *= log_density(GROUP[j], frames[t]).exp();
        }
        paths.push(path);
        probs.push(p);
    }
    let total = probs.iter().sum();
    (paths, probs, total)
}

fn frames_of(r: &Recording) -> Vec<&[f64]> {
    (0..r.len()).map(|t| r.frame(t)).collect()
}

#[test]
fn a_tied_gaussian_model_with_a_silent_state_and_missing_values_matches_enumeration() {
    let m = tiny(gaussian());
    let r = Recording::new(2, vec![0.2, 0.9, NAN, -0.5, 2.5, NAN, NAN, NAN, -0.3, 1.2]).unwrap();
    let frames = frames_of(&r);
    let (paths, probs, total) = enumerate(&frames, gaussian_density);
    let ll = m.log_likelihood(&r).unwrap();
    assert!((ll - total.ln()).abs() < 1e-12, "{ll} against {}", total.ln());

    // Smoothed marginals.
    let p = m.posterior(&r).unwrap();
    for t in 0..r.len() {
        for j in 0..3 {
            let want: f64 = paths.iter().zip(&probs).filter(|(q, _)| q[t] == j).map(|(_, p)| p).sum::<f64>() / total;
            assert!((p.smoothed[(t, j)] - want).abs() < 1e-12, "t {t} state {j}");
        }
        assert_eq!(p.smoothed[(t, 3)], 0.0, "the silent state is never at a frame");
    }

    // Filtered marginals, offline and online.
    let f = m.filter(&r).unwrap();
    let mut online = m.online();
    for t in 0..r.len() {
        let belief = online.update_values(r.frame(t)).unwrap().to_vec();
        let prefix = &frames[..=t];
        let (pp, pr, tot) = enumerate(prefix, gaussian_density);
        for j in 0..3 {
            let want: f64 = pp.iter().zip(&pr).filter(|(q, _)| q[t] == j).map(|(_, p)| p).sum::<f64>() / tot;
            assert!((f.filtered[(t, j)] - want).abs() < 1e-12, "filter t {t} state {j}");
            assert!((belief[j] - want).abs() < 1e-12, "online t {t} state {j}");
        }
    }
    assert!((online.log_likelihood() - ll).abs() < 1e-12);

    // Viterbi: the most probable path of states and routes through the
    // silent state (no ties here): between emitting states, the best route.
    let v = m.viterbi(&r).unwrap();
    let best_route = [[0.5, 0.3, 0.2 * 0.75], [0.0, 0.6, 0.4], [0.1 * 0.25, 0.0, 0.9]];
    let (paths, probs, _) = enumerate_with(best_route, &frames, gaussian_density);
    let (best, &pb) = probs.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).unwrap();
    assert_eq!(v.states, paths[best]);
    assert!((v.log_probability - pb.ln()).abs() < 1e-12);

    // The same model made dense gives the same numbers.
    let dense = m.to_hmm().unwrap();
    assert!((dense.log_likelihoods(std::slice::from_ref(&r), Par::Seq).unwrap()[0] - ll).abs() < 1e-12);
}

#[test]
fn a_bernoulli_model_reads_sequences_and_recordings_with_lost_values_alike() {
    let e = Mat::from_fn(2, 3, |g, f| [[0.9, 0.2, 0.6], [0.1, 0.7, 0.3]][g][f]);
    let (start, rows, groups) = tiny_structure();
    let m = SparseHmm::with_silent_states(start, rows, groups, e.clone()).unwrap();
    let bits = [1u8, 0, 1, 0, 1, 0, 1, 1, 0, 0, 0, 1];
    let seq = Sequence::new(3, bits.to_vec()).unwrap();
    let rec = Recording::new(3, bits.iter().map(|&b| f64::from(b)).collect()).unwrap();
    let (a, b) = (m.posterior(&seq).unwrap(), m.posterior(&rec).unwrap());
    assert!((a.log_likelihood - b.log_likelihood).abs() < 1e-12);
    for t in 0..4 {
        for j in 0..4 {
            assert!((a.smoothed[(t, j)] - b.smoothed[(t, j)]).abs() < 1e-12);
        }
    }
    // A lost value is marginalised: by hand, the Bernoulli likelihood of the
    // observed features only.
    let lost = Recording::new(3, vec![1.0, NAN, 1.0, NAN, NAN, NAN, 1.0, 1.0, 0.0, 0.0, NAN, 1.0]).unwrap();
    let density = |g: usize, frame: &[f64]| -> f64 {
        frame
            .iter()
            .enumerate()
            .filter(|(_, x)| !x.is_nan())
            .map(|(f, &x)| if x == 1.0 { e[(g, f)].ln() } else { (1.0 - e[(g, f)]).ln() })
            .sum()
    };
    let (_, _, total) = enumerate(&frames_of(&lost), density);
    assert!((m.log_likelihood(&lost).unwrap() - total.ln()).abs() < 1e-12);
    let mut online = m.online();
    for t in 0..4 {
        online.update_values(lost.frame(t)).unwrap();
    }
    assert!((online.log_likelihood() - total.ln()).abs() < 1e-12);
}

/// Categorical, Poisson and independent blocks on 60 sequences of mixed
/// lengths with lost values: the batched sparse engine gives the dense
/// engine's numbers for the same model (the dense one is tested against
/// enumeration in `families.rs`).
#[test]
fn every_family_agrees_with_the_dense_engine_on_batches_of_mixed_lengths() {
    let categorical = Emission::Categorical(
        Categorical::new(vec![
            Mat::from_fn(2, 3, |g, s| [[0.6, 0.3, 0.1], [0.1, 0.2, 0.7]][g][s]),
            Mat::from_fn(2, 2, |g, s| [[0.8, 0.2], [0.3, 0.7]][g][s]),
        ])
        .unwrap(),
    );
    let poisson = Emission::Poisson(Poisson::new(Mat::from_fn(2, 2, |g, f| [[0.5, 3.0], [4.0, 1.0]][g][f])).unwrap());
    let mixed = Emission::independent(vec![
        Emission::Bernoulli(Bernoulli::new(Mat::from_fn(2, 1, |g, _| [0.9, 0.2][g])).unwrap()),
        Emission::Gaussian(
            Gaussian::full(
                Mat::from_fn(2, 2, |g, f| MEANS[g][f]),
                vec![
                    Mat::from_fn(2, 2, |a, b| [[1.0, 0.3], [0.3, 0.8]][a][b]),
                    Mat::from_fn(2, 2, |a, b| [[2.0, -0.5], [-0.5, 1.0]][a][b]),
                ],
            )
            .unwrap(),
        ),
    ])
    .unwrap();
    for (name, emission) in [("categorical", categorical), ("poisson", poisson), ("mixed", mixed)] {
        let m = tiny(emission);
        let dense = m.to_hmm().unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let recs: Vec<Recording> = (0..60)
            .map(|i| {
                let (_, r) = dense.sample(3 + i % 17, &mut rng);
                // Every seventh value lost.
                let f = r.n_features();
                let values =
                    (0..r.len() * f).map(|x| if (x + i) % 7 == 0 { NAN } else { r.frame(x / f)[x % f] }).collect();
                Recording::new(f, values).unwrap()
            })
            .collect();
        let got = m.posteriors(&recs, Par::rayon(2)).unwrap();
        let want = dense.posteriors(&recs, Par::Seq).unwrap();
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            assert!((g.log_likelihood - w.log_likelihood).abs() < 1e-9, "{name} sequence {i}");
            for t in 0..recs[i].len() {
                for j in 0..3 {
                    assert!((g.smoothed[(t, j)] - w.smoothed[(t, j)]).abs() < 1e-9, "{name} {i} {t} {j}");
                }
            }
        }
        let lls = m.log_likelihoods(&recs, Par::Seq).unwrap();
        assert!(lls.iter().zip(&got).all(|(a, b)| (a - b.log_likelihood).abs() < 1e-9), "{name}");
        // Viterbi maximises over routes through the silent state, the dense
        // model sums them: a path is at most as probable as the data.
        let paths = m.viterbi_paths(&recs, Par::rayon(2)).unwrap();
        for (i, (a, b)) in paths.iter().zip(&got).enumerate() {
            assert_eq!(a, &m.viterbi(&recs[i]).unwrap(), "{name}");
            assert!(a.log_probability <= b.log_likelihood + 1e-12 && a.states.len() == recs[i].len(), "{name}");
        }
    }
}

/// One EM step with Poisson emissions (no prior): each group's rate is its
/// states' posterior-weighted mean, a lost count filled in by the group's
/// current rate; the posteriors from enumeration, pooled here by hand.
#[test]
fn the_em_step_of_a_tied_poisson_model_pools_its_groups_by_hand() {
    let rates = [[0.5, 3.0], [4.0, 1.0]];
    let m = tiny(Emission::Poisson(Poisson::new(Mat::from_fn(2, 2, |g, f| rates[g][f])).unwrap()));
    let recs = vec![
        Recording::new(2, vec![0.0, 3.0, 5.0, NAN, 4.0, 2.0, 1.0, 4.0]).unwrap(),
        Recording::new(2, vec![1.0, 2.0, NAN, NAN, 0.0, 5.0]).unwrap(),
    ];
    let density = |g: usize, frame: &[f64]| -> f64 {
        frame
            .iter()
            .enumerate()
            .filter(|(_, x)| !x.is_nan())
            .map(|(f, &x)| {
                let l: f64 = rates[g][f];
                x * l.ln() - l - libm::lgamma(x + 1.0)
            })
            .sum()
    };
    let (mut occ, mut first) = ([0.0; 2], [[0.0; 2]; 2]);
    let mut ll = 0.0;
    for r in &recs {
        let frames = frames_of(r);
        let (paths, probs, total) = enumerate(&frames, density);
        ll += total.ln();
        for (path, p) in paths.iter().zip(&probs) {
            for (t, &j) in path.iter().enumerate() {
                let (g, w) = (GROUP[j], p / total);
                occ[g] += w;
                for f in 0..2 {
                    let x = frames[t][f];
                    first[g][f] += w * if x.is_nan() { rates[g][f] } else { x };
                }
            }
        }
    }
    let cfg = SparseFitConfig::new().with_parallelism(Par::Seq);
    let (objective, next) = m.em_step(&recs, &cfg).unwrap();
    assert!((objective - ll).abs() < 1e-12, "{objective} against {ll}");
    let Emission::Poisson(p) = next.emission() else { panic!("the family is kept") };
    for g in 0..2 {
        for f in 0..2 {
            let want = first[g][f] / occ[g];
            assert!((p.rates()[(g, f)] - want).abs() < 1e-12, "group {g} feature {f}");
        }
    }
    // A fixed group keeps its rates; learning nothing of the emissions too.
    let (_, kept) = m.em_step(&recs, &cfg.clone().with_fixed_groups(vec![1])).unwrap();
    let Emission::Poisson(k) = kept.emission() else { panic!("the family is kept") };
    assert_eq!(k.rates()[(1, 0)], 4.0);
    assert!((k.rates()[(0, 1)] - first[0][1] / occ[0]).abs() < 1e-12);
    let none = SparseLearn { emission: false, ..SparseLearn::default() };
    let (_, same) = m.em_step(&recs, &cfg.clone().with_learn(none)).unwrap();
    assert_eq!(same.emission(), m.emission());
}

#[test]
fn a_gaussian_fit_with_tied_stays_never_lowers_its_objective() {
    let truth = tiny(gaussian());
    let dense = truth.to_hmm().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let recs: Vec<Recording> = (0..40).map(|i| dense.sample(5 + i % 9, &mut rng).1).collect();
    // A start away from the truth.
    let start = truth
        .replace_emission(Emission::Gaussian(
            Gaussian::diag(Mat::from_fn(2, 2, |g, f| MEANS[g][f] + 0.7), &Mat::from_fn(2, 2, |_, _| 2.0)).unwrap(),
        ))
        .unwrap();
    let cfg = SparseFitConfig::new()
        .with_max_iterations(30)
        .with_tolerance(0.0)
        .with_parallelism(Par::Seq)
        .with_learn(SparseLearn { transitions: TransitionLearning::Free, ..SparseLearn::default() });
    let r = start.fit(&recs, &cfg).unwrap();
    assert!(r.trace.windows(2).all(|w| w[1] >= w[0] - 1e-9 * w[0].abs()), "{:?}", r.trace);
    assert!(r.trace.last().unwrap() > &r.trace[0]);
    let Emission::Gaussian(g) = r.model.emission() else { panic!("the family is kept") };
    // Group 1's first mean is near its truth, 2.
    assert!((g.means()[(1, 0)] - 2.0).abs() < 0.5, "{:?}", g.means());
}

/// SQUAREM on a diagonal Gaussian model (lost values, free transitions,
/// group 1 fixed): the fit plain EM reaches, in fewer E-steps; the fixed
/// group keeps its means and variances bit for bit; a full-covariance
/// model runs plain EM whatever the setting says.
/// `recs` with every seventh value lost (counting along each recording,
/// offset by its index).
fn every_seventh_lost(recs: Vec<Recording>) -> Vec<Recording> {
    recs.into_iter()
        .enumerate()
        .map(|(i, r)| {
            let mut v: Vec<f64> = (0..r.len()).flat_map(|t| r.frame(t).to_vec()).collect();
            for (j, x) in v.iter_mut().enumerate() {
                if (i + j) % 7 == 0 {
                    *x = NAN;
                }
            }
            Recording::new(r.n_features(), v).unwrap()
        })
        .collect()
}

/// EM to a relative change of 1e-12, transitions free, group 1 fixed.
fn fit_config() -> SparseFitConfig {
    SparseFitConfig::new()
        .with_max_iterations(5000)
        .with_tolerance(1e-12)
        .with_parallelism(Par::Seq)
        .with_fixed_groups(vec![1])
        .with_learn(SparseLearn { transitions: TransitionLearning::Free, ..SparseLearn::default() })
}

/// Plain EM and SQUAREM from `start` ([`fit_config`]): both converge,
/// SQUAREM in under half the E-steps with a trace that never falls (the
/// Gaussian variances' prior makes the objective EM raises differ from the
/// likelihood by a hair), to the same log-likelihood within 1e-7.
fn plain_and_squarem(start: &SparseHmm, recs: &[Recording]) -> (SparseFitResult, SparseFitResult) {
    let cfg = fit_config();
    let plain = start.fit(recs, &cfg).unwrap();
    let fast = start.fit(recs, &cfg.clone().with_acceleration(hmm_core::Acceleration::Squarem)).unwrap();
    assert!(matches!(plain.stop, hmm_core::StopReason::Converged { .. }), "{:?}", plain.stop);
    assert!(matches!(fast.stop, hmm_core::StopReason::Converged { .. }), "{:?}", fast.stop);
    assert_eq!(plain.e_steps, plain.iterations);
    assert!(2 * fast.e_steps < plain.e_steps, "{} vs {}", fast.e_steps, plain.e_steps);
    assert!(fast.trace.windows(2).all(|w| w[1] >= w[0] - 1e-9 * w[0].abs()), "{:?}", fast.trace);
    let (a, b) = (plain.log_likelihood, fast.log_likelihood);
    assert!((a - b).abs() < 1e-7 * a.abs(), "{a} vs {b}");
    (plain, fast)
}

/// SQUAREM on independent blocks of a diagonal Gaussian, a Bernoulli, a
/// Poisson and a categorical feature (Poisson rates in log space,
/// categorical rows linearly, which keeps their sums), group 1 fixed, a
/// value in seven lost: the fit plain EM reaches in fewer E-steps, the
/// fixed group bit for bit.
#[test]
fn squarem_extrapolates_independent_blocks_to_plain_em_fit() {
    let blocks = |shift: f64| {
        Emission::independent(vec![
            Emission::Gaussian(
                Gaussian::diag(
                    Mat::from_fn(2, 1, |g, _| MEANS[g][0] + if g == 0 { shift } else { 0.0 }),
                    &Mat::from_fn(2, 1, |g, _| VARS[g][0]),
                )
                .unwrap(),
            ),
            Emission::Bernoulli(Bernoulli::new(Mat::from_fn(2, 1, |g, _| [0.8 - shift / 4.0, 0.3][g])).unwrap()),
            Emission::Poisson(Poisson::new(Mat::from_fn(2, 1, |g, _| [2.0 + shift, 0.5][g])).unwrap()),
            Emission::Categorical(
                Categorical::new(vec![Mat::from_fn(2, 3, |g, s| {
                    [[0.6 - shift / 4.0, 0.3, 0.1 + shift / 4.0], [0.1, 0.2, 0.7]][g][s]
                })])
                .unwrap(),
            ),
        ])
        .unwrap()
    };
    let truth = tiny(blocks(0.0));
    let dense = truth.to_hmm().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
    let recs = every_seventh_lost((0..80).map(|i| dense.sample(6 + i % 11, &mut rng).1).collect());
    let start = truth.replace_emission(blocks(0.8)).unwrap();
    let (plain, fast) = plain_and_squarem(&start, &recs);
    let (Emission::Independent(p), Emission::Independent(q)) = (plain.model.emission(), fast.model.emission()) else {
        panic!("the family is kept")
    };
    let (Emission::Poisson(pp), Emission::Poisson(qp)) = (&p[2], &q[2]) else { panic!("blocks kept") };
    assert!((pp.rates()[(0, 0)] - qp.rates()[(0, 0)]).abs() < 1e-4, "{:?} vs {:?}", pp.rates(), qp.rates());
    assert_eq!(qp.rates()[(1, 0)], 0.5, "the fixed group, bit for bit");
    let (Emission::Categorical(pc), Emission::Categorical(qc)) = (&p[3], &q[3]) else { panic!("blocks kept") };
    for s in 0..3 {
        assert!((pc.probabilities()[0][(0, s)] - qc.probabilities()[0][(0, s)]).abs() < 1e-4);
    }
    let (Emission::Bernoulli(pb), Emission::Bernoulli(qb)) = (&p[1], &q[1]) else { panic!("blocks kept") };
    assert!((pb.probabilities()[(0, 0)] - qb.probabilities()[(0, 0)]).abs() < 1e-4);
}

#[test]
fn squarem_extrapolates_diagonal_gaussians_to_plain_em_fit() {
    let truth = tiny(gaussian());
    let dense = truth.to_hmm().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
    let recs = every_seventh_lost((0..60).map(|i| dense.sample(6 + i % 11, &mut rng).1).collect());
    let start = truth
        .replace_emission(Emission::Gaussian(
            Gaussian::diag(
                Mat::from_fn(2, 2, |g, f| MEANS[g][f] + if g == 0 { 0.8 } else { 0.0 }),
                &Mat::from_fn(2, 2, |g, f| if g == 0 { 3.0 } else { VARS[g][f] }),
            )
            .unwrap(),
        ))
        .unwrap();
    let (plain, fast) = plain_and_squarem(&start, &recs);
    let cfg = fit_config();
    let (Emission::Gaussian(gp), Emission::Gaussian(gf)) = (plain.model.emission(), fast.model.emission()) else {
        panic!("the family is kept")
    };
    for j in 0..2 {
        assert!((gp.means()[(0, j)] - gf.means()[(0, j)]).abs() < 1e-4, "{:?} vs {:?}", gp.means(), gf.means());
        assert!((gp.covars()[0][(j, j)] - gf.covars()[0][(j, j)]).abs() < 1e-4);
        assert_eq!(gf.means()[(1, j)], MEANS[1][j]);
        assert_eq!(gf.covars()[1][(j, j)], VARS[1][j]);
    }
    // Full covariances: plain EM (one E-step per iteration).
    let full = start
        .replace_emission(Emission::Gaussian(
            Gaussian::full(Mat::from_fn(2, 2, |g, f| MEANS[g][f]), vec![Mat::identity(2, 2), Mat::identity(2, 2)])
                .unwrap(),
        ))
        .unwrap();
    let r = full
        .fit(&recs, &cfg.clone().with_max_iterations(20).with_acceleration(hmm_core::Acceleration::Squarem))
        .unwrap();
    assert_eq!(r.e_steps, r.iterations);
}

#[test]
fn values_a_family_cannot_emit_are_named_by_sequence_frame_and_feature() {
    let m = tiny(Emission::Poisson(Poisson::new(Mat::from_fn(2, 2, |_, _| 1.0)).unwrap()));
    let recs = vec![Recording::new(2, vec![0.0, 1.0]).unwrap(), Recording::new(2, vec![0.0, 1.0, 2.0, -1.0]).unwrap()];
    assert!(matches!(
        m.log_likelihoods(&recs, Par::Seq),
        Err(HmmError::BadValue { sequence: 1, frame: 1, feature: 1, .. })
    ));
    assert!(matches!(m.fit(&recs, &SparseFitConfig::new()), Err(HmmError::BadValue { sequence: 1, .. })));
    assert!(matches!(m.online().update_values(&[0.5, 1.0]), Err(HmmError::BadValue { feature: 0, .. })));
    assert!(matches!(m.online().update_values(&[0.0]), Err(HmmError::FrameLength { expected: 2, found: 1 })));
    // Another family than Bernoulli starts from the model's emissions.
    let random = SparseFitConfig::new().with_init(hmm_core::sparse::EmissionInit::Random { seed: 1 });
    assert!(matches!(m.fit(&recs[..1], &random), Err(HmmError::InvalidOption { option: "init", .. })));
    // A group past the emission's states.
    let e = Emission::Poisson(Poisson::new(Mat::from_fn(1, 2, |_, _| 1.0)).unwrap());
    assert!(matches!(
        SparseHmm::with_family(vec![1.0], vec![vec![(0, 1.0)]], vec![Some(1)], e),
        Err(HmmError::BadGroup { state: 0, group: 1, n_groups: 1 })
    ));
    // A Bernoulli-only conversion says so.
    assert!(matches!(m.to_dense(), Err(HmmError::InvalidOption { option: "emission", .. })));
}
