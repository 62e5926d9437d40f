//! Online filtering: one frame at a time.

use crate::engine::{Dense, Terms, forward_step};
use crate::reference::log_sum_exp;
use crate::sequence::check_frame;
use crate::{BernoulliHmm, Hmm, HmmError};

/// A forward filter fed one frame at a time.
///
/// After `t + 1` calls to [`OnlineFilter::update`], [`OnlineFilter::belief`]
/// is `P(H_t | y_0..t)`, computed by the same arithmetic as
/// [`BernoulliHmm::filter`], so the two agree to the last bit on sequences
/// that need no log-space fallback.
///
/// No state is ever lost: while some state of positive probability has a
/// belief below e^-700 (beyond which probabilities underflow), the filter
/// keeps the belief in log space and steps there, exactly; once every
/// state's belief is back above it, it returns to the scaled step. So a
/// state driven down by any number of nats and revived later is kept, on a
/// stream of any length (tested on 1,000,000 frames), and the filter equals
/// the offline one, which recomputes such a sequence in log space.
#[derive(Debug, Clone)]
pub struct OnlineFilter<'m> {
    core: Core<'m, BernoulliHmm>,
}

/// A forward filter of an [`Hmm`] (any emission family) fed one frame of
/// `f64` values at a time, `NaN` where a value is missing: the same step as
/// [`OnlineFilter`]'s, so it equals [`Hmm::filters`] as that one equals
/// [`BernoulliHmm::filter`].
#[derive(Debug, Clone)]
pub struct HmmOnlineFilter<'m> {
    core: Core<'m, Hmm>,
}

/// The state and the step of an online filter of any dense model; the
/// frame to consume is in `frame`.
#[derive(Debug, Clone)]
struct Core<'m, M> {
    model: &'m M,
    belief: Vec<f64>,
    frame: Vec<f64>,
    b: Vec<f64>,
    log_likelihood: f64,
    steps: usize,
    log_space_steps: usize,
    /// `ln` of the belief, while some state's is below [`LOG_KEEP`].
    log_belief: Option<Vec<f64>>,
}

/// A belief below `e^LOG_KEEP` (of a state with positive probability) keeps
/// an online filter in log space: e^-700 is still a normal number, with room
/// for a scaled step to see any further loss.
pub(crate) const LOG_KEEP: f64 = -700.0;

/// `ln P(H_t | y_0..t)` from the log-space forward terms `la`, normalised
/// by `z`: the log belief to keep, if some state needs it.
pub(crate) fn keep_log(la: &[f64], z: f64) -> Option<Vec<f64>> {
    let lb: Vec<f64> = la.iter().map(|&v| v - z).collect();
    lb.iter().any(|&v| v.is_finite() && v < LOG_KEEP).then_some(lb)
}

impl<'m, M: Dense> Core<'m, M> {
    fn new(model: &'m M) -> Self {
        let k = model.n_states();
        Self {
            model,
            belief: vec![0.0; k],
            frame: vec![0.0; model.n_features()],
            b: vec![0.0; k],
            log_likelihood: 0.0,
            steps: 0,
            log_space_steps: 0,
            log_belief: None,
        }
    }

    fn reset(&mut self) {
        self.steps = 0;
        self.log_space_steps = 0;
        self.log_likelihood = 0.0;
        self.belief.fill(0.0);
        self.log_belief = None;
    }

    fn belief(&self) -> &[f64] {
        if self.steps == 0 { self.model.start() } else { &self.belief }
    }

