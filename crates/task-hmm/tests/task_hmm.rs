//! The task-structured HMM against independent computations: the Bayes
//! floor (an exact filter of its own), brute-force enumeration of a tiny
//! task's trajectories, and the true signatures of simulated data.
#![allow(clippy::needless_range_loop)]

use std::collections::BTreeMap;

use hmm_core::{Par, Recording, Sequence};
use htm::Task;
use labels::{BayesFloor, Fallback};
use obsgen::{Dropout, Duration, Features, ObsConfig, Signatures, Trajectory, seed, simulate_many};
use task_hmm::{
    Behaviours, DurationKind, Durations, LeafModel, LeafParams, Leaves, Pooling, Predictor, SignatureKind, StatePrior,
    TaskFitConfig, TaskHmm, TaskHmmError, TrainedOn, Variances, fit,
};

fn load(name: &str) -> Task {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    let text = std::fs::read_to_string(dir.join(name)).unwrap();
    htm::load(&text, name, |inc, _| Ok((std::fs::read_to_string(dir.join(inc)).unwrap(), inc.to_owned()))).unwrap()
}

fn seqs(ts: &[Trajectory]) -> Vec<Sequence> {
    ts.iter().map(|t| Sequence::new(t.n_features, t.frames.clone()).unwrap()).collect()
}

fn trained_on(task: &Task) -> TrainedOn {
    TrainedOn { task: task.name().to_owned(), canonical: task.canonical_form(), symmetries: Vec::new() }
}

/// A task of four leaves with fixed signatures and no symmetries.
fn four_leaves() -> Task {
    Task::from_toml(
        "root = \"r\"\n[leaves.a]\nsignature = [0.9, 0.1, 0.5, 0.2]\n[leaves.b]\nsignature = [0.2, 0.8, 0.7, 0.1]\n\
         [leaves.c]\nsignature = [0.6, 0.6, 0.1, 0.9]\n[leaves.d]\nsignature = [0.1, 0.3, 0.9, 0.5]\n\
         [nodes.r]\nsequential = [\"p\", \"d\"]\n[nodes.p]\nparallel = [\"a\", \"bc\"]\n[nodes.bc]\nsequential = [\"b\", \"c\"]\n",
        "fixed.toml",
    )
    .unwrap()
}

/// Leaves with the true signatures and durations `stay`.
fn true_leaves(task: &Task, sigs: &Signatures, stay: &[f64], start_row: bool) -> Leaves {
    let f = sigs.n_features();
    Leaves::new(f, start_row.then(|| vec![0.0; f]), stay.len(), true_params(task, sigs, stay), trained_on(task))
        .unwrap()
}

/// Each leaf's true signature with durations `stay`, by name.
fn true_params(task: &Task, sigs: &Signatures, stay: &[f64]) -> BTreeMap<String, LeafParams> {
    task.leaves()
        .iter()
        .map(|l| (l.name.clone(), LeafParams { signature: sigs.get(&l.name).unwrap().to_vec(), stay: stay.to_vec() }))
        .collect()
}

/// `P(another frame after the c-th)` of a duration, for `c = 1 ..= d`.
fn stays(d: &Duration, n: usize) -> Vec<f64> {
    let mut survive = 1.0;
    (1..=n)
        .map(|c| {
            let p = d.probability(c);
            let stay = if survive > 0.0 { 1.0 - p / survive } else { 0.0 };
            survive -= p;
            stay.clamp(0.0, 1.0)
        })
        .collect()
}

/// The task file's own behaviours, 0 or 1 per leaf.
fn true_behaviours(task: &Task) -> Behaviours {
    let names = task.behaviours();
    let per_leaf: BTreeMap<String, Vec<f64>> = task
        .leaves()
        .iter()
        .map(|l| (l.name.clone(), names.iter().map(|b| f64::from(u8::from(l.behaviours.contains(b)))).collect()))
        .collect();
    let start = vec![0.0; names.len()];
    Behaviours::from_parts(names, start, per_leaf, Vec::new(), None).unwrap()
}

/// With the true signatures, the structured model is the Bayes floor: the
/// same predictions to rounding, on the chair and the bookshelf (one frame
/// per leaf), with and without the start row, delays 0 to 2, on both
/// orders of the chair's blocks. With several frames per leaf (geometric:
/// one duration state staying with 1 - 1 / mean; uniform 1 to 5 and fixed
/// 2: as many states as the longest duration, staying with the true
/// continuation probabilities) they agree until a final leaf can have
/// begun: after it, the floor knows the trajectory ends with that leaf's
/// duration, while the model's final states last for ever (conditioned on
/// the frames going on, the floor weighs a final leaf's next frame by its
/// probability to go on, the model by 1).
#[test]
fn with_the_true_signatures_it_is_the_bayes_floor() {
    for (file, duration, n) in [
        ("chair.toml", Duration::Fixed(1), 0),
        ("chair_transfer.toml", Duration::Fixed(1), 0),
        ("bookshelf.toml", Duration::Fixed(1), 0),
        ("chair.toml", Duration::Geometric { mean: 2.5 }, 1),
        ("chair_transfer.toml", Duration::Uniform { min: 1, max: 5 }, 5),
        ("bookshelf.toml", Duration::Fixed(2), 2),
    ] {
        let task = load(file);
        let sigs = Signatures::for_task(&task, 5, &mut seed::rng(3)).unwrap();
        for start_row in [true, false] {
            let obs = ObsConfig::new(5).with_duration(duration).with_start_row(start_row);
            let stay = stays(&duration, n);
            let model = TaskHmm::new(&task, &true_leaves(&task, &sigs, &stay, start_row)).unwrap();
            let pred = Predictor::new(model, &true_behaviours(&task), Pooling::PerLeaf).unwrap();
            let floor = BayesFloor::new(&task, &sigs.for_leaves(&task).unwrap(), &task.behaviours(), &obs).unwrap();
            // Frames before any final leaf can begin.
            let before_final = task.n_leaves() - 1 + usize::from(start_row);
            let horizons: Vec<_> = [1, 3].iter().map(|&h| (h, pred.horizon(h), floor.horizon(h))).collect();
            for s in &seqs(&simulate_many(&task, &sigs, &obs, 20, 5).unwrap()) {
                // Horizons too, before the trajectory can end within them.
                for (h, mine, its) in &horizons {
                    let (a, b) = (pred.predict_within(s, mine).unwrap(), floor.predict_within(s, its).unwrap());
                    assert_eq!((a.len(), b.len()), (s.len() - 1, s.len() - 1));
                    // (One frame per leaf: the frames of the horizon all exist.)
                    let rows = if n > 0 { before_final.saturating_sub(*h).min(a.len()) } else { a.len() + 1 - h };
                    assert!(rows > 0);
                    for (ra, rb) in a.iter().zip(&b).take(rows) {
                        for (x, y) in ra.iter().zip(rb) {
                            assert!((x - y).abs() < 1e-9, "{file} {duration:?} horizon {h}: {x} vs {y}");
                        }
                    }
                    // Frame by frame, the same rows (to rounding: the online
                    // filter scales its belief its own way).
                    let mut online = pred.online_within(*h);
                    for (t, row) in a.iter().enumerate() {
                        for (x, y) in online.update(s.frame(t)).unwrap().iter().zip(row) {
                            assert!((x - y).abs() < 1e-12);
                        }
                    }
                    if *h == 1 {
                        // A horizon of one frame is the prediction of delay 1.
                        for (ra, rb) in a.iter().zip(&pred.predict(s, 1).unwrap()) {
                            for (x, y) in ra.iter().zip(rb) {
                                assert!((x - y).abs() < 1e-12);
                            }
                        }
                    }
                }
                for delay in [0, 1, 2] {
                    let (a, b) = (pred.predict(s, delay).unwrap(), floor.predict(s, delay).unwrap());
                    assert_eq!(a.len(), b.len());
                    let rows = if n > 0 { before_final.saturating_sub(delay).min(a.len()) } else { a.len() };
                    assert!(rows > 0);
                    for (ra, rb) in a.iter().zip(&b).take(rows) {
                        for (x, y) in ra.iter().zip(rb) {
                            assert!(
                                (x - y).abs() < 1e-9,
                                "{file} {duration:?} start row {start_row} delay {delay}: {x} vs {y}"
                            );
                        }
                    }
                }
            }
        }
    }
}

/// Phase-type durations against the floor where they are a duration the
/// simulator draws: one phase is a geometric duration, `D` phases that
/// never stay are exactly `D` frames.
#[test]
fn phases_with_the_true_signatures_are_the_bayes_floor() {
    for (file, duration, stay) in [
        ("chair.toml", Duration::Geometric { mean: 2.5 }, vec![0.6]),
        ("bookshelf.toml", Duration::Fixed(2), vec![0.0, 0.0]),
        ("chair_transfer.toml", Duration::Fixed(3), vec![0.0, 0.0, 0.0]),
    ] {
        let task = load(file);
        let sigs = Signatures::for_task(&task, 5, &mut seed::rng(3)).unwrap();
        let obs = ObsConfig::new(5).with_duration(duration);
        let leaves = true_leaves(&task, &sigs, &stay, true).with_duration_kind(DurationKind::Phases).unwrap();
        let pred =
            Predictor::new(TaskHmm::new(&task, &leaves).unwrap(), &true_behaviours(&task), Pooling::PerLeaf).unwrap();
        let floor = BayesFloor::new(&task, &sigs.for_leaves(&task).unwrap(), &task.behaviours(), &obs).unwrap();
        let before_final = task.n_leaves();
        for s in &seqs(&simulate_many(&task, &sigs, &obs, 20, 5).unwrap()) {
            for delay in [0, 1] {
                let (a, b) = (pred.predict(s, delay).unwrap(), floor.predict(s, delay).unwrap());
                let rows = before_final.saturating_sub(delay).min(a.len());
                for (ra, rb) in a.iter().zip(&b).take(rows) {
                    for (x, y) in ra.iter().zip(&rb[..]) {
                        assert!((x - y).abs() < 1e-9, "{file} {duration:?} delay {delay}: {x} vs {y}");
                    }
                }
            }
        }
    }
}

