//! `htm::induce` against the trees that made the logs: the induced task
//! allows exactly the true trajectories, each with its true probability,
//! on hand-picked trees and on random ones (fixed-seed proptest), from logs
//! in which every trajectory appears as often as its probability says.

use std::collections::BTreeMap;

use htm::{Task, induce};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed, TestRunner};

/// Every trajectory of `task` by name with its probability.
fn law(task: &Task) -> BTreeMap<Vec<String>, f64> {
    task.enumerate(100_000)
        .unwrap()
        .into_iter()
        .map(|(t, p)| (t.iter().map(|&l| task.leaves()[l].name.clone()).collect(), p))
        .collect()
}

/// A log holding each trajectory `count` times, `count = p * scale`.
fn log(task: &Task, scale: f64) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    for (t, p) in law(task) {
        let n = (p * scale).round() as usize;
        assert!((p * scale - n as f64).abs() < 1e-6, "scale {scale} does not make {p} whole");
        out.extend(std::iter::repeat_n(t, n));
    }
    out
}

fn same_law(truth: &Task, induced: &Task) {
    let (a, b) = (law(truth), law(induced));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>(), "trajectory sets differ");
    for (t, p) in &a {
        assert!((p - b[t]).abs() < 1e-9, "{t:?}: {p} vs {}", b[t]);
    }
}

fn check(toml: &str, scale: f64) {
    let truth = Task::from_toml(toml, "truth.toml").unwrap();
    let got = induce("induced", &log(&truth, scale)).unwrap();
    same_law(&truth, &got.task);
    // The file reads back to the same task.
    let again = Task::from_toml(&got.toml, "again.toml").unwrap();
    same_law(&truth, &again);
}

#[test]
fn hand_picked_trees_are_recovered() {
    let leaves = |names: &[&str]| names.iter().map(|n| format!("[leaves.{n}]\n")).collect::<String>();
    let abcd = leaves(&["a", "b", "c", "d"]);
    for (nodes, scale) in [
        // Blocks nested in a Parallel stay blocks: 4 orders, not 6.
        ("root = \"p\"\n[nodes.p]\nparallel = [\"q\", \"c\"]\n[nodes.q]\nparallel = [\"a\", \"b\"]\n", 4.0),
        ("root = \"p\"\n[nodes.p]\nparallel = [\"a\", \"b\", \"c\"]\n", 6.0),
        (
            "root = \"p\"\n[nodes.p]\nparallel = [\"x\", \"y\"]\n[nodes.x]\nalternative = [\"a\", \"b\"]\n\
             weights = [1.0, 3.0]\n[nodes.y]\nalternative = [\"c\", \"d\"]\n",
            16.0,
        ),
        (
            "root = \"s\"\n[nodes.s]\nsequential = [\"x\", \"c\", \"y\"]\n[nodes.x]\nalternative = [\"a\", \"b\"]\n\
             [nodes.y]\nparallel = [\"d\"]\n",
            2.0,
        ),
        (
            "root = \"p\"\n[nodes.p]\nparallel = [\"s\", \"t\"]\n[nodes.s]\nsequential = [\"a\", \"b\"]\n[nodes.t]\nsequential = [\"c\", \"d\"]\n",
            2.0,
        ),
    ] {
        let used: String =
            abcd.lines().filter(|l| nodes.contains(&format!("\"{}\"", &l[8..9]))).map(|l| format!("{l}\n")).collect();
        let (root, rest) = nodes.split_once('\n').unwrap();
        check(&format!("{root}\n{used}{rest}"), scale);
    }
}

#[test]
fn the_chair_and_the_bookshelf_are_recovered() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    for (file, scale) in [("chair.toml", 576.0), ("chair_transfer.toml", 576.0), ("bookshelf.toml", 96.0)] {
        let text = std::fs::read_to_string(dir.join(file)).unwrap();
        let truth =
            htm::load(&text, file, |inc, _| Ok((std::fs::read_to_string(dir.join(inc)).unwrap(), inc.to_owned())))
                .unwrap();
        let got = induce("induced", &log(&truth, scale)).unwrap();
        same_law(&truth, &got.task);
    }
}

