//! `gnss_ins_akf`: the paper's comparison method — a loosely coupled GNSS/INS Kalman filter with
//! Sage–Husa adaptive measurement noise.
//!
//! **INS**: a planar strapdown mechanisation on every IMU sample. Roll and pitch come from the
//! gyro-and-gravity tilt filter ([`Tilt`]); the specific force is turned into the level frame by
//! them and the filter's yaw, gravity is removed, and the horizontal acceleration integrates into
//! velocity and position; the yaw integrates the gyro's vertical rate less its estimated bias.
//! State (8): position and velocity of the IMU (where the accelerations are measured: a chassis
//! turning on the spot moves an IMU ahead of its centre sideways), yaw, gyro bias, and a horizontal
//! accelerometer bias (which also takes up the gravity a small tilt error leaks into the horizontal:
//! 0.01 rad is 0.1 m/s²). The chassis' pose is the IMU's less its lever arm.
//!
//! **GNSS**: every fix, whatever its quality, updates the antenna position (lever arm from
//! `[vehicle]`), and the velocity and the INS heading where the receiver gives them. The measurement
//! noise of each is estimated from the innovations by the Sage–Husa rule,
//! `R_k = (1 − d_k) R_{k−1} + d_k (ν νᵀ − H P⁻ Hᵀ)`, `d_k = (1 − b)/(1 − b^{k+1})` with the forgetting
//! factor `b = akf_forgetting`, falling back to `(1 − d_k) R_{k−1} + d_k ν νᵀ` when the first form is
//! not positive definite; it starts from the σ the receiver reports and starts again from it when
//! the fix quality changes (the receiver saying its solution changed is information a sensible
//! implementation does not throw away).
//!
//! **Tuning**: process noise from the IMU's datasheet values in `[localizer]`
//! (`gyro_arw_deg_per_sqrt_h`, `gyro_bias_deg_per_h`, `akf_accel_vrw_mps_per_sqrt_h`,
//! `akf_accel_bias_mps2`, the last also covering the tilt filter's error), and, as every land
//! vehicle's GNSS/INS does, a non-holonomic constraint (no sideways velocity, σ `akf_nhc_sigma_mps`)
//! at 10 Hz. No gating and no quality threshold: that is what distinguishes it from `fused`.

use nalgebra::{Matrix2, Matrix3, SMatrix, SVector, UnitQuaternion, Vector2, Vector3};

use super::geometry::{FixObs, Mounting, OdomObs, Tilt};
use super::{Estimate, Estimator, LocalizerConfig, Outbox};
use crate::geo::{Pose2, wrap_pi};
use crate::msg::{FixQuality, HealthReason, ImuSample, PoseSource};
use crate::time::Stamp;

const N: usize = 8;
type Vn = SVector<f64, N>;
type Mn = SMatrix<f64, N, N>;
const PX: usize = 0;
const PY: usize = 1;
const VX: usize = 2;
const VY: usize = 3;
const TH: usize = 4;
const BG: usize = 5;
/// Accelerometer bias in the level heading frame (forward, left): the part of the gravity that a
/// small error of the tilt leaks into the horizontal, too.
const BAX: usize = 6;
const BAY: usize = 7;

/// Period of the non-holonomic constraint (s).
const NHC_PERIOD_S: f64 = 0.1;
/// Correlation time of the accelerometer's noise beyond its bias (s).
const ACCEL_ERROR_CORRELATION_S: f64 = 1.0;
/// Random walk of the horizontal accelerometer bias (m/s² per √s).
const ACCEL_BIAS_WALK_MPS2: f64 = 0.005;

/// One Sage–Husa noise estimate.
#[derive(Debug, Clone, Copy)]
struct Adaptive<const M: usize> {
    r: SMatrix<f64, M, M>,
    k: i32,
    quality: FixQuality,
}

impl<const M: usize> Adaptive<M> {
    fn new(r: SMatrix<f64, M, M>, quality: FixQuality) -> Self {
        Adaptive { r, k: 0, quality }
    }

    fn restart_if(&mut self, quality: FixQuality, r: SMatrix<f64, M, M>) {
        if quality != self.quality {
            *self = Adaptive::new(r, quality);
        }
    }

