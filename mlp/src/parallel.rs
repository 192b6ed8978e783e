//! Splitting a batch across worker threads: each shard computes gradients on its rows into its own
//! buffers, then one reduction sums them. Synchronising once per phase, not per GEMM, is what makes
//! threads pay off at these sizes.

use std::ops::Range;

/// A fixed pool of worker threads (none when `threads == 1`: shards then run inline).
pub struct Threads {
    pool: Option<rayon::ThreadPool>,
    threads: usize,
}

impl std::fmt::Debug for Threads {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Threads")
            .field("threads", &self.threads)
            .finish()
    }
}

impl Threads {
    /// `threads` workers (at least 1).
    pub fn new(threads: usize) -> Self {
        let threads = threads.max(1);
        let pool = (threads > 1).then(|| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .thread_name(|i| format!("mlp-worker-{i}"))
                .build()
                .expect("spawning the worker threads")
        });
        Threads { pool, threads }
    }

    pub fn count(&self) -> usize {
        self.threads
    }

    /// Runs `f(shard_index, rows, shard)` for every shard, in parallel when there are workers.
    pub fn for_each_shard<S: Send>(
        &self,
        batch: usize,
        shards: &mut [S],
        f: impl Fn(usize, Range<usize>, &mut S) + Sync,
    ) {
        let n = shards.len();
        match &self.pool {
            Some(pool) if n > 1 => pool.scope(|scope| {
                for (i, shard) in shards.iter_mut().enumerate() {
                    let f = &f;
                    scope.spawn(move |_| f(i, shard_rows(batch, n, i), shard));
                }
            }),
            _ => {
                for (i, shard) in shards.iter_mut().enumerate() {
                    f(i, shard_rows(batch, n, i), shard);
                }
            }
        }
    }
}

/// Rows of shard `i` when `batch` rows are split into `n` near-equal contiguous parts.
pub fn shard_rows(batch: usize, n: usize, i: usize) -> Range<usize> {
    let base = batch / n;
    let extra = batch % n;
    let start = i * base + i.min(extra);
    start..start + base + usize::from(i < extra)
}

/// `dst = Σ srcs`, in shard order (so the result does not depend on thread timing).
pub fn sum_into<'a>(dst: &mut [f32], mut srcs: impl Iterator<Item = &'a [f32]>) {
    match srcs.next() {
        Some(first) => dst.copy_from_slice(first),
        None => dst.fill(0.0),
    }
    for s in srcs {
        for (d, &x) in dst.iter_mut().zip(s) {
            *d += x;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_cover_the_batch_exactly() {
        for batch in [1, 7, 256, 257] {
            for n in 1..=5 {
                let mut next = 0;
                for i in 0..n {
                    let r = shard_rows(batch, n, i);
                    assert_eq!(r.start, next);
                    next = r.end;
                }
                assert_eq!(next, batch);
            }
        }
    }

    #[test]
    fn shards_run_in_parallel_and_inline_alike() {
        for threads in [1, 2, 3] {
            let t = Threads::new(threads);
            let mut sums = vec![0usize; threads];
            t.for_each_shard(100, &mut sums, |_, rows, s| *s = rows.sum());
            assert_eq!(sums.iter().sum::<usize>(), (0..100).sum::<usize>());
        }
    }
}
