//! A route in the odometer frame, and where the vehicle is on it.
//!
//! A serpentine orchard route passes every point twice within a row spacing (3.5 m): the way out in
//! one lane and the way back in the next. A nearest-point search over the whole route would snap to
//! the neighbouring lane or to an earlier segment, so progress here is **monotonic**: each
//! projection starts from the previous [`RouteCursor`] and may only look [`search window`] metres
//! ahead along the route. The window must exceed the distance driven in a control period and stay
//! below the length of a row-end turn (≥ 3.5 m even for a pivot turn), which `config` checks.
//!
//! [`search window`]: crate::control::config::PathConfig::search_window_m

use nalgebra::{Point2, Vector2};
use serde::Serialize;

use crate::geo::wrap_pi;

/// What a stretch of route is: a lane between two tree rows (`Lane(k)`, the k-th driven), a headland
/// turn from lane k to the next (`Turn(k)`), or any other path. The localizer re-anchors at the end
/// of every lane (a row end), and the reports split lanes from turns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize)]
#[serde(tag = "section", content = "index", rename_all = "snake_case")]
pub enum Section {
    #[default]
    Path,
    Lane(u32),
    Turn(u32),
}

impl Section {
    /// The name of the kind, as route files write it (`section` property).
    pub fn kind(self) -> &'static str {
        match self {
            Section::Path => "path",
            Section::Lane(_) => "lane",
            Section::Turn(_) => "turn",
        }
    }

    pub fn index(self) -> Option<u32> {
        match self {
            Section::Path => None,
            Section::Lane(k) | Section::Turn(k) => Some(k),
        }
    }

    /// The section named `kind` with `index` (a lane or a turn needs one).
    pub fn from_parts(kind: &str, index: Option<u32>) -> Result<Section, String> {
        match (kind, index) {
            ("path", _) => Ok(Section::Path),
            ("lane", Some(k)) => Ok(Section::Lane(k)),
            ("turn", Some(k)) => Ok(Section::Turn(k)),
            ("lane" | "turn", None) => Err(format!("a `{kind}` section needs an `index`")),
            (other, _) => Err(format!("found `{}`, expected `lane`, `turn` or `path`", crate::text::excerpt(other))),
        }
    }
}

/// One point of a route: where, the speed and the section of the stretch it starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoutePoint {
    pub p: Point2<f64>,
    pub speed_mps: Option<f64>,
    pub section: Section,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RouteError {
    #[error("a route needs at least two distinct points, found {distinct}")]
    TooShort { distinct: usize },
    #[error("point {index} is not finite")]
    NotFinite { index: usize },
    #[error("point {index} has speed {speed_mps} m/s, expected a finite speed > 0")]
    BadSpeed { index: usize, speed_mps: f64 },
}

/// A polyline route with optional per-segment speeds.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    vertices: Vec<Point2<f64>>,
    /// Distance along the route at each vertex.
    s_m: Vec<f64>,
    /// Unit direction and yaw of each segment.
    dir: Vec<Vector2<f64>>,
    yaw_rad: Vec<f64>,
    /// Speed of each segment, from the waypoint that starts it.
    speed_mps: Vec<Option<f64>>,
    /// What each segment is, from the waypoint that starts it.
    section: Vec<Section>,
}

/// Progress along a route: the segment and the distance from the route's start.
/// What running against the route's direction costs in [`Route::project_heading`], in metres of
/// distance: a segment pointing the other way is taken only when it is a metre nearer.
pub const HEADING_WEIGHT_M: f64 = 1.0;

#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RouteCursor {
    pub segment: usize,
    pub s_m: f64,
}

/// The vehicle's position relative to the route.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    pub cursor: RouteCursor,
    /// The nearest admissible route point.
    pub foot: Point2<f64>,
    /// Signed cross-track error d: positive when the vehicle is left of the route.
    pub cross_track_m: f64,
    /// Euclidean distance to `foot` (differs from |d| beyond a segment's end).
    pub distance_m: f64,
    /// Route direction at the foot.
    pub route_yaw_rad: f64,
}

