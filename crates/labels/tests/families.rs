//! `BehaviourModel` over hmm-core's `Hmm` (any emission family, missing
//! values): the paper's estimate from the reference recursions' marginals
//! (a Gaussian model with lost values), and the same numbers as over
//! `BernoulliHmm` for Bernoulli emissions.

use hmm_core::emission::{Bernoulli, Emission, Gaussian};
use hmm_core::{BernoulliHmm, Hmm, Mat, Recording, Sequence};
use labels::{BehaviourModel, Fallback};

const NAN: f64 = f64::NAN;

fn chain() -> (Vec<f64>, Mat<f64>) {
    (vec![0.6, 0.3, 0.1], Mat::from_fn(3, 3, |i, j| [[0.7, 0.2, 0.1], [0.1, 0.6, 0.3], [0.25, 0.25, 0.5]][i][j]))
}

#[test]
fn the_estimate_over_a_gaussian_model_with_lost_values_is_the_papers_equation() {
    let (start, a) = chain();
    let means = Mat::from_fn(3, 2, |j, f| [[0.0, 1.0], [2.0, -1.0], [-2.0, 0.5]][j][f]);
    let g = Gaussian::diag(means, &Mat::from_fn(3, 2, |j, f| 0.5 + 0.25 * (j + f) as f64)).unwrap();
    let m = Hmm::new(start, a, Emission::Gaussian(g)).unwrap();
    let demos = [
        Recording::new(2, vec![0.1, 0.8, NAN, -1.2, 1.9, NAN, -2.1, 0.4]).unwrap(),
        Recording::new(2, vec![NAN, NAN, 2.2, -0.7, -1.5, 0.9]).unwrap(),
    ];
    let labels: [Vec<Vec<bool>>; 2] = [
        vec![vec![true, false], vec![false, true], vec![false, true], vec![true, true]],
        vec![vec![false, false], vec![false, true], vec![true, false]],
    ];
    let pairs: Vec<(&Recording, &[Vec<bool>])> = demos.iter().zip(&labels).map(|(d, l)| (d, l.as_slice())).collect();
    let bm = BehaviourModel::estimate(&m, vec!["a".into(), "b".into()], &pairs, Fallback::Marginal).unwrap();
    // sum_t gamma_t(k) [u_t] / sum_t gamma_t(k), gamma from the exact log-space recursions.
    let (mut num, mut den) = (vec![[0.0; 2]; 3], [0.0; 3]);
    for (d, l) in demos.iter().zip(&labels) {
        let (gamma, _, _) = m.log_space_posterior(d);
        for (t, row) in l.iter().enumerate() {
            for k in 0..3 {
                den[k] += gamma[(t, k)];
                for u in 0..2 {
                    if row[u] {
                        num[k][u] += gamma[(t, k)];
                    }
                }
            }
        }
    }
    for (k, (row, d)) in num.iter().zip(den).enumerate() {
        for (u, n) in row.iter().enumerate() {
            assert!((bm.probability(k, u) - n / d).abs() < 1e-12, "state {k}, behaviour {u}");
        }
    }
    // Delayed prediction: the filtered belief pushed through A, online as offline.
    let rows = bm.predict(&m, &demos[0], 1).unwrap();
    let mut online = bm.online(&m, 1).unwrap();
    for (t, row) in rows.iter().enumerate() {
        let p = online.update(demos[0].frame(t)).unwrap();
        for u in 0..2 {
            assert!((p[u] - row[u]).abs() < 1e-12);
        }
    }
    assert_eq!(rows.len(), 3);
}

#[test]
fn bernoulli_emissions_give_the_bernoulli_model_s_numbers() {
    let (start, a) = chain();
    let p = Mat::from_fn(3, 2, |j, f| [[0.9, 0.2], [0.3, 0.7], [0.5, 0.1]][j][f]);
    let dense = BernoulliHmm::new(start.clone(), a.clone(), p.clone()).unwrap();
    let family = Hmm::new(start, a, Emission::Bernoulli(Bernoulli::new(p).unwrap())).unwrap();
    let frames: [&[u8]; 2] = [&[1, 0, 0, 1, 1, 1, 0, 0, 1, 0], &[0, 1, 1, 1, 0, 0]];
    let seqs: Vec<Sequence> = frames.iter().map(|f| Sequence::new(2, f.to_vec()).unwrap()).collect();
    let recs: Vec<Recording> =
        frames.iter().map(|f| Recording::new(2, f.iter().map(|&v| f64::from(v)).collect()).unwrap()).collect();
    let labels: [Vec<Vec<bool>>; 2] =
        [(0..5).map(|t| vec![t % 2 == 0]).collect(), (0..3).map(|t| vec![t == 1]).collect()];
    let names = vec!["hold".to_owned()];
    let on_seqs: Vec<(&Sequence, &[Vec<bool>])> = seqs.iter().zip(&labels).map(|(s, l)| (s, l.as_slice())).collect();
    let on_recs: Vec<(&Recording, &[Vec<bool>])> = recs.iter().zip(&labels).map(|(s, l)| (s, l.as_slice())).collect();
    let a = BehaviourModel::estimate(&dense, names.clone(), &on_seqs, Fallback::Marginal).unwrap();
    let b = BehaviourModel::estimate(&family, names, &on_recs, Fallback::Marginal).unwrap();
    for k in 0..3 {
        assert!((a.probability(k, 0) - b.probability(k, 0)).abs() < 1e-12);
    }
    let h = a.horizon(&dense, 3).unwrap();
    let hb = b.horizon(&family, 3).unwrap();
    let (ra, rb) = (a.predict_within(&dense, &seqs[0], &h).unwrap(), b.predict_within(&family, &recs[0], &hb).unwrap());
    for (x, y) in ra.iter().zip(&rb) {
        assert!((x[0] - y[0]).abs() < 1e-12);
    }
    // Labels of the wrong length are named.
    let short: Vec<(&Recording, &[Vec<bool>])> = vec![(&recs[0], &labels[1][..])];
    assert!(BehaviourModel::estimate(&family, vec!["hold".into()], &short, Fallback::Marginal).is_err());
}

