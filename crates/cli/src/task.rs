//! The task-structured model in the `supportive` command: `fit --task`,
//! `adapt` and `label` of a leaves file, and `score`, `decode`, `predict`
//! with `--task` on any arrangement of the learned leaves.

use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::Path;

use hmm_core::{Par, Recording, Sequence};
use labels::Fallback;
use task_hmm::{
    Behaviours, Durations, LeafModel, Pooling, Predictor, SignatureKind, StatePrior, TaskFitConfig, TaskHmm,
};

use crate::data::{DataReader, input_error};
use crate::{display, open_data, write_atomic};

/// Loads a task file and what it includes (paths relative to the including file).
pub fn load_task(path: &Path) -> anyhow::Result<htm::Task> {
    let origin = display(path);
    let text = std::fs::read_to_string(path).map_err(|e| input_error(&origin, None, format!("cannot read: {e}")))?;
    htm::load(&text, &origin, |inc, from| {
        let p = Path::new(from).parent().unwrap_or(Path::new("")).join(inc);
        std::fs::read_to_string(&p).map(|t| (t, display(&p))).map_err(|e| htm::HtmError::Parse {
            loc: htm::Loc { origin: from.to_owned(), line: 1, col: 1 },
            message: format!("cannot read included file {}: {e}", p.display()),
        })
    })
    .map_err(|e| input_error(&origin, None, e.to_string()))
}

/// Reads a learned-leaves file.
pub fn load_leaves(path: &Path) -> anyhow::Result<LeafModel> {
    let text =
        std::fs::read_to_string(path).map_err(|e| input_error(&display(path), None, format!("cannot read: {e}")))?;
    LeafModel::from_json(&text).map_err(|e| input_error(&display(path), None, e.to_string()))
}

/// The leaves' model on `task`, with the transfer warnings on stderr.
fn model_on(leaves: &LeafModel, task: &htm::Task, model_path: &Path, task_path: &Path) -> anyhow::Result<TaskHmm> {
    for w in leaves.leaves.transfer_warnings(task) {
        eprintln!("warning: {w}");
    }
    let m = leaves
        .laid_out_on(task)
        .map_err(|e| input_error(&display(task_path), None, format!("{e} (leaves from {})", display(model_path))))?;
    Ok(m)
}

fn check_features(
    data: &DataReader<BufReader<File>>,
    data_path: &Path,
    n: usize,
    model_path: &Path,
) -> anyhow::Result<()> {
    if data.n_features != n {
        return Err(input_error(
            &display(data_path),
            Some(1),
            format!("{} feature columns, but the model {} has {n}", data.n_features, display(model_path)),
        ));
    }
    Ok(())
}

/// The frames of a data file as a task model reads them: the paper's 0/1
/// sequences, or recordings of values (empty cells lost).
enum Data {
    Binary(Vec<Sequence>),
    Values(Vec<Recording>),
}

impl Data {
    fn len(&self) -> usize {
        match self {
            Data::Binary(s) => s.len(),
            Data::Values(r) => r.len(),
        }
    }
    fn frames(&self) -> usize {
        match self {
            Data::Binary(s) => s.iter().map(Sequence::len).sum(),
            Data::Values(r) => r.iter().map(Recording::len).sum(),
        }
    }
    /// Features per frame (`None` for no sequence).
    fn n_features(&self) -> Option<usize> {
        match self {
            Data::Binary(s) => s.first().map(Sequence::n_features),
            Data::Values(r) => r.first().map(Recording::n_features),
        }
    }
}

/// `$body` with `$x` bound to the frames of either kind.
macro_rules! with_data {
    ($data:expr, |$x:ident| $body:expr) => {
        match $data {
            Data::Binary($x) => $body,
            Data::Values($x) => $body,
        }
    };
}

/// One sequence of a data file: 0/1 frames with nothing lost become a
/// `Sequence` (the paper's path) for Bernoulli signatures.
enum One {
    Binary(Sequence),
    Values(Recording),
}

