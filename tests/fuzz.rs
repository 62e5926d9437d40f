//! Property-based fuzzing of every library parser and loader: task files,
//! experiment configs, model, behaviour and learned-leaves JSON. Inputs are
//! arbitrary bytes and valid files mutated (truncated, bytes overwritten,
//! lines duplicated or deleted, numbers replaced by extreme or non-finite
//! spellings, deep nesting, huge counts). Each parser must return a typed
//! error or a valid value, never panic; a value it accepts must write back
//! and read again to itself. Bounded (fixed seeds, 512 cases per parser) so that the whole file runs in seconds.
//!
//! The command's data CSV and `predict` lines are fuzzed in `crates/cli`
//! (`data.rs`, `stream.rs`), where their parsers live.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

fn config(cases: u32) -> Config {
    Config { cases, rng_seed: RngSeed::Fixed(0xf0_22ed), failure_persistence: None, ..Config::default() }
}

fn tasks_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/tasks")
}

/// Replacements for a number: extreme, non-finite, or not numbers at all.
const NUMBERS: [&str; 16] = [
    "1e308",
    "-1e308",
    "1e999",
    "NaN",
    "nan",
    "-nan",
    "inf",
    "-inf",
    "Infinity",
    "18446744073709551616",
    "1000000000000",
    "-1",
    "-0",
    "0x10",
    "1_000",
    "4.9e-324",
];

/// One mutation of `text`: `(kind, position, byte, choice)`.
#[derive(Debug, Clone)]
struct Mutation(u8, usize, u8, usize);

fn mutations() -> impl Strategy<Value = Vec<Mutation>> {
    prop::collection::vec(
        (0u8..8, any::<usize>(), any::<u8>(), any::<usize>()).prop_map(|(a, b, c, d)| Mutation(a, b, c, d)),
        1..4,
    )
}

/// Applies mutations to a valid text; the result may not be UTF-8.
fn mutate(text: &str, ms: &[Mutation]) -> Vec<u8> {
    let mut b = text.as_bytes().to_vec();
    for Mutation(kind, pos, byte, choice) in ms {
        let at = if b.is_empty() { 0 } else { pos % (b.len() + 1) };
        match kind {
            0 => b.truncate(at),
            1 if !b.is_empty() => {
                let i = at.min(b.len() - 1);
                b[i] = *byte;
            }
            2 | 3 => {
                // Duplicate or delete the line around `at`.
                let start = b[..at].iter().rposition(|&c| c == b'\n').map_or(0, |i| i + 1);
                let end = b[at..].iter().position(|&c| c == b'\n').map_or(b.len(), |i| at + i + 1);
                let line = b[start..end].to_vec();
                if *kind == 2 {
                    b.splice(start..start, line);
                } else {
                    b.drain(start..end);
                }
            }
            4 => {
                // Replace the number nearest after `at` with an odd spelling.
                if let Some(s) = b[at..].iter().position(u8::is_ascii_digit).map(|i| at + i) {
                    let e = b[s..]
                        .iter()
                        .position(|c| !(c.is_ascii_digit() || b".eE+-".contains(c)))
                        .map_or(b.len(), |i| s + i);
                    b.splice(s..e, NUMBERS[choice % NUMBERS.len()].bytes());
                }
            }
            5 => {
                let open = if choice % 2 == 0 { b'[' } else { b'{' };
                b.splice(at..at, std::iter::repeat_n(open, 2000 + choice % 3000));
            }
            6 => {
                b.splice(at..at, [0xff, 0xfe, 0xc0, 0x80]);
            }
            _ => {
                let huge = format!("1{}", "0".repeat(300 + choice % 100));
                b.splice(at..at, huge.bytes());
            }
        }
    }
    b
}

fn lossy(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn task_texts() -> &'static Vec<(String, String)> {
    static T: OnceLock<Vec<(String, String)>> = OnceLock::new();
    T.get_or_init(|| {
        let mut v: Vec<(String, String)> = std::fs::read_dir(tasks_dir())
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .map(|p| (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read_to_string(&p).unwrap()))
            // Whole tasks (parts files are valid only when included).
            .filter(|(_, t)| t.lines().any(|l| l.starts_with("root = ")))
            .collect();
        v.sort();
        v
    })
}

