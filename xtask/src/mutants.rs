//! `cargo xtask mutants`: mutation testing with cargo-mutants, in shards that
//! fit a session, and the summary that docs/MUTANTS.md records.
//!
//! * `cargo xtask mutants run [--crate C]... [--shard K/N] [--name NAME] [-- ARGS]`
//!   runs `cargo mutants` over the crates (by default the five of the target:
//!   labels, htm, obsgen, hmm-core and supportive-cli) with the settings of
//!   `.cargo/mutants.toml` (every mutant against the whole workspace's tests),
//!   writing to `target/mutants/<crates>[-K-of-N]/mutants.out`, or to
//!   `target/mutants/NAME/mutants.out` (a run into an existing folder
//!   replaces its outcomes). ARGS go to
//!   cargo-mutants as they are (`--file`, `--re`, `-j 2`, ...).
//! * `cargo xtask mutants summary [--check]` merges every run found under
//!   `target/mutants` (a mutant caught in any run is caught), prints the table
//!   per crate and the survivors, and names each survivor that
//!   docs/MUTANTS.md does not explain; `--check` makes that an error. The
//!   outcomes recorded in `docs/mutants/outcomes.txt` are merged too. Where
//!   cargo-mutants is installed, mutants that `cargo mutants --list` no
//!   longer gives (their code is gone) are dropped (see [`still_listed`]).
//! * `cargo xtask mutants select (--missed | --untested) [--crate C]... [--file F]...`
//!   prints a regular expression for `run -- --re` that matches the mutants
//!   (of `cargo mutants --list`) that every run so far missed, or that no
//!   run has tested, each with the rest of its group (see [`keyed`]).
//! * `cargo xtask mutants record` writes that merge to
//!   `docs/mutants/outcomes.txt` (one `outcome<TAB>mutant` line each, by
//!   file and description), so that a run outlives the machine it ran on,
//!   without the mutants that are no longer listed.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::Context as _;

use crate::Args;

/// The crates of the target, in the order they are run.
pub const DEFAULT_CRATES: [&str; 5] = ["labels", "htm", "obsgen", "supportive-cli", "hmm-core"];

/// What became of one mutant, worst first: a mutant caught in one run and
/// missed in another is caught (the better run had the tests).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Outcome {
    /// No test failed.
    Missed,
    /// It does not build: not counted.
    Unviable,
    /// The tests did not finish in time: counted as caught.
    Timeout,
    /// A test failed.
    Caught,
}

impl Outcome {
    /// Every outcome.
    const ALL: [Self; 4] = [Self::Missed, Self::Unviable, Self::Timeout, Self::Caught];

    /// Its name: cargo-mutants' outcome file is `<name>.txt`, and
    /// `docs/mutants/outcomes.txt` names it so. (`previously_caught.txt`,
    /// written by `--iterate`, is not read: it holds the unviable mutants of
    /// earlier runs beside the caught ones.)
    fn name(self) -> &'static str {
        match self {
            Self::Missed => "missed",
            Self::Unviable => "unviable",
            Self::Timeout => "timeout",
            Self::Caught => "caught",
        }
    }
}

/// The counts of one crate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    pub caught: usize,
    pub timeout: usize,
    pub missed: usize,
    pub unviable: usize,
}

impl Counts {
    /// Caught and timed-out mutants over the viable ones (`None` without any).
    #[must_use]
    pub fn kill_rate(&self) -> Option<f64> {
        let viable = self.caught + self.timeout + self.missed;
        (viable > 0).then(|| (self.caught + self.timeout) as f64 / viable as f64)
    }
}

/// The parts of a mutant's name as cargo-mutants writes it,
/// `path:line:col: description`: path, line, column (0 where missing) and
/// description.
fn parts(line: &str) -> Option<(&str, usize, usize, &str)> {
    let (path, rest) = line.split_once(':')?;
    let description = rest.trim_start_matches(|c: char| c.is_ascii_digit() || c == ':');
    let mut numbers = rest[..rest.len() - description.len()].split(':').filter_map(|n| n.parse().ok());
    let (l, c) = (numbers.next().unwrap_or(0), numbers.next().unwrap_or(0));
    Some((path, l, c, description.trim()))
}

