//! Observation statistics, seeding and data-set properties.
#![allow(clippy::needless_range_loop)]

use htm::Task;
use obsgen::{Dataset, DatasetSeeds, Duration, ObsConfig, ObsError, Signatures, seed, simulate, simulate_many};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

fn load(name: &str) -> Task {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    let text = std::fs::read_to_string(dir.join(name)).unwrap();
    htm::load(&text, name, |inc, _| Ok((std::fs::read_to_string(dir.join(inc)).unwrap(), inc.to_owned()))).unwrap()
}

#[test]
fn derive_is_pinned() {
    // These values fix the data of every published experiment: never change them.
    assert_eq!(seed::derive(0, &[]), seed::splitmix64(0));
    assert_eq!(seed::splitmix64(0), 0xe220_a839_7b1d_cdaf);
    // Worked out apart from this crate (SplitMix64 and the fold of
    // seed.rs written again in Python's integers).
    assert_eq!(seed::derive(42, &[1, 2]), 0x627c_fb4c_578f_9504);
    assert_eq!(seed::derive(0, &[3, 5, 8]), 0xba2b_4ec2_af1d_98a2);
    assert_ne!(seed::derive(42, &[1, 2]), seed::derive(42, &[2, 1]));
    assert_ne!(seed::derive(42, &[1]), seed::derive(43, &[1]));
    let mut r = seed::rng(5);
    let first = rand::Rng::next_u64(&mut r);
    assert_eq!(first, rand::Rng::next_u64(&mut seed::rng(5)));
}

#[test]
fn frequencies_match_signatures() {
    let task = load("chair.toml");
    let cfg = ObsConfig::new(5);
    let sigs = Signatures::for_task(&task, 5, &mut seed::rng(1)).unwrap();
    let data = simulate_many(&task, &sigs, &cfg, 4000, 2).unwrap();
    let n_leaves = task.n_leaves();
    let mut ones = vec![[0usize; 5]; n_leaves];
    let mut seen = vec![0usize; n_leaves];
    for t in &data {
        assert_eq!(t.n_frames(), 13);
        assert_eq!(t.frame(0), &[0; 5]);
        assert_eq!(t.frame_leaf[0], None);
        for f in 1..t.n_frames() {
            let l = t.frame_leaf[f].unwrap();
            seen[l] += 1;
            for j in 0..5 {
                ones[l][j] += usize::from(t.frame(f)[j]);
            }
        }
    }
    for l in 0..n_leaves {
        let sig = sigs.get(&task.leaves()[l].name).unwrap();
        assert_eq!(seen[l], 4000);
        for j in 0..5 {
            let p = sig[j];
            let freq = ones[l][j] as f64 / seen[l] as f64;
            let sd = (p * (1.0 - p) / seen[l] as f64).sqrt();
            assert!((freq - p).abs() <= 4.5 * sd + 1e-12, "leaf {l} feature {j}: {freq} vs {p}");
        }
    }
}

#[test]
fn transfer_shares_signatures_and_equal_seeds_give_equal_data() {
    let (a, b) = (load("chair.toml"), load("chair_transfer.toml"));
    let cfg = ObsConfig::new(5);
    let seeds = DatasetSeeds::from_run(seed::derive(99, &[3]));
    let d1 = Dataset::generate(&a, &b, &cfg, 50, 20, seeds).unwrap();
    let d2 = Dataset::generate(&a, &b, &cfg, 50, 20, seeds).unwrap();
    assert_eq!(d1, d2);
    // Signatures from one task alone are the same as from both (drawn in name order).
    let alone =
        Signatures::random(a.leaves().iter().map(|l| l.name.as_str()), 5, &mut seed::rng(seeds.signatures)).unwrap();
    assert_eq!(alone, d1.signatures);
    // Test trajectories follow the test task.
    for t in &d1.test {
        assert!(b.probability(&t.leaves) > 0.0);
        let names: Vec<&str> = t.leaves.iter().map(|&l| b.leaves()[l].name.as_str()).collect();
        assert_eq!(a.probability_of_names(&names).unwrap(), 0.0);
    }
    // Trajectory i can be recomputed alone.
    let sigs = &d1.signatures;
    let one = simulate(&a, sigs, &cfg, &mut seed::rng(seed::derive(seeds.train, &[7]))).unwrap();
    assert_eq!(one, d1.train[7]);
    let other = Dataset::generate(&a, &b, &cfg, 50, 20, DatasetSeeds::from_run(1)).unwrap();
    assert_ne!(other.train, d1.train);
}

#[test]
fn labels_follow_leaves() {
    let task = load("chair.toml");
    let behaviours = task.behaviours();
    assert_eq!(behaviours, ["bring_back", "bring_screwdriver", "bring_seat", "clean_up", "hold"]);
    let sigs = Signatures::for_task(&task, 5, &mut seed::rng(1)).unwrap();
    let t = simulate(&task, &sigs, &ObsConfig::new(5), &mut seed::rng(3)).unwrap();
    let labels = t.labels(&task, &behaviours);
    assert!(labels[0].iter().all(|&x| !x));
    let total: usize = labels.iter().flatten().filter(|&&x| x).count();
    assert_eq!(total, 8);
}