/// A random tree: nodes of 2 or 3 children, depth at most 3, alternative
/// weights 1 or 2; returns the TOML and the scale that makes every
/// trajectory's count whole.
fn tree() -> impl Strategy<Value = (String, f64)> {
    // A shape code per node, drawn up front: (kind 0..3, children 2..4, weights).
    prop::collection::vec((0u8..4, 2usize..4, prop::collection::vec(1u8..3, 3)), 12).prop_map(|codes| {
        struct B {
            toml: String,
            leaves: usize,
            nodes: usize,
            scale: f64,
            codes: Vec<(u8, usize, Vec<u8>)>,
            at: usize,
        }
        fn node(b: &mut B, depth: usize) -> String {
            let code = b.codes.get(b.at).cloned();
            b.at += 1;
            let leaf = |b: &mut B| {
                b.leaves += 1;
                let name = format!("l{}", b.leaves);
                b.toml += &format!("[leaves.{name}]\n");
                name
            };
            let Some((kind, n, w)) = code else { return leaf(b) };
            if depth >= 3 || kind == 3 || b.leaves >= 6 {
                return leaf(b);
            }
            b.nodes += 1;
            let me = format!("n{}", b.nodes);
            let kids: Vec<String> = (0..n).map(|_| node(b, depth + 1)).collect();
            let quoted: Vec<String> = kids.iter().map(|k| format!("{k:?}")).collect();
            let kind_name = ["sequential", "parallel", "alternative"][kind as usize];
            b.toml += &format!("[nodes.{me}]\n{kind_name} = [{}]\n", quoted.join(", "));
            match kind {
                1 => b.scale *= (1..=n).product::<usize>() as f64,
                2 => {
                    let w: Vec<f64> = w.iter().take(n).map(|&x| f64::from(x)).collect();
                    b.scale *= w.iter().sum::<f64>();
                    let text: Vec<String> = w.iter().map(|x| format!("{x:?}")).collect();
                    b.toml += &format!("weights = [{}]\n", text.join(", "));
                }
                _ => {}
            }
            me
        }
        let mut b = B { toml: String::new(), leaves: 0, nodes: 0, scale: 1.0, codes, at: 0 };
        let root = node(&mut b, 0);
        (format!("root = {root:?}\n{}", b.toml), b.scale)
    })
}