/// A phase-type duration is, on sequences shorter than `N` frames, the
/// per-count model whose hazards are those of its probability mass
/// function, here computed by convolving the phases' geometric laws.
#[test]
fn phases_equal_the_per_count_model_of_their_law() {
    let task = load("chair.toml");
    let sigs = Signatures::for_task(&task, 5, &mut seed::rng(4)).unwrap();
    let phases = [0.3, 0.7, 0.6];
    let n = 48;
    // pmf[c] = P(duration = c), c = 0 ..= n.
    let mut pmf = vec![0.0; n + 1];
    pmf[0] = 1.0;
    for &r in &phases {
        let mut next = vec![0.0; n + 1];
        for (a, &pa) in pmf.iter().enumerate() {
            for b in 1..=n - a {
                next[a + b] += pa * (1.0 - r) * f64::powi(r, b as i32 - 1);
            }
        }
        pmf = next;
    }
    let mut survive = 1.0;
    let hazards: Vec<f64> = (1..=n)
        .map(|c| {
            let stay = 1.0 - pmf[c] / survive;
            survive -= pmf[c];
            stay
        })
        .collect();
    // Three phases last at least three frames.
    assert!(hazards[0] == 1.0 && hazards[1] == 1.0 && hazards[2] < 1.0);
    let leaves = true_leaves(&task, &sigs, &phases, true).with_duration_kind(DurationKind::Phases).unwrap();
    let mean = leaves.leaves().values().next().unwrap().mean_frames(DurationKind::Phases);
    assert!((mean - (1.0 / 0.7 + 1.0 / 0.3 + 1.0 / 0.4)).abs() < 1e-12);
    // Sequences of at most 1 + 12 * 3 = 37 frames: the per-count model
    // never reaches its tail. In the strict layout and in the robust one.
    let obs = ObsConfig::new(5).with_duration(Duration::Uniform { min: 1, max: 3 });
    let ss = seqs(&simulate_many(&task, &sigs, &obs, 30, 6).unwrap());
    for rates in [None, Some(task_hmm::deviations::DeviationRates::initial(5, 3.0))] {
        let counts = true_leaves(&task, &sigs, &hazards, true).with_deviations(rates.clone()).unwrap();
        let counts = TaskHmm::new(&task, &counts).unwrap();
        let model = TaskHmm::new(&task, &leaves.clone().with_deviations(rates).unwrap()).unwrap();
        assert!(model.hmm().n_states() * 5 < counts.hmm().n_states());
        let (a, b) = (model.log_likelihoods(&ss, Par::Seq).unwrap(), counts.log_likelihoods(&ss, Par::Seq).unwrap());
        for (x, y) in a.iter().zip(&b) {
            assert!(x.is_finite() && (x - y).abs() < 1e-9 * y.abs(), "robust {}: {x} vs {y}", model.is_robust());
        }
    }
}

/// EM from unlabeled data recovers fixed signatures of a task without
/// interchangeable leaves to within sampling error (1,500 executions of
/// each leaf: a standard error of at most 0.013).
#[test]
fn fit_recovers_the_signatures() {
    let task = four_leaves();
    assert!(task.symmetries().is_empty());
    let sigs = Signatures::for_task(&task, 4, &mut seed::rng(1)).unwrap();
    let data = seqs(&simulate_many(&task, &sigs, &ObsConfig::new(4), 1500, 2).unwrap());
    let r = fit(&task, &data, &TaskFitConfig::strict().with_seed(7)).unwrap();
    assert!(r.trace.windows(2).all(|w| w[1] >= w[0] - 1e-9 * w[0].abs()));
    assert!(r.unseen_leaves.is_empty());
    assert_eq!(r.model.leaves().duration_states(), 0);
    for l in task.leaves() {
        let got = &r.model.leaves().get(&l.name).unwrap().signature;
        for (g, w) in got.iter().zip(l.signature.as_ref().unwrap()) {
            assert!((g - w).abs() < 0.05, "leaf {}: {got:?} vs {:?}", l.name, l.signature);
        }
    }
    // The start row is all zeros: its signature goes to the floor.
    assert!(r.model.leaves().start_row().unwrap().iter().all(|&p| p <= 1e-3 + 1e-12));
}

/// On the chair, the four legs (and the seat and the back) are
/// interchangeable: EM recovers the signatures up to such an exchange.
#[test]
fn fit_recovers_the_chair_up_to_its_symmetries() {
    let task = load("chair.toml");
    let sigs = Signatures::for_task(&task, 5, &mut seed::rng(11)).unwrap();
    let data = seqs(&simulate_many(&task, &sigs, &ObsConfig::new(5), 1500, 12).unwrap());
    let r = fit(&task, &data, &TaskFitConfig::strict().with_seed(1)).unwrap();
    let dist = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    let learned = r.model.leaves();
    // Each block (a leg, the seat, the back): its two leaves together match
    // some block of the same kind.
    let blocks = |prefix: &[&str]| -> Vec<(String, String)> {
        prefix.iter().map(|p| (format!("gather_{p}"), format!("assemble_{p}"))).collect()
    };
    for kind in [blocks(&["leg_1", "leg_2", "leg_3", "leg_4"]), blocks(&["seat", "back"])] {
        for (g, a) in &kind {
            let best = kind
                .iter()
                .map(|(tg, ta)| {
                    dist(&learned.get(g).unwrap().signature, sigs.get(tg).unwrap())
                        .max(dist(&learned.get(a).unwrap().signature, sigs.get(ta).unwrap()))
                })
                .fold(f64::INFINITY, f64::min);
            assert!(best < 0.05, "{g}/{a}: {best}");
        }
    }
}

/// Per-leaf behaviours equal the paper's sums computed by brute force:
/// the posterior that leaf `l` emitted frame `t`, by enumerating the
/// task's trajectories with the model's signatures.
#[test]
fn per_leaf_behaviours_equal_brute_force() {
    let task = Task::from_toml(
        "root = \"r\"\n[leaves.a]\nbehaviours = [\"x\"]\n[leaves.b]\n[leaves.c]\nbehaviours = [\"x\", \"y\"]\n\
         [nodes.r]\nparallel = [\"a\", \"b\", \"c\"]\n",
        "tiny.toml",
    )
    .unwrap();
    let sigs = Signatures::for_task(&task, 2, &mut seed::rng(5)).unwrap();
    let leaves = true_leaves(&task, &sigs, &[], true);
    let model = TaskHmm::new(&task, &leaves).unwrap();
    let data = simulate_many(&task, &sigs, &ObsConfig::new(2), 4, 6).unwrap();
    let ss = seqs(&data);
    let names = vec!["x".to_owned(), "y".to_owned()];
    // Labels that do not follow the leaves: x on every odd frame, y on frame 2.
    let labels: Vec<Vec<Vec<bool>>> =
        ss.iter().map(|s| (0..s.len()).map(|t| vec![t % 2 == 1, t == 2]).collect()).collect();
    let demos: Vec<(&Sequence, &[Vec<bool>])> = ss.iter().zip(&labels).map(|(s, l)| (s, l.as_slice())).collect();
    let b = Behaviours::estimate(&model, names, &demos, Fallback::Marginal, StatePrior::default()).unwrap();
    let lik = |l: usize, frame: &[u8]| -> f64 {
        let p = sigs.get(&task.leaves()[l].name).unwrap();
        frame.iter().zip(p).map(|(&y, &q)| if y == 1 { q } else { 1.0 - q }).product()
    };
    let all = task.enumerate(10).unwrap();
    let (mut num, mut den) = (vec![[0.0; 2]; 3], vec![0.0; 3]);
    for (s, lab) in ss.iter().zip(&labels) {
        let w: Vec<f64> = all
            .iter()
            .map(|(traj, p)| p * (1..s.len()).map(|t| lik(traj[t - 1], s.frame(t))).product::<f64>())
            .collect();
        let z: f64 = w.iter().sum();
        for ((traj, _), wi) in all.iter().zip(&w) {
            for t in 1..s.len() {
                let l = traj[t - 1];
                den[l] += wi / z;
                for u in 0..2 {
                    if lab[t][u] {
                        num[l][u] += wi / z;
                    }
                }
            }
        }
    }
    for (l, leaf) in task.leaves().iter().enumerate() {
        let got = &b.per_leaf()[&leaf.name];
        for u in 0..2 {
            assert!((got[u] - num[l][u] / den[l]).abs() < 1e-10, "leaf {} behaviour {u}", leaf.name);
        }
    }
    assert_eq!(b.start(), &[0.0, 0.0]);
}

/// A behaviour that depends on the place of a leaf, not on the leaf ("the
/// first leaf executed, whichever it is"): per-state estimates on the
/// training task predict it; per-leaf ones cannot, and are what transfer uses.
#[test]
fn per_state_keeps_position_labels_per_leaf_transfers() {
    let parts = "[leaves.a]\nsignature = [0.9, 0.1, 0.1]\n[leaves.b]\nsignature = [0.1, 0.9, 0.1]\n\
                 [leaves.c]\nsignature = [0.1, 0.1, 0.9]\n[nodes.ab]\nparallel = [\"a\", \"b\"]\n";
    let task =
        Task::from_toml(&format!("root = \"r\"\n{parts}[nodes.r]\nsequential = [\"ab\", \"c\"]\n"), "t").unwrap();
    let other =
        Task::from_toml(&format!("root = \"r\"\n{parts}[nodes.r]\nsequential = [\"c\", \"ab\"]\n"), "o").unwrap();
    let sigs = Signatures::for_task(&task, 3, &mut seed::rng(2)).unwrap();
    let data = simulate_many(&task, &sigs, &ObsConfig::new(3), 300, 3).unwrap();
    let ss = seqs(&data);
    let r = fit(&task, &ss, &TaskFitConfig::strict()).unwrap();
    let names = vec!["first".to_owned()];
    let labels: Vec<Vec<Vec<bool>>> = ss.iter().map(|s| (0..s.len()).map(|t| vec![t == 1]).collect()).collect();
    let demos: Vec<(&Sequence, &[Vec<bool>])> =
        ss.iter().zip(&labels).take(10).map(|(s, l)| (s, l.as_slice())).collect();
    let b = Behaviours::estimate(&r.model, names, &demos, Fallback::Marginal, StatePrior::default()).unwrap();
    let per_state = Predictor::new(r.model.clone(), &b, Pooling::Auto).unwrap();
    assert_eq!(per_state.pooling(), Pooling::PerState);
    let per_leaf = Predictor::new(r.model.clone(), &b, Pooling::PerLeaf).unwrap();
    // After the start row, the next frame is the first leaf: "first" is due.
    let s = &ss[50];
    assert!(per_state.predict(s, 1).unwrap()[0][0] > 0.8);
    assert!(per_leaf.predict(s, 1).unwrap()[0][0] < 0.6);
    // On the other order the per-state table does not apply.
    let moved = TaskHmm::new(&other, r.model.leaves()).unwrap();
    assert_eq!(Predictor::new(moved.clone(), &b, Pooling::Auto).unwrap().pooling(), Pooling::PerLeaf);
    assert!(matches!(Predictor::new(moved, &b, Pooling::PerState), Err(TaskHmmError::PerStateUnavailable { .. })));
}

