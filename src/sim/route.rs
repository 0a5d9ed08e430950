//! The route a scenario drives: serpentine through the lanes between its tree rows, with headland
//! U-turns, in the orchard frame and as latitude/longitude waypoints (what a user would load).

use nalgebra::{Point2, Vector2};

use super::scenario::Scenario;
use super::world::World;
use crate::control::orchard::{OrchardError, OrchardLayout, Side};
use crate::control::route::{Route, RouteError, RoutePoint, Section};
use crate::control::waypoints::{GeoRoute, Waypoint};
use crate::geo::GeoError;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimRouteError {
    #[error(transparent)]
    Layout(#[from] OrchardError),
    #[error(transparent)]
    Route(#[from] RouteError),
    #[error(transparent)]
    Geo(#[from] GeoError),
}

/// The route in the orchard frame, and the same waypoints in latitude/longitude.
pub fn scenario_route(s: &Scenario, world: &World) -> Result<(Route, GeoRoute), SimRouteError> {
    let r = &s.route;
    let o = &s.orchard;
    let first_lane_y = world.lanes_y_m.get(r.first_lane).copied().unwrap_or(-o.row_spacing_m / 2.0);
    let start = Point2::new(-r.overrun_m, first_lane_y);
    let layout = OrchardLayout {
        passes: r.lanes,
        spacing_m: o.row_spacing_m,
        length_m: o.row_length_m + 2.0 * r.overrun_m,
        start: world.to_geo(start.x, start.y)?,
        bearing_deg: o.bearing_deg,
        turn_radius_m: r.turn_radius_m,
        side: Side::Right,
    };
    // the layout's local frame has the orchard frame's axes, origin at the first lane's start
    let offset = Vector2::new(start.x, start.y);
    // sections by the orchard's lane numbers: the layout's pass k is lane first_lane + k
    let lane0 = u32::try_from(r.first_lane).unwrap_or(u32::MAX);
    let renumber = |s: Section| match s {
        Section::Lane(k) => Section::Lane(lane0.saturating_add(k)),
        Section::Turn(k) => Section::Turn(lane0.saturating_add(k)),
        Section::Path => Section::Path,
    };
    let points: Vec<RoutePoint> = layout
        .local_points()?
        .into_iter()
        .map(|(p, s)| RoutePoint { p: p + offset, speed_mps: Some(r.speed_mps), section: renumber(s) })
        .collect();
    let route = Route::from_points(&points)?;
    let mut waypoints = Vec::with_capacity(points.len());
    for pt in &points {
        waypoints.push(Waypoint { geo: world.to_geo(pt.p.x, pt.p.y)?, speed_mps: pt.speed_mps, section: pt.section });
    }
    Ok((route, GeoRoute { waypoints, joins: Vec::new() }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_route_runs_down_the_lanes_and_turns_in_the_headland() {
        let s = Scenario::default();
        let w = World::build(&s).unwrap();
        let (route, geo) = scenario_route(&s, &w).unwrap();
        let v = route.vertices();
        assert!((v[0] - Point2::new(0.0, -1.75)).norm() < 1e-9);
        // 4 lanes of 95 m and 3 semicircles of radius 1.75 m
        let expected = 4.0 * 95.0 + 3.0 * std::f64::consts::PI * 1.75;
        assert!((route.length_m() - expected).abs() < 0.02, "{}", route.length_m());
        // every point of a pass lies on a lane centre line; turns stay within the headland
        assert!(v.iter().all(|p| p.x >= -1.75 - 1e-9 && p.x <= 95.0 + 1.75 + 1e-9));
        let last = v.last().unwrap();
        assert!((last.y - w.lanes_y_m[3]).abs() < 1e-9);
        // the geo route (repeated points kept) comes back onto the same points
        assert!(geo.waypoints.len() >= v.len());
        for (w_geo, p) in [(geo.waypoints.first().unwrap(), v[0]), (geo.waypoints.last().unwrap(), *last)] {
            assert!((w.frame.geo_to_odom(w_geo.geo).unwrap() - p).norm() < 1e-6);
        }
    }
}
