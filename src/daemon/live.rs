//! `orchard-nav run`: the process that drives the robot.
//!
//! ```text
//!  thread "gnss"      serial port ─ SerialSource ─ Chunk ──────────────┐ (bounded queue)
//!  task  (runtime)    UDP sockets (socket2, SO_RCVBUF) ─ Datagram ─────┤
//!  thread "odometry"  ◄─ latest scan ─ Odometer ─ pose ─ bridge ───────┤ (bounded queue)
//!  thread "motor"     driver turns; measured track speeds ─────────────┤ (bounded queue)
//!                                                                      ▼
//!  the runtime's one loop: NavCore (decoder, scan pipeline, navigator) ─ 4 Hz tick ─► command slot ─► thread "motor"
//!                          recorder queue ─► thread "recorder"; service notifications; signals
//! ```
//!
//! One tokio runtime (current thread) owns the loop: the LiDAR sockets on its reactor, the 4 Hz
//! `interval` (a missed tick is skipped and counted, never bunched), the queues from the threads and
//! the signals. What blocks runs on its own std thread: the serial port's reads (a blocking driver
//! call with a short timeout), GICP (tens of ms of CPU per scan), the motor driver's request/answer
//! turns (blocking serial or CAN I/O with a reply timeout) and the recorder's file writes. Nothing on
//! the path from a packet to a motor command takes a lock: bounded queues (`tokio::sync::mpsc`,
//! `crossbeam_channel`), the odometer's latest-value slot and the command slot (a sequence lock).
//!
//! Safety. The motor thread executes `DriveMachine`, which zeroes a command older than
//! `[motor.safety] command_timeout_ms` by itself: if this loop stalls or dies, the tracks stop. If
//! the motor thread itself blocks or dies, this loop sees its heartbeat stop and ends the process
//! with an error; the driver's own communication watchdog (KEYA: 1 s) then stops the tracks —
//! the last line of defence, outside any thread of ours. The navigator refuses a lost, uncertain or
//! stale pose (zero speeds); off the route it stops; on SIGTERM/SIGINT the motor thread sends zero
//! and disable and waits for the driver's answer (`shutdown_timeout_ms`), and `Drop` of the driver
//! sends them unanswered.

use std::net::{Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use nalgebra::Isometry3;
use serde::Serialize;
use tokio::sync::mpsc;

use super::heap::{self, HeapStats};
use super::journal::{Input, Item, Recorder};
use super::latency::Millis;
use super::notify::Notifier;
use super::slot::{CommandSlot, Heartbeat};
use super::view::View;
use crate::config::Config;
use crate::control::waypoints::GeoRoute;
use crate::gnss::reader::{ReaderStats, SerialOpener, SerialSource};
use crate::gnss::source::{ByteSource, Chunk};
use crate::lidar::pipeline::Datagram;
use crate::lidar::receiver::LidarReceiver;
use crate::msg::{DrivePhase, MotorStatus, TrackSpeeds};
use crate::nav::NavMode;
use crate::nav::core::{NavCore, Schedule};
use crate::nav::supervisor::{End, Supervisor, TickFacts};
use crate::odometry::odometer::Odometer;
use crate::odometry::worker::{OdometerOutput, OdometerWorker};
use crate::time::{Clock, Stamp, SystemClock, TimeBase};

/// The MCAP file in a recording folder.
pub const MCAP_FILE: &str = "run.mcap";
/// One scan in this many goes to the view (2 Hz of a 10 Hz LiDAR: what a person watches, at a fifth
/// of the encoding cost).
const VIEW_SCAN_EVERY: u64 = 5;
/// The allocator's counters read (and logged at debug level) this often.
const HEAP_EVERY: Duration = Duration::from_secs(60);

/// How to run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub config: Config,
    pub route: GeoRoute,
    pub route_name: String,
    pub record: Option<PathBuf>,
    pub foxglove: Option<SocketAddr>,
    /// Stop after this long (tests, a bounded trial).
    pub max_duration: Option<Duration>,
    /// End the process once the route is done (exit 0 on arrival, an error off the route) instead
    /// of holding still until stopped.
    pub exit_at_end: bool,
}

/// Why the run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    Signal,
    Duration,
    Arrived,
    /// A device or a thread failed (the error says which).
    Failed,
}