/// A sequence's id, frames and label rows.
type Labeled = (String, One, Vec<Vec<bool>>);

/// A recording of 0s and 1s with nothing lost, as a `Sequence`.
fn as_sequence(rec: &Recording) -> Option<Sequence> {
    Sequence::from_values(rec.frames()).ok()
}

/// The next sequence of a data file and its labels: strict 0/1 for
/// `Bernoulli` signatures read `strict`; otherwise real values with empty
/// cells lost, a sequence of 0s and 1s only becoming a `Sequence` unless
/// the signatures are Gaussian.
fn next_one(
    rdr: &mut DataReader<BufReader<File>>,
    kind: SignatureKind,
    strict: bool,
) -> anyhow::Result<Option<Labeled>> {
    if strict && kind == SignatureKind::Bernoulli {
        return Ok(rdr.next_sequence()?.map(|r| (r.id, One::Binary(r.seq), r.labels)));
    }
    let Some(r) = rdr.next_recording()? else { return Ok(None) };
    let one = match as_sequence(&r.rec).filter(|_| kind == SignatureKind::Bernoulli) {
        Some(seq) => One::Binary(seq),
        None => One::Values(r.rec),
    };
    Ok(Some((r.id, one, r.labels)))
}

/// Every sequence of a data file, with its labels, as one kind of frames
/// (as [`next_one`]; recordings for all when any sequence needs one).
fn read_all(
    rdr: &mut DataReader<BufReader<File>>,
    kind: SignatureKind,
    strict: bool,
) -> anyhow::Result<(Data, Vec<Vec<Vec<bool>>>)> {
    let mut labels = Vec::new();
    if strict && kind == SignatureKind::Bernoulli {
        let mut seqs = Vec::new();
        while let Some(r) = rdr.next_sequence()? {
            seqs.push(r.seq);
            labels.push(r.labels);
        }
        return Ok((Data::Binary(seqs), labels));
    }
    let mut recs = Vec::new();
    while let Some(r) = rdr.next_recording()? {
        recs.push(r.rec);
        labels.push(r.labels);
    }
    if kind == SignatureKind::Bernoulli
        && let Some(seqs) = recs.iter().map(as_sequence).collect::<Option<Vec<_>>>()
    {
        return Ok((Data::Binary(seqs), labels));
    }
    Ok((Data::Values(recs), labels))
}

/// Each column's family of `recs` (of the data file `origin`), as
/// consecutive blocks: a column of 0s and 1s is binary, one with any other
/// number gaussian; one of whole numbers `>= 0` with some above 1 could be
/// counts or symbols, and one with no value says nothing: both refused,
/// named, with what to give instead.
fn infer_blocks(recs: &[Recording], origin: &str) -> anyhow::Result<Vec<(SignatureKind, usize)>> {
    let f = recs.first().map_or(0, Recording::n_features);
    // Per column: seen a value, seen one other than 0 and 1, seen one that
    // is not a whole number >= 0; its largest value.
    let mut seen = vec![(false, false, false, 0.0f64); f];
    for r in recs {
        for t in 0..r.len() {
            for (c, &v) in seen.iter_mut().zip(r.frame(t)) {
                if v.is_nan() {
                    continue;
                }
                c.0 = true;
                c.1 |= v != 0.0 && v != 1.0;
                c.2 |= !(v >= 0.0 && v.fract() == 0.0);
                c.3 = c.3.max(v);
            }
        }
    }
    let mut blocks: Vec<(SignatureKind, usize)> = Vec::new();
    for (j, &(any, other, real, top)) in seen.iter().enumerate() {
        let kind = match (any, other, real) {
            (false, _, _) => {
                return Err(input_error(
                    origin,
                    None,
                    format!("column `f{j}` has no value: its family cannot be told (give `--emission`)"),
                ));
            }
            (true, false, _) => SignatureKind::Bernoulli,
            (true, true, true) => SignatureKind::Gaussian,
            (true, true, false) => {
                return Err(input_error(
                    origin,
                    None,
                    format!(
                        "column `f{j}` holds whole numbers 0 to {top}: counts and symbols look alike, give `--emission` \
                         with `poisson` or `categorical` for it (blocks `FAMILY*N,...`)"
                    ),
                ));
            }
        };
        match blocks.last_mut() {
            Some(last) if last.0 == kind => last.1 += 1,
            _ => blocks.push((kind, 1)),
        }
    }
    Ok(blocks)
}

