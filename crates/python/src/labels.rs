//! `supportive.BehaviourModel` (the paper's estimate), its online
//! predictor, and the decision and error helpers.

use std::sync::Arc;

use hmm_core::{BernoulliHmm, Hmm, Recording, Sequence};
use labels::{BehaviourModel as Inner, Fallback};
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{self, err, value_error};
use crate::families::{FamilyModel, recordings};
use crate::hmm::BernoulliHMM;

/// Rows predicted by a model for a sequence laid out on its frames: row
/// `t` is `P(u at t | frames 0 .. t - delay)`, NaN for `t < delay`.
pub fn aligned(rows: &[Vec<f64>], len: usize, delay: usize, u_n: usize, out: &mut Vec<f64>) {
    for t in 0..len {
        match t.checked_sub(delay).and_then(|r| rows.get(r)) {
            Some(row) => out.extend_from_slice(row),
            None => out.extend(std::iter::repeat_n(f64::NAN, u_n)),
        }
    }
}

/// The probability rows `rows(s)` of every sequence of `data` (sequences or
/// recordings already converted), computed without the GIL, as one
/// `n_frames x u_n` matrix aligned with `X`: row `r` of a sequence at its
/// frame `r + shift`, NaN where there is none.
pub(crate) fn rows_of<'py, D: Sync, E: std::fmt::Display + Send>(
    py: Python<'py>,
    data: &[D],
    len: impl Fn(&D) -> usize + Sync,
    u_n: usize,
    shift: usize,
    rows: impl Fn(&D) -> Result<Vec<Vec<f64>>, E> + Sync,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let out = py.detach(|| {
        let mut out = Vec::new();
        for s in data {
            aligned(&rows(s)?, len(s), shift, u_n, &mut out);
        }
        Ok::<_, E>(out)
    });
    let n: usize = data.iter().map(&len).sum();
    Ok(convert::matrix(py, n, u_n, out.map_err(err)?))
}

/// The HMM a behaviour model was estimated over: a `BernoulliHMM`'s, or a
/// `GaussianHMM`'s, `CategoricalHMM`'s or `PoissonHMM`'s (hmm-core's `Hmm`).
#[derive(Debug, Clone)]
pub(crate) enum AnyHmm {
    Bernoulli(Arc<BernoulliHmm>),
    Family(Arc<Hmm>),
}

impl AnyHmm {
    /// The model of a Python HMM object.
    fn of(hmm: &Bound<'_, PyAny>) -> PyResult<Self> {
        if let Ok(b) = hmm.cast::<BernoulliHMM>() {
            return Ok(Self::Bernoulli(Arc::new(b.borrow().model()?)));
        }
        if hmm.hasattr("_model")? {
            let m = hmm.call_method0("_model")?;
            let m = m.cast::<FamilyModel>().map_err(|_| value_error("hmm._model() is not a supportive model"))?;
            return Ok(Self::Family(Arc::new(m.get().hmm().clone())));
        }
        let t = hmm.get_type().name()?.to_string();
        Err(value_error(format!("hmm is a {t}; expected a BernoulliHMM, GaussianHMM, CategoricalHMM or PoissonHMM")))
    }

    fn n_states(&self) -> usize {
        match self {
            Self::Bernoulli(m) => m.n_states(),
            Self::Family(m) => m.n_states(),
        }
    }
}

/// `P(behaviour | state)` from a few labeled demonstrations (the paper's
/// estimator), over the HMM it was fitted with.
#[pyclass(module = "supportive", name = "BehaviourModel", frozen)]
#[derive(Debug, Clone)]
pub struct BehaviourModel {
    pub(crate) hmm: AnyHmm,
    pub(crate) inner: Arc<Inner>,
}

/// Rows of a delayed prediction (`delay`) or of a horizon, over either
/// kind of HMM, aligned with `X`.
#[allow(non_snake_case)]
fn predicted<'py>(
    bm: &BehaviourModel,
    X: &Bound<'py, PyAny>,
    lengths: Option<&Bound<'py, PyAny>>,
    delay: usize,
    horizon: Option<usize>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (inner, py) = (&bm.inner, X.py());
    match &bm.hmm {
        AnyHmm::Bernoulli(m) => {
            let (seqs, _) = convert::sequences(X, lengths)?;
            predicted_rows(py, inner, &**m, &seqs, delay, horizon)
        }
        AnyHmm::Family(m) => predicted_rows(py, inner, &**m, &recordings(X, lengths)?, delay, horizon),
    }
}