/// With labels that follow the leaves, the estimated state prior finds no
/// spread between a leaf's states beyond chance: per-state estimates are
/// (nearly everywhere) the leaf's, where the paper's raw estimator per
/// state (a fixed prior of 0 pseudo-visits) strays more often.
#[test]
fn estimated_state_prior_pools_leaf_labels() {
    let task = load("chair.toml");
    let sigs = Signatures::for_task(&task, 5, &mut seed::rng(6)).unwrap();
    let data = simulate_many(&task, &sigs, &ObsConfig::new(5), 300, 7).unwrap();
    let ss = seqs(&data);
    let r = fit(&task, &ss, &TaskFitConfig::strict().with_restarts(2)).unwrap();
    let names = task.behaviours();
    let labels: Vec<Vec<Vec<bool>>> = data.iter().map(|t| t.labels(&task, &names)).collect();
    let demos: Vec<(&Sequence, &[Vec<bool>])> =
        ss.iter().zip(&labels).take(20).map(|(s, l)| (s, l.as_slice())).collect();
    let b = Behaviours::estimate(&r.model, names.clone(), &demos, Fallback::Marginal, StatePrior::Estimated).unwrap();
    let raw = Behaviours::estimate(&r.model, names, &demos, Fallback::Marginal, StatePrior::Visits(0.0)).unwrap();
    let states = r.model.states();
    let (mut same, mut total, mut raw_differs) = (0, 0, 0);
    for k in 0..states.len() {
        let Some(leaf) = states.leaf_name(k) else { continue };
        let row = &b.per_state().unwrap().rows[states.key(k)];
        let leaf_row = &b.per_leaf()[leaf];
        total += 1;
        same += usize::from(row == leaf_row);
        raw_differs += usize::from(&raw.per_state().unwrap().rows[states.key(k)] != leaf_row);
    }
    assert!(same * 10 >= total * 9, "{same} of {total} states take their leaf's estimate");
    // The raw estimator strays from the leaf wherever a frame's leaf is
    // uncertain; the estimated prior pulls those states back.
    assert!(raw_differs > total - same, "{raw_differs} raw, {} estimated, of {total}", total - same);
}

/// Transfer reuses exactly the learned parameters: the new task's model
/// emits with the learned signatures (bit for bit), moves as its own tree
/// says, and predicts with the per-leaf behaviours.
#[test]
fn transfer_reuses_exactly_the_learned_parameters() {
    let (train, other) = (load("chair.toml"), load("chair_transfer.toml"));
    let sigs = Signatures::for_tasks(&[&train, &other], 5, &mut seed::rng(4)).unwrap();
    let data = simulate_many(&train, &sigs, &ObsConfig::new(5), 200, 5).unwrap();
    let ss = seqs(&data);
    let r = fit(&train, &ss, &TaskFitConfig::strict().with_restarts(1)).unwrap();
    let names = train.behaviours();
    let labels: Vec<Vec<Vec<bool>>> = data.iter().map(|t| t.labels(&train, &names)).collect();
    let demos: Vec<(&Sequence, &[Vec<bool>])> =
        ss.iter().zip(&labels).take(3).map(|(s, l)| (s, l.as_slice())).collect();
    let b = Behaviours::estimate(&r.model, names.clone(), &demos, Fallback::Marginal, StatePrior::default()).unwrap();
    let leaves = r.model.leaves();
    let moved = TaskHmm::new(&other, leaves).unwrap();
    assert!(leaves.transfer_warnings(&other).is_empty());
    let hmm = moved.hmm().clone();
    let states = moved.states().clone();
    for k in 0..states.len() {
        let want: &[f64] = match states.leaf_name(k) {
            Some(l) => &leaves.get(l).unwrap().signature,
            None => leaves.start_row().unwrap(),
        };
        let row: Vec<f64> = (0..5).map(|f| hmm.probabilities().unwrap()[(hmm.group(k), f)]).collect();
        assert_eq!(row, want);
        let mut edges: Vec<(usize, f64)> = hmm.edges(k).collect();
        let mut tree: Vec<(usize, f64)> = if states.is_final(k) { vec![(k, 1.0)] } else { states.next(k).to_vec() };
        edges.sort_by_key(|e| e.0);
        tree.sort_by_key(|e| e.0);
        assert_eq!(edges, tree, "state {k}");
    }
    let p = Predictor::new(moved, &b, Pooling::Auto).unwrap();
    assert_eq!(p.pooling(), Pooling::PerLeaf);
    for k in 0..states.len() {
        let want = states.leaf_name(k).map_or(b.start(), |l| b.per_leaf()[l].as_slice());
        for u in 0..names.len() {
            assert_eq!(p.table().probability(k, u), want[u]);
        }
    }
    // Online prediction equals the offline one.
    let test = seqs(&simulate_many(&other, &sigs, &ObsConfig::new(5), 3, 9).unwrap());
    let mut online = p.online(1);
    for s in &test {
        online.reset();
        let off = p.predict(s, 1).unwrap();
        for (t, frame) in s.frames().enumerate() {
            let on = online.update(frame).unwrap();
            if t < off.len() {
                assert_eq!(on, off[t]);
            }
        }
        assert_eq!(online.steps(), s.len());
    }
}

#[test]
fn unknown_leaves_and_broken_symmetries_are_reported() {
    let chair = load("chair.toml");
    let sigs = Signatures::for_task(&chair, 5, &mut seed::rng(4)).unwrap();
    let data = seqs(&simulate_many(&chair, &sigs, &ObsConfig::new(5), 50, 5).unwrap());
    let r = fit(&chair, &data, &TaskFitConfig::strict().with_restarts(1).with_max_iterations(5)).unwrap();
    let leaves = r.model.leaves();
    let extra = Task::from_toml(
        "root = \"r\"\n[leaves.gather_seat]\n[leaves.paint]\n[nodes.r]\nsequential = [\"gather_seat\", \"paint\"]\n",
        "x",
    )
    .unwrap();
    match TaskHmm::new(&extra, leaves) {
        Err(TaskHmmError::UnknownLeaf { leaf, task, trained_on }) => {
            assert_eq!((leaf.as_str(), task.as_str(), trained_on.as_str()), ("paint", "r", "chair"));
        }
        other => panic!("expected an unknown leaf, got {other:?}"),
    }
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    let text = "root = \"c\"\n".to_owned()
        + &std::fs::read_to_string(dir.join("chair_parts.toml")).unwrap()
        + "[nodes.c]\nsequential = [\"mount_leg_1\", \"rest\"]\n[nodes.rest]\nparallel = [\"mount_leg_2\", \"mount_leg_3\", \"mount_leg_4\", \"assemble_top\"]\n";
    let broken = Task::from_toml(&text, "leg_1_first").unwrap();
    let w = leaves.transfer_warnings(&broken);
    // Leg 1 can no longer be exchanged with leg 2 (the generators that move it).
    assert!(!w.is_empty());
    assert!(w.iter().all(|x| x.swapped.iter().any(|(a, b)| a.contains("leg_1") || b.contains("leg_1"))));
    assert!(w[0].to_string().contains("interchangeable in the training task `chair` but not in `c`"));
    // Still usable: the warning is a warning.
    assert!(TaskHmm::new(&broken, leaves).is_ok());
}

/// Degenerate tasks: one leaf; sequences the task cannot produce.
#[test]
fn degenerate_cases() {
    let one = Task::from_toml("root = \"a\"\n[leaves.a]\nbehaviours = [\"x\"]\n", "one").unwrap();
    let sigs = Signatures::for_task(&one, 3, &mut seed::rng(1)).unwrap();
    let data = simulate_many(&one, &sigs, &ObsConfig::new(3), 20, 2).unwrap();
    let ss = seqs(&data);
    let r = fit(&one, &ss, &TaskFitConfig::strict()).unwrap();
    assert_eq!(r.model.states().len(), 2);
    let names = one.behaviours();
    let labels: Vec<Vec<Vec<bool>>> = data.iter().map(|t| t.labels(&one, &names)).collect();
    let demos: Vec<(&Sequence, &[Vec<bool>])> = ss.iter().zip(&labels).map(|(s, l)| (s, l.as_slice())).collect();
    let b = Behaviours::estimate(&r.model, names, &demos, Fallback::Marginal, StatePrior::default()).unwrap();
    let p = Predictor::new(r.model.clone(), &b, Pooling::Auto).unwrap();
    let pred = p.predict(&ss[0], 1).unwrap();
    assert_eq!(pred.len(), 1);
    assert!(pred[0][0] > 0.99);
    // A sequence longer than the task makes the default learn durations.
    let long = Sequence::new(3, vec![0, 0, 0, 1, 1, 1, 1, 0, 1]).unwrap();
    let r = fit(&one, &[ss[0].clone(), long], &TaskFitConfig::strict()).unwrap();
    assert!(r.model.leaves().duration_states() > 0);
    // A frame that learned probabilities of exactly 0 and 1 rule out is named.
    let leaves = Leaves::new(
        3,
        Some(vec![0.0; 3]),
        0,
        [("a".to_owned(), LeafParams { signature: vec![1.0, 0.0, 0.5], stay: Vec::new() })].into(),
        trained_on(&one),
    )
    .unwrap();
    let p = Predictor::new(TaskHmm::new(&one, &leaves).unwrap(), &true_behaviours(&one), Pooling::PerLeaf).unwrap();
    assert_eq!(p.predict(&Sequence::new(3, vec![0, 0, 0, 1, 0, 1]).unwrap(), 1).unwrap().len(), 1);
    match p.predict(&Sequence::new(3, vec![0, 0, 0, 0, 0, 1]).unwrap(), 1) {
        Err(TaskHmmError::Impossible { sequence: 0, frames: 2, .. }) => {}
        other => panic!("expected an impossible sequence, got {other:?}"),
    }
    assert!(matches!(fit::<hmm_core::Sequence>(&one, &[], &TaskFitConfig::strict()), Err(TaskHmmError::NoSequences)));
}

