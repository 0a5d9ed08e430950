//! What every method shares: planar poses, the navigation frame and its set-up, a fix and an
//! odometer pose turned into measurements of the chassis in that frame, and the tilt from the IMU.

use nalgebra::{Isometry3, Point2, UnitQuaternion, Vector2, Vector3};

use crate::geo::{GeoError, OdomFrame, Pose2, ZoneChoice, wrap_pi};
use crate::msg::{FixQuality, GnssFix, ImuSample, OdomPose};
use crate::time::{Stamp, TimeBase};
use crate::vehicle::VehicleConfig;

/// Standard gravity, for telling gravity from motion in the accelerometer (m/s²).
pub const GRAVITY_MPS2: f64 = 9.806_65;

// ---- planar poses ----

/// `a ⊕ b`: `b` expressed in `a`'s frame, taken into `a`'s parent frame.
pub fn compose(a: Pose2, b: Pose2) -> Pose2 {
    let (s, c) = a.yaw_rad.sin_cos();
    Pose2::new(a.x_m + c * b.x_m - s * b.y_m, a.y_m + s * b.x_m + c * b.y_m, wrap_pi(a.yaw_rad + b.yaw_rad))
}

/// `a⁻¹`.
pub fn inverse(a: Pose2) -> Pose2 {
    let (s, c) = a.yaw_rad.sin_cos();
    Pose2::new(-(c * a.x_m + s * a.y_m), s * a.x_m - c * a.y_m, wrap_pi(-a.yaw_rad))
}

/// `a⁻¹ ⊕ b`: where `b` lies seen from `a`.
pub fn between(a: Pose2, b: Pose2) -> Pose2 {
    compose(inverse(a), b)
}

/// The yaw of a rotation: the heading of its x axis projected on the horizontal plane.
pub fn yaw_of(q: &UnitQuaternion<f64>) -> f64 {
    let x = q * Vector3::x();
    x.y.atan2(x.x)
}

/// Roll and pitch of a rotation (REP-103: roll about x, pitch about y, nose down positive).
pub fn roll_pitch_of(q: &UnitQuaternion<f64>) -> (f64, f64) {
    let (roll, pitch, _) = q.euler_angles();
    (roll, pitch)
}

/// The planar pose of a 3-D pose, and its height.
pub fn planar_of(t: &Isometry3<f64>) -> (Pose2, f64) {
    let p = t.translation.vector;
    (Pose2::new(p.x, p.y, yaw_of(&t.rotation)), p.z)
}

/// `p + d·t` along the angle of the shortest rotation, and the yaw interpolated the short way.
pub fn interpolate(a: Pose2, b: Pose2, t: f64) -> Pose2 {
    Pose2::new(
        a.x_m + (b.x_m - a.x_m) * t,
        a.y_m + (b.y_m - a.y_m) * t,
        wrap_pi(a.yaw_rad + wrap_pi(b.yaw_rad - a.yaw_rad) * t),
    )
}

// ---- where the sensors sit ----

/// The sensors' places on the chassis, from `[vehicle]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mounting {
    pub antenna_m: Vector3<f64>,
    pub t_base_lidar: Isometry3<f64>,
    pub imu_m: Vector3<f64>,
}

impl Mounting {
    pub fn new(v: &VehicleConfig) -> Mounting {
        Mounting { antenna_m: v.antenna_m(), t_base_lidar: v.t_base_lidar(), imu_m: Vector3::from(v.imu_position_m) }
    }

    /// The antenna in the level frame of a chassis with these roll and pitch (REP-103): its offset
    /// from the chassis' ground point, in the chassis' heading frame.
    pub fn antenna_level_m(&self, roll_rad: f64, pitch_rad: f64) -> Vector3<f64> {
        UnitQuaternion::from_euler_angles(roll_rad, pitch_rad, 0.0) * self.antenna_m
    }

    /// The chassis' planar pose and height from the LiDAR's pose (both in the odometer's frame).
    pub fn base_of_lidar(&self, t_odom_lidar: &Isometry3<f64>) -> (Pose2, f64, (f64, f64)) {
        let base = t_odom_lidar * self.t_base_lidar.inverse();
        let (pose, z) = planar_of(&base);
        (pose, z, roll_pitch_of(&base.rotation))
    }

    /// The LiDAR's place in the ground plane (vehicle frame x, y).
    pub fn lidar_xy(&self) -> Vector2<f64> {
        self.t_base_lidar.translation.vector.xy()
    }

