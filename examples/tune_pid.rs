//! The grid search that chose the `tuned` PID preset: every gain combination on the grid is run
//! through the step response from 0.10 m on the ideal kinematic model and on the model with the
//! configured motor lag; those meeting the paper's spec on both (rise ≤ 1 s, lateral overshoot
//! ≤ 0.1 m, heading overshoot ≤ 0.2 rad, settling ≤ 2 s, steady state < 1 mm) and leaving no offset
//! (< 1 mm) from 0.30 m with 5 % slip on one track are ranked gentlest first (smallest Kp1, then
//! fastest settling, then the slipping response's settling).
//!
//! cargo run --release --example tune_pid

use orchard_nav::config::Config;
use orchard_nav::eval::report::StepResponse;
use orchard_nav::sim::kinematic::{PlantParams, SlipParams, step_response};

fn meets_spec(r: &StepResponse) -> bool {
    r.lateral.rise_time_s.is_some_and(|t| t <= 1.0)
        && r.lateral.overshoot <= 0.1
        && r.heading_overshoot_rad <= 0.2
        && r.lateral.settling_time_s.is_some_and(|t| t <= 2.0)
        && r.lateral.steady_state < 1e-3
}

fn main() {
    let mut found = Vec::new();
    for kp in [2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0, 16.0, 20.0, 25.0, 30.0] {
        for kh in [0.3, 0.5, 0.7, 1.0, 1.3, 1.6, 2.0, 2.5, 3.0, 4.0] {
            for ki in [0.0, 0.5, 1.0, 2.0, 4.0] {
                for kd in [0.0, 0.5, 1.0, 2.0] {
                    let mut c = Config::default();
                    c.control.kp_lateral_mps_per_m = Some(kp);
                    c.control.kp_heading_mps_per_rad = Some(kh);
                    c.control.ki_mps_per_m_s = Some(ki);
                    c.control.kd_mps_per_mps = Some(kd);
                    let ideal = PlantParams::ideal(c.vehicle.track_centre_distance_m, c.vehicle.max_track_speed_mps);
                    let r = StepResponse::of(&step_response(&c, 0.1, ideal, 10.0, 1));
                    let lagged =
                        StepResponse::of(&step_response(&c, 0.1, PlantParams::from_vehicle(&c.vehicle), 10.0, 1));
                    if !(meets_spec(&r) && meets_spec(&lagged)) {
                        continue;
                    }
                    let mut slipping = ideal;
                    slipping.slip = SlipParams { left: 0.05, ..SlipParams::default() };
                    let big = StepResponse::of(&step_response(&c, 0.3, slipping, 20.0, 1));
                    if big.lateral.steady_state >= 1e-3 {
                        continue; // slip must leave no offset: that takes the integral
                    }
                    let settle = r.lateral.settling_time_s.unwrap_or(f64::INFINITY);
                    let big_settle = big.lateral.settling_time_s.unwrap_or(f64::INFINITY);
                    found.push((kp + settle + 0.1 * big_settle, [kp, kh, ki, kd], r, lagged, big));
                }
            }
        }
    }
    found.sort_by(|a, b| a.0.total_cmp(&b.0));
    println!("{} gain sets meet the spec on both models and remove the slip offset; the gentlest 15:", found.len());
    println!(
        "Kp1 Kp2 KI KD | ideal: rise overshoot heading-overshoot settling steady | lagged settling | 0.30 m + 5 % slip settling steady"
    );
    for (_, g, r, lagged, big) in found.iter().take(std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(15))
    {
        println!(
            "{:>4} {:>4} {:>4} {:>4} | {:.2} s {:.3} m {:.3} rad {:.2} s {:.4} m | {:.2} s | {:.2} s {:.4} m",
            g[0],
            g[1],
            g[2],
            g[3],
            r.lateral.rise_time_s.unwrap_or(f64::NAN),
            r.lateral.overshoot,
            r.heading_overshoot_rad,
            r.lateral.settling_time_s.unwrap_or(f64::NAN),
            r.lateral.steady_state,
            lagged.lateral.settling_time_s.unwrap_or(f64::NAN),
            big.lateral.settling_time_s.unwrap_or(f64::NAN),
            big.lateral.steady_state,
        );
    }
}
