//! Project tasks, run as `cargo xtask <command>`:
//!
//! * `cargo xtask experiment CONFIG.toml [--threads N] [--fresh]`: run an
//!   experiment (docs/RESULTS.md), writing tables, plots and a manifest.
//! * `cargo xtask task FILE.toml [--samples N] [--seed S]`: print a task
//!   model, its size and a few sampled trajectories.
#![allow(clippy::print_stdout, clippy::print_stderr)]

mod experiment;
mod files;
mod task_cmd;

use std::process::ExitCode;

const USAGE: &str = "usage:
  cargo xtask experiment CONFIG.toml [--threads N] [--fresh]
  cargo xtask task FILE.toml [--samples N] [--seed S]";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("experiment") => experiment::main(&args[1..]),
        Some("task") => task_cmd::main(&args[1..]),
        Some("-h" | "--help" | "help") => {
            println!("{USAGE}");
            return ExitCode::SUCCESS;
        }
        _ => {
            eprintln!("{USAGE}");
            return ExitCode::from(2);
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Parses `--flag value` options after the positional argument.
pub(crate) struct Args {
    pub positional: Vec<String>,
    pub options: Vec<(String, Option<String>)>,
}

impl Args {
    pub(crate) fn parse(args: &[String], with_value: &[&str], switches: &[&str]) -> anyhow::Result<Self> {
        let mut positional = Vec::new();
        let mut options = Vec::new();
        let mut it = args.iter();
        while let Some(a) = it.next() {
            if with_value.contains(&a.as_str()) {
                let v = it.next().ok_or_else(|| anyhow::anyhow!("{a} needs a value\n{USAGE}"))?;
                options.push((a.clone(), Some(v.clone())));
            } else if switches.contains(&a.as_str()) {
                options.push((a.clone(), None));
            } else if a.starts_with('-') {
                anyhow::bail!("unknown option {a}\n{USAGE}");
            } else {
                positional.push(a.clone());
            }
        }
        Ok(Self { positional, options })
    }

    pub(crate) fn value<T: std::str::FromStr>(&self, name: &str) -> anyhow::Result<Option<T>> {
        match self.options.iter().rev().find(|(n, _)| n == name) {
            Some((_, Some(v))) => v.parse().map(Some).map_err(|_| anyhow::anyhow!("{name}: cannot read {v:?}")),
            _ => Ok(None),
        }
    }

    pub(crate) fn has(&self, name: &str) -> bool {
        self.options.iter().any(|(n, _)| n == name)
    }
}
