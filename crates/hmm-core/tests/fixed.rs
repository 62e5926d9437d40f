//! Fixed-value tests and numerical edge cases.
#![allow(clippy::needless_range_loop)]

use hmm_core::sparse::SparseFitConfig;
use hmm_core::{BernoulliHmm, HmmError, Mat, Par, Sequence, SparseHmm, reference};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn umbrella() -> BernoulliHmm {
    // Wikipedia, "Forward-backward algorithm": rain / no rain, umbrella seen.
    BernoulliHmm::from_rows(&[0.5, 0.5], &[vec![0.7, 0.3], vec![0.3, 0.7]], &[vec![0.9], vec![0.2]]).unwrap()
}

/// How many of `seqs` the E-step of EM from `m` recomputes in log space
/// (a fit of no iterations).
fn log_space_sequences(m: &BernoulliHmm, seqs: &[Sequence]) -> usize {
    let cfg = hmm_core::FitConfig::new(m.n_states()).with_initial_model(m.clone()).with_max_iterations(0);
    hmm_core::fit(seqs, &cfg).unwrap().log_space_sequences
}

/// The same count for the sparse engine.
fn sparse_log_space_sequences(m: &SparseHmm, seqs: &[Sequence]) -> usize {
    let cfg = SparseFitConfig::new().with_max_iterations(0).with_parallelism(Par::Seq);
    m.fit(seqs, &cfg).unwrap().log_space_sequences
}

/// Both engines (the dense model and its sparse twin) against the log-space
/// reference on `s`: the log-likelihood within `tol` of it, relatively, and
/// every smoothed marginal within `tol`; and each engine's E-step sends the
/// sequence to log space `log_space` times (0 or 1).
fn both_engines_match_the_reference(m: &BernoulliHmm, s: &Sequence, tol: f64, log_space: usize) {
    let (g, _, exact) = reference::posterior(m, s);
    let sp = SparseHmm::from_dense(m);
    let (dense, sparse) = (m.posterior(s).unwrap(), sp.posterior(s).unwrap());
    for (engine, ll, smoothed) in
        [("dense", dense.log_likelihood, &dense.smoothed), ("sparse", sparse.log_likelihood, &sparse.smoothed)]
    {
        assert!((ll - exact).abs() < tol * exact.abs(), "{engine}: {ll} vs {exact}");
        for t in 0..s.len() {
            for j in 0..m.n_states() {
                assert!((smoothed[(t, j)] - g[(t, j)]).abs() < tol, "{engine}: t {t} state {j}");
            }
        }
    }
    assert_eq!(log_space_sequences(m, std::slice::from_ref(s)), log_space, "dense");
    assert_eq!(sparse_log_space_sequences(&sp, std::slice::from_ref(s)), log_space, "sparse");
}

#[test]
fn umbrella_world_matches_wikipedia() {
    let m = umbrella();
    let s = Sequence::from_rows(&[[1u8], [1], [0], [1], [1]]).unwrap();
    let f = m.filter(&s).unwrap();
    let forward = [0.8182, 0.8834, 0.1907, 0.7308, 0.8673];
    for (t, &want) in forward.iter().enumerate() {
        assert!((f.filtered[(t, 0)] - want).abs() < 1e-4, "forward day {}: {}", t + 1, f.filtered[(t, 0)]);
    }
    let p = m.posterior(&s).unwrap();
    let smoothed = [0.8673, 0.8204, 0.3075, 0.8204, 0.8673];
    for (t, &want) in smoothed.iter().enumerate() {
        assert!((p.smoothed[(t, 0)] - want).abs() < 1e-4, "smoothed day {}: {}", t + 1, p.smoothed[(t, 0)]);
    }
    // Viterbi: rain, rain, no rain, rain, rain.
    assert_eq!(m.viterbi(&s).unwrap().states, vec![0, 0, 1, 0, 0]);
    // The sparse engine (every state reaches every state) gives the same
    // values, and neither engine needs log space for them.
    let sp = SparseHmm::from_dense(&m);
    let (sf, sp_post) = (sp.filter(&s).unwrap(), sp.posterior(&s).unwrap());
    for t in 0..5 {
        assert!((sf.filtered[(t, 0)] - forward[t]).abs() < 1e-4, "sparse forward day {}", t + 1);
        assert!((sp_post.smoothed[(t, 0)] - smoothed[t]).abs() < 1e-4, "sparse smoothed day {}", t + 1);
    }
    let seqs = std::slice::from_ref(&s);
    assert_eq!((log_space_sequences(&m, seqs), sparse_log_space_sequences(&sp, seqs)), (0, 0));
}

/// A normaliser that is a subnormal number (here 1e-310: state 1, the only
/// one that can emit the second frame, is reached with that probability)
/// cannot be inverted in scaled arithmetic; the sequence goes to log space,
/// where by hand `ln L = ln 1e-310` and the second frame's belief is all
/// state 1's.
#[test]
fn a_subnormal_normaliser_sends_the_sequence_to_log_space() {
    let m =
        BernoulliHmm::from_rows(&[1.0, 0.0], &[vec![1.0, 1e-310], vec![0.0, 1.0]], &[vec![0.0], vec![1.0]]).unwrap();
    let s = Sequence::from_rows(&[[0u8], [1]]).unwrap();
    let want = 1e-310f64.ln();
    let sp = SparseHmm::from_dense(&m);
    let (df, sf) = (m.filter(&s).unwrap(), sp.filter(&s).unwrap());
    for f in [&df, &sf] {
        assert!((f.log_likelihood - want).abs() < 1e-12 * want.abs(), "{}", f.log_likelihood);
        assert_eq!((f.filtered[(1, 0)], f.filtered[(1, 1)]), (0.0, 1.0));
    }
    let seqs = std::slice::from_ref(&s);
    assert_eq!((log_space_sequences(&m, seqs), sparse_log_space_sequences(&sp, seqs)), (1, 1));
}

