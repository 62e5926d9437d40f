//! `supportive.BernoulliHMM`: hmm-core's dense model with hmmlearn's API.

use hmm_core::{BernoulliHmm, FitConfig, Learn, Mat, Par, Sequence, em_step, random_model, segmental_model};
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::PyAttributeError;
use pyo3::prelude::*;
use rand::SeedableRng;

use crate::convert::{self, err, value_error};

/// hmmlearn's `ConvergenceMonitor`: the log-likelihood of every EM
/// iteration (of the model before its M-step), how many ran, whether EM
/// converged.
#[pyclass(module = "supportive", name = "ConvergenceMonitor", frozen, get_all)]
#[derive(Debug, Clone)]
pub struct Monitor {
    /// Log-likelihood at each iteration (before its M-step).
    pub history: Vec<f64>,
    /// Iterations run.
    pub iter: usize,
    /// Whether the gain fell below `tol` or `n_iter` iterations ran.
    pub converged: bool,
    /// The threshold.
    pub tol: f64,
    /// The most iterations.
    pub n_iter: usize,
}

#[pymethods]
impl Monitor {
    /// The monitor of a fit whose iterations logged `history`.
    #[new]
    fn new(history: Vec<f64>, converged: bool, tol: f64, n_iter: usize) -> Self {
        Self { iter: history.len(), history, converged, tol, n_iter }
    }

    fn __repr__(&self) -> String {
        let c = if self.converged { "True" } else { "False" };
        format!("ConvergenceMonitor(iter={}, converged={c}, history=[... {} values])", self.iter, self.history.len())
    }
}

/// A hidden Markov model with conditionally independent Bernoulli
/// emissions, fitted by Baum-Welch; hmmlearn's conventions.
#[pyclass(module = "supportive", name = "BernoulliHMM")]
#[derive(Debug, Clone)]
pub struct BernoulliHMM {
    #[pyo3(get, set)]
    pub n_components: usize,
    #[pyo3(get, set)]
    pub n_iter: usize,
    #[pyo3(get, set)]
    pub tol: f64,
    #[pyo3(get, set)]
    pub init: String,
    #[pyo3(get, set)]
    pub n_restarts: usize,
    #[pyo3(get, set)]
    pub emission_floor: f64,
    #[pyo3(get, set)]
    pub random_state: Option<u64>,
    #[pyo3(get, set)]
    pub n_jobs: i64,
    #[pyo3(get, set)]
    pub params: String,
    #[pyo3(get, set)]
    pub init_params: String,
    start: Option<Vec<f64>>,
    trans: Option<(Vec<f64>, usize)>,
    emission: Option<(Vec<f64>, usize, usize)>,
    monitor: Option<Monitor>,
}

impl BernoulliHMM {
    fn parallelism(&self) -> Par {
        convert::parallelism(self.n_jobs)
    }

    /// The model from the parameters set (validated by hmm-core).
    pub fn model(&self) -> PyResult<BernoulliHmm> {
        let (Some(s), Some((t, k)), Some((e, ke, f))) = (&self.start, &self.trans, &self.emission) else {
            return Err(PyAttributeError::new_err(
                "the model has no parameters yet: fit it, or set startprob_, transmat_ and emissionprob_",
            ));
        };
        if s.len() != *k || *ke != *k {
            return Err(value_error(format!("startprob_ has {} states, transmat_ {k}, emissionprob_ {ke}", s.len())));
        }
        BernoulliHmm::new(
            s.clone(),
            Mat::from_fn(*k, *k, |i, j| t[i * k + j]),
            Mat::from_fn(*ke, *f, |i, j| e[i * f + j]),
        )
        .map_err(err)
    }

    /// Keeps the parameters of `m`.
    pub fn set_model(&mut self, m: &BernoulliHmm) {
        let (k, f) = (m.n_states(), m.n_features());
        self.start = Some(m.start().to_vec());
        self.trans = Some(((0..k * k).map(|x| m.transitions()[(x / k, x % k)]).collect(), k));
        self.emission = Some(((0..k * f).map(|x| m.emission()[(x / f, x % f)]).collect(), k, f));
    }

