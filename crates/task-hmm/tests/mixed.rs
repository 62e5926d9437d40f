//! Mixed signatures: binary detectors, continuous positions, a categorical
//! detector and a counter side by side, some values lost. With the true
//! parameters the strict and the robust model predict as the exact floors;
//! EM learns them from unlabeled recordings; the leaves file keeps them;
//! bad blocks are refused with what is wrong.

use hmm_core::Recording;
use htm::Task;
use labels::BayesFloor;
use obsgen::{Deviations, Features, ObsConfig, Signatures, seed, simulate_many};
use task_hmm::deviations::{DeviationRates, GaussianRows};
use task_hmm::{
    Behaviours, LeafModel, LeafParams, Leaves, MixedSignatures, Pooling, Predictor, SignatureKind, TaskFitConfig,
    TaskHmm, TaskHmmError, TrainedOn, Variances, fit,
};

const SD: f64 = 0.4;
const SCALE: f64 = 4.0;
const SYMBOLS: usize = 3;
const ACCURACY: f64 = 0.7;

fn load(name: &str) -> Task {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    let text = std::fs::read_to_string(dir.join(name)).unwrap();
    htm::load(&text, name, |inc, _| Ok((std::fs::read_to_string(dir.join(inc)).unwrap(), inc.to_owned()))).unwrap()
}

/// Two binary features, two Gaussian ones, one categorical, one count.
fn features() -> Features {
    format!("binary*2,gaussian:{SD}*2,categorical:{SYMBOLS}:{ACCURACY}*1,poisson:{SCALE}*1").parse().unwrap()
}

fn blocks() -> Vec<(SignatureKind, usize)> {
    vec![
        (SignatureKind::Bernoulli, 2),
        (SignatureKind::Gaussian, 2),
        (SignatureKind::Categorical, 1),
        (SignatureKind::Poisson, 1),
    ]
}

/// The model's signature of obsgen's signature entries `p` (6 features):
/// P(1), the means, the categorical feature's distribution, the rate.
fn signature(p: &[f64]) -> Vec<f64> {
    let f = features();
    let mut out = vec![p[0], p[1], p[2], p[3]];
    out.extend((0..SYMBOLS).map(|s| f.categorical_probability(4, p[4], s as f64)));
    out.push(SCALE * p[5]);
    out
}

fn true_leaves(task: &Task, sigs: &Signatures, dev: Option<&Deviations>) -> Leaves {
    let named = task
        .leaves()
        .iter()
        .map(|l| (l.name.clone(), LeafParams { signature: signature(sigs.get(&l.name).unwrap()), stay: vec![] }))
        .collect();
    let variances = Variances {
        leaves: task.leaves().iter().map(|l| (l.name.clone(), vec![SD * SD; 2])).collect(),
        start_row: Some(vec![SD * SD; 2]),
    };
    let on = TrainedOn { task: task.name().to_owned(), canonical: task.canonical_form(), symmetries: Vec::new() };
    let mixed = MixedSignatures { blocks: blocks(), symbols: vec![SYMBOLS], variances: Some(variances) };
    let leaves = Leaves::mixed(6, Some(signature(&[0.0; 6])), 0, named, mixed, on).unwrap();
    let rates = dev.map(|d| {
        let done = 1.0 - d.skip - d.swap;
        let foreign = obsgen::FOREIGN_PROBABILITY;
        DeviationRates {
            skip: d.skip,
            swap: d.swap,
            pause: d.pause / done,
            repeat: d.repeat / done,
            foreign: d.foreign / done,
            stay: [0.0; 4],
            pause_signature: signature(&[obsgen::IDLE_PROBABILITY; 6]),
            gaussian: Some(GaussianRows {
                pause_variance: vec![SD * SD; 2],
                foreign_mean: vec![foreign; 2],
                foreign_variance: vec![SD * SD; 2],
            }),
            foreign_rates: Some(vec![SCALE * foreign]),
        }
    });
    leaves.with_deviations(rates).unwrap()
}

