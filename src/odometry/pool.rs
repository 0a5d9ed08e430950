//! A persistent pool of worker threads: created once by whoever runs the work (the odometer for its
//! lifetime, the `align` command for its measurement) and lent to the algorithms as
//! [`Parallel::Pool`](super::parallel::Parallel). This is the only file of the odometry core that
//! starts threads; a registration or a preprocessing step never does.
//!
//! Each worker has its own job queue. [`ThreadPool::map`] gives task `i` of `n` to thread
//! `i % threads` — thread 0 is the caller, which runs its share meanwhile — and returns the results
//! in task order. A thread that runs out of work spins for [`SPIN`] before it sleeps: the steps of
//! a registration (one linearisation per iteration) and of a preprocessing (voxel grid, tree,
//! covariances) follow each other within microseconds, and a sleeping thread takes tens of
//! microseconds to wake. Between scans the workers sleep.
//!
//! Jobs are `'static`: the data they read is shared through `Arc`s (a [`PreprocessedCloud`]'s
//! parts are), never borrowed from the caller's stack, so no `unsafe` is needed. A worker drops its
//! job before it hands back its results: when `map` returns, no clone of the job is alive.
//!
//! [`PreprocessedCloud`]: super::PreprocessedCloud

use crossbeam_channel::{Receiver, Sender, TryRecvError, bounded, unbounded};
use std::cell::Cell;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Most threads a pool has.
pub const MAX_THREADS: usize = 16;

/// How long a thread without work spins (checking for it) before it sleeps.
pub const SPIN: Duration = Duration::from_micros(200);

type Job = Box<dyn FnOnce() + Send + 'static>;

thread_local! {
    /// Set on the pool's workers: a job that maps again runs that map on its own thread instead of
    /// queueing behind itself.
    static IN_POOL: Cell<bool> = const { Cell::new(false) };
}

/// A fixed set of worker threads; see the module documentation. Dropping it stops and joins them.
#[derive(Debug)]
pub struct ThreadPool {
    workers: Vec<Worker>,
}

#[derive(Debug)]
struct Worker {
    jobs: Option<Sender<Job>>,
    thread: Option<JoinHandle<()>>,
}

