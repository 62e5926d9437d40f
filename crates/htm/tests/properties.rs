//! Properties over random task trees, and fixed values for the paper's chair.
#![allow(clippy::needless_range_loop)]

use std::collections::HashMap;
use std::fmt::Write as _;

use htm::{BigUint, HtmError, LeafId, Task};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn config(cases: u32) -> Config {
    Config { cases, rng_seed: RngSeed::Fixed(0x7a5c), failure_persistence: None, ..Config::default() }
}

#[derive(Debug, Clone)]
enum Tree {
    Leaf,
    Seq(Vec<Tree>),
    Par(Vec<Tree>),
    Alt(Vec<(Tree, f64)>),
}

fn tree() -> impl Strategy<Value = Tree> {
    Just(Tree::Leaf).prop_recursive(3, 12, 3, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 1..=3).prop_map(Tree::Seq),
            prop::collection::vec(inner.clone(), 1..=3).prop_map(Tree::Par),
            prop::collection::vec((inner, 0.2f64..3.0), 1..=3).prop_map(Tree::Alt),
        ]
    })
}

/// Writes the tree as a task file; returns the text.
fn to_toml(t: &Tree) -> String {
    let mut leaves = String::new();
    let mut nodes = String::new();
    let mut counter = 0;
    fn rec(t: &Tree, leaves: &mut String, nodes: &mut String, counter: &mut usize) -> String {
        let id = *counter;
        *counter += 1;
        match t {
            Tree::Leaf => {
                let _ = writeln!(leaves, "[leaves.l{id}]\nbehaviours = [\"b{}\"]", id % 3);
                format!("l{id}")
            }
            Tree::Seq(c) | Tree::Par(c) => {
                let names: Vec<String> = c.iter().map(|x| format!("\"{}\"", rec(x, leaves, nodes, counter))).collect();
                let kind = if matches!(t, Tree::Seq(_)) { "sequential" } else { "parallel" };
                let _ = writeln!(nodes, "[nodes.n{id}]\n{kind} = [{}]", names.join(", "));
                format!("n{id}")
            }
            Tree::Alt(c) => {
                let names: Vec<String> =
                    c.iter().map(|(x, _)| format!("\"{}\"", rec(x, leaves, nodes, counter))).collect();
                let ws: Vec<String> = c.iter().map(|(_, w)| format!("{w}")).collect();
                let _ = writeln!(
                    nodes,
                    "[nodes.n{id}]\nalternative = [{}]\nweights = [{}]",
                    names.join(", "),
                    ws.join(", ")
                );
                format!("n{id}")
            }
        }
    }
    let root = rec(t, &mut leaves, &mut nodes, &mut counter);
    format!("root = \"{root}\"\n{leaves}{nodes}")
}

fn tasks_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks")
}

fn load(name: &str) -> Task {
    let dir = tasks_dir();
    let text = std::fs::read_to_string(dir.join(name)).unwrap();
    htm::load(&text, name, |inc, _| Ok((std::fs::read_to_string(dir.join(inc)).unwrap(), inc.to_owned()))).unwrap()
}

/// Pearson chi-square of observed counts against expected probabilities.
fn chi_square(counts: &HashMap<Vec<LeafId>, usize>, expected: &[(Vec<LeafId>, f64)], n: usize) -> f64 {
    expected
        .iter()
        .map(|(seq, p)| {
            let e = p * n as f64;
            let o = *counts.get(seq).unwrap_or(&0) as f64;
            (o - e).powi(2) / e
        })
        .sum()
}

/// A generous upper bound of the chi-square quantile at p = 0.001
/// (Wilson-Hilferty), so that a correct sampler essentially never fails.
fn chi_square_limit(df: f64) -> f64 {
    let z = 3.09;
    df * (1.0 - 2.0 / (9.0 * df) + z * (2.0 / (9.0 * df)).sqrt()).powi(3) + 10.0
}

