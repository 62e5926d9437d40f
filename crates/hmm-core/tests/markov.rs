//! The one inference API, [`HiddenMarkov`], against brute force: the same
//! generic code run on a [`BernoulliHmm`], on an [`Hmm`] with a Bernoulli
//! emission and on a [`SparseHmm`] with every edge, each on the frames as a
//! [`Sequence`] and as a [`Recording`], equals the enumeration of every
//! state path; the online filter of each equals its offline filter; bad
//! values are refused by name.
#![allow(clippy::needless_range_loop)]

use crate::common;

use common::*;
use hmm_core::emission::{Bernoulli, Emission};
use hmm_core::{
    BernoulliHmm, Frames, HiddenMarkov, Hmm, HmmError, Marginals, Online, Par, Recording, Sequence, SparseHmm,
};
use proptest::prelude::*;

/// What the generic API says of one sequence.
#[derive(Debug)]
struct Seen {
    loglik: f64,
    filtered_last: Vec<f64>,
    smoothed: Vec<Vec<f64>>,
    path: Vec<usize>,
    path_logp: f64,
    decode: Vec<usize>,
    online: Vec<f64>,
    online_loglik: f64,
    ahead: Vec<f64>,
}

/// Every method of the trait on `seq`, through generic code only.
fn seen<M: HiddenMarkov, S: Frames + Clone>(m: &M, seq: &S, frames: &[Vec<f64>]) -> Seen {
    // Batched and single calls agree (the dense engine's to rounding: faer
    // picks its kernels by the batch's shape).
    let lls = m.log_likelihoods(&[seq.clone(), seq.clone()], Par::Seq).unwrap();
    let loglik = m.log_likelihood(seq).unwrap();
    assert!(lls.iter().all(|&l| close(l, loglik)), "{}", std::any::type_name::<M>());
    let filtered = m.filter(seq).unwrap();
    assert_eq!(filtered.log_likelihood, loglik);
    let posterior = m.posterior(seq).unwrap();
    assert!((posterior.log_likelihood() - loglik).abs() <= 1e-12 * loglik.abs().max(1.0));
    let sm = posterior.smoothed();
    let smoothed = (0..sm.nrows()).map(|t| (0..sm.ncols()).map(|j| sm[(t, j)]).collect()).collect();
    let path = m.viterbi(seq).unwrap();
    let mut online = m.online();
    for frame in frames {
        online.update_values(frame).unwrap();
    }
    assert_eq!(online.steps(), frames.len());
    let ahead = m.propagate(online.belief(), 2);
    assert_eq!(online.predict(2), ahead);
    let t_last = filtered.filtered.nrows() - 1;
    Seen {
        loglik,
        filtered_last: (0..m.n_states()).map(|j| filtered.filtered[(t_last, j)]).collect(),
        smoothed,
        path: path.states,
        path_logp: path.log_probability,
        decode: m.posterior_decode(seq).unwrap(),
        online: online.belief().to_vec(),
        online_loglik: online.log_likelihood(),
        ahead,
    }
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(1.0)
}

fn rows_close(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-9)
}

/// The three model types of one Bernoulli model.
fn three(m: &BernoulliHmm) -> (Hmm, SparseHmm) {
    let dense = Hmm::new(
        m.start().to_vec(),
        m.transitions().to_owned(),
        Emission::Bernoulli(Bernoulli::new(m.emission().to_owned()).unwrap()),
    )
    .unwrap();
    (dense, SparseHmm::from_dense(m))
}

fn as_recording(s: &Sequence) -> Recording {
    let values = (0..s.len()).flat_map(|t| s.frame(t).iter().map(|&y| f64::from(y))).collect();
    Recording::new(s.n_features(), values).unwrap()
}

