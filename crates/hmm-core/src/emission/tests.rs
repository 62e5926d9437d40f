//! The families against values by hand, brute force and EM's guarantee.

use faer::Mat;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;

const NAN: f64 = f64::NAN;

fn frames(rows: &[Vec<f64>]) -> Mat<f64> {
    Mat::from_fn(rows.len(), rows[0].len(), |t, f| rows[t][f])
}

fn log_probs(e: &Emission, rows: &[Vec<f64>]) -> Mat<f64> {
    let x = frames(rows);
    e.check_frames(x.as_ref()).unwrap();
    let mut out = Mat::zeros(0, 0);
    e.log_probs(x.as_ref(), &mut out);
    out
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    a == b || (a - b).abs() <= tol * (1.0 + b.abs())
}

/// Two states, three features of every family.
fn families() -> Vec<Emission> {
    let p = Mat::from_fn(2, 3, |j, f| [[0.2, 0.7, 0.5], [0.9, 0.1, 0.35]][j][f]);
    let cat = vec![
        Mat::from_fn(2, 2, |j, s| [[0.3, 0.7], [0.6, 0.4]][j][s]),
        Mat::from_fn(2, 3, |j, s| [[0.2, 0.5, 0.3], [0.1, 0.1, 0.8]][j][s]),
        Mat::from_fn(2, 4, |j, s| [[0.25, 0.25, 0.4, 0.1], [0.7, 0.1, 0.1, 0.1]][j][s]),
    ];
    let rates = Mat::from_fn(2, 3, |j, f| [[0.5, 2.0, 7.5], [3.0, 0.0, 1.25]][j][f]);
    let means = Mat::from_fn(2, 3, |j, f| [[0.0, 1.0, -1.0], [2.0, -0.5, 0.25]][j][f]);
    let full = |j: usize| {
        let a = [[2.0, 0.5, 0.3], [0.5, 1.0, -0.2], [0.3, -0.2, 0.8]];
        let b = [[1.0, -0.4, 0.0], [-0.4, 0.5, 0.1], [0.0, 0.1, 1.5]];
        Mat::from_fn(3, 3, |x, y| if j == 0 { a[x][y] } else { b[x][y] })
    };
    vec![
        Emission::Bernoulli(Bernoulli::new(p).unwrap()),
        Emission::Categorical(Categorical::new(cat).unwrap()),
        Emission::Poisson(Poisson::new(rates).unwrap()),
        Emission::Gaussian(
            Gaussian::diag(means.clone(), &Mat::from_fn(2, 3, |j, f| 0.5 + j as f64 + f as f64)).unwrap(),
        ),
        Emission::Gaussian(Gaussian::spherical(means.clone(), &[0.7, 1.9]).unwrap()),
        Emission::Gaussian(Gaussian::full(means.clone(), vec![full(0), full(1)]).unwrap()),
        Emission::Gaussian(Gaussian::tied(means, full(1)).unwrap()),
    ]
}

/// A frame each family can take.
fn frame_for(e: &Emission) -> Vec<f64> {
    match e {
        Emission::Bernoulli(_) => vec![1.0, 0.0, 1.0],
        Emission::Categorical(_) => vec![1.0, 2.0, 0.0],
        Emission::Poisson(_) => vec![4.0, 0.0, 5.0],
        _ => vec![0.4, -1.2, 0.9],
    }
}

