//! The tracked vehicle on the simulated ground: the kinematic chassis with motor lag, acceleration
//! limit, track slip and side slip ([`TrackedPlant`]), set on the heightfield so that its height,
//! pitch and roll follow the ground under the tracks (the LiDAR and the antenna see the tilt).

use nalgebra::{Rotation3, UnitQuaternion, Vector3};

use super::kinematic::{PlantParams, SlipParams, TrackedPlant};
use super::scenario::VehicleSpec;
use super::world::World;
use crate::geo::Pose2;
use crate::msg::TrackSpeeds;
use crate::time::Stamp;

/// A full pose in the orchard frame: position of the vehicle origin (on the ground under the chassis
/// centre) and attitude (REP-103: roll about x forward, pitch about y left, yaw about z up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose3 {
    pub stamp: Stamp,
    pub position: Vector3<f64>,
    pub roll_rad: f64,
    pub pitch_rad: f64,
    pub yaw_rad: f64,
}

impl Pose3 {
    pub fn rotation(&self) -> Rotation3<f64> {
        Rotation3::from_euler_angles(self.roll_rad, self.pitch_rad, self.yaw_rad)
    }

    pub fn quaternion(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_euler_angles(self.roll_rad, self.pitch_rad, self.yaw_rad)
    }

    /// A point given in the vehicle frame, in the orchard frame.
    pub fn transform(&self, p_vehicle: &Vector3<f64>) -> Vector3<f64> {
        self.rotation() * p_vehicle + self.position
    }

    pub fn planar(&self) -> Pose2 {
        Pose2::new(self.position.x, self.position.y, self.yaw_rad)
    }

    /// Linear interpolation between two poses (yaw along the shorter way).
    pub fn lerp(&self, other: &Pose3, stamp: Stamp) -> Pose3 {
        let span = other.stamp.as_nanos().saturating_sub(self.stamp.as_nanos());
        let f =
            if span == 0 { 0.0 } else { (stamp.as_nanos().saturating_sub(self.stamp.as_nanos())) as f64 / span as f64 };
        let f = f.clamp(0.0, 1.0);
        Pose3 {
            stamp,
            position: self.position + (other.position - self.position) * f,
            roll_rad: self.roll_rad + (other.roll_rad - self.roll_rad) * f,
            pitch_rad: self.pitch_rad + (other.pitch_rad - self.pitch_rad) * f,
            yaw_rad: self.yaw_rad + crate::geo::wrap_pi(other.yaw_rad - self.yaw_rad) * f,
        }
    }
}

/// The simulated vehicle.
#[derive(Debug, Clone)]
pub struct SimVehicle {
    plant: TrackedPlant,
    spec: VehicleSpec,
    pose: Pose3,
}

impl SimVehicle {
    /// A vehicle standing at `start` (orchard frame) at time `stamp`; `seed` drives its slip.
    pub fn new(spec: &VehicleSpec, world: &World, start: Pose2, stamp: Stamp, seed: u64) -> Self {
        let params = PlantParams {
            track_centre_distance_m: spec.track_centre_distance_m,
            max_track_speed_mps: spec.max_track_speed_mps,
            max_track_accel_mps2: spec.max_track_accel_mps2,
            motor_time_constant_s: spec.motor_time_constant_s,
            slip: SlipParams {
                left: spec.slip_left,
                right: spec.slip_right,
                noise_std: spec.slip_noise,
                side_std_mps: spec.side_slip_mps,
                correlation_time_s: spec.slip_correlation_s,
            },
        };
        let plant = TrackedPlant::new(params, start, seed);
        let pose = settle(spec, world, start, stamp);
        SimVehicle { plant, spec: spec.clone(), pose }
    }

    pub fn pose(&self) -> Pose3 {
        self.pose
    }

    /// Track speeds the motors deliver (before slip).
    pub fn tracks(&self) -> TrackSpeeds {
        self.plant.tracks()
    }

