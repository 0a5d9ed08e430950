//! `orchard-nav simulate`: a scenario driven from start to end, every device recorded.

use std::time::{Duration, Instant};

use super::{load_scenario, outln};
use crate::cli::{Exit, Failure, SimulateArgs, Status};

pub fn run(args: &SimulateArgs) -> Result<(), Failure> {
    let mut s = load_scenario(args.scenario.as_deref())?;
    if let Some(seed) = args.seed {
        s.seed = seed;
    }
    if let Some(d) = args.duration {
        s.duration_s = d;
    }
    // no file of the recording is the scenario: checked with every command's paths (`cli::Paths`)
    let out = &args.out;
    eprintln!("simulating \"{}\" (seed {}) into {}", s.name, s.seed, out.display());
    let mut last = Instant::now();
    let summary = orchard_nav::sim::run::simulate(&s, out, &mut |p| {
        if last.elapsed() >= Duration::from_secs(2) {
            last = Instant::now();
            eprintln!(
                "  {:6.0} s simulated ({:3.0} %), {:6.1} of {:.1} m driven",
                p.simulated_s,
                100.0 * (p.progress_m / p.route_length_m.max(1e-9)),
                p.progress_m,
                p.route_length_m
            );
        }
    })
    .status(Exit::Failed)?;
    outln!(
        "{}: {:.1} s simulated in {:.1} s ({:.1}× real time), {:.1} of {:.1} m driven{}; {} LiDAR packets, {} GNSS epochs {:?}, {} IMU samples",
        s.name,
        summary.simulated_s,
        summary.wall_s,
        summary.simulated_s / summary.wall_s.max(1e-9),
        summary.progress_m,
        summary.route_length_m,
        if summary.arrived { " (arrived)" } else { "" },
        summary.lidar_packets,
        summary.gnss_epochs,
        summary.gnss_quality,
        summary.imu_samples
    );
    for (name, bytes) in &summary.files {
        outln!("  {:<16} {:>12} bytes", name, bytes);
    }
    Ok(())
}
