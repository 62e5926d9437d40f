//! `supportive._FamilyModel`: hmm-core's [`Hmm`] (dense transitions, any
//! emission family, missing values) for the Python classes `GaussianHMM`,
//! `CategoricalHMM` and `PoissonHMM` (in `supportive/_families.py`, which
//! keep the hyperparameters as sklearn estimators do and the fitted
//! parameters as numpy arrays, and build one of these for every call).

use hmm_core::emission::{
    Categorical, Covariance, Emission, EmissionLearn, Gaussian, GaussianPriors, Kind, Poisson, Priors,
};
use hmm_core::{Dirichlet, Hmm, HmmFitConfig, HmmLearn, Mat, Recording};
use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;
use rand::SeedableRng;

use crate::convert::{self, err, value_error};

/// A validated [`Hmm`] (immutable; a fit returns a new one).
#[pyclass(module = "supportive._supportive", name = "_FamilyModel", frozen)]
#[derive(Debug, Clone)]
pub struct FamilyModel {
    hmm: Hmm,
}

fn covariance(name: &str) -> PyResult<Covariance> {
    Ok(match name {
        "spherical" => Covariance::Spherical,
        "diag" => Covariance::Diag,
        "full" => Covariance::Full,
        "tied" => Covariance::Tied,
        other => {
            return Err(value_error(format!(
                "covariance_type = {other:?}; expected \"spherical\", \"diag\", \"full\" or \"tied\""
            )));
        }
    })
}

/// A row-major matrix from `(values, shape)`.
fn mat(v: &[f64], rows: usize, cols: usize) -> Mat<f64> {
    Mat::from_fn(rows, cols, |i, j| v[i * cols + j])
}

/// `startprob` and `transmat` as checked arrays.
fn chain(startprob: &Bound<'_, PyAny>, transmat: &Bound<'_, PyAny>) -> PyResult<(Vec<f64>, Mat<f64>)> {
    let (s, _) = convert::float_values(startprob, "startprob_", 1)?;
    let (t, shape) = convert::float_values(transmat, "transmat_", 2)?;
    if shape[0] != shape[1] || shape[0] != s.len() {
        return Err(value_error(format!(
            "transmat_ is {} x {}, startprob_ has {} states",
            shape[0],
            shape[1],
            s.len()
        )));
    }
    Ok((s, mat(&t, shape[0], shape[1])))
}

/// `X` (floats, `NaN` missing) and `lengths` as recordings.
#[allow(non_snake_case)]
pub(crate) fn recordings(X: &Bound<'_, PyAny>, lengths: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<Recording>> {
    let (values, rows, f) = convert::float_matrix_with_nan(X, "X")?;
    let lens = convert::lengths(lengths, rows)?;
    let mut out = Vec::with_capacity(lens.len());
    let mut at = 0;
    for l in lens {
        out.push(Recording::new(f, values[at * f..(at + l) * f].to_vec()).map_err(err)?);
        at += l;
    }
    Ok(out)
}

impl FamilyModel {
    /// The model.
    pub(crate) fn hmm(&self) -> &Hmm {
        &self.hmm
    }

    fn gaussian_part(&self) -> PyResult<&Gaussian> {
        match self.hmm.emission() {
            Emission::Gaussian(g) => Ok(g),
            _ => Err(value_error("not a Gaussian model")),
        }
    }
}

#[pymethods]
impl FamilyModel {
    /// A Gaussian model; `covars` shaped as hmmlearn stores them for the
    /// type: `(K,)` spherical, `(K, F)` diag, `(K, F, F)` full, `(F, F)` tied.
    #[staticmethod]
    fn gaussian(
        startprob: &Bound<'_, PyAny>,
        transmat: &Bound<'_, PyAny>,
        means: &Bound<'_, PyAny>,
        covars: &Bound<'_, PyAny>,
        covariance_type: &str,
    ) -> PyResult<Self> {
        let (start, trans) = chain(startprob, transmat)?;
        let (m, ms) = convert::float_values(means, "means_", 2)?;
        let (k, f) = (ms[0], ms[1]);
        let means = mat(&m, k, f);
        let cov = covariance(covariance_type)?;
        let ndim = match cov {
            Covariance::Spherical => 1,
            Covariance::Diag | Covariance::Tied => 2,
            _ => 3,
        };
        let (c, cs) = convert::float_values(covars, "covars_", ndim)?;
        let expected: Vec<usize> = match cov {
            Covariance::Spherical => vec![k],
            Covariance::Diag => vec![k, f],
            Covariance::Tied => vec![f, f],
            _ => vec![k, f, f],
        };
        if cs != expected {
            return Err(value_error(format!(
                "covars_ has shape {cs:?}; a {covariance_type:?} covariance with {k} states and {f} features needs {expected:?}"
            )));
        }
        let g = match cov {
            Covariance::Spherical => Gaussian::spherical(means, &c),
            Covariance::Diag => Gaussian::diag(means, &mat(&c, k, f)),
            Covariance::Tied => Gaussian::tied(means, mat(&c, f, f)),
            _ => Gaussian::full(means, (0..k).map(|j| mat(&c[j * f * f..(j + 1) * f * f], f, f)).collect()),
        }
        .map_err(err)?;
        Ok(Self { hmm: Hmm::new(start, trans, Emission::Gaussian(g)).map_err(err)? })
    }

