//! A kinematic closed loop for tuning, tests and demos: the tracker drives a tracked chassis model
//! (eq. 23 integrated exactly, with motor lag, an acceleration limit, and track slip and side slip
//! as seeded random processes). Deterministic for a seed. The orchard simulator's vehicle builds on
//! the same [`TrackedPlant`]; the figures of a run ([`LoopSample`], [`StepResponse`]) are `eval`'s.

use nalgebra::Point2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::config::Config;
use crate::control::kinematics::{BodyTwist, DiffTrack, arc_step};
use crate::control::route::Route;
use crate::control::tracker::{PathTracker, TrackerMode, TrackerSettings};
use crate::eval::report::LoopSample;
use crate::geo::Pose2;
use crate::msg::TrackSpeeds;
use crate::vehicle::VehicleConfig;

/// Longitudinal and lateral slip of the tracks on soft ground.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SlipParams {
    /// Mean fraction of the left track's speed lost to slip (0.05 = 5 %).
    pub left: f64,
    pub right: f64,
    /// Standard deviation of the random part of each track's slip fraction.
    pub noise_std: f64,
    /// Standard deviation of the sideways slip velocity of the chassis.
    pub side_std_mps: f64,
    /// Correlation time of the random slips (first-order Gauss–Markov processes).
    pub correlation_time_s: f64,
}

/// The chassis model's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantParams {
    pub track_centre_distance_m: f64,
    pub max_track_speed_mps: f64,
    /// `f64::INFINITY` for none.
    pub max_track_accel_mps2: f64,
    /// 0 for none.
    pub motor_time_constant_s: f64,
    pub slip: SlipParams,
}

impl PlantParams {
    /// The configured vehicle, without slip.
    pub fn from_vehicle(v: &VehicleConfig) -> Self {
        PlantParams {
            track_centre_distance_m: v.track_centre_distance_m,
            max_track_speed_mps: v.max_track_speed_mps,
            max_track_accel_mps2: v.max_track_accel_mps2,
            motor_time_constant_s: v.motor_time_constant_s,
            slip: SlipParams::default(),
        }
    }

    /// The ideal kinematic model of eq. 23: tracks follow their commands at once, no slip.
    pub fn ideal(track_centre_distance_m: f64, max_track_speed_mps: f64) -> Self {
        PlantParams {
            track_centre_distance_m,
            max_track_speed_mps,
            max_track_accel_mps2: f64::INFINITY,
            motor_time_constant_s: 0.0,
            slip: SlipParams::default(),
        }
    }
}

/// Integration step of the plant.
const PLANT_STEP_S: f64 = 0.005;

/// The tracked chassis: true pose and track speeds.
#[derive(Debug, Clone)]
pub struct TrackedPlant {
    params: PlantParams,
    diff: DiffTrack,
    pose: Pose2,
    tracks: TrackSpeeds,
    /// Random parts of the left and right slip fractions and the side-slip velocity.
    noise: [f64; 3],
    rng: ChaCha8Rng,
}