proptest! {
    #![proptest_config(config(200))]

    #[test]
    fn count_and_probabilities_match_enumeration(t in tree()) {
        let task = Task::from_toml(&to_toml(&t), "random.toml").unwrap();
        let all = task.enumerate(100_000).unwrap();
        prop_assert_eq!(task.trajectory_count(), BigUint::from(all.len()));
        let total: f64 = all.iter().map(|(_, p)| p).sum();
        prop_assert!((total - 1.0).abs() < 1e-9);
        let mut seen = std::collections::HashSet::new();
        for (seq, p) in &all {
            prop_assert!(seen.insert(seq.clone()), "duplicate trajectory");
            prop_assert!((task.probability(seq) - p).abs() < 1e-12);
        }
        // Something the task cannot produce.
        if let Some((seq, _)) = all.first() {
            let mut twice = seq.clone();
            twice.push(seq[0]);
            prop_assert_eq!(task.probability(&twice), 0.0);
            prop_assert_eq!(task.probability(&seq[1..]), if seq.len() == 1 { 0.0 } else { task.probability(&seq[1..]) });
        }
    }

    #[test]
    fn next_leaf_distribution_agrees_with_enumeration(t in tree()) {
        let task = Task::from_toml(&to_toml(&t), "random.toml").unwrap();
        let all = task.enumerate(100_000).unwrap();
        for (seq, _) in all.iter().take(30) {
            for cut in 0..=seq.len() {
                let prefix = &seq[..cut];
                let mass: f64 = all.iter().filter(|(s, _)| s.starts_with(prefix)).map(|(_, p)| p).sum();
                let dist = task.next_leaf_distribution(prefix).unwrap();
                if cut == seq.len() {
                    prop_assert!(dist.is_empty());
                    continue;
                }
                let sum: f64 = dist.iter().map(|(_, p)| p).sum();
                prop_assert!((sum - 1.0).abs() < 1e-12);
                for &(l, p) in &dist {
                    let mut ext = prefix.to_vec();
                    ext.push(l);
                    let m: f64 = all.iter().filter(|(s, _)| s.starts_with(&ext)).map(|(_, p)| p).sum();
                    prop_assert!((p - m / mass).abs() < 1e-9, "{} vs {}", p, m / mass);
                }
            }
        }
    }

    #[test]
    fn samples_are_possible_and_match_probabilities(t in tree(), seed in 0u64..1_000_000) {
        let task = Task::from_toml(&to_toml(&t), "random.toml").unwrap();
        let all = task.enumerate(100_000).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = 4000;
        let mut counts = HashMap::new();
        for _ in 0..n {
            let s = task.sample(&mut rng);
            prop_assert!(task.probability(&s) > 0.0);
            *counts.entry(s).or_insert(0usize) += 1;
        }
        // Chi-square only where every cell expects at least 5.
        if all.len() > 1 && all.iter().all(|(_, p)| p * n as f64 >= 5.0) {
            let chi = chi_square(&counts, &all, n);
            prop_assert!(chi < chi_square_limit((all.len() - 1) as f64), "chi-square {chi} with {} cells", all.len());
        }
    }

    #[test]
    fn execution_chain_is_stochastic(t in tree()) {
        let task = Task::from_toml(&to_toml(&t), "random.toml").unwrap();
        let chain = task.execution_chain(100_000).unwrap();
        for (i, edges) in chain.next.iter().enumerate() {
            if edges.is_empty() {
                prop_assert!(task.is_complete(&chain.states[i]));
            } else {
                let s: f64 = edges.iter().map(|e| e.probability).sum();
                prop_assert!((s - 1.0).abs() < 1e-12);
            }
        }
    }
}

#[test]
fn chair_has_48_equally_likely_trajectories() {
    for name in ["chair.toml", "chair_transfer.toml"] {
        let task = load(name);
        assert_eq!(task.n_leaves(), 12);
        assert_eq!(task.trajectory_count(), BigUint::from(48u32));
        let all = task.enumerate(1000).unwrap();
        assert_eq!(all.len(), 48);
        for (seq, p) in &all {
            assert_eq!(seq.len(), 12);
            assert!((p - 1.0 / 48.0).abs() < 1e-15);
            assert!((task.probability(seq) - 1.0 / 48.0).abs() < 1e-15);
        }
        let labels: usize = task.leaves().iter().map(|l| l.behaviours.len()).sum();
        assert_eq!(labels, 8);
    }
    let chair = load("chair.toml");
    let transfer = load("chair_transfer.toml");
    let names = |t: &Task| {
        let mut v: Vec<String> = t.leaves().iter().map(|l| l.name.clone()).collect();
        v.sort();
        v
    };
    assert_eq!(names(&chair), names(&transfer));
    // Legs first in one, top first in the other.
    let first = |t: &Task| {
        t.next_leaves(&t.initial_state()).iter().map(|&(l, _)| t.leaves()[l].name.clone()).collect::<Vec<_>>()
    };
    assert_eq!(first(&chair), ["gather_leg_1", "gather_leg_2", "gather_leg_3", "gather_leg_4"]);
    let mut tf = first(&transfer);
    tf.sort();
    assert_eq!(tf, ["gather_back", "gather_seat"]);
}