    fn check_fit_options(&self) -> PyResult<()> {
        if self.n_components == 0 {
            return Err(value_error("n_components must be at least 1"));
        }
        if !(self.tol.is_finite() || self.tol == f64::NEG_INFINITY) {
            return Err(value_error(format!("tol = {} must be a number", self.tol)));
        }
        if self.init != "random" && self.init != "segmental" {
            return Err(value_error(format!("init = {:?}; expected \"random\" or \"segmental\"", self.init)));
        }
        if !(0.0..0.5).contains(&self.emission_floor) {
            return Err(value_error(format!("emission_floor = {} must be in [0, 0.5)", self.emission_floor)));
        }
        for (name, v) in [("params", &self.params), ("init_params", &self.init_params)] {
            if let Some(c) = v.chars().find(|c| !"ste".contains(*c)) {
                return Err(value_error(format!("{name} = {v:?} has {c:?}; letters are s, t and e")));
            }
        }
        Ok(())
    }

    /// The initial model of restart `r`: the parameters named by
    /// `init_params` from the init method, the others as set.
    fn initial(&self, seqs: &[Sequence], f: usize, seed: u64, r: u64) -> PyResult<BernoulliHmm> {
        let k = self.n_components;
        let ip = &self.init_params;
        let drawn = if ip.is_empty() {
            None
        } else if self.init == "segmental" {
            Some(segmental_model(seqs, k, seed, r, self.emission_floor).map_err(err)?)
        } else {
            Some(random_model(k, f, seed, r, self.emission_floor).map_err(err)?)
        };
        let need = |c: char, what: &str, set: bool| -> PyResult<()> {
            if !ip.contains(c) && !set {
                return Err(value_error(format!("init_params = {ip:?} leaves {what} to you, but it is not set")));
            }
            Ok(())
        };
        need('s', "startprob_", self.start.is_some())?;
        need('t', "transmat_", self.trans.is_some())?;
        need('e', "emissionprob_", self.emission.is_some())?;
        let start = match (&drawn, ip.contains('s')) {
            (Some(d), true) => d.start().to_vec(),
            _ => self.start.clone().expect("checked"),
        };
        let trans = match (&drawn, ip.contains('t')) {
            (Some(d), true) => d.transitions().to_owned(),
            _ => {
                let (t, n) = self.trans.clone().expect("checked");
                Mat::from_fn(n, n, |i, j| t[i * n + j])
            }
        };
        let emission = match (&drawn, ip.contains('e')) {
            (Some(d), true) => d.emission().to_owned(),
            _ => {
                let (e, n, ff) = self.emission.clone().expect("checked");
                Mat::from_fn(n, ff, |i, j| e[i * ff + j])
            }
        };
        if start.len() != k || trans.nrows() != k || emission.nrows() != k {
            return Err(value_error(format!("the parameters you set have other than n_components = {k} states")));
        }
        if emission.ncols() != f {
            return Err(value_error(format!("emissionprob_ has {} features, X has {f}", emission.ncols())));
        }
        BernoulliHmm::new(start, trans, emission).map_err(err)
    }
}

/// hmmlearn's EM loop from `init`: `step` (E-step, M-step) returns the
/// next model and the log-likelihood of the one it was given; stop after
/// the step whose log-likelihood gained less than `tol` on the one before,
/// or after `n_iter`. Returns the model, every step's log-likelihood, and
/// whether it converged (or ran `n_iter` steps, as hmmlearn counts it).
pub(crate) fn hmmlearn_loop<M, E>(
    init: M,
    n_iter: usize,
    tol: f64,
    mut step: impl FnMut(&M) -> Result<(M, f64), E>,
) -> Result<(M, Vec<f64>, bool), E> {
    let mut model = init;
    let mut history: Vec<f64> = Vec::with_capacity(n_iter);
    let mut converged = false;
    for _ in 0..n_iter {
        let (next, ll) = step(&model)?;
        history.push(ll);
        model = next;
        if let [.., a, b] = history[..]
            && b - a < tol
        {
            converged = true;
            break;
        }
    }
    let done = converged || history.len() == n_iter;
    Ok((model, history, done))
}