impl Route {
    /// A route through `points` (each with an optional speed for the segment it starts), every
    /// segment a [`Section::Path`]. Repeated points are dropped.
    pub fn new(points: &[(Point2<f64>, Option<f64>)]) -> Result<Route, RouteError> {
        let points: Vec<RoutePoint> =
            points.iter().map(|&(p, speed_mps)| RoutePoint { p, speed_mps, section: Section::Path }).collect();
        Route::from_points(&points)
    }

    /// A route through `points`. A point that repeats the previous one is dropped, and its speed and
    /// section replace the previous one's: the kept vertex starts the stretch the later point starts
    /// (a lane's last point, repeated as the first point of the turn after it, starts the turn).
    pub fn from_points(points: &[RoutePoint]) -> Result<Route, RouteError> {
        let mut vertices: Vec<Point2<f64>> = Vec::with_capacity(points.len());
        let mut speed_mps = Vec::with_capacity(points.len());
        let mut section = Vec::with_capacity(points.len());
        for (index, &RoutePoint { p, speed_mps: speed, section: kind }) in points.iter().enumerate() {
            let (p, speed) = (&p, &speed);
            if !p.x.is_finite() || !p.y.is_finite() {
                return Err(RouteError::NotFinite { index });
            }
            if let Some(v) = *speed
                && !(v.is_finite() && v > 0.0)
            {
                return Err(RouteError::BadSpeed { index, speed_mps: v });
            }
            if vertices.last().is_some_and(|last| (p - last).norm() < 1e-6) {
                if let (Some(s), Some(k)) = (speed_mps.last_mut(), section.last_mut()) {
                    *s = *speed;
                    *k = kind;
                }
                continue;
            }
            vertices.push(*p);
            speed_mps.push(*speed);
            section.push(kind);
        }
        if vertices.len() < 2 {
            return Err(RouteError::TooShort { distinct: vertices.len() });
        }
        speed_mps.pop();
        section.pop();
        let mut s_m = vec![0.0];
        let mut dir = Vec::with_capacity(vertices.len() - 1);
        let mut yaw_rad = Vec::with_capacity(vertices.len() - 1);
        let mut total = 0.0;
        for pair in vertices.windows(2) {
            let d = pair[1] - pair[0];
            let len = d.norm();
            total += len;
            s_m.push(total);
            dir.push(d / len);
            yaw_rad.push(d.y.atan2(d.x));
        }
        Ok(Route { vertices, s_m, dir, yaw_rad, speed_mps, section })
    }

    pub fn length_m(&self) -> f64 {
        self.s_m.last().copied().unwrap_or(0.0)
    }

    pub fn segments(&self) -> usize {
        self.dir.len()
    }

    pub fn vertices(&self) -> &[Point2<f64>] {
        &self.vertices
    }

    /// Speed given for the segment, if any.
    pub fn speed_mps(&self, segment: usize) -> Option<f64> {
        self.speed_mps.get(segment).copied().flatten()
    }

    /// What the segment is.
    pub fn section(&self, segment: usize) -> Section {
        self.section.get(segment).copied().unwrap_or_default()
    }

    /// The route's sections in order, each with the distance along the route where it starts and
    /// ends; neighbouring segments of the same section are one.
    pub fn sections(&self) -> Vec<(Section, f64, f64)> {
        let mut out: Vec<(Section, f64, f64)> = Vec::new();
        for (i, &k) in self.section.iter().enumerate() {
            let (s0, s1) = (self.s_m[i], self.s_m[i + 1]);
            match out.last_mut() {
                Some(last) if last.0 == k => last.2 = s1,
                _ => out.push((k, s0, s1)),
            }
        }
        out
    }

    /// Where the lanes end (the row ends), as distances along the route.
    pub fn lane_ends_m(&self) -> Vec<f64> {
        self.sections().into_iter().filter(|(k, _, _)| matches!(k, Section::Lane(_))).map(|(_, _, end)| end).collect()
    }

