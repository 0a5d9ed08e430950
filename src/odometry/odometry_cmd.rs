//! `orchard-nav odometry`: the odometer over a recording, poses out as TUM.
//!
//! Input is a LiDAR capture (`--pcap`, decoded and assembled into scans by the vehicle's own
//! decoder, per-point times kept for deskewing) or a folder of scans (`--scans-dir`: PLY, PCD or
//! `x y z` files sorted by name, the format `kiss_icp_run.py` reads; a file named by its time in
//! seconds, such as `12.300.ply`, is stamped with it, others at index / 10 Hz; no per-point times, so
//! no deskew). The TUM poses are the sensor's, in the odometer frame (the first scan's sensor frame),
//! stamped at each scan's last point (a capture's UTC). Progress goes to stderr.

use nalgebra::Isometry3;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::cloud_io::{CloudReadError, read_cloud};
use super::odometer::{GroundHandling, Odometer, OdometerCounts, OdometerParams, OdometryError};
use super::{OdometryConfig, RegistrationError};
use crate::eval::tum::{TumPose, line as tum_line};
use crate::lidar::LidarConfig;
use crate::msg::{OdomPose, Scan, ScanPoint};
use crate::time::Stamp;

/// Arguments of `orchard-nav odometry`.
#[derive(Debug, Clone, clap::Args)]
pub struct OdometryArgs {
    /// LiDAR capture (pcap or pcapng) to run over.
    #[arg(long, conflicts_with = "scans_dir", required_unless_present = "scans_dir")]
    pub pcap: Option<PathBuf>,
    /// Folder of scans (PLY, PCD or x y z text), sorted by name.
    #[arg(long)]
    pub scans_dir: Option<PathBuf>,
    /// Where the TUM poses go.
    #[arg(long)]
    pub out: PathBuf,
    /// What to do with the ground: keep, remove, sparse (one point per metre cell), or split (x, y,
    /// yaw registered without it; z, roll, pitch with it).
    #[arg(long, value_enum)]
    pub ground: Option<GroundArg>,
    /// Threads of covariances and registration. Default: [odometry] threads.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Stop after this many scans.
    #[arg(long)]
    pub max_scans: Option<u64>,
    /// Skip this many scans at the start.
    #[arg(long, default_value_t = 0)]
    pub skip: u64,
    /// Also write each scan run over as a PLY file named by its end time in seconds (the input
    /// `kiss_icp_run.py` reads), into this folder.
    #[arg(long)]
    pub scans_out: Option<PathBuf>,
    /// Also write one JSON line per scan (pose quality, degeneracy, timing) to this file.
    #[arg(long)]
    pub log: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum GroundArg {
    Keep,
    Remove,
    Sparse,
    Split,
}

#[derive(Debug, thiserror::Error)]
pub enum OdometryCmdError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Read(#[from] CloudReadError),
    #[error("{}: {source}", path.display())]
    Capture { path: PathBuf, source: crate::lidar::pcap::CaptureError },
    #[error("{0}")]
    Config(#[from] RegistrationError),
    #[error("{}: no scan to run over", path.display())]
    Empty { path: PathBuf },
}

impl OdometryCmdError {
    /// The CLI's exit status: 3 for bad input, 1 otherwise.
    pub fn exit_status(&self) -> u8 {
        match self {
            OdometryCmdError::Read(_) | OdometryCmdError::Capture { .. } | OdometryCmdError::Empty { .. } => 3,
            _ => 1,
        }
    }
}

/// What a run did.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct OdometryRun {
    pub scans: u64,
    pub poses: u64,
    pub skipped_scans: u64,
    pub counts: OdometerCounts,
    pub median_ms: f64,
    pub max_ms: f64,
    pub path_length_m: f64,
}

/// The odometer's parameters from `[odometry]` and the command line.
pub fn params_from(config: &OdometryConfig, ground: Option<GroundArg>, threads: Option<usize>) -> OdometerParams {
    let mut c = config.clone();
    if let Some(t) = threads {
        c.threads = t;
    }
    let mut p = c.odometer_params();
    if let Some(g) = ground {
        p.ground = match g {
            GroundArg::Keep => GroundHandling::Keep,
            GroundArg::Remove => GroundHandling::Remove,
            GroundArg::Sparse => GroundHandling::Sparse,
            GroundArg::Split => GroundHandling::Split,
        };
    }
    p
}

/// Runs the command.
pub fn run(args: &OdometryArgs, config: &OdometryConfig, lidar: &LidarConfig) -> Result<OdometryRun, OdometryCmdError> {
    let params = params_from(config, args.ground, args.threads);
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| OdometryCmdError::Io { path: path.clone(), source }
    };
    let file = std::fs::File::create(&args.out).map_err(io(&args.out))?;
    let mut out = std::io::BufWriter::new(file);
    let mut log = match &args.log {
        Some(p) => Some(std::io::BufWriter::new(std::fs::File::create(p).map_err(io(p))?)),
        None => None,
    };
    if let Some(dir) = &args.scans_out {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let mut odometer = Odometer::new(params, Isometry3::identity());
    let mut run = OdometryRun::default();
    let mut times_ms = Vec::new();
    let mut last_position = None::<nalgebra::Vector3<f64>>;
    let started = Instant::now();
    let mut write_error = None;
    let mut step = |scan: &Scan| -> bool {
        run.scans += 1;
        if run.scans <= args.skip {
            return true;
        }
        if args.max_scans.is_some_and(|m| run.scans - args.skip > m) {
            return false;
        }
        if let Some(dir) = &args.scans_out {
            let path = dir.join(format!("{:.6}.ply", scan.end.as_secs_f64()));
            let written = std::fs::File::create(&path).and_then(|f| {
                crate::lidar::ply::write_ply(
                    std::io::BufWriter::new(f),
                    scan,
                    crate::lidar::ply::PlyFormat::BinaryFloats,
                )
            });
            if let Err(e) = written {
                write_error.get_or_insert(OdometryCmdError::Io { path, source: e });
                return false;
            }
        }
        let t0 = Instant::now();
        let result = odometer.process(scan);
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        match result {
            Ok(pose) => {
                times_ms.push(ms);
                run.poses += 1;
                let p = pose.pose.translation.vector;
                if let Some(l) = last_position {
                    run.path_length_m += (p - l).norm();
                }
                last_position = Some(p);
                let line = tum_line(&TumPose {
                    t_s: pose.stamp.as_secs_f64(),
                    position_m: p,
                    orientation: pose.pose.rotation,
                });
                if let Err(e) = out.write_all(line.as_bytes()) {
                    write_error.get_or_insert(OdometryCmdError::Io { path: args.out.clone(), source: e });
                    return false;
                }
                if let Some(l) = log.as_mut()
                    && let Err(e) = write_log(l, &pose, ms)
                {
                    let path = args.log.clone().unwrap_or_default();
                    write_error.get_or_insert(OdometryCmdError::Io { path, source: e });
                    return false;
                }
            }
            Err(OdometryError::TooFewPoints { found, needed }) => {
                run.skipped_scans += 1;
                tracing::warn!("scan {}: {found} usable points (needs {needed}), skipped", run.scans);
            }
            Err(OdometryError::Registration(e)) => {
                run.skipped_scans += 1;
                tracing::warn!("scan {}: {e}", run.scans);
            }
        }
        if run.poses.is_multiple_of(200) && run.poses > 0 {
            let p = odometer.pose().translation.vector;
            eprintln!(
                "  {:>6} scans, {:7.1} m travelled, at ({:8.2}, {:8.2}, {:6.2}), {:5.1} ms/scan median, {:.0} s",
                run.poses,
                run.path_length_m,
                p.x,
                p.y,
                p.z,
                median(&mut times_ms.clone()),
                started.elapsed().as_secs_f64()
            );
        }
        true
    };
    if let Some(pcap) = &args.pcap {
        read_capture(pcap, lidar, &mut step)?;
    } else if let Some(dir) = &args.scans_dir {
        read_scans_dir(dir, &mut step)?;
    }
    if let Some(e) = write_error {
        return Err(e);
    }
    out.flush().map_err(io(&args.out))?;
    if let Some(mut l) = log {
        l.flush().map_err(io(args.log.as_deref().unwrap_or(Path::new(""))))?;
    }
    if run.poses == 0 {
        let path = args.pcap.clone().or_else(|| args.scans_dir.clone()).unwrap_or_default();
        return Err(OdometryCmdError::Empty { path });
    }
    run.counts = odometer.counts();
    run.median_ms = median(&mut times_ms);
    run.max_ms = times_ms.iter().copied().fold(0.0, f64::max);
    Ok(run)
}

fn write_log(w: &mut impl Write, pose: &OdomPose, ms: f64) -> std::io::Result<()> {
    let t = pose.pose.translation.vector;
    let v = serde_json::json!({
        "t_s": pose.stamp.as_secs_f64(),
        "xyz_m": [t.x, t.y, t.z],
        "ms": (ms * 1e3).round() / 1e3,
        "quality": pose.quality,
        "fitness": pose.fitness,
        "iterations": pose.iterations,
        "points": pose.points,
        "degenerate": pose.degenerate,
        "conditioning": pose.conditioning,
        "keyframe": pose.keyframe,
        "predicted_only": pose.predicted_only,
    });
    writeln!(w, "{v}")
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

/// Hands each complete scan of a capture to `step` until it returns false.
fn read_capture(path: &Path, lidar: &LidarConfig, step: &mut dyn FnMut(&Scan) -> bool) -> Result<(), OdometryCmdError> {
    let capture = |source| OdometryCmdError::Capture { path: path.to_owned(), source };
    let mut inspector = crate::lidar::inspect::Inspector::new(lidar, None)
        .map_err(|e| capture(crate::lidar::pcap::CaptureError::Format(e)))?;
    for record in crate::lidar::pcap::Packets::open(path).map_err(capture)? {
        let record = record.map_err(capture)?;
        if let Some(scan) = inspector.push_captured(&record)
            && scan.complete
            && !step(&scan)
        {
            return Ok(());
        }
    }
    Ok(())
}

/// Hands each scan file of `dir` (sorted by name) to `step` until it returns false.
fn read_scans_dir(dir: &Path, step: &mut dyn FnMut(&Scan) -> bool) -> Result<(), OdometryCmdError> {
    let io = |source| OdometryCmdError::Io { path: dir.to_owned(), source };
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| ["ply", "pcd", "txt", "xyz"].iter().any(|e| x == *e)))
        .collect();
    files.sort();
    for (i, f) in files.iter().enumerate() {
        let points = read_cloud(f)?;
        let t_s = f.file_stem().and_then(|s| s.to_str()).and_then(|s| s.parse::<f64>().ok()).unwrap_or(i as f64 / 10.0);
        let end = Stamp((t_s.max(0.0) * 1e9).round() as u64);
        let scan = Scan {
            start: end,
            end,
            points: points
                .iter()
                .map(|p| ScanPoint {
                    xyz_m: [p[0] as f32, p[1] as f32, p[2] as f32],
                    intensity: 0,
                    ring: 0,
                    time_offset_ns: 0,
                })
                .collect(),
            complete: true,
            ..Scan::default()
        };
        if !step(&scan) {
            break;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_configured_odometer_keys_reach_the_odometer_and_the_flags_override_them() {
        let c = OdometryConfig {
            keyframe_distance_m: 0.5,
            local_map_keyframes: 20,
            deskew: false,
            ground: GroundHandling::Keep,
            threads: 1,
            ..OdometryConfig::default()
        };
        let p = params_from(&c, None, None);
        assert_eq!((p.keyframe_distance_m, p.local_map_keyframes, p.deskew), (0.5, 20, false));
        assert_eq!(p.ground, GroundHandling::Keep);
        let p = params_from(&c, Some(GroundArg::Remove), Some(2));
        assert_eq!((p.ground, p.gicp.threads, p.preprocess.threads), (GroundHandling::Remove, 2, 2));
    }
}
