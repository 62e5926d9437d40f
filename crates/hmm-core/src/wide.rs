//! Non-negative numbers of a range no recursion leaves: `m 2^(600 e)` with
//! an `f64` mantissa `m` in `[2^-300, 2^300)` (or 0) and an `i32` exponent
//! `e`, so that products and sums of forward and backward variables keep
//! the relative precision of an `f64` over any length of sequence, with no
//! logarithm or exponential per term (the log-space recursions take one
//! exponential per edge and step).
//!
//! The bands of two exponents do not overlap, so the larger of two
//! numbers has the larger exponent; a sum whose exponents differ by two or
//! more is the larger term (the smaller is below `2^-600` of it), and one
//! whose exponents differ by one adds the smaller term's mantissa scaled by
//! `2^-600` (a subnormal or a zero then loses only what lies below `2^-600`
//! of the sum). A product of two mantissas lies in `[2^-600, 2^600)`, a
//! normal `f64`: it is exact to the last bit before its one rescaling.

/// Bits of a step of the exponent.
const STEP: i32 = 600;
/// `2^600` and `2^-600`.
const UP: f64 = f64::from_bits(((1023 + STEP) as u64) << 52);
const DOWN: f64 = f64::from_bits(((1023 - STEP) as u64) << 52);
/// The mantissa's band, `[2^-300, 2^300)`.
const HIGH: f64 = f64::from_bits(((1023 + STEP / 2) as u64) << 52);
const LOW: f64 = f64::from_bits(((1023 - STEP / 2) as u64) << 52);
/// `ln 2^600`.
const LN_STEP: f64 = STEP as f64 * std::f64::consts::LN_2;

/// A non-negative number of wide range (module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Wide {
    m: f64,
    e: i32,
}

impl Wide {
    /// 0, its exponent below any other number's (and far from overflow
    /// when two are added).
    pub(crate) const ZERO: Self = Self { m: 0.0, e: i32::MIN / 4 };
    pub(crate) const ONE: Self = Self { m: 1.0, e: 0 };

    /// `x` (non-negative and finite, not checked; NaN gives 0).
    pub(crate) fn from_f64(x: f64) -> Self {
        if x.is_nan() || x <= 0.0 {
            return Self::ZERO;
        }
        let (mut m, mut e) = (x, 0);
        while m >= HIGH {
            m *= DOWN;
            e += 1;
        }
        while m < LOW {
            m *= UP;
            e -= 1;
        }
        Self { m, e }
    }

    /// `e^l` (`-inf` gives 0; `l` not NaN nor `+inf`, not checked).
    pub(crate) fn from_ln(l: f64) -> Self {
        if l == f64::NEG_INFINITY {
            return Self::ZERO;
        }
        let e = (l / LN_STEP).round();
        let w = Self { m: (l - e * LN_STEP).exp(), e: e as i32 };
        // Rounding may leave the mantissa a hair outside its band.
        Self::from_f64(w.m).times_step(w.e)
    }

    /// `self 2^(600 k)`.
    fn times_step(self, k: i32) -> Self {
        if self.m == 0.0 { Self::ZERO } else { Self { m: self.m, e: self.e + k } }
    }

    pub(crate) fn is_zero(self) -> bool {
        self.m == 0.0
    }

    /// `ln self` (`-inf` for 0).
    pub(crate) fn ln(self) -> f64 {
        if self.m == 0.0 { f64::NEG_INFINITY } else { self.m.ln() + f64::from(self.e) * LN_STEP }
    }

    /// The nearest `f64` (0 below its range, `inf` above it).
    pub(crate) fn to_f64(self) -> f64 {
        match self.e {
            0 => self.m,
            -1 => self.m * DOWN,
            -2 => self.m * DOWN * DOWN,
            1 => self.m * UP,
            2 => self.m * UP * UP,
            e if e < 0 => 0.0,
            _ => f64::INFINITY,
        }
    }

