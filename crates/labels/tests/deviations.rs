//! The Bayes floor under deviations against brute force: every trajectory of
//! a tiny task, every deviation of every step and every duration of every
//! action enumerated as obsgen's documentation defines them, each outcome
//! weighed by the frames seen; and the simulator against the same
//! enumeration.
#![allow(clippy::needless_range_loop)]

use std::collections::BTreeMap;

use hmm_core::Sequence;
use htm::{LeafId, Task};
use labels::BayesFloor;
use obsgen::{Deviations, Duration, FOREIGN_PROBABILITY, FrameKind, IDLE_PROBABILITY, ObsConfig, Signatures, seed};

/// What one frame of an outcome emits: a leaf's signature, or the idle or
/// the foreign row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Emit {
    Leaf(LeafId),
    Idle,
    Noise,
}

/// One outcome: its probability, and its frames after the start row as
/// (emission, kind, labels: index of the step in the order done, if any).
type Outcome = (f64, Vec<(Emit, FrameKind, Option<usize>)>, Vec<LeafId>);

/// An action before its duration is drawn.
type Action = (Emit, FrameKind, Option<usize>);

/// What a trajectory shows, frame by frame (its emissions and kinds).
type Pattern = Vec<(Emit, FrameKind)>;

/// Every outcome of the documented process, by enumeration: the tree's
/// trajectories, each step's deviation (at most one: none, pause, repeat,
/// skip, foreign, or a swap with the next step, which uses that step up; a
/// swap at the last step is none), then every action's duration.
fn outcomes(task: &Task, dev: &Deviations, d: &Duration, longest: usize) -> Vec<Outcome> {
    let mut out = Vec::new();
    for (leaves, p_tree) in task.enumerate(1000).unwrap() {
        // (probability, actions, order done)
        let mut partial: Vec<(f64, Vec<Action>, Vec<LeafId>, usize)> = vec![(p_tree, vec![], vec![], 0)];
        let mut done = Vec::new();
        while let Some((p, acts, order, i)) = partial.pop() {
            if i == leaves.len() {
                done.push((p, acts, order));
                continue;
            }
            let l = leaves[i];
            let k = order.len();
            let step = (Emit::Leaf(l), FrameKind::Step, Some(k));
            let with = |extra: &[Action], used: usize, order_add: &[LeafId]| {
                let mut a = acts.clone();
                a.extend_from_slice(extra);
                let mut o = order.clone();
                o.extend_from_slice(order_add);
                (a, o, i + used)
            };
            let last = i + 1 == leaves.len();
            let none = 1.0 - dev.total() + if last { dev.swap } else { 0.0 };
            let mut push = |q: f64, (a, o, j): (Vec<Action>, Vec<LeafId>, usize)| {
                if q > 0.0 {
                    partial.push((p * q, a, o, j));
                }
            };
            push(none, with(&[step], 1, &[l]));
            push(dev.pause, with(&[step, (Emit::Idle, FrameKind::Pause, None)], 1, &[l]));
            push(dev.repeat, with(&[step, (Emit::Leaf(l), FrameKind::Repeat, Some(k))], 1, &[l]));
            push(dev.foreign, with(&[step, (Emit::Noise, FrameKind::Foreign, None)], 1, &[l]));
            push(dev.skip, with(&[], 1, &[l]));
            if !last {
                let n = leaves[i + 1];
                let pair =
                    [(Emit::Leaf(n), FrameKind::Swapped, Some(k)), (Emit::Leaf(l), FrameKind::Swapped, Some(k + 1))];
                push(dev.swap, with(&pair, 2, &[n, l]));
            }
        }
        for (p, acts, order) in done {
            // Every duration of every action.
            let mut frames: Vec<(f64, Vec<Action>)> = vec![(p, vec![])];
            for a in &acts {
                let mut next = Vec::new();
                for (q, f) in &frames {
                    for len in 1..=longest {
                        let pd = d.probability(len);
                        if pd > 0.0 {
                            let mut g = f.clone();
                            g.extend(std::iter::repeat_n(*a, len));
                            next.push((q * pd, g));
                        }
                    }
                }
                frames = next;
            }
            out.extend(frames.into_iter().map(|(q, f)| (q, f, order.clone())));
        }
    }
    out
}

fn tiny() -> Task {
    Task::from_toml(
        "root = \"r\"\nname = \"tiny\"\n[leaves.a]\nbehaviours = [\"x\"]\n[leaves.b]\nbehaviours = [\"y\"]\n\
         [leaves.c]\nbehaviours = [\"x\", \"y\"]\n[behaviours.first]\nfirst_of = [\"b\", \"c\"]\n\
         [behaviours.end]\nlast_leaf = true\n[nodes.r]\nsequential = [\"a\", \"bc\"]\n[nodes.bc]\nparallel = [\"b\", \"c\"]\n",
        "tiny.toml",
    )
    .unwrap()
}

