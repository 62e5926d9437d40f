//! Task models, simulation, the Bayes floor and the task-structured HMM.

use std::ffi::CString;
use std::sync::Arc;

use hmm_core::{Par, Recording, Sequence};
use labels::{BayesFloor as Floor, Fallback};
use numpy::{PyArray1, PyArray2};
use obsgen::{Duration, ObsConfig, Signatures};
use pyo3::exceptions::{PyUserWarning, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use task_hmm::{
    Behaviours, Durations, LeafModel, Pooling, Predictor, SignatureKind, StatePrior, TaskFitConfig, TaskHmm as Inner,
};

use crate::convert::{self, err, value_error};

/// `$body` with `$x` bound to the frames of either kind (a slice of
/// `Sequence`s or of `Recording`s), the GIL released.
macro_rules! with_frames {
    ($py:expr, $frames:expr, |$x:ident| $body:expr) => {
        match $frames {
            TaskFrames::Binary($x) => $py.detach(|| $body),
            TaskFrames::Values($x) => $py.detach(|| $body),
        }
    };
}

/// A hierarchical task model (`docs/FORMATS.md`).
#[pyclass(module = "supportive", name = "Task", frozen)]
#[derive(Debug, Clone)]
pub struct Task {
    pub(crate) inner: Arc<htm::Task>,
}

fn load_task(path: &str) -> PyResult<htm::Task> {
    let text = convert::read_file(path)?;
    htm::load(&text, path, |inc, from| {
        let p = std::path::Path::new(from).parent().unwrap_or(std::path::Path::new("")).join(inc);
        std::fs::read_to_string(&p).map(|t| (t, p.display().to_string())).map_err(|e| htm::HtmError::Parse {
            loc: htm::Loc { origin: from.to_owned(), line: 1, col: 1 },
            message: format!("cannot read included file {}: {e}", p.display()),
        })
    })
    .map_err(err)
}

#[pymethods]
impl Task {
    /// Loads a task file and its includes; errors name the file, line and column.
    #[staticmethod]
    fn load(path: std::path::PathBuf) -> PyResult<Self> {
        let path = &*path.to_string_lossy();
        Ok(Self { inner: Arc::new(load_task(path)?) })
    }

    /// A task from the text of one file (without includes).
    #[staticmethod]
    #[pyo3(signature = (text, origin="<string>"))]
    fn from_toml(text: &str, origin: &str) -> PyResult<Self> {
        Ok(Self { inner: Arc::new(htm::Task::from_toml(text, origin).map_err(err)?) })
    }

    /// A task induced from trajectories of leaf names (`htm::induce`:
    /// Sequential, Parallel and Alternative cuts, alternative weights from
    /// counts; exact when the trajectories show every order the tree allows
    /// between siblings). With `path`, its task file is also written there.
    /// `noise`: the fraction of trajectories taken to be deviations (what
    /// fewer show is left out; `htm::induce_with`).
    #[staticmethod]
    #[pyo3(signature = (trajectories, name="induced", path=None, noise=0.0))]
    fn induce_sequences(
        trajectories: Vec<Vec<String>>,
        name: &str,
        path: Option<std::path::PathBuf>,
        noise: f64,
    ) -> PyResult<Self> {
        let got = htm::induce_with(name, &trajectories, noise).map_err(err)?;
        if let Some(p) = path {
            convert::write_file(&p.to_string_lossy(), &got.toml)?;
        }
        Ok(Self { inner: Arc::new(got.task) })
    }

    /// The task (leaves and tree) learned from unlabeled frames alone, given
    /// how many leaves a trajectory has (`task_hmm::induce_task`): a fit on
    /// every order of `leaf_1` ... `leaf_n`, then rounds of the tree built
    /// up over the leaves just learned and a fit on it, while the
    /// likelihood rises. Returns `(task, model)`: the tree found (Sequential
    /// and Parallel nodes) and the strict `TaskHMM` fitted on it (no behaviours:
    /// `label` them from demos). `n_leaves`: a count, or a pair `(lo, hi)`
    /// of counts to choose from by the Bayesian information criterion
    /// (`task_hmm::induce_leaf_count`: from `lo` up, stopping once two
    /// counts in a row score below the best). `random_state`, `n_restarts`,
    /// `n_iter` and `emission` as for `TaskHMM.fit`.
    #[staticmethod]
    #[pyo3(signature = (X, lengths=None, *, n_leaves, name="induced", n_restarts=4, random_state=0, n_iter=200, emission="bernoulli", max_rounds=6, n_jobs=1))]
    #[allow(non_snake_case, clippy::too_many_arguments)]
    fn induce(
        X: &Bound<'_, PyAny>,
        lengths: Option<&Bound<'_, PyAny>>,
        n_leaves: &Bound<'_, PyAny>,
        name: &str,
        n_restarts: usize,
        random_state: u64,
        n_iter: usize,
        emission: &str,
        max_rounds: usize,
        n_jobs: i64,
    ) -> PyResult<(Self, TaskHMM)> {
        let kind = signature_kind(emission)?;
        let frames = TaskFrames::of(X, lengths, kind != SignatureKind::Bernoulli)?;
        let cfg = TaskFitConfig::strict()
            .with_signature_blocks(signature_blocks(emission, frames.n_features())?)
            .with_restarts(n_restarts.max(1))
            .with_seed(random_state)
            .with_max_iterations(n_iter)
            .with_parallelism(if n_jobs == 1 { Par::Seq } else { Par::rayon(n_jobs.max(0) as usize) });
        let (lo, hi) = match n_leaves.extract::<usize>() {
            Ok(n) => (n, n),
            Err(_) => n_leaves.extract::<(usize, usize)>().map_err(|_| {
                PyValueError::new_err("n_leaves must be a count of leaves or a pair (lo, hi) of counts")
            })?,
        };
        let got = if lo == hi {
            with_frames!(X.py(), &frames, |x| task_hmm::induce_task(lo, name, x, &cfg, max_rounds))
        } else {
            with_frames!(X.py(), &frames, |x| task_hmm::induce_leaf_count(lo..=hi, name, x, &cfg, max_rounds)
                .map(|c| c.chosen))
        }
        .map_err(err)?;
        Ok((Self { inner: Arc::new(got.task) }, TaskHMM { model: Arc::new(got.fit.model), behaviours: None }))
    }

    /// The task's name.
    #[getter]
    fn name(&self) -> String {
        self.inner.name().to_owned()
    }

    /// Leaf names, in the tree's depth-first order.
    #[getter]
    fn leaves(&self) -> Vec<String> {
        self.inner.leaves().iter().map(|l| l.name.clone()).collect()
    }

    /// Every behaviour named by a leaf or a rule, sorted (the label columns of `simulate`).
    #[getter]
    fn behaviours(&self) -> Vec<String> {
        self.inner.behaviours()
    }

    /// The exact number of trajectories (a Python int of any size).
    #[getter]
    fn trajectory_count<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        py.import("builtins")?.getattr("int")?.call1((self.inner.trajectory_count().to_string(),))
    }

    /// The probability of a trajectory (leaf names); 0 when the task cannot produce it.
    fn probability(&self, leaves: Vec<String>) -> PyResult<f64> {
        self.inner.probability_of_names(&leaves).map_err(err)
    }

    /// A trajectory drawn from the task (leaf names).
    #[pyo3(signature = (random_state=None))]
    fn sample(&self, py: Python<'_>, random_state: Option<u64>) -> PyResult<Vec<String>> {
        let seed = convert::seed(py, random_state)?;
        let ids = self.inner.sample(&mut obsgen::seed::rng(seed));
        Ok(ids.iter().map(|&l| self.inner.leaves()[l].name.clone()).collect())
    }

    /// Exchanges of interchangeable leaves (pairs of names swapped together).
    #[getter]
    fn symmetries(&self) -> Vec<Vec<(String, String)>> {
        let l = self.inner.leaves();
        self.inner
            .symmetries()
            .into_iter()
            .map(|g| g.into_iter().map(|(a, b)| (l[a].name.clone(), l[b].name.clone())).collect())
            .collect()
    }

    fn __repr__(&self) -> String {
        format!("Task({:?}, {} leaves)", self.inner.name(), self.inner.n_leaves())
    }

    fn __str__(&self) -> String {
        self.inner.to_string()
    }
}

