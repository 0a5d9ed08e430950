//! The serpentine orchard route: parallel passes along the rows, joined at the row ends by headland
//! U-turns of a given radius (radius 0: a pivot turn on the spot at each corner, which a tracked
//! chassis can do).
//!
//! The geometry is laid out in ground metres in a frame at the first pass's start (x along the rows,
//! y to the left, [`OdomFrame`]), then unprojected to latitude/longitude, so the rows are straight
//! and evenly spaced on the ground whatever the zone.

use nalgebra::{Point2, Vector2};
use serde::Serialize;
use std::f64::consts::FRAC_PI_2;

use super::route::Section;
use super::waypoints::{GeoRoute, Waypoint};
use crate::geo::{GeoError, GeoPoint, OdomFrame, ZoneChoice};

/// Which side of the first pass the following passes lie on, looking along the bearing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    Right,
    Left,
}

/// The rows to drive.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OrchardLayout {
    /// Number of passes (lanes driven), joined by `passes − 1` turns.
    pub passes: usize,
    /// Distance between neighbouring passes.
    pub spacing_m: f64,
    /// Length of each pass.
    pub length_m: f64,
    /// Start of the first pass.
    pub start: GeoPoint,
    /// Direction of the first pass, degrees clockwise from true north.
    pub bearing_deg: f64,
    /// Radius of the headland turns; 0 for pivot turns. At most half the spacing.
    pub turn_radius_m: f64,
    pub side: Side,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OrchardError {
    #[error("passes: found {0}, expected 1..=1000")]
    Passes(usize),
    #[error("{what}: found {value}, expected a finite number > 0")]
    NotPositive { what: &'static str, value: f64 },
    #[error(
        "turn radius {radius_m} m does not fit between passes {spacing_m} m apart (at most half the spacing; \
         0 for pivot turns)"
    )]
    TurnTooWide { radius_m: f64, spacing_m: f64 },
    #[error("bearing: found {0}, expected a finite number of degrees")]
    Bearing(f64),
    #[error(transparent)]
    Geo(#[from] GeoError),
}

/// Largest distance between samples of a turn.
const TURN_STEP_M: f64 = 0.1;

impl OrchardLayout {
    /// The experiment of the paper (§3): 3.5 m lanes of ~90 m in an apple orchard near Beijing,
    /// four passes joined by semicircular headland turns, ~376 m in all (the paper: "about 360 m").
    pub fn paper_experiment() -> Self {
        OrchardLayout {
            passes: 4,
            spacing_m: 3.5,
            length_m: 90.0,
            start: GeoPoint::new(40.178_6, 116.449_7),
            bearing_deg: 12.0,
            turn_radius_m: 1.75,
            side: Side::Right,
        }
    }