/// Posterior decoding: the state of largest smoothed probability at each
/// frame, one per frame. In the umbrella world (Wikipedia's smoothed values
/// above) that is rain on all days but the third. In a model whose two
/// states are alike, both marginals are exactly 1/2 at every frame, and the
/// tie goes to the lower index. The same for the sparse model.
#[test]
fn posterior_decoding_by_hand_with_ties_to_the_lowest_state() {
    let m = umbrella();
    let s = Sequence::from_rows(&[[1u8], [1], [0], [1], [1]]).unwrap();
    let twins =
        BernoulliHmm::from_rows(&[0.5, 0.5], &[vec![0.5, 0.5], vec![0.5, 0.5]], &[vec![0.3], vec![0.3]]).unwrap();
    assert_eq!(twins.posterior(&s).unwrap().smoothed[(2, 1)], 0.5);
    let sp = SparseHmm::from_dense(&m);
    let sparse_twins = SparseHmm::from_dense(&twins);
    let two = [s.clone(), s.clone()];
    assert_eq!(m.posterior_decode(&s).unwrap(), vec![0, 0, 1, 0, 0]);
    assert_eq!(sp.posterior_decode(&s).unwrap(), vec![0, 0, 1, 0, 0]);
    assert_eq!(m.posterior_decodes(&two, Par::Seq).unwrap(), vec![vec![0, 0, 1, 0, 0]; 2]);
    assert_eq!(twins.posterior_decode(&s).unwrap(), vec![0; 5]);
    assert_eq!(sparse_twins.posterior_decode(&s).unwrap(), vec![0; 5]);
    assert_eq!(twins.posterior_decodes(&two, Par::Seq).unwrap(), vec![vec![0; 5]; 2]);
}

/// Two models are equal only when start, transitions and emissions all
/// are: changing any one of them makes them differ (dense and sparse; the
/// sparse model also compares its structure).
#[test]
fn models_are_equal_only_in_every_parameter() {
    let m = umbrella();
    let other_start =
        BernoulliHmm::from_rows(&[0.4, 0.6], &[vec![0.7, 0.3], vec![0.3, 0.7]], &[vec![0.9], vec![0.2]]).unwrap();
    let other_transitions =
        BernoulliHmm::from_rows(&[0.5, 0.5], &[vec![0.6, 0.4], vec![0.3, 0.7]], &[vec![0.9], vec![0.2]]).unwrap();
    let other_emission =
        BernoulliHmm::from_rows(&[0.5, 0.5], &[vec![0.7, 0.3], vec![0.3, 0.7]], &[vec![0.9], vec![0.25]]).unwrap();
    assert_eq!(m, umbrella());
    assert_eq!(SparseHmm::from_dense(&m), SparseHmm::from_dense(&umbrella()));
    for other in [&other_start, &other_transitions, &other_emission] {
        assert_ne!(&m, other);
        assert_ne!(SparseHmm::from_dense(&m), SparseHmm::from_dense(other));
    }
    // The same values (edge probabilities [1, 1]) on another structure:
    // each state stays, or each state moves to the other.
    let e = Mat::from_fn(2, 1, |i, _| [0.9, 0.2][i]);
    let stay = SparseHmm::untied(vec![0.5, 0.5], vec![vec![(0, 1.0)], vec![(1, 1.0)]], e.clone()).unwrap();
    let swap = SparseHmm::untied(vec![0.5, 0.5], vec![vec![(1, 1.0)], vec![(0, 1.0)]], e).unwrap();
    assert_eq!(stay.transition_values(), swap.transition_values());
    assert_ne!(stay, swap);
}

/// Free parameters, by hand: `K - 1` start, `K (K - 1)` transition and
/// `K F` emission values (2 states, 1 feature: 1 + 2 + 2; 3 states,
/// 4 features: 2 + 6 + 12; one state: only its emissions).
#[test]
fn parameter_counts_by_hand() {
    assert_eq!(umbrella().n_parameters(), 5);
    assert_eq!(hmm_core::random_model(3, 4, 1, 0, 1e-3).unwrap().n_parameters(), 20);
    assert_eq!(hmm_core::random_model(1, 7, 1, 0, 1e-3).unwrap().n_parameters(), 7);
}

/// Arrays of the wrong shape are errors that name the array and both
/// shapes: too many or too few rows, too many or too few columns, and
/// ragged rows (the first wrong length is reported).
#[test]
fn wrong_shapes_are_named() {
    let shape = |what, er, ec, fr, fc| {
        Err(HmmError::Shape { what, expected_rows: er, expected_cols: ec, found_rows: fr, found_cols: fc })
    };
    let e1 = Mat::from_fn(2, 1, |i, _| [0.9, 0.2][i]);
    let a = |r: usize, c: usize| Mat::from_fn(r, c, |_, _| 1.0 / c as f64);
    assert!(BernoulliHmm::new(vec![0.5, 0.5], a(2, 2), e1.clone()).is_ok());
    assert_eq!(BernoulliHmm::new(vec![0.5, 0.5], a(3, 2), e1.clone()), shape("transitions", 2, 2, 3, 2));
    assert_eq!(BernoulliHmm::new(vec![0.5, 0.5], a(2, 3), e1.clone()), shape("transitions", 2, 2, 2, 3));
    assert_eq!(BernoulliHmm::new(vec![0.5, 0.5], a(1, 1), e1), shape("transitions", 2, 2, 1, 1));
    let e3 = Mat::from_fn(3, 1, |_, _| 0.5);
    assert_eq!(BernoulliHmm::new(vec![0.5, 0.5], a(2, 2), e3), shape("emission", 2, 1, 3, 1));
    let rows = [vec![0.5, 0.5], vec![0.5, 0.5]];
    assert_eq!(BernoulliHmm::from_rows(&[0.5, 0.5], &rows, &[vec![0.1]]), shape("emission", 2, 1, 1, 1));
    assert_eq!(
        BernoulliHmm::from_rows(&[0.5, 0.5], &rows, &[vec![0.1, 0.2], vec![0.3]]),
        shape("emission", 2, 2, 2, 1)
    );
    assert_eq!(
        BernoulliHmm::from_rows(&[0.5, 0.5], &[vec![0.5, 0.5], vec![1.0]], &[vec![0.1], vec![0.2]]),
        shape("transitions", 2, 2, 2, 1)
    );
}

/// A "generator" that always gives the same 64 bits.
struct Fixed(u64);

impl rand::TryRng for Fixed {
    type Error = std::convert::Infallible;
    fn try_next_u32(&mut self) -> Result<u32, Self::Error> {
        Ok(self.0 as u32)
    }
    fn try_next_u64(&mut self) -> Result<u64, Self::Error> {
        Ok(self.0)
    }
    fn try_fill_bytes(&mut self, dst: &mut [u8]) -> Result<(), Self::Error> {
        dst.fill(0);
        Ok(())
    }
}

