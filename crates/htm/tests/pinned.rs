//! Values worked out by hand for code that mutation testing found no test
//! for (docs/MUTANTS.md).

use htm::{Loc, Task};

fn chair() -> Task {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    let text = std::fs::read_to_string(dir.join("chair.toml")).unwrap();
    htm::load(&text, "chair.toml", |inc, _| Ok((std::fs::read_to_string(dir.join(inc)).unwrap(), inc.to_owned())))
        .unwrap()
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