/// [`predicted`] over one kind of model, on its recordings.
fn predicted_rows<'py, M>(
    py: Python<'py>,
    inner: &Inner,
    m: &M,
    data: &[M::Data],
    delay: usize,
    horizon: Option<usize>,
) -> PyResult<Bound<'py, PyArray2<f64>>>
where
    M: labels::StateModel + Sync,
    M::Data: Sync,
{
    let u_n = inner.behaviours().len();
    match horizon {
        Some(h) => {
            let h = inner.horizon(m, h).map_err(err)?;
            rows_of(py, data, M::frames, u_n, 0, |s| inner.predict_within(m, s, &h))
        }
        None => rows_of(py, data, M::frames, u_n, delay, |s| inner.predict(m, s, delay)),
    }
}

#[pymethods]
impl BehaviourModel {
    /// Estimates `P(behaviour | state)` from demos: frames `X` cut by
    /// `lengths`, one label row per frame in `Y` (`n_frames x
    /// len(behaviours)`, 0 or 1), over `hmm` (a `BernoulliHMM`, or a
    /// `GaussianHMM`, `CategoricalHMM` or `PoissonHMM`, whose `X` may hold
    /// NaN). A state no demo visits takes each behaviour's frequency in the
    /// demos (`fallback="marginal"`) or the probability given.
    #[staticmethod]
    #[pyo3(signature = (hmm, X, lengths, Y, behaviours, fallback=None))]
    #[allow(non_snake_case)]
    fn fit(
        hmm: &Bound<'_, PyAny>,
        X: &Bound<'_, PyAny>,
        lengths: Option<&Bound<'_, PyAny>>,
        Y: &Bound<'_, PyAny>,
        behaviours: Vec<String>,
        fallback: Option<f64>,
    ) -> PyResult<Self> {
        let model = AnyHmm::of(hmm)?;
        let fb = fallback.map_or(Fallback::Marginal, Fallback::Value);
        let py = X.py();
        let inner = match &model {
            AnyHmm::Bernoulli(m) => {
                let (seqs, _) = convert::sequences(X, lengths)?;
                let labels = convert::label_rows(Y, &seqs, behaviours.len())?;
                let demos: Vec<(&Sequence, &[Vec<bool>])> =
                    seqs.iter().zip(&labels).map(|(s, l)| (s, l.as_slice())).collect();
                let m: &BernoulliHmm = m;
                py.detach(|| Inner::estimate(m, behaviours, &demos, fb))
            }
            AnyHmm::Family(m) => {
                let recs = recordings(X, lengths)?;
                let lens: Vec<usize> = recs.iter().map(Recording::len).collect();
                let labels = convert::label_rows_by_length(Y, &lens, behaviours.len())?;
                let demos: Vec<(&Recording, &[Vec<bool>])> =
                    recs.iter().zip(&labels).map(|(s, l)| (s, l.as_slice())).collect();
                let m: &Hmm = m;
                py.detach(|| Inner::estimate(m, behaviours, &demos, fb))
            }
        }
        .map_err(err)?;
        Ok(Self { hmm: model, inner: Arc::new(inner) })
    }

    /// Behaviour names, in column order.
    #[getter]
    fn behaviours(&self) -> Vec<String> {
        self.inner.behaviours().to_vec()
    }

