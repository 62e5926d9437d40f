//! P(behaviour | state), its estimation and delayed prediction.

use hmm_core::BernoulliHmm;

use crate::state_model::{OnlineBelief, StateModel};
use crate::{Horizon, LabelError};

/// What a state gets when no labeled step visits it (its total smoothed
/// mass over the demos is at most `1e-12`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[non_exhaustive]
pub enum Fallback {
    /// The behaviour's frequency over all labeled steps of the demos.
    #[default]
    Marginal,
    /// A fixed probability.
    Value(f64),
}

/// Mass below which a state counts as unvisited.
const UNVISITED: f64 = 1e-12;

/// `P(behaviour u | state k)` for each behaviour, independent given the state.
#[derive(Debug, Clone, PartialEq)]
pub struct BehaviourModel {
    behaviours: Vec<String>,
    /// Row-major `K x U`.
    p: Vec<f64>,
    n_states: usize,
    /// States that no labeled step visited (they took the fallback).
    unvisited: Vec<usize>,
}

impl BehaviourModel {
    /// The paper's estimate from labeled demonstrations: for each demo, the
    /// observations and one label row per frame (`labels[t][u]`).
    ///
    /// # Errors
    /// [`LabelError::NoDemos`], [`LabelError::NoBehaviours`],
    /// [`LabelError::LabelRows`], [`LabelError::LabelWidth`],
    /// [`LabelError::NotAProbability`] for a bad fallback value, and HMM
    /// errors (feature mismatch, impossible demo).
    pub fn estimate<M: StateModel>(
        model: &M,
        behaviours: Vec<String>,
        demos: &[(&M::Data, &[Vec<bool>])],
        fallback: Fallback,
    ) -> Result<Self, LabelError> {
        if demos.is_empty() {
            return Err(LabelError::NoDemos);
        }
        let u_n = behaviours.len();
        if u_n == 0 {
            return Err(LabelError::NoBehaviours);
        }
        if let Fallback::Value(v) = fallback
            && !(0.0..=1.0).contains(&v)
        {
            return Err(LabelError::NotAProbability { what: "fallback", value: v });
        }
        for (i, (s, l)) in demos.iter().enumerate() {
            if M::frames(s) != l.len() {
                return Err(LabelError::LabelRows { demo: i, frames: M::frames(s), labels: l.len() });
            }
            if let Some((frame, row)) = l.iter().enumerate().find(|(_, r)| r.len() != u_n) {
                return Err(LabelError::LabelWidth { demo: i, frame, expected: u_n, found: row.len() });
            }
        }
        let data: Vec<&M::Data> = demos.iter().map(|(s, _)| *s).collect();
        let posts = model.smoothed(&data)?;
        let k_n = model.n_states();
        let mut num = vec![0.0; k_n * u_n];
        let mut den = vec![0.0; k_n];
        let mut label_count = vec![0usize; u_n];
        let mut steps = 0usize;
        for (post, (_, labels)) in posts.iter().zip(demos) {
            for (t, row) in labels.iter().enumerate() {
                steps += 1;
                for (u, &on) in row.iter().enumerate() {
                    label_count[u] += usize::from(on);
                }
                for k in 0..k_n {
                    let g = post[(t, k)];
                    den[k] += g;
                    for (u, &on) in row.iter().enumerate() {
                        if on {
                            num[k * u_n + u] += g;
                        }
                    }
                }
            }
        }
        let marginal: Vec<f64> = label_count.iter().map(|&c| c as f64 / steps as f64).collect();
        let mut unvisited = Vec::new();
        let mut p = vec![0.0; k_n * u_n];
        for k in 0..k_n {
            if den[k] <= UNVISITED {
                unvisited.push(k);
                for u in 0..u_n {
                    p[k * u_n + u] = match fallback {
                        Fallback::Marginal => marginal[u],
                        Fallback::Value(v) => v,
                    };
                }
            } else {
                for u in 0..u_n {
                    p[k * u_n + u] = (num[k * u_n + u] / den[k]).clamp(0.0, 1.0);
                }
            }
        }
        Ok(Self { behaviours, p, n_states: k_n, unvisited })
    }