/// Several frames per leaf (uniform 1 to 5, mean 3). With one duration
/// state (a self-transition), the tied stays of the leaves go to about 2/3,
/// the geometric duration of the same mean. With the default
/// (7 states: twice the mean frames per leaf, 3.02 in these data) they go to
/// the true continuation probabilities 4/5, 3/4, 2/3, 1/2 and 0, and the fit
/// explains the data as well as the true model.
#[test]
fn learns_durations_on_multi_frame_data() {
    let task = load("chair.toml");
    let sigs = Signatures::for_task(&task, 5, &mut seed::rng(8)).unwrap();
    let duration = Duration::Uniform { min: 1, max: 5 };
    let obs = ObsConfig::new(5).with_duration(duration);
    let ss = seqs(&simulate_many(&task, &sigs, &obs, 500, 9).unwrap());
    let median = |leaves: &Leaves, c: usize| {
        let mut v: Vec<f64> = leaves.leaves().values().map(|p| p.stay[c]).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let geometric =
        fit(&task, &ss, &TaskFitConfig::strict().with_restarts(2).with_durations(Durations::Learn { states: 1 }))
            .unwrap();
    assert_eq!(geometric.model.leaves().duration_states(), 1);
    assert!((median(geometric.model.leaves(), 0) - 2.0 / 3.0).abs() < 0.03);
    let r = fit(&task, &ss, &TaskFitConfig::strict().with_restarts(2)).unwrap();
    let leaves = r.model.leaves();
    assert_eq!(leaves.duration_states(), 7);
    // The two leaves that can come last (assemble seat / back) are rarely
    // seen leaving; the median is over all twelve.
    for (c, want) in [0.8, 0.75, 2.0 / 3.0, 0.5, 0.0].into_iter().enumerate() {
        assert!((median(leaves, c) - want).abs() < 0.05, "frame {}: {} vs {want}", c + 1, median(leaves, c));
    }
    let ll: f64 = r.model.log_likelihoods(&ss, Par::Seq).unwrap().iter().sum();
    let truth = TaskHmm::new(&task, &true_leaves(&task, &sigs, &stays(&duration, 5), true)).unwrap();
    let ll_true: f64 = truth.log_likelihoods(&ss, Par::Seq).unwrap().iter().sum();
    assert!(ll >= ll_true - 1.0, "{ll} vs {ll_true}");
    let ll_geometric: f64 = geometric.model.log_likelihoods(&ss, Par::Seq).unwrap().iter().sum();
    assert!(ll > ll_geometric + 100.0, "{ll} vs {ll_geometric}");
}

/// The duration settings in words, and what `auto` picks by hand.
#[test]
fn durations_parse_and_resolve() {
    for (text, d) in [
        ("auto", Durations::Auto),
        ("0", Durations::OneFrame),
        ("7", Durations::Learn { states: 7 }),
        ("phases:5", Durations::Phases { phases: 5 }),
    ] {
        assert_eq!(text.parse::<Durations>().unwrap(), d);
        assert_eq!(d.to_string(), text);
    }
    for bad in ["phases:0", "phases:", "x", "-1", "phases:2.5"] {
        assert!(bad.parse::<Durations>().unwrap_err().contains(bad), "{bad}");
    }
    let auto = |lens: &[usize]| Durations::Auto.resolve(lens, true, 12.0, 13);
    assert_eq!(auto(&[13, 13]), Durations::OneFrame);
    // One sequence too long for one frame per leaf: 2 states at least.
    assert_eq!(auto(&[12, 14]), Durations::Learn { states: 2 });
    // 1 + 12 * 3 frames: m = 3, 6 states.
    assert_eq!(auto(&[37, 37]), Durations::Learn { states: 6 });
    // m = 100 (1 + 1200 frames on average); var(L) = 100^2, so
    // cv^2 = 12 * 100^2 / 1200^2 = 1/12: 12 phases, at most 8.
    assert_eq!(auto(&[1101, 1301]), Durations::Phases { phases: 8 });
    // var(L) = 300^2: cv^2 = 0.75, 2 phases.
    assert_eq!(auto(&[901, 1501]), Durations::Phases { phases: 2 });
    // var(L) = 200^2: cv^2 = 1/3, 3 phases.
    assert_eq!(auto(&[1001, 1401]), Durations::Phases { phases: 3 });
    // m = 10, at most m / 2 = 5 phases.
    assert_eq!(auto(&[121, 121]), Durations::Phases { phases: 5 });
    assert_eq!(Durations::Phases { phases: 3 }.resolve(&[13], true, 12.0, 13), Durations::Phases { phases: 3 });
}

/// The segmental start by hand: on a sequential task with two frames per
/// leaf, each leaf starts from the mean of its own frames (shrunk a tenth
/// towards 1/2), the start row from the first frames.
#[test]
fn segmental_start_by_hand() {
    let task = Task::from_toml(
        "root = \"r\"\n[leaves.a]\n[leaves.b]\n[leaves.c]\n[nodes.r]\nsequential = [\"a\", \"b\", \"c\"]\n",
        "abc.toml",
    )
    .unwrap();
    // Start row, then a a b b c c; feature j of leaf l.
    let frames = |x: [[u8; 2]; 7]| Sequence::new(2, x.concat()).unwrap();
    let seqs = vec![
        frames([[0, 0], [1, 0], [1, 1], [0, 1], [0, 1], [1, 1], [0, 0]]),
        frames([[0, 1], [1, 0], [1, 0], [0, 0], [0, 1], [1, 1], [1, 1]]),
    ];
    let cfg = TaskFitConfig::strict()
        .with_init(task_hmm::SignatureInit::Segmental)
        .with_max_iterations(0)
        .with_durations(Durations::Learn { states: 2 });
    let r = fit(&task, &seqs, &cfg).unwrap();
    let shrink = |m: f64| 0.05 + 0.9 * m;
    let want = [("a", [1.0, 0.25]), ("b", [0.0, 0.75]), ("c", [0.75, 0.75])];
    for (leaf, w) in want {
        let got = &r.model.leaves().get(leaf).unwrap().signature;
        for (g, m) in got.iter().zip(w) {
            assert!((g - shrink(m)).abs() < 1e-12, "{leaf}: {got:?}");
        }
    }
    let start = r.model.leaves().start_row().unwrap();
    assert!((start[0] - shrink(0.0)).abs() < 1e-12 && (start[1] - shrink(0.5)).abs() < 1e-12);
    assert_eq!(r.restart_objectives.len(), 1);
}

/// Long leaves: `Durations::Auto` picks phases, and EM recovers each
/// leaf's mean duration (30 frames; 40 trajectories of 12 leaves, the two
/// leaves that can end the task left out: they are rarely seen leaving).
#[test]
fn learns_phase_type_durations_of_long_leaves() {
    let task = load("chair.toml");
    let sigs = Signatures::for_task(&task, 5, &mut seed::rng(8)).unwrap();
    let obs = ObsConfig::new(5).with_duration(Duration::Uniform { min: 20, max: 40 });
    let ss = seqs(&simulate_many(&task, &sigs, &obs, 40, 9).unwrap());
    let cfg = TaskFitConfig::strict()
        .with_restarts(1)
        .with_max_iterations(60)
        .with_init(task_hmm::SignatureInit::Data { frames: 3 });
    let r = fit(&task, &ss, &cfg).unwrap();
    let leaves = r.model.leaves();
    assert_eq!(leaves.duration_kind(), DurationKind::Phases);
    // Uniform 20..=40: cv^2 = 0.045, so 8 phases.
    assert_eq!(leaves.duration_states(), 8);
    let mut means: Vec<f64> = leaves.leaves().values().map(|p| p.mean_frames(DurationKind::Phases)).collect();
    means.sort_by(f64::total_cmp);
    for m in &means[..10] {
        assert!((m - 30.0).abs() < 3.0, "{means:?}");
    }
    // Near the true model (the true signatures, the uniform law exactly),
    // far above a geometric duration.
    let duration = Duration::Uniform { min: 20, max: 40 };
    let truth = TaskHmm::new(&task, &true_leaves(&task, &sigs, &stays(&duration, 40), true)).unwrap();
    let ll_true: f64 = truth.log_likelihoods(&ss, Par::Seq).unwrap().iter().sum();
    let geometric = fit(&task, &ss, &cfg.clone().with_durations(Durations::Learn { states: 1 })).unwrap();
    // 480 leaf executions: within a quarter of a nat each.
    assert!(r.log_likelihood > ll_true - 120.0, "{} vs {ll_true}", r.log_likelihood);
    assert!(
        r.log_likelihood > geometric.log_likelihood + 1000.0,
        "{} vs {}",
        r.log_likelihood,
        geometric.log_likelihood
    );
}

#[test]
fn leaf_model_file_round_trips_and_rejects_bad_files() {
    let task = load("bookshelf.toml");
    let sigs = Signatures::for_task(&task, 4, &mut seed::rng(2)).unwrap();
    let data = simulate_many(&task, &sigs, &ObsConfig::new(4), 100, 3).unwrap();
    let ss = seqs(&data);
    let r = fit(&task, &ss, &TaskFitConfig::strict().with_restarts(1)).unwrap();
    let names = task.behaviours();
    let labels: Vec<Vec<Vec<bool>>> = data.iter().map(|t| t.labels(&task, &names)).collect();
    let demos: Vec<(&Sequence, &[Vec<bool>])> =
        ss.iter().zip(&labels).take(5).map(|(s, l)| (s, l.as_slice())).collect();
    let b = Behaviours::estimate(&r.model, names, &demos, Fallback::Marginal, StatePrior::default()).unwrap();
    for m in [
        LeafModel { leaves: r.model.leaves().clone(), behaviours: None, ending: r.model.ending() },
        LeafModel { leaves: r.model.leaves().clone(), behaviours: Some(b), ending: r.model.ending() },
    ] {
        let text = m.to_json();
        assert_eq!(LeafModel::from_json(&text).unwrap(), m);
        // Damaged copies are errors that say what is wrong.
        let bad = text.replacen("\"version\": 7", "\"version\": 8", 1);
        assert!(
            matches!(LeafModel::from_json(&bad), Err(TaskHmmError::Format { message }) if message.contains("version"))
        );
        // Files of version 1 (before deviation rates), 2 (before
        // `duration_kind`), 3 (before `signatures`) and 4 (before the
        // rates of Gaussian signatures) and 5 (before mixed signatures)
        // read the same.
        assert_eq!(LeafModel::from_json(&text.replacen("\"version\": 7", "\"version\": 5", 1)).unwrap(), m);
        assert_eq!(LeafModel::from_json(&text.replacen("\"version\": 7", "\"version\": 4", 1)).unwrap(), m);
        let v3 = text.replacen("\n  \"signatures\": \"bernoulli\",", "", 1);
        assert_ne!(v3, text);
        assert_eq!(LeafModel::from_json(&v3.replacen("\"version\": 7", "\"version\": 3", 1)).unwrap(), m);
        let old = v3.replacen("\n  \"duration_kind\": \"counts\",", "", 1);
        assert_ne!(old, v3);
        for v in [1, 2] {
            assert_eq!(
                LeafModel::from_json(&old.replacen("\"version\": 7", &format!("\"version\": {v}"), 1)).unwrap(),
                m
            );
        }
        // ... but not with a field they did not have.
        assert!(LeafModel::from_json(&v3.replacen("\"version\": 7", "\"version\": 2", 1)).is_err());
        assert!(LeafModel::from_json(&text.replacen("\"version\": 7", "\"version\": 3", 1)).is_err());
        let bad = text.replacen("\"signatures\": \"bernoulli\"", "\"signatures\": \"gamma\"", 1);
        assert!(
            matches!(LeafModel::from_json(&bad), Err(TaskHmmError::Format { message }) if message.contains("signatures"))
        );
        // Gaussian signatures need their variances.
        let bad = text.replacen("\"signatures\": \"bernoulli\"", "\"signatures\": \"gaussian\"", 1);
        assert!(
            matches!(LeafModel::from_json(&bad), Err(TaskHmmError::Format { message }) if message.contains("variance"))
        );
        let bad = text.replacen("\"duration_kind\": \"counts\"", "\"duration_kind\": \"weeks\"", 1);
        assert!(
            matches!(LeafModel::from_json(&bad), Err(TaskHmmError::Format { message }) if message.contains("duration_kind"))
        );
        let bad = text.replacen("\"duration_states\": 0", "\"duration_states\": 0, \"extra\": 1", 1);
        assert!(matches!(LeafModel::from_json(&bad), Err(TaskHmmError::Format { .. })));
        let at = text.find("\"signature\": [").unwrap() + "\"signature\": [".len();
        let bad = format!("{}1.5, {}", &text[..at], &text[at..]);
        assert!(matches!(LeafModel::from_json(&bad), Err(TaskHmmError::BadLeaves { .. })));
        assert!(matches!(LeafModel::from_json(&text[..text.len() / 2]), Err(TaskHmmError::Format { .. })));
    }
}

mod random_trees {
    use super::*;
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngSeed};
    use std::fmt::Write as _;

    #[derive(Debug, Clone)]
    enum Tree {
        Leaf,
        Seq(Vec<Tree>),
        Par(Vec<Tree>),
        Alt(Vec<(Tree, u8)>),
    }

    fn tree() -> impl Strategy<Value = Tree> {
        Just(Tree::Leaf).prop_recursive(3, 7, 3, |inner| {
            prop_oneof![
                prop::collection::vec(inner.clone(), 1..=3).prop_map(Tree::Seq),
                prop::collection::vec(inner.clone(), 1..=3).prop_map(Tree::Par),
                prop::collection::vec((inner, 1u8..=3), 1..=3).prop_map(Tree::Alt),
            ]
        })
    }

    /// The tree as a task file; leaf `i` gets behaviour `b{i % 3}`.
    fn to_toml(t: &Tree) -> String {
        fn rec(t: &Tree, out: &mut String, counter: &mut usize) -> String {
            let id = *counter;
            *counter += 1;
            let names = |c: Vec<String>| c.iter().map(|x| format!("\"{x}\"")).collect::<Vec<_>>().join(", ");
            match t {
                Tree::Leaf => {
                    let _ = writeln!(out, "[leaves.l{id}]\nbehaviours = [\"b{}\"]", id % 3);
                    return format!("l{id}");
                }
                Tree::Seq(c) | Tree::Par(c) => {
                    let kids: Vec<String> = c.iter().map(|x| rec(x, out, counter)).collect();
                    let kind = if matches!(t, Tree::Seq(_)) { "sequential" } else { "parallel" };
                    let _ = writeln!(out, "[nodes.n{id}]\n{kind} = [{}]", names(kids));
                }
                Tree::Alt(c) => {
                    let kids: Vec<String> = c.iter().map(|(x, _)| rec(x, out, counter)).collect();
                    let w: Vec<String> = c.iter().map(|(_, w)| w.to_string()).collect();
                    let _ =
                        writeln!(out, "[nodes.n{id}]\nalternative = [{}]\nweights = [{}]", names(kids), w.join(", "));
                }
            }
            format!("n{id}")
        }
        let mut body = String::new();
        let root = rec(t, &mut body, &mut 0);
        format!("root = \"{root}\"\n{body}")
    }

    proptest! {
        #![proptest_config(Config { cases: 60, rng_seed: RngSeed::Fixed(0x7a5d), failure_persistence: None, ..Config::default() })]

        /// On any task tree (sequences, parallels, weighted alternatives),
        /// the structured model with the true signatures predicts exactly
        /// what the Bayes floor does, with and without the start row, for
        /// every frame that every trajectory has (after the shortest
        /// trajectory's end, the floor knows it may have ended, while the
        /// model's final states go on).
        #[test]
        fn equals_the_floor_on_any_tree(t in tree(), s in 0u64..1000, start_row in any::<bool>()) {
            let task = Task::from_toml(&to_toml(&t), "random.toml").unwrap();
            let sigs = Signatures::for_task(&task, 3, &mut seed::rng(s)).unwrap();
            let obs = ObsConfig::new(3).with_start_row(start_row);
            let model = TaskHmm::new(&task, &true_leaves(&task, &sigs, &[], start_row)).unwrap();
            let pred = Predictor::new(model, &true_behaviours(&task), Pooling::PerLeaf).unwrap();
            let floor = BayesFloor::new(&task, &sigs.for_leaves(&task).unwrap(), &task.behaviours(), &obs).unwrap();
            let shortest = task.enumerate(10_000).unwrap().iter().map(|(v, _)| v.len()).min().unwrap();
            let frames = shortest + usize::from(start_row);
            for q in &seqs(&simulate_many(&task, &sigs, &obs, 4, s + 1).unwrap()) {
                for delay in [0, 1, 2] {
                    let (a, b) = (pred.predict(q, delay).unwrap(), floor.predict(q, delay).unwrap());
                    prop_assert_eq!(a.len(), b.len());
                    for (ra, rb) in a.iter().zip(&b).take(frames.saturating_sub(delay)) {
                        for (x, y) in ra.iter().zip(rb) {
                            prop_assert!((x - y).abs() < 1e-9, "delay {}: {} vs {}", delay, x, y);
                        }
                    }
                }
            }
        }
    }
}