/// A mutant named without its line and column (`file: description`), so
/// that its name survives edits elsewhere in the file.
#[must_use]
pub fn key(line: &str) -> Option<String> {
    let (path, _, _, description) = parts(line)?;
    (!path.is_empty() && !description.is_empty()).then(|| format!("{path}: {description}"))
}

/// The crate a mutated file belongs to: the folder under `crates/` (`cli`
/// is the crate `supportive-cli`).
#[must_use]
pub fn crate_of(key: &str) -> String {
    let dir = key.strip_prefix("crates/").and_then(|r| r.split('/').next()).unwrap_or("(other)");
    if dir == "cli" { "supportive-cli".to_owned() } else { dir.to_owned() }
}

/// The file a mutant is in (its name up to the first `:`).
fn path_of(name: &str) -> &str {
    name.split_once(':').map_or(name, |(p, _)| p)
}

/// The position of a mutant in its file, for order.
fn position(line: &str) -> (&str, usize, usize) {
    parts(line).map_or(("", 0, 0), |(path, l, c, _)| (path, l, c))
}

/// Each mutant of a run with its key: mutants of one file with one
/// description (the same operator twice in a function) are told apart by
/// their order in the file, the second being `file: description (#2)`, and
/// so on. The order is counted within the run, so a run that holds some of
/// a group must hold all of it (as [`select`] makes sure), or its mutants
/// get their neighbours' keys.
#[must_use]
pub fn keyed(run: &[(Outcome, String)]) -> Vec<(String, &(Outcome, String))> {
    let mut sorted: Vec<&(Outcome, String)> = run.iter().collect();
    sorted.sort_by_key(|(_, line)| position(line));
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    let mut out = Vec::with_capacity(sorted.len());
    for m in sorted {
        if let Some(k) = key(&m.1) {
            let n = seen.entry(k.clone()).or_insert(0);
            *n += 1;
            out.push((if *n == 1 { k } else { format!("{k} (#{n})") }, m));
        }
    }
    out
}

/// Merges the outcome files of runs: each mutant (by its [`keyed`] key)
/// gets its best outcome.
#[must_use]
pub fn merge<'a>(runs: impl IntoIterator<Item = &'a [(Outcome, String)]>) -> BTreeMap<String, Outcome> {
    let mut all = BTreeMap::new();
    for run in runs {
        for (k, (o, _)) in keyed(run) {
            let e = all.entry(k).or_insert(*o);
            *e = (*e).max(*o);
        }
    }
    all
}

/// Which mutants [`select`] picks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pick {
    /// Those that every run so far missed (for the pass against the workspace).
    Missed,
    /// Those that no run has tested yet.
    Untested,
}

/// The mutants of `listed` (cargo-mutants' `--list`, one name a line) that
/// `pick` chooses given the merged outcomes `all`, each with every other
/// mutant of its group (same file and description, see [`keyed`]), in
/// their order in `listed`.
#[must_use]
pub fn select<'a>(listed: &'a [String], all: &BTreeMap<String, Outcome>, pick: Pick) -> Vec<&'a str> {
    let run = as_run(listed);
    let chosen: std::collections::BTreeSet<String> = keyed(&run)
        .into_iter()
        .filter(|(k, _)| match pick {
            Pick::Missed => all.get(k) == Some(&Outcome::Missed),
            Pick::Untested => !all.contains_key(k),
        })
        .filter_map(|(_, (_, line))| key(line))
        .collect();
    listed.iter().filter(|l| key(l).is_some_and(|k| chosen.contains(&k))).map(String::as_str).collect()
}

/// A listing (cargo-mutants' `--list`) as a run whose outcomes are not
/// read, so that [`keyed`] names its mutants as it names a run's.
fn as_run(listed: &[String]) -> Run {
    listed.iter().map(|l| (Outcome::Missed, l.clone())).collect()
}