/// Sampling by hand from fixed bits. The bits `2^62` give the uniform draw
/// `(2^51 + 1/2) / 2^53 = 1/4 + 2^-54` every time, and a state or a feature
/// is drawn when the draw is *below* the running total (or the
/// probability): the start state is 1 (state 0's `1/4 + 2^-54` is not above
/// the draw), state 1's feature of that probability is off, the transition
/// out of state 1 goes to state 0, whose feature of 1/2 is on. The first
/// state comes from the start vector alone. All-ones bits give the largest
/// draw, above a total that rounding leaves short of 1: the last state of
/// positive probability is taken, not the state of probability 0 after it.
#[test]
fn sampling_by_hand_from_fixed_bits() {
    let q = 0.25 + f64::EPSILON / 4.0;
    let m = BernoulliHmm::from_rows(&[q, 0.75], &[vec![0.5, 0.5], vec![1.0, 0.0]], &[vec![0.5], vec![q]]).unwrap();
    assert_eq!(m.start()[0], q);
    let s = m.sample(2, &mut Fixed(1 << 62));
    assert_eq!(s.states, vec![1, 0]);
    assert_eq!(s.observations, Sequence::from_rows(&[[0u8], [1]]).unwrap());
    assert_eq!(m.sample(1, &mut Fixed(1 << 62)).states, vec![1]);
    let short =
        BernoulliHmm::from_rows(&[0.5, 0.5 - 1e-13, 0.0], &vec![vec![0.0, 1.0, 0.0]; 3], &vec![vec![0.5]; 3]).unwrap();
    assert_eq!(short.start()[1], 0.5 - 1e-13);
    assert_eq!(short.sample(1, &mut Fixed(u64::MAX)).states, vec![1]);
}

#[test]
fn one_state_and_one_frame() {
    let m = BernoulliHmm::from_rows(&[1.0], &[vec![1.0]], &[vec![0.25, 0.5]]).unwrap();
    let s = Sequence::from_rows(&[[1u8, 0]]).unwrap();
    // A sequence of one frame is not empty (none is).
    assert_eq!((s.len(), s.is_empty()), (1, false));
    let want = (0.25f64 * 0.5).ln();
    assert!((m.log_likelihood(&s).unwrap() - want).abs() < 1e-14);
    let p = m.posterior(&s).unwrap();
    assert_eq!(p.smoothed[(0, 0)], 1.0);
    assert_eq!(p.expected_transitions[(0, 0)], 0.0);
    assert_eq!(m.viterbi(&s).unwrap().states, vec![0]);
}

#[test]
fn feature_mismatch_is_an_error() {
    let m = umbrella();
    let s = Sequence::from_rows(&[[1u8, 0]]).unwrap();
    assert_eq!(m.log_likelihood(&s), Err(HmmError::FeatureMismatch { sequence: 0, expected: 1, found: 2 }));
    let ok = Sequence::from_rows(&[[1u8]]).unwrap();
    assert_eq!(
        m.log_likelihoods(&[ok, s], Par::Seq),
        Err(HmmError::FeatureMismatch { sequence: 1, expected: 1, found: 2 })
    );
    let mut on = m.online();
    assert_eq!(on.update(&[1, 1]).unwrap_err(), HmmError::FrameLength { expected: 1, found: 2 });
    assert_eq!(on.update(&[3]).unwrap_err(), HmmError::NotBinary { frame: 0, feature: 0, value: 3 });
}

#[test]
fn impossible_sequences_are_reported() {
    // State 0 always emits 1; start is certain in state 0; no way out.
    let m = BernoulliHmm::from_rows(&[1.0, 0.0], &[vec![1.0, 0.0], vec![0.0, 1.0]], &[vec![1.0], vec![0.0]]).unwrap();
    let s = Sequence::from_rows(&[[1u8], [0]]).unwrap();
    assert_eq!(m.log_likelihood(&s).unwrap(), f64::NEG_INFINITY);
    assert_eq!(m.posterior(&s), Err(HmmError::ImpossibleSequence { sequence: 0 }));
    assert_eq!(m.viterbi(&s), Err(HmmError::ImpossibleSequence { sequence: 0 }));
    let mut on = m.online();
    on.update(&[1]).unwrap();
    assert_eq!(on.update(&[0]).unwrap_err(), HmmError::ImpossibleSequence { sequence: 0 });
    assert_eq!(on.belief(), &[1.0, 0.0]);
    // Exact zeros that leave the sequence possible are fine.
    let ok = Sequence::from_rows(&[[1u8], [1]]).unwrap();
    assert_eq!(m.log_likelihood(&ok).unwrap(), 0.0);
}

