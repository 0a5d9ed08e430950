//! An estimated trajectory against the truth, both TUM. The estimate is in its own frame (an
//! odometer starts at the identity): it is put into the truth's frame by the one transform that
//! makes its first pose equal the truth's at that time (no fitting of the whole trajectory, which
//! would hide drift). The truth is interpolated at the estimate's stamps (linear in position,
//! slerp in rotation). Figures:
//!
//! - **APE**: position error at every estimated pose (statistics of `metrics::ErrorStats`);
//! - **drift**: the error at the end over the distance travelled (truth), in %;
//! - **RPE**: for every pose, the pose `segment_m` further along the true path; the error of the
//!   estimated relative motion between them, as % of the true distance between them (KITTI's
//!   translational error),
//!   mean and max over all segments.

use nalgebra::{Isometry3, Translation3, Vector3};

use super::metrics::ErrorStats;
use super::tum::TumPose;

/// What [`compare`] finds.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TrajectoryFigures {
    /// Estimated poses within the truth's time span.
    pub poses: usize,
    pub duration_s: f64,
    /// Distance the truth travelled over them.
    pub distance_m: f64,
    pub ape_m: ErrorStats,
    pub final_error_m: f64,
    /// `final_error_m` over `distance_m`, %.
    pub drift_percent: f64,
    pub segment_m: f64,
    /// Mean and largest relative error over segments of `segment_m`, % of the segment.
    pub rpe_mean_percent: Option<f64>,
    pub rpe_max_percent: Option<f64>,
}

fn iso(p: &TumPose) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(p.position_m), p.orientation)
}

/// The truth at time `t`, or `None` outside its span.
pub fn interpolate(truth: &[TumPose], t: f64) -> Option<Isometry3<f64>> {
    let i = truth.partition_point(|p| p.t_s < t);
    let b = truth.get(i)?;
    if i == 0 {
        return ((b.t_s - t).abs() < 1e-6).then(|| iso(b));
    }
    let a = truth.get(i - 1)?;
    let s = if b.t_s > a.t_s { (t - a.t_s) / (b.t_s - a.t_s) } else { 0.0 };
    let position = a.position_m + (b.position_m - a.position_m) * s;
    let rotation = a.orientation.slerp(&b.orientation, s);
    Some(Isometry3::from_parts(Translation3::from(position), rotation))
}

/// Compares `estimate` with `truth` (both sorted by time); `None` when fewer than two estimated
/// poses fall within the truth's span.
pub fn compare(truth: &[TumPose], estimate: &[TumPose], segment_m: f64) -> Option<TrajectoryFigures> {
    let pairs: Vec<(f64, Isometry3<f64>, Isometry3<f64>)> =
        estimate.iter().filter_map(|e| interpolate(truth, e.t_s).map(|t| (e.t_s, t, iso(e)))).collect();
    let (first, last) = (pairs.first()?, pairs.last()?);
    if pairs.len() < 2 {
        return None;
    }
    let align = first.1 * first.2.inverse();
    let est: Vec<Isometry3<f64>> = pairs.iter().map(|(_, _, e)| align * e).collect();
    let tru: Vec<Isometry3<f64>> = pairs.iter().map(|(_, t, _)| *t).collect();
    let errors: Vec<f64> =
        est.iter().zip(&tru).map(|(e, t)| (e.translation.vector - t.translation.vector).norm()).collect();
    // distance along the truth, cumulated
    let mut along = Vec::with_capacity(tru.len());
    let mut d = 0.0;
    let mut prev: Option<Vector3<f64>> = None;
    for t in &tru {
        if let Some(p) = prev {
            d += (t.translation.vector - p).norm();
        }
        along.push(d);
        prev = Some(t.translation.vector);
    }
    let mut rpe = Vec::new();
    let mut j = 0;
    for i in 0..tru.len() {
        let (Some(&di), Some(ti), Some(ei)) = (along.get(i), tru.get(i), est.get(i)) else { break };
        while along.get(j).is_some_and(|&dj| dj < di + segment_m) {
            j += 1;
        }
        let (Some(tj), Some(ej), Some(&dj)) = (tru.get(j), est.get(j), along.get(j)) else { break };
        let true_rel = ti.inverse() * tj;
        let est_rel = ei.inverse() * ej;
        let err = (true_rel.inverse() * est_rel).translation.vector.norm();
        rpe.push(100.0 * err / (dj - di).max(1e-9));
    }
    let final_error_m = errors.last().copied().unwrap_or(0.0);
    Some(TrajectoryFigures {
        poses: pairs.len(),
        duration_s: last.0 - first.0,
        distance_m: d,
        ape_m: ErrorStats::of(&errors)?,
        final_error_m,
        drift_percent: if d > 0.0 { 100.0 * final_error_m / d } else { 0.0 },
        segment_m,
        rpe_mean_percent: (!rpe.is_empty()).then(|| rpe.iter().sum::<f64>() / rpe.len() as f64),
        rpe_max_percent: rpe.iter().copied().reduce(f64::max),
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use nalgebra::UnitQuaternion;

    fn pose(t: f64, x: f64, y: f64, yaw: f64) -> TumPose {
        TumPose {
            t_s: t,
            position_m: Vector3::new(x, y, 0.0),
            orientation: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        }
    }

    #[test]
    fn an_estimate_in_its_own_frame_with_a_scale_error_shows_its_drift() {
        // truth: 20 m along a line heading 30°, from (5, 7); estimate: from the origin along x,
        // 1 % short
        let yaw = 30f64.to_radians();
        let truth: Vec<TumPose> = (0..=200)
            .map(|k| {
                let s = 0.1 * f64::from(k);
                pose(s, 5.0 + s * yaw.cos(), 7.0 + s * yaw.sin(), yaw)
            })
            .collect();
        let est: Vec<TumPose> = (0..=20).map(|k| pose(f64::from(k), 0.99 * f64::from(k), 0.0, 0.0)).collect();
        let f = compare(&truth, &est, 5.0).unwrap();
        assert_eq!(f.poses, 21);
        assert!((f.distance_m - 20.0).abs() < 1e-9);
        assert!((f.final_error_m - 0.2).abs() < 1e-9, "{f:?}");
        assert!((f.drift_percent - 1.0).abs() < 1e-9);
        assert!((f.rpe_mean_percent.unwrap() - 1.0).abs() < 1e-9);
        assert!((f.ape_m.max_abs - 0.2).abs() < 1e-9);
    }

    #[test]
    fn the_truth_is_interpolated_between_its_poses() {
        let truth = vec![pose(0.0, 0.0, 0.0, 0.0), pose(1.0, 1.0, 0.0, 1.0)];
        let p = interpolate(&truth, 0.25).unwrap();
        assert!((p.translation.vector.x - 0.25).abs() < 1e-12);
        assert!((p.rotation.euler_angles().2 - 0.25).abs() < 1e-12);
        assert!(interpolate(&truth, 1.5).is_none());
        assert!(interpolate(&truth, -0.5).is_none());
    }
}
