//! orchard-nav: navigation for a tracked orchard robot (Li et al., Appl. Sci. 2024, 14, 3231).
//!
//! The crate is a pure core inside a thin shell. Everything that decides is synchronous and takes
//! time as an input; I/O lives in small adapters at the edge.
//!
//! - [`geo`]: Gauss–Krüger 6° projection, meridian convergence, the unified odometer frame (eq. 1–12).
//! - [`config`]: the vehicle's TOML configuration, validated, with errors that point into the file.
//! - [`control`]: track kinematics (eq. 20–24), routes and cross-track geometry, the PID tracker
//!   (eq. 25–28), serpentine orchard routes, and a kinematic closed loop for tuning and demos.
//! - [`eval`]: the paper's metrics and the plots of the reports.
//! - [`time`]: monotonic stamps and the clocks (system, manual).
//! - [`odometry`]: GICP scan registration (eq. 13–19): voxel grid, KD-tree, covariances, cloud readers.
//! - [`gnss`], [`lidar`], [`motor`]: the devices — a pure codec per protocol and a thin adapter.

pub mod config;
pub mod control;
pub mod eval;
pub mod geo;
pub mod gnss;
pub mod lidar;
pub mod motor;
pub mod msg;
pub mod odometry;
pub mod record;
pub mod sim;
pub mod time;
pub mod validate;
pub mod vehicle;
