//! The Bernoulli-emission HMM and its validating constructor.

use faer::Mat;

use crate::HmmError;

/// Tolerance on the sum of a start vector or transition row.
pub(crate) const STOCHASTIC_TOL: f64 = 1e-6;

/// A hidden Markov model with `K` states and `F` conditionally independent
/// Bernoulli features per frame.
///
/// * `start[k]` = P(H_0 = k)
/// * `transitions[(i, j)]` = P(H_t+1 = j | H_t = i)
/// * `emission[(k, f)]` = P(y_t,f = 1 | H_t = k)
///
/// The constructor checks every invariant once (shapes, probabilities in
/// [0, 1], rows summing to 1 within 1e-6; rows off by more than 1e-12 are
/// rescaled, the others kept bit for bit) and
/// precomputes the logarithms that inference needs, so no inference routine
/// re-validates.
#[derive(Debug, Clone)]
pub struct BernoulliHmm {
    start: Vec<f64>,
    transitions: Mat<f64>,
    emission: Mat<f64>,
    pub(crate) cache: Cache,
}

/// Derived quantities, recomputed only by the constructor.
#[derive(Debug, Clone)]
pub(crate) struct Cache {
    pub(crate) log_start: Vec<f64>,
    /// `ln transitions`, K x K.
    pub(crate) log_transitions: Mat<f64>,
    /// The same, row-major: `log_transition_rows[i * K + j] = ln a_ij` (for
    /// the Viterbi recursion, which walks rows).
    pub(crate) log_transition_rows: Vec<f64>,
    /// `ln p`, K x F.
    pub(crate) log_p: Mat<f64>,
    /// `ln (1 - p)`, K x F.
    pub(crate) log_q: Mat<f64>,
    /// `ln p - ln(1 - p)`, transposed: F x K (only meaningful when `open`).
    pub(crate) logit_t: Mat<f64>,
    /// `sum_f ln(1 - p_kf)`, K (only meaningful when `open`).
    pub(crate) bias: Vec<f64>,
    /// Every emission probability lies strictly inside (0, 1), so the
    /// log-emission of a frame is an affine function of the frame.
    pub(crate) open: bool,
    /// For few features: the shifted emission terms of every frame pattern.
    pub(crate) table: Option<PatternTable>,
}

/// Shifted emission probabilities of all `2^F` frame patterns (pattern code
/// `sum_f y_f 2^f`), so that a frame's emission terms are a lookup.
#[derive(Debug, Clone)]
pub(crate) struct PatternTable {
    /// `exp(l_pj - m_p)`, column-major: `bt[j * 2^F + p]` (a state's
    /// terms for every pattern side by side, as the engine reads them).
    pub(crate) bt: Vec<f64>,
    /// `m_p = max_j l_pj`.
    pub(crate) shift: Vec<f64>,
    /// Pattern `p` would be flagged by the engine (impossible or underflow).
    pub(crate) bad: Vec<bool>,
    /// `max_j l_pj - min_j l_pj`, the largest likelihood ratio of the frame.
    pub(crate) spread: Vec<f64>,
}

/// Largest feature count that gets a pattern table.
const TABLE_MAX_FEATURES: usize = 10;
/// Largest table, in entries (`K * 2^F`).
const TABLE_MAX_ENTRIES: usize = 1 << 17;

impl PatternTable {
    fn new(log_p: &Mat<f64>, log_q: &Mat<f64>) -> Option<Self> {
        let (k, f) = (log_p.nrows(), log_p.ncols());
        if f > TABLE_MAX_FEATURES || (k << f) > TABLE_MAX_ENTRIES {
            return None;
        }
        let n_patterns = 1usize << f;
        let mut bt = vec![0.0; n_patterns * k];
        let mut shift = vec![0.0; n_patterns];
        let mut bad = vec![false; n_patterns];
        let mut spread = vec![0.0; n_patterns];
        let mut row = vec![0.0; k];
        for p in 0..n_patterns {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..f).map(|ff| if p >> ff & 1 == 1 { log_p[(j, ff)] } else { log_q[(j, ff)] }).sum();
            }
            let m = row.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            spread[p] = m - row.iter().copied().fold(f64::INFINITY, f64::min);
            shift[p] = m;
            bad[p] = m == f64::NEG_INFINITY;
            for (j, &v) in row.iter().enumerate() {
                let d = v - m;
                bad[p] |= d < crate::engine::EXP_FLOOR && v.is_finite();
                bt[j * n_patterns + p] = d.exp();
            }
        }
        Some(Self { bt, shift, bad, spread })
    }
}

impl PartialEq for BernoulliHmm {
    fn eq(&self, other: &Self) -> bool {
        self.start == other.start && self.transitions == other.transitions && self.emission == other.emission
    }
}

