//! Online filtering with the sparse model.

use crate::HmmError;
use crate::reference::log_sum_exp;
use crate::sequence::check_frame;
use crate::sparse::engine::{Marks, forward_step};
use crate::sparse::{SparseHmm, group_log_emissions, shift_and_scale};

/// A forward filter over a [`SparseHmm`], fed one frame at a time.
///
/// After `t + 1` calls to [`SparseOnlineFilter::update`],
/// [`SparseOnlineFilter::belief`] is `P(H_t | y_0..t)`, computed by the
/// same step function as [`SparseHmm::filter`] (so the two agree to the
/// last bit wherever the offline filter needs no log-space fallback). Every
/// frame is checked strictly; a step that could lose precision is redone
/// exactly in log space.
///
/// No state is ever lost: while some state of positive probability has a
/// belief below e^-700, the filter keeps the belief in log space and steps
/// there, exactly, returning to the scaled step once every belief is back
/// above it (as the dense [`crate::OnlineFilter`]).
#[derive(Debug, Clone)]
pub struct SparseOnlineFilter<'m> {
    model: &'m SparseHmm,
    belief: Vec<f64>,
    next: Vec<f64>,
    pred: Vec<f64>,
    b: Vec<f64>,
    /// The states of positive belief, sorted.
    support: Vec<u32>,
    marks: Marks,
    /// Scratch for the silent states a step passes through.
    sigma: Vec<f64>,
    reached: Vec<u32>,
    log_likelihood: f64,
    steps: usize,
    log_space_steps: usize,
    /// `ln` of the belief, while some state's is too small for probabilities.
    log_belief: Option<Vec<f64>>,
}

impl<'m> SparseOnlineFilter<'m> {
    /// A filter that has seen nothing yet.
    #[must_use]
    pub fn new(model: &'m SparseHmm) -> Self {
        let k = model.n_states();
        Self {
            model,
            belief: vec![0.0; k],
            next: vec![0.0; k],
            pred: vec![0.0; k],
            b: vec![0.0; model.n_groups()],
            support: Vec::new(),
            marks: Marks::new(k),
            sigma: vec![0.0; k - model.n_emitting()],
            reached: Vec::new(),
            log_likelihood: 0.0,
            steps: 0,
            log_space_steps: 0,
            log_belief: None,
        }
    }

    /// Forgets everything: the next frame is frame 0 of a new sequence.
    pub fn reset(&mut self) {
        self.steps = 0;
        self.log_space_steps = 0;
        self.support.clear();
        self.log_likelihood = 0.0;
        self.belief.fill(0.0);
        self.log_belief = None;
    }

    /// Frames seen since the last reset.
    #[must_use]
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Frames since the last reset whose step was done in exact log space
    /// (a frame whose emission terms span more than scaled arithmetic may
    /// shift, or a mass rounded away that could grow back). A diagnostic:
    /// each such step costs a logarithm and an exponential per edge.
    #[must_use]
    pub fn log_space_steps(&self) -> usize {
        self.log_space_steps
    }

    /// `ln P(y_0..t)` of the frames seen so far.
    #[must_use]
    pub fn log_likelihood(&self) -> f64 {
        self.log_likelihood
    }

    /// `P(H_t | y_0..t)`; before any frame, the start distribution.
    #[must_use]
    pub fn belief(&self) -> &[f64] {
        if self.steps == 0 { self.model.start() } else { &self.belief }
    }

    /// Consumes one frame and returns the new belief.
    ///
    /// # Errors
    /// [`HmmError::FrameLength`] or [`HmmError::NotBinary`] for a bad frame;
    /// [`HmmError::ImpossibleSequence`] when the model gives the frames seen
    /// so far probability zero (the filter is then left as it was).
    pub fn update(&mut self, frame: &[u8]) -> Result<&[f64], HmmError> {
        let model = self.model;
        check_frame(frame, model.n_features())?;
        if !model.cache.bernoulli {
            let values: Vec<f64> = frame.iter().map(|&y| f64::from(y)).collect();
            return self.update_values(&values);
        }
        let c = &model.cache;
        let (shift, _, frame_bad) = match &c.table {
            Some(t) => {
                let code = frame.iter().enumerate().fold(0usize, |a, (ff, &y)| a | usize::from(y) << ff);
                let g_n = model.n_groups();
                self.b.copy_from_slice(&t.b[code * g_n..(code + 1) * g_n]);
                (t.shift[code], t.spread[code], t.bad[code])
            }
            None => {
                group_log_emissions(&c.log_p, &c.log_q, model.n_features(), frame, &mut self.b);
                shift_and_scale(&mut self.b)
            }
        };
        self.advance(shift, frame_bad, |lb| model.log_emission_states(frame, lb))
    }