fn check(seen: &Seen, b: &Brute, m: &BernoulliHmm, seq: &Sequence) -> Result<(), TestCaseError> {
    prop_assert!(close(seen.loglik, b.loglik), "{} vs {}", seen.loglik, b.loglik);
    prop_assert!(close(seen.online_loglik, b.loglik));
    let t_len = seq.len();
    for t in 0..t_len {
        prop_assert!(rows_close(&seen.smoothed[t], &b.gamma[t]), "t = {t}: {:?} vs {:?}", seen.smoothed[t], b.gamma[t]);
    }
    // The last filtered row is the last smoothed one.
    prop_assert!(rows_close(&seen.filtered_last, &b.gamma[t_len - 1]));
    prop_assert!(rows_close(&seen.online, &b.gamma[t_len - 1]));
    // p A A by hand.
    let a = m.transitions();
    let k = m.n_states();
    let once: Vec<f64> = (0..k).map(|j| (0..k).map(|i| b.gamma[t_len - 1][i] * a[(i, j)]).sum()).collect();
    let twice: Vec<f64> = (0..k).map(|j| (0..k).map(|i| once[i] * a[(i, j)]).sum()).collect();
    prop_assert!(rows_close(&seen.ahead, &twice));
    // Viterbi: the enumeration's best log-probability (a tie may pick
    // another path of the same probability).
    prop_assert!(close(seen.path_logp, b.best_logp));
    prop_assert!(close(path_logp(m, seq, &seen.path), b.best_logp));
    let argmax: Vec<usize> =
        b.gamma.iter().map(|row| (0..k).fold(0, |best, j| if row[j] > row[best] + 1e-12 { j } else { best })).collect();
    for t in 0..t_len {
        let (d, e) = (seen.decode[t], argmax[t]);
        prop_assert!(d == e || (b.gamma[t][d] - b.gamma[t][e]).abs() <= 1e-12, "t = {t}");
    }
    Ok(())
}

proptest! {
    #![proptest_config(config(96))]

    /// Every model type, on either kind of frames, through the trait alone:
    /// the brute-force enumeration's log-likelihood, smoothed and filtered
    /// marginals, Viterbi probability, posterior decoding, online belief
    /// and the belief pushed two frames ahead.
    #[test]
    fn every_model_type_is_the_enumeration_through_the_trait((m, seq) in tiny_case()) {
        let b = brute(&m, &seq);
        let rec = as_recording(&seq);
        let frames: Vec<Vec<f64>> = (0..seq.len()).map(|t| seq.frame(t).iter().map(|&y| f64::from(y)).collect()).collect();
        let (dense, sparse) = three(&m);
        for s in [
            seen(&m, &seq, &frames),
            seen(&m, &rec, &frames),
            seen(&dense, &seq, &frames),
            seen(&dense, &rec, &frames),
            seen(&sparse, &seq, &frames),
            seen(&sparse, &rec, &frames),
        ] {
            check(&s, &b, &m, &seq)?;
        }
        // The expectation one frame ahead is the adjoint of the push.
        let v: Vec<f64> = (0..m.n_states()).map(|j| j as f64 + 0.5).collect();
        let p = m.propagate(&b.gamma[0], 1);
        let lhs: f64 = b.gamma[0].iter().zip(HiddenMarkov::expect_next(&dense, &v)).map(|(x, y)| x * y).sum();
        let rhs: f64 = p.iter().zip(&v).map(|(x, y)| x * y).sum();
        prop_assert!(close(lhs, rhs));
        prop_assert_eq!(HiddenMarkov::expect_next(&sparse, &v).len(), m.n_states());
    }
}

/// A [`BernoulliHmm`] given recordings: 0 and 1 are read as frames, any
/// other value (a missing one included) is refused naming its sequence,
/// frame and feature; an [`Hmm`] with the same Bernoulli emission
/// marginalises the missing value instead.
#[test]
fn a_bernoulli_model_refuses_values_it_cannot_emit_by_name() {
    let m = BernoulliHmm::from_rows(&[0.6, 0.4], &[vec![0.7, 0.3], vec![0.2, 0.8]], &[vec![0.9, 0.2], vec![0.1, 0.6]])
        .unwrap();
    let good = Recording::new(2, vec![1.0, 0.0, 0.0, 1.0]).unwrap();
    for (value, what) in [(0.5, "a fraction"), (f64::NAN, "a missing value"), (2.0, "a count")] {
        let bad = Recording::new(2, vec![1.0, 0.0, 0.0, value]).unwrap();
        let err = HiddenMarkov::log_likelihoods(&m, &[good.clone(), bad], Par::Seq).unwrap_err();
        match err {
            HmmError::BadValue { sequence: 1, frame: 1, feature: 1, .. } => {}
            other => panic!("{what}: {other:?}"),
        }
        let mut online = HiddenMarkov::online(&m);
        assert!(matches!(online.update_values(&[value, 0.0]), Err(HmmError::BadValue { feature: 0, .. })), "{what}");
        assert_eq!(online.steps(), 0);
    }
    let mut online = HiddenMarkov::online(&m);
    assert!(matches!(online.update_values(&[1.0]), Err(HmmError::FrameLength { expected: 2, found: 1 })));
    // The missing value marginalised: the likelihood of the first frame
    // and of frame 1's first feature alone, by hand.
    let (dense, _) = three(&m);
    let missing = Recording::new(2, vec![1.0, 0.0, 0.0, f64::NAN]).unwrap();
    let first = [0.6 * 0.9 * 0.8, 0.4 * 0.1 * 0.4];
    let next = [0.1, 0.9];
    let by_hand: f64 = (0..2).map(|i| first[i] * (0..2).map(|j| m.transitions()[(i, j)] * next[j]).sum::<f64>()).sum();
    let ll = HiddenMarkov::log_likelihood(&dense, &missing).unwrap();
    assert!((ll - by_hand.ln()).abs() < 1e-12, "{ll} vs {}", by_hand.ln());
}

