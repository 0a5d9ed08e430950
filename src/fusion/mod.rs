//! The localizer: GNSS fixes, odometer poses, IMU samples and track speeds in; one pose of the
//! chassis out, with its covariance, where it comes from, and whether it may be steered by.
//!
//! Pure, like the motor's `DriveMachine`: time is an input (every message carries its stamp, and
//! [`Localizer::pose_at`] takes the time the pose is wanted for), nothing is read from a clock, a
//! file or a socket. What the localizer wants done — reset the odometer to a pose — comes out as
//! [`Action`]s, and what happened inside as [`LocEvent`]s, for whoever runs it to carry out and log.
//!
//! **The frame** (eq. 12) is set up once, from the first RTK fixed fix with an INS heading the
//! receiver vouches for: origin at the chassis' ground point there (the antenna's lever arm from
//! `[vehicle]` taken off), x along the heading (meridian convergence applied). Until then the pose is
//! lost (`no_frame`). The odometer is reset to the LiDAR's pose in that frame at once, so that the
//! methods that read its poses directly (`paper`) find them in the frame.
//!
//! **The methods** (`[localizer] method`): [`fused`] (ours, the default), [`paper`] (the paper's
//! switch, as printed) and [`akf`] (the paper's GNSS/INS comparison). Each module's documentation
//! says what it does.
//!
//! **Health**: `lost` without a frame, when the method has nothing current to go on, or beyond
//! `lost_sigma95_m`; `degraded` beyond `degraded_sigma95_m` or with a reason to watch (no RTK,
//! degenerate or failing scans, a silent device); `ok` otherwise.

pub mod akf;
mod config;
pub mod fused;
pub mod geometry;
pub mod paper;
#[cfg(test)]
pub(crate) mod testbed;

pub use config::{LocalizerConfig, Method};

use nalgebra::{Isometry3, Matrix3};
use serde::Serialize;

use self::geometry::{
    FixObs, Lane, Mounting, NavFrame, OdomObs, base_from_antenna, can_set_up, fix_time, receiver_tilt,
};
use crate::geo::{Pose2, ZoneChoice};
use crate::msg::{FixQuality, GnssFix, Health, HealthReason, ImuSample, NavPose, OdomPose, PoseSource, TrackSpeeds};
use crate::time::{Stamp, TimeBase};
use crate::vehicle::VehicleConfig;

/// Why the odometer is reset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ResetReason {
    /// The frame was just set up: the odometer starts in it.
    Setup,
    /// A row end with RTK good.
    RowEnd,
    /// RTK has been good for `reanchor_interval_s` since the last reset.
    Periodic,
}

/// What the localizer asks of whoever runs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// Clear the odometer's keyframes and restart it with the LiDAR at `pose` (the navigation
    /// frame), as of `stamp`.
    ResetOdometer { pose: Isometry3<f64>, stamp: Stamp, reason: ResetReason },
}

/// What happened inside, for the run's event log.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum LocEvent {
    FrameSet {
        t_s: f64,
    },
    OdometerReset {
        t_s: f64,
        reason: ResetReason,
    },
    /// The filter took the odometer's frame afresh (after a reset, or after a run of rejections).
    OdometerFrame {
        t_s: f64,
        anchor: u32,
    },
    ScanRejected {
        t_s: f64,
        chi2: f64,
    },
    FixRejected {
        t_s: f64,
        innovation_m: f64,
        chi2: f64,
    },
    RtkLost {
        t_s: f64,
    },
    RtkReturned {
        t_s: f64,
        innovation_m: f64,
    },
    Rejoined {
        t_s: f64,
        innovation_m: f64,
    },
    /// The filter's yaw was re-anchored on INS headings that agreed with each other and not with it.
    HeadingRejoined {
        t_s: f64,
        innovation_deg: f64,
    },
    /// The estimate was re-anchored along its lane on rows' ends that agreed with each other and
    /// not with it (the shift along the lane, m).
    RowEndRejoined {
        t_s: f64,
        innovation_m: f64,
    },
    SourceChanged {
        t_s: f64,
        from: PoseSource,
        to: PoseSource,
    },
}

/// Where a method puts its actions and events.
#[derive(Debug, Default)]
pub struct Outbox {
    pub actions: Vec<Action>,
    pub events: Vec<LocEvent>,
}

/// A method's answer for `pose_at`.
#[derive(Debug, Clone)]
pub struct Estimate {
    pub pose: Pose2,
    pub z_m: f64,
    pub covariance: Matrix3<f64>,
    pub source: PoseSource,
    pub speed_mps: f64,
    pub yaw_rate_radps: f64,
    pub reasons: Vec<HealthReason>,
    /// The method has nothing current to go on.
    pub lost: bool,
}

/// What a method has learnt of the vehicle's own calibration: each value with its σ.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Calibration {
    /// The LiDAR's yaw on the chassis beyond `[vehicle] lidar_rotation_deg` (°).
    pub lidar_yaw_deg: [f64; 2],
    /// The antenna's and the LiDAR's places beyond `[vehicle]`'s, vehicle frame x and y (m), and σ.
    pub antenna_m: [[f64; 2]; 2],
    pub lidar_m: [[f64; 2]; 2],
    /// The chassis' turn over the tracks' (their difference over the gauge), and its speed over
    /// theirs (their slip).
    pub track_turn_scale: [f64; 2],
    pub track_speed_scale: [f64; 2],
}

impl Calibration {
    /// Rounded to what a report shows (0.1 mm, 0.001°, 1e-5).
    pub fn rounded(&self) -> Calibration {
        let r = |v: f64, q: f64| (v / q).round() * q;
        let pair = |v: [[f64; 2]; 2]| v.map(|a| a.map(|x| r(x, 1e-4)));
        Calibration {
            lidar_yaw_deg: self.lidar_yaw_deg.map(|x| r(x, 1e-3)),
            antenna_m: pair(self.antenna_m),
            lidar_m: pair(self.lidar_m),
            track_turn_scale: self.track_turn_scale.map(|x| r(x, 1e-5)),
            track_speed_scale: self.track_speed_scale.map(|x| r(x, 1e-5)),
        }
    }
}