#[test]
fn chair_sampling_passes_chi_square() {
    let task = load("chair.toml");
    let all = task.enumerate(1000).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2018);
    let n = 48_000;
    let mut counts = HashMap::new();
    for _ in 0..n {
        *counts.entry(task.sample(&mut rng)).or_insert(0usize) += 1;
    }
    let chi = chi_square(&counts, &all, n);
    assert!(chi < chi_square_limit(47.0), "chi-square {chi}");
}

#[test]
fn bookshelf_has_nested_choices() {
    let task = load("bookshelf.toml");
    // frame 2! x shelves (1 x 2! + 2) x finish 2! x door 2 = 2 * 4 * 4 = 32.
    assert_eq!(task.trajectory_count(), BigUint::from(32u32));
    let all = task.enumerate(1000).unwrap();
    let total: f64 = all.iter().map(|(_, p)| p).sum();
    assert!((total - 1.0).abs() < 1e-12);
    let lengths: std::collections::BTreeSet<usize> = all.iter().map(|(s, _)| s.len()).collect();
    assert_eq!(lengths.into_iter().collect::<Vec<_>>(), vec![10]);
    assert!(task.leaves().iter().any(|l| l.behaviours.len() > 1));
}

#[test]
fn counts_are_exact_beyond_machine_integers() {
    let mut text = String::from("root = \"p\"\n[nodes.p]\nparallel = [");
    text.push_str(&(0..25).map(|i| format!("\"l{i}\"")).collect::<Vec<_>>().join(", "));
    text.push_str("]\n");
    for i in 0..25 {
        let _ = writeln!(text, "[leaves.l{i}]");
    }
    let task = Task::from_toml(&text, "big.toml").unwrap();
    assert_eq!(task.trajectory_count().to_string(), "15511210043330985984000000");
    assert!(matches!(task.enumerate(1_000_000), Err(HtmError::TooManyTrajectories { .. })));
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let s = task.sample(&mut rng);
    let p = task.probability(&s);
    assert!((p * 15511210043330985984000000.0 - 1.0).abs() < 1e-9);
}