/// Settings of `fit --task` and `induce --n-leaves`: the data, the
/// signatures' family and the fit's settings.
pub struct FitTask<'a> {
    pub data: &'a Path,
    /// `bernoulli`, `binary` or `gaussian`.
    pub emission: &'a str,
    pub output: &'a Path,
    pub duration_states: &'a str,
    pub start_row: bool,
    pub deviations: bool,
    /// How the robust model reads the recordings.
    pub ending: task_hmm::Ending,
    pub restarts: usize,
    pub seed: u64,
    pub max_iterations: usize,
    pub tolerance: f64,
    pub emission_floor: f64,
    pub threads: usize,
}

/// `fit DATA --task TASK`: the leaves file of `task_path`'s model fitted to
/// the data.
pub fn fit(a: &FitTask<'_>, task_path: &Path) -> anyhow::Result<()> {
    let task = load_task(task_path)?;
    let (data, cfg) = fit_setup(a)?;
    eprintln!("fitting the structure of task `{}` to {} sequences ({} frames)", task.name(), data.len(), data.frames());
    let r = with_data!(&data, |x| task_hmm::fit(&task, x, &cfg))
        .map_err(|e| input_error(&display(a.data), None, e.to_string()))?;
    report_fit(&r);
    let file = LeafModel { leaves: r.model.leaves().clone(), behaviours: None, ending: r.model.ending() };
    write_atomic(a.output, |w| Ok(w.write_all(file.to_json().as_bytes())?))
}

