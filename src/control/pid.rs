//! The path-tracking PID of eq. 26–28, in SI units:
//!
//! u = Kp1·d + Kp2·θ + KI·∫d dt + KD·ḋ  (+ a curvature feed-forward),  v_l = v + u/2,  v_r = v − u/2
//!
//! with d the cross-track error (m, positive left of the route), θ the heading error (rad,
//! counter-clockwise positive) and u the track-speed difference v_l − v_r (m/s). With these signs
//! positive gains steer back: a vehicle left of the route (d > 0) or pointing left of it (θ > 0) gets
//! u > 0, the left track faster, a clockwise turn.
//!
//! The paper's eq. 28 sums Σd and differences Δd per sample without T; ours integrate and
//! differentiate in time, so a gain means the same at any control period: KI_paper = KI·T and
//! KD_paper = KD/T.
//!
//! Around the law: the position terms Kp1·d + KI·∫d are bounded by Kp2·θ_max, so that far from the
//! route the vehicle approaches it at no more than θ_max (35° by default) instead of swerving
//! across; the integral is clamped and frozen while a bound holds it (anti-windup); u is bounded
//! and rate-limited.

use serde::{Deserialize, Serialize};

/// The four gains, in SI units (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PidGains {
    pub kp_lateral_mps_per_m: f64,
    pub kp_heading_mps_per_rad: f64,
    pub ki_mps_per_m_s: f64,
    pub kd_mps_per_mps: f64,
}

/// Named gain sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PidPreset {
    /// Tuned here on the kinematic model at T = 0.25 s, v = 0.25 m/s, L_r = 0.6 m: the gentlest
    /// gains (smallest Kp1) that meet the paper's step-response spec on both the ideal model and
    /// the model with the configured motor lag, with the integral removing the offset that track
    /// slip leaves (the grid search is `examples/tune_pid.rs`; figures in `tests/integration/control_loop.rs` and
    /// `docs/results.md`). KD = 0: the heading term already damps the loop (θ ≈ ḋ/V, from the INS heading,
    /// which is smooth), while differencing d at 4 Hz would turn 1.5 cm of RTK noise into 8 cm/s of
    /// ḋ noise.
    Tuned,
    /// The default: the `tuned` loop's damping (ζ ≈ 0.65 on the kinematic model) at 0.6 of its
    /// bandwidth, so that it tolerates the delay of a live vehicle's pose. The heading loop alone
    /// is an integrator of gain Kp2/L_r behind the loop's delay τ (a scan, the odometer, a fix's
    /// latency, half a control period: 0.3–0.5 s on a loaded computer), and it oscillates once
    /// τ ≥ π/2 · L_r/Kp2: 0.59 s with `tuned`'s Kp2 = 1.6, 0.94 s with this Kp2 = 1.0. With
    /// Kp1 = 4, ωn = √(V·Kp1/L_r) = 1.3 rad/s at 0.25 m/s and ζ = Kp2/(2·√(V·Kp1·L_r)) = 0.65;
    /// KI = 0.8 keeps `tuned`'s Kp1/KI = 5 s. Slower than the paper's step-response spec (rise
    /// 1.3 s, not ≤ 1 s; `tests/integration/control_loop.rs`), and the tracks weave far less: in the live
    /// daemon after the GNSS receiver was replugged, yaw σ 0.04 rad against `tuned`'s 0.19 rad.
    #[default]
    Robust,
    /// The paper's Kp1 = 59.6, Kp2 = 0.65, KI = 1.2, KD = 6.5 (units unstated), read as
    /// [`PAPER_UNITS`] explains.
    Paper,
}

