//! The family of the leaves' signatures: what each feature is, how a
//! signature is laid out, and the emission of hmm-core that a set of
//! signature rows makes.
//!
//! A signature is one row per leaf (and for the start, pause and foreign
//! rows), feature by feature: one entry for a Bernoulli feature (P(1)), a
//! Gaussian one (its mean) or a Poisson one (its rate), `S_j` entries for a
//! categorical one (its distribution over its symbols). Gaussian features
//! also have a variance per row, kept apart (one per Gaussian feature, in
//! feature order). Mixed signatures are blocks of consecutive features of
//! different families: the same layout, feature by feature, and an
//! [`Emission::Independent`] of one block per run of features of one family.

use hmm_core::Mat;
use hmm_core::emission::{Bernoulli, Categorical, Emission, Gaussian, Poisson};

use crate::{SignatureKind, TaskHmmError, Variances};

/// One feature of a signature.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Feature {
    Bernoulli,
    Gaussian,
    Poisson,
    /// With this many symbols.
    Categorical(usize),
}

impl Feature {
    /// Its entries in a signature.
    pub(crate) fn width(self) -> usize {
        if let Self::Categorical(s) = self { s } else { 1 }
    }

    /// Whether `self` and `other` belong in one block of an emission.
    fn same_block(self, other: Self) -> bool {
        std::mem::discriminant(&self) == std::mem::discriminant(&other)
    }
}

/// Mixed signatures ([`crate::Leaves::mixed`]): blocks of consecutive
/// features of different families (binary detectors beside continuous
/// positions), independent given the leaf.
#[derive(Debug, Clone, PartialEq)]
pub struct MixedSignatures {
    /// `(kind, features)` in feature order: each kind
    /// [`SignatureKind::Bernoulli`], [`SignatureKind::Gaussian`],
    /// [`SignatureKind::Categorical`] or [`SignatureKind::Poisson`], each
    /// count at least 1, the counts adding up to the features.
    pub blocks: Vec<(SignatureKind, usize)>,
    /// The symbols of each categorical feature, in feature order (at least
    /// 2 each).
    pub symbols: Vec<usize>,
    /// The variances of the Gaussian features (one per Gaussian feature, in
    /// feature order, per leaf and for the start row), when there are any.
    pub variances: Option<Variances>,
}

/// The family of [`crate::Leaves`] with its parameters beyond the signatures.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Family {
    Bernoulli,
    Gaussian(Variances),
    Categorical(Vec<usize>),
    Poisson,
    Mixed(MixedSignatures),
}

impl Family {
    /// Each of the `n` features.
    pub(crate) fn features(&self, n: usize) -> Vec<Feature> {
        match self {
            Self::Bernoulli => vec![Feature::Bernoulli; n],
            Self::Gaussian(_) => vec![Feature::Gaussian; n],
            Self::Poisson => vec![Feature::Poisson; n],
            Self::Categorical(sym) => sym.iter().map(|&s| Feature::Categorical(s)).collect(),
            Self::Mixed(m) => {
                let mut symbols = m.symbols.iter();
                let mut out = Vec::with_capacity(n);
                for &(kind, count) in &m.blocks {
                    for _ in 0..count {
                        out.push(match kind {
                            SignatureKind::Gaussian => Feature::Gaussian,
                            SignatureKind::Poisson => Feature::Poisson,
                            SignatureKind::Categorical => Feature::Categorical(symbols.next().copied().unwrap_or(2)),
                            _ => Feature::Bernoulli,
                        });
                    }
                }
                out
            }
        }
    }

    /// The entries of a signature of `n` features, without expanding
    /// them (a file may claim any `n`: checked against the signatures it
    /// shows before [`Family::features`] allocates).
    pub(crate) fn width(&self, n: usize) -> usize {
        match self {
            Self::Categorical(sym) => sym.iter().fold(0usize, |a, &s| a.saturating_add(s)),
            Self::Mixed(m) => {
                let symbols = m.symbols.iter().fold(0usize, |a, &s| a.saturating_add(s));
                let others = m
                    .blocks
                    .iter()
                    .filter(|b| b.0 != SignatureKind::Categorical)
                    .fold(0usize, |a, b| a.saturating_add(b.1));
                symbols.saturating_add(others)
            }
            _ => n,
        }
    }

    /// The variances of the Gaussian features, when there are any.
    pub(crate) fn variances(&self) -> Option<&Variances> {
        match self {
            Self::Gaussian(v) => Some(v),
            Self::Mixed(m) => m.variances.as_ref(),
            _ => None,
        }
    }

