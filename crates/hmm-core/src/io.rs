//! Saving and loading models as versioned JSON (feature `serde`).
//!
//! The file is an object in probability space:
//!
//! ```json
//! {
//!   "format": "hmm-core/bernoulli-hmm",
//!   "version": 1,
//!   "n_states": 2,
//!   "n_features": 1,
//!   "start": [0.5, 0.5],
//!   "transitions": [[0.7, 0.3], [0.3, 0.7]],
//!   "emission": [[0.9], [0.2]]
//! }
//! ```
//!
//! `transitions[i][j]` = P(next = j | current = i); `emission[k][f]` =
//! P(feature f = 1 | state k). Numbers are written in shortest round-trip
//! form, so saving and loading gives back the identical model. Unknown
//! fields, another format or version, inconsistent sizes and invalid
//! probabilities are errors that say what is wrong.

use serde::{Deserialize, Serialize};

use crate::emission::{Bernoulli, Categorical, Covariance, Emission, Gaussian, Poisson};
use crate::{BernoulliHmm, Hmm, HmmError};

/// The `format` field of a model file.
pub const FORMAT: &str = "hmm-core/bernoulli-hmm";
/// The current `version` of the model file.
pub const VERSION: u32 = 1;

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    format: String,
    version: u32,
    n_states: usize,
    n_features: usize,
    start: Vec<f64>,
    transitions: Vec<Vec<f64>>,
    emission: Vec<Vec<f64>>,
}

impl From<&BernoulliHmm> for ModelFile {
    fn from(m: &BernoulliHmm) -> Self {
        let (k, f) = (m.n_states(), m.n_features());
        Self {
            format: FORMAT.to_owned(),
            version: VERSION,
            n_states: k,
            n_features: f,
            start: m.start().to_vec(),
            transitions: (0..k).map(|i| (0..k).map(|j| m.transitions()[(i, j)]).collect()).collect(),
            emission: (0..k).map(|i| (0..f).map(|j| m.emission()[(i, j)]).collect()).collect(),
        }
    }
}

impl TryFrom<ModelFile> for BernoulliHmm {
    type Error = HmmError;
    fn try_from(file: ModelFile) -> Result<Self, HmmError> {
        let fmt = |message: String| HmmError::Format { message };
        if file.format != FORMAT {
            return Err(fmt(format!("`format` is {:?}, expected {FORMAT:?}", file.format)));
        }
        if file.version != VERSION {
            return Err(fmt(format!("`version` {} is not supported (this build reads {VERSION})", file.version)));
        }
        if file.start.len() != file.n_states {
            return Err(fmt(format!("`start` has {} entries, `n_states` is {}", file.start.len(), file.n_states)));
        }
        if file.emission.len() != file.n_states {
            return Err(fmt(format!("`emission` has {} rows, `n_states` is {}", file.emission.len(), file.n_states)));
        }
        if let Some((i, r)) = file.emission.iter().enumerate().find(|(_, r)| r.len() != file.n_features) {
            return Err(fmt(format!(
                "`emission` row {i} has {} entries, `n_features` is {}",
                r.len(),
                file.n_features
            )));
        }
        if let Some((i, r)) = file.transitions.iter().enumerate().find(|(_, r)| r.len() != file.n_states) {
            return Err(fmt(format!("`transitions` row {i} has {} entries, `n_states` is {}", r.len(), file.n_states)));
        }
        BernoulliHmm::from_rows(&file.start, &file.transitions, &file.emission)
    }
}

impl Serialize for BernoulliHmm {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        ModelFile::from(self).serialize(s)
    }
}

impl<'de> Deserialize<'de> for BernoulliHmm {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let file = ModelFile::deserialize(d)?;
        BernoulliHmm::try_from(file).map_err(serde::de::Error::custom)
    }
}

impl BernoulliHmm {
    /// The model as pretty-printed JSON (see the module docs for the schema).
    #[must_use]
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(&ModelFile::from(self)).expect("a model always serialises")
    }

    /// Reads a model from JSON.
    ///
    /// # Errors
    /// [`HmmError::Format`] for malformed JSON (with line and column) or an
    /// inconsistent file, or the validation errors of [`BernoulliHmm::new`].
    pub fn from_json(text: &str) -> Result<Self, HmmError> {
        let file: ModelFile = serde_json::from_str(text).map_err(|e| HmmError::Format { message: e.to_string() })?;
        Self::try_from(file)
    }
}

