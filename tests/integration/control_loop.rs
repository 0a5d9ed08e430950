//! The tracker in closed loop on the kinematic model at T = 0.25 s, v = 0.25 m/s (the paper's
//! Figure 11 set-up), and along a whole serpentine orchard route. Figures print with `--nocapture`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use orchard_nav::config::Config;
use orchard_nav::control::orchard::OrchardLayout;
use orchard_nav::control::pid::PidPreset;
use orchard_nav::control::tracker::TrackerMode;
use orchard_nav::eval::metrics::ErrorStats;
use orchard_nav::eval::report::StepResponse;
use orchard_nav::geo::{OdomFrame, ZoneChoice};
use orchard_nav::sim::kinematic::{PlantParams, SlipParams, drive_route, step_response, step_response_delayed};

fn ideal(c: &Config) -> PlantParams {
    PlantParams::ideal(c.vehicle.track_centre_distance_m, c.vehicle.max_track_speed_mps)
}

fn report(name: &str, r: &StepResponse) {
    eprintln!(
        "{name}: rise {:.2?} s, overshoot {:.4} m, heading peak {:.3} rad, heading overshoot {:.3} rad, \
         settling {:.2?} s, steady state {:.5} m",
        r.lateral.rise_time_s,
        r.lateral.overshoot,
        r.heading_peak_rad,
        r.heading_overshoot_rad,
        r.lateral.settling_time_s,
        r.lateral.steady_state
    );
}

/// The paper's spec: 10–90 % rise ≤ 1 s, lateral overshoot ≤ 0.10 m, heading overshoot ≤ 0.2 rad,
/// settling to ±2 cm ≤ 2 s, zero steady-state error.
fn assert_paper_spec(r: &StepResponse) {
    assert!(r.lateral.rise_time_s.unwrap() <= 1.0, "rise {:?}", r.lateral.rise_time_s);
    assert!(r.lateral.overshoot <= 0.10, "overshoot {}", r.lateral.overshoot);
    assert!(r.heading_overshoot_rad <= 0.2, "heading overshoot {}", r.heading_overshoot_rad);
    assert!(r.lateral.settling_time_s.unwrap() <= 2.0, "settling {:?}", r.lateral.settling_time_s);
    assert!(r.lateral.steady_state < 1e-3, "steady state {}", r.lateral.steady_state);
}

/// The configuration with the `tuned` gains (made to meet the paper's spec).
fn tuned() -> Config {
    let mut c = Config::default();
    c.control.preset = PidPreset::Tuned;
    c
}

#[test]
fn the_tuned_gains_meet_the_paper_step_response_spec_on_the_kinematic_model() {
    let c = tuned();
    assert_eq!(c.control.period_ms, 250);
    assert_eq!(c.path.cruise_speed_mps, 0.25);
    let r = StepResponse::of(&step_response(&c, 0.10, ideal(&c), 20.0, 1));
    report("ideal, 0.10 m", &r);
    assert_paper_spec(&r);
    // from the other side too
    let r = StepResponse::of(&step_response(&c, -0.10, ideal(&c), 20.0, 1));
    assert_paper_spec(&r);
}

#[test]
fn the_tuned_gains_meet_the_spec_with_the_configured_motor_lag() {
    let c = tuned();
    let r = StepResponse::of(&step_response(&c, 0.10, PlantParams::from_vehicle(&c.vehicle), 20.0, 1));
    report("motor lag, 0.10 m", &r);
    assert_paper_spec(&r);
}

#[test]
fn five_percent_track_slip_is_bounded_and_settles_with_no_offset() {
    let c = tuned();
    let mut plant = ideal(&c);
    plant.slip = SlipParams { left: 0.05, ..SlipParams::default() };
    let r = StepResponse::of(&step_response(&c, 0.10, plant, 30.0, 1));
    report("5 % slip on the left track, 0.10 m", &r);
    assert!(r.lateral.overshoot <= 0.05);
    assert!(r.lateral.settling_time_s.unwrap() <= 3.0);
    assert!(r.lateral.steady_state < 1e-3, "the integral removes the slip's offset");
    // 5 % on both tracks only slows the vehicle down
    plant.slip = SlipParams { left: 0.05, right: 0.05, ..SlipParams::default() };
    let r = StepResponse::of(&step_response(&c, 0.10, plant, 30.0, 1));
    assert_paper_spec(&r);
}

