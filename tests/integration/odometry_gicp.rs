//! GICP registration: known transforms recovered from a synthetic orchard scene, the real HDL-32 pair
//! against small_gicp's answer, and typed errors for clouds that cannot be registered.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use nalgebra::{Isometry3, Matrix4, Translation3, UnitQuaternion, Vector3};
use orchard_nav::odometry::files::read_cloud;
use orchard_nav::odometry::{GicpParams, PreprocessParams, PreprocessedCloud, RegistrationError, RobustKernel, align};
use rand::{RngExt, SeedableRng};
use std::path::{Path, PathBuf};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/hdl32-small-gicp").join(name)
}

/// Rotation (degrees) and translation (m) between two transforms.
fn difference(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let d = a.inverse() * b;
    (d.rotation.angle().to_degrees(), (a.translation.vector - b.translation.vector).norm())
}

/// An orchard row scene without noise: ground, two rows of trunks (cylinders), a shed wall and a
/// sloped bank — surfaces that pin down all six degrees of freedom.
fn orchard_scene() -> Vec<[f64; 3]> {
    let mut pts = Vec::new();
    let step = 0.15;
    for i in 0..134 {
        for j in 0..60 {
            let (x, y) = (-10.0 + i as f64 * step, -4.5 + j as f64 * step);
            pts.push([x, y, 0.02 * x + 0.01 * y]); // gently tilted ground
        }
    }
    for row in [-2.0, 2.0] {
        for t in 0..7 {
            let (cx, cy, r) = (-9.0 + 3.0 * t as f64, row, 0.12 + 0.01 * t as f64);
            for k in 0..24 {
                let a = k as f64 * std::f64::consts::TAU / 24.0;
                for h in 0..15 {
                    pts.push([cx + r * a.cos(), cy + r * a.sin(), 0.1 + h as f64 * 0.12]);
                }
            }
        }
    }
    for i in 0..60 {
        for h in 0..20 {
            pts.push([11.0, -4.5 + i as f64 * 0.15, h as f64 * 0.15]); // wall facing -x
            pts.push([-10.0 + i as f64 * 0.2, 5.0 + h as f64 * 0.05, 0.5 + h as f64 * 0.1]); // bank
        }
    }
    pts
}

fn random_transform(rng: &mut impl rand::Rng) -> Isometry3<f64> {
    let axis = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
    let angle = rng.random_range(0.5f64..6.0).to_radians();
    let rotation = UnitQuaternion::from_scaled_axis(axis.normalize() * angle);
    let t = Vector3::new(rng.random_range(-0.4..0.4), rng.random_range(-0.4..0.4), rng.random_range(-0.1..0.1));
    Isometry3::from_parts(Translation3::from(t), rotation)
}

/// `scene`'s points in the frame of a sensor at `t_scene_sensor`.
fn seen_from(scene: &[[f64; 3]], t_scene_sensor: &Isometry3<f64>) -> Vec<[f64; 3]> {
    let inv = t_scene_sensor.inverse();
    scene
        .iter()
        .map(|p| {
            let q = inv * nalgebra::Point3::new(p[0], p[1], p[2]);
            [q.x, q.y, q.z]
        })
        .collect()
}

#[test]
fn random_known_transforms_are_recovered_from_a_structured_scene() {
    let scene = orchard_scene();
    let target = PreprocessedCloud::from_points(scene.clone(), 20, 2).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    for trial in 0..8 {
        let t_target_source = random_transform(&mut rng);
        let source = PreprocessedCloud::from_points(seen_from(&scene, &t_target_source), 20, 1).unwrap();
        let params = GicpParams {
            rotation_eps_rad: 0.001f64.to_radians(),
            translation_eps_m: 1e-5,
            max_iterations: 50,
            threads: 1 + trial % 2,
            ..GicpParams::default()
        };
        let r = align(&target, &source, &Isometry3::identity(), &params).unwrap();
        let (rot_deg, trans_m) = difference(&r.t_target_source, &t_target_source);
        assert!(r.converged, "trial {trial}: {r:?}");
        assert!(rot_deg < 0.01 && trans_m < 1e-3, "trial {trial}: off by {rot_deg}° {trans_m} m");
        assert_eq!(r.inliers, source.len(), "trial {trial}");
        assert!(r.fitness < 1e-6, "trial {trial}: fitness {}", r.fitness);
    }
}

