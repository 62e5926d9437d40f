//! Values worked out by hand for code that mutation testing found no test
//! for (docs/MUTANTS.md).

use htm::{Loc, Task};

fn chair() -> Task {
    load("chair.toml")
}

fn load(name: &str) -> Task {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    let text = std::fs::read_to_string(dir.join(name)).unwrap();
    htm::load(&text, name, |inc, _| Ok((std::fs::read_to_string(dir.join(inc)).unwrap(), inc.to_owned()))).unwrap()
}

/// `Loc::of` counts lines and characters; an offset inside a character
/// moves back to its first byte, one past the end to the end.
#[test]
fn locations_by_hand() {
    // Bytes: a = 0, é = 1..3, '\n' = 3, b = 4, ü = 5..7.
    let text = "aé\nbü";
    let at = |o| {
        let l = Loc::of("f", text, o);
        (l.line, l.col)
    };
    assert_eq!(at(0), (1, 1));
    assert_eq!(at(1), (1, 2));
    assert_eq!(at(2), (1, 2), "inside é: back to its first byte");
    assert_eq!(at(3), (1, 3));
    assert_eq!(at(4), (2, 1));
    assert_eq!(at(6), (2, 2), "inside ü");
    assert_eq!(at(7), (2, 3));
    assert_eq!(at(100), (2, 3), "past the end: the end");
    assert_eq!(Loc::of("f", text, 6).to_string(), "f:2:2");
}

/// The number of leaves done, and the execution chain never empty.
#[test]
fn leaves_done_and_chain_size_by_hand() {
    let t = chair();
    let mut s = t.initial_state();
    assert_eq!(s.n_done(), 0);
    for i in 1..=3 {
        let leaf = t.next_leaves(&s)[0].0;
        s = t.advance(&s, leaf);
        assert_eq!(s.n_done(), i);
        assert_eq!(s.done().count(), i);
    }
    let chain = t.execution_chain(1_000_000).unwrap();
    assert!(!chain.is_empty());
    assert_eq!(chain.len(), chain.states.len());
}

/// A name defined in a file and in a file it includes: the error is at the
/// included definition and names the first one (line 2 of the main file).
#[test]
fn duplicates_across_includes_name_both_places() {
    let main = "root = \"s\"\n[leaves.a]\ninclude = [\"more.toml\"]\n[nodes.s]\nsequential = [\"a\"]\n";
    let main = main.replace("include = [\"more.toml\"]\n", "");
    let main = format!("include = [\"more.toml\"]\n{main}");
    for (more, line) in [("[leaves.a]\n", 1), ("[leaves.b]\n[nodes.a]\nsequential = [\"b\"]\n", 2)] {
        let e = htm::load(&main, "main.toml", |_, _| Ok((more.to_owned(), "more.toml".to_owned()))).unwrap_err();
        match &e {
            htm::HtmError::DuplicateName { name, loc, first } => {
                assert_eq!(name, "a");
                assert_eq!((loc.origin.as_str(), loc.line), ("more.toml", line), "{e}");
                assert_eq!((first.origin.as_str(), first.line), ("main.toml", 3), "{e}");
            }
            _ => panic!("{e}"),
        }
    }
}

/// Signatures of unequal length: the error is at the leaf that differs.
#[test]
fn unequal_signatures_are_located_at_the_leaf() {
    let text = "root = \"s\"\n[leaves.a]\nsignature = [0.5]\n[leaves.b]\nsignature = [0.5]\n\
                [leaves.c]\nsignature = [0.5, 0.5]\n[nodes.s]\nsequential = [\"a\", \"b\", \"c\"]\n";
    match Task::from_toml(text, "t.toml").unwrap_err() {
        htm::HtmError::BadSignature { leaf, loc, .. } => assert_eq!((leaf.as_str(), loc.line), ("c", 6)),
        e => panic!("{e}"),
    }
}

/// The authors' rules as the file writes them, and the probability of a
/// trajectory by name: the chair's 48 trajectories are equally likely.
#[test]
fn rules_and_probabilities_by_name() {
    let t = load("chair_authors.toml");
    let rules: Vec<(String, Vec<String>, bool)> = t
        .rules()
        .iter()
        .map(|r| (r.behaviour.clone(), r.first_of.iter().map(|&l| t.leaves()[l].name.clone()).collect(), r.last_leaf))
        .collect();
    let legs = (1..=4).map(|i| format!("assemble_leg_{i}")).collect();
    assert_eq!(rules, [("bring_screwdriver".to_owned(), legs, false), ("clean_up".to_owned(), vec![], true)]);
    assert!(chair().rules().is_empty());
    let c = chair();
    let first = c.enumerate(100).unwrap()[0].0.clone();
    let names: Vec<&str> = first.iter().map(|&l| c.leaves()[l].name.as_str()).collect();
    let p = c.probability_of_names(&names).unwrap();
    assert!((p - 1.0 / 48.0).abs() < 1e-16, "{p}");
    let mut wrong = names.clone();
    wrong.swap(0, 1);
    assert_eq!(c.probability_of_names(&wrong).unwrap(), 0.0, "{wrong:?}");
    assert!(matches!(c.probability_of_names(&["no_such_leaf"]), Err(htm::HtmError::UnknownLeaf { .. })));
}