    /// The symbols of the categorical features, when there are any.
    pub(crate) fn symbols(&self) -> Option<&[usize]> {
        match self {
            Self::Categorical(s) => Some(s),
            Self::Mixed(m) if !m.symbols.is_empty() => Some(&m.symbols),
            _ => None,
        }
    }

    /// The same family with the Gaussian features' variances `v` (any
    /// other family as it is).
    pub(crate) fn with_variances(&self, v: Variances) -> Self {
        match self {
            Self::Mixed(m) => Self::Mixed(MixedSignatures { variances: Some(v), ..m.clone() }),
            Self::Gaussian(_) => Self::Gaussian(v),
            other => other.clone(),
        }
    }

    /// Checks mixed blocks against `n` features: kinds of one family, no
    /// empty block, counts adding up to `n`, one symbol count (at least 2)
    /// per categorical feature, variances exactly when a feature is
    /// Gaussian.
    pub(crate) fn check_blocks(&self, n: usize) -> Result<(), TaskHmmError> {
        let Self::Mixed(m) = self else { return Ok(()) };
        let bad = |message: String| Err(TaskHmmError::BadLeaves { message });
        check_shapes(&m.blocks, n)?;
        let count = |k: SignatureKind| m.blocks.iter().filter(|b| b.0 == k).map(|b| b.1).sum::<usize>();
        let categorical = count(SignatureKind::Categorical);
        if m.symbols.len() != categorical || m.symbols.iter().any(|&s| s < 2) {
            return bad(format!(
                "mixed signatures need at least 2 symbols for each of their {categorical} categorical features"
            ));
        }
        if m.variances.is_some() != (count(SignatureKind::Gaussian) > 0) {
            return bad("mixed signatures have variances exactly when a feature is Gaussian".into());
        }
        Ok(())
    }
}

/// Checks the blocks of mixed signatures against `n` features: at least
/// one, none mixed or empty, the counts adding up to `n`.
pub(crate) fn check_shapes(blocks: &[(SignatureKind, usize)], n: usize) -> Result<(), TaskHmmError> {
    let bad = |message: String| Err(TaskHmmError::BadLeaves { message });
    if blocks.is_empty() {
        return bad("mixed signatures need at least one block".into());
    }
    for (i, &(kind, count)) in blocks.iter().enumerate() {
        if kind == SignatureKind::Mixed {
            return bad(format!("block {i} of mixed signatures is itself mixed"));
        }
        if count == 0 {
            return bad(format!("block {i} of mixed signatures has no feature"));
        }
    }
    let total: usize = blocks.iter().map(|b| b.1).sum();
    if total != n {
        return bad(format!("the mixed signatures' blocks have {total} features, the frames {n}"));
    }
    Ok(())
}

/// A signature nothing is known about, laid out over `features`: 1/2 per
/// feature, uniform over each categorical feature's symbols.
pub(crate) fn blank(features: &[Feature]) -> Vec<f64> {
    features
        .iter()
        .flat_map(|&x| match x {
            Feature::Categorical(n) => vec![1.0 / n as f64; n],
            _ => vec![0.5],
        })
        .collect()
}

/// How many of `features` are Gaussian.
pub(crate) fn n_gaussian(features: &[Feature]) -> usize {
    features.iter().filter(|&&x| x == Feature::Gaussian).count()
}

/// Checks a signature `v` laid out over `features`: a probability per
/// Bernoulli feature, a finite mean per Gaussian one, a rate `>= 0` per
/// Poisson one, a distribution per categorical one.
pub(crate) fn check_row(what: &str, v: &[f64], features: &[Feature]) -> Result<(), TaskHmmError> {
    let width: usize = features.iter().map(|x| x.width()).sum();
    let bad = |message: String| Err(TaskHmmError::BadLeaves { message: format!("{what}: {message}") });
    if v.len() != width {
        return bad(format!("{} values, expected {width}", v.len()));
    }
    let mut at = 0;
    for (j, &x) in features.iter().enumerate() {
        let w = &v[at..at + x.width()];
        let ok = match x {
            Feature::Bernoulli => (0.0..=1.0).contains(&w[0]),
            Feature::Gaussian => w[0].is_finite(),
            Feature::Poisson => w[0].is_finite() && w[0] >= 0.0,
            Feature::Categorical(_) => {
                w.iter().all(|p| (0.0..=1.0).contains(p)) && (w.iter().sum::<f64>() - 1.0).abs() <= 1e-6
            }
        };
        if !ok {
            let need = match x {
                Feature::Bernoulli => "a probability (Bernoulli)",
                Feature::Gaussian => "a finite mean (Gaussian)",
                Feature::Poisson => "a rate >= 0 (Poisson)",
                Feature::Categorical(_) => "a distribution over its symbols (categorical)",
            };
            return bad(format!("feature {j} = {w:?} is not {need}"));
        }
        at += x.width();
    }
    Ok(())
}

