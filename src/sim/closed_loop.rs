//! The closed loop: the simulated vehicle driven by the navigator on its own estimate.
//!
//! ```text
//!  world + vehicle ─► twins ─ bytes ─► GNSS decoder ─ GnssFix ──┐
//!                           └ datagrams ─► scan pipeline ─ Scan ─► odometer (after a fixed latency) ─ OdomPose ─┤
//!                           └ IMU samples ───────────────────────────────────────────────────────────────────────┤
//!                                                                      motor telemetry (track speeds) ──────────┤
//!                                                                                                               ▼
//!  vehicle ◄─ motor twin ◄─ KEYA CAN frames ◄─ drive machine ◄─ track speeds ◄─ navigator (localizer + tracker, 4 Hz)
//! ```
//!
//! The devices are the twins of `simulate`, and everything after their bytes is the code the vehicle
//! runs: the decoders, the scan pipeline, the odometer, the localizer and the tracker of
//! [`Navigator`], the drive machine speaking KEYA to the motor twin, whose commanded speeds move the
//! vehicle. The truth is used for nothing but scoring.
//!
//! Deterministic: one loop at 100 Hz on simulated time; the odometer runs in the loop, and its pose
//! of a scan becomes available `odometer_latency` after the scan's last point (whatever the CPU
//! took), so the same scenario, seed and method give the same run. The odometer's reset (an
//! [`Action`] of the localizer) applies to the first scan processed after it was asked for, as on the
//! vehicle.
//!
//! A method that does not read the LiDAR (`gnss_ins_akf`) runs without the LiDAR twin: its packets
//! would change nothing but the run time.

use nalgebra::Isometry3;
use serde::Serialize;
use std::collections::VecDeque;
use std::time::{Duration, Instant};

use super::gnss::EpochOutput;
use super::imu::{ImuErrorProfile, ImuOutput, ImuTwin};
use super::run::{Rig, STEP, SimError, driver_config, sub_seed};
use super::scenario::Scenario;
use super::truth::TruthBuffer;
use super::world::Sky;
use crate::config::Config;
use crate::control::route::RouteCursor;
use crate::fusion::{Action, LocEvent, Localizer, LocalizerCounts, Method};
use crate::geo::Pose2;
use crate::gnss::GnssDecoder;
use crate::lidar::LidarModel;
use crate::lidar::pipeline::{Datagram, ScanPipeline};
use crate::lidar::sim::LidarPacket;
use crate::motor::SpeedScale;
use crate::motor::machine::{DriveMachine, Timing};
use crate::motor::protocol::KeyaProtocol;
use crate::motor::sim::KeyaTwin;
use crate::msg::{GnssFix, NavPose, Scan, TrackSpeeds};
use crate::nav::{NavCounts, NavMode, Navigator, Refusal};
use crate::odometry::odometer::Odometer;
use crate::time::{Stamp, TimeBase};

/// How a closed-loop run is set up.
#[derive(Debug, Clone)]
pub struct LoopSettings {
    pub method: Method,
    /// Scan end → odometer pose available.
    pub odometer_latency: Duration,
    /// Simulated time at most (s); 0: the scenario's `duration_s`, or until the route is done.
    pub max_duration_s: f64,
}

