//! Supervision, prediction and the Bayes floor against direct computations.
#![allow(clippy::needless_range_loop)]

use hmm_core::{BernoulliHmm, FitConfig, Par, Sequence, fit, reference};
use htm::Task;
use labels::{BayesFloor, BehaviourModel, Decision, Fallback, LabelError, count_errors};
use obsgen::{ObsConfig, Signatures, Trajectory, seed, simulate_many};

fn load(name: &str) -> Task {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    let text = std::fs::read_to_string(dir.join(name)).unwrap();
    htm::load(&text, name, |inc, _| Ok((std::fs::read_to_string(dir.join(inc)).unwrap(), inc.to_owned()))).unwrap()
}

fn seq(t: &Trajectory) -> Sequence {
    Sequence::new(t.n_features, t.frames.clone()).unwrap()
}

struct Setup {
    task: Task,
    sigs: Signatures,
    train: Vec<Trajectory>,
    behaviours: Vec<String>,
}

fn chair(n: usize, s: u64) -> Setup {
    let task = load("chair.toml");
    let sigs = Signatures::for_task(&task, 5, &mut seed::rng(s)).unwrap();
    let train = simulate_many(&task, &sigs, &ObsConfig::new(5), n, s + 1).unwrap();
    let behaviours = task.behaviours();
    Setup { task, sigs, train, behaviours }
}

#[test]
fn estimate_is_the_papers_equation() {
    let st = chair(30, 1);
    let seqs: Vec<Sequence> = st.train.iter().map(seq).collect();
    let model =
        fit(&seqs, &FitConfig::new(6).with_seed(2).with_max_iterations(20).with_parallelism(Par::Seq)).unwrap().model;
    let labels: Vec<Vec<Vec<bool>>> = st.train.iter().map(|t| t.labels(&st.task, &st.behaviours)).collect();
    let demos: Vec<(&Sequence, &[Vec<bool>])> =
        seqs.iter().zip(&labels).take(5).map(|(s, l)| (s, l.as_slice())).collect();
    let bm = BehaviourModel::estimate(&model, st.behaviours.clone(), &demos, Fallback::Marginal).unwrap();
    for k in 0..6 {
        for u in 0..st.behaviours.len() {
            let (mut num, mut den) = (0.0, 0.0);
            for (s, l) in &demos {
                let (g, _, _) = reference::posterior(&model, s);
                for t in 0..s.len() {
                    den += g[(t, k)];
                    if l[t][u] {
                        num += g[(t, k)];
                    }
                }
            }
            assert!((bm.probability(k, u) - num / den).abs() < 1e-10);
        }
    }
}

#[test]
fn one_state_offers_nothing_and_counts_every_label() {
    let st = chair(40, 3);
    let seqs: Vec<Sequence> = st.train.iter().map(seq).collect();
    let model = fit(&seqs, &FitConfig::new(1).with_seed(0)).unwrap().model;
    let labels: Vec<Vec<Vec<bool>>> = st.train.iter().map(|t| t.labels(&st.task, &st.behaviours)).collect();
    let demos: Vec<(&Sequence, &[Vec<bool>])> =
        seqs.iter().zip(&labels).take(3).map(|(s, l)| (s, l.as_slice())).collect();
    let bm = BehaviourModel::estimate(&model, st.behaviours.clone(), &demos, Fallback::Marginal).unwrap();
    // With one state, P(u | k) is the frequency of u over the demo steps.
    let hold = st.behaviours.iter().position(|b| b == "hold").unwrap();
    assert!((bm.probability(0, hold) - 4.0 / 13.0).abs() < 1e-12);
    for (s, l) in seqs.iter().zip(&labels).skip(3).take(10) {
        let p = bm.predict(&model, s, 1).unwrap();
        assert_eq!(p.len(), 12);
        let offers: Vec<Vec<bool>> = p.iter().map(|r| Decision::Threshold(0.5).decide(r)).collect();
        assert!(offers.iter().flatten().all(|&o| !o));
        assert_eq!(count_errors(&offers, &l[1..]), 8);
    }
}