    /// Builds a model from its table `p[k][u]`.
    ///
    /// # Errors
    /// [`LabelError::NoBehaviours`], [`LabelError::LabelWidth`] for ragged
    /// rows, [`LabelError::NotAProbability`].
    pub fn from_table(behaviours: Vec<String>, table: &[Vec<f64>]) -> Result<Self, LabelError> {
        let u_n = behaviours.len();
        if u_n == 0 {
            return Err(LabelError::NoBehaviours);
        }
        let mut p = Vec::with_capacity(table.len() * u_n);
        for (k, row) in table.iter().enumerate() {
            if row.len() != u_n {
                return Err(LabelError::LabelWidth { demo: 0, frame: k, expected: u_n, found: row.len() });
            }
            for &v in row {
                if !(0.0..=1.0).contains(&v) {
                    return Err(LabelError::NotAProbability { what: "P(behaviour | state)", value: v });
                }
                p.push(v);
            }
        }
        Ok(Self { behaviours, p, n_states: table.len(), unvisited: Vec::new() })
    }

    /// Behaviour names, in column order.
    #[must_use]
    pub fn behaviours(&self) -> &[String] {
        &self.behaviours
    }

    /// Number of HMM states.
    #[must_use]
    pub fn n_states(&self) -> usize {
        self.n_states
    }

    /// `P(behaviour u | state k)`.
    #[must_use]
    pub fn probability(&self, k: usize, u: usize) -> f64 {
        self.p[k * self.behaviours.len() + u]
    }

    /// The table as rows, `K x U`.
    #[must_use]
    pub fn table(&self) -> Vec<Vec<f64>> {
        self.p.chunks_exact(self.behaviours.len()).map(<[f64]>::to_vec).collect()
    }

    /// States that took the fallback.
    #[must_use]
    pub fn unvisited_states(&self) -> &[usize] {
        &self.unvisited
    }

    /// `P(u) = sum_k P(u | k) q_k` for a state distribution `q`.
    #[must_use]
    pub fn behaviour_probabilities(&self, q: &[f64]) -> Vec<f64> {
        let u_n = self.behaviours.len();
        let mut out = vec![0.0; u_n];
        for (k, &qk) in q.iter().enumerate() {
            for (u, o) in out.iter_mut().enumerate() {
                *o += self.p[k * u_n + u] * qk;
            }
        }
        out.iter_mut().for_each(|v| *v = v.clamp(0.0, 1.0));
        out
    }

    fn check<M: StateModel>(&self, model: &M) -> Result<(), LabelError> {
        if model.n_states() != self.n_states {
            return Err(LabelError::StateMismatch { expected: model.n_states(), found: self.n_states });
        }
        Ok(())
    }

    /// Delayed prediction on a whole sequence: row `r` is
    /// `P(u at step r + delay | y_0..r)`, for `r = 0 .. T - delay` (so it
    /// predicts steps `delay .. T - 1`; none when `delay >= T`).
    ///
    /// # Errors
    /// [`LabelError::StateMismatch`] and HMM errors.
    pub fn predict<M: StateModel>(&self, model: &M, seq: &M::Data, delay: usize) -> Result<Vec<Vec<f64>>, LabelError> {
        self.check(model)?;
        let filtered = model.filtered(seq)?;
        let k = model.n_states();
        let steps = M::frames(seq).saturating_sub(delay);
        Ok((0..steps)
            .map(|t| {
                let belief: Vec<f64> = (0..k).map(|j| filtered[(t, j)]).collect();
                self.behaviour_probabilities(&model.propagate(&belief, delay))
            })
            .collect())
    }

    /// The table of a prediction horizon of `frames` frames over `model`
    /// ([`Horizon`]).
    ///
    /// # Errors
    /// [`LabelError::StateMismatch`].
    pub fn horizon<M: StateModel>(&self, model: &M, frames: usize) -> Result<Horizon, LabelError> {
        self.check(model)?;
        let u_n = self.behaviours.len();
        Ok(Horizon::new(frames, self.n_states, u_n, |i, u| self.p[i * u_n + u], |v| model.expect_next(v)))
    }

    /// Row `t` is `P(u due at one of frames t + 1 ..= t + h | y_0..t)`, for
    /// every frame but the last, `h` the horizon's frames (built by
    /// [`BehaviourModel::horizon`] for `model`).
    ///
    /// # Errors
    /// HMM errors for bad frames; [`LabelError::StateMismatch`].
    pub fn predict_within<M: StateModel>(
        &self,
        model: &M,
        seq: &M::Data,
        horizon: &Horizon,
    ) -> Result<Vec<Vec<f64>>, LabelError> {
        self.check(model)?;
        let filtered = model.filtered(seq)?;
        let k = model.n_states();
        Ok((0..M::frames(seq).saturating_sub(1))
            .map(|t| horizon.probabilities(&(0..k).map(|j| filtered[(t, j)]).collect::<Vec<f64>>()))
            .collect())
    }