/// A localization method; all in the navigation frame.
pub trait Estimator: Send {
    fn fix(&mut self, f: &FixObs, out: &mut Outbox);
    fn odom(&mut self, o: &OdomObs, out: &mut Outbox);
    fn imu(&mut self, s: &ImuSample);
    fn tracks(&mut self, t: Stamp, speed_mps: f64, turn_radps: f64);
    fn row_end(&mut self, now: Stamp, out: &mut Outbox);
    fn estimate(&mut self, now: Stamp, out: &mut Outbox) -> Estimate;
    /// What the method has learnt of the vehicle's calibration, if it learns any.
    fn calibration(&self) -> Option<Calibration> {
        None
    }
    /// The route's lanes, for a method that measures the vehicle against their rows.
    fn lanes(&mut self, _lanes: &[Lane]) {}
}

/// Everything the localizer counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct LocalizerCounts {
    pub fixes: u64,
    pub fixes_without_position: u64,
    /// Fixes left out beyond `max_fix_rate_hz`.
    pub fixes_thinned: u64,
    pub scans: u64,
    pub imu_samples: u64,
    pub track_samples: u64,
    pub row_ends: u64,
    pub odometer_resets: u64,
    /// Messages with a value that is not a finite number, ignored.
    pub refused_inputs: u64,
}

/// The localizer; see the module docs.
pub struct Localizer {
    config: LocalizerConfig,
    mounting: Mounting,
    track_centre_distance_m: f64,
    zone: ZoneChoice,
    time_base: Option<TimeBase>,
    frame: Option<NavFrame>,
    method: Option<Box<dyn Estimator>>,
    last_fix: Option<(Stamp, FixQuality)>,
    /// Measurement time of the last fix handed to the method.
    last_used_fix: Option<Stamp>,
    last_scan: Option<Stamp>,
    last_source: PoseSource,
    last_pose: Option<NavPose>,
    out: Outbox,
    counts: LocalizerCounts,
    lanes: Vec<Lane>,
}

impl Localizer {
    /// `time_base`: UTC of the stamps' zero, to date fixes by their time of day (without one, a fix
    /// is dated `fix_latency_s` before it was received).
    pub fn new(
        config: &LocalizerConfig,
        vehicle: &VehicleConfig,
        zone: ZoneChoice,
        time_base: Option<TimeBase>,
    ) -> Localizer {
        Localizer {
            config: config.clone(),
            mounting: Mounting::new(vehicle),
            track_centre_distance_m: vehicle.track_centre_distance_m,
            zone,
            time_base,
            frame: None,
            method: None,
            last_fix: None,
            last_used_fix: None,
            last_scan: None,
            last_source: PoseSource::None,
            last_pose: None,
            out: Outbox::default(),
            counts: LocalizerCounts::default(),
            lanes: Vec::new(),
        }
    }

    pub fn method(&self) -> Method {
        self.config.method
    }

    /// The navigation frame, once set up.
    pub fn frame(&self) -> Option<&NavFrame> {
        self.frame.as_ref()
    }

    pub fn counts(&self) -> LocalizerCounts {
        self.counts
    }

    /// What the method has learnt of the vehicle's calibration (`fused`), once it runs.
    pub fn calibration(&self) -> Option<Calibration> {
        self.method.as_ref().and_then(|m| m.calibration())
    }

    /// What the localizer wants done, oldest first.
    pub fn take_actions(&mut self) -> Vec<Action> {
        let actions = std::mem::take(&mut self.out.actions);
        self.counts.odometer_resets += actions.len() as u64;
        actions
    }

    pub fn take_events(&mut self) -> Vec<LocEvent> {
        std::mem::take(&mut self.out.events)
    }

    fn set_up(&mut self, fix: &GnssFix) {
        let Ok(frame) = NavFrame::set_up(fix, &self.mounting, self.zone) else { return };
        let time = fix_time(fix, self.time_base, self.config.fix_latency_s);
        // 1 ms of slack: a 10 Hz receiver's epochs are 100 ms apart to the millisecond
        let min_gap_ns = if self.config.max_fix_rate_hz > 0.0 { 1e9 / self.config.max_fix_rate_hz - 1e6 } else { 0.0 };
        if self.last_used_fix.is_some_and(|t| (time.as_nanos().saturating_sub(t.as_nanos()) as f64) < min_gap_ns) {
            self.counts.fixes_thinned += 1;
            return;
        }
        let Some(obs) = FixObs::new(fix, &frame, time, self.config.rtk_sigma_m) else { return };
        let (roll, pitch) = receiver_tilt(fix).unwrap_or((0.0, 0.0));
        let lever = self.mounting.antenna_level_m(roll, pitch);
        let yaw = obs.yaw_rad.unwrap_or(0.0);
        let base = base_from_antenna(obs.antenna, yaw, &lever);
        let z = obs.antenna_z_m.unwrap_or(lever.z) - lever.z;
        let c = &self.config;
        let mut method: Box<dyn Estimator> = match c.method {
            Method::Fused => Box::new(fused::Fused::new(c, self.mounting, time, base, obs.sigma_m, z)),
            Method::Paper => Box::new(paper::Paper::new(c, self.mounting, &obs, base, z)),
            Method::GnssInsAkf => Box::new(akf::Akf::new(c, self.mounting, time, base, obs.sigma_m)),
        };
        method.lanes(&self.lanes);
        self.frame = Some(frame);
        self.method = Some(method);
        self.out.events.push(LocEvent::FrameSet { t_s: time.as_secs_f64() });
        if c.method.uses_lidar() {
            let pose = self.mounting.lidar_of_base(base, z, roll, pitch);
            self.out.actions.push(Action::ResetOdometer { pose, stamp: time, reason: ResetReason::Setup });
            self.out.events.push(LocEvent::OdometerReset { t_s: time.as_secs_f64(), reason: ResetReason::Setup });
        }
    }

    pub fn handle_fix(&mut self, fix: &GnssFix) {
        self.counts.fixes += 1;
        let finite = |v: Option<f64>| v.is_none_or(f64::is_finite);
        let position_finite = fix.position.is_none_or(|p| p.lat_deg.is_finite() && p.lon_deg.is_finite());
        if !(position_finite
            && finite(fix.height_m)
            && finite(fix.heading_true_deg)
            && finite(fix.pitch_deg)
            && finite(fix.roll_deg)
            && finite(fix.horizontal_sigma_m)
            && fix.velocity_enu_mps.is_none_or(|v| v.iter().all(|c| c.is_finite())))
        {
            self.counts.refused_inputs += 1;
            return;
        }
        self.last_fix = Some((fix.stamp, fix.quality));
        let Some(frame) = self.frame else {
            if can_set_up(fix) {
                self.set_up(fix);
            }
            return;
        };
        let time = fix_time(fix, self.time_base, self.config.fix_latency_s);
        // 1 ms of slack: a 10 Hz receiver's epochs are 100 ms apart to the millisecond
        let min_gap_ns = if self.config.max_fix_rate_hz > 0.0 { 1e9 / self.config.max_fix_rate_hz - 1e6 } else { 0.0 };
        if self.last_used_fix.is_some_and(|t| (time.as_nanos().saturating_sub(t.as_nanos()) as f64) < min_gap_ns) {
            self.counts.fixes_thinned += 1;
            return;
        }
        let Some(obs) = FixObs::new(fix, &frame, time, self.config.rtk_sigma_m) else {
            self.counts.fixes_without_position += 1;
            return;
        };
        self.last_used_fix = Some(time);
        if let Some(m) = self.method.as_mut() {
            m.fix(&obs, &mut self.out);
        }
    }

