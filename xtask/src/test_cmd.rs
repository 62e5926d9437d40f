//! `cargo xtask test [--rust | --python]`: every test of the project, in
//! one command (the one the README gives and `.ci/run` calls).
//!
//! 1. The Rust workspace but the Python extension: `cargo test --release
//!    --workspace --exclude supportive-python --lib --bins --tests`, then
//!    its doc tests (`--doc`). The release profile is the main job's
//!    (`cargo xtask experiment` builds it), so the two share their
//!    dependencies' builds instead of compiling them twice. Examples are not
//!    built here (CI's `cargo clippy --all-targets` compiles them), nor the
//!    extension, which has no Rust tests (`cargo build --timings`: 84 s of
//!    the test build went to it and pyo3; pip builds it in step 2).
//! 2. The Python package: a fresh virtual environment in
//!    `target/python-venv` (`VENV` overrides where), `pip install
//!    ./crates/python[test]` (pip fetches maturin, which builds the extension
//!    in release into the same target folder, and the test dependencies,
//!    pytest and hmmlearn 0.3.3), then pytest on `crates/python/tests`, with
//!    the `supportive` command of the release build for the tests that run it.
//!
//! `--rust` or `--python` runs one part only. Each part's time is printed
//! at the end.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::Context as _;

use crate::Args;

/// The workspace's root (xtask lives one folder below it).
fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("xtask is inside the workspace").to_path_buf()
}

/// The cargo that runs this command (cargo sets `CARGO`), else the one on the path.
fn cargo() -> Command {
    Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()))
}

/// Runs `cmd` with this process's output and fails naming `what` unless it succeeds.
fn run(what: &str, cmd: &mut Command) -> anyhow::Result<()> {
    eprintln!("xtask test: {what}");
    let status = cmd.status().with_context(|| format!("{what}: cannot start {:?}", cmd.get_program()))?;
    anyhow::ensure!(status.success(), "{what} failed ({status})");
    Ok(())
}

fn rust(root: &Path) -> anyhow::Result<()> {
    let workspace = ["test", "--release", "--workspace", "--exclude", "supportive-python"];
    run(
        "the Rust tests (cargo test --release --workspace --exclude supportive-python --lib --bins --tests)",
        cargo().current_dir(root).args(workspace).args(["--lib", "--bins", "--tests"]),
    )?;
    run("the doc tests (the same with --doc)", cargo().current_dir(root).args(workspace).arg("--doc"))
}

fn python(root: &Path) -> anyhow::Result<()> {
    // The command some tests run; `--workspace --bins` resolves the features
    // as the test build does, so nothing is compiled twice.
    run(
        "the supportive command (cargo build --release --workspace --bins)",
        cargo().current_dir(root).args(["build", "--release", "--workspace", "--bins"]),
    )?;
    let venv = std::env::var_os("VENV").map_or_else(|| root.join("target/python-venv"), PathBuf::from);
    if venv.exists() {
        std::fs::remove_dir_all(&venv).with_context(|| format!("removing {}", venv.display()))?;
    }
    let python3 = std::env::var_os("PYTHON").unwrap_or_else(|| "python3".into());
    run("a fresh virtual environment", Command::new(python3).arg("-m").arg("venv").arg(&venv))?;
    let py = venv.join("bin/python");
    run(
        "the package and its test dependencies (pip install ./crates/python[test])",
        Command::new(&py)
            .current_dir(root)
            .args(["-m", "pip", "install", "--quiet", "--disable-pip-version-check"])
            .arg(format!("{}[test]", root.join("crates/python").display())),
    )?;
    run(
        "the Python tests (pytest crates/python/tests)",
        Command::new(&py)
            .current_dir(root)
            .env("SUPPORTIVE_BIN", root.join("target/release/supportive"))
            .args(["-m", "pytest", "-q"])
            .arg(root.join("crates/python/tests")),
    )
}

/// Runs the command with its arguments (after `test`).
///
/// # Errors
/// A failing part, or a tool that cannot be started.
pub fn main(args: &[String]) -> anyhow::Result<()> {
    let args = Args::parse(args, &[], &["--rust", "--python"])?;
    anyhow::ensure!(args.positional.is_empty(), "unexpected argument {}\n{}", args.positional[0], crate::USAGE);
    let (only_rust, only_python) = (args.has("--rust"), args.has("--python"));
    let root = root();
    let mut times = Vec::new();
    if !only_python {
        let t = Instant::now();
        rust(&root)?;
        times.push(("Rust", t.elapsed()));
    }
    if !only_rust {
        let t = Instant::now();
        python(&root)?;
        times.push(("Python", t.elapsed()));
    }
    for (part, d) in times {
        eprintln!("xtask test: {part} passed in {:.0} s", d.as_secs_f64());
    }
    Ok(())
}