fn duration(frames: &Bound<'_, PyAny>) -> PyResult<Duration> {
    let d = if let Ok(n) = frames.extract::<usize>() {
        Duration::Fixed(n)
    } else if let Ok((min, max)) = frames.extract::<(usize, usize)>() {
        Duration::Uniform { min, max }
    } else {
        return Err(value_error("frames must be a number of frames or a (min, max) pair"));
    };
    d.validate().map_err(|e| value_error(format!("frames: {e}")))?;
    Ok(d)
}

/// The signature of every leaf that `simulate` and `supportive simulate`
/// draw from `seed` (`{leaf: array of n_features probabilities}`).
#[pyfunction]
#[pyo3(signature = (task, features=5, seed=0))]
pub fn signatures<'py>(py: Python<'py>, task: &Task, features: usize, seed: u64) -> PyResult<Bound<'py, PyDict>> {
    let sigs = draw_signatures(task, features, seed)?;
    let out = PyDict::new(py);
    for (name, s) in sigs.iter() {
        out.set_item(name, PyArray1::from_vec(py, s.to_vec()))?;
    }
    Ok(out)
}

/// `deviations`: `None`, a total rate per step shared by the five kinds, or
/// `{kind: rate}`.
fn deviations(obj: Option<&Bound<'_, PyAny>>) -> PyResult<obsgen::Deviations> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else { return Ok(obsgen::Deviations::NONE) };
    let d = if let Ok(r) = obj.extract::<f64>() {
        obsgen::Deviations::uniform(r)
    } else if let Ok(map) = obj.cast::<PyDict>() {
        let mut d = obsgen::Deviations::NONE;
        for (k, v) in map.iter() {
            let name: String = k.extract().map_err(|_| value_error("deviations: the kinds must be strings"))?;
            let kind = obsgen::DeviationKind::from_name(&name).ok_or_else(|| {
                value_error(format!(
                    "deviations: `{name}` is not a kind of deviation (pause, repeat, skip, foreign, swap)"
                ))
            })?;
            let r: f64 =
                v.extract().map_err(|_| value_error(format!("deviations: the rate of `{name}` is not a number")))?;
            d.set(kind, r);
        }
        d
    } else {
        return Err(value_error("deviations must be None, a rate per step, or {kind: rate}"));
    };
    d.validate().map_err(|e| value_error(e.to_string()))?;
    Ok(d)
}

fn draw_signatures(task: &Task, features: usize, seed: u64) -> PyResult<Signatures> {
    Signatures::for_task(&task.inner, features, &mut obsgen::seed::rng(obsgen::seed::derive(seed, &[0]))).map_err(err)
}

