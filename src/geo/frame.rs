//! The unified frame of the paper's eq. 12: the LiDAR odometer's frame is the working frame. Its origin
//! is the projected position where navigation starts and its x axis the vehicle's heading there, so
//! GNSS fixes, path waypoints and odometer poses all meet in one plane (REP-103: x forward at start,
//! y left, yaw counter-clockwise).
//!
//! Two corrections to the paper's translate-and-rotate, both applied here once:
//! - the INS heading is relative to *true* north while the plane's axes follow *grid* north, so the
//!   meridian convergence (≈ 1.9° at 3° from the central meridian at 40° N) is applied at the point
//!   where each heading is measured;
//! - the plane is stretched by the point scale k (1.0008 at 3° from the meridian: 8 cm per 100 m),
//!   while the LiDAR measures ground metres, so the frame divides k at its origin out. Across a field
//!   of a few hundred metres k varies by less than 1e-6, so the frame is metric to well under a
//!   millimetre per 100 m.

use nalgebra::{Point2, Rotation2, Vector2};
use serde::Serialize;

use super::gauss_kruger::{GeoError, GeoPoint, GridPoint, Zone, ZoneChoice, forward_with_factors, inverse};
use super::{grid_yaw_to_true_heading, true_heading_to_grid_yaw, wrap_pi};

/// A planar pose: position in metres and yaw counter-clockwise from the frame's x axis.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Pose2 {
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
}

impl Pose2 {
    pub fn new(x_m: f64, y_m: f64, yaw_rad: f64) -> Self {
        Pose2 { x_m, y_m, yaw_rad }
    }

    pub fn position(&self) -> Point2<f64> {
        Point2::new(self.x_m, self.y_m)
    }
}

/// Odometer frame anchored in a Gauss–Krüger zone plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdomFrame {
    zone: Zone,
    /// Origin in the plane read as ENU: (easting, northing).
    origin_en_m: Vector2<f64>,
    /// Grid yaw (counter-clockwise from grid east) of the odometer's x axis.
    x_axis_grid_yaw_rad: f64,
    rot_grid_odom: Rotation2<f64>,
    /// Grid metres per ground metre at the origin.
    scale: f64,
}

impl OdomFrame {
    /// A frame with its origin at `origin`, its x axis at `x_axis_grid_yaw_rad` in the plane, and
    /// `scale` grid metres per ground metre (the projection's point scale at the origin).
    pub fn new(origin: GridPoint, x_axis_grid_yaw_rad: f64, scale: f64) -> Self {
        let yaw = wrap_pi(x_axis_grid_yaw_rad);
        OdomFrame {
            zone: origin.zone,
            origin_en_m: Vector2::new(origin.easting_m, origin.northing_m),
            x_axis_grid_yaw_rad: yaw,
            rot_grid_odom: Rotation2::new(yaw),
            scale,
        }
    }

    /// Eq. 12: the frame of a vehicle standing at `start` with INS heading `heading_true_deg`
    /// (clockwise from true north).
    pub fn at_start(start: GeoPoint, heading_true_deg: f64, zone: ZoneChoice) -> Result<Self, GeoError> {
        if !heading_true_deg.is_finite() {
            return Err(GeoError::NotFinite { what: "heading" });
        }
        let zone = zone.zone_for(start.lon_deg)?;
        let (origin, factors) = forward_with_factors(start, zone)?;
        let yaw = true_heading_to_grid_yaw(heading_true_deg, factors.convergence_rad);
        Ok(OdomFrame::new(origin, yaw, factors.scale))
    }

    pub fn zone(&self) -> Zone {
        self.zone
    }

    /// The frame's origin in the plane.
    pub fn origin(&self) -> GridPoint {
        GridPoint { zone: self.zone, northing_m: self.origin_en_m.y, easting_m: self.origin_en_m.x }
    }

    /// Grid yaw of the frame's x axis.
    pub fn x_axis_grid_yaw_rad(&self) -> f64 {
        self.x_axis_grid_yaw_rad
    }

    pub fn grid_to_odom(&self, g: GridPoint) -> Result<Point2<f64>, GeoError> {
        if g.zone != self.zone {
            return Err(GeoError::ZoneMismatch { expected: self.zone.number(), found: g.zone.number() });
        }
        let p_grid = Vector2::new(g.easting_m, g.northing_m) - self.origin_en_m;
        Ok(Point2::from(self.rot_grid_odom.inverse() * p_grid / self.scale))
    }

