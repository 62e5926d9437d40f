//! [`StateModel`]: what the behaviour estimate needs of an HMM, for
//! hmm-core's [`BernoulliHmm`] (binary frames, [`Sequence`]) and [`Hmm`]
//! (any emission family, missing values, [`Recording`]).

use hmm_core::{BernoulliHmm, Hmm, HmmError, HmmOnlineFilter, Mat, OnlineFilter, Par, Recording, Sequence};

/// An HMM over which a [`crate::BehaviourModel`] is estimated and
/// predicts: smoothed and filtered state marginals, the transitions'
/// pushes forward and back, and an online filter.
pub trait StateModel {
    /// One recording of the model's observations.
    type Data;
    /// One frame.
    type Frame: ?Sized;
    /// The model's online filter.
    type Online<'m>: OnlineBelief<Self::Frame>
    where
        Self: 'm;

    /// Hidden states.
    fn n_states(&self) -> usize;
    /// Frames of a recording.
    fn frames(data: &Self::Data) -> usize;
    /// `P(H_t = k | all frames)` of every recording, `T x K` each.
    ///
    /// # Errors
    /// The model's errors (frames it cannot score, an impossible recording).
    fn smoothed(&self, data: &[&Self::Data]) -> Result<Vec<Mat<f64>>, HmmError>;
    /// `P(H_t = k | frames 0..=t)`, `T x K`.
    ///
    /// # Errors
    /// As [`StateModel::smoothed`].
    fn filtered(&self, data: &Self::Data) -> Result<Mat<f64>, HmmError>;
    /// `p A^d`.
    fn propagate(&self, p: &[f64], d: usize) -> Vec<f64>;
    /// `A v`.
    fn expect_next(&self, v: &[f64]) -> Vec<f64>;
    /// A filter from the start distribution.
    fn online(&self) -> Self::Online<'_>;
}

/// An online filter: a frame at a time.
pub trait OnlineBelief<F: ?Sized> {
    /// Consumes a frame.
    ///
    /// # Errors
    /// A bad or impossible frame.
    fn update(&mut self, frame: &F) -> Result<(), HmmError>;
    /// `P(H_t | frames so far)`.
    fn belief(&self) -> &[f64];
    /// The belief pushed `d` steps ahead.
    fn predict(&self, d: usize) -> Vec<f64>;
    /// Starts a new sequence.
    fn reset(&mut self);
    /// Frames seen.
    fn steps(&self) -> usize;
}

impl StateModel for BernoulliHmm {
    type Data = Sequence;
    type Frame = [u8];
    type Online<'m> = OnlineFilter<'m>;

    fn n_states(&self) -> usize {
        BernoulliHmm::n_states(self)
    }
    fn frames(data: &Sequence) -> usize {
        data.len()
    }
    fn smoothed(&self, data: &[&Sequence]) -> Result<Vec<Mat<f64>>, HmmError> {
        let seqs: Vec<Sequence> = data.iter().map(|s| (*s).clone()).collect();
        Ok(self.posteriors(&seqs, Par::Seq)?.into_iter().map(|p| p.smoothed).collect())
    }
    fn filtered(&self, data: &Sequence) -> Result<Mat<f64>, HmmError> {
        Ok(self.filter(data)?.filtered)
    }
    fn propagate(&self, p: &[f64], d: usize) -> Vec<f64> {
        BernoulliHmm::propagate(self, p, d)
    }
    fn expect_next(&self, v: &[f64]) -> Vec<f64> {
        BernoulliHmm::expect_next(self, v)
    }
    fn online(&self) -> OnlineFilter<'_> {
        BernoulliHmm::online(self)
    }
}

impl OnlineBelief<[u8]> for OnlineFilter<'_> {
    fn update(&mut self, frame: &[u8]) -> Result<(), HmmError> {
        OnlineFilter::update(self, frame).map(|_| ())
    }
    fn belief(&self) -> &[f64] {
        OnlineFilter::belief(self)
    }
    fn predict(&self, d: usize) -> Vec<f64> {
        OnlineFilter::predict(self, d)
    }
    fn reset(&mut self) {
        OnlineFilter::reset(self);
    }
    fn steps(&self) -> usize {
        OnlineFilter::steps(self)
    }
}

impl StateModel for Hmm {
    type Data = Recording;
    type Frame = [f64];
    type Online<'m> = HmmOnlineFilter<'m>;

    fn n_states(&self) -> usize {
        Hmm::n_states(self)
    }
    fn frames(data: &Recording) -> usize {
        data.len()
    }
    fn smoothed(&self, data: &[&Recording]) -> Result<Vec<Mat<f64>>, HmmError> {
        let recs: Vec<Recording> = data.iter().map(|r| (*r).clone()).collect();
        Ok(self.posteriors(&recs, Par::Seq)?.into_iter().map(|p| p.smoothed).collect())
    }
    fn filtered(&self, data: &Recording) -> Result<Mat<f64>, HmmError> {
        Ok(self.filters(std::slice::from_ref(data), Par::Seq)?.pop().expect("one recording").filtered)
    }
    fn propagate(&self, p: &[f64], d: usize) -> Vec<f64> {
        Hmm::propagate(self, p, d)
    }
    fn expect_next(&self, v: &[f64]) -> Vec<f64> {
        Hmm::expect_next(self, v)
    }
    fn online(&self) -> HmmOnlineFilter<'_> {
        Hmm::online(self)
    }
}

impl OnlineBelief<[f64]> for HmmOnlineFilter<'_> {
    fn update(&mut self, frame: &[f64]) -> Result<(), HmmError> {
        HmmOnlineFilter::update(self, frame).map(|_| ())
    }
    fn belief(&self) -> &[f64] {
        HmmOnlineFilter::belief(self)
    }
    fn predict(&self, d: usize) -> Vec<f64> {
        HmmOnlineFilter::predict(self, d)
    }
    fn reset(&mut self) {
        HmmOnlineFilter::reset(self);
    }
    fn steps(&self) -> usize {
        HmmOnlineFilter::steps(self)
    }
}