/// `(X, lengths, Y)`: `n` trajectories of `task` simulated as `supportive
/// simulate` does (the same seed gives the same data): frames `X`
/// (`n_frames x features`, uint8), `lengths`, and one label column per
/// behaviour of `task.behaviours` in `Y`. `frames` is a number of frames
/// per leaf or a `(min, max)` pair (uniform). With `signatures` (`{leaf:
/// probabilities}`), those instead of the ones `seed` draws: fresh data of
/// the same leaves. `deviations`: people who deviate from the task (a rate
/// per step shared by the five kinds, or `{kind: rate}`). With `truth`, a
/// fourth array: what each frame shows (`"start"`, `"step"`, `"swap"`,
/// `"repeat"`, `"pause"`, `"foreign"`). With `steps`, one more: the leaf
/// step whose labels each frame carries (its index in the trajectory's
/// executed steps; -1 for the start row, pauses and foreign actions), for
/// errors counted per leaf step (`per_step_weights`). `observation`:
/// `"binary"` (the paper's), `"gaussian:SD"` (each leaf's signature plus
/// normal noise), `"poisson:C"`, `"categorical:S:A"`, or blocks of
/// consecutive features of these families (`"binary*2,gaussian:0.5*3"`, the
/// counts adding up to `features`); `dropout`: features lost, a rate or a
/// `(rate, persistence)` pair (obsgen's `sensor` module). With either, `X`
/// is float64 with NaN for the lost values.
#[pyfunction]
#[pyo3(signature = (task, n, features=5, seed=0, frames=None, start_row=true, signatures=None, deviations=None, truth=false, steps=false, observation="binary", dropout=None))]
#[allow(clippy::type_complexity, clippy::too_many_arguments)]
pub fn simulate<'py>(
    py: Python<'py>,
    task: &Task,
    n: usize,
    features: usize,
    seed: u64,
    frames: Option<&Bound<'py, PyAny>>,
    start_row: bool,
    signatures: Option<&Bound<'py, PyDict>>,
    deviations: Option<&Bound<'py, PyAny>>,
    truth: bool,
    steps: bool,
    observation: &str,
    dropout: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, pyo3::types::PyTuple>> {
    let d = frames.map_or(Ok(Duration::Fixed(1)), duration)?;
    let dev = self::deviations(deviations)?;
    let family: obsgen::Features = observation.parse().map_err(err)?;
    let lost = match dropout.filter(|v| !v.is_none()) {
        None => obsgen::Dropout::NONE,
        Some(v) => {
            let text = if let Ok((r, p)) = v.extract::<(f64, f64)>() {
                format!("{r}:{p}")
            } else if let Ok(r) = v.extract::<f64>() {
                r.to_string()
            } else {
                return Err(value_error("dropout must be a rate or a (rate, persistence) pair"));
            };
            text.parse().map_err(err)?
        }
    };
    let sigs = match signatures {
        None => draw_signatures(task, features, seed)?,
        Some(given) => {
            let mut s = draw_signatures(task, features, seed)?;
            for l in task.inner.leaves() {
                let v = given
                    .get_item(&l.name)?
                    .ok_or_else(|| value_error(format!("no signature for leaf `{}`", l.name)))?;
                s.insert(&l.name, convert::float_values(&v, &format!("signature of `{}`", l.name), 1)?.0)
                    .map_err(err)?;
            }
            s
        }
    };
    let cfg = ObsConfig::new(features)
        .with_duration(d)
        .with_start_row(start_row)
        .with_deviations(dev)
        .with_features(family)
        .with_dropout(lost);
    let t = task.inner.clone();
    let data =
        py.detach(|| obsgen::simulate_many(&t, &sigs, &cfg, n, obsgen::seed::derive(seed, &[1]))).map_err(err)?;
    let names = task.inner.behaviours();
    let (mut x, mut xv, mut y, mut lens) = (Vec::new(), Vec::new(), Vec::new(), Vec::with_capacity(n));
    for tr in &data {
        if cfg.is_binary() {
            x.extend_from_slice(&tr.frames);
        } else {
            xv.extend_from_slice(&tr.values);
        }
        for row in tr.labels(&task.inner, &names) {
            y.extend(row.iter().map(|&b| u8::from(b)));
        }
        lens.push(tr.n_frames() as i64);
    }
    let rows: usize = data.iter().map(obsgen::Trajectory::n_frames).sum();
    let x = if cfg.is_binary() {
        let x = numpy::ndarray::Array2::from_shape_vec((rows, features), x).expect("rows x features");
        numpy::IntoPyArray::into_pyarray(x, py).into_any()
    } else {
        let x = numpy::ndarray::Array2::from_shape_vec((rows, features), xv).expect("rows x features");
        numpy::IntoPyArray::into_pyarray(x, py).into_any()
    };
    let y = numpy::ndarray::Array2::from_shape_vec((rows, names.len()), y).expect("rows x behaviours");
    let mut items: Vec<Bound<'py, PyAny>> =
        vec![x, PyArray1::from_vec(py, lens).into_any(), numpy::IntoPyArray::into_pyarray(y, py).into_any()];
    if truth {
        let kinds: Vec<&str> = data.iter().flat_map(|t| t.frame_kind.iter().map(|k| k.name())).collect();
        items.push(py.import("numpy")?.call_method1("array", (kinds,))?);
    }
    if steps {
        let at: Vec<i64> = data.iter().flat_map(|t| t.frame_step.iter().map(|s| s.map_or(-1, |k| k as i64))).collect();
        items.push(PyArray1::from_vec(py, at).into_any());
    }
    pyo3::types::PyTuple::new(py, items)
}

/// Whether `X` holds a NaN (a lost value).
#[allow(non_snake_case)]
fn has_nan(X: &Bound<'_, PyAny>) -> PyResult<bool> {
    let np = X.py().import("numpy")?;
    np.call_method1("isnan", (np.call_method1("asarray", (X, "float64"))?,))?.call_method0("any")?.extract()
}

/// The frames a task-structured model or the floor reads: the 0/1
/// sequences of binary features with nothing lost (the paper's, validated
/// as 0/1), or recordings of values with NaN lost (`real`: Gaussian
/// features, or lost values).
enum TaskFrames {
    Binary(Vec<Sequence>),
    Values(Vec<Recording>),
}

impl TaskFrames {
    #[allow(non_snake_case)]
    fn of(X: &Bound<'_, PyAny>, lengths: Option<&Bound<'_, PyAny>>, real: bool) -> PyResult<Self> {
        if real || has_nan(X)? {
            Ok(Self::Values(crate::families::recordings(X, lengths)?))
        } else {
            Ok(Self::Binary(convert::sequences(X, lengths)?.0))
        }
    }

    fn lengths(&self) -> Vec<usize> {
        match self {
            Self::Binary(s) => s.iter().map(Sequence::len).collect(),
            Self::Values(r) => r.iter().map(Recording::len).collect(),
        }
    }

    /// Features per frame (0 without frames).
    fn n_features(&self) -> usize {
        match self {
            Self::Binary(s) => s.first().map_or(0, Sequence::n_features),
            Self::Values(r) => r.first().map_or(0, Recording::n_features),
        }
    }
}

