//! The IMU twin: a 100 Hz three-axis gyro and accelerometer strapped to the vehicle, measuring the
//! truth through a MEMS error model.
//!
//! **Truth.** Each sample takes the increments of the last sample interval, as an integrating MEMS
//! part reports them: the body rate is the rotation between the attitudes one period apart divided
//! by the period (`log(R(t−h)ᵀ R(t)) / h`), the specific force the second difference of the IMU's
//! position over the last two periods (centred one sample back) minus gravity, in the body frame.
//! Gravity is the WGS-84 normal gravity at the orchard's latitude (Somigliana), and the gyros also
//! measure the Earth's rotation (15°/h: more than a low-grade gyro's bias instability), turned into
//! the body frame through the orchard's bearing. At rest the accelerometer reads +g up the body z
//! axis. `pose_at` is asked only for times at or before each sample.
//!
//! **Errors** ([`ImuErrorProfile`], per axis): a turn-on bias drawn once; a bias that wanders as a
//! first-order Gauss–Markov process whose Allan-deviation hump equals the bias instability (σ =
//! instability / 0.617, at τ ≈ 1.9 × its correlation time); white noise from the angle and velocity
//! random walks (σ per sample = ARW·√rate); scale factor errors and cross-axis misalignment, fixed
//! at turn-on. Measured = (I + S + M)·truth + bias + noise.
//!
//! Every random number comes from the seed (one ChaCha stream for the turn-on errors, one for the
//! bias walks, one for the noise), so the same seed gives the same samples.

use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;

use crate::geo::{GeoError, Pose2};
pub use crate::msg::ImuSample;
use crate::sim::scenario::{ImuProfile, ImuSpec};
use crate::sim::vehicle::Pose3;
use crate::sim::world::World;
use crate::time::Stamp;

/// Earth's rotation rate (WGS-84).
pub const EARTH_RATE_RADPS: f64 = 7.292_115e-5;
/// Peak of the Allan deviation of a first-order Gauss–Markov process of σ = 1 (at τ ≈ 1.89 T).
const GAUSS_MARKOV_ALLAN_PEAK: f64 = 0.617_4;

/// A MEMS error profile. Instabilities and random walks in the units datasheets use.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ImuErrorProfile {
    /// Allan-deviation floor of the gyro bias.
    pub gyro_bias_instability_deg_per_h: f64,
    pub gyro_bias_correlation_s: f64,
    /// σ of the constant bias drawn at turn-on.
    pub gyro_turn_on_bias_deg_per_h: f64,
    /// Angle random walk.
    pub gyro_arw_deg_per_sqrt_h: f64,
    /// σ of each axis's scale factor error (a fraction: 1e-3 = 1000 ppm).
    pub gyro_scale_error: f64,
    /// σ of each cross-axis coupling term.
    pub gyro_misalignment_rad: f64,
    pub accel_bias_instability_mps2: f64,
    pub accel_bias_correlation_s: f64,
    pub accel_turn_on_bias_mps2: f64,
    /// Velocity random walk.
    pub accel_vrw_mps_per_sqrt_h: f64,
    pub accel_scale_error: f64,
    pub accel_misalignment_rad: f64,
}

impl ImuErrorProfile {
    /// Low-grade MEMS (the default): gyro bias instability 10°/h, ARW 0.75°/√h, accelerometer bias
    /// instability 2e-4 m/s², VRW 0.05 m/s/√h.
    pub const LOW_GRADE: ImuErrorProfile = ImuErrorProfile {
        gyro_bias_instability_deg_per_h: 10.0,
        gyro_bias_correlation_s: 100.0,
        gyro_turn_on_bias_deg_per_h: 20.0,
        gyro_arw_deg_per_sqrt_h: 0.75,
        gyro_scale_error: 1e-3,
        gyro_misalignment_rad: 5e-4,
        accel_bias_instability_mps2: 2e-4,
        accel_bias_correlation_s: 100.0,
        accel_turn_on_bias_mps2: 2e-3,
        accel_vrw_mps_per_sqrt_h: 0.05,
        accel_scale_error: 5e-4,
        accel_misalignment_rad: 5e-4,
    };