    /// Consumes `self.frame`.
    fn step(&mut self) -> Result<&[f64], HmmError> {
        let model = self.model;
        let (mut shift, mut spread, mut c, mut bad) = ([0.0], [0.0], [0.0], [false]);
        model.emission_block(
            &self.frame,
            1,
            Terms { b: &mut self.b, shift: &mut shift, spread: &mut spread, bad: &mut bad },
        );
        let prev = self.belief.clone();
        let prev_ref = (self.steps > 0).then_some(prev.as_slice());
        let prev_view = prev_ref.map(|p| faer::MatRef::from_column_major_slice(p, 1, model.n_states()));
        // A stream may go on for ever: every frame is checked strictly.
        let mut lost = [0.0];
        let in_log = self.log_belief.is_some();
        if !in_log {
            forward_step(model, prev_view, &self.b, 1, &mut self.belief, &mut c, &[true], &mut lost, &mut bad);
        }
        if in_log || bad[0] || lost[0] > 0.0 {
            // Exact log-space step from the previous belief (kept in log
            // space while some state's is too small for probabilities).
            let k = model.n_states();
            let mut lb = vec![0.0; k];
            model.log_emission_row(&self.frame, &mut lb);
            let log_prev: Option<Vec<f64>> =
                self.log_belief.clone().or_else(|| prev_ref.map(|p| p.iter().map(|v| v.ln()).collect()));
            let a = model.transitions();
            let la: Vec<f64> = (0..k)
                .map(|j| {
                    let pred = match &log_prev {
                        None => model.start()[j].ln(),
                        Some(p) => {
                            let terms: Vec<f64> = (0..k).map(|i| p[i] + a[(i, j)].ln()).collect();
                            log_sum_exp(&terms)
                        }
                    };
                    pred + lb[j]
                })
                .collect();
            let z = log_sum_exp(&la);
            if z == f64::NEG_INFINITY {
                self.belief = prev;
                return Err(HmmError::ImpossibleSequence { sequence: 0 });
            }
            for (bj, lj) in self.belief.iter_mut().zip(&la) {
                *bj = (lj - z).exp();
            }
            self.log_belief = keep_log(&la, z);
            self.log_likelihood += z;
            self.log_space_steps += 1;
        } else {
            self.log_likelihood += c[0].ln() + shift[0];
        }
        self.steps += 1;
        Ok(&self.belief)
    }

    fn predict(&self, d: usize) -> Vec<f64> {
        propagate(self.model.transitions(), self.belief(), d)
    }
}

/// Pushes a state distribution `d` steps through transitions `a`: `p A^d`.
fn propagate(a: faer::MatRef<'_, f64>, p: &[f64], d: usize) -> Vec<f64> {
    let k = p.len();
    let mut cur = p.to_vec();
    let mut next = vec![0.0; k];
    for _ in 0..d {
        next.fill(0.0);
        for (i, &pi) in cur.iter().enumerate() {
            if pi != 0.0 {
                for (j, nj) in next.iter_mut().enumerate() {
                    *nj += pi * a[(i, j)];
                }
            }
        }
        std::mem::swap(&mut cur, &mut next);
    }
    cur
}

/// The methods both online filters share, on their cores.
macro_rules! shared_methods {
    () => {
        /// Forgets everything: the next frame is frame 0 of a new sequence.
        pub fn reset(&mut self) {
            self.core.reset();
        }

        /// Frames seen since the last reset.
        #[must_use]
        pub fn steps(&self) -> usize {
            self.core.steps
        }

        /// Frames since the last reset whose step was done in exact log
        /// space (a frame whose emission terms span more than scaled
        /// arithmetic may shift, or a mass rounded away that could grow
        /// back). A diagnostic: each such step costs `O(K^2)` exponentials
        /// and logarithms.
        #[must_use]
        pub fn log_space_steps(&self) -> usize {
            self.core.log_space_steps
        }

        /// `ln P(y_0..t)` of the frames seen so far.
        #[must_use]
        pub fn log_likelihood(&self) -> f64 {
            self.core.log_likelihood
        }

        /// `P(H_t | y_0..t)`; before any frame, the start distribution.
        #[must_use]
        pub fn belief(&self) -> &[f64] {
            self.core.belief()
        }

        /// The state distribution `d` steps ahead, `P(H_t+d | y_0..t)`
        /// (`d = 0` is the current belief).
        #[must_use]
        pub fn predict(&self, d: usize) -> Vec<f64> {
            self.core.predict(d)
        }
    };
}