/// Prediction rows aligned with `X` (`rows_of`): `predict` on 0/1
/// sequences, `predict_rec` on recordings, as the frames are.
fn task_rows<'py, E: std::fmt::Display + Send>(
    py: Python<'py>,
    frames: &TaskFrames,
    u_n: usize,
    shift: usize,
    predict: impl Fn(&Sequence) -> Result<Vec<Vec<f64>>, E> + Sync,
    predict_rec: impl Fn(&Recording) -> Result<Vec<Vec<f64>>, E> + Sync,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    match frames {
        TaskFrames::Binary(s) => crate::labels::rows_of(py, s, Sequence::len, u_n, shift, predict),
        TaskFrames::Values(r) => crate::labels::rows_of(py, r, Recording::len, u_n, shift, predict_rec),
    }
}

/// `emission` of [`TaskHMM::fit`]: one family, or [`SignatureKind::Mixed`]
/// for blocks (`FAMILY*N` joined by commas).
fn signature_kind(emission: &str) -> PyResult<SignatureKind> {
    if emission.contains(',') || emission.contains('*') {
        return Ok(SignatureKind::Mixed);
    }
    emission.parse().map_err(|e: String| value_error(format!("emission: {e}")))
}

/// The blocks of `emission` for frames of `f` features: `[(kind, f)]` for
/// one family; blocks `FAMILY*N` joined by commas, one of which may leave
/// out its count and take the features left.
fn signature_blocks(emission: &str, f: usize) -> PyResult<Vec<(SignatureKind, usize)>> {
    let kind = signature_kind(emission)?;
    if kind != SignatureKind::Mixed {
        return Ok(vec![(kind, f)]);
    }
    let mut blocks = Vec::new();
    for b in emission.split(',') {
        let (name, n) = match b.trim().rsplit_once('*') {
            Some((name, n)) => {
                let n = n.trim().parse::<usize>().ok().filter(|&n| n > 0);
                (
                    name,
                    Some(n.ok_or_else(|| value_error(format!("emission: `{b}`: a count of features is 1 or more")))?),
                )
            }
            None => (b, None),
        };
        let kind: SignatureKind = name.parse().map_err(|e: String| value_error(format!("emission: {e}")))?;
        blocks.push((kind, n));
    }
    let fixed: usize = blocks.iter().filter_map(|b| b.1).sum();
    let open = blocks.iter().filter(|b| b.1.is_none()).count();
    if open > 1 || fixed > f || (open == 0 && fixed != f) || (open == 1 && fixed == f) {
        return Err(value_error(format!(
            "emission: the blocks `{emission}` take {fixed} features{}, X has {f} (at most one block may leave out its count)",
            if open > 0 { " and more" } else { "" }
        )));
    }
    Ok(blocks.into_iter().map(|(k, n)| (k, n.unwrap_or(f - fixed))).collect())
}

/// The Bayes floor: the exact predictor that knows the task and the true
/// signatures (and durations).
#[pyclass(module = "supportive", name = "BayesFloor", frozen)]
#[derive(Debug)]
pub struct BayesFloor {
    inner: Arc<Floor>,
    n_behaviours: usize,
    /// 0/1 features (the paper's); otherwise every `X` is read as real values.
    binary: bool,
}

impl BayesFloor {
    /// The rows of `predict(s)` (0/1 sequences) or `predict_rec(r)` (real
    /// values, NaN lost: for Gaussian features, or binary ones with NaN).
    #[allow(non_snake_case)]
    fn aligned<'py>(
        &self,
        X: &Bound<'py, PyAny>,
        lengths: Option<&Bound<'py, PyAny>>,
        shift: usize,
        predict: impl Fn(&hmm_core::Sequence) -> Result<Vec<Vec<f64>>, labels::LabelError> + Sync,
        predict_rec: impl Fn(&hmm_core::Recording) -> Result<Vec<Vec<f64>>, labels::LabelError> + Sync,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let frames = TaskFrames::of(X, lengths, !self.binary)?;
        task_rows(X.py(), &frames, self.n_behaviours, shift, predict, predict_rec)
    }
}

#[pymethods]
impl BayesFloor {
    /// The floor of `task` with `signatures` (`{leaf: probabilities}`, as
    /// `supportive.signatures` gives), predicting `behaviours` (default:
    /// the task's), for data observed with `frames` per leaf and a start row,
    /// of people who deviate at the true `deviations`, features seen as
    /// `observation` (all as `simulate` takes them). NaN in `X` (lost
    /// features) is marginalised.
    #[new]
    #[pyo3(signature = (task, signatures, behaviours=None, frames=None, start_row=true, deviations=None, observation="binary"))]
    fn new(
        task: &Task,
        signatures: &Bound<'_, PyDict>,
        behaviours: Option<Vec<String>>,
        frames: Option<&Bound<'_, PyAny>>,
        start_row: bool,
        deviations: Option<&Bound<'_, PyAny>>,
        observation: &str,
    ) -> PyResult<Self> {
        let family: obsgen::Features = observation.parse().map_err(err)?;
        let mut per_leaf = Vec::new();
        for l in task.inner.leaves() {
            let s = signatures
                .get_item(&l.name)?
                .ok_or_else(|| value_error(format!("no signature for leaf `{}`", l.name)))?;
            per_leaf.push(convert::float_values(&s, &format!("signature of `{}`", l.name), 1)?.0);
        }
        let f = per_leaf.first().map_or(0, Vec::len);
        let d = frames.map_or(Ok(Duration::Fixed(1)), duration)?;
        let names = behaviours.unwrap_or_else(|| task.inner.behaviours());
        let refs: Vec<&[f64]> = per_leaf.iter().map(Vec::as_slice).collect();
        let obs = ObsConfig::new(f)
            .with_duration(d)
            .with_start_row(start_row)
            .with_deviations(self::deviations(deviations)?)
            .with_features(family);
        let inner = Floor::new(&task.inner, &refs, &names, &obs).map_err(err)?;
        Ok(Self { inner: Arc::new(inner), n_behaviours: names.len(), binary: obs.features.is_binary() })
    }

