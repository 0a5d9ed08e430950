//! Row perception scored against the world: what each scan's [`Rows`] said against where the
//! LiDAR truly was in its lane, and where the trees of that lane truly stop.

use nalgebra::{Rotation3, Vector3};
use serde::Serialize;

use super::scenario::Scenario;
use super::vehicle::Pose3;
use super::world::World;
use crate::msg::Rows;

/// Beyond this the LiDAR is turned too far from the rows for the perception to be asked (rad).
const IN_LANE_YAW_RAD: f64 = 20.0 * std::f64::consts::PI / 180.0;

/// The rows of each lane: where the trees start and stop along x, and the lane's centre y.
#[derive(Debug, Clone)]
pub struct LaneTruth {
    lanes: Vec<(f64, f64, f64)>,
    half_spacing_m: f64,
    lidar_m: Vector3<f64>,
    lidar_yaw_rad: f64,
}

/// The running score of one run's row perception.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct RowScore {
    /// Scans taken with the LiDAR inside a lane, heading along it.
    pub scans_in_lane: u64,
    /// Of those, the scans whose rows gave the lane's centre.
    pub with_centre: u64,
    /// Lateral error of the centre (m): sum of |e|, the largest.
    pub lateral_sum_m: f64,
    pub lateral_max_m: f64,
    /// Heading error (rad): sum of |e|, the largest.
    pub heading_sum_rad: f64,
    pub heading_max_rad: f64,
    /// The centre's error over its reported σ: the share within 1.96 σ.
    pub within_95: u64,
    /// Scans that saw the row end ahead, and the error of that (m).
    pub ends_seen: u64,
    pub end_sum_m: f64,
    pub end_max_m: f64,
    /// Row ends seen more than 0.3 m off.
    pub ends_off: u64,
}

impl RowScore {
    pub fn lateral_mean_m(&self) -> Option<f64> {
        (self.with_centre > 0).then(|| self.lateral_sum_m / self.with_centre as f64)
    }

    pub fn heading_mean_deg(&self) -> Option<f64> {
        (self.with_centre > 0).then(|| (self.heading_sum_rad / self.with_centre as f64).to_degrees())
    }

    pub fn end_mean_m(&self) -> Option<f64> {
        (self.ends_seen > 0).then(|| self.end_sum_m / self.ends_seen as f64)
    }
}

impl LaneTruth {
    pub fn new(world: &World, s: &Scenario) -> LaneTruth {
        let lanes = world
            .lanes_y_m
            .iter()
            .enumerate()
            .map(|(k, &y)| {
                let xs = world.trees.iter().filter(|t| t.row == k || t.row == k + 1).map(|t| t.base.x);
                let (lo, hi) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
                (y, lo, hi)
            })
            .collect();
        LaneTruth {
            lanes,
            half_spacing_m: 0.5 * s.orchard.row_spacing_m,
            lidar_m: Vector3::from(s.vehicle.lidar_position_m),
            lidar_yaw_rad: s.vehicle.lidar_rotation()[2].to_radians(),
        }
    }

    /// Scores one scan's rows seen with the chassis truly at `pose` (the scan's end).
    pub fn score(&self, pose: &Pose3, rows: Option<&Rows>, score: &mut RowScore) {
        let r = Rotation3::from_euler_angles(pose.roll_rad, pose.pitch_rad, pose.yaw_rad);
        let at = pose.position + r * self.lidar_m;
        let yaw = pose.yaw_rad + self.lidar_yaw_rad;
        let forward = yaw.cos() > 0.0;
        // the rows' direction as the sensor sees it, within ±90°
        let heading = crate::geo::wrap_pi(if forward { -yaw } else { std::f64::consts::PI - yaw });
        let Some(&(lane_y, x0, x1)) = self
            .lanes
            .iter()
            .find(|(y, x0, x1)| (at.y - y).abs() < 0.5 * self.half_spacing_m && at.x >= *x0 && at.x <= *x1)
        else {
            return;
        };
        if heading.abs() > IN_LANE_YAW_RAD {
            return;
        }
        score.scans_in_lane += 1;
        let Some(rows) = rows else { return };
        let Some(centre) = rows.centre_m else { return };
        let truth = if forward { lane_y - at.y } else { at.y - lane_y };
        let e = (centre - truth).abs();
        score.with_centre += 1;
        score.lateral_sum_m += e;
        score.lateral_max_m = score.lateral_max_m.max(e);
        let eh = crate::geo::wrap_pi(rows.heading_rad - heading).abs();
        score.heading_sum_rad += eh;
        score.heading_max_rad = score.heading_max_rad.max(eh);
        if e <= 1.96 * rows.covariance[0][0].max(0.0).sqrt() {
            score.within_95 += 1;
        }
        if let Some(end) = rows.end_ahead_m() {
            let truth = if forward { x1 - at.x } else { at.x - x0 };
            let e = (end - truth).abs();
            score.ends_seen += 1;
            score.end_sum_m += e;
            score.end_max_m = score.end_max_m.max(e);
            score.ends_off += u64::from(e > 0.3);
        }
    }
}