impl TrackedPlant {
    pub fn new(params: PlantParams, pose: Pose2, seed: u64) -> Self {
        TrackedPlant {
            params,
            diff: DiffTrack::new(params.track_centre_distance_m),
            pose,
            tracks: TrackSpeeds::ZERO,
            noise: [0.0; 3],
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// Track speeds the motors deliver (before slip).
    pub fn tracks(&self) -> TrackSpeeds {
        self.tracks
    }

    fn motor(&self, actual: f64, command: f64, dt: f64) -> f64 {
        let p = &self.params;
        let command = command.clamp(-p.max_track_speed_mps, p.max_track_speed_mps);
        let wanted = if p.motor_time_constant_s > 0.0 {
            (command - actual) * (1.0 - (-dt / p.motor_time_constant_s).exp())
        } else {
            command - actual
        };
        let max_step = p.max_track_accel_mps2 * dt;
        actual + wanted.clamp(-max_step, max_step)
    }

    /// Drives the plant for `dt_s` with the tracks commanded to `command`.
    pub fn advance(&mut self, command: TrackSpeeds, dt_s: f64) {
        let steps = (dt_s / PLANT_STEP_S).ceil().max(1.0) as usize;
        let h = dt_s / steps as f64;
        let slip = self.params.slip;
        let (a, b) = if slip.correlation_time_s > 0.0 {
            let a = (-h / slip.correlation_time_s).exp();
            (a, (1.0 - a * a).sqrt())
        } else {
            (0.0, 1.0)
        };
        let sigmas = [slip.noise_std, slip.noise_std, slip.side_std_mps];
        for _ in 0..steps {
            self.tracks = TrackSpeeds {
                left_mps: self.motor(self.tracks.left_mps, command.left_mps, h),
                right_mps: self.motor(self.tracks.right_mps, command.right_mps, h),
            };
            for (n, sigma) in self.noise.iter_mut().zip(sigmas) {
                let w: f64 = StandardNormal.sample(&mut self.rng);
                *n = a * *n + b * sigma * w;
            }
            let ground = TrackSpeeds {
                left_mps: self.tracks.left_mps * (1.0 - slip.left - self.noise[0]),
                right_mps: self.tracks.right_mps * (1.0 - slip.right - self.noise[1]),
            };
            let twist: BodyTwist = self.diff.twist(ground);
            let mut next = arc_step(self.pose, twist, h);
            // soil shears sideways under moving tracks, not under a vehicle standing still
            let moving =
                (0.5 * (self.tracks.left_mps.abs() + self.tracks.right_mps.abs()) / SIDE_SLIP_FULL_MPS).min(1.0);
            let side_mps = self.noise[2] * moving;
            let (s, c) = self.pose.yaw_rad.sin_cos();
            next.x_m -= side_mps * s * h;
            next.y_m += side_mps * c * h;
            self.pose = next;
        }
    }
}

/// Track speed (mean of both, m/s) from which the side slip has its full standard deviation; below
/// it the side slip shrinks in proportion, to none at a standstill.
pub const SIDE_SLIP_FULL_MPS: f64 = 0.3;

/// Runs the tracker against the plant, one tick per `period_s`, until the route ends, the vehicle
/// leaves it, or `max_duration_s` passes. The tracker sees the true pose.
pub fn run(tracker: &mut PathTracker, plant: &mut TrackedPlant, period_s: f64, max_duration_s: f64) -> Vec<LoopSample> {
    run_delayed(tracker, plant, period_s, max_duration_s, 0)
}

/// [`run`] with the tracker seeing the pose of `delay_ticks` control periods ago (the loop's delay
/// of a live vehicle: a scan's time, the odometer's, a fix's latency); the samples hold the true pose.
pub fn run_delayed(
    tracker: &mut PathTracker,
    plant: &mut TrackedPlant,
    period_s: f64,
    max_duration_s: f64,
    delay_ticks: usize,
) -> Vec<LoopSample> {
    let ticks = (max_duration_s / period_s).ceil() as usize;
    let mut samples = Vec::with_capacity(ticks + 1);
    let mut seen = std::collections::VecDeque::with_capacity(delay_ticks + 1);
    for k in 0..=ticks {
        let pose = plant.pose();
        seen.push_back(pose);
        if seen.len() > delay_ticks + 1 {
            seen.pop_front();
        }
        let out = tracker.step(seen.front().copied().unwrap_or(pose));
        samples.push(LoopSample { t_s: k as f64 * period_s, pose, out });
        if matches!(out.mode, TrackerMode::Arrived | TrackerMode::OffRoute) {
            break;
        }
        plant.advance(out.tracks, period_s);
    }
    samples
}

/// The step response of the paper's Figure 11: a straight route along +x, the vehicle starting
/// `offset_m` to its left (negative: right), aligned with it, driven for `duration_s`.
pub fn step_response(
    config: &Config,
    offset_m: f64,
    plant: PlantParams,
    duration_s: f64,
    seed: u64,
) -> Vec<LoopSample> {
    step_response_delayed(config, offset_m, plant, duration_s, seed, 0)
}

/// [`step_response`] with the tracker `delay_ticks` control periods behind the vehicle.
pub fn step_response_delayed(
    config: &Config,
    offset_m: f64,
    plant: PlantParams,
    duration_s: f64,
    seed: u64,
    delay_ticks: usize,
) -> Vec<LoopSample> {
    let length_m = (duration_s * config.vehicle.max_track_speed_mps * 2.0).max(10.0);
    let route = Route::new(&[(Point2::new(0.0, 0.0), None), (Point2::new(length_m, 0.0), None)]);
    let Ok(route) = route else { return Vec::new() };
    let mut tracker = PathTracker::new(route, TrackerSettings::new(&config.vehicle, &config.path, &config.control));
    let mut plant = TrackedPlant::new(plant, Pose2::new(0.0, offset_m, 0.0), seed);
    run_delayed(&mut tracker, &mut plant, config.control.period_s(), duration_s, delay_ticks)
}

/// Drives a whole route: the vehicle starts on its first point, aligned with it, and the run ends
/// when the tracker arrives or stops, or after `max_duration_s`.
pub fn drive_route(
    config: &Config,
    route: Route,
    plant: PlantParams,
    seed: u64,
    max_duration_s: f64,
) -> Vec<LoopSample> {
    let start = Pose2::new(0.0, 0.0, route.start_yaw_rad());
    let start = match route.vertices().first() {
        Some(p) => Pose2::new(p.x, p.y, start.yaw_rad),
        None => start,
    };
    let mut tracker = PathTracker::new(route, TrackerSettings::new(&config.vehicle, &config.path, &config.control));
    let mut plant = TrackedPlant::new(plant, start, seed);
    run(&mut tracker, &mut plant, config.control.period_s(), max_duration_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ideal_plant_follows_commands_at_once() {
        let mut p = TrackedPlant::new(PlantParams::ideal(0.6, 1.0), Pose2::default(), 1);
        p.advance(TrackSpeeds { left_mps: 0.5, right_mps: 0.5 }, 2.0);
        assert!((p.pose().x_m - 1.0).abs() < 1e-12 && p.pose().y_m.abs() < 1e-12);
    }

    #[test]
    fn motor_lag_and_accel_limit_slow_the_start() {
        let mut params = PlantParams::ideal(0.6, 1.0);
        params.max_track_accel_mps2 = 0.5;
        let mut p = TrackedPlant::new(params, Pose2::default(), 1);
        p.advance(TrackSpeeds { left_mps: 1.0, right_mps: 1.0 }, 1.0);
        assert!((p.tracks().left_mps - 0.5).abs() < 1e-9);
        assert!((p.pose().x_m - 0.25).abs() < 0.01, "{}", p.pose().x_m);
    }

    #[test]
    fn slip_on_one_track_turns_the_chassis_towards_it() {
        let mut params = PlantParams::ideal(0.6, 1.0);
        params.slip.left = 0.05;
        let mut p = TrackedPlant::new(params, Pose2::default(), 1);
        p.advance(TrackSpeeds { left_mps: 0.5, right_mps: 0.5 }, 1.0);
        assert!(p.pose().yaw_rad > 0.0, "left track slips: counter-clockwise drift");
    }

    #[test]
    fn the_same_seed_gives_the_same_path() {
        let mut params = PlantParams::ideal(0.6, 1.0);
        params.slip =
            SlipParams { left: 0.0, right: 0.0, noise_std: 0.05, side_std_mps: 0.02, correlation_time_s: 1.0 };
        let drive = |seed| {
            let mut p = TrackedPlant::new(params, Pose2::default(), seed);
            p.advance(TrackSpeeds { left_mps: 0.3, right_mps: 0.3 }, 10.0);
            p.pose()
        };
        assert_eq!(drive(7), drive(7));
        assert_ne!(drive(7), drive(8));
    }
}
