//! GICP on the real HDL-32 pair of `fixtures/hdl32-small-gicp` (69,088 / 69,792 points; 0.25 m voxel
//! grid, 20 neighbours, 1 m correspondences): voxel grid, KD-tree build and queries, covariances,
//! and one registration ("align" on preprocessed clouds, "full" with the preprocessing of both) at
//! 1 and 2 threads. `cargo bench --bench gicp`. The side-by-side comparison with small_gicp is
//! `tools/compare_gicp.sh`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Isometry3;
use orchard_nav::odometry::cloud_io::read_cloud;
use orchard_nav::odometry::covariance::estimate_covariances;
use orchard_nav::odometry::kdtree::KdTree;
use orchard_nav::odometry::voxel::voxel_downsample;
use orchard_nav::odometry::{GicpParams, PreprocessParams, PreprocessedCloud, align};
use std::hint::black_box;
use std::path::Path;

fn load(name: &str) -> Vec<[f64; 3]> {
    read_cloud(&Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/hdl32-small-gicp").join(name)).unwrap()
}

fn benches(c: &mut Criterion) {
    let target = load("target.ply");
    let source = load("source.ply");
    c.bench_function("voxel", |b| b.iter(|| voxel_downsample(black_box(&target), 0.25).unwrap()));
    let down = voxel_downsample(&target, 0.25).unwrap();
    c.bench_function("kdtree_build", |b| b.iter(|| KdTree::build(black_box(&down))));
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
        let pre = PreprocessParams { voxel_m: 0.25, neighbors: 20, threads };
        let params = GicpParams { threads, ..GicpParams::default() };
        let tp = PreprocessedCloud::from_raw(&target, &pre).unwrap();
        let sp = PreprocessedCloud::from_raw(&source, &pre).unwrap();
        c.bench_function(&format!("covariance_t{threads}"), |b| {
            let mut out = Vec::new();
            b.iter(|| estimate_covariances(tp.points(), tp.tree(), 20, threads, &mut out))
        });
        c.bench_function(&format!("preprocess_t{threads}"), |b| {
            b.iter(|| PreprocessedCloud::from_raw(black_box(&target), &pre).unwrap())
        });
        c.bench_function(&format!("align_t{threads}"), |b| {
            b.iter(|| align(&tp, &sp, &Isometry3::identity(), &params).unwrap())
        });
        c.bench_function(&format!("full_t{threads}"), |b| {
            b.iter(|| {
                let tp = PreprocessedCloud::from_raw(&target, &pre).unwrap();
                let sp = PreprocessedCloud::from_raw(&source, &pre).unwrap();
                align(&tp, &sp, &Isometry3::identity(), &params).unwrap()
            })
        });
    }
}

criterion_group! {
    name = gicp;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(2)).warm_up_time(std::time::Duration::from_millis(500));
    targets = benches
}
criterion_main!(gicp);
