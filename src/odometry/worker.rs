//! The odometer's thread. Registration takes tens of milliseconds and must never hold up the
//! control loop, nor fall behind the sensor by queueing: scans go in through a latest-value slot (a
//! lock-free triple buffer) — a scan not yet taken when the next arrives is replaced, and counted
//! as dropped — and results come out through a bounded lock-free channel (crossbeam's array
//! channel); when the consumer does not keep up, the oldest results are not overwritten but new
//! ones are dropped and counted, so nothing blocks either side.
//!
//! The worker does not know what it runs: any `FnMut(In) -> Option<Out>` (the odometer's step, a
//! test double). The time each call takes is measured and exported in [`WorkerStats`].

use crossbeam_channel::{Receiver, Sender, TrySendError, bounded};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use triple_buffer::{Input, Output, triple_buffer};

/// How long the worker sleeps between looks at an empty slot when nobody wakes it.
const IDLE_WAIT: Duration = Duration::from_millis(50);

/// The producer's end of the latest-value slot.
type Slot<In> = Input<Option<Box<In>>>;

/// Counters shared between the worker and its owner, readable at any time.
#[derive(Debug, Default)]
pub struct WorkerStats {
    pub submitted: AtomicU64,
    /// Inputs replaced in the slot before the worker took them.
    pub dropped_inputs: AtomicU64,
    pub processed: AtomicU64,
    /// Results lost because the output channel was full.
    pub dropped_outputs: AtomicU64,
    /// Time of the last call and the largest so far (µs).
    pub last_latency_us: AtomicU64,
    pub max_latency_us: AtomicU64,
    /// Sum of all call times (µs), for the mean.
    pub total_latency_us: AtomicU64,
}

/// A snapshot of [`WorkerStats`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct WorkerCounts {
    pub submitted: u64,
    pub dropped_inputs: u64,
    pub processed: u64,
    pub dropped_outputs: u64,
    pub last_latency_us: u64,
    pub max_latency_us: u64,
    pub mean_latency_us: u64,
}

impl WorkerStats {
    pub fn snapshot(&self) -> WorkerCounts {
        let processed = self.processed.load(Ordering::Relaxed);
        WorkerCounts {
            submitted: self.submitted.load(Ordering::Relaxed),
            dropped_inputs: self.dropped_inputs.load(Ordering::Relaxed),
            processed,
            dropped_outputs: self.dropped_outputs.load(Ordering::Relaxed),
            last_latency_us: self.last_latency_us.load(Ordering::Relaxed),
            max_latency_us: self.max_latency_us.load(Ordering::Relaxed),
            mean_latency_us: self.total_latency_us.load(Ordering::Relaxed).checked_div(processed).unwrap_or(0),
        }
    }
}

/// What a worker's thread runs on each input it takes.
pub trait Step<In, Out>: Send + 'static {
    /// The result of `input`, if any: sent at once.
    fn step(&mut self, input: In) -> Option<Out>;

    /// Work left for after the result has gone out, before the next input is taken.
    fn after(&mut self) {}
}

impl<In, Out, F> Step<In, Out> for F
where
    F: FnMut(In) -> Option<Out> + Send + 'static,
{
    fn step(&mut self, input: In) -> Option<Out> {
        self(input)
    }
}

