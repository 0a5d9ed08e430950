//! `[path]` and `[control]`: following the route and the 4 Hz tracking loop (paper §2.3). Each section
//! checks its own keys; a key whose bound depends on the chassis (the steering bound, the cruise
//! speed, the search window) is checked against `[vehicle]` and points to it when only that is set.

use serde::{Deserialize, Serialize};

use super::pid::{PidGains, PidPreset};
use crate::validate::{Invalid, check, check_with, in_range, shown};
use crate::vehicle::VehicleConfig;

/// Following the route.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PathConfig {
    /// Speed along the route where a waypoint gives none (the paper drives 0.25–0.35 m/s).
    pub cruise_speed_mps: f64,
    /// How far ahead of the current progress the tracker may look for the nearest route point. It
    /// must exceed the distance driven in one control period, and stay below the route length of a
    /// row-end turn so that the tracker never jumps to the neighbouring row.
    pub search_window_m: f64,
    /// The route is done when this little of it remains.
    pub end_tolerance_m: f64,
    /// Distance over which the speed ramps down before the end of the route.
    pub end_slowdown_m: f64,
    /// Half-length of the stretch of route over which the curvature for the feed-forward is averaged.
    pub curvature_window_m: f64,
    /// Longest jump between two lines of a route file (parts of a MultiLineString, Features) that is
    /// driven as a straight line; a longer one refuses the file.
    pub max_gap_m: f64,
    /// The tracker follows the route smoothed along its length with a Gaussian of this σ (m; 0 for
    /// the route as given): a route taught by driving carries the receiver's noise in every point.
    /// Cusps (a reversal on the spot) are kept.
    pub smoothing_m: f64,
    /// ... and resampled every this many metres.
    pub resample_m: f64,
    /// The route file (GeoJSON or CSV, latitude/longitude) that `run` drives when no `--route` is
    /// given; empty for none.
    pub route_file: String,
}

impl Default for PathConfig {
    fn default() -> Self {
        PathConfig {
            cruise_speed_mps: 0.25,
            search_window_m: 2.0,
            end_tolerance_m: 0.05,
            end_slowdown_m: 0.5,
            curvature_window_m: 0.5,
            max_gap_m: 1.0,
            smoothing_m: 0.25,
            resample_m: 0.1,
            route_file: String::new(),
        }
    }
}

/// The 4 Hz path-tracking loop (eq. 25–28).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// Control period T (the paper: 250 ms).
    pub period_ms: u64,
    /// Gain set: "robust" (ours, the default: tolerates a live vehicle's pose delay), "tuned" (ours,
    /// meets the paper's step-response spec, weaves on a delayed pose) or "paper" (the paper's
    /// 59.6 / 0.65 / 1.2 / 6.5 in the scaling derived in `control::pid`). A gain key below overrides
    /// the preset's value.
    pub preset: PidPreset,
    /// Lateral gain Kp1: steering u (m/s of track-speed difference) per metre of cross-track error.
    pub kp_lateral_mps_per_m: Option<f64>,
    /// Heading gain Kp2: u per radian of heading error.
    pub kp_heading_mps_per_rad: Option<f64>,
    /// Integral gain KI: u per metre-second of accumulated cross-track error.
    pub ki_mps_per_m_s: Option<f64>,
    /// Derivative gain KD: u per m/s of cross-track error rate.
    pub kd_mps_per_mps: Option<f64>,
    /// Anti-windup: bound on the integral of the cross-track error.
    pub integral_limit_m_s: f64,
    /// The integral accumulates only while the cross-track error is within this band.
    pub integral_band_m: f64,
    /// Bound on the steering output u = v_left − v_right.
    pub max_steer_mps: f64,
    /// Bound on how fast u may change.
    pub steer_rate_limit_mps2: f64,
    /// Steepest angle at which the tracker steers back towards the route from far off it (bounds
    /// Kp1·d + KI·∫d by Kp2 times this angle).
    pub max_approach_angle_deg: f64,
    /// Add the route's curvature as a feed-forward turn rate (not in the paper; halves the error in
    /// headland turns).
    pub curvature_feedforward: bool,
    /// Heading error above which the tracked chassis stops and turns on the spot.
    pub pivot_enter_heading_deg: f64,
    /// Heading error below which a pivot turn ends and tracking resumes.
    pub pivot_exit_heading_deg: f64,
    /// Stop (zero speeds, route abandoned) when the cross-track error exceeds this.
    pub off_route_limit_m: f64,
    /// The tracker stands still (zero speeds) on a pose whose 95 % position radius exceeds this;
    /// in a lane of the route, whose 95 % bound across the lane does (m) ...
    pub max_pose_sigma95_m: f64,
    /// ... or whose 95 % bound along the lane exceeds this (m): in a lane the rows hold the
    /// vehicle across, and along it an error of this much shifts only where the turn begins.
    pub max_along_sigma95_m: f64,
    /// ... and on a pose that no fix and no scan younger than this went into (s).
    pub max_pose_age_s: f64,
}

impl Default for ControlConfig {
    fn default() -> Self {
        ControlConfig {
            period_ms: 250,
            preset: PidPreset::Robust,
            kp_lateral_mps_per_m: None,
            kp_heading_mps_per_rad: None,
            ki_mps_per_m_s: None,
            kd_mps_per_mps: None,
            integral_limit_m_s: 0.5,
            integral_band_m: 0.05,
            max_steer_mps: 1.2,
            steer_rate_limit_mps2: 6.0,
            max_approach_angle_deg: 35.0,
            curvature_feedforward: true,
            pivot_enter_heading_deg: 50.0,
            pivot_exit_heading_deg: 10.0,
            off_route_limit_m: 1.5,
            max_pose_sigma95_m: 0.30,
            max_along_sigma95_m: 1.0,
            max_pose_age_s: 0.5,
        }
    }
}