impl Drop for Worker {
    fn drop(&mut self) {
        // closing the queue ends the worker's loop once it has run what was queued
        self.jobs = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl ThreadPool {
    /// A pool of `threads` threads in all (clamped to 1..=[`MAX_THREADS`]): the caller of
    /// [`ThreadPool::map`] and `threads - 1` workers, named `odometry-pool-N`.
    pub fn new(threads: usize) -> std::io::Result<ThreadPool> {
        let threads = threads.clamp(1, MAX_THREADS);
        let mut workers = Vec::with_capacity(threads - 1);
        for i in 1..threads {
            let (tx, rx) = unbounded::<Job>();
            let thread = std::thread::Builder::new().name(format!("odometry-pool-{i}")).spawn(move || {
                IN_POOL.set(true);
                while let Some(job) = wait(&rx) {
                    job();
                }
            })?;
            workers.push(Worker { jobs: Some(tx), thread: Some(thread) });
        }
        Ok(ThreadPool { workers })
    }

    /// A pool without workers: everything runs on the caller.
    pub fn serial() -> ThreadPool {
        ThreadPool { workers: Vec::new() }
    }

    /// Threads in all, the caller's included.
    pub fn threads(&self) -> usize {
        self.workers.len() + 1
    }

    /// `job(i)` for every `i` in `0..tasks`, the results in the order of `i`. Task `i` runs on
    /// thread `i % threads` (0 is the calling thread). Tasks of a worker that is gone (its thread
    /// panicked) run on the caller.
    pub fn map<R, F>(&self, tasks: usize, job: F) -> Vec<R>
    where
        R: Send + 'static,
        F: Fn(usize) -> R + Send + Sync + 'static,
    {
        let threads = self.threads().min(tasks);
        if threads <= 1 || IN_POOL.get() {
            return (0..tasks).map(job).collect();
        }
        let job = Arc::new(job);
        let f: &F = &job;
        let (tx, rx) = bounded::<Vec<(usize, R)>>(threads);
        let mut slots: Vec<Option<R>> = (0..tasks).map(|_| None).collect();
        let mut pending = 0;
        for (w, worker) in self.workers.iter().take(threads - 1).enumerate() {
            let Some(jobs) = &worker.jobs else { continue };
            // fields drop in order: the job before the sender that reports completion
            let share = Share { job: job.clone(), results: tx.clone() };
            let mine = (w + 1..tasks).step_by(threads);
            let run: Job = Box::new(move || {
                let out: Vec<(usize, R)> = mine.map(|i| (i, (share.job)(i))).collect();
                let Share { job, results } = share;
                drop(job);
                let _ = results.send(out);
            });
            if jobs.send(run).is_ok() {
                pending += 1;
            }
        }
        drop(tx);
        for i in (0..tasks).step_by(threads) {
            if let Some(s) = slots.get_mut(i) {
                *s = Some(f(i));
            }
        }
        while pending > 0 {
            let Some(out) = wait(&rx) else { break };
            pending -= 1;
            for (i, r) in out {
                if let Some(s) = slots.get_mut(i) {
                    *s = Some(r);
                }
            }
        }
        slots.into_iter().enumerate().map(|(i, r)| r.unwrap_or_else(|| f(i))).collect()
    }
}

/// `Share`'s fields drop in declaration order.
struct Share<F, R> {
    job: Arc<F>,
    results: Sender<Vec<(usize, R)>>,
}

/// The next message of `rx`: spins for [`SPIN`], then sleeps until one comes. `None` when every
/// sender is gone.
fn wait<T>(rx: &Receiver<T>) -> Option<T> {
    let start = Instant::now();
    loop {
        for _ in 0..64 {
            match rx.try_recv() {
                Ok(v) => return Some(v),
                Err(TryRecvError::Disconnected) => return None,
                Err(TryRecvError::Empty) => std::hint::spin_loop(),
            }
        }
        if start.elapsed() >= SPIN {
            break;
        }
    }
    rx.recv().ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn map_returns_every_result_in_task_order_on_every_pool_size() {
        for threads in 1..=4 {
            let pool = ThreadPool::new(threads).unwrap();
            assert_eq!(pool.threads(), threads);
            for tasks in [0, 1, 2, 3, 7, 16] {
                let got = pool.map(tasks, |i| i * i);
                assert_eq!(got, (0..tasks).map(|i| i * i).collect::<Vec<_>>(), "{threads} threads, {tasks} tasks");
            }
        }
    }

    #[test]
    fn tasks_run_on_the_workers_and_the_caller() {
        let pool = ThreadPool::new(3).unwrap();
        let names = pool.map(6, |_| std::thread::current().name().map(str::to_owned));
        let caller = std::thread::current().name().map(str::to_owned);
        assert_eq!(names[0], caller);
        assert_eq!(names[3], caller);
        assert_eq!(names[1].as_deref(), Some("odometry-pool-1"));
        assert_eq!(names[5].as_deref(), Some("odometry-pool-2"));
    }

    #[test]
    fn no_clone_of_the_job_outlives_map() {
        let pool = ThreadPool::new(2).unwrap();
        for _ in 0..200 {
            let data = Arc::new(vec![1u64; 1000]);
            let shared = data.clone();
            let sums = pool.map(2, move |i| shared.iter().skip(i * 500).take(500).sum::<u64>());
            assert_eq!(sums, vec![500, 500]);
            assert_eq!(Arc::strong_count(&data), 1);
        }
    }

    #[test]
    fn a_map_inside_a_job_runs_on_that_thread() {
        let pool = Arc::new(ThreadPool::new(2).unwrap());
        let inner = pool.clone();
        let got = pool.map(2, move |i| inner.map(3, move |j| 10 * i + j));
        assert_eq!(got, vec![vec![0, 1, 2], vec![10, 11, 12]]);
    }

    #[test]
    fn the_tasks_of_a_dead_worker_run_on_the_caller() {
        let pool = ThreadPool::new(2).unwrap();
        let calls = Arc::new(AtomicUsize::new(0));
        let c = calls.clone();
        // the worker's first task panics (its thread ends); the caller recomputes it
        let got = pool.map(2, move |i| {
            if i == 1 && c.fetch_add(1, Ordering::SeqCst) == 0 {
                panic!("worker task fails once");
            }
            i + 100
        });
        assert_eq!(got, vec![100, 101]);
        // the worker is gone: its tasks now run on the caller, still in order
        assert_eq!(pool.map(4, |i| i), vec![0, 1, 2, 3]);
    }

    #[test]
    fn a_serial_pool_has_one_thread() {
        let pool = ThreadPool::serial();
        assert_eq!(pool.threads(), 1);
        assert_eq!(pool.map(3, |i| i + 1), vec![1, 2, 3]);
    }
}