impl<'m> OnlineFilter<'m> {
    /// A filter that has seen nothing yet.
    #[must_use]
    pub fn new(model: &'m BernoulliHmm) -> Self {
        Self { core: Core::new(model) }
    }

    shared_methods!();

    /// Features per frame.
    pub(crate) fn n_features(&self) -> usize {
        self.core.model.n_features()
    }

    /// Consumes one frame and returns the new belief.
    ///
    /// # Errors
    /// [`HmmError::FrameLength`] or [`HmmError::NotBinary`] for a bad frame;
    /// [`HmmError::ImpossibleSequence`] when the model gives the frames seen
    /// so far probability zero (the filter is then left as it was).
    pub fn update(&mut self, frame: &[u8]) -> Result<&[f64], HmmError> {
        check_frame(frame, self.core.model.n_features())?;
        for (d, &v) in self.core.frame.iter_mut().zip(frame) {
            *d = f64::from(v);
        }
        self.core.step()
    }
}

impl<'m> HmmOnlineFilter<'m> {
    /// A filter that has seen nothing yet.
    #[must_use]
    pub fn new(model: &'m Hmm) -> Self {
        Self { core: Core::new(model) }
    }

    shared_methods!();

    /// Consumes one frame (`NaN` where a value is missing) and returns the
    /// new belief.
    ///
    /// # Errors
    /// [`HmmError::FrameLength`] or [`HmmError::BadValue`] for a bad frame;
    /// [`HmmError::ImpossibleSequence`] when the model gives the frames seen
    /// so far probability zero (the filter is then left as it was).
    pub fn update(&mut self, frame: &[f64]) -> Result<&[f64], HmmError> {
        let m = self.core.model;
        if frame.len() != m.n_features() {
            return Err(HmmError::FrameLength { expected: m.n_features(), found: frame.len() });
        }
        m.emission().check_frames(faer::MatRef::from_row_major_slice(frame, 1, frame.len()))?;
        self.core.frame.copy_from_slice(frame);
        self.core.step()
    }
}

impl Hmm {
    /// An [`HmmOnlineFilter`] for this model.
    #[must_use]
    pub fn online(&self) -> HmmOnlineFilter<'_> {
        HmmOnlineFilter::new(self)
    }

    /// `A v`, as [`BernoulliHmm::expect_next`].
    ///
    /// # Panics
    /// If `v` has not one entry per state.
    #[must_use]
    pub fn expect_next(&self, v: &[f64]) -> Vec<f64> {
        expect_next(self.transitions(), v)
    }

    /// `p A^d`, as [`BernoulliHmm::propagate`].
    #[must_use]
    pub fn propagate(&self, p: &[f64], d: usize) -> Vec<f64> {
        propagate(self.transitions(), p, d)
    }
}

/// `A v`: `out[i] = sum_j a_ij v_j`.
fn expect_next(a: faer::MatRef<'_, f64>, v: &[f64]) -> Vec<f64> {
    let k = a.nrows();
    assert_eq!(v.len(), k, "one value per state");
    (0..k).map(|i| (0..k).map(|j| a[(i, j)] * v[j]).sum()).collect()
}

impl BernoulliHmm {
    /// An [`OnlineFilter`] for this model.
    #[must_use]
    pub fn online(&self) -> OnlineFilter<'_> {
        OnlineFilter::new(self)
    }

    /// The expectation one step ahead of a value `v` on the states, `A v`:
    /// `out[i] = E[v(x_t+1) | x_t = i]`. The adjoint of
    /// [`BernoulliHmm::propagate`]: `p . (A v) = (p A) . v`.
    ///
    /// # Panics
    /// If `v` has not one entry per state.
    #[must_use]
    pub fn expect_next(&self, v: &[f64]) -> Vec<f64> {
        expect_next(self.transitions(), v)
    }

    /// Pushes a state distribution `d` steps through the transitions: `p A^d`.
    #[must_use]
    pub fn propagate(&self, p: &[f64], d: usize) -> Vec<f64> {
        propagate(self.transitions(), p, d)
    }
}