/// The owner's end: submit inputs, receive results, stop.
pub struct Worker<In: Send + 'static, Out: Send + 'static> {
    slot: Slot<In>,
    results: Receiver<Out>,
    stats: Arc<WorkerStats>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl<In: Clone + Send + 'static, Out: Send + 'static> Worker<In, Out> {
    /// Starts a thread named `name` running `step` on each input it takes; results go into a
    /// channel of `capacity`. The latency counted is the step's, without its `after`.
    pub fn spawn<S>(name: &str, capacity: usize, mut step: S) -> std::io::Result<Worker<In, Out>>
    where
        S: Step<In, Out>,
    {
        let (slot, mut taken): (Slot<In>, Output<Option<Box<In>>>) = triple_buffer(&None);
        let (tx, results): (Sender<Out>, Receiver<Out>) = bounded(capacity.max(1));
        let stats = Arc::new(WorkerStats::default());
        let stop = Arc::new(AtomicBool::new(false));
        let (stats_w, stop_w) = (stats.clone(), stop.clone());
        let thread = std::thread::Builder::new().name(name.to_owned()).spawn(move || {
            while !stop_w.load(Ordering::Acquire) {
                if !taken.update() {
                    std::thread::park_timeout(IDLE_WAIT);
                    continue;
                }
                let Some(input) = taken.output_buffer_mut().take() else { continue };
                let t0 = Instant::now();
                let out = step.step(*input);
                let us = t0.elapsed().as_micros().min(u128::from(u64::MAX)) as u64;
                stats_w.processed.fetch_add(1, Ordering::Relaxed);
                stats_w.last_latency_us.store(us, Ordering::Relaxed);
                stats_w.max_latency_us.fetch_max(us, Ordering::Relaxed);
                stats_w.total_latency_us.fetch_add(us, Ordering::Relaxed);
                if let Some(out) = out {
                    match tx.try_send(out) {
                        Ok(()) => {}
                        Err(TrySendError::Full(_)) => {
                            stats_w.dropped_outputs.fetch_add(1, Ordering::Relaxed);
                        }
                        // the owner is gone: nothing left to do
                        Err(TrySendError::Disconnected(_)) => break,
                    }
                }
                step.after();
            }
        })?;
        Ok(Worker { slot, results, stats, stop, thread: Some(thread) })
    }

    /// Puts `input` in the slot, replacing (and counting) one the worker has not taken yet, and
    /// wakes the worker. Never blocks.
    pub fn submit(&mut self, input: In) {
        self.stats.submitted.fetch_add(1, Ordering::Relaxed);
        if !self.slot.consumed() {
            // the last submission is still waiting: it is replaced
            self.stats.dropped_inputs.fetch_add(1, Ordering::Relaxed);
        }
        self.slot.write(Some(Box::new(input)));
        if let Some(t) = &self.thread {
            t.thread().unpark();
        }
    }

    /// The results produced so far.
    pub fn results(&self) -> &Receiver<Out> {
        &self.results
    }

    pub fn stats(&self) -> WorkerCounts {
        self.stats.snapshot()
    }

    /// Stops the thread after the call in progress and waits for it.
    pub fn stop(mut self) -> WorkerCounts {
        self.halt();
        self.stats.snapshot()
    }

    fn halt(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            // a panic in the step has been reported by the panic hook already
            let _ = t.join();
        }
    }
}

impl<In: Send + 'static, Out: Send + 'static> Drop for Worker<In, Out> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

/// The odometer on its own thread: scans through the latest-value slot, poses out; re-anchoring
/// requests (the paper's row-end reset) go through their own channel so that a scan arriving next
/// can never replace one, and are applied before the next scan is processed.
pub struct OdometerWorker {
    worker: Worker<crate::msg::Scan, OdometerOutput>,
    resets: Sender<nalgebra::Isometry3<f64>>,
}

/// The odometer thread's step: the resets queued, then the scan; a keyframe's map is rebuilt after
/// its pose has gone out ([`super::odometer::Odometer::settle`]).
struct OdometerStep {
    odometer: super::odometer::Odometer,
    resets: Receiver<nalgebra::Isometry3<f64>>,
    /// Resets applied so far.
    applied: u32,
}

impl Step<crate::msg::Scan, OdometerOutput> for OdometerStep {
    fn step(&mut self, scan: crate::msg::Scan) -> Option<OdometerOutput> {
        while let Ok(pose) = self.resets.try_recv() {
            self.odometer.reset(pose);
            self.applied += 1;
        }
        let resets = self.applied;
        Some(match self.odometer.process(&scan) {
            Ok(p) => OdometerOutput::Pose { pose: Box::new(p), resets },
            Err(e) => OdometerOutput::Failed { stamp: scan.end, error: e.to_string(), resets },
        })
    }

    fn after(&mut self) {
        self.odometer.settle();
    }
}

/// What the odometer thread sends: a pose, or why a scan gave none; with either, how many resets it
/// had applied before the scan.
#[derive(Debug)]
pub enum OdometerOutput {
    Pose { pose: Box<crate::msg::OdomPose>, resets: u32 },
    Failed { stamp: crate::time::Stamp, error: String, resets: u32 },
}

