//! The closed loop: the simulated vehicle driven by the navigation core on its own estimate.
//!
//! ```text
//!  world + vehicle ─► receiver twin (GNSS + its IMU) ─ serial bytes ─┐
//!                  └► LiDAR twin ─ datagrams ──────────────────────────┤
//!                                     motor telemetry (track speeds) ──┤
//!                                                                      ▼
//!                 nav::core::NavCore (decoder, scan pipeline, odometer, navigator) — the code `run` runs
//!                                                                      │ track speeds, 4 Hz
//!  vehicle ◄─ motor twin ◄─ KEYA CAN frames ◄─ drive machine ◄────────┘
//! ```
//!
//! The devices are the twins of `simulate`, and everything after their bytes is the core the
//! vehicle runs ([`NavCore`]): the GNSS decoder (its fixes and its IMU sentences), the scan
//! pipeline, the odometer, the localizer and the tracker, the drive machine speaking KEYA to the
//! motor twin, whose commanded speeds move the vehicle. The navigator knows only its configuration
//! (`Config`, what an installer measured); the scenario's truth is used for nothing but the world
//! and the scoring.
//!
//! Deterministic: one loop at 100 Hz on simulated time; every input reaches the core at its own
//! stamp, in stamp order, once the loop's time has reached it (the receiver's bytes come a latency
//! after their epoch); the odometer runs in the core, and its pose of a scan becomes available
//! `odometer_latency` after the scan's last point whatever the CPU took ([`Schedule::Simulated`]),
//! so the same scenario, seed and configuration give the same run. With `record`, the run writes
//! what the core took as `run --record` does ([`crate::nav::journal`]), and `replay` of it makes
//! the same decisions.
//!
//! A method that does not read the LiDAR (`gnss_ins_akf`) runs without the LiDAR twin: its packets
//! would change nothing but the run time.

use serde::Serialize;
use std::net::Ipv4Addr;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::gnss::ReceiverEvent;
use super::rows_truth::{LaneTruth, RowScore};
use super::run::{Rig, STEP, SimError};
use super::scenario::Scenario;
use super::truth::TruthBuffer;
use super::world::Sky;
use crate::config::Config;
use crate::control::route::RouteCursor;
use crate::fusion::{LocEvent, LocalizerCounts, Method};
use crate::geo::Pose2;
use crate::gnss::source::Chunk;
use crate::lidar::pipeline::Datagram;
use crate::lidar::sim::LidarPacket;
use crate::motor::SpeedScale;
use crate::motor::machine::{DriveMachine, Timing};
use crate::motor::protocol::KeyaProtocol;
use crate::motor::twin::KeyaTwin;
use crate::msg::{NavPose, TrackSpeeds};
use crate::nav::core::{NavCore, Schedule};
use crate::nav::journal::{DECISIONS, EVENTS, GNSS_RAW, INPUTS, Input, Item, Journal, LIDAR_PCAP, Writers};
use crate::nav::{NavCounts, NavMode, Refusal};
use crate::record::atomic::{AtomicFile, write_atomic};
use crate::record::{MANIFEST, Manifest};
use crate::time::{Stamp, TimeBase};

/// How a closed-loop run is set up.
#[derive(Debug, Clone)]
pub struct LoopSettings {
    /// Scan end → odometer pose available.
    pub odometer_latency: Duration,
    /// Simulated time at most (s); 0: the scenario's `duration_s`, or until the route is done.
    pub max_duration_s: f64,
    /// Record what the core took into this folder, as `run --record` does.
    pub record: Option<PathBuf>,
}

/// The navigator's configuration for one method: `navigator` (what the installer measured) with the
/// method, the route's speed, and for the `paper` method the paper's PID gains (its §2.3: the
/// paper's system as a whole; its poses are the latest fix or scan as they come, 50–150 ms old, and
/// our gains, made for a pose carried to the present, let the chassis weave on them).
pub fn loop_config(navigator: &Config, s: &Scenario, method: Method) -> Config {
    let mut c = navigator.clone();
    c.localizer.method = method;
    // the mission: the route and the speed to drive it at
    c.path.cruise_speed_mps = s.route.speed_mps;
    if method == Method::Paper {
        c.control.preset = crate::control::pid::PidPreset::Paper;
    }
    c
}

