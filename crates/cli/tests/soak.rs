//! The soak test of `supportive predict` (issue #12, item 5): one process,
//! 1,000,000 input lines at K = 128, every 1,000th line bad, under
//! `--on-error skip`. Every line gets its answer, in order; the peak resident
//! size stays under 50 MB and the resident size is flat over the run.
//!
//! Ignored by `cargo test`; run it with
//!
//! ```sh
//! cargo test --release -p supportive-cli --test soak -- --ignored --nocapture
//! ```
//!
//! (docs/PERFORMANCE.md records what it printed).

#![allow(clippy::print_stdout)]

use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

const LINES: usize = 1_000_000;
const BAD_EVERY: usize = 1_000;
const STATES: usize = 128;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_supportive"))
}

fn run_ok(cmd: &mut Command) {
    let o = cmd.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// A kilobyte figure of `/proc/PID/status` (`VmRSS`, `VmHWM`).
fn status_kb(pid: u32, key: &str) -> u64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let line = s.lines().find(|l| l.starts_with(key)).unwrap_or_else(|| panic!("no {key} in {s}"));
    line[key.len() + 1..].trim().trim_end_matches("kB").trim().parse().unwrap()
}

/// The bad lines, in turn: a value not 0 or 1, too few features, broken
/// JSON, invalid UTF-8, a line of 2 MiB (longer than the 1 MiB limit).
fn bad_line(i: usize) -> Vec<u8> {
    match i % 5 {
        0 => b"x,0,1,0,2,0,1".to_vec(),
        1 => b"0,1".to_vec(),
        2 => b"{\"frame\": [0, 1, 0".to_vec(),
        3 => vec![b'0', b',', 0xff, 0xfe, b',', b'1'],
        _ => vec![b'1'; 2 << 20],
    }
}

fn model(dir: &Path) -> (PathBuf, PathBuf, Vec<String>) {
    let tasks = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    let (data, model, beh) = (dir.join("data.csv"), dir.join("model.json"), dir.join("behaviours.json"));
    run_ok(
        bin()
            .args(["simulate", "--sequences", "200", "--seed", "5", "--task"])
            .arg(tasks.join("chair.toml"))
            .arg("-o")
            .arg(&data),
    );
    run_ok(
        bin()
            .arg("fit")
            .arg(&data)
            .args(["--states", &STATES.to_string(), "--max-iterations", "5", "--seed", "1", "-o"])
            .arg(&model),
    );
    run_ok(bin().arg("label").arg(&model).arg(&data).arg("-o").arg(&beh));
    // The frames of the data file, without its header and labels: `sequence,step,f0..f4`.
    let text = std::fs::read_to_string(&data).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let features: Vec<usize> = (0..header.len())
        .filter(|&j| header[j].strip_prefix('f').is_some_and(|d| d.parse::<usize>().is_ok()))
        .collect();
    let rows = text
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            let bits: Vec<&str> = features.iter().map(|&j| v[j]).collect();
            format!("{},{},{}", v[0], v[1], bits.join(","))
        })
        .collect();
    (model, beh, rows)
}

/// What one run of `predict` gave.
struct Run {
    seconds: f64,
    errors: usize,
    peak_kb: u64,
    rss_kb: Vec<u64>,
}

