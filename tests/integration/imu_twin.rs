//! The IMU twin measures what a strapped-down MEMS IMU would: gravity and the Earth's rotation at
//! rest, the turn rate and the centripetal acceleration when moving, through the profile's errors,
//! whose Allan deviation shows the angle/velocity random walks and the bias instability.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use nalgebra::Vector3;
use orchard_nav::record::{ImuCsvReader, ImuCsvWriter};
use orchard_nav::sim::imu::{EARTH_RATE_RADPS, ImuErrorProfile, ImuOutput, ImuTwin};
use orchard_nav::sim::scenario::{ImuProfile, ImuSpec, Scenario};
use orchard_nav::sim::vehicle::Pose3;
use orchard_nav::sim::world::World;
use orchard_nav::time::Stamp;

const DEG_PER_H: f64 = std::f64::consts::PI / 180.0 / 3600.0;

fn world() -> World {
    World::build(&Scenario::default()).unwrap()
}

fn still(roll_rad: f64, pitch_rad: f64) -> impl Fn(Stamp) -> Pose3 {
    move |t| Pose3 { stamp: t, position: Vector3::new(10.0, -1.75, 0.1), roll_rad, pitch_rad, yaw_rad: 0.3 }
}

fn run(twin: &mut ImuTwin, seconds: f64, pose_at: &dyn Fn(Stamp) -> Pose3) -> Vec<ImuOutput> {
    let mut out = Vec::new();
    twin.run_until(Stamp::from_secs_f64(seconds), pose_at, &mut |o| out.push(*o));
    out
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (n, s) = v.fold((0usize, 0.0), |(n, s), x| (n + 1, s + x));
    s / n as f64
}

/// Non-overlapping Allan deviation of `y` (sampled at `rate_hz`) at cluster time `tau_s`.
fn allan(y: &[f64], rate_hz: f64, tau_s: f64) -> f64 {
    let m = (tau_s * rate_hz).round() as usize;
    let clusters: Vec<f64> = y.chunks_exact(m).map(|c| c.iter().sum::<f64>() / m as f64).collect();
    let avar = clusters.windows(2).map(|w| (w[1] - w[0]).powi(2)).sum::<f64>() / (2.0 * (clusters.len() - 1) as f64);
    avar.sqrt()
}

#[test]
fn at_rest_the_accelerometer_reads_gravity_up_body_z_and_the_gyros_the_earth_rate_plus_their_bias() {
    let world = world();
    let mut twin = ImuTwin::new(&ImuSpec::default(), &world, [0.0; 3], 1).unwrap();
    let samples = run(&mut twin, 600.0, &still(0.0, 0.0));
    assert_eq!(samples.len(), 60_001);
    assert_eq!(samples[1].sample.stamp, Stamp::from_millis(10));
    let g = twin.gravity_mps2();
    assert!((g - 9.8017).abs() < 1e-3, "{g}");
    for s in &samples {
        assert!((Vector3::from(s.true_accel_mps2) - Vector3::new(0.0, 0.0, g)).norm() < 1e-9);
    }
    // the truth rate at rest is the Earth's: Ω sin φ about the vertical at 40.18° N
    let vertical = samples[5].true_gyro_radps[2];
    assert!((vertical - EARTH_RATE_RADPS * 40.18f64.to_radians().sin()).abs() < 1e-8, "{vertical}");
    let horizontal = samples[5].true_gyro_radps[0].hypot(samples[5].true_gyro_radps[1]);
    assert!((horizontal - EARTH_RATE_RADPS * 40.18f64.to_radians().cos()).abs() < 1e-8);
    // measured − bias = truth (scale and misalignment aside), to the noise of a 10-minute mean
    let p = ImuErrorProfile::LOW_GRADE;
    let gyro_sigma_of_mean = p.gyro_noise_density() * 100f64.sqrt() / (samples.len() as f64).sqrt();
    let accel_sigma_of_mean = p.accel_noise_density() * 100f64.sqrt() / (samples.len() as f64).sqrt();
    for i in 0..3 {
        let gyro = mean(samples.iter().map(|s| s.sample.gyro_radps[i] - s.gyro_bias_radps[i]));
        let truth = samples[5].true_gyro_radps[i];
        assert!((gyro - truth).abs() < 4.0 * gyro_sigma_of_mean + 1e-7, "gyro {i}: {gyro} vs {truth}");
        let accel = mean(samples.iter().map(|s| s.sample.accel_mps2[i] - s.accel_bias_mps2[i]));
        let truth = samples[5].true_accel_mps2[i];
        // + the scale and misalignment of a g: 4σ of 5e-4·g
        assert!((accel - truth).abs() < 4.0 * accel_sigma_of_mean + 4.0 * 5e-4 * g, "accel {i}: {accel} vs {truth}");
    }
    // the bias is there, of the profile's size (turn-on 20°/h, instability 10°/h)
    let bias = Vector3::from(samples[0].gyro_bias_radps).norm() / DEG_PER_H;
    assert!(bias > 0.5 && bias < 150.0, "{bias} °/h");
    assert!(Vector3::from(samples[0].accel_bias_mps2).norm() < 0.02);
}