proptest! {
    #![proptest_config(Config { cases: 64, rng_seed: RngSeed::Fixed(11), failure_persistence: None, ..Config::default() })]

    #[test]
    fn durations_and_start_row(min in 1usize..4, extra in 0usize..3, start in any::<bool>(), s in 0u64..1000) {
        let task = load("bookshelf.toml");
        let cfg = ObsConfig::new(3).with_start_row(start).with_duration(Duration::Uniform { min, max: min + extra });
        let sigs = Signatures::for_task(&task, 3, &mut seed::rng(s)).unwrap();
        let t = simulate(&task, &sigs, &cfg, &mut seed::rng(s + 1)).unwrap();
        prop_assert_eq!(t.frame_leaf[0].is_none(), start);
        let per_leaf: Vec<usize> = t.leaves.iter().map(|&l| t.frame_leaf.iter().filter(|&&x| x == Some(l)).count()).collect();
        prop_assert!(per_leaf.iter().all(|&d| d >= min && d <= min + extra));
        prop_assert_eq!(t.frames.len(), t.n_frames() * 3);
        prop_assert!(t.frames.iter().all(|&v| v <= 1));
    }
}

#[test]
fn geometric_durations_have_the_right_mean() {
    let task = Task::from_toml("root = \"a\"\n[leaves.a]\n", "one.toml").unwrap();
    let sigs = Signatures::for_task(&task, 1, &mut seed::rng(0)).unwrap();
    let cfg = ObsConfig::new(1).with_start_row(false).with_duration(Duration::Geometric { mean: 3.0 });
    let data = simulate_many(&task, &sigs, &cfg, 20_000, 4).unwrap();
    let mean = data.iter().map(|t| t.n_frames() as f64).sum::<f64>() / 20_000.0;
    // sd of a geometric with mean 3 is sqrt(6); 5 sd of the mean of 20000.
    assert!((mean - 3.0).abs() < 5.0 * 6f64.sqrt() / 20_000f64.sqrt(), "{mean}");
}

#[test]
fn bad_settings_are_errors() {
    let task = load("chair.toml");
    let sigs = Signatures::for_task(&task, 5, &mut seed::rng(1)).unwrap();
    let e = simulate(&task, &sigs, &ObsConfig::new(5).with_duration(Duration::Fixed(0)), &mut seed::rng(0));
    assert!(matches!(e, Err(ObsError::BadDuration(_))));
    let e = simulate(&task, &sigs, &ObsConfig::new(4), &mut seed::rng(0));
    assert!(matches!(e, Err(ObsError::SignatureLength { .. })));
    assert_eq!(Signatures::random(["a"], 0, &mut seed::rng(0)), Err(ObsError::NoFeatures));
    let other = Task::from_toml("root = \"z\"\n[leaves.z]\n", "z.toml").unwrap();
    assert!(matches!(
        simulate(&other, &sigs, &ObsConfig::new(5), &mut seed::rng(0)),
        Err(ObsError::MissingSignature { .. })
    ));
    let mut s = sigs.clone();
    assert!(matches!(s.insert("x", vec![0.5, 2.0, 0.0, 0.0, 0.0]), Err(ObsError::SignatureValue { index: 1, .. })));
}

/// Labels with rules, counted by hand on a tiny task with leaves of 1 to 3
/// frames: `x` on the first of `b` and `c` executed, `y` on the last leaf,
/// `z` on every frame of `a`.
#[test]
fn labels_follow_rules_on_every_frame_of_a_leaf() {
    let task = Task::from_toml(
        "root = \"r\"\n[leaves.a]\nbehaviours = [\"z\"]\n[leaves.b]\n[leaves.c]\n[nodes.r]\nparallel = [\"a\", \"b\", \"c\"]\n\
         [behaviours.x]\nfirst_of = [\"b\", \"c\"]\n[behaviours.y]\nlast_leaf = true\n",
        "tiny.toml",
    )
    .unwrap();
    let names = task.behaviours();
    assert_eq!(names, vec!["x", "y", "z"]);
    let sigs = Signatures::for_task(&task, 2, &mut seed::rng(1)).unwrap();
    let obs = ObsConfig::new(2).with_duration(Duration::Uniform { min: 1, max: 3 });
    for t in simulate_many(&task, &sigs, &obs, 30, 2).unwrap() {
        let labels = t.labels(&task, &names);
        let first_bc = t.leaves.iter().position(|&l| l != 0).unwrap();
        let last = *t.leaves.last().unwrap();
        for (frame, fl) in t.frame_leaf.iter().enumerate() {
            let Some(l) = *fl else {
                assert_eq!(labels[frame], vec![false; 3]);
                continue;
            };
            let want = vec![l == t.leaves[first_bc], l == last, l == 0];
            assert_eq!(labels[frame], want, "frame {frame} of {:?}", t.frame_leaf);
        }
    }
}

/// Leaves of one kind get one signature: the draw of the member first by
/// name, the other leaves' draws unmoved; a leaf of two kinds in two tasks
/// is an error.
#[test]
fn kinds_share_one_signature() {
    let plain = load("chair.toml");
    let kinds = load("chair_kinds.toml");
    let a = Signatures::for_task(&plain, 5, &mut seed::rng(3)).unwrap();
    let b = Signatures::for_task(&kinds, 5, &mut seed::rng(3)).unwrap();
    for i in 1..=4 {
        assert_eq!(b.get(&format!("gather_leg_{i}")), a.get("gather_leg_1"));
        assert_eq!(b.get(&format!("assemble_leg_{i}")), a.get("assemble_leg_1"));
    }
    for leaf in ["gather_seat", "assemble_seat", "gather_back", "assemble_back"] {
        assert_eq!(a.get(leaf), b.get(leaf));
    }
    let other = Task::from_toml(
        "root = \"r\"\n[leaves.gather_leg_1]\n[leaves.x]\n[nodes.r]\nsequential = [\"gather_leg_1\", \"x\"]\n[kinds]\nodd = [\"gather_leg_1\", \"x\"]\n",
        "other.toml",
    )
    .unwrap();
    let e = Signatures::for_tasks(&[&kinds, &other], 5, &mut seed::rng(3)).unwrap_err();
    assert!(matches!(e, ObsError::KindConflict { ref leaf, .. } if leaf == "gather_leg_1"), "{e}");
}
