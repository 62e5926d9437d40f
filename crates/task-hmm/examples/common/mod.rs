//! What the examples share (each uses a part of it).
#![allow(dead_code)]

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

/// The robust model's leaves with the true parameters of `task`: the
/// signatures `sigs`, one frame per leaf, the start row, and the rates of
/// obsgen's `dev` (insertions given a step done in order, one frame each),
/// the idle row as the pause row.
pub fn true_leaves(
    task: &htm::Task,
    sigs: &obsgen::Signatures,
    dev: &obsgen::Deviations,
    trained_on: task_hmm::TrainedOn,
) -> task_hmm::Leaves {
    let f = sigs.n_features();
    let named = task
        .leaves()
        .iter()
        .map(|l| {
            let signature = sigs.get(&l.name).expect("a signature per leaf").to_vec();
            (l.name.clone(), task_hmm::LeafParams { signature, stay: vec![] })
        })
        .collect();
    let done = 1.0 - dev.skip - dev.swap;
    let rates = task_hmm::deviations::DeviationRates {
        skip: dev.skip,
        swap: dev.swap,
        pause: dev.pause / done,
        repeat: dev.repeat / done,
        foreign: dev.foreign / done,
        stay: [1e-6; 4],
        pause_signature: vec![obsgen::IDLE_PROBABILITY; f],
        gaussian: None,
        foreign_rates: None,
    };
    task_hmm::Leaves::new(f, Some(vec![1e-3; f]), 0, named, trained_on)
        .expect("leaves")
        .with_deviations(Some(rates))
        .expect("rates")
}

/// Data set `run` of the deviation examples: signatures of `task`'s leaves,
/// 500 training recordings observed as `obs`, the robust model fitted on
/// them (read as open, `Ending::Open`) and the same model with the
/// true parameters.
pub fn robust_run(
    task: &htm::Task,
    obs: &obsgen::ObsConfig,
    run: u64,
) -> (obsgen::Signatures, Vec<hmm_core::Sequence>, task_hmm::TaskFit, task_hmm::TaskHmm) {
    use obsgen::seed;
    let sigs = obsgen::Signatures::for_tasks(&[task], 5, &mut seed::rng(seed::derive(run, &[0]))).expect("signatures");
    let data = obsgen::simulate_many(task, &sigs, obs, 500, seed::derive(run, &[1])).expect("data");
    let seqs: Vec<hmm_core::Sequence> =
        data.iter().map(|t| hmm_core::Sequence::new(5, t.frames.clone()).expect("binary")).collect();
    let cfg = task_hmm::TaskFitConfig::new().with_seed(run).with_ending(task_hmm::Ending::Open);
    let fitted = task_hmm::fit(task, &seqs, &cfg).expect("fits");
    let truth = true_leaves(task, &sigs, &obs.deviations, fitted.model.leaves().trained_on().clone());
    let oracle = task_hmm::TaskHmm::new(task, &truth).expect("the true model");
    (sigs, seqs, fitted, oracle)
}
