//! Sampling state paths and observations.

use rand::Rng;

use crate::em::unit_open;
use crate::{BernoulliHmm, Sequence};

/// A sampled state path with its observations.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Sample {
    /// One hidden state per frame.
    pub states: Vec<usize>,
    /// The emitted frames.
    pub observations: Sequence,
}

pub(crate) fn categorical<R: Rng + ?Sized>(rng: &mut R, p: impl Iterator<Item = f64>) -> usize {
    let u = unit_open(rng);
    let mut acc = 0.0;
    let mut last = 0;
    for (i, pi) in p.enumerate() {
        if pi > 0.0 {
            last = i;
            acc += pi;
            if u < acc {
                return i;
            }
        }
    }
    last
}

impl BernoulliHmm {
    /// Samples `len` frames (at least one) with randomness from `rng` only.
    ///
    /// Uniform numbers are built from `next_u64` bits, so a seeded portable
    /// generator (ChaCha) gives the same sample on every platform.
    pub fn sample<R: Rng + ?Sized>(&self, len: usize, rng: &mut R) -> Sample {
        let len = len.max(1);
        let f = self.n_features();
        let a = self.transitions();
        let e = self.emission();
        let mut states = Vec::with_capacity(len);
        let mut frames = Vec::with_capacity(len * f);
        let mut s = categorical(rng, self.start().iter().copied());
        for t in 0..len {
            if t > 0 {
                s = categorical(rng, (0..self.n_states()).map(|j| a[(s, j)]));
            }
            states.push(s);
            for j in 0..f {
                frames.push(u8::from(unit_open(rng) < e[(s, j)]));
            }
        }
        let observations = Sequence::new(f, frames).expect("sampled frames are binary and whole");
        Sample { states, observations }
    }
}
