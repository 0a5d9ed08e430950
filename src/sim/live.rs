//! `orchard-nav sim-vehicle`: the simulated vehicle in real time, with its devices where the daemon
//! looks for the real ones. The GNSS receiver writes into a pseudo-terminal, the LiDAR sends MSOP and
//! DIFOP datagrams to a UDP address, and the motor driver twin answers SLCAN on a second
//! pseudo-terminal; the vehicle moves at the track speeds the daemon commands through it, and stands
//! still while nobody does.
//!
//! Same world, vehicle and twins as `simulate`, paced by the system clock at 100 Hz.
//!
//! The motor driver's fail-safe does not depend on the thread that moves the twin's bytes: this
//! loop runs the driver's 1 s command watchdog itself on every step, and a twin thread that has
//! ended ends the run with an error. (A host that writes and never reads cannot stop that thread
//! either: answers it leaves unread are dropped, as a USB adapter drops them.)

use std::io::Write;
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use super::gnss::ReceiverEvent;
use super::run::{Rig, STEP, SimError};
use super::scenario::Scenario;
use super::truth::TruthBuffer;
use crate::lidar::sim::LidarPacket;
use crate::motor::MotorConfig;
use crate::motor::sim::spawn_keya_pty;
use crate::time::{Clock, Stamp, SystemClock};

/// Radius around the start whose ground is sampled before the run starts (m).
const GROUND_WARM_M: f64 = 40.0;

/// Where the devices are, printed for the user and handed to tests.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoints {
    /// Open this as `[gnss] port`.
    pub gnss_tty: String,
    /// Open this as `[motor] port` (SLCAN).
    pub motor_tty: String,
    pub msop: SocketAddr,
    pub difop: SocketAddr,
}

/// What a live run did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LiveSummary {
    pub seconds: f64,
    pub lidar_packets: u64,
    pub gnss_epochs: u64,
    /// Distance the vehicle moved.
    pub driven_m: f64,
    /// Steps that started late (the machine could not keep up).
    pub late_steps: u64,
    /// Time the simulated world fell behind the wall clock and did not catch up (s): a stall longer
    /// than [`MAX_CATCH_UP`] slows the world down instead of bursting it out.
    pub lost_s: f64,
    /// Bytes of the motor twin's answers dropped because the host did not read them (the twin's
    /// I/O never blocks on a host that does not read).
    pub motor_answers_dropped_bytes: u64,
}

/// How far behind the wall clock the simulation catches up by running its steps back to back (its
/// sensors' data then come in a burst, as from a loaded host's network stack). Without catching up
/// the world would run slower than the clock the daemon stamps it with: the vehicle would move
/// less than its tracks' speeds say and turn less than their difference says, which no vehicle does.
pub const MAX_CATCH_UP: Duration = Duration::from_millis(300);

/// What a running loop has done so far, for whoever watches it (tests, a progress line).
#[derive(Debug, Default)]
pub struct LiveProgress {
    /// Distance driven (m) and simulated time (s), as f64 bits.
    driven_m_bits: AtomicU64,
    seconds_bits: AtomicU64,
}

impl LiveProgress {
    pub fn driven_m(&self) -> f64 {
        f64::from_bits(self.driven_m_bits.load(Ordering::Relaxed))
    }

    pub fn seconds(&self) -> f64 {
        f64::from_bits(self.seconds_bits.load(Ordering::Relaxed))
    }
}

/// What a live run writes besides its devices' output, for whoever checks the daemon against it, and
/// the faults it plays.
#[derive(Debug, Clone, Default)]
pub struct LiveOptions {
    /// The truth, one CSV row per step: `t_s,x_m,y_m,yaw_rad,lateral_m,progress_m` (orchard frame;
    /// `lateral_m`: signed distance of the true chassis from the scenario's route, left positive).
    pub truth: Option<std::path::PathBuf>,
    /// The scenario's route as GeoJSON (latitude/longitude), what `run --route` takes.
    pub route: Option<std::path::PathBuf>,
    /// A symbolic link to the GNSS receiver's pseudo-terminal, kept pointing at the current one (as
    /// a udev rule keeps `/dev/gnss` on a receiver that is unplugged and plugged back in).
    pub gnss_link: Option<std::path::PathBuf>,
    /// Device faults to play.
    pub faults: Vec<Fault>,
}

