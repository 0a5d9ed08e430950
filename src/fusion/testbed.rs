//! A synthetic vehicle for the localizer's tests: a chassis driving a known path, and exact (or
//! noisy) fixes, odometer poses, IMU samples and track speeds of it, in the navigation frame set up
//! at its start.

use nalgebra::{Isometry3, Matrix6, Point2};

use super::geometry::{GRAVITY_MPS2, Mounting};
use crate::geo::{GeoPoint, OdomFrame, Pose2, ZoneChoice};
use crate::msg::{FixQuality, GnssFix, ImuSample, OdomPose, TrackSpeeds};
use crate::time::Stamp;
use crate::vehicle::VehicleConfig;

/// A chassis at `speed_mps` along x turning at `turn_radps`, starting at the frame's origin heading 0;
/// on a straight line (`turn_radps` 0) its heading may wobble about the line as a tracker's steering
/// does (`wobble_rad`, `wobble_period_s`).
pub struct Drive {
    pub speed_mps: f64,
    pub turn_radps: f64,
    pub frame: OdomFrame,
    pub mounting: Mounting,
    /// Amplitude of a zero-mean noise on the gyro's yaw rate, changing every 10 ms sample (rad/s).
    pub gyro_noise_radps: f64,
    /// On a straight line: the heading's wobble, `atan(A sin Ωt)`, amplitude A (rad) ...
    pub wobble_rad: f64,
    /// ... and period 2π/Ω (s).
    pub wobble_period_s: f64,
}

impl Drive {
    pub fn new(speed_mps: f64, turn_radps: f64) -> Drive {
        let frame =
            OdomFrame::at_start(GeoPoint::new(40.0, 116.4), 30.0, ZoneChoice::Auto).unwrap_or_else(|_| unreachable!());
        Drive {
            speed_mps,
            turn_radps,
            frame,
            mounting: Mounting::new(&VehicleConfig::default()),
            gyro_noise_radps: 0.0,
            wobble_rad: 0.0,
            wobble_period_s: 4.0,
        }
    }

    fn wobbling(&self) -> bool {
        self.turn_radps.abs() < 1e-12 && self.wobble_rad != 0.0
    }

    /// The chassis' speed along its path at `t_s`.
    pub fn speed(&self, t_s: f64) -> f64 {
        if !self.wobbling() {
            return self.speed_mps;
        }
        let a = self.wobble_rad * (self.omega() * t_s).sin();
        self.speed_mps * (1.0 + a * a).sqrt()
    }

    /// The chassis' yaw rate at `t_s`.
    pub fn rate(&self, t_s: f64) -> f64 {
        if !self.wobbling() {
            return self.turn_radps;
        }
        let (s, c) = (self.omega() * t_s).sin_cos();
        let a = self.wobble_rad;
        a * self.omega() * c / (1.0 + a * a * s * s)
    }

    /// The track speeds (0.6 m between the tracks) of the chassis' motion at `t_s`.
    pub fn tracks(&self, t_s: f64) -> TrackSpeeds {
        let (v, w) = (self.speed(t_s), self.rate(t_s) * 0.3);
        TrackSpeeds { left_mps: v - w, right_mps: v + w }
    }

    fn omega(&self) -> f64 {
        std::f64::consts::TAU / self.wobble_period_s
    }

    pub fn pose(&self, t_s: f64) -> Pose2 {
        let (v, w) = (self.speed_mps, self.turn_radps);
        if self.wobbling() {
            // y' = A sin Ωt along x at speed v: the heading is atan(A sin Ωt)
            let (a, o) = (self.wobble_rad, self.omega());
            return Pose2::new(v * t_s, v * a * (1.0 - (o * t_s).cos()) / o, (a * (o * t_s).sin()).atan());
        }
        if w.abs() < 1e-12 {
            return Pose2::new(v * t_s, 0.0, 0.0);
        }
        let th = w * t_s;
        Pose2::new(v / w * th.sin(), v / w * (1.0 - th.cos()), crate::geo::wrap_pi(th))
    }

    /// The fix of the antenna at `t_s`, offset by `error` (m), received 50 ms later.
    pub fn fix(&self, t_s: f64, quality: FixQuality, error: [f64; 2], sigma_m: f64) -> GnssFix {
        let p = self.pose(t_s);
        let lever = self.mounting.antenna_m;
        let (s, c) = p.yaw_rad.sin_cos();
        let ant =
            Point2::new(p.x_m + c * lever.x - s * lever.y + error[0], p.y_m + s * lever.x + c * lever.y + error[1]);
        let geo = self.frame.odom_to_geo(ant).unwrap_or_else(|_| unreachable!());
        let (_, heading) =
            self.frame.odom_pose_to_geo(Pose2::new(ant.x, ant.y, p.yaw_rad)).unwrap_or_else(|_| unreachable!());
        GnssFix {
            stamp: Stamp::from_secs_f64(t_s + 0.05),
            position: Some(geo),
            height_m: Some(lever.z),
            quality,
            status: quality.nav_sat_status(false),
            horizontal_sigma_m: Some(sigma_m * std::f64::consts::SQRT_2),
            heading_true_deg: Some(heading),
            heading_valid: true,
            pitch_deg: Some(0.0),
            roll_deg: Some(0.0),
            ..GnssFix::default()
        }
    }

    pub fn imu(&self, t_s: f64) -> ImuSample {
        // at the IMU, ahead of the centre: the centripetal acceleration of the path and of the turn about the centre
        let w = self.rate(t_s);
        let r = self.mounting.imu_m;
        let accel = [-w * w * r.x, self.speed(t_s) * w - w * w * r.y, GRAVITY_MPS2];
        let noise = self.gyro_noise_radps * ((t_s * 100.0).round() * 2.399).sin();
        ImuSample { stamp: Stamp::from_secs_f64(t_s), gyro_radps: [0.0, 0.0, w + noise], accel_mps2: accel }
    }

    /// The odometer's pose at `t_s` in a frame that is the navigation frame moved by `offset`, with
    /// `anchor` resets before it.
    pub fn odom(&self, t_s: f64, offset: Pose2, anchor: u32) -> OdomPose {
        let p = super::geometry::compose(offset, self.pose(t_s));
        let lidar: Isometry3<f64> = self.mounting.lidar_of_base(p, 0.0, 0.0, 0.0);
        OdomPose {
            stamp: Stamp::from_secs_f64(t_s),
            pose: lidar,
            covariance: Matrix6::identity() * 1e-4,
            degenerate: false,
            weak_direction: None,
            conditioning: 0.5,
            quality: 0.9,
            fitness: 0.01,
            iterations: 5,
            points: 10_000,
            keyframe: false,
            predicted_only: false,
            anchor,
            rows: None,
        }
    }
}
