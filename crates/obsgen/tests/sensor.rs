//! Real-valued features and dropouts (module `sensor`): the documented
//! laws, checked on large fixed-seed samples against the parameters they
//! were drawn with, and the settings' text forms and checks.

use obsgen::{Dropout, Features, ObsConfig, Signatures, seed, simulate_many};

fn chair() -> htm::Task {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    let text = std::fs::read_to_string(dir.join("chair.toml")).unwrap();
    htm::load(&text, "chair.toml", |inc, _| Ok((std::fs::read_to_string(dir.join(inc)).unwrap(), inc.to_owned())))
        .unwrap()
}

#[test]
fn gaussian_frames_have_the_signature_as_mean_and_the_set_spread() {
    let task = chair();
    let sigs = Signatures::for_task(&task, 3, &mut seed::rng(seed::derive(1, &[0]))).unwrap();
    let cfg = ObsConfig::new(3).with_features(Features::Gaussian { sd: 0.4 });
    let data = simulate_many(&task, &sigs, &cfg, 3000, 9).unwrap();
    let names: Vec<&str> = task.leaves().iter().map(|l| l.name.as_str()).collect();
    // Per (leaf or start row, feature): count, sum, sum of squares.
    let mut acc = vec![[(0usize, 0.0f64, 0.0f64); 3]; names.len() + 1];
    for t in &data {
        assert!(t.frames.is_empty() && t.values.len() == 3 * t.n_frames());
        for k in 0..t.n_frames() {
            let row = t.frame_leaf[k].map_or(names.len(), |l| l);
            for (j, v) in t.value_frame(k).into_iter().enumerate() {
                let a = &mut acc[row][j];
                *a = (a.0 + 1, a.1 + v, a.2 + v * v);
            }
        }
    }
    for (row, per) in acc.iter().enumerate() {
        for (j, &(n, s, q)) in per.iter().enumerate() {
            let want = if row == names.len() { 0.0 } else { sigs.get(names[row]).unwrap()[j] };
            let mean = s / n as f64;
            let sd = (q / n as f64 - mean * mean).sqrt();
            // 5 standard errors of the mean, 3 % of the spread.
            assert!((mean - want).abs() < 5.0 * 0.4 / (n as f64).sqrt(), "row {row} feature {j}: {mean} vs {want}");
            assert!((sd - 0.4).abs() < 0.012, "row {row} feature {j}: sd {sd}");
        }
    }
}

