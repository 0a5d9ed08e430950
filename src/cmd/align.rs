//! `orchard-nav align TARGET SOURCE`: register two clouds and time it the way the small_gicp peer
//! script (`gicp_pair.py` of the shared peers) does — the median over `--runs` of "full"
//! (preprocess both clouds: voxel grid, KD-tree, covariances; then align) and of "align"
//! (registration alone on the preprocessed clouds) — so that the two print comparable lines.
//! `--json` prints one JSON line with the script's keys and `"peer": "orchard-nav"`.

use clap::Args;
use nalgebra::Isometry3;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use orchard_nav::config::Config;
use orchard_nav::odometry::cloud_io::CloudReadError;
use orchard_nav::odometry::files::read_cloud;
use orchard_nav::odometry::gicp::{Registration, align_with};
use orchard_nav::odometry::{OdometryConfig, Parallel, PreprocessedCloud, RegistrationError, ThreadPool};
use orchard_nav::validate::Invalid;

use super::common::{Command, Paths, load_config, out, outln};
use super::parse::{above, count, threads};
use crate::exit::{Exit, Failure, Status};

/// Register SOURCE onto TARGET with GICP; print T_target_source and median timings.
#[derive(Debug, Clone, Args)]
pub struct AlignArgs {
    /// Target cloud (PLY, PCD or `x y z` text).
    pub target: PathBuf,
    /// Source cloud, registered onto the target.
    pub source: PathBuf,
    /// Voxel-grid leaf size (m). Default: `odometry.voxel_m` of the configuration.
    #[arg(long, value_parser = voxel_m)]
    pub voxel: Option<f64>,
    /// Neighbours of each covariance (3..=100). Default: `odometry.neighbors` of the configuration.
    #[arg(long, value_parser = neighbors)]
    pub neighbors: Option<usize>,
    /// Maximum correspondence distance (m). Default: `odometry.max_correspondence_m` of the configuration.
    #[arg(long, value_parser = correspondence_m)]
    pub max_corr: Option<f64>,
    /// Threads (1..=16). Default: `odometry.threads` of the configuration.
    #[arg(long, value_parser = threads)]
    pub threads: Option<usize>,
    /// Timed runs of each kind (1..=1000); the medians are printed.
    #[arg(long, default_value_t = 7, value_parser = runs)]
    pub runs: usize,
    /// Print one JSON line instead of text.
    #[arg(long)]
    pub json: bool,
}

fn voxel_m(s: &str) -> Result<f64, String> {
    above(s, 0.0, 10.0, "metres")
}

fn correspondence_m(s: &str) -> Result<f64, String> {
    above(s, 0.0, 100.0, "metres")
}

fn neighbors(s: &str) -> Result<usize, String> {
    count(s, 3, 100).map(|v| v as usize)
}

fn runs(s: &str) -> Result<usize, String> {
    count(s, 1, 1000).map(|v| v as usize)
}

#[derive(Debug, thiserror::Error)]
enum AlignError {
    #[error(transparent)]
    Read(#[from] CloudReadError),
    #[error("{file}: {error}")]
    Preprocess { file: String, error: RegistrationError },
    #[error("registration: {0}")]
    Register(RegistrationError),
    #[error("cannot start the threads: {0}")]
    Threads(String),
    #[error("`{}`: found {}, expected {}", .0.key, .0.found, .0.expected)]
    BadArgument(Invalid),
}

/// What `align` measured.
#[derive(Debug, Clone)]
struct AlignReport {
    threads: usize,
    points_target: usize,
    points_source: usize,
    full_ms: f64,
    align_ms: f64,
    registration: Registration,
}

fn median_ms(mut v: Vec<f64>) -> f64 {
    super::common::median(&mut v) * 1e3
}

/// Reads, preprocesses and registers, `runs` times each; `config` after the arguments' overrides.
/// The command owns a pool of `config.threads` threads, started before the first timed run.
fn measure(target: &Path, source: &Path, config: &OdometryConfig, runs: usize) -> Result<AlignReport, AlignError> {
    let raw_target = Arc::new(read_cloud(target)?);
    let raw_source = Arc::new(read_cloud(source)?);
    let pre = config.preprocess_params();
    let params = config.gicp_params();
    let pool = ThreadPool::new(config.threads).map_err(|e| AlignError::Threads(e.to_string()))?;
    let par = Parallel::Pool(&pool);
    let prep = |raw: &Arc<Vec<[f64; 3]>>, file: &Path| {
        PreprocessedCloud::from_raw_with(raw, &pre, par)
            .map_err(|error| AlignError::Preprocess { file: file.display().to_string(), error })
    };
    let align = |tp: &PreprocessedCloud, sp: &PreprocessedCloud| {
        align_with(tp, sp, &Isometry3::identity(), &params, par).map_err(AlignError::Register)
    };
    let runs = runs.max(1);
    let mut full = Vec::with_capacity(runs);
    let mut last = None;
    for _ in 0..runs {
        let t0 = Instant::now();
        let tp = prep(&raw_target, target)?;
        let sp = prep(&raw_source, source)?;
        let r = align(&tp, &sp)?;
        full.push(t0.elapsed().as_secs_f64());
        last = Some((tp, sp, r));
    }
    let Some((tp, sp, mut registration)) = last else {
        return Err(AlignError::Register(RegistrationError::EmptyCloud));
    };
    let mut times = Vec::with_capacity(runs);
    for _ in 0..runs {
        let t0 = Instant::now();
        registration = align(&tp, &sp)?;
        times.push(t0.elapsed().as_secs_f64());
    }
    Ok(AlignReport {
        threads: config.threads,
        points_target: tp.len(),
        points_source: sp.len(),
        full_ms: median_ms(full),
        align_ms: median_ms(times),
        registration,
    })
}

impl Command for AlignArgs {
    fn paths(&self) -> Paths {
        Paths { files: vec![self.target.clone(), self.source.clone()], ..Paths::default() }
    }