#[test]
fn bad_files_name_the_problem_and_the_place() {
    let err = |t: &str| Task::from_toml(t, "bad.toml").unwrap_err();
    let e = err("root = \"a\"\n[leaves.a]\nbehaviours = [1]\n");
    assert!(matches!(&e, HtmError::Parse { loc, .. } if loc.line == 3), "{e}");
    let e = err("root = \"a\"\n[leaves.a\n");
    assert!(matches!(&e, HtmError::Parse { loc, .. } if loc.line == 2), "{e}");
    let e = err("root = \"s\"\n[leaves.a]\n[nodes.s]\nsequential = [\"a\", \"b\"]\n");
    assert!(
        matches!(&e, HtmError::UnknownReference { name, loc } if name == "b" && loc.line == 4 && loc.col == 20),
        "{e}"
    );
    assert_eq!(e.to_string(), "bad.toml:4:20: `b` is not a defined leaf or node");
    let e = err("root = \"s\"\n[leaves.s]\n[nodes.s]\nsequential = [\"s\"]\n");
    assert!(matches!(e, HtmError::DuplicateName { .. }), "{e}");
    let e = err("root = \"s\"\n[nodes.s]\nparallel = []\n");
    assert!(matches!(e, HtmError::EmptyCombination { .. }), "{e}");
    let e = err("root = \"s\"\n[leaves.a]\n[leaves.b]\n[nodes.s]\nalternative = [\"a\", \"b\"]\nweights = [1, -2]\n");
    assert!(matches!(e, HtmError::BadWeight { index: 1, .. }), "{e}");
    let e = err("root = \"s\"\n[leaves.a]\n[nodes.s]\nalternative = [\"a\"]\nweights = [1, 2]\n");
    assert!(matches!(e, HtmError::BadNode { .. }), "{e}");
    let e = err("root = \"s\"\n[leaves.a]\n[nodes.s]\nsequential = [\"a\", \"a\"]\n");
    assert!(matches!(e, HtmError::UsedTwice { .. }), "{e}");
    let e = err("root = \"s\"\n[nodes.s]\nsequential = [\"t\"]\n[nodes.t]\nparallel = [\"s\"]\n");
    assert!(matches!(e, HtmError::Cycle { .. }), "{e}");
    let e = err("root = \"s\"\n[leaves.a]\n[nodes.s]\nsequential = [\"a\"]\nparallel = [\"a\"]\n");
    assert!(matches!(e, HtmError::BadNode { .. }), "{e}");
    let e = err("[leaves.a]\n");
    assert!(matches!(e, HtmError::Root { .. }), "{e}");
    let e = err("root = \"a\"\n[leaves.a]\nsignature = [0.5, 1.5]\n");
    assert!(matches!(e, HtmError::BadSignature { .. }), "{e}");
    let e = err("root = \"s\"\n[leaves.a]\n[leaves.b]\n[nodes.s]\nalternative = [\"a\", \"b\"]\nweights = [1, 0]\n");
    assert!(matches!(e, HtmError::BadWeight { index: 1, .. }), "a zero weight: {e}");
    let two = "root = \"s\"\n[leaves.a]\nsignature = [0.5]\n[leaves.b]\nsignature = [0.5, 0.5]\n[nodes.s]\nsequential = [\"a\", \"b\"]\n";
    let e = err(two);
    assert!(
        matches!(&e, HtmError::BadSignature { leaf, message, .. } if leaf == "b" && message.contains("same length (1)")),
        "{e}"
    );
    assert!(Task::from_toml(&two.replace("[0.5, 0.5]", "[0.25]"), "ok.toml").is_ok());
    let e = err("root = \"a\"\ncolour = \"red\"\n[leaves.a]\n");
    assert!(matches!(&e, HtmError::Parse { message, .. } if message.contains("colour")), "{e}");
    let task = load("chair.toml");
    let a = task.ids(&["assemble_leg_1"]).unwrap();
    assert!(matches!(task.next_leaf_distribution(&a), Err(HtmError::InvalidPrefix { position: 0, .. })));
    assert!(matches!(task.ids(&["nope"]), Err(HtmError::UnknownLeaf { .. })));
}

proptest! {
    #![proptest_config(config(200))]

    /// Every generator of the leaf symmetries maps each trajectory to one
    /// of the same probability, and the task is invariant under it; the
    /// expected length is the mean of the trajectory lengths.
    #[test]
    fn symmetries_preserve_every_trajectory(t in tree()) {
        let task = Task::from_toml(&to_toml(&t), "random.toml").unwrap();
        let Ok(all) = task.enumerate(5000) else { return Ok(()) };
        let mean: f64 = all.iter().map(|(v, p)| v.len() as f64 * p).sum();
        prop_assert!((task.expected_length() - mean).abs() < 1e-9);
        for generator in task.symmetries() {
            prop_assert!(!generator.is_empty());
            let mut map: HashMap<LeafId, LeafId> = HashMap::new();
            for &(a, b) in &generator {
                prop_assert_ne!(a, b);
                map.insert(a, b);
                map.insert(b, a);
            }
            for (traj, p) in &all {
                let swapped: Vec<LeafId> = traj.iter().map(|l| *map.get(l).unwrap_or(l)).collect();
                prop_assert!((task.probability(&swapped) - p).abs() < 1e-12);
            }
            let names: Vec<(&str, &str)> = generator
                .iter()
                .map(|&(a, b)| (task.leaves()[a].name.as_str(), task.leaves()[b].name.as_str()))
                .collect();
            prop_assert!(task.is_invariant_under(&names));
        }
    }
}

