//! The odometer: on the simulator's own recording (decoded by the vehicle's decoder) against the
//! truth; the degeneracy flag in a corridor; `reset`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use nalgebra::{Isometry3, Vector3};
use orchard_nav::eval::{trajectory, tum};
use orchard_nav::msg::{Scan, ScanPoint};
use orchard_nav::odometry::odometer::{GroundHandling, Odometer, OdometerParams};
use orchard_nav::time::Stamp;
use rand::{RngExt, SeedableRng};
use std::process::Command;

/// A corridor: two walls 3.5 m apart along x, 40 m long, and a floor; nothing else.
fn corridor_scan(end_ns: u64, seed: u64) -> Scan {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut points = Vec::new();
    for _ in 0..12_000 {
        let x: f32 = rng.random_range(-20.0..20.0);
        let z: f32 = rng.random_range(-0.95..2.0);
        let side = if rng.random_bool(0.5) { 1.75f32 } else { -1.75 };
        points.push([x, side, z]);
    }
    for _ in 0..6_000 {
        points.push([rng.random_range(-20.0..20.0), rng.random_range(-1.75..1.75), -0.95]);
    }
    Scan {
        start: Stamp(end_ns - 100_000_000),
        end: Stamp(end_ns),
        points: points
            .into_iter()
            .map(|p| ScanPoint { xyz_m: p, intensity: 10, ring: 0, time_offset_ns: 100_000_000 })
            .collect(),
        complete: true,
        ..Scan::default()
    }
}

/// An odometer for the corridor: its floor kept with the walls, no deskew (the scans are still).
fn corridor_odometer() -> Odometer {
    let params = OdometerParams { ground: GroundHandling::Keep, deskew: false, ..OdometerParams::default() };
    Odometer::new(params, Isometry3::identity())
}

#[test]
fn a_corridor_raises_the_degeneracy_flag_along_its_axis() {
    let mut odometer = corridor_odometer();
    let first = odometer.process(&corridor_scan(100_000_000, 1)).unwrap();
    assert!(first.keyframe && !first.degenerate);
    let second = odometer.process(&corridor_scan(200_000_000, 2)).unwrap();
    assert!(second.degenerate, "conditioning {}", second.conditioning);
    let d = second.weak_direction.unwrap();
    assert!(d[0].abs() > 0.99, "weak direction {d:?}");
    // across the corridor and up it is well held
    let p = second.pose.translation.vector;
    assert!(p.y.abs() < 0.01 && p.z.abs() < 0.01, "{p:?}");
}

/// 12 s standing (the same scene, sampled afresh each scan): no keyframe after the first — one by
/// time (`keyframe_interval_s`, 5 s) would add a registration's error each time, and a standing
/// vehicle's pose would drift.
#[test]
fn a_standing_sensor_makes_no_keyframes_by_time() {
    let mut odometer = corridor_odometer();
    for k in 1..=120u64 {
        odometer.process(&corridor_scan(k * 100_000_000, k)).unwrap();
    }
    assert_eq!(odometer.keyframes(), 1);
}

/// A keyframe's maps built between scans (as the odometer thread does, once the pose has gone out)
/// give the same poses as maps built at the start of the next scan.
#[test]
fn settling_between_scans_changes_no_pose() {
    // the sensor moves 0.15 m along the corridor per scan; posts every 4 m along the walls fix it
    let moving = |k: u64| {
        let mut scan = corridor_scan(k * 100_000_000, k);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1000 + k);
        for _ in 0..4_000 {
            let post = f64::from(rng.random_range(-5i32..5)) * 4.0;
            let (a, z): (f64, f32) = (rng.random_range(0.0..std::f64::consts::TAU), rng.random_range(-0.95..2.0));
            let side = if rng.random_bool(0.5) { 1.5 } else { -1.5 };
            let xyz_m = [(post + 0.1 * a.cos()) as f32, (side + 0.1 * a.sin()) as f32, z];
            scan.points.push(ScanPoint { xyz_m, intensity: 10, ring: 0, time_offset_ns: 100_000_000 });
        }
        for p in &mut scan.points {
            p.xyz_m[0] -= 0.15 * k as f32;
        }
        scan
    };
    let (mut settled, mut not) = (corridor_odometer(), corridor_odometer());
    for k in 1..=40 {
        let a = settled.process(&moving(k)).unwrap();
        settled.settle();
        let b = not.process(&moving(k)).unwrap();
        assert_eq!(a.pose, b.pose, "scan {k}");
        assert_eq!(a.keyframe, b.keyframe, "scan {k}");
    }
    assert!(settled.counts().keyframes >= 3, "{:?}", settled.counts());
}

