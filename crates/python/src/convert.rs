//! numpy in, numpy out: checked conversions between Python values and the
//! crates' types. Every bad input is a `ValueError` (or `TypeError` for a
//! wrong kind of object) whose message names the argument and the place.

use hmm_core::Sequence;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// A `ValueError` with this message.
pub fn value_error(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

/// Any error of the crates, as a `ValueError` with its message.
pub fn err<E: std::fmt::Display>(e: E) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// `obj` as a C-contiguous float64 array of `ndim` dimensions (numbers of
/// any dtype, lists too); `ValueError` for anything else.
fn float_array<'py>(obj: &Bound<'py, PyAny>, what: &str, ndim: usize) -> PyResult<Bound<'py, PyAny>> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let arr = np.call_method1("asarray", (obj,)).map_err(|e| value_error(format!("{what} is not an array: {e}")))?;
    let kind: String = arr.getattr("dtype")?.getattr("kind")?.extract()?;
    if !matches!(kind.as_str(), "b" | "i" | "u" | "f") {
        let dtype = arr.getattr("dtype")?.str()?.to_string();
        return Err(value_error(format!("{what} has dtype {dtype}; expected bool, integers or floats")));
    }
    let got: usize = arr.getattr("ndim")?.extract()?;
    if got != ndim {
        let shape = arr.getattr("shape")?.str()?.to_string();
        return Err(value_error(format!("{what} must be a {ndim}-D array, got shape {shape}")));
    }
    np.call_method1("ascontiguousarray", (arr, "float64"))
}

/// A 2-D array of 0s and 1s: `(values row-major, rows, columns)`.
pub fn binary_matrix(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(Vec<u8>, usize, usize)> {
    let arr = float_array(obj, what, 2)?;
    let arr = arr.cast_into::<PyArray2<f64>>()?;
    let ro = arr.readonly();
    let view = ro.as_array();
    let (rows, cols) = view.dim();
    let mut out = Vec::with_capacity(rows * cols);
    for ((r, c), &v) in view.indexed_iter() {
        out.push(match v {
            0.0 => 0,
            1.0 => 1,
            x if x.is_nan() => return Err(value_error(format!("{what}[{r}, {c}] is NaN; values must be 0 or 1"))),
            x => return Err(value_error(format!("{what}[{r}, {c}] = {x}; values must be 0 or 1"))),
        });
    }
    if cols == 0 {
        return Err(value_error(format!("{what} has no columns (features)")));
    }
    Ok((out, rows, cols))
}

/// A 1-D or 2-D array of finite floats, row-major, with its shape.
pub fn float_values(obj: &Bound<'_, PyAny>, what: &str, ndim: usize) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let arr = float_array(obj, what, ndim)?;
    let shape: Vec<usize> = arr.getattr("shape")?.extract()?;
    let flat = arr.call_method0("ravel")?.cast_into::<PyArray1<f64>>()?;
    let v: Vec<f64> = flat.readonly().as_slice()?.to_vec();
    if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        return Err(value_error(format!("{what} has {x} at flat index {i}; values must be finite")));
    }
    Ok((v, shape))
}

/// A 2-D array of floats with `NaN` for missing values (no infinities):
/// `(values row-major, rows, columns)`.
pub fn float_matrix_with_nan(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(Vec<f64>, usize, usize)> {
    let arr = float_array(obj, what, 2)?.cast_into::<PyArray2<f64>>()?;
    let ro = arr.readonly();
    let view = ro.as_array();
    let (rows, cols) = view.dim();
    if cols == 0 {
        return Err(value_error(format!("{what} has no columns (features)")));
    }
    let mut out = Vec::with_capacity(rows * cols);
    for ((r, c), &v) in view.indexed_iter() {
        if v.is_infinite() {
            return Err(value_error(format!("{what}[{r}, {c}] = {v}; values must be finite or NaN (missing)")));
        }
        out.push(v);
    }
    Ok((out, rows, cols))
}

/// Sequence lengths: `None` is one sequence of every row.
pub fn lengths(obj: Option<&Bound<'_, PyAny>>, rows: usize) -> PyResult<Vec<usize>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        if rows == 0 {
            return Err(value_error("X has no rows"));
        }
        return Ok(vec![rows]);
    };
    let (v, _) = float_values(obj, "lengths", 1)?;
    let mut out = Vec::with_capacity(v.len());
    for (i, &x) in v.iter().enumerate() {
        if x.fract() != 0.0 || x < 1.0 {
            return Err(value_error(format!("lengths[{i}] = {x}; every length must be a whole number >= 1")));
        }
        out.push(x as usize);
    }
    let total: usize = out.iter().sum();
    if total != rows {
        return Err(value_error(format!("lengths sum to {total}, but X has {rows} rows")));
    }
    Ok(out)
}

/// `X` and `lengths` as sequences.
pub fn sequences(x: &Bound<'_, PyAny>, lens: Option<&Bound<'_, PyAny>>) -> PyResult<(Vec<Sequence>, usize)> {
    let (values, rows, f) = binary_matrix(x, "X")?;
    let lens = lengths(lens, rows)?;
    let mut out = Vec::with_capacity(lens.len());
    let mut at = 0;
    for l in lens {
        out.push(Sequence::new(f, values[at * f..(at + l) * f].to_vec()).map_err(err)?);
        at += l;
    }
    Ok((out, f))
}