#[test]
fn without_the_integral_slip_leaves_a_steady_offset() {
    // the reason KI is there: a check that the slip test above could fail
    let mut c = tuned();
    c.control.ki_mps_per_m_s = Some(0.0);
    let mut plant = ideal(&c);
    plant.slip = SlipParams { left: 0.05, ..SlipParams::default() };
    let r = StepResponse::of(&step_response(&c, 0.10, plant, 30.0, 1));
    assert!(r.lateral.steady_state > 1e-3, "{}", r.lateral.steady_state);
}

#[test]
fn a_thirty_centimetre_offset_is_bounded_and_settles() {
    let c = Config::default();
    let r = StepResponse::of(&step_response(&c, 0.30, ideal(&c), 20.0, 1));
    report("ideal, 0.30 m", &r);
    assert!(r.lateral.overshoot <= 0.05);
    assert!(r.lateral.settling_time_s.unwrap() <= 4.0);
    assert!(r.lateral.steady_state < 1e-3);
    let r = StepResponse::of(&step_response(&c, 0.30, PlantParams::from_vehicle(&c.vehicle), 20.0, 1));
    report("motor lag, 0.30 m", &r);
    assert!(r.lateral.overshoot <= 0.05);
    assert!(r.lateral.settling_time_s.unwrap() <= 4.0);
    // the approach-angle bound keeps it a smooth approach: no stop to pivot on the way
    let samples = step_response(&c, 0.30, PlantParams::from_vehicle(&c.vehicle), 20.0, 1);
    assert!(samples.iter().all(|s| s.out.mode == TrackerMode::Tracking));
    assert!(r.heading_peak_rad < c.control.max_approach_angle_deg.to_radians() * 1.3);
}

#[test]
fn the_default_robust_gains_settle_a_step_without_overshoot() {
    let c = Config::default();
    assert_eq!(c.control.preset, PidPreset::Robust);
    for (name, plant) in [("ideal", ideal(&c)), ("motor lag", PlantParams::from_vehicle(&c.vehicle))] {
        let r = StepResponse::of(&step_response(&c, 0.10, plant, 20.0, 1));
        report(&format!("robust, {name}, 0.10 m"), &r);
        assert!(r.lateral.rise_time_s.unwrap() <= 1.6, "rise {:?}", r.lateral.rise_time_s);
        assert!(r.lateral.overshoot <= 0.02, "overshoot {}", r.lateral.overshoot);
        assert!(r.lateral.settling_time_s.unwrap() <= 3.0, "settling {:?}", r.lateral.settling_time_s);
        assert!(r.lateral.steady_state < 1e-3);
    }
    let mut plant = ideal(&c);
    plant.slip = SlipParams { left: 0.05, ..SlipParams::default() };
    let r = StepResponse::of(&step_response(&c, 0.10, plant, 30.0, 1));
    report("robust, 5 % slip on the left track, 0.10 m", &r);
    assert!(r.lateral.steady_state < 1e-3, "the integral removes the slip's offset");
}

/// How much the heading swings once the step has settled (rad, peak to peak over the last 10 s).
fn heading_swing(samples: &[orchard_nav::eval::report::LoopSample]) -> f64 {
    let tail = &samples[samples.len().saturating_sub(40)..];
    let (lo, hi) = tail
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| (lo.min(s.pose.yaw_rad), hi.max(s.pose.yaw_rad)));
    hi - lo
}

/// The reason for `robust`: a live pose is late (the part of a scan's, the odometer's and a fix's
/// latency that the propagation does not make up). One period (0.25 s) late, the `tuned` loop swings
/// its heading on without end (pivoting back and forth), the `robust` one settles; two periods late
/// both weave.
#[test]
fn a_period_behind_the_vehicle_the_robust_gains_settle_and_the_tuned_weave() {
    let plant = |c: &Config| PlantParams::from_vehicle(&c.vehicle);
    let robust = Config::default();
    let r = step_response_delayed(&robust, 0.10, plant(&robust), 30.0, 1, 1);
    let t = step_response_delayed(&tuned(), 0.10, plant(&tuned()), 30.0, 1, 1);
    let (swing_r, swing_t) = (heading_swing(&r), heading_swing(&t));
    eprintln!("heading swing over the last 10 s, pose 0.25 s late: robust {swing_r:.3} rad, tuned {swing_t:.3} rad");
    assert!(swing_r < 0.02, "robust: {swing_r} rad");
    assert!(swing_t > 0.2, "tuned: {swing_t} rad (the test could not fail)");
    let worst_r = r[r.len() - 40..].iter().map(|s| s.pose.y_m.abs()).fold(0.0, f64::max);
    assert!(worst_r < 0.005, "{worst_r}");
}