#[test]
fn million_frames_do_not_underflow() {
    let m = BernoulliHmm::from_rows(
        &[0.6, 0.3, 0.1],
        &[vec![0.8, 0.1, 0.1], vec![0.2, 0.7, 0.1], vec![0.3, 0.3, 0.4]],
        &[vec![0.9, 0.1, 0.5, 0.2, 0.7], vec![0.2, 0.8, 0.4, 0.6, 0.1], vec![0.5, 0.5, 0.9, 0.1, 0.3]],
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let s = m.sample(1_000_000, &mut rng).observations;
    let ll = m.log_likelihood(&s).unwrap();
    let (_, exact) = reference::log_forward(&m, &s);
    assert!(ll.is_finite() && ll < -1e6, "{ll}");
    assert!((ll - exact).abs() < 1e-9 * exact.abs(), "{ll} vs {exact}");
    let p = m.posterior(&s).unwrap();
    assert!((p.log_likelihood - exact).abs() < 1e-9 * exact.abs());
    for t in [0, 1, 500_000, 999_999] {
        let sum: f64 = (0..3).map(|j| p.smoothed[(t, j)]).sum();
        assert!((sum - 1.0).abs() < 1e-9);
    }
    let v = m.viterbi(&s).unwrap();
    assert!(v.log_probability.is_finite() && v.log_probability <= ll);
}

#[test]
fn two_thousand_features_match_log_space() {
    let (k, f) = (4, 2000);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut u = || ((rand::Rng::next_u64(&mut rng) >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let emission = Mat::from_fn(k, f, |_, _| 0.01 + 0.98 * u());
    let trans = Mat::from_fn(k, k, |i, j| if i == j { 0.85 } else { 0.05 });
    let m = BernoulliHmm::new(vec![0.25; 4], trans, emission).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let s = m.sample(50, &mut rng).observations;
    let ll = m.log_likelihood(&s).unwrap();
    let (_, exact) = reference::log_forward(&m, &s);
    assert!(ll.is_finite() && ll < -1e4);
    assert!((ll - exact).abs() < 1e-9 * exact.abs());
    let p = m.posterior(&s).unwrap();
    let (g, _, _) = reference::posterior(&m, &s);
    for t in 0..s.len() {
        for j in 0..k {
            assert!((p.smoothed[(t, j)] - g[(t, j)]).abs() < 1e-9);
        }
    }
}

#[test]
fn scaled_engine_falls_back_where_it_would_lose_mass() {
    // State 1 is unreachable except from itself; a long run of frames that
    // state 0 explains slightly better makes its mass decay below 1e-308,
    // then frames that only state 1 explains revive it. Log space keeps it.
    let m = BernoulliHmm::from_rows(&[0.5, 0.5], &[vec![1.0, 0.0], vec![0.0, 1.0]], &[vec![0.6, 0.5], vec![0.4, 0.5]])
        .unwrap();
    let mut rows = vec![[1u8, 0]; 2000];
    rows.extend(std::iter::repeat_n([0u8, 0], 4000));
    let s = Sequence::from_rows(&rows).unwrap();
    let ll = m.log_likelihood(&s).unwrap();
    let (_, exact) = reference::log_forward(&m, &s);
    assert!((ll - exact).abs() < 1e-9 * exact.abs(), "{ll} vs {exact}");
    let f = m.filter(&s).unwrap();
    assert!(f.filtered[(5999, 1)] > 0.99, "{}", f.filtered[(5999, 1)]);
}

#[cfg(feature = "serde")]
#[test]
fn json_round_trip_and_errors() {
    let m = hmm_core::random_model(5, 3, 9, 0, 1e-6).unwrap();
    let text = m.to_json();
    let back = BernoulliHmm::from_json(&text).unwrap();
    assert_eq!(back, m);
    assert!(text.contains("\"format\": \"hmm-core/bernoulli-hmm\""));
    let err = |t: &str| match BernoulliHmm::from_json(t) {
        Err(HmmError::Format { message }) => message,
        other => panic!("expected a format error, got {other:?}"),
    };
    assert!(err("{").contains("line 1"));
    assert!(err(&text.replace("\"version\": 1", "\"version\": 9")).contains("version"));
    assert!(err(&text.replace("\"n_states\": 5", "\"n_states\": 4")).contains("`start` has 5 entries"));
    assert!(err(&text.replace("\"format\": \"hmm-core/bernoulli-hmm\"", "\"format\": \"x\"")).contains("format"));
    assert!(err(&text.replacen("\"start\"", "\"extra\": 1, \"start\"", 1)).contains("unknown field"));
    let bad = BernoulliHmm::from_json(
        r#"{"format":"hmm-core/bernoulli-hmm","version":1,"n_states":1,"n_features":1,
            "start":[1.0],"transitions":[[1.0]],"emission":[[1.5]]}"#,
    );
    assert!(matches!(bad, Err(HmmError::NotAProbability { what: "emission", .. })));
}

/// A strict sequence (each frame has a likelihood ratio of 650 nats
/// between the states) in which state 1's forward mass falls below 1e-308
/// and is rounded away; state 1 cannot be reached from state 0. Whether that may be done depends on what follows:
/// * frames that state 0 explains keep the lost mass negligible (the
///   normalisers stay near 1), so the scaled engine keeps the sequence;
/// * frames that only state 1 explains would revive it, so the sequence is
///   recomputed in log space, also when the growth is spread over frames
///   each of which alone would not flag it.
///
/// Both agree with the log-space oracle.
#[test]
fn rounded_away_masses_fall_back_only_where_they_could_grow() {
    let f = 296;
    let m = BernoulliHmm::new(
        vec![0.5, 0.5],
        Mat::from_fn(2, 2, |i, j| match (i, j) {
            (0, 0) => 1.0,
            (0, 1) => 0.0,
            (1, 0) => 0.01,
            _ => 0.99,
        }),
        Mat::from_fn(2, f, |i, _| if i == 0 { 0.9 } else { 0.1 }),
    )
    .unwrap();
    let ones = vec![1u8; f];
    let zeros = vec![0u8; f];
    let stays_frames: Vec<u8> = [ones.as_slice(); 6].concat();
    let revives_frames: Vec<u8> = [&ones[..], &ones, &ones, &zeros, &zeros, &zeros].concat();
    // Slowly: frames of 216 zeros and 80 ones favour state 1 by
    // 136 ln 9 = 299 nats each, so the growth after the loss passes 600
    // only over several steps (and state 1 ends 190 nats ahead).
    let mixed: Vec<u8> = (0..f).map(|j| u8::from(j >= 216)).collect();
    let slowly_frames: Vec<u8> = [&ones[..], &ones, &mixed, &mixed, &mixed, &mixed, &mixed].concat();
    for (frames, log_space) in [(stays_frames.clone(), 0), (revives_frames.clone(), 1), (slowly_frames, 1)] {
        let s = Sequence::new(f, frames).unwrap();
        // The dense engine and the sparse one (state 0 has one edge): the
        // same values, and each keeps or falls back alike.
        both_engines_match_the_reference(&m, &s, 1e-9, log_space);
    }
    // In one batch (equal lengths), each row's growth is its own: the
    // sequences that revive go to log space, the others stay.
    let (stays, revives) = (Sequence::new(f, stays_frames).unwrap(), Sequence::new(f, revives_frames).unwrap());
    let batch = [stays.clone(), revives.clone(), stays.clone(), revives.clone(), revives];
    let lls = m.log_likelihoods(&batch, Par::Seq).unwrap();
    let sparse_lls = SparseHmm::from_dense(&m).log_likelihoods(&batch, Par::Seq).unwrap();
    for ((s, ll), sll) in batch.iter().zip(&lls).zip(&sparse_lls) {
        let (_, exact) = reference::log_forward(&m, s);
        assert!((ll - exact).abs() < 1e-9 * exact.abs(), "{ll} vs {exact}");
        assert!((sll - exact).abs() < 1e-9 * exact.abs(), "sparse: {sll} vs {exact}");
    }
    assert_eq!(log_space_sequences(&m, &batch), 3);
    assert_eq!(sparse_log_space_sequences(&SparseHmm::from_dense(&m), &batch), 3);
    // The sparse E-step's three exact passes on one thread or several: the
    // same fitted model, bit for bit.
    let fit_with = |par: Par| {
        let cfg = SparseFitConfig::new().with_max_iterations(2).with_tolerance(0.0).with_parallelism(par);
        let r = SparseHmm::from_dense(&m).fit(&batch, &cfg).unwrap();
        let edges: Vec<u64> = (0..r.model.n_states())
            .flat_map(|i| r.model.edges(i).map(|(_, p)| p.to_bits()).collect::<Vec<_>>())
            .collect();
        let e = r.model.probabilities().unwrap();
        let emission: Vec<u64> =
            (0..e.nrows()).flat_map(|g| (0..e.ncols()).map(move |f| e[(g, f)].to_bits())).collect();
        (r.log_space_sequences, r.trace.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), edges, emission)
    };
    let one = fit_with(Par::Seq);
    assert_eq!(one.0, 3);
    assert_eq!(one, fit_with(Par::rayon(2)));
    assert_eq!(one, fit_with(Par::rayon(3)));
}

/// The online filter on the umbrella world: Wikipedia's forward values frame
/// by frame, the likelihood of brute-force summation over the 32 paths, and
/// after `reset` a new sequence starts afresh (the same values again).
#[test]
fn online_filter_matches_wikipedia_and_resets() {
    let m = umbrella();
    let frames = [1u8, 1, 0, 1, 1];
    let forward = [0.8182, 0.8834, 0.1907, 0.7308, 0.8673];
    let (start, trans, emit) = ([0.5, 0.5], [[0.7, 0.3], [0.3, 0.7]], [0.9, 0.2]);
    let e = |k: usize, y: u8| if y == 1 { emit[k] } else { 1.0 - emit[k] };
    let mut brute = 0.0f64;
    for path in 0..32usize {
        let h: Vec<usize> = (0..5).map(|t| (path >> t) & 1).collect();
        let mut p = start[h[0]] * e(h[0], frames[0]);
        for t in 1..5 {
            p *= trans[h[t - 1]][h[t]] * e(h[t], frames[t]);
        }
        brute += p;
    }
    // The dense filter, then the sparse one: the same calls on each.
    macro_rules! check {
        ($on:expr) => {
            let mut on = $on;
            for _ in 0..2 {
                assert_eq!(on.belief(), &[0.5, 0.5]);
                for (t, &y) in frames.iter().enumerate() {
                    let b = on.update(&[y]).unwrap();
                    assert!((b[0] - forward[t]).abs() < 1e-4, "day {}: {}", t + 1, b[0]);
                }
                assert_eq!(on.steps(), 5);
                assert!((on.log_likelihood() - brute.ln()).abs() < 1e-12);
                // One and two steps on from the last belief: the transition
                // applied by hand.
                let b = on.belief().to_vec();
                let one = [b[0] * 0.7 + b[1] * 0.3, b[0] * 0.3 + b[1] * 0.7];
                let two = one[0] * 0.7 + one[1] * 0.3;
                assert!((on.predict(1)[0] - one[0]).abs() < 1e-15);
                assert!((on.predict(1)[1] - one[1]).abs() < 1e-15);
                assert!((on.predict(2)[0] - two).abs() < 1e-15);
                assert_eq!(on.predict(0), b);
                on.reset();
                assert_eq!((on.steps(), on.log_likelihood()), (0, 0.0));
            }
        };
    }
    check!(m.online());
    let sp = SparseHmm::from_dense(&m);
    check!(sp.online());
}

/// The online filters' exact log-space steps. The first frame gives state 0
/// an emission term of e^-723 (two features of probability 1e-157, both
/// seen) against state 1's 1/4: past what scaled arithmetic may shift, so
/// that step is done in log space, and state 0's belief is e^-722 (a
/// subnormal number). Each later frame favours state 0 by ln 4, and while
/// its belief is below the smallest normal number, every step is redone in
/// log space, until state 0 is the only state that matters. By hand (the
/// states keep where they start), `ln P_0 = ln(1/2) + 2 ln 1e-157` and
/// `ln P_1 = ln(1/2) + 601 ln(1/4)`, 111 nats lower, so `ln L = ln P_0` to
/// rounding.
#[test]
fn the_online_filters_step_in_log_space_where_they_must() {
    let m = BernoulliHmm::from_rows(&[0.5, 0.5], &[vec![1.0, 0.0], vec![0.0, 1.0]], &[vec![1e-157; 2], vec![0.5; 2]])
        .unwrap();
    let mut rows = vec![[1u8, 1]];
    rows.extend(std::iter::repeat_n([0u8, 0], 600));
    let want = 0.5f64.ln() + 2.0 * 1e-157f64.ln();
    assert!(want - (0.5f64.ln() + 601.0 * 0.25f64.ln()) > 110.0);
    let s = Sequence::from_rows(&rows).unwrap();
    let offline = m.filter(&s).unwrap();
    assert!((offline.log_likelihood - want).abs() < 1e-12 * want.abs());
    macro_rules! check {
        ($on:expr) => {
            let mut on = $on;
            let b = on.update(&rows[0]).unwrap().to_vec();
            assert!(b[0] > 0.0 && b[0] < 1e-310, "{b:?}");
            assert!((b[0].ln() - (2.0 * 1e-157f64.ln() - 0.25f64.ln())).abs() < 1e-6, "{b:?}");
            for frame in &rows[1..] {
                on.update(frame).unwrap();
            }
            assert!((on.log_likelihood() - want).abs() < 1e-9 * want.abs(), "{} vs {want}", on.log_likelihood());
            assert!(on.belief()[0] > 1.0 - 1e-12);
            assert!((on.belief()[0] - offline.filtered[(600, 0)]).abs() < 1e-12);
            // By hand: state 0's belief rises from e^-721.58 by ln 4 a frame;
            // the filter steps in log space until it is above e^-700, after
            // 16 frames (-721.58 + 16 ln 4 = -699.4), and the first frame's
            // step was one too.
            let n = on.log_space_steps();
            assert_eq!(n, 17, "{n} steps in log space");
            on.reset();
            assert_eq!(on.log_space_steps(), 0);
        };
    }
    check!(m.online());
    let sp = SparseHmm::from_dense(&m);
    check!(sp.online());
}

/// A state whose emission term at the first frame is below e^-700 of the
/// best state's (e^-921 here: two features of probability 1e-200, both
/// seen) cannot be kept in scaled arithmetic: its ratio rounds to 0, and no
/// later step could tell that a positive mass was lost. The frames after
/// it favour that state by ln 4 each, so it ends up the only one that
/// matters: the sequence must go to log space. Checked on the three ways
/// emission terms are computed: the pattern table (2 features), the
/// product with the logits (12 features, every probability inside (0, 1))
/// and the per-feature sum (a 13th feature that is certain, probability 1).
///
/// By hand (the transitions keep each state where it starts, so the two
/// paths are the only ones): with `w` further features of probability 1/2
/// in both states, `ln P_0 = 2 ln 1e-200 + 1000 * 2 ln(1 - 1e-200) + 1001 w ln(1/2)`
/// (the middle term rounds to 0) and `ln P_1 = 1001 (2 + w) ln(1/2)`, which is
/// below `ln P_0` by 466 nats: `ln L = ln(1/2) + ln P_0 + ln(1 + e^-466)`.
#[test]
fn an_emission_term_that_underflows_sends_the_sequence_to_log_space() {
    let ln_half = 0.5f64.ln();
    for (w, certain) in [(0usize, false), (10, false), (10, true)] {
        let f = 2 + w + usize::from(certain);
        let row = |first: f64| -> Vec<f64> {
            let mut r = vec![first, first];
            r.extend(std::iter::repeat_n(0.5, w));
            if certain {
                r.push(1.0);
            }
            r
        };
        let m =
            BernoulliHmm::from_rows(&[0.5, 0.5], &[vec![1.0, 0.0], vec![0.0, 1.0]], &[row(1e-200), row(0.5)]).unwrap();
        let frame = |first: u8| -> Vec<u8> {
            let mut r = vec![first, first];
            r.extend(std::iter::repeat_n(0, w));
            if certain {
                r.push(1);
            }
            r
        };
        let mut rows = vec![frame(1)];
        rows.extend(std::iter::repeat_n(frame(0), 1000));
        let s = Sequence::from_rows(&rows).unwrap();
        assert_eq!(s.n_features(), f);
        let ln_p0 = 2.0 * 1e-200f64.ln() + 1001.0 * w as f64 * ln_half;
        let ln_p1 = 1001.0 * (2 + w) as f64 * ln_half;
        assert!(ln_p0 - ln_p1 > 466.0 && ln_p0 - ln_p1 < 467.0);
        let want = ln_half + ln_p0;
        let sp = SparseHmm::from_dense(&m);
        // The dense engine, then the sparse one (its pattern table for 2
        // features, its per-feature sum for 12 and 13): the same checks.
        macro_rules! check {
            ($model:expr, $engine:literal) => {
                let ll = $model.log_likelihood(&s).unwrap();
                assert!(
                    (ll - want).abs() < 1e-12 * want.abs(),
                    "{}, w {w}, certain {certain}: {ll} vs {want}",
                    $engine
                );
                let p = $model.posterior(&s).unwrap();
                assert!((p.log_likelihood - want).abs() < 1e-12 * want.abs(), "{}", $engine);
                // Log-space rounding over 1,001 steps leaves ~1e-11 of the mass elsewhere.
                assert!(p.smoothed[(0, 0)] > 1.0 - 1e-9 && p.smoothed[(1000, 0)] > 1.0 - 1e-9, "{}", $engine);
                let filtered = $model.filter(&s).unwrap().filtered;
                assert!(filtered[(1000, 0)] > 1.0 - 1e-9, "{}: {}", $engine, filtered[(1000, 0)]);
            };
        }
        check!(m, "dense");
        check!(sp, "sparse");
        assert_eq!(log_space_sequences(&m, std::slice::from_ref(&s)), 1);
        assert_eq!(sparse_log_space_sequences(&sp, std::slice::from_ref(&s)), 1);
    }
}

/// As [`rounded_away_masses_fall_back_only_where_they_could_grow`], with a
/// state in front that no frame allows (a feature it never shows is seen in
/// every frame): its emission term is exactly 0, a true zero and no loss.
/// The loss of state 2's mass must still be seen, from state 2's own
/// emission term, not from another state's.
#[test]
fn a_rounded_away_mass_is_told_from_an_impossible_state() {
    let f = 297;
    let m = BernoulliHmm::new(
        vec![1.0 / 3.0; 3],
        Mat::from_fn(3, 3, |i, j| [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.01, 0.99]][i][j]),
        Mat::from_fn(3, f, |i, j| match (i, j) {
            (0, 0) => 0.0,
            (_, 0) => 1.0,
            (1, _) => 0.9,
            _ => 0.1,
        }),
    )
    .unwrap();
    let frame = |v: u8| -> Vec<u8> { std::iter::once(1).chain(std::iter::repeat_n(v, f - 1)).collect() };
    let (ones, zeros) = (frame(1), frame(0));
    let stays: Vec<u8> = [ones.as_slice(); 6].concat();
    let revives: Vec<u8> = [&ones[..], &ones, &ones, &zeros, &zeros, &zeros].concat();
    // In one batch, each lane's loss is seen from its own terms.
    let batch: Vec<Sequence> =
        [&stays, &revives, &revives, &stays].iter().map(|fr| Sequence::new(f, fr.to_vec()).unwrap()).collect();
    let sp = SparseHmm::from_dense(&m);
    let (lls, sparse_lls) =
        (m.log_likelihoods(&batch, Par::Seq).unwrap(), sp.log_likelihoods(&batch, Par::Seq).unwrap());
    for ((s, ll), sll) in batch.iter().zip(&lls).zip(&sparse_lls) {
        let (_, exact) = reference::log_forward(&m, s);
        assert!((ll - exact).abs() < 1e-9 * exact.abs(), "batch: {ll} vs {exact}");
        assert!((sll - exact).abs() < 1e-9 * exact.abs(), "sparse batch: {sll} vs {exact}");
    }
    assert_eq!((log_space_sequences(&m, &batch), sparse_log_space_sequences(&sp, &batch)), (2, 2));
    for (frames, log_space) in [(stays, 0), (revives, 1)] {
        let s = Sequence::new(f, frames).unwrap();
        let (g, _, exact) = reference::posterior(&m, &s);
        // The dense engine, then the sparse one: the same checks on each.
        macro_rules! check {
            ($model:expr, $engine:literal) => {
                // The forward pass alone (the backward pass has a check of its own).
                let ll = $model.log_likelihood(&s).unwrap();
                assert!((ll - exact).abs() < 1e-9 * exact.abs(), "{}: {ll} vs {exact}", $engine);
                let p = $model.posterior(&s).unwrap();
                assert!(
                    (p.log_likelihood - exact).abs() < 1e-9 * exact.abs(),
                    "{}: {} vs {exact}",
                    $engine,
                    p.log_likelihood
                );
                for t in 0..s.len() {
                    assert_eq!(p.smoothed[(t, 0)], 0.0);
                    for j in 1..3 {
                        assert!((p.smoothed[(t, j)] - g[(t, j)]).abs() < 1e-9, "{}: t {t} state {j}", $engine);
                    }
                }
            };
        }
        check!(m, "dense");
        check!(sp, "sparse");
        assert_eq!(log_space_sequences(&m, std::slice::from_ref(&s)), log_space);
        assert_eq!(sparse_log_space_sequences(&sp, std::slice::from_ref(&s)), log_space);
    }
}