    /// Consumes one frame of values (`NaN` where a value is missing:
    /// marginalised) and returns the new belief; for a model of any
    /// emission family.
    ///
    /// # Errors
    /// [`HmmError::FrameLength`], [`HmmError::BadValue`] for a value the
    /// family cannot emit; [`HmmError::ImpossibleSequence`] as
    /// [`SparseOnlineFilter::update`].
    pub fn update_values(&mut self, frame: &[f64]) -> Result<&[f64], HmmError> {
        let model = self.model;
        if frame.len() != model.n_features() {
            return Err(HmmError::FrameLength { expected: model.n_features(), found: frame.len() });
        }
        if model.cache.bernoulli && frame.iter().all(|&v| v == 0.0 || v == 1.0) {
            // Nothing lost: the 0/1 path, the same bits as `update`.
            let bits: Vec<u8> = frame.iter().map(|&v| u8::from(v == 1.0)).collect();
            return self.update(&bits);
        }
        let view = faer::MatRef::from_row_major_slice(frame, 1, frame.len());
        model.emission().check_frames(view)?;
        let mut per_group = faer::Mat::zeros(0, 0);
        model.emission().log_probs(view, &mut per_group);
        for (g, b) in self.b.iter_mut().enumerate() {
            *b = per_group[(0, g)];
        }
        let (shift, _, frame_bad) = shift_and_scale(&mut self.b);
        self.advance(shift, frame_bad, |lb| model.log_emission_values(frame, lb))
    }

    /// One step from the groups' shifted emission terms in `self.b`;
    /// `exact` writes every state's log-emission for the log-space step.
    fn advance(&mut self, shift: f64, frame_bad: bool, exact: impl Fn(&mut [f64])) -> Result<&[f64], HmmError> {
        let model = self.model;
        let c = &model.cache;
        if let Some(e) = model.structure.end_group {
            // An end state emits no frame.
            self.b[e as usize] = 0.0;
        }
        let mut frame_bad = frame_bad;
        let prev = (self.steps > 0).then_some(self.belief.as_slice());
        let (mut norm, mut bad, mut lost) = ([0.0], [frame_bad], [false]);
        self.next.fill(0.0);
        let in_log = self.log_belief.is_some();
        let mut support = if in_log {
            Vec::new()
        } else {
            forward_step(
                model,
                prev.map(|p| (p, self.support.as_slice())),
                &self.b,
                &mut self.pred,
                &mut self.next,
                &mut norm,
                &[true],
                &mut lost,
                &mut bad,
                &mut self.marks,
                Some((&mut self.sigma, &mut self.reached)),
                None,
            )
        };
        frame_bad = bad[0];
        if in_log || frame_bad || lost[0] {
            // Exact log-space step from the previous belief (through the
            // silent states first, in index order).
            let k = model.n_states();
            let s = &model.structure;
            let e_n = s.n_emitting;
            let mut lb = vec![0.0; k];
            exact(&mut lb);
            let mut terms = Vec::new();
            let mut la = vec![f64::NEG_INFINITY; k];
            let log_prev: Option<Vec<f64>> =
                self.log_belief.clone().or_else(|| prev.map(|p| p.iter().map(|v| v.ln()).collect()));
            for j in (e_n..k).chain(0..e_n) {
                let pred = match &log_prev {
                    None => c.log_start[j],
                    Some(p) => {
                        terms.clear();
                        for e in s.in_ptr[j]..s.in_ptr[j + 1] {
                            let i = c.in_src[e] as usize;
                            let from = if i < e_n { p[i] } else { la[i] };
                            terms.push(from + c.in_log_prob[e]);
                        }
                        log_sum_exp(&terms)
                    }
                };
                la[j] = if j < e_n { pred + lb[j] } else { pred };
            }
            la[e_n..].fill(f64::NEG_INFINITY);
            let z = log_sum_exp(&la);
            if z == f64::NEG_INFINITY {
                return Err(HmmError::ImpossibleSequence { sequence: 0 });
            }
            for (bj, lj) in self.next.iter_mut().zip(&la) {
                *bj = (lj - z).exp();
            }
            support = (0..k as u32).filter(|&j| self.next[j as usize] > 0.0).collect();
            self.log_belief = crate::online::keep_log(&la, z);
            self.log_likelihood += z;
            self.log_space_steps += 1;
        } else {
            self.log_likelihood += norm[0].ln() + shift;
        }
        std::mem::swap(&mut self.belief, &mut self.next);
        self.support = support;
        self.steps += 1;
        Ok(&self.belief)
    }

    /// The state distribution `d` steps ahead, `P(H_t+d | y_0..t)`.
    #[must_use]
    pub fn predict(&self, d: usize) -> Vec<f64> {
        self.model.propagate(self.belief(), d)
    }
}

impl SparseHmm {
    /// A [`SparseOnlineFilter`] for this model.
    #[must_use]
    pub fn online(&self) -> SparseOnlineFilter<'_> {
        SparseOnlineFilter::new(self)
    }
}
