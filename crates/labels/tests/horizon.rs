//! Prediction horizons against brute force: every path of states over the
//! next `h` frames enumerated, each weighed by its transitions and the
//! probability that a behaviour is due at none of its frames.

use hmm_core::{BernoulliHmm, Mat, Sequence};
use labels::BehaviourModel;

#[test]
fn horizon_probabilities_equal_enumeration() {
    let a = Mat::from_fn(3, 3, |i, j| [[0.6, 0.3, 0.1], [0.2, 0.5, 0.3], [0.25, 0.25, 0.5]][i][j]);
    let e = Mat::from_fn(3, 2, |i, j| [[0.9, 0.2], [0.3, 0.7], [0.5, 0.5]][i][j]);
    let m = BernoulliHmm::new(vec![0.5, 0.3, 0.2], a.clone(), e).unwrap();
    let table = vec![vec![0.1, 0.8], vec![0.7, 0.0], vec![0.4, 0.3]];
    let bm = BehaviourModel::from_table(vec!["x".into(), "y".into()], &table).unwrap();
    let seq = Sequence::new(2, vec![1, 0, 0, 1, 1, 1, 0, 0, 1, 0]).unwrap();
    let filtered = m.filter(&seq).unwrap().filtered;
    for h in [0, 1, 2, 4] {
        let got = bm.predict_within(&m, &seq, &bm.horizon(&m, h).unwrap()).unwrap();
        // The streaming predictor gives the same rows, frame by frame.
        let mut online = bm.online_within(&m, h).unwrap();
        for (t, row) in got.iter().enumerate() {
            assert_eq!(&online.update(seq.frame(t)).unwrap(), row);
        }
        assert_eq!(got.len(), seq.len() - 1);
        for (t, row) in got.iter().enumerate() {
            for u in 0..2 {
                // P(u due at none of the next h frames), path by path.
                let mut none = 0.0;
                for code in 0..3usize.pow(h as u32) {
                    let path: Vec<usize> = (0..h).map(|s| code / 3usize.pow(s as u32) % 3).collect();
                    for i0 in 0..3 {
                        let mut w = filtered[(t, i0)];
                        let mut prev = i0;
                        for &j in &path {
                            w *= a[(prev, j)] * (1.0 - table[j][u]);
                            prev = j;
                        }
                        none += w;
                    }
                }
                assert!((row[u] - (1.0 - none)).abs() < 1e-12, "h {h} t {t} u {u}: {} vs {}", row[u], 1.0 - none);
            }
        }
    }
}

/// The floor's horizon counts the frames after a trajectory as due nothing
/// (they are not frames of it), by hand: a sequence of two leaves, `a` due
/// `x` and `b` due `y`, one frame each after the start row. After the
/// start row both are due within two frames; after `a`'s frame only `y`
/// (`b`'s frame, then the trajectory is over).
#[test]
fn the_floors_horizon_ends_with_the_trajectory() {
    let task = htm::Task::from_toml(
        "root = \"r\"\n[leaves.a]\nbehaviours = [\"x\"]\n[leaves.b]\nbehaviours = [\"y\"]\n\
         [nodes.r]\nsequential = [\"a\", \"b\"]\n",
        "two.toml",
    )
    .unwrap();
    let (sa, sb) = ([0.9, 0.1], [0.2, 0.8]);
    let floor = labels::BayesFloor::new(&task, &[&sa, &sb], &task.behaviours(), &obsgen::ObsConfig::new(2)).unwrap();
    let seq = Sequence::from_rows(&[[0u8, 0], [1, 0], [0, 1]]).unwrap();
    let rows = floor.predict_within(&seq, &floor.horizon(2)).unwrap();
    assert_eq!(rows.len(), 2);
    for (row, want) in rows.iter().zip([[1.0, 1.0], [0.0, 1.0]]) {
        for (x, w) in row.iter().zip(want) {
            assert!((x - w).abs() < 1e-12, "{rows:?}");
        }
    }
}