/// Categorical frames: each row's true symbol (`floor(S p)`, symbol 0 for
/// the start row) seen at the set accuracy, every other symbol equally
/// often; the documented probability of each value.
#[test]
fn categorical_frames_show_the_true_symbol_at_the_set_accuracy() {
    let task = chair();
    let sigs = Signatures::for_task(&task, 3, &mut seed::rng(seed::derive(1, &[0]))).unwrap();
    let (symbols, accuracy) = (4usize, 0.7);
    let features = Features::Categorical { symbols, accuracy };
    let cfg = ObsConfig::new(3).with_features(features.clone());
    let data = simulate_many(&task, &sigs, &cfg, 3000, 9).unwrap();
    let names: Vec<&str> = task.leaves().iter().map(|l| l.name.as_str()).collect();
    // Per (leaf or start row, feature): how often each symbol is seen.
    let mut counts = vec![[[0usize; 4]; 3]; names.len() + 1];
    for t in &data {
        assert!(t.frames.is_empty() && t.values.len() == 3 * t.n_frames());
        for k in 0..t.n_frames() {
            let row = t.frame_leaf[k].map_or(names.len(), |l| l);
            for (j, v) in t.value_frame(k).into_iter().enumerate() {
                assert!(v.fract() == 0.0 && (0.0..4.0).contains(&v), "{v}");
                counts[row][j][v as usize] += 1;
            }
        }
    }
    for (row, per) in counts.iter().enumerate() {
        for (j, c) in per.iter().enumerate() {
            let p = if row == names.len() { 0.0 } else { sigs.get(names[row]).unwrap()[j] };
            // The true symbol by hand: the quarter of [0, 1] that p falls in.
            let truth = if p < 0.25 {
                0
            } else if p < 0.5 {
                1
            } else if p < 0.75 {
                2
            } else {
                3
            };
            assert_eq!(Features::symbol(symbols, p), truth);
            let n: usize = c.iter().sum();
            for (s, &k) in c.iter().enumerate() {
                let want = if s == truth { accuracy } else { 0.1 };
                assert!((features.categorical_probability(0, p, s as f64) - want).abs() < 1e-15);
                let got = k as f64 / n as f64;
                let se = (want * (1.0 - want) / n as f64).sqrt();
                assert!((got - want).abs() < 5.0 * se, "row {row} feature {j} symbol {s}: {got} vs {want}");
            }
        }
    }
    assert_eq!(features.categorical_probability(0, 0.1, 4.0), 0.0);
    assert_eq!(features.categorical_probability(0, 0.1, 0.5), 0.0);
    // A foreign action's frames: uniform over the symbols.
    let dev = obsgen::Deviations { foreign: 0.3, ..obsgen::Deviations::NONE };
    let data = simulate_many(&task, &sigs, &cfg.with_deviations(dev), 1000, 10).unwrap();
    let mut seen = [0usize; 4];
    for t in &data {
        for k in (0..t.n_frames()).filter(|&k| t.frame_kind[k] == obsgen::FrameKind::Foreign) {
            for v in t.value_frame(k) {
                seen[v as usize] += 1;
            }
        }
    }
    let n: usize = seen.iter().sum();
    assert!(n > 5000, "{n}");
    for (s, &k) in seen.iter().enumerate() {
        let got = k as f64 / n as f64;
        assert!((got - 0.25).abs() < 5.0 * (0.25 * 0.75 / n as f64).sqrt(), "symbol {s}: {got}");
        assert!((features.categorical_probability(0, f64::NAN, s as f64) - 0.25).abs() < 1e-15);
    }
    assert!(features.foreign_row(2).iter().all(|p| p.is_nan()));
    assert_eq!(Features::Binary.foreign_row(2), vec![obsgen::FOREIGN_PROBABILITY; 2]);
}

/// `Features::log_likelihood` of every family against values by hand, and
/// the true symbol at the ends of the signature range.
#[test]
fn log_likelihoods_and_symbols_by_hand() {
    let b = Features::Binary;
    assert!((b.log_likelihood(0, 0.2, 1.0) - 0.2f64.ln()).abs() < 1e-15);
    assert!((b.log_likelihood(0, 0.2, 0.0) - 0.8f64.ln()).abs() < 1e-15);
    assert_eq!(b.log_likelihood(0, 0.2, 0.5), f64::NEG_INFINITY);
    let g = Features::Gaussian { sd: 0.5 };
    // z = (0.9 - 0.4) / 0.5 = 1: -1/2.
    assert!((g.log_likelihood(0, 0.4, 0.9) + 0.5).abs() < 1e-15);
    assert!((g.log_likelihood(0, 0.4, -0.6) + 2.0).abs() < 1e-15);
    let c = Features::Categorical { symbols: 5, accuracy: 0.6 };
    // p = 0.5: symbol 2; the others 0.1 each.
    assert!((c.log_likelihood(0, 0.5, 2.0) - 0.6f64.ln()).abs() < 1e-15);
    assert!((c.log_likelihood(0, 0.5, 4.0) - 0.1f64.ln()).abs() < 1e-15);
    assert_eq!(c.log_likelihood(0, 0.5, 5.0), f64::NEG_INFINITY);
    for (p, s) in [(0.0, 0), (0.199, 0), (0.2, 1), (0.999, 4), (1.0, 4), (1.5, 4), (-0.5, 0)] {
        assert_eq!(Features::symbol(5, p), s, "p = {p}");
    }
    assert!(b.is_binary() && !g.is_binary() && !c.is_binary());
}

