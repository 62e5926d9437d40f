//! Values worked out by hand for code that mutation testing found no test
//! for (docs/MUTANTS.md).

use hmm_core::Sequence;
use htm::Task;
use labels::{BayesFloor, Decision};
use obsgen::{ObsConfig, Signatures, seed};

fn floor_of(task: &Task, n_features: usize) -> BayesFloor {
    let sigs = Signatures::for_task(task, n_features, &mut seed::rng(1)).unwrap();
    let per_leaf = sigs.for_leaves(task).unwrap();
    BayesFloor::new(task, &per_leaf, &task.behaviours(), &ObsConfig::new(n_features)).unwrap()
}

/// Offered only strictly above the threshold, for the argmax rule too.
#[test]
fn argmax_offers_strictly_above_the_threshold() {
    assert_eq!(Decision::Argmax(0.6).decide(&[0.4, 0.6]), [false, false]);
    assert_eq!(Decision::Argmax(0.59).decide(&[0.4, 0.6]), [false, true]);
}

/// The chair's sizes, counted by hand. A parallel node runs its children
/// one whole child at a time, in any order, so an execution state is the set
/// of legs done and at most one leg gathered but not assembled: with k legs
/// done, C(4, k) (1 + 4 - k) states: 5 + 16 + 18 + 8 + 1 = 48; then the seat
/// and the back the same way, 3 + 4 + 1 = 8 states, one of them the
/// all-legs-done state: 55. Filter states: one per (state, leaf it can
/// execute) pair (one frame per leaf) plus the state before the first leaf.
/// With k legs done and none in progress, 4 - k gathers; in progress, the one
/// assembly: 8 + 24 + 24 + 8 = 64 pairs for the legs, 2 + 2 + 2 + 2 = 8 for
/// the top: 72, and 73 states.
#[test]
fn floor_sizes_of_the_chair_by_hand() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    let text = std::fs::read_to_string(dir.join("chair.toml")).unwrap();
    let task =
        htm::load(&text, "chair.toml", |inc, _| Ok((std::fs::read_to_string(dir.join(inc)).unwrap(), inc.to_owned())))
            .unwrap();
    let floor = floor_of(&task, 5);
    assert_eq!(floor.n_states(), 55);
    assert_eq!(floor.n_filter_states(), 73);
}

/// An alternative of `a` then `b`, or `c`, with exact signatures: `a` and
/// `c` always show 1, `b` always 0. Frames: the start row, 1, 1, 0.
/// Step 1: `a` or `c`, one half each. Step 2: a 1 is impossible (`b` shows
/// 0, `c` has ended), so the prior is carried: it holds only `b`, with half
/// the mass (the other half ended with `c`), renormalised to 1. Step 3: every
/// trajectory has ended, the prior holds nothing, and the belief is kept.
#[test]
fn impossible_frames_carry_the_renormalised_prior_or_the_belief() {
    let task = Task::from_toml(
        "root = \"r\"\n[leaves.a]\nbehaviours = [\"x\"]\nsignature = [1.0]\n[leaves.b]\nbehaviours = [\"y\"]\n\
         signature = [0.0]\n[leaves.c]\nbehaviours = [\"z\"]\nsignature = [1.0]\n\
         [nodes.ab]\nsequential = [\"a\", \"b\"]\n[nodes.r]\nalternative = [\"ab\", \"c\"]\n",
        "exact.toml",
    )
    .unwrap();
    let floor = floor_of(&task, 1);
    let now = floor.predict(&Sequence::from_rows(&[[0u8], [1], [1], [0]]).unwrap(), 0).unwrap();
    assert_eq!(task.behaviours(), ["x", "y", "z"]);
    assert_eq!(now[1], [0.5, 0.0, 0.5]);
    assert_eq!(now[2], [0.0, 1.0, 0.0]);
    assert_eq!(now[3], [0.0, 1.0, 0.0]);
}