/// Label rows of every sequence, cut from `Y` like `X`.
pub fn label_rows(y: &Bound<'_, PyAny>, seqs: &[Sequence], n_behaviours: usize) -> PyResult<Vec<Vec<Vec<bool>>>> {
    let lens: Vec<usize> = seqs.iter().map(Sequence::len).collect();
    label_rows_by_length(y, &lens, n_behaviours)
}

/// Label rows of sequences of lengths `lens`, cut from `Y`.
pub fn label_rows_by_length(
    y: &Bound<'_, PyAny>,
    lens: &[usize],
    n_behaviours: usize,
) -> PyResult<Vec<Vec<Vec<bool>>>> {
    let (values, rows, u) = binary_matrix(y, "Y")?;
    let total: usize = lens.iter().sum();
    if rows != total {
        return Err(value_error(format!("Y has {rows} rows, X has {total}")));
    }
    if u != n_behaviours {
        return Err(value_error(format!("Y has {u} columns for {n_behaviours} behaviours")));
    }
    let mut out = Vec::with_capacity(lens.len());
    let mut at = 0;
    for &l in lens {
        out.push((at..at + l).map(|t| values[t * u..(t + 1) * u].iter().map(|&v| v == 1).collect()).collect());
        at += l;
    }
    Ok(out)
}

/// A row-major `rows x cols` matrix as a numpy array.
pub fn matrix<'py>(py: Python<'py>, rows: usize, cols: usize, v: Vec<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_vec((rows, cols), v).expect("rows x cols values").into_pyarray(py)
}

/// One frame for an online predictor: a 1-D array of 0s and 1s.
pub fn frame(obj: &Bound<'_, PyAny>, n_features: usize) -> PyResult<Vec<u8>> {
    let (v, _) = float_values(obj, "frame", 1)?;
    if v.len() != n_features {
        return Err(value_error(format!("frame has {} features, the model has {n_features}", v.len())));
    }
    v.iter()
        .enumerate()
        .map(|(i, &x)| match x {
            0.0 => Ok(0),
            1.0 => Ok(1),
            x => Err(value_error(format!("frame[{i}] = {x}; values must be 0 or 1"))),
        })
        .collect()
}

/// One frame for an online predictor of real values: a 1-D array, NaN
/// where a value is missing.
pub fn float_frame(obj: &Bound<'_, PyAny>, n_features: usize) -> PyResult<Vec<f64>> {
    let (v, _, f) = float_matrix_with_nan(&obj.py().import("numpy")?.call_method1("atleast_2d", (obj,))?, "frame")?;
    if f != n_features || v.len() != n_features {
        return Err(value_error(format!("frame has {} values, the model has {n_features} features", v.len())));
    }
    Ok(v)
}

/// `n_jobs` as hmm-core's parallelism: 1 or 0 one thread, a negative
/// number every core, `n` that many threads.
pub fn parallelism(n_jobs: i64) -> hmm_core::Par {
    match n_jobs {
        1 | 0 => hmm_core::Par::Seq,
        n if n < 0 => hmm_core::Par::rayon(0),
        n => hmm_core::Par::rayon(n as usize),
    }
}

/// The smoothed marginals of every sequence, row-major, one row per frame
/// (`rows x k`), and the total log-likelihood.
pub fn smoothed_rows(posts: &[hmm_core::Posterior], k: usize) -> (f64, Vec<f64>, usize) {
    let rows: usize = posts.iter().map(|p| p.smoothed.nrows()).sum();
    let mut out = Vec::with_capacity(rows * k);
    for p in posts {
        for t in 0..p.smoothed.nrows() {
            out.extend((0..k).map(|j| p.smoothed[(t, j)]));
        }
    }
    (posts.iter().map(|p| p.log_likelihood).sum(), out, rows)
}

/// A seed from `random_state` (an int), or from the operating system when `None`.
pub fn seed(py: Python<'_>, random_state: Option<u64>) -> PyResult<u64> {
    match random_state {
        Some(s) => Ok(s),
        None => {
            let bytes: Vec<u8> = py.import("os")?.call_method1("urandom", (8,))?.extract()?;
            Ok(bytes.iter().fold(0u64, |a, &b| a << 8 | u64::from(b)))
        }
    }
}

/// Reads a whole text file; `FileNotFoundError`/`OSError` name the path.
pub fn read_file(path: &str) -> PyResult<String> {
    std::fs::read_to_string(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            pyo3::exceptions::PyFileNotFoundError::new_err(format!("{path}: {e}"))
        } else {
            pyo3::exceptions::PyOSError::new_err(format!("{path}: {e}"))
        }
    })
}

/// Writes a file atomically and durably (`atomic-write-file`, as both
/// binaries do: a temporary file, synced, renamed over the target, the folder
/// synced): never half-written.
pub fn write_file(path: &str, text: &str) -> PyResult<()> {
    use std::io::Write as _;
    let io = |e: std::io::Error| pyo3::exceptions::PyOSError::new_err(format!("{path}: {e}"));
    let mut file = atomic_write_file::AtomicWriteFile::open(path).map_err(io)?;
    file.write_all(text.as_bytes()).map_err(io)?;
    file.commit().map_err(io)
}

/// `{name: value}` of behaviour probabilities.
pub fn behaviour_dict<'py>(
    py: Python<'py>,
    names: &[String],
    values: &[f64],
) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
    let out = pyo3::types::PyDict::new(py);
    for (n, v) in names.iter().zip(values) {
        out.set_item(n, v)?;
    }
    Ok(out)
}