    /// Direction of the route at the start, the pose a vehicle should start in.
    pub fn start_yaw_rad(&self) -> f64 {
        self.yaw_rad.first().copied().unwrap_or(0.0)
    }

    fn segment_at(&self, s_m: f64) -> usize {
        // last vertex with s <= s_m, clamped to a valid segment
        let i = self.s_m.partition_point(|&v| v <= s_m);
        i.saturating_sub(1).min(self.segments() - 1)
    }

    /// The section at distance `s_m` along the route (clamped to the ends).
    pub fn section_at(&self, s_m: f64) -> Section {
        self.section(self.segment_at(s_m))
    }

    /// Route direction at distance `s_m` along it (clamped to the ends).
    pub fn yaw_at(&self, s_m: f64) -> f64 {
        self.yaw_rad[self.segment_at(s_m)]
    }

    /// The point at distance `s_m` along the route (clamped to the ends).
    pub fn point_at(&self, s_m: f64) -> Point2<f64> {
        let i = self.segment_at(s_m);
        let t = (s_m - self.s_m[i]).clamp(0.0, self.s_m[i + 1] - self.s_m[i]);
        self.vertices[i] + self.dir[i] * t
    }

    /// Curvature (1/m, counter-clockwise positive) averaged over ±`half_window_m` around `s_m`: the
    /// turn of the route's direction across the window divided by the window's length. Long
    /// straight rows read 0 and a sampled arc reads 1/radius.
    pub fn curvature_at(&self, s_m: f64, half_window_m: f64) -> f64 {
        let lo = (s_m - half_window_m).max(0.0);
        let hi = (s_m + half_window_m).min(self.length_m());
        if hi - lo < 1e-9 {
            return 0.0;
        }
        let (a, b) = (self.segment_at(lo), self.segment_at(hi));
        // sum the turns vertex by vertex so that a U-turn's π does not wrap to 0
        let turn: f64 = (a..b).map(|i| wrap_pi(self.yaw_rad[i + 1] - self.yaw_rad[i])).sum();
        turn / (hi - lo)
    }

    /// The route smoothed along its length by a Gaussian of σ = `sigma_m` and resampled every
    /// `spacing_m`: the route the tracker follows. A route taught by driving carries the receiver's
    /// noise (1 cm every 3 cm turns each segment's direction by tens of degrees); smoothed, its
    /// headings and curvature are the line's. The ends stay where they are (the route is mirrored
    /// about them), and so do cusps — points where the route reverses on the spot (a turn of more
    /// than 120° within ±3σ) —, which split it into pieces smoothed on their own. Sections and
    /// speeds go with the arc length. σ = 0 gives the route unchanged.
    pub fn smoothed(&self, sigma_m: f64, spacing_m: f64) -> Route {
        if !(sigma_m > 0.0 && spacing_m > 0.0 && sigma_m.is_finite() && spacing_m.is_finite()) {
            return self.clone();
        }
        let length = self.length_m();
        let mut cuts = vec![0.0];
        cuts.extend(self.cusps_m(3.0 * sigma_m));
        cuts.push(length);
        let ds = spacing_m.min(sigma_m / 3.0);
        let reach = (3.0 * sigma_m / ds).ceil() as i64;
        let weights: Vec<f64> = (0..=reach).map(|k| (-0.5 * (k as f64 * ds / sigma_m).powi(2)).exp()).collect();
        let mut points: Vec<RoutePoint> = Vec::new();
        for piece in cuts.windows(2) {
            let (a, b) = (piece[0], piece[1]);
            if b - a < 1e-9 {
                continue;
            }
            let n = ((b - a) / ds).ceil().max(1.0) as i64;
            let step = (b - a) / n as f64;
            let raw: Vec<Point2<f64>> = (0..=n).map(|k| self.point_at(a + k as f64 * step)).collect();
            // mirrored about the piece's ends, so that they stay put
            let sample = |k: i64| -> Vector2<f64> {
                let end = |i: i64| raw[i.clamp(0, n) as usize].coords;
                if k < 0 {
                    2.0 * end(0) - end(-k)
                } else if k > n {
                    2.0 * end(n) - end(2 * n - k)
                } else {
                    end(k)
                }
            };
            let every = ((spacing_m / step).round() as i64).max(1);
            for k in 0..=n {
                if k % every != 0 && k != n {
                    continue;
                }
                let (mut sum, mut total) = (Vector2::zeros(), 0.0);
                for j in -reach..=reach {
                    let w = weights[j.unsigned_abs() as usize];
                    sum += w * sample(k + j);
                    total += w;
                }
                // the attributes of the segment the point starts (the one ahead of it)
                let segment = self.segment_at((a + k as f64 * step + 1e-9).min(length));
                points.push(RoutePoint {
                    p: Point2::from(sum / total),
                    speed_mps: self.speed_mps(segment),
                    section: self.section(segment),
                });
            }
        }
        Route::from_points(&points).unwrap_or_else(|_| self.clone())
    }