    pub fn handle_odom(&mut self, odom: &OdomPose) {
        self.counts.scans += 1;
        let p = &odom.pose;
        if !(p.translation.vector.iter().all(|v| v.is_finite()) && p.rotation.coords.iter().all(|v| v.is_finite())) {
            self.counts.refused_inputs += 1;
            return;
        }
        self.last_scan = Some(odom.stamp);
        if let Some(m) = self.method.as_mut() {
            m.odom(&OdomObs::new(odom, &self.mounting), &mut self.out);
        }
    }

    pub fn handle_imu(&mut self, s: &ImuSample) {
        self.counts.imu_samples += 1;
        if !s.gyro_radps.iter().chain(&s.accel_mps2).all(|v| v.is_finite()) {
            self.counts.refused_inputs += 1;
            return;
        }
        if let Some(m) = self.method.as_mut() {
            m.imu(s);
        }
    }

    /// Track speeds at `stamp`, measured by the driver or, without telemetry, as commanded.
    pub fn handle_tracks(&mut self, stamp: Stamp, tracks: TrackSpeeds) {
        self.counts.track_samples += 1;
        let v = 0.5 * (tracks.left_mps + tracks.right_mps);
        let w = (tracks.right_mps - tracks.left_mps) / self.track_centre_distance_m;
        if let Some(m) = self.method.as_mut()
            && v.is_finite()
            && w.is_finite()
        {
            m.tracks(stamp, v, w);
        }
    }

    /// The route's lanes in the navigation frame (once the frame is set up and the route put in it).
    pub fn set_lanes(&mut self, lanes: Vec<Lane>) {
        if let Some(m) = self.method.as_mut() {
            m.lanes(&lanes);
        }
        self.lanes = lanes;
    }

    /// The vehicle is at a row end (the end of a lane or the start of the next): the moment to
    /// re-anchor the odometer.
    pub fn row_end(&mut self, now: Stamp) {
        self.counts.row_ends += 1;
        if let Some(m) = self.method.as_mut() {
            m.row_end(now, &mut self.out);
        }
    }

    /// The pose at `now`.
    pub fn pose_at(&mut self, now: Stamp) -> NavPose {
        let age = |t: Option<Stamp>| t.map(|t| now.saturating_since(t).as_secs_f64());
        let fix_age_s = age(self.last_fix.map(|f| f.0));
        let scan_age_s = age(self.last_scan);
        let fix_quality = self.last_fix.map_or(FixQuality::NoFix, |f| f.1);
        let Some(method) = self.method.as_mut() else {
            return NavPose {
                stamp: now,
                fix_quality,
                fix_age_s,
                scan_age_s,
                health: Health::Lost,
                reasons: vec![HealthReason::NoFrame],
                ..NavPose::default()
            };
        };
        let e = method.estimate(now, &mut self.out);
        let silent = 2.0 * self.config.max_input_age_s;
        let mut reasons = e.reasons;
        if fix_age_s.is_none_or(|a| a > silent) {
            reasons.push(HealthReason::GnssSilent);
        }
        if self.config.method.uses_lidar() && scan_age_s.is_none_or(|a| a > silent) {
            reasons.push(HealthReason::LidarSilent);
        }
        let c = e.covariance;
        let mut pose = NavPose {
            stamp: now,
            x_m: e.pose.x_m,
            y_m: e.pose.y_m,
            z_m: e.z_m,
            yaw_rad: e.pose.yaw_rad,
            speed_mps: e.speed_mps,
            yaw_rate_radps: e.yaw_rate_radps,
            covariance: [
                [c[(0, 0)], c[(0, 1)], c[(0, 2)]],
                [c[(1, 0)], c[(1, 1)], c[(1, 2)]],
                [c[(2, 0)], c[(2, 1)], c[(2, 2)]],
            ],
            source: e.source,
            fix_quality,
            fix_age_s,
            scan_age_s,
            health: Health::Ok,
            reasons: Vec::new(),
        };
        // in a lane of the route, with the rows measured, the health is the uncertainty across it
        // (along it, at most four times the limit): the rows hold the vehicle across, and along it
        // an error only shifts where the turn begins
        let radius = pose.position_sigma95_m();
        let lane = self
            .config
            .uses_rows()
            .then(|| geometry::lane_at(&self.lanes, nalgebra::Vector2::new(pose.x_m, pose.y_m), pose.yaw_rad))
            .flatten();
        let sigma95 = match lane {
            Some(in_lane) => {
                let (_, across) = pose.position_sigma95_along_across_m((in_lane.dir.x, in_lane.dir.y));
                across.max(0.25 * radius)
            }
            None => radius,
        };
        let finite = [pose.x_m, pose.y_m, pose.yaw_rad].iter().all(|v| v.is_finite()) && sigma95.is_finite();
        if sigma95 > self.config.degraded_sigma95_m || !finite {
            reasons.push(HealthReason::Uncertain);
        }
        reasons.sort();
        reasons.dedup();
        pose.health = if e.lost || !finite || sigma95 > self.config.lost_sigma95_m {
            Health::Lost
        } else if reasons.is_empty() {
            Health::Ok
        } else {
            Health::Degraded
        };
        pose.reasons = reasons;
        if pose.source != self.last_source {
            self.out.events.push(LocEvent::SourceChanged {
                t_s: now.as_secs_f64(),
                from: self.last_source,
                to: pose.source,
            });
            self.last_source = pose.source;
        }
        self.last_pose = Some(pose.clone());
        pose
    }
}

#[cfg(test)]
mod tests {
    use super::testbed::Drive;
    use super::*;

    fn localizer(method: Method) -> Localizer {
        let c = LocalizerConfig { method, ..LocalizerConfig::default() };
        Localizer::new(&c, &VehicleConfig::default(), ZoneChoice::Auto, None)
    }

