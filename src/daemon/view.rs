//! The view of a run for Foxglove: the messages of [`crate::nav::view`] (its topics, their schemas
//! and stamps) written to an MCAP file and/or served live on a WebSocket, the same channels to both
//! (the `foxglove` SDK, one [`foxglove::Context`] per [`View`]). This file is the adapter: the
//! channels, the writer thread, the file, the server; what the messages hold is decided there.
//!
//! **Never blocking for long.** A publishing call checks and encodes its message on the caller's
//! thread (a scan: a copy of its points) and hands it to the view's writer thread through a bounded
//! queue ([`QUEUE_MESSAGES`] messages, [`QUEUE_BYTES`] bytes); the writer thread logs it to the
//! channels — the MCAP writer (compressing its chunks there) and each connected client's outbox.
//! When the queue is full the message is dropped and counted ([`ViewStats::dropped`]); the run goes
//! on. The SDK's WebSocket sink never blocks the logging thread either: each client has a bounded
//! outbox ([`CLIENT_BACKLOG`] messages here) and a client that stops reading loses its oldest
//! messages (the SDK drops them to make room, logging "outbox for client … full"); its control
//! messages (advertisements) have an outbox of their own, and a client that lets that one fill is
//! disconnected.
//!
//! **The file.** The MCAP is written through the crate's one atomic writer ([`AtomicFile`]): under a
//! temporary name beside its place (`.NAME.PID.tmp`), synced and renamed into place once complete
//! (by [`View::finish`], or when the view is dropped): the final name never holds half a file. A run
//! that dies leaves the temporary file, whose data section is readable at least up to its last
//! complete chunk (chunks of 768 KiB, zstd; a linear reader such as `mcap_check.py` or
//! `mcap::MessageStream` with `IgnoreEndMagic` recovers them), without the summary. A write error (a
//! full disk) stops the recording: the error is kept ([`ViewStats::mcap_error`]), nothing more is
//! written after it, the temporary file is left for recovery, the live view goes on, and `finish`
//! reports it.
//!
//! **Latched route.** The SDK has no latched channels; the view answers each client's subscription
//! to `/route` with the latest route, to that client only. The MCAP holds each route once.
//!
//! Poses with a non-finite position or yaw, and fixes with a non-finite latitude or longitude, are
//! skipped by the encoder and counted ([`ViewStats::invalid`]); nothing a message holds makes the
//! view panic.

use std::collections::BTreeMap;
use std::io::{self, Seek, SeekFrom, Write};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{Sender, TrySendError};
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{Context, McapWriteOptions, McapWriterHandle, PartialMetadata, RawChannel};
use nalgebra::Isometry3;

use crate::control::route::{Route, Section};
use crate::msg::{FixQuality, GnssFix, NavPose, Scan, TrackSpeeds};
use crate::nav::view::{Encoder, Level, Message, Topic};
use crate::record::atomic::{AtomicFile, OutputError};
use crate::time::{Stamp, TimeBase};

/// Messages waiting for the writer thread, at most.
pub const QUEUE_MESSAGES: usize = 1024;
/// Bytes waiting for the writer thread, at most (about 70 RS-16 scans).
pub const QUEUE_BYTES: usize = 32 << 20;
/// Each WebSocket client's outbox, in messages (the SDK's default is 1024: with scans of ~0.5 MB,
/// up to half a gigabyte per stalled client).
pub const CLIENT_BACKLOG: usize = 128;
/// How long `finish` waits for the WebSocket server's tasks to end.
const SERVER_STOP_WAIT: Duration = Duration::from_secs(2);

/// Why the view could not start or finish.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: io::Error },
    #[error("{}: {reason}", path.display())]
    Mcap { path: PathBuf, reason: String },
    #[error("the live view on {addr}: {reason}")]
    Serve { addr: SocketAddr, reason: String },
}

/// What the view has done so far.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ViewStats {
    /// Messages logged to the channels, per topic.
    pub published: BTreeMap<&'static str, u64>,
    /// Messages dropped because the writer thread's queue was full, per topic.
    pub dropped: BTreeMap<&'static str, u64>,
    /// Poses and fixes skipped for non-finite values.
    pub invalid: u64,
    /// The error that stopped the MCAP recording, if one did.
    pub mcap_error: Option<String>,
    /// The live view's address, when serving.
    pub serving: Option<SocketAddr>,
}

