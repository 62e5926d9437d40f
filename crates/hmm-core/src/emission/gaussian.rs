//! Multivariate normal emissions, with hmmlearn's four covariance types.

use faer::linalg::solvers::Solve;
use faer::{Mat, MatRef, Side};
use rand::Rng;

use super::{EmissionLearn, Stats};
use crate::HmmError;

const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// How the covariances are shaped, as hmmlearn names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Covariance {
    /// One variance per state, shared by every feature.
    Spherical,
    /// A variance per state and feature.
    Diag,
    /// A full covariance matrix per state.
    Full,
    /// One full covariance matrix shared by every state.
    Tied,
}

impl Covariance {
    /// Full or tied: a matrix, not a diagonal.
    #[must_use]
    pub fn is_full(self) -> bool {
        matches!(self, Self::Full | Self::Tied)
    }
}

/// The M-step's priors on means and covariances, as hmmlearn 0.3 defines
/// them (its defaults): means `(w mu0 + sum gamma x) / (w + sum gamma)`;
/// diagonal variances `(c + S) / max(max(v - 1, 0) + sum gamma, 1e-5)` and
/// full covariances `(c + S) / (max(v - F, 0) + sum gamma)`, `S` the
/// scatter about the new mean plus `w (mu - mu0)(mu - mu0)^T`, and the
/// scalar `c` added to every entry (as hmmlearn broadcasts it).
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct GaussianPriors {
    /// `mu0` (hmmlearn's `means_prior`, 0).
    pub means_prior: f64,
    /// `w` (`means_weight`, 0).
    pub means_weight: f64,
    /// `c` (`covars_prior`, 1e-2).
    pub covars_prior: f64,
    /// `v` (`covars_weight`, 1).
    pub covars_weight: f64,
}

impl Default for GaussianPriors {
    fn default() -> Self {
        Self { means_prior: 0.0, means_weight: 0.0, covars_prior: 1e-2, covars_weight: 1.0 }
    }
}

impl GaussianPriors {
    /// No prior at all: the maximum-likelihood M-step.
    #[must_use]
    pub fn none() -> Self {
        Self { means_prior: 0.0, means_weight: 0.0, covars_prior: 0.0, covars_weight: 0.0 }
    }
}

/// Multivariate normal emissions: a mean per state and covariances shaped
/// by a [`Covariance`] type.
#[derive(Debug, Clone, PartialEq)]
pub struct Gaussian {
    covariance: Covariance,
    means: Mat<f64>,
    /// Every state's full covariance (diagonal for `Diag` and
    /// `Spherical`; the same for every state for `Tied`).
    covars: Vec<Mat<f64>>,
    /// Lower Cholesky factors of `covars`.
    chol: Vec<Mat<f64>>,
    /// `ln det` of each covariance.
    log_det: Vec<f64>,
    /// Diagonal types: the log-density of a frame as a product
    /// `[observed, x, x^2] W` (`3F x K`, the frame's missing values and
    /// their `observed` entries 0): rows `f` hold
    /// `-(ln 2 pi v + mu^2 / v) / 2`, rows `F + f` hold `mu / v`, rows
    /// `2F + f` hold `-1 / (2 v)`.
    quadratic: Mat<f64>,
}

impl Gaussian {
    /// Diagonal covariances: `vars[(j, f)]` (hmmlearn's `diag`).
    ///
    /// # Errors
    /// Shapes ([`HmmError::Shape`]), a variance that is not positive and
    /// finite ([`HmmError::BadParameter`]).
    pub fn diag(means: Mat<f64>, vars: &Mat<f64>) -> Result<Self, HmmError> {
        check_shape("covars", vars.as_ref(), means.nrows(), means.ncols())?;
        let covars = (0..means.nrows())
            .map(|j| Mat::from_fn(means.ncols(), means.ncols(), |a, b| if a == b { vars[(j, a)] } else { 0.0 }))
            .collect();
        Self::build(Covariance::Diag, means, covars)
    }