/// Loads a task text whose includes come from configs/tasks.
fn load_task(text: &str, name: &str) -> Result<htm::Task, htm::HtmError> {
    htm::load(text, name, |inc, from| {
        std::fs::read_to_string(tasks_dir().join(inc)).map(|t| (t, inc.to_owned())).map_err(|e| htm::HtmError::Parse {
            loc: htm::Loc { origin: from.to_owned(), line: 1, col: 1 },
            message: e.to_string(),
        })
    })
}

/// A task that loaded is usable: its parts can be listed and counted and it
/// can be sampled.
fn use_task(t: &htm::Task) {
    let _ = (t.behaviours(), t.leaves().len(), t.rules().len(), t.symmetries());
    let _ = t.trajectory_count();
    let mut rng = obsgen::seed::rng(1);
    let _ = t.sample(&mut rng);
}

fn models() -> &'static (String, String, String) {
    static M: OnceLock<(String, String, String)> = OnceLock::new();
    M.get_or_init(|| {
        let hmm = hmm_core::random_model(3, 4, 5, 0, 0.01).unwrap();
        let bm = labels::BehaviourModel::from_table(
            vec!["hold".into(), "clean_up".into()],
            &[vec![0.1, 0.9], vec![0.5, 0.5], vec![1.0, 0.0]],
        )
        .unwrap();
        // A small learned-leaves file: the chair's leaves fitted and labeled.
        let task = load_task(&std::fs::read_to_string(tasks_dir().join("chair.toml")).unwrap(), "chair.toml").unwrap();
        let sigs = obsgen::Signatures::for_task(&task, 5, &mut obsgen::seed::rng(2)).unwrap();
        let data = obsgen::simulate_many(&task, &sigs, &obsgen::ObsConfig::new(5), 40, 3).unwrap();
        let seqs: Vec<hmm_core::Sequence> =
            data.iter().map(|t| hmm_core::Sequence::new(t.n_features, t.frames.clone()).unwrap()).collect();
        let fitted = task_hmm::fit(&task, &seqs, &task_hmm::TaskFitConfig::new().with_restarts(1)).unwrap();
        let names = task.behaviours();
        let labels: Vec<Vec<Vec<bool>>> = data.iter().map(|t| t.labels(&task, &names)).collect();
        let demos: Vec<(&hmm_core::Sequence, &[Vec<bool>])> =
            seqs.iter().zip(&labels).take(5).map(|(s, l)| (s, l.as_slice())).collect();
        let b = task_hmm::Behaviours::estimate(
            &fitted.model,
            names,
            &demos,
            labels::Fallback::Marginal,
            task_hmm::StatePrior::Estimated,
        )
        .unwrap();
        let leaves = task_hmm::LeafModel {
            leaves: fitted.model.leaves().clone(),
            behaviours: Some(b),
            ending: fitted.model.ending(),
        };
        (hmm.to_json(), bm.to_json(), leaves.to_json())
    })
}

fn experiment_config() -> &'static String {
    static C: OnceLock<String> = OnceLock::new();
    C.get_or_init(|| {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
        let text = std::fs::read_to_string(dir.join("transfer.toml")).unwrap();
        // Every section and setting, so that mutations reach them all.
        let mut text = text.replacen(
            "[task_hmm]\n",
            "[task_hmm]\nrestarts = 2\nduration_states = \"auto\"\nstate_prior = 2.5\npooling = \"per_leaf\"\n",
            1,
        );
        assert!(text.contains("restarts = 2"), "transfer.toml has a [task_hmm] section");
        text.push_str(
            "\n[observation]\nstart_row = true\nduration = { kind = \"uniform\", min = 1, max = 3 }\n\
             [deviations]\ntrain = [0.0, 0.1]\ntest = [0.0, 0.2]\nkinds = [\"pause\", \"skip\"]\n",
        );
        text
    })
}

