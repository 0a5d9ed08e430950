//! GICP on the real HDL-32 pair of `fixtures/hdl32-small-gicp` (69,088 / 69,792 points; 0.25 m voxel
//! grid, 20 neighbours, 1 m correspondences): voxel grid, KD-tree build and queries, covariances,
//! and one registration ("align" on preprocessed clouds, "full" with the preprocessing of both) at
//! 1 and 2 threads; and on the simulated paper orchard (scans of the RS-LiDAR-16 twin in a lane,
//! decoded by the vehicle's decoder): one scan-to-scan registration and one whole odometer step
//! (deskew, ground split, row perception, two registrations against the local map), at 1 and 2
//! threads, and the row perception of one of those scans alone (`orchard_rows_perceive`). The
//! 2-thread cases run on a `ThreadPool` created once, outside the timed loop, as its owners (the
//! odometer, the `align` command) do. `cargo bench --bench gicp`. The side-by-side comparison with
//! small_gicp is `tools/compare_gicp.sh`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Isometry3;
use orchard_nav::lidar::LidarConfig;
use orchard_nav::lidar::pipeline::{Datagram, ScanPipeline};
use orchard_nav::msg::Scan;
use orchard_nav::odometry::covariance::estimate_covariances_with;
use orchard_nav::odometry::files::read_cloud;
use orchard_nav::odometry::ground::{GroundParams, segment_ground};
use orchard_nav::odometry::kdtree::KdTree;
use orchard_nav::odometry::odometer::{Odometer, OdometerParams};
use orchard_nav::odometry::rows::{RowParams, RowScratch, perceive};
use orchard_nav::odometry::voxel::{voxel_downsample, voxel_downsample_with};
use orchard_nav::odometry::{GicpParams, Parallel, PreprocessParams, PreprocessedCloud, ThreadPool, align_with};
use orchard_nav::sim::lidar::LidarTwin;
use orchard_nav::sim::scenario::Scenario;
use orchard_nav::sim::vehicle::Pose3;
use orchard_nav::sim::world::World;
use orchard_nav::time::Stamp;
use std::hint::black_box;
use std::path::Path;
use std::sync::Arc;

