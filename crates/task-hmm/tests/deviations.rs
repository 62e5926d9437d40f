//! The robust task-structured model (states for people who deviate): with
//! the true parameters it is the deviation-aware Bayes floor; EM learns the
//! rates; it never calls a sequence impossible; it decodes deviations;
//! its rates travel with the leaves.

use hmm_core::Recording;
use hmm_core::{Par, Sequence};
use htm::Task;
use labels::BayesFloor;
use obsgen::{Deviations, Dropout, Features, ObsConfig, Signatures, seed, simulate_many};
use task_hmm::deviations::{DeviationRates, GaussianRows, Hidden};
use task_hmm::{
    Behaviours, Ending, LeafModel, LeafParams, Leaves, Pooling, Predictor, SignatureKind, TaskFitConfig, TaskHmm,
    TaskHmmError, TrainedOn, Variances, fit,
};

fn load(name: &str) -> Task {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    let text = std::fs::read_to_string(dir.join(name)).unwrap();
    htm::load(&text, name, |inc, _| Ok((std::fs::read_to_string(dir.join(inc)).unwrap(), inc.to_owned()))).unwrap()
}

fn seq(frames: &[u8], f: usize) -> Sequence {
    Sequence::new(f, frames.to_vec()).unwrap()
}

/// The model's parameters of obsgen's rates: insertions given the step
/// was done (in a step that another can follow), one frame each.
fn true_rates(d: &Deviations, f: usize) -> DeviationRates {
    let done = 1.0 - d.skip - d.swap;
    DeviationRates {
        skip: d.skip,
        swap: d.swap,
        pause: d.pause / done,
        repeat: d.repeat / done,
        foreign: d.foreign / done,
        stay: [0.0; 4],
        pause_signature: vec![obsgen::IDLE_PROBABILITY; f],
        gaussian: None,
        foreign_rates: None,
    }
}