    /// Consumer parts (phone-grade): a turn-on gyro bias of ~200°/h, 50°/h instability.
    pub const CONSUMER: ImuErrorProfile = ImuErrorProfile {
        gyro_bias_instability_deg_per_h: 50.0,
        gyro_bias_correlation_s: 100.0,
        gyro_turn_on_bias_deg_per_h: 200.0,
        gyro_arw_deg_per_sqrt_h: 1.0,
        gyro_scale_error: 1e-2,
        gyro_misalignment_rad: 5e-3,
        accel_bias_instability_mps2: 1e-3,
        accel_bias_correlation_s: 100.0,
        accel_turn_on_bias_mps2: 2e-2,
        accel_vrw_mps_per_sqrt_h: 0.15,
        accel_scale_error: 5e-3,
        accel_misalignment_rad: 5e-3,
    };

    pub fn of(profile: ImuProfile) -> ImuErrorProfile {
        match profile {
            ImuProfile::LowGrade => Self::LOW_GRADE,
            ImuProfile::Consumer => Self::CONSUMER,
        }
    }

    /// White noise density of the gyro, rad/s/√Hz.
    pub fn gyro_noise_density(&self) -> f64 {
        self.gyro_arw_deg_per_sqrt_h.to_radians() / 60.0
    }

    /// White noise density of the accelerometer, m/s²/√Hz.
    pub fn accel_noise_density(&self) -> f64 {
        self.accel_vrw_mps_per_sqrt_h / 60.0
    }
}

