//! The `supportive` Python package: thin PyO3 bindings over the workspace's
//! crates (the Rust crates are the single source of behaviour).
//!
//! * `BernoulliHMM`: `hmm-core`'s dense model with hmmlearn's API.
//! * `_FamilyModel`: `hmm-core`'s `Hmm` (any emission family, missing
//!   values) behind the Python classes `GaussianHMM`, `CategoricalHMM`,
//!   `PoissonHMM` (`supportive/_families.py`).
//! * `BehaviourModel`, `OnlinePredictor`, `decide`, `count_errors`: `labels`.
//! * `Task`, `simulate`, `signatures`, `BayesFloor`: `htm`, `obsgen`, `labels`.
//! * `TaskHMM`, `TaskOnlinePredictor`: `task-hmm`.
//!
//! numpy arrays in and out; the GIL is released during fits and batch
//! inference; bad input raises `ValueError` (`FileNotFoundError`/`OSError`
//! for files, `AttributeError` for parameters not yet fitted) naming the problem.

mod convert;
mod families;
mod hmm;
mod labels;
mod task;

use pyo3::prelude::*;

#[pymodule]
fn _supportive(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<hmm::BernoulliHMM>()?;
    m.add_class::<hmm::Monitor>()?;
    m.add_class::<families::FamilyModel>()?;
    m.add_class::<labels::BehaviourModel>()?;
    m.add_class::<labels::OnlinePredictor>()?;
    m.add_function(wrap_pyfunction!(labels::decide, m)?)?;
    m.add_function(wrap_pyfunction!(labels::count_errors, m)?)?;
    m.add_function(wrap_pyfunction!(labels::due_within, m)?)?;
    m.add_function(wrap_pyfunction!(labels::per_step_weights, m)?)?;
    m.add_class::<task::Task>()?;
    m.add_function(wrap_pyfunction!(task::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(task::signatures, m)?)?;
    m.add_class::<task::BayesFloor>()?;
    m.add_class::<task::TaskHMM>()?;
    m.add_class::<task::TaskOnlinePredictor>()?;
    Ok(())
}