#[test]
fn unvisited_states_take_the_fallback() {
    // State 2 has no start mass and no way in: no labeled step visits it.
    let m = BernoulliHmm::from_rows(
        &[0.5, 0.5, 0.0],
        &[vec![0.5, 0.5, 0.0], vec![0.5, 0.5, 0.0], vec![0.0, 0.0, 1.0]],
        &[vec![0.9], vec![0.1], vec![0.5]],
    )
    .unwrap();
    let s = Sequence::from_rows(&[[1u8], [0], [1], [1]]).unwrap();
    let l = vec![vec![true], vec![false], vec![true], vec![false]];
    let demos = [(&s, l.as_slice())];
    let bm = BehaviourModel::estimate(&m, vec!["x".into()], &demos, Fallback::Marginal).unwrap();
    assert_eq!(bm.unvisited_states(), &[2]);
    assert_eq!(bm.probability(2, 0), 0.5);
    let bm = BehaviourModel::estimate(&m, vec!["x".into()], &demos, Fallback::Value(0.0)).unwrap();
    assert_eq!(bm.probability(2, 0), 0.0);
    assert!(bm.probability(0, 0) > bm.probability(1, 0));
    assert!(matches!(
        BehaviourModel::estimate(&m, vec!["x".into()], &demos, Fallback::Value(2.0)),
        Err(LabelError::NotAProbability { .. })
    ));
    assert_eq!(BehaviourModel::estimate(&m, vec!["x".into()], &[], Fallback::Marginal), Err(LabelError::NoDemos));
    let short = vec![vec![true]];
    assert!(matches!(
        BehaviourModel::estimate(&m, vec!["x".into()], &[(&s, short.as_slice())], Fallback::Marginal),
        Err(LabelError::LabelRows { .. })
    ));
}

#[test]
fn online_prediction_equals_offline() {
    let st = chair(30, 5);
    let seqs: Vec<Sequence> = st.train.iter().map(seq).collect();
    let model = fit(&seqs, &FitConfig::new(8).with_seed(1).with_max_iterations(15)).unwrap().model;
    let labels: Vec<Vec<Vec<bool>>> = st.train.iter().map(|t| t.labels(&st.task, &st.behaviours)).collect();
    let demos: Vec<(&Sequence, &[Vec<bool>])> =
        seqs.iter().zip(&labels).take(5).map(|(s, l)| (s, l.as_slice())).collect();
    let bm = BehaviourModel::estimate(&model, st.behaviours.clone(), &demos, Fallback::Marginal).unwrap();
    for delay in [0, 1, 3] {
        let off = bm.predict(&model, &seqs[7], delay).unwrap();
        let mut on = bm.online(&model, delay).unwrap();
        for (t, frame) in seqs[7].frames().enumerate() {
            let p = on.update(frame).unwrap();
            if t < off.len() {
                assert_eq!(p, off[t]);
            }
        }
    }
    let back = BehaviourModel::from_json(&bm.to_json()).unwrap();
    assert_eq!(back.table(), bm.table());
}

/// The floor against brute force over the 48 enumerated trajectories.
#[test]
fn bayes_floor_is_exact() {
    floor_against_enumeration(&chair(5, 9));
}