/// `induce DATA --n-leaves N`: the task of `n_leaves` leaves (a count, or a
/// range to choose from by BIC) learned from the frames alone
/// (`task_hmm::induce_task`, at most `rounds` rounds), its task file written
/// to `a.output` and, to `leaves_output`, the leaves file of the fit on it;
/// each count tried, each round and the frames each leaf explains on stderr.
pub fn induce_task(
    a: &FitTask<'_>,
    n_leaves: std::ops::RangeInclusive<usize>,
    name: &str,
    rounds: usize,
    leaves_output: Option<&Path>,
) -> anyhow::Result<()> {
    check_name(name)?;
    if n_leaves.is_empty() || *n_leaves.start() == 0 {
        return Err(input_error(
            "--n-leaves",
            None,
            format!(
                "{}-{}: a task has at least one leaf, and a range its lower count first",
                n_leaves.start(),
                n_leaves.end()
            ),
        ));
    }
    let (data, cfg) = fit_setup(a)?;
    eprintln!(
        "learning a task of {}{} leaves from {} sequences ({} frames)",
        n_leaves.start(),
        if n_leaves.start() == n_leaves.end() { String::new() } else { format!(" to {}", n_leaves.end()) },
        data.len(),
        data.frames()
    );
    let got = if n_leaves.start() == n_leaves.end() {
        with_data!(&data, |x| task_hmm::induce_task(*n_leaves.start(), name, x, &cfg, rounds))
    } else {
        with_data!(&data, |x| task_hmm::induce_leaf_count(n_leaves.clone(), name, x, &cfg, rounds)).map(|c| {
            for s in &c.scores {
                match s.log_likelihood {
                    Some(ll) => eprintln!(
                        "{} leaves: log-likelihood {ll:.6}, {} parameters, BIC {:.6}",
                        s.n_leaves, s.parameters, s.bic
                    ),
                    None => eprintln!("{} leaves: cannot produce every sequence", s.n_leaves),
                }
            }
            c.chosen
        })
    }
    .map_err(|e| input_error(&display(a.data), None, e.to_string()))?;
    eprintln!("log-likelihood on every order of the leaves: {:.6}", got.any_order_log_likelihood);
    for (i, r) in got.rounds.iter().enumerate() {
        eprintln!(
            "round {}: {} moves, {} trees scored; the tree found allows {} trajectories; refitted log-likelihood {:.6}",
            i + 1,
            r.search.moves.len(),
            r.search.evaluated,
            r.search.task.trajectory_count(),
            r.log_likelihood
        );
    }
    let m = &got.fit.model;
    // The frames each leaf explains: the most probable state of each frame.
    let decoded =
        with_data!(&data, |x| m.decode(x, Par::Seq)).map_err(|e| input_error(&display(a.data), None, e.to_string()))?;
    let mut frames: std::collections::BTreeMap<&str, usize> =
        m.leaves().leaves().keys().map(|k| (k.as_str(), 0)).collect();
    for l in decoded.iter().flatten().filter_map(|d| d.leaf.as_deref()) {
        if let Some(n) = frames.get_mut(l) {
            *n += 1;
        }
    }
    eprintln!(
        "`{name}`: {} leaves, {} trajectories allowed, log-likelihood {:.6}; frames per leaf (most probable leaf of each frame): {}",
        got.task.n_leaves(),
        got.task.trajectory_count(),
        got.fit.log_likelihood,
        frames.iter().map(|(l, n)| format!("{l} {n}")).collect::<Vec<_>>().join(", ")
    );
    warn_unfinished(got.unfinished, decoded.len(), name);
    let text = got.task.to_toml();
    let leaves = LeafModel { leaves: m.leaves().clone(), behaviours: None, ending: m.ending() }.to_json();
    if let Some(path) = leaves_output {
        write_atomic(path, |w| Ok(w.write_all(leaves.as_bytes())?))?;
    }
    write_atomic(a.output, |w| Ok(w.write_all(text.as_bytes())?))
}

/// The fit's trace and outcome, on stderr.
fn report_fit(r: &task_hmm::TaskFit) {
    for (i, ll) in r.trace.iter().enumerate() {
        eprintln!("iteration {i:4}: log-likelihood {ll:.6}");
    }
    eprintln!(
        "stopped after {} iterations: {:?}; {} hidden states, {} duration states per leaf ({})",
        r.iterations,
        r.stop,
        r.model.hmm().n_states(),
        r.model.leaves().duration_states(),
        r.model.leaves().duration_kind().name()
    );
    if !r.unseen_leaves.is_empty() {
        eprintln!("leaves no frame was attributed to (signatures not learned): {}", r.unseen_leaves.join(", "));
    }
    print_rates(&r.model);
}

