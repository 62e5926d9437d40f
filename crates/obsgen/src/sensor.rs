//! What the sensors make of a frame: the features' family ([`Features`])
//! and features they lose ([`Dropout`]).
//!
//! A frame of an action whose signature is `p` (a leaf's, the idle row
//! [`crate::IDLE_PROBABILITY`] of a pause, the noise row
//! [`crate::FOREIGN_PROBABILITY`] of a foreign action, and `0` for the start
//! row) shows:
//!
//! | [`Features`] | feature `j` |
//! |---|---|
//! | `Binary` (the paper's) | 1 with probability `p_j`, else 0 |
//! | `Gaussian { sd }` | `p_j + sd z`, `z` standard normal (Box-Muller from two uniforms) |
//! | `Poisson { scale: c }` | a count, Poisson with mean `c p_j` (events per window; Knuth's product of uniforms) |
//! | `Categorical { symbols: S, accuracy: a }` | the symbol `s_j = min(floor(S p_j), S - 1)` with probability `a`, else one of the other `S - 1` symbols uniformly (a detector that names the tool in the hand, right with probability `a`); a foreign action's frames uniform over the `S` symbols ([`Features::foreign_row`]) |
//! | `Mixed(blocks)` | as its block's family: blocks of consecutive features, each of one of the families above (binary detectors beside continuous positions: `binary*2,gaussian:0.5*3`) |
//!
//! so one signature describes a leaf in every family: the Gaussian's means
//! are the binary probabilities, and `sd` sets how far single frames
//! overlap; a uniform signature gives each categorical feature a uniform
//! true symbol. A categorical value is the symbol as a number (`0.0`,
//! `1.0`, ...), and so is a count. Draws per feature: one uniform for a
//! binary feature and a foreign categorical one, two for a Gaussian or
//! another categorical one, the count plus one for a Poisson one.
//!
//! With a [`Dropout`], each feature of each frame is lost (`NaN` in
//! [`crate::Trajectory::values`]) by a two-state chain per feature: lost at
//! frame 0 with probability `rate`; after a seen frame with probability
//! `e = rate (1 - persistence) / (1 - rate)`, after a lost one with
//! probability `persistence`; so every frame is lost with probability `rate`,
//! and a run of lost frames lasts `1 / (1 - persistence)` frames on average.
//! `persistence = rate` makes the frames independent. The draws of a frame
//! come after its features'; without dropouts none is made.

use rand::Rng;

use crate::{ObsError, unit};

/// The family of every feature of a frame, or of each block of features
/// ([`Features::Mixed`]).
#[derive(Debug, Clone, PartialEq, Default)]
#[non_exhaustive]
pub enum Features {
    /// 0/1 features (the paper's).
    #[default]
    Binary,
    /// Real values: the signature entry plus normal noise of this standard
    /// deviation.
    Gaussian {
        /// Standard deviation of the noise (> 0).
        sd: f64,
    },
    /// Counts: Poisson with mean `scale` times the signature entry.
    Poisson {
        /// Mean count of a signature entry of 1 (> 0, at most 100).
        scale: f64,
    },
    /// Symbols `0 .. symbols`: the signature entry's symbol, named
    /// correctly with probability `accuracy` (module docs).
    Categorical {
        /// Symbols per feature (2 to 1000).
        symbols: usize,
        /// Probability that the true symbol is seen, `(0, 1]`.
        accuracy: f64,
    },
    /// Blocks of consecutive features, `(count, family)` in feature order,
    /// each family one of the others (not `Mixed`), each count at least 1.
    Mixed(Vec<(usize, Features)>),
}