    /// `1 / self` (`inf` as the largest number for 0, never read).
    pub(crate) fn recip(self) -> Self {
        if self.m == 0.0 {
            return Self { m: f64::INFINITY, e: i32::MAX / 4 };
        }
        // `1 / m` lies in `(2^-300, 2^300]`.
        let m = 1.0 / self.m;
        if m >= HIGH { Self { m: m * DOWN, e: 1 - self.e } } else { Self { m, e: -self.e } }
    }

    #[inline(always)]
    pub(crate) fn mul(self, o: Self) -> Self {
        let m = self.m * o.m;
        let e = self.e + o.e;
        if m >= HIGH {
            Self { m: m * DOWN, e: e + 1 }
        } else if m < LOW {
            if m == 0.0 { Self::ZERO } else { Self { m: m * UP, e: e - 1 } }
        } else {
            Self { m, e }
        }
    }

    /// `(self o)` as the nearest `f64` (as `self.mul(o).to_f64()`, without
    /// the product's rescaling).
    #[inline(always)]
    pub(crate) fn mul_to_f64(self, o: Self) -> f64 {
        // The product of two mantissas lies in `[2^-600, 2^600)`.
        let m = self.m * o.m;
        match self.e + o.e {
            0 => m,
            -1 => m * DOWN,
            -2 => m * DOWN * DOWN,
            1 => m * UP,
            e if e < 0 => 0.0,
            _ => f64::INFINITY,
        }
    }