/// The data of `a` read in its signatures' family, and the fit settings.
fn fit_setup(a: &FitTask<'_>) -> anyhow::Result<(Data, TaskFitConfig)> {
    let durations: Durations =
        a.duration_states.parse().map_err(|e: String| input_error("--duration-states", None, e))?;
    if !(0.0..0.5).contains(&a.emission_floor) {
        return Err(input_error("--emission-floor", None, format!("{} is not in [0, 0.5)", a.emission_floor)));
    }
    // Blocks of columns of different families (`binary*2,gaussian*3`): the
    // counts are resolved once the data's columns are known.
    let blocks = if a.emission.contains(',') || a.emission.contains('*') {
        Some(a.emission.parse::<crate::family::Spec>().map_err(|e| input_error("--emission", None, e))?)
    } else {
        None
    };
    let auto = a.emission == "auto";
    let (kind, strict) = match a.emission {
        _ if blocks.is_some() || auto => (SignatureKind::Mixed, false),
        "bernoulli" => (SignatureKind::Bernoulli, true),
        "binary" => (SignatureKind::Bernoulli, false),
        "gaussian" => (SignatureKind::Gaussian, false),
        "categorical" => (SignatureKind::Categorical, false),
        "poisson" => (SignatureKind::Poisson, false),
        other => {
            return Err(input_error(
                "--emission",
                None,
                format!(
                    "`{other}`: the task-structured model's signatures are bernoulli, binary, gaussian, categorical or poisson, or blocks of them (`binary*2,gaussian*3`)"
                ),
            ));
        }
    };
    let mut rdr = open_data(a.data)?;
    let (data, _) = read_all(&mut rdr, kind, strict)?;
    // `auto`: each column's family from its values; 0/1 columns alone are
    // Bernoulli signatures (the paper's path when nothing is lost).
    let (data, inferred) = match data {
        Data::Values(recs) if auto => {
            let blocks = infer_blocks(&recs, &display(a.data))?;
            eprintln!(
                "signatures from the data's columns: {}",
                blocks.iter().map(|(k, n)| format!("{}*{n}", k.name())).collect::<Vec<_>>().join(",")
            );
            let all_binary = blocks.iter().all(|b| b.0 == SignatureKind::Bernoulli);
            match recs.iter().map(as_sequence).collect::<Option<Vec<_>>>().filter(|_| all_binary) {
                Some(seqs) => (Data::Binary(seqs), Some(blocks)),
                None => (Data::Values(recs), Some(blocks)),
            }
        }
        other => (other, None),
    };
    let par = if a.threads == 1 { Par::Seq } else { Par::rayon(a.threads) };
    let cfg = match (inferred, &blocks) {
        (Some(found), _) => TaskFitConfig::new().with_signature_blocks(found),
        (None, Some(spec)) => {
            use crate::family::Family;
            let f = data.n_features().unwrap_or(0);
            let blocks = spec
                .counts(f)?
                .into_iter()
                .map(|(family, n)| match family {
                    Family::Binary => Ok((SignatureKind::Bernoulli, n)),
                    Family::Gaussian(hmm_core::emission::Covariance::Diag) => Ok((SignatureKind::Gaussian, n)),
                    Family::Categorical => Ok((SignatureKind::Categorical, n)),
                    Family::Poisson => Ok((SignatureKind::Poisson, n)),
                    _ => Err(input_error(
                        "--emission",
                        None,
                        "the task-structured model's blocks are binary, gaussian (a variance per feature), categorical or poisson",
                    )),
                })
                .collect::<anyhow::Result<Vec<_>>>()?;
            TaskFitConfig::new().with_signature_blocks(blocks)
        }
        (None, None) => TaskFitConfig::new().with_signatures(kind),
    };
    let cfg = cfg
        .with_start_row(a.start_row)
        .with_durations(durations)
        .with_restarts(a.restarts.max(1))
        .with_seed(a.seed)
        .with_max_iterations(a.max_iterations)
        .with_tolerance(a.tolerance)
        .with_emission_floor(a.emission_floor)
        .with_deviations(a.deviations)
        .with_ending(a.ending)
        .with_parallelism(par);
    Ok((data, cfg))
}

/// A robust model's deviation rates per step, on stderr.
fn print_rates(m: &TaskHmm) {
    if let Some(d) = m.leaves().deviations() {
        let [pause, repeat, skip, foreign, swap] = d.per_step();
        eprintln!(
            "deviations per step: pause {pause:.4}, repeat {repeat:.4}, skip {skip:.4}, foreign {foreign:.4}, swap {swap:.4}"
        );
    }
}

/// Settings of `adapt`.
pub struct AdaptTask<'a> {
    pub model: &'a Path,
    pub data: &'a Path,
    pub task: &'a Path,
    pub output: &'a Path,
    pub max_iterations: usize,
    pub tolerance: f64,
    pub emission_floor: f64,
    pub threads: usize,
}