/// The `format` field of an [`crate::Hmm`] file.
pub const HMM_FORMAT: &str = "hmm-core/hmm";
/// The current `version` of the [`crate::Hmm`] file.
pub const HMM_VERSION: u32 = 1;

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct HmmFile {
    format: String,
    version: u32,
    n_states: usize,
    start: Vec<f64>,
    transitions: Vec<Vec<f64>>,
    emission: EmissionFile,
}

/// An emission family as stored: its parameters in the shapes hmmlearn
/// keeps them (`covars` by covariance type).
#[derive(Serialize, Deserialize)]
#[serde(tag = "family", rename_all = "lowercase", deny_unknown_fields)]
enum EmissionFile {
    Bernoulli { probabilities: Vec<Vec<f64>> },
    Categorical { probabilities: Vec<Vec<Vec<f64>>> },
    Gaussian { covariance: String, means: Vec<Vec<f64>>, covars: serde_json::Value },
    Poisson { rates: Vec<Vec<f64>> },
    Independent { blocks: Vec<EmissionFile> },
}

fn format_error(message: String) -> HmmError {
    HmmError::Format { message }
}

/// Rows of equal length as a matrix (`what` names them in errors).
fn matrix(what: &str, rows: &[Vec<f64>]) -> Result<faer::Mat<f64>, HmmError> {
    let cols = rows.first().map_or(0, Vec::len);
    if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != cols) {
        return Err(format_error(format!("`{what}` row {i} has {} entries, row 0 has {cols}", r.len())));
    }
    Ok(faer::Mat::from_fn(rows.len(), cols, |i, j| rows[i][j]))
}

fn rows(m: faer::MatRef<'_, f64>) -> Vec<Vec<f64>> {
    (0..m.nrows()).map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect()).collect()
}

impl From<&Emission> for EmissionFile {
    fn from(e: &Emission) -> Self {
        match e {
            Emission::Bernoulli(b) => Self::Bernoulli { probabilities: rows(b.probabilities()) },
            Emission::Categorical(c) => {
                Self::Categorical { probabilities: c.probabilities().iter().map(|p| rows(p.as_ref())).collect() }
            }
            Emission::Poisson(p) => Self::Poisson { rates: rows(p.rates()) },
            Emission::Gaussian(g) => {
                let c = g.covars();
                let f = g.means().ncols();
                let (name, covars) = match g.covariance() {
                    Covariance::Spherical => {
                        ("spherical", serde_json::json!(c.iter().map(|m| m[(0, 0)]).collect::<Vec<_>>()))
                    }
                    Covariance::Diag => (
                        "diag",
                        serde_json::json!(
                            c.iter().map(|m| (0..f).map(|a| m[(a, a)]).collect::<Vec<_>>()).collect::<Vec<_>>()
                        ),
                    ),
                    Covariance::Tied => ("tied", serde_json::json!(rows(c[0].as_ref()))),
                    _ => ("full", serde_json::json!(c.iter().map(|m| rows(m.as_ref())).collect::<Vec<_>>())),
                };
                Self::Gaussian { covariance: name.to_owned(), means: rows(g.means()), covars }
            }
            Emission::Independent(blocks) => Self::Independent { blocks: blocks.iter().map(Self::from).collect() },
        }
    }
}

