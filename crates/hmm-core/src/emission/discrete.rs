//! Independent discrete features: Bernoulli, categorical, Poisson.

use faer::{Mat, MatRef};
use rand::Rng;

use crate::em::unit_open;
use crate::sample::categorical;

use crate::HmmError;

/// Adds to `occupancy`, `first` and `second` the sums of `gamma_tj`,
/// `gamma_tj E[x_tf]` and `gamma_tj E[x_tf^2]` over the frames, with a
/// missing `x_tf` given `E[x] = mean(j, f)` and `E[x^2] = square(j, f)`.
pub(super) fn moments(
    frames: MatRef<'_, f64>,
    gamma: MatRef<'_, f64>,
    occupancy: &mut [f64],
    first: &mut Mat<f64>,
    second: &mut Mat<f64>,
    mean: impl Fn(usize, usize) -> f64,
    square: impl Fn(usize, usize) -> f64,
) {
    for t in 0..frames.nrows() {
        for (j, occ) in occupancy.iter_mut().enumerate() {
            let g = gamma[(t, j)];
            *occ += g;
            for f in 0..frames.ncols() {
                let x = frames[(t, f)];
                let (m, s) = if x.is_nan() { (mean(j, f), square(j, f)) } else { (x, x * x) };
                first[(j, f)] += g * m;
                second[(j, f)] += g * s;
            }
        }
    }
}

/// Adds `term(j, f, x)` over the observed values `x` of every frame to
/// `out[(t, j)]`, for `k` states.
fn add_per_feature(frames: MatRef<'_, f64>, k: usize, out: &mut Mat<f64>, term: impl Fn(usize, usize, f64) -> f64) {
    for t in 0..frames.nrows() {
        for j in 0..k {
            let mut s = 0.0;
            for f in 0..frames.ncols() {
                let x = frames[(t, f)];
                if !x.is_nan() {
                    s += term(j, f, x);
                }
            }
            out[(t, j)] += s;
        }
    }
}

/// A `K x F` parameter matrix with at least one state and one feature,
/// every entry passing `check` (which says what is wrong otherwise).
fn checked(what: &'static str, m: Mat<f64>, check: impl Fn(f64) -> Option<String>) -> Result<Mat<f64>, HmmError> {
    if m.nrows() == 0 {
        return Err(HmmError::NoStates);
    }
    if m.ncols() == 0 {
        return Err(HmmError::NoFeatures);
    }
    for j in 0..m.nrows() {
        for f in 0..m.ncols() {
            if let Some(reason) = check(m[(j, f)]) {
                return Err(HmmError::BadParameter { what, state: j, reason });
            }
        }
    }
    Ok(m)
}

/// What is wrong with `p` as a probability, if anything.
fn not_a_probability(p: f64) -> Option<String> {
    (!(0.0..=1.0).contains(&p)).then(|| format!("{p} is not a probability in [0, 1]"))
}

fn check_probability(what: &'static str, state: usize, p: f64) -> Result<(), HmmError> {
    not_a_probability(p).map_or(Ok(()), |reason| Err(HmmError::BadParameter { what, state, reason }))
}

/// Independent 0/1 features: `p[(j, f)] = P(x_f = 1 | state j)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Bernoulli {
    p: Mat<f64>,
}

impl Bernoulli {
    /// # Errors
    /// [`HmmError::NoStates`], [`HmmError::NoFeatures`],
    /// [`HmmError::BadParameter`] for a value outside `[0, 1]`.
    pub fn new(p: Mat<f64>) -> Result<Self, HmmError> {
        let p = checked("Bernoulli probabilities", p, not_a_probability)?;
        Ok(Self { p })
    }