impl BernoulliHmm {
    /// Builds a model from its three parameter arrays.
    ///
    /// # Errors
    /// [`HmmError::NoStates`], [`HmmError::NoFeatures`], [`HmmError::Shape`],
    /// [`HmmError::NotAProbability`] (including NaN) or
    /// [`HmmError::NotStochastic`].
    pub fn new(start: Vec<f64>, transitions: Mat<f64>, emission: Mat<f64>) -> Result<Self, HmmError> {
        let k = start.len();
        if k == 0 {
            return Err(HmmError::NoStates);
        }
        if emission.ncols() == 0 {
            return Err(HmmError::NoFeatures);
        }
        let f = emission.ncols();
        let (start, transitions) = chain(start, transitions)?;
        check_shape("emission", &emission, k, f)?;
        for i in 0..k {
            for j in 0..f {
                let v = emission[(i, j)];
                if !(0.0..=1.0).contains(&v) {
                    return Err(HmmError::NotAProbability { what: "emission", row: i, col: j, value: v });
                }
            }
        }
        let cache = Cache::new(&start, &transitions, &emission);
        Ok(Self { start, transitions, emission, cache })
    }

    /// Builds a model from nested rows (convenient for literals and files).
    ///
    /// # Errors
    /// As [`BernoulliHmm::new`]; ragged rows give [`HmmError::Shape`].
    pub fn from_rows(start: &[f64], transitions: &[Vec<f64>], emission: &[Vec<f64>]) -> Result<Self, HmmError> {
        let k = start.len();
        let f = emission.first().map_or(0, Vec::len);
        let t = rows_to_mat("transitions", transitions, k, k)?;
        let e = rows_to_mat("emission", emission, k, f)?;
        Self::new(start.to_vec(), t, e)
    }

    /// Number of hidden states `K`.
    #[must_use]
    pub fn n_states(&self) -> usize {
        self.start.len()
    }

    /// Number of features `F`.
    #[must_use]
    pub fn n_features(&self) -> usize {
        self.emission.ncols()
    }

    /// Start distribution, length `K`.
    #[must_use]
    pub fn start(&self) -> &[f64] {
        &self.start
    }

    /// Transition matrix, `K x K`, rows sum to 1.
    #[must_use]
    pub fn transitions(&self) -> faer::MatRef<'_, f64> {
        self.transitions.as_ref()
    }

    /// Column `j` of the transition matrix, `P(H_t+1 = j | H_t = i)` for
    /// every `i`.
    pub(crate) fn transition_col(&self, j: usize) -> &[f64] {
        self.transitions.col_as_slice(j)
    }

    /// Emission probabilities P(feature = 1 | state), `K x F`.
    #[must_use]
    pub fn emission(&self) -> faer::MatRef<'_, f64> {
        self.emission.as_ref()
    }

    /// Number of free parameters when all three arrays are learned.
    #[must_use]
    pub fn n_parameters(&self) -> usize {
        let k = self.n_states();
        (k - 1) + k * (k - 1) + k * self.n_features()
    }

    /// Log-probability of one frame in every state, written into `out` (length K).
    ///
    /// Each state's terms are added in feature order starting from 0, one
    /// feature at a time for all states (a column of `log_p` or `log_q`), so
    /// that the states' sums vectorise.
    #[inline(always)]
    pub(crate) fn log_emission_frame(&self, frame: &[u8], out: &mut [f64]) {
        let c = &self.cache;
        out.fill(0.0);
        for (f, &y) in frame.iter().enumerate() {
            let col = if y == 1 { c.log_p.col_as_slice(f) } else { c.log_q.col_as_slice(f) };
            for (o, &v) in out.iter_mut().zip(col) {
                *o += v;
            }
        }
    }
}

impl Cache {
    fn new(start: &[f64], transitions: &Mat<f64>, emission: &Mat<f64>) -> Self {
        let (k, f) = (emission.nrows(), emission.ncols());
        let log_p = Mat::from_fn(k, f, |i, j| emission[(i, j)].ln());
        let log_q = Mat::from_fn(k, f, |i, j| (-emission[(i, j)]).ln_1p());
        let open = (0..k).all(|i| (0..f).all(|j| emission[(i, j)] > 0.0 && emission[(i, j)] < 1.0));
        let logit_t = if open { Mat::from_fn(f, k, |j, i| log_p[(i, j)] - log_q[(i, j)]) } else { Mat::zeros(f, k) };
        let bias = (0..k).map(|i| (0..f).map(|j| log_q[(i, j)]).sum()).collect();
        let table = PatternTable::new(&log_p, &log_q);
        let log_transitions = Mat::from_fn(k, k, |i, j| transitions[(i, j)].ln());
        Self {
            log_start: start.iter().map(|p| p.ln()).collect(),
            log_transition_rows: (0..k * k).map(|r| log_transitions[(r / k, r % k)]).collect(),
            log_transitions,
            log_p,
            log_q,
            logit_t,
            bias,
            open,
            table,
        }
    }
}