    /// `P(behaviour due at one of frames t + 1 ..= t + horizon | frames up
    /// to t)`, aligned with `X` (NaN in the last row of each sequence).
    #[pyo3(signature = (X, lengths=None, horizon=1))]
    #[allow(non_snake_case)]
    fn predict_within<'py>(
        &self,
        X: &Bound<'py, PyAny>,
        lengths: Option<&Bound<'py, PyAny>>,
        horizon: usize,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let fl = &self.inner;
        let h = fl.horizon(horizon);
        self.aligned(X, lengths, 0, |s| fl.predict_within(s, &h), |r| fl.predict_within_recording(r, &h))
    }

    /// `P(behaviour at frame t | frames up to t - delay)`, aligned with `X`
    /// (NaN in the first `delay` rows of each sequence).
    #[pyo3(signature = (X, lengths=None, delay=1))]
    #[allow(non_snake_case)]
    fn predict_proba<'py>(
        &self,
        X: &Bound<'py, PyAny>,
        lengths: Option<&Bound<'py, PyAny>>,
        delay: usize,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let fl = &self.inner;
        self.aligned(X, lengths, delay, |s| fl.predict(s, delay), |r| fl.predict_recording(r, delay))
    }
}

/// The task-structured HMM: states from a task, one signature and duration
/// learned per leaf; behaviours per leaf and per state; the same leaves on
/// any other arrangement of them (`on`).
#[pyclass(module = "supportive", name = "TaskHMM", frozen)]
#[derive(Debug, Clone)]
pub struct TaskHMM {
    model: Arc<Inner>,
    behaviours: Option<Arc<Behaviours>>,
}

/// `duration_states` of [`TaskHMM::fit`]: a number of duration states, or
/// a setting in words (`"auto"`, `"phases:P"`).
#[derive(Debug, FromPyObject)]
pub enum DurationsArg {
    /// Duration states per leaf (0: one frame per leaf).
    States(usize),
    /// `Durations`' text form.
    Text(String),
}

fn warn(py: Python<'_>, msg: &str) -> PyResult<()> {
    let msg = CString::new(msg).map_err(err)?;
    PyErr::warn(py, &py.get_type::<PyUserWarning>(), &msg, 1)
}

#[pymethods]
impl TaskHMM {
    /// Fits the model of `task` to unlabeled frames by EM (transitions from
    /// the tree; signatures, and durations with `duration_states`, learned).
    /// `deviations` (default true): the robust model, with deviation
    /// states; false: the strict one. `ending` (with `deviations=True`):
    /// "task" (the default: every recording holds one whole task, as
    /// simulated ones do; EM fits them as such and learns each kind's rate
    /// near the truth) or "open" (a recording may stop before the task is
    /// over or go on after it).
    #[staticmethod]
    #[pyo3(signature = (task, X, lengths=None, start_row=true, duration_states=None, n_restarts=4, random_state=0, n_iter=200, tol=1e-7, emission_floor=1e-3, n_jobs=1, deviations=true, emission="bernoulli", ending="task"))]
    #[allow(non_snake_case, clippy::too_many_arguments)]
    fn fit(
        task: &Task,
        X: &Bound<'_, PyAny>,
        lengths: Option<&Bound<'_, PyAny>>,
        start_row: bool,
        duration_states: Option<DurationsArg>,
        n_restarts: usize,
        random_state: u64,
        n_iter: usize,
        tol: f64,
        emission_floor: f64,
        n_jobs: i64,
        deviations: bool,
        emission: &str,
        ending: &str,
    ) -> PyResult<Self> {
        let ending = ending_of(ending)?;
        if !(0.0..0.5).contains(&emission_floor) {
            return Err(value_error(format!("emission_floor = {emission_floor} must be in [0, 0.5)")));
        }
        let kind = signature_kind(emission)?;
        let frames = TaskFrames::of(X, lengths, kind != SignatureKind::Bernoulli)?;
        let cfg = TaskFitConfig::new()
            .with_signature_blocks(signature_blocks(emission, frames.n_features())?)
            .with_start_row(start_row)
            .with_durations(match duration_states {
                None => Durations::Auto,
                Some(DurationsArg::States(states)) => Durations::states(states),
                Some(DurationsArg::Text(t)) => {
                    t.parse().map_err(|e: String| value_error(format!("duration_states: {e}")))?
                }
            })
            .with_restarts(n_restarts.max(1))
            .with_seed(random_state)
            .with_max_iterations(n_iter)
            .with_tolerance(tol)
            .with_emission_floor(emission_floor)
            .with_deviations(deviations)
            .with_ending(ending)
            .with_parallelism(if n_jobs == 1 { Par::Seq } else { Par::rayon(n_jobs.max(0) as usize) });
        let t = task.inner.clone();
        let r = with_frames!(X.py(), &frames, |x| task_hmm::fit(&t, x, &cfg)).map_err(err)?;
        Ok(Self { model: Arc::new(r.model), behaviours: None })
    }

    /// Adapts a robust model (fitted with `deviations=True`) to another
    /// person doing the same task: its deviation rates, pause signature
    /// and durations re-fitted by EM on their unlabeled frames, from its
    /// own values; every leaf's signature is kept, and so are the
    /// behaviours (call `label` again to re-estimate them from demos).
    /// `task` is the model's own task. A few dozen trajectories suffice.
    #[pyo3(signature = (task, X, lengths=None, n_iter=100, tol=1e-7, emission_floor=1e-3, n_jobs=1))]
    #[allow(non_snake_case, clippy::too_many_arguments)]
    fn adapt(
        &self,
        task: &Task,
        X: &Bound<'_, PyAny>,
        lengths: Option<&Bound<'_, PyAny>>,
        n_iter: usize,
        tol: f64,
        emission_floor: f64,
        n_jobs: i64,
    ) -> PyResult<Self> {
        if !(0.0..0.5).contains(&emission_floor) {
            return Err(value_error(format!("emission_floor = {emission_floor} must be in [0, 0.5)")));
        }
        let frames = self.frames(X, lengths)?;
        let cfg = TaskFitConfig::new()
            .with_max_iterations(n_iter)
            .with_tolerance(tol)
            .with_emission_floor(emission_floor)
            .with_parallelism(if n_jobs == 1 { Par::Seq } else { Par::rayon(n_jobs.max(0) as usize) });
        let (t, m) = (task.inner.clone(), self.model.clone());
        let r = with_frames!(X.py(), &frames, |x| m.adapt_deviations(&t, x, &cfg)).map_err(err)?;
        Ok(Self { model: Arc::new(r.model), behaviours: self.behaviours.clone() })
    }

