//! `[odometry]`: how scans are downsampled and registered.

use serde::{Deserialize, Serialize};

use super::cloud::PreprocessParams;
use super::gicp::{GicpParams, RobustKernel};
use super::ground::GroundParams;
use super::odometer::{GroundHandling, OdometerParams};
use super::rows::RowParams;
use crate::validate::{Invalid, check, in_range};

/// The robust kernel of the registration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RobustKernelSetting {
    /// Plain least squares (small_gicp's GICP).
    #[default]
    None,
    Huber,
    Cauchy,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OdometryConfig {
    /// Voxel-grid leaf size applied to both clouds before registration.
    pub voxel_m: f64,
    /// Nearest neighbours of each point's covariance, the point itself included.
    pub neighbors: usize,
    /// A source point without a target point this close has no correspondence.
    pub max_correspondence_m: f64,
    /// Most Gauss–Newton iterations of one registration.
    pub max_iterations: usize,
    /// Converged when a step rotates by less than this ...
    pub rotation_eps_deg: f64,
    /// ... and moves by less than this.
    pub translation_eps_m: f64,
    /// Threads of covariance estimation and registration.
    pub threads: usize,
    /// "none", "huber" or "cauchy".
    pub robust_kernel: RobustKernelSetting,
    /// Width of the robust kernel, in Mahalanobis distance (dimensionless).
    pub robust_kernel_width: f64,
    /// Points nearer than this (the vehicle itself) or farther are not used (m).
    pub min_range_m: f64,
    pub max_range_m: f64,
    /// Motion-compensate each scan with its per-point times.
    pub deskew: bool,
    /// "keep", "remove", "sparse" or "split" (see `odometer::GroundHandling`).
    pub ground: GroundHandling,
    /// With "sparse": one ground point per cell of this size (m).
    pub ground_voxel_m: f64,
    /// A point at most this far above its cell's lowest point, near the ground plane, is ground (m).
    pub ground_height_m: f64,
    /// A new keyframe after this distance, rotation or time since the last (by time only after a
    /// tenth of the distance or rotation: standing still, the map stays).
    pub keyframe_distance_m: f64,
    pub keyframe_angle_deg: f64,
    pub keyframe_interval_s: f64,
    /// Keyframes in the local map a scan is registered against.
    pub local_map_keyframes: usize,
    /// Flag a scan degenerate when its translation information's smallest eigenvalue is below this
    /// share of its largest.
    pub degeneracy_ratio: f64,
    /// When degenerate, keep the prediction along the weak direction.
    pub degeneracy_hold: bool,
    /// Row perception: the heights above the ground whose returns are the rows' trunks (m), from
    /// above the weeds to below where the canopy spreads ...
    pub rows_band_m: [f64; 2],
    /// ... looked for this far ahead and behind (m) ...
    pub rows_reach_m: f64,
    /// ... and this far to either side (m; more than half the row spacing).
    pub rows_half_width_m: f64,
}

impl Default for OdometryConfig {
    fn default() -> Self {
        OdometryConfig {
            voxel_m: 0.25,
            neighbors: 10,
            max_correspondence_m: 1.0,
            max_iterations: 20,
            rotation_eps_deg: 0.1,
            translation_eps_m: 1e-3,
            threads: 1,
            robust_kernel: RobustKernelSetting::None,
            robust_kernel_width: 1.0,
            min_range_m: 1.0,
            max_range_m: 60.0,
            deskew: true,
            ground: GroundHandling::Split,
            ground_voxel_m: 1.0,
            ground_height_m: 0.12,
            keyframe_distance_m: 1.0,
            keyframe_angle_deg: 10.0,
            keyframe_interval_s: 5.0,
            local_map_keyframes: 10,
            degeneracy_ratio: 0.01,
            degeneracy_hold: false,
            rows_band_m: [0.3, 0.6],
            rows_reach_m: 10.0,
            rows_half_width_m: 3.0,
        }
    }
}

