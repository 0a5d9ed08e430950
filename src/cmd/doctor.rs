//! `orchard-nav doctor`: the devices of the configuration checked, one block per device.

use clap::Args;
use std::path::Path;
use std::time::Duration;

use orchard_nav::config::Config;
use orchard_nav::daemon::doctor::{Verdict, check_all};

use super::common::{Command, load_config, outln};
use super::parse::number;
use crate::exit::{Exit, Failure};

/// Check each device of the configuration in a few seconds, the three at once: the GNSS port
/// (bytes, sentences, fix rate and quality, the INS heading), the LiDAR (packets, from whom, the
/// model, scan rate, loss) and the motor driver (answers, both channels enabled at zero speed and
/// disabled again, faults). Says what is missing or wrong; exit status 1 if a device cannot be
/// used. Stop the service first: it holds the ports.
#[derive(Debug, Args)]
pub struct DoctorArgs {
    /// Listen to each device this long (seconds).
    #[arg(long, default_value_t = 3.0, value_parser = doctor_seconds)]
    pub seconds: f64,
    /// Print the findings as JSON.
    #[arg(long)]
    pub json: bool,
}

fn doctor_seconds(s: &str) -> Result<f64, String> {
    number(s, 0.5, 60.0, "seconds")
}

fn mark(v: Verdict) -> &'static str {
    match v {
        Verdict::Ok => "ok  ",
        Verdict::Warning => "warn",
        Verdict::Failed => "FAIL",
    }
}

impl Command for DoctorArgs {
    fn run(self, config: Option<&Path>) -> Result<(), Failure> {
        run(&self, &load_config(config)?)
    }
}

fn run(args: &DoctorArgs, config: &Config) -> Result<(), Failure> {
    let listen = Duration::from_secs_f64(args.seconds);
    eprintln!("doctor: listening to each device for {:.1} s", args.seconds);
    let reports = check_all(config, listen);
    if args.json {
        let text = serde_json::to_string_pretty(&reports).unwrap_or_default();
        outln!("{text}");
    } else {
        for r in &reports {
            outln!("{} ({}): {}", r.device, r.at, mark(r.verdict()).trim());
            for f in &r.findings {
                outln!("  {} {}", mark(f.verdict), f.text);
            }
        }
    }
    let failed: Vec<&str> = reports.iter().filter(|r| r.verdict() == Verdict::Failed).map(|r| r.device).collect();
    if failed.is_empty() {
        Ok(())
    } else {
        Err(Failure { status: Exit::Failed, error: anyhow::anyhow!("not ready: {}", failed.join(", ")) })
    }
}