/// Streams `lines` lines to one `predict --on-error skip` process, every
/// `bad_every`-th bad, and checks each answer: an error naming its line for
/// a bad line, probabilities for a good one.
fn stream(model: &Path, beh: &Path, rows: Vec<String>, lines: usize, bad_every: Option<usize>) -> Run {
    let is_bad = move |i: usize| bad_every.is_some_and(|b| i.is_multiple_of(b));
    let start = Instant::now();
    let mut child = bin()
        .arg("predict")
        .arg(model)
        .arg(beh)
        .args(["--on-error", "skip"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let stdin = child.stdin.take().unwrap();
    // The writer keeps stdin open until told, so that the peak resident size
    // is read while the process is alive, after its last answer.
    let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
    let writer = std::thread::spawn(move || {
        let mut w = BufWriter::new(stdin);
        for i in 1..=lines {
            if is_bad(i) {
                w.write_all(&bad_line(i / bad_every.unwrap())).unwrap();
            } else {
                // Each pass over the data gets new sequence ids.
                let (pass, row) = ((i - 1) / rows.len(), &rows[(i - 1) % rows.len()]);
                write!(w, "p{pass}-{row}").unwrap();
            }
            w.write_all(b"\n").unwrap();
        }
        w.flush().unwrap();
        done_rx.recv().unwrap();
    });
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let (mut line, mut answers, mut errors) = (String::new(), 0usize, 0usize);
    let mut rss_kb = Vec::new();
    while answers < lines {
        line.clear();
        assert!(out.read_line(&mut line).unwrap() > 0, "the stream ended after {answers} answers");
        answers += 1;
        if is_bad(answers) {
            let v: serde_json::Value = serde_json::from_str(&line).unwrap();
            assert_eq!(v["line"], answers, "{v}");
            assert!(v["error"].is_string(), "{v}");
            errors += 1;
        } else if answers % 97 == 0 {
            // Every 97th answer in full; the others by their keys (the
            // test's own parsing would otherwise compete with the command).
            let v: serde_json::Value = serde_json::from_str(&line).unwrap();
            assert!(v["probabilities"].as_object().is_some_and(|p| p.len() == 5), "line {answers}: {v}");
            assert!(v["step"].is_u64() && v.get("error").is_none(), "line {answers}: {v}");
        } else {
            assert!(line.starts_with("{\"offer\":[") && line.contains("\"probabilities\":{"), "line {answers}: {line}");
        }
        if answers % (lines / 10) == 0 {
            rss_kb.push(status_kb(pid, "VmRSS"));
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    let peak_kb = status_kb(pid, "VmHWM");
    done_tx.send(()).unwrap();
    writer.join().unwrap();
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(o.stdout.is_empty(), "answers beyond the input");
    Run { seconds, errors, peak_kb, rss_kb }
}

#[test]
#[ignore = "a soak of a million lines: run with --ignored (see the file's doc)"]
fn predict_soaks_a_million_lines_with_bad_ones_in_flat_memory() {
    let dir = std::env::temp_dir().join(format!("supportive-soak-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (model, beh, rows) = model(&dir);
    // The same command on good lines only, in the same run: the ratio of the
    // two per-line times is what the soak costs.
    let base = stream(&model, &beh, rows.clone(), LINES / 5, None);
    let soak = stream(&model, &beh, rows, LINES, Some(BAD_EVERY));
    let us = |r: &Run, n: usize| r.seconds * 1e6 / n as f64;
    let mb = |k: u64| (k as f64 / 102.4).round() / 10.0;
    println!(
        "good lines only: {} lines, {:.2} us per line, peak resident {} MB\n\
         soak: {LINES} lines ({} bad) at K = {STATES}: {:.2} s, {:.2} us per line ({:.2}x), peak resident {} MB, \
         resident at each tenth (MB): {:?}",
        LINES / 5,
        us(&base, LINES / 5),
        mb(base.peak_kb),
        soak.errors,
        soak.seconds,
        us(&soak, LINES),
        us(&soak, LINES) / us(&base, LINES / 5),
        mb(soak.peak_kb),
        soak.rss_kb.iter().map(|&k| mb(k)).collect::<Vec<_>>()
    );
    assert_eq!(soak.errors, LINES / BAD_EVERY);
    assert!(soak.peak_kb < 50 * 1024, "peak resident {} kB", soak.peak_kb);
    // Flat: the last tenth holds no more than 1 MB beyond the first.
    assert!(soak.rss_kb[9] <= soak.rss_kb[0] + 1024, "resident size grew: {:?} kB", soak.rss_kb);
    let _ = std::fs::remove_dir_all(&dir);
}