    fn run(self, config: Option<&Path>) -> Result<(), Failure> {
        run(&self, &load_config(config)?)
    }
}

fn run(args: &AlignArgs, config: &Config) -> Result<(), Failure> {
    let mut c = config.odometry.clone();
    if let Some(v) = args.voxel {
        c.voxel_m = v;
    }
    if let Some(v) = args.neighbors {
        c.neighbors = v;
    }
    if let Some(v) = args.max_corr {
        c.max_correspondence_m = v;
    }
    if let Some(v) = args.threads {
        c.threads = v;
    }
    let mut invalid = Vec::new();
    c.validate(&mut invalid);
    if let Some(inv) = invalid.into_iter().next() {
        return Err(AlignError::BadArgument(inv)).status(Exit::Usage);
    }
    let report = measure(&args.target, &args.source, &c, args.runs).status(Exit::BadInput)?;
    if args.json {
        outln!("{}", to_json(&report));
    } else {
        out!("{}", to_text(&report));
    }
    Ok(())
}

fn matrix_rows(t: &Isometry3<f64>) -> Vec<Vec<f64>> {
    let m = t.to_homogeneous();
    (0..4).map(|i| (0..4).map(|j| m[(i, j)]).collect()).collect()
}

/// One JSON line with gicp_pair.py's keys, in its order (serde_json's map would sort them).
fn to_json(r: &AlignReport) -> String {
    let round3 = |v: f64| (v * 1e3).round() / 1e3;
    let rows = serde_json::to_string(&matrix_rows(&r.registration.t_target_source)).unwrap_or_default();
    format!(
        "{{\"peer\": \"orchard-nav\", \"threads\": {}, \"points_target\": {}, \"points_source\": {}, \
         \"full_ms\": {}, \"align_ms\": {}, \"iterations\": {}, \"converged\": {}, \"T_target_source\": {}}}",
        r.threads,
        r.points_target,
        r.points_source,
        round3(r.full_ms),
        round3(r.align_ms),
        r.registration.iterations,
        r.registration.converged,
        rows
    )
}

fn to_text(r: &AlignReport) -> String {
    let reg = &r.registration;
    let mut s = String::from("T_target_source:\n");
    for row in matrix_rows(&reg.t_target_source) {
        s += &format!("  {:12.8} {:12.8} {:12.8} {:12.8}\n", row[0], row[1], row[2], row[3]);
    }
    s += &format!(
        "iterations: {} ({})\ninliers: {} of {} source points, fitness (mean squared Mahalanobis) {:.6}\n\
         points: target {}, source {} (after the voxel grid)\nthreads: {}\n\
         full (preprocess both + align), median: {:.3} ms\nalign (registration alone), median: {:.3} ms\n",
        reg.iterations,
        if reg.converged { "converged" } else { "not converged" },
        reg.inliers,
        r.points_source,
        reg.fitness,
        r.points_target,
        r.points_source,
        r.threads,
        r.full_ms,
        r.align_ms
    );
    s
}