proptest! {
    #![proptest_config(config(512))]

    #[test]
    fn task_files(which in any::<usize>(), ms in mutations()) {
        let (name, text) = &task_texts()[which % task_texts().len()];
        let t = lossy(&mutate(text, &ms));
        if let Ok(task) = load_task(&t, name) {
            use_task(&task);
        }
        if let Ok(task) = htm::Task::from_toml(&t, name) {
            use_task(&task);
        }
    }

    #[test]
    fn task_files_from_arbitrary_bytes(b in prop::collection::vec(any::<u8>(), 0..600)) {
        if let Ok(task) = htm::Task::from_toml(&lossy(&b), "bytes.toml") {
            use_task(&task);
        }
    }

    #[test]
    fn model_files(ms in mutations(), b in prop::collection::vec(any::<u8>(), 0..300)) {
        for text in [lossy(&mutate(&models().0, &ms)), lossy(&b)] {
            if let Ok(m) = hmm_core::BernoulliHmm::from_json(&text) {
                prop_assert_eq!(hmm_core::BernoulliHmm::from_json(&m.to_json()).unwrap(), m);
            }
        }
    }

    #[test]
    fn behaviour_files(ms in mutations(), b in prop::collection::vec(any::<u8>(), 0..300)) {
        for text in [lossy(&mutate(&models().1, &ms)), lossy(&b)] {
            if let Ok(m) = labels::BehaviourModel::from_json(&text) {
                prop_assert_eq!(labels::BehaviourModel::from_json(&m.to_json()).unwrap().table(), m.table());
            }
        }
    }

    #[test]
    fn leaves_files(ms in mutations(), b in prop::collection::vec(any::<u8>(), 0..300)) {
        for text in [lossy(&mutate(&models().2, &ms)), lossy(&b)] {
            if let Ok(m) = task_hmm::LeafModel::from_json(&text) {
                prop_assert_eq!(task_hmm::LeafModel::from_json(&m.to_json()).unwrap(), m);
            }
        }
    }

    #[test]
    fn experiment_configs(ms in mutations(), b in prop::collection::vec(any::<u8>(), 0..400)) {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/fuzzed.toml");
        for text in [lossy(&mutate(experiment_config(), &ms)), lossy(&b)] {
            let _ = xtask::experiment::check_config(&text, &path);
        }
    }
}

/// The unmutated inputs are valid: the properties above test parsers on
/// inputs near valid ones, not only on garbage.
#[test]
fn the_seeds_of_the_fuzzing_are_valid() {
    for (name, text) in task_texts() {
        load_task(text, name).unwrap();
    }
    let (m, b, l) = models();
    hmm_core::BernoulliHmm::from_json(m).unwrap();
    labels::BehaviourModel::from_json(b).unwrap();
    task_hmm::LeafModel::from_json(l).unwrap();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/fuzzed.toml");
    xtask::experiment::check_config(experiment_config(), &path).unwrap();
}

/// The mutations keep some inputs valid, so that the fuzzing also reaches
/// what a parser does with the values it accepts.
#[test]
fn some_mutated_inputs_stay_valid() {
    let (mut tasks, mut hmms, mut configs) = (0, 0, 0);
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/fuzzed.toml");
    for i in 0..400usize {
        let m = [Mutation((i % 8) as u8, i.wrapping_mul(7919), b' ', i)];
        let (name, text) = &task_texts()[i % task_texts().len()];
        tasks += usize::from(load_task(&lossy(&mutate(text, &m)), name).is_ok());
        hmms += usize::from(hmm_core::BernoulliHmm::from_json(&lossy(&mutate(&models().0, &m))).is_ok());
        configs +=
            usize::from(xtask::experiment::check_config(&lossy(&mutate(experiment_config(), &m)), &path).is_ok());
    }
    assert!(tasks >= 20 && hmms >= 20 && configs >= 20, "valid after mutation: {tasks}, {hmms}, {configs} of 400");
}

/// A count the input claims but does not show is an error, not an
/// allocation of that size.
#[test]
fn claimed_sizes_are_checked_against_the_values_shown() {
    let (m, _, l) = models();
    let huge = "1000000000000";
    let v: serde_json::Value = serde_json::from_str(m).unwrap();
    for key in ["n_states", "n_features"] {
        let mut bad = v.clone();
        bad[key] = serde_json::json!(1_000_000_000_000u64);
        let e = hmm_core::BernoulliHmm::from_json(&bad.to_string()).unwrap_err().to_string();
        assert!(e.contains(huge), "{key}: {e}");
    }
    let mut bad: serde_json::Value = serde_json::from_str(l).unwrap();
    bad["duration_states"] = serde_json::json!(1_000_000_000_000u64);
    assert!(task_hmm::LeafModel::from_json(&bad.to_string()).is_err());
    let mut bad: serde_json::Value = serde_json::from_str(l).unwrap();
    bad["n_features"] = serde_json::json!(1_000_000_000_000u64);
    assert!(task_hmm::LeafModel::from_json(&bad.to_string()).is_err());
}
