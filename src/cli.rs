//! The command line: the top-level parser, the dispatch to `cmd/` (one file per command, owning its
//! arguments, its paths and its run), and the exit status. A new command is a file in `cmd/` that
//! implements `cmd::common::Command`, and one line in [`commands!`] below.

use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use crate::cmd;
use crate::exit::{Exit, Failure, describe};

#[derive(Debug, Parser)]
#[command(
    name = "orchard-nav",
    version,
    about = "Navigation for a tracked orchard robot: RTK-GNSS/INS, LiDAR odometry, Gauss–Krüger frames, PID path tracking",
    long_about = "Navigation for a tracked orchard robot (Li et al., Appl. Sci. 2024, 14, 3231).\n\n\
        Every command runs on built-in defaults; --config FILE overrides them (see config.toml for every key).\n\n\
        Exit status: 0 success, 1 failure while running, 2 bad usage or configuration, 3 bad input data."
)]
pub struct Cli {
    /// Configuration file (TOML). Without it the built-in defaults apply, which are what the shipped
    /// config.toml spells out.
    #[arg(long, global = true, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Log more (-v: debug, -vv: trace). Logs go to stderr.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands, in the order `--help` lists them: each a variant holding its arguments' type
/// (whose doc comment is its help), and its dispatch through [`cmd::common::start`].
macro_rules! commands {
    ($($(#[$attr:meta])* $variant:ident($($ty:ident)::+),)*) => {
        #[derive(Debug, Subcommand)]
        pub enum Command {
            $($(#[$attr])* $variant($($ty)::+),)*
        }

        fn dispatch(command: Command, config: Option<&Path>) -> Result<(), Failure> {
            match command {
                $(Command::$variant(c) => cmd::common::start(c, config),)*
            }
        }
    };
}

commands! {
    CheckConfig(cmd::check_config::CheckConfigArgs),
    #[command(subcommand)]
    Geo(cmd::geo::GeoCommand),
    #[command(subcommand)]
    Route(cmd::route::RouteCommand),
    #[command(subcommand)]
    Control(cmd::control::ControlCommand),
    Inspect(cmd::inspect::InspectArgs),
    Simulate(cmd::simulate::SimulateArgs),
    SimVehicle(cmd::sim_vehicle::SimVehicleArgs),
    Align(cmd::align::AlignArgs),
    Odometry(cmd::odometry::OdometryArgs),
    Evaluate(cmd::evaluate::EvaluateArgs),
    Experiment(cmd::experiment::ExperimentArgs),
    Run(cmd::run::RunArgs),
    Replay(cmd::replay::ReplayArgs),
    Doctor(cmd::doctor::DoctorArgs),
}

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging(cli.verbose);
    match dispatch(cli.command, cli.config.as_deref()) {
        Ok(()) => ExitCode::from(Exit::Ok.code()),
        Err(f) => {
            eprintln!("error: {}", describe(&f.error));
            ExitCode::from(f.status.code())
        }
    }
}

/// The log's level: `-v` (debug), `-vv` (trace), else `RUST_LOG` when it names a level (`error`,
/// `warn`, `info`, `debug`, `trace`; the most verbose one named, so `orchard_nav=debug` is debug),
/// else info.
fn log_level(verbose: u8, rust_log: Option<&str>) -> tracing::Level {
    use tracing::Level;
    match verbose {
        0 => rust_log
            .into_iter()
            .flat_map(|v| v.split([',', '=', ' ']))
            .filter_map(|w| w.trim().parse::<Level>().ok())
            .max()
            .unwrap_or(Level::INFO),
        1 => Level::DEBUG,
        _ => Level::TRACE,
    }
}

/// Logs to stderr, or to the journal when stderr is the journal's stream (under systemd).
fn init_logging(verbose: u8) {
    let level = log_level(verbose, std::env::var("RUST_LOG").ok().as_deref());
    if std::env::var_os("JOURNAL_STREAM").is_some()
        && let Ok(journald) = tracing_journald::layer()
    {
        use tracing_subscriber::layer::SubscriberExt as _;
        use tracing_subscriber::util::SubscriberInitExt as _;
        tracing_subscriber::registry()
            .with(tracing_subscriber::filter::LevelFilter::from_level(level))
            .with(journald)
            .init();
        return;
    }
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_max_level(level)
        .with_target(false)
        .with_ansi(ansi)
        .init();
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn rust_log_names_the_level() {
        use tracing::Level;
        assert_eq!(log_level(0, None), Level::INFO);
        assert_eq!(log_level(0, Some("debug")), Level::DEBUG);
        assert_eq!(log_level(0, Some("warn,orchard_nav=trace")), Level::TRACE);
        assert_eq!(log_level(0, Some("nonsense")), Level::INFO);
        assert_eq!(log_level(2, Some("error")), Level::TRACE);
    }

    #[test]
    fn the_command_line_definition_is_consistent() {
        Cli::command().debug_assert();
    }
}
