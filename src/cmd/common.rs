//! What every command shares: the [`Command`] each one implements (its paths, checked before it
//! runs, and its run), printing to stdout, and loading the configuration, a scenario and a route.
//! Printing to the terminal happens in `cmd/` and nowhere in the library.

use std::io::Write;
use std::path::{Path, PathBuf};

use orchard_nav::config::Config;
use orchard_nav::control::route::Route;
use orchard_nav::control::waypoints::GeoRoute;
use orchard_nav::sim::scenario::Scenario;

use crate::exit::{Exit, Failure, Status};

/// One subcommand: its arguments (a clap type in its own file), the paths it reads and writes, and
/// what it does. `cli` checks [`Command::paths`] before anything is opened, then calls [`Command::run`]
/// with the `--config` file named, if any.
pub trait Command {
    /// What the command reads and writes; nothing by default.
    fn paths(&self) -> Paths {
        Paths::default()
    }
    fn run(self, config: Option<&Path>) -> Result<(), Failure>;
}

/// Checks a command's paths, then runs it.
pub fn start(command: impl Command, config: Option<&Path>) -> Result<(), Failure> {
    command.paths().named_with(config).check()?;
    command.run(config)
}

/// The paths a command names: what it reads (to protect, the configuration file included), which of
/// them must be there as a file or a folder, and what it will write — files, and the files it puts in
/// an output folder.
#[derive(Default)]
pub struct Paths {
    pub inputs: Vec<PathBuf>,
    pub files: Vec<PathBuf>,
    pub folders: Vec<PathBuf>,
    pub outputs: Vec<PathBuf>,
}

/// A folder and the files a command writes into it.
pub fn folder(dir: &Path, names: &[&str]) -> Vec<PathBuf> {
    std::iter::once(dir.to_path_buf()).chain(names.iter().map(|n| dir.join(n))).collect()
}

/// The paths of those options that are given.
pub fn some(paths: &[&Option<PathBuf>]) -> Vec<PathBuf> {
    paths.iter().filter_map(|p| (*p).clone()).collect()
}

impl Paths {
    /// With the configuration file among the inputs, standard input (`-`) left out of the files,
    /// and the files and folders among the inputs.
    fn named_with(mut self, config: Option<&Path>) -> Paths {
        self.inputs.splice(0..0, config.map(Path::to_path_buf));
        // standard input is a stream, not a file
        self.files.retain(|p| p.as_os_str() != "-");
        self.inputs.extend(self.files.iter().chain(&self.folders).cloned());
        self
    }

    /// Before anything is opened or written (exit 2): every input named is there, as a file or a
    /// folder as wanted; no output is an input (through another path or a link too), and no two
    /// outputs are one file.
    fn check(&self) -> Result<(), Failure> {
        let wanted = self.files.iter().map(|p| (p, false)).chain(self.folders.iter().map(|p| (p, true)));
        for (p, folder) in wanted {
            let kind = if folder { "folder" } else { "file" };
            match std::fs::metadata(p) {
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                    return Err(Failure::usage(format!("{}: no such {kind}", p.display())));
                }
                Ok(m) if m.is_dir() && !folder => {
                    return Err(Failure::usage(format!("{} is a folder; give a file", p.display())));
                }
                Ok(m) if !m.is_dir() && folder => {
                    return Err(Failure::usage(format!("{} is not a folder", p.display())));
                }
                _ => {}
            }
        }
        let inputs: Vec<&Path> = self.inputs.iter().map(PathBuf::as_path).collect();
        let outputs: Vec<&Path> = self.outputs.iter().map(PathBuf::as_path).collect();
        orchard_nav::record::atomic::check_outputs(&inputs, &outputs).status(Exit::Usage)
    }
}

/// A command that takes no configuration says so, rather than ignoring `--config`.
pub fn refuse_config(config: Option<&Path>, command: &str, why: &str) -> Result<(), Failure> {
    match config {
        Some(p) => Err(Failure::usage(format!("--config {} does not apply to `{command}`: {why}", p.display()))),
        None => Ok(()),
    }
}

/// `print!` that treats a closed stdout (`orchard-nav … | head`) as the reader having seen enough.
macro_rules! out {
    ($($arg:tt)*) => { $crate::cmd::common::write_stdout(&format!($($arg)*)) };
}

macro_rules! outln {
    ($($arg:tt)*) => { $crate::cmd::common::write_stdout(&format!("{}\n", format!($($arg)*))) };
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

/// The route of `--route`, or `[path] route_file`.
pub fn route_of(arg: Option<&Path>, config: &Config) -> Result<(GeoRoute, String), Failure> {
    let path: PathBuf = match arg {
        Some(p) => p.to_owned(),
        None if !config.path.route_file.is_empty() => PathBuf::from(&config.path.route_file),
        None => {
            return Err(Failure::usage("no route: give --route FILE or set [path] route_file".into()));
        }
    };
    let route = load_route(&path, config)?;
    Ok((route, path.display().to_string()))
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
