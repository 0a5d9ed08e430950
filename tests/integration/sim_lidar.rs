//! Realism of the RS-LiDAR-16 twin, checked through the vehicle's own decoder: what the twin sends
//! is decoded by `lidar::rs16` exactly as a real sensor's packets are, and the decoded points are
//! compared with the geometry the scenario implies (mounting height, elevation table, trunk
//! surfaces), not with the ray caster's own numbers alone.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use nalgebra::Vector3;
use orchard_nav::lidar::rs16::{Difop, Rs16Decoder};
use orchard_nav::lidar::sim::{DIFOP_PORT, LidarPacket, MSOP_PORT, UNIT_ELEVATIONS_E4_DEG};
use orchard_nav::lidar::{DecoderOptions, PacketPoint};
use orchard_nav::sim::lidar::{FiringTruth, LidarTwin};
use orchard_nav::sim::raycast::Surface;
use orchard_nav::sim::scenario::Scenario;
use orchard_nav::sim::vehicle::Pose3;
use orchard_nav::sim::world::World;
use orchard_nav::time::Stamp;

/// 0.1 s: one revolution at 600 rpm.
const REVOLUTION_NS: u64 = 100_000_000;

struct Revolution {
    packets: Vec<LidarPacket>,
    firings: Vec<FiringTruth>,
    points: Vec<PacketPoint>,
    twin_returns: u64,
    twin_firings: u64,
    twin_no_target: u64,
    twin_dropped: u64,
}

fn standing(world: &World, x: f64, y: f64, yaw_rad: f64) -> Pose3 {
    Pose3 {
        stamp: Stamp::ZERO,
        position: Vector3::new(x, y, world.ground.height_at(x, y)),
        roll_rad: 0.0,
        pitch_rad: 0.0,
        yaw_rad,
    }
}

/// Runs the twin for `revolutions` turns from a fixed pose and decodes every MSOP it sent.
fn run(scenario: &Scenario, world: &World, pose: Pose3, seed: u64, revolutions: u64) -> Revolution {
    let mut twin = LidarTwin::new(scenario, world, seed, Stamp::ZERO).unwrap();
    let mut packets = Vec::new();
    let mut firings = Vec::new();
    let pose_at = |t: Stamp| Pose3 { stamp: t, ..pose };
    twin.run_until_observed(Stamp(revolutions * REVOLUTION_NS), &pose_at, &mut |p| packets.push(p), &mut |f| {
        firings.push(*f)
    })
    .unwrap();
    let options = DecoderOptions { min_range_m: 0.0, max_range_m: 1000.0, ..DecoderOptions::default() };
    let mut decoder = Rs16Decoder::new(options);
    let mut points = Vec::new();
    for p in &packets {
        if p.dst_port == DIFOP_PORT {
            decoder.apply_difop(&Difop::parse(&p.payload).unwrap());
        } else {
            assert_eq!(p.dst_port, MSOP_PORT);
            assert!(decoder.calibrated(), "the first DIFOP goes out before the first MSOP");
            decoder.decode(&p.payload, &mut points).unwrap();
        }
    }
    let c = twin.counts();
    Revolution {
        packets,
        firings,
        points,
        twin_returns: c.returns,
        twin_firings: c.firings,
        twin_no_target: c.no_target,
        twin_dropped: c.grazing_dropouts + c.noise_out_of_range,
    }
}

fn flat_scenario() -> Scenario {
    let mut s = Scenario::default();
    s.ground.undulation_m = 0.0;
    s.ground.bumps_per_100m2 = 0.0;
    s.ground.rut_depth_m = 0.0;
    s.weeds.per_m2 = 0.0;
    s
}

