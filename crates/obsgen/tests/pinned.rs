//! Values worked out by hand for code that mutation testing found no test
//! for (docs/MUTANTS.md).

use obsgen::{Signatures, seed};

fn load(name: &str) -> htm::Task {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    let text = std::fs::read_to_string(dir.join(name)).unwrap();
    htm::load(&text, name, |inc, _| Ok((std::fs::read_to_string(dir.join(inc)).unwrap(), inc.to_owned()))).unwrap()
}

/// Two arrangements of the same leaves with the same kinds (the transfer
/// setting): every leaf appears twice with one kind, which is no conflict;
/// the four leg gatherings share one signature, and `iter` lists the
/// 12 leaves once each, in name order, with `get`'s signatures.
#[test]
fn kinds_shared_by_two_tasks_and_the_listing() {
    let (a, b) = (load("chair_kinds.toml"), load("chair_kinds_transfer.toml"));
    let s = Signatures::for_tasks(&[&a, &b], 5, &mut seed::rng(3)).unwrap();
    let leg = s.get("gather_leg_1").unwrap();
    for i in 2..=4 {
        assert_eq!(s.get(&format!("gather_leg_{i}")).unwrap(), leg);
    }
    let names: Vec<&str> = s.iter().map(|(n, _)| n).collect();
    let mut want: Vec<String> = a.leaves().iter().map(|l| l.name.clone()).collect();
    want.sort();
    assert_eq!(names, want);
    for (n, sig) in s.iter() {
        assert_eq!(Some(sig), s.get(n));
        assert_eq!(sig.len(), 5);
    }
}

/// Means by hand, and the settings refused: a geometric mean below 1, not a
/// number, or infinite; 1 is the smallest accepted.
#[test]
fn duration_means_and_checks_by_hand() {
    use obsgen::{Duration, ObsError};
    assert_eq!(Duration::Fixed(3).mean(), 3.0);
    assert_eq!(Duration::Uniform { min: 2, max: 5 }.mean(), 3.5);
    assert_eq!(Duration::Uniform { min: 4, max: 4 }.mean(), 4.0);
    assert_eq!(Duration::Geometric { mean: 2.5 }.mean(), 2.5);
    for mean in [0.5, f64::NAN, f64::INFINITY, -1.0] {
        assert!(
            matches!(Duration::Geometric { mean }.validate(), Err(ObsError::BadDuration(_))),
            "geometric mean {mean}"
        );
    }
    assert_eq!(Duration::Geometric { mean: 1.0 }.validate(), Ok(()));
    assert_eq!(Duration::Uniform { min: 1, max: 1 }.validate(), Ok(()));
    assert!(Duration::Uniform { min: 3, max: 2 }.validate().is_err());
    assert!(Duration::Uniform { min: 0, max: 2 }.validate().is_err());
    assert!(Duration::Fixed(0).validate().is_err());
}

/// A "generator" that always gives the same 64 bits.
struct Fixed(u64);

impl rand::TryRng for Fixed {
    type Error = std::convert::Infallible;
    fn try_next_u32(&mut self) -> Result<u32, Self::Error> {
        Ok(self.0 as u32)
    }
    fn try_next_u64(&mut self) -> Result<u64, Self::Error> {
        Ok(self.0)
    }
    fn try_fill_bytes(&mut self, dst: &mut [u8]) -> Result<(), Self::Error> {
        dst.fill(0);
        Ok(())
    }
}