#[test]
fn chair_symmetries_and_transfer() {
    let chair = load("chair.toml");
    let gens = chair.symmetries();
    // Three exchanges generate the 4! orders of the legs, one the seat and back.
    assert_eq!(gens.len(), 4);
    let named: Vec<Vec<(String, String)>> = gens
        .iter()
        .map(|g| g.iter().map(|&(a, b)| (chair.leaves()[a].name.clone(), chair.leaves()[b].name.clone())).collect())
        .collect();
    let pair = |a: &str, b: &str| (a.to_owned(), b.to_owned());
    assert!(named.contains(&vec![pair("gather_leg_1", "gather_leg_2"), pair("assemble_leg_1", "assemble_leg_2")]));
    assert!(named.contains(&vec![pair("gather_seat", "gather_back"), pair("assemble_seat", "assemble_back")]));
    let transfer = load("chair_transfer.toml");
    assert_ne!(transfer.canonical_form(), chair.canonical_form());
    for g in &named {
        let g: Vec<(&str, &str)> = g.iter().map(|(a, b)| (a.as_str(), b.as_str())).collect();
        assert!(transfer.is_invariant_under(&g));
    }
    // A tree that puts leg 1 first breaks the exchange of legs 1 and 2.
    let text = "root = \"c\"\n".to_owned()
        + &std::fs::read_to_string(tasks_dir().join("chair_parts.toml")).unwrap()
        + "[nodes.c]\nsequential = [\"mount_leg_1\", \"rest\"]\n[nodes.rest]\nparallel = [\"mount_leg_2\", \"mount_leg_3\", \"mount_leg_4\", \"assemble_top\"]\n";
    let broken = Task::from_toml(&text, "broken.toml").unwrap();
    let legs_1_2 = [("gather_leg_1", "gather_leg_2"), ("assemble_leg_1", "assemble_leg_2")];
    assert!(!broken.is_invariant_under(&legs_1_2));
    assert!(broken.is_invariant_under(&[("gather_leg_2", "gather_leg_3"), ("assemble_leg_2", "assemble_leg_3")]));
    assert_eq!(chair.expected_length(), 12.0);
}

#[test]
fn canonical_form_ignores_the_order_of_parallel_children() {
    let a = Task::from_toml(
        "root = \"r\"\n[leaves.x]\n[leaves.y]\n[leaves.z]\n[nodes.r]\nsequential = [\"p\", \"z\"]\n[nodes.p]\nparallel = [\"x\", \"y\"]\n",
        "a.toml",
    )
    .unwrap();
    let b = Task::from_toml(
        "root = \"top\"\n[leaves.y]\n[leaves.x]\n[leaves.z]\n[nodes.top]\nsequential = [\"q\", \"z\"]\n[nodes.q]\nparallel = [\"y\", \"x\"]\n",
        "b.toml",
    )
    .unwrap();
    assert_eq!(a.canonical_form(), b.canonical_form());
    let c = Task::from_toml(
        "root = \"r\"\n[leaves.x]\n[leaves.y]\n[leaves.z]\n[nodes.r]\nsequential = [\"z\", \"p\"]\n[nodes.p]\nparallel = [\"x\", \"y\"]\n",
        "c.toml",
    )
    .unwrap();
    assert_ne!(a.canonical_form(), c.canonical_form());
    // Alternatives: equal weights make their children interchangeable, unequal ones do not.
    let alt = |w: &str| {
        Task::from_toml(
            &format!(
                "root = \"r\"\n[leaves.x]\n[leaves.y]\n[nodes.r]\nalternative = [\"x\", \"y\"]\nweights = [{w}]\n"
            ),
            "alt.toml",
        )
        .unwrap()
    };
    assert_eq!(alt("1.0, 1.0").symmetries().len(), 1);
    assert!(alt("1.0, 3.0").symmetries().is_empty());
    assert_ne!(alt("1.0, 3.0").canonical_form(), alt("3.0, 1.0").canonical_form());
    let shelf = load("bookshelf.toml");
    // The two sides, the two fixed shelves, and the knob or magnet.
    assert_eq!(shelf.symmetries().len(), 3);
    assert_eq!(shelf.expected_length(), 10.0);
}

