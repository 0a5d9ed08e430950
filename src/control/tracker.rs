//! The path tracker: one call per control period, pose in, track speeds out (paper §2.3.2).
//!
//! It follows the route smoothed along its length ([`Route::smoothed`]: a taught route's noise is
//! not steered by). Each tick it projects the pose on the route with monotonic progress, keeping the
//! direction of travel ([`Route::project_heading`]: on an out-and-back line the way back is not
//! taken for the way out), computes the cross-track and heading errors, and
//! - stops (zero speeds) at the end of the route or when the vehicle is further than
//!   `off_route_limit_m` from it, and stays stopped;
//! - turns on the spot when the heading error exceeds `pivot_enter_heading_deg` (a row-end corner of a
//!   pivot-turn route, or a vehicle started the wrong way round), until it is below
//!   `pivot_exit_heading_deg`;
//! - otherwise runs the PID with the route's curvature as feed-forward, at the route's speed, slowing
//!   down over the last `end_slowdown_m`, and saturates the tracks with steering priority.

use serde::Serialize;

use super::config::{ControlConfig, PathConfig};
use super::pid::{LateralPid, PidGains, PidLimits};
use super::route::{Route, RouteCursor};
use crate::geo::{Pose2, wrap_pi};
use crate::msg::TrackSpeeds;
use crate::vehicle::VehicleConfig;

/// What the tracker is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TrackerMode {
    Tracking,
    Pivoting,
    /// The end of the route is reached; speeds are zero from now on.
    Arrived,
    /// The vehicle left the route; speeds are zero from now on.
    OffRoute,
}

impl TrackerMode {
    pub fn as_str(self) -> &'static str {
        match self {
            TrackerMode::Tracking => "tracking",
            TrackerMode::Pivoting => "pivoting",
            TrackerMode::Arrived => "arrived",
            TrackerMode::OffRoute => "off_route",
        }
    }
}

/// One tick's command and the errors it was computed from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrackerOutput {
    pub tracks: TrackSpeeds,
    pub mode: TrackerMode,
    /// Signed cross-track error d (m, positive left of the route).
    pub cross_track_m: f64,
    /// Heading error θ (rad, counter-clockwise positive).
    pub heading_error_rad: f64,
    /// Distance along the route.
    pub progress_m: f64,
    pub remaining_m: f64,
    pub segment: usize,
    /// Steering output u = v_l − v_r.
    pub steer_mps: f64,
}

/// The tracker's settings: `[path]`, `[control]` and the chassis of `[vehicle]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerSettings {
    pub track_centre_distance_m: f64,
    pub max_track_speed_mps: f64,
    pub cruise_speed_mps: f64,
    pub search_window_m: f64,
    pub end_tolerance_m: f64,
    pub end_slowdown_m: f64,
    pub curvature_window_m: f64,
    pub curvature_feedforward: bool,
    pub smoothing_m: f64,
    pub resample_m: f64,
    pub pivot_enter_rad: f64,
    pub pivot_exit_rad: f64,
    pub off_route_limit_m: f64,
    pub period_s: f64,
    pub limits: PidLimits,
    pub gains: PidGains,
}

impl TrackerSettings {
    pub fn new(vehicle: &VehicleConfig, path: &PathConfig, control: &ControlConfig) -> Self {
        TrackerSettings {
            track_centre_distance_m: vehicle.track_centre_distance_m,
            max_track_speed_mps: vehicle.max_track_speed_mps,
            cruise_speed_mps: path.cruise_speed_mps,
            search_window_m: path.search_window_m,
            end_tolerance_m: path.end_tolerance_m,
            end_slowdown_m: path.end_slowdown_m,
            curvature_window_m: path.curvature_window_m,
            curvature_feedforward: control.curvature_feedforward,
            smoothing_m: path.smoothing_m,
            resample_m: path.resample_m,
            pivot_enter_rad: control.pivot_enter_heading_deg.to_radians(),
            pivot_exit_rad: control.pivot_exit_heading_deg.to_radians(),
            off_route_limit_m: control.off_route_limit_m,
            period_s: control.period_s(),
            limits: PidLimits {
                integral_limit_m_s: control.integral_limit_m_s,
                integral_band_m: control.integral_band_m,
                max_steer_mps: control.max_steer_mps,
                steer_rate_limit_mps2: control.steer_rate_limit_mps2,
                max_approach_angle_rad: control.max_approach_angle_deg.to_radians(),
            },
            gains: control.gains(),
        }
    }
}