/// One control period, scored.
#[derive(Debug, Clone, Serialize)]
pub struct TickSample {
    pub t_s: f64,
    /// The true chassis pose, in the navigation frame.
    pub truth: Pose2,
    pub estimate: NavPose,
    pub mode: NavMode,
    pub refused: Option<Refusal>,
    pub command: TrackSpeeds,
    /// Horizontal distance between the estimate and the truth.
    pub error_m: f64,
    /// The true chassis is under a net.
    pub under_net: bool,
    /// Signed distance of the true chassis from the planned route (positive left).
    pub lateral_m: f64,
    /// The route's section at the true chassis (`lane`, `turn`, `path`).
    pub section: &'static str,
    /// The receiver is sending a wrong "fixed" solution.
    pub wrong_fix: bool,
    /// What the navigator has learnt of its vehicle by now (once a second).
    pub calibration: Option<crate::fusion::Calibration>,
}

/// What a run did.
#[derive(Debug, Clone, Serialize)]
pub struct LoopRun {
    pub scenario: String,
    pub seed: u64,
    pub method: Method,
    pub outcome: NavMode,
    pub simulated_s: f64,
    pub route_length_m: f64,
    pub progress_m: f64,
    pub driven_m: f64,
    pub samples: Vec<TickSample>,
    pub events: Vec<LocEvent>,
    pub nav: NavCounts,
    pub localizer: LocalizerCounts,
    pub scans: u64,
    pub scans_failed: u64,
    pub gnss_epochs: u64,
    pub wrong_fix_epochs: u64,
    /// Samples of the receiver's IMU (its line carries them at its output rate, a mean of several).
    pub imu_samples: u64,
    /// IMU sentences the navigator took from the receiver's line.
    pub imu_used: u64,
    /// What the navigator learnt of its vehicle's calibration by the end.
    pub calibration: Option<crate::fusion::Calibration>,
    /// Time the odometer took per scan (not part of any report: it depends on the machine).
    #[serde(skip)]
    pub odometer_ms: Vec<f64>,
    /// The row perception scored against the world.
    pub rows: RowScore,
    #[serde(skip)]
    pub wall_s: f64,
}

/// Progress of a run: simulated seconds and metres along the route.
#[derive(Debug, Clone, Copy)]
pub struct LoopProgress {
    pub simulated_s: f64,
    pub progress_m: f64,
    pub route_length_m: f64,
}

/// Turns orchard-frame poses into the navigation frame (both are planes of one Gauss–Krüger zone).
struct FrameMap {
    world: crate::geo::OdomFrame,
    nav: crate::geo::OdomFrame,
}

impl FrameMap {
    fn pose(&self, x: f64, y: f64, yaw: f64) -> Pose2 {
        let g = self.world.odom_to_grid(nalgebra::Point2::new(x, y));
        let p = self.nav.grid_to_odom(g).unwrap_or(nalgebra::Point2::new(f64::NAN, f64::NAN));
        Pose2::new(p.x, p.y, self.nav.grid_yaw_to_odom(self.world.odom_yaw_to_grid(yaw)))
    }
}

/// An input from a twin, waiting for the loop's time to reach its stamp.
enum Arrival {
    Gnss(Vec<u8>),
    /// Its payload.
    Datagram {
        dst_port: u16,
        payload: Vec<u8>,
    },
}

/// A run's recording: the journal into files written beside their place.
struct Recording {
    dir: PathBuf,
    journal: Journal<AtomicFile>,
}