/// The same on a task whose alternative has unequal weights (3 : 1), so
/// that a branch probability used the wrong way round shows.
#[test]
fn bayes_floor_is_exact_with_weighted_alternatives() {
    let task = Task::from_toml(
        "root = \"r\"\n[leaves.a]\nbehaviours = [\"x\"]\n[leaves.b]\nbehaviours = [\"y\"]\n[leaves.c]\nbehaviours = [\"x\"]\n\
         [leaves.d]\n[nodes.r]\nsequential = [\"ab\", \"cd\"]\n[nodes.ab]\nalternative = [\"a\", \"b\"]\nweights = [3.0, 1.0]\n\
         [nodes.cd]\nparallel = [\"c\", \"d\"]\n",
        "weighted.toml",
    )
    .unwrap();
    let sigs = Signatures::for_task(&task, 2, &mut seed::rng(3)).unwrap();
    let train = simulate_many(&task, &sigs, &ObsConfig::new(2), 20, 4).unwrap();
    let behaviours = task.behaviours();
    floor_against_enumeration(&Setup { task, sigs, train, behaviours });
}

/// The floor's delayed predictions on every training trajectory of `st`
/// against enumeration of the task's trajectories (all of one length).
fn floor_against_enumeration(st: &Setup) {
    let n_features = st.train[0].n_features;
    let per_leaf = st.sigs.for_leaves(&st.task).unwrap();
    let floor = BayesFloor::new(&st.task, &per_leaf, &st.behaviours, &obsgen::ObsConfig::new(n_features)).unwrap();
    let all = st.task.enumerate(100).unwrap();
    let lik = |leaf: usize, frame: &[u8]| -> f64 {
        frame
            .iter()
            .enumerate()
            .map(|(j, &y)| if y == 1 { per_leaf[leaf][j] } else { 1.0 - per_leaf[leaf][j] })
            .product()
    };
    for delay in [0, 1, 2] {
        for traj in &st.train {
            let s = seq(traj);
            let pred = floor.predict(&s, delay).unwrap();
            assert_eq!(pred.len(), s.len() - delay);
            for (r, row) in pred.iter().enumerate() {
                // Frames 1..=r were emitted by leaves 0..r of the trajectory.
                let step = r + delay; // frame index predicted; leaf index step - 1
                let mut want = vec![0.0; st.behaviours.len()];
                let mut z = 0.0;
                for (leaves, p) in &all {
                    let w: f64 = p * (1..=r).map(|f| lik(leaves[f - 1], s.frame(f))).product::<f64>();
                    z += w;
                    if step >= 1 {
                        let leaf = &st.task.leaves()[leaves[step - 1]];
                        for (u, b) in st.behaviours.iter().enumerate() {
                            if leaf.behaviours.contains(b) {
                                want[u] += w;
                            }
                        }
                    }
                }
                for u in 0..want.len() {
                    assert!(
                        (row[u] - want[u] / z).abs() < 1e-10,
                        "delay {delay} row {r}: {} vs {}",
                        row[u],
                        want[u] / z
                    );
                }
            }
        }
    }
}

#[test]
fn decisions_and_errors() {
    assert_eq!(Decision::Threshold(0.5).decide(&[0.2, 0.51, 0.5]), vec![false, true, false]);
    assert_eq!(Decision::Argmax(0.3).decide(&[0.4, 0.6, 0.6]), vec![false, true, false]);
    assert_eq!(Decision::Argmax(0.7).decide(&[0.4, 0.6]), vec![false, false]);
    let p = vec![vec![true, false], vec![false, false]];
    let t = vec![vec![false, false], vec![true, true]];
    assert_eq!(count_errors(&p, &t), 3);
}

/// Every (trajectory, frames per leaf) combination of a tiny task with its
/// probability, and the leaf of each frame after the start row.
fn combinations(task: &Task, d: &obsgen::Duration, longest: usize) -> Vec<(f64, Vec<usize>)> {
    let mut out = Vec::new();
    for (leaves, p) in task.enumerate(100).unwrap() {
        let mut stack = vec![(p, Vec::new(), 0usize)];
        while let Some((w, frames, i)) = stack.pop() {
            if i == leaves.len() {
                out.push((w, frames));
                continue;
            }
            for c in 1..=longest {
                let pc = d.probability(c);
                if pc > 0.0 {
                    let mut f = frames.clone();
                    f.extend(std::iter::repeat_n(leaves[i], c));
                    stack.push((w * pc, f, i + 1));
                }
            }
        }
    }
    out
}

