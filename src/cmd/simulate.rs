//! `orchard-nav simulate`: a scenario driven from start to end, every device recorded.

use clap::Args;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use orchard_nav::record::manifest::MANIFEST;
use orchard_nav::sim::run::{RECORDING_FILES, SUMMARY_FILE};

use super::common::{Command, Paths, folder, load_scenario, outln, refuse_config, some};
use super::parse::simulated_seconds;
use crate::exit::{Exit, Failure, Status};

/// Simulate an orchard and record what every device sends: lidar.pcap, gnss.raw (the
/// receiver's bytes with receive times), imu.csv, truth.tum and truth_lidar.tum (evo reads them),
/// gnss_truth.csv, route.geojson, scenario.toml, map.svg, summary.json, recording.json.
///
/// The vehicle follows the scenario's route, steered by the path tracker on its true pose, with
/// the scenario's slip. Deterministic: the same scenario and seed give the same bytes. Without
/// --scenario it runs the paper's orchard (fixtures/scenarios/paper.toml, built in).
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Scenario file (TOML; fixtures/scenarios/*.toml document every key).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Override the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override the scenario's duration (s, [0, 86400]); 0 runs until the route is driven.
    #[arg(long, value_parser = simulated_seconds)]
    pub duration: Option<f64>,
}

impl Command for SimulateArgs {
    fn paths(&self) -> Paths {
        let names: Vec<&str> = RECORDING_FILES.iter().copied().chain([SUMMARY_FILE, MANIFEST]).collect();
        Paths { files: some(&[&self.scenario]), outputs: folder(&self.out, &names), ..Paths::default() }
    }

    fn run(self, config: Option<&Path>) -> Result<(), Failure> {
        refuse_config(config, "simulate", "the scenario file describes the vehicle and its devices")?;
        run(&self)
    }
}

fn run(args: &SimulateArgs) -> Result<(), Failure> {
    let mut s = load_scenario(args.scenario.as_deref())?;
    if let Some(seed) = args.seed {
        s.seed = seed;
    }
    if let Some(d) = args.duration {
        s.duration_s = d;
    }
    // no file of the recording is the scenario: checked with every command's paths (`Command::paths`)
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
