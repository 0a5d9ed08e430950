//! LiDAR odometry (paper §2.2.2): GICP scan registration (eq. 13–19), motion compensation, ground
//! segmentation, and the thread the odometer runs on.
//!
//! A raw cloud becomes a [`PreprocessedCloud`] — [`voxel`] grid downsampling, a [`kdtree`], and
//! plane-regularised per-point [`covariance`]s — and [`gicp::align`] finds `T_target_source`, the
//! transform that maps source points into the target's frame, by Gauss–Newton on SE(3) over the
//! Mahalanobis distances of nearest-point correspondences. [`cloud_io`] reads PLY, PCD and
//! `x y z` text clouds; [`align_cmd`] is the `orchard-nav align` command that times all this
//! against small_gicp's figures.

pub mod cloud;
pub mod cloud_io;
pub mod config;
pub mod covariance;
pub mod deskew;
pub mod files;
pub mod gicp;
pub mod ground;
pub mod kdtree;
pub mod odometer;
pub mod parallel;
pub mod pool;
pub mod rows;
pub mod voxel;
pub mod worker;

pub use cloud::{PreprocessParams, PreprocessedCloud};
pub use config::{OdometryConfig, RobustKernelSetting};
pub use gicp::{GicpParams, Registration, RobustKernel, align, align_with};
pub use parallel::Parallel;
pub use pool::ThreadPool;

/// Why a cloud cannot be prepared or registered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RegistrationError {
    #[error("the cloud is empty")]
    EmptyCloud,
    #[error("the cloud has {found} points after downsampling, registration needs at least {needed}")]
    TooFewPoints { found: usize, needed: usize },
    #[error("point {index} has a coordinate that is not a finite number")]
    NonFinitePoint { index: usize },
    #[error("the cloud spans {voxels} voxels of {leaf_m} m along an axis, more than the 2^21 voxel keys hold")]
    CloudTooLarge { voxels: i64, leaf_m: f64 },
    #[error("{name}: found {found}, expected {expected}")]
    InvalidParameter { name: &'static str, found: f64, expected: &'static str },
    #[error("no source point has a target point within the correspondence distance (iteration {iteration})")]
    NoCorrespondences { iteration: usize },
    #[error("the registration is degenerate: its Hessian is singular (iteration {iteration})")]
    Degenerate { iteration: usize },
}