/// What the run did.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    pub reason: EndReason,
    pub seconds: f64,
    pub ticks: u64,
    pub missed_ticks: u64,
    /// Control-tick lateness, p50 and p99 over the whole run (ms, to 0.1 ms).
    pub tick_late_ms: [f64; 2],
    pub fixes: u64,
    /// Times the GNSS port was opened again after it had failed or been unplugged.
    pub gnss_reconnects: u64,
    pub scans: u64,
    pub odometer_poses: u64,
    /// Scans the odometer did not take (a newer one replaced them in its slot).
    pub scans_skipped: u64,
    /// Scan end → its pose back in the loop, p50 and p99 over the whole run (ms, to 0.1 ms).
    pub scan_to_pose_ms: [f64; 2],
    /// Datagrams from a sender other than `[lidar] source_address`, dropped.
    pub foreign_datagrams: u64,
    /// Datagrams of the wrong size, dropped.
    pub malformed_datagrams: u64,
    pub recorder_drops: u64,
    pub recording_failed: bool,
    pub mode: NavMode,
    pub motor: Option<MotorStatus>,
    /// The allocator's counters at the end (glibc only).
    pub heap: Option<HeapStats>,
}

/// A run that could not start or had to end.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{0}")]
    Setup(String),
    #[error("cannot start: {0}")]
    Io(#[from] std::io::Error),
    #[error("the motor driver: {0}")]
    Motor(String),
    #[error("off the route: stopped")]
    OffRoute,
    #[error("{0}")]
    Failed(String),
}

/// The motor thread's state, shared without a lock.
#[derive(Debug, Default)]
struct MotorShared {
    phase: AtomicU8,
}

const PHASES: [DrivePhase; 6] = [
    DrivePhase::Enabling,
    DrivePhase::Running,
    DrivePhase::Faulted,
    DrivePhase::CommLost,
    DrivePhase::Stopping,
    DrivePhase::Stopped,
];

fn phase_code(p: DrivePhase) -> u8 {
    PHASES.iter().position(|q| *q == p).map_or(0, |i| i as u8 + 1)
}

/// The phase a code stands for; 0 (nothing stored yet) is `Enabling`.
fn phase_of(code: u8) -> DrivePhase {
    PHASES.get(usize::from(code).saturating_sub(1)).copied().unwrap_or(DrivePhase::Enabling)
}

/// Runs until a signal, the duration, or (with `exit_at_end`) the end of the route.
pub fn run(options: RunOptions) -> Result<RunSummary, RunError> {
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    runtime.block_on(run_loop(options))
}

struct Threads {
    stop: Arc<AtomicBool>,
    gnss: Option<JoinHandle<()>>,
    bridge: Option<JoinHandle<()>>,
    motor: Option<JoinHandle<MotorStatus>>,
}

impl Threads {
    /// Stops the motor first (zero, disable, the driver's answer), then the rest. A motor thread that
    /// does not end within its shutdown time plus a margin is left behind: the process ends anyway
    /// and the driver's own watchdog stops the tracks.
    fn stop(&mut self, shutdown_timeout: Duration) -> Option<MotorStatus> {
        self.stop.store(true, Ordering::Release);
        let mut status = None;
        if let Some(m) = self.motor.take() {
            let until = std::time::Instant::now() + shutdown_timeout + Duration::from_millis(300);
            while !m.is_finished() && std::time::Instant::now() < until {
                std::thread::sleep(Duration::from_millis(2));
            }
            if m.is_finished() {
                status = m.join().ok();
            } else {
                tracing::error!("the motor thread did not end; leaving the stop to the driver's watchdog");
            }
        }
        for t in [self.gnss.take(), self.bridge.take()].into_iter().flatten() {
            let until = std::time::Instant::now() + Duration::from_secs(2);
            while !t.is_finished() && std::time::Instant::now() < until {
                std::thread::sleep(Duration::from_millis(5));
            }
            if t.is_finished() {
                let _ = t.join();
            }
        }
        status
    }
}