fn true_leaves(task: &Task, sigs: &Signatures, rates: Option<DeviationRates>) -> Leaves {
    let f = sigs.n_features();
    let named = task
        .leaves()
        .iter()
        .map(|l| (l.name.clone(), LeafParams { signature: sigs.get(&l.name).unwrap().to_vec(), stay: vec![] }))
        .collect();
    let on = TrainedOn { task: task.name().to_owned(), canonical: task.canonical_form(), symmetries: Vec::new() };
    Leaves::new(f, Some(vec![0.0; f]), 0, named, on).unwrap().with_deviations(rates).unwrap()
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

/// With the true signatures and rates, the robust model predicts as the
/// deviation-aware floor, to rounding, on the chair's two orders (delays 0
/// to 2, a horizon of 3 frames, online) at every frame, those after which
/// the task may be over included: the floor knows that a trajectory ends
/// with the task, and so does the predictor ([`Ending::WithTask`]). Read as
/// recordings that may go on after the task ([`Ending::Open`]), the same
/// model differs from the floor where the task may be over (every later
/// step skipped), as its end state takes mass.
///
/// With swaps, the model ties the insertions after a step done in order
/// across the task, while a swap drawn at the last step is a step done with
/// no insertion: the insertions after the last step are a little more
/// likely in the model (by `1 / (1 - swap)`), so with swaps the two agree
/// until the task may be complete.
#[test]
fn with_the_true_parameters_it_is_the_deviation_aware_floor() {
    let skips = Deviations { pause: 0.03, repeat: 0.04, skip: 0.06, foreign: 0.02, swap: 0.0 };
    let swaps = Deviations { pause: 0.03, repeat: 0.04, skip: 0.0, foreign: 0.02, swap: 0.05 };
    let mut open_differs = 0;
    for (dev, file) in [(skips, "chair.toml"), (skips, "chair_transfer.toml"), (swaps, "chair.toml")] {
        let task = load(file);
        let sigs = Signatures::for_task(&task, 5, &mut seed::rng(3)).unwrap();
        let model = TaskHmm::new(&task, &true_leaves(&task, &sigs, Some(true_rates(&dev, 5)))).unwrap();
        assert!(model.is_robust());
        let pred = Predictor::new(model, &file_behaviours(&task), Pooling::PerLeaf).unwrap();
        assert_eq!(pred.ending(), Ending::WithTask);
        let open = pred.clone().with_ending(Ending::Open);
        let obs = ObsConfig::new(5).with_deviations(dev);
        let floor = BayesFloor::new(&task, &sigs.for_leaves(&task).unwrap(), &task.behaviours(), &obs).unwrap();
        let horizon = (pred.horizon(3), floor.horizon(3));
        for t in &simulate_many(&task, &sigs, &obs, 40, 5).unwrap() {
            let s = seq(&t.frames, 5);
            // Row r of the frame predicted r + delay: with swaps, up to the
            // last leaf's frame (after the start row).
            let rows =
                |delay: usize| if dev.swap > 0.0 { (task.n_leaves() + 1).saturating_sub(delay) } else { s.len() };
            let close = |a: &[Vec<f64>], b: &[Vec<f64>], what: &str, delay: usize| {
                assert_eq!(a.len(), b.len());
                for (r, (ra, rb)) in a.iter().zip(b).enumerate().take(rows(delay)) {
                    for (x, y) in ra.iter().zip(rb) {
                        assert!((x - y).abs() < 1e-9, "{file} {what} row {r}: {x} vs {y}");
                    }
                }
            };
            for delay in [0, 1, 2] {
                let b = floor.predict(&s, delay).unwrap();
                close(&pred.predict(&s, delay).unwrap(), &b, &format!("delay {delay}"), delay);
                let o = open.predict(&s, delay).unwrap();
                open_differs +=
                    o.iter().zip(&b).filter(|(ro, rb)| ro.iter().zip(*rb).any(|(x, y)| (x - y).abs() > 1e-3)).count();
            }
            close(
                &pred.predict_within(&s, &horizon.0).unwrap(),
                &floor.predict_within(&s, &horizon.1).unwrap(),
                "horizon of 3",
                3,
            );
            let mut online = pred.online(1);
            let online_rows: Vec<Vec<f64>> = (0..s.len()).map(|i| online.update(s.frame(i)).unwrap()).collect();
            close(&online_rows[..s.len() - 1], &floor.predict(&s, 1).unwrap(), "online", 1);
        }
    }
    assert!(open_differs > 20, "{open_differs}");
}

/// EM on deviating data learns rates near the truth where the frames tell
/// them apart (skips and swaps), and on clean data learns rates near 0 and
/// predicts as the strict model does.
#[test]
fn em_learns_the_rates() {
    let task = load("chair.toml");
    let sigs = Signatures::for_task(&task, 5, &mut seed::rng(11)).unwrap();
    let dev = Deviations::uniform(0.15);
    let data: Vec<Sequence> = simulate_many(&task, &sigs, &ObsConfig::new(5).with_deviations(dev), 400, 12)
        .unwrap()
        .iter()
        .map(|t| seq(&t.frames, 5))
        .collect();
    let cfg = TaskFitConfig::new().with_restarts(2).with_max_iterations(60);
    let r = fit(&task, &data, &cfg).unwrap();
    assert!(r.trace.windows(2).all(|w| w[1] >= w[0] - 1e-9 * w[0].abs()), "{:?}", r.trace);
    let learned = r.model.leaves().deviations().unwrap().per_step();
    let total: f64 = learned.iter().sum();
    assert!((total - 0.15).abs() < 0.05, "{learned:?}");
    assert!((learned[2] - 0.03).abs() < 0.015 && (learned[4] - 0.03).abs() < 0.015, "skip, swap: {learned:?}");
    let clean: Vec<Sequence> =
        simulate_many(&task, &sigs, &ObsConfig::new(5), 300, 13).unwrap().iter().map(|t| seq(&t.frames, 5)).collect();
    let robust = fit(&task, &clean, &cfg).unwrap();
    let strict = fit(&task, &clean, &TaskFitConfig::strict().with_restarts(2).with_max_iterations(60)).unwrap();
    let rates = robust.model.leaves().deviations().unwrap().per_step();
    assert!(rates.iter().sum::<f64>() < 0.02, "{rates:?}");
    assert_eq!(robust.model.leaves().duration_states(), 0);
    // The strict model is the robust one at rates 0: the robust fit
    // explains clean data at least as well.
    let (lr, ls) = (robust.log_likelihood, strict.log_likelihood);
    assert!(lr > ls - 1e-3 * ls.abs(), "{lr} vs {ls}");
}

/// Frames no order of the task explains (more than the task has, a leaf
/// twice) are impossible for the strict model with one frame per leaf and
/// never for the robust one.
#[test]
fn nothing_is_impossible_for_the_robust_model() {
    let task = Task::from_toml(
        "root = \"r\"\n[leaves.a]\nsignature = [1.0, 0.0]\nbehaviours = [\"x\"]\n[leaves.b]\nsignature = [0.0, 1.0]\n\
         [nodes.r]\nsequential = [\"a\", \"b\"]\n",
        "ab.toml",
    )
    .unwrap();
    let sigs = Signatures::for_task(&task, 2, &mut seed::rng(1)).unwrap();
    let strict = TaskHmm::new(&task, &true_leaves(&task, &sigs, None)).unwrap();
    let robust =
        TaskHmm::new(&task, &true_leaves(&task, &sigs, Some(true_rates(&Deviations::uniform(0.1), 2)))).unwrap();
    // Start row, a, a, a, b, b, nothing, b.
    let s = seq(&[0, 0, 1, 0, 1, 0, 1, 0, 0, 1, 0, 1, 0, 0, 0, 1], 2);
    assert!(matches!(strict.viterbi_paths(std::slice::from_ref(&s), Par::Seq), Err(TaskHmmError::Impossible { .. })));
    let ll = robust.log_likelihoods(std::slice::from_ref(&s), Par::Seq).unwrap()[0];
    assert!(ll.is_finite(), "{ll}");
    let p = Predictor::new(robust, &file_behaviours(&task), Pooling::PerLeaf).unwrap();
    assert_eq!(p.predict(&s, 1).unwrap().len(), 7);
}

/// Decoding names each frame: near-exact signatures (each leaf two
/// features of its own, a pause none; a foreign frame, 1/64 for any
/// pattern, loses to all of them) make the path certain: a repeat, a skip,
/// a pause, a swap, the end.
#[test]
fn decode_names_pauses_repeats_and_skips() {
    let task = Task::from_toml(
        "root = \"r\"\n[leaves.a]\nsignature = [0.99, 0.99, 0.01, 0.01, 0.01, 0.01]\n\
         [leaves.b]\nsignature = [0.01, 0.01, 0.99, 0.99, 0.01, 0.01]\n\
         [leaves.c]\nsignature = [0.01, 0.01, 0.01, 0.01, 0.99, 0.99]\n[nodes.r]\nsequential = [\"a\", \"b\", \"c\"]\n",
        "abc.toml",
    )
    .unwrap();
    let sigs = Signatures::for_task(&task, 6, &mut seed::rng(1)).unwrap();
    let mut rates = true_rates(&Deviations::uniform(0.1), 6);
    rates.pause_signature = vec![0.01; 6];
    let m = TaskHmm::new(&task, &true_leaves(&task, &sigs, Some(rates))).unwrap();
    let (a, b, c, z) = ([1u8, 1, 0, 0, 0, 0], [0u8, 0, 1, 1, 0, 0], [0u8, 0, 0, 0, 1, 1], [0u8; 6]);
    let decode = |frames: &[[u8; 6]]| m.decode(&[seq(&frames.concat(), 6)], Par::Seq).unwrap().remove(0);
    // (Without the last frame, "c before b, swapped" would do as well.)
    let d = decode(&[z, a, a, c, z]);
    let kinds: Vec<&str> = d.iter().map(|f| f.kind).collect();
    assert_eq!(kinds, ["start", "step", "repeat", "step", "end"], "{d:?}");
    let leaves: Vec<Option<&str>> = d.iter().map(|f| f.leaf.as_deref()).collect();
    assert_eq!(leaves, [None, Some("a"), Some("a"), Some("c"), None]);
    assert_eq!(d[3].skipped, ["b"]);
    assert!(d.iter().enumerate().all(|(t, f)| t == 3 || f.skipped.is_empty()));
    let d = decode(&[z, a, z, b, c]);
    let kinds: Vec<&str> = d.iter().map(|f| f.kind).collect();
    assert_eq!(kinds, ["start", "step", "pause", "step", "step"], "{d:?}");
    assert!(d.iter().all(|f| f.skipped.is_empty()));
    // After the task, the end state.
    assert_eq!(decode(&[z, a, b, c, z]).last().unwrap().kind, "end");
    // Swapped: start, b, a, c.
    let d = decode(&[z, b, a, c]);
    let kinds: Vec<&str> = d.iter().map(|f| f.kind).collect();
    assert_eq!(kinds, ["start", "swap", "swap", "step"]);
    assert_eq!(d[1].leaf.as_deref(), Some("b"));
}

/// The rates are part of the learned leaves: they go to another
/// arrangement of the same leaves and through the leaves file.
#[test]
fn rates_travel_with_the_leaves() {
    let (train, other) = (load("chair.toml"), load("chair_transfer.toml"));
    let sigs = Signatures::for_tasks(&[&train, &other], 5, &mut seed::rng(2)).unwrap();
    let rates = true_rates(&Deviations::uniform(0.1), 5);
    let leaves = true_leaves(&train, &sigs, Some(rates.clone()));
    let moved = TaskHmm::new(&other, &leaves).unwrap();
    assert!(moved.is_robust());
    assert_eq!(moved.leaves().deviations(), Some(&rates));
    let file = LeafModel { leaves: leaves.clone(), behaviours: None, ending: Ending::Open };
    let back = LeafModel::from_json(&file.to_json()).unwrap();
    assert_eq!(back.leaves, leaves);
    // A file without rates (the strict model) still loads, without them.
    let strict = LeafModel { leaves: true_leaves(&train, &sigs, None), behaviours: None, ending: Ending::Open };
    assert_eq!(LeafModel::from_json(&strict.to_json()).unwrap().leaves.deviations(), None);
    // Bad rates are named.
    let mut bad = rates;
    bad.skip = 0.7;
    bad.swap = 0.5;
    assert!(leaves.with_deviations(Some(bad)).unwrap_err().to_string().contains("at most 1"));
}

/// The rates of a robust model fitted on clean data adapt to 50 unlabeled
/// trajectories of a person who deviates at 0.2 per step: their total comes
/// near 0.2, every leaf's signature is kept bit for bit; a strict model
/// and another task are refused.
#[test]
fn rates_adapt_to_a_person_who_deviates() {
    let task = load("chair.toml");
    let sigs = Signatures::for_task(&task, 5, &mut seed::rng(21)).unwrap();
    let sim = |obs: &ObsConfig, n, s| -> Vec<Sequence> {
        simulate_many(&task, &sigs, obs, n, s).unwrap().iter().map(|t| seq(&t.frames, 5)).collect()
    };
    let cfg = TaskFitConfig::new().with_restarts(1).with_max_iterations(40);
    let clean = fit(&task, &sim(&ObsConfig::new(5), 300, 22), &cfg).unwrap();
    let before = clean.model.leaves().deviations().unwrap().per_step().iter().sum::<f64>();
    assert!(before < 0.03, "{before}");
    let deviating = sim(&ObsConfig::new(5).with_deviations(Deviations::uniform(0.2)), 50, 23);
    let adapted = clean.model.adapt_deviations(&task, &deviating, &cfg).unwrap();
    assert!(adapted.trace.windows(2).all(|w| w[1] >= w[0] - 1e-9 * w[0].abs()), "{:?}", adapted.trace);
    let after = adapted.model.leaves().deviations().unwrap().per_step();
    let total: f64 = after.iter().sum();
    assert!((total - 0.2).abs() < 0.07, "{after:?}");
    for (name, p) in clean.model.leaves().leaves() {
        assert_eq!(p.signature, adapted.model.leaves().get(name).unwrap().signature, "leaf {name}");
    }
    let strict = fit(&task, &sim(&ObsConfig::new(5), 50, 24), &TaskFitConfig::strict().with_restarts(1)).unwrap();
    let e = strict.model.adapt_deviations(&task, &deviating, &cfg).unwrap_err();
    assert!(e.to_string().contains("no deviation states"), "{e}");
    let other = load("chair_transfer.toml");
    assert!(clean.model.adapt_deviations(&other, &deviating, &cfg).is_err());
}

/// The true leaves of Gaussian features of spread `sd` with deviation
/// states: the simulator's means, `sd^2` everywhere, the pause row at the
/// idle signature, the foreign row at the noise row.
fn true_gaussian_leaves(task: &Task, sigs: &Signatures, dev: &Deviations, sd: f64) -> Leaves {
    let f = sigs.n_features();
    let named = task
        .leaves()
        .iter()
        .map(|l| (l.name.clone(), LeafParams { signature: sigs.get(&l.name).unwrap().to_vec(), stay: vec![] }))
        .collect();
    let variances = Variances {
        leaves: task.leaves().iter().map(|l| (l.name.clone(), vec![sd * sd; f])).collect(),
        start_row: Some(vec![sd * sd; f]),
    };
    let on = TrainedOn { task: task.name().to_owned(), canonical: task.canonical_form(), symmetries: Vec::new() };
    let rates = DeviationRates {
        gaussian: Some(GaussianRows {
            pause_variance: vec![sd * sd; f],
            foreign_mean: vec![obsgen::FOREIGN_PROBABILITY; f],
            foreign_variance: vec![sd * sd; f],
        }),
        ..true_rates(dev, f)
    };
    Leaves::gaussian(f, Some(vec![0.0; f]), 0, named, variances, on).unwrap().with_deviations(Some(rates)).unwrap()
}

fn recordings(task: &Task, sigs: &Signatures, obs: &ObsConfig, n: usize, s: u64) -> Vec<Recording> {
    simulate_many(task, sigs, obs, n, s)
        .unwrap()
        .iter()
        .map(|t| Recording::new(t.n_features, t.values.clone()).unwrap())
        .collect()
}

/// The robust model of `kind` fitted on 400 trajectories of people who
/// deviate at 0.15 per step seen as `features` (2 restarts, 80
/// iterations), its trace checked to rise; the data and the settings.
fn robust_fit(
    task: &Task,
    sigs: &Signatures,
    features: Features,
    kind: SignatureKind,
) -> (task_hmm::TaskFit, Vec<Recording>, TaskFitConfig) {
    let obs = ObsConfig::new(sigs.n_features()).with_deviations(Deviations::uniform(0.15)).with_features(features);
    let data = recordings(task, sigs, &obs, 400, 12);
    let cfg = TaskFitConfig::new().with_signatures(kind).with_restarts(2).with_max_iterations(80);
    let r = fit(task, &data, &cfg).unwrap();
    assert!(r.trace.windows(2).all(|w| w[1] >= w[0] - 1e-9 * w[0].abs()), "{:?}", r.trace);
    (r, data, cfg)
}

/// Gaussian features, some lost, people who deviate: with the true means,
/// variances and rates the robust model predicts as the deviation-aware
/// floor, offline and online, on the chair's two orders.
#[test]
fn with_true_gaussian_parameters_it_is_the_deviation_aware_floor() {
    let dev = Deviations { pause: 0.04, repeat: 0.03, skip: 0.0, foreign: 0.04, swap: 0.04 };
    let sd = 0.5;
    for (file, dropout) in [("chair.toml", None), ("chair_transfer.toml", Some("0.2:0.5"))] {
        let task = load(file);
        let sigs = Signatures::for_task(&task, 5, &mut seed::rng(3)).unwrap();
        let model = TaskHmm::new(&task, &true_gaussian_leaves(&task, &sigs, &dev, sd)).unwrap();
        assert!(model.is_robust());
        assert_eq!(model.leaves().signature_kind(), SignatureKind::Gaussian);
        let pred = Predictor::new(model, &file_behaviours(&task), Pooling::PerLeaf).unwrap();
        let mut obs = ObsConfig::new(5).with_deviations(dev).with_features(Features::Gaussian { sd });
        if let Some(d) = dropout {
            obs = obs.with_dropout(d.parse::<Dropout>().unwrap());
        }
        let floor = BayesFloor::new(&task, &sigs.for_leaves(&task).unwrap(), &task.behaviours(), &obs).unwrap();
        let n = task.n_leaves();
        let recs = recordings(&task, &sigs, &obs, 30, 5);
        for r in &recs {
            for delay in [0, 1] {
                let (a, b) = (pred.predict(r, delay).unwrap(), floor.predict_recording(r, delay).unwrap());
                assert_eq!(a.len(), b.len());
                for (row, (ra, rb)) in a.iter().zip(&b).enumerate().take((n + 1).saturating_sub(delay)) {
                    for (x, y) in ra.iter().zip(rb) {
                        assert!((x - y).abs() < 1e-9, "{file} delay {delay} row {row}: {x} vs {y}");
                    }
                }
                let mut online = pred.online(delay);
                for (t, row) in a.iter().enumerate() {
                    for (x, y) in online.update_values(r.frame(t)).unwrap().iter().zip(row) {
                        assert!((x - y).abs() < 1e-9, "{file} online, delay {delay}, frame {t}: {x} vs {y}");
                    }
                }
            }
        }
    }
}

/// EM fits the robust model on Gaussian features of people who deviate:
/// the trace rises, the rates come near the truth, the pause row near the
/// idle signature, the foreign row is the data's marginal; the leaves
/// survive the file; mismatched rows are refused.
#[test]
fn em_fits_the_robust_model_on_gaussian_features() {
    let task = load("chair.toml");
    let sigs = Signatures::for_task(&task, 5, &mut seed::rng(11)).unwrap();
    let sd = 0.3;
    let (r, data, cfg) = robust_fit(&task, &sigs, Features::Gaussian { sd }, SignatureKind::Gaussian);
    let leaves = r.model.leaves();
    assert_eq!(leaves.signature_kind(), SignatureKind::Gaussian);
    let rates = leaves.deviations().unwrap();
    let per_step = rates.per_step();
    assert!((per_step.iter().sum::<f64>() - 0.15).abs() < 0.04, "{per_step:?}");
    for (k, &x) in per_step.iter().enumerate() {
        assert!((x - 0.03).abs() < 0.02, "kind {k}: {per_step:?}");
    }
    assert!(rates.pause_signature.iter().all(|m| (m - obsgen::IDLE_PROBABILITY).abs() < 0.1), "{rates:?}");
    let g = rates.gaussian.as_ref().unwrap();
    assert!(g.pause_variance.iter().all(|v| (v - sd * sd).abs() < 0.05), "{g:?}");
    // The foreign row: every value's mean and variance, by hand.
    for j in 0..5 {
        let vals: Vec<f64> = data.iter().flat_map(|s| (0..s.len()).map(move |t| s.frame(t)[j])).collect();
        let m = vals.iter().sum::<f64>() / vals.len() as f64;
        let v = vals.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / vals.len() as f64;
        assert!((g.foreign_mean[j] - m).abs() < 1e-9 && (g.foreign_variance[j] - v).abs() < 1e-9, "feature {j}");
    }
    // Each leaf near a true signature (interchangeable legs may trade
    // places).
    for l in task.leaves() {
        let got = &leaves.get(&l.name).unwrap().signature;
        let near = |other: &htm::Leaf| got.iter().zip(sigs.get(&other.name).unwrap()).all(|(a, b)| (a - b).abs() < 0.1);
        assert!(task.leaves().iter().any(near), "leaf {}: {got:?}", l.name);
    }
    let file = LeafModel { leaves: leaves.clone(), behaviours: None, ending: Ending::Open };
    let text = file.to_json();
    assert_eq!(&LeafModel::from_json(&text).unwrap().leaves, leaves);
    // Version 4 files have no Gaussian rows.
    let old = text.replacen("\"version\": 7", "\"version\": 4", 1);
    assert_ne!(old, text);
    assert!(matches!(LeafModel::from_json(&old), Err(TaskHmmError::Format { .. })));
    // Adapting the rates keeps the leaves' Gaussian signatures.
    let adapted = r.model.adapt_deviations(&task, &data[..50], &cfg).unwrap();
    assert_eq!(adapted.model.leaves().variances(), leaves.variances());
    assert_eq!(adapted.model.leaves().deviations().unwrap().gaussian.as_ref().unwrap().foreign_mean, g.foreign_mean);
    // Rows of the other family are refused.
    let strict = leaves.clone().with_deviations(None).unwrap();
    let bernoulli_rates = DeviationRates { gaussian: None, ..rates.clone() };
    assert!(matches!(strict.with_deviations(Some(bernoulli_rates)), Err(TaskHmmError::BadLeaves { .. })));
}

/// Categorical detectors and people who deviate: with the true
/// distributions and rates (the pause row the idle signature's, the
/// foreign row uniform) the robust model predicts as the deviation-aware
/// floor; EM on such data learns rates near the truth.
#[test]
fn categorical_signatures_with_deviation_states() {
    let (symbols, accuracy) = (4usize, 0.7);
    let features = Features::Categorical { symbols, accuracy };
    let sig = |p: &[f64]| -> Vec<f64> {
        let features = &features;
        p.iter().flat_map(|&x| (0..symbols).map(move |s| features.categorical_probability(0, x, s as f64))).collect()
    };
    let dev = Deviations { pause: 0.04, repeat: 0.03, skip: 0.0, foreign: 0.05, swap: 0.04 };
    let task = load("chair.toml");
    let sigs = Signatures::for_task(&task, 4, &mut seed::rng(3)).unwrap();
    let named = task
        .leaves()
        .iter()
        .map(|l| (l.name.clone(), LeafParams { signature: sig(sigs.get(&l.name).unwrap()), stay: vec![] }))
        .collect();
    let on = TrainedOn { task: task.name().to_owned(), canonical: task.canonical_form(), symmetries: Vec::new() };
    let rates = DeviationRates { pause_signature: sig(&[obsgen::IDLE_PROBABILITY; 4]), ..true_rates(&dev, 4) };
    let leaves = Leaves::categorical(4, Some(sig(&[0.0; 4])), 0, named, vec![symbols; 4], on).unwrap();
    // A pause row that is not a distribution is refused.
    let bad = DeviationRates { pause_signature: vec![0.5; 16], ..rates.clone() };
    assert!(matches!(leaves.clone().with_deviations(Some(bad)), Err(TaskHmmError::BadLeaves { .. })));
    let model = TaskHmm::new(&task, &leaves.with_deviations(Some(rates)).unwrap()).unwrap();
    assert!(model.is_robust());
    let pred = Predictor::new(model, &file_behaviours(&task), Pooling::PerLeaf).unwrap();
    let obs =
        ObsConfig::new(4).with_deviations(dev).with_features(features.clone()).with_dropout("0.1".parse().unwrap());
    let floor = BayesFloor::new(&task, &sigs.for_leaves(&task).unwrap(), &task.behaviours(), &obs).unwrap();
    let n = task.n_leaves();
    for r in &recordings(&task, &sigs, &obs, 30, 5) {
        let (a, b) = (pred.predict(r, 1).unwrap(), floor.predict_recording(r, 1).unwrap());
        for (row, (ra, rb)) in a.iter().zip(&b).enumerate().take(n) {
            for (x, y) in ra.iter().zip(rb) {
                assert!((x - y).abs() < 1e-9, "row {row}: {x} vs {y}");
            }
        }
    }
    // EM from the data alone.
    let (r, data, cfg) = robust_fit(&task, &sigs, features, SignatureKind::Categorical);
    let per_step = r.model.leaves().deviations().unwrap().per_step();
    assert!((per_step.iter().sum::<f64>() - 0.15).abs() < 0.05, "{per_step:?}");
    // Adapting the rates keeps the categorical signatures and learns a
    // pause row that is a distribution over every feature's symbols.
    let adapted = r.model.adapt_deviations(&task, &data[..50], &cfg).unwrap();
    assert_eq!(adapted.model.leaves().symbols(), r.model.leaves().symbols());
    assert_eq!(adapted.model.leaves().deviations().unwrap().pause_signature.len(), 16);
    let file = LeafModel { leaves: r.model.leaves().clone(), behaviours: None, ending: r.model.ending() };
    assert_eq!(&LeafModel::from_json(&file.to_json()).unwrap().leaves, r.model.leaves());
}

/// Counts and people who deviate: with the true rates (the pause row at the
/// idle signature's rates, the foreign row at the noise row's) the robust
/// Poisson model predicts as the deviation-aware floor; EM on such data
/// learns rates near the truth, the foreign row the data's mean count.
#[test]
fn poisson_signatures_with_deviation_states() {
    let scale = 4.0;
    let features = Features::Poisson { scale };
    let rates_of = |p: &[f64]| -> Vec<f64> { p.iter().map(|x| scale * x).collect() };
    let dev = Deviations { pause: 0.04, repeat: 0.03, skip: 0.0, foreign: 0.05, swap: 0.04 };
    let task = load("chair.toml");
    let sigs = Signatures::for_task(&task, 4, &mut seed::rng(3)).unwrap();
    let named = task
        .leaves()
        .iter()
        .map(|l| (l.name.clone(), LeafParams { signature: rates_of(sigs.get(&l.name).unwrap()), stay: vec![] }))
        .collect();
    let on = TrainedOn { task: task.name().to_owned(), canonical: task.canonical_form(), symmetries: Vec::new() };
    let rates = DeviationRates {
        pause_signature: rates_of(&[obsgen::IDLE_PROBABILITY; 4]),
        foreign_rates: Some(rates_of(&[obsgen::FOREIGN_PROBABILITY; 4])),
        ..true_rates(&dev, 4)
    };
    let leaves = Leaves::poisson(4, Some(vec![0.0; 4]), 0, named, on).unwrap();
    // Without the foreign row's rates, or with a negative rate: refused.
    let without = DeviationRates { foreign_rates: None, ..rates.clone() };
    assert!(matches!(leaves.clone().with_deviations(Some(without)), Err(TaskHmmError::BadLeaves { .. })));
    let negative = DeviationRates { pause_signature: vec![-1.0; 4], ..rates.clone() };
    assert!(matches!(leaves.clone().with_deviations(Some(negative)), Err(TaskHmmError::BadLeaves { .. })));
    let model = TaskHmm::new(&task, &leaves.with_deviations(Some(rates)).unwrap()).unwrap();
    let pred = Predictor::new(model, &file_behaviours(&task), Pooling::PerLeaf).unwrap();
    let obs =
        ObsConfig::new(4).with_deviations(dev).with_features(features.clone()).with_dropout("0.1".parse().unwrap());
    let floor = BayesFloor::new(&task, &sigs.for_leaves(&task).unwrap(), &task.behaviours(), &obs).unwrap();
    let n = task.n_leaves();
    for r in &recordings(&task, &sigs, &obs, 30, 5) {
        let (a, b) = (pred.predict(r, 1).unwrap(), floor.predict_recording(r, 1).unwrap());
        for (row, (ra, rb)) in a.iter().zip(&b).enumerate().take(n) {
            for (x, y) in ra.iter().zip(rb) {
                assert!((x - y).abs() < 1e-9, "row {row}: {x} vs {y}");
            }
        }
    }
    let (r, data, _) = robust_fit(&task, &sigs, features, SignatureKind::Poisson);
    let learned = r.model.leaves().deviations().unwrap();
    let per_step = learned.per_step();
    assert!((per_step.iter().sum::<f64>() - 0.15).abs() < 0.05, "{per_step:?}");
    // The foreign row: every count's mean, by hand.
    for j in 0..4 {
        let vals: Vec<f64> = data.iter().flat_map(|s| (0..s.len()).map(move |t| s.frame(t)[j])).collect();
        let m = vals.iter().sum::<f64>() / vals.len() as f64;
        assert!((learned.foreign_rates.as_ref().unwrap()[j] - m).abs() < 1e-9, "feature {j}");
    }
    let file = LeafModel { leaves: r.model.leaves().clone(), behaviours: None, ending: r.model.ending() };
    assert_eq!(&LeafModel::from_json(&file.to_json()).unwrap().leaves, r.model.leaves());
}

/// Read as complete recordings ([`Ending::WithTask`]), the robust model's
/// likelihood of a recording is the open model's times the probability
/// that the task ends right after its last frame (the filter at the last
/// frame, one step into the end state, less what was there already); its
/// filter puts no mass on the end state and its Viterbi path never uses
/// it.
#[test]
fn complete_recordings_end_with_the_task() {
    let task = load("chair.toml");
    let sigs = Signatures::for_task(&task, 5, &mut seed::rng(21)).unwrap();
    let dev = Deviations::uniform(0.2);
    let open = TaskHmm::new(&task, &true_leaves(&task, &sigs, Some(true_rates(&dev, 5)))).unwrap();
    assert_eq!(open.ending(), Ending::Open);
    let complete = open.clone().with_ending(Ending::WithTask).unwrap();
    assert_eq!(complete.ending(), Ending::WithTask);
    let h = open.hmm();
    let end = (0..h.n_states()).find(|&k| open.hidden(k) == Hidden::End).unwrap();
    let data: Vec<Sequence> = simulate_many(&task, &sigs, &ObsConfig::new(5).with_deviations(dev), 30, 22)
        .unwrap()
        .iter()
        .map(|t| seq(&t.frames, 5))
        .collect();
    let (lo, lc) = (open.log_likelihoods(&data, Par::Seq).unwrap(), complete.log_likelihoods(&data, Par::Seq).unwrap());
    for (s, (o, c)) in data.iter().zip(lo.iter().zip(&lc)) {
        let f = h.filter(s).unwrap().filtered;
        let last: Vec<f64> = (0..h.n_states()).map(|j| f[(s.len() - 1, j)]).collect();
        let ends = h.propagate(&last, 1)[end] - last[end];
        assert!((c - (o + ends.ln())).abs() < 1e-8 * c.abs(), "{c} vs {} + ln {ends}", o);
        let fc = complete.hmm().filter(s).unwrap().filtered;
        assert!((0..s.len()).all(|t| fc[(t, end)] == 0.0));
        let d = &complete.decode(std::slice::from_ref(s), Par::Seq).unwrap()[0];
        assert!(d.iter().all(|x| x.kind != "end"));
    }
}

/// EM on complete recordings learns each rate near the truth (within
/// 0.012), where the open reading mixes the kinds up (its pause row takes
/// foreign frames and skips: here the pause rate 0.057, foreign 0.025,
/// skip 0.026): chair recordings deviating at 0.2 per step, 0.04 for each
/// kind.
#[test]
fn complete_recordings_teach_the_rates() {
    let task = load("chair.toml");
    let sigs = Signatures::for_task(&task, 5, &mut seed::rng(0)).unwrap();
    let data: Vec<Sequence> =
        simulate_many(&task, &sigs, &ObsConfig::new(5).with_deviations(Deviations::uniform(0.2)), 500, 1)
            .unwrap()
            .iter()
            .map(|t| seq(&t.frames, 5))
            .collect();
    let cfg = TaskFitConfig::new().with_restarts(2);
    let rates = |ending| {
        let r = fit(&task, &data, &cfg.clone().with_ending(ending)).unwrap();
        assert_eq!(r.model.ending(), ending);
        r.model.leaves().deviations().unwrap().per_step()
    };
    let off = |r: &[f64; 5]| r.iter().map(|x| (x - 0.04).abs()).fold(0.0, f64::max);
    let (complete, open) = (rates(Ending::WithTask), rates(Ending::Open));
    assert!(off(&complete) < 0.012, "{complete:?}");
    assert!(off(&open) > 0.015 && open[0] > 0.05, "{open:?}");
}

/// Fitted on clean recordings read as complete, a robust model learns
/// almost no skips (EM with acceleration can land on exactly 0, as here by
/// hand); adapted to a person who skips steps, it starts every rate above 0
/// (EM could not move a rate of 0, and a recording with a step missing
/// would be impossible) and learns them.
#[test]
fn a_complete_model_adapts_to_a_person_who_skips() {
    let task = load("chair.toml");
    let sigs = Signatures::for_task(&task, 5, &mut seed::rng(31)).unwrap();
    let to_seqs = |obs: &ObsConfig, n, s| -> Vec<Sequence> {
        simulate_many(&task, &sigs, obs, n, s).unwrap().iter().map(|t| seq(&t.frames, 5)).collect()
    };
    let cfg = TaskFitConfig::new().with_ending(Ending::WithTask).with_restarts(1);
    let clean = fit(&task, &to_seqs(&ObsConfig::new(5), 200, 32), &cfg.clone().with_max_iterations(60)).unwrap();
    let mut rates = clean.model.leaves().deviations().unwrap().clone();
    assert!(rates.skip < 1e-3);
    rates.skip = 0.0;
    let leaves = clean.model.leaves().clone().with_deviations(Some(rates)).unwrap();
    let none = TaskHmm::new(&task, &leaves).unwrap().with_ending(Ending::WithTask).unwrap();
    let skipper = ObsConfig::new(5).with_deviations(Deviations { skip: 0.2, ..Deviations::NONE });
    let adapted = none.adapt_deviations(&task, &to_seqs(&skipper, 50, 33), &cfg).unwrap();
    assert_eq!(adapted.model.ending(), Ending::WithTask);
    let skip = adapted.model.leaves().deviations().unwrap().skip;
    assert!((skip - 0.2).abs() < 0.06, "{skip}");
}

/// The leaves file keeps how a robust model reads recordings: a model
/// fitted as complete recordings (the default) and laid out from its file
/// is the one fitted (the same likelihoods, to the bit), on its task and
/// on another; an open one stays open; the strict model's file has no
/// `ending`; a file that says `task` without deviation rates, a version 6
/// file with an `ending` and an unknown reading are refused.
#[test]
fn the_leaves_file_keeps_the_reading() {
    let task = load("chair.toml");
    let other = load("chair_transfer.toml");
    let sigs = Signatures::for_tasks(&[&task, &other], 5, &mut seed::rng(41)).unwrap();
    let data: Vec<Sequence> =
        simulate_many(&task, &sigs, &ObsConfig::new(5).with_deviations(Deviations::uniform(0.1)), 40, 42)
            .unwrap()
            .iter()
            .map(|t| seq(&t.frames, 5))
            .collect();
    let cfg = TaskFitConfig::new().with_restarts(1).with_max_iterations(5);
    for ending in [Ending::WithTask, Ending::Open] {
        let r = fit(&task, &data, &cfg.clone().with_ending(ending)).unwrap();
        assert_eq!(r.model.ending(), ending);
        let text = LeafModel { leaves: r.model.leaves().clone(), behaviours: None, ending }.to_json();
        let back = LeafModel::from_json(&text).unwrap();
        assert_eq!(back.ending, ending);
        let same = back.laid_out_on(&task).unwrap();
        assert_eq!(same.ending(), ending);
        assert_eq!(same.log_likelihoods(&data, Par::Seq).unwrap(), r.model.log_likelihoods(&data, Par::Seq).unwrap());
        let moved = TaskHmm::new(&other, r.model.leaves()).unwrap().with_ending(ending).unwrap();
        assert_eq!(
            back.laid_out_on(&other).unwrap().log_likelihoods(&data, Par::Seq).unwrap(),
            moved.log_likelihoods(&data, Par::Seq).unwrap()
        );
        let said = if ending == Ending::WithTask { "\"ending\": \"task\"" } else { "\"ending\": \"open\"" };
        assert!(text.contains(said), "{text}");
        if ending == Ending::WithTask {
            let bad = |t: String, what: &str| {
                let e = LeafModel::from_json(&t).unwrap_err().to_string();
                assert!(e.contains(what), "{e}");
            };
            bad(text.replace("\"ending\": \"task\"", "\"ending\": \"later\""), "later");
            bad(text.replace("\"version\": 7", "\"version\": 6"), "version");
            let strict = LeafModel { leaves: true_leaves(&task, &sigs, None), behaviours: None, ending };
            let s = strict.to_json();
            assert!(!s.contains("\"ending\""), "{s}");
            let with = s.replacen("\"behaviours\"", "\"ending\": \"task\",\n  \"behaviours\"", 1);
            bad(with, "no `deviations`");
        }
    }
}

/// Fitted on clean recordings read as complete (the default), EM finds no
/// skips; the fit keeps every rate at least at `RATE_FLOOR`, so that a
/// recording with a step missing stays possible, on the training task and
/// on another laid out with `TaskHmm::on` (which keeps the reading); with a
/// skip rate of exactly 0 it is impossible.
#[test]
fn a_fitted_robust_model_explains_every_recording() {
    let task = load("chair.toml");
    let other = load("chair_transfer.toml");
    let sigs = Signatures::for_tasks(&[&task, &other], 5, &mut seed::rng(51)).unwrap();
    let sim = |t: &Task, obs: &ObsConfig, n, s| -> Vec<Sequence> {
        simulate_many(t, &sigs, obs, n, s).unwrap().iter().map(|t| seq(&t.frames, 5)).collect()
    };
    let r = fit(&task, &sim(&task, &ObsConfig::new(5), 200, 52), &TaskFitConfig::new().with_restarts(1)).unwrap();
    assert_eq!(r.model.ending(), Ending::WithTask);
    let rates = r.model.leaves().deviations().unwrap().clone();
    let raw = [rates.skip, rates.swap, rates.pause, rates.repeat, rates.foreign];
    assert!(raw.iter().all(|&x| x >= task_hmm::RATE_FLOOR), "{raw:?}");
    assert!(rates.skip < 1e-3, "{}", rates.skip);
    let skipper = ObsConfig::new(5).with_deviations(Deviations { skip: 0.3, ..Deviations::NONE });
    let moved = r.model.on(&other).unwrap();
    assert_eq!(moved.ending(), Ending::WithTask);
    for (m, t) in [(&r.model, &task), (&moved, &other)] {
        let test = sim(t, &skipper, 20, 53);
        assert!(test.iter().any(|s| s.len() < 13), "some recording misses a step");
        assert!(m.log_likelihoods(&test, Par::Seq).unwrap().iter().all(|l| l.is_finite()));
        let none = TaskHmm::new(
            t,
            &m.leaves().clone().with_deviations(Some(DeviationRates { skip: 0.0, ..rates.clone() })).unwrap(),
        )
        .unwrap()
        .with_ending(Ending::WithTask)
        .unwrap();
        let got = none.log_likelihoods(&test, Par::Seq).unwrap();
        assert!(got.iter().zip(&test).all(|(l, s)| s.len() >= 13 || *l == f64::NEG_INFINITY), "{got:?}");
    }
}
