//! `[localizer]`: how GNSS fixes, odometer poses, the IMU and the track speeds become one pose.

use serde::{Deserialize, Serialize};

use crate::validate::{Invalid, check, in_range};

/// The localization method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Ours: one filter of the odometer, the RTK fixes (gated, debounced), the gyro and the tracks.
    #[default]
    Fused,
    /// The paper's switch, as printed: status 2 → the GNSS/INS pose, otherwise the odometer's;
    /// the odometer re-anchored at each row end where the status is 2.
    Paper,
    /// The paper's comparison method: a loosely coupled GNSS/INS Kalman filter with Sage–Husa
    /// adaptive measurement noise, every fix whatever its quality.
    GnssInsAkf,
}

impl Method {
    pub const ALL: [Method; 3] = [Method::Fused, Method::Paper, Method::GnssInsAkf];

    pub fn name(self) -> &'static str {
        match self {
            Method::Fused => "fused",
            Method::Paper => "paper",
            Method::GnssInsAkf => "gnss_ins_akf",
        }
    }

    /// Whether the method reads the LiDAR odometer at all.
    pub fn uses_lidar(self) -> bool {
        !matches!(self, Method::GnssInsAkf)
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Method {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| format!("found `{}`, expected one of fused, paper, gnss_ins_akf", crate::text::excerpt(s)))
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocalizerConfig {
    pub method: Method,
    /// A fix or an odometer pose older than this no longer counts as current (s).
    pub max_input_age_s: f64,
    /// Receive time minus measurement time of a fix whose sentences carry no time of day (s).
    pub fix_latency_s: f64,
    /// Fixes used per second at most (0: every one): a receiver that writes its solution with every
    /// IMU sample (`$GPCHC` at 50–100 Hz) says the same thing many times over, its errors correlated
    /// over seconds; the ones in between are counted and left out.
    pub max_fix_rate_hz: f64,
    /// Horizontal σ of an RTK fixed solution when the receiver reports none (m).
    pub rtk_sigma_m: f64,
    /// Reported σ of RTK fixes is multiplied by this: the receiver's errors are correlated over
    /// seconds, so ten fixes a second carry far less than ten independent measurements.
    pub rtk_sigma_scale: f64,
    /// σ of the INS heading while RTK is fixed (degrees); without RTK the heading is not used.
    pub heading_sigma_deg: f64,
    /// After an RTK outage the receiver's INS heading carries the outage's drift until its own
    /// filter has converged again: its headings are set aside for as long as the outage lasted, up
    /// to this (s; 0: used at once).
    pub ins_heading_settle_s: f64,
    /// Innovation gate of a fix (χ², 2 degrees of freedom: 13.8 rejects 0.1 % of good fixes).
    pub gate_chi2: f64,
    /// After an RTK outage, fixes must pass the gate for this long before they are used (s).
    pub rtk_debounce_s: f64,
    /// RTK fixes that fail the gate but agree with each other for this long re-anchor the estimate
    /// (the estimate, not the fixes, has drifted) (s).
    pub rtk_rejoin_s: f64,
    /// White error of one odometer pose, along and across the vehicle's heading (m) and in yaw (°).
    pub odom_sigma_along_m: f64,
    pub odom_sigma_cross_m: f64,
    pub odom_sigma_yaw_deg: f64,
    /// Along the weak direction of a degenerate scan the odometer's σ is this many times larger.
    pub odom_degenerate_factor: f64,
    /// The odometer's frame drifts as a random walk: σ after 1 m of travel (m, and ° of yaw), and
    /// per radian turned (°). The position's: the odometer's error across the row, and along it
    /// once its scale is taken out, does not grow from 5 to 30 m of travel (0.011–0.012 m RMS, the
    /// drift table of `docs/results.md`); a walk of 0.0025 m/√m reaches that level in 20 m, a net's length.
    pub odom_drift_m_per_sqrt_m: f64,
    pub odom_drift_yaw_deg_per_sqrt_m: f64,
    pub odom_drift_yaw_deg_per_sqrt_rad: f64,
    /// `fused` estimates the odometer's scale error (a row is a corridor: along it the odometer
    /// measures distances a few tenths of a percent short or long) as a state of its own while RTK is
    /// good: its σ before any fix (a fraction: 0.005 is 0.5 %), and how much it may wander per √m
    /// travelled (from one row to the next).
    pub odom_scale_sigma: f64,
    pub odom_scale_drift_per_sqrt_m: f64,
    /// Dead reckoning between scans: σ of the track speed as a fraction of it, and of the sideways
    /// slip (m/s at 0.3 m/s, in proportion to the speed).
    pub speed_sigma_fraction: f64,
    pub side_slip_sigma_mps: f64,
    /// Gyro angle random walk (°/√h) and bias instability (°/h) of the IMU.
    pub gyro_arw_deg_per_sqrt_h: f64,
    pub gyro_bias_deg_per_h: f64,
    /// How well `[vehicle]` is known — the σ of what an installer measures with a tape and a level:
    /// the LiDAR's yaw on the chassis (°), and each sensor's place across the ground (m, per axis).
    /// `fused` estimates the yaw and the antenna's and the LiDAR's places from RTK-fixed motion, and
    /// carries in its covariance what it cannot see of them.
    pub lidar_yaw_sigma_deg: f64,
    pub lever_arm_sigma_m: f64,
    /// σ of the tracks' turn rate against the chassis' (a fraction): skid steering turns less than
    /// the tracks' difference over the gauge says. `fused` estimates it where no gyro turns it.
    pub track_turn_scale_sigma: f64,
    /// The output moves towards a correction by at most this per second (m/s, °/s): bumpless.
    pub correction_rate_mps: f64,
    pub correction_rate_deg_per_s: f64,
    /// While RTK is good, the odometer is re-anchored at least this often (s; 0: only at row ends).
    pub reanchor_interval_s: f64,
    /// Health: degraded beyond this 95 % position radius, lost beyond the second (m).
    pub degraded_sigma95_m: f64,
    pub lost_sigma95_m: f64,
    /// `gnss_ins_akf`: Sage–Husa forgetting factor b (0.9–0.999; the weight of a new innovation
    /// decays as (1 − b)/(1 − b^k)).
    pub akf_forgetting: f64,
    /// `gnss_ins_akf`: accelerometer velocity random walk (m/s/√h) and bias instability (m/s²).
    pub akf_accel_vrw_mps_per_sqrt_h: f64,
    pub akf_accel_bias_mps2: f64,
    /// `gnss_ins_akf`: σ of the non-holonomic constraint (no sideways or vertical velocity, m/s).
    pub akf_nhc_sigma_mps: f64,
    /// `fused`: the tree rows either side of a lane of the route, as each scan sees them, are a
    /// measurement of the vehicle's place across the lane and its heading along it. Off by default
    /// until it leaves an RTK-covered orchard as it was (`docs/results.md`).
    pub rows: bool,
    /// σ of a lane's centre line (midway between its rows) off the route's lane, before RTK has
    /// measured it (m): how straight the rows were planted and how well the route was drawn.
    pub row_offset_sigma_m: f64,
    /// Scans share most of their trees: the rows' errors (the trees' places) are correlated over
    /// this distance driven (m) ...
    pub row_correlation_m: f64,
    /// ... and a scan's rows are used every this much of it (m), each weighed as one of the
    /// correlation length's share.
    pub row_update_m: f64,
    /// How far the route's lanes run on beyond the rows' ends, along them (m; 0: the lanes end where
    /// the trees do, as `route orchard` draws them), and its σ: where the rows' end is seen, it is an
    /// along-track measurement of the vehicle against the lane's end.
    pub lane_overrun_m: f64,
    pub lane_overrun_sigma_m: f64,
}

impl Default for LocalizerConfig {
    fn default() -> Self {
        LocalizerConfig {
            method: Method::Fused,
            max_input_age_s: 0.5,
            fix_latency_s: 0.05,
            max_fix_rate_hz: 10.0,
            rtk_sigma_m: 0.015,
            rtk_sigma_scale: 2.5,
            heading_sigma_deg: 0.3,
            ins_heading_settle_s: 15.0,
            gate_chi2: 13.8,
            rtk_debounce_s: 1.0,
            rtk_rejoin_s: 10.0,
            odom_sigma_along_m: 0.02,
            odom_sigma_cross_m: 0.008,
            odom_sigma_yaw_deg: 0.2,
            odom_degenerate_factor: 4.0,
            odom_drift_m_per_sqrt_m: 0.0025,
            odom_drift_yaw_deg_per_sqrt_m: 0.02,
            odom_drift_yaw_deg_per_sqrt_rad: 0.3,
            odom_scale_sigma: 0.005,
            odom_scale_drift_per_sqrt_m: 1e-4,
            speed_sigma_fraction: 0.05,
            side_slip_sigma_mps: 0.02,
            gyro_arw_deg_per_sqrt_h: 1.0,
            gyro_bias_deg_per_h: 20.0,
            lidar_yaw_sigma_deg: 1.0,
            lever_arm_sigma_m: 0.02,
            track_turn_scale_sigma: 0.3,
            correction_rate_mps: 0.04,
            correction_rate_deg_per_s: 2.0,
            reanchor_interval_s: 30.0,
            degraded_sigma95_m: 0.10,
            lost_sigma95_m: 0.50,
            akf_forgetting: 0.97,
            akf_accel_vrw_mps_per_sqrt_h: 0.1,
            akf_accel_bias_mps2: 5e-3,
            akf_nhc_sigma_mps: 0.05,
            rows: false,
            row_offset_sigma_m: 0.05,
            row_correlation_m: 8.0,
            row_update_m: 0.5,
            lane_overrun_m: 0.0,
            lane_overrun_sigma_m: 0.5,
        }
    }
}

impl LocalizerConfig {
    /// Whether the method measures the vehicle against the tree rows.
    pub fn uses_rows(&self) -> bool {
        self.rows && self.method == Method::Fused
    }

    pub fn validate(&self, e: &mut Vec<Invalid>) {
        in_range(e, "localizer.max_input_age_s", self.max_input_age_s, 0.05, 10.0);
        in_range(e, "localizer.fix_latency_s", self.fix_latency_s, 0.0, 1.0);
        in_range(e, "localizer.max_fix_rate_hz", self.max_fix_rate_hz, 0.0, 1000.0);
        in_range(e, "localizer.rtk_sigma_m", self.rtk_sigma_m, 1e-3, 1.0);
        in_range(e, "localizer.rtk_sigma_scale", self.rtk_sigma_scale, 0.5, 20.0);
        in_range(e, "localizer.heading_sigma_deg", self.heading_sigma_deg, 0.01, 10.0);
        in_range(e, "localizer.ins_heading_settle_s", self.ins_heading_settle_s, 0.0, 600.0);
        in_range(e, "localizer.gate_chi2", self.gate_chi2, 1.0, 1e3);
        in_range(e, "localizer.rtk_debounce_s", self.rtk_debounce_s, 0.0, 30.0);
        in_range(e, "localizer.rtk_rejoin_s", self.rtk_rejoin_s, 1.0, 600.0);
        in_range(e, "localizer.odom_sigma_along_m", self.odom_sigma_along_m, 1e-4, 1.0);
        in_range(e, "localizer.odom_sigma_cross_m", self.odom_sigma_cross_m, 1e-4, 1.0);
        in_range(e, "localizer.odom_sigma_yaw_deg", self.odom_sigma_yaw_deg, 1e-4, 10.0);
        in_range(e, "localizer.odom_degenerate_factor", self.odom_degenerate_factor, 1.0, 100.0);
        in_range(e, "localizer.odom_drift_m_per_sqrt_m", self.odom_drift_m_per_sqrt_m, 0.0, 1.0);
        in_range(e, "localizer.odom_drift_yaw_deg_per_sqrt_m", self.odom_drift_yaw_deg_per_sqrt_m, 0.0, 10.0);
        in_range(e, "localizer.odom_drift_yaw_deg_per_sqrt_rad", self.odom_drift_yaw_deg_per_sqrt_rad, 0.0, 10.0);
        in_range(e, "localizer.odom_scale_sigma", self.odom_scale_sigma, 0.0, 0.2);
        in_range(e, "localizer.odom_scale_drift_per_sqrt_m", self.odom_scale_drift_per_sqrt_m, 0.0, 0.01);
        in_range(e, "localizer.speed_sigma_fraction", self.speed_sigma_fraction, 1e-3, 1.0);
        in_range(e, "localizer.side_slip_sigma_mps", self.side_slip_sigma_mps, 0.0, 1.0);
        in_range(e, "localizer.gyro_arw_deg_per_sqrt_h", self.gyro_arw_deg_per_sqrt_h, 1e-3, 100.0);
        in_range(e, "localizer.gyro_bias_deg_per_h", self.gyro_bias_deg_per_h, 1e-3, 1e4);
        in_range(e, "localizer.lidar_yaw_sigma_deg", self.lidar_yaw_sigma_deg, 1e-3, 10.0);
        in_range(e, "localizer.lever_arm_sigma_m", self.lever_arm_sigma_m, 1e-4, 0.5);
        in_range(e, "localizer.track_turn_scale_sigma", self.track_turn_scale_sigma, 1e-3, 1.0);
        in_range(e, "localizer.correction_rate_mps", self.correction_rate_mps, 1e-3, 10.0);
        in_range(e, "localizer.correction_rate_deg_per_s", self.correction_rate_deg_per_s, 1e-2, 180.0);
        in_range(e, "localizer.reanchor_interval_s", self.reanchor_interval_s, 0.0, 3600.0);
        in_range(e, "localizer.degraded_sigma95_m", self.degraded_sigma95_m, 1e-3, 100.0);
        check(
            e,
            self.lost_sigma95_m.is_finite() && self.lost_sigma95_m > self.degraded_sigma95_m,
            "localizer.lost_sigma95_m",
            self.lost_sigma95_m,
            format!("a number above localizer.degraded_sigma95_m = {}", self.degraded_sigma95_m),
        );
        in_range(e, "localizer.akf_forgetting", self.akf_forgetting, 0.5, 0.9999);
        in_range(e, "localizer.akf_accel_vrw_mps_per_sqrt_h", self.akf_accel_vrw_mps_per_sqrt_h, 1e-4, 100.0);
        in_range(e, "localizer.akf_accel_bias_mps2", self.akf_accel_bias_mps2, 0.0, 10.0);
        in_range(e, "localizer.akf_nhc_sigma_mps", self.akf_nhc_sigma_mps, 1e-3, 10.0);
        in_range(e, "localizer.row_offset_sigma_m", self.row_offset_sigma_m, 1e-3, 5.0);
        check(
            e,
            self.lane_overrun_m.is_finite() && self.lane_overrun_m.abs() <= 100.0,
            "localizer.lane_overrun_m",
            self.lane_overrun_m,
            "a number of metres in [-100, 100]".into(),
        );
        in_range(e, "localizer.lane_overrun_sigma_m", self.lane_overrun_sigma_m, 1e-3, 100.0);
        in_range(e, "localizer.row_correlation_m", self.row_correlation_m, 0.01, 1000.0);
        check(
            e,
            self.row_update_m.is_finite() && self.row_update_m > 0.0 && self.row_update_m <= self.row_correlation_m,
            "localizer.row_update_m",
            self.row_update_m,
            format!("a number above 0 and at most localizer.row_correlation_m = {}", self.row_correlation_m),
        );
    }
}