/// Masses that are exactly zero are not losses: state 0 has start mass but
/// no frame allows it (emission term 0), state 2 explains every frame best
/// (by 650 nats over state 1) but nothing can reach it (prediction 0). Only
/// state 1 carries mass, and the normalisers are e^-518 a frame, so a loss
/// would be flagged as able to grow past e^600: none is, and the scaled
/// engine keeps the sequence. By hand, 267 + 266 features seen and 29 + 30
/// not: `ln L = ln(1/2) + 533 ln(1/10) + 59 ln(9/10)`.
#[test]
fn exact_zeros_are_not_rounded_away_masses() {
    let f = 297;
    let m = BernoulliHmm::new(
        vec![0.5, 0.5, 0.0],
        Mat::identity(3, 3),
        Mat::from_fn(3, f, |i, j| match (i, j) {
            (0, 0) => 0.0,
            (_, 0) => 1.0,
            (1, _) => 0.1,
            _ => 0.9,
        }),
    )
    .unwrap();
    // Feature 0 always seen; of the other 296, those at j % 10 == 5 t are
    // not (29 at step 0, 30 at step 1, other ones at each step), so that a
    // frame or feature read in the wrong place shows.
    let frames: Vec<u8> = (0..2).flat_map(|t| (0..f).map(move |j| u8::from(j == 0 || j % 10 != t * 5))).collect();
    let s = Sequence::new(f, frames).unwrap();
    let want = 0.5f64.ln() + (267.0 + 266.0) * 0.1f64.ln() + (29.0 + 30.0) * 0.9f64.ln();
    let sp = SparseHmm::from_dense(&m);
    macro_rules! check {
        ($model:expr, $engine:literal) => {
            let ll = $model.log_likelihood(&s).unwrap();
            assert!((ll - want).abs() < 1e-12 * want.abs(), "{}: {ll} vs {want}", $engine);
            let p = $model.posterior(&s).unwrap();
            assert!((p.log_likelihood - want).abs() < 1e-12 * want.abs(), "{}", $engine);
            assert_eq!((p.smoothed[(1, 0)], p.smoothed[(1, 1)], p.smoothed[(1, 2)]), (0.0, 1.0, 0.0), "{}", $engine);
        };
    }
    check!(m, "dense");
    check!(sp, "sparse");
    assert_eq!(log_space_sequences(&m, std::slice::from_ref(&s)), 0);
    assert_eq!(sparse_log_space_sequences(&sp, std::slice::from_ref(&s)), 0);
}

