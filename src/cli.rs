//! The command line: the clap types, the dispatch to `cmd/` (one file per command), and the exit
//! status. Nothing else: each command's body is in its own file, and the library knows nothing of
//! clap, exit codes or the terminal.
//!
//! Exit status: see [`Exit`].

use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::PathBuf;
use std::process::ExitCode;

use orchard_nav::geo::GeoPoint;
use orchard_nav::odometry::odometer::GroundHandling;

use crate::cmd;

/// The exit status of every command (the README's table; the CLI tests hold it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// 0: done.
    Ok = 0,
    /// 1: failed while running (I/O, a device, a write).
    Failed = 1,
    /// 2: bad usage or configuration (an option, a config or scenario file).
    Usage = 2,
    /// 3: bad input data (a row, a record, a file that holds nothing usable).
    BadInput = 3,
}

impl Exit {
    pub fn code(self) -> u8 {
        self as u8
    }
}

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

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Validate a configuration file and print it with every default filled in.
    ///
    /// An error names the file, line and column, the key, what was found and what was expected, and
    /// exits with status 2.
    CheckConfig {
        /// The file to check (default: ./config.toml).
        file: Option<PathBuf>,
    },
    /// Gauss–Krüger 6° projection on WGS-84, CSV on stdin → CSV on stdout.
    #[command(subcommand)]
    Geo(GeoCommand),
    /// Generate routes.
    #[command(subcommand)]
    Route(RouteCommand),
    /// The PID path tracker on the kinematic vehicle model.
    #[command(subcommand)]
    Control(ControlCommand),
    /// Summarise a recording: a packet capture (pcap, pcapng) of LiDAR packets or a GNSS receiver
    /// log (NMEA, NovAtel ASCII, $GPFPD, $GPCHC).
    ///
    /// Prints counts per message or packet type as named on the wire, errors by kind with where each
    /// was first seen, and for GNSS a fix-quality timeline. Exit status 3 if the file holds nothing
    /// decodable.
    Inspect(InspectArgs),
    /// Simulate an orchard and record what every device sends: lidar.pcap, gnss.raw (the
    /// receiver's bytes with receive times), imu.csv, truth.tum and truth_lidar.tum (evo reads them),
    /// gnss_truth.csv, route.geojson, scenario.toml, map.svg, summary.json, recording.json.
    ///
    /// The vehicle follows the scenario's route, steered by the path tracker on its true pose, with
    /// the scenario's slip. Deterministic: the same scenario and seed give the same bytes. Without
    /// --scenario it runs the paper's orchard (fixtures/scenarios/paper.toml, built in).
    Simulate(SimulateArgs),
    /// Run the simulated vehicle live, in real time, with its devices where the daemon looks for
    /// them: the GNSS receiver on a pseudo-terminal, LiDAR packets to UDP (127.0.0.1:6699/7788 by
    /// default), the motor driver (KEYA over SLCAN) on a second pseudo-terminal. The vehicle moves
    /// at the track speeds commanded through it. Prints the terminal paths and ports, then runs
    /// until stopped (Ctrl-C, SIGTERM).
    SimVehicle(SimVehicleArgs),
    /// Register SOURCE onto TARGET with GICP; print T_target_source and median timings.
    Align(AlignArgs),
    /// Run the LiDAR odometer over a recording (a capture, or a folder of scans) and write the
    /// sensor's poses as TUM (evo reads them); progress on stderr, a summary on stdout.
    Odometry(OdometryArgs),
    /// Compare an estimated trajectory with the truth (both TUM, e.g. `odometry`'s output and a
    /// recording's truth_lidar.tum): the estimate's first pose is put on the truth's, then position
    /// errors (APE), drift at the end in % of the distance, and relative error over segments.
    Evaluate(EvaluateArgs),
}