#[test]
fn a_tilted_vehicle_at_rest_sees_gravity_along_its_tilted_axes() {
    let world = world();
    // nose up 10° (REP-103: negative pitch) and left side up 5°
    let (roll, pitch) = (5f64.to_radians(), -10f64.to_radians());
    let mut twin = ImuTwin::new(&ImuSpec::default(), &world, [0.0; 3], 2).unwrap();
    let samples = run(&mut twin, 10.0, &still(roll, pitch));
    let g = twin.gravity_mps2();
    let f = Vector3::from(samples[100].true_accel_mps2);
    // the reaction to gravity points up: along the raised nose +g sin 10°, along the raised left
    // side +g sin 5° cos 10°
    assert!((f.x - g * 10f64.to_radians().sin()).abs() < 1e-9, "{f}");
    assert!((f.y - g * 5f64.to_radians().sin() * 10f64.to_radians().cos()).abs() < 1e-9, "{f}");
    assert!((f.norm() - g).abs() < 1e-9);
    let measured = mean(samples.iter().map(|s| s.sample.accel_mps2[0]));
    assert!((measured - f.x).abs() < 0.02, "{measured}");
}

#[test]
fn turning_on_the_spot_the_gyro_reads_the_yaw_rate_and_an_offset_imu_the_centripetal_pull() {
    let world = world();
    let turn = |t: Stamp| Pose3 {
        stamp: t,
        position: Vector3::new(10.0, -1.75, 0.0),
        roll_rad: 0.0,
        pitch_rad: 0.0,
        yaw_rad: 0.5 * t.as_secs_f64(),
    };
    // an IMU 1 m ahead of the turning centre
    let mut twin = ImuTwin::new(&ImuSpec::default(), &world, [1.0, 0.0, 0.0], 3).unwrap();
    let samples = run(&mut twin, 20.0, &turn);
    let earth_z = twin.earth_rate_orchard_radps()[2];
    for s in samples.iter().skip(2) {
        assert!((s.true_gyro_radps[2] - 0.5 - earth_z).abs() < 1e-9);
        // ω²r = 0.25 m/s² towards the centre (−x); the one-sample lag turns it by 0.005 rad
        assert!((s.true_accel_mps2[0] + 0.25).abs() < 1e-4, "{:?}", s.true_accel_mps2);
        assert!(s.true_accel_mps2[1].abs() < 2e-3, "{:?}", s.true_accel_mps2);
    }
    let measured = mean(samples.iter().skip(2).map(|s| s.sample.gyro_radps[2]));
    // scale error 1e-3 (4σ) of 0.5 rad/s, plus bias
    assert!((measured - 0.5).abs() < 2.5e-3, "{measured}");
}

#[test]
fn driving_a_circle_the_accelerometer_reads_the_centripetal_acceleration_to_the_left() {
    let world = world();
    // 1 m/s counter-clockwise on a 5 m circle: v²/r = 0.2 m/s² towards the centre, on the left
    let (r, w) = (5.0, 0.2);
    let circle = move |t: Stamp| {
        let a = w * t.as_secs_f64();
        Pose3 {
            stamp: t,
            position: Vector3::new(r * a.sin(), r * (1.0 - a.cos()), 0.0),
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: a,
        }
    };
    let mut twin = ImuTwin::new(&ImuSpec::default(), &world, [0.0; 3], 4).unwrap();
    let samples = run(&mut twin, 30.0, &circle);
    for s in samples.iter().skip(2) {
        assert!(
            (s.true_accel_mps2[1] - 0.2).abs() < 1e-5 && s.true_accel_mps2[0].abs() < 1e-3,
            "{:?}",
            s.true_accel_mps2
        );
    }
    let measured = mean(samples.iter().skip(2).map(|s| s.sample.accel_mps2[1]));
    assert!((measured - 0.2).abs() < 0.02, "{measured}");
}