/// A device fault played during a live run, at simulated seconds since the first step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fault {
    /// The GNSS receiver unplugged at `at_s` (its pseudo-terminal closed, the link removed) and
    /// plugged back in `for_s` later (a new pseudo-terminal, the link pointing at it).
    GnssReopen { at_s: f64, for_s: f64 },
    /// The LiDAR sends nothing from `at_s` for `for_s`.
    LidarOff { at_s: f64, for_s: f64 },
    /// The motor driver's adapter gone at `at_s`, for good (its pseudo-terminal closed); the tracks
    /// stop, as a driver without power stops them.
    MotorGone { at_s: f64 },
}

impl Fault {
    /// Whether the fault holds at simulated time `t_s`.
    fn active_at(&self, t_s: f64) -> bool {
        match *self {
            Fault::GnssReopen { at_s, for_s } | Fault::LidarOff { at_s, for_s } => t_s >= at_s && t_s < at_s + for_s,
            Fault::MotorGone { at_s } => t_s >= at_s,
        }
    }
}

/// Points `link` at `target`, replacing the link that was there in one step. Anything at `link`
/// but a symbolic link is left alone: an error.
fn point_link(link: &std::path::Path, target: &str) -> std::io::Result<()> {
    if let Ok(m) = std::fs::symlink_metadata(link)
        && !m.file_type().is_symlink()
    {
        return Err(std::io::Error::new(
            std::io::ErrorKind::AlreadyExists,
            "exists and is not a symbolic link: give a new path for the link",
        ));
    }
    let tmp = link.with_extension("new-link");
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(target, &tmp)?;
    std::fs::rename(&tmp, link)
}

type GnssPty = (serialport::TTYPort, serialport::TTYPort, String);

/// The receiver plugged in: a new pseudo-terminal, and `link` (if any) pointing at it.
fn plug_in_gnss(link: Option<&std::path::Path>) -> Result<GnssPty, SimError> {
    let port = gnss_pty()?;
    if let Some(link) = link {
        point_link(link, &port.2).map_err(|e| SimError::Io { path: link.to_owned(), source: e })?;
    }
    Ok(port)
}

/// A new GNSS pseudo-terminal: (master, slave, the slave's path).
fn gnss_pty() -> Result<GnssPty, SimError> {
    let (mut master, slave) = serialport::TTYPort::pair()
        .map_err(|e| SimError::Io { path: "pseudo-terminal".into(), source: std::io::Error::from(e) })?;
    let tty = serialport::SerialPort::name(&slave).unwrap_or_default();
    // a receiver talks whether or not anyone listens: when nobody reads the terminal and its buffer
    // is full, the epoch is lost instead of the loop waiting
    serialport::SerialPort::set_timeout(&mut master, Duration::from_millis(1))
        .map_err(|e| SimError::Io { path: tty.clone().into(), source: std::io::Error::from(e) })?;
    Ok((master, slave, tty))
}