impl Features {
    /// # Errors
    /// [`ObsError::BadFeatures`] for a standard deviation that is not a
    /// positive finite number, a scale, a number of symbols or an accuracy
    /// out of its range, a `Mixed` set with no block, an empty block or a
    /// block that is itself mixed.
    pub fn validate(&self) -> Result<(), ObsError> {
        if let Self::Mixed(blocks) = self {
            if blocks.is_empty() {
                return Err(ObsError::BadFeatures("mixed features need at least one block".into()));
            }
            for (i, (count, family)) in blocks.iter().enumerate() {
                if *count == 0 {
                    return Err(ObsError::BadFeatures(format!("block {i} of the mixed features has no feature")));
                }
                if matches!(family, Self::Mixed(_)) {
                    return Err(ObsError::BadFeatures(format!("block {i} of the mixed features is itself mixed")));
                }
                family.validate().map_err(|e| match e {
                    ObsError::BadFeatures(m) => ObsError::BadFeatures(format!("block {i}: {m}")),
                    other => other,
                })?;
            }
            return Ok(());
        }
        match *self {
            Self::Gaussian { sd } if !(sd.is_finite() && sd > 0.0) => {
                Err(ObsError::BadFeatures(format!("gaussian sd = {sd} must be a positive number")))
            }
            Self::Poisson { scale } if !(scale.is_finite() && scale > 0.0 && scale <= 100.0) => {
                Err(ObsError::BadFeatures(format!("poisson scale = {scale} must be in (0, 100]")))
            }
            Self::Categorical { symbols, .. } if !(2..=1000).contains(&symbols) => {
                Err(ObsError::BadFeatures(format!("categorical symbols = {symbols} must be 2 to 1000")))
            }
            Self::Categorical { accuracy, .. } if !(accuracy > 0.0 && accuracy <= 1.0) => {
                Err(ObsError::BadFeatures(format!("categorical accuracy = {accuracy} must be in (0, 1]")))
            }
            _ => Ok(()),
        }
    }

    /// `n_features` Gaussian features whose standard deviations are drawn
    /// one per feature, in feature order, uniformly from `[min, max]` with
    /// `rng` (one uniform each): a `Mixed` set of one-feature Gaussian
    /// blocks, sensors of different precision.
    ///
    /// # Errors
    /// [`ObsError::BadFeatures`] unless `0 < min <= max`, both finite, and
    /// `n_features >= 1`.
    pub fn gaussian_spreads<R: Rng + ?Sized>(
        n_features: usize,
        min: f64,
        max: f64,
        rng: &mut R,
    ) -> Result<Self, ObsError> {
        if !(min.is_finite() && max.is_finite() && min > 0.0 && min <= max) || n_features == 0 {
            return Err(ObsError::BadFeatures(format!(
                "gaussian spreads {min}..{max} for {n_features} features: need 0 < min <= max and a feature"
            )));
        }
        let blocks = (0..n_features).map(|_| (1, Self::Gaussian { sd: min + (max - min) * unit(rng) })).collect();
        Ok(Self::Mixed(blocks))
    }

    /// The family of feature `j`: its block's for [`Features::Mixed`] (the
    /// last block's past the blocks' features), `self` otherwise. Never
    /// `Mixed`.
    #[must_use]
    pub fn family(&self, j: usize) -> &Self {
        let Self::Mixed(blocks) = self else { return self };
        let mut end = 0;
        for (count, family) in blocks {
            end += count;
            if j < end {
                return family;
            }
        }
        blocks.last().map_or(self, |(_, f)| f)
    }

    /// How many features the blocks of a [`Features::Mixed`] set describe
    /// (`None` for one family, which describes any number).
    #[must_use]
    pub fn n_features(&self) -> Option<usize> {
        match self {
            Self::Mixed(blocks) => Some(blocks.iter().map(|(c, _)| c).sum()),
            _ => None,
        }
    }

    /// # Errors
    /// [`ObsError::BadFeatures`] when this is a `Mixed` set whose blocks do
    /// not describe `n_features` features, or it is not valid
    /// ([`Features::validate`]).
    pub fn validate_for(&self, n_features: usize) -> Result<(), ObsError> {
        self.validate()?;
        match self.n_features() {
            Some(n) if n != n_features => Err(ObsError::BadFeatures(format!(
                "the mixed features' blocks describe {n} features, the frames have {n_features}"
            ))),
            _ => Ok(()),
        }
    }

