//! Starting parameters of a family from the data, as hmmlearn draws them.

use faer::{Mat, MatRef};
use rand::Rng;
use rand_distr::{Distribution, Gamma};

use super::{Bernoulli, Categorical, Covariance, Emission, Gaussian, Poisson};
use crate::HmmError;
use crate::em::unit_open;

/// An emission family without its parameters: what [`Kind::initial`]
/// draws them for.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Kind {
    /// `features` independent 0/1 features.
    Bernoulli {
        /// Features.
        features: usize,
    },
    /// Categorical features, each with its number of symbols.
    Categorical {
        /// Symbols per feature.
        symbols: Vec<usize>,
    },
    /// A multivariate normal over `features` values.
    Gaussian {
        /// The covariance type.
        covariance: Covariance,
        /// Features.
        features: usize,
        /// Added to the diagonal of the data's covariance (hmmlearn's
        /// `min_covar`, 1e-3).
        min_covar: f64,
    },
    /// `features` independent counts.
    Poisson {
        /// Features.
        features: usize,
    },
    /// Blocks side by side.
    Independent(Vec<Kind>),
}

impl Kind {
    /// Features of a frame.
    #[must_use]
    pub fn n_features(&self) -> usize {
        match self {
            Self::Bernoulli { features } | Self::Gaussian { features, .. } | Self::Poisson { features } => *features,
            Self::Categorical { symbols } => symbols.len(),
            Self::Independent(blocks) => blocks.iter().map(Self::n_features).sum(),
        }
    }

    /// Parameters for `k` states from `frames` (every frame of the
    /// training data, `rows x F`, `NaN` missing), with randomness from
    /// `rng` only: Gaussian means by k-means (10 Lloyd iterations from `k`
    /// distinct frames, missing values at their feature's mean), every
    /// state's covariance the data's plus `min_covar` on the diagonal (as
    /// hmmlearn); Poisson rates drawn from a gamma with the data's mean and
    /// variance (as hmmlearn); categorical rows uniform on the simplex;
    /// Bernoulli probabilities uniform on `[0.2, 0.8]`.
    ///
    /// # Errors
    /// [`HmmError::FrameLength`]; [`HmmError::NoSequences`] for no frames;
    /// [`HmmError::BadParameter`] if the data's covariance is singular
    /// (a constant feature with `min_covar` 0).
    pub fn initial<R: Rng + ?Sized>(
        &self,
        k: usize,
        frames: MatRef<'_, f64>,
        rng: &mut R,
    ) -> Result<Emission, HmmError> {
        if frames.ncols() != self.n_features() {
            return Err(HmmError::FrameLength { expected: self.n_features(), found: frames.ncols() });
        }
        if frames.nrows() == 0 {
            return Err(HmmError::NoSequences);
        }
        if k == 0 {
            return Err(HmmError::NoStates);
        }
        Ok(match self {
            Self::Bernoulli { features } => {
                Emission::Bernoulli(Bernoulli::new(Mat::from_fn(k, *features, |_, _| 0.2 + 0.6 * unit_open(rng)))?)
            }
            Self::Categorical { symbols } => Emission::Categorical(Categorical::new(
                symbols
                    .iter()
                    .map(|&s| {
                        let mut m = Mat::from_fn(k, s, |_, _| -unit_open(rng).ln());
                        for j in 0..k {
                            let total: f64 = (0..s).map(|a| m[(j, a)]).sum();
                            for a in 0..s {
                                m[(j, a)] /= total;
                            }
                        }
                        m
                    })
                    .collect(),
            )?),
            Self::Poisson { features } => {
                let (mean, var) = moments(frames);
                let rates = Mat::from_fn(k, *features, |_, f| {
                    let (m, v) = (mean[f], var[f]);
                    if m > 0.0 && v > 0.0 {
                        Gamma::new(m * m / v, v / m).map_or(m, |g| g.sample(rng))
                    } else {
                        m.max(0.0)
                    }
                });
                Emission::Poisson(Poisson::new(rates)?)
            }
            Self::Gaussian { covariance, features, min_covar } => {
                let f = *features;
                let (mean, _) = moments(frames);
                let filled = Mat::from_fn(frames.nrows(), f, |t, a| {
                    let x = frames[(t, a)];
                    if x.is_nan() { mean[a] } else { x }
                });
                let means = kmeans(filled.as_ref(), k, rng);
                let cov = covariance_of(filled.as_ref(), &mean, *min_covar);
                Emission::Gaussian(match covariance {
                    Covariance::Diag => Gaussian::diag(means, &Mat::from_fn(k, f, |_, a| cov[(a, a)]))?,
                    Covariance::Spherical => {
                        let v = (0..f).map(|a| cov[(a, a)]).sum::<f64>() / f as f64;
                        Gaussian::spherical(means, &vec![v; k])?
                    }
                    Covariance::Full => Gaussian::full(means, vec![cov; k])?,
                    Covariance::Tied => Gaussian::tied(means, cov)?,
                })
            }
            Self::Independent(blocks) => {
                let mut at = 0;
                let mut out = Vec::with_capacity(blocks.len());
                for b in blocks {
                    out.push(b.initial(k, frames.subcols(at, b.n_features()), rng)?);
                    at += b.n_features();
                }
                Emission::independent(out)?
            }
        })
    }
}