/// The floor with multi-frame leaves against brute force over every
/// trajectory and every duration of every leaf: uniform 1 to 3 frames,
/// fixed 2 frames, geometric with mean 1.25 (truncated at 20 frames per
/// leaf, which leaves out about 1e-14 of the mass), with and without
/// the start row, delays 0 to 2; predictions are conditioned on the
/// predicted frame existing.
#[test]
fn bayes_floor_is_exact_with_durations() {
    use obsgen::Duration;
    let task = Task::from_toml(
        "root = \"r\"\n[leaves.a]\nbehaviours = [\"x\"]\n[leaves.b]\nbehaviours = [\"y\"]\n[leaves.c]\nbehaviours = [\"x\", \"y\"]\n\
         [nodes.r]\nparallel = [\"a\", \"bc\"]\n[nodes.bc]\nsequential = [\"b\", \"c\"]\n",
        "tiny.toml",
    )
    .unwrap();
    let behaviours = task.behaviours();
    let sigs = Signatures::for_task(&task, 3, &mut seed::rng(4)).unwrap();
    let per_leaf = sigs.for_leaves(&task).unwrap();
    let lik = |leaf: usize, frame: &[u8]| -> f64 {
        frame
            .iter()
            .enumerate()
            .map(|(j, &y)| if y == 1 { per_leaf[leaf][j] } else { 1.0 - per_leaf[leaf][j] })
            .product()
    };
    for (d, longest) in
        [(Duration::Uniform { min: 1, max: 3 }, 3), (Duration::Fixed(2), 2), (Duration::Geometric { mean: 1.25 }, 20)]
    {
        let combos = combinations(&task, &d, longest);
        for start_row in [true, false] {
            let obs = ObsConfig::new(3).with_duration(d).with_start_row(start_row);
            let floor = BayesFloor::new(&task, &per_leaf, &behaviours, &obs).unwrap();
            let off = usize::from(start_row);
            let data = simulate_many(&task, &sigs, &obs, 6, 21).unwrap();
            for traj in &data {
                let s = seq(traj);
                for delay in [0, 1, 2] {
                    let pred = floor.predict(&s, delay).unwrap();
                    assert_eq!(pred.len(), s.len().saturating_sub(delay));
                    for (r, row) in pred.iter().enumerate() {
                        let target = r + delay;
                        let (mut want, mut z) = (vec![0.0; behaviours.len()], 0.0);
                        for (p, frames) in &combos {
                            if frames.len() + off <= target {
                                continue;
                            }
                            let w: f64 = p * (off..=r).map(|t| lik(frames[t - off], s.frame(t))).product::<f64>();
                            z += w;
                            if target >= off {
                                let leaf = &task.leaves()[frames[target - off]];
                                for (u, b) in behaviours.iter().enumerate() {
                                    if leaf.behaviours.contains(b) {
                                        want[u] += w;
                                    }
                                }
                            }
                        }
                        for u in 0..want.len() {
                            assert!(
                                (row[u] - want[u] / z).abs() < 1e-9,
                                "{d:?}, start row {start_row}, delay {delay}, row {r}: {} vs {}",
                                row[u],
                                want[u] / z
                            );
                        }
                    }
                }
            }
        }
    }
}

