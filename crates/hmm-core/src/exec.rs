//! Running batches in parallel with results independent of the thread count.

use faer::Par;
use rayon::prelude::*;

use crate::Sequence;

/// Runs closures over a list of work items, sequentially or on a private
/// rayon pool. Output order is input order, and every item is computed by
/// the same code whatever the thread count, so results are bit-identical.
pub(crate) enum Executor {
    Sequential,
    /// The global rayon pool, when it has the requested number of threads.
    Global,
    Pool(rayon::ThreadPool),
}

impl Executor {
    pub(crate) fn new(par: Par) -> Self {
        let threads = match par {
            Par::Seq => 1,
            Par::Rayon(n) => n.get(),
        };
        if threads <= 1 {
            Self::Sequential
        } else if threads == rayon::current_num_threads() {
            Self::Global
        } else {
            match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
                Ok(pool) => Self::Pool(pool),
                // Results do not depend on the thread count, so running
                // sequentially is a correct (slower) answer.
                Err(_) => Self::Sequential,
            }
        }
    }

    pub(crate) fn map<I: Sync, T: Send>(&self, items: &[I], f: impl Fn(&I) -> T + Sync + Send) -> Vec<T> {
        match self {
            Self::Sequential => items.iter().map(f).collect(),
            Self::Global => items.par_iter().map(f).collect(),
            Self::Pool(pool) => pool.install(|| items.par_iter().map(f).collect()),
        }
    }
}

/// Groups sequence indices into batches of similar lengths, in a fixed
/// order (by length, then by index): a sequence joins the current batch
/// while the batch has fewer than `size(len)` members (`len` its own,
/// the longest so far) and `len` is at most a quarter (or 4 frames) longer
/// than the batch's first. A run of batches closed because they were full
/// is then shared out evenly (sizes differing by at most one) where every
/// new batch still meets both rules, so that no batch of a long run is left
/// with a few lanes. `size` must depend only on its argument and fixed model
/// sizes, so the plan never depends on the thread count.
pub(crate) fn plan_padded(seqs: &[Sequence], size: impl Fn(usize) -> usize) -> Vec<Vec<usize>> {
    plan_lengths(&seqs.iter().map(Sequence::len).collect::<Vec<_>>(), size)
}

/// [`plan_padded`] from the sequences' lengths.
pub(crate) fn plan_lengths(lens: &[usize], size: impl Fn(usize) -> usize) -> Vec<Vec<usize>> {
    let mut order: Vec<usize> = (0..lens.len()).collect();
    order.sort_by_key(|&i| lens[i]);
    let joins = |first: usize, count: usize, len: usize| count < size(len).max(1) && len <= first + (first / 4).max(4);
    // Batches as ranges of `order`, and whether each was closed full.
    let mut batches: Vec<(std::ops::Range<usize>, bool)> = Vec::new();
    let mut start = 0;
    for (pos, &i) in order.iter().enumerate() {
        if pos > start && !joins(lens[order[start]], pos - start, lens[i]) {
            batches.push((start..pos, pos - start >= size(lens[i]).max(1)));
            start = pos;
        }
    }
    if start < order.len() {
        batches.push((start..order.len(), false));
    }
    // Runs of full batches and the batch after them, shared out evenly.
    let mut out: Vec<std::ops::Range<usize>> = Vec::with_capacity(batches.len());
    let mut b = 0;
    while b < batches.len() {
        let mut e = b;
        while batches[e].1 && e + 1 < batches.len() {
            e += 1;
        }
        let (lo, hi, count) = (batches[b].0.start, batches[e].0.end, e - b + 1);
        let (base, extra) = ((hi - lo) / count, (hi - lo) % count);
        let mut even = Vec::with_capacity(count);
        let mut at = lo;
        for k in 0..count {
            let next = at + base + usize::from(k < extra);
            even.push(at..next);
            at = next;
        }
        // A batch meets both rules if its last member could join the rest.
        let fits = |r: &std::ops::Range<usize>| joins(lens[order[r.start]], r.len() - 1, lens[order[r.end - 1]]);
        if count > 1 && even.iter().all(fits) {
            out.extend(even);
        } else {
            out.extend(batches[b..=e].iter().map(|(r, _)| r.clone()));
        }
        b = e + 1;
    }
    out.into_iter().map(|r| order[r].to_vec()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn of_lengths(lens: &[usize]) -> Vec<Sequence> {
        lens.iter().map(|&l| Sequence::new(1, vec![0; l]).unwrap()).collect()
    }

    /// Batches worked out by hand. With at most 3 a batch: 10, 12 and 14 go
    /// together (14 = 10 + 4, the smallest allowance, still joins); 15 starts
    /// a batch because the first is full; 20 is past 15 + 4; 100 past
    /// 20 + 5; 101 and 110 join 100 (a quarter of 100 is 25, more than 4).
    /// The full batch and the one after it (10, 12, 14 | 15) are then shared
    /// out evenly: 10, 12 | 14, 15.
    #[test]
    fn plan_padded_groups_similar_lengths() {
        let seqs = of_lengths(&[10, 12, 14, 15, 20, 100, 101, 110]);
        assert_eq!(plan_padded(&seqs, |_| 3), vec![vec![0, 1], vec![2, 3], vec![4], vec![5, 6, 7]]);
        // The size is asked for with the joining sequence's length (the
        // longest so far), and a size of 0 still makes batches of one.
        // 100, 101 | 110 is as even as two batches of three can be.
        let small_when_long = |len: usize| if len >= 101 { 2 } else { 3 };
        assert_eq!(plan_padded(&seqs, small_when_long), vec![vec![0, 1], vec![2, 3], vec![4], vec![5, 6], vec![7]]);
        let one_each: Vec<Vec<usize>> = (0..8).map(|i| vec![i]).collect();
        assert_eq!(plan_padded(&seqs, |_| 0), one_each);
        assert!(plan_padded(&[], |_| 3).is_empty());
    }

    /// A run of full batches shares its sequences out evenly (7 of one
    /// length, at most 3 a batch: 3, 2, 2 rather than 3, 3, 1), unless a
    /// batch of the even split would break the length rule: 10, 10, 14 | 19
    /// would become 10, 10 | 14, 19, and 19 is past 14 + 4.
    #[test]
    fn plan_padded_shares_a_run_of_full_batches_evenly() {
        let seqs = of_lengths(&[50; 7]);
        assert_eq!(plan_padded(&seqs, |_| 3), vec![vec![0, 1, 2], vec![3, 4], vec![5, 6]]);
        let seqs = of_lengths(&[19, 10, 14, 10]);
        assert_eq!(plan_padded(&seqs, |_| 3), vec![vec![1, 3, 2], vec![0]]);
        let seqs = of_lengths(&[18, 10, 14, 10]);
        assert_eq!(plan_padded(&seqs, |_| 3), vec![vec![1, 3], vec![2, 0]]);
    }
}
