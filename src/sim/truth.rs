//! The vehicle's true trajectory as the simulator produced it, sampled at the simulation step
//! (≥ 100 Hz) and interpolated for the devices: each LiDAR firing, GNSS epoch and IMU sample asks
//! for the pose at its own time.

use std::collections::VecDeque;

use super::vehicle::Pose3;
use crate::time::Stamp;

/// The recent truth, in time order.
#[derive(Debug, Clone)]
pub struct TruthBuffer {
    poses: VecDeque<Pose3>,
    /// How much history to keep (the devices never look further back).
    keep_ns: u64,
}

impl TruthBuffer {
    pub fn new(keep: std::time::Duration) -> Self {
        TruthBuffer { poses: VecDeque::new(), keep_ns: u64::try_from(keep.as_nanos()).unwrap_or(u64::MAX) }
    }

    /// Appends a pose later than the last one (earlier or equal ones are ignored).
    pub fn push(&mut self, p: Pose3) {
        if self.poses.back().is_some_and(|last| last.stamp >= p.stamp) {
            return;
        }
        self.poses.push_back(p);
        let horizon = p.stamp.as_nanos().saturating_sub(self.keep_ns);
        while self.poses.len() > 2 && self.poses.get(1).is_some_and(|q| q.stamp.as_nanos() <= horizon) {
            self.poses.pop_front();
        }
    }

    pub fn latest(&self) -> Option<&Pose3> {
        self.poses.back()
    }

    /// The pose at `t`, interpolated; clamped to the first and last pose held.
    pub fn pose_at(&self, t: Stamp) -> Option<Pose3> {
        let first = self.poses.front()?;
        let last = self.poses.back()?;
        if t <= first.stamp {
            return Some(Pose3 { stamp: t, ..*first });
        }
        if t >= last.stamp {
            return Some(Pose3 { stamp: t, ..*last });
        }
        let i = self.poses.partition_point(|p| p.stamp <= t);
        let (a, b) = (self.poses.get(i.checked_sub(1)?)?, self.poses.get(i)?);
        Some(a.lerp(b, t))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn pose(ms: u64, x: f64) -> Pose3 {
        Pose3 {
            stamp: Stamp::from_millis(ms),
            position: Vector3::new(x, 0.0, 0.0),
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: 0.0,
        }
    }

    #[test]
    fn poses_between_samples_are_interpolated_and_outside_clamped() {
        let mut b = TruthBuffer::new(std::time::Duration::from_secs(1));
        for k in 0..=10 {
            b.push(pose(10 * k, 0.01 * k as f64));
        }
        assert!((b.pose_at(Stamp::from_millis(25)).unwrap().position.x - 0.025).abs() < 1e-12);
        assert_eq!(b.pose_at(Stamp::from_millis(500)).unwrap().position.x, 0.1);
        assert_eq!(b.pose_at(Stamp::ZERO).unwrap().position.x, 0.0);
    }

    #[test]
    fn old_history_is_dropped_but_the_window_kept() {
        let mut b = TruthBuffer::new(std::time::Duration::from_millis(50));
        for k in 0..100 {
            b.push(pose(10 * k, k as f64));
        }
        assert!(b.poses.len() <= 7);
        assert!((b.pose_at(Stamp::from_millis(955)).unwrap().position.x - 95.5).abs() < 1e-9);
        b.push(pose(500, 0.0));
        assert_eq!(b.latest().unwrap().stamp, Stamp::from_millis(990));
    }
}