fn file_behaviours(task: &Task) -> Behaviours {
    let names = task.behaviours();
    let per_leaf = task
        .leaves()
        .iter()
        .map(|l| (l.name.clone(), names.iter().map(|b| f64::from(u8::from(l.behaviours.contains(b)))).collect()))
        .collect();
    Behaviours::from_parts(names.clone(), vec![0.0; names.len()], per_leaf, Vec::new(), None).unwrap()
}

fn recordings(task: &Task, sigs: &Signatures, obs: &ObsConfig, n: usize, s: u64) -> Vec<Recording> {
    simulate_many(task, sigs, obs, n, s)
        .unwrap()
        .iter()
        .map(|t| Recording::new(t.n_features, t.values.clone()).unwrap())
        .collect()
}

/// With the true parameters, the strict model is the strict floor and the
/// robust one the deviation-aware floor (no skips, so that the task cannot
/// be complete before its last leaf's frame), 15 % of the values lost.
#[test]
fn with_the_true_parameters_it_is_the_floor() {
    let task = load("chair.toml");
    let sigs = Signatures::for_task(&task, 6, &mut seed::rng(3)).unwrap();
    let dev = Deviations { pause: 0.04, repeat: 0.03, skip: 0.0, foreign: 0.05, swap: 0.04 };
    let n = task.n_leaves();
    for robust in [false, true] {
        let leaves = true_leaves(&task, &sigs, robust.then_some(&dev));
        assert_eq!(leaves.signature_kind(), SignatureKind::Mixed);
        assert_eq!(leaves.blocks(), Some(blocks().as_slice()));
        let model = TaskHmm::new(&task, &leaves).unwrap();
        assert_eq!(model.is_robust(), robust);
        let pred = Predictor::new(model, &file_behaviours(&task), Pooling::PerLeaf).unwrap();
        let mut obs = ObsConfig::new(6).with_features(features()).with_dropout("0.15".parse().unwrap());
        if robust {
            obs = obs.with_deviations(dev);
        }
        let floor = BayesFloor::new(&task, &sigs.for_leaves(&task).unwrap(), &task.behaviours(), &obs).unwrap();
        for r in &recordings(&task, &sigs, &obs, 30, 5) {
            let (a, b) = (pred.predict(r, 1).unwrap(), floor.predict_recording(r, 1).unwrap());
            assert_eq!(a.len(), b.len());
            let rows = if robust { n } else { a.len() };
            for (row, (ra, rb)) in a.iter().zip(&b).enumerate().take(rows) {
                for (x, y) in ra.iter().zip(rb) {
                    assert!((x - y).abs() < 1e-9, "robust {robust}, row {row}: {x} vs {y}");
                }
            }
        }
    }
}