async fn run_loop(options: RunOptions) -> Result<RunSummary, RunError> {
    let RunOptions { config, route, route_name, record, foxglove, max_duration, exit_at_end } = options;
    let clock: Arc<SystemClock> = Arc::new(SystemClock::new());
    let started = clock.now();
    let time_base = TimeBase::live(started);
    let mut core =
        NavCore::new(&config, route, &route_name, Some(time_base), Schedule::Live).map_err(RunError::Setup)?;
    let notifier = Notifier::from_env();
    let period = Duration::from_millis(config.control.period_ms);

    // LiDAR sockets first: a port in use is a setup error before anything moves
    let receiver = LidarReceiver::bind(&config.lidar).map_err(|e| {
        RunError::Setup(format!(
            "cannot bind the LiDAR ports {}:{} and {}: {e}",
            config.lidar.bind_address, config.lidar.msop_port, config.lidar.difop_port
        ))
    })?;
    let (msop, difop, packet_len) = receiver.into_sockets();
    let to_tokio = |s: std::net::UdpSocket| -> std::io::Result<tokio::net::UdpSocket> {
        s.set_nonblocking(true)?;
        tokio::net::UdpSocket::from_std(s)
    };
    let msop = to_tokio(msop)?;
    let difop = difop.map(to_tokio).transpose()?;
    let lidar_source = config.lidar.source();

    let recorder = match &record {
        Some(dir) => {
            let bind = if config.lidar.bind_address.is_unspecified() {
                Ipv4Addr::LOCALHOST
            } else {
                config.lidar.bind_address
            };
            Some(
                Recorder::start(dir, time_base, "orchard-nav run", bind)
                    .map_err(|e| RunError::Setup(format!("cannot record into {}: {e}", dir.display())))?,
            )
        }
        None => None,
    };

    // the view: an MCAP file beside the recording, and/or the live WebSocket view
    let mcap = record.as_ref().map(|d| d.join(MCAP_FILE));
    let mut view = if mcap.is_some() || foxglove.is_some() {
        let mut v = View::new(mcap.as_deref(), foxglove, time_base).map_err(|e| RunError::Setup(e.to_string()))?;
        v.set_lidar_mount(&config.vehicle.t_base_lidar());
        if let Some(addr) = v.serving() {
            tracing::info!("live view (Foxglove WebSocket) on ws://{addr}");
        }
        Some(v)
    } else {
        None
    };
    let mut route_shown = false;
    let mut scans_seen: u64 = 0;

    let stop = Arc::new(AtomicBool::new(false));
    let mut threads = Threads { stop: stop.clone(), gnss: None, bridge: None, motor: None };

    // the motor driver, on its own thread
    let drive_clock: Arc<dyn Clock> = clock.clone();
    let mut drive =
        crate::motor::driver::open(&config.motor, drive_clock).map_err(|e| RunError::Motor(e.to_string()))?;
    let slot = Arc::new(CommandSlot::default());
    let motor_beat = Arc::new(Heartbeat::default());
    let motor_shared = Arc::new(MotorShared::default());
    let (tracks_tx, mut tracks_rx) = mpsc::channel::<(Stamp, TrackSpeeds)>(64);
    {
        let (slot, beat, shared, stop, clock) =
            (slot.clone(), motor_beat.clone(), motor_shared.clone(), stop.clone(), clock.clone());
        threads.motor = Some(std::thread::Builder::new().name("motor".into()).spawn(move || {
            let mut last_seq = 0;
            let mut last_answers = 0;
            while !stop.load(Ordering::Acquire) {
                if let Some((seq, speeds, stamp)) = slot.get()
                    && seq != last_seq
                {
                    last_seq = seq;
                    drive.set_command(speeds, stamp);
                }
                drive.turn(Duration::from_millis(5));
                let now = clock.now();
                beat.beat(now);
                let status = drive.status();
                shared.phase.store(phase_code(status.phase), Ordering::Release);
                let answers = status.counters.replies + status.counters.heartbeats;
                if answers != last_answers
                    && let [Some(l), Some(r)] = status.telemetry.track_mps
                {
                    last_answers = answers;
                    let _ = tracks_tx.try_send((now, TrackSpeeds { left_mps: l, right_mps: r }));
                }
            }
            let status = drive.shutdown();
            shared.phase.store(phase_code(status.phase), Ordering::Release);
            status
        })?);
    }

    // the GNSS receiver, on its own thread (blocking reads with a short timeout)
    let (gnss_tx, mut gnss_rx) = mpsc::channel::<Chunk>(1024);
    let gnss_stats = Arc::new(ReaderStats::default());
    {
        let (gconfig, stop, clock, stats) = (config.gnss.clone(), stop.clone(), clock.clone(), gnss_stats.clone());
        threads.gnss = Some(std::thread::Builder::new().name("gnss".into()).spawn(move || {
            let mut source = SerialSource::new(
                SerialOpener::from_config(&gconfig),
                &gconfig,
                clock.as_ref(),
                stop.as_ref(),
                stats.as_ref(),
            );
            while !stop.load(Ordering::Acquire) {
                match source.next_chunk() {
                    Ok(chunk) => {
                        if gnss_tx.blocking_send(chunk).is_err() {
                            break;
                        }
                    }
                    Err(e) => tracing::warn!("GNSS receiver: {e}"),
                }
            }
        })?);
    }

    // the odometer, on its own thread, and the bridge from its results into this loop
    let odometer = Odometer::new(config.odometer_params(), Isometry3::identity());
    let mut worker = OdometerWorker::spawn(odometer, 16)?;
    let (odom_tx, mut odom_rx) = mpsc::channel::<(Stamp, OdometerOutput)>(64);
    {
        let (results, clock) = (worker.results().clone(), clock.clone());
        threads.bridge = Some(std::thread::Builder::new().name("odometry-bridge".into()).spawn(move || {
            for out in results.iter() {
                if odom_tx.blocking_send((clock.now(), out)).is_err() {
                    break;
                }
            }
        })?);
    }

    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    let mut sigint = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())?;
    let mut ticker = tokio::time::interval(period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let deadline = max_duration.map(|d| tokio::time::Instant::now() + d);

    let mut mbuf = vec![0u8; packet_len + 1];
    let mut dbuf = vec![0u8; packet_len + 1];
    let record = |item: Item| {
        if let Some(r) = &recorder {
            r.send(item);
        }
    };
    let mut summary = RunSummary {
        reason: EndReason::Signal,
        seconds: 0.0,
        ticks: 0,
        missed_ticks: 0,
        tick_late_ms: [0.0; 2],
        fixes: 0,
        gnss_reconnects: 0,
        scans: 0,
        odometer_poses: 0,
        scans_skipped: 0,
        scan_to_pose_ms: [0.0; 2],
        foreign_datagrams: 0,
        malformed_datagrams: 0,
        recorder_drops: 0,
        recording_failed: false,
        mode: NavMode::WaitingForFrame,
        motor: None,
        heap: None,
    };
    let mut late = Millis::new();
    let mut scan_latency = Millis::new();
    let mut last_tick: Option<tokio::time::Instant> = None;
    let mut supervisor = Supervisor::new(exit_at_end);
    let mut last_heap = tokio::time::Instant::now();
    let mut failure: Option<RunError> = None;
    notifier.status("starting: waiting for GNSS, LiDAR and the motor driver");
    tracing::info!("running; control period {} ms", config.control.period_ms);

    loop {
        tokio::select! {
            _ = sigterm.recv() => { tracing::info!("SIGTERM: stopping"); summary.reason = EndReason::Signal; break; }
            _ = sigint.recv() => { tracing::info!("SIGINT: stopping"); summary.reason = EndReason::Signal; break; }
            _ = async { match deadline { Some(d) => tokio::time::sleep_until(d).await, None => std::future::pending().await } } => {
                summary.reason = EndReason::Duration;
                break;
            }
            chunk = gnss_rx.recv() => {
                let Some(chunk) = chunk else { failure = Some(RunError::Failed("the GNSS thread ended".into())); break };
                let (chunk, bytes) = match chunk {
                    Chunk::Bytes(t, b) => { let t = core.admit(t); (Chunk::Bytes(t, b.clone()), Some((t, b))) }
                    Chunk::Quiet(t) => (Chunk::Quiet(core.admit(t)), None),
                    Chunk::End(t) => (Chunk::End(core.admit(t)), None),
                };
                if let Some((t, b)) = bytes { record(Item::Gnss(t, b)); }
                let fixes = core.gnss(&chunk);
                if let (Ok(n), Some(v)) = (&fixes, view.as_mut()) && *n > 0 && let Some(f) = core.last_fix() { v.fix(f); }
                match fixes {
                    Ok(n) => match chunk {
                        Chunk::Quiet(t) if n > 0 => record(Item::Input(Input::Quiet { t_ns: t.as_nanos() })),
                        Chunk::End(t) => record(Item::Input(Input::GnssEnd { t_ns: t.as_nanos() })),
                        _ => {}
                    },
                    Err(e) => { failure = Some(RunError::Setup(e.to_string())); break; }
                }
            }
            r = msop.recv_from(&mut mbuf) => {
                if let Some(d) = datagram(r, &mbuf, packet_len, config.lidar.msop_port, lidar_source, clock.as_ref(), &mut summary) {
                    let d = Datagram { stamp: core.admit(d.stamp), ..d };
                    if let Some(scan) = core.datagram(&d) {
                        scans_seen += 1;
                        if let Some(v) = view.as_mut() && scans_seen.is_multiple_of(VIEW_SCAN_EVERY) { v.scan(&scan); }
                        worker.submit(scan);
                    }
                    record(Item::Datagram(d));
                }
            }
            r = async { match &difop { Some(s) => s.recv_from(&mut dbuf).await, None => std::future::pending().await } } => {
                if let Some(d) = datagram(r, &dbuf, packet_len, config.lidar.difop_port, lidar_source, clock.as_ref(), &mut summary) {
                    let d = Datagram { stamp: core.admit(d.stamp), ..d };
                    if let Some(scan) = core.datagram(&d) { worker.submit(scan); }
                    record(Item::Datagram(d));
                }
            }
            out = odom_rx.recv() => {
                let Some((at, out)) = out else { failure = Some(RunError::Failed("the odometer thread ended".into())); break };
                let t = core.admit(at);
                match out {
                    OdometerOutput::Pose { pose: p, resets } => {
                        scan_latency.push(t.saturating_since(p.stamp).as_secs_f64() * 1e3);
                        record(Item::Input(Input::Odom { t_ns: t.as_nanos(), scan_end_ns: p.stamp.as_nanos(), anchor: Some(p.anchor), resets: Some(resets) }));
                        core.odom(&p);
                    }
                    OdometerOutput::Failed { stamp, error, resets } => {
                        tracing::debug!("odometer: {error}");
                        record(Item::Input(Input::Odom { t_ns: t.as_nanos(), scan_end_ns: stamp.as_nanos(), anchor: None, resets: Some(resets) }));
                        core.odom_failed();
                    }
                }
            }
            s = tracks_rx.recv() => {
                let Some((at, speeds)) = s else { continue };
                let t = core.admit(at);
                record(Item::Input(Input::Tracks { t_ns: t.as_nanos(), left_mps: speeds.left_mps, right_mps: speeds.right_mps }));
                core.tracks(t, speeds);
            }
            scheduled = ticker.tick() => {
                let actual = tokio::time::Instant::now();
                if let Some(prev) = last_tick {
                    let gap = scheduled.saturating_duration_since(prev).as_secs_f64() / period.as_secs_f64();
                    if gap > 1.5 { summary.missed_ticks += (gap.round() as u64).saturating_sub(1); }
                }
                last_tick = Some(scheduled);
                let lateness = actual.saturating_duration_since(scheduled);
                late.push(lateness.as_secs_f64() * 1e3);
                let now = core.admit(clock.now());
                record(Item::Input(Input::Tick { t_ns: now.as_nanos() }));
                let out = core.tick(now);
                slot.put(out.command, now);
                for pose in &out.resets {
                    if !worker.reset(*pose) { tracing::warn!("odometer reset queue full: a reset was dropped"); }
                }
                for e in &out.events {
                    let line = serde_json::to_string(e).unwrap_or_default();
                    if let Some(v) = view.as_mut() { v.log(now, tracing::Level::INFO, &line); }
                    record(Item::Event(line));
                }
                if let Some(v) = view.as_mut() {
                    v.pose(&out.pose);
                    v.mode(now, &name(&out.decision.mode), &name(&out.decision.source), out.decision.fix_quality);
                    v.command(now, out.command);
                    if !route_shown && let Some(r) = core.navigator().route() {
                        v.route_of(now, r);
                        route_shown = true;
                    }
                }
                record(Item::Decision(out.decision.to_line()));
                summary.mode = out.decision.mode;

                // supervision: the motor thread alive, the driver answering, the service manager
                let phase = phase_of(motor_shared.phase.load(Ordering::Acquire));
                let counts = core.counts();
                let verdict = supervisor.tick(&TickFacts {
                    now,
                    late: lateness,
                    period,
                    fixes: counts.fixes,
                    scans: counts.scans,
                    frame_set: core.navigator().localizer().frame().is_some(),
                    health: out.pose.health,
                    mode: out.decision.mode,
                    done: out.done,
                    motor_phase: phase,
                    motor_thread_finished: threads.motor.as_ref().is_some_and(|m| m.is_finished()),
                    motor_heartbeat_age_s: motor_beat.age_s(clock.now()),
                });
                if verdict.became_ready {
                    notifier.ready();
                    tracing::info!("ready: GNSS, LiDAR and the motor driver answer, the frame is set");
                }
                if verdict.watchdog { notifier.watchdog(); }
                if verdict.status {
                    notifier.status(&format!(
                        "{:?}; fix {}; pose from {:?} ({:?}); motor {}",
                        out.decision.mode, out.decision.fix_quality.as_str(), out.decision.source, out.decision.health,
                        if phase == DrivePhase::Running { "answering" } else { "not answering" }
                    ));
                }
                if actual.saturating_duration_since(last_heap) >= HEAP_EVERY {
                    last_heap = actual;
                    if let Some(h) = heap::stats() {
                        tracing::debug!(in_use = h.in_use, free_held = h.free_held, "heap");
                    }
                }
                match verdict.end {
                    None => {}
                    Some(End::MotorThreadStopped) => {
                        failure = Some(RunError::Motor("the motor thread stopped turning".into()));
                        break;
                    }
                    Some(End::MotorNotAnswering { seconds }) => {
                        failure = Some(RunError::Motor(format!("not answering for {seconds:.1} s")));
                        break;
                    }
                    Some(End::Arrived) => { summary.reason = EndReason::Arrived; break; }
                    Some(End::OffRoute) => { failure = Some(RunError::OffRoute); summary.reason = EndReason::Arrived; break; }
                }
            }
        }
    }
    notifier.stopping();
    // zero first: the slot's last word is a stop, whatever the motor thread does next
    slot.put(TrackSpeeds::ZERO, clock.now());
    summary.motor = threads.stop(Duration::from_millis(config.motor.safety.shutdown_timeout_ms));
    let odometry = worker.stop();
    let counts = core.counts().clone();
    summary.seconds = clock.now().saturating_since(started).as_secs_f64();
    if failure.is_some() {
        summary.reason = EndReason::Failed;
    }
    summary.ticks = counts.ticks;
    summary.tick_late_ms = late.p50_p99();
    summary.fixes = counts.fixes;
    summary.gnss_reconnects = gnss_stats.reconnects.load(Ordering::Relaxed);
    summary.scans = counts.scans;
    summary.odometer_poses = counts.odometer_poses;
    summary.scans_skipped = odometry.dropped_inputs;
    summary.scan_to_pose_ms = scan_latency.p50_p99();
    summary.heap = heap::stats();
    if let Some(v) = view.take() {
        match v.finish() {
            Ok(Some(path)) => tracing::info!("wrote {}", path.display()),
            Ok(None) => {}
            Err(e) => tracing::error!("the view: {e}"),
        }
    }
    if let Some(r) = recorder {
        let stats = r.finish();
        summary.recorder_drops = stats.dropped.load(Ordering::Relaxed);
        summary.recording_failed = stats.failed.load(Ordering::Relaxed);
    }
    tracing::info!("stopped: {}", serde_json::to_string(&summary).unwrap_or_default());
    match failure {
        Some(e) => Err(e),
        None => Ok(summary),
    }
}

