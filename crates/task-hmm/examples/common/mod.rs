//! What the tree-learning examples share.

use std::collections::BTreeMap;

/// A task file of `configs/tasks` with its includes.
pub fn load(name: &str) -> htm::Task {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    let text = std::fs::read_to_string(dir.join(name)).expect("task file");
    htm::load(&text, name, |inc, _| {
        Ok((std::fs::read_to_string(dir.join(inc)).expect("included file"), inc.to_owned()))
    })
    .expect("a valid task")
}

/// The trajectories of `t` (leaf names) with their probabilities.
pub fn distribution(t: &htm::Task) -> BTreeMap<Vec<String>, f64> {
    let name = |l: htm::LeafId| t.leaves()[l].name.clone();
    t.enumerate(1_000_000)
        .expect("enumerable")
        .into_iter()
        .map(|(ls, p)| (ls.into_iter().map(name).collect(), p))
        .collect()
}

/// Whether `got` has exactly the trajectories of `truth`, each with its
/// probability (to 1e-9).
pub fn same_law(got: &BTreeMap<Vec<String>, f64>, truth: &BTreeMap<Vec<String>, f64>) -> bool {
    got.len() == truth.len() && got.iter().all(|(k, p)| truth.get(k).is_some_and(|q| (p - q).abs() < 1e-9))
}
