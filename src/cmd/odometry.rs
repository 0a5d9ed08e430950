//! `orchard-nav odometry`: the odometer over a recording, poses out as TUM.
//!
//! Input is a LiDAR capture (`--pcap`, decoded and assembled into scans by the vehicle's own
//! pipeline, per-point times kept for deskewing) or a folder of scans (`--scans-dir`: PLY, PCD or
//! `x y z` files sorted by name, the format `kiss_icp_run.py` reads; a file named by its time in
//! seconds, such as `12.300.ply`, is stamped with it, others at index / 10 Hz; no per-point times, so
//! no deskew). The TUM poses are the sensor's, in the odometer frame (the first scan's sensor frame),
//! at each scan's last point in UTC seconds (time base + stamp; a capture inside a recording folder
//! is read on the recording's time base, so they line up with its `truth_lidar.tum`). Progress goes
//! to stderr; at the end, the stream's counts (packets lost, reordered, duplicated) and the scans
//! that gave no pose.
//!
//! Outputs are checked against the inputs before anything is opened, and written beside their place
//! and renamed into it when complete. A capture cut short gives the poses of the scans before the
//! cut, says where it was cut, and exits 3; so does a run where most scans gave no registered pose.

use clap::Args;
use nalgebra::Isometry3;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use orchard_nav::config::Config;
use orchard_nav::eval::tum::{TumPose, line as tum_line};
use orchard_nav::lidar::LidarConfig;
use orchard_nav::lidar::pcap::{CaptureError, Packets};
use orchard_nav::lidar::pipeline::{DatagramSource, PcapSource, ScanPipeline, SourceItem, damaged_records};
use orchard_nav::lidar::scan::ScanCounts;
use orchard_nav::msg::{OdomPose, Scan, ScanPoint};
use orchard_nav::odometry::cloud_io::CloudReadError;
use orchard_nav::odometry::files::read_cloud;
use orchard_nav::odometry::odometer::{GroundHandling, Odometer, OdometerCounts, OdometerParams, OdometryError};
use orchard_nav::odometry::{OdometryConfig, RegistrationError};
use orchard_nav::record::Recording;
use orchard_nav::record::atomic::{AtomicFile, OutputError};
use orchard_nav::time::{Stamp, TimeBase};

use super::common::{Command, Paths, load_config, median, outln, some};
use super::parse::{count, threads};
use crate::exit::{Exit, Failure, Status};

/// Run the LiDAR odometer over a recording (a capture, or a folder of scans) and write the
/// sensor's poses as TUM (evo reads them); progress on stderr, a summary on stdout.
#[derive(Debug, Clone, Args)]
pub struct OdometryArgs {
    /// LiDAR capture (pcap or pcapng) to run over (`-`: standard input).
    #[arg(long, conflicts_with = "scans_dir", required_unless_present = "scans_dir")]
    pub pcap: Option<PathBuf>,
    /// Folder of scans (PLY, PCD or x y z text), sorted by name.
    #[arg(long)]
    pub scans_dir: Option<PathBuf>,
    /// Where the TUM poses go.
    #[arg(long)]
    pub out: PathBuf,
    /// What to do with the ground: keep, remove, sparse (one point per metre cell), or split (x, y,
    /// yaw registered without it; then z, roll, pitch from the ground alone). Default: [odometry]
    /// ground.
    #[arg(long, value_parser = parse_ground, value_name = "keep|remove|sparse|split")]
    pub ground: Option<GroundHandling>,
    /// Threads of covariances and registration (1..=16). Default: [odometry] threads.
    #[arg(long, value_parser = threads)]
    pub threads: Option<usize>,
    /// Stop after this many scans (at least 1).
    #[arg(long, value_parser = scans)]
    pub max_scans: Option<u64>,
    /// Skip this many scans at the start.
    #[arg(long, default_value_t = 0)]
    pub skip: u64,
    /// Also write each scan run over as a PLY file named by its end time in seconds (the input
    /// `kiss_icp_run.py` reads), into this folder.
    #[arg(long)]
    pub scans_out: Option<PathBuf>,
    /// Also write one JSON line per scan (pose quality, degeneracy, the step's wall-clock and CPU time) to this file.
    #[arg(long)]
    pub log: Option<PathBuf>,
}

fn scans(s: &str) -> Result<u64, String> {
    count(s, 1, u64::MAX)
}

