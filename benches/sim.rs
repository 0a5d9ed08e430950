//! The RS-LiDAR-16 twin: one full revolution (0.1 s of the sensor: ~1802 firing sequences, 28,832
//! rays, 75 MSOP packets encoded) in the default orchard, from a pose in a lane and from one in the
//! headland, with the ground samples it needs already taken (the steady state of a run); the index
//! build; and the ray cast alone. The goal is ≥ 5 × real time on one core: ≤ 20 ms a revolution,
//! ≤ 0.69 µs a ray. `cargo bench --bench sim`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use orchard_nav::sim::lidar::LidarTwin;
use orchard_nav::sim::raycast::RayIndex;
use orchard_nav::sim::scenario::Scenario;
use orchard_nav::sim::vehicle::Pose3;
use orchard_nav::sim::world::World;
use orchard_nav::time::Stamp;
use std::hint::black_box;
use std::time::Duration;

const REVOLUTION: Duration = Duration::from_millis(100);

fn standing(world: &World, x: f64, y: f64, yaw_rad: f64) -> impl Fn(Stamp) -> Pose3 {
    let z = world.ground.height_at(x, y);
    move |t| Pose3 { stamp: t, position: Vector3::new(x, y, z), roll_rad: 0.0, pitch_rad: 0.0, yaw_rad }
}

fn revolutions(c: &mut Criterion) {
    let scenario = Scenario::default();
    let world = World::build(&scenario).unwrap();
    let lane = world.lanes_y_m[1];
    let poses = [
        ("lane (x 40 m, lane 1)", standing(&world, 40.0, lane, 0.0)),
        ("headland (x −4 m, facing across the rows)", standing(&world, -4.0, lane, -std::f64::consts::FRAC_PI_2)),
    ];
    let mut group = c.benchmark_group("lidar twin");
    group.sample_size(30).measurement_time(Duration::from_secs(20));
    for (name, pose) in &poses {
        let mut twin = LidarTwin::new(&scenario, &world, 7, Stamp::ZERO).unwrap();
        let mut until = Stamp::ZERO.saturating_add(REVOLUTION);
        // the first turns sample the ground they look at (rays through gaps in the leaves find more
        // for a while)
        for _ in 0..40 {
            twin.run_until(until, pose, &mut |p| {
                black_box(p);
            })
            .unwrap();
            until = until.saturating_add(REVOLUTION);
        }
        let before = twin.counts();
        group.bench_function(format!("one revolution, {name}"), |b| {
            b.iter(|| {
                twin.run_until(until, pose, &mut |p| {
                    black_box(p);
                })
                .unwrap();
                until = until.saturating_add(REVOLUTION);
            })
        });
        let after = twin.counts();
        let turns = (after.firings - before.firings) as f64 / 28_832.0;
        eprintln!(
            "{name}: {:.0} firings a turn, {:.1} % returns",
            (after.firings - before.firings) as f64 / turns,
            100.0 * (after.returns - before.returns) as f64 / (after.firings - before.firings) as f64
        );
    }
    group.finish();

    let mut group = c.benchmark_group("lidar twin set-up");
    group.sample_size(10);
    group.bench_function("index the default orchard", |b| b.iter(|| black_box(RayIndex::new(&world, 0.55))));
    group.finish();
}

criterion_group!(benches, revolutions);
criterion_main!(benches);
