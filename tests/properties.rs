//! The property suite of the protocol (small configurations, fixed seeds).
#![allow(clippy::needless_range_loop)]

use std::fmt::Write as _;

use hmm_core::{FitConfig, Par, Sequence, fit};
use htm::Task;
use labels::{BayesFloor, BehaviourModel, Decision, Fallback, count_errors};
use obsgen::{ObsConfig, Signatures, Trajectory, draw_with_replacement, seed, simulate_many};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

fn config(cases: u32) -> Config {
    Config { cases, rng_seed: RngSeed::Fixed(0xc4a1), failure_persistence: None, ..Config::default() }
}

const LEAVES: [&str; 12] = [
    "gather_leg_1",
    "assemble_leg_1",
    "gather_leg_2",
    "assemble_leg_2",
    "gather_leg_3",
    "assemble_leg_3",
    "gather_leg_4",
    "assemble_leg_4",
    "gather_seat",
    "assemble_seat",
    "gather_back",
    "assemble_back",
];

/// The chair with a label scheme given as one behaviour list per leaf.
fn chair_with(labels: &[Vec<usize>]) -> Task {
    let mut t = String::from("root = \"chair\"\n");
    for (leaf, l) in LEAVES.iter().zip(labels) {
        let names: Vec<String> = l.iter().map(|b| format!("\"b{b}\"")).collect();
        let _ = writeln!(t, "[leaves.{leaf}]\nbehaviours = [{}]", names.join(", "));
    }
    t.push_str(
        "[nodes.chair]\nsequential = [\"legs\", \"top\"]\n\
         [nodes.legs]\nparallel = [\"l1\", \"l2\", \"l3\", \"l4\"]\n\
         [nodes.l1]\nsequential = [\"gather_leg_1\", \"assemble_leg_1\"]\n\
         [nodes.l2]\nsequential = [\"gather_leg_2\", \"assemble_leg_2\"]\n\
         [nodes.l3]\nsequential = [\"gather_leg_3\", \"assemble_leg_3\"]\n\
         [nodes.l4]\nsequential = [\"gather_leg_4\", \"assemble_leg_4\"]\n\
         [nodes.top]\nparallel = [\"seat\", \"back\"]\n\
         [nodes.seat]\nsequential = [\"gather_seat\", \"assemble_seat\"]\n\
         [nodes.back]\nsequential = [\"gather_back\", \"assemble_back\"]\n",
    );
    Task::from_toml(&t, "chair-random-labels.toml").unwrap()
}

/// Label schemes over 3 behaviours in which each behaviour is on at most 6
/// of the 12 leaves (so its frequency over 13 frames stays below 0.5), and
/// at least one label exists.
fn scheme() -> impl Strategy<Value = Vec<Vec<usize>>> {
    prop::collection::vec(prop::collection::vec(any::<bool>(), 3), 12).prop_filter_map("frequencies", |on| {
        let counts: Vec<usize> = (0..3).map(|b| on.iter().filter(|r| r[b]).count()).collect();
        if counts.iter().any(|&c| c > 6) || counts.iter().all(|&c| c == 0) {
            return None;
        }
        Some(on.iter().map(|r| (0..3).filter(|&b| r[b]).collect()).collect())
    })
}

struct Run {
    task: Task,
    behaviours: Vec<String>,
    signatures: Signatures,
    train: Vec<Trajectory>,
    train_seqs: Vec<Sequence>,
    test: Vec<Trajectory>,
    test_seqs: Vec<Sequence>,
}

fn make_run(task: Task, n_train: usize, n_test: usize, s: u64) -> Run {
    let signatures = Signatures::for_task(&task, 5, &mut seed::rng(seed::derive(s, &[0]))).unwrap();
    let obs = ObsConfig::new(5);
    let train = simulate_many(&task, &signatures, &obs, n_train, seed::derive(s, &[1])).unwrap();
    let test = simulate_many(&task, &signatures, &obs, n_test, seed::derive(s, &[2])).unwrap();
    let to_seq = |t: &Trajectory| Sequence::new(5, t.frames.clone()).unwrap();
    let train_seqs = train.iter().map(to_seq).collect();
    let test_seqs = test.iter().map(to_seq).collect();
    let behaviours = task.behaviours();
    Run { task, behaviours, signatures, train, train_seqs, test, test_seqs }
}

/// Per-test-trajectory errors of an HMM with `k` states and `d` demos,
/// fitted from a random start.
fn hmm_errors(r: &Run, k: usize, d: usize, s: u64) -> Vec<usize> {
    hmm_errors_from(r, d, s, FitConfig::new(k).with_seed(s))
}

fn hmm_errors_from(r: &Run, d: usize, s: u64, init: FitConfig) -> Vec<usize> {
    let cfg = init.with_max_iterations(60).with_tolerance(1e-4).with_emission_floor(1e-3);
    let model = fit(&r.train_seqs, &cfg.with_parallelism(Par::Seq)).unwrap().model;
    let labels: Vec<Vec<Vec<bool>>> = r.train.iter().map(|t| t.labels(&r.task, &r.behaviours)).collect();
    let picks = draw_with_replacement(r.train.len(), d, &mut seed::rng(seed::derive(s, &[3, d as u64])));
    let demos: Vec<(&Sequence, &[Vec<bool>])> =
        picks.iter().map(|&i| (&r.train_seqs[i], labels[i].as_slice())).collect();
    let bm = BehaviourModel::estimate(&model, r.behaviours.clone(), &demos, Fallback::Marginal).unwrap();
    for k in 0..bm.n_states() {
        for u in 0..r.behaviours.len() {
            let p = bm.probability(k, u);
            assert!((0.0..=1.0).contains(&p) && p.is_finite());
        }
    }
    r.test
        .iter()
        .zip(&r.test_seqs)
        .map(|(t, s)| {
            let offers: Vec<Vec<bool>> =
                bm.predict(&model, s, 1).unwrap().iter().map(|p| Decision::Threshold(0.5).decide(p)).collect();
            count_errors(&offers, &t.labels(&r.task, &r.behaviours)[1..])
        })
        .collect()
}

