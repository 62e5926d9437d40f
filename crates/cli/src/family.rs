//! The dense model of any emission family (`hmm_core::Hmm`): `fit
//! --emission`, and `score`, `decode`, `label` and `predict` of its model
//! files, on data CSVs of real values with empty cells for missing ones.

use std::io::{BufWriter, Write};
use std::path::Path;

use hmm_core::emission::{Covariance, Kind};
use hmm_core::{Hmm, HmmFitConfig, Par, Recording};
use labels::{BehaviourModel, Fallback};

use crate::data::{RealRecord, input_error};
use crate::{display, open_data, write_atomic};

/// `--emission`: the family of every feature.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Family {
    /// 0/1 features (`BernoulliHmm`, the paper's model; no missing values).
    Bernoulli,
    /// 0/1 features with missing ones (`Hmm` with Bernoulli emissions).
    Binary,
    /// Real values, a normal per state with this covariance.
    Gaussian(Covariance),
    /// Counts.
    Poisson,
    /// Symbols `0, 1, ...` (each feature's symbols taken from the data).
    Categorical,
}

impl std::str::FromStr for Family {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s.trim() {
            "bernoulli" => Self::Bernoulli,
            "binary" => Self::Binary,
            "gaussian" | "gaussian:diag" => Self::Gaussian(Covariance::Diag),
            "gaussian:spherical" => Self::Gaussian(Covariance::Spherical),
            "gaussian:full" => Self::Gaussian(Covariance::Full),
            "gaussian:tied" => Self::Gaussian(Covariance::Tied),
            "poisson" => Self::Poisson,
            "categorical" => Self::Categorical,
            other => {
                return Err(format!(
                    "`{other}` is not bernoulli, binary, gaussian[:diag|:spherical|:full|:tied], poisson or categorical"
                ));
            }
        })
    }
}

/// `--emission`: a family for every feature, or consecutive blocks of
/// columns of different families (`gaussian:full*3,categorical,binary*2`:
/// `*N` columns each; at most one block without a count takes the columns
/// left).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Spec(pub Vec<(Family, Option<usize>)>);

impl std::str::FromStr for Spec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let blocks = s
            .split(',')
            .map(|b| {
                let (name, count) = match b.split_once('*') {
                    None => (b, None),
                    Some((name, n)) => {
                        let n: usize = n.trim().parse().map_err(|_| format!("`{n}` in `{b}` is not a column count"))?;
                        if n == 0 {
                            return Err(format!("`{b}`: a block needs at least one column"));
                        }
                        (name, Some(n))
                    }
                };
                Ok((name.parse::<Family>()?, count))
            })
            .collect::<Result<Vec<_>, String>>()?;
        if blocks.iter().filter(|(_, n)| n.is_none()).count() > 1 {
            return Err(format!("`{s}`: at most one block may leave out its column count"));
        }
        if blocks.len() > 1 && blocks.iter().any(|(f, _)| *f == Family::Bernoulli) {
            return Err("`bernoulli` is the paper's model of 0/1 features alone: use `binary` in blocks".into());
        }
        Ok(Self(blocks))
    }
}

impl Spec {
    /// Every block with its column count for `f` columns (the block
    /// without a count takes the columns left), or an error naming the flag.
    pub fn counts(&self, f: usize) -> anyhow::Result<Vec<(Family, usize)>> {
        let fixed: usize = self.0.iter().filter_map(|(_, n)| *n).sum();
        let open = self.0.iter().any(|(_, n)| n.is_none());
        if fixed > f || (!open && fixed != f) || (open && fixed == f) {
            return Err(input_error(
                "--emission",
                None,
                format!("the blocks take {fixed} columns{}, the data have {f}", if open { " and more" } else { "" }),
            ));
        }
        Ok(self.0.iter().map(|&(family, n)| (family, n.unwrap_or(f - fixed))).collect())
    }

    /// The paper's model alone.
    pub fn is_bernoulli(&self) -> bool {
        self.0.len() == 1 && self.0[0].0 == Family::Bernoulli
    }

    /// The emission kind for `f` columns of `recs` (categorical symbols
    /// from the data), or an error naming the flag.
    fn kind(&self, f: usize, recs: &[Recording], min_covar: f64) -> anyhow::Result<Kind> {
        let mut at = 0;
        let mut kinds = Vec::with_capacity(self.0.len());
        for (family, n) in self.counts(f)? {
            kinds.push(match family {
                Family::Gaussian(covariance) => Kind::Gaussian { covariance, features: n, min_covar },
                Family::Poisson => Kind::Poisson { features: n },
                Family::Binary => Kind::Bernoulli { features: n },
                Family::Categorical => {
                    let mut top = vec![0usize; n];
                    for r in recs {
                        for t in 0..r.len() {
                            for (j, &v) in r.frame(t)[at..at + n].iter().enumerate() {
                                if v >= 0.0 && v.fract() == 0.0 {
                                    top[j] = top[j].max(v as usize + 1);
                                }
                            }
                        }
                    }
                    Kind::Categorical { symbols: top.iter().map(|&s| s.max(1)).collect() }
                }
                Family::Bernoulli => unreachable!("refused when parsed"),
            });
            at += n;
        }
        Ok(if kinds.len() == 1 { kinds.pop().expect("one block") } else { Kind::Independent(kinds) })
    }
}

/// Every sequence of a data file as real values (with its labels).
pub fn read_all(path: &Path) -> anyhow::Result<(Vec<RealRecord>, Vec<String>)> {
    let mut rdr = open_data(path)?;
    let mut out = Vec::new();
    while let Some(r) = rdr.next_recording()? {
        out.push(r);
    }
    Ok((out, rdr.label_names.clone()))
}