/// The same family with feature `drop` deleted.
fn without(e: &Emission, drop: usize) -> Emission {
    let keep: Vec<usize> = (0..e.n_features()).filter(|&f| f != drop).collect();
    let cols = |m: MatRef<'_, f64>| Mat::from_fn(m.nrows(), keep.len(), |j, f| m[(j, keep[f])]);
    let sub = |m: &Mat<f64>| Mat::from_fn(keep.len(), keep.len(), |a, b| m[(keep[a], keep[b])]);
    match e {
        Emission::Bernoulli(b) => Emission::Bernoulli(Bernoulli::new(cols(b.probabilities())).unwrap()),
        Emission::Categorical(c) => Emission::Categorical(
            Categorical::new(keep.iter().map(|&f| c.probabilities()[f].clone()).collect()).unwrap(),
        ),
        Emission::Poisson(p) => Emission::Poisson(Poisson::new(cols(p.rates())).unwrap()),
        Emission::Gaussian(g) => {
            let means = cols(g.means());
            let covs: Vec<Mat<f64>> = g.covars().iter().map(sub).collect();
            Emission::Gaussian(match g.covariance() {
                Covariance::Diag => {
                    Gaussian::diag(means, &Mat::from_fn(2, keep.len(), |j, f| covs[j][(f, f)])).unwrap()
                }
                Covariance::Spherical => Gaussian::spherical(means, &[covs[0][(0, 0)], covs[1][(0, 0)]]).unwrap(),
                Covariance::Full => Gaussian::full(means, covs).unwrap(),
                Covariance::Tied => Gaussian::tied(means, covs[0].clone()).unwrap(),
            })
        }
        Emission::Independent(_) => unreachable!(),
    }
}

/// A frame scored with a feature missing equals the same model with that
/// feature deleted from the frame (for a full covariance: the Gaussian of
/// the observed sub-vector); with every feature missing it scores 0.
#[test]
fn a_missing_feature_is_the_feature_deleted() {
    for e in families() {
        let x = frame_for(&e);
        for drop in 0..3 {
            let mut missing = x.clone();
            missing[drop] = NAN;
            let got = log_probs(&e, &[missing]);
            let reduced: Vec<f64> = (0..3).filter(|&f| f != drop).map(|f| x[f]).collect();
            let want = log_probs(&without(&e, drop), &[reduced]);
            for j in 0..2 {
                assert!(close(got[(0, j)], want[(0, j)], 1e-13), "{e:?}, feature {drop} missing, state {j}");
            }
        }
        let none = log_probs(&e, &[vec![NAN; 3]]);
        assert_eq!((none[(0, 0)], none[(0, 1)]), (0.0, 0.0));
    }
}

/// Densities by hand: a 2-d normal with an explicit inverse and
/// determinant, a Poisson pmf, a categorical and a Bernoulli product.
#[test]
fn densities_by_hand() {
    let means = Mat::from_fn(1, 2, |_, f| [1.0, -1.0][f]);
    let cov = Mat::from_fn(2, 2, |a, b| [[2.0, 0.5], [0.5, 1.0]][a][b]);
    let g = Emission::Gaussian(Gaussian::full(means, vec![cov]).unwrap());
    let (d1, d2) = (0.5 - 1.0, 0.3 + 1.0);
    let det: f64 = 2.0 * 1.0 - 0.25;
    let quad = (d1 * d1 * 1.0 - 2.0 * 0.5 * d1 * d2 + d2 * d2 * 2.0) / det;
    let want = -(2.0 * std::f64::consts::PI).ln() - 0.5 * det.ln() - 0.5 * quad;
    assert!(close(log_probs(&g, &[vec![0.5, 0.3]])[(0, 0)], want, 1e-14));
    let p = Emission::Poisson(Poisson::new(Mat::from_fn(1, 2, |_, f| [2.0, 0.0][f])).unwrap());
    // 2^3 e^-2 / 3!, and a zero rate gives 0 probability mass away from 0.
    assert!(close(log_probs(&p, &[vec![3.0, 0.0]])[(0, 0)], 3.0 * 2f64.ln() - 2.0 - 6f64.ln(), 1e-14));
    assert_eq!(log_probs(&p, &[vec![3.0, 1.0]])[(0, 0)], f64::NEG_INFINITY);
    let fams = families();
    let c = log_probs(&fams[1], &[vec![1.0, 2.0, 0.0]]);
    assert!(close(c[(0, 1)], (0.4f64 * 0.8 * 0.7).ln(), 1e-14));
    // Diagonal: a sum of 1-d normal log-densities (state 1: means 2, -0.5,
    // 0.25; variances 1.5, 2.5, 3.5), one feature missing.
    let d = log_probs(&fams[3], &[vec![0.4, NAN, 0.9]]);
    let n1 = |x: f64, m: f64, v: f64| -0.5 * ((2.0 * std::f64::consts::PI * v).ln() + (x - m) * (x - m) / v);
    assert!(close(d[(0, 1)], n1(0.4, 2.0, 1.5) + n1(0.9, 0.25, 3.5), 1e-14));
    let b = log_probs(&fams[0], &[vec![1.0, 0.0, 1.0]]);
    assert!(close(b[(0, 0)], (0.2f64 * 0.3 * 0.5).ln(), 1e-14));
}