#[derive(Debug, Subcommand)]
pub enum GeoCommand {
    /// lat,lon (degrees) → zone,northing,easting (metres; false easting 500 km, no zone prefix).
    ///
    /// The header line is optional on input and always written. The first bad row stops the
    /// command with its line number (exit status 3), after the complete rows before it.
    Forward {
        /// Project every row into this zone (1..=60) instead of the zone holding it, e.g. for a field
        /// that straddles a zone edge. Default: [geo] zone of the configuration ("auto").
        #[arg(long, value_name = "N")]
        zone: Option<i64>,
    },
    /// zone,northing,easting → lat,lon (degrees, 10 decimals).
    Inverse,
}

#[derive(Debug, Subcommand)]
pub enum RouteCommand {
    /// A serpentine route through parallel rows, joined by headland U-turns, as GeoJSON on stdout.
    ///
    /// Example: orchard-nav route orchard --rows 5 --spacing 3.5 --length 95 --start 40.1786,116.4497
    /// --bearing 12 > route.geojson
    Orchard {
        /// Number of passes (lanes driven).
        #[arg(long)]
        rows: usize,
        /// Distance between neighbouring passes (m).
        #[arg(long)]
        spacing: f64,
        /// Length of each pass (m).
        #[arg(long)]
        length: f64,
        /// Start of the first pass, LAT,LON in degrees.
        #[arg(long, value_parser = parse_lat_lon, value_name = "LAT,LON", allow_hyphen_values = true)]
        start: GeoPoint,
        /// Direction of the first pass, degrees clockwise from true north.
        #[arg(long, allow_hyphen_values = true)]
        bearing: f64,
        /// Radius of the headland turns (m); 0 for pivot turns on the spot. Default: half the spacing.
        #[arg(long)]
        turn_radius: Option<f64>,
        /// Side of the first pass on which the following passes lie, looking along the bearing.
        #[arg(long, value_enum, default_value_t = SideArg::Right)]
        side: SideArg,
    },
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum SideArg {
    Right,
    Left,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum PresetArg {
    Tuned,
    Paper,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ModelArg {
    /// Eq. 23 exactly: the tracks follow their commands at once.
    Ideal,
    /// With the configured motor lag and acceleration limit.
    Vehicle,
}

/// Slip of the kinematic model.
#[derive(Debug, Args)]
pub struct SlipArgs {
    /// Mean slip of the left track (fraction of its speed lost).
    #[arg(long, default_value_t = 0.0)]
    pub slip_left: f64,
    /// Mean slip of the right track.
    #[arg(long, default_value_t = 0.0)]
    pub slip_right: f64,
    /// Standard deviation of the random slip of each track (fraction; correlation time 1 s).
    #[arg(long, default_value_t = 0.0)]
    pub slip_noise: f64,
    /// Standard deviation of the sideways slip velocity (m/s; correlation time 1 s).
    #[arg(long, default_value_t = 0.0)]
    pub side_slip: f64,
}

#[derive(Debug, Subcommand)]
pub enum ControlCommand {
    /// The step response of the paper's Figure 11: start beside a straight route and let the tracker
    /// bring the vehicle onto it. Writes step_response.csv, step_response.svg and summary.json.
    StepResponse {
        /// Initial lateral offset (m, positive: left of the route).
        #[arg(long, default_value_t = 0.1, allow_hyphen_values = true)]
        offset: f64,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Simulated time (s).
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
        /// Gain set; default: [control] preset of the configuration.
        #[arg(long, value_enum)]
        preset: Option<PresetArg>,
        #[arg(long, value_enum, default_value_t = ModelArg::Ideal)]
        model: ModelArg,
        #[command(flatten)]
        slip: SlipArgs,
    },
    /// Drive a whole route on the kinematic model (with slip) and report the lateral deviation
    /// (max, mean, std, RMSE). Writes track.csv, track.svg and summary.json.
    ///
    /// Without --route it drives the paper's orchard: 4 passes of 90 m, 3.5 m apart, semicircular
    /// headland turns, 376 m in all, with 2 % slip on the left track, ±5 % random slip and 2 cm/s side slip.
    Track {
        /// Route file: GeoJSON (LineString, MultiLineString, Feature or FeatureCollection) or CSV
        /// lat,lon[,speed_mps].
        #[arg(long)]
        route: Option<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Seed of the random slip.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Give up after this much simulated time (s).
        #[arg(long, default_value_t = 7200.0)]
        max_duration: f64,
        /// Slip of the vehicle model; without any of these flags, the default slip above.
        #[command(flatten)]
        slip: SlipArgs,
        #[arg(long, value_enum, default_value_t = ModelArg::Vehicle)]
        model: ModelArg,
    },
}

#[derive(Debug, Args)]
pub struct InspectArgs {
    pub file: PathBuf,
    /// Print one JSON object (format, counts, errors, …) instead of the text summary.
    #[arg(long)]
    pub json: bool,
    /// GNSS: write every decoded fix as a JSON line on stdout (the summary goes to stderr).
    /// LiDAR: write every scan as a PLY file into --scans-out.
    #[arg(long)]
    pub dump: bool,
    /// Folder for the PLY scans of --dump.
    #[arg(long, value_name = "DIR")]
    pub scans_out: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Scenario file (TOML; fixtures/scenarios/*.toml document every key).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Override the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override the scenario's duration (s); 0 runs until the route is driven.
    #[arg(long)]
    pub duration: Option<f64>,
}

#[derive(Debug, Args)]
pub struct SimVehicleArgs {
    /// Scenario file; default: the paper's orchard.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Where the MSOP datagrams go.
    #[arg(long, default_value = "127.0.0.1:6699")]
    pub msop: std::net::SocketAddr,
    /// Where the DIFOP datagrams go.
    #[arg(long, default_value = "127.0.0.1:7788")]
    pub difop: std::net::SocketAddr,
    /// Stop after this many seconds (default: run until stopped).
    #[arg(long)]
    pub duration: Option<f64>,
}

/// Arguments of `orchard-nav align`; unset options take the values of the configuration's `odometry` section.
#[derive(Debug, Clone, Args)]
pub struct AlignArgs {
    /// Target cloud (PLY, PCD or `x y z` text).
    pub target: PathBuf,
    /// Source cloud, registered onto the target.
    pub source: PathBuf,
    /// Voxel-grid leaf size (m). Default: `odometry.voxel_m` of the configuration.
    #[arg(long)]
    pub voxel: Option<f64>,
    /// Neighbours of each covariance. Default: `odometry.neighbors` of the configuration.
    #[arg(long)]
    pub neighbors: Option<usize>,
    /// Maximum correspondence distance (m). Default: `odometry.max_correspondence_m` of the configuration.
    #[arg(long)]
    pub max_corr: Option<f64>,
    /// Threads. Default: `odometry.threads` of the configuration.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Timed runs of each kind; the medians are printed.
    #[arg(long, default_value_t = 7)]
    pub runs: usize,
    /// Print one JSON line instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `orchard-nav odometry`.
#[derive(Debug, Clone, Args)]
pub struct OdometryArgs {
    /// LiDAR capture (pcap or pcapng) to run over.
    #[arg(long, conflicts_with = "scans_dir", required_unless_present = "scans_dir")]
    pub pcap: Option<PathBuf>,
    /// Folder of scans (PLY, PCD or x y z text), sorted by name.
    #[arg(long)]
    pub scans_dir: Option<PathBuf>,
    /// Where the TUM poses go.
    #[arg(long)]
    pub out: PathBuf,
    /// What to do with the ground: keep, remove, sparse (one point per metre cell), or split (x, y,
    /// yaw registered without it; z, roll, pitch with it). Default: [odometry] ground.
    #[arg(long, value_parser = parse_ground, value_name = "keep|remove|sparse|split")]
    pub ground: Option<GroundHandling>,
    /// Threads of covariances and registration. Default: [odometry] threads.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Stop after this many scans.
    #[arg(long)]
    pub max_scans: Option<u64>,
    /// Skip this many scans at the start.
    #[arg(long, default_value_t = 0)]
    pub skip: u64,
    /// Also write each scan run over as a PLY file named by its end time in seconds (the input
    /// `kiss_icp_run.py` reads), into this folder.
    #[arg(long)]
    pub scans_out: Option<PathBuf>,
    /// Also write one JSON line per scan (pose quality, degeneracy, timing) to this file.
    #[arg(long)]
    pub log: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct EvaluateArgs {
    /// The true trajectory (TUM).
    pub truth: PathBuf,
    /// The estimate (TUM), in its own frame.
    pub estimate: PathBuf,
    /// Segment length of the relative error (m).
    #[arg(long, default_value_t = 10.0)]
    pub segment: f64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

fn parse_ground(s: &str) -> Result<GroundHandling, String> {
    s.parse()
}

fn parse_lat_lon(s: &str) -> Result<GeoPoint, String> {
    let (lat, lon) = s.split_once(',').ok_or_else(|| format!("found `{s}`, expected LAT,LON"))?;
    let lat: f64 = lat.trim().parse().map_err(|_| format!("latitude `{lat}` is not a number"))?;
    let lon: f64 = lon.trim().parse().map_err(|_| format!("longitude `{lon}` is not a number"))?;
    if !(lat.abs() <= 90.0 && lon.abs() <= 180.0) {
        return Err(format!("{lat},{lon} is not a latitude,longitude in degrees"));
    }
    Ok(GeoPoint::new(lat, lon))
}

/// An error with the exit status it should end the process with.
pub struct Failure {
    pub status: Exit,
    pub error: anyhow::Error,
}

/// Attaches an exit status to an error.
pub trait Status<T> {
    fn status(self, status: Exit) -> Result<T, Failure>;
}

impl<T, E: Into<anyhow::Error>> Status<T> for Result<T, E> {
    fn status(self, status: Exit) -> Result<T, Failure> {
        self.map_err(|e| Failure { status, error: e.into() })
    }
}

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let level = match cli.verbose {
        0 => tracing::Level::INFO,
        1 => tracing::Level::DEBUG,
        _ => tracing::Level::TRACE,
    };
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_max_level(level)
        .with_target(false)
        .with_ansi(ansi)
        .init();
    match dispatch(cli) {
        Ok(()) => ExitCode::from(Exit::Ok.code()),
        Err(f) => {
            eprintln!("error: {:#}", f.error);
            ExitCode::from(f.status.code())
        }
    }
}

fn dispatch(cli: Cli) -> Result<(), Failure> {
    let config = cli.config.as_deref();
    match cli.command {
        Command::CheckConfig { file } => cmd::check_config::run(file.as_deref().or(config)),
        Command::Geo(c) => cmd::geo::run(c, &cmd::load_config(config)?),
        Command::Route(c) => cmd::route::run(c),
        Command::Control(c) => cmd::control::run(c, cmd::load_config(config)?),
        Command::Inspect(a) => cmd::inspect::run(&a, &cmd::load_config(config)?),
        Command::Simulate(a) => cmd::simulate::run(&a),
        Command::SimVehicle(a) => cmd::sim_vehicle::run(&a, &cmd::load_config(config)?),
        Command::Align(a) => cmd::align::run(&a, &cmd::load_config(config)?),
        Command::Odometry(a) => cmd::odometry::run(&a, &cmd::load_config(config)?),
        Command::Evaluate(a) => cmd::evaluate::run(&a),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn the_command_line_definition_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn lat_lon_arguments_are_checked() {
        assert_eq!(parse_lat_lon("40.1,116.2").unwrap(), GeoPoint::new(40.1, 116.2));
        assert!(parse_lat_lon("40.1").is_err());
        assert!(parse_lat_lon("95,116").is_err());
        assert!(parse_lat_lon("a,b").is_err());
    }
}
