//! Geodesy and frames: WGS-84 latitude/longitude, the Gauss–Krüger 6° plane, and the odometer frame
//! in which GNSS, the LiDAR odometer and the path meet (paper eq. 1–12).
//!
//! Conventions, fixed here once for the whole crate:
//! - Gauss–Krüger: `northing_m` is the paper's x, `easting_m` its y. Eastings carry the 500 km false
//!   easting and **no** zone prefix ([`GridPoint::prefixed_easting_m`] gives the prefixed form).
//!   Southern-hemisphere northings are negative (false northing 0), as in PROJ's `tmerc`.
//! - The plane is read as ENU: east = easting, north = northing. Yaw is counter-clockwise from grid
//!   east (REP-103). An INS reports heading clockwise from *true* north; [`true_heading_to_grid_yaw`]
//!   converts it once, applying the meridian convergence.

pub mod csv;
mod frame;
mod gauss_kruger;

pub use frame::{OdomFrame, Pose2};
pub use gauss_kruger::{
    GeoError, GeoPoint, GridFactors, GridPoint, MAX_MERIDIAN_DISTANCE_DEG, Zone, ZoneChoice, forward,
    forward_with_factors, inverse,
};

use std::f64::consts::{PI, TAU};

/// Wraps an angle to (−π, π].
pub fn wrap_pi(angle_rad: f64) -> f64 {
    let a = angle_rad.rem_euclid(TAU);
    if a > PI { a - TAU } else { a }
}

/// Converts an INS heading (degrees clockwise from true north) to a yaw in the Gauss–Krüger plane
/// (radians counter-clockwise from grid east).
///
/// `convergence_rad` is the meridian convergence γ at the point, as [`forward_with_factors`] returns
/// it: the grid bearing of a direction is its true bearing minus γ.
pub fn true_heading_to_grid_yaw(heading_true_deg: f64, convergence_rad: f64) -> f64 {
    let grid_bearing_rad = heading_true_deg.to_radians() - convergence_rad;
    wrap_pi(PI / 2.0 - grid_bearing_rad)
}

/// The inverse of [`true_heading_to_grid_yaw`]: degrees clockwise from true north, in [0, 360).
pub fn grid_yaw_to_true_heading(yaw_rad: f64, convergence_rad: f64) -> f64 {
    let grid_bearing_rad = PI / 2.0 - yaw_rad;
    (grid_bearing_rad + convergence_rad).to_degrees().rem_euclid(360.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_pi_keeps_angles_in_half_open_interval() {
        assert!((wrap_pi(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(-PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(0.5) - 0.5).abs() < 1e-15);
        assert!((wrap_pi(-0.5 - TAU) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn north_heading_is_yaw_half_pi_on_the_meridian() {
        assert!((true_heading_to_grid_yaw(0.0, 0.0) - PI / 2.0).abs() < 1e-12);
        assert!((true_heading_to_grid_yaw(90.0, 0.0)).abs() < 1e-12);
        assert!((true_heading_to_grid_yaw(180.0, 0.0) + PI / 2.0).abs() < 1e-12);
    }

    #[test]
    fn heading_round_trips_through_grid_yaw() {
        for h in [0.0, 12.5, 90.0, 181.0, 359.9] {
            for g in [-0.05, 0.0, 0.033] {
                let back = grid_yaw_to_true_heading(true_heading_to_grid_yaw(h, g), g);
                assert!((back - h).abs() < 1e-9, "{h} {g} -> {back}");
            }
        }
    }
}