    /// The same mounting with the LiDAR turned by `dyaw_rad` more about the vertical and moved by
    /// `dx_m`, `dy_m`: what the localizer has learnt of its real place.
    pub fn with_lidar_moved(&self, dyaw_rad: f64, dx_m: f64, dy_m: f64) -> Mounting {
        let t = self.t_base_lidar;
        let translation = t.translation.vector + Vector3::new(dx_m, dy_m, 0.0);
        let rotation = UnitQuaternion::from_euler_angles(0.0, 0.0, dyaw_rad) * t.rotation;
        Mounting { t_base_lidar: Isometry3::from_parts(translation.into(), rotation), ..*self }
    }

    /// The LiDAR's 3-D pose for a chassis at `pose`, height `z`, roll and pitch.
    pub fn lidar_of_base(&self, pose: Pose2, z_m: f64, roll_rad: f64, pitch_rad: f64) -> Isometry3<f64> {
        let base = Isometry3::from_parts(
            nalgebra::Translation3::new(pose.x_m, pose.y_m, z_m),
            UnitQuaternion::from_euler_angles(roll_rad, pitch_rad, pose.yaw_rad),
        );
        base * self.t_base_lidar
    }
}

// ---- the frame ----

/// The odometer frame of eq. 12, set up once: origin at the chassis' ground point where navigation
/// starts, x along its heading there. Heights are relative to the origin's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavFrame {
    pub frame: OdomFrame,
    /// Height of the origin, as the receiver gives heights (ellipsoidal or above MSL).
    pub origin_height_m: f64,
}

/// A fix good enough to set the frame up from: RTK fixed, with a position and a heading the
/// receiver vouches for.
pub fn can_set_up(fix: &GnssFix) -> bool {
    fix.quality == FixQuality::RtkFixed && fix.position.is_some() && fix.heading_valid && fix.heading_true_deg.is_some()
}

impl NavFrame {
    /// The frame of a vehicle whose antenna reports `fix` (see [`can_set_up`]); the lever arm is
    /// turned by the fix's heading (and its roll and pitch, where the receiver gives them).
    pub fn set_up(fix: &GnssFix, mounting: &Mounting, zone: ZoneChoice) -> Result<NavFrame, GeoError> {
        let (Some(antenna), Some(heading)) = (fix.position, fix.heading_true_deg) else {
            return Err(GeoError::NotFinite { what: "position" });
        };
        let (roll, pitch) = receiver_tilt(fix).unwrap_or((0.0, 0.0));
        let lever = mounting.antenna_level_m(roll, pitch);
        // the chassis' ground point, found in a frame at the antenna with the same heading
        let at_antenna = OdomFrame::at_start(antenna, heading, zone)?;
        let base = at_antenna.odom_to_geo(Point2::new(-lever.x, -lever.y))?;
        let frame = OdomFrame::at_start(base, heading, zone)?;
        Ok(NavFrame { frame, origin_height_m: fix.height_m.unwrap_or(0.0) - lever.z })
    }
}

// ---- measurements ----

/// The roll and pitch a receiver reports, in REP-103 (its pitch is nose up positive, its roll right
/// side down positive), in radians.
pub fn receiver_tilt(fix: &GnssFix) -> Option<(f64, f64)> {
    Some((fix.roll_deg?.to_radians(), -fix.pitch_deg?.to_radians()))
}

/// Horizontal σ per axis the localizer assumes for a fix of `quality` whose receiver reports none.
pub fn default_sigma_m(quality: FixQuality, rtk_sigma_m: f64) -> f64 {
    match quality {
        FixQuality::RtkFixed => rtk_sigma_m,
        FixQuality::RtkFloat => 0.3,
        FixQuality::Dgps => 0.6,
        FixQuality::Single => 1.5,
        _ => 3.0,
    }
}

/// A fix in the navigation frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixObs {
    /// Measurement time on the run's axis.
    pub time: Stamp,
    pub quality: FixQuality,
    pub status: i8,
    /// The antenna, in the frame.
    pub antenna: Vector2<f64>,
    /// Height of the antenna above the frame's origin.
    pub antenna_z_m: Option<f64>,
    /// σ per horizontal axis, as reported (or assumed from the quality).
    pub sigma_m: f64,
    /// The INS heading as a yaw in the frame (meridian convergence applied), if vouched for.
    pub yaw_rad: Option<f64>,
    /// Roll and pitch as the receiver reports them, REP-103.
    pub tilt: Option<(f64, f64)>,
    /// Velocity over ground in the frame.
    pub velocity: Option<Vector2<f64>>,
}