/// How the paper's unit-less gains are read: d in metres, θ in **degrees**, u in **cm/s**, and Σd,
/// Δd per 0.25 s sample as printed (so KI = 1.2 / 100 / T and KD = 6.5 / 100 · T in SI).
///
/// Derivation: on the kinematic model the lateral loop is d̈ ≈ −(V·Kp1/L_r)·d − (Kp2_eff/L_r)·ḋ;
/// with u = c·u_SI (c the unit of u) its damping ratio is ζ ≈ Kp2_eff / (2·√(V·Kp1·L_r)), where
/// Kp2_eff = Kp2 + KD·T·V folds the per-sample derivative into the heading term. With θ in radians,
/// ζ ≈ 0.18·√c: below 0.2 for any c ≤ 1 m/s, and the simulated loop indeed never settles to ±2 cm for
/// c from 0.001 to 1 m/s. With d in centimetres it oscillates as well. With d in metres and θ in
/// degrees, ζ ≈ 6.3·√c, and c = 0.01 m/s (u in cm/s, the natural unit for a robot driving 25 cm/s)
/// gives ζ ≈ 0.63: well damped. Under this reading the paper's law makes a slow, well-damped
/// tracker (10–90 % rise 3.1 s, settling to ±2 cm 10.75 s as its integral winds up; with our integral
/// band 3.6 s and 4.3 s; `tests/integration/control_loop.rs`), not the ≤ 1 s and ≤ 2 s of its Figure 11. No
/// reading we tried reproduces both its gains and its figure.
pub const PAPER_UNITS: &str = "d in m, theta in degrees, u in cm/s, per-sample sum and difference";
/// The paper's sampling period, which its per-sample KI and KD assume.
pub const PAPER_PERIOD_S: f64 = 0.25;
/// cm/s per m/s, and degrees per radian: the paper's units of u and θ.
const PAPER_U_PER_SI: f64 = 100.0;
const PAPER_THETA_PER_RAD: f64 = 180.0 / std::f64::consts::PI;

impl PidPreset {
    pub fn gains(self) -> PidGains {
        match self {
            PidPreset::Tuned => PidGains {
                kp_lateral_mps_per_m: 10.0,
                kp_heading_mps_per_rad: 1.6,
                ki_mps_per_m_s: 2.0,
                kd_mps_per_mps: 0.0,
            },
            PidPreset::Robust => PidGains {
                kp_lateral_mps_per_m: 4.0,
                kp_heading_mps_per_rad: 1.0,
                ki_mps_per_m_s: 0.8,
                kd_mps_per_mps: 0.0,
            },
            PidPreset::Paper => PidGains {
                kp_lateral_mps_per_m: 59.6 / PAPER_U_PER_SI,
                kp_heading_mps_per_rad: 0.65 * PAPER_THETA_PER_RAD / PAPER_U_PER_SI,
                ki_mps_per_m_s: 1.2 / PAPER_U_PER_SI / PAPER_PERIOD_S,
                kd_mps_per_mps: 6.5 / PAPER_U_PER_SI * PAPER_PERIOD_S,
            },
        }
    }
}

/// Output bounds of the controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidLimits {
    pub integral_limit_m_s: f64,
    /// The integral only accumulates while |d| is at most this: it is there to remove the small
    /// steady offset that slip leaves, not to wind up during a large correction.
    pub integral_band_m: f64,
    pub max_steer_mps: f64,
    pub steer_rate_limit_mps2: f64,
    /// Bound on the steering the position terms (Kp1·d + KI·∫d) may ask for, as the heading error
    /// whose Kp2 term would cancel it: the vehicle approaches the route at most at this angle.
    pub max_approach_angle_rad: f64,
}

/// The controller's state between ticks.
#[derive(Debug, Clone, PartialEq)]
pub struct LateralPid {
    gains: PidGains,
    limits: PidLimits,
    period_s: f64,
    integral_m_s: f64,
    previous_d_m: Option<f64>,
    previous_u_mps: f64,
}

impl LateralPid {
    pub fn new(gains: PidGains, limits: PidLimits, period_s: f64) -> Self {
        LateralPid { gains, limits, period_s, integral_m_s: 0.0, previous_d_m: None, previous_u_mps: 0.0 }
    }

    /// Forgets the integral, the previous error and the previous output (after a stop or a pivot).
    pub fn reset(&mut self) {
        self.integral_m_s = 0.0;
        self.previous_d_m = None;
        self.previous_u_mps = 0.0;
    }

    pub fn integral_m_s(&self) -> f64 {
        self.integral_m_s
    }