#[test]
fn reset_clears_the_keyframes_and_the_next_pose_is_the_one_given() {
    let mut odometer = corridor_odometer();
    for k in 1..=3u64 {
        odometer.process(&corridor_scan(k * 100_000_000, k)).unwrap();
    }
    assert!(odometer.keyframes() >= 1);
    let anchor = Isometry3::new(Vector3::new(105.0, -7.0, 0.3), Vector3::new(0.0, 0.0, 1.2));
    odometer.reset(anchor);
    assert_eq!(odometer.keyframes(), 0);
    assert!(odometer.has_motion_model(), "the velocity deskews the new map's first scan");
    let next = odometer.process(&corridor_scan(400_000_000, 4)).unwrap();
    assert!(next.keyframe);
    assert!((next.pose.translation.vector - anchor.translation.vector).norm() < 1e-12);
    assert!(next.pose.rotation.angle_to(&anchor.rotation) < 1e-12);
    assert_eq!(odometer.keyframes(), 1);
    assert_eq!(odometer.counts().resets, 1);
}

#[test]
fn after_a_gap_in_the_scans_the_odometer_restarts_where_it_was_with_a_new_anchor() {
    let mut odometer = corridor_odometer();
    let mut last = None;
    for k in 1..=3u64 {
        last = Some(odometer.process(&corridor_scan(k * 100_000_000, k)).unwrap());
    }
    let before = last.unwrap();
    // a scan 0.9 s after the last one is bridged; one 1.5 s after the next is not
    let bridged = odometer.process(&corridor_scan(1_200_000_000, 4)).unwrap();
    assert_eq!((bridged.anchor, odometer.counts().gap_restarts), (before.anchor, 0));
    let after = odometer.process(&corridor_scan(2_700_000_000, 5)).unwrap();
    assert_eq!(after.anchor, before.anchor + 1, "a gap of 1.5 s starts a new anchor");
    assert!(!odometer.has_motion_model(), "the velocity from before the gap is dropped");
    assert!(after.keyframe && odometer.keyframes() == 1, "the map starts afresh");
    assert!((after.pose.translation.vector - bridged.pose.translation.vector).norm() < 1e-9, "where it was");
    assert_eq!(odometer.counts().gap_restarts, 1);
}

#[test]
fn the_odometer_follows_the_simulated_vehicle_in_a_lane() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("rec");
    let o = Command::new(env!("CARGO_BIN_EXE_orchard-nav"))
        .args(["simulate", "--duration", "8", "--out"])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let odometry = |input: &[&str], out: &std::path::Path, extra: &[&str]| -> String {
        let o = Command::new(env!("CARGO_BIN_EXE_orchard-nav"))
            .arg("odometry")
            .args(input)
            .arg("--out")
            .arg(out)
            .args(["--ground", "split"])
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let poses = tmp.path().join("poses.tum");
    let scans = tmp.path().join("scans");
    let pcap = rec.join("lidar.pcap");
    let summary = odometry(&["--pcap", pcap.to_str().unwrap()], &poses, &["--scans-out", scans.to_str().unwrap()]);
    assert!(summary.contains("(0 without a pose, 0 on the prediction alone)"), "{summary}");
    let truth = tum::parse(&std::fs::read_to_string(rec.join("truth_lidar.tum")).unwrap(), "truth").unwrap();
    let est = tum::parse(&std::fs::read_to_string(&poses).unwrap(), "est").unwrap();
    assert!(est.len() >= 75, "{summary}");
    let f = trajectory::compare(&truth, &est, 1.0).unwrap();
    println!("{f:?}");
    assert!(f.distance_m > 2.0, "{f:?}");
    assert!(f.ape_m.max_abs < 0.05 && f.final_error_m < 0.05, "{f:?}");

    // the same scans as PLY files named by their time: the folder input (no per-point times)
    let poses_dir = tmp.path().join("poses_dir.tum");
    odometry(&["--scans-dir", scans.to_str().unwrap()], &poses_dir, &[]);
    let est2 = tum::parse(&std::fs::read_to_string(&poses_dir).unwrap(), "est").unwrap();
    assert_eq!(est2.len(), est.len());
    assert!((est2[0].t_s - est[0].t_s).abs() < 1e-5, "stamped from the file names");
    let f2 = trajectory::compare(&truth, &est2, 1.0).unwrap();
    assert!(f2.final_error_m < 0.08, "{f2:?}");
}

#[test]
fn the_odometer_thread_takes_scans_and_resets_and_reports_latency() {
    use orchard_nav::odometry::worker::{OdometerOutput, OdometerWorker};
    use std::time::Duration;
    let mut w = OdometerWorker::spawn(corridor_odometer(), 8).unwrap();
    let pose_of = |o: OdometerOutput| match o {
        OdometerOutput::Pose { pose, .. } => *pose,
        OdometerOutput::Failed { error, .. } => panic!("{error}"),
    };
    w.submit(corridor_scan(100_000_000, 1));
    let first = pose_of(w.results().recv_timeout(Duration::from_secs(30)).unwrap());
    assert!(first.keyframe);
    let anchor = Isometry3::translation(3.0, 4.0, 0.0);
    assert!(w.reset(anchor));
    w.submit(corridor_scan(200_000_000, 2));
    let second = pose_of(w.results().recv_timeout(Duration::from_secs(30)).unwrap());
    assert!(second.keyframe && (second.pose.translation.vector - anchor.translation.vector).norm() < 1e-12);
    let s = w.stop();
    assert_eq!((s.submitted, s.processed), (2, 2));
    assert!(s.max_latency_us > 0);
}