/// The vehicle's configuration for a scenario's vehicle and one method: `simulate`'s, with the
/// localizer's IMU noise from the scenario's IMU (what its datasheet would say). The `paper` method
/// drives with the paper's PID gains (its §2.3): the paper's system as a whole. Its poses are the
/// latest fix or scan as they come, 50–150 ms old; our tuned gains, made for a pose carried to the
/// present, let the chassis weave on them.
pub fn loop_config(s: &Scenario, method: Method) -> Config {
    let mut c = driver_config(s);
    c.localizer.method = method;
    if method == Method::Paper {
        c.control.preset = crate::control::pid::PidPreset::Paper;
    }
    let imu = ImuErrorProfile::of(s.imu.profile);
    c.localizer.gyro_arw_deg_per_sqrt_h = imu.gyro_arw_deg_per_sqrt_h;
    c.localizer.gyro_bias_deg_per_h = imu.gyro_turn_on_bias_deg_per_h.max(imu.gyro_bias_instability_deg_per_h);
    c.localizer.akf_accel_vrw_mps_per_sqrt_h = imu.accel_vrw_mps_per_sqrt_h;
    c.localizer.akf_accel_bias_mps2 = imu.accel_turn_on_bias_mps2.max(imu.accel_bias_instability_mps2);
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
    /// Time the odometer took per scan (not part of any report: it depends on the machine).
    #[serde(skip)]
    pub odometer_ms: Vec<f64>,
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

/// The odometer in the loop: scans wait `latency` after their end, then are processed in order.
struct SyncOdometer {
    odometer: Odometer,
    queue: VecDeque<Scan>,
    latency: Duration,
    reset: Option<Isometry3<f64>>,
    failed: u64,
    processed: u64,
    ms: Vec<f64>,
}

impl SyncOdometer {
    fn due(&mut self, now: Stamp, out: &mut Vec<crate::msg::OdomPose>) {
        while self.queue.front().is_some_and(|s| s.end.saturating_add(self.latency) <= now) {
            let Some(scan) = self.queue.pop_front() else { break };
            if let Some(pose) = self.reset.take() {
                self.odometer.reset(pose);
            }
            let started = Instant::now();
            let result = self.odometer.process(&scan);
            self.ms.push(started.elapsed().as_secs_f64() * 1e3);
            self.processed += 1;
            match result {
                Ok(mut pose) => {
                    // the pose is for the scan's end; it is known only now
                    pose.stamp = scan.end;
                    if pose.predicted_only {
                        self.failed += 1;
                    }
                    out.push(pose);
                }
                Err(e) => {
                    self.failed += 1;
                    tracing::debug!("odometer: {e}");
                }
            }
        }
    }
}

/// Runs `s` in closed loop with `settings`.
pub fn run_closed_loop(
    s: &Scenario,
    settings: &LoopSettings,
    progress: &mut dyn FnMut(&LoopProgress),
) -> Result<LoopRun, SimError> {
    let wall = Instant::now();
    let config = loop_config(s, settings.method);
    let Rig { world, route, geo_route, mut vehicle, mut lidar, mut gnss } = Rig::build(s)?;
    let mut imu = ImuTwin::new(&s.imu, &world, s.vehicle.imu_position(), sub_seed(s.seed, 4))?;
    let uses_lidar = settings.method.uses_lidar();
    let time_base = TimeBase::from_unix_s(s.start_unix_s);
    let localizer = Localizer::new(&config.localizer, &config.vehicle, config.geo.zone.0, time_base);
    let mut nav = Navigator::new(localizer, geo_route, &s.name, &config.vehicle, &config.path, &config.control);
    let mut decoder = GnssDecoder::new(&config.gnss);
    let mut pipeline = ScanPipeline::new(&config.lidar, Some(LidarModel::Rs16)).map_err(SimError::Config)?;
    let mut odometer = SyncOdometer {
        odometer: Odometer::new(config.odometry.odometer_params(), Isometry3::identity()),
        queue: VecDeque::new(),
        latency: settings.odometer_latency,
        reset: None,
        failed: 0,
        processed: 0,
        ms: Vec::new(),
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
        method: settings.method,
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
        odometer_ms: Vec::new(),
        wall_s: 0.0,
    };
    let control_every = (config.control.period_ms / 10).max(1);
    let mut map: Option<FrameMap> = None;
    let mut cursor = RouteCursor::default();
    let mut wrong_fix = false;
    let mut command_to_vehicle = TrackSpeeds::ZERO;
    let mut final_since: Option<u64> = None;
    let (mut fixes, mut scans, mut poses, mut frames) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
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
                let d = Datagram { stamp: p.stamp, src: None, dst_port: p.dst_port, payload: p.payload.to_vec() };
                if let Some(scan) = pipeline.push(&d) {
                    scans.push(scan);
                }
            })?;
            for scan in scans.drain(..) {
                run.scans += 1;
                odometer.queue.push_back(scan);
            }
        }
        gnss.run_until(&world, t, &pose_at, &mut |e: &EpochOutput| {
            run.gnss_epochs += 1;
            wrong_fix = e.wrong_fix;
            run.wrong_fix_epochs += u64::from(e.wrong_fix);
            decoder.feed_fixes(e.stamp, &e.bytes, &mut |f: GnssFix| fixes.push(f));
        })?;
        decoder.poll(t, &mut |f: GnssFix| fixes.push(f));
        for f in fixes.drain(..) {
            nav.handle_fix(&f).map_err(|e| SimError::Navigation(e.to_string()))?;
        }
        imu.run_until(t, &pose_at, &mut |o: &ImuOutput| nav.handle_imu(&o.sample));
        if uses_lidar {
            odometer.due(t, &mut poses);
            for p in poses.drain(..) {
                nav.handle_odom(&p);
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
        if let [Some(l), Some(r)] = machine.status().telemetry.track_mps {
            nav.handle_tracks(t, TrackSpeeds { left_mps: l, right_mps: r });
        }

        // the 4 Hz loop
        if k % control_every == 0 {
            let tick = nav.tick(t);
            machine.set_command(tick.command, t);
            for action in nav.take_actions() {
                let Action::ResetOdometer { pose, .. } = action;
                odometer.reset = Some(pose);
            }
            run.events.extend(nav.take_events());
            if map.is_none()
                && let Some(frame) = nav.localizer().frame()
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
                    mode: tick.mode,
                    refused: tick.refused,
                    command: tick.command,
                    error_m,
                    under_net: world.sky(pose.position.x, pose.position.y) == Sky::UnderNet,
                    lateral_m: p.cross_track_m,
                    section: route.section(p.cursor.segment).kind(),
                    wrong_fix,
                });
            }
            run.outcome = tick.mode;
            if tick.mode.is_final() {
                final_since.get_or_insert(k);
            }
        }
        if k % 1000 == 0 {
            progress(&LoopProgress { simulated_s: t.as_secs_f64(), progress_m: run.progress_m, route_length_m });
        }
        run.simulated_s = (t.as_secs_f64() * 1e3).round() / 1e3;
        // once the route is done (or abandoned), one more second for the stop to reach the tracks
        if final_since.is_some_and(|f| k >= f + 100) {
            break;
        }
    }
    run.nav = nav.counts();
    run.localizer = nav.localizer().counts();
    run.scans_failed = odometer.failed;
    run.odometer_ms = odometer.ms;
    run.wall_s = wall.elapsed().as_secs_f64();
    Ok(run)
}
