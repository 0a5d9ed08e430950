//! `orchard-nav sim-vehicle`: the simulated vehicle live, its devices where the daemon looks for them.

use anyhow::Context as _;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use orchard_nav::config::Config;
use orchard_nav::sim::live::{LiveOptions, LiveProgress, run_live};

use super::{load_scenario, outln};
use crate::cli::{Exit, Failure, SimVehicleArgs, Status};

pub fn run(args: &SimVehicleArgs, config: &Config) -> Result<(), Failure> {
    let s = load_scenario(args.scenario.as_deref())?;
    let stop = Arc::new(AtomicBool::new(false));
    // Ctrl-C, a service stop and a closed terminal all end the run with its summary
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM, signal_hook::consts::SIGHUP] {
        signal_hook::flag::register(signal, stop.clone()).context("cannot watch for signals").status(Exit::Failed)?;
    }
    let duration = args.duration.map(std::time::Duration::from_secs_f64);
    let progress = LiveProgress::default();
    let options = LiveOptions {
        truth: args.truth_out.clone(),
        route: args.route_out.clone(),
        gnss_link: args.gnss_link.clone(),
        faults: args.faults.clone(),
    };
    let summary = run_live(&s, &config.motor, args.msop, args.difop, duration, &options, &stop, &progress, &mut |e| {
        outln!("sim-vehicle: \"{}\" running in real time", s.name);
        outln!("  GNSS receiver ([gnss] port):  {}", e.gnss_tty);
        outln!("  motor driver  ([motor] port): {}  (KEYA over SLCAN)", e.motor_tty);
        outln!("  LiDAR MSOP to {}, DIFOP to {}", e.msop, e.difop);
        outln!("  stop with Ctrl-C");
    })
    .status(Exit::Failed)?;
    outln!(
        "sim-vehicle: stopped after {:.1} s: {} LiDAR packets, {} GNSS epochs, {:.2} m driven, {} late steps, {:.2} s behind the wall clock",
        summary.seconds,
        summary.lidar_packets,
        summary.gnss_epochs,
        summary.driven_m,
        summary.late_steps,
        summary.lost_s
    );
    Ok(())
}