/// EM from unlabeled recordings (10 % lost): each leaf's signature near a
/// true one in every block (the chair's interchangeable legs may trade
/// places), the Gaussian variances near the noise's; the robust fit on
/// people who deviate learns rates near the truth and fixes the foreign
/// row at the data's marginal; both round-trip through the leaves file.
#[test]
fn em_learns_mixed_signatures() {
    let task = load("chair.toml");
    let sigs = Signatures::for_task(&task, 6, &mut seed::rng(11)).unwrap();
    let obs = ObsConfig::new(6).with_features(features()).with_dropout("0.1".parse().unwrap());
    let data = recordings(&task, &sigs, &obs, 400, 12);
    let cfg = TaskFitConfig::strict().with_signature_blocks(blocks()).with_restarts(1).with_max_iterations(100);
    let r = fit(&task, &data, &cfg).unwrap();
    assert!(r.trace.windows(2).all(|w| w[1] >= w[0] - 1e-9 * w[0].abs()), "{:?}", r.trace);
    let leaves = r.model.leaves();
    assert_eq!(leaves.signature_kind(), SignatureKind::Mixed);
    assert_eq!(leaves.symbols(), Some([SYMBOLS].as_slice()));
    // Binary and Gaussian entries within 0.1, the distribution within 0.1,
    // the rate within 0.4 (counts of mean up to 4).
    let tol = [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.4];
    for l in task.leaves() {
        let got = &leaves.get(&l.name).unwrap().signature;
        let near = |other: &htm::Leaf| {
            let want = signature(sigs.get(&other.name).unwrap());
            got.iter().zip(&want).zip(tol).all(|((a, b), t)| (a - b).abs() < t)
        };
        assert!(task.leaves().iter().any(near), "leaf {}: {got:?}", l.name);
        let var = &leaves.variances().unwrap().leaves[&l.name];
        assert!(var.iter().all(|v| (v - SD * SD).abs() < 0.05), "leaf {}: variances {var:?}", l.name);
    }
    let file = LeafModel { leaves: leaves.clone(), behaviours: None, ending: task_hmm::Ending::Open };
    let text = file.to_json();
    assert!(text.contains("\"mixed\"") && text.contains("\"blocks\""));
    assert_eq!(&LeafModel::from_json(&text).unwrap().leaves, leaves);
    // Version 5 files have no mixed signatures.
    let old = text.replacen("\"version\": 7", "\"version\": 5", 1);
    assert!(matches!(LeafModel::from_json(&old), Err(TaskHmmError::Format { .. })));

    // The robust model on people who deviate at 0.15 per step.
    let deviating = obs.with_deviations(Deviations::uniform(0.15));
    let data = recordings(&task, &sigs, &deviating, 400, 13);
    let r = fit(&task, &data, &cfg.clone().with_deviations(true).with_restarts(2).with_max_iterations(80)).unwrap();
    assert!(r.trace.windows(2).all(|w| w[1] >= w[0] - 1e-9 * w[0].abs()), "{:?}", r.trace);
    let rates = r.model.leaves().deviations().unwrap();
    assert!((rates.per_step().iter().sum::<f64>() - 0.15).abs() < 0.05, "{:?}", rates.per_step());
    assert_eq!(rates.pause_signature.len(), 8);
    // The foreign row: the Gaussian features' mean and variance and the
    // count's mean over every observed value, by hand.
    let observed = |j: usize| -> Vec<f64> {
        data.iter().flat_map(|s| (0..s.len()).map(move |t| s.frame(t)[j])).filter(|v| !v.is_nan()).collect()
    };
    let g = rates.gaussian.as_ref().unwrap();
    for (i, j) in [2, 3].into_iter().enumerate() {
        let v = observed(j);
        let m = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64;
        assert!((g.foreign_mean[i] - m).abs() < 1e-9 && (g.foreign_variance[i] - var).abs() < 1e-9, "feature {j}");
    }
    let counts = observed(5);
    let m = counts.iter().sum::<f64>() / counts.len() as f64;
    assert!((rates.foreign_rates.as_ref().unwrap()[0] - m).abs() < 1e-9);
    let file = LeafModel { leaves: r.model.leaves().clone(), behaviours: None, ending: r.model.ending() };
    assert_eq!(&LeafModel::from_json(&file.to_json()).unwrap().leaves, r.model.leaves());
    // Adapting the rates keeps every block's signatures.
    let adapted = r.model.adapt_deviations(&task, &data[..50], &cfg).unwrap();
    assert_eq!(adapted.model.leaves().variances(), r.model.leaves().variances());
    assert_eq!(adapted.model.leaves().leaves().len(), r.model.leaves().leaves().len());
    for (name, p) in adapted.model.leaves().leaves() {
        assert_eq!(p.signature, r.model.leaves().get(name).unwrap().signature);
    }
}