impl Recording {
    fn start(dir: &Path, time_base: TimeBase, config: &Config, route_geojson: &str) -> Result<Recording, SimError> {
        let out = |e: crate::record::atomic::OutputError| SimError::Output(e);
        std::fs::create_dir_all(dir).map_err(|source| SimError::Io { path: dir.to_owned(), source })?;
        let file = |name: &str| AtomicFile::create(&dir.join(name)).map_err(out);
        let writers = Writers {
            gnss: file(GNSS_RAW)?,
            lidar: file(LIDAR_PCAP)?,
            inputs: file(INPUTS)?,
            decisions: file(DECISIONS)?,
            events: file(EVENTS)?,
        };
        let source = "orchard-nav experiment";
        let journal = Journal::new(writers, time_base, source, Ipv4Addr::LOCALHOST).map_err(SimError::Config)?;
        let manifest = Manifest::new(time_base, source, &[("gnss", GNSS_RAW), ("lidar", LIDAR_PCAP)]);
        write_atomic(&dir.join(MANIFEST), manifest.to_json().as_bytes()).map_err(out)?;
        write_atomic(&dir.join(RECORDED_CONFIG), toml::to_string(config).unwrap_or_default().as_bytes())
            .map_err(out)?;
        write_atomic(&dir.join(RECORDED_ROUTE), route_geojson.as_bytes()).map_err(out)?;
        Ok(Recording { dir: dir.to_owned(), journal })
    }

    fn write(&mut self, item: Item) -> Result<(), SimError> {
        let dir = &self.dir;
        self.journal.write(item).map_err(|e| SimError::Config(format!("{}: {e}", dir.display())))
    }

    fn finish(self) -> Result<(), SimError> {
        let dir = self.dir;
        let w = self.journal.finish().map_err(|e| SimError::Config(format!("{}: {e}", dir.display())))?;
        for f in [w.gnss, w.lidar, w.inputs, w.decisions, w.events] {
            f.commit()?;
        }
        Ok(())
    }
}

/// The configuration and the route a recorded run drove, beside its recording (what `replay` is
/// given: `--config` and `--route`).
pub const RECORDED_CONFIG: &str = "config.toml";
pub const RECORDED_ROUTE: &str = "route.geojson";