    /// `P(x_f = 1 | state j)`, `K x F`.
    #[must_use]
    pub fn probabilities(&self) -> MatRef<'_, f64> {
        self.p.as_ref()
    }

    pub(super) fn n_states(&self) -> usize {
        self.p.nrows()
    }

    pub(super) fn n_features(&self) -> usize {
        self.p.ncols()
    }

    pub(super) fn add_log_probs(&self, frames: MatRef<'_, f64>, out: &mut Mat<f64>) {
        add_per_feature(frames, self.n_states(), out, |j, f, x| {
            let p = self.p[(j, f)];
            if x == 1.0 { p.ln() } else { (1.0 - p).ln() }
        });
    }

    pub(super) fn m_step(&self, occupancy: &[f64], first: &Mat<f64>, floor: f64) -> Result<Self, HmmError> {
        let p = Mat::from_fn(self.n_states(), self.n_features(), |j, f| {
            if occupancy[j] > 0.0 { (first[(j, f)] / occupancy[j]).clamp(floor, 1.0 - floor) } else { self.p[(j, f)] }
        });
        Self::new(p)
    }

    pub(super) fn sample<R: Rng + ?Sized>(&self, state: usize, rng: &mut R) -> Vec<f64> {
        (0..self.n_features()).map(|f| f64::from(u8::from(unit_open(rng) < self.p[(state, f)]))).collect()
    }
}

/// Independent categorical features, feature `f` with its own symbols:
/// `probs[f][(j, s)] = P(x_f = s | state j)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Categorical {
    probs: Vec<Mat<f64>>,
    symbols: Vec<usize>,
}

impl Categorical {
    /// One `K x symbols` matrix per feature, rows summing to 1.
    ///
    /// # Errors
    /// [`HmmError::NoFeatures`], [`HmmError::NoStates`],
    /// [`HmmError::Shape`] for features with different numbers of states,
    /// [`HmmError::BadParameter`] for a row that is not a distribution.
    pub fn new(probs: Vec<Mat<f64>>) -> Result<Self, HmmError> {
        let Some(k) = probs.first().map(Mat::nrows) else { return Err(HmmError::NoFeatures) };
        if k == 0 {
            return Err(HmmError::NoStates);
        }
        for p in &probs {
            if p.nrows() != k || p.ncols() == 0 {
                return Err(HmmError::Shape {
                    what: "categorical probabilities",
                    expected_rows: k,
                    expected_cols: p.ncols().max(1),
                    found_rows: p.nrows(),
                    found_cols: p.ncols(),
                });
            }
            for j in 0..k {
                let row: Vec<f64> = (0..p.ncols()).map(|s| p[(j, s)]).collect();
                for &v in &row {
                    check_probability("categorical probabilities", j, v)?;
                }
                let sum: f64 = row.iter().sum();
                if (sum - 1.0).abs() > 1e-6 {
                    return Err(HmmError::BadParameter {
                        what: "categorical probabilities",
                        state: j,
                        reason: format!("a row sums to {sum}, not 1"),
                    });
                }
            }
        }
        let symbols = probs.iter().map(Mat::ncols).collect();
        Ok(Self { probs, symbols })
    }

    /// Each feature's `K x symbols` probabilities.
    #[must_use]
    pub fn probabilities(&self) -> &[Mat<f64>] {
        &self.probs
    }

    /// Each feature's number of symbols.
    #[must_use]
    pub fn n_symbols(&self) -> &[usize] {
        &self.symbols
    }

    pub(super) fn n_states(&self) -> usize {
        self.probs[0].nrows()
    }

    pub(super) fn n_features(&self) -> usize {
        self.probs.len()
    }

    pub(super) fn add_log_probs(&self, frames: MatRef<'_, f64>, out: &mut Mat<f64>) {
        add_per_feature(frames, self.n_states(), out, |j, f, x| self.probs[f][(j, x as usize)].ln());
    }