/// With the authors' rules (the screwdriver on the first leg assembled,
/// clean-up on the last leaf), the structured model with the true
/// signatures and the true per-state behaviours is the Bayes floor; per
/// leaf it cannot be (a rule is not a property of a leaf).
#[test]
fn rules_per_state_equal_the_floor() {
    let task = load("chair_authors.toml");
    let sigs = Signatures::for_task(&task, 5, &mut seed::rng(4)).unwrap();
    let names = task.behaviours();
    let model = TaskHmm::new(&task, &true_leaves(&task, &sigs, &[], true)).unwrap();
    let states = model.states();
    // The true behaviours of every state, from the task's own rules.
    let chain = task.execution_chain(1000).unwrap();
    let mut rows = BTreeMap::new();
    for k in 0..states.len() {
        let key = states.key(k).clone();
        let row = match states.leaf(k) {
            None => vec![0.0; names.len()],
            Some(l) => {
                let before = chain
                    .states
                    .iter()
                    .find(|s| {
                        let mut done: Vec<String> = s.done().map(|x| task.leaves()[x].name.clone()).collect();
                        done.push(task.leaves()[l].name.clone());
                        done.sort();
                        done == key.done && !s.is_done(l)
                    })
                    .unwrap();
                let due = task.behaviours_of_step(before, l);
                names.iter().map(|b| f64::from(u8::from(due.contains(&b.as_str())))).collect()
            }
        };
        rows.insert(key, row);
    }
    let per_state = task_hmm::PerState { canonical: task.canonical_form(), task: task.name().to_owned(), rows };
    let per_leaf = true_behaviours(&task).per_leaf().clone();
    let b =
        Behaviours::from_parts(names.clone(), vec![0.0; names.len()], per_leaf, Vec::new(), Some(per_state)).unwrap();
    let pred = Predictor::new(model, &b, Pooling::Auto).unwrap();
    assert_eq!(pred.pooling(), Pooling::PerState);
    let floor = BayesFloor::new(&task, &sigs.for_leaves(&task).unwrap(), &names, &ObsConfig::new(5)).unwrap();
    for s in &seqs(&simulate_many(&task, &sigs, &ObsConfig::new(5), 30, 6).unwrap()) {
        for delay in [0, 1] {
            for (ra, rb) in pred.predict(s, delay).unwrap().iter().zip(&floor.predict(s, delay).unwrap()) {
                for (x, y) in ra.iter().zip(rb) {
                    assert!((x - y).abs() < 1e-9, "delay {delay}: {x} vs {y}");
                }
            }
        }
    }
}

/// At delays 0 and 1 the predictions on `recs` are the floor's (with
/// durations, `until`: the frames before the task may be complete, after
/// which the floor knows the trajectory ends), and online the offline rows.
fn assert_predicts_as_the_floor(
    pred: &Predictor,
    floor: &BayesFloor,
    recs: &[Recording],
    until: Option<usize>,
    what: &str,
) {
    for r in recs {
        for delay in [0, 1] {
            let (a, b) = (pred.predict(r, delay).unwrap(), floor.predict_recording(r, delay).unwrap());
            assert_eq!(a.len(), b.len());
            let rows = until.map_or(a.len(), |u| u.saturating_sub(delay).min(a.len()));
            for (ra, rb) in a.iter().zip(&b).take(rows) {
                for (x, y) in ra.iter().zip(rb) {
                    assert!((x - y).abs() < 1e-9, "{what} delay {delay}: {x} vs {y}");
                }
            }
            let mut online = pred.online(delay);
            for (t, row) in a.iter().enumerate() {
                for (x, y) in online.update_values(r.frame(t)).unwrap().iter().zip(row) {
                    assert!((x - y).abs() < 1e-12);
                }
            }
        }
    }
}