fn load(name: &str) -> Vec<[f64; 3]> {
    read_cloud(&Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/hdl32-small-gicp").join(name)).unwrap()
}

fn benches(c: &mut Criterion) {
    let target = Arc::new(load("target.ply"));
    let source = Arc::new(load("source.ply"));
    let pool2 = ThreadPool::new(2).unwrap();
    c.bench_function("voxel", |b| b.iter(|| voxel_downsample(black_box(&target), 0.25).unwrap()));
    c.bench_function("voxel_t2", |b| {
        b.iter(|| voxel_downsample_with(black_box(&target), 0.25, Parallel::Pool(&pool2)).unwrap())
    });
    let down = voxel_downsample(&target, 0.25).unwrap();
    c.bench_function("kdtree_build", |b| b.iter(|| KdTree::build(black_box(&down))));
    c.bench_function("kdtree_build_t2", |b| b.iter(|| KdTree::build_with(black_box(&down), Parallel::Pool(&pool2))));
    let tree = KdTree::build(&down);
    let queries: Vec<[f32; 3]> = down.iter().map(|p| [p[0] as f32 + 0.05, p[1] as f32, p[2] as f32]).collect();
    c.bench_function("kdtree_knn20_all", |b| {
        let mut out = Vec::new();
        b.iter(|| {
            for q in &queries {
                tree.knn(q, 20, f32::INFINITY, &mut out);
                black_box(&out);
            }
        })
    });
    c.bench_function("kdtree_nearest_all", |b| {
        b.iter(|| {
            for q in &queries {
                black_box(tree.nearest_within(q, 1.0));
            }
        })
    });
    for threads in [1, 2] {
        let pool = ThreadPool::new(threads).unwrap();
        let par = Parallel::Pool(&pool);
        let pre = PreprocessParams { voxel_m: 0.25, neighbors: 20, threads };
        let params = GicpParams { threads, ..GicpParams::default() };
        let tp = PreprocessedCloud::from_raw_with(&target, &pre, par).unwrap();
        let sp = PreprocessedCloud::from_raw_with(&source, &pre, par).unwrap();
        let (points, tree) = (Arc::new(tp.points().to_vec()), Arc::new(tp.tree().clone()));
        c.bench_function(&format!("covariance_t{threads}"), |b| {
            b.iter(|| estimate_covariances_with(&points, &tree, 20, par))
        });
        c.bench_function(&format!("preprocess_t{threads}"), |b| {
            b.iter(|| PreprocessedCloud::from_raw_with(black_box(&target), &pre, par).unwrap())
        });
        c.bench_function(&format!("align_t{threads}"), |b| {
            b.iter(|| align_with(&tp, &sp, &Isometry3::identity(), &params, par).unwrap())
        });
        c.bench_function(&format!("full_t{threads}"), |b| {
            b.iter(|| {
                let tp = PreprocessedCloud::from_raw_with(&target, &pre, par).unwrap();
                let sp = PreprocessedCloud::from_raw_with(&source, &pre, par).unwrap();
                align_with(&tp, &sp, &Isometry3::identity(), &params, par).unwrap()
            })
        });
    }
}

/// Scans of the RS-LiDAR-16 twin in lane 1 of the default orchard, the vehicle moving 3 cm a scan.
fn orchard_scans(n: usize) -> Vec<Scan> {
    let scenario = Scenario::default();
    let world = World::build(&scenario).unwrap();
    let lane = world.lanes_y_m[1];
    let mut twin = LidarTwin::new(&scenario, &world, 3, Stamp::ZERO).unwrap();
    let z = world.ground.height_at(40.0, lane);
    let pose_at = |t: Stamp| Pose3 {
        stamp: t,
        position: nalgebra::Vector3::new(40.0 + 0.3 * t.as_secs_f64(), lane, z),
        roll_rad: 0.0,
        pitch_rad: 0.0,
        yaw_rad: 0.0,
    };
    let mut packets = Vec::new();
    twin.run_until(Stamp(((n as u64) + 2) * 100_000_000), &pose_at, &mut |p| packets.push(p)).unwrap();
    let mut pipeline = ScanPipeline::new(&LidarConfig::default(), None).unwrap();
    let mut scans = Vec::new();
    for p in &packets {
        let d = Datagram { stamp: p.stamp, src: None, dst_port: p.dst_port, payload: p.payload.to_vec() };
        if let Some(s) = pipeline.push(&d)
            && s.complete
        {
            scans.push(s);
        }
    }
    scans
}

fn orchard(c: &mut Criterion) {
    let scans = orchard_scans(12);
    let xyz = |s: &Scan| -> Arc<Vec<[f64; 3]>> {
        Arc::new(
            s.points.iter().map(|p| [f64::from(p.xyz_m[0]), f64::from(p.xyz_m[1]), f64::from(p.xyz_m[2])]).collect(),
        )
    };
    let (t_raw, s_raw) = (xyz(&scans[0]), xyz(&scans[1]));
    for threads in [1, 2] {
        let pool = ThreadPool::new(threads).unwrap();
        let par = Parallel::Pool(&pool);
        let pre = PreprocessParams { threads, ..PreprocessParams::default() };
        let params = GicpParams { threads, ..GicpParams::default() };
        let tp = PreprocessedCloud::from_raw_with(&t_raw, &pre, par).unwrap();
        let sp = PreprocessedCloud::from_raw_with(&s_raw, &pre, par).unwrap();
        c.bench_function(&format!("orchard_rs16_align_t{threads}"), |b| {
            b.iter(|| align_with(&tp, &sp, &Isometry3::identity(), &params, par).unwrap())
        });
        c.bench_function(&format!("orchard_rs16_full_t{threads}"), |b| {
            b.iter(|| {
                let tp = PreprocessedCloud::from_raw_with(&t_raw, &pre, par).unwrap();
                let sp = PreprocessedCloud::from_raw_with(&s_raw, &pre, par).unwrap();
                align_with(&tp, &sp, &Isometry3::identity(), &params, par).unwrap()
            })
        });
    }
    // row perception on one scan, as the odometer runs it: the ground split, then the rows
    let points: Vec<[f32; 3]> = scans[0].points.iter().map(|p| p.xyz_m).collect();
    let mut is_ground = Vec::new();
    let plane = segment_ground(&points, &GroundParams::default(), &mut is_ground);
    assert!(perceive(&points, plane.as_ref(), &RowParams::default(), &mut RowScratch::default()).is_some());
    c.bench_function("orchard_rows_perceive", |b| {
        let mut scratch = RowScratch::default();
        b.iter(|| perceive(black_box(&points), plane.as_ref(), &RowParams::default(), &mut scratch))
    });
    // the odometer warmed up on the first ten scans, then one step on the next (the map not rebuilt);
    // a clone shares the original's pool
    for threads in [1, 2] {
        let mut params =
            OdometerParams { keyframe_distance_m: 1e3, keyframe_interval_s: 1e3, ..OdometerParams::default() };
        params.preprocess.threads = threads;
        params.gicp.threads = threads;
        let mut odometer = Odometer::new(params, Isometry3::identity());
        for s in &scans[..10] {
            odometer.process(s).unwrap();
        }
        let next = scans[10].clone();
        c.bench_function(&format!("orchard_odometer_step_split_t{threads}"), |b| {
            b.iter_batched(
                || (odometer.clone(), next.clone()),
                |(mut o, s)| o.process(&s).unwrap(),
                criterion::BatchSize::LargeInput,
            )
        });
    }
}

criterion_group! {
    name = gicp;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(2)).warm_up_time(std::time::Duration::from_millis(500));
    targets = benches, orchard
}
criterion_main!(gicp);
