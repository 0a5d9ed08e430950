//! Install errors: the vehicle as built is not the vehicle its configuration describes. A person
//! measures the sensors' places with a tape and a level, the track gauge from a drawing, takes the
//! IMU's noise from a datasheet, and trusts the receiver's clock; each is off by a little. These
//! sets put such errors into the simulated *truth* — the scenario's vehicle and receiver — while
//! the navigator keeps its configuration, so that a run shows what the navigator does with a
//! vehicle it does not know perfectly.
//!
//! The sizes (`experiment --calibration-error`): LiDAR yaw 1°, pitch and roll 0.5°, each lever arm
//! (LiDAR, antenna, IMU) 3 cm, the track gauge 5 %, the receiver's clock 20 ms late; the IMU's
//! noise is whatever the configuration says (the defaults, not the simulated part's profile).
//! [`Calibration::Install`] is one fixed set of these sizes; [`Calibration::Draw`] draws the signs
//! and directions from a seed.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::scenario::Scenario;

/// LiDAR yaw error (°).
pub const LIDAR_YAW_DEG: f64 = 1.0;
/// LiDAR pitch and roll errors (°).
pub const LIDAR_TILT_DEG: f64 = 0.5;
/// Error of each lever arm (m).
pub const LEVER_ARM_M: f64 = 0.03;
/// Error of the track gauge (a fraction).
pub const GAUGE: f64 = 0.05;
/// The receiver's clock behind the truth (ms).
pub const CLOCK_LATE_MS: f64 = 20.0;

/// Which install errors a run has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Calibration {
    /// None: the vehicle is as configured.
    None,
    /// The fixed set: LiDAR roll −0.5°, pitch +0.5°, yaw +1°; the LiDAR 3.6 cm off (2 cm forward, 3
    /// cm right), the antenna 2.8 cm (2 cm back, 2 cm left), the IMU 3 cm (forward); the true gauge 5
    /// % narrower than configured; the receiver's clock 20 ms late.
    Install,
    /// Errors of the same sizes, their signs and directions drawn from this seed.
    Draw(u64),
}

/// What a set changes, as truth − configuration.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct InstallErrors {
    pub lidar_rotation_deg: [f64; 3],
    pub lidar_position_m: [f64; 3],
    pub antenna_position_m: [f64; 3],
    pub imu_position_m: [f64; 3],
    /// True gauge ÷ configured gauge − 1.
    pub gauge: f64,
    pub clock_late_ms: f64,
}

impl std::str::FromStr for Calibration {
    type Err = String;

    fn from_str(s: &str) -> Result<Calibration, String> {
        match s {
            "none" => Ok(Calibration::None),
            "install" => Ok(Calibration::Install),
            _ => s.strip_prefix("draw").and_then(|n| n.parse::<u64>().ok()).map(Calibration::Draw).ok_or_else(|| {
                format!(
                    "found `{}`, expected none, install or drawN (N a seed: draw1, draw2, …)",
                    crate::text::excerpt(s)
                )
            }),
        }
    }
}

impl std::fmt::Display for Calibration {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Calibration::None => f.write_str("none"),
            Calibration::Install => f.write_str("install"),
            Calibration::Draw(n) => write!(f, "draw{n}"),
        }
    }
}

/// A 3-D direction of length `size`, uniform on the sphere.
fn direction(rng: &mut ChaCha8Rng, size: f64) -> [f64; 3] {
    let z: f64 = 2.0 * rng.random::<f64>() - 1.0;
    let a = std::f64::consts::TAU * rng.random::<f64>();
    let r = (1.0 - z * z).max(0.0).sqrt();
    [size * r * a.cos(), size * r * a.sin(), size * z]
}

fn sign(rng: &mut ChaCha8Rng) -> f64 {
    if rng.random::<bool>() { 1.0 } else { -1.0 }
}