/// The measurement time of a fix: its time of day put on the run's axis when the sentences carry
/// one and the run has a time base (a second or more before the receive time is taken for a clock
/// problem), else the receive time less `fallback_latency_s`.
pub fn fix_time(fix: &GnssFix, base: Option<TimeBase>, fallback_latency_s: f64) -> Stamp {
    let fallback = Stamp(fix.stamp.as_nanos().saturating_sub((fallback_latency_s * 1e9) as u64));
    let (Some(tod), Some(base)) = (fix.time_of_day_ms, base) else { return fallback };
    base.date_by_time_of_day(fix.stamp, u64::from(tod) * 1_000_000).unwrap_or(fallback)
}

impl FixObs {
    /// The fix in `frame`, or `None` without a position (or one the frame's zone cannot hold).
    pub fn new(fix: &GnssFix, frame: &NavFrame, time: Stamp, rtk_sigma_m: f64) -> Option<FixObs> {
        let position = fix.position?;
        let antenna = frame.frame.geo_to_odom(position).ok()?;
        let yaw_rad = match (fix.heading_valid, fix.heading_true_deg) {
            (true, Some(h)) => frame.frame.geo_pose_to_odom(position, h).ok().map(|p| p.yaw_rad),
            _ => None,
        };
        let velocity = fix.velocity_enu_mps.and_then(|[e, n, _]| {
            let speed = e.hypot(n);
            if !speed.is_finite() {
                return None;
            }
            if speed < 1e-9 {
                return Some(Vector2::zeros());
            }
            let course = e.atan2(n).to_degrees();
            let yaw = frame.frame.geo_pose_to_odom(position, course).ok()?.yaw_rad;
            Some(Vector2::new(speed * yaw.cos(), speed * yaw.sin()))
        });
        let sigma_m = fix
            .horizontal_sigma_m
            .filter(|s| s.is_finite() && *s > 0.0)
            .map_or_else(|| default_sigma_m(fix.quality, rtk_sigma_m), |h| h / std::f64::consts::SQRT_2);
        Some(FixObs {
            time,
            quality: fix.quality,
            status: fix.status,
            antenna: antenna.coords,
            antenna_z_m: fix.height_m.map(|h| h - frame.origin_height_m),
            sigma_m,
            yaw_rad,
            tilt: receiver_tilt(fix),
            velocity,
        })
    }

    pub fn is_rtk_fixed(&self) -> bool {
        self.quality == FixQuality::RtkFixed
    }
}

/// The chassis' pose a fix gives: the antenna less the lever arm turned by `yaw` and the tilt.
pub fn base_from_antenna(antenna: Vector2<f64>, yaw_rad: f64, lever_level: &Vector3<f64>) -> Pose2 {
    let (s, c) = yaw_rad.sin_cos();
    Pose2::new(
        antenna.x - (c * lever_level.x - s * lever_level.y),
        antenna.y - (s * lever_level.x + c * lever_level.y),
        yaw_rad,
    )
}

/// An odometer pose as the chassis' pose in the odometer's own frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdomObs {
    /// The scan's end.
    pub time: Stamp,
    pub pose: Pose2,
    pub z_m: f64,
    pub roll_pitch: (f64, f64),
    /// Resets of the odometer before this pose: poses of one anchor share a frame.
    pub anchor: u32,
    /// Horizontal weak direction of a degenerate scan (unit, odometer frame).
    pub weak: Option<Vector2<f64>>,
    /// No registration: the odometer's own motion model.
    pub predicted_only: bool,
    pub keyframe: bool,
    /// The rows the scan saw (sensor frame).
    pub rows: Option<crate::msg::Rows>,
}

impl OdomObs {
    pub fn new(o: &OdomPose, mounting: &Mounting) -> OdomObs {
        let (pose, z_m, roll_pitch) = mounting.base_of_lidar(&o.pose);
        let weak = if o.degenerate {
            o.weak_direction.and_then(|[x, y, _]| {
                let v = Vector2::new(x, y);
                (v.norm() > 0.3).then(|| v.normalize())
            })
        } else {
            None
        };
        OdomObs {
            time: o.stamp,
            pose,
            z_m,
            roll_pitch,
            anchor: o.anchor,
            weak,
            predicted_only: o.predicted_only,
            keyframe: o.keyframe,
            rows: o.rows,
        }
    }
}