    /// Arc lengths of the vertices where the route reverses: the directions over `reach_m` before
    /// and after a vertex differ by more than 120°, the most there among the vertices within
    /// `reach_m`.
    fn cusps_m(&self, reach_m: f64) -> Vec<f64> {
        let reach = reach_m.max(0.05);
        let last = self.vertices.len() - 1;
        let cos: Vec<f64> = (0..=last)
            .map(|i| {
                if i == 0 || i == last {
                    return 1.0;
                }
                let (s, v) = (self.s_m[i], self.vertices[i]);
                let back = v - self.point_at((s - reach).max(0.0));
                let ahead = self.point_at((s + reach).min(self.length_m())) - v;
                let (nb, na) = (back.norm(), ahead.norm());
                if nb < 1e-9 || na < 1e-9 { 1.0 } else { back.dot(&ahead) / (nb * na) }
            })
            .collect();
        let mut out: Vec<f64> = Vec::new();
        for i in 1..last {
            if cos[i] >= -0.5 {
                continue;
            }
            let s = self.s_m[i];
            let sharpest = (1..last)
                .filter(|&j| j != i && (self.s_m[j] - s).abs() <= reach)
                .all(|j| cos[j] > cos[i] || (cos[j] == cos[i] && j > i));
            if sharpest && out.last().is_none_or(|&prev| s - prev > reach) {
                out.push(s);
            }
        }
        out
    }

    /// Where `p` is on the route, searching forward from `from` and at most `window_m` beyond it.
    pub fn project(&self, p: Point2<f64>, from: RouteCursor, window_m: f64) -> Projection {
        self.project_with(p, None, from, window_m)
    }

    /// [`Self::project`] for a vehicle heading `yaw_rad`, keeping the direction of travel: a segment
    /// the vehicle is already beyond gives way to the next one, and between two segments at about
    /// the same distance the one running the vehicle's way wins (each costs its distance plus
    /// [`HEADING_WEIGHT_M`] × (1 − cos Δyaw)/2). On an out-and-back line the way back is thus not
    /// taken for the way out, and at its far end the vehicle turns round instead of driving on.
    pub fn project_heading(&self, p: Point2<f64>, yaw_rad: f64, from: RouteCursor, window_m: f64) -> Projection {
        self.project_with(p, Some(yaw_rad), from, window_m)
    }

