//! `orchard-nav sim-vehicle`: the simulated vehicle live, its devices where the daemon looks for them.

use anyhow::Context as _;
use clap::Args;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use orchard_nav::config::Config;
use orchard_nav::sim::live::{LiveOptions, LiveProgress, run_live};

use super::common::{Command, Paths, load_config, load_scenario, outln, some};
use super::parse::{above, excerpt, number, seconds_above_zero};
use crate::exit::{Exit, Failure, Status};

/// Run the simulated vehicle live, in real time, with its devices where the daemon looks for
/// them: the GNSS receiver on a pseudo-terminal, LiDAR packets to UDP (127.0.0.1:6699/7788 by
/// default), the motor driver (KEYA over SLCAN) on a second pseudo-terminal. The vehicle moves
/// at the track speeds commanded through it. Prints the terminal paths and ports, then runs
/// until stopped (Ctrl-C, SIGTERM).
#[derive(Debug, Args)]
pub struct SimVehicleArgs {
    /// Scenario file; default: the paper's orchard.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Where the MSOP datagrams go (an IPv4 unicast or loopback address and port).
    #[arg(long, default_value = "127.0.0.1:6699", value_parser = destination)]
    pub msop: std::net::SocketAddr,
    /// Where the DIFOP datagrams go.
    #[arg(long, default_value = "127.0.0.1:7788", value_parser = destination)]
    pub difop: std::net::SocketAddr,
    /// Stop after this many seconds of driving (counted once the world is built; default: run
    /// until stopped).
    #[arg(long, value_parser = seconds_above_zero)]
    pub duration: Option<f64>,
    /// Write the truth here, one CSV row per 10 ms step: t_s,x_m,y_m,yaw_rad,lateral_m,progress_m
    /// (lateral_m: the true chassis' signed distance from the scenario's route).
    #[arg(long)]
    pub truth_out: Option<PathBuf>,
    /// Write the scenario's route here as GeoJSON (what `run --route` takes).
    #[arg(long)]
    pub route_out: Option<PathBuf>,
    /// Keep a symbolic link here to the GNSS receiver's terminal, pointing at the new one when it
    /// is plugged back in (as a udev rule keeps /dev/gnss); give this path as [gnss] port.
    #[arg(long)]
    pub gnss_link: Option<PathBuf>,
    /// Play a device fault, at simulated seconds since the start (repeatable):
    /// gnss-reopen@T+D (the receiver unplugged at T, plugged back in D s later), lidar-off@T+D (no
    /// packets for D s), motor-gone@T (the motor adapter gone for good; the tracks stop).
    #[arg(long = "fault", value_name = "FAULT", value_parser = fault)]
    pub faults: Vec<orchard_nav::sim::live::Fault>,
}

fn fault(s: &str) -> Result<orchard_nav::sim::live::Fault, String> {
    use orchard_nav::sim::live::Fault;
    let (kind, when) = s.split_once('@').ok_or_else(|| format!("`{}`: expected KIND@T[+D]", excerpt(s)))?;
    let (at, len) = match when.split_once('+') {
        Some((a, d)) => (a, Some(d)),
        None => (when, None),
    };
    let at_s = number(at, 0.0, 86_400.0, "seconds")?;
    let for_s = len.map(|d| above(d, 0.0, 86_400.0, "seconds")).transpose()?;
    match (kind, for_s) {
        ("gnss-reopen", Some(for_s)) => Ok(Fault::GnssReopen { at_s, for_s }),
        ("lidar-off", Some(for_s)) => Ok(Fault::LidarOff { at_s, for_s }),
        ("motor-gone", None) => Ok(Fault::MotorGone { at_s }),
        ("gnss-reopen" | "lidar-off", None) => Err(format!("`{kind}` needs a length: {kind}@T+D")),
        ("motor-gone", Some(_)) => Err("`motor-gone` is for good: motor-gone@T".into()),
        _ => Err(format!("`{}`: the faults are gnss-reopen, lidar-off, motor-gone", excerpt(kind))),
    }
}

/// Where the LiDAR twin sends: an IPv4 host (unicast or loopback) and a port other than 0.
fn destination(s: &str) -> Result<std::net::SocketAddr, String> {
    let a: std::net::SocketAddr = s.parse().map_err(|_| format!("`{}` is not an address HOST:PORT", excerpt(s)))?;
    match a {
        std::net::SocketAddr::V6(_) => Err(format!("{a}: the LiDAR sends IPv4 datagrams; give an IPv4 address")),
        std::net::SocketAddr::V4(v4) if v4.port() == 0 => Err(format!("{a}: port 0 is no destination")),
        std::net::SocketAddr::V4(v4)
            if v4.ip().is_broadcast() || v4.ip().is_multicast() || v4.ip().is_unspecified() =>
        {
            Err(format!("{a}: not a unicast address (broadcast, multicast and 0.0.0.0 are refused)"))
        }
        ok => Ok(ok),
    }
}

impl Command for SimVehicleArgs {
    fn paths(&self) -> Paths {
        let outputs = some(&[&self.truth_out, &self.route_out, &self.gnss_link]);
        Paths { files: some(&[&self.scenario]), outputs, ..Paths::default() }
    }

    fn run(self, config: Option<&Path>) -> Result<(), Failure> {
        run(&self, &load_config(config)?)
    }
}

fn run(args: &SimVehicleArgs, config: &Config) -> Result<(), Failure> {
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