/// Nested Sequential nodes and nodes of one child written as the flat tree
/// they equal: the same canonical form, as their trajectory laws are equal
/// (enumerated); a Parallel block inside a Parallel node is not spliced
/// (its children stay together) and keeps its own form.
#[test]
fn canonical_form_splices_nested_sequences_and_single_children() {
    let task = |nodes: &str| {
        Task::from_toml(&format!("root = \"r\"\n[leaves.a]\n[leaves.b]\n[leaves.c]\n[leaves.d]\n{nodes}"), "t.toml")
            .unwrap()
    };
    let law = |t: &Task| {
        let mut v: Vec<(Vec<String>, u64)> = t
            .enumerate(100)
            .unwrap()
            .into_iter()
            .map(|(ls, p)| (ls.iter().map(|&l| t.leaves()[l].name.clone()).collect(), p.to_bits()))
            .collect();
        v.sort();
        v
    };
    let flat = task(
        "[nodes.r]\nsequential = [\"a\", \"p\"]\n[nodes.p]\nparallel = [\"s\", \"d\"]\n[nodes.s]\nsequential = [\"b\", \"c\"]\n",
    );
    let same = [
        // a, then [b, c] and d in either order, written with a nested Sequential
        task(
            "[nodes.r]\nsequential = [\"x\", \"p\"]\n[nodes.x]\nsequential = [\"a\"]\n[nodes.p]\nparallel = [\"s\", \"d\"]\n\
              [nodes.s]\nsequential = [\"b\", \"y\"]\n[nodes.y]\nsequential = [\"c\"]\n",
        ),
        // a root of one child, and a one-child Alternative and Parallel
        task(
            "[nodes.r]\nalternative = [\"q\"]\n[nodes.q]\nsequential = [\"a\", \"p\"]\n[nodes.p]\nparallel = [\"d\", \"s\"]\n\
              [nodes.s]\nsequential = [\"u\", \"c\"]\n[nodes.u]\nparallel = [\"b\"]\n",
        ),
    ];
    for t in &same {
        assert_eq!(law(t), law(&flat));
        assert_eq!(t.canonical_form(), flat.canonical_form(), "{}", t.to_toml());
        assert_eq!(t.symmetries().len(), flat.symmetries().len());
    }
    assert_eq!(flat.canonical_form(), "S(\"a\",P(\"d\",S(\"b\",\"c\")))");
    // S(a, S(b, c), d) is S(a, b, c, d); P(P(a, b), c, d) is not P(a, b, c, d).
    let nested = task("[nodes.r]\nsequential = [\"a\", \"s\", \"d\"]\n[nodes.s]\nsequential = [\"b\", \"c\"]\n");
    assert_eq!(nested.canonical_form(), "S(\"a\",\"b\",\"c\",\"d\")");
    let blocks = task("[nodes.r]\nparallel = [\"p\", \"c\", \"d\"]\n[nodes.p]\nparallel = [\"a\", \"b\"]\n");
    let wide = task("[nodes.r]\nparallel = [\"a\", \"b\", \"c\", \"d\"]\n");
    assert_ne!(law(&blocks), law(&wide));
    assert_ne!(blocks.canonical_form(), wide.canonical_form());
    // Two Sequential blocks of the same flattened shape are still
    // interchangeable, leaf by leaf.
    let twins = task(
        "[nodes.r]\nparallel = [\"s\", \"t\"]\n[nodes.s]\nsequential = [\"x\", \"c\"]\n[nodes.x]\nsequential = [\"a\", \"b\"]\n\
                      [nodes.t]\nsequential = [\"d\", \"y\"]\n[nodes.y]\nsequential = [\"e\", \"f\"]\n[leaves.e]\n[leaves.f]\n",
    );
    let id = |n: &str| twins.leaf_id(n).unwrap();
    assert_eq!(twins.symmetries(), vec![vec![(id("a"), id("d")), (id("b"), id("e")), (id("c"), id("f"))]]);
    assert!(twins.is_invariant_under(&[("a", "d"), ("b", "e"), ("c", "f")]));
    assert!(!twins.is_invariant_under(&[("a", "d")]));
}