/// The floor on Gaussian frames with lost features, against Bayes' rule by
/// hand: two leaves in parallel (two trajectories, weights 0.5), one frame
/// each after the start row; after the first leaf's frame,
/// P(next behaviour is b's) = P(a first | y_1), the Gaussian densities of
/// the observed features only.
#[test]
fn the_floor_on_gaussian_frames_with_lost_features_is_bayes_rule() {
    use obsgen::{Features, ObsConfig};
    let task = htm::Task::from_toml(
        "root = \"s\"\n[leaves.a]\nbehaviours = [\"A\"]\n[leaves.b]\nbehaviours = [\"B\"]\n[nodes.s]\nparallel = [\"a\", \"b\"]\n",
        "two.toml",
    )
    .unwrap();
    let (sa, sb) = ([0.2, 0.9, 0.4], [0.7, 0.3, 0.5]);
    let sd = 0.35;
    let obs = ObsConfig::new(3).with_features(Features::Gaussian { sd });
    let floor = labels::BayesFloor::new(&task, &[&sa, &sb], &["A".into(), "B".into()], &obs).unwrap();
    let density = |x: &[f64], m: &[f64]| -> f64 {
        x.iter().zip(m).filter(|(v, _)| !v.is_nan()).map(|(v, mu)| (-0.5 * ((v - mu) / sd).powi(2)).exp()).product()
    };
    for y1 in [[0.3, NAN, 0.45], [NAN, NAN, NAN], [0.65, 0.2, NAN]] {
        let rec = Recording::new(3, [[0.0, 0.0, 0.0], y1, [0.5, 0.5, 0.5]].concat()).unwrap();
        let rows = floor.predict_recording(&rec, 1).unwrap();
        let (pa, pb) = (density(&y1, &sa), density(&y1, &sb));
        let a_first = pa / (pa + pb);
        // Row 1: after frame 1, the behaviours of frame 2 (the other leaf).
        assert!((rows[1][1] - a_first).abs() < 1e-12, "{y1:?}: {} vs {a_first}", rows[1][1]);
        assert!((rows[1][0] - (1.0 - a_first)).abs() < 1e-12);
        // Row 0: from the start, either leaf first with probability 1/2.
        assert!((rows[0][0] - 0.5).abs() < 1e-12);
    }
    // Binary frames with a lost feature: the observed ones' Bernoulli terms.
    let bin = labels::BayesFloor::new(&task, &[&sa, &sb], &["A".into(), "B".into()], &ObsConfig::new(3)).unwrap();
    let rec = Recording::new(3, vec![0.0, 0.0, 0.0, 1.0, NAN, 0.0, 1.0, 1.0, 1.0]).unwrap();
    let rows = bin.predict_recording(&rec, 1).unwrap();
    let (pa, pb) = (sa[0] * (1.0 - sa[2]), sb[0] * (1.0 - sb[2]));
    assert!((rows[1][1] - pa / (pa + pb)).abs() < 1e-12);
    assert!(bin.predict_recording(&Recording::new(3, vec![0.0, 0.0, 0.0, 0.5, 1.0, 0.0]).unwrap(), 1).is_err());
    let seq = Sequence::new(3, vec![0, 0, 0, 1, 0, 0]).unwrap();
    assert!(floor.predict(&seq, 1).is_err(), "a Gaussian floor refuses 0/1 sequences");
    // Categorical frames (4 symbols, accuracy 0.6): the true symbols of a
    // and b are (0, 3, 1) and (2, 1, 2); a seen symbol has probability 0.6
    // if it is the row's, else 0.4 / 3, the lost ones left out.
    let obs = ObsConfig::new(3).with_features(Features::Categorical { symbols: 4, accuracy: 0.6 });
    let cat = labels::BayesFloor::new(&task, &[&sa, &sb], &["A".into(), "B".into()], &obs).unwrap();
    let p = |y: f64, truth: f64| if y == truth { 0.6 } else { 0.4 / 3.0 };
    for y1 in [[0.0, 1.0, NAN], [2.0, NAN, 1.0], [NAN, NAN, NAN], [3.0, 3.0, 3.0]] {
        let rec = Recording::new(3, [[0.0, 0.0, 0.0], y1, [1.0, 1.0, 1.0]].concat()).unwrap();
        let rows = cat.predict_recording(&rec, 1).unwrap();
        let like = |truth: [f64; 3]| -> f64 {
            y1.iter().zip(truth).filter(|(y, _)| !y.is_nan()).map(|(&y, t)| p(y, t)).product()
        };
        let (pa, pb) = (like([0.0, 3.0, 1.0]), like([2.0, 1.0, 2.0]));
        assert!((rows[1][1] - pa / (pa + pb)).abs() < 1e-12, "{y1:?}");
    }
    // Poisson frames (scale 5): the rates are 5 sa and 5 sb; the lost ones
    // left out, ln y! shared.
    let obs = ObsConfig::new(3).with_features(Features::Poisson { scale: 5.0 });
    let poi = labels::BayesFloor::new(&task, &[&sa, &sb], &["A".into(), "B".into()], &obs).unwrap();
    for y1 in [[0.0, 7.0, NAN], [3.0, NAN, 2.0], [NAN, NAN, NAN]] {
        let rec = Recording::new(3, [[0.0, 0.0, 0.0], y1, [1.0, 1.0, 1.0]].concat()).unwrap();
        let rows = poi.predict_recording(&rec, 1).unwrap();
        let like = |s: &[f64; 3]| -> f64 {
            y1.iter().zip(s).filter(|(y, _)| !y.is_nan()).map(|(&y, &p)| (5.0 * p).powf(y) * (-5.0 * p).exp()).product()
        };
        let (pa, pb) = (like(&sa), like(&sb));
        assert!((rows[1][1] - pa / (pa + pb)).abs() < 1e-12, "{y1:?}");
    }
    assert!(poi.predict_recording(&Recording::new(3, vec![0.0, 0.0, 0.0, 0.5, 1.0, 0.0]).unwrap(), 1).is_err());
    // Mixed blocks: feature 0 binary, 1 Gaussian (sd 0.35), 2 categorical
    // (4 symbols, accuracy 0.6; true symbols 1 for a, 2 for b): each
    // observed feature's term by its block's family.
    let obs = ObsConfig::new(3).with_features("binary*1,gaussian:0.35*1,categorical:4:0.6*1".parse().unwrap());
    let mix = labels::BayesFloor::new(&task, &[&sa, &sb], &["A".into(), "B".into()], &obs).unwrap();
    for y1 in [[1.0, 0.5, 2.0], [0.0, NAN, 1.0], [NAN, 0.1, NAN], [NAN, NAN, 3.0]] {
        let rec = Recording::new(3, [[0.0, 0.0, 0.0], y1, [1.0, 0.5, 0.0]].concat()).unwrap();
        let rows = mix.predict_recording(&rec, 1).unwrap();
        let like = |s: &[f64; 3], truth: f64| -> f64 {
            let b = if y1[0].is_nan() {
                1.0
            } else if y1[0] == 1.0 {
                s[0]
            } else {
                1.0 - s[0]
            };
            let g = if y1[1].is_nan() { 1.0 } else { (-0.5 * ((y1[1] - s[1]) / 0.35f64).powi(2)).exp() };
            b * g * if y1[2].is_nan() { 1.0 } else { p(y1[2], truth) }
        };
        let (pa, pb) = (like(&sa, 1.0), like(&sb, 2.0));
        assert!((rows[1][1] - pa / (pa + pb)).abs() < 1e-12, "{y1:?}");
    }
    let e = mix.predict_recording(&Recording::new(3, vec![0.0, 0.0, 0.0, 0.5, 0.5, 0.0]).unwrap(), 1).unwrap_err();
    assert!(e.to_string().contains("frame 1, feature 0"), "{e}");
    let e = mix.predict_recording(&Recording::new(3, vec![0.0, 0.0, 0.0, 1.0, 0.5, 4.0]).unwrap(), 1).unwrap_err();
    assert!(e.to_string().contains("frame 1, feature 2"), "{e}");
    let short = ObsConfig::new(3).with_features("binary*1,gaussian:0.35*1".parse().unwrap());
    assert!(labels::BayesFloor::new(&task, &[&sa, &sb], &["A".into(), "B".into()], &short).is_err());
    for bad in
        [vec![0.0, 0.0, 0.0, 4.0, 0.0, 0.0], vec![0.0, 0.0, 0.0, 1.5, 0.0, 0.0], vec![0.0, 0.0, 0.0, -1.0, 0.0, 0.0]]
    {
        let e = cat.predict_recording(&Recording::new(3, bad).unwrap(), 1).unwrap_err().to_string();
        assert!(e.contains("frame 1, feature 0") && e.contains("symbols 0 to 3"), "{e}");
    }
}