/// Each feature's mean and variance over its observed values (0 and 0 for
/// a feature never observed).
fn moments(frames: MatRef<'_, f64>) -> (Vec<f64>, Vec<f64>) {
    (0..frames.ncols())
        .map(|a| {
            let xs: Vec<f64> = (0..frames.nrows()).map(|t| frames[(t, a)]).filter(|x| !x.is_nan()).collect();
            if xs.is_empty() {
                return (0.0, 0.0);
            }
            let m = xs.iter().sum::<f64>() / xs.len() as f64;
            let v = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / xs.len() as f64;
            (m, v)
        })
        .unzip()
}

/// The covariance of complete frames about `mean` (divided by `n - 1`, as
/// numpy's `cov`), plus `min_covar` on the diagonal.
fn covariance_of(x: MatRef<'_, f64>, mean: &[f64], min_covar: f64) -> Mat<f64> {
    let (n, f) = (x.nrows(), x.ncols());
    let denom = (n.max(2) - 1) as f64;
    Mat::from_fn(f, f, |a, b| {
        let s: f64 = (0..n).map(|t| (x[(t, a)] - mean[a]) * (x[(t, b)] - mean[b])).sum();
        s / denom + if a == b { min_covar } else { 0.0 }
    })
}

/// `k` centres by Lloyd's algorithm (10 iterations) from `k` frames drawn
/// without replacement (with replacement if there are fewer than `k`).
fn kmeans<R: Rng + ?Sized>(x: MatRef<'_, f64>, k: usize, rng: &mut R) -> Mat<f64> {
    let (n, f) = (x.nrows(), x.ncols());
    let mut picks: Vec<usize> = Vec::with_capacity(k);
    while picks.len() < k {
        let i = ((unit_open(rng) * n as f64) as usize).min(n - 1);
        if !picks.contains(&i) || picks.len() >= n {
            picks.push(i);
        }
    }
    let mut centres = Mat::from_fn(k, f, |j, a| x[(picks[j], a)]);
    for _ in 0..10 {
        let mut sums = Mat::<f64>::zeros(k, f);
        let mut counts = vec![0usize; k];
        for t in 0..n {
            let d = |j: usize| (0..f).map(|a| (x[(t, a)] - centres[(j, a)]).powi(2)).sum::<f64>();
            let best = (1..k).fold(0, |b, j| if d(j) < d(b) { j } else { b });
            counts[best] += 1;
            for a in 0..f {
                sums[(best, a)] += x[(t, a)];
            }
        }
        for j in 0..k {
            if counts[j] > 0 {
                for a in 0..f {
                    centres[(j, a)] = sums[(j, a)] / counts[j] as f64;
                }
            }
        }
    }
    centres
}
