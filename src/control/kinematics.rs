//! Differential-track kinematics (paper eq. 20–24): track speeds ↔ body twist, and the discrete pose
//! update, both the paper's Euler step and the exact arc.
//!
//! The paper's robot frame has y forward and x right; ours is REP-103 (x forward, y left, yaw
//! counter-clockwise), which turns its eq. 23 into ẋ = V cos θ, ẏ = V sin θ, θ̇ = (v_r − v_l)/L_r with
//! θ counter-clockwise from the world x axis, the same equations.
//!
//! Euler vs arc, measured by `euler_step_error_on_a_headland_u_turn` below: a 3.5 m headland U-turn
//! (radius 1.75 m, 5.50 m of arc) at V = 0.25 m/s and T = 0.25 s takes 88 steps; the Euler update ends
//! 6.3 cm from the exact end point, the arc update is exact to rounding. Each Euler step points
//! ωT/2 = 1.0° behind the chord it should follow, and those errors add up to ωT/2 × 2R = 6.25 cm
//! across the turn. The heading is exact in both.

use serde::Serialize;

use crate::geo::{Pose2, wrap_pi};
use crate::msg::TrackSpeeds;

/// Velocity of the chassis centre: forward speed and yaw rate (counter-clockwise positive).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct BodyTwist {
    pub v_mps: f64,
    pub omega_radps: f64,
}

/// A differential (skid-steered) tracked chassis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiffTrack {
    /// Distance between the track centres, L_r.
    pub track_centre_distance_m: f64,
}

impl DiffTrack {
    pub fn new(track_centre_distance_m: f64) -> Self {
        DiffTrack { track_centre_distance_m }
    }

    /// Eq. 20–21: V = (v_l + v_r)/2, ω = (v_r − v_l)/L_r.
    pub fn twist(&self, tracks: TrackSpeeds) -> BodyTwist {
        BodyTwist {
            v_mps: 0.5 * (tracks.left_mps + tracks.right_mps),
            omega_radps: (tracks.right_mps - tracks.left_mps) / self.track_centre_distance_m,
        }
    }

    /// The inverse of [`Self::twist`].
    pub fn tracks(&self, twist: BodyTwist) -> TrackSpeeds {
        let half = 0.5 * twist.omega_radps * self.track_centre_distance_m;
        TrackSpeeds { left_mps: twist.v_mps - half, right_mps: twist.v_mps + half }
    }
}

/// Eq. 24 as printed: the heading at the start of the step carries the whole step.
pub fn euler_step(pose: Pose2, twist: BodyTwist, dt_s: f64) -> Pose2 {
    let (s, c) = pose.yaw_rad.sin_cos();
    Pose2 {
        x_m: pose.x_m + twist.v_mps * c * dt_s,
        y_m: pose.y_m + twist.v_mps * s * dt_s,
        yaw_rad: wrap_pi(pose.yaw_rad + twist.omega_radps * dt_s),
    }
}

/// Exact integration of a constant twist over `dt_s`: a circular arc (a straight line when ω = 0).
pub fn arc_step(pose: Pose2, twist: BodyTwist, dt_s: f64) -> Pose2 {
    let dtheta = twist.omega_radps * dt_s;
    let dist = twist.v_mps * dt_s;
    // chord length factor sin(x)/x and direction at mid-heading; stable for small dθ
    let half = 0.5 * dtheta;
    let sinc = if half.abs() < 1e-6 { 1.0 - half * half / 6.0 } else { half.sin() / half };
    let mid = pose.yaw_rad + half;
    Pose2 {
        x_m: pose.x_m + dist * sinc * mid.cos(),
        y_m: pose.y_m + dist * sinc * mid.sin(),
        yaw_rad: wrap_pi(pose.yaw_rad + dtheta),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::PI;

    #[test]
    fn equal_tracks_drive_straight_and_opposite_tracks_pivot() {
        let d = DiffTrack::new(0.6);
        let t = d.twist(TrackSpeeds { left_mps: 0.3, right_mps: 0.3 });
        assert_eq!((t.v_mps, t.omega_radps), (0.3, 0.0));
        let t = d.twist(TrackSpeeds { left_mps: -0.3, right_mps: 0.3 });
        assert_eq!(t.v_mps, 0.0);
        assert!((t.omega_radps - 1.0).abs() < 1e-12, "right faster turns left (counter-clockwise)");
    }

    proptest! {
        #[test]
        fn tracks_and_twist_round_trip(l in -2.0f64..2.0, r in -2.0f64..2.0, width in 0.2f64..2.0) {
            let d = DiffTrack::new(width);
            let back = d.tracks(d.twist(TrackSpeeds { left_mps: l, right_mps: r }));
            prop_assert!((back.left_mps - l).abs() < 1e-12 && (back.right_mps - r).abs() < 1e-12);
        }

        #[test]
        fn arc_steps_compose(v in -1.0f64..1.0, w in -2.0f64..2.0, dt in 0.01f64..1.0) {
            let twist = BodyTwist { v_mps: v, omega_radps: w };
            let start = Pose2::new(1.0, -2.0, 0.3);
            let one = arc_step(start, twist, dt);
            let two = arc_step(arc_step(start, twist, dt / 2.0), twist, dt / 2.0);
            prop_assert!((one.x_m - two.x_m).abs() < 1e-12 && (one.y_m - two.y_m).abs() < 1e-12);
            prop_assert!(wrap_pi(one.yaw_rad - two.yaw_rad).abs() < 1e-12);
        }
    }

    /// Drives a headland U-turn (3.5 m row spacing, radius 1.75 m) at 0.25 m/s with T = 0.25 s.
    fn u_turn(step: fn(Pose2, BodyTwist, f64) -> Pose2) -> Pose2 {
        let radius = 1.75;
        let v = 0.25;
        let dt = 0.25;
        let twist = BodyTwist { v_mps: v, omega_radps: v / radius };
        let steps = (PI * radius / v / dt).round() as usize;
        let mut pose = Pose2::default();
        for _ in 0..steps {
            pose = step(pose, twist, dt);
        }
        // the remaining fraction of a step to complete exactly π
        let rest = (PI * radius / v) - steps as f64 * dt;
        step(pose, twist, rest)
    }

    #[test]
    fn euler_step_error_on_a_headland_u_turn() {
        let exact = u_turn(arc_step);
        assert!(exact.x_m.abs() < 1e-9 && (exact.y_m - 3.5).abs() < 1e-9, "{exact:?}");
        assert!((exact.yaw_rad.abs() - PI).abs() < 1e-9);
        let euler = u_turn(euler_step);
        let err = (euler.x_m - exact.x_m).hypot(euler.y_m - exact.y_m);
        // measured: 6.25 cm (stated in the module doc)
        assert!((0.060..0.065).contains(&err), "Euler U-turn error {err} m");
    }
}
