//! The two kinds of recordings the engines read, behind one trait.

use faer::Mat;

use crate::{Recording, Sequence};
use sealed::Values;

/// A sequence of frames that a model scores: a [`Sequence`] of 0/1
/// features, or a [`Recording`] of `f64` values (`NaN` missing). Methods
/// generic over `Frames` (those of [`crate::HiddenMarkov`], every model
/// type's, and of [`crate::SparseHmm`]) take either;
/// a `Sequence` is read as the values 0 and 1.
///
/// Sealed: implemented by these two types only.
pub trait Frames: Sync + sealed::Read {
    /// Frames in the sequence (at least 1).
    fn len(&self) -> usize;
    /// Values per frame.
    fn n_features(&self) -> usize;
    /// Never true (both kinds hold at least one frame).
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Writes frame `t`'s values into `out` (length `n_features`): a
    /// sequence's as 0 and 1, a recording's as they are (`NaN` missing).
    ///
    /// # Panics
    /// If `t` is not below `len` or `out` is shorter than `n_features`.
    fn frame_values(&self, t: usize, out: &mut [f64]) {
        for (f, o) in out[..self.n_features()].iter_mut().enumerate() {
            *o = self.value(t, f);
        }
    }
}

pub(crate) mod sealed {
    use faer::{Mat, MatRef};

    use crate::Sequence;

    /// The values of a sequence's frames, `len x F`: a view of a recording, or
    /// 0/1 values copied out of a sequence.
    #[derive(Debug)]
    pub enum Values<'a> {
        View(MatRef<'a, f64>),
        Owned(Mat<f64>),
    }

    impl Values<'_> {
        pub fn as_ref(&self) -> MatRef<'_, f64> {
            match self {
                Values::View(v) => *v,
                Values::Owned(m) => m.as_ref(),
            }
        }
    }

    /// What the engines read of a [`super::Frames`].
    pub trait Read {
        /// Value `f` of frame `t`.
        fn value(&self, t: usize, f: usize) -> f64;
        /// The 0/1 frames, for the Bernoulli fast paths.
        fn binary(&self) -> Option<&Sequence>;
        /// Every value, `len x F`.
        fn values(&self) -> Values<'_>;
        /// `seqs` themselves if they are [`Sequence`]s.
        fn as_sequences(seqs: &[Self]) -> Option<&[Sequence]>
        where
            Self: Sized;
        /// `seqs` themselves if they are [`crate::Recording`]s.
        fn as_recordings(seqs: &[Self]) -> Option<&[crate::Recording]>
        where
            Self: Sized;
    }
}

impl Frames for Sequence {
    fn len(&self) -> usize {
        Sequence::len(self)
    }
    fn n_features(&self) -> usize {
        Sequence::n_features(self)
    }
}

impl sealed::Read for Sequence {
    #[inline(always)]
    fn value(&self, t: usize, f: usize) -> f64 {
        f64::from(self.frame(t)[f])
    }
    fn binary(&self) -> Option<&Sequence> {
        Some(self)
    }
    fn values(&self) -> Values<'_> {
        Values::Owned(Mat::from_fn(self.len(), self.n_features(), |t, f| f64::from(self.frame(t)[f])))
    }
    fn as_sequences(seqs: &[Self]) -> Option<&[Sequence]> {
        Some(seqs)
    }
    fn as_recordings(_: &[Self]) -> Option<&[Recording]> {
        None
    }
}

impl Frames for Recording {
    fn len(&self) -> usize {
        Recording::len(self)
    }
    fn n_features(&self) -> usize {
        Recording::n_features(self)
    }
}

impl sealed::Read for Recording {
    #[inline(always)]
    fn value(&self, t: usize, f: usize) -> f64 {
        self.frame(t)[f]
    }
    fn binary(&self) -> Option<&Sequence> {
        None
    }
    fn values(&self) -> Values<'_> {
        Values::View(self.frames())
    }
    fn as_sequences(_: &[Self]) -> Option<&[Sequence]> {
        None
    }
    fn as_recordings(seqs: &[Self]) -> Option<&[Recording]> {
        Some(seqs)
    }
}
