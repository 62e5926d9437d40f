//! Validated binary observation sequences.

use crate::HmmError;

/// One observed sequence: `len()` frames of `n_features()` binary features.
///
/// Frames are stored row-major as bytes that are exactly 0 or 1; the check
/// happens once, here, so inference never re-validates.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Sequence {
    n_features: usize,
    frames: Vec<u8>,
}

impl Sequence {
    /// Builds a sequence from a row-major buffer of `len * n_features` values.
    ///
    /// # Errors
    /// [`HmmError::NoFeatures`], [`HmmError::RaggedFrames`],
    /// [`HmmError::EmptySequence`] or [`HmmError::NotBinary`].
    pub fn new(n_features: usize, frames: Vec<u8>) -> Result<Self, HmmError> {
        if n_features == 0 {
            return Err(HmmError::NoFeatures);
        }
        if !frames.len().is_multiple_of(n_features) {
            return Err(HmmError::RaggedFrames { len: frames.len(), n_features });
        }
        if frames.is_empty() {
            return Err(HmmError::EmptySequence { sequence: 0 });
        }
        if let Some(pos) = frames.iter().position(|&v| v > 1) {
            return Err(HmmError::NotBinary { frame: pos / n_features, feature: pos % n_features, value: frames[pos] });
        }
        Ok(Self { n_features, frames })
    }

    /// Builds a sequence from one slice per frame.
    ///
    /// # Errors
    /// As [`Sequence::new`]; a frame of another length than the first gives
    /// [`HmmError::FrameLength`].
    pub fn from_rows<R: AsRef<[u8]>>(rows: &[R]) -> Result<Self, HmmError> {
        let Some(first) = rows.first() else {
            return Err(HmmError::EmptySequence { sequence: 0 });
        };
        let n_features = first.as_ref().len();
        let mut frames = Vec::with_capacity(n_features * rows.len());
        for row in rows {
            let row = row.as_ref();
            if row.len() != n_features {
                return Err(HmmError::FrameLength { expected: n_features, found: row.len() });
            }
            frames.extend_from_slice(row);
        }
        Self::new(n_features, frames)
    }

    /// The frames of `values` (`len x F`, a [`crate::Recording`]'s
    /// [`frames`](crate::Recording::frames) for one) if every value is 0 or
    /// 1.
    ///
    /// # Errors
    /// [`HmmError::BadValue`] naming the first other value's frame and
    /// feature (a missing value, `NaN`, included; `sequence` 0), and
    /// [`Sequence::new`]'s errors.
    pub fn from_values(values: faer::MatRef<'_, f64>) -> Result<Self, HmmError> {
        let (t_len, f) = (values.nrows(), values.ncols());
        let mut frames = Vec::with_capacity(t_len * f);
        for t in 0..t_len {
            for j in 0..f {
                let value = values[(t, j)];
                if value != 0.0 && value != 1.0 {
                    return Err(HmmError::BadValue {
                        sequence: 0,
                        frame: t,
                        feature: j,
                        value,
                        expected: "0 or 1 (a Sequence, and a BernoulliHmm, take no missing values; an Hmm with a \
                                   Bernoulli emission does)",
                    });
                }
                frames.push(u8::from(value == 1.0));
            }
        }
        Self::new(f, frames)
    }

    /// Number of frames (time steps); never zero.
    #[must_use]
    pub fn len(&self) -> usize {
        self.frames.len() / self.n_features
    }

    /// Always `false`: a sequence has at least one frame.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Features per frame.
    #[must_use]
    pub fn n_features(&self) -> usize {
        self.n_features
    }

    /// Frame `t` (panics if `t >= len()`, like slice indexing).
    #[must_use]
    pub fn frame(&self, t: usize) -> &[u8] {
        &self.frames[t * self.n_features..(t + 1) * self.n_features]
    }

    /// All frames, row-major.
    #[must_use]
    pub fn as_slice(&self) -> &[u8] {
        &self.frames
    }

    /// Iterates over the frames.
    pub fn frames(&self) -> impl ExactSizeIterator<Item = &[u8]> + '_ {
        self.frames.chunks_exact(self.n_features)
    }
}

/// Checks that a frame is binary and has the expected length.
pub(crate) fn check_frame(frame: &[u8], n_features: usize) -> Result<(), HmmError> {
    if frame.len() != n_features {
        return Err(HmmError::FrameLength { expected: n_features, found: frame.len() });
    }
    if let Some(feature) = frame.iter().position(|&v| v > 1) {
        return Err(HmmError::NotBinary { frame: 0, feature, value: frame[feature] });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_input() {
        assert_eq!(Sequence::new(0, vec![]), Err(HmmError::NoFeatures));
        assert_eq!(Sequence::new(2, vec![0, 1, 1]), Err(HmmError::RaggedFrames { len: 3, n_features: 2 }));
        assert_eq!(Sequence::new(2, vec![]), Err(HmmError::EmptySequence { sequence: 0 }));
        assert_eq!(Sequence::new(2, vec![0, 1, 1, 2]), Err(HmmError::NotBinary { frame: 1, feature: 1, value: 2 }));
        assert_eq!(Sequence::from_rows(&[vec![0u8, 1], vec![1]]), Err(HmmError::FrameLength { expected: 2, found: 1 }));
        let values = faer::Mat::from_fn(2, 2, |t, j| [[0.0, 1.0], [1.0, 0.0]][t][j]);
        assert_eq!(Sequence::from_values(values.as_ref()), Sequence::new(2, vec![0, 1, 1, 0]));
        for bad in [0.5, f64::NAN, 2.0] {
            let values = faer::Mat::from_fn(2, 2, |t, j| if (t, j) == (1, 0) { bad } else { 0.0 });
            assert!(matches!(
                Sequence::from_values(values.as_ref()),
                Err(HmmError::BadValue { sequence: 0, frame: 1, feature: 0, .. })
            ));
        }
    }

    #[test]
    fn frames_round_trip() {
        let s = Sequence::from_rows(&[[0u8, 1, 1], [1, 0, 0]]).unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(s.n_features(), 3);
        assert_eq!(s.frame(1), &[1, 0, 0]);
        assert_eq!(s.frames().count(), 2);
    }
}