/// `adapt`: a robust leaves file's deviation rates, pause signature and
/// durations re-fitted to another person's unlabeled data of the same
/// task (`task_hmm::TaskHmm::adapt_deviations`); signatures and behaviours
/// kept.
pub fn adapt(a: &AdaptTask<'_>) -> anyhow::Result<()> {
    if !(0.0..0.5).contains(&a.emission_floor) {
        return Err(input_error("--emission-floor", None, format!("{} is not in [0, 0.5)", a.emission_floor)));
    }
    let (leaves, task, m, mut rdr) = loaded(a.model, a.data, a.task)?;
    let (data, _) = read_all(&mut rdr, leaves.leaves.signature_kind(), false)?;
    let cfg = TaskFitConfig::new()
        .with_max_iterations(a.max_iterations)
        .with_tolerance(a.tolerance)
        .with_emission_floor(a.emission_floor)
        .with_parallelism(if a.threads == 1 { Par::Seq } else { Par::rayon(a.threads) });
    let r = with_data!(&data, |x| m.adapt_deviations(&task, x, &cfg)).map_err(|e| match e {
        task_hmm::TaskHmmError::NotRobust { .. } => input_error(&display(a.model), None, e.to_string()),
        _ => input_error(&display(a.data), None, e.to_string()),
    })?;
    eprintln!("adapted in {} iterations: {:?}", r.iterations, r.stop);
    print_rates(&r.model);
    let file = LeafModel { leaves: r.model.leaves().clone(), behaviours: leaves.behaviours, ending: r.model.ending() };
    write_atomic(a.output, |w| Ok(w.write_all(file.to_json().as_bytes())?))
}

pub fn label(model: &Path, demos: &Path, task_path: &Path, state_prior: &str, output: &Path) -> anyhow::Result<()> {
    let leaves = load_leaves(model)?;
    let task = load_task(task_path)?;
    let m = model_on(&leaves, &task, model, task_path)?;
    let mut rdr = open_data(demos)?;
    check_features(&rdr, demos, leaves.leaves.n_features(), model)?;
    if rdr.label_names.is_empty() {
        return Err(input_error(&display(demos), Some(1), "no label columns after the feature columns"));
    }
    let prior = match state_prior {
        "auto" => StatePrior::Estimated,
        v => match v.parse::<f64>() {
            Ok(c) if c.is_finite() && c >= 0.0 => StatePrior::Visits(c),
            _ => return Err(input_error("--state-prior", None, format!("`{v}` is not `auto` or a number >= 0"))),
        },
    };
    let (data, labels) = read_all(&mut rdr, leaves.leaves.signature_kind(), false)?;
    let names = rdr.label_names.clone();
    let b = with_data!(&data, |x| {
        let pairs: Vec<_> = x.iter().zip(&labels).map(|(s, l)| (s, l.as_slice())).collect();
        Behaviours::estimate(&m, names, &pairs, Fallback::Marginal, prior)
    })
    .map_err(|e| input_error(&display(demos), None, e.to_string()))?;
    if !b.unvisited().is_empty() {
        eprintln!("leaves no demo visited (they take each behaviour's frequency): {}", b.unvisited().join(", "));
    }
    let file = LeafModel { leaves: leaves.leaves, behaviours: Some(b), ending: leaves.ending };
    write_atomic(output, |w| Ok(w.write_all(file.to_json().as_bytes())?))
}

/// The leaves' model on the task of `task_path`, and the data file, whose
/// feature count must match.
fn model_and_data(
    model: &Path,
    data: &Path,
    task_path: &Path,
) -> anyhow::Result<(TaskHmm, DataReader<BufReader<File>>)> {
    let (_, _, m, rdr) = loaded(model, data, task_path)?;
    Ok((m, rdr))
}