/// 1,200 features, `a` and `b` in either order, `a` showing each with 0.4
/// and `b` with 0.6; an all-zero frame at step 1 makes `a` more likely by
/// (0.6 / 0.4)^1200 = 10^211: P(x) = 1 / (1 + (2/3)^1200), which is 1.0 in
/// f64, and P(y) = (2/3)^1200 / (1 + (2/3)^1200) = 4.9e-212. The frame's likelihoods (e^-613 and e^-1100) underflow unless taken
/// relative to the largest.
#[test]
fn the_floor_weighs_very_unlikely_frames_without_underflow() {
    let sig = |p: f64| format!("[{}]", vec![p.to_string(); 1200].join(", "));
    let task = Task::from_toml(
        &format!(
            "root = \"r\"\n[leaves.a]\nbehaviours = [\"x\"]\nsignature = {}\n[leaves.b]\nbehaviours = [\"y\"]\n\
             signature = {}\n[nodes.r]\nparallel = [\"a\", \"b\"]\n",
            sig(0.4),
            sig(0.6)
        ),
        "wide.toml",
    )
    .unwrap();
    let floor = floor_of(&task, 1200);
    let frames = vec![vec![0u8; 1200]; 2];
    let now = floor.predict(&Sequence::from_rows(&frames).unwrap(), 0).unwrap();
    assert_eq!(now[1][0], 1.0);
    let y = (2f64 / 3.0).powi(1200);
    // 1,200 logarithms summed: a relative error of about 1e-11.
    assert!((now[1][1] - y).abs() < 1e-9 * y, "{:e} against {y:e}", now[1][1]);
}

/// Two behaviours and a state no step visits: its row is the marginals
/// counted by hand (x on 2 of 4 steps, y on 1), the names and the state
/// count are the model's, and a model with another state count is refused.
#[test]
fn unvisited_rows_names_and_sizes_by_hand() {
    use hmm_core::BernoulliHmm;
    use labels::{BehaviourModel, Fallback, LabelError};
    let m = BernoulliHmm::from_rows(
        &[0.5, 0.5, 0.0],
        &[vec![0.5, 0.5, 0.0], vec![0.5, 0.5, 0.0], vec![0.0, 0.0, 1.0]],
        &[vec![0.9], vec![0.1], vec![0.5]],
    )
    .unwrap();
    let s = Sequence::from_rows(&[[1u8], [0], [1], [1]]).unwrap();
    let l = vec![vec![true, false], vec![false, true], vec![true, false], vec![false, false]];
    let bm =
        BehaviourModel::estimate(&m, vec!["x".into(), "y".into()], &[(&s, l.as_slice())], Fallback::Marginal).unwrap();
    assert_eq!(bm.unvisited_states(), [2]);
    assert_eq!(bm.table()[2], [0.5, 0.25]);
    assert_eq!(bm.behaviours(), ["x", "y"]);
    assert_eq!(bm.n_states(), 3);
    let two = BernoulliHmm::from_rows(&[0.5, 0.5], &[vec![0.5, 0.5], vec![0.5, 0.5]], &[vec![0.9], vec![0.1]]).unwrap();
    assert_eq!(bm.predict(&two, &s, 1), Err(LabelError::StateMismatch { expected: 2, found: 3 }));
    assert!(matches!(bm.online(&two, 1), Err(LabelError::StateMismatch { expected: 2, found: 3 })));
}

/// A behaviour file of another format or another version is refused, each
/// on its own.
#[test]
fn behaviour_files_of_another_format_or_version_are_refused() {
    use labels::{BehaviourModel, LabelError};
    let good = BehaviourModel::from_table(vec!["x".into()], &[vec![0.25]]).unwrap().to_json();
    assert_eq!(BehaviourModel::from_json(&good).unwrap().table(), [[0.25]]);
    let v: serde_json::Value = serde_json::from_str(&good).unwrap();
    for (key, value) in [("version", serde_json::json!(2)), ("format", serde_json::json!("other"))] {
        let mut bad = v.clone();
        bad[key] = value;
        let e = BehaviourModel::from_json(&bad.to_string()).unwrap_err();
        assert!(matches!(&e, LabelError::Format { message } if message.contains("expected format")), "{key}: {e}");
    }
}