/// A row flagged early stays flagged: state 2's emission term underflows at
/// the first frame (two features of probability 1e-200 seen as 1), then 1,000
/// frames favour it by ln 4 each until it is the only state that matters;
/// only after that is state 1's mass rounded away (two frames favouring
/// state 0 by 650 nats each), with too little growth after it to flag the
/// row by itself. The sequence must still go to log space.
#[test]
fn a_late_harmless_loss_does_not_clear_an_early_flag() {
    let (x, y) = (2, 296);
    let f = x + y;
    let m = BernoulliHmm::new(
        vec![1.0 / 3.0; 3],
        Mat::identity(3, 3),
        Mat::from_fn(3, f, |i, j| match (i, j < x) {
            (2, true) => 1e-200,
            (_, true) => 0.5,
            (1, false) => 0.1,
            _ => 0.9,
        }),
    )
    .unwrap();
    let frame =
        |xs: u8, ys: &dyn Fn(usize) -> u8| -> Vec<u8> { (0..f).map(|j| if j < x { xs } else { ys(j) }).collect() };
    let mut frames = frame(1, &|_| 1);
    for _ in 0..1000 {
        frames.extend(frame(0, &|j| u8::from(j % 2 == 0)));
    }
    for _ in 0..2 {
        frames.extend(frame(0, &|_| 1));
    }
    let s = Sequence::new(f, frames).unwrap();
    let (_, exact) = reference::log_forward(&m, &s);
    let ll = m.log_likelihood(&s).unwrap();
    assert!((ll - exact).abs() < 1e-9 * exact.abs(), "{ll} vs {exact}");
    assert_eq!(log_space_sequences(&m, std::slice::from_ref(&s)), 1);
    let sp = SparseHmm::from_dense(&m);
    let ll = sp.log_likelihood(&s).unwrap();
    assert!((ll - exact).abs() < 1e-9 * exact.abs(), "sparse: {ll} vs {exact}");
    assert_eq!(sparse_log_space_sequences(&sp, std::slice::from_ref(&s)), 1);
}