impl TryFrom<EmissionFile> for Emission {
    type Error = HmmError;
    fn try_from(file: EmissionFile) -> Result<Self, HmmError> {
        Ok(match file {
            EmissionFile::Bernoulli { probabilities } => {
                Emission::Bernoulli(Bernoulli::new(matrix("probabilities", &probabilities)?)?)
            }
            EmissionFile::Categorical { probabilities } => Emission::Categorical(Categorical::new(
                probabilities.iter().map(|p| matrix("probabilities", p)).collect::<Result<_, _>>()?,
            )?),
            EmissionFile::Poisson { rates } => Emission::Poisson(Poisson::new(matrix("rates", &rates)?)?),
            EmissionFile::Gaussian { covariance, means, covars } => {
                let means = matrix("means", &means)?;
                let bad = |e: serde_json::Error| format_error(format!("`covars` of a {covariance} covariance: {e}"));
                Emission::Gaussian(match covariance.as_str() {
                    "spherical" => {
                        Gaussian::spherical(means, &serde_json::from_value::<Vec<f64>>(covars).map_err(bad)?)?
                    }
                    "diag" => {
                        let v: Vec<Vec<f64>> = serde_json::from_value(covars).map_err(bad)?;
                        Gaussian::diag(means, &matrix("covars", &v)?)?
                    }
                    "tied" => {
                        let v: Vec<Vec<f64>> = serde_json::from_value(covars).map_err(bad)?;
                        Gaussian::tied(means, matrix("covars", &v)?)?
                    }
                    "full" => {
                        let v: Vec<Vec<Vec<f64>>> = serde_json::from_value(covars).map_err(bad)?;
                        Gaussian::full(means, v.iter().map(|m| matrix("covars", m)).collect::<Result<_, _>>()?)?
                    }
                    other => {
                        return Err(format_error(format!(
                            "`covariance` is {other:?}, expected \"spherical\", \"diag\", \"full\" or \"tied\""
                        )));
                    }
                })
            }
            EmissionFile::Independent { blocks } => {
                Emission::independent(blocks.into_iter().map(Emission::try_from).collect::<Result<_, _>>()?)?
            }
        })
    }
}

impl Hmm {
    /// The model as pretty-printed JSON: `{"format": "hmm-core/hmm",
    /// "version": 1, "n_states", "start", "transitions", "emission"}`, the
    /// emission an object tagged by `"family"` (`"bernoulli"`:
    /// `probabilities` `K x F`; `"categorical"`: `probabilities`, one `K x
    /// symbols` per feature; `"gaussian"`: `covariance`, `means` `K x F` and
    /// `covars` in the type's shape, `K` spherical, `K x F` diag, `F x F`
    /// tied, `K x F x F` full; `"poisson"`: `rates` `K x F`;
    /// `"independent"`: `blocks`). Numbers round-trip exactly.
    #[must_use]
    pub fn to_json(&self) -> String {
        let k = self.n_states();
        let file = HmmFile {
            format: HMM_FORMAT.to_owned(),
            version: HMM_VERSION,
            n_states: k,
            start: self.start().to_vec(),
            transitions: rows(self.transitions()),
            emission: EmissionFile::from(self.emission()),
        };
        serde_json::to_string_pretty(&file).expect("a model always serialises")
    }

    /// Reads a model written by [`Hmm::to_json`], or a
    /// [`BernoulliHmm`] file (format `hmm-core/bernoulli-hmm`, which
    /// becomes a Bernoulli emission).
    ///
    /// # Errors
    /// [`HmmError::Format`] for malformed JSON (with line and column),
    /// another format or version, or inconsistent sizes; the validation
    /// errors of the constructors.
    pub fn from_json(text: &str) -> Result<Self, HmmError> {
        let value: serde_json::Value = serde_json::from_str(text).map_err(|e| format_error(e.to_string()))?;
        if value.get("format").and_then(serde_json::Value::as_str) == Some(FORMAT) {
            let b = BernoulliHmm::from_json(text)?;
            let e = Emission::Bernoulli(Bernoulli::new(b.emission().to_owned())?);
            return Hmm::new(b.start().to_vec(), b.transitions().to_owned(), e);
        }
        let file: HmmFile = serde_json::from_value(value).map_err(|e| format_error(e.to_string()))?;
        if file.format != HMM_FORMAT {
            return Err(format_error(format!(
                "`format` is {:?}, expected {HMM_FORMAT:?} (or {FORMAT:?})",
                file.format
            )));
        }
        if file.version != HMM_VERSION {
            return Err(format_error(format!(
                "`version` {} is not supported (this build reads {HMM_VERSION})",
                file.version
            )));
        }
        if file.start.len() != file.n_states || file.transitions.len() != file.n_states {
            return Err(format_error(format!(
                "`start` has {} entries and `transitions` {} rows, `n_states` is {}",
                file.start.len(),
                file.transitions.len(),
                file.n_states
            )));
        }
        let transitions = matrix("transitions", &file.transitions)?;
        Hmm::new(file.start, transitions, Emission::try_from(file.emission)?)
    }
}