    pub fn odom_to_grid(&self, p_odom: Point2<f64>) -> GridPoint {
        let en = self.rot_grid_odom * p_odom.coords * self.scale + self.origin_en_m;
        GridPoint { zone: self.zone, northing_m: en.y, easting_m: en.x }
    }

    /// Projects a latitude/longitude into this frame (always in the frame's zone, so a field that
    /// straddles a zone edge stays continuous).
    pub fn geo_to_odom(&self, p: GeoPoint) -> Result<Point2<f64>, GeoError> {
        let (g, _) = forward_with_factors(p, self.zone)?;
        self.grid_to_odom(g)
    }

    pub fn odom_to_geo(&self, p_odom: Point2<f64>) -> Result<GeoPoint, GeoError> {
        inverse(self.odom_to_grid(p_odom))
    }

    pub fn grid_yaw_to_odom(&self, grid_yaw_rad: f64) -> f64 {
        wrap_pi(grid_yaw_rad - self.x_axis_grid_yaw_rad)
    }

    pub fn odom_yaw_to_grid(&self, odom_yaw_rad: f64) -> f64 {
        wrap_pi(odom_yaw_rad + self.x_axis_grid_yaw_rad)
    }

    /// A GNSS/INS pose (position and true heading) in this frame, with the convergence at that point.
    pub fn geo_pose_to_odom(&self, p: GeoPoint, heading_true_deg: f64) -> Result<Pose2, GeoError> {
        if !heading_true_deg.is_finite() {
            return Err(GeoError::NotFinite { what: "heading" });
        }
        let (g, factors) = forward_with_factors(p, self.zone)?;
        let xy = self.grid_to_odom(g)?;
        let yaw = self.grid_yaw_to_odom(true_heading_to_grid_yaw(heading_true_deg, factors.convergence_rad));
        Ok(Pose2::new(xy.x, xy.y, yaw))
    }