/// State shared by the caller, the writer thread and the WebSocket listener.
#[derive(Default)]
struct Shared {
    published: [AtomicU64; 9],
    dropped: [AtomicU64; 9],
    queued_bytes: AtomicUsize,
    /// The latest route, encoded, with its log time.
    route: Mutex<Option<(Vec<u8>, u64)>>,
    /// The first write error of the MCAP file.
    mcap_error: Mutex<Option<String>>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The MCAP file's writer: the atomic file, which keeps its first error and writes nothing after it,
/// so that what was written before stays a readable prefix.
struct WatchedFile {
    out: AtomicFile,
    shared: Arc<Shared>,
    failed: bool,
}

impl WatchedFile {
    fn check<T>(&mut self, r: io::Result<T>) -> io::Result<T> {
        if let Err(e) = &r {
            self.failed = true;
            lock(&self.shared.mcap_error).get_or_insert_with(|| e.to_string());
        }
        r
    }

    fn stopped(&self) -> io::Error {
        io::Error::other("the recording stopped at an earlier write error")
    }
}

impl Write for WatchedFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if self.failed {
            return Err(self.stopped());
        }
        let r = self.out.write(buf);
        self.check(r)
    }

    fn flush(&mut self) -> io::Result<()> {
        if self.failed {
            return Err(self.stopped());
        }
        let r = self.out.flush();
        self.check(r)
    }
}

impl Seek for WatchedFile {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        if self.failed {
            return Err(self.stopped());
        }
        let r = self.out.seek(pos);
        self.check(r)
    }
}

struct Recording {
    handle: McapWriterHandle<WatchedFile>,
    /// The temporary file (none when the place is written in place: not a regular file).
    tmp: Option<PathBuf>,
    path: PathBuf,
}

impl Recording {
    fn create(ctx: &Arc<Context>, path: &Path, shared: &Arc<Shared>) -> Result<Recording, ViewError> {
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        if name.is_empty() {
            return Err(ViewError::Io { path: path.to_owned(), source: io::Error::other("not a file name") });
        }
        let mut file = AtomicFile::create(path).map_err(|e| match e {
            OutputError::Io { source, .. } => ViewError::Io { path: path.to_owned(), source },
            other => ViewError::Io { path: path.to_owned(), source: io::Error::other(other.to_string()) },
        })?;
        // whatever ends the run before `finish` (a write error, a failed close) leaves the temporary
        // file for recovery; only a view that did not start removes it
        file.keep_if_dropped();
        let tmp = file.temporary_path().map(Path::to_owned);
        let out = WatchedFile { out: file, shared: shared.clone(), failed: false };
        match ctx.mcap_writer_with_options(McapWriteOptions::default()).create(out) {
            Ok(handle) => Ok(Recording { handle, tmp, path: path.to_owned() }),
            Err(e) => {
                if let Some(tmp) = &tmp {
                    let _ = std::fs::remove_file(tmp);
                }
                Err(ViewError::Mcap { path: path.to_owned(), reason: e.to_string() })
            }
        }
    }

    /// Writes the summary and the footer, syncs, and renames the file into place.
    fn finish(self, shared: &Shared) -> Result<PathBuf, ViewError> {
        let fail = |reason: String| ViewError::Mcap { path: self.path.clone(), reason };
        let closed = self.handle.close();
        if let Some(e) = lock(&shared.mcap_error).clone() {
            return Err(fail(format!(
                "the recording stopped at a write error: {e} (what came before is in {})",
                self.tmp.as_deref().unwrap_or(&self.path).display()
            )));
        }
        let mut file = closed.map_err(|e| fail(e.to_string()))?.out;
        file.sync().map_err(|e| fail(e.to_string()))?;
        file.commit().map_err(|e| match e {
            OutputError::Io { source, .. } => fail(source.to_string()),
            other => fail(other.to_string()),
        })?;
        Ok(self.path)
    }

    /// Drops the recording of a view that did not start, and its temporary file.
    fn discard(self) {
        drop(self.handle);
        if let Some(tmp) = self.tmp {
            let _ = std::fs::remove_file(tmp);
        }
    }
}

/// The live view: the SDK's WebSocket server on a current-thread runtime of its own thread, so that
/// the view starts and stops the same from a plain thread or from inside the daemon's runtime.
struct Server {
    addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<JoinHandle<()>>,
}

/// Answers a subscription to `/route` with the latest route.
struct RouteLatch {
    shared: Arc<Shared>,
    route: Arc<RawChannel>,
}

impl ServerListener for RouteLatch {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        if channel.id() != self.route.id() {
            return;
        }
        let latest = lock(&self.shared.route).clone();
        if let (Some((bytes, log_time)), Some(sink)) = (latest, client.sink_id()) {
            self.route.log_with_meta_to_sink(&bytes, PartialMetadata::with_log_time(log_time), Some(sink));
        }
    }
}

