//! `[vehicle]`: the tracked chassis and where its sensors sit on it — what the tracker, the kinematic
//! models and the localizer need to know about the machine itself.
//!
//! The vehicle frame (REP-103): origin on the ground under the chassis centre (midway between the
//! track centres), x forward, y left, z up. The localizer's pose is this frame's; the antenna and the
//! LiDAR are placed in it by their lever arms, and the LiDAR's axes are turned from it by
//! `lidar_rotation_deg` (roll, pitch, yaw, applied in that order about the fixed axes, as REP-103
//! reads `rpy`).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::validate::{Invalid, check, in_range};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleConfig {
    /// Distance between the centres of the two tracks, L_r of eq. 21.
    pub track_centre_distance_m: f64,
    /// Highest track speed the drive can command, either direction.
    pub max_track_speed_mps: f64,
    /// Highest track acceleration the drive delivers (used by the kinematic model).
    pub max_track_accel_mps2: f64,
    /// First-order lag of a track's speed behind its command (used by the kinematic model).
    pub motor_time_constant_s: f64,
    /// GNSS antenna phase centre in the vehicle frame: the lever arm.
    pub antenna_position_m: [f64; 3],
    /// LiDAR origin (the sensor frame's origin, on its rotation axis) in the vehicle frame.
    pub lidar_position_m: [f64; 3],
    /// LiDAR axes relative to the vehicle's: roll, pitch, yaw (degrees). Zero: mounted level,
    /// looking forward.
    pub lidar_rotation_deg: [f64; 3],
    /// IMU origin in the vehicle frame (its axes are the vehicle's). Its accelerometers feel the
    /// turns of the chassis about this point.
    pub imu_position_m: [f64; 3],
}

impl Default for VehicleConfig {
    fn default() -> Self {
        VehicleConfig {
            track_centre_distance_m: 0.60,
            max_track_speed_mps: 1.0,
            max_track_accel_mps2: 2.0,
            motor_time_constant_s: 0.05,
            antenna_position_m: [-0.2, 0.0, 1.3],
            lidar_position_m: [0.35, 0.0, 0.95],
            lidar_rotation_deg: [0.0, 0.0, 0.0],
            imu_position_m: [0.35, 0.0, 0.95],
        }
    }
}

/// Most a sensor can sit from the chassis centre on a vehicle this size (m).
const MAX_LEVER_ARM_M: f64 = 5.0;

impl VehicleConfig {
    pub fn validate(&self, e: &mut Vec<Invalid>) {
        in_range(e, "vehicle.track_centre_distance_m", self.track_centre_distance_m, 0.1, 5.0);
        in_range(e, "vehicle.max_track_speed_mps", self.max_track_speed_mps, 0.0, 5.0);
        in_range(e, "vehicle.max_track_accel_mps2", self.max_track_accel_mps2, 0.0, 50.0);
        check(
            e,
            self.motor_time_constant_s.is_finite() && (0.0..=2.0).contains(&self.motor_time_constant_s),
            "vehicle.motor_time_constant_s",
            self.motor_time_constant_s,
            "a number in [0, 2]".into(),
        );
        check_lever_arm(e, "vehicle.antenna_position_m", self.antenna_position_m);
        check_lever_arm(e, "vehicle.lidar_position_m", self.lidar_position_m);
        check_lever_arm(e, "vehicle.imu_position_m", self.imu_position_m);
        check_rotation(e, "vehicle.lidar_rotation_deg", self.lidar_rotation_deg);
    }

    /// Vehicle ← LiDAR sensor frame.
    pub fn t_base_lidar(&self) -> Isometry3<f64> {
        let [x, y, z] = self.lidar_position_m;
        Isometry3::from_parts(Translation3::new(x, y, z), mounting_rotation(self.lidar_rotation_deg))
    }

    /// The antenna's lever arm in the vehicle frame.
    pub fn antenna_m(&self) -> Vector3<f64> {
        Vector3::from(self.antenna_position_m)
    }
}

/// A sensor's position in the vehicle frame (`key` names it in the message), within reach of a
/// vehicle this size. A scenario's vehicle is checked by the same rule.
pub fn check_lever_arm(e: &mut Vec<Invalid>, key: &'static str, v: [f64; 3]) {
    check(
        e,
        v.iter().all(|c| c.is_finite() && c.abs() <= MAX_LEVER_ARM_M),
        key,
        format!("{v:?}"),
        format!("[x, y, z] in metres, each within ±{MAX_LEVER_ARM_M}"),
    );
}

/// A sensor's axes relative to the vehicle's: roll, pitch, yaw in degrees, each within ±180.
pub fn check_rotation(e: &mut Vec<Invalid>, key: &'static str, r: [f64; 3]) {
    check(
        e,
        r.iter().all(|c| c.is_finite() && c.abs() <= 180.0),
        key,
        format!("{r:?}"),
        "[roll, pitch, yaw] in degrees, each within ±180".into(),
    );
}

/// The rotation of roll, pitch, yaw in degrees (fixed axes, in that order: REP-103's `rpy`).
pub fn mounting_rotation(rpy_deg: [f64; 3]) -> UnitQuaternion<f64> {
    let [roll, pitch, yaw] = rpy_deg.map(f64::to_radians);
    UnitQuaternion::from_euler_angles(roll, pitch, yaw)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lidar_extrinsic_turns_then_shifts() {
        let v = VehicleConfig { lidar_rotation_deg: [0.0, 0.0, 90.0], ..VehicleConfig::default() };
        let p = v.t_base_lidar() * nalgebra::Point3::new(1.0, 0.0, 0.0);
        assert!((p - nalgebra::Point3::new(0.35, 1.0, 0.95)).norm() < 1e-12, "{p}");
    }

    #[test]
    fn absurd_lever_arms_are_refused() {
        let mut e = Vec::new();
        VehicleConfig {
            antenna_position_m: [0.0, f64::NAN, 1.0],
            lidar_rotation_deg: [0.0, 0.0, 400.0],
            ..Default::default()
        }
        .validate(&mut e);
        let keys: Vec<_> = e.iter().map(|i| i.key.as_ref()).collect();
        assert_eq!(keys, ["vehicle.antenna_position_m", "vehicle.lidar_rotation_deg"]);
    }
}
