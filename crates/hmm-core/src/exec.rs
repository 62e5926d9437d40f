//! Running batches in parallel with results independent of the thread count.

use faer::Par;
use rayon::prelude::*;

use crate::Sequence;
use crate::engine::BATCH;

/// Runs closures over a list of work items, sequentially or on a private
/// rayon pool. Output order is input order, and every item is computed by
/// the same code whatever the thread count, so results are bit-identical.
pub(crate) struct Executor {
    pool: Option<rayon::ThreadPool>,
}

impl Executor {
    pub(crate) fn new(par: Par) -> Self {
        let threads = match par {
            Par::Seq => 1,
            Par::Rayon(n) => n.get(),
        };
        let pool = if threads > 1 { rayon::ThreadPoolBuilder::new().num_threads(threads).build().ok() } else { None };
        Self { pool }
    }

    pub(crate) fn map<I: Sync, T: Send>(&self, items: &[I], f: impl Fn(&I) -> T + Sync + Send) -> Vec<T> {
        match &self.pool {
            None => items.iter().map(f).collect(),
            Some(pool) => pool.install(|| items.par_iter().map(f).collect()),
        }
    }
}

/// Groups sequence indices into batches of equal length, at most [`BATCH`]
/// each, in a fixed order (by length, then by index).
pub(crate) fn plan(seqs: &[Sequence]) -> Vec<Vec<usize>> {
    let mut order: Vec<usize> = (0..seqs.len()).collect();
    order.sort_by_key(|&i| seqs[i].len());
    let mut batches = Vec::new();
    let mut cur: Vec<usize> = Vec::new();
    for i in order {
        if let Some(&first) = cur.first() {
            if seqs[first].len() != seqs[i].len() || cur.len() == BATCH {
                batches.push(std::mem::take(&mut cur));
            }
        }
        cur.push(i);
    }
    if !cur.is_empty() {
        batches.push(cur);
    }
    batches
}
