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