    /// `P(behaviour u | state k)`, `n_components x len(behaviours)`.
    #[getter]
    fn table<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let t = self.inner.table();
        let u = self.inner.behaviours().len();
        convert::matrix(py, t.len(), u, t.concat())
    }

    /// States no demo visited (they took the fallback).
    #[getter]
    fn unvisited_states(&self) -> Vec<usize> {
        self.inner.unvisited_states().to_vec()
    }

    /// `P(behaviour at frame t | frames up to t - delay)` for every frame of
    /// `X` (`n_frames x len(behaviours)`, aligned with `X` and `Y`; NaN in the
    /// first `delay` rows of each sequence).
    #[pyo3(signature = (X, lengths=None, delay=1))]
    #[allow(non_snake_case)]
    fn predict_proba<'py>(
        &self,
        X: &Bound<'py, PyAny>,
        lengths: Option<&Bound<'py, PyAny>>,
        delay: usize,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        predicted(self, X, lengths, delay, None)
    }

    /// `P(behaviour due at one of frames t + 1 ..= t + horizon | frames up
    /// to t)` for every frame of `X` (aligned with `X`; NaN in the last row
    /// of each sequence, after which nothing is due).
    #[pyo3(signature = (X, lengths=None, horizon=1))]
    #[allow(non_snake_case)]
    fn predict_within<'py>(
        &self,
        X: &Bound<'py, PyAny>,
        lengths: Option<&Bound<'py, PyAny>>,
        horizon: usize,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        predicted(self, X, lengths, 0, Some(horizon))
    }

    /// Which behaviours to offer at every frame: `predict_proba` above
    /// `threshold` (`False` where nothing is predicted).
    #[pyo3(signature = (X, lengths=None, delay=1, threshold=0.5))]
    #[allow(non_snake_case)]
    fn decide<'py>(
        &self,
        X: &Bound<'py, PyAny>,
        lengths: Option<&Bound<'py, PyAny>>,
        delay: usize,
        threshold: f64,
    ) -> PyResult<Bound<'py, PyAny>> {
        decide(self.predict_proba(X, lengths, delay)?.as_any(), threshold)
    }

    /// A streaming predictor for a robot's callback: `update(frame)` returns
    /// `{behaviour: P(behaviour `delay` frames ahead)}`.
    #[pyo3(signature = (delay=1))]
    fn online(&self, delay: usize) -> OnlinePredictor {
        let inner = self.inner.clone();
        OnlinePredictor {
            cell: match &self.hmm {
                AnyHmm::Bernoulli(m) => Online::Bernoulli(OnlineCell::new(Arc::new((m.clone(), inner)), |o| {
                    o.1.online(&*o.0, delay).expect("the model's own HMM")
                })),
                AnyHmm::Family(m) => Online::Family(FamilyOnlineCell::new(Arc::new((m.clone(), inner)), |o| {
                    o.1.online(&*o.0, delay).expect("the model's own HMM")
                })),
            },
        }
    }

    /// Saves the behaviour file of the `supportive` command.
    fn save(&self, path: std::path::PathBuf) -> PyResult<()> {
        let path = &*path.to_string_lossy();
        convert::write_file(path, &self.inner.to_json())
    }

    /// Loads a behaviour file (written by `save` or `supportive label`) for
    /// `hmm` (any of the package's HMMs).
    #[staticmethod]
    fn load(path: std::path::PathBuf, hmm: &Bound<'_, PyAny>) -> PyResult<Self> {
        let path = &*path.to_string_lossy();
        let text = convert::read_file(path)?;
        let inner = Inner::from_json(&text).map_err(|e| value_error(format!("{path}: {e}")))?;
        let m = AnyHmm::of(hmm)?;
        if inner.n_states() != m.n_states() {
            return Err(value_error(format!("{path} has {} states, the HMM {}", inner.n_states(), m.n_states())));
        }
        Ok(Self { hmm: m, inner: Arc::new(inner) })
    }
}

type Models = (Arc<BernoulliHmm>, Arc<Inner>);
type FamilyModels = (Arc<Hmm>, Arc<Inner>);
type LabelsOnline<'a> = labels::OnlinePredictor<'a>;
type FamilyOnline<'a> = labels::OnlinePredictor<'a, Hmm>;

self_cell::self_cell!(
    struct OnlineCell {
        owner: Arc<Models>,
        #[not_covariant]
        dependent: LabelsOnline,
    }
    impl {Debug}
);

self_cell::self_cell!(
    struct FamilyOnlineCell {
        owner: Arc<FamilyModels>,
        #[not_covariant]
        dependent: FamilyOnline,
    }
    impl {Debug}
);

#[derive(Debug)]
enum Online {
    Bernoulli(OnlineCell),
    Family(FamilyOnlineCell),
}

/// Frame-by-frame prediction (`BehaviourModel.online`).
#[pyclass(module = "supportive", name = "OnlinePredictor")]
#[derive(Debug)]
pub struct OnlinePredictor {
    cell: Online,
}

#[pymethods]
impl OnlinePredictor {
    /// Consumes one frame (0s and 1s for a `BernoulliHMM`; values with NaN
    /// for missing ones for the other HMMs); returns `{behaviour:
    /// probability}`.
    fn update<'py>(&mut self, py: Python<'py>, frame: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyDict>> {
        let (p, names) = match &mut self.cell {
            Online::Bernoulli(c) => {
                let f = convert::frame(frame, c.borrow_owner().0.n_features())?;
                (c.with_dependent_mut(|_, d| d.update(&f)).map_err(err)?, c.borrow_owner().1.behaviours().to_vec())
            }
            Online::Family(c) => {
                let f = convert::float_frame(frame, c.borrow_owner().0.n_features())?;
                (c.with_dependent_mut(|_, d| d.update(&f)).map_err(err)?, c.borrow_owner().1.behaviours().to_vec())
            }
        };
        convert::behaviour_dict(py, &names, &p)
    }

    /// Starts a new sequence.
    fn reset(&mut self) {
        match &mut self.cell {
            Online::Bernoulli(c) => c.with_dependent_mut(|_, d| d.reset()),
            Online::Family(c) => c.with_dependent_mut(|_, d| d.reset()),
        }
    }