/// Tracks one route from its start.
#[derive(Debug, Clone)]
pub struct PathTracker {
    route: Route,
    settings: TrackerSettings,
    pid: LateralPid,
    cursor: RouteCursor,
    mode: TrackerMode,
}

impl PathTracker {
    /// Tracks `route`, smoothed and resampled as `[path]` says ([`Route::smoothed`]).
    pub fn new(route: Route, settings: TrackerSettings) -> Self {
        let route = route.smoothed(settings.smoothing_m, settings.resample_m);
        let pid = LateralPid::new(settings.gains, settings.limits, settings.period_s);
        PathTracker { route, settings, pid, cursor: RouteCursor::default(), mode: TrackerMode::Tracking }
    }

    pub fn route(&self) -> &Route {
        &self.route
    }

    pub fn mode(&self) -> TrackerMode {
        self.mode
    }

    /// One control period with the vehicle at `pose` (odometer frame).
    pub fn step(&mut self, pose: Pose2) -> TrackerOutput {
        let s = &self.settings;
        let proj = self.route.project_heading(pose.position(), pose.yaw_rad, self.cursor, s.search_window_m);
        self.cursor = proj.cursor;
        let theta = wrap_pi(pose.yaw_rad - proj.route_yaw_rad);
        let remaining = (self.route.length_m() - proj.cursor.s_m).max(0.0);
        let mut out = TrackerOutput {
            tracks: TrackSpeeds::ZERO,
            mode: self.mode,
            cross_track_m: proj.cross_track_m,
            heading_error_rad: theta,
            progress_m: proj.cursor.s_m,
            remaining_m: remaining,
            segment: proj.cursor.segment,
            steer_mps: 0.0,
        };
        if matches!(self.mode, TrackerMode::Arrived | TrackerMode::OffRoute) {
            return out;
        }
        // the end: projection clamps a vehicle past the final point onto it, so remaining reads 0 there
        if remaining <= s.end_tolerance_m {
            self.mode = TrackerMode::Arrived;
        } else if proj.distance_m > s.off_route_limit_m {
            self.mode = TrackerMode::OffRoute;
        } else if self.mode == TrackerMode::Pivoting && theta.abs() < s.pivot_exit_rad {
            self.mode = TrackerMode::Tracking;
            self.pid.reset();
        } else if self.mode == TrackerMode::Tracking && theta.abs() > s.pivot_enter_rad {
            self.mode = TrackerMode::Pivoting;
        }
        out.mode = self.mode;
        let (v, u) = match self.mode {
            TrackerMode::Arrived | TrackerMode::OffRoute => {
                self.pid.reset();
                return out;
            }
            TrackerMode::Pivoting => {
                // on the spot, closing half the heading error per period: ω = −θ/(2T), u = −ω·L_r
                self.pid.reset();
                let max = s.limits.max_steer_mps;
                (0.0, (theta * s.track_centre_distance_m / (2.0 * s.period_s)).clamp(-max, max))
            }
            TrackerMode::Tracking => {
                let v_route = self.route.speed_mps(proj.cursor.segment).unwrap_or(s.cruise_speed_mps);
                let ramp = if s.end_slowdown_m > 0.0 { (remaining / s.end_slowdown_m).clamp(0.2, 1.0) } else { 1.0 };
                let v = v_route * ramp;
                // desired turn rate V·κ, i.e. u = −V·κ·L_r
                let u_ff = if s.curvature_feedforward {
                    -v * self.route.curvature_at(proj.cursor.s_m, s.curvature_window_m) * s.track_centre_distance_m
                } else {
                    0.0
                };
                (v, self.pid.update(proj.cross_track_m, theta, u_ff))
            }
        };
        // steering priority: keep u, reduce the forward speed so that neither track exceeds the limit
        let half = (0.5 * u.abs()).min(s.max_track_speed_mps);
        let u = u.clamp(-2.0 * half, 2.0 * half);
        let headroom = s.max_track_speed_mps - half;
        let v = v.clamp(-headroom, headroom);
        out.tracks = TrackSpeeds { left_mps: v + 0.5 * u, right_mps: v - 0.5 * u };
        out.steer_mps = u;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point2;

    fn settings() -> TrackerSettings {
        TrackerSettings::new(&VehicleConfig::default(), &PathConfig::default(), &ControlConfig::default())
    }

    fn straight(len: f64) -> Route {
        Route::new(&[(Point2::new(0.0, 0.0), None), (Point2::new(len, 0.0), None)]).unwrap()
    }

    #[test]
    fn on_the_route_it_drives_straight_at_cruise_speed() {
        let mut t = PathTracker::new(straight(50.0), settings());
        let out = t.step(Pose2::new(1.0, 0.0, 0.0));
        assert_eq!(out.mode, TrackerMode::Tracking);
        assert!((out.tracks.left_mps - 0.25).abs() < 1e-12 && (out.tracks.right_mps - 0.25).abs() < 1e-12);
        assert!((out.remaining_m - 49.0).abs() < 1e-12);
    }

    #[test]
    fn left_of_the_route_the_left_track_runs_faster() {
        let mut t = PathTracker::new(straight(50.0), settings());
        let out = t.step(Pose2::new(1.0, 0.1, 0.0));
        assert!(out.tracks.left_mps > out.tracks.right_mps, "{out:?}");
    }

    #[test]
    fn tracks_never_exceed_the_speed_limit() {
        let mut t = PathTracker::new(straight(50.0), settings());
        for k in 0..40 {
            let out = t.step(Pose2::new(1.0, 1.2 * (f64::from(k) * 0.7).sin(), 0.5 * (f64::from(k) * 1.3).cos()));
            let vmax = VehicleConfig::default().max_track_speed_mps;
            assert!(out.tracks.left_mps.abs() <= vmax + 1e-12 && out.tracks.right_mps.abs() <= vmax + 1e-12, "{out:?}");
        }
    }

    #[test]
    fn a_large_heading_error_turns_on_the_spot_towards_the_route() {
        let mut t = PathTracker::new(straight(50.0), settings());
        let out = t.step(Pose2::new(1.0, 0.0, 1.5));
        assert_eq!(out.mode, TrackerMode::Pivoting);
        assert_eq!(out.tracks.left_mps, -out.tracks.right_mps);
        assert!(out.tracks.left_mps > 0.0, "pointing left: turn clockwise");
        // hysteresis: 30° is still pivoting, 5° resumes tracking
        assert_eq!(t.step(Pose2::new(1.0, 0.0, 0.5)).mode, TrackerMode::Pivoting);
        assert_eq!(t.step(Pose2::new(1.0, 0.0, 0.08)).mode, TrackerMode::Tracking);
    }

    #[test]
    fn the_end_of_the_route_stops_the_vehicle_for_good() {
        let mut t = PathTracker::new(straight(1.0), settings());
        let out = t.step(Pose2::new(0.98, 0.0, 0.0));
        assert_eq!(out.mode, TrackerMode::Arrived);
        assert_eq!(out.tracks, TrackSpeeds::ZERO);
        assert_eq!(t.step(Pose2::new(5.0, 0.0, 0.0)).tracks, TrackSpeeds::ZERO);
    }

    #[test]
    fn leaving_the_route_stops_the_vehicle() {
        let mut t = PathTracker::new(straight(10.0), settings());
        let out = t.step(Pose2::new(1.0, 2.0, 0.0));
        assert_eq!(out.mode, TrackerMode::OffRoute);
        assert_eq!(out.tracks, TrackSpeeds::ZERO);
        assert_eq!(t.step(Pose2::new(1.0, 0.0, 0.0)).mode, TrackerMode::OffRoute);
    }

    #[test]
    fn speed_ramps_down_before_the_end() {
        let mut t = PathTracker::new(straight(1.0), settings());
        let out = t.step(Pose2::new(0.75, 0.0, 0.0));
        let v = 0.5 * (out.tracks.left_mps + out.tracks.right_mps);
        assert!((v - 0.125).abs() < 1e-9, "{v}");
    }
}