/// Checks a start distribution and a `K x K` transition matrix (at least
/// one state; probabilities; rows summing to 1 within 1e-6, renormalised).
pub(crate) fn chain(start: Vec<f64>, transitions: Mat<f64>) -> Result<(Vec<f64>, Mat<f64>), HmmError> {
    let k = start.len();
    if k == 0 {
        return Err(HmmError::NoStates);
    }
    check_shape("transitions", &transitions, k, k)?;
    let mut start = start;
    normalise_row("start", 0, &mut start)?;
    let mut transitions = transitions;
    for i in 0..k {
        let mut row: Vec<f64> = (0..k).map(|j| transitions[(i, j)]).collect();
        normalise_row("transitions", i, &mut row)?;
        for (j, v) in row.into_iter().enumerate() {
            transitions[(i, j)] = v;
        }
    }
    Ok((start, transitions))
}

fn check_shape(what: &'static str, m: &Mat<f64>, rows: usize, cols: usize) -> Result<(), HmmError> {
    if m.nrows() != rows || m.ncols() != cols {
        return Err(HmmError::Shape {
            what,
            expected_rows: rows,
            expected_cols: cols,
            found_rows: m.nrows(),
            found_cols: m.ncols(),
        });
    }
    Ok(())
}

fn rows_to_mat(what: &'static str, rows: &[Vec<f64>], k: usize, cols: usize) -> Result<Mat<f64>, HmmError> {
    if rows.len() != k || rows.iter().any(|r| r.len() != cols) {
        let found_cols = rows.iter().map(Vec::len).find(|&l| l != cols).unwrap_or(cols);
        return Err(HmmError::Shape {
            what,
            expected_rows: k,
            expected_cols: cols,
            found_rows: rows.len(),
            found_cols,
        });
    }
    Ok(Mat::from_fn(k, cols, |i, j| rows[i][j]))
}

/// Checks a distribution and rescales it to sum to exactly 1.
pub(crate) fn normalise_row(what: &'static str, row: usize, v: &mut [f64]) -> Result<(), HmmError> {
    for (col, &x) in v.iter().enumerate() {
        if !(0.0..=1.0).contains(&x) {
            return Err(HmmError::NotAProbability { what, row, col, value: x });
        }
    }
    let sum: f64 = v.iter().sum();
    if (sum - 1.0).abs() > STOCHASTIC_TOL {
        return Err(HmmError::NotStochastic { what, row, sum });
    }
    // Rows that already sum to 1 up to rounding are kept bit for bit, so a
    // saved model loads back identical; others are rescaled.
    if (sum - 1.0).abs() > 1e-12 {
        v.iter_mut().for_each(|x| *x /= sum);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validates() {
        let ok = BernoulliHmm::from_rows(&[0.5, 0.5], &[vec![0.9, 0.1], vec![0.2, 0.8]], &[vec![0.1], vec![0.7]]);
        assert!(ok.is_ok());
        let e = BernoulliHmm::from_rows(&[0.5, 0.6], &[vec![0.9, 0.1], vec![0.2, 0.8]], &[vec![0.1], vec![0.7]]);
        assert!(matches!(e, Err(HmmError::NotStochastic { what: "start", .. })));
        let e = BernoulliHmm::from_rows(&[0.5, 0.5], &[vec![0.9, 0.1], vec![0.2, 0.7]], &[vec![0.1], vec![0.7]]);
        assert!(matches!(e, Err(HmmError::NotStochastic { what: "transitions", row: 1, .. })));
        let e = BernoulliHmm::from_rows(&[0.5, 0.5], &[vec![0.9, 0.1], vec![0.2, 0.8]], &[vec![0.1], vec![f64::NAN]]);
        assert!(matches!(e, Err(HmmError::NotAProbability { what: "emission", row: 1, col: 0, .. })));
        let e = BernoulliHmm::from_rows(&[0.5, 0.5], &[vec![0.9, 0.1]], &[vec![0.1], vec![0.2]]);
        assert!(matches!(e, Err(HmmError::Shape { what: "transitions", .. })));
        let e = BernoulliHmm::from_rows(&[], &[], &[]);
        assert_eq!(e, Err(HmmError::NoStates));
        let e = BernoulliHmm::from_rows(&[1.0], &[vec![1.0]], &[vec![]]);
        assert_eq!(e, Err(HmmError::NoFeatures));
        let e = BernoulliHmm::from_rows(&[1.0, -0.0], &[vec![1.0, 0.0], vec![0.0, -0.5]], &[vec![0.1], vec![0.2]]);
        assert!(matches!(e, Err(HmmError::NotAProbability { what: "transitions", row: 1, col: 1, .. })));
    }

    #[test]
    fn renormalises_within_tolerance() {
        let m = BernoulliHmm::from_rows(&[0.5, 0.5000001], &[vec![1.0, 0.0], vec![0.0, 1.0]], &[vec![0.1], vec![0.2]])
            .unwrap();
        assert!((m.start().iter().sum::<f64>() - 1.0).abs() < 1e-15);
        assert_ne!(m.start()[1], 0.5000001);
    }
}