/// One sample and what the twin knows about it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuOutput {
    pub sample: ImuSample,
    pub true_gyro_radps: [f64; 3],
    /// True specific force (gravity included), body frame.
    pub true_accel_mps2: [f64; 3],
    /// The bias of this sample (turn-on + wander).
    pub gyro_bias_radps: [f64; 3],
    pub accel_bias_mps2: [f64; 3],
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImuSimError {
    #[error("IMU rate {0} Hz: not a positive rate of at most 2000 Hz")]
    Rate(f64),
    #[error("the orchard's origin cannot be placed on the globe: {0}")]
    Geo(#[from] GeoError),
}

/// WGS-84 normal gravity at latitude `lat_deg` and ellipsoidal height `height_m` (Somigliana's
/// formula with the free-air gradient).
pub fn normal_gravity_mps2(lat_deg: f64, height_m: f64) -> f64 {
    let s2 = lat_deg.to_radians().sin().powi(2);
    9.780_325_335_9 * (1.0 + 0.001_931_852_652_41 * s2) / (1.0 - 0.006_694_379_990_13 * s2).sqrt() - 3.086e-6 * height_m
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Sensor {
    /// I + scale + misalignment.
    gain: Matrix3<f64>,
    turn_on_bias: Vector3<f64>,
    wander: Vector3<f64>,
    wander_sigma: f64,
    wander_tau_s: f64,
    noise_sigma: f64,
}

impl Sensor {
    fn new(rng: &mut ChaCha8Rng, scale: f64, misalignment: f64, turn_on: f64) -> Sensor {
        let mut gain = Matrix3::identity();
        for i in 0..3 {
            for j in 0..3 {
                let n: f64 = StandardNormal.sample(rng);
                gain[(i, j)] += n * if i == j { scale } else { misalignment };
            }
        }
        let turn_on_bias = Vector3::from_fn(|_, _| {
            let w: f64 = StandardNormal.sample(rng);
            turn_on * w
        });
        Sensor { gain, turn_on_bias, wander: Vector3::zeros(), wander_sigma: 0.0, wander_tau_s: 1.0, noise_sigma: 0.0 }
    }

    fn bias(&self) -> Vector3<f64> {
        self.turn_on_bias + self.wander
    }

    fn measure(
        &mut self,
        truth: &Vector3<f64>,
        dt_s: f64,
        walk: &mut ChaCha8Rng,
        noise: &mut ChaCha8Rng,
    ) -> Vector3<f64> {
        let phi = (-dt_s / self.wander_tau_s).exp();
        let drive = self.wander_sigma * (1.0 - phi * phi).sqrt();
        for i in 0..3 {
            let w: f64 = StandardNormal.sample(walk);
            self.wander[i] = phi * self.wander[i] + drive * w;
        }
        let n = Vector3::from_fn(|_, _| {
            let w: f64 = StandardNormal.sample(noise);
            self.noise_sigma * w
        });
        self.gain * truth + self.bias() + n
    }
}

/// The IMU twin.
#[derive(Debug, Clone)]
pub struct ImuTwin {
    period_ns: u64,
    next_sample: u64,
    position_m: Vector3<f64>,
    gravity_mps2: f64,
    earth_rate_orchard: Vector3<f64>,
    gyro: Sensor,
    accel: Sensor,
    walk: ChaCha8Rng,
    noise: ChaCha8Rng,
}

fn stream(seed: u64, n: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(n);
    r
}

impl ImuTwin {
    /// An IMU at `position_m` in the vehicle frame, axes along the vehicle's, with the scenario's
    /// rate and profile.
    pub fn new(spec: &ImuSpec, world: &World, position_m: [f64; 3], seed: u64) -> Result<Self, ImuSimError> {
        Self::with_profile(spec.rate_hz, ImuErrorProfile::of(spec.profile), world, position_m, seed)
    }

    pub fn with_profile(
        rate_hz: f64,
        profile: ImuErrorProfile,
        world: &World,
        position_m: [f64; 3],
        seed: u64,
    ) -> Result<Self, ImuSimError> {
        if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 2000.0) {
            return Err(ImuSimError::Rate(rate_hz));
        }
        // latitude, and the true bearing of the orchard's x axis, at the origin
        let (origin, bearing_deg) = world.frame.odom_pose_to_geo(Pose2::new(0.0, 0.0, 0.0))?;
        let lat = origin.lat_deg.to_radians();
        let b = bearing_deg.to_radians();
        // Earth rate in ENU is Ω(0, cos φ, sin φ); the orchard x axis points along (sin β, cos β, 0)
        // and its y axis (left) along (−cos β, sin β, 0)
        let earth_rate_orchard = EARTH_RATE_RADPS * Vector3::new(lat.cos() * b.cos(), lat.cos() * b.sin(), lat.sin());
        let p = profile;
        let mut turn_on = stream(seed, 1);
        let mut gyro = Sensor::new(
            &mut turn_on,
            p.gyro_scale_error,
            p.gyro_misalignment_rad,
            p.gyro_turn_on_bias_deg_per_h.to_radians() / 3600.0,
        );
        gyro.wander_sigma = p.gyro_bias_instability_deg_per_h.to_radians() / 3600.0 / GAUSS_MARKOV_ALLAN_PEAK;
        gyro.wander_tau_s = p.gyro_bias_correlation_s.max(1e-3);
        gyro.noise_sigma = p.gyro_noise_density() * rate_hz.sqrt();
        let mut accel =
            Sensor::new(&mut turn_on, p.accel_scale_error, p.accel_misalignment_rad, p.accel_turn_on_bias_mps2);
        accel.wander_sigma = p.accel_bias_instability_mps2 / GAUSS_MARKOV_ALLAN_PEAK;
        accel.wander_tau_s = p.accel_bias_correlation_s.max(1e-3);
        accel.noise_sigma = p.accel_noise_density() * rate_hz.sqrt();
        Ok(ImuTwin {
            period_ns: (1e9 / rate_hz).round() as u64,
            next_sample: 0,
            position_m: Vector3::from(position_m),
            gravity_mps2: normal_gravity_mps2(origin.lat_deg, 0.0),
            earth_rate_orchard,
            gyro,
            accel,
            walk: stream(seed, 2),
            noise: stream(seed, 3),
        })
    }

    pub fn period(&self) -> std::time::Duration {
        std::time::Duration::from_nanos(self.period_ns)
    }

    /// Time of the next sample to be produced.
    pub fn next_sample(&self) -> Stamp {
        Stamp(self.next_sample.saturating_mul(self.period_ns))
    }

    /// The gravity the twin's world has (normal gravity at the orchard's latitude, on the ellipsoid).
    pub fn gravity_mps2(&self) -> f64 {
        self.gravity_mps2
    }

    /// Earth's rotation in the orchard frame.
    pub fn earth_rate_orchard_radps(&self) -> [f64; 3] {
        self.earth_rate_orchard.into()
    }

    /// Every sample at or before `until` not produced yet, in order. Returns how many.
    pub fn run_until(
        &mut self,
        until: Stamp,
        pose_at: &dyn Fn(Stamp) -> Pose3,
        out: &mut dyn FnMut(&ImuOutput),
    ) -> usize {
        let mut produced = 0;
        let dt_s = self.period_ns as f64 * 1e-9;
        loop {
            let t = Stamp(self.next_sample.saturating_mul(self.period_ns));
            if t > until {
                return produced;
            }
            let back = |n: u64| pose_at(Stamp(t.as_nanos().saturating_sub(n * self.period_ns)));
            let (p0, p1, p2) = (pose_at(t), back(1), back(2));
            let (r0, r1): (Rotation3<f64>, Rotation3<f64>) = (p0.rotation(), p1.rotation());
            // the relative rotation as a quaternion: a rotation matrix this close to the identity
            // can give a NaN axis (its trace a rounding error above 3), a standing vehicle does it
            let turn = p1.quaternion().inverse() * p0.quaternion();
            let gyro_true = turn.scaled_axis() / dt_s + r0.inverse() * self.earth_rate_orchard;
            let at = |p: &Pose3| p.transform(&self.position_m);
            let accel_world = (at(&p0) - 2.0 * at(&p1) + at(&p2)) / (dt_s * dt_s);
            let accel_true = r1.inverse() * (accel_world + Vector3::new(0.0, 0.0, self.gravity_mps2));
            let gyro = self.gyro.measure(&gyro_true, dt_s, &mut self.walk, &mut self.noise);
            let accel = self.accel.measure(&accel_true, dt_s, &mut self.walk, &mut self.noise);
            out(&ImuOutput {
                sample: ImuSample { stamp: t, gyro_radps: gyro.into(), accel_mps2: accel.into() },
                true_gyro_radps: gyro_true.into(),
                true_accel_mps2: accel_true.into(),
                gyro_bias_radps: self.gyro.bias().into(),
                accel_bias_mps2: self.accel.bias().into(),
            });
            self.next_sample += 1;
            produced += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_gravity_grows_from_the_equator_to_the_poles() {
        assert!((normal_gravity_mps2(0.0, 0.0) - 9.780_325).abs() < 1e-5);
        assert!((normal_gravity_mps2(90.0, 0.0) - 9.832_185).abs() < 1e-5);
        assert!((normal_gravity_mps2(40.18, 0.0) - 9.801_7).abs() < 1e-3);
        assert!(normal_gravity_mps2(40.0, 100.0) < normal_gravity_mps2(40.0, 0.0));
    }

    #[test]
    fn the_profiles_keep_the_datasheet_figures() {
        let p = ImuErrorProfile::of(ImuProfile::LowGrade);
        assert_eq!((p.gyro_bias_instability_deg_per_h, p.gyro_arw_deg_per_sqrt_h), (10.0, 0.75));
        assert_eq!((p.accel_bias_instability_mps2, p.accel_vrw_mps_per_sqrt_h), (2e-4, 0.05));
        // 0.75°/√h = 2.18e-4 rad/s/√Hz
        assert!((p.gyro_noise_density() - 2.181_7e-4).abs() < 1e-7);
        assert!(ImuErrorProfile::of(ImuProfile::Consumer).gyro_turn_on_bias_deg_per_h >= 200.0);
    }

    #[test]
    fn a_vehicle_standing_on_tilted_ground_gets_finite_rates() {
        // the rotation between two equal tilted attitudes: as matrices, a rounding error from the
        // identity can give a NaN axis; the twin must never send one
        let s = crate::sim::scenario::Scenario::default();
        let world = World::build(&s).unwrap();
        let mut twin = ImuTwin::new(&s.imu, &world, s.vehicle.imu_position(), 3).unwrap();
        // two attitudes 1e-10 rad apart, seen on a vehicle coming to a stop in the paper orchard
        let before = (0.0021897402469631387, -0.02291721189449419, 0.11512902874292663);
        let after = (0.002189740246634688, -0.02291721184253321, 0.11512902815222008);
        let at = |(roll_rad, pitch_rad, yaw_rad): (f64, f64, f64)| Pose3 {
            stamp: Stamp::ZERO,
            position: Vector3::new(1.0, 2.0, 0.1),
            roll_rad,
            pitch_rad,
            yaw_rad,
        };
        let mut finite = true;
        for k in 0..40u64 {
            let pose_at = |t: Stamp| at(if t.as_nanos() <= 10_000_000 * k { before } else { after });
            twin.run_until(Stamp::from_millis(10 * k + 10), &pose_at, &mut |o| {
                finite &= o.sample.gyro_radps.iter().chain(&o.sample.accel_mps2).all(|v| v.is_finite());
            });
        }
        assert!(finite);
    }
}