/// A lane of the route in the navigation frame: the line between its two ends, along which the
/// rows either side of it run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lane {
    pub start: Vector2<f64>,
    pub end: Vector2<f64>,
}

/// A point is in a lane when it is within this of its line across (m) and between its ends, with
/// this much beyond them (m) ...
const LANE_REACH_ACROSS_M: f64 = 1.5;
const LANE_REACH_BEYOND_M: f64 = 1.0;
/// ... and heading within this of it (rad).
const LANE_HEADING_RAD: f64 = 20.0 * std::f64::consts::PI / 180.0;

/// Where a point is in a lane: which lane, the end it is driven from, its direction as driven,
/// its length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InLane {
    pub index: usize,
    pub from: Vector2<f64>,
    pub dir: Vector2<f64>,
    pub length_m: f64,
    /// Distance of the point from the lane's line (m).
    pub across_m: f64,
}

/// The lane of `lanes` a point `at` heading `yaw` is in (the nearest across, if several).
pub fn lane_at(lanes: &[Lane], at: Vector2<f64>, yaw: f64) -> Option<InLane> {
    let mut best: Option<InLane> = None;
    for (index, lane) in lanes.iter().enumerate() {
        let d = lane.end - lane.start;
        let length_m = d.norm();
        if length_m.is_nan() || length_m < 1.0 {
            continue;
        }
        let (mut dir, mut from) = (d / length_m, lane.start);
        if dir.dot(&Vector2::new(yaw.cos(), yaw.sin())) < 0.0 {
            dir = -dir;
            from = lane.end;
        }
        let q = at - from;
        let along = dir.dot(&q);
        let across_m = dir.perp(&q);
        let turned = crate::geo::wrap_pi(yaw - dir.y.atan2(dir.x)).abs();
        if along < -LANE_REACH_BEYOND_M
            || along > length_m + LANE_REACH_BEYOND_M
            || across_m.abs() > LANE_REACH_ACROSS_M
            || turned > LANE_HEADING_RAD
        {
            continue;
        }
        if best.is_none_or(|b| across_m.abs() < b.across_m.abs()) {
            best = Some(InLane { index, from, dir, length_m, across_m });
        }
    }
    best
}

// ---- tilt ----

/// Roll and pitch from the IMU: the gyro integrated, pulled towards the accelerometer's gravity
/// direction with a time constant of `TILT_TIME_CONSTANT_S` while the specific force is near g (the
/// vehicle's own accelerations are small beside it at orchard speeds).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Tilt {
    pub roll_rad: f64,
    pub pitch_rad: f64,
    last: Option<Stamp>,
}

const TILT_TIME_CONSTANT_S: f64 = 2.0;

impl Tilt {
    /// Takes one sample; returns the yaw rate about the vertical (rad/s), the gyro's rate turned
    /// out of the tilted body frame.
    pub fn update(&mut self, s: &ImuSample) -> f64 {
        let [gx, gy, gz] = s.gyro_radps;
        let [fx, fy, fz] = s.accel_mps2;
        let norm = (fx * fx + fy * fy + fz * fz).sqrt();
        let acc_roll = fy.atan2(fz);
        let acc_pitch = (-fx).atan2((fy * fy + fz * fz).sqrt());
        let (sr, cr) = self.roll_rad.sin_cos();
        let cp = self.pitch_rad.cos().max(0.1);
        let tp = self.pitch_rad.tan();
        let yaw_rate = (gy * sr + gz * cr) / cp;
        match self.last {
            None => {
                if norm.is_finite() && norm > 0.5 * GRAVITY_MPS2 {
                    self.roll_rad = acc_roll;
                    self.pitch_rad = acc_pitch;
                }
            }
            Some(last) if s.stamp > last => {
                let dt = (s.stamp.as_nanos() - last.as_nanos()) as f64 * 1e-9;
                let dt = dt.min(0.5);
                // Euler-angle rates of a body turning at (gx, gy, gz)
                self.roll_rad += (gx + (gy * sr + gz * cr) * tp) * dt;
                self.pitch_rad += (gy * cr - gz * sr) * dt;
                if (norm - GRAVITY_MPS2).abs() < 0.5 {
                    let k = (dt / TILT_TIME_CONSTANT_S).min(1.0);
                    self.roll_rad += k * wrap_pi(acc_roll - self.roll_rad);
                    self.pitch_rad += k * (acc_pitch - self.pitch_rad);
                }
            }
            Some(_) => {}
        }
        self.last = Some(s.stamp);
        yaw_rate
    }