/// The text of a task, written out by hand: the tree indented by depth,
/// weights normalised, each leaf's own behaviours, the rules, the kinds.
#[test]
fn display_by_hand() {
    let t = Task::from_toml(
        "root = \"r\"\n[kinds]\nk = [\"a\", \"c\"]\nm = [\"b\"]\n[leaves.a]\nbehaviours = [\"x\"]\n[leaves.b]\n[leaves.c]\n\
         [behaviours.y]\nfirst_of = [\"a\", \"b\"]\nlast_leaf = true\n[behaviours.z]\nlast_leaf = true\n\
         [nodes.r]\nsequential = [\"p\", \"c\"]\n[nodes.p]\nalternative = [\"a\", \"b\"]\nweights = [1, 3]\n",
        "t.toml",
    )
    .unwrap();
    assert_eq!(
        t.to_string(),
        "r (sequential)\n  p (alternative, weights 0.250 0.750)\n    - a  [x]\n    - b\n  - c\n\
         behaviour y: on the first of a, b and on the last leaf\nbehaviour z: on the last leaf\n\
         kind k (one signature): a, c\nkind m (one signature): b\n"
    );
}

/// The behaviours due along a trajectory, by hand on a task of three
/// leaves (`r` = `p` then `c`, `p` = `a` or `b`): `a`'s own `x`; `y` on the
/// first of `a`, `b` and on the last leaf; `z` on the last leaf.
#[test]
fn behaviours_along_by_hand() {
    let t = Task::from_toml(
        "name = \"three\"\nroot = \"r\"\n[leaves.a]\nbehaviours = [\"x\"]\n[leaves.b]\n[leaves.c]\n\
         [behaviours.y]\nfirst_of = [\"a\", \"b\"]\nlast_leaf = true\n[behaviours.z]\nlast_leaf = true\n\
         [nodes.r]\nsequential = [\"p\", \"c\"]\n[nodes.p]\nalternative = [\"a\", \"b\"]\n",
        "t.toml",
    )
    .unwrap();
    assert_eq!(t.name(), "three");
    let ids = |names: &[&str]| t.ids(names).unwrap();
    assert_eq!(t.behaviours_along(&ids(&["a", "c"])), [vec!["x", "y"], vec!["y", "z"]]);
    assert_eq!(t.behaviours_along(&ids(&["b", "c"])), [vec!["y"], vec!["y", "z"]]);
    // A prefix: nothing is complete yet.
    assert_eq!(t.behaviours_along(&ids(&["b"])), [vec!["y"]]);
    assert!(t.behaviours_along(&[]).is_empty());
    // Without a `name`, the task is named by its root.
    let unnamed = Task::from_toml("root = \"s\"\n[leaves.a]\n[nodes.s]\nsequential = [\"a\"]\n", "u.toml").unwrap();
    assert_eq!(unnamed.name(), "s");
}

/// A kind defined in a file and again in a file it includes.
#[test]
fn a_kind_defined_twice_across_includes_names_both_places() {
    let main =
        "include = [\"more.toml\"]\nroot = \"s\"\n[kinds]\nk = [\"a\"]\n[leaves.a]\n[nodes.s]\nsequential = [\"a\"]\n";
    let more = "[kinds]\nk = [\"a\"]\n";
    let e = htm::load(main, "main.toml", |_, _| Ok((more.to_owned(), "more.toml".to_owned()))).unwrap_err();
    match &e {
        htm::HtmError::DuplicateName { name, loc, first } => {
            assert_eq!(name, "k");
            assert_eq!((loc.origin.as_str(), first.origin.as_str()), ("more.toml", "main.toml"), "{e}");
        }
        _ => panic!("{e}"),
    }
    // Kinds of other names merge.
    let main = "include = [\"more.toml\"]\nroot = \"s\"\n[kinds]\nk = [\"a\"]\n[leaves.a]\n[leaves.b]\n\
                [nodes.s]\nsequential = [\"a\", \"b\"]\n";
    let other = "[kinds]\nm = [\"b\"]\n";
    let t = htm::load(main, "main.toml", |_, _| Ok((other.to_owned(), "more.toml".to_owned()))).unwrap();
    assert!(t.to_string().ends_with("kind k (one signature): a\nkind m (one signature): b\n"), "{t}");
}

/// The execution chain as flat arrays, by hand: `r` = (`a` or `b`, weights
/// 1 and 3) then `c`. States breadth-first: the initial one, after `a`,
/// after `b`, after `a c`, after `b c` (the last two complete).
#[test]
fn flat_edges_by_hand() {
    let t = Task::from_toml(
        "root = \"r\"\n[leaves.a]\n[leaves.b]\n[leaves.c]\n[nodes.r]\nsequential = [\"p\", \"c\"]\n\
         [nodes.p]\nalternative = [\"a\", \"b\"]\nweights = [1, 3]\n",
        "t.toml",
    )
    .unwrap();
    let chain = t.execution_chain(100).unwrap();
    let (first, edges) = chain.flat_edges();
    assert_eq!(first, [0, 2, 3, 4, 4, 4]);
    let id = |n| t.leaf_id(n).unwrap();
    let got: Vec<(usize, usize, f64)> = edges.iter().map(|e| (e.leaf, e.to, e.probability)).collect();
    assert_eq!(got, [(id("a"), 1, 0.25), (id("b"), 2, 0.75), (id("c"), 3, 1.0), (id("c"), 4, 1.0)]);
}