    /// A streaming predictor over `model`.
    ///
    /// # Errors
    /// [`LabelError::StateMismatch`].
    pub fn online<'m, M: StateModel>(
        &'m self,
        model: &'m M,
        delay: usize,
    ) -> Result<OnlinePredictor<'m, M>, LabelError> {
        self.check(model)?;
        Ok(OnlinePredictor { filter: model.online(), behaviours: self, delay, horizon: None })
    }

    /// A streaming predictor over `model` of the behaviours due within
    /// `frames` frames, identical to [`BehaviourModel::predict_within`] on
    /// the frames seen so far.
    ///
    /// # Errors
    /// [`LabelError::StateMismatch`].
    pub fn online_within<'m, M: StateModel>(
        &'m self,
        model: &'m M,
        frames: usize,
    ) -> Result<OnlinePredictor<'m, M>, LabelError> {
        let horizon = Some(self.horizon(model, frames)?);
        Ok(OnlinePredictor { filter: model.online(), behaviours: self, delay: 0, horizon })
    }
}

/// Frame-by-frame behaviour prediction, identical to
/// [`BehaviourModel::predict`] (or, with a horizon,
/// [`BehaviourModel::predict_within`]) on the frames seen so far.
#[derive(Debug, Clone)]
pub struct OnlinePredictor<'m, M: StateModel + 'm = BernoulliHmm> {
    filter: M::Online<'m>,
    behaviours: &'m BehaviourModel,
    delay: usize,
    horizon: Option<Horizon>,
}

impl<'m, M: StateModel + 'm> OnlinePredictor<'m, M> {
    /// Consumes a frame; returns `P(u at t + delay | y_0..t)` (with a
    /// horizon: `P(u due at one of the next frames | y_0..t)`).
    ///
    /// # Errors
    /// HMM errors for a bad or impossible frame.
    pub fn update(&mut self, frame: &M::Frame) -> Result<Vec<f64>, LabelError> {
        self.filter.update(frame)?;
        Ok(match &self.horizon {
            Some(h) => h.probabilities(self.filter.belief()),
            None => self.behaviours.behaviour_probabilities(&self.filter.predict(self.delay)),
        })
    }

    /// Starts a new sequence.
    pub fn reset(&mut self) {
        self.filter.reset();
    }

    /// Frames seen in the current sequence.
    #[must_use]
    pub fn steps(&self) -> usize {
        self.filter.steps()
    }
}

#[cfg(feature = "serde")]
mod io {
    use serde::{Deserialize, Serialize};

    use super::BehaviourModel;
    use crate::LabelError;

    const FORMAT: &str = "labels/behaviour-model";

    #[derive(Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct File {
        format: String,
        version: u32,
        behaviours: Vec<String>,
        /// `probabilities[k][u]` = P(behaviour u | state k).
        probabilities: Vec<Vec<f64>>,
    }

    impl BehaviourModel {
        /// The model as versioned JSON: `{"format": "labels/behaviour-model",
        /// "version": 1, "behaviours": [...], "probabilities": [[...], ...]}`
        /// with `probabilities[k][u]` = P(behaviour u | state k).
        #[must_use]
        pub fn to_json(&self) -> String {
            let f = File {
                format: FORMAT.to_owned(),
                version: 1,
                behaviours: self.behaviours.clone(),
                probabilities: self.table(),
            };
            serde_json::to_string_pretty(&f).expect("always serialises")
        }

        /// Reads [`BehaviourModel::to_json`] output.
        ///
        /// # Errors
        /// [`LabelError::Format`] or the errors of [`BehaviourModel::from_table`].
        pub fn from_json(text: &str) -> Result<Self, LabelError> {
            let f: File = serde_json::from_str(text).map_err(|e| LabelError::Format { message: e.to_string() })?;
            if f.format != FORMAT || f.version != 1 {
                return Err(LabelError::Format {
                    message: format!(
                        "expected format {FORMAT:?} version 1, found {:?} version {}",
                        f.format, f.version
                    ),
                });
            }
            Self::from_table(f.behaviours, &f.probabilities)
        }
    }
}
