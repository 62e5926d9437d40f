//! `cargo xtask experiment CONFIG.toml`: the paper's experiments.

mod cells;
mod config;
mod output;
mod paper;
mod plot;
mod run;
mod summary;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

use crate::Args;
use crate::files::{load_task, remove_leftover_temporaries};
use config::Config;
use run::{CellResult, Prepared, compute_baselines, compute_cell, compute_induced_task, compute_task_hmm};

/// What a cell computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// One unstructured HMM of `K` states.
    Hmm(usize),
    /// The task-structured HMM, strict or robust (states for people who deviate).
    TaskHmm { robust: bool },
    /// The task learned from the training frames (`task_hmm_induced`).
    InducedTask,
    /// The Bayes floors and the no-information count.
    Baselines,
}

/// One unit of work of one run, on the training data of training
/// deviation rate `train` (an index into `[deviations] train`).
#[derive(Debug, Clone, Copy)]
struct Cell {
    run: usize,
    kind: Kind,
    train: usize,
}

impl Cell {
    fn file(&self, dir: &Path) -> PathBuf {
        // The first training rate keeps the names of configs without a sweep.
        let t = if self.train == 0 { String::new() } else { format!("_t{}", self.train) };
        match self.kind {
            Kind::Baselines => dir.join(format!("run{:03}_baselines.json", self.run)),
            Kind::TaskHmm { robust: false } => dir.join(format!("run{:03}_task_hmm{t}.json", self.run)),
            Kind::TaskHmm { robust: true } => dir.join(format!("run{:03}_task_hmm_robust{t}.json", self.run)),
            Kind::InducedTask => dir.join(format!("run{:03}_task_hmm_induced{t}.json", self.run)),
            Kind::Hmm(k) => dir.join(format!("run{:03}_K{k:04}{t}.json", self.run)),
        }
    }

    /// Whether a saved result is this cell's.
    fn matches(&self, r: &CellResult, cfg: &Config) -> bool {
        let (states, task_hmm, robust, induced) = match self.kind {
            Kind::Hmm(k) => (Some(k), false, false, false),
            Kind::TaskHmm { robust } => (None, true, robust, false),
            Kind::InducedTask => (None, true, false, true),
            Kind::Baselines => (None, false, false, false),
        };
        let train = (self.kind != Kind::Baselines).then(|| cfg.deviations.train[self.train]);
        r.run == self.run
            && r.states == states
            && r.task_hmm == task_hmm
            && r.robust == robust
            && r.induced == induced
            && r.train_deviation == train
    }
}

/// Leaves that the training task makes interchangeable but a test task
/// does not: the task-structured HMM cannot tell which of them is which.
fn transfer_warnings(train: &htm::Task, tests: &[htm::Task]) -> Vec<String> {
    tests.iter().flat_map(|t| task_hmm::symmetry_warnings(train, t)).map(|w| w.to_string()).collect()
}

/// Validates the text of an experiment config as if it were the file at
/// `path`, without reading its task files or running anything (for tools
/// and tests).
///
/// # Errors
/// What `cargo xtask experiment` would report for the config itself, with
/// `file:line:column`.
pub fn check_config(text: &str, path: &Path) -> anyhow::Result<()> {
    Config::parse(text, path).map(|_| ())
}

