//! End-to-end tests of the built `supportive` binary.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_supportive"))
}

fn tasks() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("supportive-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn ok(o: Output) -> String {
    assert!(o.status.success(), "failed: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

/// Runs and expects exit code 2 with a message containing `want`.
fn bad(cmd: &mut Command, want: &str) {
    let o = cmd.output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains(want), "{err:?} should contain {want:?}");
    assert!(!err.contains("panicked"), "{err}");
}

fn pipeline(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let data = dir.join("data.csv");
    let model = dir.join("model.json");
    let beh = dir.join("behaviours.json");
    ok(bin()
        .args(["simulate", "--task"])
        .arg(tasks().join("chair.toml"))
        .args(["--sequences", "80", "--seed", "3", "-o"])
        .arg(&data)
        .output()
        .unwrap());
    ok(bin()
        .arg("fit")
        .arg(&data)
        .args(["--states", "12", "--max-iterations", "30", "--seed", "1", "-o"])
        .arg(&model)
        .output()
        .unwrap());
    ok(bin().arg("label").arg(&model).arg(&data).arg("-o").arg(&beh).output().unwrap());
    (data, model, beh)
}

#[test]
fn round_trip_matches_the_library_and_streams_frame_by_frame() {
    let dir = tmp("round");
    let (data, model, beh) = pipeline(&dir);
    let text = std::fs::read_to_string(&data).unwrap();
    assert!(text.starts_with("sequence,step,f0,f1,f2,f3,f4,bring_back,bring_screwdriver,bring_seat,clean_up,hold\n"));
    let m = hmm_core::BernoulliHmm::from_json(&std::fs::read_to_string(&model).unwrap()).unwrap();
    let bm = labels::BehaviourModel::from_json(&std::fs::read_to_string(&beh).unwrap()).unwrap();
    // Score: one line per sequence, equal to the library.
    let scores = ok(bin().arg("score").arg(&model).arg(&data).output().unwrap());
    let lines: Vec<&str> = scores.lines().collect();
    assert_eq!(lines[0], "sequence,loglik");
    assert_eq!(lines.len(), 81);
    // Sequence 0's frames, from the data file.
    let rows: Vec<Vec<u8>> = text
        .lines()
        .skip(1)
        .filter(|l| l.starts_with("0,"))
        .map(|l| l.split(',').skip(2).take(5).map(|v| v.parse().unwrap()).collect())
        .collect();
    let seq = hmm_core::Sequence::from_rows(&rows).unwrap();
    let ll: f64 = lines[1].split(',').nth(1).unwrap().parse().unwrap();
    assert_eq!(ll, m.log_likelihood(&seq).unwrap());
    let decoded = ok(bin().arg("decode").arg(&model).arg(&data).output().unwrap());
    let v = m.viterbi(&seq).unwrap();
    let want: Vec<String> = v.states.iter().map(usize::to_string).collect();
    assert_eq!(decoded.lines().nth(1).unwrap(), format!("0,{},{}", v.log_probability, want.join(" ")));
    // Predict through a pipe, one frame at a time, waiting for each answer.
    let mut child =
        bin().arg("predict").arg(&model).arg(&beh).stdin(Stdio::piped()).stdout(Stdio::piped()).spawn().unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let mut stdout = std::io::BufReader::new(child.stdout.take().unwrap());
    let offline = bm.predict(&m, &seq, 1).unwrap();
    for (t, row) in rows.iter().enumerate() {
        let line: Vec<String> = row.iter().map(u8::to_string).collect();
        if t % 2 == 0 {
            writeln!(stdin, "{}", line.join(",")).unwrap();
        } else {
            writeln!(stdin, "[{}]", line.join(", ")).unwrap();
        }
        stdin.flush().unwrap();
        let mut answer = String::new();
        std::io::BufRead::read_line(&mut stdout, &mut answer).unwrap();
        let v: serde_json::Value = serde_json::from_str(&answer).unwrap();
        assert_eq!(v["step"], t);
        if t < offline.len() {
            for (u, name) in bm.behaviours().iter().enumerate() {
                assert_eq!(v["probabilities"][name].as_f64().unwrap(), offline[t][u], "step {t} {name}");
            }
        }
    }
    // A blank line, then a new sequence id, each start afresh: step 0 and
    // the first frame's predictions again.
    let first: Vec<String> = rows[0].iter().map(u8::to_string).collect();
    for line in [format!("\n{}", first.join(",")), format!("x,{}", first.join(",")), format!("y,{}", first.join(","))] {
        writeln!(stdin, "{line}").unwrap();
        stdin.flush().unwrap();
        let mut answer = String::new();
        std::io::BufRead::read_line(&mut stdout, &mut answer).unwrap();
        let v: serde_json::Value = serde_json::from_str(&answer).unwrap();
        assert_eq!(v["step"], 0, "{line:?}: {v}");
        for (u, name) in bm.behaviours().iter().enumerate() {
            assert_eq!(v["probabilities"][name].as_f64().unwrap(), offline[0][u], "{line:?} {name}");
        }
    }
    drop(stdin);
    assert!(child.wait().unwrap().success());
    // A horizon of 3 frames: the library's predict_within, frame by frame;
    // not beside an explicit --delay.
    let input: String = rows.iter().map(|r| r.iter().map(u8::to_string).collect::<Vec<_>>().join(",") + "\n").collect();
    let mut child = bin()
        .arg("predict")
        .arg(&model)
        .arg(&beh)
        .args(["--horizon", "3"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(input.as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let within = bm.predict_within(&m, &seq, &bm.horizon(&m, 3).unwrap()).unwrap();
    let answers: Vec<serde_json::Value> =
        String::from_utf8(out.stdout).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(answers.len(), rows.len());
    for (t, row) in within.iter().enumerate() {
        for (u, name) in bm.behaviours().iter().enumerate() {
            assert_eq!(answers[t]["probabilities"][name].as_f64().unwrap(), row[u], "step {t} {name}");
        }
    }
    bad(bin().arg("predict").arg(&model).arg(&beh).args(["--horizon", "3", "--delay", "2"]), "--delay");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_input_gives_a_message_and_exit_code_2() {
    let dir = tmp("bad");
    let (data, model, beh) = pipeline(&dir);
    let write = |name: &str, body: &str| {
        let p = dir.join(name);
        std::fs::write(&p, body).unwrap();
        p
    };
    let score = |p: &Path| {
        let mut c = bin();
        c.arg("score").arg(&model).arg(p);
        c
    };
    bad(&mut score(&write("empty.csv", "")), "empty");
    bad(&mut score(&write("ragged.csv", "sequence,step,f0,f1,f2,f3,f4\n0,0,0,0,0,0,0\n0,1,0,0\n")), "ragged.csv:3:");
    bad(
        &mut score(&write("value.csv", "sequence,step,f0,f1,f2,f3,f4\n0,0,0,0,2,0,0\n")),
        "value.csv:2: value `2` in column `f2`",
    );
    bad(&mut score(&write("cols.csv", "seq,step,f0\n0,0,1\n")), "cols.csv:1:");
    bad(&mut score(&write("nofeat.csv", "sequence,step,x\n0,0,1\n")), "`f0`");
    bad(
        &mut score(&write("order.csv", "sequence,step,f0,f1,f2,f3,f4\n0,0,0,0,0,0,0\n0,2,0,0,0,0,0\n")),
        "order.csv:3: step 2",
    );
    bad(
        &mut score(&write("split.csv", "sequence,step,f0,f1,f2,f3,f4\na,0,0,0,0,0,0\nb,0,0,0,0,0,0\na,0,1,0,0,0,0\n")),
        "split.csv:4: sequence `a` appears again",
    );
    bad(&mut score(&write("few.csv", "sequence,step,f0,f1,f2\n0,0,0,0,0\n")), "3 feature columns, but the model");
    bad(&mut score(&write("header.csv", "sequence,step,f0,f1,f2,f3,f4\n")), "no data rows");
    let bad_model = write("broken.json", "{\"format\": \"hmm-core/bernoulli-hmm\", \"version\": 1");
    bad(bin().arg("score").arg(&bad_model).arg(&data), "broken.json");
    let bad_model = write(
        "model2.json",
        &std::fs::read_to_string(&model).unwrap().replacen("\"n_states\": 12", "\"n_states\": 11", 1),
    );
    bad(bin().arg("score").arg(&bad_model).arg(&data), "`start` has 12 entries");
    bad(
        bin()
            .arg("label")
            .arg(&model)
            .arg(write("nolabels.csv", "sequence,step,f0,f1,f2,f3,f4\n0,0,0,0,0,0,0\n"))
            .arg("-o")
            .arg(dir.join("x.json")),
        "no label columns",
    );
    assert!(!dir.join("x.json").exists(), "no partial output");
    bad(bin().arg("score").arg(&model).arg(dir.join("missing.csv")), "cannot open");
    let mut child = bin()
        .arg("predict")
        .arg(&model)
        .arg(&beh)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(b"0,1,0,1,0\n0,1,9,1,0\n").unwrap();
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("stdin:2: feature 2 is `9`"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_subcommand_has_help() {
    for sub in ["simulate", "fit", "label", "score", "decode", "predict"] {
        let out = ok(bin().args([sub, "--help"]).output().unwrap());
        assert!(out.contains("Usage"), "{sub}");
    }
}

/// `fit --init segmental` is the library's flat start: the same model as
/// `hmm_core::fit` with `with_segmental_init`; a bad `--init` is a usage error.
#[test]
fn fit_with_the_flat_start_matches_the_library() {
    let dir = tmp("flat");
    let (data, _, _) = pipeline(&dir);
    let model = dir.join("flat.json");
    let o = bin()
        .arg("fit")
        .arg(&data)
        .args(["--states", "14", "--max-iterations", "20", "--seed", "5", "--init", "segmental", "-o"])
        .arg(&model)
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&o.stderr).into_owned();
    ok(o);
    let got = hmm_core::BernoulliHmm::from_json(&std::fs::read_to_string(&model).unwrap()).unwrap();
    let text = std::fs::read_to_string(&data).unwrap();
    let mut seqs: Vec<Vec<u8>> = Vec::new();
    for line in text.lines().skip(1) {
        let cols: Vec<&str> = line.split(',').collect();
        let i: usize = cols[0].parse().unwrap();
        if seqs.len() <= i {
            seqs.resize(i + 1, Vec::new());
        }
        seqs[i].extend(cols[2..7].iter().map(|v| v.parse::<u8>().unwrap()));
    }
    let seqs: Vec<hmm_core::Sequence> = seqs.into_iter().map(|f| hmm_core::Sequence::new(5, f).unwrap()).collect();
    let cfg = hmm_core::FitConfig::new(14)
        .with_max_iterations(20)
        .with_tolerance(1e-6)
        .with_emission_floor(1e-3)
        .with_segmental_init(5);
    let want = hmm_core::fit(&seqs, &cfg).unwrap();
    assert_eq!(got, want.model);
    // The log names the iterations and the stop, and empty states only when
    // there are some.
    assert!(log.contains(&format!("stopped after {} iterations", want.iterations)), "{log}");
    assert_eq!(log.contains("no posterior mass"), !want.empty_states.is_empty(), "{log}");
    bad(bin().arg("fit").arg(&data).args(["--states", "3", "--init", "magic", "-o"]).arg(dir.join("x.json")), "magic");
}

/// The task-structured model end to end: fit on legs-then-top, label three
/// demos, then score, decode and predict on top-then-legs (transfer); the
/// streamed predictions equal the library's.
#[test]
fn task_model_fits_labels_and_transfers() {
    let dir = tmp("task");
    let (train, leaves, labeled, test) =
        (dir.join("train.csv"), dir.join("leaves.json"), dir.join("labeled.json"), dir.join("test.csv"));
    let chair = tasks().join("chair.toml");
    let other = tasks().join("chair_transfer.toml");
    ok(bin()
        .args(["simulate", "--task"])
        .arg(&chair)
        .args(["--sequences", "120", "--seed", "4", "-o"])
        .arg(&train)
        .output()
        .unwrap());
    let o = bin()
        .arg("fit")
        .arg(&train)
        .arg("--task")
        .arg(&chair)
        .args(["--restarts", "2", "-o"])
        .arg(&leaves)
        .output()
        .unwrap();
    // Every trajectory runs every leaf, so each leaf has frames: none unseen.
    let log = String::from_utf8_lossy(&o.stderr).into_owned();
    ok(o);
    assert!(log.contains("stopped after") && !log.contains("no frame was attributed"), "{log}");
    let text = std::fs::read_to_string(&train).unwrap();
    let demos = dir.join("demos.csv");
    let keep: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with("sequence") || ["0,", "1,", "2,"].iter().any(|p| l.starts_with(p)))
        .collect();
    std::fs::write(&demos, keep.join("\n") + "\n").unwrap();
    let o =
        bin().arg("label").arg(&leaves).arg(&demos).arg("--task").arg(&chair).arg("-o").arg(&labeled).output().unwrap();
    // Every chair trajectory runs every leaf: no leaf is named unvisited.
    let log = String::from_utf8_lossy(&o.stderr).into_owned();
    ok(o);
    assert!(!log.contains("no demo visited"), "{log}");
    // The state prior: a number of visits >= 0, finite.
    let label_with = |prior: &str| {
        let mut c = bin();
        c.arg("label").arg(&leaves).arg(&demos).arg("--task").arg(&chair);
        c.arg(format!("--state-prior={prior}")).arg("-o");
        c.arg(dir.join("prior.json"));
        c
    };
    for prior in ["0", "2.5"] {
        ok(label_with(prior).output().unwrap());
    }
    for prior in ["-1", "NaN", "inf", "many"] {
        bad(&mut label_with(prior), "--state-prior");
    }
    // Same seed, same leaves: the same signatures on the other order.
    ok(bin()
        .args(["simulate", "--task"])
        .arg(&other)
        .args(["--sequences", "4", "--seed", "4", "-o"])
        .arg(&test)
        .output()
        .unwrap());
    let file = task_hmm::LeafModel::from_json(&std::fs::read_to_string(&labeled).unwrap()).unwrap();
    let other_task = {
        let t = std::fs::read_to_string(&other).unwrap();
        htm::load(&t, "chair_transfer.toml", |inc, _| {
            Ok((std::fs::read_to_string(tasks().join(inc)).unwrap(), inc.to_owned()))
        })
        .unwrap()
    };
    let model = file.laid_out_on(&other_task).unwrap();
    let predictor =
        task_hmm::Predictor::new(model.clone(), file.behaviours.as_ref().unwrap(), task_hmm::Pooling::Auto).unwrap();
    assert_eq!(predictor.pooling(), task_hmm::Pooling::PerLeaf);
    let test_text = std::fs::read_to_string(&test).unwrap();
    let rows: Vec<Vec<u8>> = test_text
        .lines()
        .skip(1)
        .filter(|l| l.starts_with("0,"))
        .map(|l| l.split(',').skip(2).take(5).map(|v| v.parse().unwrap()).collect())
        .collect();
    let seq = hmm_core::Sequence::from_rows(&rows).unwrap();
    let scores = ok(bin().arg("score").arg(&labeled).arg(&test).arg("--task").arg(&other).output().unwrap());
    let ll: f64 = scores.lines().nth(1).unwrap().split(',').nth(1).unwrap().parse().unwrap();
    assert_eq!(ll, model.hmm().log_likelihood(&seq).unwrap());
    let decoded = ok(bin().arg("decode").arg(&labeled).arg(&test).arg("--task").arg(&other).output().unwrap());
    assert!(decoded.starts_with("sequence,log_probability,leaves,kinds,skipped\n0,"));
    let row: Vec<&str> = decoded.lines().nth(1).unwrap().split(',').collect();
    let path = row[2].to_owned();
    assert_eq!(path.split(' ').count(), 13);
    assert!(path.starts_with("- gather_"), "{path}");
    // The strict model's frames are the start row, then steps; nothing skipped.
    assert_eq!(row[3], ["start"].into_iter().chain(std::iter::repeat_n("step", 12)).collect::<Vec<_>>().join(" "));
    assert_eq!(row[4], vec!["-"; 13].join(" "));
    let mut child = bin()
        .arg("predict")
        .arg(&labeled)
        .arg("--task")
        .arg(&other)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    // The sequence twice, after a blank line the second time: it starts
    // afresh (steps from 0, the same predictions).
    for pass in 0..2 {
        if pass == 1 {
            writeln!(stdin).unwrap();
        }
        for row in &rows {
            let line: Vec<String> = row.iter().map(u8::to_string).collect();
            writeln!(stdin, "{}", line.join(",")).unwrap();
        }
    }
    drop(stdin);
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let offline = predictor.predict(&seq, 1).unwrap();
    let names = predictor.table().behaviours();
    let answers = String::from_utf8(out.stdout).unwrap();
    let answers: Vec<&str> = answers.lines().collect();
    assert_eq!(answers.len(), 2 * rows.len());
    for (i, line) in answers.iter().enumerate() {
        let t = i % rows.len();
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(v["step"], t, "answer {i}: {v}");
        if t < offline.len() {
            // The robust model (the default fit): the online filter's
            // rounding, not the batch's.
            for (u, name) in names.iter().enumerate() {
                let got = v["probabilities"][name].as_f64().unwrap();
                assert!(
                    (got - offline[t][u]).abs() <= 1e-12 * offline[t][u],
                    "answer {i} {name}: {got} {}",
                    offline[t][u]
                );
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Long leaves with phase-type durations: `--duration-states phases:P`
/// writes a leaves file of that kind, which scores like the library's.
#[test]
fn task_model_with_phase_durations() {
    let dir = tmp("phases");
    let chair = tasks().join("chair.toml");
    let data = dir.join("data.csv");
    ok(bin()
        .args(["simulate", "--sequences", "6", "--seed", "4", "--frames", "8-12", "--task"])
        .arg(&chair)
        .arg("-o")
        .arg(&data)
        .output()
        .unwrap());
    let leaves = dir.join("leaves.json");
    ok(bin()
        .arg("fit")
        .arg(&data)
        .arg("--task")
        .arg(&chair)
        .args(["--duration-states", "phases:3", "--restarts", "1", "--max-iterations", "5", "-o"])
        .arg(&leaves)
        .output()
        .unwrap());
    let file = task_hmm::LeafModel::from_json(&std::fs::read_to_string(&leaves).unwrap()).unwrap();
    assert_eq!(file.leaves.duration_kind(), task_hmm::DurationKind::Phases);
    assert!(file.leaves.leaves().values().all(|p| p.stay.len() == 3));
    let out = bin().arg("score").arg(&leaves).arg(&data).arg("--task").arg(&chair).output().unwrap();
    ok(out.clone());
    let task = htm::load(&std::fs::read_to_string(&chair).unwrap(), "chair.toml", |inc, _| {
        Ok((std::fs::read_to_string(tasks().join(inc)).unwrap(), inc.to_owned()))
    })
    .unwrap();
    // The robust model by default, read as the file says (complete recordings).
    assert_eq!(file.ending, task_hmm::Ending::WithTask);
    let model = file.laid_out_on(&task).unwrap();
    let text = std::fs::read_to_string(&data).unwrap();
    let mut frames: Vec<Vec<u8>> = vec![Vec::new(); 6];
    for line in text.lines().skip(1) {
        let cells: Vec<&str> = line.split(',').collect();
        let s: usize = cells[0].parse().unwrap();
        frames[s].extend(cells[2..7].iter().map(|c| c.parse::<u8>().unwrap()));
    }
    let seqs: Vec<hmm_core::Sequence> = frames.into_iter().map(|f| hmm_core::Sequence::new(5, f).unwrap()).collect();
    let want = model.log_likelihoods(&seqs, hmm_core::Par::Seq).unwrap();
    let got: Vec<f64> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    assert_eq!(got.len(), 6);
    for (g, w) in got.iter().zip(&want) {
        assert!((g - w).abs() <= 1e-9 * w.abs(), "{g} vs {w}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn task_model_bad_input_is_named() {
    let dir = tmp("taskbad");
    let (data, model, beh) = pipeline(&dir);
    let chair = tasks().join("chair.toml");
    let leaves = dir.join("leaves.json");
    bad(bin().arg("fit").arg(&data).arg("--task").arg(dir.join("none.toml")).arg("-o").arg(&leaves), "none.toml");
    bad(
        bin().arg("fit").arg(&data).arg("--task").arg(&chair).args(["--states", "3", "-o"]).arg(&leaves),
        "cannot be used with",
    );
    bad(
        bin().arg("fit").arg(&data).arg("--task").arg(&chair).args(["--duration-states", "many", "-o"]).arg(&leaves),
        "`many`",
    );
    assert!(!leaves.exists(), "no partial output");
    ok(bin()
        .arg("fit")
        .arg(&data)
        .arg("--task")
        .arg(&chair)
        .args(["--restarts", "1", "-o"])
        .arg(&leaves)
        .output()
        .unwrap());
    bad(bin().arg("score").arg(&leaves).arg(&data), "give the task with `--task`");
    bad(bin().arg("label").arg(&leaves).arg(&data).arg("-o").arg(dir.join("l.json")), "give the task with `--task`");
    bad(bin().arg("predict").arg(&leaves).arg("--task").arg(&chair), "run `supportive label`");
    // Demos with 4 features for leaves of 5.
    let four = dir.join("four.csv");
    ok(bin()
        .args(["simulate", "--features", "4", "--sequences", "2", "--task"])
        .arg(&chair)
        .arg("-o")
        .arg(&four)
        .output()
        .unwrap());
    bad(
        bin().arg("label").arg(&leaves).arg(&four).arg("--task").arg(&chair).arg("-o").arg(dir.join("l4.json")),
        "four.csv:1: 4 feature columns, but the model",
    );
    bad(bin().arg("predict").arg(&leaves).arg(&beh).arg("--task").arg(&chair), "give no behaviours file");
    bad(bin().arg("score").arg(&leaves).arg(&data).arg("--task").arg(tasks().join("bookshelf.toml")), "has leaf `");
    let cut = dir.join("cut.json");
    let text = std::fs::read_to_string(&leaves).unwrap();
    std::fs::write(&cut, &text[..text.len() / 3]).unwrap();
    bad(bin().arg("score").arg(&cut).arg(&data).arg("--task").arg(&chair), "cut.json");
    bad(bin().arg("score").arg(&model).arg(&data).arg("--task").arg(&chair), "model.json");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--on-error skip`: bad lines get an error line each, in order, and the
/// good frames between them get exactly the library's predictions of the
/// good frames alone (the sequence went on through the bad lines).
#[test]
fn predict_skips_bad_lines_and_keeps_the_sequence() {
    let dir = tmp("skip");
    let (_, model, beh) = pipeline(&dir);
    let m = hmm_core::BernoulliHmm::from_json(&std::fs::read_to_string(&model).unwrap()).unwrap();
    let bm = labels::BehaviourModel::from_json(&std::fs::read_to_string(&beh).unwrap()).unwrap();
    let good = [[0u8, 1, 0, 1, 0], [1, 1, 0, 0, 1], [0, 0, 1, 1, 0], [1, 0, 1, 0, 1]];
    let mut input = String::new();
    for (t, g) in good.iter().enumerate() {
        let row: Vec<String> = g.iter().map(u8::to_string).collect();
        input.push_str(&row.join(","));
        input.push('\n');
        if t < 3 {
            input.push_str(["0,1,9,1,0\n", "{\"frame\": [0, 1]}\n", "[0,1,0,1,0\n"][t]);
        }
    }
    let mut child = bin()
        .arg("predict")
        .arg(&model)
        .arg(&beh)
        .args(["--on-error", "skip"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(input.as_bytes()).unwrap();
    let out = ok(child.wait_with_output().unwrap());
    let v: Vec<serde_json::Value> = out.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(v.len(), 7);
    for (t, want_line) in [(0usize, None), (1, Some(2)), (2, Some(4)), (3, Some(6))] {
        let a = &v[2 * t];
        assert_eq!(a["step"], t, "{a}");
        let mut online = bm.online(&m, 1).unwrap();
        let mut last = Vec::new();
        for g in &good[..=t] {
            last = online.update(g).unwrap();
        }
        for (u, name) in bm.behaviours().iter().enumerate() {
            assert_eq!(a["probabilities"][name].as_f64().unwrap(), last[u], "frame {t} {name}");
        }
        if let Some(n) = want_line {
            let e = &v[2 * t - 1];
            assert_eq!(e["line"], n, "{e}");
            assert!(e["error"].is_string() && e.get("step").is_none(), "{e}");
        }
    }
    assert_eq!(v[1]["error"], "feature 2 is `9`, not 0 or 1");
    let _ = std::fs::remove_dir_all(&dir);
}

/// People who deviate, through the command: simulated with their truth,
/// fitted by the robust task model (its rates printed), decoded frame by
/// frame with kinds, and predicted online with the probability that each
/// frame is off the task tree.
#[test]
fn deviations_from_simulate_to_predict() {
    let dir = tmp("deviations");
    let (data, truth, leaves, labeled) =
        (dir.join("d.csv"), dir.join("truth.csv"), dir.join("l.json"), dir.join("lab.json"));
    let chair = tasks().join("chair.toml");
    ok(bin()
        .args(["simulate", "--task"])
        .arg(&chair)
        .args(["--sequences", "120", "--seed", "5", "--deviations", "pause=0.05,skip=0.03,swap=0.03", "--truth"])
        .arg(&truth)
        .arg("-o")
        .arg(&data)
        .output()
        .unwrap());
    let kinds: Vec<String> = std::fs::read_to_string(&truth)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(2).unwrap().to_owned())
        .collect();
    assert!(kinds.iter().any(|k| k == "pause") && kinds.iter().any(|k| k == "swap"));
    assert!(!kinds.iter().any(|k| k == "repeat" || k == "foreign"));
    let fitted = bin()
        .arg("fit")
        .arg(&data)
        .arg("--task")
        .arg(&chair)
        .args(["--ending", "open", "--restarts", "2", "--max-iterations", "30", "-o"])
        .arg(&leaves)
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&fitted.stderr).into_owned();
    assert!(fitted.status.success() && log.contains("deviations per step: pause"), "{log}");
    // Read as recordings that each hold one whole task (the default): the
    // library's fit with `Ending::WithTask` (to EM's tolerance), not the
    // open one's; `--ending` is the robust model's (it conflicts with
    // `--strict`).
    let whole = dir.join("whole.json");
    let run = bin()
        .arg("fit")
        .arg(&data)
        .arg("--task")
        .arg(&chair)
        .args(["--restarts", "2", "--max-iterations", "30", "-o"])
        .arg(&whole)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let task = htm::load(&std::fs::read_to_string(&chair).unwrap(), "chair.toml", |inc, _| {
        Ok((std::fs::read_to_string(tasks().join(inc)).unwrap(), inc.to_owned()))
    })
    .unwrap();
    let seqs: Vec<hmm_core::Sequence> = std::fs::read_to_string(&data)
        .unwrap()
        .lines()
        .skip(1)
        .fold(Vec::<(String, Vec<u8>)>::new(), |mut acc, l| {
            let cols: Vec<&str> = l.split(',').collect();
            let frame = cols[2..7].iter().map(|x| x.parse::<u8>().unwrap());
            match acc.last_mut() {
                Some((id, v)) if id == cols[0] => v.extend(frame),
                _ => acc.push((cols[0].to_owned(), frame.collect())),
            }
            acc
        })
        .into_iter()
        .map(|(_, v)| hmm_core::Sequence::new(5, v).unwrap())
        .collect();
    let cfg = task_hmm::TaskFitConfig::new().with_restarts(2).with_max_iterations(30);
    let lib = task_hmm::fit(&task, &seqs, &cfg).unwrap();
    let file = task_hmm::LeafModel::from_json(&std::fs::read_to_string(&whole).unwrap()).unwrap();
    let (a, b) = (file.leaves.deviations().unwrap().per_step(), lib.model.leaves().deviations().unwrap().per_step());
    assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-3), "{a:?} vs {b:?}");
    assert_ne!(
        file.leaves.deviations(),
        task_hmm::LeafModel::from_json(&std::fs::read_to_string(&leaves).unwrap()).unwrap().leaves.deviations()
    );
    bad(
        bin().arg("fit").arg(&data).arg("--task").arg(&chair).args(["--strict", "--ending", "task", "-o"]).arg(&whole),
        "--strict",
    );
    bad(
        bin().arg("fit").arg(&data).arg("--task").arg(&chair).args(["--strict", "--deviations", "-o"]).arg(&whole),
        "--strict",
    );
    ok(bin().arg("label").arg(&leaves).arg(&data).arg("--task").arg(&chair).arg("-o").arg(&labeled).output().unwrap());
    let decoded = ok(bin().arg("decode").arg(&labeled).arg(&data).arg("--task").arg(&chair).output().unwrap());
    let frames: usize = decoded.lines().skip(1).map(|l| l.split(',').nth(3).unwrap().split(' ').count()).sum();
    assert_eq!(frames, kinds.len());
    assert!(decoded.lines().skip(1).any(|l| l.split(',').nth(3).unwrap().contains("pause")), "{decoded}");
    let mut child = bin()
        .arg("predict")
        .arg(&labeled)
        .arg("--task")
        .arg(&chair)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let text = std::fs::read_to_string(&data).unwrap();
    let mut stdin = child.stdin.take().unwrap();
    for line in text.lines().skip(1).take(40) {
        writeln!(stdin, "{}", line.split(',').take(7).collect::<Vec<_>>().join(",")).unwrap();
    }
    drop(stdin);
    let out = String::from_utf8(child.wait_with_output().unwrap().stdout).unwrap();
    for line in out.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let p = v["off_tree"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&p), "{line}");
        assert!(v["kind"].is_string(), "{line}");
    }
    assert_eq!(out.lines().count(), 40);
    // Read as ending with the task (the default) or as going on after it:
    // each the library's, and they differ where the task may be over.
    let (task_out, rows) = stream_first_sequence(&labeled, &chair, &text, &["--ending", "task"]);
    assert_streamed_as_the_library(&labeled, &chair, &task_out, &rows, task_hmm::Ending::WithTask);
    let (open_out, rows) = stream_first_sequence(&labeled, &chair, &text, &["--ending", "open"]);
    assert_streamed_as_the_library(&labeled, &chair, &open_out, &rows, task_hmm::Ending::Open);
    assert_ne!(task_out, open_out);
    bad(bin().arg("predict").arg(&labeled).arg("--task").arg(&chair).args(["--ending", "later"]), "later");
}

/// `adapt`: a robust leaves file fitted on clean data, adapted to a person
/// who pauses, keeps its signatures and behaviours and learns a higher
/// total deviation rate (as printed); a strict leaves file is refused
/// naming the file.
#[test]
fn adapt_refits_the_rates_to_another_person() {
    let dir = tmp("adapt");
    let (clean, pauser, leaves, labeled, adapted, strict) = (
        dir.join("clean.csv"),
        dir.join("pauser.csv"),
        dir.join("l.json"),
        dir.join("lab.json"),
        dir.join("a.json"),
        dir.join("s.json"),
    );
    let chair = tasks().join("chair.toml");
    for (out, seed, dev) in [(&clean, "7", "0"), (&pauser, "8", "pause=0.2")] {
        ok(bin()
            .args(["simulate", "--task"])
            .arg(&chair)
            .args(["--sequences", "120", "--seed", seed, "--deviations", dev, "-o"])
            .arg(out)
            .output()
            .unwrap());
    }
    // The total rate per step that a command printed on stderr.
    let total = |log: &str| -> f64 {
        let line = log.lines().find(|l| l.starts_with("deviations per step: ")).expect("rates printed");
        line.split(", ").map(|kv| kv.rsplit(' ').next().unwrap().parse::<f64>().unwrap()).sum()
    };
    let fit = |out: &std::path::Path, robust: bool| -> String {
        let mut c = bin();
        c.arg("fit").arg(&clean).arg("--task").arg(&chair).args(["--restarts", "1", "--max-iterations", "30"]);
        if !robust {
            c.arg("--strict");
        }
        let o = c.arg("-o").arg(out).output().unwrap();
        assert!(o.status.success());
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let clean_rate = total(&fit(&leaves, true));
    fit(&strict, false);
    ok(bin().arg("label").arg(&leaves).arg(&clean).arg("--task").arg(&chair).arg("-o").arg(&labeled).output().unwrap());
    let run = bin()
        .arg("adapt")
        .arg(&labeled)
        .arg(&pauser)
        .arg("--task")
        .arg(&chair)
        .arg("-o")
        .arg(&adapted)
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&run.stderr).into_owned();
    assert!(run.status.success() && log.contains("deviations per step: pause"), "{log}");
    let read = |p: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let (before, after) = (read(&labeled), read(&adapted));
    assert_eq!(before["behaviours"], after["behaviours"]);
    for (name, leaf) in before["leaves"].as_object().unwrap() {
        assert_eq!(leaf["signature"], after["leaves"][name]["signature"], "leaf {name}");
    }
    assert!(total(&log) > clean_rate + 0.1, "{clean_rate} -> {log}");
    let refused = bin()
        .arg("adapt")
        .arg(&strict)
        .arg(&pauser)
        .arg("--task")
        .arg(&chair)
        .arg("-o")
        .arg(&adapted)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&refused.stderr).into_owned();
    assert_eq!(refused.status.code(), Some(2), "{err}");
    assert!(err.contains("s.json") && err.contains("no deviation states"), "{err}");
}

/// `fit --emission gaussian:full` on real values with empty cells, then
/// `label`, `score`, `decode` and `predict` (empty fields and JSON nulls
/// as missing values), each equal to the library on the model file written.
#[test]
fn a_gaussian_model_with_missing_values_runs_the_pipeline() {
    use hmm_core::emission::{Emission, Gaussian};
    use hmm_core::{Hmm, Mat, Par, Recording};
    use rand::SeedableRng;
    let dir = tmp("gaussian");
    let means = Mat::from_fn(2, 2, |j, f| [[0.0, 1.0], [3.0, -2.0]][j][f]);
    let truth = Hmm::new(
        vec![0.5, 0.5],
        Mat::from_fn(2, 2, |i, j| if i == j { 0.85 } else { 0.15 }),
        Emission::Gaussian(Gaussian::diag(means, &Mat::from_fn(2, 2, |_, _| 0.5)).unwrap()),
    )
    .unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let mut text = String::from("sequence,step,f0,f1,first\n");
    let mut recs = Vec::new();
    for s in 0..30 {
        let (states, rec) = truth.sample(12, &mut rng);
        let mut values = Vec::new();
        for (t, &state) in states.iter().enumerate() {
            let f: Vec<String> = rec
                .frame(t)
                .iter()
                .enumerate()
                .map(|(j, v)| if (s + t + j) % 7 == 0 { String::new() } else { format!("{v}") })
                .collect();
            values.extend(f.iter().map(|v| if v.is_empty() { f64::NAN } else { v.parse().unwrap() }));
            text += &format!("{s},{t},{},{}\n", f.join(","), u8::from(state == 0));
        }
        recs.push(Recording::new(2, values).unwrap());
    }
    let data = dir.join("real.csv");
    std::fs::write(&data, &text).unwrap();
    let (model, beh) = (dir.join("g.json"), dir.join("b.json"));
    ok(bin()
        .arg("fit")
        .arg(&data)
        .args(["--states", "2", "--emission", "gaussian:full", "--restarts", "2", "-o"])
        .arg(&model)
        .output()
        .unwrap());
    let m = Hmm::from_json(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert!(text.lines().filter(|l| l.split(',').any(str::is_empty)).count() > 30, "cells left empty");
    ok(bin().arg("label").arg(&model).arg(&data).arg("-o").arg(&beh).output().unwrap());
    let bm = labels::BehaviourModel::from_json(&std::fs::read_to_string(&beh).unwrap()).unwrap();
    let scores = ok(bin().arg("score").arg(&model).arg(&data).output().unwrap());
    let want = m.log_likelihoods(&recs, Par::Seq).unwrap();
    for (line, w) in scores.lines().skip(1).zip(&want) {
        assert_eq!(line.split(',').nth(1).unwrap().parse::<f64>().unwrap(), *w);
    }
    let decoded = ok(bin().arg("decode").arg(&model).arg(&data).output().unwrap());
    let v = &m.viterbi_paths(&recs[..1], Par::Seq).unwrap()[0];
    let states: Vec<String> = v.states.iter().map(usize::to_string).collect();
    assert_eq!(decoded.lines().nth(1).unwrap(), format!("0,{},{}", v.log_probability, states.join(" ")));
    // Streaming: sequence 0's frames as CSV (empty fields) and JSON (null).
    let input: String = (0..12)
        .map(|t| {
            let f: Vec<f64> = recs[0].frame(t).to_vec();
            if t % 2 == 0 {
                let cells: Vec<String> =
                    f.iter().map(|v| if v.is_nan() { String::new() } else { format!("{v}") }).collect();
                cells.join(",") + "\n"
            } else {
                let cells: Vec<String> =
                    f.iter().map(|v| if v.is_nan() { "null".into() } else { format!("{v}") }).collect();
                format!("[{}]\n", cells.join(", "))
            }
        })
        .collect();
    let mut child =
        bin().arg("predict").arg(&model).arg(&beh).stdin(Stdio::piped()).stdout(Stdio::piped()).spawn().unwrap();
    child.stdin.take().unwrap().write_all(input.as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let offline = bm.predict(&m, &recs[0], 1).unwrap();
    let answers: Vec<serde_json::Value> =
        String::from_utf8(out.stdout).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(answers.len(), 12);
    for (t, row) in offline.iter().enumerate() {
        assert_eq!(answers[t]["probabilities"]["first"].as_f64().unwrap(), row[0], "step {t}");
    }
    // Bad input, located.
    let bad_data = dir.join("bad.csv");
    std::fs::write(&bad_data, "sequence,step,f0,f1\na,0,1.5,abc\n").unwrap();
    bad(
        bin().arg("fit").arg(&bad_data).args(["--states", "2", "--emission", "gaussian", "-o"]).arg(dir.join("x")),
        "bad.csv:2: value `abc` in column `f1`",
    );
    bad(
        bin().arg("fit").arg(&data).args(["--states", "2", "--emission", "gamma", "-o"]).arg(dir.join("x")),
        "`gamma` is not",
    );
    bad(bin().arg("fit").arg(&data).args(["--states", "2", "-o"]).arg(dir.join("x")), "is not 0 or 1");
    bad(bin().arg("score").arg(&model).arg(&bad_data), "bad.csv:2");
    let mut child = bin()
        .arg("predict")
        .arg(&model)
        .arg(&beh)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(b"1.0,x\n").unwrap();
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("stdin:1: feature 1 is `x`, not a finite number or empty"));
    assert!(!dir.join("x").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `induce`: a task file from leaf sequences (the bookshelf's every
/// trajectory, as often as its probability says), which `simulate` then
/// reads; bad input named.
#[test]
fn induce_writes_a_task_file_the_other_commands_read() {
    let dir = tmp("induce");
    let text = std::fs::read_to_string(tasks().join("bookshelf.toml")).unwrap();
    let truth = htm::load(&text, "bookshelf.toml", |inc, _| {
        Ok((std::fs::read_to_string(tasks().join(inc)).unwrap(), inc.to_owned()))
    })
    .unwrap();
    let mut lines = String::from("# every trajectory of the bookshelf\n");
    for (t, p) in truth.enumerate(10_000).unwrap() {
        let names: Vec<&str> = t.iter().map(|&l| truth.leaves()[l].name.as_str()).collect();
        for _ in 0..(p * 96.0).round() as usize {
            lines += &format!("{}\n", names.join(if lines.len() % 2 == 0 { "," } else { " " }));
        }
    }
    let seqs = dir.join("seqs.txt");
    std::fs::write(&seqs, lines).unwrap();
    let out = dir.join("induced.toml");
    ok(bin().arg("induce").arg("--sequences").arg(&seqs).args(["--name", "shelf", "-o"]).arg(&out).output().unwrap());
    let induced = htm::Task::from_toml(&std::fs::read_to_string(&out).unwrap(), "induced.toml").unwrap();
    assert_eq!(induced.name(), "shelf");
    for (t, p) in truth.enumerate(10_000).unwrap() {
        let names: Vec<&str> = t.iter().map(|&l| truth.leaves()[l].name.as_str()).collect();
        assert!((induced.probability_of_names(&names).unwrap() - p).abs() < 1e-12);
    }
    ok(bin()
        .args(["simulate", "--task"])
        .arg(&out)
        .args(["--sequences", "3", "-o"])
        .arg(dir.join("s.csv"))
        .output()
        .unwrap());
    std::fs::write(&seqs, "a,b\n\n").unwrap();
    ok(bin().arg("induce").arg("--sequences").arg(&seqs).arg("-o").arg(&out).output().unwrap());
    std::fs::write(&seqs, "a,b\nc d=e\n").unwrap();
    bad(bin().arg("induce").arg("--sequences").arg(&seqs).arg("-o").arg(dir.join("no.toml")), "not a bare TOML key");
    assert!(!dir.join("no.toml").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `fit --emission` with blocks of columns of different families: the
/// model file holds them in order, `score` is the library's, and a value
/// of the wrong kind or a block count that does not fit is named.
#[test]
fn columns_of_different_families_fit_as_blocks() {
    use hmm_core::emission::Emission;
    use hmm_core::{Hmm, Par, Recording};
    let dir = tmp("blocks");
    let mut text = String::from("sequence,step,f0,f1,f2,f3\n");
    let mut recs = Vec::new();
    for s in 0..20usize {
        let mut values = Vec::new();
        for t in 0..8usize {
            let phase = usize::from(t >= 4);
            let g0 =
                if (s + t) % 5 == 0 { f64::NAN } else { phase as f64 * 2.0 + ((s * 7 + t * 3) % 10) as f64 / 10.0 };
            let g1 = -(phase as f64) + ((s * 3 + t) % 7) as f64 / 7.0;
            let cat = ((phase * 2 + (s + t) % 2) % 3) as f64;
            let bin = if (s * t) % 6 == 1 { f64::NAN } else { phase as f64 };
            let cell = |v: f64| if v.is_nan() { String::new() } else { format!("{v}") };
            text += &format!("{s},{t},{},{},{},{}\n", cell(g0), cell(g1), cell(cat), cell(bin));
            values.extend([g0, g1, cat, bin]);
        }
        recs.push(Recording::new(4, values).unwrap());
    }
    let data = dir.join("mixed.csv");
    std::fs::write(&data, &text).unwrap();
    let model = dir.join("m.json");
    ok(bin()
        .arg("fit")
        .arg(&data)
        .args(["--states", "2", "--emission", "gaussian:full*2,categorical,binary*1", "-o"])
        .arg(&model)
        .output()
        .unwrap());
    let m = Hmm::from_json(&std::fs::read_to_string(&model).unwrap()).unwrap();
    let Emission::Independent(blocks) = m.emission() else { panic!("blocks") };
    assert!(matches!(blocks.as_slice(), [Emission::Gaussian(_), Emission::Categorical(_), Emission::Bernoulli(_)]));
    let Emission::Categorical(c) = &blocks[1] else { unreachable!() };
    assert_eq!(c.n_symbols(), [3]);
    let scores = ok(bin().arg("score").arg(&model).arg(&data).output().unwrap());
    let want = m.log_likelihoods(&recs, Par::Seq).unwrap();
    for (line, w) in scores.lines().skip(1).zip(&want) {
        assert_eq!(line.split(',').nth(1).unwrap().parse::<f64>().unwrap(), *w);
    }
    let x = dir.join("x.json");
    let run = |spec: &str, csv: &std::path::Path| {
        let mut c = bin();
        c.arg("fit").arg(csv).args(["--states", "2", "--emission", spec, "-o"]).arg(&x);
        c
    };
    bad(&mut run("gaussian*2,categorical*1", &data), "the blocks take 3 columns, the data have 4");
    bad(&mut run("gaussian*2,categorical*1,binary*1,poisson", &data), "the blocks take 4 columns and more");
    bad(&mut run("gaussian,binary", &data), "at most one block may leave out its column count");
    bad(&mut run("bernoulli*2,binary", &data), "use `binary` in blocks");
    let wrong = text.lines().take(2).map(|l| l.to_owned() + "\n").collect::<String>().replace(",0\n", ",0.5\n");
    std::fs::write(dir.join("bad.csv"), wrong).unwrap();
    bad(
        &mut run("gaussian*2,categorical*1,binary", &dir.join("bad.csv")),
        "sequence `0`, step 0, column `f3`: 0.5 (a Bernoulli feature is 0 or 1)",
    );
    assert!(!x.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The task-structured model on sensor data: Gaussian signatures fitted on
/// continuous features with empty (lost) cells, labeled, scored, decoded and
/// streamed (empty fields lost), each answer equal to the library's; binary
/// features with lost cells fit Bernoulli signatures (`--emission binary`).
#[test]
fn task_model_on_sensor_data() {
    let dir = tmp("task-sensor");
    let (train, leaves, labeled) = (dir.join("train.csv"), dir.join("leaves.json"), dir.join("labeled.json"));
    let chair = tasks().join("chair.toml");
    ok(bin()
        .args(["simulate", "--task"])
        .arg(&chair)
        .args(["--sequences", "150", "--seed", "4", "--observation", "gaussian:0.4", "--dropout", "0.2", "-o"])
        .arg(&train)
        .output()
        .unwrap());
    let fit = |emission: &str, data: &Path, out: &Path| {
        ok(bin()
            .arg("fit")
            .arg(data)
            .arg("--task")
            .arg(&chair)
            .args(["--emission", emission, "--restarts", "1", "--max-iterations", "40", "-o"])
            .arg(out)
            .output()
            .unwrap())
    };
    fit("gaussian", &train, &leaves);
    let file = task_hmm::LeafModel::from_json(&std::fs::read_to_string(&leaves).unwrap()).unwrap();
    assert_eq!(file.leaves.signature_kind(), task_hmm::SignatureKind::Gaussian);
    ok(bin().arg("label").arg(&leaves).arg(&train).arg("--task").arg(&chair).arg("-o").arg(&labeled).output().unwrap());
    let scores = ok(bin().arg("score").arg(&labeled).arg(&train).arg("--task").arg(&chair).output().unwrap());
    assert_eq!(scores.lines().count(), 151);
    assert!(scores.lines().skip(1).all(|l| l.split(',').nth(1).unwrap().parse::<f64>().unwrap().is_finite()));
    let decoded = ok(bin().arg("decode").arg(&labeled).arg(&train).arg("--task").arg(&chair).output().unwrap());
    assert!(decoded.lines().nth(1).unwrap().contains("step"), "{decoded}");
    // Streamed: the first sequence's frames, lost values as empty fields,
    // each answer the library's online predictor's.
    let text = std::fs::read_to_string(&train).unwrap();
    let (out, rows) = stream_first_sequence(&labeled, &chair, &text, &[]);
    assert_streamed_as_the_library(&labeled, &chair, &out, &rows, task_hmm::Ending::WithTask);
    // People who deviate, seen by the same sensors: the robust model with
    // Gaussian signatures; streamed answers say how likely a frame is off
    // the tree.
    let deviating = dir.join("deviating.csv");
    ok(bin()
        .args(["simulate", "--task"])
        .arg(&chair)
        .args(["--sequences", "120", "--seed", "6", "--observation", "gaussian:0.4", "--dropout", "0.2"])
        .args(["--deviations", "0.1", "-o"])
        .arg(&deviating)
        .output()
        .unwrap());
    let robust = dir.join("robust.json");
    ok(bin()
        .arg("fit")
        .arg(&deviating)
        .arg("--task")
        .arg(&chair)
        .args(["--emission", "gaussian", "--deviations", "--restarts", "1", "--max-iterations", "30", "-o"])
        .arg(&robust)
        .output()
        .unwrap());
    let file = task_hmm::LeafModel::from_json(&std::fs::read_to_string(&robust).unwrap()).unwrap();
    assert_eq!(file.leaves.signature_kind(), task_hmm::SignatureKind::Gaussian);
    assert!(file.leaves.deviations().unwrap().gaussian.is_some());
    let robust_labeled = dir.join("robust_labeled.json");
    ok(bin()
        .arg("label")
        .arg(&robust)
        .arg(&deviating)
        .arg("--task")
        .arg(&chair)
        .arg("-o")
        .arg(&robust_labeled)
        .output()
        .unwrap());
    let (out, _) = stream_first_sequence(&robust_labeled, &chair, &text, &[]);
    assert_eq!(out.lines().count(), rows.len());
    for line in out.lines() {
        let got: serde_json::Value = serde_json::from_str(line).unwrap();
        let p = got["off_tree"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&p), "{line}");
        assert!(got["kind"].is_string(), "{line}");
    }
    // Binary features with lost cells: Bernoulli signatures.
    let lost = dir.join("lost.csv");
    ok(bin()
        .args(["simulate", "--task"])
        .arg(&chair)
        .args(["--sequences", "60", "--seed", "5", "--dropout", "0.3", "-o"])
        .arg(&lost)
        .output()
        .unwrap());
    let binary = dir.join("binary.json");
    fit("binary", &lost, &binary);
    let file = task_hmm::LeafModel::from_json(&std::fs::read_to_string(&binary).unwrap()).unwrap();
    assert_eq!(file.leaves.signature_kind(), task_hmm::SignatureKind::Bernoulli);
    let scores = ok(bin().arg("score").arg(&binary).arg(&lost).arg("--task").arg(&chair).output().unwrap());
    assert_eq!(scores.lines().count(), 61);
    // The default (`auto`) reads 0/1 columns with empty cells as `binary`
    // does, to the byte; the strict `bernoulli` refuses empty cells; other
    // families are refused.
    let auto = dir.join("auto.json");
    let same = ["--restarts", "1", "--max-iterations", "40", "-o"];
    ok(bin().arg("fit").arg(&lost).arg("--task").arg(&chair).args(same).arg(&auto).output().unwrap());
    assert_eq!(std::fs::read(&auto).unwrap(), std::fs::read(&binary).unwrap());
    // On the paper's 0/1 data with nothing lost it is `bernoulli`, to the byte.
    let clean = dir.join("clean.csv");
    ok(bin()
        .args(["simulate", "--task"])
        .arg(&chair)
        .args(["--sequences", "60", "--seed", "5", "-o"])
        .arg(&clean)
        .output()
        .unwrap());
    let (strict, found) = (dir.join("strict.json"), dir.join("found.json"));
    fit("bernoulli", &clean, &strict);
    ok(bin().arg("fit").arg(&clean).arg("--task").arg(&chair).args(same).arg(&found).output().unwrap());
    assert_eq!(std::fs::read(&found).unwrap(), std::fs::read(&strict).unwrap());
    for (emission, says) in
        [("bernoulli", "lost.csv"), ("gamma", "bernoulli, binary, gaussian, categorical or poisson")]
    {
        let mut cmd = bin();
        cmd.arg("fit")
            .arg(&lost)
            .arg("--task")
            .arg(&chair)
            .args(["--emission", emission, "-o"])
            .arg(dir.join("x.json"));
        bad(&mut cmd, says);
    }
    assert!(!dir.join("x.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `supportive induce DATA --leaves`: leaves fitted on one arrangement of
/// six leaves, 40 unlabeled recordings of another: the task file written
/// has that arrangement's trajectories (its scores are the true file's).
/// `induce DATA --n-leaves 6`: from the 300 training recordings alone, a
/// task of 6 leaves with the training task's 4 trajectories, and a leaves
/// file that scores the data on it as the true task's fit does. Frames
/// with neither, no leaves, and a bad name are refused by name.
#[test]
fn induce_builds_a_tree_over_learned_leaves() {
    let dir = tmp("induce_tree");
    let parts = "[leaves.a]\n[leaves.b]\n[leaves.c]\n[leaves.d]\n[leaves.e]\n[leaves.f]\n\
                 [nodes.ab]\nsequential = [\"a\", \"b\"]\n[nodes.cd]\nsequential = [\"c\", \"d\"]\n\
                 [nodes.abcd]\nparallel = [\"ab\", \"cd\"]\n[nodes.ef]\nparallel = [\"e\", \"f\"]\n";
    let (t, o) = (dir.join("t.toml"), dir.join("o.toml"));
    std::fs::write(&t, format!("name = \"t\"\nroot = \"r\"\n{parts}[nodes.r]\nsequential = [\"abcd\", \"ef\"]\n"))
        .unwrap();
    std::fs::write(&o, format!("name = \"o\"\nroot = \"r\"\n{parts}[nodes.r]\nsequential = [\"ef\", \"abcd\"]\n"))
        .unwrap();
    let (train, leaves, data, found) =
        (dir.join("train.csv"), dir.join("leaves.json"), dir.join("other.csv"), dir.join("found.toml"));
    let sim = |task: &Path, n: &str, out: &Path| {
        ok(bin()
            .args(["simulate", "--task"])
            .arg(task)
            .args(["--sequences", n, "--features", "6", "--seed", "5", "-o"])
            .arg(out)
            .output()
            .unwrap())
    };
    sim(&t, "300", &train);
    sim(&o, "40", &data);
    // The strict model, as `induce --n-leaves` fits (scored against it below).
    ok(bin().arg("fit").arg(&train).arg("--task").arg(&t).arg("--strict").arg("-o").arg(&leaves).output().unwrap());
    let out = bin()
        .arg("induce")
        .arg(&data)
        .arg("--leaves")
        .arg(&leaves)
        .args(["--name", "found", "-o"])
        .arg(&found)
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stderr).into_owned();
    ok(out);
    assert!(log.contains("log-likelihood of the data under every order of the leaves"), "{log}");
    assert!(log.contains("`found` allows 4 trajectories"), "{log}");
    assert!(!log.contains("warning"), "{log}");
    // Recordings cut after three steps end before any tree of the six leaves does.
    let text = std::fs::read_to_string(&data).unwrap();
    let cut: Vec<&str> = text
        .lines()
        .enumerate()
        .filter(|(i, l)| *i == 0 || l.split(',').nth(1).and_then(|s| s.parse::<usize>().ok()).is_some_and(|s| s <= 3))
        .map(|(_, l)| l)
        .collect();
    let cut_path = dir.join("cut.csv");
    std::fs::write(&cut_path, cut.join("\n") + "\n").unwrap();
    let out =
        bin().arg("induce").arg(&cut_path).arg("--leaves").arg(&leaves).arg("-o").arg(dir.join("cut.toml")).output();
    let log = String::from_utf8_lossy(&out.as_ref().unwrap().stderr).into_owned();
    ok(out.unwrap());
    assert!(log.contains("warning: 40 of 40 recordings end before `induced` does"), "{log}");
    let got = htm::Task::from_toml(&std::fs::read_to_string(&found).unwrap(), "found.toml").unwrap();
    assert_eq!(got.name(), "found");
    let scores = ok(bin().arg("score").arg(&leaves).arg(&data).arg("--task").arg(&found).output().unwrap());
    assert_eq!(scores, ok(bin().arg("score").arg(&leaves).arg(&data).arg("--task").arg(&o).output().unwrap()));
    let (learned, task) = (dir.join("learned.json"), dir.join("learned.toml"));
    let out = bin()
        .arg("induce")
        .arg(&train)
        .args(["--n-leaves", "6", "--name", "learned", "--threads", "2", "--leaves-output"])
        .arg(&learned)
        .arg("-o")
        .arg(&task)
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stderr).into_owned();
    ok(out);
    assert!(log.contains("`learned`: 6 leaves, 4 trajectories allowed"), "{log}");
    assert!(log.contains("frames per leaf (most probable leaf of each frame): leaf_1 300, "), "{log}");
    assert!(!log.contains("warning"), "{log}");
    // Seven leaves for six-frame recordings: each leaves a step undone.
    let out =
        bin().arg("induce").arg(&train).args(["--n-leaves", "7", "-o"]).arg(dir.join("seven.toml")).output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr).into_owned();
    ok(out);
    assert!(log.contains("warning: 300 of 300 recordings end before `induced` does"), "{log}");
    let got = htm::Task::from_toml(&std::fs::read_to_string(&task).unwrap(), "learned.toml").unwrap();
    assert_eq!((got.name(), got.n_leaves(), got.trajectory_count()), ("learned", 6, 4u32.into()));
    let score = |leaves: &Path, task: &Path| -> f64 {
        let out = ok(bin().arg("score").arg(leaves).arg(&train).arg("--task").arg(task).output().unwrap());
        out.lines().filter_map(|l| l.split(',').next_back()?.trim().parse::<f64>().ok()).sum()
    };
    let (given, induced) = (score(&leaves, &t), score(&learned, &task));
    assert!((given - induced).abs() < 1e-6 * given.abs(), "{given} vs {induced}");
    bad(bin().arg("induce").arg(&data).args(["-o"]).arg(dir.join("x.toml")), "--n-leaves");
    bad(bin().arg("induce").arg(&data).args(["--n-leaves", "0", "-o"]).arg(dir.join("x.toml")), "--n-leaves");
    bad(bin().arg("induce").arg(&data).args(["--n-leaves", "7-5", "-o"]).arg(dir.join("x.toml")), "--n-leaves");
    bad(bin().arg("induce").arg(&data).args(["--n-leaves", "six", "-o"]).arg(dir.join("x.toml")), "not a count");
    // A range: the counts tried, the six of the highest BIC kept.
    let out = bin()
        .arg("induce")
        .arg(&data)
        .args(["--n-leaves", "5-7", "--name", "counted", "-o"])
        .arg(dir.join("counted.toml"))
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stderr).into_owned();
    ok(out);
    assert!(log.contains("5 leaves: ") && log.contains("7 leaves: ") && log.contains("`counted`: 6 leaves"), "{log}");
    bad(
        bin()
            .arg("induce")
            .arg(&data)
            .arg("--leaves")
            .arg(&leaves)
            .args(["--name", "a b", "-o"])
            .arg(dir.join("x.toml")),
        "--name",
    );
    assert!(!dir.join("x.toml").exists());
}

/// `supportive rearrange`: leaves fitted on the chair (legs first) and 30
/// unlabeled trajectories of the other order give the other order's tree,
/// written as a task file that the other commands take.
#[test]
fn rearrange_finds_the_new_arrangement() {
    let dir = tmp("rearrange");
    let chair = tasks().join("chair.toml");
    let other = tasks().join("chair_transfer.toml");
    let (train, leaves, data, found) =
        (dir.join("train.csv"), dir.join("leaves.json"), dir.join("other.csv"), dir.join("found.toml"));
    let sim = |task: &Path, n: &str, out: &Path| {
        ok(bin()
            .args(["simulate", "--task"])
            .arg(task)
            .args(["--sequences", n, "--seed", "4", "-o"])
            .arg(out)
            .output()
            .unwrap())
    };
    sim(&chair, "300", &train);
    sim(&other, "30", &data);
    ok(bin()
        .arg("fit")
        .arg(&train)
        .arg("--task")
        .arg(&chair)
        .args(["--restarts", "2", "-o"])
        .arg(&leaves)
        .output()
        .unwrap());
    let o = bin()
        .arg("rearrange")
        .arg(&leaves)
        .arg(&data)
        .arg("--task")
        .arg(&chair)
        .args(["--name", "found", "-o"])
        .arg(&found)
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&o.stderr).into_owned();
    ok(o);
    assert!(log.contains("move chair: sequential [assemble_top, mount_legs]"), "{log}");
    let load = |p: &Path| {
        htm::load(&std::fs::read_to_string(p).unwrap(), &p.display().to_string(), |inc, _| {
            Ok((std::fs::read_to_string(tasks().join(inc)).unwrap(), inc.to_owned()))
        })
        .unwrap()
    };
    let (got, want) = (load(&found), load(&other));
    assert_eq!((got.name(), got.canonical_form()), ("found", want.canonical_form()));
    let scores = ok(bin().arg("score").arg(&leaves).arg(&data).arg("--task").arg(&found).output().unwrap());
    assert_eq!(scores, ok(bin().arg("score").arg(&leaves).arg(&data).arg("--task").arg(&other).output().unwrap()));
    bad(
        bin()
            .arg("rearrange")
            .arg(&leaves)
            .arg(&data)
            .arg("--task")
            .arg(&chair)
            .args(["--name", "a b", "-o"])
            .arg(dir.join("x.toml")),
        "--name",
    );
    assert!(!dir.join("x.toml").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Categorical detectors (`--observation categorical:S:A`), some cells
/// lost: `fit --task --emission categorical` learns each leaf's
/// distribution over each feature's symbols; streamed answers are the
/// library's online predictor's; a value that is not a symbol is named.
/// Counts fit Poisson signatures (`--emission poisson`).
#[test]
fn task_model_on_categorical_data() {
    let dir = tmp("task-categorical");
    let (train, leaves, labeled) = (dir.join("train.csv"), dir.join("leaves.json"), dir.join("labeled.json"));
    let chair = tasks().join("chair.toml");
    ok(bin()
        .args(["simulate", "--task"])
        .arg(&chair)
        .args(["--sequences", "150", "--seed", "4", "--observation", "categorical:4:0.7", "--dropout", "0.1", "-o"])
        .arg(&train)
        .output()
        .unwrap());
    let fit = |data: &Path, out: &Path| {
        bin()
            .arg("fit")
            .arg(data)
            .arg("--task")
            .arg(&chair)
            .args(["--emission", "categorical", "--restarts", "1", "--max-iterations", "40", "-o"])
            .arg(out)
            .output()
            .unwrap()
    };
    ok(fit(&train, &leaves));
    let file = task_hmm::LeafModel::from_json(&std::fs::read_to_string(&leaves).unwrap()).unwrap();
    assert_eq!(file.leaves.signature_kind(), task_hmm::SignatureKind::Categorical);
    assert_eq!(file.leaves.symbols(), Some(&[4usize; 5][..]));
    ok(bin().arg("label").arg(&leaves).arg(&train).arg("--task").arg(&chair).arg("-o").arg(&labeled).output().unwrap());
    let scores = ok(bin().arg("score").arg(&labeled).arg(&train).arg("--task").arg(&chair).output().unwrap());
    assert!(scores.lines().skip(1).all(|l| l.split(',').nth(1).unwrap().parse::<f64>().unwrap().is_finite()));
    let text = std::fs::read_to_string(&train).unwrap();
    let (out, rows) = stream_first_sequence(&labeled, &chair, &text, &[]);
    assert_streamed_as_the_library(&labeled, &chair, &out, &rows, task_hmm::Ending::WithTask);
    // A value that is not a symbol: named by sequence, frame and feature.
    let broken = dir.join("broken.csv");
    std::fs::write(&broken, with_cell(&text, 2, 3, "1.5")).unwrap();
    let o = fit(&broken, &dir.join("never.json"));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("frame 1, feature 1 = 1.5"), "{err}");
    assert!(!dir.join("never.json").exists());
    // Counts (`--observation poisson:C`): Poisson signatures.
    let counts = dir.join("counts.csv");
    ok(bin()
        .args(["simulate", "--task"])
        .arg(&chair)
        .args(["--sequences", "100", "--seed", "5", "--observation", "poisson:3", "-o"])
        .arg(&counts)
        .output()
        .unwrap());
    let rates = dir.join("rates.json");
    ok(bin()
        .arg("fit")
        .arg(&counts)
        .arg("--task")
        .arg(&chair)
        .args(["--emission", "poisson", "--restarts", "1", "--max-iterations", "30", "-o"])
        .arg(&rates)
        .output()
        .unwrap());
    let file = task_hmm::LeafModel::from_json(&std::fs::read_to_string(&rates).unwrap()).unwrap();
    assert_eq!(file.leaves.signature_kind(), task_hmm::SignatureKind::Poisson);
    let decoded = ok(bin().arg("decode").arg(&rates).arg(&counts).arg("--task").arg(&chair).output().unwrap());
    assert_eq!(decoded.lines().count(), 101);
}

/// Mixed sensors (`--observation binary*2,gaussian:0.5*2,categorical:3:0.7*1`,
/// 10 % lost): `fit --task --emission binary*2,gaussian*2,categorical`
/// learns mixed signatures, streamed predictions equal the library's, and
/// a value of the wrong kind for its block or blocks that do not cover the
/// columns are named, with no file left.
#[test]
fn task_model_on_mixed_data() {
    let dir = tmp("task-mixed");
    let (train, leaves, labeled) = (dir.join("train.csv"), dir.join("leaves.json"), dir.join("labeled.json"));
    let chair = tasks().join("chair.toml");
    ok(bin()
        .args(["simulate", "--task"])
        .arg(&chair)
        .args(["--sequences", "150", "--seed", "4", "--dropout", "0.1"])
        .args(["--observation", "binary*2,gaussian:0.5*2,categorical:3:0.7*1", "-o"])
        .arg(&train)
        .output()
        .unwrap());
    let fit = |data: &Path, emission: &str, out: &Path| {
        bin()
            .arg("fit")
            .arg(data)
            .arg("--task")
            .arg(&chair)
            .args(["--emission", emission, "--restarts", "1", "--max-iterations", "40", "-o"])
            .arg(out)
            .output()
            .unwrap()
    };
    ok(fit(&train, "binary*2,gaussian*2,categorical", &leaves));
    let file = task_hmm::LeafModel::from_json(&std::fs::read_to_string(&leaves).unwrap()).unwrap();
    use task_hmm::SignatureKind as K;
    assert_eq!(file.leaves.signature_kind(), K::Mixed);
    assert_eq!(file.leaves.blocks(), Some(&[(K::Bernoulli, 2), (K::Gaussian, 2), (K::Categorical, 1)][..]));
    assert_eq!(file.leaves.symbols(), Some(&[3usize][..]));
    ok(bin().arg("label").arg(&leaves).arg(&train).arg("--task").arg(&chair).arg("-o").arg(&labeled).output().unwrap());
    let text = std::fs::read_to_string(&train).unwrap();
    let (out, rows) = stream_first_sequence(&labeled, &chair, &text, &[]);
    assert_streamed_as_the_library(&labeled, &chair, &out, &rows, task_hmm::Ending::WithTask);
    // A 0.5 in a binary column: named by sequence, frame and feature.
    let broken = dir.join("broken.csv");
    std::fs::write(&broken, with_cell(&text, 2, 3, "0.5")).unwrap();
    // `auto` (the default) cannot tell the symbols from counts: it says so,
    // naming the column; on binary and real columns alone it finds the
    // blocks.
    let o =
        bin().arg("fit").arg(&train).arg("--task").arg(&chair).arg("-o").arg(dir.join("never.json")).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("column `f4` holds whole numbers 0 to 2"), "{err}");
    let no_symbols = dir.join("no_symbols.csv");
    let cut: String = text
        .lines()
        .map(|l| {
            let mut c: Vec<&str> = l.split(',').collect();
            c[6] = if c[6] == "f4" { "f4" } else { "0.5" };
            c.join(",") + "\n"
        })
        .collect();
    std::fs::write(&no_symbols, cut).unwrap();
    let found = dir.join("found.json");
    ok(bin()
        .arg("fit")
        .arg(&no_symbols)
        .arg("--task")
        .arg(&chair)
        .args(["--max-iterations", "5", "-o"])
        .arg(&found)
        .output()
        .unwrap());
    let file = task_hmm::LeafModel::from_json(&std::fs::read_to_string(&found).unwrap()).unwrap();
    assert_eq!(file.leaves.blocks(), Some(&[(K::Bernoulli, 2), (K::Gaussian, 3)][..]));
    for (data, emission, says) in [
        (&broken, "binary*2,gaussian*2,categorical", "feature 1 = 0.5"),
        (&train, "binary*2,gaussian*2", "the blocks take 4 columns, the data have 5"),
        (&train, "binary*2,gaussian:full*2,categorical", "gaussian (a variance per feature)"),
    ] {
        let o = fit(data, emission, &dir.join("never.json"));
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains(says), "{emission}: {err}");
        assert!(!dir.join("never.json").exists());
    }
}

/// A data file's `text` with the cell at `line` (0: the header) and
/// `column` replaced by `value`.
fn with_cell(text: &str, line: usize, column: usize, value: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let mut cells: Vec<String> = lines[line].split(',').map(str::to_owned).collect();
    cells[column] = value.to_owned();
    lines[line] = cells.join(",");
    lines.join("\n") + "\n"
}

/// `predict MODEL --task TASK` fed the first sequence of a data file's
/// text (5 features; lost values as empty fields): its output, and the
/// data rows streamed.
fn stream_first_sequence(model: &Path, task: &Path, text: &str, args: &[&str]) -> (String, Vec<String>) {
    let rows: Vec<String> = text.lines().skip(1).take_while(|l| l.starts_with("0,")).map(str::to_owned).collect();
    let stdin: String = rows.iter().map(|r| r.split(',').take(7).collect::<Vec<_>>().join(",") + "\n").collect();
    let mut child = bin()
        .arg("predict")
        .arg(model)
        .arg("--task")
        .arg(task)
        .args(args)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::io::Write::write_all(&mut child.stdin.take().unwrap(), stdin.as_bytes()).unwrap();
    (ok(child.wait_with_output().unwrap()), rows)
}

/// Each streamed answer `out` to the data `rows` is the library's online
/// predictor's (delay 1, recordings read to end as `ending` says) on the
/// same frames.
fn assert_streamed_as_the_library(
    model: &Path,
    task_file: &Path,
    out: &str,
    rows: &[String],
    ending: task_hmm::Ending,
) {
    let lab = task_hmm::LeafModel::from_json(&std::fs::read_to_string(model).unwrap()).unwrap();
    let task = htm::load(&std::fs::read_to_string(task_file).unwrap(), "chair.toml", |inc, _| {
        Ok((std::fs::read_to_string(tasks().join(inc)).unwrap(), inc.to_owned()))
    })
    .unwrap();
    let model = lab.laid_out_on(&task).unwrap();
    let p = task_hmm::Predictor::new(model, lab.behaviours.as_ref().unwrap(), task_hmm::Pooling::Auto)
        .unwrap()
        .with_ending(ending);
    let mut online = p.online(1);
    assert_eq!(out.lines().count(), rows.len());
    for (line, row) in out.lines().zip(rows) {
        let v: Vec<f64> =
            row.split(',').skip(2).take(5).map(|x| if x.is_empty() { f64::NAN } else { x.parse().unwrap() }).collect();
        let want = online.update_values(&v).unwrap();
        let got: serde_json::Value = serde_json::from_str(line).unwrap();
        for (b, w) in p.table().behaviours().iter().zip(&want) {
            let g = got["probabilities"][b].as_f64().unwrap();
            assert!((g - w).abs() < 1e-12, "{b}: {g} vs {w}");
        }
    }
}
