//! One file per command: each reads its arguments (already parsed by `cli`), calls the library, and
//! prints. Printing to the terminal happens here and nowhere in the library.

pub mod align;
pub mod check_config;
pub mod control;
pub mod doctor;
pub mod evaluate;
pub mod experiment;
pub mod geo;
pub mod inspect;
pub mod odometry;
pub mod replay;
pub mod route;
pub mod run;
pub mod sim_vehicle;
pub mod simulate;

use std::io::Write;
use std::path::Path;

use orchard_nav::config::Config;
use orchard_nav::control::route::Route;
use orchard_nav::control::waypoints::GeoRoute;
use orchard_nav::sim::scenario::Scenario;

use crate::cli::{Exit, Failure, Status};

/// `print!` that treats a closed stdout (`orchard-nav … | head`) as the reader having seen enough.
macro_rules! out {
    ($($arg:tt)*) => { $crate::cmd::write_stdout(&format!($($arg)*)) };
}

macro_rules! outln {
    ($($arg:tt)*) => { $crate::cmd::write_stdout(&format!("{}\n", format!($($arg)*))) };
}

pub(crate) use {out, outln};

pub fn write_stdout(text: &str) {
    let mut stdout = std::io::stdout().lock();
    match stdout.write_all(text.as_bytes()).and_then(|()| stdout.flush()) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        Err(e) => {
            eprintln!("error: cannot write to stdout: {e}");
            std::process::exit(i32::from(Exit::Failed.code()));
        }
    }
}

/// The configuration of `--config`, or the built-in defaults.
pub fn load_config(path: Option<&Path>) -> Result<Config, Failure> {
    match path {
        Some(p) => Config::load(p).status(Exit::Usage),
        None => Ok(Config::default()),
    }
}

/// The paper's scenario, built into the binary so that `simulate` runs without any file.
pub const PAPER_SCENARIO: &str = include_str!("../../fixtures/scenarios/paper.toml");

/// The scenario of `--scenario`, or the built-in paper scenario.
pub fn load_scenario(path: Option<&Path>) -> Result<Scenario, Failure> {
    match path {
        Some(p) => Scenario::load(p).status(Exit::Usage),
        None => Scenario::from_toml(PAPER_SCENARIO, Path::new("paper.toml (built in)")).status(Exit::Usage),
    }
}

/// A route file as every command that drives one reads it, checked by [`check_route`].
pub fn load_route(path: &Path, config: &Config) -> Result<GeoRoute, Failure> {
    let geo = GeoRoute::load(path).status(Exit::BadInput)?;
    check_route(&geo, &path.display().to_string(), config)?;
    Ok(geo)
}

/// A route checked as the vehicle would drive it, before anything moves (exit 3), rather than when
/// the first fix arrives: no waypoint faster than the tracks (`[vehicle] max_track_speed_mps`), no
/// line of the file further than `[path] max_gap_m` from where the one before it ended. Returns it in
/// the frame of its first point.
pub fn check_route(geo: &GeoRoute, name: &str, config: &Config) -> Result<Route, Failure> {
    geo.check_speeds(config.vehicle.max_track_speed_mps, name).status(Exit::BadInput)?;
    let frame = geo.start_frame(config.geo.zone.0, name).status(Exit::BadInput)?;
    geo.to_route(&frame, name, config.path.max_gap_m).status(Exit::BadInput)
}

/// The median of `v` (its upper middle for an even count), 0 for none; sorts `v`.
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

/// Prints the files a command wrote.
pub fn print_files(files: &[std::path::PathBuf]) {
    for f in files {
        outln!("wrote {}", f.display());
    }
}