/// A value's serde name (`"tracking"`, `"fused"`).
fn name<T: Serialize>(v: &T) -> String {
    serde_json::to_value(v).ok().and_then(|j| j.as_str().map(str::to_owned)).unwrap_or_default()
}

/// A received datagram, or `None` for one to drop (counted: the wrong size, a foreign sender).
fn datagram(
    r: std::io::Result<(usize, SocketAddr)>,
    buf: &[u8],
    packet_len: usize,
    port: u16,
    source: Option<Ipv4Addr>,
    clock: &dyn Clock,
    summary: &mut RunSummary,
) -> Option<Datagram> {
    let stamp = clock.now();
    let (len, from) = match r {
        Ok(x) => x,
        Err(e) => {
            tracing::debug!("LiDAR socket: {e}");
            return None;
        }
    };
    let src = match from {
        SocketAddr::V4(a) => a,
        SocketAddr::V6(_) => {
            summary.foreign_datagrams += 1;
            return None;
        }
    };
    if source.is_some_and(|s| s != *src.ip()) {
        summary.foreign_datagrams += 1;
        return None;
    }
    if len != packet_len {
        summary.malformed_datagrams += 1;
        return None;
    }
    Some(Datagram { stamp, src: Some(src), dst_port: port, payload: buf.get(..len).unwrap_or_default().to_vec() })
}
