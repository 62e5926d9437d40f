//! Project tasks, run as `cargo xtask <command>`:
//!
//! * `cargo xtask experiment CONFIG.toml [--threads N] [--fresh]`: run an
//!   experiment (docs/RESULTS.md), writing tables, plots and a manifest.
//! * `cargo xtask task FILE.toml [--samples N] [--seed S]`: print a task
//!   model, its size and a few sampled trajectories.
//! * `cargo xtask mutants run|summary`: mutation testing in shards and its
//!   summary (docs/MUTANTS.md).
//! * `cargo xtask test [--rust | --python]`: every test of the project (the
//!   README's test command).
#![allow(clippy::print_stdout, clippy::print_stderr)]

use std::process::ExitCode;

use xtask::{USAGE, experiment, mutants, task_cmd, test_cmd};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("experiment") => experiment::main(&args[1..]),
        Some("task") => task_cmd::main(&args[1..]),
        Some("mutants") => mutants::main(&args[1..]),
        Some("test") => test_cmd::main(&args[1..]),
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
