//! `orchard-nav run`: the daemon.

use std::path::PathBuf;
use std::time::Duration;

use orchard_nav::config::Config;
use orchard_nav::control::waypoints::GeoRoute;
use orchard_nav::daemon::live::{RunError, RunOptions, run as run_daemon};

use crate::cli::{Exit, Failure, RunArgs};

/// The route of `--route`, or `[path] route_file`.
pub fn route_of(arg: Option<&std::path::Path>, config: &Config) -> Result<(GeoRoute, String), Failure> {
    let path: PathBuf = match arg {
        Some(p) => p.to_owned(),
        None if !config.path.route_file.is_empty() => PathBuf::from(&config.path.route_file),
        None => {
            return Err(Failure {
                status: Exit::Usage,
                error: anyhow::anyhow!("no route: give --route FILE or set [path] route_file"),
            });
        }
    };
    let route = super::load_route(&path, config)?;
    Ok((route, path.display().to_string()))
}

pub fn run(args: &RunArgs, config: Config) -> Result<(), Failure> {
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