#[test]
fn robust_kernels_recover_the_transform_too() {
    let scene = orchard_scene();
    let target = PreprocessedCloud::from_points(scene.clone(), 20, 1).unwrap();
    let t =
        Isometry3::from_parts(Translation3::new(0.2, -0.1, 0.03), UnitQuaternion::from_euler_angles(0.01, -0.02, 0.05));
    let source = PreprocessedCloud::from_points(seen_from(&scene, &t), 20, 1).unwrap();
    for kernel in [RobustKernel::Huber { width: 0.5 }, RobustKernel::Cauchy { width: 0.5 }] {
        let params = GicpParams {
            kernel,
            rotation_eps_rad: 1e-5,
            translation_eps_m: 1e-5,
            max_iterations: 60,
            ..GicpParams::default()
        };
        let r = align(&target, &source, &Isometry3::identity(), &params).unwrap();
        let (rot_deg, trans_m) = difference(&r.t_target_source, &t);
        assert!(rot_deg < 0.01 && trans_m < 1e-3, "{kernel:?}: off by {rot_deg}° {trans_m} m");
    }
}

fn small_gicp_answer() -> Isometry3<f64> {
    let text = std::fs::read_to_string(fixture("small_gicp_result.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let rows = v["T_target_source"].as_array().unwrap();
    let m = Matrix4::from_fn(|i, j| rows[i][j].as_f64().unwrap());
    isometry(&m)
}

fn isometry(m: &Matrix4<f64>) -> Isometry3<f64> {
    let r = nalgebra::Rotation3::from_matrix(&m.fixed_view::<3, 3>(0, 0).into_owned());
    Isometry3::from_parts(Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]), UnitQuaternion::from_rotation_matrix(&r))
}

#[test]
fn the_real_hdl32_pair_converges_to_small_gicps_answer_at_one_and_two_threads() {
    let target = read_cloud(&fixture("target.ply")).unwrap();
    let source = read_cloud(&fixture("source.ply")).unwrap();
    assert_eq!((target.len(), source.len()), (69_088, 69_792));
    let expected = small_gicp_answer();
    let text = std::fs::read_to_string(fixture("T_target_source.txt")).unwrap();
    let nums: Vec<f64> = text.split_whitespace().map(|w| w.parse().unwrap()).collect();
    let upstream = isometry(&Matrix4::from_row_slice(&nums));
    let mut results = Vec::new();
    for threads in [1, 2] {
        let pre = PreprocessParams { voxel_m: 0.25, neighbors: 20, threads };
        let tp = PreprocessedCloud::from_raw(&target, &pre).unwrap();
        let sp = PreprocessedCloud::from_raw(&source, &pre).unwrap();
        assert_eq!((tp.len(), sp.len()), (6147, 6167), "the exact voxel counts");
        let r = align(&tp, &sp, &Isometry3::identity(), &GicpParams { threads, ..GicpParams::default() }).unwrap();
        assert!(r.converged && r.iterations <= 10, "{r:?}");
        let (rot_deg, trans_m) = difference(&r.t_target_source, &expected);
        eprintln!(
            "threads {threads}: {} iterations, {rot_deg:.5}° {:.3} mm from small_gicp",
            r.iterations,
            trans_m * 1e3
        );
        assert!(rot_deg < 0.02 && trans_m < 2e-3, "threads {threads}: {rot_deg}° {trans_m} m from small_gicp");
        // the upstream "ground-truth-ish" transform is 0.68° and 9 mm off small_gicp's answer and ours alike
        let (rot_deg, trans_m) = difference(&r.t_target_source, &upstream);
        eprintln!("threads {threads}: {rot_deg:.4}° {:.2} mm from T_target_source.txt", trans_m * 1e3);
        assert!(rot_deg < 1.0 && trans_m < 0.015, "{rot_deg}° {trans_m} m from T_target_source.txt");
        results.push(r.t_target_source);
    }
    let (rot_deg, trans_m) = difference(&results[0], &results[1]);
    assert!(rot_deg < 1e-6 && trans_m < 1e-9, "threads change the answer: {rot_deg}° {trans_m} m");
}