impl Server {
    fn start(ctx: &Arc<Context>, addr: SocketAddr, latch: RouteLatch) -> Result<Server, ViewError> {
        let fail = |reason: String| ViewError::Serve { addr, reason };
        let runtime =
            tokio::runtime::Builder::new_current_thread().enable_all().build().map_err(|e| fail(e.to_string()))?;
        let host = match addr {
            SocketAddr::V4(a) => a.ip().to_string(),
            SocketAddr::V6(a) => format!("[{}]", a.ip()),
        };
        let server = ctx
            .websocket_server()
            .name("orchard-nav")
            .bind(host, addr.port())
            .message_backlog_size(CLIENT_BACKLOG)
            .listener(Arc::new(latch));
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::Builder::new()
            .name("view-ws".into())
            .spawn(move || {
                runtime.block_on(async move {
                    match server.start().await {
                        Err(e) => {
                            let _ = ready_tx.send(Err(e.to_string()));
                        }
                        Ok(handle) => {
                            let _ = ready_tx.send(Ok(handle.port()));
                            // a dropped sender (the view gone) stops the server as well
                            let _ = stop_rx.await;
                            let shutdown = handle.stop();
                            let _ = tokio::time::timeout(SERVER_STOP_WAIT, shutdown.wait()).await;
                        }
                    }
                });
            })
            .map_err(|e| fail(e.to_string()))?;
        match ready_rx.recv_timeout(Duration::from_secs(10)) {
            Ok(Ok(port)) => {
                Ok(Server { addr: SocketAddr::new(addr.ip(), port), stop: Some(stop_tx), thread: Some(thread) })
            }
            Ok(Err(reason)) => {
                let _ = thread.join();
                Err(fail(reason))
            }
            Err(_) => Err(fail("the server did not start".into())),
        }
    }

    fn stop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// The robot's state on Foxglove channels; see the module docs.
pub struct View {
    encoder: Encoder,
    /// Kept so that the channels and sinks stay bound for the view's life.
    _ctx: Arc<Context>,
    shared: Arc<Shared>,
    queue: Option<Sender<Message>>,
    writer: Option<JoinHandle<()>>,
    recording: Option<Recording>,
    server: Option<Server>,
}

impl View {
    /// A view writing an MCAP file to `mcap` and/or serving the live view on `ws` (port 0: any free
    /// port, see [`View::serving`]). With neither, it publishes to nothing (and counts).
    pub fn new(mcap: Option<&Path>, ws: Option<SocketAddr>, time_base: TimeBase) -> Result<View, ViewError> {
        let ctx = Context::new();
        let shared = Arc::new(Shared::default());
        let mut channels = Vec::with_capacity(Topic::ALL.len());
        for topic in Topic::ALL {
            let (schema, encoding) = topic.schema();
            let channel =
                ctx.channel_builder(topic.name()).schema(schema).message_encoding(encoding).build_raw().map_err(
                    |e| ViewError::Mcap { path: mcap.map(Path::to_owned).unwrap_or_default(), reason: e.to_string() },
                )?;
            channels.push(channel);
        }
        let recording = mcap.map(|p| Recording::create(&ctx, p, &shared)).transpose()?;
        let server = match ws {
            Some(addr) => {
                let latch = RouteLatch { shared: shared.clone(), route: channels[Topic::Route.index()].clone() };
                match Server::start(&ctx, addr, latch) {
                    Ok(s) => Some(s),
                    Err(e) => {
                        // leave no file behind a view that did not start
                        if let Some(r) = recording {
                            r.discard();
                        }
                        return Err(e);
                    }
                }
            }
            None => None,
        };
        let (tx, rx) = crossbeam_channel::bounded::<Message>(QUEUE_MESSAGES);
        let writer_shared = shared.clone();
        let writer = std::thread::Builder::new()
            .name("view-writer".into())
            .spawn(move || {
                for item in rx {
                    channels[item.topic.index()]
                        .log_with_meta(&item.bytes, PartialMetadata::with_log_time(item.log_time));
                    writer_shared.queued_bytes.fetch_sub(item.bytes.len(), Ordering::AcqRel);
                    writer_shared.published[item.topic.index()].fetch_add(1, Ordering::Relaxed);
                }
            })
            .map_err(|source| ViewError::Io { path: mcap.map(Path::to_owned).unwrap_or_default(), source })?;
        Ok(View {
            encoder: Encoder::new(time_base),
            _ctx: ctx,
            shared,
            queue: Some(tx),
            writer: Some(writer),
            recording,
            server,
        })
    }

    /// Where the live view listens (the port the system chose for port 0).
    pub fn serving(&self) -> Option<SocketAddr> {
        self.server.as_ref().map(|s| s.addr)
    }

    /// Where the LiDAR sits on the chassis (`[vehicle]`'s `t_base_lidar`): from now on `/tf` also
    /// carries `base_link` → `lidar`, so the scans show in the `odom` frame.
    pub fn set_lidar_mount(&mut self, base_lidar: &Isometry3<f64>) {
        self.encoder.set_lidar_mount(base_lidar);
    }