/// Leaves with Gaussian signatures: the true means (the simulator's
/// signatures), variance `sd^2` everywhere, the start row's mean 0.
fn true_gaussian_leaves(task: &Task, sigs: &Signatures, stay: &[f64], sd: f64) -> Leaves {
    let f = sigs.n_features();
    let leaves = true_params(task, sigs, stay);
    let variances = Variances {
        leaves: task.leaves().iter().map(|l| (l.name.clone(), vec![sd * sd; f])).collect(),
        start_row: Some(vec![sd * sd; f]),
    };
    Leaves::gaussian(f, Some(vec![0.0; f]), stay.len(), leaves, variances, trained_on(task)).unwrap()
}

fn recordings(ts: &[Trajectory]) -> Vec<Recording> {
    ts.iter().map(|t| Recording::new(t.n_features, t.values.clone()).unwrap()).collect()
}

/// Gaussian features, some lost: with the true means and variances the
/// model's predictions are the floor's (which marginalises lost values
/// its own way), offline and online.
#[test]
fn with_true_gaussian_signatures_it_is_the_bayes_floor() {
    for (file, duration, n, dropout) in [
        ("chair.toml", Duration::Fixed(1), 0, None),
        ("chair.toml", Duration::Geometric { mean: 2.5 }, 1, Some("0.3:0.6")),
        ("bookshelf.toml", Duration::Fixed(2), 2, Some("0.2")),
    ] {
        let task = load(file);
        let sigs = Signatures::for_task(&task, 5, &mut seed::rng(3)).unwrap();
        let sd = 0.6;
        let mut obs = ObsConfig::new(5).with_duration(duration).with_features(Features::Gaussian { sd });
        if let Some(d) = dropout {
            obs = obs.with_dropout(d.parse::<Dropout>().unwrap());
        }
        let model = TaskHmm::new(&task, &true_gaussian_leaves(&task, &sigs, &stays(&duration, n), sd)).unwrap();
        assert_eq!(model.leaves().signature_kind(), SignatureKind::Gaussian);
        let pred = Predictor::new(model, &true_behaviours(&task), Pooling::PerLeaf).unwrap();
        let floor = BayesFloor::new(&task, &sigs.for_leaves(&task).unwrap(), &task.behaviours(), &obs).unwrap();
        let before_final = task.n_leaves();
        let recs = recordings(&simulate_many(&task, &sigs, &obs, 20, 5).unwrap());
        assert!(dropout.is_none() || recs.iter().any(|r| (0..r.len()).any(|t| r.frame(t).iter().any(|x| x.is_nan()))));
        assert_predicts_as_the_floor(&pred, &floor, &recs, (n > 0).then_some(before_final), file);
    }
}

/// EM recovers Gaussian signatures (means and variances per leaf and
/// feature) from unlabeled recordings with lost values; the learned leaves
/// survive the model file.
#[test]
fn fit_recovers_gaussian_signatures() {
    let task = four_leaves();
    let sigs = Signatures::for_task(&task, 4, &mut seed::rng(1)).unwrap();
    let sd = 0.3;
    let obs = ObsConfig::new(4).with_features(Features::Gaussian { sd }).with_dropout("0.1".parse().unwrap());
    let data = recordings(&simulate_many(&task, &sigs, &obs, 800, 2).unwrap());
    let cfg = TaskFitConfig::strict().with_signatures(SignatureKind::Gaussian);
    let r = fit(&task, &data, &cfg).unwrap();
    assert!(r.trace.windows(2).all(|w| w[1] >= w[0] - 1e-9 * w[0].abs()), "{:?}", r.trace);
    let leaves = r.model.leaves();
    assert_eq!(leaves.signature_kind(), SignatureKind::Gaussian);
    let v = leaves.variances().unwrap();
    for l in task.leaves() {
        let got = &leaves.get(&l.name).unwrap().signature;
        for (g, w) in got.iter().zip(l.signature.as_ref().unwrap()) {
            assert!((g - w).abs() < 0.05, "leaf {}: {got:?} vs {:?}", l.name, l.signature);
        }
        for &x in &v.leaves[&l.name] {
            assert!((x - sd * sd).abs() < 0.03, "leaf {} variance {x}", l.name);
        }
    }
    assert!(leaves.start_row().unwrap().iter().all(|m| m.abs() < 0.05));
    let file = LeafModel { leaves: leaves.clone(), behaviours: None, ending: task_hmm::Ending::Open };
    assert_eq!(&LeafModel::from_json(&file.to_json()).unwrap().leaves, leaves);
}

/// A categorical signature of signature entries `p` as obsgen draws
/// frames from them: per feature, `accuracy` on the true symbol
/// `floor(S p)`, the rest shared by the others.
fn categorical_signature(p: &[f64], symbols: usize, accuracy: f64) -> Vec<f64> {
    let other = (1.0 - accuracy) / (symbols - 1) as f64;
    p.iter()
        .flat_map(|&x| {
            let truth = Features::symbol(symbols, x);
            (0..symbols).map(move |s| if s == truth { accuracy } else { other })
        })
        .collect()
}

/// Categorical features (which tool is in the hand), some lost: with the
/// true distributions the model's predictions are the floor's, offline
/// and online, with one frame per leaf and with durations.
#[test]
fn with_true_categorical_signatures_it_is_the_bayes_floor() {
    let (symbols, accuracy) = (4, 0.6);
    for (file, duration, n, dropout) in
        [("chair.toml", Duration::Fixed(1), 0, Some("0.2")), ("bookshelf.toml", Duration::Fixed(2), 2, None)]
    {
        let task = load(file);
        let sigs = Signatures::for_task(&task, 3, &mut seed::rng(4)).unwrap();
        let mut obs =
            ObsConfig::new(3).with_duration(duration).with_features(Features::Categorical { symbols, accuracy });
        if let Some(d) = dropout {
            obs = obs.with_dropout(d.parse::<Dropout>().unwrap());
        }
        let stay = stays(&duration, n);
        let leaves = task
            .leaves()
            .iter()
            .map(|l| {
                let signature = categorical_signature(sigs.get(&l.name).unwrap(), symbols, accuracy);
                (l.name.clone(), LeafParams { signature, stay: stay.clone() })
            })
            .collect();
        let start = categorical_signature(&[0.0; 3], symbols, accuracy);
        let leaves =
            Leaves::categorical(3, Some(start), stay.len(), leaves, vec![symbols; 3], trained_on(&task)).unwrap();
        assert_eq!(leaves.signature_kind(), SignatureKind::Categorical);
        let model = TaskHmm::new(&task, &leaves).unwrap();
        let pred = Predictor::new(model, &true_behaviours(&task), Pooling::PerLeaf).unwrap();
        let floor = BayesFloor::new(&task, &sigs.for_leaves(&task).unwrap(), &task.behaviours(), &obs).unwrap();
        let before_final = task.n_leaves();
        let recs = recordings(&simulate_many(&task, &sigs, &obs, 20, 5).unwrap());
        assert_predicts_as_the_floor(&pred, &floor, &recs, (n > 0).then_some(before_final), file);
    }
}

/// EM recovers categorical signatures (each leaf's distribution over each
/// feature's symbols, the symbols counted from the data) from unlabeled
/// recordings with lost values; the leaves survive the file; a value that
/// is not a symbol is named.
#[test]
fn fit_recovers_categorical_signatures() {
    let task = four_leaves();
    let sigs = Signatures::for_task(&task, 4, &mut seed::rng(1)).unwrap();
    let (symbols, accuracy) = (3, 0.7);
    let obs = ObsConfig::new(4)
        .with_features(Features::Categorical { symbols, accuracy })
        .with_dropout("0.1".parse().unwrap());
    let data = recordings(&simulate_many(&task, &sigs, &obs, 800, 2).unwrap());
    let cfg = TaskFitConfig::strict().with_signatures(SignatureKind::Categorical);
    let r = fit(&task, &data, &cfg).unwrap();
    assert!(r.trace.windows(2).all(|w| w[1] >= w[0] - 1e-9 * w[0].abs()), "{:?}", r.trace);
    let leaves = r.model.leaves();
    assert_eq!(leaves.signature_kind(), SignatureKind::Categorical);
    assert_eq!(leaves.symbols(), Some(&[3usize, 3, 3, 3][..]));
    for l in task.leaves() {
        let got = &leaves.get(&l.name).unwrap().signature;
        let want = categorical_signature(l.signature.as_ref().unwrap(), symbols, accuracy);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 0.06, "leaf {}: {got:?} vs {want:?}", l.name);
        }
    }
    let file = LeafModel { leaves: leaves.clone(), behaviours: None, ending: task_hmm::Ending::Open };
    let text = file.to_json();
    assert!(text.contains("\"signatures\": \"categorical\""), "{text}");
    assert_eq!(&LeafModel::from_json(&text).unwrap().leaves, leaves);
    assert!(LeafModel::from_json(&text.replacen("\"version\": 7", "\"version\": 4", 1)).is_err());
    // A feature that always shows symbol 0 still has 2 symbols.
    let constant: Vec<Recording> = data[..200]
        .iter()
        .map(|r| {
            let v =
                (0..r.len()).flat_map(|t| r.frame(t).iter().enumerate().map(|(j, &x)| if j == 0 { 0.0 } else { x }));
            Recording::new(4, v.collect()).unwrap()
        })
        .collect();
    let c = fit(&task, &constant, &cfg.clone().with_max_iterations(5)).unwrap();
    assert_eq!(c.model.leaves().symbols(), Some(&[2usize, 3, 3, 3][..]));
    // A value that is not a symbol, named by sequence, frame and feature.
    let mut bad = data[..3].to_vec();
    let mut v: Vec<f64> = (0..bad[2].len()).flat_map(|t| bad[2].frame(t).to_vec()).collect();
    v[4 + 2] = 1.5; // frame 1, feature 2
    bad[2] = Recording::new(4, v).unwrap();
    let e = fit(&task, &bad, &cfg).unwrap_err().to_string();
    assert!(e.contains("sequence 2, frame 1, feature 2 = 1.5"), "{e}");
}