#[test]
fn a_small_source_on_many_threads_is_registered() {
    // 21 source points over 16 threads make 11 chunks of 2: the thread team must match the chunks
    let scene = orchard_scene();
    let target = PreprocessedCloud::from_points(scene.clone(), 20, 1).unwrap();
    let few: Vec<[f64; 3]> = scene.iter().step_by(scene.len() / 21).take(21).copied().collect();
    let source = PreprocessedCloud::from_points(few, 20, 16).unwrap();
    for threads in [1, 3, 16] {
        let r =
            align(&target, &source, &Isometry3::identity(), &GicpParams { threads, ..GicpParams::default() }).unwrap();
        let (rot_deg, trans_m) = difference(&r.t_target_source, &Isometry3::identity());
        assert!(rot_deg < 0.01 && trans_m < 1e-3, "threads {threads}: {rot_deg}° {trans_m} m");
    }
}

#[test]
fn empty_small_and_non_finite_clouds_are_typed_errors() {
    let pre = PreprocessParams::default();
    assert_eq!(PreprocessedCloud::from_raw(&[], &pre).unwrap_err(), RegistrationError::EmptyCloud);
    let few: Vec<[f64; 3]> = (0..5).map(|i| [i as f64, 0.0, 0.0]).collect();
    assert_eq!(
        PreprocessedCloud::from_raw(&few, &pre).unwrap_err(),
        RegistrationError::TooFewPoints { found: 5, needed: pre.neighbors }
    );
    let mut bad = orchard_scene();
    bad[17][2] = f64::NAN;
    assert_eq!(PreprocessedCloud::from_raw(&bad, &pre).unwrap_err(), RegistrationError::NonFinitePoint { index: 17 });
    assert_eq!(
        PreprocessedCloud::from_points(bad, 20, 1).unwrap_err(),
        RegistrationError::NonFinitePoint { index: 17 }
    );
    // clouds 100 m apart share no correspondence
    let scene = orchard_scene();
    let far: Vec<[f64; 3]> = scene.iter().map(|p| [p[0] + 100.0, p[1], p[2]]).collect();
    let a = PreprocessedCloud::from_points(scene, 20, 1).unwrap();
    let b = PreprocessedCloud::from_points(far, 20, 1).unwrap();
    assert_eq!(
        align(&a, &b, &Isometry3::identity(), &GicpParams::default()).unwrap_err(),
        RegistrationError::NoCorrespondences { iteration: 0 }
    );
}

#[test]
fn the_align_command_prints_one_json_line_with_the_peer_scripts_keys() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_orchard-nav"))
        .args(["align", "--runs", "1", "--json", "--threads", "2"])
        .arg(fixture("target.ply"))
        .arg(fixture("source.ply"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.lines().count(), 1);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let keys = [
        "peer",
        "threads",
        "points_target",
        "points_source",
        "full_ms",
        "align_ms",
        "iterations",
        "converged",
        "T_target_source",
    ];
    let at: Vec<usize> = keys.iter().map(|k| text.find(&format!("\"{k}\"")).unwrap()).collect();
    assert!(at.windows(2).all(|w| w[0] < w[1]), "keys out of the script's order: {text}");
    assert_eq!(v.as_object().unwrap().len(), keys.len());
    assert_eq!(v["peer"], "orchard-nav");
    assert_eq!(v["threads"], 2);
    assert_eq!(v["points_target"], 6147);
    assert_eq!(v["T_target_source"][3], serde_json::json!([0.0, 0.0, 0.0, 1.0]));

    let out = std::process::Command::new(env!("CARGO_BIN_EXE_orchard-nav"))
        .args(["align", "--voxel=-1", "a.ply", "b.ply"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("--voxel") && stderr.contains("found -1"), "{stderr}");
}