/// The backward pass's own check, through the public API of both engines
/// (the dense engine's unit test `backward_flags_a_rounded_away_mass_that_weighs`
/// has the same model): state 1 cannot leave itself. Two frames favour
/// state 1 by 351 nats each (state 0's forward mass e^-703, still normal),
/// then two favour state 0 by 356 nats each, which leaves state 1 a
/// backward mass of e^-712, rounded away. That mass is e^-9 of the
/// posterior at step 1: only the check of `z_t` sees it, and the sequence
/// must go to log space.
#[test]
fn a_backward_mass_rounded_away_that_weighs_sends_the_sequence_to_log_space() {
    let f = 162;
    let m = BernoulliHmm::new(
        vec![0.5, 0.5],
        Mat::from_fn(2, 2, |i, j| [[0.99, 0.01], [0.0, 1.0]][i][j]),
        Mat::from_fn(2, f, |i, _| if i == 0 { 0.9 } else { 0.1 }),
    )
    .unwrap();
    let frame = |ones: usize| -> Vec<u8> { (0..f).map(|j| u8::from(j < ones)).collect() };
    let s = Sequence::new(f, [frame(1), frame(1), frame(f), frame(f)].concat()).unwrap();
    let (g, xi, _) = reference::posterior(&m, &s);
    // The mass that matters: state 1 at step 1 holds about e^-9 of it.
    assert!(g[(1, 1)] > 1e-5 && g[(1, 1)] < 1e-3, "{}", g[(1, 1)]);
    both_engines_match_the_reference(&m, &s, 1e-12, 1);
    let sp = SparseHmm::from_dense(&m);
    let sparse_xi = sp.posterior(&s).unwrap().expected_transitions;
    for ((i, j), v) in sp.edge_list().zip(&sparse_xi) {
        assert!((v - xi[(i, j)]).abs() < 1e-12, "edge {i} -> {j}: {v} vs {}", xi[(i, j)]);
    }
}

/// A small `z_t` alone is no loss: states 0 and 1 are told apart by 650 nats
/// at each of two frames, first for state 0 (or 2), then for state 1, so
/// `z_0 = sum_j alpha_0j beta_0j` is about e^-650, below `Z_SAFE` (e^-600),
/// while every mass stays a normal number. State 2 cannot emit the second
/// frame (feature 0 is always 1 for it), so its backward mass at step 0 is
/// exactly 0: a true zero, not a mass rounded away. Neither engine may send
/// the sequence to log space, and both give the exact posterior.
#[test]
fn a_small_normaliser_without_a_loss_stays_in_scaled_arithmetic() {
    let f = 297;
    let m = BernoulliHmm::new(
        vec![1.0 / 3.0; 3],
        Mat::identity(3, 3),
        Mat::from_fn(3, f, |i, j| match (i, j) {
            (2, 0) => 1.0,
            (_, 0) => 0.5,
            (1, _) => 0.1,
            _ => 0.9,
        }),
    )
    .unwrap();
    let frames: Vec<u8> = [vec![1u8; f], vec![0u8; f]].concat();
    let s = Sequence::new(f, frames).unwrap();
    let (g, _, exact) = reference::posterior(&m, &s);
    // By hand: the two frames' likelihood ratios cancel, so the posterior
    // is 1/2 on states 0 and 1 at both steps.
    for t in 0..2 {
        assert!((g[(t, 0)] - 0.5).abs() < 1e-12 && (g[(t, 1)] - 0.5).abs() < 1e-12 && g[(t, 2)] == 0.0);
    }
    let want = (1.0f64 / 3.0).ln() + 2.0f64.ln() + 0.5f64.ln() * 2.0 + 296.0 * (0.9f64.ln() + 0.1f64.ln());
    assert!((exact - want).abs() < 1e-12 * want.abs(), "{exact} vs {want}");
    both_engines_match_the_reference(&m, &s, 1e-12, 0);
}