/// Each family's probabilities sum (or integrate) to one over its values.
#[test]
fn distributions_are_normalised() {
    let fams = families();
    // Poisson: the third feature alone (rates 7.5 and 1.25), counts 0..100.
    for j in 0..2 {
        let total: f64 = (0..100).map(|x| log_probs(&fams[2], &[vec![NAN, NAN, x as f64]])[(0, j)].exp()).sum();
        assert!(close(total, 1.0, 1e-12));
        let total: f64 = (0..4).map(|s| log_probs(&fams[1], &[vec![NAN, NAN, s as f64]])[(0, j)].exp()).sum();
        assert!(close(total, 1.0, 1e-12));
    }
    // A full-covariance Gaussian's first feature alone, by the midpoint rule.
    let h = 1e-3;
    let total: f64 = (0..20_000)
        .map(|i| log_probs(&fams[5], &[vec![-10.0 + (i as f64 + 0.5) * h, NAN, NAN]])[(0, 0)].exp() * h)
        .sum();
    assert!(close(total, 1.0, 1e-9));
}

/// The values each family takes, and where a bad one is.
#[test]
fn bad_values_are_named() {
    let fams = families();
    let bad = |e: &Emission, row: Vec<f64>| e.check_frames(frames(&[vec![NAN; 3], row]).as_ref()).unwrap_err();
    assert!(matches!(bad(&fams[0], vec![1.0, 0.5, 0.0]), HmmError::BadValue { frame: 1, feature: 1, .. }));
    assert!(matches!(bad(&fams[1], vec![1.0, 3.0, 0.0]), HmmError::BadValue { frame: 1, feature: 1, .. }));
    assert!(matches!(bad(&fams[1], vec![1.0, 1.0, -1.0]), HmmError::BadValue { frame: 1, feature: 2, .. }));
    assert!(matches!(bad(&fams[2], vec![1.5, 1.0, 0.0]), HmmError::BadValue { frame: 1, feature: 0, .. }));
    assert!(matches!(bad(&fams[3], vec![1.0, f64::INFINITY, 0.0]), HmmError::BadValue { frame: 1, feature: 1, .. }));
    let mixed = Emission::independent(vec![fams[0].clone(), fams[5].clone()]).unwrap();
    let e = mixed.check_frames(frames(&[vec![1.0, 0.0, 2.0, 0.5, 0.5, 0.5]]).as_ref()).unwrap_err();
    assert!(matches!(e, HmmError::BadValue { frame: 0, feature: 2, .. }));
    assert!(matches!(
        mixed.check_frames(frames(&[vec![1.0; 5]]).as_ref()),
        Err(HmmError::FrameLength { expected: 6, found: 5 })
    ));
    assert!(Gaussian::full(Mat::zeros(1, 2), vec![Mat::from_fn(2, 2, |a, b| [[1.0, 2.0], [2.0, 1.0]][a][b])]).is_err());
    assert!(Gaussian::diag(Mat::zeros(1, 2), &Mat::from_fn(1, 2, |_, f| [1.0, 0.0][f])).is_err());
    assert!(Poisson::new(Mat::from_fn(1, 1, |_, _| -1.0)).is_err());
}

/// Independent blocks: the log-likelihood is the sum of the blocks'.
#[test]
fn blocks_add_up() {
    let fams = families();
    let mixed = Emission::independent(vec![fams[0].clone(), fams[2].clone(), fams[6].clone()]).unwrap();
    let row = [frame_for(&fams[0]), frame_for(&fams[2]), frame_for(&fams[6])].concat();
    let got = log_probs(&mixed, &[row]);
    for j in 0..2 {
        let want: f64 = [0, 2, 6].iter().map(|&i| log_probs(&fams[i], &[frame_for(&fams[i])])[(0, j)]).sum();
        assert!(close(got[(0, j)], want, 1e-14));
    }
    assert_eq!(mixed.n_features(), 9);
}

