//! The learned-leaves file (feature `serde`): versioned JSON, in
//! docs/FORMATS.md of the workspace.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::{
    Behaviours, DurationKind, Ending, LeafParams, Leaves, MixedSignatures, PerState, SignatureKind, StateKey,
    TaskHmmError, TrainedOn, Variances,
};

/// The `format` field of a learned-leaves file.
pub const FORMAT: &str = "task-hmm/leaves";
/// The current `version` of the file (versions 1, without deviation rates,
/// 2, without `duration_kind`, 3, without Gaussian signatures, 4, without
/// deviation rates of Gaussian signatures, 5, without mixed ones, and 6,
/// without the robust model's `ending`, are read too).
pub const VERSION: u32 = 7;

/// What a learned-leaves file holds: the leaves, and their behaviours once
/// labeled demos have been seen.
#[derive(Debug, Clone, PartialEq)]
pub struct LeafModel {
    /// Signatures and self-transitions.
    pub leaves: Leaves,
    /// Behaviours (after labeling).
    pub behaviours: Option<Behaviours>,
    /// How the robust model reads recordings ([`crate::TaskHmm::with_ending`]:
    /// the fit's, so that a model loaded back and laid out with it is the
    /// one fitted). [`Ending::Open`] for the strict model (it has no end
    /// state) and for files before version 7.
    pub ending: Ending,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    format: String,
    version: u32,
    n_features: usize,
    trained_on: FileTrainedOn,
    /// Signature of the start row; `null` for data without one.
    start_row: Option<Vec<f64>>,
    duration_states: usize,
    /// What each leaf's `stay` describes: `counts` or `phases` (version 3;
    /// absent: `counts`).
    #[serde(default)]
    duration_kind: Option<String>,
    leaves: BTreeMap<String, FileLeaf>,
    /// The start row's variances, with Gaussian signatures (version 4).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    start_row_variance: Option<Vec<f64>>,
    /// `bernoulli` or `gaussian` (version 4; absent: `bernoulli`), or
    /// `categorical` or `poisson` (version 5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    signatures: Option<String>,
    /// Each feature's symbols, with categorical signatures (version 5);
    /// each categorical feature's, with mixed ones (version 6).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    symbols: Option<Vec<usize>>,
    /// The blocks of mixed signatures, `[kind, features]` in feature order
    /// (version 6).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    blocks: Option<Vec<(String, usize)>>,
    /// The robust model's deviation rates (version 2; absent: the strict model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    deviations: Option<crate::deviations::DeviationRates>,
    /// How the robust model reads recordings, `task` or `open` (version 7;
    /// absent: `open`; only with `deviations`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    ending: Option<String>,
    behaviours: Option<FileBehaviours>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileTrainedOn {
    task: String,
    canonical: String,
    symmetries: Vec<Vec<(String, String)>>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileLeaf {
    signature: Vec<f64>,
    /// A Gaussian signature's variances (version 4).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    variance: Option<Vec<f64>>,
    stay: Vec<f64>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileBehaviours {
    names: Vec<String>,
    start_row: Vec<f64>,
    leaves: BTreeMap<String, Vec<f64>>,
    unvisited: Vec<String>,
    states: Option<FileStates>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileStates {
    task: String,
    canonical: String,
    rows: Vec<FileState>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileState {
    done: Vec<String>,
    leaf: Option<String>,
    probabilities: Vec<f64>,
}

impl LeafModel {
    /// The leaves laid out on `task` (the training task or another built
    /// from the same leaves), reading recordings as the file says.
    ///
    /// # Errors
    /// As [`crate::TaskHmm::new`].
    pub fn laid_out_on(&self, task: &htm::Task) -> Result<crate::TaskHmm, TaskHmmError> {
        crate::TaskHmm::reading(task, &self.leaves, self.ending)
    }

    /// The file as pretty-printed JSON; numbers in shortest round-trip
    /// form, so a saved model loads back identical.
    #[must_use]
    pub fn to_json(&self) -> String {
        let l = &self.leaves;
        let t = l.trained_on();
        let file = File {
            format: FORMAT.to_owned(),
            version: VERSION,
            n_features: l.n_features(),
            trained_on: FileTrainedOn {
                task: t.task.clone(),
                canonical: t.canonical.clone(),
                symmetries: t.symmetries.clone(),
            },
            start_row: l.start_row().map(<[f64]>::to_vec),
            duration_states: l.duration_states(),
            duration_kind: Some(l.duration_kind().name().to_owned()),
            leaves: l
                .leaves()
                .iter()
                .map(|(n, p)| {
                    let variance = l.variances().and_then(|v| v.leaves.get(n).cloned());
                    (n.clone(), FileLeaf { signature: p.signature.clone(), variance, stay: p.stay.clone() })
                })
                .collect(),
            start_row_variance: l.variances().and_then(|v| v.start_row.clone()),
            signatures: Some(l.signature_kind().name().to_owned()),
            symbols: l.symbols().map(<[usize]>::to_vec),
            blocks: l.blocks().map(|b| b.iter().map(|&(k, n)| (k.name().to_owned(), n)).collect()),
            deviations: l.deviations().cloned(),
            ending: l.deviations().map(|_| self.ending.name().to_owned()),
            behaviours: self.behaviours.as_ref().map(|b| FileBehaviours {
                names: b.names().to_vec(),
                start_row: b.start().to_vec(),
                leaves: b.per_leaf().clone(),
                unvisited: b.unvisited().to_vec(),
                states: b.per_state().map(|p| FileStates {
                    task: p.task.clone(),
                    canonical: p.canonical.clone(),
                    rows: p
                        .rows
                        .iter()
                        .map(|(k, v)| FileState {
                            done: k.done.clone(),
                            leaf: k.leaf.clone(),
                            probabilities: v.clone(),
                        })
                        .collect(),
                }),
            }),
        };
        serde_json::to_string_pretty(&file).expect("a model always serialises")
    }

    /// Reads [`LeafModel::to_json`] output.
    ///
    /// # Errors
    /// [`TaskHmmError::Format`] for malformed JSON (with line and column),
    /// another format or version; [`TaskHmmError::BadLeaves`] for values
    /// that are not valid.
    pub fn from_json(text: &str) -> Result<Self, TaskHmmError> {
        let fmt = |message: String| TaskHmmError::Format { message };
        let f: File = serde_json::from_str(text).map_err(|e| fmt(e.to_string()))?;
        if f.format != FORMAT {
            return Err(fmt(format!("`format` is {:?}, expected {FORMAT:?}", f.format)));
        }
        if !(1..=VERSION).contains(&f.version)
            || (f.version == 1 && f.deviations.is_some())
            || (f.version < 3 && f.duration_kind.is_some())
            || (f.version < 4 && f.signatures.is_some())
            || (f.version < 5
                && f.deviations.as_ref().is_some_and(|d| d.gaussian.is_some() || d.foreign_rates.is_some()))
            || (f.version < 5 && f.symbols.is_some())
            || (f.version < 6 && f.blocks.is_some())
            || (f.version < 7 && f.ending.is_some())
        {
            return Err(fmt(format!("`version` {} is not supported (this build reads 1 to {VERSION})", f.version)));
        }
        let ending = match f.ending.as_deref().map(str::parse::<Ending>).transpose() {
            Err(e) => return Err(fmt(format!("`ending` is {e}"))),
            Ok(Some(Ending::WithTask)) if f.deviations.is_none() => {
                return Err(fmt("`ending` is the robust model's: the file has no `deviations`".into()));
            }
            Ok(e) => e.unwrap_or(Ending::Open),
        };
        let kind = match f.duration_kind.as_deref() {
            None | Some("counts") => DurationKind::Counts,
            Some("phases") => DurationKind::Phases,
            Some(other) => return Err(fmt(format!("`duration_kind` is {other:?}, expected \"counts\" or \"phases\""))),
        };
        let trained_on = TrainedOn {
            task: f.trained_on.task,
            canonical: f.trained_on.canonical,
            symmetries: f.trained_on.symmetries,
        };
        let mixed = f.signatures.as_deref() == Some("mixed") && f.version >= 6;
        let blocks = match (mixed, f.blocks) {
            (true, Some(b)) => b
                .into_iter()
                .map(|(k, n)| match k.parse::<SignatureKind>() {
                    Ok(kind) => Ok((kind, n)),
                    Err(e) => Err(fmt(format!("`blocks`: {e}"))),
                })
                .collect::<Result<Vec<_>, _>>()?,
            (false, None) => Vec::new(),
            _ => return Err(fmt("`blocks` is given exactly when the signatures are mixed".into())),
        };
        let has = |k: SignatureKind| blocks.iter().any(|b| b.0 == k);
        let (gaussian, categorical, poisson) = match f.signatures.as_deref() {
            None | Some("bernoulli") => (false, false, false),
            Some("gaussian") => (true, false, false),
            Some("categorical") if f.version >= 5 => (false, true, false),
            Some("poisson") if f.version >= 5 => (false, false, true),
            Some("mixed") if mixed => (has(SignatureKind::Gaussian), has(SignatureKind::Categorical), false),
            Some(other) => {
                return Err(fmt(format!(
                    "`signatures` is {other:?}, expected \"bernoulli\", \"gaussian\", (version 5) \"categorical\" or \"poisson\", or (version 6) \"mixed\""
                )));
            }
        };
        if categorical != f.symbols.is_some() {
            return Err(fmt(
                "`symbols` is given exactly when the signatures are categorical or have categorical blocks".into(),
            ));
        }
        let mut variances = BTreeMap::new();
        let mut leaves = BTreeMap::new();
        for (n, l) in f.leaves {
            match (gaussian, l.variance) {
                (true, Some(v)) => {
                    variances.insert(n.clone(), v);
                }
                (false, None) => {}
                (true, None) => return Err(fmt(format!("leaf `{n}` of Gaussian features has no `variance`"))),
                (false, Some(_)) => {
                    return Err(fmt(format!("leaf `{n}` has a `variance` but no feature is Gaussian")));
                }
            }
            leaves.insert(n, LeafParams { signature: l.signature, stay: l.stay });
        }
        if !gaussian && f.start_row_variance.is_some() {
            return Err(fmt("`start_row_variance` is given but no feature is Gaussian".into()));
        }
        let v = gaussian.then_some(Variances { leaves: variances, start_row: f.start_row_variance });
        let leaves = if mixed {
            let m = MixedSignatures { blocks, symbols: f.symbols.unwrap_or_default(), variances: v };
            Leaves::mixed(f.n_features, f.start_row, f.duration_states, leaves, m, trained_on)?
        } else if let Some(v) = v {
            Leaves::gaussian(f.n_features, f.start_row, f.duration_states, leaves, v, trained_on)?
        } else {
            match f.symbols {
                Some(sym) => {
                    Leaves::categorical(f.n_features, f.start_row, f.duration_states, leaves, sym, trained_on)?
                }
                None if poisson => Leaves::poisson(f.n_features, f.start_row, f.duration_states, leaves, trained_on)?,
                None => Leaves::new(f.n_features, f.start_row, f.duration_states, leaves, trained_on)?,
            }
        };
        let leaves = leaves.with_duration_kind(kind)?.with_deviations(f.deviations)?;
        let behaviours = match f.behaviours {
            None => None,
            Some(b) => {
                if let Some(missing) = leaves.leaves().keys().find(|n| !b.leaves.contains_key(*n)) {
                    return Err(TaskHmmError::BadLeaves { message: format!("leaf `{missing}` has no behaviours") });
                }
                let per_state = b.states.map(|s| PerState {
                    task: s.task,
                    canonical: s.canonical,
                    rows: s
                        .rows
                        .into_iter()
                        .map(|r| (StateKey { done: r.done, leaf: r.leaf }, r.probabilities))
                        .collect(),
                });
                Some(Behaviours::from_parts(b.names, b.start_row, b.leaves, b.unvisited, per_state)?)
            }
        };
        Ok(Self { leaves, behaviours, ending })
    }
}