/// Poisson frames: counts whose mean and variance are `scale` times each
/// row's signature entry (0 for the start row).
#[test]
fn poisson_frames_count_at_the_signature_times_the_scale() {
    let task = chair();
    let sigs = Signatures::for_task(&task, 3, &mut seed::rng(seed::derive(1, &[0]))).unwrap();
    let scale = 6.0;
    let cfg = ObsConfig::new(3).with_features(Features::Poisson { scale });
    let data = simulate_many(&task, &sigs, &cfg, 3000, 9).unwrap();
    let names: Vec<&str> = task.leaves().iter().map(|l| l.name.as_str()).collect();
    let mut acc = vec![[(0usize, 0.0f64, 0.0f64); 3]; names.len() + 1];
    for t in &data {
        for k in 0..t.n_frames() {
            let row = t.frame_leaf[k].map_or(names.len(), |l| l);
            for (j, v) in t.value_frame(k).into_iter().enumerate() {
                assert!(v >= 0.0 && v.fract() == 0.0, "{v}");
                let a = &mut acc[row][j];
                *a = (a.0 + 1, a.1 + v, a.2 + v * v);
            }
        }
    }
    for (row, per) in acc.iter().enumerate() {
        for (j, &(n, s, q)) in per.iter().enumerate() {
            let want = scale * if row == names.len() { 0.0 } else { sigs.get(names[row]).unwrap()[j] };
            let (mean, var) = (s / n as f64, q / n as f64 - (s / n as f64).powi(2));
            assert!(
                (mean - want).abs() < 5.0 * (want / n as f64).sqrt() + 1e-12,
                "row {row} feature {j}: {mean} vs {want}"
            );
            // 5 standard errors of a Poisson sample's variance, (m + 2 m^2) / n.
            let se = ((want + 2.0 * want * want) / n as f64).sqrt();
            assert!((var - want).abs() < 5.0 * se + 1e-12, "row {row} feature {j}: variance {var} vs {want}");
        }
    }
    let f = Features::Poisson { scale };
    // ln P(y | p) up to ln y!: y ln(c p) - c p.
    assert!((f.log_likelihood(0, 0.5, 2.0) - (2.0 * 3.0f64.ln() - 3.0)).abs() < 1e-12);
    assert_eq!(f.log_likelihood(0, 0.0, 0.0), 0.0);
    assert_eq!(f.log_likelihood(0, 0.0, 1.0), f64::NEG_INFINITY);
    assert_eq!(f.log_likelihood(0, 0.5, 1.5), f64::NEG_INFINITY);
}

/// The fraction lost, and the chance of staying lost, of every feature.
fn loss_law(d: Dropout) -> (f64, f64, f64) {
    let task = chair();
    let sigs = Signatures::for_task(&task, 4, &mut seed::rng(seed::derive(2, &[0]))).unwrap();
    let cfg = ObsConfig::new(4).with_dropout(d);
    let data = simulate_many(&task, &sigs, &cfg, 4000, 11).unwrap();
    let (mut lost, mut total, mut stay, mut was_lost, mut enter, mut was_seen) = (0, 0, 0, 0, 0, 0);
    for t in &data {
        for k in 0..t.n_frames() {
            let now = t.value_frame(k);
            for (j, &v) in now.iter().enumerate() {
                total += 1;
                let l = v.is_nan();
                lost += usize::from(l);
                if !l {
                    // What is seen is what was drawn.
                    assert_eq!(v, f64::from(t.frame(k)[j]));
                }
                if k > 0 {
                    let before = t.value_frame(k - 1)[j].is_nan();
                    if before {
                        was_lost += 1;
                        stay += usize::from(l);
                    } else {
                        was_seen += 1;
                        enter += usize::from(l);
                    }
                }
            }
        }
    }
    (lost as f64 / total as f64, stay as f64 / was_lost as f64, enter as f64 / was_seen as f64)
}

#[test]
fn dropouts_lose_the_rate_in_runs_of_the_set_persistence() {
    let (rate, stay, enter) = loss_law(Dropout::independent(0.3));
    assert!(
        (rate - 0.3).abs() < 0.01 && (stay - 0.3).abs() < 0.015 && (enter - 0.3).abs() < 0.01,
        "{rate} {stay} {enter}"
    );
    let (rate, stay, enter) = loss_law(Dropout::bursts(0.2, 0.8));
    // e = 0.2 (1 - 0.8) / 0.8 = 0.05.
    assert!(
        (rate - 0.2).abs() < 0.01 && (stay - 0.8).abs() < 0.015 && (enter - 0.05).abs() < 0.005,
        "{rate} {stay} {enter}"
    );
}

