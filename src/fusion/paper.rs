//! `paper`: the paper's dynamic switching (§2.1.2, §2.2.2–2.2.3), as printed.
//!
//! - When the latest fix's status is 2 (`NavSatStatus.STATUS_GBAS_FIX`; RTK fixed, and RTK float
//!   too with `[gnss] rtk_float_is_differential`), the pose is the GNSS/INS pose: the antenna less
//!   its lever arm, the INS heading. Otherwise it is the odometer's latest pose. No filter, no
//!   debounce: a switch is a jump, and both poses are used as they come (neither is carried
//!   forward to the present).
//! - At each row end where the status is 2, the odometer is reset: its keyframes are cleared and
//!   the current scan becomes the first keyframe with the GNSS pose of that moment. The odometer
//!   applies a reset to the first scan it processes after it; that scan's pose is set to the GNSS
//!   pose at the scan's end (interpolated between the fixes around it), which is the paper's
//!   "current frame … taking the GNSS output at this moment as the pose".
//!
//! Row ends are the two ends of every lane (leaving a row for the headland, entering the next).
//! The paper does not say how long the odometer's own poses are trusted; they are used while
//! younger than `max_input_age_s`, and the pose is lost without either.
//!
//! The covariance is not part of the method; it is reported for the health only: the fix's σ, or
//! a random walk of [`DRIFT_M_PER_SQRT_M`] over the distance since the odometer's frame was set.

use nalgebra::{Matrix3, Vector3};

use super::geometry::{FixObs, Mounting, OdomObs, base_from_antenna, between, compose, interpolate, inverse};
use super::{Action, Estimate, Estimator, LocEvent, LocalizerConfig, Outbox, ResetReason};
use crate::geo::Pose2;
use crate::msg::{HealthReason, ImuSample, PoseSource, STATUS_GBAS_FIX};
use crate::time::Stamp;

/// The odometer's drift without its scale estimated, as one random walk (m/√m): the drift table of
/// `docs/results.md`, along the row at 20–30 m. (`fused` estimates the scale and uses
/// `odom_drift_m_per_sqrt_m` for what is left.)
const DRIFT_M_PER_SQRT_M: f64 = 0.012;

/// A GNSS/INS pose of the chassis.
#[derive(Debug, Clone, Copy)]
struct GnssPose {
    time: Stamp,
    pose: Pose2,
    z_m: f64,
    sigma_m: f64,
    differential: bool,
}

/// The odometer's frame in the navigation frame, for one anchor.
#[derive(Debug, Clone, Copy)]
struct Alignment {
    anchor: u32,
    frame: Pose2,
    z_offset_m: f64,
    /// Distance travelled in this frame, for the reported covariance.
    distance_m: f64,
    last: Pose2,
}

#[derive(Debug, Clone)]
pub struct Paper {
    mounting: Mounting,
    max_age_s: f64,
    white_m: f64,
    /// The two latest GNSS poses with status 2, for interpolating at a scan's time.
    gnss: [Option<GnssPose>; 2],
    latest: Option<GnssPose>,
    /// The last yaw the INS gave (a fix without a heading keeps it).
    yaw_rad: f64,
    alignment: Option<Alignment>,
    odom: Option<(Stamp, Pose2, f64)>,
    reset_pending: bool,
}

impl Paper {
    pub fn new(c: &LocalizerConfig, mounting: Mounting, first: &FixObs, base: Pose2, z_m: f64) -> Paper {
        let g = GnssPose { time: first.time, pose: base, z_m, sigma_m: first.sigma_m, differential: true };
        Paper {
            mounting,
            max_age_s: c.max_input_age_s,
            white_m: c.odom_sigma_along_m,
            gnss: [None, Some(g)],
            latest: Some(g),
            yaw_rad: base.yaw_rad,
            alignment: None,
            odom: None,
            // the set-up reset the localizer asked for
            reset_pending: true,
        }
    }

    /// The GNSS pose at `t`, from the two latest differential fixes (extrapolated a little past
    /// the latest, as the scan may end after it).
    fn gnss_at(&self, t: Stamp) -> Option<GnssPose> {
        let [a, b] = self.gnss;
        let b = b?;
        let Some(a) = a else { return Some(b) };
        let span = b.time.as_secs_f64() - a.time.as_secs_f64();
        if span <= 0.0 || span > 1.0 {
            return Some(b);
        }
        let k = ((t.as_secs_f64() - a.time.as_secs_f64()) / span).clamp(0.0, 3.0);
        Some(GnssPose { time: t, pose: interpolate(a.pose, b.pose, k), ..b })
    }
}

