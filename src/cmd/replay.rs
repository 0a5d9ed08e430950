//! `orchard-nav replay DIR`: a recording through the daemon's wiring.

use std::time::Duration;

use orchard_nav::config::Config;
use orchard_nav::daemon::replay::{ReplayError, ReplayOptions, Speed, replay};

use super::outln;
use crate::cli::{Exit, Failure, ReplayArgs};

pub fn run(args: &ReplayArgs, config: Config) -> Result<(), Failure> {
    let (route, route_name) = match (&args.route, config.path.route_file.is_empty()) {
        (None, true) if args.dir.join("route.geojson").exists() => {
            let p = args.dir.join("route.geojson");
            (super::load_route(&p, &config)?, p.display().to_string())
        }
        _ => super::run::route_of(args.route.as_deref(), &config)?,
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
