//! `orchard-nav run`: the daemon.

use clap::Args;
use std::path::{Path, PathBuf};
use std::time::Duration;

use orchard_nav::config::Config;
use orchard_nav::daemon::live::{RunError, RunOptions, run as run_daemon};

use super::common::{Command, Paths, folder, load_config, route_of, some};
use super::parse::seconds_above_zero;
use crate::exit::{Exit, Failure};

/// The daemon: drive the robot along a route on its own estimate (GNSS receiver on [gnss] port,
/// LiDAR on [lidar] UDP ports, motor driver on [motor]), until stopped.
///
/// One process: a tokio runtime for the LiDAR sockets, the 4 Hz control tick, signals and the
/// service manager (Type=notify: READY once GNSS, LiDAR and the motor driver answer and the frame
/// is set; WATCHDOG from the control tick while healthy); the serial reads, the odometer, the
/// motor driver and the recorder on their own threads. SIGTERM or SIGINT: zero track speed,
/// disable, the driver's answer, exit 0. The route is latitude/longitude (GeoJSON or CSV), from
/// --route or [path] route_file. Logs go to stderr (RUST_LOG filters them) or, under systemd, to
/// the journal.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// The route (GeoJSON or CSV of latitude/longitude); default: [path] route_file.
    #[arg(long)]
    pub route: Option<PathBuf>,
    /// Record what the daemon received and decided into this folder (created; lidar.pcap,
    /// gnss.raw, inputs.jsonl, decisions.jsonl, events.jsonl, recording.json).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Serve the live view (Foxglove WebSocket) on this address (localhost by default).
    #[arg(long, num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub foxglove: Option<std::net::SocketAddr>,
    /// Stop after this many seconds (a bounded trial).
    #[arg(long, value_parser = seconds_above_zero)]
    pub max_duration: Option<f64>,
    /// End once the route is done (exit 0 on arrival, 1 off the route) instead of holding still
    /// until stopped.
    #[arg(long)]
    pub exit_at_end: bool,
}

impl Command for RunArgs {
    fn paths(&self) -> Paths {
        use orchard_nav::daemon::journal::{DECISIONS, EVENTS, GNSS_RAW, INPUTS, LIDAR_PCAP};
        use orchard_nav::daemon::live::MCAP_FILE;
        use orchard_nav::record::manifest::MANIFEST;
        let outputs = match &self.record {
            Some(dir) => folder(dir, &[GNSS_RAW, LIDAR_PCAP, INPUTS, DECISIONS, EVENTS, MANIFEST, MCAP_FILE]),
            None => Vec::new(),
        };
        Paths { files: some(&[&self.route]), outputs, ..Paths::default() }
    }

    fn run(self, config: Option<&Path>) -> Result<(), Failure> {
        run(&self, load_config(config)?)
    }
}

fn run(args: &RunArgs, config: Config) -> Result<(), Failure> {
    let (route, route_name) = route_of(args.route.as_deref(), &config)?;
    let options = RunOptions {
        config,
        route,
        route_name,
        record: args.record.clone(),
        foxglove: args.foxglove,
        max_duration: args.max_duration.map(Duration::from_secs_f64),
        exit_at_end: args.exit_at_end,
    };
    match run_daemon(options) {
        Ok(_) => Ok(()),
        Err(e @ (RunError::Setup(_) | RunError::Io(_))) => Err(Failure { status: Exit::Usage, error: e.into() }),
        Err(e) => Err(Failure { status: Exit::Failed, error: e.into() }),
    }
}