#[test]
fn binary_data_without_dropouts_are_the_paper_s() {
    let task = chair();
    let sigs = Signatures::for_task(&task, 5, &mut seed::rng(seed::derive(3, &[0]))).unwrap();
    let plain = simulate_many(&task, &sigs, &ObsConfig::new(5), 20, 4).unwrap();
    let set = ObsConfig::new(5).with_features(Features::Binary).with_dropout(Dropout::NONE);
    assert_eq!(simulate_many(&task, &sigs, &set, 20, 4).unwrap(), plain);
    assert!(plain.iter().all(|t| t.values.is_empty()));
}

#[test]
fn settings_parse_and_bad_ones_are_refused() {
    assert_eq!("binary".parse::<Features>().unwrap(), Features::Binary);
    assert_eq!("gaussian:0.3".parse::<Features>().unwrap(), Features::Gaussian { sd: 0.3 });
    assert_eq!("categorical:5:0.8".parse::<Features>().unwrap(), Features::Categorical { symbols: 5, accuracy: 0.8 });
    assert_eq!("poisson:4".parse::<Features>().unwrap(), Features::Poisson { scale: 4.0 });
    for bad in [
        "gaussian:0",
        "gaussian:-1",
        "gaussian:x",
        "poisson",
        "gaussian",
        "categorical:4",
        "categorical:1:0.9",
        "categorical:4:0",
        "categorical:4:1.5",
        "categorical:x:0.5",
        "poisson:0",
        "poisson:1000",
    ] {
        assert!(bad.parse::<Features>().is_err(), "{bad}");
    }
    assert_eq!("0.1".parse::<Dropout>().unwrap(), Dropout::independent(0.1));
    assert_eq!("0.3:0.8".parse::<Dropout>().unwrap(), Dropout::bursts(0.3, 0.8));
    // rate 0.6 needs persistence >= 1/3: runs of one frame cannot lose 60 %.
    let e = "0.6:0.1".parse::<Dropout>().unwrap_err().to_string();
    assert!(e.contains("persistence >= 0.33"), "{e}");
    for bad in ["1", "-0.1", "0.2:1", "x", "0.2:y"] {
        assert!(bad.parse::<Dropout>().is_err(), "{bad}");
    }
    let task = chair();
    let sigs = Signatures::for_task(&task, 2, &mut seed::rng(1)).unwrap();
    let cfg = ObsConfig::new(2).with_dropout(Dropout::bursts(0.6, 0.1));
    assert!(matches!(simulate_many(&task, &sigs, &cfg, 1, 1), Err(obsgen::ObsError::BadDropout(_))));
}