/// Runs the command with its arguments (after the command name).
///
/// # Errors
/// Bad arguments, files or settings, with a message naming them.
pub fn main(args: &[String]) -> anyhow::Result<()> {
    let a = Args::parse(args, &["--threads"], &["--fresh"])?;
    let [file] = a.positional.as_slice() else {
        anyhow::bail!("experiment: give exactly one config file");
    };
    let threads: Option<usize> = a.value("--threads")?;
    let cfg = Config::load(Path::new(file))?;
    let sweep = cfg.sweep();
    if sweep.is_empty() {
        return run_config(cfg, a.has("--fresh"), threads);
    }
    // A sweep: each experiment in turn, then their summaries side by side.
    let mut table = String::new();
    for (label, sub) in sweep {
        let dir = sub.results.clone();
        run_config(sub, a.has("--fresh"), threads)?;
        let summary = std::fs::read_to_string(dir.join("summary.csv"))
            .with_context(|| format!("cannot read {}", dir.join("summary.csv").display()))?;
        for (i, line) in summary.lines().enumerate() {
            if i == 0 && table.is_empty() {
                table.push_str(&format!("dropout,{line}\n"));
            } else if i > 0 {
                table.push_str(&format!("{label},{line}\n"));
            }
        }
    }
    let path = cfg.results.join("sweep.csv");
    crate::files::write_atomic(&path, table.as_bytes())?;
    eprintln!("wrote {} (every summary.csv of the sweep, a `dropout` column first)", path.display());
    Ok(())
}

