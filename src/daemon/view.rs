//! The view of a run for Foxglove: the robot's state on Foxglove channels, written to an MCAP file
//! and/or served live on a WebSocket, the same channels to both (the `foxglove` SDK, one
//! [`foxglove::Context`] per [`View`]).
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/pose` | `foxglove.PoseInFrame` | the localizer's pose, frame `odom` |
//! | `/tf` | `foxglove.FrameTransforms` | `odom` → `base_link` (and `base_link` → `lidar` once the mount is set) |
//! | `/path` | `foxglove.PosesInFrame` | the driven path, one pose per [`PATH_SPACING_M`], at most [`PATH_MAX_POSES`] |
//! | `/gnss` | `foxglove.LocationFix` | the fixes with a position, covariance from the receiver's σ |
//! | `/gnss/status` | `orchard.GnssStatus` (JSON) | quality, status, satellites, HDOP, σ, age of corrections |
//! | `/scan` | `foxglove.PointCloud` | the scans as taken, frame `lidar`, `x y z intensity` float32 |
//! | `/route` | `foxglove.SceneUpdate` | the route in `odom`, one line per lane, turn or path stretch |
//! | `/nav` | `orchard.Nav` (JSON) | the navigator's mode, pose source and fix quality; the commanded track speeds |
//! | `/log` | `foxglove.Log` | the daemon's events |
//!
//! **Time.** Every message's log time (and its `timestamp`) is `time_base.unix_ns(stamp)`, the UTC of
//! the stamp it carries on the run's one time base.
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
//! **The file.** The MCAP is written under a temporary name beside its place (`.NAME.PID.tmp`) and
//! renamed into place once complete (by [`View::finish`], or when the view is dropped): the final
//! name never holds half a file. A run that dies leaves the temporary file, whose data section is
//! readable at least up to its last complete chunk (chunks of 768 KiB, zstd; a linear reader such as
//! `mcap_check.py` or `mcap::MessageStream` with `IgnoreEndMagic` recovers them), without the summary.
//! A write error (a full disk) stops the recording: the error is kept ([`ViewStats::mcap_error`]),
//! nothing more is written after it, the live view goes on, and `finish` reports it.
//!
//! **Latched route.** The SDK has no latched channels; the view answers each client's subscription
//! to `/route` with the latest route, to that client only. The MCAP holds each route once.
//!
//! Poses with a non-finite position or yaw, and fixes with a non-finite latitude or longitude, are
//! skipped and counted ([`ViewStats::invalid`]); nothing a message holds makes the view panic.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{Sender, TrySendError};
use foxglove::schemas::{
    Color, FrameTransform, FrameTransforms, LinePrimitive, LocationFix, Log, PackedElementField, Point3, PointCloud,
    Pose, PoseInFrame, PosesInFrame, Quaternion, SceneEntity, SceneUpdate, Timestamp, Vector3, line_primitive,
    location_fix, log, packed_element_field,
};
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{Context, Encode, McapWriteOptions, McapWriterHandle, PartialMetadata, RawChannel, Schema};
use nalgebra::Isometry3;
use serde_json::json;

use crate::control::route::{Route, Section};
use crate::msg::{FixQuality, GnssFix, NavPose, Scan, TrackSpeeds};
use crate::time::{Stamp, TimeBase};

/// Spacing of the driven path's poses (doubled each time the path reaches [`PATH_MAX_POSES`]).
pub const PATH_SPACING_M: f64 = 0.2;
/// Most poses the driven path keeps: when full, every other pose is dropped and the spacing doubles,
/// so the path covers the whole run in bounded memory (the published path ends with the latest pose).
pub const PATH_MAX_POSES: usize = 2000;
/// `/path` is republished at most this often (by the poses' stamps), and once more at the end.
pub const PATH_PERIOD: Duration = Duration::from_secs(2);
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

/// The channels, by index into the view's channel table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Topic {
    Pose,
    Tf,
    Path,
    Gnss,
    GnssStatus,
    Scan,
    Route,
    Nav,
    Log,
}

impl Topic {
    pub const ALL: [Topic; 9] = [
        Topic::Pose,
        Topic::Tf,
        Topic::Path,
        Topic::Gnss,
        Topic::GnssStatus,
        Topic::Scan,
        Topic::Route,
        Topic::Nav,
        Topic::Log,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Topic::Pose => "/pose",
            Topic::Tf => "/tf",
            Topic::Path => "/path",
            Topic::Gnss => "/gnss",
            Topic::GnssStatus => "/gnss/status",
            Topic::Scan => "/scan",
            Topic::Route => "/route",
            Topic::Nav => "/nav",
            Topic::Log => "/log",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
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
    invalid: AtomicU64,
    queued_bytes: AtomicUsize,
    /// The latest route, encoded, with its log time.
    route: Mutex<Option<(Vec<u8>, u64)>>,
    /// The first write error of the MCAP file.
    mcap_error: Mutex<Option<String>>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// One message on its way to the writer thread.
struct Item {
    topic: Topic,
    bytes: Vec<u8>,
    log_time: u64,
}

/// The MCAP file's writer: a buffered file that keeps its first error and writes nothing after it,
/// so that what was written before stays a readable prefix.
struct WatchedFile {
    out: BufWriter<File>,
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
    tmp: PathBuf,
    path: PathBuf,
}

impl Recording {
    fn create(ctx: &Arc<Context>, path: &Path, shared: &Arc<Shared>) -> Result<Recording, ViewError> {
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        if name.is_empty() {
            return Err(ViewError::Io { path: path.to_owned(), source: io::Error::other("not a file name") });
        }
        let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
        let file = File::create(&tmp).map_err(|source| ViewError::Io { path: path.to_owned(), source })?;
        let out = WatchedFile { out: BufWriter::with_capacity(1 << 20, file), shared: shared.clone(), failed: false };
        match ctx.mcap_writer_with_options(McapWriteOptions::default()).create(out) {
            Ok(handle) => Ok(Recording { handle, tmp, path: path.to_owned() }),
            Err(e) => {
                let _ = std::fs::remove_file(&tmp);
                Err(ViewError::Mcap { path: path.to_owned(), reason: e.to_string() })
            }
        }
    }

    /// Writes the summary and the footer, flushes, and renames the file into place.
    fn finish(self, shared: &Shared) -> Result<PathBuf, ViewError> {
        let fail = |reason: String| ViewError::Mcap { path: self.path.clone(), reason };
        let closed = self.handle.close();
        if let Some(e) = lock(&shared.mcap_error).clone() {
            return Err(fail(format!(
                "the recording stopped at a write error: {e} (what came before is in {})",
                self.tmp.display()
            )));
        }
        let watched = closed.map_err(|e| fail(e.to_string()))?;
        let file = watched.out.into_inner().map_err(|e| fail(e.into_error().to_string()))?;
        file.sync_all().map_err(|e| fail(e.to_string()))?;
        std::fs::rename(&self.tmp, &self.path).map_err(|e| fail(e.to_string()))?;
        Ok(self.path)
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

/// The driven path: one pose per `spacing_m`, at most `max` of them (when full, every other pose
/// goes and the spacing doubles).
#[derive(Debug, Clone)]
struct Trail {
    poses: Vec<Pose>,
    spacing_m: f64,
    max: usize,
    changed: bool,
    published_at: Option<Stamp>,
    /// The stamp of the latest pose pushed.
    latest: Stamp,
    /// The latest pose pushed, which ends the published path even when closer than the spacing.
    last_pose: Option<Pose>,
}

impl Trail {
    fn new(spacing_m: f64, max: usize) -> Trail {
        Trail {
            poses: Vec::new(),
            spacing_m,
            max: max.max(2),
            changed: false,
            published_at: None,
            latest: Stamp::ZERO,
            last_pose: None,
        }
    }

    fn push(&mut self, stamp: Stamp, pose: Pose) {
        self.latest = self.latest.max(stamp);
        self.last_pose = Some(pose);
        self.changed = true;
        let far = match (self.poses.last().and_then(|p| p.position.as_ref()), pose.position.as_ref()) {
            (Some(a), Some(b)) => (a.x - b.x).hypot(a.y - b.y) >= self.spacing_m,
            _ => true,
        };
        if !far {
            return;
        }
        self.poses.push(pose);
        if self.poses.len() > self.max {
            let last = self.poses.len() - 1;
            let mut i = 0;
            self.poses.retain(|_| {
                let keep = i % 2 == 0 || i == last;
                i += 1;
                keep
            });
            self.spacing_m *= 2.0;
        }
    }

    /// The kept poses, ended by the latest one.
    fn path(&self) -> Vec<Pose> {
        let mut poses = self.poses.clone();
        if let Some(last) = self.last_pose
            && poses.last() != Some(&last)
        {
            poses.push(last);
        }
        poses
    }

    /// Whether to republish at `stamp`.
    fn due(&self, stamp: Stamp) -> bool {
        self.changed && self.published_at.is_none_or(|t| stamp.saturating_since(t) >= PATH_PERIOD || stamp < t)
    }
}

/// The log level of a `/log` line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    Debug,
    Info,
    Warning,
    Error,
    Fatal,
}

impl From<tracing::Level> for Level {
    fn from(l: tracing::Level) -> Level {
        match l {
            tracing::Level::ERROR => Level::Error,
            tracing::Level::WARN => Level::Warning,
            tracing::Level::INFO => Level::Info,
            _ => Level::Debug,
        }
    }
}

const NAV_SCHEMA: &str = r#"{
  "title": "orchard.Nav",
  "type": "object",
  "properties": {
    "kind": { "type": "string", "enum": ["mode", "command"] },
    "mode": { "type": "string" },
    "source": { "type": "string" },
    "fix_quality": { "type": "string" },
    "left_mps": { "type": ["number", "null"] },
    "right_mps": { "type": ["number", "null"] }
  },
  "required": ["kind"]
}"#;

const GNSS_STATUS_SCHEMA: &str = r#"{
  "title": "orchard.GnssStatus",
  "type": "object",
  "properties": {
    "quality": { "type": "string" },
    "status": { "type": "integer" },
    "satellites": { "type": ["integer", "null"] },
    "hdop": { "type": ["number", "null"] },
    "horizontal_sigma_m": { "type": ["number", "null"] },
    "diff_age_s": { "type": ["number", "null"] },
    "heading_true_deg": { "type": ["number", "null"] },
    "heading_valid": { "type": "boolean" },
    "ins_status": { "type": ["string", "null"] },
    "has_position": { "type": "boolean" }
  },
  "required": ["quality", "status"]
}"#;

/// The robot's state on Foxglove channels; see the module docs.
pub struct View {
    time_base: TimeBase,
    /// Kept so that the channels and sinks stay bound for the view's life.
    _ctx: Arc<Context>,
    shared: Arc<Shared>,
    queue: Option<Sender<Item>>,
    writer: Option<JoinHandle<()>>,
    recording: Option<Recording>,
    server: Option<Server>,
    trail: Trail,
    lidar_mount: Option<FrameTransform>,
}

impl View {
    /// A view writing an MCAP file to `mcap` and/or serving the live view on `ws` (port 0: any free
    /// port, see [`View::serving`]). With neither, it publishes to nothing (and counts).
    pub fn new(mcap: Option<&Path>, ws: Option<SocketAddr>, time_base: TimeBase) -> Result<View, ViewError> {
        let ctx = Context::new();
        let shared = Arc::new(Shared::default());
        let mut channels = Vec::with_capacity(Topic::ALL.len());
        for topic in Topic::ALL {
            let (schema, encoding) = match topic {
                Topic::Pose => schema_of::<PoseInFrame>(),
                Topic::Tf => schema_of::<FrameTransforms>(),
                Topic::Path => schema_of::<PosesInFrame>(),
                Topic::Gnss => schema_of::<LocationFix>(),
                Topic::GnssStatus => json_schema("orchard.GnssStatus", GNSS_STATUS_SCHEMA),
                Topic::Scan => schema_of::<PointCloud>(),
                Topic::Route => schema_of::<SceneUpdate>(),
                Topic::Nav => json_schema("orchard.Nav", NAV_SCHEMA),
                Topic::Log => schema_of::<Log>(),
            };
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
                        if let Some(r) = recording {
                            // leave no file behind a view that did not start
                            let tmp = r.tmp.clone();
                            drop(r.handle);
                            let _ = std::fs::remove_file(tmp);
                        }
                        return Err(e);
                    }
                }
            }
            None => None,
        };
        let (tx, rx) = crossbeam_channel::bounded::<Item>(QUEUE_MESSAGES);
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
            time_base,
            _ctx: ctx,
            shared,
            queue: Some(tx),
            writer: Some(writer),
            recording,
            server,
            trail: Trail::new(PATH_SPACING_M, PATH_MAX_POSES),
            lidar_mount: None,
        })
    }

    /// Where the live view listens (the port the system chose for port 0).
    pub fn serving(&self) -> Option<SocketAddr> {
        self.server.as_ref().map(|s| s.addr)
    }

    /// Where the LiDAR sits on the chassis (`[vehicle]`'s `t_base_lidar`): from now on `/tf` also
    /// carries `base_link` → `lidar`, so the scans show in the `odom` frame.
    pub fn set_lidar_mount(&mut self, base_lidar: &Isometry3<f64>) {
        let t = base_lidar.translation.vector;
        let q = base_lidar.rotation;
        let finite = t.iter().chain(q.coords.iter()).all(|v| v.is_finite());
        if !finite {
            self.shared.invalid.fetch_add(1, Ordering::Relaxed);
            return;
        }
        self.lidar_mount = Some(FrameTransform {
            timestamp: None,
            parent_frame_id: "base_link".into(),
            child_frame_id: "lidar".into(),
            translation: Some(Vector3 { x: t.x, y: t.y, z: t.z }),
            rotation: Some(Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }),
        });
    }

    /// The localizer's pose: `/pose`, `/tf`, and the driven path (`/path`, every [`PATH_PERIOD`]).
    pub fn pose(&mut self, p: &NavPose) {
        if ![p.x_m, p.y_m, p.z_m, p.yaw_rad].iter().all(|v| v.is_finite()) {
            self.shared.invalid.fetch_add(1, Ordering::Relaxed);
            return;
        }
        let unix = self.time_base.unix_ns(p.stamp);
        let timestamp = Some(timestamp(unix));
        let pose = Pose {
            position: Some(Vector3 { x: p.x_m, y: p.y_m, z: p.z_m }),
            orientation: Some(yaw_quaternion(p.yaw_rad)),
        };
        self.send(Topic::Pose, &PoseInFrame { timestamp, frame_id: "odom".into(), pose: Some(pose) }, unix);
        let mut transforms = vec![FrameTransform {
            timestamp,
            parent_frame_id: "odom".into(),
            child_frame_id: "base_link".into(),
            translation: pose.position,
            rotation: pose.orientation,
        }];
        if let Some(mount) = &self.lidar_mount {
            transforms.push(FrameTransform { timestamp, ..mount.clone() });
        }
        self.send(Topic::Tf, &FrameTransforms { transforms }, unix);
        self.trail.push(p.stamp, pose);
        if self.trail.due(p.stamp) {
            self.publish_path(p.stamp);
        }
    }

    fn publish_path(&mut self, stamp: Stamp) {
        let unix = self.time_base.unix_ns(stamp);
        let msg = PosesInFrame { timestamp: Some(timestamp(unix)), frame_id: "odom".into(), poses: self.trail.path() };
        self.send(Topic::Path, &msg, unix);
        self.trail.changed = false;
        self.trail.published_at = Some(stamp);
    }

    /// A GNSS epoch: `/gnss` when it has a position, `/gnss/status` always.
    pub fn fix(&mut self, f: &GnssFix) {
        let unix = self.time_base.unix_ns(f.stamp);
        let status = json!({
            "quality": f.quality.as_str(),
            "status": f.status,
            "satellites": f.satellites,
            "hdop": f.hdop,
            "horizontal_sigma_m": f.horizontal_sigma_m,
            "diff_age_s": f.diff_age_s,
            "heading_true_deg": f.heading_true_deg,
            "heading_valid": f.heading_valid,
            "ins_status": f.ins_status,
            "has_position": f.position.is_some(),
        });
        self.send_json(Topic::GnssStatus, &status, unix);
        let Some(position) = f.position else { return };
        if !(position.lat_deg.is_finite() && position.lon_deg.is_finite()) {
            self.shared.invalid.fetch_add(1, Ordering::Relaxed);
            return;
        }
        let (position_covariance, covariance_type) = match f.horizontal_sigma_m.filter(|s| s.is_finite() && *s >= 0.0) {
            // the receiver's σ is √(σ_lat² + σ_lon²): half of its square on each axis; the height's
            // error taken as twice the horizontal one's per axis (receivers give it apart, or not)
            Some(h) => {
                let axis = 0.5 * h * h;
                (
                    vec![axis, 0.0, 0.0, 0.0, axis, 0.0, 0.0, 0.0, 4.0 * axis],
                    location_fix::PositionCovarianceType::Approximated,
                )
            }
            None => (vec![0.0; 9], location_fix::PositionCovarianceType::Unknown),
        };
        let msg = LocationFix {
            timestamp: Some(timestamp(unix)),
            frame_id: "gnss".into(),
            latitude: position.lat_deg,
            longitude: position.lon_deg,
            // ROS's convention for no altitude
            altitude: f.height_m.unwrap_or(f64::NAN),
            position_covariance,
            position_covariance_type: covariance_type as i32,
            color: Some(quality_color(f.quality)),
        };
        self.send(Topic::Gnss, &msg, unix);
    }

    /// A scan, its points as taken, stamped with its last point (where the odometer's pose applies).
    pub fn scan(&mut self, s: &Scan) {
        let unix = self.time_base.unix_ns(s.end);
        let mut data = Vec::with_capacity(s.points.len() * 16);
        for p in &s.points {
            for v in [p.xyz_m[0], p.xyz_m[1], p.xyz_m[2], f32::from(p.intensity)] {
                data.extend_from_slice(&v.to_le_bytes());
            }
        }
        let field = |name: &str, offset: u32| PackedElementField {
            name: name.into(),
            offset,
            r#type: packed_element_field::NumericType::Float32 as i32,
        };
        let msg = PointCloud {
            timestamp: Some(timestamp(unix)),
            frame_id: "lidar".into(),
            pose: Some(Pose {
                position: Some(Vector3 { x: 0.0, y: 0.0, z: 0.0 }),
                orientation: Some(yaw_quaternion(0.0)),
            }),
            point_stride: 16,
            fields: vec![field("x", 0), field("y", 4), field("z", 8), field("intensity", 12)],
            data: data.into(),
        };
        self.send(Topic::Scan, &msg, unix);
    }

    /// The route in the odometer frame: `points`, and `sections[i]` the section of the stretch that
    /// starts at `points[i]` (empty: all one path). One line per stretch: lanes green, turns orange,
    /// other paths grey. Latched for the live view's late subscribers.
    pub fn route(&mut self, stamp: Stamp, points: &[(f64, f64)], sections: &[Section]) {
        let unix = self.time_base.unix_ns(stamp);
        let mut lines: Vec<LinePrimitive> = Vec::new();
        let mut current: Option<Section> = None;
        for (i, &(x, y)) in points.iter().enumerate() {
            if !(x.is_finite() && y.is_finite()) {
                self.shared.invalid.fetch_add(1, Ordering::Relaxed);
                current = None;
                continue;
            }
            let section = sections.get(i).copied().unwrap_or_default();
            let p = Point3 { x, y, z: 0.0 };
            match (current, lines.last_mut()) {
                (Some(c), Some(line)) if c == section => line.points.push(p),
                (joined, last) => {
                    // a new stretch starts where the last one ended (unless a bad point broke it)
                    let end = joined.and(last.and_then(|l| l.points.last().copied()));
                    let start: Vec<Point3> = end.into_iter().chain([p]).collect();
                    lines.push(LinePrimitive {
                        r#type: line_primitive::Type::LineStrip as i32,
                        pose: None,
                        thickness: 0.15,
                        scale_invariant: false,
                        points: start,
                        color: Some(section_color(section)),
                        colors: Vec::new(),
                        indices: Vec::new(),
                    });
                    current = Some(section);
                }
            }
        }
        let msg = SceneUpdate {
            deletions: Vec::new(),
            entities: vec![SceneEntity {
                timestamp: Some(timestamp(unix)),
                frame_id: "odom".into(),
                id: "route".into(),
                lifetime: None,
                frame_locked: false,
                lines,
                ..SceneEntity::default()
            }],
        };
        if let Some(bytes) = encode(&msg) {
            *lock(&self.shared.route) = Some((bytes.clone(), unix));
            self.enqueue(Topic::Route, bytes, unix);
        }
    }

    /// [`View::route`] of a [`Route`]: its vertices, each with the section of the segment it starts.
    pub fn route_of(&mut self, stamp: Stamp, route: &Route) {
        let points: Vec<(f64, f64)> = route.vertices().iter().map(|p| (p.x, p.y)).collect();
        let sections: Vec<Section> =
            (0..points.len()).map(|i| route.section(i.min(route.segments().saturating_sub(1)))).collect();
        self.route(stamp, &points, &sections);
    }

    /// The navigator's mode, where its pose comes from and the latest fix quality, on `/nav`.
    pub fn mode(&mut self, stamp: Stamp, mode: &str, source: &str, fix_quality: FixQuality) {
        let unix = self.time_base.unix_ns(stamp);
        let msg = json!({"kind": "mode", "mode": mode, "source": source, "fix_quality": fix_quality.as_str()});
        self.send_json(Topic::Nav, &msg, unix);
    }

    /// The commanded track speeds, on `/nav` (a non-finite speed is written as `null`).
    pub fn command(&mut self, stamp: Stamp, speeds: TrackSpeeds) {
        let unix = self.time_base.unix_ns(stamp);
        let msg = json!({"kind": "command", "left_mps": speeds.left_mps, "right_mps": speeds.right_mps});
        self.send_json(Topic::Nav, &msg, unix);
    }

    /// A line on `/log`.
    pub fn log(&mut self, stamp: Stamp, level: impl Into<Level>, text: &str) {
        let unix = self.time_base.unix_ns(stamp);
        let level = match level.into() {
            Level::Debug => log::Level::Debug,
            Level::Info => log::Level::Info,
            Level::Warning => log::Level::Warning,
            Level::Error => log::Level::Error,
            Level::Fatal => log::Level::Fatal,
        };
        let msg = Log {
            timestamp: Some(timestamp(unix)),
            level: level as i32,
            message: text.to_owned(),
            name: "orchard-nav".into(),
            file: String::new(),
            line: 0,
        };
        self.send(Topic::Log, &msg, unix);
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
            invalid: self.shared.invalid.load(Ordering::Relaxed),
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
        if self.trail.changed {
            self.publish_path(self.trail.latest);
        }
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

    fn send<T: Encode>(&self, topic: Topic, msg: &T, log_time: u64) {
        if let Some(bytes) = encode(msg) {
            self.enqueue(topic, bytes, log_time);
        }
    }

    fn send_json(&self, topic: Topic, msg: &serde_json::Value, log_time: u64) {
        if let Ok(bytes) = serde_json::to_vec(msg) {
            self.enqueue(topic, bytes, log_time);
        }
    }

    fn enqueue(&self, topic: Topic, bytes: Vec<u8>, log_time: u64) {
        let Some(queue) = &self.queue else { return };
        let len = bytes.len();
        let before = self.shared.queued_bytes.fetch_add(len, Ordering::AcqRel);
        let dropped = if before.saturating_add(len) > QUEUE_BYTES && before > 0 {
            true
        } else {
            match queue.try_send(Item { topic, bytes, log_time }) {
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

fn schema_of<T: Encode>() -> (Option<Schema>, String) {
    (T::get_schema(), T::get_message_encoding())
}

fn json_schema(name: &str, schema: &'static str) -> (Option<Schema>, String) {
    (Some(Schema::new(name, "jsonschema", schema.as_bytes())), "json".into())
}

fn encode<T: Encode>(msg: &T) -> Option<Vec<u8>> {
    let mut buf = Vec::with_capacity(msg.encoded_len().unwrap_or(256));
    msg.encode(&mut buf).ok()?;
    Some(buf)
}

/// UTC nanoseconds as a Foxglove timestamp (saturating past 2106, where its seconds end).
fn timestamp(unix_ns: u64) -> Timestamp {
    let sec = unix_ns / 1_000_000_000;
    let nsec = (unix_ns % 1_000_000_000) as u32;
    u32::try_from(sec).ok().and_then(|s| Timestamp::new_checked(s, nsec)).unwrap_or(Timestamp::MAX)
}

/// A rotation by `yaw` about z.
fn yaw_quaternion(yaw: f64) -> Quaternion {
    let half = 0.5 * yaw;
    Quaternion { x: 0.0, y: 0.0, z: half.sin(), w: half.cos() }
}

fn rgb(r: f64, g: f64, b: f64) -> Color {
    Color { r, g, b, a: 1.0 }
}

fn quality_color(q: FixQuality) -> Color {
    match q {
        FixQuality::RtkFixed => rgb(0.1, 0.8, 0.2),
        FixQuality::RtkFloat => rgb(0.95, 0.75, 0.1),
        FixQuality::Dgps | FixQuality::Sbas | FixQuality::Ppp => rgb(0.95, 0.5, 0.1),
        _ => rgb(0.9, 0.15, 0.15),
    }
}

fn section_color(s: Section) -> Color {
    match s {
        Section::Lane(_) => rgb(0.2, 0.8, 0.3),
        Section::Turn(_) => rgb(1.0, 0.6, 0.1),
        Section::Path => rgb(0.7, 0.7, 0.7),
    }
}