#[test]
fn random_trees_are_recovered_from_complete_logs() {
    let mut runner = TestRunner::new(Config {
        cases: 500,
        rng_seed: RngSeed::Fixed(0x7ee),
        failure_persistence: None,
        ..Config::default()
    });
    runner
        .run(&tree(), |(toml, scale)| {
            let truth = Task::from_toml(&toml, "random.toml").unwrap();
            if truth.n_leaves() < 2 {
                return Ok(());
            }
            let got = induce("induced", &log(&truth, scale)).unwrap();
            let (a, b) = (law(&truth), law(&got.task));
            prop_assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>(), "{}\n{}", toml, got.toml);
            for (t, p) in &a {
                prop_assert!((p - b[t]).abs() < 1e-9, "{:?}: {} vs {}\n{}\n{}", t, p, b[t], toml, got.toml);
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn bad_logs_are_refused_and_deviating_ones_still_give_a_task() {
    assert!(induce::<&str>("x", &[]).is_err());
    assert!(induce("x", &[Vec::<&str>::new()]).is_err());
    for bad in ["a b", "", "a.b"] {
        let e = induce("x", &[vec![bad, "c"]]).unwrap_err();
        assert!(matches!(&e, htm::HtmError::Induce(m) if m.contains("not a bare TOML key")), "{bad:?}: {e}");
    }
    // Letters, digits, `_` and `-` are bare keys.
    let ok = induce("x", &[vec!["leg-1", "seat_2"], vec!["leg-1", "seat_2"]]).unwrap();
    assert_eq!(ok.task.probability_of_names(&["leg-1", "seat_2"]).unwrap(), 1.0);
    // A repeated step counts once; a swapped pair against the log's order
    // makes the pair parallel; the task still loads.
    let got = induce("x", &[vec!["a", "b", "c"], vec!["a", "b", "b", "c"], vec!["b", "a", "c"]]).unwrap();
    assert_eq!(got.task.probability_of_names(&["a", "b", "c"]).unwrap(), 0.5);
    assert_eq!(got.task.probability_of_names(&["b", "a", "c"]).unwrap(), 0.5);
    // Rotations of three leaves: the three in parallel explain them.
    let turns = induce("x", &[vec!["a", "b", "c"], vec!["c", "a", "b"], vec!["b", "c", "a"]]).unwrap();
    assert_eq!(turns.task.trajectory_count(), 6u32.into());
    // No tree of these nodes gives exactly these (a always before c, b
    // between them or not): the leaves by mean position, a, b, c.
    // (The first trajectory is not in that order, so the leaves' order of
    // first appearance is not the answer.)
    let odd = induce("x", &[vec!["b", "a", "c"], vec!["a", "b", "c"], vec!["a", "c", "b"]]).unwrap();
    assert_eq!(odd.task.trajectory_count(), 1u32.into());
    assert_eq!(odd.task.probability_of_names(&["a", "b", "c"]).unwrap(), 1.0);
}

/// With 5 % of the chair's trajectories deviating (a step skipped, repeated
/// or swapped with its neighbour, in turn), `induce` no longer finds the
/// chair but `induce_with(noise = 0.1)` does; a noise outside [0, 0.5) is
/// refused.
#[test]
fn deviating_trajectories_are_taken_for_noise() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    let text = std::fs::read_to_string(dir.join("chair.toml")).unwrap();
    let truth =
        htm::load(&text, "chair.toml", |inc, _| Ok((std::fs::read_to_string(dir.join(inc)).unwrap(), inc.to_owned())))
            .unwrap();
    let mut log = log(&truth, 576.0 * 2.0);
    let n = log.len();
    for (k, t) in log.iter_mut().enumerate().filter(|(i, _)| i % 20 == 7) {
        let i = k % (t.len() - 1);
        match k % 3 {
            0 => {
                t.remove(i);
            }
            1 => {
                let l = t[i].clone();
                t.insert(i + 1, l);
            }
            _ => t.swap(i, i + 1),
        }
    }
    assert_eq!(n, 1152);
    let plain = induce("chair", &log).unwrap();
    assert!(law(&plain.task).len() != law(&truth).len() || plain.task.trajectory_count() != truth.trajectory_count());
    let robust = htm::induce_with("chair", &log, 0.1).unwrap();
    let (a, b) = (law(&truth), law(&robust.task));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (t, p) in &a {
        assert!((p - b[t]).abs() < 0.2 * p, "{t:?}: {p} vs {}", b[t]);
    }
    assert!(htm::induce_with("x", &[vec!["a"]], 0.5).is_err());
}

/// Each kind of deviation in a small log, against `noise`: a trajectory
/// that mixes two alternatives, a pair swapped across a sequence, a skipped
/// step, and a repeated step with a swap (a repeat alone counts once) are
/// each taken for noise at 0.1; and the
/// thresholds are strict ("more than the fraction"): a pair seen reversed in
/// exactly a quarter of its trajectories, or together in exactly a quarter,
/// is noise at 0.25.
#[test]
fn each_kind_of_deviation_is_noise_and_thresholds_are_strict() {
    let truth = Task::from_toml(
        "root = \"s\"\n[leaves.a]\n[leaves.b]\n[leaves.c]\n[leaves.d]\n[leaves.e]\n[nodes.s]\n\
         sequential = [\"x\", \"p\", \"e\"]\n[nodes.x]\nalternative = [\"a\", \"b\"]\n[nodes.p]\nparallel = [\"c\", \"d\"]\n",
        "small.toml",
    )
    .unwrap();
    let clean = log(&truth, 80.0);
    // (A skipped step inside a parallel block leaves the block's law as it
    // was, so it alone does not show without the noise setting.)
    for (noisy, shows) in [
        (["a", "b", "c", "d", "e"], true),
        (["c", "a", "d", "e", "e"], true),
        (["a", "c", "e", "e", "e"], false),
        (["a", "c", "c", "e", "d"], true),
    ] {
        let mut l = clean.clone();
        let t: Vec<String> = noisy.iter().map(|s| (*s).to_owned()).collect();
        l.extend(std::iter::repeat_n(t, 3));
        let got = htm::induce_with("x", &l, 0.1).unwrap();
        let (a, b) = (law(&truth), law(&got.task));
        assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>(), "{noisy:?}\n{}", got.toml);
        // Without the noise setting, the deviation shows in the tree.
        let plain = induce("x", &l).unwrap();
        assert_eq!(law(&plain.task).keys().ne(a.keys()), shows, "{noisy:?}\n{}", plain.toml);
    }
    // Reversed in exactly a quarter: a fixed order at 0.25, both at 0.2.
    let l = vec![vec!["x", "y"], vec!["x", "y"], vec!["x", "y"], vec!["y", "x"]];
    assert_eq!(htm::induce_with("x", &l, 0.25).unwrap().task.trajectory_count(), 1u32.into());
    assert_eq!(htm::induce_with("x", &l, 0.2).unwrap().task.trajectory_count(), 2u32.into());
    // Together in exactly a quarter of the trajectories of each: apart
    // (an alternative) at 0.25, together at 0.2.
    let l = vec![vec!["x"], vec!["x"], vec!["x"], vec!["x", "y"], vec!["y"], vec!["y"], vec!["y"]];
    let at = |noise: f64| {
        let t = htm::induce_with("x", &l, noise).unwrap().task;
        (t.probability_of_names(&["x"]).unwrap(), t.trajectory_count())
    };
    assert_eq!(at(0.25), (0.5, 2u32.into()));
    assert_ne!(at(0.2).0, 0.5);
}