/// Blocks that do not describe the frames, and values of the wrong kind
/// for their block, are refused with what is wrong.
#[test]
fn bad_blocks_and_values_are_named() {
    let task = load("chair.toml");
    let sigs = Signatures::for_task(&task, 6, &mut seed::rng(3)).unwrap();
    let good = true_leaves(&task, &sigs, None);
    let on = good.trained_on().clone();
    let named = good.leaves().clone();
    let start = good.start_row().map(<[f64]>::to_vec);
    let var = good.variances().cloned();
    let mixed = |blocks, symbols, variances| MixedSignatures { blocks, symbols, variances };
    let refused = |m: MixedSignatures, leaves: std::collections::BTreeMap<String, LeafParams>| -> String {
        match Leaves::mixed(6, start.clone(), 0, leaves, m, on.clone()) {
            Err(TaskHmmError::BadLeaves { message }) => message,
            other => panic!("{other:?}"),
        }
    };
    let short = vec![(SignatureKind::Bernoulli, 2), (SignatureKind::Gaussian, 2), (SignatureKind::Poisson, 1)];
    assert!(refused(mixed(short, vec![], var.clone()), named.clone()).contains("5 features"));
    let nested = vec![(SignatureKind::Mixed, 6)];
    assert!(refused(mixed(nested, vec![], None), named.clone()).contains("itself mixed"));
    assert!(refused(mixed(blocks(), vec![], var.clone()), named.clone()).contains("2 symbols"));
    assert!(refused(mixed(blocks(), vec![SYMBOLS], None), named.clone()).contains("variances"));
    // A Bernoulli entry of 1.5 in a leaf's signature: named by feature.
    let mut bad = named.clone();
    bad.values_mut().next().unwrap().signature[1] = 1.5;
    let e = refused(mixed(blocks(), vec![SYMBOLS], var.clone()), bad);
    assert!(e.contains("feature 1") && e.contains("Bernoulli"), "{e}");
    // A categorical distribution that does not sum to 1.
    let mut bad = named;
    bad.values_mut().next().unwrap().signature[4] = 0.9;
    let e = refused(mixed(blocks(), vec![SYMBOLS], var), bad);
    assert!(e.contains("feature 4") && e.contains("categorical"), "{e}");
    // A file that claims a trillion features in a block: an error, not an
    // allocation of that size.
    let text = LeafModel { leaves: good.clone(), behaviours: None, ending: task_hmm::Ending::Open }.to_json();
    let claimed = text.replacen("\"n_features\": 6", "\"n_features\": 1000000000004", 1).replacen(
        "\"bernoulli\",\n      2",
        "\"bernoulli\",\n      1000000000000",
        1,
    );
    assert!(claimed.contains("1000000000000,") || claimed.contains("1000000000000\n"), "{claimed}");
    let e = LeafModel::from_json(&claimed).unwrap_err().to_string();
    assert!(e.contains("8 values, expected 1000000000006"), "{e}");
    // Fitting blocks that do not cover the data's features.
    let obs = ObsConfig::new(6).with_features(features());
    let data = recordings(&task, &sigs, &obs, 5, 1);
    let cfg = TaskFitConfig::strict()
        .with_signature_blocks(vec![(SignatureKind::Bernoulli, 2), (SignatureKind::Gaussian, 3)]);
    let e = fit(&task, &data, &cfg).unwrap_err().to_string();
    assert!(e.contains("5 features") && e.contains("6"), "{e}");
    // A count of 0.5 in the Poisson column: named by sequence, frame and feature.
    let mut values = data[0].frame(1).to_vec();
    values[5] = 0.5;
    let mut frames: Vec<f64> = (0..data[0].len()).flat_map(|t| data[0].frame(t).to_vec()).collect();
    frames[6..12].copy_from_slice(&values);
    let bad = vec![Recording::new(6, frames).unwrap()];
    let e = fit(&task, &bad, &cfg.with_signature_blocks(blocks())).unwrap_err().to_string();
    assert!(e.contains("sequence 0") && e.contains("frame 1") && e.contains("feature 5"), "{e}");
}