    /// Feeds `seconds` of `drive` (IMU 100 Hz, RTK fixes 10 Hz, odometer 10 Hz, tracks 20 Hz) and
    /// returns the worst error of the 4 Hz poses.
    fn worst_error(l: &mut Localizer, drive: &Drive, seconds: f64) -> f64 {
        let mut worst: f64 = 0.0;
        for k in 0..=(seconds * 100.0) as u64 {
            let t = k as f64 * 0.01;
            l.handle_imu(&drive.imu(t));
            if k % 10 == 0 {
                l.handle_fix(&drive.fix(t, FixQuality::RtkFixed, [0.0, 0.0], 0.01));
                l.handle_odom(&drive.odom(t, Pose2::default(), 1));
            }
            if k % 5 == 0 {
                l.handle_tracks(Stamp::from_secs_f64(t), drive.tracks(t));
            }
            if k % 25 == 0 && k > 100 {
                let p = l.pose_at(Stamp::from_secs_f64(t));
                let truth = drive.pose(t);
                worst = worst.max((p.x_m - truth.x_m).hypot(p.y_m - truth.y_m));
            }
        }
        worst
    }

    #[test]
    fn every_method_follows_an_exactly_measured_vehicle() {
        for method in Method::ALL {
            for turn in [0.0, 0.1] {
                let mut l = localizer(method);
                let drive = Drive::new(0.3, turn);
                let worst = worst_error(&mut l, &drive, 20.0);
                // the paper's switch uses the latest fix as it is: 50 ms old at 10 Hz, up to 4.5 cm behind
                let limit = if method == Method::Paper { 0.05 } else { 0.01 };
                assert!(worst < limit, "{method}, turning at {turn} rad/s: {worst} m");
            }
        }
    }

    /// An exact fix at `t`: RTK fixed, but float during `float` (s).
    fn float_during(drive: &Drive, float: std::ops::Range<f64>, t: f64) -> Option<GnssFix> {
        let q = if float.contains(&t) { FixQuality::RtkFloat } else { FixQuality::RtkFixed };
        Some(drive.fix(t, q, [0.0, 0.0], 0.01))
    }