/// Runs until `stop` is set or `duration` of simulated time has passed (counted from the first
/// step, after the world is built). `motor` describes the driver the twin plays (its bit rate, scale
/// and mirrored side must match the daemon's `[motor]`).
#[allow(clippy::too_many_arguments)]
pub fn run_live(
    s: &Scenario,
    motor: &MotorConfig,
    msop: SocketAddr,
    difop: SocketAddr,
    duration: Option<Duration>,
    options: &LiveOptions,
    stop: &AtomicBool,
    progress: &LiveProgress,
    on_ready: &mut dyn FnMut(&Endpoints),
) -> Result<LiveSummary, SimError> {
    let io = |what: &str| {
        let path = std::path::PathBuf::from(what);
        move |source| SimError::Io { path: path.clone(), source }
    };
    let Rig { world, route, geo_route, mut vehicle, mut lidar, mut gnss } = Rig::build(s)?;
    if let Some(path) = &options.route {
        let text = geo_route.to_geojson(serde_json::json!({ "name": s.name, "length_m": route.length_m() }));
        crate::record::atomic::write_atomic(path, text.as_bytes())
            .map_err(|e| SimError::Io { path: path.clone(), source: std::io::Error::other(e.to_string()) })?;
    }
    let mut truth_out = match &options.truth {
        Some(path) => {
            let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(io(&path.display().to_string()))?);
            f.write_all(b"t_s,x_m,y_m,yaw_rad,lateral_m,progress_m\n").map_err(io(&path.display().to_string()))?;
            Some((f, path.clone()))
        }
        None => None,
    };
    let mut cursor = crate::control::route::RouteCursor::default();
    let clock: Arc<dyn Clock> = Arc::new(SystemClock::new());
    // the ground the sensor sees from the start, sampled before the clock starts
    let start = vehicle.pose().position;
    lidar.index().sample_ground_around(start.x, start.y, s.lidar.max_range_m.min(GROUND_WARM_M));

    let port = plug_in_gnss(options.gnss_link.as_deref())?;
    let gnss_tty = options.gnss_link.as_ref().map_or_else(|| port.2.clone(), |l| l.display().to_string());
    let mut gnss_port = Some(port);
    let twin = spawn_keya_pty(motor, clock.clone()).map_err(io("motor pseudo-terminal"))?;
    let socket = UdpSocket::bind(("0.0.0.0", 0)).map_err(io("UDP socket"))?;
    on_ready(&Endpoints { gnss_tty, motor_tty: twin.path().to_owned(), msop, difop });
    let mut twin = Some(twin);

    let mut truth = TruthBuffer::new(Duration::from_secs(2));
    truth.push(vehicle.pose());
    let mut summary = LiveSummary::default();
    // the receiver tells the time of day as a real one does: the wall clock's, from the first step
    let now_unix_s =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
    gnss.set_start_unix_s(now_unix_s + STEP.as_secs_f64());
    let mut next = Instant::now() + STEP;
    // time the simulation fell behind the wall clock and did not catch up
    let mut lost = Duration::ZERO;
    let mut k: u64 = 0;
    while !stop.load(Ordering::Relaxed) {
        k += 1;
        let now = Instant::now();
        match next.checked_duration_since(now) {
            Some(wait) => std::thread::sleep(wait),
            None => {
                summary.late_steps += 1;
                // a short stall is caught up (the steps run back to back); a long one slows the
                // world down rather than bursting seconds of data out at once
                if now.duration_since(next) > MAX_CATCH_UP {
                    lost += now.duration_since(next);
                    next = now;
                    // a receiver's clock is UTC whatever the simulation's pace: its epochs are
                    // dated on, so that their time of day stays the wall clock's
                    gnss.set_start_unix_s(now_unix_s + STEP.as_secs_f64() + lost.as_secs_f64());
                }
            }
        }
        next += STEP;
        let t = Stamp(k * STEP.as_nanos() as u64);
        if duration.is_some_and(|d| t.saturating_since(Stamp::ZERO) > d) {
            break;
        }
        let t_s = t.as_secs_f64();
        let active = |kind: fn(&Fault) -> bool| options.faults.iter().any(|f| kind(f) && f.active_at(t_s));
        let unplugged = active(|f| matches!(f, Fault::GnssReopen { .. }));
        let lidar_off = active(|f| matches!(f, Fault::LidarOff { .. }));
        let motor_gone = active(|f| matches!(f, Fault::MotorGone { .. }));
        if unplugged && gnss_port.is_some() {
            gnss_port = None;
            if let Some(link) = &options.gnss_link {
                let _ = std::fs::remove_file(link);
            }
            tracing::info!("fault: the GNSS receiver unplugged at {t_s:.2} s");
        } else if !unplugged && gnss_port.is_none() {
            let port = plug_in_gnss(options.gnss_link.as_deref())?;
            tracing::info!("fault: the GNSS receiver plugged back in at {t_s:.2} s as {}", port.2);
            gnss_port = Some(port);
        }
        if motor_gone && let Some(tw) = twin.take() {
            let _ = tw.stop();
            tracing::info!("fault: the motor driver's adapter gone at {t_s:.2} s");
        }
        let command = match twin.as_mut() {
            Some(tw) => {
                tw.check().map_err(io("motor twin"))?;
                let now = clock.now();
                tw.with(|tw| {
                    tw.watchdog(now);
                    tw.report().tracks
                })
            }
            None => crate::msg::TrackSpeeds::ZERO,
        };
        let before = vehicle.pose().position;
        let pose = vehicle.step(&world, command, STEP.as_secs_f64());
        summary.driven_m += (pose.position - before).xy().norm();
        truth.push(pose);
        if let Some((f, path)) = truth_out.as_mut() {
            let p = route.project_heading(nalgebra::Point2::from(pose.position.xy()), pose.yaw_rad, cursor, 2.0);
            cursor = p.cursor;
            let line = format!(
                "{:.2},{:.4},{:.4},{:.5},{:.4},{:.3}\n",
                t.as_secs_f64(),
                pose.position.x,
                pose.position.y,
                pose.yaw_rad,
                p.cross_track_m,
                p.cursor.s_m
            );
            f.write_all(line.as_bytes()).map_err(|e| SimError::Io { path: path.clone(), source: e })?;
            if k.is_multiple_of(100) {
                f.flush().map_err(|e| SimError::Io { path: path.clone(), source: e })?;
            }
        }
        let pose_at = |q: Stamp| truth.pose_at(q).unwrap_or(pose);
        let mut send_error = None;
        lidar.run_until(t, &pose_at, &mut |p: LidarPacket| {
            if lidar_off {
                return;
            }
            summary.lidar_packets += 1;
            let to = if p.dst_port == crate::lidar::sim::DIFOP_PORT { difop } else { msop };
            // nobody listening is not an error: the sensor sends regardless
            if let Err(e) = socket.send_to(&p.payload, to)
                && e.kind() != std::io::ErrorKind::ConnectionRefused
            {
                send_error.get_or_insert(e);
            }
        })?;
        gnss.run_line_until(&world, t, &pose_at, &mut |event| {
            let Some((master, _, _)) = gnss_port.as_mut() else { return };
            match event {
                ReceiverEvent::Epoch(_) => summary.gnss_epochs += 1,
                ReceiverEvent::Bytes { bytes, .. } => {
                    if let Err(err) = master.write_all(bytes) {
                        // the daemon's end closed: the receiver keeps talking into the void
                        tracing::debug!("GNSS pseudo-terminal: {err}");
                    }
                }
                ReceiverEvent::Imu(_) => {}
            }
        })?;
        if let Some(e) = send_error {
            tracing::warn!("LiDAR datagrams: {e}");
        }
        summary.seconds = t.as_secs_f64();
        progress.driven_m_bits.store(summary.driven_m.to_bits(), Ordering::Relaxed);
        progress.seconds_bits.store(summary.seconds.to_bits(), Ordering::Relaxed);
    }
    summary.lost_s = lost.as_secs_f64();
    drop(gnss_port);
    if let Some(link) = &options.gnss_link {
        let _ = std::fs::remove_file(link);
    }
    if let Some(tw) = twin {
        summary.motor_answers_dropped_bytes = tw.with(|t| t.report().counters.output_dropped_bytes);
        let _ = tw.stop();
    }
    if let Some((mut f, path)) = truth_out {
        f.flush().map_err(|e| SimError::Io { path, source: e })?;
    }
    Ok(summary)
}