    pub(super) fn accumulate(&self, counts: &mut [Mat<f64>], frames: MatRef<'_, f64>, gamma: MatRef<'_, f64>) {
        for t in 0..frames.nrows() {
            for (f, (c, p)) in counts.iter_mut().zip(&self.probs).enumerate() {
                let x = frames[(t, f)];
                for j in 0..self.n_states() {
                    let g = gamma[(t, j)];
                    if x.is_nan() {
                        // A missing symbol: expected counts from the state's
                        // own distribution.
                        for s in 0..p.ncols() {
                            c[(j, s)] += g * p[(j, s)];
                        }
                    } else {
                        c[(j, x as usize)] += g;
                    }
                }
            }
        }
    }

    pub(super) fn m_step(&self, counts: &[Mat<f64>], prior: f64) -> Result<Self, HmmError> {
        let probs = counts
            .iter()
            .zip(&self.probs)
            .map(|(c, old)| {
                Mat::from_fn(c.nrows(), c.ncols(), |j, s| {
                    let total: f64 = (0..c.ncols()).map(|u| (c[(j, u)] + prior - 1.0).max(0.0)).sum();
                    if total > 0.0 { (c[(j, s)] + prior - 1.0).max(0.0) / total } else { old[(j, s)] }
                })
            })
            .collect();
        Self::new(probs)
    }

    pub(super) fn sample<R: Rng + ?Sized>(&self, state: usize, rng: &mut R) -> Vec<f64> {
        self.probs.iter().map(|p| categorical(rng, (0..p.ncols()).map(|s| p[(state, s)])) as f64).collect()
    }
}

/// Independent counts: `rates[(j, f)]`, the mean of feature `f` in state `j`.
#[derive(Debug, Clone, PartialEq)]
pub struct Poisson {
    rates: Mat<f64>,
}

impl Poisson {
    /// # Errors
    /// [`HmmError::NoStates`], [`HmmError::NoFeatures`],
    /// [`HmmError::BadParameter`] for a rate that is negative or not finite.
    pub fn new(rates: Mat<f64>) -> Result<Self, HmmError> {
        let rates = checked("Poisson rates", rates, |r| {
            (!(r >= 0.0 && r.is_finite())).then(|| format!("{r} is not a finite rate >= 0"))
        })?;
        Ok(Self { rates })
    }

    /// The rates, `K x F` (hmmlearn's `lambdas_`).
    #[must_use]
    pub fn rates(&self) -> MatRef<'_, f64> {
        self.rates.as_ref()
    }

    pub(super) fn n_states(&self) -> usize {
        self.rates.nrows()
    }

    pub(super) fn n_features(&self) -> usize {
        self.rates.ncols()
    }

    pub(super) fn add_log_probs(&self, frames: MatRef<'_, f64>, out: &mut Mat<f64>) {
        add_per_feature(frames, self.n_states(), out, |j, f, x| {
            let lam = self.rates[(j, f)];
            // x ln(lambda) with 0 ln 0 = 0.
            let xl = if x == 0.0 { 0.0 } else { x * lam.ln() };
            xl - lam - libm::lgamma(x + 1.0)
        });
    }

    pub(super) fn m_step(&self, occupancy: &[f64], first: &Mat<f64>, prior: (f64, f64)) -> Result<Self, HmmError> {
        let (alpha, beta) = prior;
        let total: f64 = occupancy.iter().sum();
        let rates = Mat::from_fn(self.n_states(), self.n_features(), |j, f| {
            if occupancy[j] > 0.0 {
                (alpha + total * first[(j, f)] / occupancy[j]) / (beta + total)
            } else {
                self.rates[(j, f)]
            }
        });
        Self::new(rates)
    }

    pub(super) fn sample<R: Rng + ?Sized>(&self, state: usize, rng: &mut R) -> Vec<f64> {
        (0..self.n_features())
            .map(|f| {
                let lam = self.rates[(state, f)];
                if lam > 0.0 {
                    rand_distr::Distribution::sample(&rand_distr::Poisson::new(lam).expect("a positive rate"), rng)
                } else {
                    0.0
                }
            })
            .collect()
    }
}