    /// A categorical model: one `K x symbols` matrix per feature.
    #[staticmethod]
    fn categorical(
        startprob: &Bound<'_, PyAny>,
        transmat: &Bound<'_, PyAny>,
        probs: Vec<Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let (start, trans) = chain(startprob, transmat)?;
        let probs = probs
            .iter()
            .map(|p| {
                let (v, s) = convert::float_values(p, "emissionprob_", 2)?;
                Ok(mat(&v, s[0], s[1]))
            })
            .collect::<PyResult<Vec<_>>>()?;
        let e = Categorical::new(probs).map_err(err)?;
        Ok(Self { hmm: Hmm::new(start, trans, Emission::Categorical(e)).map_err(err)? })
    }

    /// A Poisson model: rates `K x F`.
    #[staticmethod]
    fn poisson(
        startprob: &Bound<'_, PyAny>,
        transmat: &Bound<'_, PyAny>,
        lambdas: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let (start, trans) = chain(startprob, transmat)?;
        let (v, s) = convert::float_values(lambdas, "lambdas_", 2)?;
        let e = Poisson::new(mat(&v, s[0], s[1])).map_err(err)?;
        Ok(Self { hmm: Hmm::new(start, trans, Emission::Poisson(e)).map_err(err)? })
    }

    /// hmm-core's data-driven start (`Kind::initial`): uniform start and
    /// transitions; Gaussian means by k-means, covariances the data's plus
    /// `min_covar`; categorical rows drawn uniformly on the simplex
    /// (`n_symbols` per feature); Poisson rates from a gamma with the
    /// data's moments.
    #[staticmethod]
    #[pyo3(signature = (family, n_components, X, lengths, seed, covariance_type="diag", min_covar=1e-3, n_symbols=None))]
    #[allow(non_snake_case, clippy::too_many_arguments)]
    fn initial(
        family: &str,
        n_components: usize,
        X: &Bound<'_, PyAny>,
        lengths: Option<&Bound<'_, PyAny>>,
        seed: u64,
        covariance_type: &str,
        min_covar: f64,
        n_symbols: Option<Vec<usize>>,
    ) -> PyResult<Self> {
        let recs = recordings(X, lengths)?;
        let f = recs[0].n_features();
        let kind = match family {
            "gaussian" => Kind::Gaussian { covariance: covariance(covariance_type)?, features: f, min_covar },
            "poisson" => Kind::Poisson { features: f },
            "categorical" => {
                Kind::Categorical { symbols: n_symbols.ok_or_else(|| value_error("n_symbols is needed"))? }
            }
            other => return Err(value_error(format!("unknown family {other:?}"))),
        };
        Ok(Self { hmm: Hmm::initial(&kind, n_components, &recs, seed).map_err(err)? })
    }

    /// Total log-likelihood of the sequences.
    #[pyo3(signature = (X, lengths, n_jobs))]
    #[allow(non_snake_case)]
    fn score(&self, X: &Bound<'_, PyAny>, lengths: Option<&Bound<'_, PyAny>>, n_jobs: i64) -> PyResult<f64> {
        let recs = recordings(X, lengths)?;
        let ll = X.py().detach(|| self.hmm.log_likelihoods(&recs, convert::parallelism(n_jobs))).map_err(err)?;
        Ok(ll.iter().sum())
    }

