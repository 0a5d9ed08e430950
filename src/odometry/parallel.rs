//! How an algorithm of the odometry core spreads its work: the policy is the caller's, handed in as
//! a [`Parallel`] — [`Parallel::Serial`] (the calling thread alone) or [`Parallel::Pool`] (a
//! [`ThreadPool`] its owner created once; see [`super::pool`]). No algorithm starts threads.
//!
//! Results never depend on the policy: work is split into pieces whose boundaries depend on the
//! input alone (GICP's blocks of source points, the voxel grid's hash partitions whose sums keep the
//! points' order, the KD-tree's subtrees, one covariance per point), and pieces are combined in a
//! fixed order, so the same input gives the same bits serially, on one thread or on sixteen, however
//! the threads are scheduled.

use std::ops::Range;

use super::pool::ThreadPool;

/// Where the work of a call runs.
#[derive(Debug, Clone, Copy, Default)]
pub enum Parallel<'a> {
    /// On the calling thread.
    #[default]
    Serial,
    /// On the pool's threads and the calling thread.
    Pool(&'a ThreadPool),
}

impl Parallel<'_> {
    /// Threads the work can use, the caller's included.
    pub fn threads(self) -> usize {
        match self {
            Parallel::Serial => 1,
            Parallel::Pool(pool) => pool.threads(),
        }
    }

    /// `job(i)` for every `i` in `0..tasks`, the results in the order of `i` (see
    /// [`ThreadPool::map`]).
    pub fn map<R, F>(self, tasks: usize, job: F) -> Vec<R>
    where
        R: Send + 'static,
        F: Fn(usize) -> R + Send + Sync + 'static,
    {
        match self {
            Parallel::Serial => (0..tasks).map(job).collect(),
            Parallel::Pool(pool) => pool.map(tasks, job),
        }
    }
}

/// Part `i` of `0..len` split into `parts` contiguous ranges of nearly equal length (the first
/// ones one longer); empty when `i >= parts`.
pub fn part(len: usize, parts: usize, i: usize) -> Range<usize> {
    let parts = parts.max(1);
    if i >= parts {
        return len..len;
    }
    let (q, r) = (len / parts, len % parts);
    let start = i * q + i.min(r);
    start..start + q + usize::from(i < r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_cover_the_range_in_order() {
        for len in [0, 1, 5, 16, 17, 1000] {
            for parts in 1..=5 {
                let ranges: Vec<Range<usize>> = (0..parts).map(|i| part(len, parts, i)).collect();
                assert_eq!(ranges.first().map(|r| r.start), Some(0));
                assert_eq!(ranges.last().map(|r| r.end), Some(len));
                for w in ranges.windows(2) {
                    assert_eq!(w[0].end, w[1].start);
                    assert!(w[0].len() >= w[1].len() && w[0].len() <= w[1].len() + 1);
                }
            }
        }
        assert!(part(10, 2, 2).is_empty());
    }

    #[test]
    fn serial_and_pool_give_the_same_results() {
        let pool = ThreadPool::new(2).unwrap();
        for par in [Parallel::Serial, Parallel::Pool(&pool)] {
            assert_eq!(par.map(5, |i| i * 3), vec![0, 3, 6, 9, 12]);
        }
        assert_eq!(Parallel::Pool(&pool).threads(), 2);
        assert_eq!(Parallel::Serial.threads(), 1);
    }
}