/// [`model_and_data`] with the leaves file and the task it was laid out on.
fn loaded(
    model: &Path,
    data: &Path,
    task_path: &Path,
) -> anyhow::Result<(LeafModel, htm::Task, TaskHmm, DataReader<BufReader<File>>)> {
    let leaves = load_leaves(model)?;
    let task = load_task(task_path)?;
    let m = model_on(&leaves, &task, model, task_path)?;
    let rdr = open_data(data)?;
    check_features(&rdr, data, leaves.leaves.n_features(), model)?;
    Ok((leaves, task, m, rdr))
}

pub fn score(model: &Path, data: &Path, task_path: &Path) -> anyhow::Result<()> {
    let (m, mut rdr) = model_and_data(model, data, task_path)?;
    let kind = m.leaves().signature_kind();
    let mut out = BufWriter::new(std::io::stdout().lock());
    writeln!(out, "sequence,loglik")?;
    while let Some((id, one, _)) = next_one(&mut rdr, kind, false)? {
        let ll = match &one {
            One::Binary(s) => m.hmm().log_likelihood(s),
            One::Values(r) => m.hmm().log_likelihood(r),
        }
        .map_err(|e| input_error(&display(data), None, format!("sequence `{id}`: {e}")))?;
        writeln!(out, "{id},{ll}")?;
    }
    Ok(out.flush()?)
}

pub fn decode(model: &Path, data: &Path, task_path: &Path) -> anyhow::Result<()> {
    let (m, mut rdr) = model_and_data(model, data, task_path)?;
    let mut out = BufWriter::new(std::io::stdout().lock());
    writeln!(out, "sequence,log_probability,leaves,kinds,skipped")?;
    let kind = m.leaves().signature_kind();
    while let Some((id, one, _)) = next_one(&mut rdr, kind, false)? {
        let paths = match &one {
            One::Binary(s) => m.decode_paths(std::slice::from_ref(s), Par::Seq),
            One::Values(r) => m.decode_paths(std::slice::from_ref(r), Par::Seq),
        };
        if let Err(task_hmm::TaskHmmError::Hmm(e)) = &paths {
            return Err(input_error(&display(data), None, format!("sequence `{id}`: {e}")));
        }
        match paths {
            Ok(v) => {
                let (path, frames) = &v[0];
                let leaves: Vec<&str> = frames.iter().map(|f| f.leaf.as_deref().unwrap_or("-")).collect();
                let kinds: Vec<&str> = frames.iter().map(|f| f.kind).collect();
                let skipped: Vec<String> = frames
                    .iter()
                    .map(|f| if f.skipped.is_empty() { "-".to_owned() } else { f.skipped.join(";") })
                    .collect();
                writeln!(
                    out,
                    "{},{},{},{},{}",
                    id,
                    path.log_probability,
                    leaves.join(" "),
                    kinds.join(" "),
                    skipped.join(" ")
                )?;
            }
            _ => writeln!(out, "{id},-inf,,,")?,
        }
    }
    Ok(out.flush()?)
}

/// `rearrange`: the task file of the arrangement the data follow, searched
/// from the tree of `task_path` (`task_hmm::rearrange`).
pub fn rearrange(
    model: &Path,
    data: &Path,
    task_path: &Path,
    name: &str,
    max_moves: usize,
    output: &Path,
) -> anyhow::Result<()> {
    check_name(name)?;
    let (leaves, task, _, mut rdr) = loaded(model, data, task_path)?;
    let (frames, _) = read_all(&mut rdr, leaves.leaves.signature_kind(), false)?;
    let found = with_data!(&frames, |x| task_hmm::rearrange(&leaves.leaves, &task, name, x, max_moves, Par::Seq))
        .map_err(|e| input_error(&display(data), None, e.to_string()))?;
    report_moves(&found, &format!("`{}`", task.name()), name);
    let text = found.task.to_toml();
    write_atomic(output, |w| Ok(w.write_all(text.as_bytes())?))
}