#[test]
fn the_paper_preset_is_a_slow_well_damped_tracker() {
    let mut c = Config::default();
    c.control.preset = PidPreset::Paper;
    // the paper's law alone: no integral band, no approach-angle bound
    c.control.integral_band_m = f64::INFINITY;
    c.control.max_approach_angle_deg = f64::INFINITY;
    let r = StepResponse::of(&step_response(&c, 0.10, ideal(&c), 30.0, 1));
    report("paper preset, the paper's law alone, 0.10 m", &r);
    let rise = r.lateral.rise_time_s.unwrap();
    assert!((2.8..3.4).contains(&rise), "rise {rise}");
    assert!(r.lateral.overshoot < 0.05);
    let settle = r.lateral.settling_time_s.unwrap();
    assert!((9.0..13.0).contains(&settle), "settling {settle}");
    // with the integral band of the default configuration it no longer winds up
    let mut c = Config::default();
    c.control.preset = PidPreset::Paper;
    let r = StepResponse::of(&step_response(&c, 0.10, ideal(&c), 30.0, 1));
    report("paper preset, 0.10 m", &r);
    assert!((3.2..4.0).contains(&r.lateral.rise_time_s.unwrap()));
    assert!(r.lateral.settling_time_s.unwrap() < 5.0);
}

#[test]
fn the_paper_gains_read_with_theta_in_radians_never_settle() {
    // the evidence for the paper preset's reading (control::pid::PAPER_UNITS)
    for c_mps in [0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0] {
        let mut c = Config::default();
        // the paper's law as printed: without our integral band and approach-angle bound
        c.control.integral_band_m = f64::INFINITY;
        c.control.max_approach_angle_deg = f64::INFINITY;
        c.control.kp_lateral_mps_per_m = Some(59.6 * c_mps);
        c.control.kp_heading_mps_per_rad = Some(0.65 * c_mps);
        c.control.ki_mps_per_m_s = Some(1.2 * c_mps / 0.25);
        c.control.kd_mps_per_mps = Some(6.5 * c_mps * 0.25);
        let r = StepResponse::of(&step_response(&c, 0.10, ideal(&c), 20.0, 1));
        let settled = r.lateral.settling_time_s.is_some_and(|t| t < 15.0);
        assert!(!settled, "u unit {c_mps} m/s settles: {r:?}");
    }
}

fn paper_orchard(turn_radius_m: f64) -> OrchardLayout {
    OrchardLayout { turn_radius_m, ..OrchardLayout::paper_experiment() }
}

fn drive(layout: &OrchardLayout, slip: SlipParams, seed: u64) -> (Vec<orchard_nav::eval::report::LoopSample>, f64) {
    let c = Config::default();
    let (geo, _) = layout.serpentine(ZoneChoice::Auto).unwrap();
    let frame = OdomFrame::at_start(layout.start, layout.bearing_deg, ZoneChoice::Auto).unwrap();
    let route = geo.to_route(&frame, "orchard", 1.0).unwrap();
    let length = route.length_m();
    let mut plant = PlantParams::from_vehicle(&c.vehicle);
    plant.slip = slip;
    (drive_route(&c, route, plant, seed, 3000.0), length)
}

const ORCHARD_SLIP: SlipParams =
    SlipParams { left: 0.02, right: 0.0, noise_std: 0.05, side_std_mps: 0.02, correlation_time_s: 1.0 };

#[test]
fn a_serpentine_route_is_driven_to_its_end_without_snapping_to_a_neighbouring_row() {
    for radius in [1.75, 1.0, 0.0] {
        let (samples, length) = drive(&paper_orchard(radius), ORCHARD_SLIP, 3);
        let last = samples.last().unwrap();
        assert_eq!(last.out.mode, TrackerMode::Arrived, "radius {radius}");
        // on the tracker's route (smoothed: a pivot turn's corners are cut by 0.16 m each)
        assert!(last.out.remaining_m < 0.1 && (last.out.progress_m - length).abs() < 1.0, "{:?}", last.out);
        // progress and segment only ever grow, by at most a control period's drive and the window
        for w in samples.windows(2) {
            assert!(w[1].out.progress_m >= w[0].out.progress_m);
            assert!(w[1].out.segment >= w[0].out.segment);
            assert!(w[1].out.progress_m - w[0].out.progress_m < 0.5);
        }
        let d: Vec<f64> = samples.iter().map(|s| s.out.cross_track_m).collect();
        let stats = ErrorStats::of(&d).unwrap();
        eprintln!(
            "orchard, turn radius {radius} m: {length:.1} m in {:.0} s, lateral max {:.3} mean {:.3} std {:.3} RMSE {:.3} m",
            last.t_s, stats.max_abs, stats.mean_abs, stats.std_abs, stats.rmse
        );
        // the paper's open-sky result is max 0.35 m, mean 0.10 m, on real ground
        assert!(stats.max_abs < 0.35, "{stats:?}");
        assert!(stats.mean_abs < 0.10, "{stats:?}");
    }
}

