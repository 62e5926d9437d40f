//! Portable seed derivation.
//!
//! `derive(master, path)` mixes a master seed with a path of integers by
//! SplitMix64 steps; it is a fixed function (pinned by a test), so seeds are
//! the same on every platform and in every version of this crate.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// One SplitMix64 output for state `x`.
#[must_use]
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The seed at `path` below `master`, e.g. `derive(master, &[run, 1, i])`.
#[must_use]
pub fn derive(master: u64, path: &[u64]) -> u64 {
    path.iter().fold(splitmix64(master), |acc, &p| splitmix64(acc ^ splitmix64(p.wrapping_add(0x5851_f42d_4c95_7f2d))))
}

/// The generator used everywhere: ChaCha8 keyed with four SplitMix64
/// outputs of `seed` (our own expansion, so the stream does not depend on
/// how a `rand_core` version expands a `u64`).
#[must_use]
pub fn rng(seed: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    for (i, chunk) in key.chunks_exact_mut(8).enumerate() {
        chunk.copy_from_slice(&splitmix64(seed.wrapping_add(i as u64)).to_le_bytes());
    }
    ChaCha8Rng::from_seed(key)
}