fn age(now: Stamp, t: Stamp) -> f64 {
    now.saturating_since(t).as_secs_f64()
}

impl Estimator for Paper {
    fn fix(&mut self, f: &FixObs, _out: &mut Outbox) {
        if let Some(yaw) = f.yaw_rad {
            self.yaw_rad = yaw;
        }
        let (roll, pitch) = f.tilt.unwrap_or((0.0, 0.0));
        let lever = self.mounting.antenna_level_m(roll, pitch);
        let pose = base_from_antenna(f.antenna, self.yaw_rad, &lever);
        let z = f.antenna_z_m.map_or(self.latest.map_or(0.0, |g| g.z_m), |z| z - lever.z);
        let g = GnssPose { time: f.time, pose, z_m: z, sigma_m: f.sigma_m, differential: f.status == STATUS_GBAS_FIX };
        if g.differential {
            self.gnss = [self.gnss[1], Some(g)];
        }
        self.latest = Some(g);
    }

    fn odom(&mut self, o: &OdomObs, _out: &mut Outbox) {
        match self.alignment {
            Some(a) if a.anchor == o.anchor => {
                let step = between(a.last, o.pose);
                let distance_m = a.distance_m + step.x_m.hypot(step.y_m);
                self.alignment = Some(Alignment { distance_m, last: o.pose, ..a });
            }
            _ => {
                // a new frame: after a reset, the odometer's first pose is the GNSS pose of that moment
                if !self.reset_pending {
                    return;
                }
                let Some(g) = self.gnss_at(o.time) else { return };
                self.reset_pending = false;
                let frame = compose(g.pose, inverse(o.pose));
                self.alignment = Some(Alignment {
                    anchor: o.anchor,
                    frame,
                    z_offset_m: g.z_m - o.z_m,
                    distance_m: 0.0,
                    last: o.pose,
                });
            }
        }
        if let Some(a) = self.alignment {
            self.odom = Some((o.time, compose(a.frame, o.pose), o.z_m + a.z_offset_m));
        }
    }

    fn imu(&mut self, _s: &ImuSample) {}

    fn tracks(&mut self, _t: Stamp, _speed_mps: f64, _turn_radps: f64) {}

    fn row_end(&mut self, now: Stamp, out: &mut Outbox) {
        let Some(g) = self.latest.filter(|g| g.differential && age(now, g.time) <= self.max_age_s) else { return };
        self.reset_pending = true;
        let pose = self.mounting.lidar_of_base(g.pose, g.z_m, 0.0, 0.0);
        out.actions.push(Action::ResetOdometer { pose, stamp: now, reason: ResetReason::RowEnd });
        out.events.push(LocEvent::OdometerReset { t_s: now.as_secs_f64(), reason: ResetReason::RowEnd });
    }

    fn estimate(&mut self, now: Stamp, _out: &mut Outbox) -> Estimate {
        let fresh = |t: Stamp| age(now, t) <= self.max_age_s;
        let mut reasons = Vec::new();
        let gnss = self.latest.filter(|g| g.differential && fresh(g.time));
        if gnss.is_none() {
            reasons.push(HealthReason::NoRtk);
        }
        if let Some(g) = gnss {
            let var = g.sigma_m * g.sigma_m;
            return Estimate {
                pose: g.pose,
                z_m: g.z_m,
                covariance: Matrix3::from_diagonal(&Vector3::new(var, var, 1e-5)),
                source: PoseSource::Gnss,
                speed_mps: 0.0,
                yaw_rate_radps: 0.0,
                reasons,
                lost: false,
            };
        }
        if let (Some((t, pose, z)), Some(a)) = (self.odom, self.alignment)
            && fresh(t)
        {
            let var = self.white_m.powi(2) + DRIFT_M_PER_SQRT_M.powi(2) * a.distance_m;
            return Estimate {
                pose,
                z_m: z,
                covariance: Matrix3::from_diagonal(&Vector3::new(var, var, 1e-4)),
                source: PoseSource::Lidar,
                speed_mps: 0.0,
                yaw_rate_radps: 0.0,
                reasons,
                lost: false,
            };
        }
        // nothing current: the last pose known, lost
        let (pose, z) = match (self.odom, self.latest) {
            (Some((t, p, z)), Some(g)) if t > g.time => (p, z),
            (_, Some(g)) => (g.pose, g.z_m),
            (Some((_, p, z)), None) => (p, z),
            (None, None) => (Pose2::default(), 0.0),
        };
        Estimate {
            pose,
            z_m: z,
            covariance: Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 0.1)),
            source: PoseSource::None,
            speed_mps: 0.0,
            yaw_rate_radps: 0.0,
            reasons,
            lost: true,
        }
    }
}