/// The emission of `rows` (one per group, each laid out over `features`)
/// with the Gaussian features' variances `var` (one row per group, empty
/// rows when no feature is Gaussian): one family, or one block per run of
/// features of one family ([`Emission::Independent`]).
pub(crate) fn emission_of(features: &[Feature], rows: &[&[f64]], var: &[&[f64]]) -> Result<Emission, TaskHmmError> {
    let g = rows.len();
    let mut blocks = Vec::new();
    // Where the run starts: its feature, its entries in a row, its Gaussian index.
    let (mut j0, mut at, mut gi) = (0, 0, 0);
    while j0 < features.len() {
        let kind = features[j0];
        let j1 = (j0..features.len()).find(|&j| !features[j].same_block(kind)).unwrap_or(features.len());
        let width: usize = features[j0..j1].iter().map(|x| x.width()).sum();
        let n = j1 - j0;
        let block = |r: usize, c: usize| rows[r][at + c];
        blocks.push(match kind {
            Feature::Bernoulli => Emission::Bernoulli(Bernoulli::new(Mat::from_fn(g, n, block))?),
            Feature::Poisson => Emission::Poisson(Poisson::new(Mat::from_fn(g, n, block))?),
            Feature::Gaussian => {
                let v = Mat::from_fn(g, n, |r, c| var[r][gi + c]);
                Emission::Gaussian(Gaussian::diag(Mat::from_fn(g, n, block), &v)?)
            }
            Feature::Categorical(_) => {
                let mut probs = Vec::with_capacity(n);
                let mut c0 = 0;
                for x in &features[j0..j1] {
                    probs.push(Mat::from_fn(g, x.width(), |r, s| block(r, c0 + s)));
                    c0 += x.width();
                }
                Emission::Categorical(Categorical::new(probs)?)
            }
        });
        if kind == Feature::Gaussian {
            gi += n;
        }
        at += width;
        j0 = j1;
    }
    if blocks.len() == 1 {
        return Ok(blocks.pop().expect("one block"));
    }
    Ok(Emission::independent(blocks)?)
}

/// The signatures of a fitted emission, by group, laid out as
/// [`emission_of`] reads them, with the Gaussian features' variances
/// (`None` when no feature is Gaussian).
pub(crate) fn rows_of(emission: &Emission) -> Result<(Mat<f64>, Option<Mat<f64>>), TaskHmmError> {
    match emission {
        Emission::Bernoulli(b) => Ok((b.probabilities().to_owned(), None)),
        Emission::Gaussian(g) => {
            let c = g.covars();
            let var = Mat::from_fn(c.len(), g.means().ncols(), |k, j| c[k][(j, j)]);
            Ok((g.means().to_owned(), Some(var)))
        }
        Emission::Poisson(p) => Ok((p.rates().to_owned(), None)),
        Emission::Categorical(c) => {
            let probs = c.probabilities();
            let width: usize = c.n_symbols().iter().sum();
            let mut out = Mat::zeros(probs[0].nrows(), width);
            let mut at = 0;
            for p in probs {
                for g in 0..p.nrows() {
                    for sym in 0..p.ncols() {
                        out[(g, at + sym)] = p[(g, sym)];
                    }
                }
                at += p.ncols();
            }
            Ok((out, None))
        }
        Emission::Independent(blocks) => {
            let parts = blocks.iter().map(rows_of).collect::<Result<Vec<_>, _>>()?;
            let g = parts.first().map_or(0, |p| p.0.nrows());
            let side_by_side = |mats: Vec<&Mat<f64>>| {
                let width = mats.iter().map(|m| m.ncols()).sum();
                let mut out = Mat::zeros(g, width);
                let mut at = 0;
                for m in mats {
                    for r in 0..g {
                        for c in 0..m.ncols() {
                            out[(r, at + c)] = m[(r, c)];
                        }
                    }
                    at += m.ncols();
                }
                out
            };
            let e = side_by_side(parts.iter().map(|p| &p.0).collect());
            let vars: Vec<&Mat<f64>> = parts.iter().filter_map(|p| p.1.as_ref()).collect();
            let var = (!vars.is_empty()).then(|| side_by_side(vars));
            Ok((e, var))
        }
        _ => Err(TaskHmmError::BadLeaves {
            message: "signatures are Bernoulli, Gaussian, categorical, Poisson or blocks of them".into(),
        }),
    }
}