/// Poisson features (events per window), some lost: with the true rates
/// the model's predictions are the floor's; EM recovers the rates from
/// unlabeled recordings; the leaves survive the file; a value that is not
/// a count is named.
#[test]
fn poisson_signatures_are_the_bayes_floor_and_are_learned() {
    let scale = 5.0;
    let task = load("chair.toml");
    let sigs = Signatures::for_task(&task, 3, &mut seed::rng(4)).unwrap();
    let obs = ObsConfig::new(3).with_features(Features::Poisson { scale }).with_dropout("0.2".parse().unwrap());
    let rates = |p: &[f64]| -> Vec<f64> { p.iter().map(|x| scale * x).collect() };
    let leaves = task
        .leaves()
        .iter()
        .map(|l| (l.name.clone(), LeafParams { signature: rates(sigs.get(&l.name).unwrap()), stay: vec![] }))
        .collect();
    let leaves = Leaves::poisson(3, Some(vec![0.0; 3]), 0, leaves, trained_on(&task)).unwrap();
    assert_eq!(leaves.signature_kind(), SignatureKind::Poisson);
    let pred =
        Predictor::new(TaskHmm::new(&task, &leaves).unwrap(), &true_behaviours(&task), Pooling::PerLeaf).unwrap();
    let floor = BayesFloor::new(&task, &sigs.for_leaves(&task).unwrap(), &task.behaviours(), &obs).unwrap();
    for r in &recordings(&simulate_many(&task, &sigs, &obs, 20, 5).unwrap()) {
        let (a, b) = (pred.predict(r, 1).unwrap(), floor.predict_recording(r, 1).unwrap());
        for (ra, rb) in a.iter().zip(&b) {
            for (x, y) in ra.iter().zip(rb) {
                assert!((x - y).abs() < 1e-9, "{x} vs {y}");
            }
        }
    }
    let small = four_leaves();
    let sigs = Signatures::for_task(&small, 4, &mut seed::rng(1)).unwrap();
    let obs = ObsConfig::new(4).with_features(Features::Poisson { scale }).with_dropout("0.2".parse().unwrap());
    let data = recordings(&simulate_many(&small, &sigs, &obs, 800, 2).unwrap());
    let cfg = TaskFitConfig::strict().with_signatures(SignatureKind::Poisson);
    let r = fit(&small, &data, &cfg).unwrap();
    assert!(r.trace.windows(2).all(|w| w[1] >= w[0] - 1e-9 * w[0].abs()), "{:?}", r.trace);
    for l in small.leaves() {
        let got = &r.model.leaves().get(&l.name).unwrap().signature;
        for (g, w) in got.iter().zip(rates(l.signature.as_ref().unwrap())) {
            assert!((g - w).abs() < 0.1 * w.max(1.0), "leaf {}: {got:?}", l.name);
        }
    }
    let file = LeafModel { leaves: r.model.leaves().clone(), behaviours: None, ending: r.model.ending() };
    assert_eq!(&LeafModel::from_json(&file.to_json()).unwrap().leaves, r.model.leaves());
    let mut bad = data[..2].to_vec();
    let mut v: Vec<f64> = (0..bad[1].len()).flat_map(|t| bad[1].frame(t).to_vec()).collect();
    v[4] = 2.5; // frame 1, feature 0
    bad[1] = Recording::new(4, v).unwrap();
    let e = fit(&small, &bad, &cfg).unwrap_err().to_string();
    assert!(e.contains("sequence 1, frame 1, feature 0 = 2.5"), "{e}");
}

/// Transfer without the new task file: leaves learned on the chair (legs
/// first); 30 unlabeled recordings of the other order move the chair's tree
/// to the other order's (the same trajectories with the same
/// probabilities), and the predictions on it are those of the true file.
/// Recordings of the chair itself leave the tree where it is.
#[test]
fn rearranging_the_training_tree_finds_the_new_arrangement() {
    let (chair, other) = (load("chair.toml"), load("chair_transfer.toml"));
    let sigs = Signatures::for_tasks(&[&chair, &other], 5, &mut seed::rng(3)).unwrap();
    let obs = ObsConfig::new(5);
    let train = seqs(&simulate_many(&chair, &sigs, &obs, 500, 1).unwrap());
    let fitted = fit(&chair, &train, &TaskFitConfig::strict().with_seed(2)).unwrap();
    let leaves = fitted.model.leaves();
    let unlabeled = seqs(&simulate_many(&other, &sigs, &obs, 30, 2).unwrap());
    let a = task_hmm::rearrange(leaves, &chair, "found", &unlabeled, 10, Par::Seq).unwrap();
    assert_eq!(a.task.canonical_form(), other.canonical_form(), "{:?}", a.moves);
    assert_eq!(a.task.name(), "found");
    assert!(a.log_likelihoods.windows(2).all(|w| w[1] > w[0]), "{:?}", a.log_likelihoods);
    assert_eq!(a.moves.len() + 1, a.log_likelihoods.len());
    // Its predictions are the true file's.
    let names = chair.behaviours();
    let labels: Vec<Vec<Vec<bool>>> =
        simulate_many(&chair, &sigs, &obs, 500, 1).unwrap().iter().map(|t| t.labels(&chair, &names)).collect();
    let demos: Vec<(&Sequence, &[Vec<bool>])> =
        train.iter().zip(&labels).take(10).map(|(s, l)| (s, l.as_slice())).collect();
    let b = Behaviours::estimate(&fitted.model, names, &demos, Fallback::Marginal, StatePrior::default()).unwrap();
    let found = Predictor::new(TaskHmm::new(&a.task, leaves).unwrap(), &b, Pooling::PerLeaf).unwrap();
    let truth = Predictor::new(TaskHmm::new(&other, leaves).unwrap(), &b, Pooling::PerLeaf).unwrap();
    for s in &unlabeled[..5] {
        assert_eq!(found.predict(s, 1).unwrap(), truth.predict(s, 1).unwrap());
    }
    // The chair's own recordings: no move, every neighbour scored once.
    let same = task_hmm::rearrange(leaves, &chair, "same", &train[..30], 10, Par::Seq).unwrap();
    assert!(same.moves.is_empty(), "{:?}", same.moves);
    assert_eq!(same.task.canonical_form(), chair.canonical_form());
    assert_eq!(same.evaluated, 1 + chair.rearrangements("same").unwrap().len());
    // From a tree whose legs go in one fixed order: the move that frees
    // them (not the first one tried) leads back to the chair.
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks/chair_parts.toml"),
    )
    .unwrap();
    let fixed = Task::from_toml(
        &format!(
            "root = \"c\"\n{}\n[nodes.c]\nsequential = [\"legs\", \"assemble_top\"]\n[nodes.legs]\n\
             sequential = [\"mount_leg_1\", \"mount_leg_2\", \"mount_leg_3\", \"mount_leg_4\"]\n",
            text
        ),
        "fixed.toml",
    )
    .unwrap();
    let freed = task_hmm::rearrange(leaves, &fixed, "freed", &train[..30], 10, Par::rayon(2)).unwrap();
    assert_eq!(freed.task.canonical_form(), chair.canonical_form(), "{:?}", freed.moves);
    assert_eq!(freed.moves, ["legs: parallel [mount_leg_1, mount_leg_2, mount_leg_3, mount_leg_4]"]);
    assert!(matches!(
        task_hmm::rearrange::<Sequence>(leaves, &chair, "x", &[], 10, Par::Seq),
        Err(TaskHmmError::NoSequences)
    ));
}

/// Six leaves: `S(P(S(a, b), S(c, d)), P(e, f))`, or with the two blocks
/// the other way round.
fn six_leaves(name: &str, ef_first: bool) -> Task {
    let parts = "[leaves.a]\n[leaves.b]\n[leaves.c]\n[leaves.d]\n[leaves.e]\n[leaves.f]\n\
                 [nodes.ab]\nsequential = [\"a\", \"b\"]\n[nodes.cd]\nsequential = [\"c\", \"d\"]\n\
                 [nodes.abcd]\nparallel = [\"ab\", \"cd\"]\n[nodes.ef]\nparallel = [\"e\", \"f\"]\n";
    let order = if ef_first { "\"ef\", \"abcd\"" } else { "\"abcd\", \"ef\"" };
    Task::from_toml(&format!("name = {name:?}\nroot = \"r\"\n{parts}[nodes.r]\nsequential = [{order}]\n"), name)
        .unwrap()
}

/// The trajectories of `t` (leaf names) with their probabilities.
fn distribution(t: &Task) -> BTreeMap<Vec<String>, f64> {
    let name = |l: htm::LeafId| t.leaves()[l].name.clone();
    t.enumerate(100_000).unwrap().into_iter().map(|(ls, p)| (ls.into_iter().map(name).collect(), p)).collect()
}

/// Transfer without any tree: leaves learned on one arrangement; 40
/// unlabeled recordings of another, whose tree nests Sequential in Parallel
/// in Sequential, give that tree (the same trajectories with the same
/// probabilities), built up from every order of the leaves; every move
/// raises the likelihood.
#[test]
fn a_tree_is_induced_over_learned_leaves() {
    let (train, other) = (six_leaves("t", false), six_leaves("o", true));
    let sigs = Signatures::for_tasks(&[&train, &other], 6, &mut seed::rng(5)).unwrap();
    let obs = ObsConfig::new(6);
    let data = seqs(&simulate_many(&train, &sigs, &obs, 300, 1).unwrap());
    let fitted = fit(&train, &data, &TaskFitConfig::strict().with_seed(2)).unwrap();
    let unlabeled = seqs(&simulate_many(&other, &sigs, &obs, 40, 2).unwrap());
    let found = task_hmm::induce_tree(fitted.model.leaves(), "found", &unlabeled, 20, Par::rayon(2)).unwrap();
    assert_eq!(distribution(&found.task), distribution(&other), "{:?}\n{}", found.moves, found.task.to_toml());
    assert_eq!(found.task.name(), "found");
    assert!(found.log_likelihoods.windows(2).all(|w| w[1] > w[0]), "{:?}", found.log_likelihoods);
    assert_eq!(found.moves.len() + 1, found.log_likelihoods.len());
    // From every order: the two Sequential pairs grouped, then the two
    // Parallel blocks, then the order of the blocks.
    assert_eq!(found.moves.len(), 5, "{:?}", found.moves);
    assert_eq!(found.moves[4], "all: sequential [g4, g3]", "{:?}", found.moves);
    // From the tree found, the search makes no move (where `induce_task`'s
    // later rounds start, and stop when their leaves agree), having scored
    // the moves around it.
    let again =
        task_hmm::induce_tree_from(fitted.model.leaves(), &found.task, "again", &unlabeled, 20, Par::Seq).unwrap();
    assert!(again.moves.is_empty() && again.evaluated > 1, "{:?}", again.moves);
    assert_eq!((again.task.name(), distribution(&again.task)), ("again", distribution(&other)));
    assert!(matches!(
        task_hmm::induce_tree::<Sequence>(fitted.model.leaves(), "x", &[], 10, Par::Seq),
        Err(TaskHmmError::NoSequences)
    ));
    // The default fit is the robust model; its leaves are searched with
    // their strict form (the same climb, to the nat), and that finds the tree.
    let robust = fit(&train, &data, &TaskFitConfig::new().with_seed(2).with_restarts(1)).unwrap();
    let leaves = robust.model.leaves();
    assert!(leaves.deviations().is_some() && TaskFitConfig::strict() == TaskFitConfig::new().with_deviations(false));
    let found = task_hmm::induce_tree(leaves, "found", &unlabeled, 20, Par::Seq).unwrap();
    let strict =
        task_hmm::induce_tree(&leaves.clone().with_deviations(None).unwrap(), "found", &unlabeled, 20, Par::Seq);
    let strict = strict.unwrap();
    assert_eq!((&found.moves, &found.log_likelihoods), (&strict.moves, &strict.log_likelihoods));
    assert_eq!(distribution(&found.task), distribution(&other));
}