    /// The inverse of [`Self::geo_pose_to_odom`]: position and true heading (degrees, [0, 360)).
    pub fn odom_pose_to_geo(&self, pose: Pose2) -> Result<(GeoPoint, f64), GeoError> {
        let p = self.odom_to_geo(pose.position())?;
        let (_, factors) = forward_with_factors(p, self.zone)?;
        let heading = grid_yaw_to_true_heading(self.odom_yaw_to_grid(pose.yaw_rad), factors.convergence_rad);
        Ok((p, heading))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::gauss_kruger::WGS84_INV_F;
    use proptest::prelude::*;

    /// A point `dist_m` away along true bearing `bearing_deg`, from the local radii of curvature only
    /// (independent of the projection; a rhumb-line step, within ~d²·tan φ / 2N of the straight line:
    /// 3e-5 m for 10 m at 75°).
    fn step_on_ellipsoid(p: GeoPoint, bearing_deg: f64, dist_m: f64) -> GeoPoint {
        let f = 1.0 / WGS84_INV_F;
        let e2 = f * (2.0 - f);
        let phi = p.lat_deg.to_radians();
        let w = (1.0 - e2 * phi.sin().powi(2)).sqrt();
        let m = 6_378_137.0 * (1.0 - e2) / w.powi(3);
        let n = 6_378_137.0 / w;
        let b = bearing_deg.to_radians();
        GeoPoint::new(
            p.lat_deg + (dist_m * b.cos() / m).to_degrees(),
            p.lon_deg + (dist_m * b.sin() / (n * phi.cos())).to_degrees(),
        )
    }

    #[test]
    fn start_position_is_the_origin_and_start_heading_is_zero_yaw() {
        let start = GeoPoint::new(40.123, 116.4);
        let frame = OdomFrame::at_start(start, 73.0, ZoneChoice::Auto).unwrap();
        let pose = frame.geo_pose_to_odom(start, 73.0).unwrap();
        assert!(pose.x_m.abs() < 1e-9 && pose.y_m.abs() < 1e-9);
        assert!(pose.yaw_rad.abs() < 1e-12);
    }

    #[test]
    fn convergence_is_applied_where_it_matters() {
        // 3° east of zone 20's meridian at 40° N the convergence is ~1.93°: ignoring it would put a
        // point 10 m straight ahead 0.34 m to the side.
        let start = GeoPoint::new(40.0, 119.99);
        let frame = OdomFrame::at_start(start, 0.0, ZoneChoice::Auto).unwrap();
        let ahead = frame.geo_to_odom(step_on_ellipsoid(start, 0.0, 10.0)).unwrap();
        assert!((ahead.x - 10.0).abs() < 5e-5, "{ahead}");
        assert!(ahead.y.abs() < 5e-5, "{ahead}");
    }

    proptest! {
        #[test]
        fn a_point_straight_ahead_at_start_lands_on_plus_x(
            lat in -80.0f64..80.0, dlon in -4.0f64..4.0, heading in 0.0f64..360.0, dist in 0.5f64..10.0,
            left in -5.0f64..5.0,
        ) {
            let start = GeoPoint::new(lat, 117.0 + dlon);
            let frame = OdomFrame::at_start(start, heading, ZoneChoice::Fixed(Zone::new(20).unwrap())).unwrap();
            let ahead = frame.geo_to_odom(step_on_ellipsoid(start, heading, dist)).unwrap();
            prop_assert!((ahead.x - dist).abs() < 1e-4 && ahead.y.abs() < 1e-4, "{}", ahead);
            // and a point to the left (90° counter-clockwise of the heading) lands on +y
            let side = frame.geo_to_odom(step_on_ellipsoid(start, heading - 90.0, left.abs())).unwrap();
            prop_assert!(side.x.abs() < 1e-4 && (side.y - left.abs()).abs() < 1e-4, "{}", side);
        }

        #[test]
        fn odom_grid_and_geo_round_trip(
            lat in -80.0f64..80.0, dlon in -3.0f64..3.0, heading in 0.0f64..360.0,
            x in -500.0f64..500.0, y in -500.0f64..500.0, yaw in -3.1f64..3.1,
        ) {
            let start = GeoPoint::new(lat, 117.0 + dlon);
            let frame = OdomFrame::at_start(start, heading, ZoneChoice::Auto).unwrap();
            let p = Point2::new(x, y);
            let back = frame.grid_to_odom(frame.odom_to_grid(p)).unwrap();
            prop_assert!((back - p).norm() < 1e-9);
            let via_geo = frame.geo_to_odom(frame.odom_to_geo(p).unwrap()).unwrap();
            prop_assert!((via_geo - p).norm() < 1e-6);
            let pose = Pose2::new(x, y, yaw);
            let (g, h) = frame.odom_pose_to_geo(pose).unwrap();
            let again = frame.geo_pose_to_odom(g, h).unwrap();
            prop_assert!((again.position() - pose.position()).norm() < 1e-6);
            prop_assert!(wrap_pi(again.yaw_rad - yaw).abs() < 1e-9);
        }
    }

    #[test]
    fn the_frame_measures_ground_metres_not_grid_metres() {
        // 3° from the meridian the plane is 0.08 % long; the frame divides that out
        let start = GeoPoint::new(40.0, 119.9);
        let frame = OdomFrame::at_start(start, 45.0, ZoneChoice::Fixed(Zone::new(20).unwrap())).unwrap();
        let p = frame.geo_to_odom(step_on_ellipsoid(start, 45.0, 5.0)).unwrap();
        assert!((p.coords.norm() - 5.0).abs() < 2e-5, "{}", p.coords.norm());
    }

    #[test]
    fn a_grid_point_of_another_zone_is_refused() {
        let frame = OdomFrame::at_start(GeoPoint::new(40.0, 116.0), 0.0, ZoneChoice::Auto).unwrap();
        let other = GridPoint { zone: Zone::new(21).unwrap(), northing_m: 4.4e6, easting_m: 5e5 };
        assert!(matches!(frame.grid_to_odom(other), Err(GeoError::ZoneMismatch { expected: 20, found: 21 })));
    }

    #[test]
    fn a_field_across_a_zone_edge_stays_continuous_in_a_forced_zone() {
        // zone edge at 120° E: both sides, projected in zone 20, lie as far apart as on the ground
        // (1e-4° of longitude at 40° N: N·cos φ·dλ = 8.5386 m)
        let west = GeoPoint::new(40.0, 119.99995);
        let east = GeoPoint::new(40.0, 120.00005);
        let frame = OdomFrame::at_start(west, 90.0, ZoneChoice::Fixed(Zone::new(20).unwrap())).unwrap();
        let p = frame.geo_to_odom(east).unwrap();
        assert!((p.x - 8.5386).abs() < 1e-3 && p.y.abs() < 1e-3, "{p}");
    }
}
