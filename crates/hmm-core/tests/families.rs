//! `Hmm` (any emission family, missing values) against path enumeration,
//! against `BernoulliHmm`, and EM's guarantee.

use hmm_core::emission::{Bernoulli, Categorical, Covariance, Emission, Gaussian, Poisson, Priors};
use hmm_core::{BernoulliHmm, Dirichlet, Hmm, HmmError, HmmFitConfig, Mat, Par, Recording, Sequence};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const NAN: f64 = f64::NAN;

fn chain(k: usize) -> (Vec<f64>, Mat<f64>) {
    let start: Vec<f64> = (0..k).map(|j| (j + 1) as f64).collect();
    let total: f64 = start.iter().sum();
    let a = Mat::from_fn(k, k, |i, j| if i == j { 0.6 } else { 0.4 / (k - 1) as f64 });
    (start.iter().map(|v| v / total).collect(), a)
}

fn gaussian(cov: Covariance) -> Emission {
    let means = Mat::from_fn(2, 2, |j, f| [[0.0, 1.0], [1.5, -0.5]][j][f]);
    let full = |j: usize| Mat::from_fn(2, 2, |a, b| [[[1.0, 0.3], [0.3, 0.5]], [[0.7, -0.2], [-0.2, 1.2]]][j][a][b]);
    Emission::Gaussian(match cov {
        Covariance::Diag => Gaussian::diag(means, &Mat::from_fn(2, 2, |j, f| 0.4 + 0.3 * (j + f) as f64)).unwrap(),
        Covariance::Spherical => Gaussian::spherical(means, &[0.8, 0.5]).unwrap(),
        Covariance::Full => Gaussian::full(means, vec![full(0), full(1)]).unwrap(),
        _ => Gaussian::tied(means, full(1)).unwrap(),
    })
}

fn mixed() -> Emission {
    let cat = Categorical::new(vec![Mat::from_fn(2, 3, |j, s| [[0.2, 0.5, 0.3], [0.6, 0.3, 0.1]][j][s])]).unwrap();
    let poi = Poisson::new(Mat::from_fn(2, 1, |j, _| [1.5, 4.0][j])).unwrap();
    Emission::independent(vec![Emission::Categorical(cat), Emission::Poisson(poi), gaussian(Covariance::Full)]).unwrap()
}

/// `ln P(y)`, `P(H_t = j | y)` and the expected transitions by summing
/// over every state path.
fn enumerate(m: &Hmm, r: &Recording) -> (f64, Mat<f64>, Mat<f64>) {
    let (k, t_len) = (m.n_states(), r.len());
    let mut lb = Mat::zeros(0, 0);
    m.emission().log_probs(r.frames(), &mut lb);
    let (mut total, mut gamma, mut xi) = (0.0, Mat::<f64>::zeros(t_len, k), Mat::<f64>::zeros(k, k));
    for code in 0..k.pow(t_len as u32) {
        let path: Vec<usize> = (0..t_len).map(|t| code / k.pow(t as u32) % k).collect();
        let mut p = m.start()[path[0]] * lb[(0, path[0])].exp();
        for t in 1..t_len {
            p *= m.transitions()[(path[t - 1], path[t])] * lb[(t, path[t])].exp();
        }
        total += p;
        for t in 0..t_len {
            gamma[(t, path[t])] += p;
            if t > 0 {
                xi[(path[t - 1], path[t])] += p;
            }
        }
    }
    (total.ln(), Mat::from_fn(t_len, k, |t, j| gamma[(t, j)] / total), Mat::from_fn(k, k, |i, j| xi[(i, j)] / total))
}

/// `ln P(path, y)`.
fn path_score(m: &Hmm, r: &Recording, path: &[usize]) -> f64 {
    let mut lb = Mat::zeros(0, 0);
    m.emission().log_probs(r.frames(), &mut lb);
    let mut s = m.start()[path[0]].ln() + lb[(0, path[0])];
    for t in 1..path.len() {
        s += m.transitions()[(path[t - 1], path[t])].ln() + lb[(t, path[t])];
    }
    s
}

