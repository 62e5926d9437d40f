//! Tables, plots and the manifest of an experiment.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::time::Instant;

use anyhow::Context as _;
use serde_json::json;

use super::run::{CellResult, Prepared, run_seed};
use super::summary::{Summary, is_hmm, summarise};
use super::{paper, plot};
use crate::files::write_atomic;

fn opt(v: Option<usize>) -> String {
    v.map_or_else(String::new, |x| x.to_string())
}

/// A deviation rate as the CSV files write it (empty: none applies).
fn rate(r: Option<f64>) -> String {
    r.map_or_else(String::new, |x| x.to_string())
}

fn runs_csv(cells: &[CellResult]) -> String {
    /// test task, predictor, states, demos, training and test rates (bits), run, the rest of the line.
    type Row = (String, String, Option<usize>, Option<usize>, Option<u64>, u64, usize, String);
    let mut rows: Vec<Row> = Vec::new();
    for c in cells {
        for s in &c.scores {
            let states = if is_hmm(&s.predictor) { c.states } else { None };
            let fitted = s.predictor == "hmm" || s.predictor.starts_with("task_hmm");
            // (`hmm_binarised` shares its cell's row of EM numbers with `hmm`: left out.)
            let extra = match (c.log_likelihood, c.em_iterations, &c.em_stop) {
                (Some(ll), Some(it), Some(stop)) if fitted => format!("{ll},{it},{stop}"),
                _ => ",,".to_owned(),
            };
            rows.push((
                s.test_task.clone(),
                s.predictor.clone(),
                states,
                s.demos,
                c.train_deviation.map(f64::to_bits),
                s.test_deviation.to_bits(),
                c.run,
                format!("{},{extra}", s.errors),
            ));
        }
    }
    rows.sort();
    let mut out = String::from(
        "test_task,predictor,states,demos,run,errors,log_likelihood,em_iterations,em_stop,train_deviation,test_deviation\n",
    );
    for (t, p, k, d, train, test, r, rest) in rows {
        let (train, test) = (rate(train.map(f64::from_bits)), rate(Some(f64::from_bits(test))));
        let _ = writeln!(out, "{t},{p},{},{},{r},{rest},{train},{test}", opt(k), opt(d));
    }
    out
}

fn summary_csv(s: &[Summary]) -> String {
    let mut out = String::from(
        "test_task,predictor,states,demos,runs,mean_errors,sd_errors,min_errors,max_errors,train_deviation,test_deviation\n",
    );
    for x in s {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{:.4},{:.4},{},{},{},{}",
            x.test_task,
            x.predictor,
            opt(x.states),
            opt(x.demos),
            x.runs,
            x.mean,
            x.sd,
            x.min,
            x.max,
            rate(x.train_deviation),
            rate(Some(x.test_deviation))
        );
    }
    out
}

/// The stdout table: mean errors, a row per K, a column per demo count.
fn table(p: &Prepared, s: &[Summary]) -> String {
    let mut out = String::new();
    let mut states = p.cfg.states.clone();
    states.sort_unstable();
    for task in &p.tests {
        let name = task.name();
        for (pred, what) in [
            ("hmm", ""),
            ("hmm_adapted", ", HMM adapted to the task"),
            ("hmm_binarised", ", the paper's HMM on the features binarised at 0.5"),
        ] {
            if pred != "hmm" && !s.iter().any(|x| x.test_task == name && x.predictor == pred) {
                continue;
            }
            let _ = writeln!(out, "\ntest task `{name}`{what}: mean {} over {} runs", p.cfg.error_unit(), p.cfg.runs);
            let _ = write!(out, "{:>8}", "K");
            for d in &p.cfg.demos {
                let _ = write!(out, "{:>12}", format!("{d} demos"));
            }
            out.push('\n');
            for &k in &states {
                let _ = write!(out, "{k:>8}");
                for &d in &p.cfg.demos {
                    let m = s.iter().find(|x| {
                        x.test_task == name && x.predictor == pred && x.states == Some(k) && x.demos == Some(d)
                    });
                    let _ = write!(out, "{:>12}", m.map_or_else(|| "-".to_owned(), |m| format!("{:.2}", m.mean)));
                }
                out.push('\n');
            }
        }
        for (pred, label) in [
            ("task_hmm", "task_hmm"),
            ("task_hmm_robust", "  robust"),
            ("task_hmm_rearranged", "  found"),
            ("task_hmm_induced_tree", " induced"),
            ("task_hmm_induced", " no file"),
        ] {
            let task_rows: Vec<&Summary> = s.iter().filter(|x| x.test_task == name && x.predictor == pred).collect();
            if !task_rows.is_empty() {
                let _ = write!(out, "{label:>8}");
                for d in &p.cfg.demos {
                    let m = task_rows.iter().find(|x| x.demos == Some(*d));
                    let _ = write!(out, "{:>12}", m.map_or_else(|| "-".to_owned(), |m| format!("{:.2}", m.mean)));
                }
                out.push('\n');
            }
        }
        for pred in ["bayes_floor", "no_information"] {
            if let Some(m) = s.iter().find(|x| x.test_task == name && x.predictor == pred) {
                let _ = writeln!(out, "{pred:>16}: {:.2} (sd {:.2})", m.mean, m.sd);
            }
        }
    }
    out
}