/// `induce DATA --leaves`: the task file of the tree the data follow, built
/// up over the leaves from every order of them (`task_hmm::induce_tree`).
pub fn induce_tree(model: &Path, data: &Path, name: &str, max_moves: usize, output: &Path) -> anyhow::Result<()> {
    check_name(name)?;
    let leaves = load_leaves(model)?;
    let mut rdr = open_data(data)?;
    check_features(&rdr, data, leaves.leaves.n_features(), model)?;
    let (frames, _) = read_all(&mut rdr, leaves.leaves.signature_kind(), false)?;
    let found = with_data!(&frames, |x| task_hmm::induce_tree(&leaves.leaves, name, x, max_moves, Par::Seq))
        .map_err(|e| input_error(&display(data), None, e.to_string()))?;
    report_moves(&found, "every order of the leaves", name);
    let m = TaskHmm::new(&found.task, &leaves.leaves).map_err(|e| input_error(&display(model), None, e.to_string()))?;
    let finished = with_data!(&frames, |x| m.finished(x, Par::Seq))
        .map_err(|e| input_error(&display(data), None, e.to_string()))?;
    warn_unfinished(finished.iter().filter(|&&f| !f).count(), finished.len(), name);
    let text = found.task.to_toml();
    write_atomic(output, |w| Ok(w.write_all(text.as_bytes())?))
}

/// The warning of `induce` when recordings end before the task found does.
fn warn_unfinished(unfinished: usize, recordings: usize, name: &str) {
    if unfinished > 0 {
        eprintln!(
            "warning: {unfinished} of {recordings} recordings end before `{name}` does (the most probable path leaves \
             steps undone): if people choose between steps (an Alternative node), induction from frames does not learn it"
        );
    }
}

/// A bare task name (letters, digits, `_`, `-`), or a located error.
fn check_name(name: &str) -> anyhow::Result<()> {
    if !htm::is_bare_key(name) {
        return Err(input_error("--name", None, format!("`{name}` is not a bare name (letters, digits, `_`, `-`)")));
    }
    Ok(())
}

/// The search's moves and scores, on stderr.
fn report_moves(found: &task_hmm::Arrangement, from: &str, name: &str) {
    eprintln!("log-likelihood of the data under {from}: {:.6}", found.log_likelihoods[0]);
    for (m, ll) in found.moves.iter().zip(&found.log_likelihoods[1..]) {
        eprintln!("move {m}: log-likelihood {ll:.6}");
    }
    eprintln!(
        "{} moves, {} trees scored; `{name}` allows {} trajectories",
        found.moves.len(),
        found.evaluated,
        found.task.trajectory_count()
    );
}

/// The predictor of the leaves file on `task`.
pub fn predictor(model: &Path, task_path: &Path, pooling: &str) -> anyhow::Result<Predictor> {
    let leaves = load_leaves(model)?;
    let task = load_task(task_path)?;
    let m = model_on(&leaves, &task, model, task_path)?;
    let Some(b) = &leaves.behaviours else {
        return Err(input_error(
            &display(model),
            None,
            "the leaves have no behaviours yet: run `supportive label` on labeled demos first",
        ));
    };
    let pooling = match pooling {
        "auto" => Pooling::Auto,
        "per-leaf" => Pooling::PerLeaf,
        "per-state" => Pooling::PerState,
        v => return Err(input_error("--pooling", None, format!("`{v}` is not auto, per-leaf or per-state"))),
    };
    let p = Predictor::new(m, b, pooling).map_err(|e| input_error(&display(task_path), None, e.to_string()))?;
    eprintln!(
        "task `{}`: {} hidden states, behaviours {}",
        task.name(),
        p.model().hmm().n_states(),
        if p.pooling() == Pooling::PerState { "per state" } else { "per leaf" }
    );
    Ok(p)
}