    /// One second of inputs at 100 Hz: IMU every step, a fix and an odometer pose every 10th, track
    /// speeds every 5th; `fix(t)` and `odom(t)` say what the devices report (None: nothing).
    struct Feed<'a> {
        drive: &'a Drive,
        fix: &'a dyn Fn(f64) -> Option<GnssFix>,
        odom: &'a dyn Fn(f64) -> Option<OdomPose>,
    }

    /// Runs `feed` from `from_s` to `to_s`; returns (t, pose, truth) at 4 Hz.
    fn run(l: &mut Localizer, feed: &Feed, from_s: f64, to_s: f64) -> Vec<(f64, NavPose, Pose2)> {
        let mut out = Vec::new();
        let (k0, k1) = ((from_s * 100.0).round() as u64, (to_s * 100.0).round() as u64);
        for k in k0..k1 {
            let t = k as f64 * 0.01;
            l.handle_imu(&feed.drive.imu(t));
            if k % 10 == 0 {
                l_feed(l, feed.fix, feed.odom, t);
            }
            if k % 5 == 0 {
                l.handle_tracks(Stamp::from_secs_f64(t), feed.drive.tracks(t));
            }
            if k % 25 == 0 {
                let p = l.pose_at(Stamp::from_secs_f64(t));
                out.push((t, p, feed.drive.pose(t)));
            }
        }
        out
    }

    /// `fused` on `drive` with 20 s of RTK fixes, then 60 s of single fixes (the net), the odometer
    /// exact throughout: the yaw's variance at the end (rad²).
    fn yaw_var_after_net(drive: Drive, config: LocalizerConfig) -> f64 {
        let fix = |t: f64| {
            let q = if t < 20.0 { FixQuality::RtkFixed } else { FixQuality::Single };
            Some(drive.fix(t, q, [0.0, 0.0], if t < 20.0 { 0.01 } else { 1.5 }))
        };
        let odom = |t: f64| Some(drive.odom(t, Pose2::default(), 1));
        let c = LocalizerConfig { method: Method::Fused, ..config };
        let mut l = Localizer::new(&c, &VehicleConfig::default(), ZoneChoice::Auto, None);
        let out = run(&mut l, &Feed { drive: &drive, fix: &fix, odom: &odom }, 0.0, 80.0);
        out.last().map_or(f64::NAN, |(_, p, _)| p.covariance[2][2])
    }

    fn error(p: &NavPose, truth: &Pose2) -> f64 {
        (p.x_m - truth.x_m).hypot(p.y_m - truth.y_m)
    }

    /// A small deterministic noise in [−1, 1].
    fn noise(k: f64) -> f64 {
        ((k * 12.9898).sin() * 43_758.545).fract() * 2.0 - 1.0
    }

    /// A fix of `drive` at `t` with a deterministic noise: RTK fixed (1 cm) while `rtk`, otherwise
    /// `quality` with `error_m` of noise and `sigma_m` reported.
    fn noisy_fix(
        drive: &Drive,
        t: f64,
        rtk: bool,
        (quality, error_m, sigma_m): (FixQuality, f64, f64),
    ) -> Option<GnssFix> {
        let (q, e, sigma) = if rtk { (FixQuality::RtkFixed, 0.01, 0.01) } else { (quality, error_m, sigma_m) };
        Some(drive.fix(t, q, [e * noise(t), e * noise(t + 0.5)], sigma))
    }

    /// The odometer's frame drifts sideways by 3 mm per second and turns by 0.01° per second.
    fn drifting(t: f64) -> Pose2 {
        let d = (t - 20.0).max(0.0);
        Pose2::new(0.0, 0.003 * d, (0.01 * d).to_radians())
    }

    /// What a scan sees of the rows of a lane along the x axis with the chassis at `pose`: the
    /// lane's centre line (y = 0) from the LiDAR, and its direction.
    fn rows_of_lane_along_x(drive: &Drive, pose: Pose2, noise_m: f64) -> crate::msg::Rows {
        let l = drive.mounting.lidar_xy();
        let (s, c) = pose.yaw_rad.sin_cos();
        let y = pose.y_m + s * l.x + c * l.y;
        let row = |offset_m: f64| crate::msg::Row {
            offset_m,
            trees: 10,
            first_m: -8.0,
            last_m: 8.0,
            more_ahead: false,
            more_behind: false,
        };
        crate::msg::Rows {
            heading_rad: -pose.yaw_rad,
            left: Some(row(1.75 - y)),
            right: Some(row(-1.75 - y)),
            centre_m: Some(-y + noise_m),
            covariance: [[0.015_f64.powi(2), 0.0], [0.0, 0.3_f64.to_radians().powi(2)]],
            residual_m: 0.05,
            reach_m: 10.0,
        }
    }

    /// RTK for 20 s, then 100 s of float fixes a metre off (ignored) while the odometer's frame
    /// drifts sideways and turns: without the rows the estimate goes with the odometer, more than
    /// 0.1 m off across the lane by the end; with them it stays within 7 cm (a quarter of that), its
    /// covariance across the lane holds the error, and the pose is never lost.
    #[test]
    fn the_rows_hold_the_vehicle_across_its_lane_where_rtk_is_out_and_the_odometer_drifts() {
        let drive = Drive::new(0.3, 0.0);
        let fix = |t: f64| noisy_fix(&drive, t, t < 20.0, (FixQuality::RtkFloat, 1.0, 0.5));
        let odom = |t: f64| {
            // sideways 0.5 mm/s and turning 0.004°/s: within a few times the configured drift
            let d = (t - 20.0).max(0.0);
            let mut o = drive.odom(t, Pose2::new(0.0, 0.0005 * d, (0.004 * d).to_radians()), 1);
            o.rows = Some(rows_of_lane_along_x(&drive, drive.pose(t), 0.01 * noise(t + 0.25)));
            Some(o)
        };
        let mut worst = [0.0_f64; 2];
        for rows in [false, true] {
            let c = LocalizerConfig { method: Method::Fused, rows, ..LocalizerConfig::default() };
            let mut l = Localizer::new(&c, &VehicleConfig::default(), ZoneChoice::Auto, None);
            l.set_lanes(vec![geometry::Lane {
                start: nalgebra::Vector2::new(-5.0, 0.0),
                end: nalgebra::Vector2::new(300.0, 0.0),
            }]);
            let out = run(&mut l, &Feed { drive: &drive, fix: &fix, odom: &odom }, 0.0, 120.0);
            let after: Vec<_> = out.iter().filter(|(t, ..)| *t >= 20.0).collect();
            worst[usize::from(rows)] = after.iter().map(|(_, p, tr)| (p.y_m - tr.y_m).abs()).fold(0.0, f64::max);
            if rows {
                for (t, p, tr) in &after {
                    let e = (p.y_m - tr.y_m).abs();
                    let sd = p.covariance[1][1].sqrt();
                    assert!(e <= 2.5 * sd + 0.005, "t {t}: {e} m across, σ {sd}");
                    assert_ne!(p.health, Health::Lost, "t {t}");
                }
            }
        }
        assert!(worst[0] > 0.1, "without the rows: {} m across", worst[0]);
        assert!(worst[1] < 0.07 && worst[1] < 0.25 * worst[0], "with the rows: {} m across", worst[1]);
    }

    /// RTK for 20 s, then none (float fixes a metre off, ignored) while the odometer measures every
    /// distance in the lane 5 % short, beyond its configured scale σ: the estimate falls behind along it,
    /// more certain of itself than it should be, so the rows' end — seen from 4.5 m before the lane's
    /// end at x = 40 m — fails its gate; ends that agree with each other for a few seconds re-anchor
    /// it there, and the estimate is then within 0.2 m along, its covariance holding the error.
    #[test]
    fn row_ends_that_agree_with_each_other_pull_over_an_estimate_that_drifted_along_the_lane() {
        let drive = Drive::new(0.3, 0.0);
        let lane_end = 40.0;
        let fix = |t: f64| noisy_fix(&drive, t, t < 20.0, (FixQuality::RtkFloat, 1.0, 0.5));
        let odom = |t: f64| {
            // short in the lane, beside the trees (a corridor); exact on the headland beyond
            let short = 0.05 * drive.speed_mps * (t.min(lane_end / drive.speed_mps) - 20.0).max(0.0);
            let mut o = drive.odom(t, Pose2::new(-short, 0.0, 0.0), 1);
            let truth = drive.pose(t);
            let mut rows = rows_of_lane_along_x(&drive, truth, 0.0);
            let lidar_x = truth.x_m + drive.mounting.lidar_xy().x;
            for row in [&mut rows.left, &mut rows.right].into_iter().flatten() {
                row.last_m = row.last_m.min(lane_end - lidar_x);
            }
            o.rows = Some(rows);
            Some(o)
        };
        // the lanes' ends known to 0.15 m (surveyed), so that the ends' gate is what refuses them
        let c = LocalizerConfig {
            method: Method::Fused,
            rows: true,
            lane_overrun_sigma_m: 0.15,
            ..LocalizerConfig::default()
        };
        let mut l = Localizer::new(&c, &VehicleConfig::default(), ZoneChoice::Auto, None);
        l.set_lanes(vec![geometry::Lane {
            start: nalgebra::Vector2::new(-5.0, 0.0),
            end: nalgebra::Vector2::new(lane_end, 0.0),
        }]);
        let out = run(&mut l, &Feed { drive: &drive, fix: &fix, odom: &odom }, 0.0, 150.0);
        let along =
            |t0: f64| out.iter().find(|(t, ..)| *t >= t0).map(|(_, p, tr)| (p.x_m - tr.x_m, p.covariance[0][0].sqrt()));
        let (before, sd_before) = along(115.0).expect("a pose at 115 s");
        assert!(before < -1.0 && before.abs() > 10.0 * sd_before, "before the end: {before} m along, σ {sd_before}");
        // the correction is given back to the output at the configured rate, its remainder part of
        // the covariance: honest from the moment it is made, and done 25 s later
        for (t, p, tr) in out.iter().filter(|(t, ..)| *t >= 123.0) {
            let (e, sd) = (p.x_m - tr.x_m, p.covariance[0][0].sqrt());
            assert!(e.abs() <= 2.5 * sd + 0.02, "t {t}: {e} m along, σ {sd}");
        }
        let (after, _) = along(149.0).expect("a pose at 149 s");
        assert!(after.abs() < 0.2, "after the end: {after} m along");
    }

    #[test]
    fn rtk_returning_after_the_net_pulls_the_estimate_over_without_a_jump() {
        let drive = Drive::new(0.3, 0.0);
        let fix = |t: f64| noisy_fix(&drive, t, !(20.0..50.0).contains(&t), (FixQuality::RtkFloat, 0.5, 0.3));
        let odom = |t: f64| Some(drive.odom(t, drifting(t.min(50.0)), 1));
        let mut l = localizer(Method::Fused);
        let out = run(&mut l, &Feed { drive: &drive, fix: &fix, odom: &odom }, 0.0, 80.0);
        // under the net the drift shows: 0.16 m by the end of it — 1 % of the distance sideways, far
        // beyond the configured drift, so the returning fixes fail the gate at first
        let at_50 = out.iter().find(|(t, ..)| *t >= 49.9).unwrap();
        assert!(error(&at_50.1, &at_50.2) > 0.05, "{}", error(&at_50.1, &at_50.2));
        let mut worst_excess: f64 = 0.0;
        for w in out.windows(2) {
            let moved = (w[1].1.x_m - w[0].1.x_m).hypot(w[1].1.y_m - w[0].1.y_m);
            let truth = (w[1].2.x_m - w[0].2.x_m).hypot(w[1].2.y_m - w[0].2.y_m);
            worst_excess = worst_excess.max(moved - truth);
        }
        assert!(worst_excess <= 0.02, "the estimate jumped {worst_excess} m beyond the truth's motion");
        // and it is pulled over: once the fixes have agreed with each other for `rtk_rejoin_s` (10 s)
        // the estimate is re-anchored on them, and within 2 cm 16 s after RTK is back
        let late: f64 = out.iter().filter(|(t, ..)| *t >= 66.0).map(|(_, p, tr)| error(p, tr)).fold(0.0, f64::max);
        assert!(late < 0.02, "{late}");
        let events = l.take_events();
        assert!(events.iter().any(|e| matches!(e, LocEvent::Rejoined { .. })), "{events:?}");
    }

    /// The odometer measures every distance 0.5 % short (a row is a corridor). Without RTK the
    /// frame's drift alone would put the estimate 0.15 m behind after 30 m; the scale is learnt while
    /// RTK is good, the estimate under the net stays within 3 cm, and its ellipse still holds the truth.
    #[test]
    fn the_odometers_scale_is_learnt_under_rtk_and_used_under_the_net() {
        let drive = Drive::new(0.3, 0.0);
        let fix = |t: f64| noisy_fix(&drive, t, t < 200.0, (FixQuality::Dgps, 0.5, 0.3));
        // straight along x: the short-measured pose is the true one moved back by 0.5 % of x
        let odom = |t: f64| Some(drive.odom(t, Pose2::new(-0.005 * drive.pose(t).x_m, 0.0, 0.0), 1));
        let mut l = localizer(Method::Fused);
        let out = run(&mut l, &Feed { drive: &drive, fix: &fix, odom: &odom }, 0.0, 300.0);
        let under_net: Vec<_> = out.iter().filter(|(t, ..)| *t >= 200.0).collect();
        let worst = under_net.iter().map(|(_, p, tr)| error(p, tr)).fold(0.0, f64::max);
        assert!(worst < 0.03, "30 m under the net: {worst} m off");
        let outside = under_net.iter().filter(|(_, p, tr)| error(p, tr) > p.position_sigma95_m()).count();
        assert_eq!(outside, 0, "the ellipse missed the truth in {outside} of {} epochs", under_net.len());
        // and the covariance is not blown up to get there: σ95 after 30 m stays under 0.15 m
        let last = under_net.last().unwrap();
        assert!(last.1.position_sigma95_m() < 0.15, "{}", last.1.position_sigma95_m());
    }

    /// A straight lane under the net, the gyro's rate noisy (±0.4°/s a sample, zero mean, as a MEMS gyro at
    /// 100 Hz): the noise is no turn, and the yaw's σ grows as it does with a quiet gyro.
    #[test]
    fn gyro_noise_on_a_straight_lane_is_not_counted_as_turning() {
        let yaw_sigma_after_net = |gyro_noise_radps: f64| {
            let drive = Drive { gyro_noise_radps, ..Drive::new(0.3, 0.0) };
            yaw_var_after_net(drive, LocalizerConfig::default()).sqrt().to_degrees()
        };
        let (quiet, noisy) = (yaw_sigma_after_net(0.0), yaw_sigma_after_net(0.007));
        assert!(noisy < 1.1 * quiet, "60 s under the net: yaw σ {noisy}° with a noisy gyro, {quiet}° with a quiet one");
    }

    #[test]
    fn steering_wobble_is_not_counted_as_turning_and_a_sustained_turn_is() {
        let defaults = LocalizerConfig::default;
        let straight = yaw_var_after_net(Drive::new(0.3, 0.0), defaults());
        // a tracker's steering: ±1.5° of heading every 4 s, 1.4°/s at most, undone as it is made
        let wobbling = yaw_var_after_net(Drive { wobble_rad: 1.5f64.to_radians(), ..Drive::new(0.3, 0.0) }, defaults());
        let deg = |v: f64| v.sqrt().to_degrees();
        assert!(wobbling < 1.2 * straight, "yaw σ {:.3}° wobbling, {:.3}° straight", deg(wobbling), deg(straight));
        // a sustained turn (6 rad in the 60 s) is counted: the drift per radian widens the yaw
        // (without that term the turning drive's σ is the straight one's)
        let turning = yaw_var_after_net(Drive::new(0.3, 0.1), defaults());
        let no_turn_term = LocalizerConfig { odom_drift_yaw_deg_per_sqrt_rad: 0.0, ..defaults() };
        let turning_without = yaw_var_after_net(Drive::new(0.3, 0.1), no_turn_term);
        assert!(turning_without < 1.2 * straight, "{:.3}° {:.3}°", deg(turning_without), deg(straight));
        assert!(turning > 6.0 * straight, "yaw σ {:.3}° turning, {:.3}° straight", deg(turning), deg(straight));
    }

    #[test]
    fn fixed_fixes_a_metre_off_do_not_move_the_estimate() {
        let drive = Drive::new(0.3, 0.02);
        for offset in [0.5, 0.7, 1.0] {
            let fix = |t: f64| {
                let wrong = (30.0..36.0).contains(&t);
                let float = (36.0..38.0).contains(&t);
                let e = if wrong { [0.6 * offset, -0.8 * offset] } else { [0.01 * noise(t), 0.01 * noise(t + 0.3)] };
                let q = if float { FixQuality::RtkFloat } else { FixQuality::RtkFixed };
                Some(drive.fix(t, q, e, 0.01))
            };
            let odom = |t: f64| Some(drive.odom(t, Pose2::default(), 1));
            let mut l = localizer(Method::Fused);
            let out = run(&mut l, &Feed { drive: &drive, fix: &fix, odom: &odom }, 0.0, 50.0);
            let worst = out.iter().filter(|(t, ..)| *t >= 29.0).map(|(_, p, tr)| error(p, tr)).fold(0.0, f64::max);
            assert!(worst < 0.10, "a wrong fix {offset} m off moved the estimate {worst} m");
            assert!(worst < 0.03, "{offset}: {worst}");
            let rejected = l.take_events().iter().filter(|e| matches!(e, LocEvent::FixRejected { .. })).count();
            assert!(rejected >= 55, "{rejected}");
        }
    }

    #[test]
    fn the_odometers_scan_to_scan_noise_and_a_jump_do_not_reach_the_tracker() {
        // under the net: along-track noise of 2.5 cm a scan (an implied speed 0.3 ± 0.35 m/s), and a
        // 0.58 m jump after a burst of lost packets at 40 s
        let drive = Drive::new(0.3, 0.0);
        let fix = |t: f64| {
            let rtk = t < 20.0;
            let q = if rtk { FixQuality::RtkFixed } else { FixQuality::Dgps };
            Some(drive.fix(t, q, if rtk { [0.0, 0.0] } else { [0.8, 0.4] }, if rtk { 0.01 } else { 0.6 }))
        };
        let odom = |t: f64| {
            let jump = if (40.0..40.05).contains(&t) { 0.58 } else { 0.0 };
            let along = 0.025 * noise(t) + jump;
            let mut o = drive.odom(t, Pose2::default(), 1);
            o.pose.translation.vector.x += along;
            o.degenerate = true;
            o.weak_direction = Some([1.0, 0.0, 0.0]);
            Some(o)
        };
        let mut l = localizer(Method::Fused);
        let out = run(&mut l, &Feed { drive: &drive, fix: &fix, odom: &odom }, 0.0, 60.0);
        let mut speeds: Vec<f64> = out
            .windows(2)
            .filter(|w| w[0].0 >= 22.0)
            .map(|w| (w[1].1.x_m - w[0].1.x_m).hypot(w[1].1.y_m - w[0].1.y_m) / 0.25)
            .collect();
        speeds.sort_by(f64::total_cmp);
        let p95 = speeds[(speeds.len() as f64 * 0.95) as usize];
        assert!(p95 < 0.36, "implied speed p95 {p95} m/s at a true 0.3 m/s");
        let worst = out.iter().filter(|(t, ..)| *t >= 22.0).map(|(_, p, tr)| error(p, tr)).fold(0.0, f64::max);
        assert!(worst < 0.05, "{worst}");
    }

    #[test]
    fn the_gyro_and_the_tracks_carry_the_pose_through_failed_scans() {
        let drive = Drive::new(0.3, 0.05);
        let fix = |t: f64| {
            let q = if t < 20.0 { FixQuality::RtkFixed } else { FixQuality::Single };
            Some(drive.fix(t, q, if t < 20.0 { [0.0, 0.0] } else { [1.0, -1.0] }, if t < 20.0 { 0.01 } else { 1.5 }))
        };
        let odom = |t: f64| {
            let mut o = drive.odom(t, Pose2::default(), 1);
            o.predicted_only = (25.0..28.0).contains(&t);
            Some(o)
        };
        let mut l = localizer(Method::Fused);
        let out = run(&mut l, &Feed { drive: &drive, fix: &fix, odom: &odom }, 0.0, 30.0);
        let worst = out.iter().filter(|(t, ..)| *t >= 20.0).map(|(_, p, tr)| error(p, tr)).fold(0.0, f64::max);
        assert!(worst < 0.02, "{worst}");
        let during = out.iter().find(|(t, ..)| (27.0..27.3).contains(t)).unwrap();
        assert_eq!(during.1.source, PoseSource::DeadReckoning);
    }

    #[test]
    fn a_row_end_resets_the_odometer_to_the_estimate_once_rtk_is_good() {
        let drive = Drive::new(0.3, 0.0);
        let fix = |t: f64| float_during(&drive, 10.0..20.0, t);
        let odom = |t: f64| Some(drive.odom(t, Pose2::default(), 1));
        let mut l = localizer(Method::Fused);
        let feed = Feed { drive: &drive, fix: &fix, odom: &odom };
        run(&mut l, &feed, 0.0, 5.0);
        let setup = l.take_actions();
        assert!(matches!(setup[..], [Action::ResetOdometer { reason: ResetReason::Setup, .. }]), "{setup:?}");
        l.row_end(Stamp::from_secs_f64(5.0));
        let actions = l.take_actions();
        let [Action::ResetOdometer { pose, reason: ResetReason::RowEnd, .. }] = actions[..] else {
            panic!("{actions:?}")
        };
        let want = drive.mounting.lidar_of_base(drive.pose(5.0), 0.0, 0.0, 0.0);
        assert!((pose.translation.vector - want.translation.vector).xy().norm() < 0.01, "{pose:?}");
        // a row end without RTK waits for it
        run(&mut l, &feed, 5.0, 12.0);
        l.row_end(Stamp::from_secs_f64(12.0));
        assert!(l.take_actions().is_empty());
        run(&mut l, &feed, 12.0, 20.5);
        assert!(l.take_actions().is_empty(), "still debouncing RTK's return");
        run(&mut l, &feed, 20.5, 23.0);
        let late = l.take_actions();
        assert!(matches!(late[..], [Action::ResetOdometer { reason: ResetReason::RowEnd, .. }]), "{late:?}");
    }

    /// A periodic re-anchoring throws the odometer's map away: not after the first float fix of an
    /// outage, though the last fixed one is less than 0.5 s old (the estimate's tick after it was
    /// such a moment), only once a fixed fix is used again.
    #[test]
    fn the_odometer_is_not_re_anchored_after_rtk_has_gone_float() {
        let drive = Drive::new(0.3, 0.0);
        // RTK fixed until just before the periodic re-anchoring is due (30 s after the set-up)
        let fix = |t: f64| float_during(&drive, 29.95..40.0, t);
        let odom = |t: f64| Some(drive.odom(t, Pose2::default(), 1));
        let mut l = localizer(Method::Fused);
        let feed = Feed { drive: &drive, fix: &fix, odom: &odom };
        run(&mut l, &feed, 0.0, 29.9);
        let setup = l.take_actions();
        let [Action::ResetOdometer { stamp, reason: ResetReason::Setup, .. }] = setup[..] else { panic!("{setup:?}") };
        assert!(stamp.as_secs_f64() < 0.05, "{stamp:?}");
        run(&mut l, &feed, 29.9, 40.0);
        let during = l.take_actions();
        assert!(during.is_empty(), "re-anchored after RTK went float: {during:?}");
        // RTK's return, debounced: then it is due
        run(&mut l, &feed, 40.0, 43.0);
        let after = l.take_actions();
        let [Action::ResetOdometer { stamp, reason: ResetReason::Periodic, .. }] = after[..] else {
            panic!("{after:?}")
        };
        assert!(stamp.as_secs_f64() >= 41.0, "{stamp:?}");
    }

    /// Without a gyro the pose's yaw between fixes is looser than that of an odometer frame RTK has
    /// pinned: the frame is not traded for a fresh one every `reanchor_interval_s` (only at row ends);
    /// with a gyro it is.
    #[test]
    fn without_a_gyro_the_odometer_is_not_re_anchored_periodically() {
        let drive = Drive::new(0.3, 0.0);
        let fix = |t: f64| float_during(&drive, 0.0..0.0, t);
        let odom = |t: f64| Some(drive.odom(t, Pose2::default(), 1));
        let reasons = |actions: Vec<Action>| -> Vec<ResetReason> {
            actions.into_iter().map(|Action::ResetOdometer { reason, .. }| reason).collect()
        };
        let mut with_gyro = localizer(Method::Fused);
        run(&mut with_gyro, &Feed { drive: &drive, fix: &fix, odom: &odom }, 0.0, 65.0);
        let periodic = ResetReason::Periodic;
        assert_eq!(reasons(with_gyro.take_actions()), [ResetReason::Setup, periodic, periodic]);
        let mut tracks_only = localizer(Method::Fused);
        for k in 0..6500u64 {
            let t = k as f64 * 0.01;
            if k % 10 == 0 {
                l_feed(&mut tracks_only, &fix, &odom, t);
            }
            if k % 5 == 0 {
                tracks_only.handle_tracks(Stamp::from_secs_f64(t), drive.tracks(t));
            }
        }
        assert_eq!(reasons(tracks_only.take_actions()), [ResetReason::Setup]);
    }

    /// A fix and the odometer's pose of the scan that ended 150 ms before `t`.
    fn l_feed(l: &mut Localizer, fix: &dyn Fn(f64) -> Option<GnssFix>, odom: &dyn Fn(f64) -> Option<OdomPose>, t: f64) {
        if let Some(f) = fix(t) {
            l.handle_fix(&f);
        }
        if t >= 0.15
            && let Some(o) = odom(t - 0.15)
        {
            l.handle_odom(&o);
        }
    }

    /// Without a gyro the yaw is carried by the tracks, whose difference overstates a skid-steered
    /// turn (the tracks slip): every INS heading then corrects the yaw a little, and those
    /// corrections must reach the tracker, not pile up in the output's smoothing.
    #[test]
    fn tracks_that_overstate_the_turn_do_not_hold_the_output_yaw_back() {
        let drive = Drive::new(0.3, 0.3);
        let mut l = localizer(Method::Fused);
        let mut worst = (0.0f64, 0.0f64);
        for k in 0..2000u64 {
            let t = k as f64 * 0.01;
            if k % 10 == 0 {
                l.handle_fix(&drive.fix(t, FixQuality::RtkFixed, [0.0, 0.0], 0.01));
                if t >= 0.15 {
                    l.handle_odom(&drive.odom(t - 0.15, Pose2::default(), 1));
                }
            }
            if k % 5 == 0 {
                let w = 1.3 * drive.turn_radps * 0.3;
                l.handle_tracks(Stamp::from_secs_f64(t), TrackSpeeds { left_mps: 0.3 - w, right_mps: 0.3 + w });
            }
            if k % 25 == 0 && t >= 5.0 {
                let p = l.pose_at(Stamp::from_secs_f64(t));
                let truth = drive.pose(t);
                worst.0 = worst.0.max(crate::geo::wrap_pi(p.yaw_rad - truth.yaw_rad).abs().to_degrees());
                worst.1 = worst.1.max(error(&p, &truth));
            }
        }
        assert!(worst.0 < 2.5 && worst.1 < 0.03, "yaw {:.2}°, position {:.3} m", worst.0, worst.1);
    }

    /// A straight drive shows nothing of where the antenna sits across the chassis: the filter
    /// must not believe it learnt it (its σ stays the configured one), and the chassis' own σ keeps
    /// that much (it is the antenna less a lever arm known to that σ). A drive that turns learns it.
    #[test]
    fn a_lever_arm_is_not_learnt_on_a_straight_line_and_the_pose_carries_its_sigma() {
        let sigma_after = |drive: &Drive| {
            let mut l = localizer(Method::Fused);
            let fix = |t: f64| Some(drive.fix(t, FixQuality::RtkFixed, [0.0, 0.0], 0.01));
            let odom = |t: f64| Some(drive.odom(t, Pose2::default(), 1));
            let poses = run(&mut l, &Feed { drive, fix: &fix, odom: &odom }, 0.0, 30.0);
            let c = l.calibration().unwrap();
            (c.antenna_m[1], poses.last().unwrap().1.position_sigma95_m())
        };
        let prior = LocalizerConfig::default().lever_arm_sigma_m;
        let (straight, sigma95) = sigma_after(&Drive::new(0.3, 0.0));
        assert!(straight.iter().all(|s| *s > 0.99 * prior), "learnt on a straight line: {straight:?}");
        assert!(sigma95 > 2.0 * prior, "the pose's σ95 {sigma95} m leaves out the lever arm's σ {prior} m");
        let (turning, _) = sigma_after(&Drive::new(0.3, 0.1));
        assert!(turning.iter().all(|s| *s < 0.9 * prior), "30 s of turning: {turning:?}");
    }

    #[test]
    fn without_a_good_fix_there_is_no_frame_and_the_pose_is_lost() {
        let drive = Drive::new(0.3, 0.0);
        let mut l = localizer(Method::Fused);
        l.handle_fix(&drive.fix(0.0, FixQuality::RtkFloat, [0.0, 0.0], 0.3));
        let p = l.pose_at(Stamp::from_secs_f64(0.1));
        assert_eq!((p.health, p.reasons.as_slice()), (Health::Lost, &[HealthReason::NoFrame][..]));
        assert!(l.frame().is_none());
        let mut f = drive.fix(0.2, FixQuality::RtkFixed, [0.0, 0.0], 0.01);
        f.heading_valid = false;
        l.handle_fix(&f);
        assert!(l.frame().is_none(), "no heading, no frame");
    }
}