    /// One variance per state (hmmlearn's `spherical`).
    ///
    /// # Errors
    /// As [`Gaussian::diag`].
    pub fn spherical(means: Mat<f64>, vars: &[f64]) -> Result<Self, HmmError> {
        if vars.len() != means.nrows() {
            return Err(shape("covars", means.nrows(), 1, vars.len(), 1));
        }
        let f = means.ncols();
        let covars = vars.iter().map(|&v| Mat::from_fn(f, f, |a, b| if a == b { v } else { 0.0 })).collect();
        Self::build(Covariance::Spherical, means, covars)
    }

    /// A full covariance per state (hmmlearn's `full`).
    ///
    /// # Errors
    /// As [`Gaussian::diag`]; a matrix that is not symmetric positive
    /// definite ([`HmmError::BadParameter`]).
    pub fn full(means: Mat<f64>, covars: Vec<Mat<f64>>) -> Result<Self, HmmError> {
        if covars.len() != means.nrows() {
            return Err(shape("covars", means.nrows(), means.ncols(), covars.len(), means.ncols()));
        }
        Self::build(Covariance::Full, means, covars)
    }

    /// One full covariance shared by every state (hmmlearn's `tied`).
    ///
    /// # Errors
    /// As [`Gaussian::full`].
    pub fn tied(means: Mat<f64>, covar: Mat<f64>) -> Result<Self, HmmError> {
        let covars = vec![covar; means.nrows()];
        Self::build(Covariance::Tied, means, covars)
    }

    /// The states `states` (each below `n_states`), as [`super::Emission::select`].
    pub(super) fn select(&self, states: &[usize]) -> Self {
        let means = Mat::from_fn(states.len(), self.means.ncols(), |i, f| self.means[(states[i], f)]);
        let covars = states.iter().map(|&j| self.covars[j].clone()).collect();
        Self::build(self.covariance, means, covars).expect("the parameters of valid states are valid")
    }

    fn build(covariance: Covariance, means: Mat<f64>, covars: Vec<Mat<f64>>) -> Result<Self, HmmError> {
        let (k, f) = (means.nrows(), means.ncols());
        if k == 0 {
            return Err(HmmError::NoStates);
        }
        if f == 0 {
            return Err(HmmError::NoFeatures);
        }
        let mut chol = Vec::with_capacity(k);
        let mut log_det = Vec::with_capacity(k);
        for (j, c) in covars.iter().enumerate() {
            check_shape("covars", c.as_ref(), f, f)?;
            for a in 0..f {
                if !means[(j, a)].is_finite() {
                    return Err(HmmError::BadParameter { what: "means", state: j, reason: "not finite".into() });
                }
                for b in 0..f {
                    let (x, y) = (c[(a, b)], c[(b, a)]);
                    if !x.is_finite() || (x - y).abs() > 1e-12 * (1.0 + x.abs().max(y.abs())) {
                        return Err(HmmError::BadParameter {
                            what: "covars",
                            state: j,
                            reason: format!("not symmetric with finite entries at ({a}, {b})"),
                        });
                    }
                }
            }
            let l = cholesky(c.as_ref()).ok_or_else(|| HmmError::BadParameter {
                what: "covars",
                state: j,
                reason: "not positive definite".into(),
            })?;
            log_det.push(2.0 * (0..f).map(|a| l[(a, a)].ln()).sum::<f64>());
            chol.push(l);
        }
        let quadratic = if covariance.is_full() {
            Mat::zeros(0, 0)
        } else {
            Mat::from_fn(3 * f, k, |r, j| {
                let (a, part) = (r % f, r / f);
                let (v, mu) = (covars[j][(a, a)], means[(j, a)]);
                match part {
                    0 => -0.5 * (LN_2PI + v.ln() + mu * mu / v),
                    1 => mu / v,
                    _ => -0.5 / v,
                }
            })
        };
        Ok(Self { covariance, means, covars, chol, log_det, quadratic })
    }