fn parse_ground(s: &str) -> Result<GroundHandling, String> {
    s.parse()
}

#[derive(Debug, thiserror::Error)]
enum OdometryCmdError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error(transparent)]
    Read(#[from] CloudReadError),
    #[error("{}: {source}", path.display())]
    Capture { path: PathBuf, source: CaptureError },
    #[error("{0}")]
    Config(#[from] RegistrationError),
    #[error("{}: no scan to run over", path.display())]
    Empty { path: PathBuf },
}

impl OdometryCmdError {
    fn exit(&self) -> Exit {
        match self {
            OdometryCmdError::Read(_) | OdometryCmdError::Capture { .. } | OdometryCmdError::Empty { .. } => {
                Exit::BadInput
            }
            _ => Exit::Failed,
        }
    }
}

/// What a run did.
#[derive(Debug, Clone, PartialEq, Default)]
struct OdometryRun {
    /// Scans read, the first `--skip` of them included.
    scans: u64,
    /// Scans run over (after `--skip`, up to `--max-scans`).
    run_over: u64,
    poses: u64,
    /// Scans the odometer gave no pose for (too few points, a registration error).
    no_pose: u64,
    counts: OdometerCounts,
    median_ms: f64,
    max_ms: f64,
    /// The step's CPU time on its thread (one thread: all of its work), median: what preemption by
    /// the machine's other processes does not move, as it moves the wall-clock time (a virtual
    /// machine's stolen cycles and shared caches still move it).
    median_cpu_ms: f64,
    path_length_m: f64,
    /// The capture's packet counts, for a capture.
    stream: Option<ScanCounts>,
    /// Why reading stopped before the end of the input.
    cut: Option<String>,
}

/// The odometer's parameters from `[odometry]` and the command line.
fn params_from(config: &OdometryConfig, args: &OdometryArgs) -> OdometerParams {
    let mut c = config.clone();
    if let Some(t) = args.threads {
        c.threads = t;
    }
    if let Some(g) = args.ground {
        c.ground = g;
    }
    c.odometer_params()
}

impl Command for OdometryArgs {
    fn paths(&self) -> Paths {
        Paths {
            files: some(&[&self.pcap]),
            folders: some(&[&self.scans_dir]),
            outputs: std::iter::once(self.out.clone()).chain(some(&[&self.log, &self.scans_out])).collect(),
            ..Paths::default()
        }
    }

    fn run(self, config: Option<&Path>) -> Result<(), Failure> {
        run(&self, &load_config(config)?)
    }
}

fn run(args: &OdometryArgs, config: &Config) -> Result<(), Failure> {
    let run =
        odometry(args, &config.odometry, &config.lidar).map_err(|e| Failure { status: e.exit(), error: e.into() })?;
    let skipped = if args.skip > 0 { format!(" after skipping {}", args.skip.min(run.scans)) } else { String::new() };
    outln!(
        "odometry: {} poses from {} scans{skipped} ({} without a pose, {} on the prediction alone), {:.1} m travelled; {} keyframes, {} degenerate; {:.1} ms/scan median ({:.1} ms of CPU), {:.1} max; poses in {}",
        run.poses,
        run.run_over,
        run.no_pose,
        run.counts.failed,
        run.path_length_m,
        run.counts.keyframes,
        run.counts.degenerate,
        run.median_ms,
        run.median_cpu_ms,
        run.max_ms,
        args.out.display()
    );
    if let Some(c) = &run.stream {
        outln!(
            "capture: {} packets, {} lost, {} reordered, {} duplicate, {} late and dropped, {} stream breaks; {} scans ({} incomplete)",
            c.packets,
            c.lost_packets,
            c.reordered_packets,
            c.duplicate_packets,
            c.late_packets_dropped,
            c.stream_breaks,
            c.scans,
            c.incomplete_scans
        );
    }
    if let Some(cut) = &run.cut {
        return Err(anyhow::anyhow!("{cut}: the poses of the scans read are written")).status(Exit::BadInput);
    }
    // a run where most scans gave no pose, or only the motion model's prediction, is no trajectory
    let bad = run.no_pose + run.counts.failed;
    if run.run_over > 0 && 2 * bad > run.run_over {
        return Err(anyhow::anyhow!(
            "{bad} of {} scans gave no registered pose: not a recording the odometer can follow",
            run.run_over
        ))
        .status(Exit::BadInput);
    }
    Ok(())
}

fn odometry(
    args: &OdometryArgs,
    config: &OdometryConfig,
    lidar: &LidarConfig,
) -> Result<OdometryRun, OdometryCmdError> {
    let params = params_from(config, args);
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| OdometryCmdError::Io { path: path.clone(), source }
    };
    // that the scans' folder is one and no output is an input: checked with every command's paths
    // (`Command::paths`) before this runs
    let input = args.pcap.as_deref().or(args.scans_dir.as_deref()).unwrap_or(Path::new(""));
    let mut out = AtomicFile::create(&args.out)?;
    let mut log = match &args.log {
        Some(p) => Some(AtomicFile::create(p)?),
        None => None,
    };
    if let Some(dir) = &args.scans_out {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let mut odometer = Odometer::new(params, Isometry3::identity());
    let mut run = OdometryRun::default();
    let mut times_ms = Vec::new();
    let mut cpu_ms = Vec::new();
    let mut last_position = None::<nalgebra::Vector3<f64>>;
    let started = Instant::now();
    let mut write_error = None;
    let mut step = |scan: &Scan, base: TimeBase| -> bool {
        run.scans += 1;
        if run.scans <= args.skip {
            return true;
        }
        if args.max_scans.is_some_and(|m| run.scans - args.skip > m) {
            return false;
        }
        run.run_over += 1;
        if let Some(dir) = &args.scans_out {
            let path = dir.join(format!("{:.6}.ply", base.unix_s(scan.end)));
            let written = AtomicFile::create(&path).map_err(OdometryCmdError::from).and_then(|mut f| {
                orchard_nav::lidar::ply::write_ply(&mut f, scan, orchard_nav::lidar::ply::PlyFormat::BinaryFloats)
                    .map_err(|source| OdometryCmdError::Io { path: path.clone(), source })?;
                f.commit().map_err(OdometryCmdError::from)
            });
            if let Err(e) = written {
                write_error.get_or_insert(e);
                return false;
            }
        }
        let (t0, c0) = (Instant::now(), thread_cpu_ms());
        let result = odometer.process(scan);
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        let cpu = thread_cpu_ms().zip(c0).map(|(b, a)| b - a);
        match result {
            Ok(pose) => {
                times_ms.push(ms);
                cpu_ms.extend(cpu);
                run.poses += 1;
                let p = pose.pose.translation.vector;
                if let Some(l) = last_position {
                    run.path_length_m += (p - l).norm();
                }
                last_position = Some(p);
                let line =
                    tum_line(&TumPose { t_s: base.unix_s(pose.stamp), position_m: p, orientation: pose.pose.rotation });
                if let Err(e) = out.write_all(line.as_bytes()) {
                    write_error.get_or_insert(OdometryCmdError::Io { path: args.out.clone(), source: e });
                    return false;
                }
                if let Some(l) = log.as_mut()
                    && let Err(e) = write_log(l, &pose, base, ms, cpu)
                {
                    let path = args.log.clone().unwrap_or_default();
                    write_error.get_or_insert(OdometryCmdError::Io { path, source: e });
                    return false;
                }
            }
            Err(OdometryError::TooFewPoints { found, needed }) => {
                run.no_pose += 1;
                tracing::warn!("scan {}: {found} usable points (needs {needed}), no pose", run.scans);
            }
            Err(OdometryError::Registration(e)) => {
                run.no_pose += 1;
                tracing::warn!("scan {}: {e}", run.scans);
            }
            Err(e @ OdometryError::PartialFirstScan { .. }) => {
                run.no_pose += 1;
                tracing::debug!("scan {}: {e}", run.scans);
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
    let (mut stream, mut cut) = (None, None);
    if let Some(pcap) = &args.pcap {
        let (counts, stopped, damaged) = read_capture(pcap, lidar, &mut step)?;
        (stream, cut) = (Some(counts), stopped.map(|e| e.to_string()).or(damaged));
    } else if let Some(dir) = &args.scans_dir {
        read_scans_dir(dir, &mut step)?;
    }
    if let Some(e) = write_error {
        return Err(e);
    }
    if run.poses == 0 {
        return Err(OdometryCmdError::Empty { path: input.to_owned() });
    }
    out.commit()?;
    if let Some(l) = log {
        l.commit()?;
    }
    run.stream = stream;
    run.cut = cut.map(|e| format!("{}: {e}", input.display()));
    run.counts = odometer.counts();
    run.median_ms = median(&mut times_ms);
    run.max_ms = times_ms.iter().copied().fold(0.0, f64::max);
    run.median_cpu_ms = median(&mut cpu_ms);
    Ok(run)
}

/// This thread's CPU time so far (ms), if the system tells it.
fn thread_cpu_ms() -> Option<f64> {
    use nix::time::{ClockId, clock_gettime};
    let t = clock_gettime(ClockId::CLOCK_THREAD_CPUTIME_ID).ok()?;
    Some(t.tv_sec() as f64 * 1e3 + t.tv_nsec() as f64 * 1e-6)
}

fn write_log(w: &mut impl Write, pose: &OdomPose, base: TimeBase, ms: f64, cpu_ms: Option<f64>) -> std::io::Result<()> {
    let t = pose.pose.translation.vector;
    let v = serde_json::json!({
        "t_s": base.unix_s(pose.stamp),
        "xyz_m": [t.x, t.y, t.z],
        "ms": (ms * 1e3).round() / 1e3,
        "cpu_ms": cpu_ms.map(|c| (c * 1e3).round() / 1e3),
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

/// Hands each complete scan of a capture to `step` until it returns false; returns the stream's
/// counts, for a damaged file where reading stopped, and the first damaged record it read past.
fn read_capture(
    path: &Path,
    lidar: &LidarConfig,
    step: &mut dyn FnMut(&Scan, TimeBase) -> bool,
) -> Result<(ScanCounts, Option<CaptureError>, Option<String>), OdometryCmdError> {
    let capture = |source| OdometryCmdError::Capture { path: path.to_owned(), source };
    let mut pipeline = ScanPipeline::new(lidar, None).map_err(|e| capture(CaptureError::Format(e)))?;
    let stdin = path == Path::new("-");
    let base =
        if stdin { None } else { path.parent().and_then(|dir| Recording::open(dir).ok()).map(|r| r.time_base()) };
    let reader: Box<dyn std::io::Read> = if stdin {
        Box::new(std::io::BufReader::new(std::io::stdin().lock()))
    } else {
        Box::new(std::io::BufReader::new(std::fs::File::open(path).map_err(|e| capture(e.into()))?))
    };
    let mut source = PcapSource::new(Packets::new(reader).map_err(capture)?, base);
    let stopped = loop {
        let scan = match source.next_item() {
            Ok(SourceItem::Datagram(d)) => pipeline.push(&d),
            Ok(SourceItem::NotUdp(e)) => {
                pipeline.not_udp(&e);
                None
            }
            Ok(SourceItem::Idle) => None,
            Ok(SourceItem::End) => break None,
            Err(e @ CaptureError::Record { .. }) => break Some(e),
            Err(e) => return Err(capture(e)),
        };
        let base = source.time_base().unwrap_or(TimeBase { unix_ns_at_zero: 0 });
        if let Some(scan) = scan
            && scan.complete
            && !step(&scan, base)
        {
            break None;
        }
    };
    pipeline.finish();
    let counts = pipeline.counts();
    Ok((counts.scans, stopped, damaged_records(&counts.errors)))
}

/// Hands each scan file of `dir` (sorted by name) to `step` until it returns false.
fn read_scans_dir(dir: &Path, step: &mut dyn FnMut(&Scan, TimeBase) -> bool) -> Result<(), OdometryCmdError> {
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
        // file names are UTC seconds already: stamp 0 is 1970
        if !step(&scan, TimeBase { unix_ns_at_zero: 0 }) {
            break;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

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
        #[derive(Parser)]
        struct Line {
            #[command(flatten)]
            args: OdometryArgs,
        }
        let parse = |extra: &[&str]| {
            let mut argv = vec!["odometry", "--pcap", "x.pcap", "--out", "o.tum"];
            argv.extend_from_slice(extra);
            Line::parse_from(argv).args
        };
        let p = params_from(&c, &parse(&[]));
        assert_eq!((p.keyframe_distance_m, p.local_map_keyframes, p.deskew), (0.5, 20, false));
        assert_eq!(p.ground, GroundHandling::Keep);
        let p = params_from(&c, &parse(&["--ground", "remove", "--threads", "2"]));
        assert_eq!((p.ground, p.gicp.threads, p.preprocess.threads), (GroundHandling::Remove, 2, 2));
    }
}