    #[inline(always)]
    pub(crate) fn add(self, o: Self) -> Self {
        let (a, b) = if self.e >= o.e { (self, o) } else { (o, self) };
        let m = match a.e - b.e {
            0 => a.m + b.m,
            1 => a.m + b.m * DOWN,
            _ => a.m,
        };
        if m >= HIGH { Self { m: m * DOWN, e: a.e + 1 } } else { Self { m, e: a.e } }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values far outside `f64`'s range keep their logarithms through
    /// products and sums, against sums of logarithms worked by hand.
    #[test]
    fn products_and_sums_keep_their_logarithms_beyond_f64() {
        // e^-5000 * e^-3000 = e^-8000; e^-8000 + e^-8000 = 2 e^-8000.
        let a = Wide::from_ln(-5000.0).mul(Wide::from_ln(-3000.0));
        assert!((a.ln() + 8000.0).abs() < 1e-9);
        assert!((a.add(a).ln() - (-8000.0 + std::f64::consts::LN_2)).abs() < 1e-9);
        // e^-8000 + e^-8001 = e^-8000 (1 + 1/e): exponents one step apart
        // or the same, either way.
        let b = Wide::from_ln(-8001.0);
        let want = -8000.0 + (1.0 + (-1.0f64).exp()).ln();
        assert!((a.add(b).ln() - want).abs() < 1e-9, "{}", a.add(b).ln());
        assert!((b.add(a).ln() - want).abs() < 1e-9);
        // Terms 416 and 1,000 nats apart (one step of 600 bits is 415.9).
        for gap in [200.0, 416.0, 500.0, 1000.0] {
            let s = Wide::from_ln(-8000.0).add(Wide::from_ln(-8000.0 - gap));
            let want = -8000.0 + (-gap).exp().ln_1p();
            assert!((s.ln() - want).abs() < 1e-9, "gap {gap}: {} against {want}", s.ln());
        }
        // Zero is the identity of sums and absorbs products.
        assert_eq!(a.add(Wide::ZERO), a);
        assert!(a.mul(Wide::ZERO).is_zero());
        assert!(Wide::ZERO.add(Wide::ZERO).is_zero());
        // Back to f64 within its range, 0 below it.
        assert_eq!(Wide::from_f64(0.375).to_f64(), 0.375);
        assert_eq!(Wide::from_f64(3e-310).to_f64(), 3e-310);
        assert_eq!(Wide::from_f64(1e300).to_f64(), 1e300);
        assert_eq!(Wide::from_ln(-800.0).to_f64(), 0.0);
        let x = Wide::from_ln(-3000.0);
        assert!((x.mul(x.recip()).to_f64() - 1.0).abs() < 1e-15);
        assert!((Wide::from_ln(-700.0).to_f64().ln() + 700.0).abs() < 1e-12);
        // Products straight to f64: e^-300 e^-400, e^200 e^-900, e^-500 e^-500
        // (below f64's range), 2^-600 2^-600 2^-600 (subnormal), 0.5 0.25.
        for (a, b) in [(-300.0, -400.0), (200.0, -900.0), (-500.0, -500.0), (-1.0, 0.5)] {
            let (x, y) = (Wide::from_ln(a), Wide::from_ln(b));
            assert_eq!(x.mul_to_f64(y), x.mul(y).to_f64(), "{a} {b}");
        }
        assert!((Wide::from_ln(-700.0).mul_to_f64(Wide::from_ln(-10.0)).ln() + 710.0).abs() < 1e-9);
        assert_eq!(Wide::from_ln(-500.0).mul_to_f64(Wide::from_ln(-500.0)), 0.0);
        assert_eq!(Wide::from_f64(0.5).mul_to_f64(Wide::from_f64(0.25)), 0.125);
    }

    /// Every number built is in its normal form (the mantissa in its band),
    /// whatever the operation.
    #[test]
    fn every_result_is_normalised() {
        let values: Vec<Wide> = [-3000.0, -700.0, -208.0, -1.0, 0.0, 3.0, 207.9, 208.0, 415.0, 700.0]
            .iter()
            .map(|&l| Wide::from_ln(l))
            .chain([Wide::from_f64(5e-324), Wide::from_f64(1.7e308), Wide::ONE])
            .collect();
        let ok = |w: Wide| w.m == 0.0 || (LOW..HIGH).contains(&w.m);
        for &a in &values {
            assert!(ok(a) && ok(a.recip()));
            for &b in &values {
                assert!(ok(a.mul(b)) && ok(a.add(b)), "{a:?} {b:?}");
            }
        }
    }

    /// Conversions to `f64` in every band of the exponent, products
    /// straight to `f64` of each exponent, and reciprocals at the band's
    /// edges: powers of two whose results are worked by hand (`2^a 2^b =
    /// 2^(a+b)`, 0 below `f64`'s range, infinity above it), every number
    /// built in its normal form.
    #[test]
    fn conversions_products_and_reciprocals_in_every_band() {
        let p = |k: i32| 2f64.powi(k);
        let ok = |w: Wide| w.m == 0.0 || (LOW..HIGH).contains(&w.m);
        for k in [-1000, -700, -400, -301, -300, -299, 0, 299, 300, 301, 400, 700, 1000] {
            let w = Wide::from_f64(p(k));
            assert!(ok(w), "2^{k}: {w:?}");
            assert_eq!(w.to_f64(), p(k), "2^{k}");
            let r = w.recip();
            assert!(ok(r), "1 / 2^{k}: {r:?}");
            assert_eq!(r.to_f64(), p(-k), "1 / 2^{k}");
        }
        assert_eq!(Wide::from_ln(-3000.0).to_f64(), 0.0);
        assert_eq!(Wide::from_ln(3000.0).to_f64(), f64::INFINITY);
        // Exponents of the product -3 to 2 (700 + 700 is beyond `f64`).
        let pairs =
            [(-1000, -700), (-700, -700), (-350, -350), (-400, 100), (-200, -100), (100, 100), (400, 0), (400, 200)];
        for (a, b) in pairs.into_iter().chain([(700, 700)]) {
            let (x, y) = (Wide::from_f64(p(a)), Wide::from_f64(p(b)));
            assert_eq!(x.mul_to_f64(y), p(a + b), "2^{a} 2^{b}");
            assert!(ok(x.mul(y)), "2^{a} 2^{b}");
        }
        assert_eq!(Wide::from_ln(3000.0).mul_to_f64(Wide::ONE), f64::INFINITY);
        // A product exactly at the band's lower edge stays there.
        let e = Wide::from_f64(p(-150));
        assert!(ok(e.mul(e)) && e.mul(e).to_f64() == p(-300));
    }
}