/// One experiment (a config without a sweep): its cells, computed or
/// reused, and its outputs.
fn run_config(cfg: Config, fresh: bool, threads: Option<usize>) -> anyhow::Result<()> {
    let started = Instant::now();
    let named = |t: &Path| format!("{}: loading the task file {}", cfg.config_file.display(), t.display());
    let train = load_task(&cfg.train_task).with_context(|| named(&cfg.train_task))?;
    let tests =
        cfg.test_tasks.iter().map(|t| load_task(t).with_context(|| named(t))).collect::<anyhow::Result<Vec<_>>>()?;
    let mut behaviours = train.behaviours();
    behaviours.extend(tests.iter().flat_map(htm::Task::behaviours));
    behaviours.sort();
    behaviours.dedup();
    anyhow::ensure!(!behaviours.is_empty(), "the tasks name no behaviours: nothing to predict");
    if let Some(only) = &cfg.behaviours {
        if let Some(b) = only.iter().find(|b| !behaviours.contains(b)) {
            anyhow::bail!(
                "{}: `labels.behaviours` names `{b}`, which no task names ({})",
                cfg.behaviours_at,
                behaviours.join(", ")
            );
        }
        behaviours.retain(|b| only.contains(b));
    }
    let mut names: Vec<&str> = tests.iter().map(htm::Task::name).collect();
    names.sort_unstable();
    names.dedup();
    anyhow::ensure!(names.len() == tests.len(), "two test tasks have the same name");
    let p = &cfg.paper;
    for (what, name) in
        [("figure1", &p.figure1), ("figure2_transfer", &p.figure2_transfer), ("figure2_baseline", &p.figure2_baseline)]
    {
        if let Some(n) = name {
            anyhow::ensure!(
                names.contains(&n.as_str()),
                "{}: `paper.{what}` is `{n}`, which is not a test task ({})",
                cfg.config_file.display(),
                names.join(", ")
            );
        }
    }
    let fingerprint = cfg.fingerprint();
    let warnings = transfer_warnings(&train, &tests);
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    let build = build_id().to_owned();
    let prepared = Prepared { cfg, fingerprint, build, train, tests, behaviours, warnings };
    let cfg = &prepared.cfg;
    let cells_dir = cfg.results.join("cells");
    std::fs::create_dir_all(&cells_dir).with_context(|| format!("cannot create {}", cells_dir.display()))?;
    let leftovers = remove_leftover_temporaries(&cfg.results)? + remove_leftover_temporaries(&cells_dir)?;
    if leftovers > 0 {
        eprintln!("removed {leftovers} temporary files left by an interrupted run");
    }

    // Longest jobs first, for balance; the output does not depend on the order.
    let mut states = cfg.states.clone();
    states.sort_unstable_by(|a, b| b.cmp(a));
    let mut cells: Vec<Cell> = Vec::new();
    let task_hmms: &[bool] = match (cfg.task_hmm.enabled && cfg.task_hmm.given_tree(), cfg.task_hmm.deviations.as_str())
    {
        (false, _) => &[],
        (true, "compare") => &[true, false],
        (true, "true") => &[true],
        _ => &[false],
    };
    for train in 0..cfg.deviations.train.len() {
        for &robust in task_hmms {
            cells.extend((0..cfg.runs).map(|run| Cell { run, kind: Kind::TaskHmm { robust }, train }));
        }
        if cfg.task_hmm.enabled && cfg.task_hmm.induced_tree() {
            cells.extend((0..cfg.runs).map(|run| Cell { run, kind: Kind::InducedTask, train }));
        }
        for &k in &states {
            cells.extend((0..cfg.runs).map(|run| Cell { run, kind: Kind::Hmm(k), train }));
        }
    }
    cells.extend((0..cfg.runs).map(|run| Cell { run, kind: Kind::Baselines, train: 0 }));

    let mut other_build = 0;
    let mut done: Vec<Option<CellResult>> = cells
        .iter()
        .map(|c| {
            if fresh {
                return None;
            }
            let path = c.file(&cells_dir);
            match cells::load(&path) {
                cells::Loaded::Cell(r) if r.fingerprint == fingerprint && c.matches(&r, cfg) => {
                    if !prepared.build.is_empty() && r.build == prepared.build {
                        Some(r)
                    } else {
                        other_build += 1;
                        None
                    }
                }
                cells::Loaded::Cell(_) => None,
                cells::Loaded::Missing => None,
                cells::Loaded::Corrupt(why) => {
                    eprintln!("warning: {}: {why}; computing the cell again", path.display());
                    None
                }
            }
        })
        .collect();
    let reused = done.iter().filter(|d| d.is_some()).count();
    if other_build > 0 {
        eprintln!(
            "{other_build} cells in {} were computed by another build of xtask: computing them again",
            cells_dir.display()
        );
    }
    let todo: Vec<usize> = (0..cells.len()).filter(|&i| done[i].is_none()).collect();

    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads.unwrap_or(0)).build()?;
    let n_threads = pool.current_num_threads();
    eprintln!(
        "experiment `{}`: {} cells ({} reused), {} threads, results in {}",
        cfg.name,
        cells.len(),
        reused,
        n_threads,
        cfg.results.display()
    );
    let bar = ProgressBar::new(todo.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} cells {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let compute_started = Instant::now();
    let results: Vec<(usize, anyhow::Result<CellResult>)> = pool.install(|| {
        todo.par_iter()
            .with_max_len(1)
            .map(|&i| {
                let c = cells[i];
                let r = match c.kind {
                    Kind::Hmm(k) => compute_cell(&prepared, c.run, k, c.train),
                    Kind::TaskHmm { robust } => compute_task_hmm(&prepared, c.run, c.train, robust),
                    Kind::InducedTask => compute_induced_task(&prepared, c.run, c.train),
                    Kind::Baselines => compute_baselines(&prepared, c.run),
                }
                .and_then(|r| {
                    cells::save(&c.file(&cells_dir), &r)?;
                    Ok(r)
                });
                bar.inc(1);
                (i, r)
            })
            .collect()
    });
    bar.finish_and_clear();
    let compute_seconds = compute_started.elapsed().as_secs_f64();
    for (i, r) in results {
        done[i] = Some(r?);
    }
    let all: Vec<CellResult> = done.into_iter().map(|d| d.expect("every cell is done")).collect();
    output::write_all(&prepared, &all, n_threads, reused, compute_seconds, started)?;
    Ok(())
}

/// The build of the running executable: FNV-1a (64 bit, hex) of its bytes,
/// or empty where it cannot be read (then no cell is reused). Read once per
/// process: every experiment of a sweep shares it.
fn build_id() -> &'static str {
    static BUILD: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    BUILD.get_or_init(|| {
        std::env::current_exe()
            .and_then(std::fs::read)
            .map(|bytes| format!("{:016x}", crate::files::fnv1a(&bytes)))
            .unwrap_or_default()
    })
}