    /// The covariance type.
    #[must_use]
    pub fn covariance(&self) -> Covariance {
        self.covariance
    }

    /// The means, `K x F`.
    #[must_use]
    pub fn means(&self) -> MatRef<'_, f64> {
        self.means.as_ref()
    }

    /// Every state's full `F x F` covariance, whatever the type (as
    /// hmmlearn's `covars_` getter returns them).
    #[must_use]
    pub fn covars(&self) -> &[Mat<f64>] {
        &self.covars
    }

    pub(super) fn n_states(&self) -> usize {
        self.means.nrows()
    }

    pub(super) fn n_features(&self) -> usize {
        self.means.ncols()
    }

    pub(super) fn add_log_probs(&self, frames: MatRef<'_, f64>, out: &mut Mat<f64>) {
        let f = self.n_features();
        if !self.covariance.is_full() {
            // One product for the whole block (module docs of the field).
            let rows = frames.nrows();
            let design = Mat::from_fn(rows, 3 * f, |t, c| {
                let x = frames[(t, c % f)];
                match (x.is_nan(), c / f) {
                    (true, _) => 0.0,
                    (false, 0) => 1.0,
                    (false, 1) => x,
                    (false, _) => x * x,
                }
            });
            faer::linalg::matmul::matmul(
                out.as_mut(),
                faer::Accum::Add,
                design.as_ref(),
                self.quadratic.as_ref(),
                1.0,
                faer::Par::Seq,
            );
            return;
        }
        let mut observed = Vec::with_capacity(f);
        for t in 0..frames.nrows() {
            observed.clear();
            observed.extend((0..f).filter(|&a| !frames[(t, a)].is_nan()));
            if observed.is_empty() {
                continue;
            }
            for j in 0..self.n_states() {
                out[(t, j)] += self.log_density(j, frames, t, &observed);
            }
        }
    }

    /// `ln N(x_o; mu_o, Sigma_oo)` of frame `t` in state `j` over the
    /// observed features `o`.
    fn log_density(&self, j: usize, frames: MatRef<'_, f64>, t: usize, o: &[usize]) -> f64 {
        let f = self.n_features();
        let d: Vec<f64> = o.iter().map(|&a| frames[(t, a)] - self.means[(j, a)]).collect();
        if !self.covariance.is_full() {
            return o
                .iter()
                .zip(&d)
                .map(|(&a, &x)| {
                    let v = self.covars[j][(a, a)];
                    -0.5 * (LN_2PI + v.ln() + x * x / v)
                })
                .sum();
        }
        let (l, log_det) = if o.len() == f {
            (self.chol[j].clone(), self.log_det[j])
        } else {
            let sub = Mat::from_fn(o.len(), o.len(), |a, b| self.covars[j][(o[a], o[b])]);
            let l = cholesky(sub.as_ref()).expect("a principal submatrix of a positive definite matrix is one");
            let ld = 2.0 * (0..o.len()).map(|a| l[(a, a)].ln()).sum::<f64>();
            (l, ld)
        };
        let z = forward_substitute(l.as_ref(), &d);
        let quad: f64 = z.iter().map(|v| v * v).sum();
        -0.5 * (o.len() as f64 * LN_2PI + log_det + quad)
    }

    pub(super) fn accumulate(&self, stats: &mut Stats, frames: MatRef<'_, f64>, gamma: MatRef<'_, f64>) {
        let (k, f) = (self.n_states(), self.n_features());
        match stats {
            Stats::Moments { occupancy, first, second } => super::discrete::moments(
                frames,
                gamma,
                occupancy,
                first,
                second,
                |j, a| self.means[(j, a)],
                |j, a| self.covars[j][(a, a)] + self.means[(j, a)] * self.means[(j, a)],
            ),
            Stats::Outer { occupancy, first, second } => {
                for t in 0..frames.nrows() {
                    let o: Vec<usize> = (0..f).filter(|&a| !frames[(t, a)].is_nan()).collect();
                    let m: Vec<usize> = (0..f).filter(|&a| frames[(t, a)].is_nan()).collect();
                    for j in 0..k {
                        let g = gamma[(t, j)];
                        occupancy[j] += g;
                        let (xhat, cond) = self.fill_in(j, frames, t, &o, &m);
                        for a in 0..f {
                            first[(j, a)] += g * xhat[a];
                            for b in 0..f {
                                second[j][(a, b)] += g * (xhat[a] * xhat[b] + cond[(a, b)]);
                            }
                        }
                    }
                }
            }
            _ => panic!("statistics of another family"),
        }
    }

    /// `E[x | x_o, state j]` and `Cov[x | x_o, state j]` (zero but on the
    /// missing block): `mu_m + Sigma_mo Sigma_oo^-1 (x_o - mu_o)` and
    /// `Sigma_mm - Sigma_mo Sigma_oo^-1 Sigma_om`.
    fn fill_in(&self, j: usize, frames: MatRef<'_, f64>, t: usize, o: &[usize], m: &[usize]) -> (Vec<f64>, Mat<f64>) {
        let f = self.n_features();
        let s = &self.covars[j];
        let mut xhat: Vec<f64> = (0..f).map(|a| frames[(t, a)]).collect();
        let mut cond = Mat::zeros(f, f);
        if m.is_empty() {
            return (xhat, cond);
        }
        if o.is_empty() {
            for &a in m {
                xhat[a] = self.means[(j, a)];
                for &b in m {
                    cond[(a, b)] = s[(a, b)];
                }
            }
            return (xhat, cond);
        }
        let soo = Mat::from_fn(o.len(), o.len(), |a, b| s[(o[a], o[b])]);
        let som = Mat::from_fn(o.len(), m.len(), |a, b| s[(o[a], m[b])]);
        let d = Mat::from_fn(o.len(), 1, |a, _| frames[(t, o[a])] - self.means[(j, o[a])]);
        let llt = soo.llt(Side::Lower).expect("a principal submatrix of a positive definite matrix is one");
        let w = llt.solve(&d);
        let v = llt.solve(&som);
        for (b, &mb) in m.iter().enumerate() {
            xhat[mb] = self.means[(j, mb)] + (0..o.len()).map(|a| som[(a, b)] * w[(a, 0)]).sum::<f64>();
            for (c, &mc) in m.iter().enumerate() {
                cond[(mb, mc)] = s[(mb, mc)] - (0..o.len()).map(|a| som[(a, b)] * v[(a, c)]).sum::<f64>();
            }
        }
        (xhat, cond)
    }

    pub(super) fn m_step(&self, stats: &Stats, pr: &GaussianPriors, learn: EmissionLearn) -> Result<Self, HmmError> {
        let (k, f) = (self.n_states(), self.n_features());
        let (occupancy, first) = match stats {
            Stats::Moments { occupancy, first, .. } | Stats::Outer { occupancy, first, .. } => (occupancy, first),
            _ => panic!("statistics of another family"),
        };
        // States nobody visits keep their parameters (hmmlearn would give
        // them NaN means without a means prior).
        let keep = |j: usize| occupancy[j] + pr.means_weight <= 0.0;
        let means = Mat::from_fn(k, f, |j, a| {
            if keep(j) || !learn.means {
                self.means[(j, a)]
            } else {
                (pr.means_weight * pr.means_prior + first[(j, a)]) / (pr.means_weight + occupancy[j])
            }
        });
        if !learn.covariances {
            return Self::build(self.covariance, means, self.covars.clone());
        }
        match (stats, self.covariance) {
            (Stats::Moments { second, .. }, Covariance::Diag | Covariance::Spherical) => {
                let vars = Mat::from_fn(k, f, |j, a| {
                    if keep(j) {
                        return self.covars[j][(a, a)];
                    }
                    let (mu, s1) = (means[(j, a)], first[(j, a)]);
                    let diff = mu - pr.means_prior;
                    let c_n = pr.means_weight * diff * diff + second[(j, a)] - 2.0 * mu * s1 + mu * mu * occupancy[j];
                    let c_d = (pr.covars_weight - 1.0).max(0.0) + occupancy[j];
                    (pr.covars_prior + c_n) / c_d.max(1e-5)
                });
                if self.covariance == Covariance::Diag {
                    return Self::diag(means, &vars);
                }
                let per_state: Vec<f64> =
                    (0..k).map(|j| (0..f).map(|a| vars[(j, a)]).sum::<f64>() / f as f64).collect();
                Self::spherical(means, &per_state)
            }
            (Stats::Outer { second, .. }, Covariance::Full | Covariance::Tied) => {
                let scatter = |j: usize| {
                    Mat::from_fn(f, f, |a, b| {
                        let (ma, mb) = (means[(j, a)], means[(j, b)]);
                        let (da, db) = (ma - pr.means_prior, mb - pr.means_prior);
                        pr.means_weight * da * db + second[j][(a, b)] - first[(j, a)] * mb - ma * first[(j, b)]
                            + ma * mb * occupancy[j]
                    })
                };
                let cvw = (pr.covars_weight - f as f64).max(0.0);
                if self.covariance == Covariance::Tied {
                    let mut total = Mat::zeros(f, f);
                    for j in 0..k {
                        total += scatter(j);
                    }
                    let n: f64 = occupancy.iter().sum();
                    let cov = Mat::from_fn(f, f, |a, b| (pr.covars_prior + total[(a, b)]) / (cvw + n));
                    return Self::tied(means, cov);
                }
                let covars = (0..k)
                    .map(|j| {
                        if keep(j) {
                            return self.covars[j].clone();
                        }
                        let c_n = scatter(j);
                        Mat::from_fn(f, f, |a, b| (pr.covars_prior + c_n[(a, b)]) / (cvw + occupancy[j]))
                    })
                    .collect();
                Self::full(means, covars)
            }
            _ => panic!("statistics of another family"),
        }
    }

    pub(super) fn sample<R: Rng + ?Sized>(&self, state: usize, rng: &mut R) -> Vec<f64> {
        let f = self.n_features();
        let z: Vec<f64> =
            (0..f).map(|_| rand_distr::Distribution::<f64>::sample(&rand_distr::StandardNormal, rng)).collect();
        let l = &self.chol[state];
        (0..f).map(|a| self.means[(state, a)] + (0..=a).map(|b| l[(a, b)] * z[b]).sum::<f64>()).collect()
    }
}