/// Mixed blocks: each feature follows its block's law (binary 0/1 at the
/// signature's probability, Gaussian around it at the block's spread, a
/// categorical symbol), the text form names the blocks, and blocks that
/// do not describe the frames are refused.
#[test]
fn mixed_blocks_draw_each_feature_by_its_block_s_law() {
    let task = chair();
    let sigs = Signatures::for_task(&task, 4, &mut seed::rng(seed::derive(1, &[0]))).unwrap();
    let features: Features = "binary*2, gaussian:0.3*1, categorical:3:1*1".parse().unwrap();
    assert_eq!(
        features,
        Features::Mixed(vec![
            (2, Features::Binary),
            (1, Features::Gaussian { sd: 0.3 }),
            (1, Features::Categorical { symbols: 3, accuracy: 1.0 })
        ])
    );
    assert_eq!(features.n_features(), Some(4));
    assert_eq!(features.family(1), &Features::Binary);
    assert_eq!(features.family(2), &Features::Gaussian { sd: 0.3 });
    assert!(!features.is_binary() && "binary*1,binary*2".parse::<Features>().unwrap().is_binary());
    // The foreign row: uniform (NaN) for the categorical feature only.
    let noise = features.foreign_row(4);
    assert!(noise[..3].iter().all(|&p| p == obsgen::FOREIGN_PROBABILITY) && noise[3].is_nan());
    // ln P by the block's family.
    assert!((features.log_likelihood(0, 0.2, 1.0) - 0.2f64.ln()).abs() < 1e-15);
    assert!((features.log_likelihood(2, 0.2, 0.5) + 0.5).abs() < 1e-15);
    assert_eq!(features.log_likelihood(3, 0.5, 1.0), 0.0);
    assert_eq!(features.log_likelihood(3, 0.5, 2.0), f64::NEG_INFINITY);
    let cfg = ObsConfig::new(4).with_features(features);
    let data = simulate_many(&task, &sigs, &cfg, 3000, 9).unwrap();
    let names: Vec<&str> = task.leaves().iter().map(|l| l.name.as_str()).collect();
    let mut acc = vec![[(0usize, 0.0f64, 0.0f64); 4]; names.len() + 1];
    for t in &data {
        assert!(t.frames.is_empty() && t.values.len() == 4 * t.n_frames());
        for k in 0..t.n_frames() {
            let row = t.frame_leaf[k].map_or(names.len(), |l| l);
            let want = if row == names.len() { vec![0.0; 4] } else { sigs.get(names[row]).unwrap().to_vec() };
            let v = t.value_frame(k);
            assert!(v[..2].iter().all(|&b| b == 0.0 || b == 1.0), "{v:?}");
            assert_eq!(v[3], Features::symbol(3, want[3]) as f64, "accuracy 1: the true symbol");
            for (j, &x) in v.iter().enumerate() {
                let a = &mut acc[row][j];
                *a = (a.0 + 1, a.1 + x, a.2 + x * x);
            }
        }
    }
    for (row, per) in acc.iter().enumerate() {
        let want = if row == names.len() { vec![0.0; 4] } else { sigs.get(names[row]).unwrap().to_vec() };
        for (j, &(n, s, q)) in per.iter().enumerate().take(3) {
            let (mean, n) = (s / n as f64, n as f64);
            // Binary: 5 standard errors of a proportion; Gaussian: of the mean, and its spread.
            let se = if j < 2 { (want[j] * (1.0 - want[j]) / n).sqrt() } else { 0.3 / n.sqrt() };
            assert!((mean - want[j]).abs() < 5.0 * se + 1e-12, "row {row} feature {j}: {mean} vs {}", want[j]);
            if j == 2 {
                assert!(((q / n - mean * mean).sqrt() - 0.3).abs() < 0.01, "row {row}: spread");
            }
        }
    }
    for bad in ["binary*2,", "binary,gaussian:0.5*1", "binary*0,binary*2", "binary*x", "binary*2,gaussian:0*1"] {
        assert!(bad.parse::<Features>().is_err(), "{bad}");
    }
    let nested = Features::Mixed(vec![(1, Features::Mixed(vec![(1, Features::Binary)]))]);
    assert!(nested.validate().unwrap_err().to_string().contains("itself mixed"));
    assert!(Features::Mixed(vec![]).validate().is_err());
    // Blocks of 3 features for frames of 4.
    let cfg = ObsConfig::new(4).with_features("binary*1,gaussian:0.5*2".parse().unwrap());
    let e = simulate_many(&task, &sigs, &cfg, 1, 1).unwrap_err().to_string();
    assert!(e.contains("describe 3 features") && e.contains("have 4"), "{e}");
}

/// Gaussian spreads drawn per feature: within the range, the same for the
/// same seed, different across features; a bad range refused.
#[test]
fn gaussian_spreads_are_drawn_per_feature_within_the_range() {
    let sds = |seed: u64| -> Vec<f64> {
        match Features::gaussian_spreads(6, 0.3, 0.8, &mut seed::rng(seed)).unwrap() {
            Features::Mixed(blocks) => blocks
                .iter()
                .map(|b| match b {
                    (1, Features::Gaussian { sd }) => *sd,
                    other => panic!("{other:?}"),
                })
                .collect(),
            other => panic!("{other:?}"),
        }
    };
    let a = sds(4);
    assert_eq!(a, sds(4));
    assert_ne!(a, sds(5));
    assert!(a.iter().all(|&sd| (0.3..=0.8).contains(&sd)), "{a:?}");
    assert!(a.windows(2).any(|w| w[0] != w[1]));
    let same = Features::gaussian_spreads(2, 0.5, 0.5, &mut seed::rng(1)).unwrap();
    assert_eq!(same, Features::Mixed(vec![(1, Features::Gaussian { sd: 0.5 }); 2]));
    for (min, max, n) in [(0.0, 1.0, 3), (0.5, 0.4, 3), (0.2, f64::INFINITY, 3), (0.2, 0.4, 0)] {
        assert!(Features::gaussian_spreads(n, min, max, &mut seed::rng(1)).is_err(), "{min} {max} {n}");
    }
}