    /// One control period: cross-track error `d_m`, heading error `theta_rad`, and a feed-forward
    /// `u_ff_mps` (added before the bounds). Returns u = v_l − v_r.
    pub fn update(&mut self, d_m: f64, theta_rad: f64, u_ff_mps: f64) -> f64 {
        let g = &self.gains;
        let t = self.period_s;
        let d_rate = self.previous_d_m.map_or(0.0, |prev| (d_m - prev) / t);
        self.previous_d_m = Some(d_m);
        let lim = self.limits.integral_limit_m_s;
        let trial = if d_m.abs() <= self.limits.integral_band_m {
            (self.integral_m_s + d_m * t).clamp(-lim, lim)
        } else {
            self.integral_m_s
        };
        // the position terms, bounded so that they never ask for more than the approach angle
        let max_position = if g.kp_heading_mps_per_rad > 0.0 {
            g.kp_heading_mps_per_rad * self.limits.max_approach_angle_rad
        } else {
            f64::INFINITY
        };
        let position = |i: f64| g.kp_lateral_mps_per_m * d_m + g.ki_mps_per_m_s * i;
        let rest = g.kp_heading_mps_per_rad * theta_rad + g.kd_mps_per_mps * d_rate + u_ff_mps;
        // anti-windup: integrate unless a bound is hit and integrating would push further into it
        let saturated =
            position(trial).abs() > max_position || (position(trial) + rest).abs() > self.limits.max_steer_mps;
        if !(saturated && trial.abs() > self.integral_m_s.abs()) {
            self.integral_m_s = trial;
        }
        let max = self.limits.max_steer_mps;
        let step = self.limits.steer_rate_limit_mps2 * t;
        let u = (position(self.integral_m_s).clamp(-max_position, max_position) + rest)
            .clamp(-max, max)
            .clamp(self.previous_u_mps - step, self.previous_u_mps + step);
        self.previous_u_mps = u;
        u
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pid(gains: PidGains) -> LateralPid {
        LateralPid::new(
            gains,
            PidLimits {
                integral_limit_m_s: 0.5,
                integral_band_m: 10.0,
                max_steer_mps: 1.0,
                steer_rate_limit_mps2: 100.0,
                max_approach_angle_rad: 1.5,
            },
            0.25,
        )
    }

    const P_ONLY: PidGains =
        PidGains { kp_lateral_mps_per_m: 2.0, kp_heading_mps_per_rad: 1.0, ki_mps_per_m_s: 0.0, kd_mps_per_mps: 0.0 };

    #[test]
    fn left_of_the_route_or_pointing_left_steers_right() {
        let mut c = pid(P_ONLY);
        assert!(c.update(0.1, 0.0, 0.0) > 0.0);
        c.reset();
        assert!(c.update(0.0, 0.2, 0.0) > 0.0);
        c.reset();
        assert!(c.update(-0.1, -0.2, 0.0) < 0.0);
    }

    #[test]
    fn proportional_terms_add_and_output_is_bounded() {
        let mut c = pid(P_ONLY);
        assert!((c.update(0.1, 0.3, 0.0) - 0.5).abs() < 1e-12);
        assert_eq!(c.update(5.0, 0.0, 0.0), 1.0);
        assert_eq!(c.update(-5.0, 0.0, 0.0), -1.0);
    }

    #[test]
    fn derivative_acts_on_the_change_per_second_and_not_on_the_first_tick() {
        let gains = PidGains { kd_mps_per_mps: 1.0, ..PidGains { kp_lateral_mps_per_m: 0.0, ..P_ONLY } };
        let mut c = pid(PidGains { kp_heading_mps_per_rad: 0.0, ..gains });
        assert_eq!(c.update(0.2, 0.0, 0.0), 0.0);
        // d fell by 0.05 m in 0.25 s: −0.2 m/s
        assert!((c.update(0.15, 0.0, 0.0) + 0.2).abs() < 1e-12);
    }

    #[test]
    fn integral_accumulates_in_time_and_is_clamped() {
        let gains = PidGains {
            kp_lateral_mps_per_m: 0.0,
            kp_heading_mps_per_rad: 0.0,
            ki_mps_per_m_s: 1.0,
            kd_mps_per_mps: 0.0,
        };
        let mut c = pid(gains);
        c.update(0.1, 0.0, 0.0);
        assert!((c.integral_m_s() - 0.025).abs() < 1e-12);
        for _ in 0..1000 {
            c.update(0.1, 0.0, 0.0);
        }
        assert!((c.integral_m_s() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn integral_accumulates_only_near_the_route() {
        let gains = PidGains {
            kp_lateral_mps_per_m: 0.0,
            kp_heading_mps_per_rad: 0.0,
            ki_mps_per_m_s: 1.0,
            kd_mps_per_mps: 0.0,
        };
        let limits = PidLimits {
            integral_limit_m_s: 0.5,
            integral_band_m: 0.05,
            max_steer_mps: 1.0,
            steer_rate_limit_mps2: 100.0,
            max_approach_angle_rad: 1.5,
        };
        let mut c = LateralPid::new(gains, limits, 0.25);
        c.update(0.2, 0.0, 0.0);
        assert_eq!(c.integral_m_s(), 0.0);
        c.update(0.04, 0.0, 0.0);
        assert!((c.integral_m_s() - 0.01).abs() < 1e-12);
    }

    #[test]
    fn integral_does_not_wind_up_while_saturated() {
        let gains = PidGains { ki_mps_per_m_s: 1.0, ..P_ONLY };
        let mut c = pid(gains);
        for _ in 0..20 {
            assert_eq!(c.update(1.0, 0.0, 0.0), 1.0);
        }
        assert_eq!(c.integral_m_s(), 0.0, "saturated from the first tick: nothing integrated");
        // unwinding is always allowed
        c.update(-0.1, 0.0, 0.0);
        assert!(c.integral_m_s() < 0.0);
    }

    #[test]
    fn far_from_the_route_the_approach_angle_is_bounded() {
        let limits = PidLimits {
            integral_limit_m_s: 0.5,
            integral_band_m: 10.0,
            max_steer_mps: 10.0,
            steer_rate_limit_mps2: 1000.0,
            max_approach_angle_rad: 0.5,
        };
        let mut c = LateralPid::new(P_ONLY, limits, 0.25);
        // 2 m off: Kp1·d = 4 is bounded to Kp2·0.5 = 0.5; pointing 0.5 rad towards the route cancels it
        assert!((c.update(2.0, 0.0, 0.0) - 0.5).abs() < 1e-12);
        assert!(c.update(2.0, -0.5, 0.0).abs() < 1e-12);
        // near the route the bound does not act
        c.reset();
        assert!((c.update(0.1, 0.0, 0.0) - 0.2).abs() < 1e-12);
    }

    #[test]
    fn rate_limit_bounds_the_change_per_tick() {
        let mut c = LateralPid::new(
            P_ONLY,
            PidLimits {
                integral_limit_m_s: 0.5,
                integral_band_m: 10.0,
                max_steer_mps: 1.0,
                steer_rate_limit_mps2: 2.0,
                max_approach_angle_rad: 1.5,
            },
            0.25,
        );
        assert!((c.update(1.0, 0.0, 0.0) - 0.5).abs() < 1e-12);
        assert!((c.update(1.0, 0.0, 0.0) - 1.0).abs() < 1e-12);
        assert!((c.update(-1.0, 0.0, 0.0) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn the_paper_preset_reproduces_the_printed_per_sample_gains() {
        let g = PidPreset::Paper.gains();
        // back to the paper's units: u in cm/s, θ in degrees, per-sample sum and difference
        assert!((g.kp_lateral_mps_per_m * 100.0 - 59.6).abs() < 1e-12);
        assert!((g.kp_heading_mps_per_rad * 100.0 * 1f64.to_radians() - 0.65).abs() < 1e-12);
        assert!((g.ki_mps_per_m_s * PAPER_PERIOD_S * 100.0 - 1.2).abs() < 1e-12);
        assert!((g.kd_mps_per_mps / PAPER_PERIOD_S * 100.0 - 6.5).abs() < 1e-12);
    }
}