/// Runs `s` in closed loop with the navigator configured by `config` (see [`loop_config`]).
pub fn run_closed_loop(
    s: &Scenario,
    config: &Config,
    settings: &LoopSettings,
    progress: &mut dyn FnMut(&LoopProgress),
) -> Result<LoopRun, SimError> {
    let wall = Instant::now();
    let method = config.localizer.method;
    let Rig { world, route, geo_route, mut vehicle, mut lidar, mut gnss } = Rig::build(s)?;
    let uses_lidar = method.uses_lidar();
    let time_base = TimeBase::from_unix_s(s.start_unix_s).unwrap_or(TimeBase { unix_ns_at_zero: 0 });
    let route_geojson = geo_route.to_geojson(serde_json::json!({ "name": s.name, "length_m": route.length_m() }));
    // the navigator drives the route as its file says it (to the file's precision), so that a
    // replay given the file drives the same one
    let geo_route = crate::control::waypoints::GeoRoute::from_geojson(&route_geojson, RECORDED_ROUTE)
        .map_err(|e| SimError::Navigation(e.to_string()))?;
    let schedule = Schedule::Simulated { odometer_latency: settings.odometer_latency };
    let mut core = NavCore::new(config, geo_route, &s.name, Some(time_base), schedule).map_err(SimError::Config)?;
    if config.localizer.uses_rows() {
        core.keep_rows();
    }
    let lanes = LaneTruth::new(&world, s);
    let mut recording = match &settings.record {
        Some(dir) => Some(Recording::start(dir, time_base, config, &route_geojson)?),
        None => None,
    };
    let mut machine = DriveMachine::new(
        KeyaProtocol::from_config(&config.motor),
        Timing::from_config(&config.motor),
        SpeedScale::from_config(&config.motor),
        Stamp::ZERO,
    );
    let mut twin = KeyaTwin::new(&config.motor);
    let keya = (config.motor.node_id, config.motor.keya.speed_encoding);

    let route_length_m = route.length_m();
    let planned_s = 1.5 * route_length_m / s.route.speed_mps + 60.0;
    let max_s = if settings.max_duration_s > 0.0 {
        settings.max_duration_s
    } else if s.duration_s > 0.0 {
        s.duration_s
    } else {
        planned_s
    };
    let mut truth = TruthBuffer::new(Duration::from_secs(2));
    truth.push(vehicle.pose());
    let mut run = LoopRun {
        scenario: s.name.clone(),
        seed: s.seed,
        method,
        outcome: NavMode::WaitingForFrame,
        simulated_s: 0.0,
        route_length_m,
        progress_m: 0.0,
        driven_m: 0.0,
        samples: Vec::new(),
        events: Vec::new(),
        nav: NavCounts::default(),
        localizer: LocalizerCounts::default(),
        scans: 0,
        scans_failed: 0,
        gnss_epochs: 0,
        wrong_fix_epochs: 0,
        imu_samples: 0,
        imu_used: 0,
        calibration: None,
        odometer_ms: Vec::new(),
        rows: RowScore::default(),
        wall_s: 0.0,
    };
    let control_every = (config.control.period_ms / 10).max(1);
    let mut map: Option<FrameMap> = None;
    let mut cursor = RouteCursor::default();
    let mut wrong_fix = false;
    let mut command_to_vehicle = TrackSpeeds::ZERO;
    let mut last_answers = 0u64;
    let mut arrivals: Vec<(Stamp, u64, Arrival)> = Vec::new();
    let mut seq = 0u64;
    let mut frames = Vec::new();
    // what the core did by itself up to a time: recorded, its odometer steps timed
    let poll = |core: &mut NavCore, t: Stamp, rec: &mut Option<Recording>, ms: &mut Vec<f64>| {
        let started = Instant::now();
        let taken = core.poll_until(t);
        let scans = taken.iter().filter(|i| matches!(i, Input::Odom { .. })).count();
        if scans > 0 {
            ms.push(started.elapsed().as_secs_f64() * 1e3 / scans as f64);
        }
        if let Some(r) = rec.as_mut() {
            for i in taken {
                r.write(Item::Input(i))?;
            }
        }
        Ok::<(), SimError>(())
    };
    for k in 0u64.. {
        let t = Stamp(k * STEP.as_nanos() as u64);
        if t.as_secs_f64() > max_s + 1e-9 {
            break;
        }
        // the vehicle moves under what the motor twin was told
        let pose = if k == 0 { vehicle.pose() } else { vehicle.step(&world, command_to_vehicle, STEP.as_secs_f64()) };
        if k > 0 {
            let before = truth.pose_at(Stamp((k - 1) * STEP.as_nanos() as u64)).map_or(pose.position, |p| p.position);
            run.driven_m += (pose.position - before).xy().norm();
        }
        truth.push(pose);
        let pose_at = |q: Stamp| truth.pose_at(q).unwrap_or(pose);

        // the devices
        if uses_lidar {
            lidar.run_until(t, &pose_at, &mut |p: LidarPacket| {
                seq += 1;
                arrivals.push((p.stamp, seq, Arrival::Datagram { dst_port: p.dst_port, payload: p.payload.to_vec() }));
            })?;
        }
        gnss.run_line_until(&world, t, &pose_at, &mut |event| match event {
            ReceiverEvent::Epoch(e) => {
                run.gnss_epochs += 1;
                wrong_fix = e.wrong_fix;
                run.wrong_fix_epochs += u64::from(e.wrong_fix);
            }
            ReceiverEvent::Bytes { stamp, bytes } => {
                seq += 1;
                arrivals.push((stamp, seq, Arrival::Gnss(bytes.to_vec())));
            }
            ReceiverEvent::Imu(_) => run.imu_samples += 1,
        })?;
        // every input whose time has come, in the order of its stamp
        arrivals.sort_by_key(|(stamp, seq, _)| (*stamp, *seq));
        let due = arrivals.partition_point(|(stamp, ..)| *stamp <= t);
        for (stamp, _, arrival) in arrivals.drain(..due) {
            poll(&mut core, stamp, &mut recording, &mut run.odometer_ms)?;
            let at = core.admit(stamp);
            match arrival {
                Arrival::Gnss(bytes) => {
                    core.gnss(&Chunk::Bytes(at, bytes.clone())).map_err(|e| SimError::Navigation(e.to_string()))?;
                    if let Some(r) = recording.as_mut() {
                        r.write(Item::Gnss(at, bytes))?;
                    }
                }
                Arrival::Datagram { dst_port, payload } => {
                    let d = Datagram { stamp: at, src: None, dst_port, payload };
                    core.datagram(&d);
                    if let Some(r) = recording.as_mut() {
                        r.write(Item::Datagram(d))?;
                    }
                }
            }
        }

        // the motor driver and its twin on an ideal bus
        while let Some(command) = machine.poll(t) {
            let frame = command.to_frame(keya.0, keya.1);
            twin.on_frame(t, &frame, &mut frames);
            for answer in frames.drain(..) {
                machine.handle(t, &answer);
            }
        }
        twin.tick(t, &mut frames);
        for heartbeat in frames.drain(..) {
            machine.handle(t, &heartbeat);
        }
        command_to_vehicle = twin.report().tracks;
        let status = machine.status();
        let answers = status.counters.replies + status.counters.heartbeats;
        if answers != last_answers
            && let [Some(l), Some(r)] = status.telemetry.track_mps
        {
            // what the driver measured, as the motor thread hands it over: when an answer brings it
            last_answers = answers;
            poll(&mut core, t, &mut recording, &mut run.odometer_ms)?;
            let at = core.admit(t);
            core.tracks(at, TrackSpeeds { left_mps: l, right_mps: r });
            if let Some(rec) = recording.as_mut() {
                rec.write(Item::Input(Input::Tracks { t_ns: at.as_nanos(), left_mps: l, right_mps: r }))?;
            }
        }

        // the 4 Hz loop
        if k % control_every == 0 {
            poll(&mut core, t, &mut recording, &mut run.odometer_ms)?;
            let now = core.admit(t);
            let tick = core.tick(now);
            machine.set_command(tick.command, t);
            if let Some(rec) = recording.as_mut() {
                rec.write(Item::Input(Input::Tick { t_ns: now.as_nanos() }))?;
                rec.write(Item::Decision(tick.decision.to_line()))?;
                for e in &tick.events {
                    rec.write(Item::Event(serde_json::to_string(e).unwrap_or_default()))?;
                }
            }
            run.events.extend(tick.events.iter().copied());
            if map.is_none()
                && let Some(frame) = core.navigator().localizer().frame()
            {
                map = Some(FrameMap { world: world.frame, nav: frame.frame });
            }
            if let Some(m) = &map {
                let truth_nav = m.pose(pose.position.x, pose.position.y, pose.yaw_rad);
                let e = &tick.pose;
                let error_m = (e.x_m - truth_nav.x_m).hypot(e.y_m - truth_nav.y_m);
                let p = route.project_heading(
                    nalgebra::Point2::from(pose.position.xy()),
                    pose.yaw_rad,
                    cursor,
                    config.path.search_window_m,
                );
                cursor = p.cursor;
                run.progress_m = p.cursor.s_m;
                run.samples.push(TickSample {
                    t_s: t.as_secs_f64(),
                    truth: truth_nav,
                    estimate: tick.pose.clone(),
                    mode: tick.decision.mode,
                    refused: tick.decision.refused,
                    command: tick.command,
                    error_m,
                    under_net: world.sky(pose.position.x, pose.position.y) == Sky::UnderNet,
                    lateral_m: p.cross_track_m,
                    section: route.section(p.cursor.segment).kind(),
                    wrong_fix,
                    calibration: if k % 100 == 0 { core.navigator().localizer().calibration() } else { None },
                });
            }
            run.outcome = tick.decision.mode;
            run.simulated_s = (t.as_secs_f64() * 1e3).round() / 1e3;
            // the route done (or abandoned) and the stop on the tracks
            if tick.done {
                break;
            }
        }
        for (end, rows) in core.take_rows() {
            if let Some(at) = truth.pose_at(end) {
                lanes.score(&at, rows.as_ref(), &mut run.rows);
            }
        }
        if k % 1000 == 0 {
            progress(&LoopProgress { simulated_s: t.as_secs_f64(), progress_m: run.progress_m, route_length_m });
        }
        run.simulated_s = (t.as_secs_f64() * 1e3).round() / 1e3;
    }
    if let Some(r) = recording {
        r.finish()?;
    }
    let nav = core.navigator();
    run.nav = nav.counts();
    run.localizer = nav.localizer().counts();
    run.calibration = nav.localizer().calibration();
    let counts = core.counts();
    run.scans = counts.scans;
    run.scans_failed = counts.odometer_failures + counts.odometer_predicted;
    run.imu_used = counts.imu_samples;
    run.wall_s = wall.elapsed().as_secs_f64();
    Ok(run)
}