/// Generic code over the trait runs on a sparse model with silent states:
/// its online filter, fed values, equals its offline filter frame by frame.
#[test]
fn the_online_filter_of_a_sparse_model_with_silent_states_equals_its_filter() {
    // 0 -> silent 2 -> {0, 1}; 1 -> 1.
    let m = SparseHmm::with_silent_states(
        vec![1.0, 0.0, 0.0],
        vec![vec![(0, 0.5), (2, 0.5)], vec![(1, 1.0)], vec![(0, 0.3), (1, 0.7)]],
        vec![Some(0), Some(1), None],
        hmm_core::Mat::from_fn(2, 1, |g, _| if g == 0 { 0.9 } else { 0.2 }),
    )
    .unwrap();
    let rec = Recording::new(1, vec![1.0, 1.0, 0.0, 0.0, 1.0]).unwrap();
    let offline = HiddenMarkov::filter(&m, &rec).unwrap();
    let mut online = HiddenMarkov::online(&m);
    for t in 0..rec.len() {
        let belief = online.update_values(rec.frame(t)).unwrap().to_vec();
        for (j, b) in belief.iter().enumerate() {
            assert!((b - offline.filtered[(t, j)]).abs() < 1e-12, "frame {t}, state {j}");
        }
    }
    assert!((online.log_likelihood() - offline.log_likelihood).abs() < 1e-12);
    online.reset();
    assert_eq!((online.steps(), online.belief()), (0, HiddenMarkov::start(&m)));
}

/// Start, transitions and emission probabilities, row by row.
type Params = (Vec<f64>, Vec<Vec<f64>>, Vec<Vec<f64>>);

fn rows(m: hmm_core::MatRef<'_, f64>) -> Vec<Vec<f64>> {
    (0..m.nrows()).map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect()).collect()
}

fn bernoulli_params(m: &BernoulliHmm) -> Params {
    (m.start().to_vec(), rows(m.transitions()), rows(m.emission()))
}

fn dense_params(m: &Hmm) -> Params {
    let Emission::Bernoulli(b) = m.emission() else { panic!("a Bernoulli emission") };
    (m.start().to_vec(), rows(m.transitions()), rows(b.probabilities()))
}

fn sparse_params(m: &SparseHmm) -> Params {
    let k = m.n_states();
    let trans = (0..k).map(|i| (0..k).map(|j| m.transition(i, j)).collect()).collect();
    (m.start().to_vec(), trans, rows(m.probabilities().expect("Bernoulli rows")))
}

/// One M-step by hand from the enumeration's marginals: the start is the
/// mean first-frame marginal, a transition row the expected counts out of
/// the state normalised, an emission probability the expected ones over
/// the expected visits.
fn brute_m_step(m: &BernoulliHmm, seqs: &[Sequence]) -> Params {
    let (k, f) = (m.n_states(), m.n_features());
    let mut start = vec![0.0; k];
    let mut xi = vec![vec![0.0; k]; k];
    let (mut ones, mut visits) = (vec![vec![0.0; f]; k], vec![0.0; k]);
    for s in seqs {
        let b = brute(m, s);
        for j in 0..k {
            start[j] += b.gamma[0][j] / seqs.len() as f64;
            for i in 0..k {
                xi[i][j] += b.xi[i][j];
            }
            for t in 0..s.len() {
                visits[j] += b.gamma[t][j];
                for ff in 0..f {
                    ones[j][ff] += b.gamma[t][j] * f64::from(s.frame(t)[ff]);
                }
            }
        }
    }
    let trans = xi
        .iter()
        .enumerate()
        .map(|(i, row)| {
            let total: f64 = row.iter().sum();
            // A state never left keeps its row.
            if total > 0.0 {
                row.iter().map(|x| x / total).collect()
            } else {
                (0..k).map(|j| m.transitions()[(i, j)]).collect()
            }
        })
        .collect();
    let emission = (0..k).map(|j| (0..f).map(|ff| ones[j][ff] / visits[j]).collect()).collect();
    (start, trans, emission)
}