/// The floor with behaviour rules against brute force: `x` on the first of
/// `b` and `c` executed, `y` on the last leaf, computed here from each
/// enumerated trajectory directly; leaves of 1 to 3 frames.
#[test]
fn bayes_floor_is_exact_with_rules() {
    use obsgen::Duration;
    let task = Task::from_toml(
        "root = \"r\"\n[leaves.a]\nbehaviours = [\"z\"]\n[leaves.b]\n[leaves.c]\nbehaviours = [\"z\"]\n\
         [nodes.r]\nparallel = [\"a\", \"bc\"]\n[nodes.bc]\nalternative = [\"b\", \"c\"]\nweights = [1, 2]\n\
         [behaviours.x]\nfirst_of = [\"b\", \"c\"]\n[behaviours.y]\nlast_leaf = true\n",
        "rules.toml",
    )
    .unwrap();
    let names = task.behaviours();
    assert_eq!(names, vec!["x", "y", "z"]);
    let sigs = Signatures::for_task(&task, 3, &mut seed::rng(8)).unwrap();
    let per_leaf = sigs.for_leaves(&task).unwrap();
    let lik = |leaf: usize, frame: &[u8]| -> f64 {
        frame
            .iter()
            .enumerate()
            .map(|(j, &y)| if y == 1 { per_leaf[leaf][j] } else { 1.0 - per_leaf[leaf][j] })
            .product()
    };
    let d = Duration::Uniform { min: 1, max: 3 };
    let obs = ObsConfig::new(3).with_duration(d);
    let floor = BayesFloor::new(&task, &per_leaf, &names, &obs).unwrap();
    // Every (trajectory, durations), with the labels of every frame.
    let mut combos: Vec<(f64, Vec<usize>, Vec<[bool; 3]>)> = Vec::new();
    for (traj, p) in task.enumerate(100).unwrap() {
        let step = |i: usize| {
            let l = traj[i];
            let first = traj.iter().position(|&x| x != 0) == Some(i);
            [first, i == traj.len() - 1, task.leaves()[l].behaviours.iter().any(|b| b == "z")]
        };
        let mut stack = vec![(p, Vec::new(), Vec::new(), 0usize)];
        while let Some((w, frames, labels, i)) = stack.pop() {
            if i == traj.len() {
                combos.push((w, frames, labels));
                continue;
            }
            for c in 1..=3 {
                let (mut f, mut lab) = (frames.clone(), labels.clone());
                f.extend(std::iter::repeat_n(traj[i], c));
                lab.extend(std::iter::repeat_n(step(i), c));
                stack.push((w * d.probability(c), f, lab, i + 1));
            }
        }
    }
    for traj in &simulate_many(&task, &sigs, &obs, 8, 3).unwrap() {
        let s = seq(traj);
        // The simulated labels are the brute force's too.
        let sim = traj.labels(&task, &names);
        for delay in [0, 1] {
            let pred = floor.predict(&s, delay).unwrap();
            for (r, row) in pred.iter().enumerate() {
                let target = r + delay;
                let (mut want, mut z) = ([0.0; 3], 0.0);
                for (p, frames, labels) in &combos {
                    if frames.len() < target {
                        continue;
                    }
                    let w: f64 = p * (1..=r).map(|t| lik(frames[t - 1], s.frame(t))).product::<f64>();
                    z += w;
                    if target >= 1 {
                        for u in 0..3 {
                            if labels[target - 1][u] {
                                want[u] += w;
                            }
                        }
                    }
                }
                for u in 0..3 {
                    assert!(
                        (row[u] - want[u] / z).abs() < 1e-9,
                        "delay {delay} row {r} behaviour {u}: {} vs {}",
                        row[u],
                        want[u] / z
                    );
                }
            }
        }
        let mut f = 0;
        for &l in &traj.leaves {
            let len = traj.frame_leaf.iter().filter(|&&x| x == Some(l)).count();
            for _ in 0..len {
                f += 1;
                let first = traj.leaves.iter().position(|&x| x != 0) == traj.leaves.iter().position(|&x| x == l);
                let want = vec![first && l != 0, Some(&l) == traj.leaves.last(), l != 1];
                assert_eq!(sim[f], want);
            }
        }
    }
}

