//! Reused scratch buffers.
//!
//! The engine needs several `nT x K` buffers per batch. Allocating them anew
//! for every batch of every EM iteration made the allocator hand large
//! blocks back to the kernel and page-fault them in again (seen in `perf`).
//! Buffers are instead taken from, and given back to, a small per-thread
//! free list. A request takes a pooled buffer of at most a few times its
//! size, and a full list keeps its largest buffers: when the many small
//! buffers of a step took the large ones, the next batch had to allocate,
//! and fault in, its large arrays again.

use std::cell::RefCell;
use std::ops::{Deref, DerefMut};

thread_local! {
    static POOL: RefCell<Vec<Vec<f64>>> = const { RefCell::new(Vec::new()) };
}

/// Most buffers kept per thread.
const KEEP: usize = 16;

/// A `Vec<f64>` that returns to the thread's free list when dropped. Only
/// its first `len` values are in use; the vector itself may be longer, so a
/// buffer taken for a smaller request keeps its initialised tail for later.
#[derive(Debug)]
pub(crate) struct Buf {
    vec: Vec<f64>,
    len: usize,
}

/// Values up to which a request may take a pooled vector this many times
/// its size (beyond it, a request takes at most [`WASTE`] times its size).
const SMALL: usize = 1 << 12;

/// How many times its size a request may take from the pool.
const WASTE: usize = 4;

/// The pooled vector best suited to `len` values: the shortest that is long
/// enough but not more than [`WASTE`] times (or [`SMALL`] values) longer;
/// else, if none is long enough, the longest (grown by the caller); else a
/// new one. A small request never takes a large vector, which a large
/// request would then have to allocate, and page-fault in, again.
fn take(len: usize) -> Vec<f64> {
    POOL.with(|p| {
        let mut p = p.borrow_mut();
        let most = (WASTE * len).max(SMALL);
        let fit = p
            .iter()
            .enumerate()
            .filter(|(_, v)| v.len() >= len && v.len() <= most)
            .min_by_key(|(_, v)| v.len())
            .map(|(i, _)| i);
        let longest = p.iter().enumerate().max_by_key(|(_, v)| v.len()).filter(|(_, v)| v.len() < len).map(|(i, _)| i);
        fit.or(longest).map(|i| p.swap_remove(i)).unwrap_or_default()
    })
}

impl Buf {
    /// A buffer of `len` copies of `value`.
    pub(crate) fn filled(len: usize, value: f64) -> Self {
        let mut b = Self::overwritten(len);
        b.fill(value);
        b
    }

    /// A buffer of `len` values that the caller will overwrite entirely:
    /// its contents are whatever an earlier user left (always finite
    /// numbers or zeros), which saves a memset in the hot path.
    pub(crate) fn overwritten(len: usize) -> Self {
        let mut vec = take(len);
        if vec.len() < len {
            vec.resize(len, 0.0);
        }
        Self { vec, len }
    }

    /// A buffer of `len` zeros.
    pub(crate) fn zeros(len: usize) -> Self {
        Self::filled(len, 0.0)
    }
}

impl Deref for Buf {
    type Target = [f64];
    #[inline]
    fn deref(&self) -> &[f64] {
        &self.vec[..self.len]
    }
}

impl DerefMut for Buf {
    #[inline]
    fn deref_mut(&mut self) -> &mut [f64] {
        &mut self.vec[..self.len]
    }
}

impl Drop for Buf {
    fn drop(&mut self) {
        let v = std::mem::take(&mut self.vec);
        // During thread teardown the pool may be gone; then just free.
        // A full pool keeps its largest vectors (the costly ones to make).
        let _ = POOL.try_with(|p| {
            let mut p = p.borrow_mut();
            if p.len() < KEEP {
                p.push(v);
            } else if let Some((i, _)) =
                p.iter().enumerate().min_by_key(|(_, w)| w.len()).filter(|(_, w)| w.len() < v.len())
            {
                p[i] = v;
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lengths of the vectors in this thread's pool (each test runs on
    /// a thread of its own).
    fn pooled() -> Vec<usize> {
        POOL.with(|p| p.borrow().iter().map(Vec::len).collect())
    }

    /// A dropped buffer goes back to the pool; a request takes the shortest
    /// pooled vector long enough for it (its old values kept), else the
    /// longest, grown with zeros; at most `KEEP` are kept.
    #[test]
    fn buffers_are_pooled_and_the_shortest_fit_reused() {
        POOL.with(|p| p.borrow_mut().clear());
        let (a, b) = (Buf::filled(100, 1.0), Buf::filled(10, 2.0));
        let pb = b.vec.as_ptr();
        drop(a);
        drop(b);
        assert_eq!(pooled(), vec![100, 10]);
        let c = Buf::overwritten(8);
        assert_eq!((c.vec.as_ptr(), c.len()), (pb, 8));
        assert_eq!(&c[..], &[2.0; 8]);
        let d = Buf::overwritten(200);
        // None is long enough: the longest (a's: its values) is grown.
        assert_eq!(d.len(), 200);
        assert_eq!((d[99], d[100], d[199]), (1.0, 0.0, 0.0));
        assert!(pooled().is_empty());
        drop(c);
        drop(d);
        assert_eq!(pooled(), vec![10, 200]);
        let many: Vec<Buf> = (0..KEEP + 4).map(|i| Buf::zeros(i + 1)).collect();
        drop(many);
        assert_eq!(pooled().len(), KEEP);
        POOL.with(|p| p.borrow_mut().clear());
    }

    /// A small request leaves a large pooled vector for a large one (it
    /// gets a new vector, or a pooled one at most `WASTE` times its size);
    /// a full pool keeps its largest vectors.
    #[test]
    fn small_requests_leave_large_vectors_and_a_full_pool_keeps_them() {
        POOL.with(|p| p.borrow_mut().clear());
        let big = Buf::zeros(1 << 20);
        drop(big);
        let small = Buf::overwritten(10);
        assert_eq!(pooled(), vec![1 << 20]);
        let medium = Buf::overwritten(1 << 18);
        assert!(pooled().is_empty(), "within WASTE times: taken");
        drop(medium);
        drop(small);
        let held: Vec<Buf> = (0..KEEP).map(|i| Buf::zeros(100 + i)).collect();
        drop(held);
        assert_eq!(pooled().len(), KEEP);
        assert!(pooled().contains(&(1 << 20)), "{:?}", pooled());
        assert!(!pooled().contains(&10) && !pooled().contains(&100), "{:?}", pooled());
        POOL.with(|p| p.borrow_mut().clear());
    }
}