fn params_close(a: &Params, b: &Params, tol: f64) -> bool {
    let flat = |p: &Params| -> Vec<f64> {
        p.0.iter().chain(p.1.iter().flatten()).chain(p.2.iter().flatten()).copied().collect()
    };
    let (x, y) = (flat(a), flat(b));
    x.len() == y.len() && x.iter().zip(&y).all(|(u, v)| (u - v).abs() <= tol)
}

/// The fitting trait on the three model types, plain EM without floors or
/// priors: one M-step is the brute-force M-step; ten more leave the three
/// at the same parameters and traces, on sequences and on recordings alike.
#[test]
fn every_model_type_takes_the_same_em_steps_through_the_trait() {
    use hmm_core::sparse::SparseFitConfig;
    use hmm_core::{BaumWelch, FitConfig, Fitted, HmmFitConfig};
    use proptest::strategy::ValueTree;
    use proptest::test_runner::TestRunner;
    let mut runner = TestRunner::new(config(24));
    for _ in 0..24 {
        let case = (1usize..=3, 1usize..=3).prop_flat_map(|(k, f)| {
            (model(k, f), prop::collection::vec((1usize..=5).prop_flat_map(move |t| sequence(t, f)), 1..=4))
        });
        let (m, seqs) = case.new_tree(&mut runner).unwrap().current();
        let recs: Vec<Recording> = seqs.iter().map(as_recording).collect();
        let (dense, sparse) = three(&m);
        let fits = |n: usize| -> Vec<(Params, Vec<f64>)> {
            let b = FitConfig::new(m.n_states()).with_max_iterations(n).with_tolerance(0.0).with_emission_floor(0.0);
            let d = HmmFitConfig::new().with_max_iterations(n).with_tolerance(0.0);
            let s = SparseFitConfig::new().with_max_iterations(n).with_tolerance(0.0).with_emission_floor(0.0);
            let of_b = |r: hmm_core::FitResult| (bernoulli_params(r.model()), r.trace().to_vec());
            let of_d = |r: hmm_core::HmmFit| (dense_params(r.model()), r.trace().to_vec());
            let of_s = |r: hmm_core::sparse::SparseFitResult| (sparse_params(r.model()), r.trace().to_vec());
            vec![
                of_b(m.baum_welch(&seqs, &b).unwrap()),
                of_b(m.baum_welch(&recs, &b).unwrap()),
                of_d(dense.baum_welch(&seqs, &d).unwrap()),
                of_d(dense.baum_welch(&recs, &d).unwrap()),
                of_s(sparse.baum_welch(&seqs, &s).unwrap()),
                of_s(sparse.baum_welch(&recs, &s).unwrap()),
            ]
        };
        let by_hand = brute_m_step(&m, &seqs);
        for (i, (p, trace)) in fits(1).iter().enumerate() {
            assert!(params_close(p, &by_hand, 1e-9), "fit {i}: {p:?} vs {by_hand:?}");
            let ll: f64 = seqs.iter().map(|s| brute(&m, s).loglik).sum();
            assert!((trace[0] - ll).abs() <= 1e-9 * ll.abs(), "fit {i}");
        }
        let ten = fits(10);
        for (i, (p, trace)) in ten.iter().enumerate() {
            assert!(params_close(p, &ten[0].0, 1e-8), "fit {i}");
            assert_eq!(trace.len(), ten[0].1.len(), "fit {i}");
            assert!(trace.iter().zip(&ten[0].1).all(|(a, b)| (a - b).abs() <= 1e-9 * b.abs().max(1.0)), "fit {i}");
        }
    }
}