/// The conditional moments of a missing coordinate of a 2-d normal, by
/// hand: `E[x2 | x1] = mu2 + s12 / s11 (x1 - mu1)`, `Var = s22 - s12^2 / s11`.
#[test]
fn missing_gaussian_coordinates_are_filled_in_by_their_conditional_moments() {
    let means = Mat::from_fn(1, 2, |_, f| [1.0, -1.0][f]);
    let cov = Mat::from_fn(2, 2, |a, b| [[2.0, 0.5], [0.5, 1.0]][a][b]);
    let g = Emission::Gaussian(Gaussian::full(means, vec![cov]).unwrap());
    let mut st = g.new_stats();
    g.accumulate(&mut st, frames(&[vec![3.0, NAN]]).as_ref(), Mat::from_fn(1, 1, |_, _| 0.5).as_ref());
    let (m2, v2) = (-1.0 + 0.5 / 2.0 * (3.0 - 1.0), 1.0 - 0.25 / 2.0);
    let Stats::Outer { occupancy, first, second } = st else { panic!("full statistics") };
    assert_eq!(occupancy, vec![0.5]);
    assert!(close(first[(0, 0)], 1.5, 1e-15) && close(first[(0, 1)], 0.5 * m2, 1e-15));
    assert!(close(second[0][(1, 1)], 0.5 * (m2 * m2 + v2), 1e-15));
    assert!(close(second[0][(0, 1)], 0.5 * 3.0 * m2, 1e-15) && close(second[0][(0, 0)], 4.5, 1e-15));
}

/// With complete data, the M-step is hmmlearn's formula computed here from
/// the weighted data directly (its default priors).
#[test]
fn m_step_matches_the_weighted_formulas() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let fams = families();
    let n = 40;
    for e in [&fams[3], &fams[5], &fams[6]] {
        let rows: Vec<Vec<f64>> = (0..n).map(|t| e.sample(t % 2, &mut rng)).collect();
        let gamma = Mat::from_fn(n, 2, |t, j| if j == 0 { (t as f64 * 0.37).sin().abs() } else { 0.3 });
        let x = frames(&rows);
        let mut st = e.new_stats();
        e.accumulate(&mut st, x.as_ref(), gamma.as_ref());
        let pr = Priors::default();
        let Emission::Gaussian(new) = e.m_step(&st, &pr).unwrap() else { panic!("a Gaussian") };
        let Emission::Gaussian(old) = e else { panic!("a Gaussian") };
        let w: Vec<f64> = (0..2).map(|j| (0..n).map(|t| gamma[(t, j)]).sum()).collect();
        let mu = |j: usize, a: usize| (0..n).map(|t| gamma[(t, j)] * rows[t][a]).sum::<f64>() / w[j];
        let scatter = |j: usize, a: usize, b: usize| {
            (0..n).map(|t| gamma[(t, j)] * (rows[t][a] - mu(j, a)) * (rows[t][b] - mu(j, b))).sum::<f64>()
        };
        for j in 0..2 {
            for a in 0..3 {
                assert!(close(new.means()[(j, a)], mu(j, a), 1e-12));
                for b in 0..3 {
                    let want = match old.covariance() {
                        Covariance::Diag if a == b => (0.01 + scatter(j, a, a)) / w[j],
                        Covariance::Diag => 0.0,
                        Covariance::Full => (0.01 + scatter(j, a, b)) / w[j],
                        _ => (0.01 + scatter(0, a, b) + scatter(1, a, b)) / (w[0] + w[1]),
                    };
                    assert!(close(new.covars()[j][(a, b)], want, 1e-11), "{:?} state {j} ({a}, {b})", old.covariance());
                }
            }
        }
    }
}