fn floor_errors(r: &Run) -> Vec<usize> {
    let per_leaf = r.signatures.for_leaves(&r.task).unwrap();
    let floor = BayesFloor::new(&r.task, &per_leaf, &r.behaviours, &obsgen::ObsConfig::new(per_leaf[0].len())).unwrap();
    r.test
        .iter()
        .zip(&r.test_seqs)
        .map(|(t, s)| {
            let offers: Vec<Vec<bool>> =
                floor.predict(s, 1).unwrap().iter().map(|p| Decision::Threshold(0.5).decide(p)).collect();
            count_errors(&offers, &t.labels(&r.task, &r.behaviours)[1..])
        })
        .collect()
}

/// The paper-like scheme: "hold" (0) on the four leg assemblies, then
/// `top` on the four top leaves.
fn legs_hold_then(top: [Vec<usize>; 4]) -> Task {
    let mut labels: Vec<Vec<usize>> = (0..8).map(|i| if i % 2 == 1 { vec![0] } else { vec![] }).collect();
    labels.extend(top);
    chair_with(&labels)
}

/// Mean and standard error of the paired differences `a - b`.
fn paired_mean_se(a: &[usize], b: &[usize]) -> (f64, f64) {
    let d: Vec<f64> = a.iter().zip(b).map(|(&x, &y)| x as f64 - y as f64).collect();
    let m = d.iter().sum::<f64>() / d.len() as f64;
    let sd = (d.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (d.len() - 1) as f64).sqrt();
    (m, sd / (d.len() as f64).sqrt())
}

fn mean(v: &[usize]) -> f64 {
    v.iter().sum::<usize>() as f64 / v.len() as f64
}

proptest! {
    #![proptest_config(config(12))]

    /// With one state nothing passes 0.5, nothing is offered, and the
    /// errors are exactly the labels of the 12 predicted steps.
    #[test]
    fn one_state_gives_the_no_information_count(labels in scheme(), s in 0u64..10_000, d in 1usize..6) {
        let n_labels: usize = labels.iter().map(Vec::len).sum();
        let r = make_run(chair_with(&labels), 60, 10, s);
        for e in hmm_errors(&r, 1, d, s) {
            prop_assert_eq!(e, n_labels);
        }
    }

    /// Every P(U | H) is a probability (checked inside `hmm_errors`), for
    /// random schemes and state counts.
    #[test]
    fn behaviour_probabilities_are_valid(labels in scheme(), s in 0u64..10_000, k in 1usize..12) {
        let r = make_run(chair_with(&labels), 40, 3, s);
        let _ = hmm_errors(&r, k, 3, s);
    }
}

/// Paired over the same test trajectories, the HMM does not beat the exact
/// Bayes floor on average beyond three standard errors.
#[test]
fn hmm_does_not_beat_the_bayes_floor() {
    for s in 0..3u64 {
        let task = legs_hold_then([vec![1], vec![2], vec![1, 2], vec![]]);
        let r = make_run(task, 200, 150, s);
        let floor = floor_errors(&r);
        for k in [4, 16, 32] {
            for (how, init) in
                [("random", FitConfig::new(k).with_seed(s)), ("flat", FitConfig::new(k).with_segmental_init(s))]
            {
                let hmm = hmm_errors_from(&r, 10, s, init);
                let (m, se) = paired_mean_se(&hmm, &floor);
                assert!(
                    m >= -3.0 * se,
                    "seed {s}, K {k}, {how} start: HMM {} vs floor {} (se {se})",
                    mean(&hmm),
                    mean(&floor)
                );
            }
        }
    }
}

/// At an adequate K, 20 demos are on average no worse than 3 (the same
/// fitted HMM, the same test set, over several runs).
#[test]
fn more_demos_do_not_hurt_on_average() {
    let (mut few, mut many) = (Vec::new(), Vec::new());
    for s in 0..4u64 {
        let task = legs_hold_then([vec![1], vec![2], vec![1], vec![2]]);
        let r = make_run(task, 200, 60, 100 + s);
        few.extend(hmm_errors(&r, 16, 3, s));
        many.extend(hmm_errors(&r, 16, 20, s));
    }
    let (_, se) = paired_mean_se(&many, &few);
    assert!(mean(&many) <= mean(&few) + 3.0 * se + 1e-9, "20 demos {} vs 3 demos {}", mean(&many), mean(&few));
}

/// With the authors' rules (18 labels per trajectory) one state offers
/// nothing too: every error count is 18, for any demo count; and the floor
/// and the structured model, which know where each leaf runs, do far better.
#[test]
fn authors_rules_one_state_and_the_floor() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/tasks");
    let text = std::fs::read_to_string(dir.join("chair_authors.toml")).unwrap();
    let task = htm::load(&text, "chair_authors.toml", |inc, _| {
        Ok((std::fs::read_to_string(dir.join(inc)).unwrap(), inc.to_owned()))
    })
    .unwrap();
    let r = make_run(task, 80, 20, 11);
    for d in [1, 3, 10] {
        assert!(hmm_errors(&r, 1, d, 5).iter().all(|&e| e == 18));
    }
    let floor = mean(&floor_errors(&r));
    assert!(floor < 6.0, "{floor}");
}