    /// Estimates the behaviours from labeled demos of this model's task;
    /// returns a new model with them. `state_prior`: pseudo-visits of each
    /// state at its leaf's estimate (`None`: estimated from the demos).
    #[pyo3(signature = (X, lengths, Y, behaviours, state_prior=None))]
    #[allow(non_snake_case)]
    fn label(
        &self,
        X: &Bound<'_, PyAny>,
        lengths: Option<&Bound<'_, PyAny>>,
        Y: &Bound<'_, PyAny>,
        behaviours: Vec<String>,
        state_prior: Option<f64>,
    ) -> PyResult<Self> {
        let frames = self.frames(X, lengths)?;
        let labels = convert::label_rows_by_length(Y, &frames.lengths(), behaviours.len())?;
        let prior = state_prior.map_or(StatePrior::Estimated, StatePrior::Visits);
        let m = &self.model;
        let b = with_frames!(X.py(), &frames, |x| {
            let demos: Vec<_> = x.iter().zip(&labels).map(|(s, l)| (s, l.as_slice())).collect();
            Behaviours::estimate(m, behaviours, &demos, Fallback::Marginal, prior)
        })
        .map_err(err)?;
        Ok(Self { model: self.model.clone(), behaviours: Some(Arc::new(b)) })
    }

    /// The task a new arrangement of these leaves follows, from unlabeled
    /// frames of people doing it (transfer without its task file): the tree
    /// of `start` rearranged one move at a time (a Sequential node's
    /// children reordered or made Parallel, a Parallel node made
    /// Sequential) while the frames grow more probable; `on(task)` then
    /// lays the leaves out on it. Returns `(task, moves)`.
    #[pyo3(signature = (start, X, lengths=None, name="rearranged", max_moves=20))]
    #[allow(non_snake_case)]
    fn rearrange(
        &self,
        start: &Task,
        X: &Bound<'_, PyAny>,
        lengths: Option<&Bound<'_, PyAny>>,
        name: &str,
        max_moves: usize,
    ) -> PyResult<(Task, Vec<String>)> {
        let frames = self.frames(X, lengths)?;
        let (leaves, t) = (self.model.leaves(), start.inner.clone());
        let found = with_frames!(X.py(), &frames, |x| task_hmm::rearrange(leaves, &t, name, x, max_moves, Par::Seq))
            .map_err(err)?;
        Ok((Task { inner: Arc::new(found.task) }, found.moves))
    }

    /// The task a new arrangement of these leaves follows, from unlabeled
    /// frames of people doing it, with no tree to start from: built up from
    /// every order of the leaves, two children of a Parallel node made one
    /// block at a time, then the order of the blocks, while the frames grow
    /// more probable (`task_hmm::induce_tree`; Sequential and Parallel
    /// nodes); `on(task)` then lays the leaves out on it. Returns
    /// `(task, moves)`.
    #[pyo3(signature = (X, lengths=None, name="induced", max_moves=40))]
    #[allow(non_snake_case)]
    fn induce_tree(
        &self,
        X: &Bound<'_, PyAny>,
        lengths: Option<&Bound<'_, PyAny>>,
        name: &str,
        max_moves: usize,
    ) -> PyResult<(Task, Vec<String>)> {
        let frames = self.frames(X, lengths)?;
        let leaves = self.model.leaves();
        let found = with_frames!(X.py(), &frames, |x| task_hmm::induce_tree(leaves, name, x, max_moves, Par::Seq))
            .map_err(err)?;
        Ok((Task { inner: Arc::new(found.task) }, found.moves))
    }

    /// The same learned leaves (and behaviours) on another task built from
    /// them: transfer, no data used. Warns when the task tells apart leaves
    /// that the training task made interchangeable.
    fn on(&self, py: Python<'_>, task: &Task) -> PyResult<Self> {
        for w in self.model.leaves().transfer_warnings(&task.inner) {
            warn(py, &w.to_string())?;
        }
        let m = self.model.on(&task.inner).map_err(err)?;
        Ok(Self { model: Arc::new(m), behaviours: self.behaviours.clone() })
    }

    /// The task the model is laid out on.
    #[getter]
    fn task(&self) -> String {
        self.model.task().to_owned()
    }

    /// Hidden states of the HMM.
    #[getter]
    fn n_states(&self) -> usize {
        self.model.hmm().n_states()
    }

