//! What a run records besides the devices' bytes, and the recorder thread that writes it all.
//!
//! A recording folder of `run --record DIR`:
//!
//! | file | what |
//! |---|---|
//! | `recording.json` | the time base (one UTC anchor) and the streams |
//! | `gnss.raw` | the receiver's bytes, each chunk at its admitted stamp |
//! | `lidar.pcap` | the LiDAR's datagrams (capture time = time base + stamp, nanoseconds) |
//! | `inputs.jsonl` | everything else the core took, in order: quiet time that completed a GNSS epoch, the odometer's poses (which scan, when it came back), the measured track speeds, the control ticks |
//! | `decisions.jsonl` | one [`Decision`](super::core::Decision) per control tick |
//! | `events.jsonl` | the localizer's and the daemon's events |
//!
//! The recorder runs on its own thread behind a bounded queue: a slow or full disk never holds up
//! navigation. What the queue cannot take is dropped and counted; a write error (a full disk)
//! stops the recording with an error event in the log, and navigation goes on.

use serde::{Deserialize, Serialize};
use std::io::{BufWriter, Write};
use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TrySendError, bounded};

use crate::lidar::pcap_writer::{Endpoint, UdpCaptureWriter};
use crate::lidar::pipeline::Datagram;
use crate::record::{MANIFEST, Manifest, RawHeader, RawWriter};
use crate::time::{Stamp, TimeBase};

/// One line of `inputs.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "k", rename_all = "snake_case")]
pub enum Input {
    /// The GNSS port was quiet up to `t_ns` and an epoch completed on it.
    Quiet { t_ns: u64 },
    /// The GNSS port closed at `t_ns` (it is reopened): the decoder flushed what it held.
    GnssEnd { t_ns: u64 },
    /// The odometer's result for the scan ending at `scan_end_ns` came back at `t_ns`; `anchor`
    /// counts the odometer's resets before it (`None`: the scan gave no pose).
    Odom { t_ns: u64, scan_end_ns: u64, anchor: Option<u32> },
    /// The driver measured these track speeds.
    Tracks { t_ns: u64, left_mps: f64, right_mps: f64 },
    /// A control tick.
    Tick { t_ns: u64 },
}

impl Input {
    pub fn t_ns(&self) -> u64 {
        match self {
            Input::Quiet { t_ns }
            | Input::GnssEnd { t_ns }
            | Input::Odom { t_ns, .. }
            | Input::Tracks { t_ns, .. }
            | Input::Tick { t_ns } => *t_ns,
        }
    }
}

/// What the recorder is handed.
#[derive(Debug)]
pub enum Item {
    Gnss(Stamp, Vec<u8>),
    Datagram(Datagram),
    Input(Input),
    Decision(String),
    Event(String),
}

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

/// Files of a recording folder.
pub const GNSS_RAW: &str = "gnss.raw";
pub const LIDAR_PCAP: &str = "lidar.pcap";
pub const INPUTS: &str = "inputs.jsonl";
pub const DECISIONS: &str = "decisions.jsonl";
pub const EVENTS: &str = "events.jsonl";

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

struct Files {
    gnss: Option<RawWriter<Periodic>>,
    lidar: Option<UdpCaptureWriter<Periodic>>,
    inputs: Periodic,
    decisions: Periodic,
    events: Periodic,
    time_base: TimeBase,
    lidar_dst: Ipv4Addr,
}

fn create(dir: &Path, name: &str) -> std::io::Result<Periodic> {
    let path = dir.join(name);
    std::fs::File::create(&path)
        .map(|f| Periodic { inner: BufWriter::with_capacity(256 * 1024, f), last: Instant::now() })
        .map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", path.display())))
}

impl Files {
    fn open(dir: &Path, time_base: TimeBase, source: &str, lidar_dst: Ipv4Addr) -> std::io::Result<Files> {
        std::fs::create_dir_all(dir).map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", dir.display())))?;
        let manifest = Manifest::new(time_base, source, &[("gnss", GNSS_RAW), ("lidar", LIDAR_PCAP)]);
        crate::record::atomic::write_atomic(&dir.join(MANIFEST), manifest.to_json().as_bytes())
            .map_err(|e| std::io::Error::other(e.to_string()))?;
        let mut header = RawHeader::new("gnss");
        header.source = Some(source.to_owned());
        header.start_unix_s = Some(time_base.unix_ns_at_zero as f64 * 1e-9);
        let gnss = RawWriter::new(create(dir, GNSS_RAW)?, &header).map_err(|e| std::io::Error::other(e.to_string()))?;
        let lidar =
            UdpCaptureWriter::new(create(dir, LIDAR_PCAP)?).map_err(|e| std::io::Error::other(e.to_string()))?;
        Ok(Files {
            gnss: Some(gnss),
            lidar: Some(lidar),
            inputs: create(dir, INPUTS)?,
            decisions: create(dir, DECISIONS)?,
            events: create(dir, EVENTS)?,
            time_base,
            lidar_dst,
        })
    }

    fn write(&mut self, item: Item) -> Result<(), String> {
        let line = |w: &mut Periodic, s: &str, name: &str| {
            w.write_all(s.as_bytes()).and_then(|()| w.write_all(b"\n")).map_err(|e| format!("{name}: {e}"))
        };
        match item {
            Item::Gnss(t, bytes) => match &mut self.gnss {
                Some(g) => g.write(t, &bytes).map_err(|e| format!("{GNSS_RAW}: {e}")),
                None => Ok(()),
            },
            Item::Datagram(d) => {
                let src = Endpoint {
                    mac: [0x40, 0x2c, 0x76, 0, 0, 1],
                    addr: d.src.unwrap_or(SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, 0)),
                };
                let dst = Endpoint { mac: [0x02, 0, 0, 0, 0, 1], addr: SocketAddrV4::new(self.lidar_dst, d.dst_port) };
                let at = Duration::from_nanos(self.time_base.unix_ns(d.stamp));
                match &mut self.lidar {
                    Some(l) => l.write(at, &src, &dst, &d.payload).map_err(|e| format!("{LIDAR_PCAP}: {e}")),
                    None => Ok(()),
                }
            }
            Item::Input(i) => line(&mut self.inputs, &serde_json::to_string(&i).unwrap_or_default(), INPUTS),
            Item::Decision(s) => line(&mut self.decisions, &s, DECISIONS),
            Item::Event(s) => line(&mut self.events, &s, EVENTS),
        }
    }

    /// Writes out every buffer (the raw and capture writers are done after this).
    fn finish(&mut self) -> Result<(), String> {
        let f = |w: &mut Periodic, name: &str| w.flush().map_err(|e| format!("{name}: {e}"));
        if let Some(g) = self.gnss.take() {
            f(&mut g.finish().map_err(|e| format!("{GNSS_RAW}: {e}"))?, GNSS_RAW)?;
        }
        if let Some(l) = self.lidar.take() {
            f(&mut l.into_inner(), LIDAR_PCAP)?;
        }
        f(&mut self.inputs, INPUTS)?;
        f(&mut self.decisions, DECISIONS)?;
        f(&mut self.events, EVENTS)
    }
}

fn writer_loop(mut files: Files, rx: Receiver<Item>, stats: Arc<RecorderStats>) {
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
        let files = Files::open(dir, time_base, source, lidar_dst)?;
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