/// A feature is on when the draw is below its probability: at the extreme
/// draws (0 and 1 - 2^-53), one of probability 0 is off and one of
/// probability 1 on; a draw of 1/2 turns on exactly the
/// features above 1/2. Draws with replacement by hand: 2^63 / 2^64 of 4 is 2.
#[test]
fn frames_and_draws_from_fixed_bits() {
    use obsgen::{ObsConfig, draw_with_replacement, simulate};
    let task = htm::Task::from_toml("root = \"a\"\n[leaves.a]\nsignature = [0.0, 1.0, 0.5, 0.75]\n", "t.toml").unwrap();
    let sigs = Signatures::for_task(&task, 4, &mut seed::rng(0)).unwrap();
    let cfg = ObsConfig::new(4).with_start_row(false);
    assert_eq!(simulate(&task, &sigs, &cfg, &mut Fixed(0)).unwrap().frames, [0, 1, 1, 1]);
    assert_eq!(simulate(&task, &sigs, &cfg, &mut Fixed(u64::MAX)).unwrap().frames, [0, 1, 0, 0]);
    assert_eq!(simulate(&task, &sigs, &cfg, &mut Fixed(1 << 63)).unwrap().frames, [0, 1, 0, 1]);
    assert_eq!(draw_with_replacement(4, 3, &mut Fixed(1 << 63)), [2, 2, 2]);
    assert_eq!(draw_with_replacement(4, 0, &mut Fixed(1 << 63)), Vec::<usize>::new());
}

/// The demonstrations' seed is path [3, count] of the run seed, as
/// documented (and as the experiment runner draws them).
#[test]
fn demonstration_seeds_follow_their_path() {
    use obsgen::DatasetSeeds;
    for (run, count) in [(7u64, 10usize), (0, 1), (u64::MAX, 3)] {
        assert_eq!(DatasetSeeds::demos(run, count), seed::derive(run, &[3, count as u64]));
    }
    assert_ne!(DatasetSeeds::demos(7, 10), DatasetSeeds::demos(7, 11));
}

/// `P(D = d)` and the longest duration by hand: fixed 3; uniform on 2..=5
/// (a quarter each); geometric of mean 2.5 (ends with probability 0.4 each
/// frame: 0.4, 0.6 * 0.4, 0.6^2 * 0.4).
#[test]
fn duration_probabilities_by_hand() {
    use obsgen::Duration;
    let fixed = Duration::Fixed(3);
    assert_eq!([0, 2, 3, 4].map(|d| fixed.probability(d)), [0.0, 0.0, 1.0, 0.0]);
    let uniform = Duration::Uniform { min: 2, max: 5 };
    assert_eq!([0, 1, 2, 3, 5, 6].map(|d| uniform.probability(d)), [0.0, 0.0, 0.25, 0.25, 0.25, 0.0]);
    let geometric = Duration::Geometric { mean: 2.5 };
    assert_eq!(geometric.probability(0), 0.0);
    for (d, p) in [(1, 0.4), (2, 0.24), (3, 0.144)] {
        assert!((geometric.probability(d) - p).abs() < 1e-15, "P(D = {d}) = {}", geometric.probability(d));
    }
    // A duration past i32::MAX has no probability left to speak of.
    assert_eq!(geometric.probability(usize::MAX), 0.0);
    assert_eq!(
        [fixed.longest(), uniform.longest(), geometric.longest(), Duration::Uniform { min: 1, max: 1 }.longest()],
        [Some(3), Some(5), None, Some(1)]
    );
}

/// Uniform durations take every value of their range, both ends included
/// (checked over 200 executions of a one-leaf task: each of the three
/// values is missed by all of them with probability (2/3)^200).
#[test]
fn uniform_durations_reach_both_ends() {
    use obsgen::{Duration, ObsConfig, simulate_many};
    let task = htm::Task::from_toml("root = \"a\"\n[leaves.a]\n", "one.toml").unwrap();
    let sigs = Signatures::for_task(&task, 1, &mut seed::rng(0)).unwrap();
    let cfg = ObsConfig::new(1).with_start_row(false).with_duration(Duration::Uniform { min: 2, max: 4 });
    let lengths: std::collections::BTreeSet<usize> =
        simulate_many(&task, &sigs, &cfg, 200, 3).unwrap().iter().map(|t| t.n_frames()).collect();
    assert_eq!(lengths.into_iter().collect::<Vec<_>>(), [2, 3, 4]);
}