/// EM on a mixture of two states (fixed weights) with a fifth of the
/// values missing: the observed-data log-likelihood never decreases, for
/// every family and for blocks of several.
#[test]
fn em_with_missing_values_never_decreases_the_observed_likelihood() {
    let fams = families();
    let mixed = Emission::independent(vec![fams[1].clone(), fams[5].clone()]).unwrap();
    let mut cases: Vec<Emission> = fams.clone();
    cases.push(mixed);
    for (c, truth) in cases.iter().enumerate() {
        let mut rng = ChaCha8Rng::seed_from_u64(c as u64);
        let n = 300;
        let mut rows: Vec<Vec<f64>> = (0..n).map(|t| truth.sample(usize::from(t % 3 == 0), &mut rng)).collect();
        for (t, r) in rows.iter_mut().enumerate() {
            for (f, v) in r.iter_mut().enumerate() {
                if (t * 7 + f * 3) % 5 == 0 {
                    *v = NAN;
                }
            }
        }
        let x = frames(&rows);
        truth.check_frames(x.as_ref()).unwrap();
        // Start away from the truth: the states' parameters swapped and
        // moved a little, by one M-step on skewed weights.
        let mut model = truth.clone();
        let mut st = model.new_stats();
        let skew = Mat::from_fn(n, 2, |t, j| if (t + j) % 2 == 0 { 0.9 } else { 0.1 });
        model.accumulate(&mut st, x.as_ref(), skew.as_ref());
        let priors = Priors { gaussian: GaussianPriors::none(), ..Priors::default() };
        model = model.m_step(&st, &priors).unwrap();
        let mut last = f64::NEG_INFINITY;
        for it in 0..25 {
            let mut lp = Mat::zeros(0, 0);
            model.log_probs(x.as_ref(), &mut lp);
            let mut gamma = Mat::zeros(n, 2);
            let mut ll = 0.0;
            for t in 0..n {
                let m = lp[(t, 0)].max(lp[(t, 1)]);
                let z = 0.5 * ((lp[(t, 0)] - m).exp() + (lp[(t, 1)] - m).exp());
                ll += m + z.ln();
                for j in 0..2 {
                    gamma[(t, j)] = 0.5 * (lp[(t, j)] - m).exp() / z;
                }
            }
            assert!(ll >= last - 1e-9 * last.abs(), "case {c}, iteration {it}: {ll} after {last}");
            last = ll;
            let mut st = model.new_stats();
            model.accumulate(&mut st, x.as_ref(), gamma.as_ref());
            model = model.m_step(&st, &priors).unwrap();
        }
    }
}

/// Samples have the family's moments (20,000 draws, within 4 standard
/// errors): a full Gaussian's mean and covariance, Poisson means,
/// categorical frequencies.
#[test]
fn samples_have_the_right_moments() {
    let fams = families();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let n = 20_000;
    let Emission::Gaussian(g) = &fams[5] else { panic!("a Gaussian") };
    let xs: Vec<Vec<f64>> = (0..n).map(|_| fams[5].sample(1, &mut rng)).collect();
    for a in 0..3 {
        let m: f64 = xs.iter().map(|x| x[a]).sum::<f64>() / n as f64;
        let sd = (g.covars()[1][(a, a)] / n as f64).sqrt();
        assert!((m - g.means()[(1, a)]).abs() < 4.0 * sd, "mean of feature {a}: {m}");
        for b in 0..3 {
            let c: f64 =
                xs.iter().map(|x| (x[a] - g.means()[(1, a)]) * (x[b] - g.means()[(1, b)])).sum::<f64>() / n as f64;
            assert!((c - g.covars()[1][(a, b)]).abs() < 0.05, "covariance ({a}, {b}): {c}");
        }
    }
    let counts: Vec<Vec<f64>> = (0..n).map(|_| fams[2].sample(0, &mut rng)).collect();
    for (f, lam) in [0.5, 2.0, 7.5].iter().enumerate() {
        let m: f64 = counts.iter().map(|x| x[f]).sum::<f64>() / n as f64;
        assert!((m - lam).abs() < 4.0 * (lam / n as f64).sqrt(), "Poisson mean {m} against {lam}");
    }
    let syms: Vec<Vec<f64>> = (0..n).map(|_| fams[1].sample(1, &mut rng)).collect();
    for (s, p) in [0.1, 0.1, 0.8].iter().enumerate() {
        let freq = syms.iter().filter(|x| x[1] == s as f64).count() as f64 / n as f64;
        assert!((freq - p).abs() < 4.0 * (p * (1.0 - p) / n as f64).sqrt());
    }
}