    /// Drives for `dt_s` with the tracks commanded to `command`; returns the pose at the end.
    pub fn step(&mut self, world: &World, command: TrackSpeeds, dt_s: f64) -> Pose3 {
        self.plant.advance(command, dt_s);
        let stamp = self.pose.stamp.saturating_add(std::time::Duration::from_secs_f64(dt_s.max(0.0)));
        self.pose = settle(&self.spec, world, self.plant.pose(), stamp);
        self.pose
    }
}

/// The pose of a chassis whose planar pose is `p`, resting on the ground: height from the mean of the
/// ground under its four track ends, pitch from front against rear, roll from left against right.
fn settle(spec: &VehicleSpec, world: &World, p: Pose2, stamp: Stamp) -> Pose3 {
    let (s, c) = p.yaw_rad.sin_cos();
    let half_l = spec.track_length_m / 2.0;
    let half_w = spec.track_centre_distance_m / 2.0;
    let at = |fwd: f64, left: f64| world.ground.height_at(p.x_m + fwd * c - left * s, p.y_m + fwd * s + left * c);
    let (fl, fr, rl, rr) = (at(half_l, half_w), at(half_l, -half_w), at(-half_l, half_w), at(-half_l, -half_w));
    let front = 0.5 * (fl + fr);
    let rear = 0.5 * (rl + rr);
    let left = 0.5 * (fl + rl);
    let right = 0.5 * (fr + rr);
    Pose3 {
        stamp,
        position: Vector3::new(p.x_m, p.y_m, 0.25 * (fl + fr + rl + rr)),
        // nose up is negative pitch in REP-103 (a positive rotation about y turns x down)
        roll_rad: (left - right).atan2(spec.track_centre_distance_m),
        pitch_rad: -(front - rear).atan2(spec.track_length_m),
        yaw_rad: p.yaw_rad,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::scenario::Scenario;

    #[test]
    fn the_vehicle_rides_on_the_ground_and_tilts_with_it() {
        let mut s = Scenario::default();
        s.ground.undulation_m = 0.3;
        s.ground.wavelength_m = 4.0;
        let w = World::build(&s).unwrap();
        let lane = w.lanes_y_m[0];
        let mut v = SimVehicle::new(&s.vehicle, &w, Pose2::new(0.0, lane, 0.0), Stamp::ZERO, 1);
        let mut max_pitch: f64 = 0.0;
        let mut max_roll: f64 = 0.0;
        for _ in 0..400 {
            let p = v.step(&w, TrackSpeeds { left_mps: 0.5, right_mps: 0.5 }, 0.01);
            assert!((p.position.z - w.ground.height_at(p.position.x, p.position.y)).abs() < 0.1);
            max_pitch = max_pitch.max(p.pitch_rad.abs());
            max_roll = max_roll.max(p.roll_rad.abs());
        }
        assert!(max_pitch > 0.01 && max_pitch < 0.5, "{max_pitch}");
        assert!(max_roll > 0.001, "{max_roll}");
        assert_eq!(v.pose().stamp, Stamp::from_millis(4000));
        assert!(v.pose().position.x > 1.5);
    }

    #[test]
    fn a_climb_pitches_the_nose_up_and_a_left_side_high_rolls_positive() {
        // REP-103 signs, checked on the transform: the front of a climbing vehicle is higher
        let p = Pose3 { stamp: Stamp::ZERO, position: Vector3::zeros(), roll_rad: 0.1, pitch_rad: -0.1, yaw_rad: 0.0 };
        assert!(p.transform(&Vector3::new(1.0, 0.0, 0.0)).z > 0.0);
        assert!(p.transform(&Vector3::new(0.0, 1.0, 0.0)).z > 0.0);
    }

    #[test]
    fn poses_interpolate_in_time_and_yaw_the_short_way() {
        let a = Pose3 { stamp: Stamp(0), position: Vector3::zeros(), roll_rad: 0.0, pitch_rad: 0.0, yaw_rad: 3.1 };
        let b = Pose3 {
            stamp: Stamp(10),
            position: Vector3::new(1.0, 0.0, 0.0),
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: -3.1,
        };
        let m = a.lerp(&b, Stamp(5));
        assert!((m.position.x - 0.5).abs() < 1e-12);
        assert!((crate::geo::wrap_pi(m.yaw_rad) - std::f64::consts::PI).abs() < 1e-9);
    }
}