fn median(mut v: Vec<f64>) -> f64 {
    assert!(!v.is_empty());
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn a_revolution_has_the_sensors_rays_and_every_return_decodes() {
    let s = Scenario::default();
    let world = World::build(&s).unwrap();
    let r = run(&s, &world, standing(&world, 40.0, world.lanes_y_m[1], 0.0), 3, 1);
    // 16 lasers every 55.5 µs for 0.1 s
    let sequences = REVOLUTION_NS as f64 / 55_500.0;
    assert!((r.twin_firings as f64 - 16.0 * sequences).abs() <= 32.0, "{} firings", r.twin_firings);
    assert_eq!(r.firings.len() as u64, r.twin_firings);
    // every MSOP carries 24 sequences; the ones not yet complete stay in the twin
    let msops = r.packets.iter().filter(|p| p.dst_port == MSOP_PORT).count() as u64;
    assert!((r.twin_firings / 384).abs_diff(msops) <= 1, "{msops} MSOPs for {} firings", r.twin_firings);
    // points = rays minus no-returns, and the decoder finds exactly those the twin sent
    assert_eq!(r.twin_firings, r.twin_returns + r.twin_no_target + r.twin_dropped);
    let sent_in_packets = r.firings[..(msops * 384) as usize].iter().filter(|f| f.sent_range_m.is_some()).count();
    assert_eq!(r.points.len(), sent_in_packets);
    // an orchard lane returns most rays (the upward beams see canopy), never all
    let share = r.twin_returns as f64 / r.twin_firings as f64;
    assert!((0.6..0.99).contains(&share), "{:.1} % returns", 100.0 * share);
}

#[test]
fn decoded_points_lie_where_the_rays_hit_within_noise_and_quantisation() {
    let s = Scenario::default();
    let world = World::build(&s).unwrap();
    let pose = standing(&world, 30.0, world.lanes_y_m[2], 0.3);
    let r = run(&s, &world, pose, 5, 1);
    let sent: Vec<&FiringTruth> = r.firings.iter().filter(|f| f.sent_range_m.is_some()).collect();
    let rotation = pose.rotation();
    let lidar = pose.transform(&Vector3::from(s.vehicle.lidar_position_m));
    let mut position_errors = Vec::new();
    for (p, f) in r.points.iter().zip(&sent) {
        assert_eq!(usize::from(p.laser), usize::from(f.laser));
        let sent_m = f.sent_range_m.unwrap();
        // the range goes out quantised to 0.5 cm
        assert!((f64::from(p.range_m) - sent_m).abs() <= 0.0025 + 1e-4, "range {} vs {sent_m}", p.range_m);
        let hit = f.hit.unwrap();
        let world_point = rotation * Vector3::new(p.xyz_m[0], p.xyz_m[1], p.xyz_m[2]).cast::<f64>() + lidar;
        position_errors.push((world_point - hit.point).norm());
    }
    // σ = 2 cm along the ray, plus the encoder's 0.01° azimuth reading
    let rms = (position_errors.iter().map(|e| e * e).sum::<f64>() / position_errors.len() as f64).sqrt();
    assert!((0.015..0.03).contains(&rms), "rms {rms}");
    assert!(median(position_errors) < 0.025);
}

#[test]
fn ground_rings_lie_at_the_ranges_the_mounting_height_gives() {
    let s = flat_scenario();
    let world = World::build(&s).unwrap();
    let pose = standing(&world, 40.0, world.lanes_y_m[1], 0.0);
    assert_eq!(world.ground.height_at(40.0, world.lanes_y_m[1]), 0.0);
    let r = run(&s, &world, pose, 11, 1);
    let sent: Vec<&FiringTruth> = r.firings.iter().filter(|f| f.sent_range_m.is_some()).collect();
    let height_m = s.vehicle.lidar_position_m[2];
    let mut checked = 0;
    for (laser, e4) in UNIT_ELEVATIONS_E4_DEG.iter().enumerate() {
        let elevation_deg = f64::from(*e4) * 1e-4;
        if elevation_deg > -4.0 {
            continue;
        }
        let radii: Vec<f64> = r
            .points
            .iter()
            .zip(&sent)
            .filter(|(p, f)| usize::from(p.laser) == laser && f.hit.unwrap().surface == Surface::Ground)
            .map(|(p, _)| f64::from(p.xyz_m[0]).hypot(f64::from(p.xyz_m[1])))
            .collect();
        // a beam at elevation e from the lens (38.25 mm out from the axis) meets flat ground h below
        let expected = height_m / (-elevation_deg).to_radians().tan() + 0.038_25;
        assert!(radii.len() > 500, "laser {laser}: {} ground points", radii.len());
        let got = median(radii);
        assert!(
            (got - expected).abs() < 0.01,
            "laser {laser} at {elevation_deg}°: ring at {got:.3} m, expected {expected:.3}"
        );
        checked += 1;
    }
    assert!(checked >= 6);
}

#[test]
fn trunk_hits_lie_on_the_trunks_at_the_right_ranges() {
    let s = flat_scenario();
    let world = World::build(&s).unwrap();
    let pose = standing(&world, 40.0, world.lanes_y_m[1], 0.0);
    let r = run(&s, &world, pose, 13, 1);
    let sent: Vec<&FiringTruth> = r.firings.iter().filter(|f| f.sent_range_m.is_some()).collect();
    let rotation = pose.rotation();
    let lidar = pose.transform(&Vector3::from(s.vehicle.lidar_position_m));
    let mut off_surface = Vec::new();
    let mut range_errors = Vec::new();
    for (p, f) in r.points.iter().zip(&sent) {
        if f.hit.unwrap().surface != Surface::Trunk {
            continue;
        }
        let q = rotation * Vector3::new(p.xyz_m[0], p.xyz_m[1], p.xyz_m[2]).cast::<f64>() + lidar;
        // the nearest trunk's axis, from the world's tree list
        let (distance, tree) = world
            .trees
            .iter()
            .map(|t| {
                let axis = t.trunk_top - t.base;
                let along = ((q - t.base).dot(&axis) / axis.norm_squared()).clamp(0.0, 1.0);
                ((q - (t.base + axis * along)).norm(), t)
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .unwrap();
        off_surface.push(distance - tree.trunk_radius_m);
        // the range is the distance from the lens to the trunk surface along the beam
        range_errors.push(f64::from(p.range_m) - (f.hit.unwrap().point - f.origin).norm());
    }
    assert!(off_surface.len() > 100, "{} trunk points", off_surface.len());
    let m = median(off_surface.iter().map(|d| d.abs()).collect());
    assert!(m < 0.02, "median distance from the trunk surface {m}");
    let bias = median(range_errors.clone());
    let rms = (range_errors.iter().map(|e| e * e).sum::<f64>() / range_errors.len() as f64).sqrt();
    assert!(bias.abs() < 0.005 && (0.012..0.03).contains(&rms), "range bias {bias}, rms {rms}");
    // the lane's rows stand 1.75 m to each side: the nearest trunk hits are about that far
    let nearest = r
        .points
        .iter()
        .zip(&sent)
        .filter(|(_, f)| f.hit.unwrap().surface == Surface::Trunk)
        .map(|(p, _)| f64::from(p.xyz_m[1]).abs())
        .fold(f64::INFINITY, f64::min);
    let half = s.orchard.row_spacing_m / 2.0;
    assert!(nearest > half - 0.5 && nearest < half, "nearest trunk hit {nearest} m to the side");
}

#[test]
fn the_same_seed_gives_the_same_packets_and_another_seed_other_noise() {
    let s = Scenario::default();
    let world = World::build(&s).unwrap();
    let pose = standing(&world, 20.0, world.lanes_y_m[0], 0.0);
    let a = run(&s, &world, pose, 21, 1);
    let b = run(&s, &world, pose, 21, 1);
    let c = run(&s, &world, pose, 22, 1);
    assert_eq!(a.packets, b.packets);
    assert_ne!(a.packets, c.packets);
    // same world, same geometry: the point counts differ only by noise
    let (na, nc) = (a.points.len() as f64, c.points.len() as f64);
    assert!((na - nc).abs() / na < 0.02);
}

#[test]
fn slicing_time_differently_changes_nothing() {
    let s = Scenario::default();
    let world = World::build(&s).unwrap();
    let pose = standing(&world, 60.0, world.lanes_y_m[1], 3.0);
    let pose_at = |t: Stamp| Pose3 { stamp: t, ..pose };
    let mut whole = Vec::new();
    let mut twin = LidarTwin::new(&s, &world, 4, Stamp::ZERO).unwrap();
    twin.run_until(Stamp(REVOLUTION_NS / 2), &pose_at, &mut |p| whole.push(p)).unwrap();
    let mut sliced = Vec::new();
    let mut twin = LidarTwin::new(&s, &world, 4, Stamp::ZERO).unwrap();
    for k in 1..=50 {
        twin.run_until(Stamp(k * REVOLUTION_NS / 100), &pose_at, &mut |p| sliced.push(p)).unwrap();
    }
    assert!(!whole.is_empty());
    assert_eq!(whole, sliced);
}

#[test]
fn a_lidar_mounted_turned_sees_the_orchard_through_its_mounting() {
    // `[vehicle] lidar_rotation_deg` of a scenario turns the sensor's axes: its points, turned back by
    // the same mounting (as the localizer's `t_base_lidar` does), lie where the rays hit; read as if
    // mounted level they do not
    let mut s = Scenario::default();
    s.vehicle.lidar_rotation_deg = Some([3.0, -4.0, 90.0]);
    let world = World::build(&s).unwrap();
    let pose = standing(&world, 30.0, world.lanes_y_m[2], 0.3);
    let r = run(&s, &world, pose, 5, 1);
    let config = orchard_nav::sim::run::driver_config(&s);
    assert_eq!(config.vehicle.lidar_rotation_deg, [3.0, -4.0, 90.0]);
    let t_base_lidar = config.vehicle.t_base_lidar();
    let sent: Vec<&FiringTruth> = r.firings.iter().filter(|f| f.sent_range_m.is_some()).collect();
    assert!(sent.len() > 10_000, "{} returns", sent.len());
    let (mut mounted, mut level) = (Vec::new(), Vec::new());
    for (p, f) in r.points.iter().zip(&sent) {
        let hit = f.hit.unwrap().point;
        let xyz = nalgebra::Point3::new(p.xyz_m[0], p.xyz_m[1], p.xyz_m[2]).cast::<f64>();
        let in_vehicle = t_base_lidar * xyz;
        mounted.push((pose.transform(&in_vehicle.coords) - hit).norm());
        let as_level = xyz.coords + Vector3::from(s.vehicle.lidar_position_m);
        level.push((pose.transform(&as_level) - hit).norm());
    }
    assert!(median(mounted) < 0.025);
    assert!(median(level) > 1.0);
}