/// A regular expression (for cargo-mutants' `--re`) that matches exactly
/// the mutants `chosen` of `listed`: a file whose listed mutants are all
/// chosen is matched by its path (so that the expression stays short enough
/// for one argument), the others name by name.
#[must_use]
pub fn exact_regex(listed: &[String], chosen: &[&str]) -> String {
    let escape = |s: &str| {
        s.chars().fold(String::with_capacity(s.len()), |mut out, c| {
            if "\\.+*?()|[]{}^$#&-~".contains(c) {
                out.push('\\');
            }
            out.push(c);
            out
        })
    };
    let listed_per_file = per_file(listed.iter().map(String::as_str));
    let chosen_per_file = per_file(chosen.iter().copied());
    let whole = |f: &str| chosen_per_file.get(f) == listed_per_file.get(f);
    let mut alternatives: Vec<String> =
        chosen_per_file.keys().filter(|f| whole(f)).map(|f| format!("{}:", escape(f))).collect();
    alternatives.extend(chosen.iter().filter(|n| !whole(path_of(n))).map(|n| format!("{}$", escape(n))));
    format!("^(?:{})", alternatives.join("|"))
}

/// How many of `names` each file holds.
fn per_file<'a>(names: impl Iterator<Item = &'a str>) -> BTreeMap<&'a str, usize> {
    let mut counts = BTreeMap::new();
    for name in names {
        *counts.entry(path_of(name)).or_default() += 1;
    }
    counts
}

/// The merged outcomes `all` without the mutants that are no longer in the
/// code: those of the crates `crates` whose key no mutant of `listed`
/// (cargo-mutants' `--list` over those crates) has. The others are kept
/// (a crate that was not listed cannot be judged). Gives the kept outcomes
/// and the keys dropped.
#[must_use]
pub fn still_listed(
    all: &BTreeMap<String, Outcome>,
    listed: &[String],
    crates: &[String],
) -> (BTreeMap<String, Outcome>, Vec<String>) {
    let run = as_run(listed);
    let keys: std::collections::BTreeSet<String> = keyed(&run).into_iter().map(|(k, _)| k).collect();
    let (mut kept, mut dropped) = (BTreeMap::new(), Vec::new());
    for (k, &o) in all {
        if crates.contains(&crate_of(k)) && !keys.contains(k) {
            dropped.push(k.clone());
        } else {
            kept.insert(k.clone(), o);
        }
    }
    (kept, dropped)
}

/// Counts per crate.
#[must_use]
pub fn counts(all: &BTreeMap<String, Outcome>) -> BTreeMap<String, Counts> {
    let mut by_crate: BTreeMap<String, Counts> = BTreeMap::new();
    for (k, o) in all {
        let c = by_crate.entry(crate_of(k)).or_default();
        match o {
            Outcome::Caught => c.caught += 1,
            Outcome::Timeout => c.timeout += 1,
            Outcome::Missed => c.missed += 1,
            Outcome::Unviable => c.unviable += 1,
        }
    }
    by_crate
}

/// The survivors that `explained` (docs/MUTANTS.md) does not name.
#[must_use]
pub fn unexplained<'a>(all: &'a BTreeMap<String, Outcome>, explained: &str) -> Vec<&'a str> {
    all.iter()
        .filter(|(k, o)| **o == Outcome::Missed && !explained.contains(k.as_str()))
        .map(|(k, _)| k.as_str())
        .collect()
}

/// The Markdown table of [`counts`], with a total row.
#[must_use]
pub fn table(by_crate: &BTreeMap<String, Counts>) -> String {
    let rate = |c: &Counts| c.kill_rate().map_or_else(|| "-".to_owned(), |r| format!("{:.1} %", 100.0 * r));
    let mut s = String::from("| crate | caught | timeout | missed | unviable | killed |\n|---|---|---|---|---|---|\n");
    let mut total = Counts::default();
    for (name, c) in by_crate {
        let _ = writeln!(s, "| {name} | {} | {} | {} | {} | {} |", c.caught, c.timeout, c.missed, c.unviable, rate(c));
        total.caught += c.caught;
        total.timeout += c.timeout;
        total.missed += c.missed;
        total.unviable += c.unviable;
    }
    let _ = writeln!(
        s,
        "| all | {} | {} | {} | {} | {} |",
        total.caught,
        total.timeout,
        total.missed,
        total.unviable,
        rate(&total)
    );
    s
}

/// The recorded outcomes, `outcome<TAB>mutant` a line, as written by
/// [`record_text`].
///
/// # Errors
/// A line without a tab or with an unknown outcome, named by its number.
pub fn parse_record(text: &str) -> anyhow::Result<Run> {
    let mut run = Vec::new();
    for (n, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let bad = || anyhow::anyhow!("line {}: expected `outcome<TAB>mutant`, found {line:?}", n + 1);
        let (o, name) = line.split_once('\t').ok_or_else(bad)?;
        let o = Outcome::ALL.into_iter().find(|x| x.name() == o).ok_or_else(bad)?;
        run.push((o, name.to_owned()));
    }
    Ok(run)
}

