//! The per-period cost of the navigation math: projection both ways, a GNSS fix into the odometer
//! frame, and one tracker step on the paper's orchard route. The 4 Hz loop has 250 ms for all of it.

use criterion::{Criterion, criterion_group, criterion_main};
use orchard_nav::config::Config;
use orchard_nav::control::orchard::OrchardLayout;
use orchard_nav::control::tracker::{PathTracker, TrackerSettings};
use orchard_nav::geo::{GeoPoint, OdomFrame, Pose2, Zone, ZoneChoice, forward, inverse};
use std::hint::black_box;

fn projection(c: &mut Criterion) {
    let zone = Zone::new(20).unwrap_or_else(|e| panic!("{e}"));
    let p = GeoPoint::new(40.1786, 116.4497);
    let g = forward(p, zone).unwrap_or_else(|e| panic!("{e}"));
    c.bench_function("gauss_kruger_forward", |b| b.iter(|| forward(black_box(p), zone)));
    c.bench_function("gauss_kruger_inverse", |b| b.iter(|| inverse(black_box(g))));
    let frame = OdomFrame::at_start(p, 12.0, ZoneChoice::Auto).unwrap_or_else(|e| panic!("{e}"));
    let fix = GeoPoint::new(40.1796, 116.4499);
    c.bench_function("gnss_pose_to_odom_frame", |b| b.iter(|| frame.geo_pose_to_odom(black_box(fix), 12.3)));
}

fn tracker(c: &mut Criterion) {
    let layout = OrchardLayout::paper_experiment();
    let (geo, _) = layout.serpentine(ZoneChoice::Auto).unwrap_or_else(|e| panic!("{e}"));
    let frame = geo.start_frame(ZoneChoice::Auto, "orchard").unwrap_or_else(|e| panic!("{e}"));
    let route = geo.to_route(&frame, "orchard", 1.0).unwrap_or_else(|e| panic!("{e}"));
    let config = Config::default();
    let settings = TrackerSettings::new(&config.vehicle, &config.path, &config.control);
    c.bench_function("tracker_step", |b| {
        let mut t = PathTracker::new(route.clone(), settings);
        let mut x = 0.0;
        b.iter(|| {
            // creep along the first row so that the search advances as on the vehicle
            x = (x + 0.0625) % 80.0;
            if x < 0.0625 {
                t = PathTracker::new(route.clone(), settings);
            }
            t.step(black_box(Pose2::new(x, 0.02, 0.01)))
        })
    });
}

criterion_group!(benches, projection, tracker);
criterion_main!(benches);