    fn project_with(&self, p: Point2<f64>, yaw_rad: Option<f64>, from: RouteCursor, window_m: f64) -> Projection {
        let first = from.segment.min(self.segments() - 1);
        let s_from = from.s_m.clamp(0.0, self.length_m());
        let s_max = s_from + window_m.max(0.0);
        // (cost, distance, segment, t)
        let mut best: Option<(f64, f64, usize, f64)> = None;
        for i in first..self.segments() {
            let (s0, s1) = (self.s_m[i], self.s_m[i + 1]);
            if s0 > s_max {
                break;
            }
            let len = s1 - s0;
            let t_min = if i == first { (s_from - s0).clamp(0.0, len) } else { 0.0 };
            let t_max = (s_max - s0).clamp(t_min, len);
            let along = (p - self.vertices[i]).dot(&self.dir[i]);
            let t = along.clamp(t_min, t_max);
            let dist = (p - (self.vertices[i] + self.dir[i] * t)).norm();
            let cost = match yaw_rad {
                Some(yaw) => {
                    if along > len + 1e-9 && i + 1 < self.segments() && s1 <= s_max {
                        // already beyond this segment's end, and the next is within reach
                        continue;
                    }
                    dist + HEADING_WEIGHT_M * 0.5 * (1.0 - (yaw - self.yaw_rad[i]).cos())
                }
                None => dist,
            };
            // strictly better only: on a tie the earlier segment wins
            if best.is_none_or(|(b, _, _, _)| cost < b - 1e-9) {
                best = Some((cost, dist, i, t));
            }
        }
        let (_, distance_m, segment, t) = best.unwrap_or((f64::INFINITY, f64::INFINITY, first, 0.0));
        let foot = self.vertices[segment] + self.dir[segment] * t;
        let d = self.dir[segment];
        let rel = p - foot;
        Projection {
            cursor: RouteCursor { segment, s_m: self.s_m[segment] + t },
            foot,
            cross_track_m: d.x * rel.y - d.y * rel.x,
            distance_m,
            route_yaw_rad: self.yaw_rad[segment],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn route(points: &[(f64, f64)]) -> Route {
        let pts: Vec<_> = points.iter().map(|&(x, y)| (Point2::new(x, y), None)).collect();
        Route::new(&pts).unwrap()
    }

    /// Two 20 m lanes 3.5 m apart joined by a pivot turn: out along y = 0, back along y = 3.5.
    fn two_lanes() -> Route {
        route(&[(0.0, 0.0), (20.0, 0.0), (20.0, 3.5), (0.0, 3.5)])
    }

    #[test]
    fn cross_track_error_is_positive_left_of_the_route() {
        let r = route(&[(0.0, 0.0), (10.0, 0.0)]);
        let p = r.project(Point2::new(3.0, 0.4), RouteCursor::default(), 5.0);
        assert!((p.cross_track_m - 0.4).abs() < 1e-12);
        assert!((p.cursor.s_m - 3.0).abs() < 1e-12);
        let p = r.project(Point2::new(3.0, -0.4), RouteCursor::default(), 5.0);
        assert!((p.cross_track_m + 0.4).abs() < 1e-12);
    }

    #[test]
    fn progress_never_snaps_to_the_neighbouring_lane() {
        let r = two_lanes();
        // driving out along lane 1 but drifted 2 m towards lane 2: the way back is nearer (1.5 m) yet
        // 23.5 m further along the route, so the tracker stays on lane 1
        let mut cursor = RouteCursor::default();
        for step in 1..=19 {
            let x = f64::from(step);
            let p = r.project(Point2::new(x, 2.0), cursor, 2.0);
            assert_eq!(p.cursor.segment, 0, "at x = {x}");
            assert!((p.cross_track_m - 2.0).abs() < 1e-12);
            cursor = p.cursor;
        }
    }

    #[test]
    fn progress_never_goes_back_to_an_earlier_segment() {
        let r = two_lanes();
        // on the way back in lane 2 (s ≈ 33.5 m), a point right on lane 1 must not pull progress back
        let cursor = RouteCursor { segment: 2, s_m: 33.5 };
        let p = r.project(Point2::new(10.0, 0.2), cursor, 2.0);
        assert_eq!(p.cursor.segment, 2);
        assert!(p.cursor.s_m >= 33.5);
        assert!((p.cross_track_m - 3.3).abs() < 1e-9, "{}", p.cross_track_m);
        // and a point behind the cursor projects onto the cursor itself
        let p = r.project(Point2::new(12.0, 3.5), cursor, 2.0);
        assert!((p.cursor.s_m - 33.5).abs() < 1e-12);
    }

    #[test]
    fn progress_moves_through_a_corner() {
        let r = two_lanes();
        let mut cursor = RouteCursor { segment: 0, s_m: 19.5 };
        let p = r.project(Point2::new(20.1, 0.5), cursor, 2.0);
        assert_eq!(p.cursor.segment, 1);
        assert!((p.cursor.s_m - 20.5).abs() < 1e-12);
        assert!((p.route_yaw_rad - PI / 2.0).abs() < 1e-12);
        let p = r.project(Point2::new(20.1, 3.0), p.cursor, 2.0);
        assert_eq!(p.cursor.segment, 1);
        cursor = p.cursor;
        let p = r.project(Point2::new(19.0, 3.4), cursor, 2.0);
        assert_eq!(p.cursor.segment, 2);
        assert!((p.cross_track_m - 0.1).abs() < 1e-9, "south of a westbound lane is its left: {}", p.cross_track_m);
    }

    #[test]
    fn the_window_bounds_how_far_ahead_progress_may_jump() {
        let r = route(&[(0.0, 0.0), (100.0, 0.0)]);
        let p = r.project(Point2::new(50.0, 0.0), RouteCursor::default(), 2.0);
        assert!((p.cursor.s_m - 2.0).abs() < 1e-12);
        assert!((p.distance_m - 48.0).abs() < 1e-9);
    }

    #[test]
    fn curvature_reads_one_over_radius_on_a_sampled_arc_and_zero_on_a_row() {
        let radius = 1.75;
        let mut pts = vec![(-10.0, 0.0)];
        for k in 0..=60 {
            let a = PI * f64::from(k) / 60.0 - PI / 2.0;
            pts.push((radius * a.cos(), radius + radius * a.sin()));
        }
        pts.push((-10.0, 2.0 * radius));
        let r = route(&pts);
        assert!(r.curvature_at(3.0, 0.5).abs() < 1e-12);
        let mid = 10.0 + PI * radius / 2.0;
        assert!((r.curvature_at(mid, 0.5) - 1.0 / radius).abs() < 0.03, "{}", r.curvature_at(mid, 0.5));
    }

    #[test]
    fn repeated_points_are_dropped_and_degenerate_routes_refused() {
        let r = route(&[(0.0, 0.0), (0.0, 0.0), (1.0, 0.0), (1.0, 0.0)]);
        assert_eq!(r.segments(), 1);
        assert_eq!(
            Route::new(&[(Point2::new(1.0, 1.0), None), (Point2::new(1.0, 1.0), None)]),
            Err(RouteError::TooShort { distinct: 1 })
        );
        assert_eq!(Route::new(&[(Point2::new(f64::NAN, 1.0), None)]), Err(RouteError::NotFinite { index: 0 }));
        assert!(matches!(
            Route::new(&[(Point2::new(0.0, 0.0), Some(-1.0)), (Point2::new(1.0, 0.0), None)]),
            Err(RouteError::BadSpeed { index: 0, .. })
        ));
    }

    #[test]
    fn point_and_yaw_at_distance_follow_the_polyline() {
        let r = two_lanes();
        assert_eq!(r.length_m(), 43.5);
        assert!((r.point_at(21.0) - Point2::new(20.0, 1.0)).norm() < 1e-12);
        assert!((r.yaw_at(30.0) - PI).abs() < 1e-12);
        assert!((r.point_at(99.0) - Point2::new(0.0, 3.5)).norm() < 1e-12);
    }

    #[test]
    fn sections_follow_the_points_that_start_them_and_a_repeated_point_hands_over() {
        let pt = |x: f64, y: f64, section| RoutePoint { p: Point2::new(x, y), speed_mps: None, section };
        let r = Route::from_points(&[
            pt(0.0, 0.0, Section::Lane(0)),
            pt(10.0, 0.0, Section::Lane(0)),
            pt(10.0, 0.0, Section::Turn(0)),
            pt(10.0, 3.5, Section::Lane(1)),
            pt(0.0, 3.5, Section::Lane(1)),
        ])
        .unwrap();
        assert_eq!(r.segments(), 3);
        assert_eq!((r.section(0), r.section(1), r.section(2)), (Section::Lane(0), Section::Turn(0), Section::Lane(1)));
        assert_eq!(
            r.sections(),
            [(Section::Lane(0), 0.0, 10.0), (Section::Turn(0), 10.0, 13.5), (Section::Lane(1), 13.5, 23.5)]
        );
        assert_eq!(r.lane_ends_m(), [10.0, 23.5]);
        assert_eq!(Section::from_parts("turn", Some(2)), Ok(Section::Turn(2)));
        assert!(Section::from_parts("lane", None).is_err() && Section::from_parts("row", Some(1)).is_err());
    }

    #[test]
    fn smoothing_keeps_the_ends_the_cusps_and_the_sections() {
        let pts = [
            RoutePoint { p: Point2::new(0.0, 0.0), speed_mps: Some(0.3), section: Section::Lane(0) },
            RoutePoint { p: Point2::new(10.0, 0.0), speed_mps: Some(0.2), section: Section::Turn(0) },
            RoutePoint { p: Point2::new(10.0, 2.0), speed_mps: Some(0.3), section: Section::Lane(1) },
            // out and back: a cusp at (0, 2)
            RoutePoint { p: Point2::new(0.0, 2.0), speed_mps: Some(0.3), section: Section::Lane(1) },
            RoutePoint { p: Point2::new(5.0, 2.0), speed_mps: None, section: Section::Path },
        ];
        let r = Route::from_points(&pts).unwrap();
        let s = r.smoothed(0.25, 0.1);
        let (first, last) = (s.vertices()[0], *s.vertices().last().unwrap());
        assert!((first - Point2::new(0.0, 0.0)).norm() < 1e-9 && (last - Point2::new(5.0, 2.0)).norm() < 1e-9);
        // the reversal stays where it is, sharp
        assert!(s.vertices().iter().any(|v| (v - Point2::new(0.0, 2.0)).norm() < 1e-6));
        let kinds: Vec<Section> = s.sections().into_iter().map(|(k, _, _)| k).collect();
        assert_eq!(kinds, [Section::Lane(0), Section::Turn(0), Section::Lane(1)]);
        assert_eq!(s.speed_mps(0), Some(0.3));
        // each right-angle corner is cut by about 0.16 m, no more
        assert!((s.length_m() - r.length_m()).abs() < 0.4, "{} {}", s.length_m(), r.length_m());
        assert_eq!(r.smoothed(0.0, 0.1), r);
    }

    #[test]
    fn smoothing_takes_a_taught_routes_noise_out_of_its_headings() {
        let mut pts = Vec::new();
        for k in 0..400 {
            let noise = 0.01 * ((k as f64 * 2.399).sin() + (k as f64 * 0.731).cos()) / 1.4;
            pts.push((k as f64 * 0.03, noise));
        }
        let r = route(&pts);
        let worst = |r: &Route| (0..r.segments()).map(|i| r.yaw_rad[i].abs()).fold(0.0, f64::max);
        assert!(worst(&r) > 0.3, "the raw route zig-zags: {}", worst(&r));
        assert!(worst(&r.smoothed(0.25, 0.1)) < 0.05, "{}", worst(&r.smoothed(0.25, 0.1)));
    }

    #[test]
    fn with_the_heading_the_way_back_of_a_hairpin_is_not_the_way_out() {
        let r = route(&[(0.0, 0.0), (20.0, 0.0), (0.0, 0.0)]);
        // driving out at 10 m: the way out, though the way back is as near
        let p = r.project_heading(Point2::new(10.0, 0.0), 0.0, RouteCursor::default(), 50.0);
        assert_eq!(p.cursor.segment, 0);
        // just past the far end: the way back, and a heading error of π that turns the vehicle round
        let near_end = RouteCursor { segment: 0, s_m: 19.9 };
        let p = r.project_heading(Point2::new(20.05, 0.0), 0.0, near_end, 2.0);
        assert_eq!(p.cursor.segment, 1);
        assert!((wrap_pi(p.route_yaw_rad) - PI).abs() < 1e-9);
    }
}