    /// The true symbol of a categorical feature whose signature entry is `p`.
    #[must_use]
    pub fn symbol(symbols: usize, p: f64) -> usize {
        ((p * symbols as f64).floor().max(0.0) as usize).min(symbols - 1)
    }

    /// The row of a foreign action's frames (an action the task does not
    /// know: uniform noise): [`crate::FOREIGN_PROBABILITY`] per feature for
    /// binary and Gaussian features; for categorical ones `NaN` per
    /// feature, which [`Features::categorical_probability`] and the draws
    /// read as uniform over the symbols.
    #[must_use]
    pub fn foreign_row(&self, n_features: usize) -> Vec<f64> {
        (0..n_features)
            .map(
                |j| {
                    if matches!(self.family(j), Self::Categorical { .. }) {
                        f64::NAN
                    } else {
                        crate::FOREIGN_PROBABILITY
                    }
                },
            )
            .collect()
    }

    /// `P(value | signature entry p)` of feature `j` if it is categorical:
    /// `accuracy` for the true symbol, the rest shared by the others;
    /// `1 / symbols` for the foreign row's `NaN` ([`Features::foreign_row`]);
    /// 0 for a value that is not a symbol; 1 for features of another family.
    #[must_use]
    pub fn categorical_probability(&self, j: usize, p: f64, value: f64) -> f64 {
        let Self::Categorical { symbols, accuracy } = *self.family(j) else { return 1.0 };
        if !(value >= 0.0 && value < symbols as f64 && value.fract() == 0.0) {
            return 0.0;
        }
        if p.is_nan() {
            return 1.0 / symbols as f64;
        }
        if value as usize == Self::symbol(symbols, p) { accuracy } else { (1.0 - accuracy) / (symbols - 1) as f64 }
    }

    /// `ln P(value | signature entry p)` of feature `j`, up to a term that
    /// does not depend on `p` (Gaussian: `ln(sd sqrt(2 pi))`; Poisson:
    /// `ln value!`): what an exact filter needs. `-inf` for a value the
    /// entry cannot show (a count above 0 at rate 0, a value that is not a
    /// symbol or a count).
    #[must_use]
    pub fn log_likelihood(&self, j: usize, p: f64, value: f64) -> f64 {
        match *self.family(j) {
            Self::Binary if value == 1.0 => p.ln(),
            Self::Binary if value == 0.0 => (-p).ln_1p(),
            Self::Binary => f64::NEG_INFINITY,
            Self::Gaussian { sd } => {
                let z = (value - p) / sd;
                -0.5 * z * z
            }
            Self::Poisson { scale } if value >= 0.0 && value.fract() == 0.0 => {
                let rate = scale * p;
                // value ln(rate) with 0 ln 0 = 0.
                if value == 0.0 { -rate } else { value * rate.ln() - rate }
            }
            Self::Poisson { .. } => f64::NEG_INFINITY,
            Self::Categorical { .. } => self.categorical_probability(j, p, value).ln(),
            Self::Mixed(_) => unreachable!("`family` is never mixed"),
        }
    }