    /// The localizer's pose: `/pose`, `/tf`, and the driven path (`/path`, every
    /// [`PATH_PERIOD`](crate::nav::view::PATH_PERIOD)).
    pub fn pose(&mut self, p: &NavPose) {
        let out = self.encoder.pose(p);
        self.send(out);
    }

    /// A GNSS epoch: `/gnss` when it has a position, `/gnss/status` always.
    pub fn fix(&mut self, f: &GnssFix) {
        let out = self.encoder.fix(f);
        self.send(out);
    }

    /// A scan, its points as taken, stamped with its last point (where the odometer's pose applies).
    pub fn scan(&mut self, s: &Scan) {
        let out = self.encoder.scan(s);
        self.send(out);
    }

    /// The route in the odometer frame: `points`, and `sections[i]` the section of the stretch that
    /// starts at `points[i]` (empty: all one path). One line per stretch: lanes green, turns orange,
    /// other paths grey. Latched for the live view's late subscribers.
    pub fn route(&mut self, stamp: Stamp, points: &[(f64, f64)], sections: &[Section]) {
        let out = self.encoder.route(stamp, points, sections);
        self.send(out);
    }

    /// [`View::route`] of a [`Route`]: its vertices, each with the section of the segment it starts.
    pub fn route_of(&mut self, stamp: Stamp, route: &Route) {
        let out = self.encoder.route_of(stamp, route);
        self.send(out);
    }

    /// The navigator's mode, where its pose comes from and the latest fix quality, on `/nav`.
    pub fn mode(&mut self, stamp: Stamp, mode: &str, source: &str, fix_quality: FixQuality) {
        let out = self.encoder.mode(stamp, mode, source, fix_quality);
        self.send(out);
    }

    /// The commanded track speeds, on `/nav` (a non-finite speed is written as `null`).
    pub fn command(&mut self, stamp: Stamp, speeds: TrackSpeeds) {
        let out = self.encoder.command(stamp, speeds);
        self.send(out);
    }

    /// A line on `/log`.
    pub fn log(&mut self, stamp: Stamp, level: impl Into<Level>, text: &str) {
        let out = self.encoder.log(stamp, level, text);
        self.send(out);
    }

    /// What the view has done so far.
    pub fn stats(&self) -> ViewStats {
        let count = |a: &[AtomicU64; 9]| {
            Topic::ALL
                .iter()
                .map(|t| (t.name(), a[t.index()].load(Ordering::Relaxed)))
                .filter(|(_, n)| *n > 0)
                .collect::<BTreeMap<_, _>>()
        };
        ViewStats {
            published: count(&self.shared.published),
            dropped: count(&self.shared.dropped),
            invalid: self.encoder.invalid(),
            mcap_error: lock(&self.shared.mcap_error).clone(),
            serving: self.serving(),
        }
    }

    /// Publishes the path once more, waits for the queue to drain, closes the MCAP file (into place)
    /// and stops the live view. Returns the MCAP's path, if one was written.
    pub fn finish(mut self) -> Result<Option<PathBuf>, ViewError> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Result<Option<PathBuf>, ViewError> {
        let end = self.encoder.finish();
        self.send(end);
        drop(self.queue.take());
        if let Some(writer) = self.writer.take() {
            let _ = writer.join();
        }
        let result = self.recording.take().map(|r| r.finish(&self.shared)).transpose();
        if let Some(server) = self.server.as_mut() {
            server.stop();
        }
        self.server = None;
        result
    }

    /// Hands the messages to the writer thread, in order; a route is also latched for late
    /// subscribers.
    fn send(&self, messages: Vec<Message>) {
        for m in messages {
            if m.topic == Topic::Route {
                *lock(&self.shared.route) = Some((m.bytes.clone(), m.log_time));
            }
            self.enqueue(m);
        }
    }

    fn enqueue(&self, m: Message) {
        let Some(queue) = &self.queue else { return };
        let (topic, len) = (m.topic, m.bytes.len());
        let before = self.shared.queued_bytes.fetch_add(len, Ordering::AcqRel);
        let dropped = if before.saturating_add(len) > QUEUE_BYTES && before > 0 {
            true
        } else {
            match queue.try_send(m) {
                Ok(()) => false,
                Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => true,
            }
        };
        if dropped {
            self.shared.queued_bytes.fetch_sub(len, Ordering::AcqRel);
            self.shared.dropped[topic.index()].fetch_add(1, Ordering::Relaxed);
        }
    }
}

impl Drop for View {
    /// A view dropped without [`View::finish`] still closes its file into place and stops serving.
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}