/// With a deviation sweep: per test task and training rate, every
/// predictor's mean errors at each test rate (`compare_demos` demos).
fn deviation_table(p: &Prepared, s: &[Summary]) -> String {
    let mut out = String::new();
    let dev = &p.cfg.deviations;
    let demos = p.cfg.compare_demos;
    let mut states = p.cfg.states.clone();
    states.sort_unstable();
    let mut rows: Vec<(String, &str, Option<usize>, Option<usize>)> =
        states.iter().map(|&k| (format!("hmm K={k}"), "hmm", Some(k), Some(demos))).collect();
    for pred in ["task_hmm", "task_hmm_robust", "task_hmm_adapted", "task_hmm_induced"] {
        rows.push((pred.to_owned(), pred, None, Some(demos)));
    }
    for pred in ["bayes_floor", "bayes_floor_strict", "no_information"] {
        rows.push((pred.to_owned(), pred, None, None));
    }
    for task in &p.tests {
        for &train in &dev.train {
            let _ = writeln!(
                out,
                "\ntest task `{}`, training deviations {train}, {demos} demos: mean {} at each test rate",
                task.name(),
                p.cfg.error_unit()
            );
            let _ = write!(out, "{:>20}", "test rate");
            for r in &dev.test {
                let _ = write!(out, "{r:>10}");
            }
            out.push('\n');
            for (label, pred, k, d) in &rows {
                let cells: Vec<Option<f64>> = dev
                    .test
                    .iter()
                    .map(|&r| {
                        s.iter()
                            .find(|x| {
                                x.test_task == task.name()
                                    && x.predictor == *pred
                                    && x.states == *k
                                    && x.demos == *d
                                    && x.at(train, r)
                            })
                            .map(|x| x.mean)
                    })
                    .collect();
                if cells.iter().all(Option::is_none) {
                    continue;
                }
                let _ = write!(out, "{label:>20}");
                for c in cells {
                    let _ = write!(out, "{:>10}", c.map_or_else(|| "-".to_owned(), |v| format!("{v:.2}")));
                }
                out.push('\n');
            }
        }
    }
    out
}