impl Calibration {
    pub fn errors(self) -> InstallErrors {
        match self {
            Calibration::None => InstallErrors {
                lidar_rotation_deg: [0.0; 3],
                lidar_position_m: [0.0; 3],
                antenna_position_m: [0.0; 3],
                imu_position_m: [0.0; 3],
                gauge: 0.0,
                clock_late_ms: 0.0,
            },
            Calibration::Install => InstallErrors {
                lidar_rotation_deg: [-LIDAR_TILT_DEG, LIDAR_TILT_DEG, LIDAR_YAW_DEG],
                lidar_position_m: [0.02, -0.03, 0.0],
                antenna_position_m: [-0.02, 0.02, 0.0],
                imu_position_m: [LEVER_ARM_M, 0.0, 0.0],
                gauge: -GAUGE,
                clock_late_ms: CLOCK_LATE_MS,
            },
            Calibration::Draw(seed) => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream(0xca1);
                let tilt = [sign(&mut rng) * LIDAR_TILT_DEG, sign(&mut rng) * LIDAR_TILT_DEG];
                InstallErrors {
                    lidar_rotation_deg: [tilt[0], tilt[1], sign(&mut rng) * LIDAR_YAW_DEG],
                    lidar_position_m: direction(&mut rng, LEVER_ARM_M),
                    antenna_position_m: direction(&mut rng, LEVER_ARM_M),
                    imu_position_m: direction(&mut rng, LEVER_ARM_M),
                    gauge: sign(&mut rng) * GAUGE,
                    clock_late_ms: CLOCK_LATE_MS,
                }
            }
        }
    }

    /// The scenario's vehicle and receiver with these errors: what the vehicle really is.
    pub fn apply(self, s: &mut Scenario) {
        let e = self.errors();
        let add = |a: [f64; 3], b: [f64; 3]| [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
        let v = &mut s.vehicle;
        let imu = v.imu_position();
        v.lidar_rotation_deg = Some(add(v.lidar_rotation(), e.lidar_rotation_deg));
        v.lidar_position_m = add(v.lidar_position_m, e.lidar_position_m);
        v.antenna_position_m = add(v.antenna_position_m, e.antenna_position_m);
        v.imu_position_m = Some(add(imu, e.imu_position_m));
        v.track_centre_distance_m *= 1.0 + e.gauge;
        s.gnss.clock_offset_ms += e.clock_late_ms;
    }
}

/// What the vehicle `built` really is against what `navigator` says of it: truth − configuration.
pub fn offsets(built: &Scenario, navigator: &crate::config::Config) -> InstallErrors {
    let (v, c) = (&built.vehicle, &navigator.vehicle);
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    InstallErrors {
        lidar_rotation_deg: sub(v.lidar_rotation(), c.lidar_rotation_deg),
        lidar_position_m: sub(v.lidar_position_m, c.lidar_position_m),
        antenna_position_m: sub(v.antenna_position_m, c.antenna_position_m),
        imu_position_m: sub(v.imu_position(), c.imu_position_m),
        gauge: v.track_centre_distance_m / c.track_centre_distance_m - 1.0,
        clock_late_ms: built.gnss.clock_offset_ms,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_set_moves_the_truth_by_its_errors_and_no_more() {
        let nominal = Scenario::default();
        let mut s = nominal.clone();
        Calibration::Install.apply(&mut s);
        assert_eq!(s.vehicle.lidar_rotation(), [-0.5, 0.5, 1.0]);
        let d =
            |a: [f64; 3], b: [f64; 3]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
        assert!((d(s.vehicle.lidar_position_m, nominal.vehicle.lidar_position_m) - 0.036).abs() < 1e-3);
        assert!((d(s.vehicle.antenna_position_m, nominal.vehicle.antenna_position_m) - 0.028).abs() < 1e-3);
        assert!((d(s.vehicle.imu_position(), nominal.vehicle.imu_position()) - 0.03).abs() < 1e-9);
        assert!((s.vehicle.track_centre_distance_m - 0.57).abs() < 1e-9);
        assert_eq!(s.gnss.clock_offset_ms, 20.0);
        assert!(s.validate().is_empty(), "{:?}", s.validate());
        let mut same = nominal.clone();
        Calibration::None.apply(&mut same);
        assert_eq!(same.vehicle.lidar_position_m, nominal.vehicle.lidar_position_m);
    }

    #[test]
    fn draws_have_the_sizes_and_differ_by_seed() {
        for seed in 1..20 {
            let e = Calibration::Draw(seed).errors();
            assert_eq!(e.lidar_rotation_deg.map(f64::abs), [0.5, 0.5, 1.0]);
            for arm in [e.lidar_position_m, e.antenna_position_m, e.imu_position_m] {
                let n = (arm[0] * arm[0] + arm[1] * arm[1] + arm[2] * arm[2]).sqrt();
                assert!((n - LEVER_ARM_M).abs() < 1e-12, "{n}");
            }
            assert_eq!(e.gauge.abs(), GAUGE);
        }
        assert_ne!(Calibration::Draw(1).errors(), Calibration::Draw(2).errors());
        assert_eq!(Calibration::Draw(3).errors(), Calibration::Draw(3).errors());
        assert_eq!("draw7".parse::<Calibration>(), Ok(Calibration::Draw(7)));
        assert!("drawx".parse::<Calibration>().is_err() && "perfect".parse::<Calibration>().is_err());
    }
}