    fn adapt(&mut self, b: f64, nu: &SVector<f64, M>, hph: &SMatrix<f64, M, M>) {
        let d = (1.0 - b) / (1.0 - b.powi(self.k + 2));
        self.k = self.k.saturating_add(1);
        let outer = nu * nu.transpose();
        let full = (1.0 - d) * self.r + d * (outer - hph);
        let pd = (0..M).all(|i| full[(i, i)] > 1e-8) && full.cholesky().is_some();
        self.r = if pd { full } else { (1.0 - d) * self.r + d * outer };
        for i in 0..M {
            self.r[(i, i)] = self.r[(i, i)].max(1e-8);
        }
    }
}

fn rotate(yaw: f64, v: Vector2<f64>) -> Vector2<f64> {
    let (s, c) = yaw.sin_cos();
    Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

#[derive(Debug, Clone)]
pub struct Akf {
    mounting: Mounting,
    forgetting: f64,
    arw: f64,
    bias_walk: f64,
    accel_q: f64,
    nhc_sigma: f64,
    heading_sigma: f64,
    t: Stamp,
    x: Vn,
    p: Mn,
    tilt: Tilt,
    gyro: Option<f64>,
    accel_level: Vector2<f64>,
    z_m: f64,
    last_nhc: Stamp,
    position: Option<Adaptive<2>>,
    velocity: Option<Adaptive<2>>,
    heading: Option<Adaptive<1>>,
    last_fix: Option<(Stamp, FixQuality)>,
}

impl Akf {
    pub fn new(c: &LocalizerConfig, mounting: Mounting, t: Stamp, pose: Pose2, sigma_m: f64) -> Akf {
        let mut x = Vn::zeros();
        let imu = rotate(pose.yaw_rad, mounting.imu_m.xy());
        x[PX] = pose.x_m + imu.x;
        x[PY] = pose.y_m + imu.y;
        x[TH] = pose.yaw_rad;
        let mut p = Mn::zeros();
        p[(PX, PX)] = sigma_m * sigma_m;
        p[(PY, PY)] = sigma_m * sigma_m;
        p[(VX, VX)] = 0.01;
        p[(VY, VY)] = 0.01;
        p[(TH, TH)] = (2.0 * c.heading_sigma_deg.to_radians()).powi(2);
        let bias = c.gyro_bias_deg_per_h.to_radians() / 3600.0;
        p[(BG, BG)] = bias * bias;
        let accel_bias = c.akf_accel_bias_mps2.max(0.05);
        p[(BAX, BAX)] = accel_bias * accel_bias;
        p[(BAY, BAY)] = accel_bias * accel_bias;
        Akf {
            mounting,
            forgetting: c.akf_forgetting,
            arw: c.gyro_arw_deg_per_sqrt_h.to_radians() / 60.0,
            bias_walk: bias * 0.05,
            accel_q: (c.akf_accel_vrw_mps_per_sqrt_h / 60.0).powi(2)
                + c.akf_accel_bias_mps2.powi(2) * ACCEL_ERROR_CORRELATION_S,
            nhc_sigma: c.akf_nhc_sigma_mps,
            heading_sigma: c.heading_sigma_deg.to_radians(),
            t,
            x,
            p,
            tilt: Tilt::default(),
            gyro: None,
            accel_level: Vector2::zeros(),
            z_m: 0.0,
            last_nhc: t,
            position: None,
            velocity: None,
            heading: None,
            last_fix: Some((t, FixQuality::RtkFixed)),
        }
    }

    fn propagate(&mut self, to: Stamp) {
        if to <= self.t {
            return;
        }
        let dt = to.saturating_since(self.t).as_secs_f64().min(0.5);
        self.t = to;
        let w = self.gyro.map_or(0.0, |g| g - self.x[BG]);
        let th = self.x[TH];
        let (s, c) = th.sin_cos();
        // the level-frame acceleration along the vehicle's heading frame less its bias, turned by the yaw
        let al = self.accel_level - Vector2::new(self.x[BAX], self.x[BAY]);
        let a = Vector2::new(c * al.x - s * al.y, s * al.x + c * al.y);
        self.x[PX] += self.x[VX] * dt + 0.5 * a.x * dt * dt;
        self.x[PY] += self.x[VY] * dt + 0.5 * a.y * dt * dt;
        self.x[VX] += a.x * dt;
        self.x[VY] += a.y * dt;
        self.x[TH] = wrap_pi(th + w * dt);
        let mut f = Mn::identity();
        f[(PX, VX)] = dt;
        f[(PY, VY)] = dt;
        f[(VX, TH)] = -a.y * dt;
        f[(VY, TH)] = a.x * dt;
        if self.gyro.is_some() {
            f[(TH, BG)] = -dt;
        }
        f[(VX, BAX)] = -c * dt;
        f[(VX, BAY)] = s * dt;
        f[(VY, BAX)] = -s * dt;
        f[(VY, BAY)] = -c * dt;
        let mut q = Mn::zeros();
        q[(VX, VX)] = self.accel_q * dt;
        q[(VY, VY)] = self.accel_q * dt;
        q[(PX, PX)] = self.accel_q * dt * dt * dt / 3.0;
        q[(PY, PY)] = self.accel_q * dt * dt * dt / 3.0;
        q[(TH, TH)] = self.arw * self.arw * dt;
        q[(BG, BG)] = self.bias_walk * self.bias_walk * dt;
        // the tilt changes with the ground: the leaked gravity wanders over metres
        q[(BAX, BAX)] = ACCEL_BIAS_WALK_MPS2.powi(2) * dt;
        q[(BAY, BAY)] = ACCEL_BIAS_WALK_MPS2.powi(2) * dt;
        self.p = f * self.p * f.transpose() + q;
    }

    fn update<const M: usize>(&mut self, y: &SVector<f64, M>, h: &SMatrix<f64, M, N>, r: &SMatrix<f64, M, M>) {
        let s = h * self.p * h.transpose() + r;
        let Some(si) = s.try_inverse() else { return };
        let k = self.p * h.transpose() * si;
        self.x += k * y;
        self.x[TH] = wrap_pi(self.x[TH]);
        let i_kh = Mn::identity() - k * h;
        self.p = i_kh * self.p * i_kh.transpose() + k * r * k.transpose();
        self.p = 0.5 * (self.p + self.p.transpose());
    }

    /// The chassis does not slide sideways: the IMU's sideways velocity is the turn rate times its
    /// distance ahead of the centre.
    fn nhc(&mut self) {
        let (s, c) = self.x[TH].sin_cos();
        let w = self.gyro.map_or(0.0, |g| g - self.x[BG]);
        let lateral = -s * self.x[VX] + c * self.x[VY] - w * self.mounting.imu_m.x;
        let mut h = SMatrix::<f64, 1, N>::zeros();
        h[(0, VX)] = -s;
        h[(0, VY)] = c;
        h[(0, TH)] = -c * self.x[VX] - s * self.x[VY];
        let y = SVector::<f64, 1>::new(-lateral);
        let r = SMatrix::<f64, 1, 1>::new(self.nhc_sigma * self.nhc_sigma);
        self.update(&y, &h, &r);
    }
}

impl Estimator for Akf {
    fn fix(&mut self, f: &FixObs, _out: &mut Outbox) {
        self.propagate(f.time);
        self.last_fix = Some((f.time, f.quality));
        let b = self.forgetting;
        let (roll, pitch) = f.tilt.unwrap_or((self.tilt.roll_rad, self.tilt.pitch_rad));
        let lever = self.mounting.antenna_level_m(roll, pitch);
        let imu = nalgebra::UnitQuaternion::from_euler_angles(roll, pitch, 0.0) * self.mounting.imu_m;
        let th = self.x[TH];
        let arm = rotate(th, (lever - imu).xy());
        // position, where the state was when the fix was measured (the IMU has carried it on by
        // the fix's latency): p − v·Δt
        let lag = self.t.saturating_since(f.time).as_secs_f64().min(0.5);
        let v = Vector2::new(self.x[VX], self.x[VY]);
        let y = f.antenna - (Vector2::new(self.x[PX], self.x[PY]) - v * lag + arm);
        let mut h = SMatrix::<f64, 2, N>::zeros();
        h[(0, PX)] = 1.0;
        h[(1, PY)] = 1.0;
        h[(0, VX)] = -lag;
        h[(1, VY)] = -lag;
        h[(0, TH)] = -arm.y;
        h[(1, TH)] = arm.x;
        let reported = Matrix2::identity() * f.sigma_m * f.sigma_m;
        let ad = self.position.get_or_insert(Adaptive::new(reported, f.quality));
        ad.restart_if(f.quality, reported);
        let hph = h * self.p * h.transpose();
        ad.adapt(b, &y, &hph);
        let r = ad.r;
        self.update(&y, &h, &r);
        if let Some(z) = f.antenna_z_m {
            self.z_m = z - lever.z;
        }
        // velocity (of the antenna, whose turn about the IMU is left out: centimetres per second)
        if let Some(v) = f.velocity {
            let y = v - Vector2::new(self.x[VX], self.x[VY]);
            let mut h = SMatrix::<f64, 2, N>::zeros();
            h[(0, VX)] = 1.0;
            h[(1, VY)] = 1.0;
            let reported = Matrix2::identity() * 0.05f64.powi(2);
            let ad = self.velocity.get_or_insert(Adaptive::new(reported, f.quality));
            ad.restart_if(f.quality, reported);
            let hph = h * self.p * h.transpose();
            ad.adapt(b, &y, &hph);
            let r = ad.r;
            self.update(&y, &h, &r);
        }
        // heading
        if let Some(yaw) = f.yaw_rad {
            let rate = self.gyro.map_or(0.0, |g| g - self.x[BG]);
            let y = SVector::<f64, 1>::new(wrap_pi(yaw - (self.x[TH] - rate * lag)));
            let mut h = SMatrix::<f64, 1, N>::zeros();
            h[(0, TH)] = 1.0;
            let reported = SMatrix::<f64, 1, 1>::new(self.heading_sigma * self.heading_sigma);
            let ad = self.heading.get_or_insert(Adaptive::new(reported, f.quality));
            ad.restart_if(f.quality, reported);
            let hph = h * self.p * h.transpose();
            ad.adapt(b, &y, &hph);
            let r = ad.r;
            self.update(&y, &h, &r);
        }
    }

    fn odom(&mut self, _o: &OdomObs, _out: &mut Outbox) {}

    fn imu(&mut self, s: &ImuSample) {
        self.propagate(s.stamp);
        let rate = self.tilt.update(s);
        self.gyro = Some(rate);
        let q = UnitQuaternion::from_euler_angles(self.tilt.roll_rad, self.tilt.pitch_rad, 0.0);
        let f = q * Vector3::from(s.accel_mps2);
        self.accel_level = Vector2::new(f.x, f.y);
        if s.stamp.saturating_since(self.last_nhc).as_secs_f64() >= NHC_PERIOD_S {
            self.last_nhc = s.stamp;
            self.nhc();
        }
    }

    fn tracks(&mut self, _t: Stamp, _speed_mps: f64, _turn_radps: f64) {}

    fn row_end(&mut self, _now: Stamp, _out: &mut Outbox) {}

    fn estimate(&mut self, now: Stamp, _out: &mut Outbox) -> Estimate {
        self.propagate(now);
        let mut reasons = Vec::new();
        if self.last_fix.is_none_or(|(_, q)| q != FixQuality::RtkFixed) {
            reasons.push(HealthReason::NoRtk);
        }
        let v = Vector2::new(self.x[VX], self.x[VY]);
        let th = self.x[TH];
        let cov: Matrix3<f64> = {
            let idx = [PX, PY, TH];
            Matrix3::from_fn(|r, c| self.p[(idx[r], idx[c])])
        };
        let base = Vector2::new(self.x[PX], self.x[PY]) - rotate(th, self.mounting.imu_m.xy());
        Estimate {
            pose: Pose2::new(base.x, base.y, th),
            z_m: self.z_m,
            covariance: cov,
            source: PoseSource::Fused,
            speed_mps: v.dot(&Vector2::new(th.cos(), th.sin())),
            yaw_rate_radps: self.gyro.map_or(0.0, |g| g - self.x[BG]),
            reasons,
            lost: self.gyro.is_none() && self.last_fix.is_none_or(|(t, _)| now.saturating_since(t).as_secs_f64() > 1.0),
        }
    }
}
