//! An emission's parameters as one vector and back, for SQUAREM
//! (`crate::Acceleration::Squarem`) in both engines: Bernoulli and
//! categorical probabilities as they are (a linear extrapolation keeps a
//! categorical row's sum), diagonal Gaussian means as they are and their
//! variances in log space, Poisson rates in log space (so that an
//! extrapolation keeps them positive), independent blocks one after the
//! other. Full, spherical and tied Gaussians are not extrapolated.

use faer::Mat;

use super::{Bernoulli, Categorical, Covariance, Emission, Gaussian, Poisson};

/// Whether SQUAREM extrapolates emission `e`.
pub(crate) fn extrapolates(e: &Emission) -> bool {
    match e {
        Emission::Gaussian(g) => g.covariance() == Covariance::Diag,
        Emission::Independent(blocks) => blocks.iter().all(extrapolates),
        _ => true,
    }
}

/// How one parameter of [`push`] is bounded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Bound {
    /// A Bernoulli probability: within its M-step's floor.
    Floored,
    /// A categorical probability: within `[0, 1]`.
    Probability,
    /// A mean or a logarithm: any finite number.
    Free,
}

impl Bound {
    /// The closed range, Bernoulli probabilities within `[floor, 1 - floor]`.
    pub(crate) fn range(self, floor: f64) -> (f64, f64) {
        match self {
            Self::Floored => (floor, 1.0 - floor),
            Self::Probability => (0.0, 1.0),
            Self::Free => (f64::MIN, f64::MAX),
        }
    }
}

/// Appends emission `e`'s parameters to `out` and their bounds to `bounds`
/// (`e` one that [`extrapolates`]).
pub(crate) fn push(e: &Emission, out: &mut Vec<f64>, bounds: &mut Vec<Bound>) {
    match e {
        Emission::Bernoulli(b) => {
            let p = b.probabilities();
            for g in 0..p.nrows() {
                out.extend((0..p.ncols()).map(|j| p[(g, j)]));
            }
            bounds.resize(out.len(), Bound::Floored);
        }
        Emission::Gaussian(g) => {
            let (means, covars) = (g.means(), g.covars());
            let f = means.ncols();
            for k in 0..means.nrows() {
                out.extend((0..f).map(|j| means[(k, j)]));
            }
            for c in covars {
                out.extend((0..f).map(|j| c[(j, j)].ln()));
            }
            bounds.resize(out.len(), Bound::Free);
        }
        Emission::Poisson(p) => {
            let r = p.rates();
            for g in 0..r.nrows() {
                out.extend((0..r.ncols()).map(|j| r[(g, j)].ln()));
            }
            bounds.resize(out.len(), Bound::Free);
        }
        Emission::Categorical(c) => {
            for p in c.probabilities() {
                for g in 0..p.nrows() {
                    out.extend((0..p.ncols()).map(|s| p[(g, s)]));
                }
            }
            bounds.resize(out.len(), Bound::Probability);
        }
        Emission::Independent(blocks) => {
            for b in blocks {
                push(b, out, bounds);
            }
        }
    }
}

/// The emission of `e0`'s family and shape from the parameters `em` that
/// [`push`] laid out, from `*at` on (`same(i)`: entry `i` is the same in
/// the three iterates, so that a variance or rate stays `e0`'s bit for bit,
/// not its logarithm's exponential); `at` moves past them. `None` for an
/// emission its family refuses.
pub(crate) fn rebuild(e0: &Emission, em: &[f64], at: &mut usize, same: &dyn Fn(usize) -> bool) -> Option<Emission> {
    let mut take = |n: usize| {
        let start = *at;
        *at += n;
        start
    };
    Some(match e0 {
        Emission::Bernoulli(b) => {
            let (g_n, f) = (b.probabilities().nrows(), b.probabilities().ncols());
            let r = take(g_n * f);
            Emission::Bernoulli(Bernoulli::new(Mat::from_fn(g_n, f, |g, j| em[r + g * f + j])).ok()?)
        }
        Emission::Gaussian(g0) => {
            let (g_n, f) = (g0.means().nrows(), g0.means().ncols());
            let (rm, rv) = (take(g_n * f), take(g_n * f));
            let means = Mat::from_fn(g_n, f, |g, j| em[rm + g * f + j]);
            let covars = g0.covars();
            let vars = Mat::from_fn(g_n, f, |g, j| {
                let i = rv + g * f + j;
                if same(i) { covars[g][(j, j)] } else { em[i].exp() }
            });
            Emission::Gaussian(Gaussian::diag(means, &vars).ok()?)
        }
        Emission::Poisson(p0) => {
            let r0 = p0.rates();
            let (g_n, f) = (r0.nrows(), r0.ncols());
            let r = take(g_n * f);
            let rates = Mat::from_fn(g_n, f, |g, j| {
                let i = r + g * f + j;
                if same(i) { r0[(g, j)] } else { em[i].exp() }
            });
            Emission::Poisson(Poisson::new(rates).ok()?)
        }
        Emission::Categorical(c0) => {
            let mut probs = Vec::with_capacity(c0.probabilities().len());
            for p0 in c0.probabilities() {
                let (g_n, s_n) = (p0.nrows(), p0.ncols());
                let r = take(g_n * s_n);
                probs.push(Mat::from_fn(g_n, s_n, |g, s| em[r + g * s_n + s]));
            }
            Emission::Categorical(Categorical::new(probs).ok()?)
        }
        Emission::Independent(blocks) => {
            let parts = blocks.iter().map(|b| rebuild(b, em, at, same)).collect::<Option<Vec<_>>>()?;
            Emission::independent(parts).ok()?
        }
    })
}