impl ControlConfig {
    pub fn period_s(&self) -> f64 {
        self.period_ms as f64 / 1000.0
    }

    /// The preset's gains with this file's overrides applied.
    pub fn gains(&self) -> PidGains {
        let p = self.preset.gains();
        PidGains {
            kp_lateral_mps_per_m: self.kp_lateral_mps_per_m.unwrap_or(p.kp_lateral_mps_per_m),
            kp_heading_mps_per_rad: self.kp_heading_mps_per_rad.unwrap_or(p.kp_heading_mps_per_rad),
            ki_mps_per_m_s: self.ki_mps_per_m_s.unwrap_or(p.ki_mps_per_m_s),
            kd_mps_per_mps: self.kd_mps_per_mps.unwrap_or(p.kd_mps_per_mps),
        }
    }
}

impl ControlConfig {
    pub fn validate(&self, vehicle: &VehicleConfig, e: &mut Vec<Invalid>) {
        check(
            e,
            (20..=1000).contains(&self.period_ms),
            "control.period_ms",
            self.period_ms,
            "an integer in 20..=1000".into(),
        );
        let gains = [
            ("control.kp_lateral_mps_per_m", self.kp_lateral_mps_per_m),
            ("control.kp_heading_mps_per_rad", self.kp_heading_mps_per_rad),
            ("control.ki_mps_per_m_s", self.ki_mps_per_m_s),
            ("control.kd_mps_per_mps", self.kd_mps_per_mps),
        ];
        for (key, gain) in gains {
            if let Some(g) = gain {
                check(e, g.is_finite() && (0.0..=1000.0).contains(&g), key, shown(g), "a gain in [0, 1000]".into());
            }
        }
        in_range(e, "control.integral_limit_m_s", self.integral_limit_m_s, 0.0, 100.0);
        in_range(e, "control.integral_band_m", self.integral_band_m, 0.0, 100.0);
        in_range(e, "control.max_steer_mps", self.max_steer_mps, 0.0, 10.0);
        check_with(
            e,
            self.max_steer_mps <= 2.0 * vehicle.max_track_speed_mps,
            ("control.max_steer_mps", "vehicle.max_track_speed_mps"),
            self.max_steer_mps,
            format!(
                "at most 2 × vehicle.max_track_speed_mps = {} (u = v_left − v_right)",
                2.0 * vehicle.max_track_speed_mps
            ),
        );
        in_range(e, "control.steer_rate_limit_mps2", self.steer_rate_limit_mps2, 0.0, 1000.0);
        in_range(e, "control.max_approach_angle_deg", self.max_approach_angle_deg, 0.0, 90.0);
        in_range(e, "control.pivot_enter_heading_deg", self.pivot_enter_heading_deg, 0.0, 180.0);
        check_with(
            e,
            self.pivot_exit_heading_deg.is_finite()
                && self.pivot_exit_heading_deg > 0.0
                && self.pivot_exit_heading_deg < self.pivot_enter_heading_deg,
            ("control.pivot_exit_heading_deg", "control.pivot_enter_heading_deg"),
            self.pivot_exit_heading_deg,
            format!("a number in (0, control.pivot_enter_heading_deg = {})", self.pivot_enter_heading_deg),
        );
        in_range(e, "control.off_route_limit_m", self.off_route_limit_m, 0.0, 100.0);
        in_range(e, "control.max_pose_sigma95_m", self.max_pose_sigma95_m, 0.001, 100.0);
        in_range(e, "control.max_along_sigma95_m", self.max_along_sigma95_m, 0.001, 100.0);
        in_range(e, "control.max_pose_age_s", self.max_pose_age_s, 0.05, 60.0);
    }
}

impl PathConfig {
    pub fn validate(&self, vehicle: &VehicleConfig, control: &ControlConfig, e: &mut Vec<Invalid>) {
        in_range(e, "path.cruise_speed_mps", self.cruise_speed_mps, 0.0, 5.0);
        check_with(
            e,
            self.cruise_speed_mps <= vehicle.max_track_speed_mps,
            ("path.cruise_speed_mps", "vehicle.max_track_speed_mps"),
            self.cruise_speed_mps,
            format!("at most vehicle.max_track_speed_mps = {}", vehicle.max_track_speed_mps),
        );
        in_range(e, "path.search_window_m", self.search_window_m, 0.0, 50.0);
        let per_tick_m = vehicle.max_track_speed_mps * control.period_s();
        check_with(
            e,
            self.search_window_m >= 2.0 * per_tick_m,
            ("path.search_window_m", "vehicle.max_track_speed_mps"),
            self.search_window_m,
            format!(
                "at least twice the distance driven in one control period at full speed \
                 ({:.3} m = 2 × vehicle.max_track_speed_mps × control.period_ms)",
                2.0 * per_tick_m
            ),
        );
        in_range(e, "path.end_tolerance_m", self.end_tolerance_m, 0.0, 10.0);
        check(
            e,
            self.end_slowdown_m.is_finite() && (0.0..=50.0).contains(&self.end_slowdown_m),
            "path.end_slowdown_m",
            self.end_slowdown_m,
            "a number in [0, 50]".into(),
        );
        in_range(e, "path.curvature_window_m", self.curvature_window_m, 0.0, 10.0);
        check(
            e,
            self.max_gap_m.is_finite() && (0.0..=10_000.0).contains(&self.max_gap_m),
            "path.max_gap_m",
            self.max_gap_m,
            "a distance in [0, 10000] m".into(),
        );
        in_range(e, "path.smoothing_m", self.smoothing_m, 0.0, 5.0);
        in_range(e, "path.resample_m", self.resample_m, 0.01, 5.0);
    }
}
