//! The recorder thread of `run --record`: the recording's streams ([`crate::nav::journal`]) written
//! on a thread of their own, behind a bounded queue, into files flushed at least once a second.
//!
//! A slow or full disk never holds up navigation: what the queue cannot take is dropped and counted;
//! a write error (a full disk) stops the recording with an error event in the log, and navigation
//! goes on.

use std::io::{BufWriter, Write};
use std::net::Ipv4Addr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TrySendError, bounded};

pub use crate::nav::journal::{DECISIONS, EVENTS, GNSS_RAW, INPUTS, Input, Item, LIDAR_PCAP};
use crate::nav::journal::{Journal, Writers};
use crate::record::{MANIFEST, Manifest};
use crate::time::TimeBase;

/// The recorder's counters.
#[derive(Debug, Default)]
pub struct RecorderStats {
    pub written: AtomicU64,
    /// Items the queue could not take.
    pub dropped: AtomicU64,
    /// Set once a write failed: the recording has stopped.
    pub failed: AtomicBool,
}

/// The sending half, held by the daemon's loop.
pub struct Recorder {
    tx: Option<Sender<Item>>,
    stats: Arc<RecorderStats>,
    thread: Option<JoinHandle<()>>,
    dir: PathBuf,
}

/// A buffered file that writes its buffer out at least once a second while it is written to, so
/// that a recording cut by a crash or a power loss ends close to where the run did.
struct Periodic {
    inner: BufWriter<std::fs::File>,
    last: Instant,
}

impl Write for Periodic {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        if self.last.elapsed() >= Duration::from_secs(1) {
            self.last = Instant::now();
            self.inner.flush()?;
        }
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

fn create(dir: &Path, name: &str) -> std::io::Result<Periodic> {
    let path = dir.join(name);
    std::fs::File::create(&path)
        .map(|f| Periodic { inner: BufWriter::with_capacity(256 * 1024, f), last: Instant::now() })
        .map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", path.display())))
}

/// Creates the folder, its manifest and its five streams.
fn open(dir: &Path, time_base: TimeBase, source: &str, lidar_dst: Ipv4Addr) -> std::io::Result<Journal<Periodic>> {
    std::fs::create_dir_all(dir).map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", dir.display())))?;
    let manifest = Manifest::new(time_base, source, &[("gnss", GNSS_RAW), ("lidar", LIDAR_PCAP)]);
    crate::record::atomic::write_atomic(&dir.join(MANIFEST), manifest.to_json().as_bytes())
        .map_err(|e| std::io::Error::other(e.to_string()))?;
    let writers = Writers {
        gnss: create(dir, GNSS_RAW)?,
        lidar: create(dir, LIDAR_PCAP)?,
        inputs: create(dir, INPUTS)?,
        decisions: create(dir, DECISIONS)?,
        events: create(dir, EVENTS)?,
    };
    Journal::new(writers, time_base, source, lidar_dst).map_err(std::io::Error::other)
}

fn writer_loop(mut files: Journal<Periodic>, rx: Receiver<Item>, stats: Arc<RecorderStats>) {
    let fail = |e: String, stats: &RecorderStats| {
        tracing::error!("recording stopped: {e}; navigation goes on");
        stats.failed.store(true, Ordering::Release);
    };
    loop {
        let item = match rx.recv_timeout(Duration::from_millis(500)) {
            Ok(item) => Some(item),
            Err(crossbeam_channel::RecvTimeoutError::Timeout) => None,
            Err(crossbeam_channel::RecvTimeoutError::Disconnected) => break,
        };
        if stats.failed.load(Ordering::Acquire) {
            continue; // drain, write nothing more
        }
        if let Some(item) = item {
            match files.write(item) {
                Ok(()) => {
                    stats.written.fetch_add(1, Ordering::Relaxed);
                }
                Err(e) => fail(e, &stats),
            }
        }
    }
    if !stats.failed.load(Ordering::Acquire)
        && let Err(e) = files.finish()
    {
        fail(e, &stats);
    }
}

impl Recorder {
    /// Creates the folder's files and starts the writer thread.
    pub fn start(dir: &Path, time_base: TimeBase, source: &str, lidar_dst: Ipv4Addr) -> std::io::Result<Recorder> {
        let files = open(dir, time_base, source, lidar_dst)?;
        let (tx, rx) = bounded(16_384);
        let stats = Arc::new(RecorderStats::default());
        let s = stats.clone();
        let thread = std::thread::Builder::new().name("recorder".into()).spawn(move || writer_loop(files, rx, s))?;
        Ok(Recorder { tx: Some(tx), stats, thread: Some(thread), dir: dir.to_owned() })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Queues an item; never blocks.
    pub fn send(&self, item: Item) {
        if self.stats.failed.load(Ordering::Relaxed) {
            return;
        }
        if let Some(tx) = &self.tx {
            match tx.try_send(item) {
                Ok(()) => {}
                Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                    self.stats.dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
    }

    pub fn stats(&self) -> &RecorderStats {
        &self.stats
    }

    /// Writes what is queued and closes the files.
    pub fn finish(self) -> Arc<RecorderStats> {
        let stats = self.stats.clone();
        drop(self); // closes the queue and joins the writer
        stats
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.tx = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
