//! `orchard-nav replay DIR`: a recording through the daemon's wiring.

use clap::Args;
use std::path::{Path, PathBuf};
use std::time::Duration;

use orchard_nav::config::Config;
use orchard_nav::daemon::replay::{ReplayError, ReplayOptions, Speed, replay};

use super::common::{Command, Paths, folder, load_config, outln, some};
use super::parse::above;
use crate::exit::{Exit, Failure};

/// Replay a recording folder (of `run --record`, or of `simulate`) through the daemon's wiring on
/// a manual clock and write the decisions (decisions.jsonl, events.jsonl) into --out.
///
/// Deterministic: two replays write the same bytes. A recording of `run` is replayed as the run
/// saw it (its ticks, the scans its odometer took, when their poses came back), and the replay
/// says how many of the run's decisions it reproduced.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The recording folder.
    pub dir: PathBuf,
    /// Where the decisions go (a folder; not the recording's own).
    #[arg(long)]
    pub out: PathBuf,
    /// The route the run drove; default: [path] route_file, or the recording's route.geojson.
    #[arg(long)]
    pub route: Option<PathBuf>,
    /// Replay at this many times real time.
    #[arg(long, value_parser = replay_speed, conflicts_with = "fast")]
    pub speed: Option<f64>,
    /// Replay as fast as the odometer allows (the default).
    #[arg(long)]
    pub fast: bool,
    /// For a recording without inputs.jsonl (of `simulate`): scan end → its odometer pose (ms).
    #[arg(long, default_value_t = 150, value_parser = clap::value_parser!(u64).range(0..=2000))]
    pub odometer_latency_ms: u64,
}

fn replay_speed(s: &str) -> Result<f64, String> {
    above(s, 0.0, 1000.0, "times real time")
}

impl Command for ReplayArgs {
    fn paths(&self) -> Paths {
        use orchard_nav::daemon::journal::{DECISIONS, EVENTS, GNSS_RAW, INPUTS, LIDAR_PCAP};
        use orchard_nav::record::manifest::MANIFEST;
        Paths {
            inputs: [GNSS_RAW, LIDAR_PCAP, INPUTS, DECISIONS, EVENTS, MANIFEST].map(|n| self.dir.join(n)).to_vec(),
            files: some(&[&self.route]),
            folders: vec![self.dir.clone()],
            outputs: folder(&self.out, &[DECISIONS, EVENTS]),
        }
    }

    fn run(self, config: Option<&Path>) -> Result<(), Failure> {
        run(&self, load_config(config)?)
    }
}

fn run(args: &ReplayArgs, config: Config) -> Result<(), Failure> {
    let (route, route_name) = match (&args.route, config.path.route_file.is_empty()) {
        (None, true) if args.dir.join("route.geojson").exists() => {
            let p = args.dir.join("route.geojson");
            (super::common::load_route(&p, &config)?, p.display().to_string())
        }
        _ => super::common::route_of(args.route.as_deref(), &config)?,
    };
    let options = ReplayOptions {
        dir: args.dir.clone(),
        out: args.out.clone(),
        config,
        route,
        route_name,
        speed: args.speed.map_or(Speed::Fast, Speed::Times),
        odometer_latency: Duration::from_millis(args.odometer_latency_ms),
    };
    let summary = replay(&options, &mut |s| eprintln!("  replay: {s:.0} s")).map_err(|e| {
        let status = match e {
            ReplayError::Input { .. } => Exit::BadInput,
            ReplayError::Setup(_) => Exit::Usage,
            ReplayError::Output { .. } => Exit::Failed,
        };
        Failure { status, error: e.into() }
    })?;
    outln!(
        "replay: {:.1} s of recording in {:.1} s ({:.1}× real time): {} ticks, {} fixes, {} IMU samples, {} scans, {} odometer poses",
        summary.seconds,
        summary.wall_s,
        summary.seconds / summary.wall_s.max(1e-9),
        summary.ticks,
        summary.fixes,
        summary.imu_samples,
        summary.scans,
        summary.odometer_poses
    );
    if let Some(n) = summary.recorded_decisions {
        outln!(
            "  the run's decisions reproduced: {} of {}{}",
            summary.same_decisions,
            n,
            summary.first_difference.map(|k| format!(" (first difference at tick {k})")).unwrap_or_default()
        );
    }
    if summary.scans_not_found > 0 {
        outln!("  {} of the run's odometer scans were not in the capture", summary.scans_not_found);
    }
    outln!("wrote {}", summary.decisions_file.display());
    Ok(())
}