/// The merged outcomes as `docs/mutants/outcomes.txt` holds them.
#[must_use]
pub fn record_text(all: &BTreeMap<String, Outcome>) -> String {
    all.iter().fold(String::new(), |mut s, (k, &o)| {
        let _ = writeln!(s, "{}\t{k}", o.name());
        s
    })
}

fn record_path() -> PathBuf {
    root().join("docs/mutants/outcomes.txt")
}

/// The text of a file, or `None` where there is none.
fn read_if_there(path: &Path) -> anyhow::Result<Option<String>> {
    match std::fs::read_to_string(path) {
        Ok(text) => Ok(Some(text)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}

/// Every run under `target/mutants`, then the recorded outcomes.
fn all_runs() -> anyhow::Result<Vec<(PathBuf, Run)>> {
    let mut runs = read_runs(&root().join("target/mutants"))?;
    let path = record_path();
    if let Some(text) = read_if_there(&path)? {
        runs.push((path.clone(), parse_record(&text).with_context(|| format!("reading {}", path.display()))?));
    }
    Ok(runs)
}

/// For `summary` and `record` (named `cmd`), which take no positional
/// argument: every run and the record, and their merge.
#[allow(clippy::type_complexity)]
fn merged(cmd: &str, a: &Args) -> anyhow::Result<(Vec<(PathBuf, Run)>, BTreeMap<String, Outcome>)> {
    if !a.positional.is_empty() {
        anyhow::bail!("mutants {cmd}: unexpected {:?}\n{}", a.positional, crate::USAGE);
    }
    let runs = all_runs()?;
    if runs.is_empty() {
        anyhow::bail!("no runs under target/mutants and none recorded: run `cargo xtask mutants run` first");
    }
    let all = merge(runs.iter().map(|(_, r)| r.as_slice()));
    Ok((runs, all))
}

/// The crates that the outcomes `all` name, by their package names.
fn crates_in(all: &BTreeMap<String, Outcome>) -> Vec<String> {
    let mut crates: Vec<String> = all.keys().map(|k| crate_of(k)).filter(|c| c != "(other)").collect();
    crates.sort();
    crates.dedup();
    crates
}

/// `all` without the mutants that `cargo mutants --list` no longer gives
/// (their code was changed or removed), each dropped one named on stderr.
fn drop_unlisted(all: BTreeMap<String, Outcome>) -> anyhow::Result<BTreeMap<String, Outcome>> {
    let crates = crates_in(&all);
    let listed = list(&crates)?;
    let (kept, dropped) = still_listed(&all, &listed, &crates);
    for k in &dropped {
        eprintln!("dropped (no longer listed by cargo mutants --list): {k}");
    }
    Ok(kept)
}

fn record(a: &Args) -> anyhow::Result<()> {
    let (_, all) = merged("record", a)?;
    let all = drop_unlisted(all)?;
    let path = record_path();
    std::fs::create_dir_all(path.parent().expect("a folder"))
        .with_context(|| format!("creating {}", path.display()))?;
    crate::files::write_atomic(&path, record_text(&all).as_bytes())?;
    println!("{} mutants recorded in {}", all.len(), path.display());
    Ok(())
}

fn root() -> PathBuf {
    // The workspace's root: xtask's parent, named without `..` so that the
    // paths printed are plain (cargo gives an absolute manifest folder).
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("xtask's folder is in the workspace's root").to_path_buf()
}

/// The outcomes of one run, each with the mutant's name as cargo-mutants wrote it.
type Run = Vec<(Outcome, String)>;

/// Reads the outcome files of every run under `dir` (each run a folder
/// holding `mutants.out`).
fn read_runs(dir: &Path) -> anyhow::Result<Vec<(PathBuf, Run)>> {
    let mut runs = Vec::new();
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(runs),
        Err(e) => return Err(e).with_context(|| format!("reading {}", dir.display())),
    };
    let mut folders: Vec<PathBuf> = entries.filter_map(Result::ok).map(|e| e.path().join("mutants.out")).collect();
    folders.sort();
    for out in folders.into_iter().filter(|p| p.is_dir()) {
        let mut run = Vec::new();
        for o in Outcome::ALL {
            if let Some(text) = read_if_there(&out.join(format!("{}.txt", o.name())))? {
                run.extend(text.lines().filter(|l| !l.trim().is_empty()).map(|l| (o, l.to_owned())));
            }
        }
        runs.push((out, run));
    }
    Ok(runs)
}

/// Runs the command with its arguments (after `mutants`).
///
/// # Errors
/// Bad arguments, cargo-mutants missing or failing to start, unreadable
/// outcome files, and with `summary --check` an unexplained survivor.
pub fn main(args: &[String]) -> anyhow::Result<()> {
    let (ours, passed) = match args.iter().position(|a| a == "--") {
        Some(i) => (&args[..i], &args[i + 1..]),
        None => (args, &[][..]),
    };
    match ours.first().map(String::as_str) {
        Some("run") => run(&Args::parse(&ours[1..], &["--crate", "--shard", "--name"], &[])?, passed),
        Some("summary") => summary(&Args::parse(&ours[1..], &[], &["--check"])?),
        Some("record") => record(&Args::parse(&ours[1..], &[], &[])?),
        Some("select") => select_cmd(&Args::parse(&ours[1..], &["--crate", "--file"], &["--missed", "--untested"])?),
        _ => anyhow::bail!("mutants: give `run`, `summary`, `record` or `select`\n{}", crate::USAGE),
    }
}

/// Checks a shard `K/N` (1 <= K <= N) and gives cargo-mutants' `K-1/N`.
fn shard(s: &str) -> anyhow::Result<(usize, usize)> {
    let bad = || anyhow::anyhow!("--shard {s:?}: give K/N with 1 <= K <= N, as 2/5");
    let (k, n) = s.split_once('/').ok_or_else(bad)?;
    let (k, n): (usize, usize) = (k.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
    if k == 0 || k > n {
        return Err(bad());
    }
    Ok((k, n))
}

fn run(a: &Args, passed: &[String]) -> anyhow::Result<()> {
    if !a.positional.is_empty() {
        anyhow::bail!("mutants run: unexpected {:?}\n{}", a.positional, crate::USAGE);
    }
    let crates = crates(a);
    let shard = a.value::<String>("--shard")?.map(|s| shard(&s)).transpose()?;
    let name = match a.value::<String>("--name")? {
        Some(given) if given.is_empty() || given.contains(['/', '\\']) || given.starts_with('.') => {
            anyhow::bail!("--name {given:?}: give a folder name, as hmm-core-em")
        }
        Some(given) => given,
        None => {
            let mut name = crates.join("+");
            if let Some((k, n)) = shard {
                let _ = write!(name, "-{k}-of-{n}");
            }
            name
        }
    };
    let out = root().join("target/mutants").join(&name);
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let mut cmd = cargo_mutants(&crates);
    cmd.arg("--output").arg(&out);
    if let Some((k, n)) = shard {
        // cargo-mutants counts shards from 0; consecutive slices keep a
        // file's mutants together, so each shard rebuilds less.
        cmd.arg("--shard").arg(format!("{}/{n}", k - 1)).args(["--sharding", "slice"]);
    }
    cmd.args(passed);
    eprintln!("running {cmd:?}");
    let status = cmd.status().context("starting `cargo mutants` (install it: cargo install cargo-mutants --locked)")?;
    // cargo-mutants exits 2 when mutants were missed, 3 when some timed
    // out: outcomes, shown by `summary`; other codes are failures.
    match status.code() {
        Some(0 | 2 | 3) => {
            eprintln!("outcomes in {}; `cargo xtask mutants summary` merges them", out.join("mutants.out").display());
            Ok(())
        }
        _ => anyhow::bail!("cargo mutants failed ({status}); its log: {}", out.join("mutants.out/debug.log").display()),
    }
}

/// The values of a repeatable option.
fn values(a: &Args, name: &str) -> Vec<String> {
    a.options.iter().filter(|(n, _)| n == name).filter_map(|(_, v)| v.clone()).collect()
}

/// The `--crate`s given, or by default [`DEFAULT_CRATES`].
fn crates(a: &Args) -> Vec<String> {
    let given = values(a, "--crate");
    if given.is_empty() { DEFAULT_CRATES.iter().map(|&c| c.to_owned()).collect() } else { given }
}

/// `cargo mutants` in the workspace's root, over `crates`.
fn cargo_mutants(crates: &[String]) -> Command {
    let mut cmd = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()));
    cmd.current_dir(root()).arg("mutants");
    for c in crates {
        cmd.args(["--package", c]);
    }
    cmd
}