/// The floor's delayed predictions equal the enumeration's for every
/// deviation kind alone and all together, with one frame per action and
/// with 1 to 2 frames, on frames simulated with the same settings.
#[test]
fn the_deviation_floor_is_exact() {
    let task = tiny();
    let behaviours = task.behaviours();
    let sigs = Signatures::for_task(&task, 3, &mut seed::rng(5)).unwrap();
    let per_leaf = sigs.for_leaves(&task).unwrap();
    let row = |e: Emit| -> Vec<f64> {
        match e {
            Emit::Leaf(l) => per_leaf[l].to_vec(),
            Emit::Idle => vec![IDLE_PROBABILITY; 3],
            Emit::Noise => vec![FOREIGN_PROBABILITY; 3],
        }
    };
    let lik = |e: Emit, frame: &[u8]| -> f64 {
        row(e).iter().zip(frame).map(|(&p, &y)| if y == 1 { p } else { 1.0 - p }).product()
    };
    let all = Deviations { pause: 0.1, repeat: 0.15, skip: 0.12, foreign: 0.08, swap: 0.2 };
    let mut settings: Vec<Deviations> = obsgen::DeviationKind::ALL
        .iter()
        .map(|&k| {
            let mut d = Deviations::NONE;
            d.set(k, 0.3);
            d
        })
        .collect();
    settings.push(all);
    for (d, longest) in [(Duration::Fixed(1), 1), (Duration::Uniform { min: 1, max: 2 }, 2)] {
        for dev in &settings {
            let combos = outcomes(&task, dev, &d, longest);
            let total: f64 = combos.iter().map(|c| c.0).sum();
            assert!((total - 1.0).abs() < 1e-12, "{dev:?}: the outcomes sum to {total}");
            let obs = ObsConfig::new(3).with_duration(d).with_deviations(*dev);
            let floor = BayesFloor::new(&task, &per_leaf, &behaviours, &obs).unwrap();
            let data = obsgen::simulate_many(&task, &sigs, &obs, 8, 31).unwrap();
            for traj in &data {
                let s = Sequence::new(3, traj.frames.clone()).unwrap();
                for delay in [0, 1, 2] {
                    let pred = floor.predict(&s, delay).unwrap();
                    assert_eq!(pred.len(), s.len().saturating_sub(delay));
                    for (r, got) in pred.iter().enumerate() {
                        let target = r + delay;
                        let (mut want, mut z) = (vec![0.0; behaviours.len()], 0.0);
                        for (p, frames, order) in &combos {
                            // Frame t of the sequence is frames[t - 1] (the start row first).
                            if frames.len() < target {
                                continue;
                            }
                            let w: f64 = p * (1..=r).map(|t| lik(frames[t - 1].0, s.frame(t))).product::<f64>();
                            z += w;
                            if target >= 1
                                && let Some(k) = frames[target - 1].2
                            {
                                let due = &task.behaviours_along(order)[k];
                                for (u, b) in behaviours.iter().enumerate() {
                                    if due.contains(&b.as_str()) {
                                        want[u] += w;
                                    }
                                }
                            }
                        }
                        for u in 0..want.len() {
                            let expect = if z > 0.0 { want[u] / z } else { 0.0 };
                            assert!(
                                (got[u] - expect).abs() < 1e-9,
                                "{d:?} {dev:?}, delay {delay}, row {r}, {}: {} vs {expect}",
                                behaviours[u],
                                got[u]
                            );
                        }
                    }
                }
            }
        }
    }
}