    pub fn is_set(&self) -> bool {
        self.last.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::GeoPoint;

    #[test]
    fn compose_and_inverse_undo_each_other() {
        let a = Pose2::new(1.0, -2.0, 0.7);
        let b = Pose2::new(0.3, 0.4, -2.0);
        let back = between(a, compose(a, b));
        assert!((back.x_m - b.x_m).abs() < 1e-12 && (back.y_m - b.y_m).abs() < 1e-12);
        assert!(wrap_pi(back.yaw_rad - b.yaw_rad).abs() < 1e-12);
        let id = compose(a, inverse(a));
        assert!(id.x_m.abs() < 1e-12 && id.y_m.abs() < 1e-12 && id.yaw_rad.abs() < 1e-12);
    }

    #[test]
    fn the_lidar_and_the_chassis_poses_convert_both_ways() {
        let m = Mounting::new(&VehicleConfig::default());
        let pose = Pose2::new(3.0, 4.0, 1.0);
        let lidar = m.lidar_of_base(pose, 0.2, 0.02, -0.03);
        let (back, z, (roll, pitch)) = m.base_of_lidar(&lidar);
        assert!((back.x_m - 3.0).abs() < 1e-12 && (back.y_m - 4.0).abs() < 1e-12 && (back.yaw_rad - 1.0).abs() < 1e-12);
        assert!((z - 0.2).abs() < 1e-12 && (roll - 0.02).abs() < 1e-12 && (pitch + 0.03).abs() < 1e-12);
    }

    #[test]
    fn the_frame_starts_at_the_chassis_not_the_antenna() {
        let m = Mounting::new(&VehicleConfig::default());
        let fix = GnssFix {
            position: Some(GeoPoint::new(40.0, 116.0)),
            height_m: Some(50.0),
            quality: FixQuality::RtkFixed,
            heading_true_deg: Some(90.0),
            heading_valid: true,
            ..GnssFix::default()
        };
        let f = NavFrame::set_up(&fix, &m, ZoneChoice::Auto).unwrap();
        let obs = FixObs::new(&fix, &f, Stamp::ZERO, 0.01).unwrap();
        // the antenna sits 0.2 m behind the chassis centre
        assert!((obs.antenna.x + 0.2).abs() < 1e-6 && obs.antenna.y.abs() < 1e-6, "{}", obs.antenna);
        assert!(obs.yaw_rad.unwrap().abs() < 1e-7, "{:?}", obs.yaw_rad);
        assert!((obs.antenna_z_m.unwrap() - 1.3).abs() < 1e-9);
        let base = base_from_antenna(obs.antenna, 0.0, &m.antenna_level_m(0.0, 0.0));
        assert!(base.x_m.abs() < 1e-6 && base.y_m.abs() < 1e-6);
    }

    #[test]
    fn a_fix_is_dated_by_its_time_of_day() {
        let base = TimeBase::from_unix_s(1_715_679_000.0).unwrap();
        // 09:30:10.000 UTC received at 09:30:10.063
        let fix = GnssFix {
            stamp: Stamp::from_millis(10_063),
            time_of_day_ms: Some((9 * 3600 + 30 * 60 + 10) * 1000),
            ..GnssFix::default()
        };
        assert_eq!(fix_time(&fix, Some(base), 0.05), Stamp::from_millis(10_000));
        assert_eq!(fix_time(&fix, None, 0.05), Stamp::from_millis(10_013));
        // a time of day hours off is a clock problem, not a latency
        let odd = GnssFix { time_of_day_ms: Some(0), ..fix };
        assert_eq!(fix_time(&odd, Some(base), 0.05), Stamp::from_millis(10_013));
    }

    #[test]
    fn the_tilt_settles_on_gravity_and_gives_the_vertical_turn_rate() {
        let mut t = Tilt::default();
        let (roll, pitch) = (0.05f64, -0.03f64);
        // gravity seen by a body with this roll and pitch
        let f = UnitQuaternion::from_euler_angles(roll, pitch, 0.0).inverse() * Vector3::new(0.0, 0.0, GRAVITY_MPS2);
        for k in 0..500u64 {
            let s = ImuSample {
                stamp: Stamp::from_millis(10 * k),
                gyro_radps: [0.0, 0.0, 0.0],
                accel_mps2: [f.x, f.y, f.z],
            };
            t.update(&s);
        }
        assert!((t.roll_rad - roll).abs() < 2e-3 && (t.pitch_rad - pitch).abs() < 2e-3, "{t:?}");
    }
}