/// The mutants of `crates` as `cargo mutants --list` names them, one a line.
fn list(crates: &[String]) -> anyhow::Result<Vec<String>> {
    let out = cargo_mutants(crates)
        .arg("--list")
        .output()
        .context("starting `cargo mutants --list` (install it: cargo install cargo-mutants --locked)")?;
    if !out.status.success() {
        anyhow::bail!("cargo mutants --list failed ({}): {}", out.status, String::from_utf8_lossy(&out.stderr));
    }
    Ok(String::from_utf8_lossy(&out.stdout).lines().filter(|l| !l.trim().is_empty()).map(str::to_owned).collect())
}

fn select_cmd(a: &Args) -> anyhow::Result<()> {
    if !a.positional.is_empty() {
        anyhow::bail!("mutants select: unexpected {:?}\n{}", a.positional, crate::USAGE);
    }
    let pick = match (a.has("--missed"), a.has("--untested")) {
        (true, false) => Pick::Missed,
        (false, true) => Pick::Untested,
        _ => anyhow::bail!("mutants select: give one of --missed and --untested\n{}", crate::USAGE),
    };
    let files = values(a, "--file");
    let listed: Vec<String> =
        list(&crates(a))?.into_iter().filter(|l| files.is_empty() || files.iter().any(|f| path_of(l) == f)).collect();
    let runs = all_runs()?;
    let all = merge(runs.iter().map(|(_, r)| r.as_slice()));
    let chosen = select(&listed, &all, pick);
    for (file, n) in &per_file(chosen.iter().copied()) {
        eprintln!("{n:>5}  {file}");
    }
    eprintln!("{:>5}  selected of {} listed", chosen.len(), listed.len());
    if chosen.is_empty() {
        anyhow::bail!("no mutant selected: nothing to run");
    }
    println!("{}", exact_regex(&listed, &chosen));
    Ok(())
}