fn command_output(cmd: &str, args: &[&str]) -> String {
    std::process::Command::new(cmd)
        .args(args)
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map_or_else(|| "unknown".to_owned(), |o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
}

pub(crate) fn write_all(
    p: &Prepared,
    cells: &[CellResult],
    threads: usize,
    reused: usize,
    compute_seconds: f64,
    started: Instant,
) -> anyhow::Result<()> {
    let dir = &p.cfg.results;
    let all = summarise(cells);
    write_atomic(&dir.join("runs.csv"), runs_csv(cells).as_bytes())?;
    write_atomic(&dir.join("summary.csv"), summary_csv(&all).as_bytes())?;
    // The figures against K, the main table and the paper's distance read
    // the first condition (training and test rates) of a deviation sweep.
    let dev = &p.cfg.deviations;
    let summary: Vec<Summary> = all.iter().filter(|x| x.at(dev.train[0], dev.test[0])).cloned().collect();
    let mut plots = Vec::new();
    for task in &p.tests {
        let file = format!("figure_{}.svg", task.name());
        let svg = plot::per_task(p, task.name(), &summary).context("drawing a plot")?;
        write_atomic(&dir.join(&file), svg.as_bytes())?;
        plots.push(file);
    }
    if p.tests.len() > 1 {
        let svg = plot::comparison(p, &summary).context("drawing the comparison plot")?;
        write_atomic(&dir.join("comparison.svg"), svg.as_bytes())?;
        plots.push("comparison.svg".to_owned());
    }
    if dev.any() {
        for task in &p.tests {
            for &train in &dev.train {
                let file = format!("deviations_{}_train{train}.svg", task.name());
                let svg = plot::deviations(p, task.name(), train, &all).context("drawing a deviation plot")?;
                write_atomic(&dir.join(&file), svg.as_bytes())?;
                plots.push(file);
            }
        }
    }
    let pp = &p.cfg.paper;
    let figure1 = pp.figure1.as_deref().and_then(|t| paper::figure1(&summary, t));
    let figure2 = match (pp.figure2_transfer.as_deref(), pp.figure2_baseline.as_deref()) {
        (Some(t), Some(b)) => paper::figure2(&summary, t, b, p.cfg.compare_demos),
        _ => None,
    };
    let fit_seconds: f64 = cells.iter().map(|c| c.seconds).sum();
    let outputs: Vec<String> =
        ["runs.csv", "summary.csv", "manifest.json"].iter().map(|s| (*s).to_owned()).chain(plots).collect();
    let manifest = json!({
        "config": p.cfg,
        "fingerprint": format!("{:016x}", p.fingerprint),
        "build": p.build,
        "seeds": {
            "master": p.cfg.seed,
            "derivation": "run seed = obsgen::seed::derive(master, [run]); under it: [0] signatures, [1] training set, [2, j] test set of test task j (at every test deviation rate), [3, d] demos of size d, [4, K] EM initialisation, [5, j] adaptation set of test task j, [6] task_hmm initial signatures",
            "runs": (0..p.cfg.runs).map(|r| run_seed(p, r)).collect::<Vec<_>>(),
        },
        "train_task": p.train.name(),
        "task_hmm_states": p.tests.iter().map(|t| {
            let n = task_hmm::TaskStates::new(t, p.cfg.observation.start_row).map(|s| s.len()).ok();
            (t.name().to_owned(), n)
        }).collect::<BTreeMap<String, Option<usize>>>(),
        "warnings": p.warnings,
        "test_tasks": p.tests.iter().map(htm::Task::name).collect::<Vec<_>>(),
        "behaviours": p.behaviours,
        "git_revision": command_output("git", &["rev-parse", "HEAD"]),
        "versions": {
            "workspace": env!("CARGO_PKG_VERSION"),
            "rustc": command_output("rustc", &["--version"]),
        },
        "threads": threads,
        "timings": {
            "wall_seconds": started.elapsed().as_secs_f64(),
            "compute_wall_seconds": compute_seconds,
            "cell_seconds_total": fit_seconds,
            "cells": cells.len(),
            "cells_reused": reused,
        },
        "outputs": outputs,
        "distance_to_the_paper": {
            "figure1": figure1,
            "figure2": figure2,
            "note": "root-mean-square difference of the HMM's mean errors from the paper's, read off its figures (+-0.1): Figure 1 over every K and demo count, Figure 2 over both curves at compare_demos",
        },
    });
    write_atomic(&dir.join("manifest.json"), serde_json::to_string_pretty(&manifest)?.as_bytes())?;
    #[allow(clippy::print_stdout)]
    {
        print!("{}", table(p, &summary));
        if dev.any() {
            print!("{}", deviation_table(p, &all));
        }
        if let Some(d) = figure1 {
            println!("\ndistance to the paper's Figure 1: RMS {:.2} errors over {} cells (K x demos)", d.rms, d.cells);
        }
        if let Some(d) = figure2 {
            println!(
                "distance to the paper's Figure 2: RMS {:.2} errors over {} points (transfer and baseline, {} demos)",
                d.rms, d.cells, p.cfg.compare_demos
            );
        }
        println!(
            "\nwrote {} (runs.csv, summary.csv, plots, manifest.json) in {:.1} s",
            dir.display(),
            started.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