    fn check(&self) -> Result<(), OrchardError> {
        if !(1..=1000).contains(&self.passes) {
            return Err(OrchardError::Passes(self.passes));
        }
        for (what, value) in [("spacing", self.spacing_m), ("length", self.length_m)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(OrchardError::NotPositive { what, value });
            }
        }
        if !(self.turn_radius_m.is_finite()
            && self.turn_radius_m >= 0.0
            && self.turn_radius_m <= self.spacing_m / 2.0 + 1e-9)
        {
            return Err(OrchardError::TurnTooWide { radius_m: self.turn_radius_m, spacing_m: self.spacing_m });
        }
        if !self.bearing_deg.is_finite() {
            return Err(OrchardError::Bearing(self.bearing_deg));
        }
        Ok(())
    }

    /// The route in ground metres in the frame at the first pass's start (x along the rows), each
    /// point with the section of the stretch it starts: pass k is `Lane(k)`, the turn after it
    /// `Turn(k)`.
    pub fn local_points(&self) -> Result<Vec<(Point2<f64>, Section)>, OrchardError> {
        self.check()?;
        let lateral = match self.side {
            Side::Left => 1.0,
            Side::Right => -1.0,
        };
        let n = Vector2::new(0.0, lateral);
        let r = self.turn_radius_m.min(self.spacing_m / 2.0);
        let mut pts = Vec::new();
        for pass in 0..self.passes {
            let k = u32::try_from(pass).unwrap_or(u32::MAX);
            let y = lateral * self.spacing_m * pass as f64;
            let forward = pass % 2 == 0;
            let (x0, x1) = if forward { (0.0, self.length_m) } else { (self.length_m, 0.0) };
            pts.push((Point2::new(x0, y), Section::Lane(k)));
            let last = pass + 1 == self.passes;
            pts.push((Point2::new(x1, y), if last { Section::Lane(k) } else { Section::Turn(k) }));
            if last || r == 0.0 {
                continue;
            }
            // headland turn beyond the row end: quarter arc, straight across, quarter arc
            let d0 = Vector2::new(if forward { 1.0 } else { -1.0 }, 0.0);
            let p0 = Point2::new(x1, y);
            let steps = ((r * FRAC_PI_2 / TURN_STEP_M).ceil() as usize).max(8);
            let c1 = p0 + n * r;
            let c2 = p0 + n * (self.spacing_m - r);
            for i in 1..=steps {
                let a = FRAC_PI_2 * i as f64 / steps as f64;
                pts.push((c1 + (-n * a.cos() + d0 * a.sin()) * r, Section::Turn(k)));
            }
            for i in 0..=steps {
                let a = FRAC_PI_2 * i as f64 / steps as f64;
                pts.push((c2 + (d0 * a.cos() + n * a.sin()) * r, Section::Turn(k)));
            }
        }
        Ok(pts)
    }

    /// The route as latitude/longitude waypoints (projected in `zone`), with its length on the ground.
    pub fn serpentine(&self, zone: ZoneChoice) -> Result<(GeoRoute, f64), OrchardError> {
        let local = self.local_points()?;
        let frame = OdomFrame::at_start(self.start, self.bearing_deg, zone)?;
        let mut waypoints = Vec::with_capacity(local.len());
        for (p, section) in &local {
            waypoints.push(Waypoint { geo: frame.odom_to_geo(*p)?, speed_mps: None, section: *section });
        }
        let length_m = local.windows(2).map(|w| (w[1].0 - w[0].0).norm()).sum();
        Ok((GeoRoute { waypoints, joins: Vec::new() }, length_m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn layout(turn_radius_m: f64) -> OrchardLayout {
        OrchardLayout {
            passes: 5,
            spacing_m: 3.5,
            length_m: 95.0,
            start: GeoPoint::new(40.0, 116.3),
            bearing_deg: 10.0,
            turn_radius_m,
            side: Side::Right,
        }
    }

    fn length(pts: &[(Point2<f64>, Section)]) -> f64 {
        pts.windows(2).map(|w| (w[1].0 - w[0].0).norm()).sum()
    }

    #[test]
    fn semicircle_turns_add_pi_r_per_row_end() {
        let pts = layout(1.75).local_points().unwrap();
        let expected = 5.0 * 95.0 + 4.0 * PI * 1.75;
        // sampled arcs are chords: a hair shorter than the arc
        assert!((length(&pts) - expected).abs() < 0.01, "{}", length(&pts));
        let last = pts.last().unwrap().0;
        assert!((last.x - 95.0).abs() < 1e-9 && (last.y + 14.0).abs() < 1e-9, "{last}");
        // the turn stays in the headland, never more than R beyond the row end
        assert!(pts.iter().all(|(p, _)| p.x >= -1.75 - 1e-9 && p.x <= 95.0 + 1.75 + 1e-9));
        // lanes lie on their rows, turns beyond the row ends
        for (p, s) in &pts {
            match s {
                Section::Lane(k) => assert!((p.y + 3.5 * f64::from(*k)).abs() < 1e-9, "{p} {s:?}"),
                Section::Turn(_) => assert!(p.x <= 1e-9 || p.x >= 95.0 - 1e-9, "{p} {s:?}"),
                Section::Path => panic!("no path in an orchard route"),
            }
        }
    }

    #[test]
    fn pivot_turns_go_straight_across_and_tight_turns_have_a_straight_middle() {
        let pts = layout(0.0).local_points().unwrap();
        assert_eq!(pts.len(), 10);
        assert!((length(&pts) - (5.0 * 95.0 + 4.0 * 3.5)).abs() < 1e-9);
        let pts = layout(1.0).local_points().unwrap();
        let expected = 5.0 * 95.0 + 4.0 * (PI * 1.0 + 1.5);
        assert!((length(&pts) - expected).abs() < 0.01);
    }

    #[test]
    fn left_side_mirrors_the_rows() {
        let mut l = layout(1.75);
        l.side = Side::Left;
        let pts = l.local_points().unwrap();
        assert!((pts.last().unwrap().0.y - 14.0).abs() < 1e-9);
    }

    #[test]
    fn geo_route_keeps_the_ground_geometry() {
        let l = layout(1.75);
        let (geo, len) = l.serpentine(ZoneChoice::Auto).unwrap();
        let frame = OdomFrame::at_start(l.start, l.bearing_deg, ZoneChoice::Auto).unwrap();
        let local = l.local_points().unwrap();
        for (w, (p, s)) in geo.waypoints.iter().zip(&local) {
            assert!((frame.geo_to_odom(w.geo).unwrap() - p).norm() < 1e-6);
            assert_eq!(w.section, *s);
        }
        let route = geo.to_route(&frame, "r", 1.0).unwrap();
        let kinds: Vec<_> = route.sections().iter().map(|s| s.0).collect();
        let expected: Vec<_> = (0..5).flat_map(|k| [Section::Lane(k), Section::Turn(k)]).take(9).collect();
        assert_eq!(kinds, expected);
        assert!((len - length(&local)).abs() < 1e-9);
    }

    #[test]
    fn impossible_layouts_are_refused() {
        assert!(matches!(layout(2.0).local_points(), Err(OrchardError::TurnTooWide { .. })));
        let mut l = layout(1.0);
        l.passes = 0;
        assert!(matches!(l.local_points(), Err(OrchardError::Passes(0))));
        l.passes = 2;
        l.spacing_m = -1.0;
        assert!(matches!(l.local_points(), Err(OrchardError::NotPositive { what: "spacing", .. })));
    }
}