    /// Frames seen in the current sequence.
    #[getter]
    fn steps(&self) -> usize {
        match &self.cell {
            Online::Bernoulli(c) => c.with_dependent(|_, d| d.steps()),
            Online::Family(c) => c.with_dependent(|_, d| d.steps()),
        }
    }
}

/// Which behaviours to offer: probability above `threshold` (NaN: no).
#[pyfunction]
#[pyo3(signature = (probabilities, threshold=0.5))]
pub fn decide<'py>(probabilities: &Bound<'py, PyAny>, threshold: f64) -> PyResult<Bound<'py, PyAny>> {
    if !(0.0..=1.0).contains(&threshold) {
        return Err(value_error(format!("threshold = {threshold} is not in [0, 1]")));
    }
    let np = probabilities.py().import("numpy")?;
    let p = np.call_method1("asarray", (probabilities, "float64"))?;
    let finite = np.call_method1("nan_to_num", (p,))?;
    finite.call_method1("__gt__", (threshold,))
}

/// The truth of `predict_within`: row `t` of each sequence says which
/// behaviours of `Y` are due at one of its frames `t + 1 ..= t + horizon`
/// (`False` in its last row).
#[pyfunction]
#[pyo3(signature = (Y, lengths=None, horizon=1))]
#[allow(non_snake_case)]
pub fn due_within<'py>(
    Y: &Bound<'py, PyAny>,
    lengths: Option<&Bound<'py, PyAny>>,
    horizon: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let (v, rows, u) = convert::binary_matrix(Y, "Y")?;
    let lens = convert::lengths(lengths, rows)?;
    let mut out = Vec::with_capacity(rows * u);
    let mut at = 0;
    for l in lens {
        let seq: Vec<Vec<bool>> =
            (at..at + l).map(|t| v[t * u..(t + 1) * u].iter().map(|&x| x == 1).collect()).collect();
        let due = labels::due_within(&seq, horizon);
        for t in 0..l {
            out.extend(due.get(t).map_or(vec![0.0; u], |r| r.iter().map(|&x| f64::from(u8::from(x))).collect()));
        }
        at += l;
    }
    convert::matrix(Y.py(), rows, u, out).call_method1("__gt__", (0.5,))
}

/// False positives plus false negatives between offers and labels (rows
/// with NaN probabilities, the first `delay` of each sequence, should be
/// left out by the caller). With `weights` (one per row, as
/// `per_step_weights` gives), each row's errors count with its weight and
/// the result is a float.
#[pyfunction]
#[pyo3(signature = (offers, labels, weights=None))]
pub fn count_errors<'py>(
    offers: &Bound<'py, PyAny>,
    labels: &Bound<'py, PyAny>,
    weights: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let py = offers.py();
    let (a, ra, ca) = convert::binary_matrix(offers, "offers")?;
    let (b, rb, cb) = convert::binary_matrix(labels, "labels")?;
    if (ra, ca) != (rb, cb) {
        return Err(value_error(format!("offers are {ra} x {ca}, labels {rb} x {cb}")));
    }
    let Some(weights) = weights.filter(|w| !w.is_none()) else {
        let n = a.iter().zip(&b).filter(|(x, y)| x != y).count();
        return Ok(n.into_pyobject(py)?.into_any());
    };
    let (w, _) = convert::float_values(weights, "weights", 1)?;
    if w.len() != ra {
        return Err(value_error(format!("{} weights for {ra} rows", w.len())));
    }
    let rows =
        |v: &[u8]| -> Vec<Vec<bool>> { v.chunks(ca.max(1)).map(|r| r.iter().map(|&x| x == 1).collect()).collect() };
    let total = if ca == 0 { 0.0 } else { labels::count_errors_weighted(&rows(&a), &rows(&b), &w) };
    Ok(total.into_pyobject(py)?.into_any())
}

/// Each frame's weight in an error count per leaf step: one over the
/// frames of its step, so that every step weighs 1 (`steps`: each frame's
/// step, as `simulate(..., steps=True)` gives; a run of equal values
/// within a sequence is one step, -1 included).
#[pyfunction]
#[pyo3(signature = (steps, lengths=None))]
pub fn per_step_weights<'py>(
    steps: &Bound<'py, PyAny>,
    lengths: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (v, _) = convert::float_values(steps, "steps", 1)?;
    let lens = convert::lengths(lengths, v.len())?;
    let mut out = Vec::with_capacity(v.len());
    let mut at = 0;
    for l in lens {
        let keys: Vec<u64> = v[at..at + l].iter().map(|x| x.to_bits()).collect();
        out.extend(labels::per_step_weights(&keys));
        at += l;
    }
    Ok(PyArray1::from_vec(steps.py(), out))
}
