//! `supportive`: fit, label, score, decode and predict supportive behaviours
//! on feature recordings (0/1 features, or real values with missing ones
//! for `fit --emission`). Formats: docs/FORMATS.md.
#![allow(clippy::print_stdout, clippy::print_stderr)]

mod data;
mod family;
mod stream;
mod task;

use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context as _;
use atomic_write_file::AtomicWriteFile;
use clap::{Parser, Subcommand};
use data::{DataReader, InputError, input_error};
use hmm_core::{BernoulliHmm, FitConfig, Par, Sequence, fit};
use labels::{BehaviourModel, Fallback};

#[derive(Parser)]
#[command(name = "supportive", version, about = "Predict supportive behaviours from binary feature recordings")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// How `fit` initialises EM.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum InitKind {
    /// Dirichlet(1) start and transition rows, uniform emissions.
    Random,
    /// Uniform segmentation (`hmm_core::Init::Segmental`).
    Segmental,
}

/// How `predict` reads a recording to end (`task_hmm::Ending`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum EndingArg {
    /// A recording ends when the task does (it holds one whole task).
    Task,
    /// A recording may stop before the task is over or go on after it.
    Open,
}

impl From<EndingArg> for task_hmm::Ending {
    fn from(e: EndingArg) -> Self {
        match e {
            EndingArg::Task => task_hmm::Ending::WithTask,
            EndingArg::Open => task_hmm::Ending::Open,
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Simulate a data set (observations and behaviour labels) from a task file.
    Simulate {
        /// Task file (TOML, docs/FORMATS.md).
        #[arg(long)]
        task: PathBuf,
        /// Number of sequences.
        #[arg(long, default_value_t = 100)]
        sequences: usize,
        /// Seed of the signatures and the trajectories.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Binary features per frame.
        #[arg(long, default_value_t = 5)]
        features: usize,
        /// Frames per leaf: `N`, or `MIN-MAX` (uniformly).
        #[arg(long, default_value = "1")]
        frames: String,
        /// No all-zero start row before the first leaf.
        #[arg(long)]
        no_start_row: bool,
        /// People who deviate from the task, per step: a total rate `R`
        /// shared by the five kinds, or `pause=R,repeat=R,skip=R,foreign=R,swap=R`
        /// (kinds left out are 0; docs/FORMATS.md).
        #[arg(long, default_value = "0")]
        deviations: String,
        /// What the features are: `binary` (the paper's 0/1),
        /// `gaussian:SD` (each leaf's signature plus normal noise of
        /// standard deviation SD; real values), `poisson:C` (counts with
        /// mean C times each leaf's signature) or `categorical:S:A` (the
        /// symbol of each leaf's signature, 0 to S - 1, seen with
        /// probability A); or blocks of consecutive features of these
        /// families, `FAMILY*COUNT` joined by `,` (`binary*2,gaussian:0.5*3`:
        /// two binary detectors, then three real values; the counts add up
        /// to `--features`).
        #[arg(long, default_value = "binary")]
        observation: String,
        /// Features the sensors lose (empty cells): a rate `R` per feature
        /// and frame, independently, or `R:P` (a lost feature stays lost with
        /// probability P: runs of 1 / (1 - P) frames).
        #[arg(long, default_value = "0")]
        dropout: String,
        /// Also write what each frame shows (step, pause, repeat, foreign,
        /// swap; the leaf; the steps skipped before it) to this CSV.
        #[arg(long)]
        truth: Option<PathBuf>,
        /// Output CSV.
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Fit an HMM to a data set by Baum-Welch: an unstructured one of
    /// `--states` states, or the task-structured one of `--task` (one
    /// signature and duration learned per leaf, written as a leaves file).
    Fit {
        /// Data CSV (label columns are ignored).
        data: PathBuf,
        /// Hidden states (an unstructured HMM).
        #[arg(long, required_unless_present = "task", conflicts_with = "task")]
        states: Option<usize>,
        /// Task file: fit the task-structured model of this task (docs/FORMATS.md).
        #[arg(long)]
        task: Option<PathBuf>,
        /// With `--task`: durations per leaf, `auto`, a number of duration states (0: one frame
        /// per leaf) or `phases:P` (P phases, for long leaves).
        #[arg(long, default_value = "auto", requires = "task")]
        duration_states: String,
        /// With `--task`: the data have no all-zero start row.
        #[arg(long, requires = "task")]
        no_start_row: bool,
        /// With `--task`: the strict model, whose paths are exactly the
        /// trajectories the task allows. Without it, the robust model: states
        /// for people who deviate from the task (pauses, repeats, foreign
        /// actions, skipped and swapped steps), their rates learned by EM.
        #[arg(long, requires = "task")]
        strict: bool,
        /// The robust model (the default with `--task`; kept for scripts).
        #[arg(long, hide = true, requires = "task", conflicts_with = "strict")]
        deviations: bool,
        /// With `--task`, the robust model: `task` (the default, as `predict`
        /// reads recordings) if every recording holds one whole task (EM then
        /// fits them as such, and learns each kind's rate near the truth),
        /// `open` if a recording may stop before the task is over or go on
        /// after it.
        #[arg(long, value_enum, default_value = "task", requires = "task", conflicts_with = "strict")]
        ending: EndingArg,
        /// Most EM iterations.
        #[arg(long, default_value_t = 200)]
        max_iterations: usize,
        /// Relative change of the log-likelihood at which EM stops.
        #[arg(long, default_value_t = 1e-6)]
        tolerance: f64,
        /// Random restarts, the best kept (default 1; 4 with `--task`).
        #[arg(long)]
        restarts: Option<usize>,
        /// Seed of the random initialisation.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Initialisation: random parameters, or a flat start that cuts every
        /// sequence into equal segments (for sequences aligned in time).
        #[arg(long, value_enum, default_value_t = InitKind::Random)]
        init: InitKind,
        /// Emission probabilities are kept in [floor, 1 - floor].
        #[arg(long, default_value_t = 1e-3)]
        emission_floor: f64,
        /// The features' family (an unstructured HMM): `bernoulli` (0/1,
        /// the paper's model), `binary` (0/1 with missing values),
        /// `gaussian[:diag|:spherical|:full|:tied]` (real values),
        /// `poisson` (counts) or `categorical` (symbols 0, 1, ...); an empty
        /// cell is a missing value for all but `bernoulli`. Columns of
        /// different families: consecutive blocks, `FAMILY*N` each
        /// (`gaussian:full*3,categorical,binary*2`; one block may leave out
        /// its count and take the columns left). With `--task`, the
        /// signatures' family: `bernoulli`, `binary` (Bernoulli signatures,
        /// empty cells lost), `gaussian` (a mean and a variance per leaf
        /// and feature, empty cells lost) or `categorical` (each leaf's
        /// distribution over each feature's symbols, counted from the data;
        /// empty cells lost) or `poisson` (a rate per leaf and feature;
        /// counts, empty cells lost), or blocks of these; or `auto` (the
        /// default with `--task`): each column's family from its values (0
        /// and 1: binary; any other number: gaussian; whole numbers above 1
        /// only: refused, as counts and symbols look alike). Default without
        /// `--task`: `bernoulli`.
        #[arg(long)]
        emission: Option<String>,
        /// Gaussian emissions: added to the data's variance of the start.
        #[arg(long, default_value_t = 1e-3)]
        min_covar: f64,
        /// Threads for the E-step (0: all).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Output model (JSON).
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Adapt a robust leaves file (`fit --task --deviations`) to another
    /// person doing the same task: its deviation rates, pause signature and
    /// durations re-fitted by EM on their unlabeled data; every leaf's
    /// signature and the behaviours kept.
    Adapt {
        /// Leaves file from `fit --task --deviations` (labeled or not).
        model: PathBuf,
        /// Data CSV of the other person (label columns are ignored).
        data: PathBuf,
        /// The model's own task file.
        #[arg(long)]
        task: PathBuf,
        /// Most EM iterations.
        #[arg(long, default_value_t = 100)]
        max_iterations: usize,
        /// Relative change of the log-likelihood at which EM stops.
        #[arg(long, default_value_t = 1e-7)]
        tolerance: f64,
        /// Emission probabilities are kept in [floor, 1 - floor].
        #[arg(long, default_value_t = 1e-3)]
        emission_floor: f64,
        /// Threads for the E-step (0: all).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Output leaves file (JSON).
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Estimate P(behaviour | state) from labeled demonstrations; for a
    /// leaves file (with `--task`, the demos' task), P(behaviour | leaf) and
    /// per state, written into a new leaves file.
    Label {
        /// Model JSON from `fit` (an HMM or a leaves file).
        model: PathBuf,
        /// Demonstrations CSV with label columns.
        demos: PathBuf,
        /// The task the demos come from (needed for a leaves file).
        #[arg(long)]
        task: Option<PathBuf>,
        /// For a leaves file: pseudo-visits of each state at its leaf's
        /// estimate, `auto` (estimated) or a number.
        #[arg(long, default_value = "auto")]
        state_prior: String,
        /// Output behaviours JSON (for a leaves file: the leaves with their behaviours).
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Log-likelihood of each sequence, as CSV `sequence,loglik` on stdout.
    Score {
        /// Model JSON (an HMM, or a leaves file with `--task`).
        model: PathBuf,
        /// Data CSV.
        data: PathBuf,
        /// For a leaves file: the task of the data (any arrangement of the leaves).
        #[arg(long)]
        task: Option<PathBuf>,
    },
    /// Viterbi path of each sequence, as CSV `sequence,log_probability,states`
    /// (for a leaves file: `sequence,log_probability,leaves`) on stdout.
    Decode {
        /// Model JSON (an HMM, or a leaves file with `--task`).
        model: PathBuf,
        /// Data CSV.
        data: PathBuf,
        /// For a leaves file: the task of the data (any arrangement of the leaves).
        #[arg(long)]
        task: Option<PathBuf>,
    },
    /// Induce a task file from trajectories of leaf names (`--sequences`;
    /// `htm::induce`: Sequential, Parallel and Alternative nodes, alternative
    /// weights from counts; exact when the trajectories show every order the
    /// tree allows between siblings), from unlabeled data of learned
    /// leaves (`DATA --leaves`; `task_hmm::induce_tree`: the tree built up
    /// from every order of the leaves, Sequential and Parallel nodes, while
    /// the data grow more probable), or from unlabeled data alone (`DATA
    /// --n-leaves N`; `task_hmm::induce_task`: N leaves `leaf_1` ... and
    /// their tree learned together).
    Induce {
        /// Data CSV of people doing the task (label columns are ignored);
        /// with `--leaves` or `--n-leaves`.
        data: Option<PathBuf>,
        /// Trajectories, one per line: leaf names separated by commas or
        /// spaces (blank lines and lines starting with `#` are skipped).
        #[arg(long, conflicts_with_all = ["data", "leaves"], required_unless_present = "data")]
        sequences: Option<PathBuf>,
        /// Leaves file (from `fit --task`, labeled or not) whose leaves the
        /// data show.
        #[arg(long, requires = "data")]
        leaves: Option<PathBuf>,
        /// The number of leaves to learn from the data alone, with their
        /// tree (the frames each leaf explains on stderr): `N`, or `LO-HI`
        /// to choose among by the Bayesian information criterion (from LO
        /// up, stopping once two counts in a row score below the best).
        #[arg(long, requires = "data", conflicts_with = "leaves", value_parser = leaf_counts)]
        n_leaves: Option<(usize, usize)>,
        /// With `--n-leaves`: the leaves file of the model fitted on the
        /// task found (to `label` and `predict` with it).
        #[arg(long, requires = "n_leaves")]
        leaves_output: Option<PathBuf>,
        /// With `--n-leaves`: the signatures' family, as `fit --task`'s
        /// `--emission` (default `auto`).
        #[arg(long, requires = "n_leaves")]
        emission: Option<String>,
        /// With `--n-leaves`: most rounds of tree search and refit.
        #[arg(long, default_value_t = 6)]
        rounds: usize,
        /// With `--n-leaves`: restarts of each fit on a tree found.
        #[arg(long, default_value_t = 4)]
        restarts: usize,
        /// With `--n-leaves`: seed of the fits' initial signatures.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// With `--n-leaves`: threads for the fits and the tree searches
        /// (0: all).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Most moves (with `--leaves`).
        #[arg(long, default_value_t = 40)]
        max_moves: usize,
        /// The task's name.
        #[arg(long, default_value = "induced")]
        name: String,
        /// The fraction of trajectories taken to be deviations (a step
        /// skipped, repeated or swapped): what fewer show is left out
        /// (`htm::induce_with`; 0: every trajectory counts).
        #[arg(long, default_value_t = 0.0)]
        noise: f64,
        /// Output task file (TOML).
        #[arg(short, long)]
        output: PathBuf,
    },
    /// The task file of a new arrangement of learned leaves, from unlabeled
    /// data of people doing it (transfer without its task file): the tree of
    /// `--task` rearranged one move at a time (a Sequential node's children
    /// reordered or made Parallel, a Parallel node made Sequential) while
    /// the data grow more probable under the leaves (`task_hmm::rearrange`).
    Rearrange {
        /// Leaves file (from `fit --task`, labeled or not).
        model: PathBuf,
        /// Data CSV of the new arrangement (label columns are ignored).
        data: PathBuf,
        /// The tree to start from (the leaves' training task, say).
        #[arg(long)]
        task: PathBuf,
        /// The new task's name.
        #[arg(long, default_value = "rearranged")]
        name: String,
        /// Most moves.
        #[arg(long, default_value_t = 20)]
        max_moves: usize,
        /// Output task file (TOML).
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Streaming prediction: one frame per line on stdin, one JSON line per frame on stdout.
    ///
    /// A line is a frame as CSV (`f0,...` or `sequence,f0,...` or `sequence,step,f0,...`) or as
    /// a JSON array (`[0,1,...]`) or object (`{"sequence": "a", "frame": [0,1,...]}`). A blank
    /// line, or another sequence id than the last, starts a new sequence.
    Predict {
        /// Model JSON (an HMM, or a labeled leaves file with `--task`).
        model: PathBuf,
        /// Behaviours JSON from `label` (not for a leaves file, which holds its own).
        behaviours: Option<PathBuf>,
        /// For a leaves file: the task being executed (any arrangement of the leaves).
        #[arg(long)]
        task: Option<PathBuf>,
        /// For a leaves file: `auto` (per state on the demos' task, per leaf
        /// on another), `per-leaf` or `per-state`.
        #[arg(long, default_value = "auto")]
        pooling: String,
        /// For a leaves file with deviation states: whether a recording
        /// ends with the task (`task`: each frame predicted is one of the
        /// task, as simulated recordings and the Bayes floor read them) or
        /// may go on after it (`open`: frames after the task, due nothing).
        #[arg(long, value_enum, default_value = "task")]
        ending: EndingArg,
        /// Predict the behaviours this many steps ahead.
        #[arg(long, default_value_t = 1)]
        delay: usize,
        /// Instead of `--delay`: predict the behaviours due at any of the
        /// next this many frames (a horizon in time: seconds x frame rate).
        #[arg(long, conflicts_with = "delay")]
        horizon: Option<usize>,
        /// Offer behaviours whose probability is above this.
        #[arg(long, default_value_t = 0.5)]
        threshold: f64,
        /// What a bad line does: `stop` the stream with its error (exit code
        /// 2), or `skip` it with one `{"error": ..., "line": N}` line on
        /// stdout, keep the sequence as it was, and go on.
        #[arg(long, value_enum, default_value = "stop")]
        on_error: stream::OnError,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("supportive: {e:#}");
            let bad_input = e.chain().any(|c| c.downcast_ref::<InputError>().is_some());
            ExitCode::from(if bad_input { 2 } else { 1 })
        }
    }
}

pub(crate) fn display(p: &Path) -> String {
    p.display().to_string()
}

/// Writes a file atomically and durably (`atomic-write-file`: a temporary
/// file synced to disk, renamed, the folder synced): never half-written,
/// even after a power loss.
pub(crate) fn write_atomic(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<AtomicWriteFile>) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let file = AtomicWriteFile::open(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut w = BufWriter::new(file);
    // On an error the temporary file is dropped, and so discarded.
    write(&mut w)?;
    let file =
        w.into_inner().map_err(|e| e.into_error()).with_context(|| format!("cannot write {}", path.display()))?;
    file.commit().with_context(|| format!("cannot write {}", path.display()))
}

pub(crate) fn open_data(path: &Path) -> anyhow::Result<DataReader<BufReader<File>>> {
    let f = File::open(path).map_err(|e| input_error(&display(path), None, format!("cannot open: {e}")))?;
    DataReader::new(BufReader::new(f), &display(path))
}

/// A model file of an unstructured HMM: the paper's Bernoulli model, or a
/// model of any emission family (`fit --emission`).
#[allow(clippy::large_enum_variant)] // one value per command
enum AnyModel {
    Bernoulli(BernoulliHmm),
    Family(hmm_core::Hmm),
}

fn load_any_model(path: &Path) -> anyhow::Result<AnyModel> {
    let text =
        std::fs::read_to_string(path).map_err(|e| input_error(&display(path), None, format!("cannot read: {e}")))?;
    if is_leaves_file(&text) {
        return Err(input_error(
            &display(path),
            None,
            "this is a leaves file of the task-structured model: give the task with `--task`",
        ));
    }
    let format = serde_json::from_str::<serde_json::Value>(&text)
        .ok()
        .and_then(|v| v.get("format").and_then(|f| f.as_str()).map(str::to_owned));
    if format.as_deref() == Some(hmm_core::io::HMM_FORMAT) {
        let m = hmm_core::Hmm::from_json(&text).map_err(|e| input_error(&display(path), None, e.to_string()))?;
        return Ok(AnyModel::Family(m));
    }
    BernoulliHmm::from_json(&text)
        .map(AnyModel::Bernoulli)
        .map_err(|e| input_error(&display(path), None, e.to_string()))
}

fn load_model(path: &Path) -> anyhow::Result<BernoulliHmm> {
    match load_any_model(path)? {
        AnyModel::Bernoulli(m) => Ok(m),
        AnyModel::Family(_) => Err(input_error(&display(path), None, "expected a Bernoulli model file")),
    }
}

/// Whether a model file is a learned-leaves file (by its `format` field).
fn is_leaves_file(text: &str) -> bool {
    serde_json::from_str::<serde_json::Value>(text)
        .ok()
        .and_then(|v| v.get("format").and_then(|f| f.as_str()).map(|f| f == task_hmm::FORMAT))
        .unwrap_or(false)
}

/// Loads a model and opens a data file whose feature count must match it.
fn model_and_data(model_path: &Path, data_path: &Path) -> anyhow::Result<(BernoulliHmm, DataReader<BufReader<File>>)> {
    let model = load_model(model_path)?;
    let data = open_data(data_path)?;
    if data.n_features != model.n_features() {
        return Err(input_error(
            &display(data_path),
            Some(1),
            format!(
                "{} feature columns, but the model {} has {}",
                data.n_features,
                display(model_path),
                model.n_features()
            ),
        ));
    }
    Ok((model, data))
}

fn run(cmd: Command) -> anyhow::Result<()> {
    match cmd {
        Command::Simulate {
            task,
            sequences,
            seed,
            features,
            frames,
            no_start_row,
            deviations,
            observation,
            dropout,
            truth,
            output,
        } => {
            let how = Observation {
                features,
                frames: &frames,
                start_row: !no_start_row,
                deviations: &deviations,
                family: &observation,
                dropout: &dropout,
            };
            simulate(&task, sequences, seed, &how, truth.as_deref(), &output)
        }
        Command::Fit {
            data,
            states,
            task: Some(task_path),
            duration_states,
            no_start_row,
            strict,
            ending,
            max_iterations,
            tolerance,
            restarts,
            seed,
            emission_floor,
            threads,
            output,
            emission,
            ..
        } => {
            debug_assert!(states.is_none());
            task::fit(
                &task::FitTask {
                    emission: emission.as_deref().unwrap_or("auto"),
                    data: &data,
                    output: &output,
                    duration_states: &duration_states,
                    start_row: !no_start_row,
                    deviations: !strict,
                    ending: ending.into(),
                    restarts: restarts.unwrap_or(4),
                    seed,
                    max_iterations,
                    tolerance,
                    emission_floor,
                    threads,
                },
                &task_path,
            )
        }
        Command::Fit {
            data,
            states,
            max_iterations,
            tolerance,
            restarts,
            seed,
            init,
            emission_floor,
            emission,
            min_covar,
            threads,
            output,
            ..
        } => {
            let states = states.unwrap_or(1);
            let restarts = restarts.unwrap_or(1);
            let spec: family::Spec = emission
                .as_deref()
                .unwrap_or("bernoulli")
                .parse()
                .map_err(|e: String| input_error("--emission", None, e))?;
            if !spec.is_bernoulli() {
                if init == InitKind::Segmental {
                    return Err(input_error("--init", None, "segmental starts are for --emission bernoulli"));
                }
                return family::fit(&family::FitFamily {
                    data: &data,
                    spec,
                    states,
                    max_iterations,
                    tolerance,
                    restarts,
                    seed,
                    min_covar,
                    threads,
                    output: &output,
                });
            }
            let mut rdr = open_data(&data)?;
            let mut seqs = Vec::new();
            while let Some(r) = rdr.next_sequence()? {
                seqs.push(r.seq);
            }
            let par = if threads == 1 { Par::Seq } else { Par::rayon(threads) };
            let cfg = FitConfig::new(states)
                .with_max_iterations(max_iterations)
                .with_tolerance(tolerance)
                .with_restarts(restarts)
                .with_emission_floor(emission_floor)
                .with_parallelism(par);
            let cfg = match init {
                InitKind::Random => cfg.with_seed(seed),
                InitKind::Segmental => cfg.with_segmental_init(seed),
            };
            eprintln!(
                "fitting {states} states to {} sequences ({} frames)",
                seqs.len(),
                seqs.iter().map(Sequence::len).sum::<usize>()
            );
            let r = fit(&seqs, &cfg).map_err(|e| input_error("fit", None, e.to_string()))?;
            for (i, ll) in r.trace.iter().enumerate() {
                eprintln!("iteration {i:4}: log-likelihood {ll:.6}");
            }
            eprintln!("stopped after {} iterations: {:?}", r.iterations, r.stop);
            if !r.empty_states.is_empty() {
                eprintln!("states with no posterior mass: {:?}", r.empty_states);
            }
            write_atomic(&output, |w| Ok(w.write_all(r.model.to_json().as_bytes())?))
        }
        Command::Adapt { model, data, task, max_iterations, tolerance, emission_floor, threads, output } => {
            task::adapt(&task::AdaptTask {
                model: &model,
                data: &data,
                task: &task,
                output: &output,
                max_iterations,
                tolerance,
                emission_floor,
                threads,
            })
        }
        Command::Label { model, demos, task: Some(task_path), state_prior, output } => {
            task::label(&model, &demos, &task_path, &state_prior, &output)
        }
        Command::Label { model, demos, output, .. } => {
            if let AnyModel::Family(m) = load_any_model(&model)? {
                return family::label(&m, &model, &demos, &output);
            }
            let (m, mut rdr) = model_and_data(&model, &demos)?;
            if rdr.label_names.is_empty() {
                return Err(input_error(&display(&demos), Some(1), "no label columns after the feature columns"));
            }
            let mut records = Vec::new();
            while let Some(r) = rdr.next_sequence()? {
                records.push(r);
            }
            let pairs: Vec<(&Sequence, &[Vec<bool>])> = records.iter().map(|r| (&r.seq, r.labels.as_slice())).collect();
            let bm = BehaviourModel::estimate(&m, rdr.label_names.clone(), &pairs, Fallback::Marginal)
                .map_err(|e| input_error(&display(&demos), None, e.to_string()))?;
            write_atomic(&output, |w| Ok(w.write_all(bm.to_json().as_bytes())?))
        }
        Command::Score { model, data, task: Some(task_path) } => task::score(&model, &data, &task_path),
        Command::Decode { model, data, task: Some(task_path) } => task::decode(&model, &data, &task_path),
        Command::Score { model, data, .. } => {
            if let AnyModel::Family(m) = load_any_model(&model)? {
                return family::score(&m, &model, &data);
            }
            let (m, mut rdr) = model_and_data(&model, &data)?;
            let mut out = BufWriter::new(std::io::stdout().lock());
            writeln!(out, "sequence,loglik")?;
            while let Some(r) = rdr.next_sequence()? {
                writeln!(out, "{},{}", r.id, m.log_likelihood(&r.seq)?)?;
            }
            Ok(out.flush()?)
        }
        Command::Decode { model, data, .. } => {
            if let AnyModel::Family(m) = load_any_model(&model)? {
                return family::decode(&m, &model, &data);
            }
            let (m, mut rdr) = model_and_data(&model, &data)?;
            let mut out = BufWriter::new(std::io::stdout().lock());
            writeln!(out, "sequence,log_probability,states")?;
            while let Some(r) = rdr.next_sequence()? {
                match m.viterbi(&r.seq) {
                    Ok(v) => {
                        let states: Vec<String> = v.states.iter().map(usize::to_string).collect();
                        writeln!(out, "{},{},{}", r.id, v.log_probability, states.join(" "))?;
                    }
                    Err(_) => writeln!(out, "{},-inf,", r.id)?,
                }
            }
            Ok(out.flush()?)
        }
        Command::Induce {
            data: Some(data),
            n_leaves: Some(n_leaves),
            name,
            leaves_output,
            emission,
            rounds,
            restarts,
            seed,
            threads,
            output,
            ..
        } => {
            let fit = task::FitTask {
                emission: emission.as_deref().unwrap_or("auto"),
                data: &data,
                output: &output,
                duration_states: "auto",
                start_row: true,
                deviations: false,
                ending: task_hmm::Ending::Open,
                restarts,
                seed,
                max_iterations: 200,
                tolerance: 1e-7,
                emission_floor: 1e-3,
                threads,
            };
            task::induce_task(&fit, n_leaves.0..=n_leaves.1, &name, rounds, leaves_output.as_deref())
        }
        Command::Induce { data: Some(data), leaves, name, max_moves, output, .. } => {
            let Some(leaves) = leaves else {
                return Err(input_error(
                    &display(&data),
                    None,
                    "inducing a task from frames needs the leaves they show (`--leaves`, from `fit --task`) \
                     or how many leaves to learn with the tree (`--n-leaves N`)",
                ));
            };
            task::induce_tree(&leaves, &data, &name, max_moves, &output)
        }
        Command::Induce { sequences: Some(sequences), name, noise, output, .. } => {
            let origin = display(&sequences);
            let text = std::fs::read_to_string(&sequences)
                .map_err(|e| input_error(&origin, None, format!("cannot read: {e}")))?;
            let trajectories: Vec<Vec<&str>> = text
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty() && !l.starts_with('#'))
                .map(|l| l.split(|c: char| c == ',' || c.is_whitespace()).filter(|w| !w.is_empty()).collect())
                .collect();
            let got =
                htm::induce_with(&name, &trajectories, noise).map_err(|e| input_error(&origin, None, e.to_string()))?;
            eprintln!(
                "induced `{name}` from {} trajectories: {} leaves, {} trajectories allowed",
                trajectories.len(),
                got.task.n_leaves(),
                got.task.trajectory_count()
            );
            write_atomic(&output, |w| Ok(w.write_all(got.toml.as_bytes())?))
        }
        Command::Induce { .. } => unreachable!("clap requires DATA or --sequences"),
        Command::Rearrange { model, data, task, name, max_moves, output } => {
            task::rearrange(&model, &data, &task, &name, max_moves, &output)
        }
        Command::Predict { model, behaviours, task, pooling, ending, delay, horizon, threshold, on_error } => {
            let ahead = horizon.map_or(Ahead::Delay(delay), Ahead::Within);
            let how = PredictHow { pooling: &pooling, ending: ending.into(), ahead, threshold, on_error };
            predict(&model, behaviours.as_deref(), task.as_deref(), &how)
        }
    }
}

/// How `simulate` observes the trajectories, as the options give it.
struct Observation<'a> {
    features: usize,
    frames: &'a str,
    start_row: bool,
    deviations: &'a str,
    family: &'a str,
    dropout: &'a str,
}

fn simulate(
    task_path: &Path,
    n: usize,
    seed: u64,
    how: &Observation<'_>,
    truth: Option<&Path>,
    output: &Path,
) -> anyhow::Result<()> {
    let Observation { features, frames, start_row, deviations, family, dropout } = *how;
    let task = task::load_task(task_path)?;
    let origin = display(task_path);
    let duration = match frames.split_once('-') {
        None => frames.trim().parse().map(obsgen::Duration::Fixed).ok(),
        Some((a, b)) => {
            a.trim().parse().ok().zip(b.trim().parse().ok()).map(|(min, max)| obsgen::Duration::Uniform { min, max })
        }
    }
    .ok_or_else(|| input_error("--frames", None, format!("`{frames}` is not `N` or `MIN-MAX`")))?;
    duration.validate().map_err(|e| input_error("--frames", None, e.to_string()))?;
    let deviations: obsgen::Deviations =
        deviations.parse().map_err(|e: obsgen::ObsError| input_error("--deviations", None, e.to_string()))?;
    let sigs = obsgen::Signatures::for_task(&task, features, &mut obsgen::seed::rng(obsgen::seed::derive(seed, &[0])))
        .map_err(|e| input_error(&origin, None, e.to_string()))?;
    let family: obsgen::Features =
        family.parse().map_err(|e: obsgen::ObsError| input_error("--observation", None, e.to_string()))?;
    let dropout: obsgen::Dropout =
        dropout.parse().map_err(|e: obsgen::ObsError| input_error("--dropout", None, e.to_string()))?;
    let cfg = obsgen::ObsConfig::new(features)
        .with_duration(duration)
        .with_start_row(start_row)
        .with_deviations(deviations)
        .with_features(family)
        .with_dropout(dropout);
    let data = obsgen::simulate_many(&task, &sigs, &cfg, n, obsgen::seed::derive(seed, &[1]))
        .map_err(|e| input_error(&origin, None, e.to_string()))?;
    let behaviours = task.behaviours();
    write_atomic(output, |w| {
        let mut header = vec!["sequence".to_owned(), "step".to_owned()];
        header.extend((0..features).map(|j| format!("f{j}")));
        header.extend(behaviours.iter().cloned());
        writeln!(w, "{}", header.join(","))?;
        for (i, t) in data.iter().enumerate() {
            let labels = t.labels(&task, &behaviours);
            for (step, step_labels) in labels.iter().enumerate() {
                let mut row = vec![i.to_string(), step.to_string()];
                if cfg.is_binary() {
                    row.extend(t.frame(step).iter().map(u8::to_string));
                } else {
                    // Shortest round-trip decimals; a lost feature is an empty cell.
                    row.extend(
                        t.value_frame(step).iter().map(|v| if v.is_nan() { String::new() } else { v.to_string() }),
                    );
                }
                row.extend(step_labels.iter().map(|&b| u8::from(b).to_string()));
                writeln!(w, "{}", row.join(","))?;
            }
        }
        Ok(())
    })?;
    if let Some(truth) = truth {
        let names: Vec<&str> = task.leaves().iter().map(|l| l.name.as_str()).collect();
        write_atomic(truth, |w| {
            writeln!(w, "sequence,step,kind,leaf,skipped_before")?;
            for (i, t) in data.iter().enumerate() {
                for step in 0..t.n_frames() {
                    let leaf = t.frame_leaf[step].map_or("", |l| names[l]);
                    let skipped: Vec<&str> =
                        t.skipped.iter().filter(|&&(at, _)| at == step).map(|&(_, k)| names[t.executed[k]]).collect();
                    writeln!(w, "{i},{step},{},{leaf},{}", t.frame_kind[step].name(), skipped.join(";"))?;
                }
            }
            Ok(())
        })?;
    }
    eprintln!("wrote {n} sequences of task `{}` to {}", task.name(), output.display());
    Ok(())
}

/// What `predict` predicts: the frame `delay` frames ahead, or the
/// behaviours due within a horizon of frames.
#[derive(Debug, Clone, Copy)]
enum Ahead {
    Delay(usize),
    Within(usize),
}

/// The settings of `predict`.
struct PredictHow<'a> {
    pooling: &'a str,
    ending: task_hmm::Ending,
    ahead: Ahead,
    threshold: f64,
    on_error: stream::OnError,
}

fn predict(
    model_path: &Path,
    beh_path: Option<&Path>,
    task_path: Option<&Path>,
    how: &PredictHow<'_>,
) -> anyhow::Result<()> {
    let &PredictHow { pooling, ending, ahead, threshold, on_error } = how;
    if !(0.0..=1.0).contains(&threshold) {
        return Err(input_error("--threshold", None, format!("{threshold} is not in [0, 1]")));
    }
    if let Some(task_path) = task_path {
        if beh_path.is_some() {
            return Err(input_error("predict", None, "a leaves file holds its behaviours: give no behaviours file"));
        }
        let p = task::predictor(model_path, task_path, pooling)?.with_ending(ending);
        let names = p.table().behaviours().to_vec();
        let n_features = p.model().leaves().n_features();
        let settings = stream::Settings { names: &names, n_features, threshold, on_error };
        let mut online = match ahead {
            Ahead::Delay(d) => p.online(d),
            Ahead::Within(h) => p.online_within(h),
        };
        return stream::run(std::io::stdin().lock(), std::io::stdout().lock(), &mut online, &settings);
    }
    let Some(beh_path) = beh_path else {
        return Err(input_error("predict", None, "give the behaviours file from `supportive label`"));
    };
    let any = load_any_model(model_path)?;
    let text = std::fs::read_to_string(beh_path)
        .map_err(|e| input_error(&display(beh_path), None, format!("cannot read: {e}")))?;
    let bm = BehaviourModel::from_json(&text).map_err(|e| input_error(&display(beh_path), None, e.to_string()))?;
    let m = match any {
        AnyModel::Bernoulli(m) => m,
        AnyModel::Family(m) => {
            let online = match ahead {
                Ahead::Delay(d) => bm.online(&m, d),
                Ahead::Within(h) => bm.online_within(&m, h),
            };
            let mut online = online.map_err(|e| input_error(&display(beh_path), None, e.to_string()))?;
            let settings = stream::Settings { names: bm.behaviours(), n_features: m.n_features(), threshold, on_error };
            return stream::run(std::io::stdin().lock(), std::io::stdout().lock(), &mut online, &settings);
        }
    };
    let online = match ahead {
        Ahead::Delay(d) => bm.online(&m, d),
        Ahead::Within(h) => bm.online_within(&m, h),
    };
    let mut online = online.map_err(|e| input_error(&display(beh_path), None, e.to_string()))?;
    let settings = stream::Settings { names: bm.behaviours(), n_features: m.n_features(), threshold, on_error };
    stream::run(std::io::stdin().lock(), std::io::stdout().lock(), &mut online, &settings)
}

/// `--n-leaves`: `N` or `LO-HI`.
fn leaf_counts(v: &str) -> Result<(usize, usize), String> {
    let bad = || format!("`{v}` is not a count of leaves (`12`) or a range of counts (`10-14`)");
    let count = |x: &str| x.trim().parse::<usize>().map_err(|_| bad());
    match v.split_once('-') {
        Some((lo, hi)) => Ok((count(lo)?, count(hi)?)),
        None => count(v).map(|n| (n, n)),
    }
}
