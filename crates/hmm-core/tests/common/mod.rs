//! Shared helpers: brute-force enumeration oracle and random models.
#![allow(dead_code)]

use hmm_core::{BernoulliHmm, Mat, Sequence};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

/// proptest configuration with a fixed seed and no regression files.
pub fn config(cases: u32) -> Config {
    Config { cases, rng_seed: RngSeed::Fixed(0x5eed), failure_persistence: None, ..Config::default() }
}

/// Everything about a sequence, by enumerating all K^T state paths.
pub struct Brute {
    pub loglik: f64,
    pub gamma: Vec<Vec<f64>>,
    pub xi: Vec<Vec<f64>>,
    pub best_path: Vec<usize>,
    pub best_logp: f64,
}

pub fn brute(m: &BernoulliHmm, s: &Sequence) -> Brute {
    let (k, t_len) = (m.n_states(), s.len());
    let a = m.transitions();
    let e = m.emission();
    let emit = |st: usize, t: usize| -> f64 {
        s.frame(t).iter().enumerate().map(|(f, &y)| if y == 1 { e[(st, f)] } else { 1.0 - e[(st, f)] }).product()
    };
    let mut total = 0.0;
    let mut gamma = vec![vec![0.0; k]; t_len];
    let mut xi = vec![vec![0.0; k]; k];
    let mut best_p = -1.0;
    let mut best_path = vec![0; t_len];
    let n_paths = k.pow(t_len as u32);
    for code in 0..n_paths {
        let mut path = vec![0; t_len];
        let mut c = code;
        for st in path.iter_mut().rev() {
            *st = c % k;
            c /= k;
        }
        let mut p = m.start()[path[0]] * emit(path[0], 0);
        for t in 1..t_len {
            p *= a[(path[t - 1], path[t])] * emit(path[t], t);
        }
        total += p;
        for t in 0..t_len {
            gamma[t][path[t]] += p;
        }
        for t in 1..t_len {
            xi[path[t - 1]][path[t]] += p;
        }
        if p > best_p {
            best_p = p;
            best_path = path;
        }
    }
    for row in gamma.iter_mut() {
        row.iter_mut().for_each(|v| *v /= total);
    }
    for row in xi.iter_mut() {
        row.iter_mut().for_each(|v| *v /= total);
    }
    Brute { loglik: total.ln(), gamma, xi, best_path, best_logp: best_p.ln() }
}

/// Log-probability of a given path (for comparing Viterbi ties).
pub fn path_logp(m: &BernoulliHmm, s: &Sequence, path: &[usize]) -> f64 {
    let e = m.emission();
    let a = m.transitions();
    let emit = |st: usize, t: usize| -> f64 {
        s.frame(t).iter().enumerate().map(|(f, &y)| if y == 1 { e[(st, f)] } else { 1.0 - e[(st, f)] }).product()
    };
    let mut p = m.start()[path[0]] * emit(path[0], 0);
    for t in 1..path.len() {
        p *= a[(path[t - 1], path[t])] * emit(path[t], t);
    }
    p.ln()
}

fn simplex(k: usize) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(0.05f64..1.0, k).prop_map(|v| {
        let s: f64 = v.iter().sum();
        v.into_iter().map(|x| x / s).collect()
    })
}

/// A random model with `k` states and `f` features, strictly positive parameters.
pub fn model(k: usize, f: usize) -> impl Strategy<Value = BernoulliHmm> {
    (
        simplex(k),
        prop::collection::vec(simplex(k), k),
        prop::collection::vec(prop::collection::vec(0.02f64..0.98, f), k),
    )
        .prop_map(|(s, t, e)| BernoulliHmm::from_rows(&s, &t, &e).unwrap())
}

/// A random binary sequence of `t` frames of `f` features.
pub fn sequence(t: usize, f: usize) -> impl Strategy<Value = Sequence> {
    prop::collection::vec(0u8..=1, t * f).prop_map(move |v| Sequence::new(f, v).unwrap())
}

/// A tiny model with one sequence: K <= 3, F <= 3, T <= 6.
pub fn tiny_case() -> impl Strategy<Value = (BernoulliHmm, Sequence)> {
    (1usize..=3, 1usize..=3, 1usize..=6).prop_flat_map(|(k, f, t)| (model(k, f), sequence(t, f)))
}

pub fn max_abs_diff(a: &Mat<f64>, b: &[Vec<f64>]) -> f64 {
    let mut d: f64 = 0.0;
    for (i, row) in b.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            d = d.max((a[(i, j)] - v).abs());
        }
    }
    d
}