/// The delayed prediction of a hand-worked model: two states, one feature,
/// `pi = [0.6, 0.4]`, `A = [[0.7, 0.3], [0.2, 0.8]]`, `P(x = 1 | k) = [0.9,
/// 0.2]`, `P(a | k) = [0.8, 0.1]`, `P(b | k) = [0.25, 0.5]`, frames 1, 0, 1.
/// Filtered at t = 0: [27, 4] / 31; one step on: [19.7, 11.3] / 31; at
/// t = 1 (x = 0): [1.97, 9.04] / 11.01, one step on: [3.187, 7.823] / 11.01.
#[test]
fn prediction_of_a_hand_worked_model() {
    let hmm = BernoulliHmm::from_rows(&[0.6, 0.4], &[vec![0.7, 0.3], vec![0.2, 0.8]], &[vec![0.9], vec![0.2]]).unwrap();
    let table = vec![vec![0.8, 0.25], vec![0.1, 0.5]];
    let bm = BehaviourModel::from_table(vec!["a".into(), "b".into()], &table).unwrap();
    assert_eq!(bm.table(), table);
    let s = Sequence::from_rows(&[[1u8], [0], [1]]).unwrap();
    let close = |got: &[Vec<f64>], want: &[[f64; 2]]| {
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(want) {
            assert!((g[0] - w[0]).abs() < 1e-12 && (g[1] - w[1]).abs() < 1e-12, "{got:?} vs {want:?}");
        }
    };
    let delay1 = [
        [(0.8 * 19.7 + 0.1 * 11.3) / 31.0, (0.25 * 19.7 + 0.5 * 11.3) / 31.0],
        [(0.8 * 3.187 + 0.1 * 7.823) / 11.01, (0.25 * 3.187 + 0.5 * 7.823) / 11.01],
    ];
    close(&bm.predict(&hmm, &s, 1).unwrap(), &delay1);
    // Delay 0 at t = 0: the filtered state itself.
    let got0 = bm.predict(&hmm, &s, 0).unwrap();
    close(&got0[..1], &[[22.0 / 31.0, 8.75 / 31.0]]);
    // Online: the same rows; after reset, a new sequence starts afresh.
    let mut online = bm.online(&hmm, 1).unwrap();
    for _ in 0..2 {
        let rows: Vec<Vec<f64>> = [[1u8], [0]].iter().map(|f| online.update(f).unwrap()).collect();
        close(&rows, &delay1);
        assert_eq!(online.steps(), 2);
        online.reset();
        assert_eq!(online.steps(), 0);
    }
}

/// A frame that no continuation can emit (exact 0/1 signatures) carries the
/// prior forward: `a` always shows 1, `b` always 0; after the start row, the
/// frames 0, 0 are impossible at step 1 (it must be `a`), so the floor
/// keeps "a is done" and predicts `b`'s behaviour next, and `a`'s now.
#[test]
fn bayes_floor_carries_the_prior_over_an_impossible_frame() {
    let task = Task::from_toml(
        "root = \"r\"\n[leaves.a]\nbehaviours = [\"x\"]\nsignature = [1.0]\n[leaves.b]\nbehaviours = [\"y\"]\n\
         signature = [0.0]\n[nodes.r]\nsequential = [\"a\", \"b\"]\n",
        "exact.toml",
    )
    .unwrap();
    let sigs = Signatures::for_task(&task, 1, &mut seed::rng(1)).unwrap();
    let per_leaf = sigs.for_leaves(&task).unwrap();
    let behaviours = task.behaviours();
    let floor = BayesFloor::new(&task, &per_leaf, &behaviours, &ObsConfig::new(1)).unwrap();
    let s = Sequence::from_rows(&[[0u8], [0], [0]]).unwrap();
    // Delay 0, rows 1 and 2: a (x), then b (y); delay 1, row 1: b next.
    let now = floor.predict(&s, 0).unwrap();
    assert_eq!(now[1], vec![1.0, 0.0]);
    assert_eq!(now[2], vec![0.0, 1.0]);
    assert_eq!(floor.predict(&s, 1).unwrap()[1], vec![0.0, 1.0]);
}