/// What `fit --emission` (not Bernoulli) runs.
pub struct FitFamily<'a> {
    pub data: &'a Path,
    pub spec: Spec,
    pub states: usize,
    pub max_iterations: usize,
    pub tolerance: f64,
    pub restarts: usize,
    pub seed: u64,
    pub min_covar: f64,
    pub threads: usize,
    pub output: &'a Path,
}

/// `fit --emission`: Baum-Welch from hmm-core's data-driven start
/// (`Hmm::initial`; restart `r` seeded `seed + r`), hmmlearn's priors, the
/// restart of highest final log-likelihood kept.
pub fn fit(o: &FitFamily<'_>) -> anyhow::Result<()> {
    let origin = display(o.data);
    let (records, _) = read_all(o.data)?;
    let ids: Vec<String> = records.iter().map(|r| r.id.clone()).collect();
    let recs: Vec<Recording> = records.into_iter().map(|r| r.rec).collect();
    let f = recs[0].n_features();
    let kind = o.spec.kind(f, &recs, o.min_covar)?;
    // A value of the wrong kind, named by sequence, step and column.
    let located = |e: hmm_core::HmmError| match e {
        hmm_core::HmmError::BadValue { sequence, frame, feature, value, expected } => input_error(
            &origin,
            None,
            format!("sequence `{}`, step {frame}, column `f{feature}`: {value} ({expected})", ids[sequence]),
        ),
        other => input_error(&origin, None, other.to_string()),
    };
    let par = if o.threads == 1 { Par::Seq } else { Par::rayon(o.threads) };
    let cfg =
        HmmFitConfig::new().with_max_iterations(o.max_iterations).with_tolerance(o.tolerance).with_parallelism(par);
    eprintln!(
        "fitting {} states ({:?}) to {} sequences ({} frames)",
        o.states,
        kind,
        recs.len(),
        recs.iter().map(Recording::len).sum::<usize>()
    );
    let mut best: Option<hmm_core::HmmFit> = None;
    for r in 0..o.restarts.max(1) as u64 {
        let init = Hmm::initial(&kind, o.states, &recs, o.seed.wrapping_add(r)).map_err(located)?;
        let run = init.fit(&recs, &cfg).map_err(located)?;
        let ll = run.trace.last().copied().unwrap_or(f64::NEG_INFINITY);
        eprintln!("restart {r}: {} iterations, log-likelihood {ll:.6} ({:?})", run.trace.len() - 1, run.stop);
        if best.as_ref().is_none_or(|b| ll > b.trace.last().copied().unwrap_or(f64::NEG_INFINITY)) {
            best = Some(run);
        }
    }
    let best = best.expect("at least one restart");
    write_atomic(o.output, |w| Ok(w.write_all(best.model.to_json().as_bytes())?))
}

/// Reads the data of `path` for `model`, checking the feature count.
fn data_for(model: &Hmm, model_path: &Path, path: &Path) -> anyhow::Result<(Vec<RealRecord>, Vec<String>)> {
    let (records, names) = read_all(path)?;
    let f = records[0].rec.n_features();
    if f != model.n_features() {
        return Err(input_error(
            &display(path),
            Some(1),
            format!("{f} feature columns, but the model {} has {}", display(model_path), model.n_features()),
        ));
    }
    Ok((records, names))
}

/// `score`: `sequence,loglik`.
pub fn score(model: &Hmm, model_path: &Path, data: &Path) -> anyhow::Result<()> {
    let (records, _) = data_for(model, model_path, data)?;
    let mut out = BufWriter::new(std::io::stdout().lock());
    writeln!(out, "sequence,loglik")?;
    for r in &records {
        let ll = model
            .log_likelihoods(std::slice::from_ref(&r.rec), Par::Seq)
            .map_err(|e| input_error(&display(data), None, format!("sequence `{}`: {e}", r.id)))?;
        writeln!(out, "{},{}", r.id, ll[0])?;
    }
    Ok(out.flush()?)
}

/// `decode`: `sequence,log_probability,states`.
pub fn decode(model: &Hmm, model_path: &Path, data: &Path) -> anyhow::Result<()> {
    let (records, _) = data_for(model, model_path, data)?;
    let mut out = BufWriter::new(std::io::stdout().lock());
    writeln!(out, "sequence,log_probability,states")?;
    for r in &records {
        match model.viterbi_paths(std::slice::from_ref(&r.rec), Par::Seq) {
            Ok(v) => {
                let states: Vec<String> = v[0].states.iter().map(usize::to_string).collect();
                writeln!(out, "{},{},{}", r.id, v[0].log_probability, states.join(" "))?;
            }
            Err(hmm_core::HmmError::ImpossibleSequence { .. }) => writeln!(out, "{},-inf,", r.id)?,
            Err(e) => return Err(input_error(&display(data), None, format!("sequence `{}`: {e}", r.id))),
        }
    }
    Ok(out.flush()?)
}

/// `label`: the behaviours file over `model`.
pub fn label(model: &Hmm, model_path: &Path, demos: &Path, output: &Path) -> anyhow::Result<()> {
    let (records, names) = data_for(model, model_path, demos)?;
    if names.is_empty() {
        return Err(input_error(&display(demos), Some(1), "no label columns after the feature columns"));
    }
    let pairs: Vec<(&Recording, &[Vec<bool>])> = records.iter().map(|r| (&r.rec, r.labels.as_slice())).collect();
    let bm = BehaviourModel::estimate(model, names, &pairs, Fallback::Marginal)
        .map_err(|e| input_error(&display(demos), None, e.to_string()))?;
    write_atomic(output, |w| Ok(w.write_all(bm.to_json().as_bytes())?))
}