/// The most probable path by enumeration, and `ln P(path, y)`.
fn best_path(m: &Hmm, r: &Recording) -> (Vec<usize>, f64) {
    let (k, t_len) = (m.n_states(), r.len());
    let mut best = (Vec::new(), f64::NEG_INFINITY);
    for code in 0..k.pow(t_len as u32) {
        let path: Vec<usize> = (0..t_len).map(|t| code / k.pow(t as u32) % k).collect();
        let s = path_score(m, r, &path);
        if s > best.1 {
            best = (path, s);
        }
    }
    best
}

/// Every family, with missing values (a whole frame missing included), in
/// batches of recordings of different lengths: log-likelihoods, smoothed
/// marginals and expected transitions equal path enumeration.
#[test]
fn inference_equals_path_enumeration() {
    let (start, a) = chain(2);
    let cases = [
        gaussian(Covariance::Diag),
        gaussian(Covariance::Spherical),
        gaussian(Covariance::Full),
        gaussian(Covariance::Tied),
        mixed(),
    ];
    for (c, e) in cases.into_iter().enumerate() {
        let m = Hmm::new(start.clone(), a.clone(), e).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(c as u64);
        let mut recs: Vec<Recording> = (1..=6).map(|len| m.sample(len, &mut rng).1).collect();
        for (i, r) in recs.iter_mut().enumerate() {
            let f = r.n_features();
            let mut v: Vec<f64> = (0..r.len()).flat_map(|t| r.frame(t).to_vec()).collect();
            for (x, val) in v.iter_mut().enumerate() {
                if (x + i) % 3 == 0 || (i == 5 && x / f == 2) {
                    *val = NAN;
                }
            }
            *r = Recording::new(f, v).unwrap();
        }
        let lls = m.log_likelihoods(&recs, Par::Seq).unwrap();
        let posts = m.posteriors(&recs, Par::Seq).unwrap();
        for (i, r) in recs.iter().enumerate() {
            let (ll, gamma, xi) = enumerate(&m, r);
            assert!((lls[i] - ll).abs() < 1e-10 * ll.abs().max(1.0), "case {c}, recording {i}: {} vs {ll}", lls[i]);
            assert!((posts[i].log_likelihood - ll).abs() < 1e-10 * ll.abs().max(1.0));
            for t in 0..r.len() {
                for j in 0..2 {
                    assert!(
                        (posts[i].smoothed[(t, j)] - gamma[(t, j)]).abs() < 1e-12,
                        "case {c}, recording {i}, t {t}"
                    );
                }
            }
            for x in 0..2 {
                for y in 0..2 {
                    assert!((posts[i].expected_transitions[(x, y)] - xi[(x, y)]).abs() < 1e-12);
                }
            }
        }
        assert_eq!(lls, m.log_likelihoods(&recs, Par::rayon(2)).unwrap());
        // The online filter, frame by frame, equals the offline one.
        let offline = m.filters(&recs, Par::Seq).unwrap();
        for (r, off) in recs.iter().zip(&offline) {
            let mut on = m.online();
            for t in 0..r.len() {
                let b = on.update(r.frame(t)).unwrap().to_vec();
                for (j, bj) in b.iter().enumerate() {
                    assert!((bj - off.filtered[(t, j)]).abs() < 1e-12, "case {c}, online t {t}");
                }
            }
            assert!((on.log_likelihood() - off.log_likelihood).abs() < 1e-10 * off.log_likelihood.abs().max(1.0));
            let ahead = on.predict(2);
            assert!((ahead.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
        // Filtered marginals: the enumeration over each prefix's paths.
        let filters = m.filters(&recs, Par::Seq).unwrap();
        for (r, fl) in recs.iter().zip(&filters) {
            for t in 0..r.len() {
                let prefix =
                    Recording::new(r.n_features(), (0..=t).flat_map(|u| r.frame(u).to_vec()).collect()).unwrap();
                let (_, gamma, _) = enumerate(&m, &prefix);
                for j in 0..2 {
                    assert!((fl.filtered[(t, j)] - gamma[(t, j)]).abs() < 1e-12, "case {c}, filtered t {t}");
                }
            }
            assert!((fl.log_likelihood - enumerate(&m, r).0).abs() < 1e-10 * fl.log_likelihood.abs().max(1.0));
        }
        // A most probable path, by enumeration (a frame with every value
        // missing makes ties): the path found scores the best score.
        let paths = m.viterbi_paths(&recs, Par::Seq).unwrap();
        for (r, got) in recs.iter().zip(&paths) {
            let (_, score) = best_path(&m, r);
            assert!((got.log_probability - score).abs() < 1e-10 * score.abs().max(1.0), "case {c}");
            assert!((path_score(&m, r, &got.states) - score).abs() < 1e-10 * score.abs().max(1.0), "case {c}");
        }
    }
}

/// The Bernoulli family on `Hmm` gives `BernoulliHmm`'s results (another
/// emission path through the same engine), on long recordings too (several
/// tiles).
#[test]
fn the_bernoulli_family_is_bernoulli_hmm() {
    let (start, a) = chain(3);
    let p = Mat::from_fn(3, 4, |j, f| 0.1 + 0.8 * ((j * 5 + f * 3) % 7) as f64 / 6.0);
    let b = BernoulliHmm::new(start.clone(), a.clone(), p.clone()).unwrap();
    let m = Hmm::new(start, a, Emission::Bernoulli(Bernoulli::new(p).unwrap())).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let seqs: Vec<Sequence> = [5, 40, 3000, 3100].iter().map(|&t| b.sample(t, &mut rng).observations).collect();
    let recs: Vec<Recording> = seqs
        .iter()
        .map(|s| Recording::new(4, s.frames().flatten().map(|&v| f64::from(v)).collect()).unwrap())
        .collect();
    let want = b.posteriors(&seqs, Par::Seq).unwrap();
    let got = m.posteriors(&recs, Par::Seq).unwrap();
    for (w, g) in want.iter().zip(&got) {
        assert!((w.log_likelihood - g.log_likelihood).abs() < 1e-9 * w.log_likelihood.abs());
        for t in 0..w.smoothed.nrows() {
            for j in 0..3 {
                assert!((w.smoothed[(t, j)] - g.smoothed[(t, j)]).abs() < 1e-9);
            }
        }
    }
}

/// Baum-Welch with a fifth of the values missing: the observed-data
/// log-likelihood never decreases, for every family, and a diagonal
/// Gaussian's means come back from 400 recordings.
/// `n` recordings sampled from `truth` (recording `i` of `len(i)` frames,
/// ChaCha8 from `seed`), a value in five lost: value `x` of recording `i`
/// where `(7 x + i) % 5 == 0`.
fn sampled_with_values_lost(truth: &Hmm, n: usize, len: impl Fn(usize) -> usize, seed: u64) -> Vec<Recording> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|i| {
            let r = truth.sample(len(i), &mut rng).1;
            let f = r.n_features();
            let v = (0..r.len() * f).map(|x| if (x * 7 + i) % 5 == 0 { NAN } else { r.frame(x / f)[x % f] }).collect();
            Recording::new(f, v).unwrap()
        })
        .collect()
}

#[test]
fn em_with_missing_values_climbs_and_recovers_means() {
    let (start, a) = chain(2);
    for (c, e) in [gaussian(Covariance::Diag), gaussian(Covariance::Full), gaussian(Covariance::Tied), mixed()]
        .into_iter()
        .enumerate()
    {
        let truth = Hmm::new(start.clone(), a.clone(), e.clone()).unwrap();
        let recs = sampled_with_values_lost(&truth, 400, |i| 20 + i % 7, 10 + c as u64);
        // Start from the truth with the states' emissions moved: one
        // M-step on the statistics of skewed weights.
        let skewed = Hmm::new(vec![0.5, 0.5], Mat::from_fn(2, 2, |_, _| 0.5), e).unwrap();
        let start_model = skewed
            .fit(
                &recs,
                &HmmFitConfig::new().with_max_iterations(1).with_learn(hmm_core::HmmLearn {
                    start: false,
                    transitions: false,
                    ..Default::default()
                }),
            )
            .unwrap()
            .model;
        let fit = start_model.fit(&recs, &HmmFitConfig::new().with_max_iterations(30)).unwrap();
        for w in fit.trace.windows(2) {
            assert!(w[1] >= w[0] - 1e-9 * w[0].abs(), "case {c}: {} after {}", w[1], w[0]);
        }
        if c == 0 {
            let (Emission::Gaussian(got), Emission::Gaussian(want)) = (fit.model.emission(), truth.emission()) else {
                panic!("Gaussians")
            };
            // Label switching: compare with the closer assignment.
            let d = |p: usize| {
                (0..2)
                    .map(|j| (0..2).map(|f| (got.means()[(j ^ p, f)] - want.means()[(j, f)]).abs()).sum::<f64>())
                    .sum::<f64>()
            };
            assert!(d(0).min(d(1)) < 0.2, "means {:?}", got.means());
        }
    }
}

/// SQUAREM on the dense engine (`HmmFitConfig::with_acceleration`): on
/// sticky states with weak emissions, where plain EM crawls, a diagonal
/// Gaussian and independent categorical, Poisson and Bernoulli blocks (a
/// value in five lost) reach plain EM's fit in under half the E-steps, the
/// trace never falling; a full covariance runs plain EM.
#[test]
fn squarem_reaches_plain_em_in_fewer_e_steps() {
    let start = vec![0.5, 0.5];
    let a = Mat::from_fn(2, 2, |i, j| if i == j { 0.97 } else { 0.03 });
    let weak_gauss = Emission::Gaussian(
        Gaussian::diag(Mat::from_fn(2, 2, |j, f| [[0.0, 0.2], [0.4, -0.1]][j][f]), &Mat::from_fn(2, 2, |_, _| 1.0))
            .unwrap(),
    );
    let blocks = Emission::independent(vec![
        Emission::Categorical(
            Categorical::new(vec![Mat::from_fn(2, 3, |j, s| [[0.4, 0.35, 0.25], [0.3, 0.35, 0.35]][j][s])]).unwrap(),
        ),
        Emission::Poisson(Poisson::new(Mat::from_fn(2, 1, |j, _| [1.0, 1.4][j])).unwrap()),
        Emission::Bernoulli(Bernoulli::new(Mat::from_fn(2, 1, |j, _| [0.45, 0.6][j])).unwrap()),
    ])
    .unwrap();
    for (c, e) in [weak_gauss, blocks].into_iter().enumerate() {
        let truth = Hmm::new(start.clone(), a.clone(), e).unwrap();
        let recs = sampled_with_values_lost(&truth, 60, |i| 40 + i % 9, 30 + c as u64);
        let from = Hmm::new(
            vec![0.6, 0.4],
            Mat::from_fn(2, 2, |i, j| if i == j { 0.8 } else { 0.2 }),
            truth.emission().clone(),
        )
        .unwrap();
        let cfg = HmmFitConfig::new().with_max_iterations(5000).with_tolerance(1e-11);
        let plain = from.fit(&recs, &cfg).unwrap();
        let fast = from.fit(&recs, &cfg.clone().with_acceleration(hmm_core::Acceleration::Squarem)).unwrap();
        assert!(matches!(plain.stop, hmm_core::StopReason::Converged { .. }), "case {c}: {:?}", plain.stop);
        assert!(matches!(fast.stop, hmm_core::StopReason::Converged { .. }), "case {c}: {:?}", fast.stop);
        assert_eq!(plain.e_steps, plain.trace.len() - 1);
        // (150 against 432, and 62 against 204, when written.)
        assert!(2 * fast.e_steps < plain.e_steps, "case {c}: {} vs {}", fast.e_steps, plain.e_steps);
        assert!(fast.trace.windows(2).all(|w| w[1] >= w[0] - 1e-9 * w[0].abs()), "case {c}: {:?}", fast.trace);
        let (p, q) = (plain.trace.last().unwrap(), fast.trace.last().unwrap());
        assert!((p - q).abs() < 1e-7 * p.abs(), "case {c}: {p} vs {q}");
        for i in 0..2 {
            for j in 0..2 {
                let (x, y) = (plain.model.transitions()[(i, j)], fast.model.transitions()[(i, j)]);
                assert!((x - y).abs() < 1e-3, "case {c}: transition ({i}, {j}) {x} vs {y}");
            }
        }
    }
    let full = Hmm::new(start, a, gaussian(Covariance::Full)).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let recs: Vec<Recording> = (0..20).map(|_| full.sample(30, &mut rng).1).collect();
    let r = full
        .fit(&recs, &HmmFitConfig::new().with_max_iterations(15).with_acceleration(hmm_core::Acceleration::Squarem))
        .unwrap();
    assert_eq!(r.e_steps, r.trace.len() - 1, "plain EM: one E-step per iteration");
}

/// From `Hmm::initial` (k-means means, the data's covariance), Baum-Welch
/// finds two well separated Gaussian states of 200 recordings.
#[test]
fn a_fit_from_the_data_driven_start_finds_the_states() {
    let means = Mat::from_fn(2, 2, |j, f| [[0.0, 0.0], [6.0, -6.0]][j][f]);
    let truth = Hmm::new(
        vec![0.5, 0.5],
        Mat::from_fn(2, 2, |i, j| if i == j { 0.9 } else { 0.1 }),
        Emission::Gaussian(Gaussian::diag(means, &Mat::from_fn(2, 2, |_, _| 1.0)).unwrap()),
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let recs: Vec<Recording> = (0..200).map(|_| truth.sample(15, &mut rng).1).collect();
    let kind = hmm_core::emission::Kind::Gaussian { covariance: Covariance::Diag, features: 2, min_covar: 1e-3 };
    let init = Hmm::initial(&kind, 2, &recs, 3).unwrap();
    let fit = init.fit(&recs, &HmmFitConfig::new()).unwrap();
    let Emission::Gaussian(g) = fit.model.emission() else { panic!("a Gaussian") };
    let first = usize::from(g.means()[(0, 0)] > 3.0);
    for j in 0..2 {
        for f in 0..2 {
            assert!((g.means()[(j ^ first, f)] - truth_means(j, f)).abs() < 0.1, "{:?}", g.means());
        }
    }
    assert!((fit.model.transitions()[(first, first)] - 0.9).abs() < 0.03);
}

fn truth_means(j: usize, f: usize) -> f64 {
    [[0.0, 0.0], [6.0, -6.0]][j][f]
}

/// Bad input names the recording, the frame and the feature.
#[test]
fn bad_recordings_are_named() {
    let (start, a) = chain(2);
    let m = Hmm::new(start, a, mixed()).unwrap();
    let good = Recording::new(4, vec![0.0, 2.0, 0.5, NAN]).unwrap();
    let bad = Recording::new(4, vec![0.0, 2.0, 0.5, 0.1, 3.0, 2.5, 0.0, 0.0]).unwrap();
    let e = m.log_likelihoods(&[good.clone(), bad], Par::Seq).unwrap_err();
    assert!(matches!(e, HmmError::BadValue { sequence: 1, frame: 1, feature: 0, .. }), "{e}");
    let e = m.log_likelihoods(&[good, Recording::new(3, vec![0.0; 3]).unwrap()], Par::Seq).unwrap_err();
    assert!(matches!(e, HmmError::FeatureMismatch { sequence: 1, expected: 4, found: 3 }));
    assert!(matches!(Recording::new(3, vec![0.0; 4]), Err(HmmError::RaggedFrames { .. })));
    let mut on = m.online();
    assert!(matches!(on.update(&[3.0, 5.0, 0.5, 0.5]), Err(HmmError::BadValue { feature: 0, .. })));
    assert!(matches!(on.update(&[0.0]), Err(HmmError::FrameLength { expected: 4, found: 1 })));
    assert_eq!(on.steps(), 0);
    let (start, a) = chain(3);
    assert!(matches!(Hmm::new(start, a, mixed()), Err(HmmError::InvalidOption { .. })));
    let _ = Priors::default();
}

/// `em_step`'s Dirichlet priors and partial updates, against counts by path
/// enumeration: start and transitions `max(prior - 1 + count, 0)`
/// normalised, a zero transition kept at zero, the diagonal covariances
/// learned about the kept means (hmmlearn's `params="stc"`), computed here
/// as `sum_t gamma_tj (x_tf - mu_jf)^2 / sum_t gamma_tj`.
#[test]
fn em_step_priors_and_partial_updates_follow_the_counts() {
    let (start, mut a) = chain(2);
    a[(1, 0)] = 0.0;
    a[(1, 1)] = 1.0;
    let m = Hmm::new(start, a, gaussian(Covariance::Diag)).unwrap();
    let recs = vec![
        Recording::new(2, vec![0.1, 0.9, 1.2, NAN, 1.7, -0.3]).unwrap(),
        Recording::new(2, vec![-0.4, 1.4, 0.3, 0.8]).unwrap(),
    ];
    let (k, f) = (2, 2);
    let (mut s0, mut xi, mut occ, mut sq) =
        (vec![0.0; k], Mat::<f64>::zeros(k, k), vec![0.0; k], Mat::<f64>::zeros(k, f));
    let Emission::Gaussian(g) = m.emission() else { unreachable!() };
    let mut ll = 0.0;
    for r in &recs {
        let (l, gamma, x) = enumerate(&m, r);
        ll += l;
        xi += &x;
        for j in 0..k {
            s0[j] += gamma[(0, j)];
            for t in 0..r.len() {
                occ[j] += gamma[(t, j)];
                for ff in 0..f {
                    let (v, mu, var) = (r.frame(t)[ff], g.means()[(j, ff)], g.covars()[j][(ff, ff)]);
                    // A missing value: E[(x - mu)^2] = var given the state.
                    sq[(j, ff)] += gamma[(t, j)] * if v.is_nan() { var } else { (v - mu) * (v - mu) };
                }
            }
        }
    }
    let learn = hmm_core::HmmLearn {
        start: true,
        transitions: true,
        emission: hmm_core::emission::EmissionLearn { means: false, covariances: true },
    };
    let mut priors = Priors::default();
    priors.gaussian = hmm_core::emission::GaussianPriors::none();
    let cfg = HmmFitConfig::new().with_learn(learn).with_priors(priors).with_dirichlet_priors(3.0, 0.5);
    let step = m.em_step(&recs, &cfg).unwrap();
    assert!((step.log_likelihood - ll).abs() < 1e-10);
    let s: Vec<f64> = s0.iter().map(|c| c + 2.0).collect();
    for j in 0..k {
        assert!((step.model.start()[j] - s[j] / (s[0] + s[1])).abs() < 1e-12);
    }
    let r0: Vec<f64> = (0..k).map(|j| (xi[(0, j)] - 0.5).max(0.0)).collect();
    for j in 0..k {
        assert!((step.model.transitions()[(0, j)] - r0[j] / (r0[0] + r0[1])).abs() < 1e-12);
    }
    assert_eq!(step.model.transitions()[(1, 0)], 0.0);
    let Emission::Gaussian(new) = step.model.emission() else { unreachable!() };
    for j in 0..k {
        for ff in 0..f {
            assert_eq!(new.means()[(j, ff)], g.means()[(j, ff)]);
            assert!((new.covars()[j][(ff, ff)] - sq[(j, ff)] / occ[j]).abs() < 1e-12, "state {j} feature {ff}");
        }
    }
    // A parameter per entry (hmmlearn's array priors): start [3, 0.2], so
    // that state 1's count minus 0.8 may be cut at 0; transitions with a
    // heavy 0 -> 1 entry.
    let entries = cfg.clone().with_dirichlet_entries(
        Dirichlet::Entries(Mat::from_fn(1, 2, |_, j| [3.0, 0.2][j])),
        Dirichlet::Entries(Mat::from_fn(2, 2, |i, j| [[0.5, 4.0], [1.0, 1.0]][i][j])),
    );
    let step = m.em_step(&recs, &entries).unwrap();
    let s = [s0[0] + 2.0, (s0[1] - 0.8).max(0.0)];
    for j in 0..k {
        assert!((step.model.start()[j] - s[j] / (s[0] + s[1])).abs() < 1e-12);
    }
    let r0 = [(xi[(0, 0)] - 0.5).max(0.0), xi[(0, 1)] + 3.0];
    for j in 0..k {
        assert!((step.model.transitions()[(0, j)] - r0[j] / (r0[0] + r0[1])).abs() < 1e-12);
    }
    assert_eq!(step.model.transitions()[(1, 0)], 0.0);
    // Shapes and values are checked before any E-step.
    let wrong = cfg.clone().with_dirichlet_entries(Dirichlet::Entries(Mat::zeros(2, 1)), Dirichlet::All(1.0));
    let e = m.em_step(&recs, &wrong).unwrap_err();
    assert!(
        matches!(
            e,
            HmmError::Shape { what: "start prior", expected_rows: 1, expected_cols: 2, found_rows: 2, found_cols: 1 }
        ),
        "{e}"
    );
    let nan = Mat::from_fn(2, 2, |i, j| if (i, j) == (1, 0) { f64::NAN } else { 1.0 });
    let e =
        m.fit(&recs, &cfg.clone().with_dirichlet_entries(Dirichlet::All(1.0), Dirichlet::Entries(nan))).unwrap_err();
    assert!(matches!(e, HmmError::BadParameter { what: "transition prior", state: 1, .. }), "{e}");
    let e = m.fit(&recs, &cfg.clone().with_dirichlet_priors(f64::INFINITY, 1.0)).unwrap_err();
    assert!(matches!(e, HmmError::BadParameter { what: "start prior", .. }), "{e}");
    // Nothing to learn: the same model.
    let none =
        hmm_core::HmmLearn { start: false, transitions: false, emission: hmm_core::emission::EmissionLearn::NONE };
    assert_eq!(m.em_step(&recs, &HmmFitConfig::new().with_learn(none)).unwrap().model, m);
}

/// Every family round-trips through its model file to the bit; a
/// `BernoulliHmm` file loads as a Bernoulli emission; bad files are
/// refused with errors that say what is wrong, never a panic, whatever
/// bytes are changed (a fixed-seed fuzz of one byte, a truncation or a
/// deleted character at a time).
#[test]
fn model_files_round_trip_and_bad_ones_are_refused() {
    use proptest::prelude::*;
    use proptest::test_runner::{Config, TestRunner};
    let (start, a) = chain(2);
    let mut models: Vec<Hmm> = [Covariance::Diag, Covariance::Spherical, Covariance::Full, Covariance::Tied]
        .into_iter()
        .map(|c| Hmm::new(start.clone(), a.clone(), gaussian(c)).unwrap())
        .collect();
    models.push(Hmm::new(start.clone(), a.clone(), mixed()).unwrap());
    let p = Mat::from_fn(2, 3, |j, f| 0.1 + 0.2 * (j + f) as f64);
    models.push(Hmm::new(start.clone(), a.clone(), Emission::Bernoulli(Bernoulli::new(p.clone()).unwrap())).unwrap());
    for m in &models {
        assert_eq!(&Hmm::from_json(&m.to_json()).unwrap(), m);
    }
    let b = BernoulliHmm::new(start.clone(), a.clone(), p).unwrap();
    assert_eq!(&Hmm::from_json(&b.to_json()).unwrap(), models.last().unwrap());
    let text = models[2].to_json();
    let refuse = |t: &str, what: &str| match Hmm::from_json(t) {
        Err(HmmError::Format { message }) => assert!(message.contains(what), "{message:?} lacks {what:?}"),
        other => panic!("{other:?}"),
    };
    refuse(&text.replace("\"hmm-core/hmm\"", "\"other\""), "`format`");
    refuse(&text.replace("\"version\": 1", "\"version\": 9"), "`version` 9");
    refuse(&text.replace("\"full\"", "\"round\""), "`covariance`");
    refuse(&text.replace("\"n_states\": 2", "\"n_states\": 3"), "`n_states` is 3");
    refuse(&text.replace("\"gaussian\"", "\"gamma\""), "gamma");
    refuse(&text.replace("\"means\"", "\"mean\""), "mean");
    assert!(matches!(
        Hmm::from_json(&models[0].to_json().replace("\"diag\"", "\"full\"")),
        Err(HmmError::Format { .. })
    ));
    let mut runner = TestRunner::new_with_rng(
        Config { cases: 2000, ..Config::default() },
        proptest::test_runner::TestRng::deterministic_rng(proptest::test_runner::RngAlgorithm::ChaCha),
    );
    let all: Vec<String> = models.iter().map(Hmm::to_json).collect();
    runner
        .run(&(0..all.len(), any::<prop::sample::Index>(), any::<u8>(), 0..3u8), |(m, at, byte, how)| {
            let mut bytes = all[m].clone().into_bytes();
            let i = at.index(bytes.len());
            match how {
                0 => bytes[i] = byte,
                1 => bytes.truncate(i),
                _ => {
                    bytes.remove(i);
                }
            }
            let text = String::from_utf8_lossy(&bytes);
            // Ok (a change that keeps a valid model) or an error; never a panic.
            let _ = Hmm::from_json(&text);
            Ok(())
        })
        .unwrap();
}

/// The flat start of a family, by hand: two states, so each half of every
/// recording goes to its own state; the means and variances are those of
/// the halves' observed values; start and transitions are the Bernoulli
/// flat start's for the same lengths and seed.
#[test]
fn the_segmental_start_of_a_family_averages_the_segments() {
    let recs = vec![
        Recording::new(1, vec![1.0, 2.0, 10.0, 12.0]).unwrap(),
        Recording::new(1, vec![3.0, NAN, 14.0, 16.0]).unwrap(),
    ];
    let kind = hmm_core::emission::Kind::Gaussian { covariance: Covariance::Diag, features: 1, min_covar: 1e-3 };
    let mut priors = Priors::default();
    priors.gaussian = hmm_core::emission::GaussianPriors::none();
    let m = Hmm::segmental(&kind, 2, &recs, 5, 0, &priors).unwrap();
    let Emission::Gaussian(g) = m.emission() else { unreachable!() };
    // State 1 takes 10, 12, 14, 16 (state 0's lost value counts as its
    // initial mean's expectation, so only state 1 is pinned here).
    assert_eq!(g.means()[(1, 0)], 13.0);
    assert!((g.covars()[1][(0, 0)] - 5.0).abs() < 1e-12); // (9 + 1 + 1 + 9) / 4
    let seqs: Vec<Sequence> = [4, 4].iter().map(|&n| Sequence::new(1, vec![0; n]).unwrap()).collect();
    let b = hmm_core::segmental_model(&seqs, 2, 5, 0, 1e-3).unwrap();
    assert_eq!(m.start(), b.start());
    assert_eq!(m.transitions(), b.transitions());
}
