//! `orchard-nav doctor`: the devices of the configuration checked, one block per device.

use std::time::Duration;

use orchard_nav::config::Config;
use orchard_nav::daemon::doctor::{Verdict, check_all};

use crate::cli::{DoctorArgs, Exit, Failure};
use crate::cmd::outln;

fn mark(v: Verdict) -> &'static str {
    match v {
        Verdict::Ok => "ok  ",
        Verdict::Warning => "warn",
        Verdict::Failed => "FAIL",
    }
}

pub fn run(args: &DoctorArgs, config: &Config) -> Result<(), Failure> {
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
