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

use crate::{BernoulliHmm, HmmError};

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