impl OdometryConfig {
    pub fn validate(&self, e: &mut Vec<Invalid>) {
        in_range(e, "odometry.voxel_m", self.voxel_m, 0.0, 10.0);
        check(
            e,
            (5..=100).contains(&self.neighbors),
            "odometry.neighbors",
            self.neighbors,
            "an integer in 5..=100".into(),
        );
        in_range(e, "odometry.max_correspondence_m", self.max_correspondence_m, 0.0, 100.0);
        check(
            e,
            (1..=1000).contains(&self.max_iterations),
            "odometry.max_iterations",
            self.max_iterations,
            "an integer in 1..=1000".into(),
        );
        in_range(e, "odometry.rotation_eps_deg", self.rotation_eps_deg, 0.0, 10.0);
        in_range(e, "odometry.translation_eps_m", self.translation_eps_m, 0.0, 1.0);
        check(e, (1..=16).contains(&self.threads), "odometry.threads", self.threads, "an integer in 1..=16".into());
        in_range(e, "odometry.robust_kernel_width", self.robust_kernel_width, 0.0, 1000.0);
        in_range(e, "odometry.min_range_m", self.min_range_m, 0.0, 10.0);
        check(
            e,
            self.max_range_m.is_finite() && self.max_range_m > self.min_range_m && self.max_range_m <= 300.0,
            "odometry.max_range_m",
            self.max_range_m,
            format!("more than min_range_m ({}) and at most 300", self.min_range_m),
        );
        in_range(e, "odometry.ground_voxel_m", self.ground_voxel_m, 0.0, 10.0);
        in_range(e, "odometry.ground_height_m", self.ground_height_m, 0.0, 1.0);
        in_range(e, "odometry.keyframe_distance_m", self.keyframe_distance_m, 0.0, 100.0);
        in_range(e, "odometry.keyframe_angle_deg", self.keyframe_angle_deg, 0.0, 180.0);
        in_range(e, "odometry.keyframe_interval_s", self.keyframe_interval_s, 0.0, 3600.0);
        check(
            e,
            (1..=100).contains(&self.local_map_keyframes),
            "odometry.local_map_keyframes",
            self.local_map_keyframes,
            "an integer in 1..=100".into(),
        );
        in_range(e, "odometry.degeneracy_ratio", self.degeneracy_ratio, 0.0, 1.0);
        let [lo, hi] = self.rows_band_m;
        check(
            e,
            lo.is_finite() && hi.is_finite() && (0.0..hi).contains(&lo) && hi <= 10.0,
            "odometry.rows_band_m",
            format!("[{lo}, {hi}]"),
            "two heights, 0 ≤ low < high ≤ 10".into(),
        );
        in_range(e, "odometry.rows_reach_m", self.rows_reach_m, 0.0, 100.0);
        in_range(e, "odometry.rows_half_width_m", self.rows_half_width_m, 0.0, 20.0);
    }

    /// The odometer's parameters.
    pub fn odometer_params(&self) -> OdometerParams {
        OdometerParams {
            preprocess: self.preprocess_params(),
            gicp: self.gicp_params(),
            min_range_m: self.min_range_m,
            max_range_m: self.max_range_m,
            deskew: self.deskew,
            ground: self.ground,
            ground_params: GroundParams { height_m: self.ground_height_m, ..GroundParams::default() },
            ground_voxel_m: self.ground_voxel_m,
            keyframe_distance_m: self.keyframe_distance_m,
            keyframe_angle_deg: self.keyframe_angle_deg,
            keyframe_interval_s: self.keyframe_interval_s,
            local_map_keyframes: self.local_map_keyframes,
            degeneracy_ratio: self.degeneracy_ratio,
            degeneracy_hold: self.degeneracy_hold,
            rows: Some(RowParams {
                band_m: self.rows_band_m,
                reach_m: self.rows_reach_m,
                half_width_m: self.rows_half_width_m,
                ..RowParams::default()
            }),
        }
    }

    pub fn preprocess_params(&self) -> PreprocessParams {
        PreprocessParams { voxel_m: self.voxel_m, neighbors: self.neighbors, threads: self.threads }
    }

    pub fn gicp_params(&self) -> GicpParams {
        let width = self.robust_kernel_width;
        GicpParams {
            max_correspondence_m: self.max_correspondence_m,
            max_iterations: self.max_iterations,
            rotation_eps_rad: self.rotation_eps_deg.to_radians(),
            translation_eps_m: self.translation_eps_m,
            kernel: match self.robust_kernel {
                RobustKernelSetting::None => RobustKernel::None,
                RobustKernelSetting::Huber => RobustKernel::Huber { width },
                RobustKernelSetting::Cauchy => RobustKernel::Cauchy { width },
            },
            threads: self.threads,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_section_gives_the_cores_own_defaults() {
        let p = OdometryConfig::default().odometer_params();
        assert_eq!(p.preprocess, PreprocessParams::default());
        assert_eq!(p.gicp, GicpParams::default());
        assert_eq!(p.ground_params, GroundParams::default());
        assert_eq!(p.rows, Some(RowParams::default()));
    }
}