fn summary(a: &Args) -> anyhow::Result<()> {
    let (runs, all) = merged("summary", a)?;
    // Without cargo-mutants (a machine that only checks the record), the
    // record is taken as it is: `record` dropped what was no longer listed.
    let all = if cargo_mutants(&[]).arg("--version").output().is_ok_and(|o| o.status.success()) {
        drop_unlisted(all)?
    } else {
        eprintln!(
            "cargo-mutants not found: outcomes taken as recorded, without dropping mutants no longer in the code"
        );
        all
    };
    for (path, run) in &runs {
        println!("run {} ({} mutants)", path.display(), run.len());
    }
    println!("\n{}", table(&counts(&all)));
    let docs = root().join("docs/MUTANTS.md");
    let explained = std::fs::read_to_string(&docs).with_context(|| format!("reading {}", docs.display()))?;
    let survivors: Vec<&str> = all.iter().filter(|(_, o)| **o == Outcome::Missed).map(|(k, _)| k.as_str()).collect();
    let missing = unexplained(&all, &explained);
    println!("survivors ({}):", survivors.len());
    for s in &survivors {
        println!("  {}{s}", if missing.contains(s) { "NOT EXPLAINED " } else { "" });
    }
    if a.has("--check") && !missing.is_empty() {
        anyhow::bail!("{} survivors are not explained in docs/MUTANTS.md", missing.len());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_drop_line_and_column_only() {
        assert_eq!(
            key("crates/labels/src/lib.rs:120:9: replace Decision::decide -> Vec<bool> with vec![]").as_deref(),
            Some("crates/labels/src/lib.rs: replace Decision::decide -> Vec<bool> with vec![]")
        );
        assert_eq!(
            key("crates/htm/src/a.rs:7:15: replace < with <= in f").as_deref(),
            Some("crates/htm/src/a.rs: replace < with <= in f")
        );
        assert_eq!(key("no colon"), None);
        assert_eq!(key("crates/x.rs:1:2:"), None);
        assert_eq!(crate_of("crates/cli/src/main.rs: x"), "supportive-cli");
        assert_eq!(crate_of("crates/hmm-core/src/em.rs: x"), "hmm-core");
        assert_eq!(crate_of("xtask/src/main.rs: x"), "(other)");
    }

    #[test]
    fn the_best_outcome_of_a_mutant_counts_once() {
        let a = vec![
            (Outcome::Missed, "crates/htm/src/a.rs:1:1: m1".to_owned()),
            (Outcome::Missed, "crates/htm/src/a.rs:2:1: m2".to_owned()),
            (Outcome::Unviable, "crates/htm/src/a.rs:3:1: m3".to_owned()),
        ];
        // A second run, after an edit moved the lines: m1 caught, m2 timed out.
        let b = vec![
            (Outcome::Caught, "crates/htm/src/a.rs:11:1: m1".to_owned()),
            (Outcome::Timeout, "crates/htm/src/a.rs:12:1: m2".to_owned()),
            (Outcome::Missed, "crates/labels/src/b.rs:1:1: m4".to_owned()),
        ];
        let all = merge([a.as_slice(), b.as_slice()]);
        let c = counts(&all);
        // One description twice in a file: two mutants, told apart by order,
        // whatever order the outcome files list them in.
        let twice = vec![
            (Outcome::Caught, "crates/obsgen/src/a.rs:9:1: replace + with -".to_owned()),
            (Outcome::Missed, "crates/obsgen/src/a.rs:3:1: replace + with -".to_owned()),
        ];
        let moved = vec![(Outcome::Caught, "crates/obsgen/src/a.rs:4:1: replace + with -".to_owned())];
        let t = merge([twice.as_slice(), moved.as_slice()]);
        assert_eq!(t["crates/obsgen/src/a.rs: replace + with -"], Outcome::Caught, "the first, caught later");
        assert_eq!(t["crates/obsgen/src/a.rs: replace + with - (#2)"], Outcome::Caught);
        assert_eq!(t.len(), 2);
        assert_eq!(c["htm"], Counts { caught: 1, timeout: 1, missed: 0, unviable: 1 });
        assert_eq!(c["labels"], Counts { caught: 0, timeout: 0, missed: 1, unviable: 0 });
        assert_eq!(c["htm"].kill_rate(), Some(1.0));
        assert_eq!(c["labels"].kill_rate(), Some(0.0));
        assert_eq!(Counts { unviable: 3, ..Counts::default() }.kill_rate(), None);
        assert_eq!(unexplained(&all, "none here"), ["crates/labels/src/b.rs: m4"]);
        assert!(unexplained(&all, "- `crates/labels/src/b.rs: m4`: equivalent").is_empty());
        let t = table(&c);
        assert!(t.contains("| htm | 1 | 1 | 0 | 1 | 100.0 % |"), "{t}");
        assert!(t.contains("| all | 1 | 1 | 1 | 1 | 66.7 % |"), "{t}");
    }

    /// A record read back merges to itself: its names already carry their
    /// `(#n)`, and each outcome survives the round trip.
    #[test]
    fn select_takes_whole_groups_in_list_order() {
        let listed: Vec<String> = [
            "a.rs:9:5: replace f -> u8 with 0",
            "a.rs:3:7: replace + with - in f",
            "a.rs:5:7: replace + with - in f",
            "a.rs:6:1: replace * with + in f",
            "b.rs:1:1: delete ! in g",
        ]
        .map(str::to_owned)
        .to_vec();
        // The second `+` (by position, not by list order) was missed.
        let all: BTreeMap<String, Outcome> = [
            ("a.rs: replace f -> u8 with 0", Outcome::Caught),
            ("a.rs: replace + with - in f", Outcome::Caught),
            ("a.rs: replace + with - in f (#2)", Outcome::Missed),
            ("a.rs: replace * with + in f", Outcome::Unviable),
        ]
        .map(|(k, o)| (k.to_owned(), o))
        .into_iter()
        .collect();
        assert_eq!(
            select(&listed, &all, Pick::Missed),
            ["a.rs:3:7: replace + with - in f", "a.rs:5:7: replace + with - in f"]
        );
        assert_eq!(select(&listed, &all, Pick::Untested), ["b.rs:1:1: delete ! in g"]);
        let none = BTreeMap::new();
        assert_eq!(select(&listed, &none, Pick::Untested).len(), 5);
        assert!(select(&listed, &none, Pick::Missed).is_empty());
    }

    #[test]
    fn exact_regexes_escape_every_operator_and_name_whole_files_by_path() {
        let listed: Vec<String> = [
            "a.rs:3:7: replace += with -= in f",
            "a.rs:4:7: replace f -> u8 with 0",
            "b.rs:1:1: replace a | b with a & b",
            "c/x.rs:1:2: replace f -> [u8; 2] with [0; 2] (*x)^{y}$#~?",
        ]
        .map(str::to_owned)
        .to_vec();
        let chosen = [listed[0].as_str(), &listed[2], &listed[3]];
        assert_eq!(exact_regex(&listed, &chosen), r"^(?:b\.rs:|c/x\.rs:|a\.rs:3:7: replace \+= with \-= in f$)");
        let one = [listed[0].as_str(), &listed[3]];
        assert_eq!(
            exact_regex(&listed[..1], &one),
            r"^(?:a\.rs:|c/x\.rs:1:2: replace f \-> \[u8; 2\] with \[0; 2\] \(\*x\)\^\{y\}\$\#\~\?$)"
        );
    }

    #[test]
    fn mutants_no_longer_listed_are_dropped_in_the_listed_crates_only() {
        let listed: Vec<String> =
            ["crates/a/src/x.rs:1:1: replace + with -", "crates/a/src/x.rs:5:2: replace + with -"]
                .map(str::to_owned)
                .to_vec();
        let all: BTreeMap<String, Outcome> = [
            ("crates/a/src/x.rs: replace + with -", Outcome::Caught),
            ("crates/a/src/x.rs: replace + with - (#2)", Outcome::Missed),
            // The third of the group, and a removed mutant, are gone.
            ("crates/a/src/x.rs: replace + with - (#3)", Outcome::Caught),
            ("crates/a/src/y.rs: delete field init", Outcome::Missed),
            // A crate that was not listed keeps what it had.
            ("crates/b/src/z.rs: delete !", Outcome::Missed),
        ]
        .into_iter()
        .map(|(k, o)| (k.to_owned(), o))
        .collect();
        let (kept, dropped) = still_listed(&all, &listed, &["a".to_owned()]);
        assert_eq!(dropped, ["crates/a/src/x.rs: replace + with - (#3)", "crates/a/src/y.rs: delete field init"]);
        assert_eq!(
            kept.into_iter().collect::<Vec<_>>(),
            [
                ("crates/a/src/x.rs: replace + with -".to_owned(), Outcome::Caught),
                ("crates/a/src/x.rs: replace + with - (#2)".to_owned(), Outcome::Missed),
                ("crates/b/src/z.rs: delete !".to_owned(), Outcome::Missed),
            ]
        );
        assert_eq!(crates_in(&all), ["a", "b"]);
    }

    #[test]
    fn records_round_trip() {
        let run = vec![
            (Outcome::Caught, "crates/obsgen/src/a.rs:9:1: replace + with -".to_owned()),
            (Outcome::Missed, "crates/obsgen/src/a.rs:3:1: replace + with -".to_owned()),
            (Outcome::Timeout, "crates/htm/src/b.rs:1:1: m".to_owned()),
            (Outcome::Unviable, "crates/htm/src/b.rs:2:1: n".to_owned()),
        ];
        let all = merge([run.as_slice()]);
        let text = record_text(&all);
        assert_eq!(
            text,
            "timeout\tcrates/htm/src/b.rs: m\nunviable\tcrates/htm/src/b.rs: n\n\
             missed\tcrates/obsgen/src/a.rs: replace + with -\ncaught\tcrates/obsgen/src/a.rs: replace + with - (#2)\n"
        );
        let back = parse_record(&text).unwrap();
        assert_eq!(merge([back.as_slice()]), all);
        assert!(parse_record("caught crates/x.rs: m").unwrap_err().to_string().contains("line 1"));
        assert!(parse_record("\nkilled\tcrates/x.rs: m").unwrap_err().to_string().contains("line 2"));
    }

    #[test]
    fn shards_are_checked() {
        assert_eq!(shard("2/5").unwrap(), (2, 5));
        for bad in ["0/5", "6/5", "2", "a/b", "2/0"] {
            assert!(shard(bad).is_err(), "{bad}");
        }
    }
}
