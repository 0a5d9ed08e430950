//! `orchard-nav sim-vehicle`: the simulated vehicle live, its devices where the daemon looks for them.

use anyhow::Context as _;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use orchard_nav::config::Config;

use super::{load_scenario, outln};
use crate::cli::{Exit, Failure, SimVehicleArgs, Status};

pub fn run(args: &SimVehicleArgs, config: &Config) -> Result<(), Failure> {
    let s = load_scenario(args.scenario.as_deref())?;
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, stop.clone()).context("cannot watch for Ctrl-C").status(Exit::Failed)?;
    }
    if let Some(d) = args.duration {
        let stop = stop.clone();
        std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_secs_f64(d.max(0.0)));
            stop.store(true, Ordering::Relaxed);
        });
    }
    let summary = orchard_nav::sim::live::run_live(&s, &config.motor, args.msop, args.difop, &stop, &mut |e| {
        outln!("sim-vehicle: \"{}\" running in real time", s.name);
        outln!("  GNSS receiver ([gnss] port):  {}", e.gnss_tty);
        outln!("  motor driver  ([motor] port): {}  (KEYA over SLCAN)", e.motor_tty);
        outln!("  LiDAR MSOP to {}, DIFOP to {}", e.msop, e.difop);
        outln!("  stop with Ctrl-C");
    })
    .status(Exit::Failed)?;
    outln!(
        "sim-vehicle: stopped after {:.1} s: {} LiDAR packets, {} GNSS epochs, {:.2} m driven, {} late steps",
        summary.seconds,
        summary.lidar_packets,
        summary.gnss_epochs,
        summary.driven_m,
        summary.late_steps
    );
    Ok(())
}