#[test]
fn at_short_cluster_times_the_allan_deviation_is_the_angle_and_velocity_random_walk() {
    let world = world();
    let mut twin = ImuTwin::new(&ImuSpec::default(), &world, [0.0; 3], 5).unwrap();
    let samples = run(&mut twin, 1200.0, &still(0.0, 0.0));
    let p = ImuErrorProfile::LOW_GRADE;
    for i in 0..3 {
        let gyro: Vec<f64> = samples.iter().map(|s| s.sample.gyro_radps[i]).collect();
        let accel: Vec<f64> = samples.iter().map(|s| s.sample.accel_mps2[i]).collect();
        for tau in [1.0, 10.0] {
            // white noise: σ(τ) = N/√τ (the bias instability adds 2 % at 10 s)
            let arw = allan(&gyro, 100.0, tau) * tau.sqrt();
            assert!((arw / p.gyro_noise_density() - 1.0).abs() < 0.15, "gyro {i} at {tau} s: {arw}");
            let vrw = allan(&accel, 100.0, tau) * tau.sqrt();
            assert!((vrw / p.accel_noise_density() - 1.0).abs() < 0.15, "accel {i} at {tau} s: {vrw}");
        }
        // in datasheet units: 0.75°/√h
        let arw_deg_per_sqrt_h = allan(&gyro, 100.0, 1.0).to_degrees() * 60.0;
        assert!((0.65..0.85).contains(&arw_deg_per_sqrt_h), "{arw_deg_per_sqrt_h}");
    }
}

#[test]
fn at_long_cluster_times_the_allan_deviation_shows_the_bias_instability() {
    let world = world();
    // four hours at 10 Hz: the white noise density, and so the Allan deviation, does not depend on
    // the rate
    let p = ImuErrorProfile::LOW_GRADE;
    let mut twin = ImuTwin::with_profile(10.0, p, &world, [0.0; 3], 6).unwrap();
    let samples = run(&mut twin, 4.0 * 3600.0, &still(0.0, 0.0));
    // the hump of a Gauss–Markov bias is at 1.89 correlation times; there the random walk adds
    // N/√τ = 3.3°/h in quadrature to the 10°/h
    let tau = 1.89 * p.gyro_bias_correlation_s;
    let expected =
        (p.gyro_bias_instability_deg_per_h.powi(2) + (p.gyro_arw_deg_per_sqrt_h * 60.0).powi(2) / tau).sqrt();
    let mut found = Vec::new();
    for i in 0..3 {
        let gyro: Vec<f64> = samples.iter().map(|s| s.sample.gyro_radps[i]).collect();
        found.push(allan(&gyro, 10.0, tau) / DEG_PER_H);
    }
    let m = found.iter().sum::<f64>() / 3.0;
    assert!((m / expected - 1.0).abs() < 0.25, "{found:?} °/h, expected {expected}");
    // and the floor is well above what the random walk alone would give there
    assert!(m > 2.0 * p.gyro_arw_deg_per_sqrt_h * 60.0 / tau.sqrt(), "{m}");
}

#[test]
fn the_consumer_profile_has_ten_times_the_turn_on_gyro_bias() {
    let world = world();
    let spread = |profile: ImuProfile| {
        let spec = ImuSpec { profile, ..ImuSpec::default() };
        let biases: Vec<f64> = (0..40)
            .flat_map(|seed| {
                let mut twin = ImuTwin::new(&spec, &world, [0.0; 3], seed).unwrap();
                run(&mut twin, 0.0, &still(0.0, 0.0))[0].gyro_bias_radps
            })
            .collect();
        (biases.iter().map(|b| b * b).sum::<f64>() / biases.len() as f64).sqrt() / DEG_PER_H
    };
    let low = spread(ImuProfile::LowGrade);
    let consumer = spread(ImuProfile::Consumer);
    assert!((14.0..30.0).contains(&low), "{low} °/h");
    assert!((140.0..280.0).contains(&consumer), "{consumer} °/h");
}

#[test]
fn the_same_seed_gives_the_same_imu_csv_and_another_seed_another() {
    let world = world();
    let csv = |seed| {
        let mut twin = ImuTwin::new(&ImuSpec::default(), &world, [0.35, 0.0, 0.5], seed).unwrap();
        let mut w = ImuCsvWriter::new(Vec::new()).unwrap();
        let wobble = |t: Stamp| Pose3 { roll_rad: 0.02 * (3.0 * t.as_secs_f64()).sin(), ..still(0.0, 0.0)(t) };
        twin.run_until(Stamp::from_secs_f64(5.0), &wobble, &mut |o| w.write(&o.sample).unwrap());
        w.finish().unwrap()
    };
    let a = csv(7);
    assert_eq!(a, csv(7));
    assert_ne!(a, csv(8));
    let rows: Vec<_> = ImuCsvReader::new(a.as_slice()).unwrap().collect::<Result<_, _>>().unwrap();
    assert_eq!(rows.len(), 501);
    assert!((rows[250].accel_mps2[2] - 9.80).abs() < 0.05);
}

#[test]
fn an_imu_rate_that_cannot_exist_is_refused() {
    let world = world();
    assert!(ImuTwin::new(&ImuSpec { rate_hz: 0.0, ..ImuSpec::default() }, &world, [0.0; 3], 1).is_err());
    assert!(ImuTwin::new(&ImuSpec { rate_hz: f64::NAN, ..ImuSpec::default() }, &world, [0.0; 3], 1).is_err());
}