/// Initial parameters from the data: valid for every kind, the same for the
/// same seed; a Gaussian's covariance is the data's plus `min_covar` on the
/// diagonal (by hand), and k-means finds two well separated clusters.
#[test]
fn initial_parameters_come_from_the_data() {
    let kinds = [
        Kind::Bernoulli { features: 2 },
        Kind::Categorical { symbols: vec![3, 2] },
        Kind::Poisson { features: 2 },
        Kind::Gaussian { covariance: Covariance::Diag, features: 2, min_covar: 1e-3 },
        Kind::Gaussian { covariance: Covariance::Spherical, features: 2, min_covar: 1e-3 },
        Kind::Gaussian { covariance: Covariance::Full, features: 2, min_covar: 1e-3 },
        Kind::Gaussian { covariance: Covariance::Tied, features: 2, min_covar: 1e-3 },
    ];
    // Two clusters, around (0, 0) and (10, 10), one value missing.
    let rows: Vec<Vec<f64>> = (0..40)
        .map(|t| {
            let c = if t % 2 == 0 { 0.0 } else { 10.0 };
            let e = ((t * 7) % 5) as f64 / 10.0 - 0.2;
            vec![c + e, if t == 3 { NAN } else { c - e }]
        })
        .collect();
    let x = frames(&rows);
    let counts = frames(&(0..40).map(|t| vec![(t % 3) as f64, (t % 2) as f64]).collect::<Vec<_>>());
    let binary = frames(&(0..40).map(|t| vec![(t % 2) as f64, ((t / 3) % 2) as f64]).collect::<Vec<_>>());
    for kind in &kinds {
        let data = match kind {
            Kind::Gaussian { .. } => x.as_ref(),
            Kind::Bernoulli { .. } => binary.as_ref(),
            _ => counts.as_ref(),
        };
        let a = kind.initial(2, data, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
        let b = kind.initial(2, data, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
        assert_eq!(a, b);
        a.check_frames(data).unwrap();
        assert_eq!((a.n_states(), a.n_features()), (2, 2));
    }
    let Emission::Gaussian(g) = kinds[5].initial(2, x.as_ref(), &mut ChaCha8Rng::seed_from_u64(4)).unwrap() else {
        panic!("a Gaussian")
    };
    let centres: Vec<f64> = (0..2).map(|j| g.means()[(j, 0)]).collect();
    assert!(centres.iter().any(|&c| c.abs() < 0.5) && centres.iter().any(|&c| (c - 10.0).abs() < 0.5), "{centres:?}");
    // The covariance by hand, the missing value at its feature's mean.
    let mean: Vec<f64> = (0..2)
        .map(|a| {
            let xs: Vec<f64> = rows.iter().map(|r| r[a]).filter(|v| !v.is_nan()).collect();
            xs.iter().sum::<f64>() / xs.len() as f64
        })
        .collect();
    let filled: Vec<Vec<f64>> =
        rows.iter().map(|r| (0..2).map(|a| if r[a].is_nan() { mean[a] } else { r[a] }).collect()).collect();
    for a in 0..2 {
        for b in 0..2 {
            let s: f64 = filled.iter().map(|r| (r[a] - mean[a]) * (r[b] - mean[b])).sum::<f64>() / 39.0;
            let want = s + if a == b { 1e-3 } else { 0.0 };
            assert!(close(g.covars()[0][(a, b)], want, 1e-12));
        }
    }
    assert!(kinds[0].initial(2, x.subcols(0, 1), &mut ChaCha8Rng::seed_from_u64(1)).is_err());
}