    /// Feature `j`'s value for signature entry `p` (module docs).
    pub(crate) fn draw<R: Rng + ?Sized>(&self, j: usize, p: f64, rng: &mut R) -> f64 {
        match *self.family(j) {
            Self::Gaussian { sd } => p + sd * normal(rng),
            Self::Poisson { scale } => {
                // Knuth: the number of uniforms whose product stays above e^-mean.
                let floor = (-scale * p).exp();
                let (mut k, mut prod) = (0u32, unit(rng));
                while prod > floor {
                    k += 1;
                    prod *= unit(rng);
                }
                f64::from(k)
            }
            Self::Categorical { symbols, .. } if p.is_nan() => {
                ((unit(rng) * symbols as f64) as usize).min(symbols - 1) as f64
            }
            Self::Categorical { symbols, accuracy } => {
                let truth = Self::symbol(symbols, p);
                let (hit, other) = (unit(rng) < accuracy, unit(rng));
                if hit {
                    truth as f64
                } else {
                    let k = ((other * (symbols - 1) as f64) as usize).min(symbols - 2);
                    (if k >= truth { k + 1 } else { k }) as f64
                }
            }
            Self::Binary => f64::from(u8::from(unit(rng) < p)),
            Self::Mixed(_) => unreachable!("`family` is never mixed"),
        }
    }

    /// Whether frames are 0/1 (every block binary, for a `Mixed` set).
    #[must_use]
    pub fn is_binary(&self) -> bool {
        match self {
            Self::Binary => true,
            Self::Mixed(blocks) => blocks.iter().all(|(_, f)| f.is_binary()),
            _ => false,
        }
    }
}

/// `binary`, `gaussian:SD`, `poisson:SCALE` or `categorical:S:ACCURACY`; or
/// blocks of them joined by `,`, each `FAMILY*COUNT`
/// (`binary*2,gaussian:0.5*3`: [`Features::Mixed`]; the `supportive`
/// command's `--emission` spells its blocks the same way).
impl std::str::FromStr for Features {
    type Err = ObsError;
    fn from_str(s: &str) -> Result<Self, ObsError> {
        let s = s.trim();
        if s.contains(',') || s.contains('*') {
            let blocks = s
                .split(',')
                .map(|b| {
                    let (family, n) = b.trim().rsplit_once('*').ok_or_else(|| {
                        ObsError::BadFeatures(format!("`{}`: a block of mixed features is `FAMILY*COUNT`", b.trim()))
                    })?;
                    let n = n
                        .trim()
                        .parse()
                        .map_err(|_| ObsError::BadFeatures(format!("`{}` is not a number of features", n.trim())))?;
                    Ok((n, single(family.trim())?))
                })
                .collect::<Result<Vec<_>, ObsError>>()?;
            let f = Self::Mixed(blocks);
            f.validate()?;
            return Ok(f);
        }
        single(s)
    }
}

/// One family's text.
fn single(s: &str) -> Result<Features, ObsError> {
    let num = |v: &str| v.trim().parse::<f64>().map_err(|_| ObsError::BadFeatures(format!("`{v}` is not a number")));
    let f = match s.split_once(':') {
        None if s == "binary" => Features::Binary,
        Some(("gaussian", sd)) => Features::Gaussian { sd: num(sd)? },
        Some(("poisson", c)) => Features::Poisson { scale: num(c)? },
        Some(("categorical", rest)) => {
            let (n, a) = rest.split_once(':').ok_or_else(|| {
                ObsError::BadFeatures(format!("`{s}`: categorical features are `categorical:SYMBOLS:ACCURACY`"))
            })?;
            let symbols =
                n.trim().parse().map_err(|_| ObsError::BadFeatures(format!("`{n}` is not a number of symbols")))?;
            Features::Categorical { symbols, accuracy: num(a)? }
        }
        _ => {
            return Err(ObsError::BadFeatures(format!(
                "`{s}` is not `binary`, `gaussian:SD`, `poisson:SCALE`, `categorical:SYMBOLS:ACCURACY` or blocks `FAMILY*COUNT,...`"
            )));
        }
    };
    f.validate()?;
    Ok(f)
}

/// Features lost by the sensors (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[non_exhaustive]
pub struct Dropout {
    /// Probability that a feature of a frame is lost, `[0, 1)`.
    pub rate: f64,
    /// Probability that a lost feature stays lost at the next frame, `[0,
    /// 1)`; `rate` for independent frames.
    pub persistence: f64,
}

