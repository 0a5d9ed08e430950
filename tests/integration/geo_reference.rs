//! The projection against PROJ 9.5 on the reference vectors of `fixtures/geo/` (how they were made is
//! in `fixtures/geo/README.md`). The measured worst cases are printed with `--nocapture`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use orchard_nav::geo::{GeoPoint, GridPoint, Zone, forward, forward_with_factors, inverse};
use std::path::Path;

fn read_csv(name: &str) -> Vec<Vec<f64>> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/geo").join(name);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines().skip(1).map(|line| line.split(',').map(|f| f.parse::<f64>().unwrap()).collect()).collect()
}

/// Metres on the ground per degree of latitude, and of longitude at `lat_deg` (upper bounds).
fn metres_per_degree(lat_deg: f64) -> (f64, f64) {
    (111_700.0, 111_700.0 * lat_deg.to_radians().cos())
}

#[derive(Default)]
struct Worst {
    forward_m: f64,
    inverse_m: f64,
    round_trip_m: f64,
    convergence_deg: f64,
    scale: f64,
}

fn check(lat: f64, lon: f64, zone: Zone, proj_n: f64, proj_e: f64, worst: &mut Worst) {
    let p = GeoPoint::new(lat, lon);
    let g = forward(p, zone).unwrap();
    assert_eq!(g.zone, zone);
    let fwd = (g.northing_m - proj_n).hypot(g.easting_m - proj_e);
    let back = inverse(GridPoint { zone, northing_m: proj_n, easting_m: proj_e }).unwrap();
    let (m_lat, m_lon) = metres_per_degree(lat);
    let inv = ((back.lat_deg - lat) * m_lat).hypot((back.lon_deg - lon) * m_lon);
    let again = forward(inverse(g).unwrap(), zone).unwrap();
    let rt = (again.northing_m - g.northing_m).hypot(again.easting_m - g.easting_m);
    // The targets are 1 mm and 0.1 mm; we hold 10 µm and 10 nm, so that a wrong higher-order
    // coefficient shows (PROJ's output is rounded to 1 µm, the agreement measured is 0.7 µm).
    assert!(fwd < 1e-5, "forward {lat},{lon}: {fwd} m from PROJ");
    assert!(inv < 1e-5, "inverse {lat},{lon}: {inv} m from PROJ");
    assert!(rt < 1e-8, "round trip {lat},{lon}: {rt} m");
    worst.forward_m = worst.forward_m.max(fwd);
    worst.inverse_m = worst.inverse_m.max(inv);
    worst.round_trip_m = worst.round_trip_m.max(rt);
}

fn auto_zone_set(name: &str) -> Worst {
    let points = read_csv(&format!("{name}_latlon.csv"));
    let proj = read_csv(&format!("{name}_proj.csv"));
    assert_eq!(points.len(), proj.len());
    assert!(points.len() > 1000);
    let mut worst = Worst::default();
    for (ll, pr) in points.iter().zip(&proj) {
        let zone = Zone::containing(ll[1]).unwrap();
        assert_eq!(f64::from(zone.number()), pr[0], "zone of {ll:?}");
        check(ll[0], ll[1], zone, pr[1], pr[2], &mut worst);
    }
    worst
}

#[test]
fn forward_and_inverse_agree_with_proj_on_the_zone_grid() {
    let w = auto_zone_set("grid");
    eprintln!(
        "grid: forward {:.3e} m, inverse {:.3e} m, round trip {:.3e} m",
        w.forward_m, w.inverse_m, w.round_trip_m
    );
}

#[test]
fn forward_and_inverse_agree_with_proj_on_unseen_random_points() {
    let w = auto_zone_set("random");
    eprintln!(
        "random: forward {:.3e} m, inverse {:.3e} m, round trip {:.3e} m",
        w.forward_m, w.inverse_m, w.round_trip_m
    );
}

#[test]
fn forced_zones_up_to_four_degrees_off_agree_with_proj_with_convergence_and_scale() {
    let rows = read_csv("forced_proj.csv");
    assert!(rows.len() >= 500);
    let mut worst = Worst::default();
    for r in &rows {
        let (lat, lon) = (r[0], r[1]);
        let zone = Zone::new(r[2] as i64).unwrap();
        check(lat, lon, zone, r[3], r[4], &mut worst);
        let (_, f) = forward_with_factors(GeoPoint::new(lat, lon), zone).unwrap();
        let dg = (f.convergence_rad.to_degrees() - r[5]).abs();
        let dk = (f.scale - r[6]).abs();
        // PROJ's factors are numerical derivatives, good to ~1e-9° and ~1e-10
        assert!(dg < 1e-8, "convergence at {lat},{lon}: {dg}°");
        assert!(dk < 1e-9, "scale at {lat},{lon}: {dk}");
        worst.convergence_deg = worst.convergence_deg.max(dg);
        worst.scale = worst.scale.max(dk);
    }
    eprintln!(
        "forced: forward {:.3e} m, inverse {:.3e} m, round trip {:.3e} m, convergence {:.3e}°, scale {:.3e}",
        worst.forward_m, worst.inverse_m, worst.round_trip_m, worst.convergence_deg, worst.scale
    );
}