    /// `{leaf: signature}`.
    #[getter]
    fn signatures<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let out = PyDict::new(py);
        for (n, p) in self.model.leaves().leaves() {
            out.set_item(n, PyArray1::from_vec(py, p.signature.clone()))?;
        }
        Ok(out)
    }

    /// What the signatures are: `"bernoulli"` (P(feature = 1)),
    /// `"gaussian"` (the features' means, with `variances`),
    /// `"categorical"` (each feature's distribution over its symbols, one
    /// after the other, with `symbols`), `"poisson"` (each feature's
    /// rate) or `"mixed"` (blocks of these, `blocks`: every feature's
    /// entries one after the other).
    #[getter]
    fn emission(&self) -> &'static str {
        self.model.leaves().signature_kind().name()
    }

    /// Each categorical feature's number of symbols (`None` without
    /// categorical features).
    #[getter]
    fn symbols(&self) -> Option<Vec<usize>> {
        self.model.leaves().symbols().map(<[usize]>::to_vec)
    }

    /// `[(family, features)]` of mixed signatures, in feature order
    /// (`None` for one family).
    #[getter]
    fn blocks(&self) -> Option<Vec<(&'static str, usize)>> {
        self.model.leaves().blocks().map(|b| b.iter().map(|&(k, n)| (k.name(), n)).collect())
    }

    /// `{leaf: variances}` of the Gaussian features (`None` without any).
    #[getter]
    fn variances<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(v) = self.model.leaves().variances() else { return Ok(None) };
        let out = PyDict::new(py);
        for (n, x) in &v.leaves {
            out.set_item(n, PyArray1::from_vec(py, x.clone()))?;
        }
        Ok(Some(out))
    }

    /// `{leaf: stay}`: the probability of another frame after each frame
    /// count (`duration_kind` "counts"), or of each phase going on
    /// ("phases").
    #[getter]
    fn durations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let out = PyDict::new(py);
        for (n, p) in self.model.leaves().leaves() {
            out.set_item(n, PyArray1::from_vec(py, p.stay.clone()))?;
        }
        Ok(out)
    }

    /// What `durations` describes: `"counts"` or `"phases"`.
    #[getter]
    fn duration_kind(&self) -> &'static str {
        self.model.leaves().duration_kind().name()
    }

    /// `{leaf: mean frames}` of the learned durations.
    #[getter]
    fn mean_frames<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let out = PyDict::new(py);
        let kind = self.model.leaves().duration_kind();
        for (n, p) in self.model.leaves().leaves() {
            out.set_item(n, p.mean_frames(kind))?;
        }
        Ok(out)
    }

    /// The learned deviation rates per step, `{"pause": r, "repeat": r,
    /// "skip": r, "foreign": r, "swap": r}` as `simulate` takes them (`None`
    /// for the strict model, fitted with `deviations=False`).
    #[getter]
    fn deviations<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(d) = self.model.leaves().deviations() else { return Ok(None) };
        let out = PyDict::new(py);
        for (name, r) in ["pause", "repeat", "skip", "foreign", "swap"].into_iter().zip(d.per_step()) {
            out.set_item(name, r)?;
        }
        Ok(Some(out))
    }

    /// Behaviour names, once labeled.
    #[getter]
    fn behaviours(&self) -> Option<Vec<String>> {
        self.behaviours.as_ref().map(|b| b.names().to_vec())
    }

    /// Total log-likelihood of the sequences.
    #[pyo3(signature = (X, lengths=None))]
    #[allow(non_snake_case)]
    fn score(&self, X: &Bound<'_, PyAny>, lengths: Option<&Bound<'_, PyAny>>) -> PyResult<f64> {
        let frames = self.frames(X, lengths)?;
        let m = self.model.clone();
        Ok(with_frames!(X.py(), &frames, |x| m.log_likelihoods(x, Par::Seq)).map_err(err)?.iter().sum())
    }

    /// The most probable leaf of every frame (`None` for the start row, a
    /// pause, a foreign action, after the task), by Viterbi. With
    /// `kinds=True`, `(kind, leaf, skipped)` per frame instead: what the
    /// frame is (`"start"`, `"step"`, `"repeat"`, `"pause"`, `"foreign"`,
    /// `"swap"`, `"end"`), its leaf, and the leaves skipped just before it.
    #[pyo3(signature = (X, lengths=None, kinds=false))]
    #[allow(non_snake_case)]
    fn decode<'py>(
        &self,
        X: &Bound<'py, PyAny>,
        lengths: Option<&Bound<'py, PyAny>>,
        kinds: bool,
    ) -> PyResult<Bound<'py, pyo3::types::PyList>> {
        let data = self.frames(X, lengths)?;
        let m = self.model.clone();
        let frames = with_frames!(X.py(), &data, |x| m.decode(x, Par::Seq)).map_err(err)?;
        let py = X.py();
        let items: Vec<Bound<'py, PyAny>> = frames
            .into_iter()
            .flatten()
            .map(|f| {
                if kinds {
                    (f.kind, f.leaf, f.skipped).into_pyobject(py).map(Bound::into_any)
                } else {
                    Ok(f.leaf.into_pyobject(py).map(Bound::into_any).unwrap_or_else(|e| match e {}))
                }
            })
            .collect::<PyResult<_>>()?;
        pyo3::types::PyList::new(py, items)
    }

    /// Whether each sequence's most probable path ends with the task done
    /// (`task_hmm::TaskHmm::finished`): `False` for a recording the model
    /// explains only as unfinished.
    #[pyo3(signature = (X, lengths=None))]
    #[allow(non_snake_case)]
    fn finished<'py>(&self, X: &Bound<'py, PyAny>, lengths: Option<&Bound<'py, PyAny>>) -> PyResult<Vec<bool>> {
        let data = self.frames(X, lengths)?;
        let m = self.model.clone();
        with_frames!(X.py(), &data, |x| m.finished(x, Par::Seq)).map_err(err)
    }

    /// `P(behaviour at frame t | frames up to t - delay)`, aligned with `X`
    /// (NaN in the first `delay` rows of each sequence). `pooling`:
    /// "auto" (per state on the demos' task, per leaf elsewhere),
    /// "per_leaf" or "per_state". `ending` (a model with deviation states):
    /// "task" (a recording ends when the task does, so each frame predicted
    /// is one of the task, as simulated recordings and the Bayes floor read
    /// them) or "open" (it may go on after the task, frames due nothing).
    #[pyo3(signature = (X, lengths=None, delay=1, pooling="auto", ending="task"))]
    #[allow(non_snake_case)]
    fn predict_proba<'py>(
        &self,
        X: &Bound<'py, PyAny>,
        lengths: Option<&Bound<'py, PyAny>>,
        delay: usize,
        pooling: &str,
        ending: &str,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let p = self.predictor(pooling, ending)?;
        let frames = self.frames(X, lengths)?;
        task_rows(
            X.py(),
            &frames,
            p.table().behaviours().len(),
            delay,
            |s| p.predict(s, delay),
            |r| p.predict(r, delay),
        )
    }

    /// `P(behaviour due at one of frames t + 1 ..= t + horizon | frames up
    /// to t)`, aligned with `X` (NaN in the last row of each sequence);
    /// `pooling` and `ending` as for `predict_proba`.
    #[pyo3(signature = (X, lengths=None, horizon=1, pooling="auto", ending="task"))]
    #[allow(non_snake_case)]
    fn predict_within<'py>(
        &self,
        X: &Bound<'py, PyAny>,
        lengths: Option<&Bound<'py, PyAny>>,
        horizon: usize,
        pooling: &str,
        ending: &str,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let p = self.predictor(pooling, ending)?;
        let h = p.horizon(horizon);
        let frames = self.frames(X, lengths)?;
        let u_n = p.table().behaviours().len();
        task_rows(X.py(), &frames, u_n, 0, |s| p.predict_within(s, &h), |r| p.predict_within(r, &h))
    }

    /// Which behaviours to offer at every frame: `predict_proba` above
    /// `threshold` (`False` where nothing is predicted).
    #[pyo3(signature = (X, lengths=None, delay=1, threshold=0.5, pooling="auto", ending="task"))]
    #[allow(non_snake_case)]
    #[allow(clippy::too_many_arguments)]
    fn decide<'py>(
        &self,
        X: &Bound<'py, PyAny>,
        lengths: Option<&Bound<'py, PyAny>>,
        delay: usize,
        threshold: f64,
        pooling: &str,
        ending: &str,
    ) -> PyResult<Bound<'py, PyAny>> {
        crate::labels::decide(self.predict_proba(X, lengths, delay, pooling, ending)?.as_any(), threshold)
    }

    /// A streaming predictor: `update(frame)` returns `{behaviour: probability}`;
    /// `pooling` and `ending` as for `predict_proba`.
    #[pyo3(signature = (delay=1, pooling="auto", ending="task"))]
    fn online(&self, delay: usize, pooling: &str, ending: &str) -> PyResult<TaskOnlinePredictor> {
        let p = Arc::new(self.predictor(pooling, ending)?);
        Ok(TaskOnlinePredictor { cell: TaskCell::new(p, |p| p.online(delay)) })
    }

    /// Saves the learned-leaves file of the `supportive` command.
    fn save(&self, path: std::path::PathBuf) -> PyResult<()> {
        let path = &*path.to_string_lossy();
        let f = LeafModel {
            leaves: self.model.leaves().clone(),
            behaviours: self.behaviours.as_deref().cloned(),
            ending: self.model.ending(),
        };
        convert::write_file(path, &f.to_json())
    }

    /// Loads a learned-leaves file (from `save` or `supportive fit --task`)
    /// laid out on `task`.
    #[staticmethod]
    fn load(py: Python<'_>, path: std::path::PathBuf, task: &Task) -> PyResult<Self> {
        let path = &*path.to_string_lossy();
        let text = convert::read_file(path)?;
        let f = LeafModel::from_json(&text).map_err(|e| value_error(format!("{path}: {e}")))?;
        for w in f.leaves.transfer_warnings(&task.inner) {
            warn(py, &w.to_string())?;
        }
        let m = f.laid_out_on(&task.inner).map_err(err)?;
        Ok(Self { model: Arc::new(m), behaviours: f.behaviours.map(Arc::new) })
    }

    fn __repr__(&self) -> String {
        format!(
            "TaskHMM(task={:?}, {} hidden states, labeled={})",
            self.model.task(),
            self.n_states(),
            self.behaviours.is_some()
        )
    }
}