/// Rules by hand on the authors' chair: the screwdriver on the first leg
/// assembled (whichever), clean-up on the last leaf; 18 labels in every
/// trajectory.
#[test]
fn behaviour_rules_by_hand() {
    let task = load("chair_authors.toml");
    let id = |n: &str| task.leaf_id(n).unwrap();
    let names = |v: Vec<&str>| v.into_iter().map(str::to_owned).collect::<Vec<_>>();
    let mut before = task.initial_state();
    let order = ["gather_leg_3", "assemble_leg_3", "gather_leg_1", "assemble_leg_1"];
    let want = [
        vec!["bring_back_brackets", "bring_dowel"],
        vec!["bring_screwdriver", "hold"],
        vec!["bring_dowel", "bring_front_brackets"],
        vec!["hold"],
    ];
    for (leaf, w) in order.iter().zip(want) {
        assert_eq!(names(task.behaviours_of_step(&before, id(leaf))), names(w), "{leaf}");
        before = task.advance(&before, id(leaf));
    }
    for (traj, _) in task.enumerate(100).unwrap() {
        let mut before = task.initial_state();
        let mut total = 0;
        for (i, &l) in traj.iter().enumerate() {
            let due = task.behaviours_of_step(&before, l);
            assert_eq!(due.contains(&"clean_up"), i == traj.len() - 1);
            total += due.len();
            before = task.advance(&before, l);
        }
        assert_eq!(total, 18);
    }
    assert_eq!(task.behaviours().len(), 8);
    assert!(task.to_string().contains("behaviour clean_up: on the last leaf"));
}

#[test]
fn bad_rules_and_kinds_name_the_place() {
    let base = "root = \"r\"\n[leaves.a]\n[leaves.b]\n[nodes.r]\nparallel = [\"a\", \"b\"]\n";
    let err = |extra: &str| Task::from_toml(&format!("{base}{extra}"), "t.toml").unwrap_err().to_string();
    assert_eq!(err("[behaviours.x]\nfirst_of = [\"c\"]\n"), "t.toml:7:13: `c` is not a defined leaf or node");
    assert!(
        err("[behaviours.x]\n").starts_with("t.toml:6:1: behaviour `x`: needs `first_of"),
        "{}",
        err("[behaviours.x]\n")
    );
    assert!(err("[behaviours.x]\nfirst_of = []\nlast_leaf = false\n").contains("needs"));
    assert!(err("[behaviours.x]\nfirst_of = [\"a\", \"a\"]\n").contains("`a` is listed twice"));
    assert!(err("[behaviours.x]\nlast = true\n").contains("unknown field"));
    assert!(err("[kinds]\nk = [\"a\"]\nm = [\"a\", \"b\"]\n").contains("kind `m`: leaf `a` is already of kind `k`"));
    assert!(err("[kinds]\nk = [\"z\"]\n").contains("`z` is not a defined leaf"));
    let sigs = "root = \"r\"\n[leaves.a]\nsignature = [0.1]\n[leaves.b]\nsignature = [0.2]\n[nodes.r]\nparallel = [\"a\", \"b\"]\n[kinds]\nk = [\"a\", \"b\"]\n";
    assert!(Task::from_toml(sigs, "s.toml").unwrap_err().to_string().contains("different fixed signatures"));
    let ok =
        Task::from_toml(&format!("{base}[kinds]\nk = [\"a\", \"b\"]\n[behaviours.y]\nlast_leaf = true\n"), "t.toml")
            .unwrap();
    assert_eq!(ok.leaves()[0].kind.as_deref(), Some("k"));
    assert_eq!(ok.behaviours(), vec!["y".to_owned()]);
}

/// A chain of `n` nested includes (file `i` includes file `i + 1`; the last
/// holds the leaf): 16 load, 17 are an error naming the limit.
#[test]
fn include_depth_is_limited_at_max() {
    let chain = |n: usize| {
        let read = |inc: &str, _: &str| -> Result<(String, String), HtmError> {
            let i: usize = inc[1..].parse().unwrap();
            let text = if i < n { format!("include = [\"f{}\"]\n", i + 1) } else { "[leaves.a]\n".to_owned() };
            Ok((text, inc.to_owned()))
        };
        htm::load("root = \"a\"\ninclude = [\"f1\"]\n", "f0", read)
    };
    assert_eq!(htm::MAX_INCLUDE_DEPTH, 16);
    assert!(chain(16).is_ok(), "{:?}", chain(16).err());
    let e = chain(17).unwrap_err();
    assert!(e.to_string().contains("includes nested deeper than 16"), "{e}");
}