impl Dropout {
    /// No feature is ever lost.
    pub const NONE: Self = Self { rate: 0.0, persistence: 0.0 };

    /// Each feature of each frame lost with probability `rate`, independently.
    #[must_use]
    pub fn independent(rate: f64) -> Self {
        Self { rate, persistence: rate }
    }

    /// Lost with probability `rate`, in runs of `1 / (1 - persistence)`
    /// frames on average.
    #[must_use]
    pub fn bursts(rate: f64, persistence: f64) -> Self {
        Self { rate, persistence }
    }

    /// Whether nothing is lost.
    #[must_use]
    pub fn is_none(&self) -> bool {
        self.rate == 0.0
    }

    /// The probability of losing a feature after a seen frame.
    fn entry(&self) -> f64 {
        self.rate * (1.0 - self.persistence) / (1.0 - self.rate)
    }

    /// # Errors
    /// [`ObsError::BadDropout`] for a rate or persistence outside `[0, 1)`,
    /// or a pair no chain has (`entry > 1`: runs too short for the rate).
    pub fn validate(&self) -> Result<(), ObsError> {
        let bad = |m: String| Err(ObsError::BadDropout(m));
        if !(0.0..1.0).contains(&self.rate) {
            return bad(format!("rate = {} must be in [0, 1)", self.rate));
        }
        if !(0.0..1.0).contains(&self.persistence) {
            return bad(format!("persistence = {} must be in [0, 1)", self.persistence));
        }
        if self.entry() > 1.0 {
            return bad(format!(
                "rate = {} with persistence = {}: runs this short cannot lose that much (persistence >= {} needed)",
                self.rate,
                self.persistence,
                (2.0 * self.rate - 1.0) / self.rate
            ));
        }
        Ok(())
    }

    /// Marks the features of the next frame lost (`lost`, one per feature,
    /// the previous frame's on entry; `first`: the frame is the first).
    pub(crate) fn step<R: Rng + ?Sized>(&self, lost: &mut [bool], first: bool, rng: &mut R) {
        let e = self.entry();
        for l in lost.iter_mut() {
            let p = if first {
                self.rate
            } else if *l {
                self.persistence
            } else {
                e
            };
            *l = unit(rng) < p;
        }
    }
}

/// `R` (independent) or `R:P` (persistence `P`).
impl std::str::FromStr for Dropout {
    type Err = ObsError;
    fn from_str(s: &str) -> Result<Self, ObsError> {
        let num = |v: &str| v.trim().parse::<f64>().map_err(|_| ObsError::BadDropout(format!("`{v}` is not a number")));
        let d = match s.split_once(':') {
            None => Self::independent(num(s)?),
            Some((r, p)) => Self::bursts(num(r)?, num(p)?),
        };
        d.validate()?;
        Ok(d)
    }
}

/// A standard normal draw from two uniforms (Box-Muller, portable).
pub(crate) fn normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    let u1 = 1.0 - unit(rng);
    let u2 = unit(rng);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The draws at the ends: a binary feature at 0 and 1, a categorical one
    /// at accuracy 1 (always the true symbol), a Poisson one at rate 0.
    #[test]
    fn draws_at_the_ends() {
        let mut rng = crate::seed::rng(7);
        for _ in 0..200 {
            assert_eq!(Features::Binary.draw(0, 0.0, &mut rng), 0.0);
            assert_eq!(Features::Binary.draw(0, 1.0, &mut rng), 1.0);
            let sure = Features::Categorical { symbols: 4, accuracy: 1.0 };
            assert_eq!(sure.draw(0, 0.6, &mut rng), 2.0);
            let never = Features::Categorical { symbols: 2, accuracy: 1e-12 };
            assert_eq!(never.draw(0, 0.9, &mut rng), 0.0);
            assert_eq!(Features::Poisson { scale: 3.0 }.draw(0, 0.0, &mut rng), 0.0);
        }
    }
}