impl TaskHMM {
    /// `X` as this model reads it ([`TaskFrames`]).
    #[allow(non_snake_case)]
    fn frames(&self, X: &Bound<'_, PyAny>, lengths: Option<&Bound<'_, PyAny>>) -> PyResult<TaskFrames> {
        TaskFrames::of(X, lengths, self.model.leaves().signature_kind() != SignatureKind::Bernoulli)
    }

    fn predictor(&self, pooling: &str, ending: &str) -> PyResult<Predictor> {
        let b = self
            .behaviours
            .as_ref()
            .ok_or_else(|| value_error("the model has no behaviours yet: call label() first"))?;
        let pooling = match pooling {
            "auto" => Pooling::Auto,
            "per_leaf" => Pooling::PerLeaf,
            "per_state" => Pooling::PerState,
            other => {
                return Err(value_error(format!(
                    "pooling = {other:?}; expected \"auto\", \"per_leaf\" or \"per_state\""
                )));
            }
        };
        Ok(Predictor::new((*self.model).clone(), b, pooling).map_err(err)?.with_ending(ending_of(ending)?))
    }
}

/// `"task"` or `"open"` as a [`task_hmm::Ending`].
fn ending_of(ending: &str) -> PyResult<task_hmm::Ending> {
    ending.parse().map_err(|e: String| value_error(format!("ending = {e}")))
}

type TaskOnline<'a> = task_hmm::OnlinePredictor<'a>;

self_cell::self_cell!(
    struct TaskCell {
        owner: Arc<Predictor>,
        #[covariant]
        dependent: TaskOnline,
    }
    impl {Debug}
);

/// Frame-by-frame prediction of a task-structured model (`TaskHMM.online`).
#[pyclass(module = "supportive", name = "TaskOnlinePredictor")]
#[derive(Debug)]
pub struct TaskOnlinePredictor {
    cell: TaskCell,
}

#[pymethods]
impl TaskOnlinePredictor {
    /// Consumes one frame (values; NaN where one is lost); returns
    /// `{behaviour: probability}`.
    fn update<'py>(&mut self, py: Python<'py>, frame: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyDict>> {
        let leaves = self.cell.borrow_owner().model().leaves();
        let n_features = leaves.n_features();
        let p = if leaves.signature_kind() == SignatureKind::Bernoulli && !has_nan(frame)? {
            let f = convert::frame(frame, n_features)?;
            self.cell.with_dependent_mut(|_, d| d.update(&f))
        } else {
            let f = convert::float_frame(frame, n_features)?;
            self.cell.with_dependent_mut(|_, d| d.update_values(&f))
        }
        .map_err(err)?;
        let names = self.cell.borrow_owner().table().behaviours().to_vec();
        convert::behaviour_dict(py, &names, &p)
    }

    /// Starts a new sequence.
    fn reset(&mut self) {
        self.cell.with_dependent_mut(|_, d| d.reset());
    }

    /// Frames seen in the current sequence.
    #[getter]
    fn steps(&self) -> usize {
        self.cell.borrow_dependent().steps()
    }

    /// After a frame, `(probability, kind)`: the probability that it is off
    /// the task tree (a repeat, a pause, a foreign action, a step out of
    /// order) and the most probable of those kinds; `None` before any frame
    /// and for a model fitted with `deviations=False`.
    fn deviation(&self) -> Option<(f64, &'static str)> {
        self.cell.borrow_dependent().deviation()
    }
}