impl OdometerWorker {
    /// Starts `odometer` on a thread named "odometry" with room for `capacity` results. The
    /// odometer brings its own thread pool (see [`super::odometer::Odometer`]): that thread is the
    /// pool's calling thread, the `odometry-pool-N` threads its workers, alive as long as the
    /// odometer.
    pub fn spawn(odometer: super::odometer::Odometer, capacity: usize) -> std::io::Result<OdometerWorker> {
        let (resets, reset_rx) = bounded::<nalgebra::Isometry3<f64>>(4);
        let worker = Worker::spawn("odometry", capacity, OdometerStep { odometer, resets: reset_rx, applied: 0 })?;
        Ok(OdometerWorker { worker, resets })
    }

    /// Hands over the newest scan (replacing one not yet taken).
    pub fn submit(&mut self, scan: crate::msg::Scan) {
        self.worker.submit(scan);
    }

    /// Re-anchors the odometer at `pose` before its next scan; false if the request queue is full.
    pub fn reset(&self, pose: nalgebra::Isometry3<f64>) -> bool {
        self.resets.try_send(pose).is_ok()
    }

    pub fn results(&self) -> &Receiver<OdometerOutput> {
        self.worker.results()
    }

    pub fn stats(&self) -> WorkerCounts {
        self.worker.stats()
    }

    pub fn stop(self) -> WorkerCounts {
        self.worker.stop()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use std::sync::mpsc;

    #[test]
    fn every_input_is_processed_when_the_worker_keeps_up() {
        let mut w = Worker::spawn("test", 16, |x: u64| Some(x * 2)).unwrap();
        let mut got = Vec::new();
        for i in 0..20u64 {
            w.submit(i);
            got.push(w.results().recv_timeout(Duration::from_secs(5)).unwrap());
        }
        assert_eq!(got, (0..20).map(|i| i * 2).collect::<Vec<_>>());
        let s = w.stop();
        assert_eq!((s.submitted, s.processed, s.dropped_inputs, s.dropped_outputs), (20, 20, 0, 0));
    }

    #[test]
    fn a_stale_input_is_replaced_not_queued_and_counted() {
        // the step blocks until the test lets it go: the slot fills meanwhile
        let (gate_tx, gate_rx) = mpsc::channel::<()>();
        let mut w = Worker::spawn("test", 16, move |x: u64| {
            gate_rx.recv().ok();
            Some(x)
        })
        .unwrap();
        w.submit(1);
        // wait until the worker has taken 1 and is blocked in the step
        let t0 = Instant::now();
        while w.stats.processed.load(Ordering::Relaxed) == 0
            && !w.slot.consumed()
            && t0.elapsed() < Duration::from_secs(5)
        {
            std::thread::sleep(Duration::from_millis(1));
        }
        w.submit(2);
        w.submit(3);
        w.submit(4);
        for _ in 0..2 {
            gate_tx.send(()).unwrap();
        }
        let first = w.results().recv_timeout(Duration::from_secs(5)).unwrap();
        let second = w.results().recv_timeout(Duration::from_secs(5)).unwrap();
        assert_eq!((first, second), (1, 4), "the newest input is the one processed next");
        let s = w.stats();
        assert_eq!((s.submitted, s.dropped_inputs), (4, 2));
        drop(gate_tx);
        w.stop();
    }

    #[test]
    fn a_full_output_channel_drops_new_results_and_counts_them() {
        let mut w = Worker::spawn("test", 2, |x: u64| Some(x)).unwrap();
        for i in 0..5u64 {
            w.submit(i);
            let t0 = Instant::now();
            while w.stats().processed < i + 1 && t0.elapsed() < Duration::from_secs(5) {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        let s = w.stats();
        assert_eq!((s.processed, s.dropped_outputs), (5, 3));
        assert_eq!(w.results().try_iter().collect::<Vec<_>>(), vec![0, 1]);
    }

    #[test]
    fn latency_is_measured() {
        let mut w = Worker::spawn("test", 4, |x: u64| {
            std::thread::sleep(Duration::from_millis(5));
            Some(x)
        })
        .unwrap();
        w.submit(1);
        w.results().recv_timeout(Duration::from_secs(5)).unwrap();
        let s = w.stop();
        assert!(s.last_latency_us >= 5000 && s.max_latency_us >= s.last_latency_us && s.mean_latency_us >= 5000);
    }
}
