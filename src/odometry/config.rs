//! `[odometry]`: how scans are downsampled and registered.

use serde::{Deserialize, Serialize};

use super::cloud::PreprocessParams;
use super::gicp::{GicpParams, RobustKernel};
use crate::config::{Invalid, check, in_range};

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
}

impl Default for OdometryConfig {
    fn default() -> Self {
        OdometryConfig {
            voxel_m: 0.25,
            neighbors: 20,
            max_correspondence_m: 1.0,
            max_iterations: 20,
            rotation_eps_deg: 0.1,
            translation_eps_m: 1e-3,
            threads: 1,
            robust_kernel: RobustKernelSetting::None,
            robust_kernel_width: 1.0,
        }
    }
}

impl OdometryConfig {
    pub(crate) fn validate(&self, e: &mut Vec<Invalid>) {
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