/// The lower Cholesky factor of a symmetric positive definite matrix.
fn cholesky(m: MatRef<'_, f64>) -> Option<Mat<f64>> {
    let llt = m.llt(Side::Lower).ok()?;
    let l = llt.L();
    let n = m.nrows();
    let out = Mat::from_fn(n, n, |a, b| if b <= a { l[(a, b)] } else { 0.0 });
    (0..n).all(|a| out[(a, a)] > 0.0 && out[(a, a)].is_finite()).then_some(out)
}

/// `L^-1 d` for a lower triangular `L`.
fn forward_substitute(l: MatRef<'_, f64>, d: &[f64]) -> Vec<f64> {
    let mut z = vec![0.0; d.len()];
    for a in 0..d.len() {
        let s: f64 = (0..a).map(|b| l[(a, b)] * z[b]).sum();
        z[a] = (d[a] - s) / l[(a, a)];
    }
    z
}

fn shape(what: &'static str, er: usize, ec: usize, fr: usize, fc: usize) -> HmmError {
    HmmError::Shape { what, expected_rows: er, expected_cols: ec, found_rows: fr, found_cols: fc }
}

fn check_shape(what: &'static str, m: MatRef<'_, f64>, rows: usize, cols: usize) -> Result<(), HmmError> {
    if m.nrows() == rows && m.ncols() == cols { Ok(()) } else { Err(shape(what, rows, cols, m.nrows(), m.ncols())) }
}