/// [`hmmlearn_loop`] of `BernoulliHmm`'s EM steps.
fn em(
    init: BernoulliHmm,
    seqs: &[Sequence],
    cfg: &FitConfig,
    n_iter: usize,
    tol: f64,
) -> Result<(BernoulliHmm, Monitor), hmm_core::HmmError> {
    let (model, history, converged) = hmmlearn_loop(init, n_iter, tol, |m| {
        let step = em_step(m, seqs, cfg)?;
        Ok((step.model, step.log_likelihood))
    })?;
    Ok((model, Monitor { iter: history.len(), converged, history, tol, n_iter }))
}

#[pymethods]
impl BernoulliHMM {
    #[new]
    #[pyo3(signature = (n_components=1, n_iter=100, tol=1e-4, init="random", n_restarts=1, emission_floor=1e-3, random_state=None, n_jobs=1, params="ste", init_params="ste"))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        n_components: usize,
        n_iter: usize,
        tol: f64,
        init: &str,
        n_restarts: usize,
        emission_floor: f64,
        random_state: Option<u64>,
        n_jobs: i64,
        params: &str,
        init_params: &str,
    ) -> Self {
        Self {
            n_components,
            n_iter,
            tol,
            init: init.to_owned(),
            n_restarts,
            emission_floor,
            random_state,
            n_jobs,
            params: params.to_owned(),
            init_params: init_params.to_owned(),
            start: None,
            trans: None,
            emission: None,
            monitor: None,
        }
    }

    /// Fits the model to `X` (all frames, concatenated, `n_frames x
    /// n_features`, values 0 or 1) cut into sequences by `lengths`, by
    /// Baum-Welch; returns `self`. With `n_restarts > 1`, the restart with
    /// the highest final log-likelihood wins. The GIL is released.
    #[pyo3(signature = (X, lengths=None))]
    #[allow(non_snake_case)]
    fn fit<'py>(
        mut slf: PyRefMut<'py, Self>,
        X: &Bound<'py, PyAny>,
        lengths: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<PyRefMut<'py, Self>> {
        slf.check_fit_options()?;
        let py = X.py();
        let (seqs, f) = convert::sequences(X, lengths)?;
        let seed = convert::seed(py, slf.random_state)?;
        let restarts = slf.n_restarts.max(1);
        let inits = (0..restarts as u64).map(|r| slf.initial(&seqs, f, seed, r)).collect::<PyResult<Vec<_>>>()?;
        let p = &slf.params;
        let cfg = FitConfig::new(slf.n_components)
            .with_emission_floor(slf.emission_floor)
            .with_learn(Learn { start: p.contains('s'), transitions: p.contains('t'), emission: p.contains('e') })
            .with_parallelism(slf.parallelism());
        let (n_iter, tol) = (slf.n_iter, slf.tol);
        let best = py.detach(|| {
            let mut best: Option<(BernoulliHmm, Monitor)> = None;
            for init in inits {
                let run = em(init, &seqs, &cfg, n_iter, tol)?;
                let score = run.1.history.last().copied().unwrap_or(f64::NEG_INFINITY);
                if best.as_ref().is_none_or(|b| score > b.1.history.last().copied().unwrap_or(f64::NEG_INFINITY)) {
                    best = Some(run);
                }
            }
            Ok::<_, hmm_core::HmmError>(best)
        });
        let (model, monitor) = best.map_err(err)?.expect("at least one restart");
        slf.set_model(&model);
        slf.monitor = Some(monitor);
        Ok(slf)
    }

    /// The total log-likelihood of the sequences.
    #[pyo3(signature = (X, lengths=None))]
    #[allow(non_snake_case)]
    fn score(&self, X: &Bound<'_, PyAny>, lengths: Option<&Bound<'_, PyAny>>) -> PyResult<f64> {
        let m = self.model()?;
        let (seqs, _) = convert::sequences(X, lengths)?;
        let par = self.parallelism();
        let ll = X.py().detach(|| m.log_likelihoods(&seqs, par)).map_err(err)?;
        Ok(ll.iter().sum())
    }

    /// `(log-likelihood, posteriors)`: the total log-likelihood and the
    /// smoothed state probabilities of every frame, `n_frames x n_components`.
    #[pyo3(signature = (X, lengths=None))]
    #[allow(non_snake_case)]
    fn score_samples<'py>(
        &self,
        X: &Bound<'py, PyAny>,
        lengths: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<(f64, Bound<'py, PyArray2<f64>>)> {
        let (ll, post, rows) = self.posteriors(X, lengths)?;
        Ok((ll, convert::matrix(X.py(), rows, self.n_states()?, post)))
    }

    /// The smoothed state probabilities of every frame.
    #[pyo3(signature = (X, lengths=None))]
    #[allow(non_snake_case)]
    fn predict_proba<'py>(
        &self,
        X: &Bound<'py, PyAny>,
        lengths: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (_, post, rows) = self.posteriors(X, lengths)?;
        Ok(convert::matrix(X.py(), rows, self.n_states()?, post))
    }

    /// The most probable state of every frame (the Viterbi path of each sequence).
    #[pyo3(signature = (X, lengths=None))]
    #[allow(non_snake_case)]
    fn predict<'py>(
        &self,
        X: &Bound<'py, PyAny>,
        lengths: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let (_, states) = self.decode(X, lengths, "viterbi")?;
        Ok(states)
    }

    /// `(log-probability, states)`: with `algorithm="viterbi"`, the Viterbi
    /// paths and their joint log-probability; with `"map"`, the state of
    /// largest posterior at each frame and the sum of their log-posteriors.
    #[pyo3(signature = (X, lengths=None, algorithm="viterbi"))]
    #[allow(non_snake_case)]
    fn decode<'py>(
        &self,
        X: &Bound<'py, PyAny>,
        lengths: Option<&Bound<'py, PyAny>>,
        algorithm: &str,
    ) -> PyResult<(f64, Bound<'py, PyArray1<i64>>)> {
        let py = X.py();
        match algorithm {
            "viterbi" => {
                let m = self.model()?;
                let (seqs, _) = convert::sequences(X, lengths)?;
                let par = self.parallelism();
                let paths = py.detach(|| m.viterbi_paths(&seqs, par)).map_err(err)?;
                let lp = paths.iter().map(|p| p.log_probability).sum();
                let states: Vec<i64> = paths.iter().flat_map(|p| p.states.iter().map(|&s| s as i64)).collect();
                Ok((lp, PyArray1::from_vec(py, states)))
            }
            "map" => {
                let (_, post, rows) = self.posteriors(X, lengths)?;
                let k = self.n_states()?;
                let mut lp = 0.0;
                let mut states = Vec::with_capacity(rows);
                for r in post.chunks_exact(k) {
                    let (best, p) = r
                        .iter()
                        .enumerate()
                        .fold((0, f64::NEG_INFINITY), |b, (j, &p)| if p > b.1 { (j, p) } else { b });
                    lp += p.ln();
                    states.push(best as i64);
                }
                Ok((lp, PyArray1::from_vec(py, states)))
            }
            other => Err(value_error(format!("algorithm = {other:?}; expected \"viterbi\" or \"map\""))),
        }
    }

    /// `(X, states)`: `n_samples` frames of one sequence drawn from the model.
    #[allow(clippy::type_complexity)]
    #[pyo3(signature = (n_samples=1, random_state=None))]
    fn sample<'py>(
        &self,
        py: Python<'py>,
        n_samples: usize,
        random_state: Option<u64>,
    ) -> PyResult<(Bound<'py, PyArray2<u8>>, Bound<'py, PyArray1<i64>>)> {
        if n_samples == 0 {
            return Err(value_error("n_samples must be at least 1"));
        }
        let m = self.model()?;
        let seed = convert::seed(py, random_state.or(self.random_state))?;
        let s = m.sample(n_samples, &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
        let f = m.n_features();
        let x =
            numpy::ndarray::Array2::from_shape_vec((n_samples, f), s.observations.as_slice().to_vec()).expect("n x F");
        Ok((
            numpy::IntoPyArray::into_pyarray(x, py),
            PyArray1::from_vec(py, s.states.iter().map(|&v| v as i64).collect()),
        ))
    }

    /// Start probabilities, `n_components`.
    #[getter]
    fn startprob_<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let s = self
            .start
            .clone()
            .ok_or_else(|| PyAttributeError::new_err("startprob_ is not set: fit the model first"))?;
        Ok(PyArray1::from_vec(py, s))
    }

    #[setter(startprob_)]
    fn set_startprob(&mut self, value: &Bound<'_, PyAny>) -> PyResult<()> {
        let (v, _) = convert::float_values(value, "startprob_", 1)?;
        self.start = Some(v);
        Ok(())
    }

    /// Transition probabilities, `n_components x n_components`; rows sum to 1.
    #[getter]
    fn transmat_<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (t, k) =
            self.trans.clone().ok_or_else(|| PyAttributeError::new_err("transmat_ is not set: fit the model first"))?;
        Ok(convert::matrix(py, k, k, t))
    }

    #[setter(transmat_)]
    fn set_transmat(&mut self, value: &Bound<'_, PyAny>) -> PyResult<()> {
        let (v, shape) = convert::float_values(value, "transmat_", 2)?;
        if shape[0] != shape[1] {
            return Err(value_error(format!("transmat_ must be square, got {} x {}", shape[0], shape[1])));
        }
        self.trans = Some((v, shape[0]));
        Ok(())
    }

    /// P(feature = 1 | state), `n_components x n_features`.
    #[getter]
    fn emissionprob_<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (e, k, f) = self
            .emission
            .clone()
            .ok_or_else(|| PyAttributeError::new_err("emissionprob_ is not set: fit the model first"))?;
        Ok(convert::matrix(py, k, f, e))
    }

    #[setter(emissionprob_)]
    fn set_emissionprob(&mut self, value: &Bound<'_, PyAny>) -> PyResult<()> {
        let (v, shape) = convert::float_values(value, "emissionprob_", 2)?;
        self.emission = Some((v, shape[0], shape[1]));
        Ok(())
    }

    /// Features per frame.
    #[getter]
    fn n_features(&self) -> PyResult<usize> {
        self.emission
            .as_ref()
            .map(|e| e.2)
            .ok_or_else(|| PyAttributeError::new_err("n_features is not known: fit the model first"))
    }

    /// The convergence monitor of the last fit.
    #[getter]
    fn monitor_(&self) -> PyResult<Monitor> {
        self.monitor.clone().ok_or_else(|| PyAttributeError::new_err("monitor_ exists after fit"))
    }

    /// Saves the model as the JSON file of the `supportive` command.
    fn save(&self, path: std::path::PathBuf) -> PyResult<()> {
        let path = &*path.to_string_lossy();
        convert::write_file(path, &self.model()?.to_json())
    }

    /// Loads a model file written by `save` or by `supportive fit`.
    #[staticmethod]
    fn load(path: std::path::PathBuf) -> PyResult<Self> {
        let path = &*path.to_string_lossy();
        let text = convert::read_file(path)?;
        let m = BernoulliHmm::from_json(&text).map_err(|e| value_error(format!("{path}: {e}")))?;
        let mut out = Self::new(m.n_states(), 100, 1e-4, "random", 1, 1e-3, None, 1, "ste", "ste");
        out.set_model(&m);
        Ok(out)
    }

    fn __repr__(&self) -> String {
        format!(
            "BernoulliHMM(n_components={}, n_iter={}, tol={}, init={:?}, n_restarts={}, emission_floor={}, random_state={:?}, n_jobs={})",
            self.n_components,
            self.n_iter,
            self.tol,
            self.init,
            self.n_restarts,
            self.emission_floor,
            self.random_state,
            self.n_jobs
        )
    }
}

impl BernoulliHMM {
    fn n_states(&self) -> PyResult<usize> {
        self.start.as_ref().map(Vec::len).ok_or_else(|| PyAttributeError::new_err("the model has no parameters yet"))
    }

    /// Total log-likelihood, posteriors row-major, rows.
    #[allow(non_snake_case)]
    fn posteriors(&self, X: &Bound<'_, PyAny>, lengths: Option<&Bound<'_, PyAny>>) -> PyResult<(f64, Vec<f64>, usize)> {
        let m = self.model()?;
        let (seqs, _) = convert::sequences(X, lengths)?;
        let par = self.parallelism();
        let posts = X.py().detach(|| m.posteriors(&seqs, par)).map_err(err)?;
        Ok(convert::smoothed_rows(&posts, m.n_states()))
    }
}