/// An online log-space step from a belief, through the transitions. The
/// second frame's emission terms are e^-921 apart (state 0 sees two
/// features of probability 1e-200), past what scaled arithmetic may shift,
/// so that step is done in log space, from the first frame's belief. State
/// 0's belief is then about e^-920, below what probabilities hold (the
/// belief shows 0), so the filter keeps it in log space for the third
/// frame, which fills it again through the edge 1 -> 0; the scaled steps go
/// on from there: two log-space steps. Every belief equals the offline
/// filter's (which is exact), and the first two steps are by hand.
#[test]
fn an_online_log_space_step_goes_through_the_transitions() {
    let m = BernoulliHmm::from_rows(
        &[0.5, 0.5],
        &[vec![0.6, 0.4], vec![0.3, 0.7]],
        &[vec![1e-200, 1e-200, 0.8], vec![0.5, 0.5, 0.3]],
    )
    .unwrap();
    let rows = [[0u8, 0, 1], [1, 1, 0], [0, 0, 1], [0, 0, 0], [0, 0, 1]];
    let s = Sequence::from_rows(&rows).unwrap();
    let offline = m.filter(&s).unwrap();
    // Frame 0: 0.5 x 0.8 against 0.5 x 0.25 x 0.3. Frame 1: state 1's
    // prediction 0.4 a + 0.7 (1 - a), times its emission 0.25 x 0.7.
    let a: f64 = 0.4 / 0.4375;
    let two = 0.4375f64.ln() + ((0.4 * a + 0.7 * (1.0 - a)) * 0.175).ln();
    macro_rules! check {
        ($on:expr, $engine:literal) => {
            let mut on = $on;
            for (t, frame) in rows.iter().enumerate() {
                let b = on.update(frame).unwrap().to_vec();
                for j in 0..2 {
                    assert!((b[j] - offline.filtered[(t, j)]).abs() < 1e-12, "{}: t {t} state {j}: {b:?}", $engine);
                }
                if t == 1 {
                    assert!((on.log_likelihood() - two).abs() < 1e-12, "{}: {} vs {two}", $engine, on.log_likelihood());
                    assert_eq!(b[0], 0.0, "{}", $engine);
                }
            }
            let ll = on.log_likelihood();
            assert!(
                (ll - offline.log_likelihood).abs() < 1e-12 * ll.abs(),
                "{}: {ll} vs {}",
                $engine,
                offline.log_likelihood
            );
            assert_eq!(on.log_space_steps(), 2, "{}", $engine);
        };
    }
    check!(m.online(), "dense");
    let sp = SparseHmm::from_dense(&m);
    check!(sp.online(), "sparse");
}

/// No state is lost on a long stream: two states that never mix; in each
/// block, frames favouring state 0 drive state 1 down by about 1,100 nats
/// (to e^-1100, far below the smallest `f64`), then frames favouring state
/// 1 bring it back by as many; 1,000,000 frames of such blocks, one stream.
/// The online filters (dense and sparse) keep state 1 through every block:
/// at every block's end their belief equals the exact one, worked out by
/// hand from the log-odds, and so does the log-likelihood of the stream.
#[test]
fn online_filters_keep_an_underflowed_state_over_a_million_frames() {
    let (a, b) = (0.9, 0.9 * (-10.0f64).exp());
    let m = BernoulliHmm::from_rows(&[0.5, 0.5], &[vec![1.0, 0.0], vec![0.0, 1.0]], &[vec![a], vec![b]]).unwrap();
    let sparse = SparseHmm::from_dense(&m);
    // A frame [1] favours state 0 by `down` nats, a frame [0] state 1 by `up`.
    let (down, up) = ((a / b).ln(), ((1.0 - b) / (1.0 - a)).ln());
    let n_down = 110usize;
    let n_up = (n_down as f64 * down / up).round() as usize;
    let block: Vec<u8> = std::iter::repeat_n(1u8, n_down).chain(std::iter::repeat_n(0u8, n_up)).collect();
    let blocks = 1_000_000 / block.len();
    let (mut on, mut on_s) = (m.online(), sparse.online());
    let (e0, e1) = ([(1.0 - a).ln(), a.ln()], [(1.0 - b).ln(), b.ln()]);
    // The log-odds of state 1 against state 0, and ln P(frames so far), by hand.
    let (mut log_odds, mut ll) = (0.0f64, 0.0f64);
    let mut lowest = 0.0f64;
    for k in 0..blocks {
        for &y in &block {
            let frame = [y];
            on.update(&frame).unwrap();
            on_s.update(&frame).unwrap();
            // ln P(y | past) = ln(w0 p0(y) + w1 p1(y)), w1 / w0 = e^log_odds, before this frame.
            let (p0, p1) = (e0[usize::from(y)], e1[usize::from(y)]);
            let softplus = |x: f64| x.max(0.0) + (-x.abs()).exp().ln_1p();
            let (u, v) = (p0 - softplus(log_odds), p1 + log_odds - softplus(log_odds));
            ll += u.max(v) + (-(u - v).abs()).exp().ln_1p();
            log_odds += p1 - p0;
            lowest = lowest.min(log_odds);
        }
        let want1 = 1.0 / (1.0 + (-log_odds).exp());
        assert!((on.belief()[1] - want1).abs() < 1e-9, "block {k}: {} vs {want1}", on.belief()[1]);
        assert!((on_s.belief()[1] - want1).abs() < 1e-9, "block {k}: sparse {} vs {want1}", on_s.belief()[1]);
    }
    assert!(blocks * block.len() > 990_000 && lowest < -1000.0, "{lowest}");
    for got in [on.log_likelihood(), on_s.log_likelihood()] {
        assert!((got - ll).abs() < 1e-9 * ll.abs(), "{got} vs {ll}");
    }
}
