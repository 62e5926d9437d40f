//! The library behind `cargo xtask`: the experiment runner, the task
//! viewer, the mutation-testing driver and the test command, usable from tests.
#![allow(clippy::print_stdout, clippy::print_stderr)]

pub mod experiment;
mod files;
pub mod mutants;
pub mod task_cmd;
pub mod test_cmd;

/// The usage text.
pub const USAGE: &str = "usage:
  cargo xtask experiment CONFIG.toml [--threads N] [--fresh]
  cargo xtask task FILE.toml [--samples N] [--seed S]
  cargo xtask mutants run [--crate C]... [--shard K/N] [--name NAME] [-- CARGO-MUTANTS ARGS]
  cargo xtask mutants summary [--check]
  cargo xtask mutants record
  cargo xtask mutants select (--missed | --untested) [--crate C]... [--file F]...
  cargo xtask test [--rust | --python]";

/// Parses `--flag value` options after the positional argument.
#[derive(Debug)]
pub struct Args {
    /// Positional arguments.
    pub positional: Vec<String>,
    /// Options with their values.
    pub options: Vec<(String, Option<String>)>,
}

impl Args {
    /// Splits `args` into positional arguments and options.
    ///
    /// # Errors
    /// An unknown option or a missing value.
    pub fn parse(args: &[String], with_value: &[&str], switches: &[&str]) -> anyhow::Result<Self> {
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

    /// The last value of option `name`, parsed.
    ///
    /// # Errors
    /// A value that does not parse.
    pub fn value<T: std::str::FromStr>(&self, name: &str) -> anyhow::Result<Option<T>> {
        match self.options.iter().rev().find(|(n, _)| n == name) {
            Some((_, Some(v))) => v.parse().map(Some).map_err(|_| anyhow::anyhow!("{name}: cannot read {v:?}")),
            _ => Ok(None),
        }
    }

    /// Whether option `name` was given.
    #[must_use]
    pub fn has(&self, name: &str) -> bool {
        self.options.iter().any(|(n, _)| n == name)
    }
}