/// The simulator draws what the documentation says: over 40,000
/// trajectories, the frequency of every pattern of frame kinds and
/// emissions is within 5 standard errors of the enumeration's probability,
/// and its labels are those of an outcome with that pattern (one pattern
/// can have several: a skipped step is unseen, yet it is done).
#[test]
fn the_simulator_follows_the_documented_process() {
    let task = tiny();
    let behaviours = task.behaviours();
    let sigs = Signatures::for_task(&task, 2, &mut seed::rng(6)).unwrap();
    let dev = Deviations { pause: 0.1, repeat: 0.15, skip: 0.12, foreign: 0.08, swap: 0.2 };
    let d = Duration::Uniform { min: 1, max: 2 };
    let mut expect: BTreeMap<Pattern, f64> = BTreeMap::new();
    let mut labels_of: BTreeMap<Pattern, Vec<Vec<Vec<bool>>>> = BTreeMap::new();
    for (p, frames, order) in outcomes(&task, &dev, &d, 2) {
        let key: Pattern = frames.iter().map(|&(e, k, _)| (e, k)).collect();
        *expect.entry(key.clone()).or_default() += p;
        let due = task.behaviours_along(&order);
        let rows: Vec<Vec<bool>> = frames
            .iter()
            .map(|&(_, _, k)| behaviours.iter().map(|b| k.is_some_and(|k| due[k].contains(&b.as_str()))).collect())
            .collect();
        labels_of.entry(key).or_default().push(rows);
    }
    let n = 40_000;
    let obs = ObsConfig::new(2).with_duration(d).with_deviations(dev);
    let data = obsgen::simulate_many(&task, &sigs, &obs, n, 77).unwrap();
    let mut seen: BTreeMap<Pattern, usize> = BTreeMap::new();
    for t in &data {
        assert_eq!(t.frame_kind[0], FrameKind::Start);
        let key: Pattern = (1..t.n_frames())
            .map(|i| {
                let e = match (t.frame_kind[i], t.frame_leaf[i]) {
                    (FrameKind::Pause, None) => Emit::Idle,
                    (FrameKind::Foreign, None) => Emit::Noise,
                    (_, Some(l)) => Emit::Leaf(l),
                    other => panic!("frame {i}: {other:?}"),
                };
                (e, t.frame_kind[i])
            })
            .collect();
        let labels = t.labels(&task, &behaviours);
        let want = labels_of.get(&key).unwrap_or_else(|| panic!("a pattern the process cannot make: {key:?}"));
        assert!(want.iter().any(|w| w.as_slice() == &labels[1..]), "{key:?}: labels {labels:?}");
        assert!(labels[0].iter().all(|&b| !b));
        *seen.entry(key).or_default() += 1;
    }
    // Each pattern expected at least 10 times, within 5 standard errors;
    // the rarer ones (where that test does not hold) as one pooled pattern.
    let within = |got: f64, p: f64| (got - p).abs() <= 5.0 * (p * (1.0 - p) / n as f64).sqrt() + 1e-12;
    let (mut rare_p, mut rare_got, mut tested) = (0.0, 0.0, 0);
    let mut bad = Vec::new();
    for (key, &p) in &expect {
        let got = seen.get(key).copied().unwrap_or(0) as f64 / n as f64;
        if p * n as f64 >= 10.0 {
            tested += 1;
            if !within(got, p) {
                bad.push(format!("{key:?}: {got} vs {p}"));
            }
        } else {
            rare_p += p;
            rare_got += got;
        }
    }
    assert!(bad.is_empty(), "{} of {tested} patterns off:\n{}", bad.len(), bad.join("\n"));
    assert!(tested > 100, "{tested}");
    assert!(within(rare_got, rare_p), "the rare patterns: {rare_got} vs {rare_p}");
}

/// Deviations at rate 0 are the strict floor, to the bit, and a floor
/// whose rates are all zero but one still predicts like the strict floor
/// when that one cannot happen in the sequence seen (a swap rate on a task
/// of one leaf).
#[test]
fn zero_rates_are_the_strict_floor() {
    let task = tiny();
    let behaviours = task.behaviours();
    let sigs = Signatures::for_task(&task, 3, &mut seed::rng(8)).unwrap();
    let per_leaf = sigs.for_leaves(&task).unwrap();
    let strict = BayesFloor::new(&task, &per_leaf, &behaviours, &ObsConfig::new(3)).unwrap();
    let same =
        BayesFloor::new(&task, &per_leaf, &behaviours, &ObsConfig::new(3).with_deviations(Deviations::NONE)).unwrap();
    let data = obsgen::simulate_many(&task, &sigs, &ObsConfig::new(3), 5, 2).unwrap();
    for t in &data {
        let s = Sequence::new(3, t.frames.clone()).unwrap();
        assert_eq!(strict.predict(&s, 1).unwrap(), same.predict(&s, 1).unwrap());
    }
    let one = Task::from_toml("root = \"a\"\n[leaves.a]\nbehaviours = [\"x\"]\n", "one.toml").unwrap();
    let sig = [0.3, 0.6, 0.9];
    let a = BayesFloor::new(&one, &[&sig], &one.behaviours(), &ObsConfig::new(3)).unwrap();
    let swapping = ObsConfig::new(3).with_deviations(Deviations { swap: 0.4, ..Deviations::NONE });
    let b = BayesFloor::new(&one, &[&sig], &one.behaviours(), &swapping).unwrap();
    let s = Sequence::from_rows(&[[0u8, 0, 0], [1, 0, 1]]).unwrap();
    let (pa, pb) = (a.predict(&s, 0).unwrap(), b.predict(&s, 0).unwrap());
    for (x, y) in pa.iter().flatten().zip(pb.iter().flatten()) {
        assert!((x - y).abs() < 1e-15);
    }
}

/// Bad rates are a typed error naming them.
#[test]
fn bad_rates_are_refused() {
    let task = tiny();
    let sigs = Signatures::for_task(&task, 3, &mut seed::rng(8)).unwrap();
    let per_leaf = sigs.for_leaves(&task).unwrap();
    let obs = ObsConfig::new(3).with_deviations(Deviations { pause: 0.7, skip: 0.6, ..Deviations::NONE });
    let e = BayesFloor::new(&task, &per_leaf, &task.behaviours(), &obs).unwrap_err();
    assert!(e.to_string().contains("add up to"), "{e}");
}
