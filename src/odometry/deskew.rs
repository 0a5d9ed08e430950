//! Motion compensation of one revolution. The RS-LiDAR-16 takes 0.1 s to turn once; at 0.3 m/s the
//! vehicle moves 3 cm meanwhile, and in a pivot turn at 0.5 rad/s it turns 2.9°, which puts the
//! points of the scan's two ends up to 0.5 m apart at 10 m. Each point carries its firing time, and
//! the odometer knows (from its constant-velocity model) how the sensor moved during the scan: every
//! point is moved into the sensor frame at the scan's end, as if all had been fired then.
//!
//! The motion over the scan is taken as one constant twist: the pose at fraction s of the scan is
//! exp(s·ξ) with ξ = log(motion), evaluated in [`BINS`] time bins (the bin width, 0.8 ms, moves a
//! point by under 0.4 mm at 0.5 rad/s and 10 m, against the sensor's ±2 cm range noise).

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

use crate::msg::ScanPoint;

/// Time bins over one scan.
pub const BINS: usize = 128;

/// Moves `points` (sensor frame at their own firing times, `time_offset_ns` after the first) into
/// the sensor frame at `duration_ns` after the first point, given `motion`: the sensor's pose at the
/// end of the scan in its frame at the start. Points later than `duration_ns` are treated as fired
/// at the end.
pub fn deskew_to_end(points: &mut [ScanPoint], duration_ns: u64, motion: &Isometry3<f64>) {
    if duration_ns == 0 || points.is_empty() {
        return;
    }
    let table = bin_transforms(motion);
    let per_bin = duration_ns as f64 / BINS as f64;
    for p in points.iter_mut() {
        let bin = ((f64::from(p.time_offset_ns) / per_bin) as usize).min(BINS - 1);
        let Some((r, t)) = table.get(bin) else { continue };
        let v = Vector3::new(f64::from(p.xyz_m[0]), f64::from(p.xyz_m[1]), f64::from(p.xyz_m[2]));
        let q = r * v + t;
        p.xyz_m = [q.x as f32, q.y as f32, q.z as f32];
    }
}

/// For each bin centre s: end ← s, i.e. motion⁻¹ · exp(s·ξ), as rotation matrix and translation.
fn bin_transforms(motion: &Isometry3<f64>) -> Vec<(Matrix3<f64>, Vector3<f64>)> {
    let inverse = motion.inverse();
    let axis = motion.rotation.scaled_axis();
    let translation = motion.translation.vector;
    (0..BINS)
        .map(|k| {
            let s = (k as f64 + 0.5) / BINS as f64;
            let at = interpolate(&axis, &translation, s);
            let m = inverse * at;
            (m.rotation.to_rotation_matrix().into_inner(), m.translation.vector)
        })
        .collect()
}

/// The pose at fraction `s` of a constant-twist motion with rotation vector `axis` and end
/// translation `translation`: rotation exp(s·axis); translation along the arc, which for the small
/// rotations of one scan is s·translation to well under a millimetre.
fn interpolate(axis: &Vector3<f64>, translation: &Vector3<f64>, s: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(translation * s), UnitQuaternion::from_scaled_axis(axis * s))
}

/// The sensor's pose at fraction `s` ∈ [0, 1] of the scan, in its frame at the start.
pub fn pose_at_fraction(motion: &Isometry3<f64>, s: f64) -> Isometry3<f64> {
    interpolate(&motion.rotation.scaled_axis(), &motion.translation.vector, s)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::indexing_slicing)]
    use super::*;
    use nalgebra::Point3;

    /// A static world seen by a sensor that moves with `motion` during a 0.1 s scan: each point's
    /// coordinates are those of a fixed world point in the sensor frame at its firing time.
    fn skewed(world: &[Point3<f64>], motion: &Isometry3<f64>) -> Vec<ScanPoint> {
        let n = world.len();
        world
            .iter()
            .enumerate()
            .map(|(i, w)| {
                let t_ns = (100_000_000 * i / n) as u32;
                let s = f64::from(t_ns) / 1e8;
                // bin-centred time, so the test measures the model, not the binning
                let s = ((s * BINS as f64).floor() + 0.5) / BINS as f64;
                let pose = pose_at_fraction(motion, s);
                let q = pose.inverse() * w;
                ScanPoint { xyz_m: [q.x as f32, q.y as f32, q.z as f32], intensity: 0, ring: 0, time_offset_ns: t_ns }
            })
            .collect()
    }

    #[test]
    fn points_of_a_moving_and_turning_sensor_are_put_where_they_are_seen_from_the_end() {
        // 3 cm forward, 1 cm left, 2.9° of yaw in 0.1 s
        let motion = Isometry3::new(Vector3::new(0.03, 0.01, 0.0), Vector3::new(0.0, 0.0, 0.05));
        let world: Vec<Point3<f64>> = (0..3600)
            .map(|i| {
                let a = f64::from(i) * std::f64::consts::TAU / 3600.0;
                Point3::new(10.0 * a.cos(), -10.0 * a.sin(), -0.9 + 0.1 * (3.0 * a).sin())
            })
            .collect();
        let mut points = skewed(&world, &motion);
        // the largest distance of a point from where the sensor sees its world point at the scan's end
        let largest_error = |points: &[ScanPoint]| {
            let end = motion.inverse();
            points
                .iter()
                .zip(&world)
                .map(|(p, w)| (Point3::from(p.xyz_m.map(f64::from)) - end * w).norm())
                .fold(0.0, f64::max)
        };
        let before = largest_error(&points);
        deskew_to_end(&mut points, 100_000_000, &motion);
        let after = largest_error(&points);
        assert!(before > 0.4, "the skew is visible: {before}");
        assert!(after < 1e-3, "largest error after deskewing {after}");
    }

    #[test]
    fn no_motion_changes_nothing() {
        let mut points =
            vec![ScanPoint { xyz_m: [1.0, 2.0, 3.0], intensity: 5, ring: 1, time_offset_ns: 50_000_000 }; 10];
        let original = points.clone();
        deskew_to_end(&mut points, 100_000_000, &Isometry3::identity());
        for (a, b) in points.iter().zip(&original) {
            for k in 0..3 {
                assert!((a.xyz_m[k] - b.xyz_m[k]).abs() < 1e-6);
            }
        }
    }
}