#[test]
fn the_closed_loop_is_deterministic_for_a_seed() {
    let (a, _) = drive(&paper_orchard(1.75), ORCHARD_SLIP, 11);
    let (b, _) = drive(&paper_orchard(1.75), ORCHARD_SLIP, 11);
    assert_eq!(a, b);
}

fn straight_line_route(points: &[(f64, f64)]) -> orchard_nav::control::route::Route {
    let pts: Vec<_> = points.iter().map(|&(x, y)| (nalgebra::Point2::new(x, y), None)).collect();
    orchard_nav::control::route::Route::new(&pts).unwrap()
}

#[test]
fn an_out_and_back_hairpin_on_one_line_is_driven_to_its_end() {
    // 20 m out, turn on the spot, 20 m back along the same line
    let c = Config::default();
    let route = straight_line_route(&[(0.0, 0.0), (20.0, 0.0), (0.0, 0.0)]);
    let samples = drive_route(&c, route, PlantParams::from_vehicle(&c.vehicle), 5, 600.0);
    let last = samples.last().unwrap();
    assert_eq!(last.out.mode, TrackerMode::Arrived, "stopped at {:.1} of 40 m", last.out.progress_m);
    assert!(last.pose.x_m.abs() < 0.2 && last.pose.y_m.abs() < 0.2, "{:?}", last.pose);
    let worst = samples.iter().map(|s| s.pose.y_m.abs()).fold(0.0, f64::max);
    assert!(worst < 0.15, "{worst}");
}

/// A route taught by driving it: RTK points every 3 cm with 1 cm of noise, along two 50 m lanes
/// joined by a 1.75 m U-turn (112 m).
fn taught_route(seed: u64) -> (orchard_nav::control::route::Route, Vec<(f64, f64)>) {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut clean = Vec::new();
    let step = 0.03;
    let r = 1.75;
    let mut s = 0.0;
    let lane = 50.0;
    let total = 2.0 * lane + std::f64::consts::PI * r;
    while s <= total {
        let p = if s < lane {
            (s, 0.0)
        } else if s < lane + std::f64::consts::PI * r {
            let a = (s - lane) / r - std::f64::consts::FRAC_PI_2;
            (lane + r * a.cos(), r + r * a.sin())
        } else {
            (lane - (s - lane - std::f64::consts::PI * r), 2.0 * r)
        };
        clean.push(p);
        s += step;
    }
    let noisy: Vec<(f64, f64)> = clean
        .iter()
        .map(|&(x, y)| {
            let (u, v): (f64, f64) = (rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5);
            // uniform of σ 1 cm
            (x + u * 0.0346, y + v * 0.0346)
        })
        .collect();
    (straight_line_route(&noisy), clean)
}

#[test]
fn a_route_taught_by_driving_it_is_driven_to_its_end() {
    let c = Config::default();
    for seed in [1, 2, 3] {
        let (route, clean) = taught_route(seed);
        let length = route.length_m();
        let samples = drive_route(&c, route, PlantParams::from_vehicle(&c.vehicle), seed, 1200.0);
        let last = samples.last().unwrap();
        assert_eq!(
            last.out.mode,
            TrackerMode::Arrived,
            "seed {seed}: stopped at {:.1} of {length:.1} m",
            last.out.progress_m
        );
        // the vehicle stays on the line that was taught, not on its noise
        let clean = straight_line_route(&clean);
        let mut cursor = orchard_nav::control::route::RouteCursor::default();
        let mut worst: f64 = 0.0;
        for s in &samples {
            let p = clean.project(s.pose.position(), cursor, 2.0);
            cursor = p.cursor;
            worst = worst.max(p.distance_m);
        }
        eprintln!("taught route, seed {seed}: {:.1} s, off the taught line by at most {worst:.3} m", last.t_s);
        assert!(worst < 0.10, "seed {seed}: {worst}");
    }
}