/// How many leaves, from the data: with one frame per leaf and with
/// durations of 1 to 3 frames, the count of the highest BIC is the true
/// six, its task the true one up to names (as probable as the true tree's
/// fit); the counts above score below it, larger likelihood or not.
#[test]
fn the_number_of_leaves_is_chosen_by_bic() {
    let truth = six_leaves("t", false);
    let sigs = Signatures::for_task(&truth, 6, &mut seed::rng(5)).unwrap();
    let cfg = TaskFitConfig::strict().with_seed(2);
    for (obs, n, range) in [
        (ObsConfig::new(6), 200, 4..=8),
        (ObsConfig::new(6).with_duration(Duration::Uniform { min: 1, max: 3 }), 80, 5..=7),
    ] {
        let data = seqs(&simulate_many(&truth, &sigs, &obs, n, 1).unwrap());
        let got = task_hmm::induce_leaf_count(range.clone(), "found", &data, &cfg, 5).unwrap();
        let counts: Vec<usize> = got.scores.iter().map(|s| s.n_leaves).collect();
        assert_eq!(got.chosen.task.n_leaves(), 6, "{:?}", got.scores);
        assert_eq!(counts, range.collect::<Vec<_>>(), "{:?}", got.scores);
        let true_fit = fit(&truth, &data, &cfg).unwrap();
        let ll = got.chosen.fit.log_likelihood;
        assert!((ll - true_fit.log_likelihood).abs() < 1e-6 * ll.abs(), "{ll} vs {}", true_fit.log_likelihood);
        let six = got.scores.iter().find(|s| s.n_leaves == 6).unwrap();
        let frames: usize = data.iter().map(hmm_core::Frames::len).sum();
        assert!((six.bic - (ll - 0.5 * six.parameters as f64 * (frames as f64).ln())).abs() < 1e-9);
        assert!(got.scores.iter().filter(|s| s.n_leaves != 6).all(|s| s.bic < six.bic), "{:?}", got.scores);
    }
    let data = seqs(&simulate_many(&truth, &sigs, &ObsConfig::new(6), 20, 1).unwrap());
    #[allow(clippy::reversed_empty_ranges)]
    let empty = 5..=4;
    assert!(matches!(
        task_hmm::induce_leaf_count(empty, "x", &data, &cfg, 5),
        Err(TaskHmmError::LeafCounts { start: 5, end: 4 })
    ));
    assert!(matches!(task_hmm::induce_leaf_count(0..=3, "x", &data, &cfg, 5), Err(TaskHmmError::LeafCounts { .. })));
}

/// The task itself from unlabeled frames: six leaves, their tree nesting
/// Sequential in Parallel in Sequential, 300 recordings. The leaves learned
/// (`leaf_1` ... `leaf_6`), each named after the true leaf whose signature
/// is nearest, give the true trajectories with their probabilities; the
/// model fitted on the tree found is as probable as the true tree's fit;
/// the rounds stop once one gains nothing.
#[test]
fn a_task_is_induced_from_frames_alone() {
    let truth = six_leaves("t", false);
    let sigs = Signatures::for_task(&truth, 6, &mut seed::rng(5)).unwrap();
    let data = seqs(&simulate_many(&truth, &sigs, &ObsConfig::new(6), 300, 1).unwrap());
    let cfg = TaskFitConfig::strict().with_seed(2);
    let got = task_hmm::induce_task(6, "found", &data, &cfg, 5).unwrap();
    // Each learned leaf is named after the nearest true signature.
    let mut text = got.task.to_toml();
    for (learned, p) in got.fit.model.leaves().leaves() {
        let dist = |l: &htm::Leaf| -> f64 {
            sigs.get(&l.name).unwrap().iter().zip(&p.signature).map(|(x, y)| (x - y).powi(2)).sum()
        };
        let near = truth.leaves().iter().min_by(|x, y| dist(x).total_cmp(&dist(y))).unwrap();
        text = text.replace(&format!("{learned:?}"), &format!("{:?}", near.name));
        text = text.replace(&format!("[leaves.{learned}]"), &format!("[leaves.{}]", near.name));
    }
    let named = Task::from_toml(&text, "named").unwrap();
    assert_eq!(distribution(&named), distribution(&truth), "{text}");
    let true_fit = fit(&truth, &data, &cfg).unwrap();
    assert!((got.fit.log_likelihood - true_fit.log_likelihood).abs() < 1e-6 * true_fit.log_likelihood.abs());
    assert!(got.any_order_log_likelihood < got.fit.log_likelihood);
    let last = got.rounds.last().unwrap();
    assert!(last.log_likelihood <= got.fit.log_likelihood + task_hmm::MIN_ROUND_GAIN * 300.0);
    assert!(got.rounds.len() >= 2 && got.rounds.len() <= 5, "{} rounds", got.rounds.len());
    assert!(matches!(task_hmm::induce_task::<Sequence>(6, "x", &[], &cfg, 5), Err(TaskHmmError::NoSequences)));
}

/// A recording is finished where its most probable path ends with the task
/// done: every whole recording of the six-leaf task, none cut after three
/// of its six frames. A task whose trajectories differ in which leaves
/// they hold (`d` instead of `a`, `b`, `c`; `e` or `f`), induced from
/// frames as a tree without choices over all six leaves, explains every
/// recording only as unfinished, and `InducedTask::unfinished` says so;
/// the six-leaf task's own induction leaves none.
#[test]
fn recordings_that_end_before_the_task_are_told() {
    let truth = six_leaves("t", false);
    let sigs = Signatures::for_task(&truth, 6, &mut seed::rng(5)).unwrap();
    let sim = simulate_many(&truth, &sigs, &ObsConfig::new(6), 100, 1).unwrap();
    let data = seqs(&sim);
    let cfg = TaskFitConfig::strict().with_seed(2);
    let fitted = fit(&truth, &data, &cfg).unwrap();
    assert!(fitted.model.finished(&data, Par::Seq).unwrap().iter().all(|&f| f));
    let cut: Vec<Sequence> = sim.iter().map(|t| Sequence::new(6, t.frames[..3 * 6].to_vec()).unwrap()).collect();
    assert!(fitted.model.finished(&cut, Par::Seq).unwrap().iter().all(|&f| !f));
    // With deviation states: idle frames after the task's last step end a
    // finished recording (after the task), after its third an unfinished
    // one (a pause).
    let rates = task_hmm::deviations::DeviationRates {
        skip: 0.01,
        swap: 0.01,
        pause: 0.05,
        repeat: 0.01,
        foreign: 0.01,
        stay: [0.5; 4],
        pause_signature: vec![0.01; 6],
        gaussian: None,
        foreign_rates: None,
    };
    let robust = TaskHmm::new(&truth, &fitted.model.leaves().clone().with_deviations(Some(rates)).unwrap()).unwrap();
    let idle = |t: &Trajectory, frames: usize| {
        let mut v = t.frames[..frames * 6].to_vec();
        v.extend([0; 18]);
        Sequence::new(6, v).unwrap()
    };
    let (whole, part): (Vec<Sequence>, Vec<Sequence>) =
        sim.iter().map(|t| (idle(t, t.frames.len() / 6), idle(t, 4))).unzip();
    // (A few end in steps whose frames look idle, read as a pause.)
    let fin = robust.finished(&whole, Par::Seq).unwrap();
    assert!(fin.iter().filter(|&&f| f).count() >= 90, "{fin:?}");
    assert!(robust.finished(&part, Par::Seq).unwrap().iter().all(|&f| !f));
    let kinds = robust.decode(&part[..1], Par::Seq).unwrap();
    assert_eq!(kinds[0].last().map(|f| f.kind), Some("pause"), "{:?}", kinds[0]);
    // The paths and their reading from one pass: those of the two calls.
    let both = robust.decode_paths(&whole[..5], Par::Seq).unwrap();
    let paths = robust.viterbi_paths(&whole[..5], Par::Seq).unwrap();
    let read = robust.decode(&whole[..5], Par::Seq).unwrap();
    assert_eq!(both.len(), 5);
    for ((p, r), (bp, br)) in paths.iter().zip(&read).zip(&both) {
        assert_eq!((&p.states, p.log_probability.to_bits()), (&bp.states, bp.log_probability.to_bits()));
        assert_eq!(r, br);
    }
    assert_eq!(task_hmm::induce_task(6, "learned", &data, &cfg, 3).unwrap().unfinished, 0);
    let choices = Task::from_toml(
        "name = \"c\"\nroot = \"r\"\n[leaves.a]\n[leaves.b]\n[leaves.c]\n[leaves.d]\n[leaves.e]\n[leaves.f]\n\
         [nodes.ab]\nparallel = [\"a\", \"b\"]\n[nodes.abc]\nsequential = [\"ab\", \"c\"]\n\
         [nodes.first]\nalternative = [\"abc\", \"d\"]\nweights = [3.0, 1.0]\n\
         [nodes.last]\nalternative = [\"e\", \"f\"]\n[nodes.r]\nsequential = [\"first\", \"last\"]\n",
        "choices.toml",
    )
    .unwrap();
    let sigs = Signatures::for_task(&choices, 6, &mut seed::rng(5)).unwrap();
    let data = seqs(&simulate_many(&choices, &sigs, &ObsConfig::new(6), 100, 1).unwrap());
    let got = task_hmm::induce_task(6, "learned", &data, &cfg, 3).unwrap();
    assert_eq!(got.unfinished, data.len(), "{}", got.task.to_toml());
}