    /// `(log-likelihood, posteriors n_frames x K)`.
    #[pyo3(signature = (X, lengths, n_jobs))]
    #[allow(non_snake_case)]
    fn score_samples<'py>(
        &self,
        X: &Bound<'py, PyAny>,
        lengths: Option<&Bound<'py, PyAny>>,
        n_jobs: i64,
    ) -> PyResult<(f64, Bound<'py, PyArray2<f64>>)> {
        let recs = recordings(X, lengths)?;
        let posts = X.py().detach(|| self.hmm.posteriors(&recs, convert::parallelism(n_jobs))).map_err(err)?;
        let k = self.hmm.n_states();
        let (ll, out, rows) = convert::smoothed_rows(&posts, k);
        Ok((ll, convert::matrix(X.py(), rows, k, out)))
    }

    /// `(log-probability, states)` of the Viterbi paths.
    #[pyo3(signature = (X, lengths, n_jobs))]
    #[allow(non_snake_case)]
    fn viterbi<'py>(
        &self,
        X: &Bound<'py, PyAny>,
        lengths: Option<&Bound<'py, PyAny>>,
        n_jobs: i64,
    ) -> PyResult<(f64, Bound<'py, PyArray1<i64>>)> {
        let recs = recordings(X, lengths)?;
        let paths = X.py().detach(|| self.hmm.viterbi_paths(&recs, convert::parallelism(n_jobs))).map_err(err)?;
        let lp = paths.iter().map(|p| p.log_probability).sum();
        let states: Vec<i64> = paths.iter().flat_map(|p| p.states.iter().map(|&s| s as i64)).collect();
        Ok((lp, PyArray1::from_vec(X.py(), states)))
    }

    /// `(X, states)`: `n_samples` frames of one sequence.
    #[allow(clippy::type_complexity)]
    fn sample<'py>(
        &self,
        py: Python<'py>,
        n_samples: usize,
        seed: u64,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<i64>>)> {
        if n_samples == 0 {
            return Err(value_error("n_samples must be at least 1"));
        }
        let (states, rec) = self.hmm.sample(n_samples, &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
        let f = rec.n_features();
        let values: Vec<f64> = (0..n_samples).flat_map(|t| rec.frame(t).to_vec()).collect();
        Ok((
            convert::matrix(py, n_samples, f, values),
            PyArray1::from_vec(py, states.iter().map(|&v| v as i64).collect()),
        ))
    }

    /// hmmlearn's EM loop from this model: E-step, M-step of the
    /// parameters `params` names (`s`, `t`, and `m` `c` / `e` / `l`), stop
    /// after the M-step whose log-likelihood gained less than `tol` on the
    /// one before. `start_prior` and `transmat_prior`: a Dirichlet
    /// parameter per start and per transition entry (row-major). Returns
    /// `(model, history, converged)`.
    #[pyo3(signature = (X, lengths, n_iter, tol, params, priors, start_prior, transmat_prior, n_jobs))]
    #[allow(non_snake_case, clippy::too_many_arguments)]
    fn fit(
        &self,
        X: &Bound<'_, PyAny>,
        lengths: Option<&Bound<'_, PyAny>>,
        n_iter: usize,
        tol: f64,
        params: &str,
        priors: std::collections::HashMap<String, f64>,
        start_prior: Vec<f64>,
        transmat_prior: Vec<f64>,
        n_jobs: i64,
    ) -> PyResult<(Self, Vec<f64>, bool)> {
        let recs = recordings(X, lengths)?;
        let k = self.hmm.n_states();
        let entries = |name: &str, v: &[f64], rows: usize, cols: usize| -> PyResult<Mat<f64>> {
            if v.len() != rows * cols {
                return Err(value_error(format!("{name} has {} values, expected {}", v.len(), rows * cols)));
            }
            Ok(Mat::from_fn(rows, cols, |i, j| v[i * cols + j]))
        };
        let get = |name: &str, default: f64| -> PyResult<f64> {
            let v = priors.get(name).copied().unwrap_or(default);
            if v.is_finite() { Ok(v) } else { Err(value_error(format!("{name} = {v} must be finite"))) }
        };
        let mut pr = Priors::default();
        let mut g = GaussianPriors::default();
        g.means_prior = get("means_prior", g.means_prior)?;
        g.means_weight = get("means_weight", g.means_weight)?;
        g.covars_prior = get("covars_prior", g.covars_prior)?;
        g.covars_weight = get("covars_weight", g.covars_weight)?;
        pr.gaussian = g;
        pr.categorical = get("emissionprob_prior", pr.categorical)?;
        pr.poisson = (get("lambdas_prior", pr.poisson.0)?, get("lambdas_weight", pr.poisson.1)?);
        let has = |c: char| params.contains(c);
        let learn = HmmLearn {
            start: has('s'),
            transitions: has('t'),
            emission: match self.hmm.emission() {
                Emission::Gaussian(_) => EmissionLearn { means: has('m'), covariances: has('c') },
                Emission::Categorical(_) => EmissionLearn { means: has('e'), covariances: false },
                _ => EmissionLearn { means: has('l'), covariances: false },
            },
        };
        let cfg = HmmFitConfig::new()
            .with_priors(pr)
            .with_dirichlet_entries(
                Dirichlet::Entries(entries("startprob_prior", &start_prior, 1, k)?),
                Dirichlet::Entries(entries("transmat_prior", &transmat_prior, k, k)?),
            )
            .with_learn(learn)
            .with_parallelism(convert::parallelism(n_jobs));
        let (hmm, history, converged) = X
            .py()
            .detach(|| {
                crate::hmm::hmmlearn_loop(self.hmm.clone(), n_iter, tol, |m| {
                    let step = m.em_step(&recs, &cfg)?;
                    Ok::<_, hmm_core::HmmError>((step.model, step.log_likelihood))
                })
            })
            .map_err(err)?;
        Ok((Self { hmm }, history, converged))
    }

    /// The model file (hmm-core's versioned JSON).
    fn to_json(&self) -> String {
        self.hmm.to_json()
    }

    /// Writes the model file atomically.
    fn save(&self, path: std::path::PathBuf) -> PyResult<()> {
        convert::write_file(&path.to_string_lossy(), &self.hmm.to_json())
    }

    /// Reads a model file; returns `(family, covariance_type or None,
    /// model)`.
    #[staticmethod]
    fn load(path: std::path::PathBuf) -> PyResult<(String, Option<String>, Self)> {
        let path = &*path.to_string_lossy();
        let hmm = Hmm::from_json(&convert::read_file(path)?).map_err(|e| value_error(format!("{path}: {e}")))?;
        let (family, cov) = match hmm.emission() {
            Emission::Gaussian(g) => (
                "gaussian",
                Some(match g.covariance() {
                    Covariance::Spherical => "spherical",
                    Covariance::Diag => "diag",
                    Covariance::Tied => "tied",
                    _ => "full",
                }),
            ),
            Emission::Categorical(_) => ("categorical", None),
            Emission::Poisson(_) => ("poisson", None),
            _ => return Err(value_error(format!("{path}: a model of another family (load it with BernoulliHMM)"))),
        };
        Ok((family.to_owned(), cov.map(str::to_owned), Self { hmm }))
    }

    /// Start probabilities.
    fn startprob<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.hmm.start().to_vec())
    }

    /// Transition matrix.
    fn transmat<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let k = self.hmm.n_states();
        let t = self.hmm.transitions();
        convert::matrix(py, k, k, (0..k * k).map(|x| t[(x / k, x % k)]).collect())
    }

    /// Gaussian means, `K x F`.
    fn means<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let m = self.gaussian_part()?.means();
        let (k, f) = (m.nrows(), m.ncols());
        Ok(convert::matrix(py, k, f, (0..k * f).map(|x| m[(x / f, x % f)]).collect()))
    }

    /// Gaussian covariances as hmmlearn stores them for the type
    /// (`full=True`: every state's `F x F`, whatever the type).
    #[pyo3(signature = (full=false))]
    fn covars<'py>(&self, py: Python<'py>, full: bool) -> PyResult<Bound<'py, PyAny>> {
        let g = self.gaussian_part()?;
        let c = g.covars();
        let (k, f) = (c.len(), g.means().ncols());
        let out = match g.covariance() {
            _ if full => Array3::from_shape_fn((k, f, f), |(j, a, b)| c[j][(a, b)]).into_pyarray(py).into_any(),
            Covariance::Spherical => PyArray1::from_vec(py, c.iter().map(|m| m[(0, 0)]).collect()).into_any(),
            Covariance::Diag => Array2::from_shape_fn((k, f), |(j, a)| c[j][(a, a)]).into_pyarray(py).into_any(),
            Covariance::Tied => Array2::from_shape_fn((f, f), |(a, b)| c[0][(a, b)]).into_pyarray(py).into_any(),
            _ => Array3::from_shape_fn((k, f, f), |(j, a, b)| c[j][(a, b)]).into_pyarray(py).into_any(),
        };
        Ok(out)
    }

    /// Categorical probabilities, one `K x symbols` array per feature.
    fn emissionprob<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyArray2<f64>>>> {
        let Emission::Categorical(c) = self.hmm.emission() else { return Err(value_error("not a categorical model")) };
        Ok(c.probabilities()
            .iter()
            .map(|p| {
                let (k, s) = (p.nrows(), p.ncols());
                convert::matrix(py, k, s, (0..k * s).map(|x| p[(x / s, x % s)]).collect())
            })
            .collect())
    }

    /// Poisson rates, `K x F`.
    fn lambdas<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let Emission::Poisson(p) = self.hmm.emission() else { return Err(value_error("not a Poisson model")) };
        let r = p.rates();
        let (k, f) = (r.nrows(), r.ncols());
        Ok(convert::matrix(py, k, f, (0..k * f).map(|x| r[(x / f, x % f)]).collect()))
    }
}
