//! The command line: the clap types, the dispatch to `cmd/` (one file per command), and the exit
//! status. Nothing else: each command's body is in its own file, and the library knows nothing of
//! clap, exit codes or the terminal.
//!
//! Exit status: see [`Exit`].

use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::{Path, PathBuf};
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
    /// Drive the simulated orchard in closed loop on each localization method's own estimate and
    /// score it against the truth: the paper's Table 1 (position error under the net), its path
    /// tracking figures, and ours beside them.
    ///
    /// One run per scenario, seed and method, on --jobs threads. Writes into --out a folder per
    /// run (estimate.tum, truth.tum, timeline.jsonl, events.jsonl) and report.md, report.json and
    /// SVG figures for the whole. The same arguments give the same bytes. Without --scenario it runs
    /// the paper's orchard (built in), seed 1, every method: about ten minutes on two cores.
    Experiment(ExperimentArgs),
    /// The daemon: drive the robot along a route on its own estimate (GNSS receiver on [gnss] port,
    /// LiDAR on [lidar] UDP ports, motor driver on [motor]), until stopped.
    ///
    /// One process: a tokio runtime for the LiDAR sockets, the 4 Hz control tick, signals and the
    /// service manager (Type=notify: READY once GNSS, LiDAR and the motor driver answer and the frame
    /// is set; WATCHDOG from the control tick while healthy); the serial reads, the odometer, the
    /// motor driver and the recorder on their own threads. SIGTERM or SIGINT: zero track speed,
    /// disable, the driver's answer, exit 0. The route is latitude/longitude (GeoJSON or CSV), from
    /// --route or [path] route_file. Logs go to stderr (RUST_LOG filters them) or, under systemd, to
    /// the journal.
    Run(RunArgs),
    /// Replay a recording folder (of `run --record`, or of `simulate`) through the daemon's wiring on
    /// a manual clock and write the decisions (decisions.jsonl, events.jsonl) into --out.
    ///
    /// Deterministic: two replays write the same bytes. A recording of `run` is replayed as the run
    /// saw it (its ticks, the scans its odometer took, when their poses came back), and the replay
    /// says how many of the run's decisions it reproduced.
    Replay(ReplayArgs),
    /// Check each device of the configuration in a few seconds, the three at once: the GNSS port
    /// (bytes, sentences, fix rate and quality, the INS heading), the LiDAR (packets, from whom, the
    /// model, scan rate, loss) and the motor driver (answers, both channels enabled at zero speed and
    /// disabled again, faults). Says what is missing or wrong; exit status 1 if a device cannot be
    /// used. Stop the service first: it holds the ports.
    Doctor(DoctorArgs),
}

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

#[derive(Debug, Args)]
pub struct RunArgs {
    /// The route (GeoJSON or CSV of latitude/longitude); default: [path] route_file.
    #[arg(long)]
    pub route: Option<PathBuf>,
    /// Record what the daemon received and decided into this folder (created; lidar.pcap,
    /// gnss.raw, inputs.jsonl, decisions.jsonl, events.jsonl, recording.json).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Serve the live view (Foxglove WebSocket) on this address (localhost by default).
    #[arg(long, num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub foxglove: Option<std::net::SocketAddr>,
    /// Stop after this many seconds (a bounded trial).
    #[arg(long, value_parser = seconds_above_zero)]
    pub max_duration: Option<f64>,
    /// End once the route is done (exit 0 on arrival, 1 off the route) instead of holding still
    /// until stopped.
    #[arg(long)]
    pub exit_at_end: bool,
}

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The recording folder.
    pub dir: PathBuf,
    /// Where the decisions go (a folder; not the recording's own).
    #[arg(long)]
    pub out: PathBuf,
    /// The route the run drove; default: [path] route_file, or the recording's route.geojson.
    #[arg(long)]
    pub route: Option<PathBuf>,
    /// Replay at this many times real time.
    #[arg(long, value_parser = replay_speed, conflicts_with = "fast")]
    pub speed: Option<f64>,
    /// Replay as fast as the odometer allows (the default).
    #[arg(long)]
    pub fast: bool,
    /// For a recording without inputs.jsonl (of `simulate`): scan end → its odometer pose (ms).
    #[arg(long, default_value_t = 150, value_parser = clap::value_parser!(u64).range(0..=2000))]
    pub odometer_latency_ms: u64,
}

fn replay_speed(s: &str) -> Result<f64, String> {
    above(s, 0.0, 1000.0, "times real time")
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
        #[arg(long, value_name = "N", value_parser = zone)]
        zone: Option<i64>,
    },
    /// zone,northing,easting → lat,lon (degrees, 10 decimals).
    Inverse,
}

#[derive(Debug, Subcommand)]
pub enum RouteCommand {
    /// A serpentine route through the lanes between parallel tree rows, joined by headland U-turns,
    /// as GeoJSON on stdout: one Feature per lane and turn.
    ///
    /// Example (the paper's orchard: 5 rows, 4 lanes): orchard-nav route orchard --rows 5 --spacing 3.5
    /// --length 90 --start 40.1786,116.4497 --bearing 12 > route.geojson
    Orchard {
        /// Number of tree rows (2..=201): the route drives the lanes between them, one fewer.
        #[arg(long, value_parser = tree_rows, required_unless_present = "lanes", conflicts_with = "lanes")]
        rows: Option<usize>,
        /// Number of lanes to drive (1..=200), instead of --rows.
        #[arg(long, value_parser = lanes)]
        lanes: Option<usize>,
        /// Distance between neighbouring rows (m, 0.5..=20).
        #[arg(long, value_parser = row_spacing_m)]
        spacing: f64,
        /// Length of each lane (m, 1..=2000).
        #[arg(long, value_parser = row_length_m)]
        length: f64,
        /// Start of the first pass, LAT,LON in degrees.
        #[arg(long, value_parser = parse_lat_lon, value_name = "LAT,LON", allow_hyphen_values = true)]
        start: GeoPoint,
        /// Direction of the first lane, degrees clockwise from true north.
        #[arg(long, allow_hyphen_values = true, value_parser = bearing_deg)]
        bearing: f64,
        /// Radius of the headland turns (m, at most half the spacing); 0 for pivot turns on the spot.
        /// Default: half the spacing.
        #[arg(long, value_parser = turn_radius_m)]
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
    Robust,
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
    /// Mean slip of the left track (fraction of its speed lost, [0, 0.9)).
    #[arg(long, value_parser = slip_fraction)]
    pub slip_left: Option<f64>,
    /// Mean slip of the right track.
    #[arg(long, value_parser = slip_fraction)]
    pub slip_right: Option<f64>,
    /// Standard deviation of the random slip of each track (fraction, [0, 1]; correlation time 1 s).
    #[arg(long, value_parser = slip_noise)]
    pub slip_noise: Option<f64>,
    /// Standard deviation of the sideways slip velocity (m/s, [0, 1]; correlation time 1 s).
    #[arg(long, value_parser = side_slip)]
    pub side_slip: Option<f64>,
}

#[derive(Debug, Subcommand)]
pub enum ControlCommand {
    /// The step response of the paper's Figure 11: start beside a straight route and let the tracker
    /// bring the vehicle onto it. Writes step_response.csv, step_response.svg and summary.json.
    StepResponse {
        /// Initial lateral offset (m, positive: left of the route; at most control.off_route_limit_m).
        #[arg(long, default_value_t = 0.1, allow_hyphen_values = true, value_parser = offset_m)]
        offset: f64,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Simulated time (s, (0, 3600]).
        #[arg(long, default_value_t = 10.0, value_parser = step_seconds)]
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
        /// lat,lon[,speed_mps]; `-` reads standard input.
        #[arg(long)]
        route: Option<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Seed of the random slip.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Give up after this much simulated time (s, (0, 86400]).
        #[arg(long, default_value_t = 7200.0, value_parser = track_seconds)]
        max_duration: f64,
        /// Slip of the vehicle model; without any of these flags, the default slip above; with any,
        /// the others are 0.
        #[command(flatten)]
        slip: SlipArgs,
        #[arg(long, value_enum, default_value_t = ModelArg::Vehicle)]
        model: ModelArg,
    },
}

#[derive(Debug, Args)]
pub struct InspectArgs {
    /// The file (`-`: standard input).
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
    /// Override the scenario's duration (s, [0, 86400]); 0 runs until the route is driven.
    #[arg(long, value_parser = simulated_seconds)]
    pub duration: Option<f64>,
}

#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// Scenario file (TOML), repeatable; default: the paper's orchard.
    #[arg(long)]
    pub scenario: Vec<PathBuf>,
    /// Seeds, repeatable or comma-separated; default: each scenario's own.
    #[arg(long, value_delimiter = ',')]
    pub seed: Vec<u64>,
    /// Methods to run, comma-separated: fused, paper, gnss_ins_akf.
    #[arg(long, value_delimiter = ',', default_value = "fused,paper,gnss_ins_akf", value_parser = method)]
    pub methods: Vec<orchard_nav::fusion::Method>,
    /// Simulated time of each run (s, [0, 86400]); 0 (the default) drives the whole route.
    #[arg(long, default_value_t = 0.0, value_parser = simulated_seconds)]
    pub duration: f64,
    /// Time from a scan's last point to its odometer pose (ms, 0..=2000).
    #[arg(long, default_value_t = 150, value_parser = clap::value_parser!(u64).range(0..=2000))]
    pub odometer_latency_ms: u64,
    /// Runs at once (1..=64); default: the machine's cores.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=64))]
    pub jobs: Option<u64>,
    /// Install errors put into the simulated vehicle (the navigator keeps its configuration),
    /// comma-separated, each a set of runs of its own: none, install (LiDAR yaw 1°, pitch and roll
    /// 0.5°, lever arms 3 cm, track gauge 5 %, the receiver's clock 20 ms late), drawN (errors of
    /// those sizes, signs and directions drawn from seed N).
    #[arg(long, value_delimiter = ',', default_value = "none", value_parser = calibration)]
    pub calibration_error: Vec<orchard_nav::sim::calibration::Calibration>,
    /// Record what each run's navigation core took into RUN/recording/, as `run --record` does
    /// (`replay RUN/recording --config RUN/recording/config.toml --route RUN/recording/route.geojson`
    /// makes the same decisions).
    #[arg(long)]
    pub record: bool,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

fn calibration(s: &str) -> Result<orchard_nav::sim::calibration::Calibration, String> {
    s.parse()
}

fn method(s: &str) -> Result<orchard_nav::fusion::Method, String> {
    s.parse()
}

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

/// Arguments of `orchard-nav align`; unset options take the values of the configuration's `odometry` section.
#[derive(Debug, Clone, Args)]
pub struct AlignArgs {
    /// Target cloud (PLY, PCD or `x y z` text).
    pub target: PathBuf,
    /// Source cloud, registered onto the target.
    pub source: PathBuf,
    /// Voxel-grid leaf size (m). Default: `odometry.voxel_m` of the configuration.
    #[arg(long, value_parser = voxel_m)]
    pub voxel: Option<f64>,
    /// Neighbours of each covariance (3..=100). Default: `odometry.neighbors` of the configuration.
    #[arg(long, value_parser = neighbors)]
    pub neighbors: Option<usize>,
    /// Maximum correspondence distance (m). Default: `odometry.max_correspondence_m` of the configuration.
    #[arg(long, value_parser = correspondence_m)]
    pub max_corr: Option<f64>,
    /// Threads (1..=16). Default: `odometry.threads` of the configuration.
    #[arg(long, value_parser = threads)]
    pub threads: Option<usize>,
    /// Timed runs of each kind (1..=1000); the medians are printed.
    #[arg(long, default_value_t = 7, value_parser = runs)]
    pub runs: usize,
    /// Print one JSON line instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `orchard-nav odometry`.
#[derive(Debug, Clone, Args)]
pub struct OdometryArgs {
    /// LiDAR capture (pcap or pcapng) to run over (`-`: standard input).
    #[arg(long, conflicts_with = "scans_dir", required_unless_present = "scans_dir")]
    pub pcap: Option<PathBuf>,
    /// Folder of scans (PLY, PCD or x y z text), sorted by name.
    #[arg(long)]
    pub scans_dir: Option<PathBuf>,
    /// Where the TUM poses go.
    #[arg(long)]
    pub out: PathBuf,
    /// What to do with the ground: keep, remove, sparse (one point per metre cell), or split (x, y,
    /// yaw registered without it; then z, roll, pitch from the ground alone). Default: [odometry]
    /// ground.
    #[arg(long, value_parser = parse_ground, value_name = "keep|remove|sparse|split")]
    pub ground: Option<GroundHandling>,
    /// Threads of covariances and registration (1..=16). Default: [odometry] threads.
    #[arg(long, value_parser = threads)]
    pub threads: Option<usize>,
    /// Stop after this many scans (at least 1).
    #[arg(long, value_parser = scans)]
    pub max_scans: Option<u64>,
    /// Skip this many scans at the start.
    #[arg(long, default_value_t = 0)]
    pub skip: u64,
    /// Also write each scan run over as a PLY file named by its end time in seconds (the input
    /// `kiss_icp_run.py` reads), into this folder.
    #[arg(long)]
    pub scans_out: Option<PathBuf>,
    /// Also write one JSON line per scan (pose quality, degeneracy, the step's wall-clock and CPU time) to this file.
    #[arg(long)]
    pub log: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct EvaluateArgs {
    /// The true trajectory (TUM; `-`: standard input).
    pub truth: PathBuf,
    /// The estimate (TUM), in its own frame (`-`: standard input).
    pub estimate: PathBuf,
    /// Segment length of the relative error (m, above 0).
    #[arg(long, default_value_t = 10.0, value_parser = segment_m)]
    pub segment: f64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

// ---- one parser per kind of number: every numeric option of every command goes through these,
// so that nan, inf, 1e300, negative or zero values are refused (exit 2) where they make no sense

/// A finite number in `lo..=hi`.
fn number(s: &str, lo: f64, hi: f64, unit: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|_| format!("`{}` is not a number", excerpt(s)))?;
    if v.is_finite() && v >= lo && v <= hi {
        Ok(v)
    } else {
        Err(format!("found {}, expected {unit} in [{lo}, {hi}]", orchard_nav::validate::shown(v)))
    }
}

/// A finite number in `(lo, hi]`.
fn above(s: &str, lo: f64, hi: f64, unit: &str) -> Result<f64, String> {
    let v = number(s, lo, hi, unit)?;
    if v > lo {
        Ok(v)
    } else {
        Err(format!("found {}, expected {unit} in ({lo}, {hi}]", orchard_nav::validate::shown(v)))
    }
}

/// A whole number in `lo..=hi`.
fn count(s: &str, lo: u64, hi: u64) -> Result<u64, String> {
    let v: u64 = s.trim().parse().map_err(|_| format!("`{}` is not a whole number ≥ 0", excerpt(s)))?;
    if (lo..=hi).contains(&v) { Ok(v) } else { Err(format!("found {v}, expected a whole number in {lo}..={hi}")) }
}

/// At most 40 characters of `s`, escaped, for an error message.
fn excerpt(s: &str) -> String {
    orchard_nav::validate::excerpt(s)
}

/// A time a run lasts: (0 s, one year].
fn seconds_above_zero(s: &str) -> Result<f64, String> {
    above(s, 0.0, 365.0 * 86_400.0, "seconds")
}

/// A simulated duration: 0 (to the end of the route) to a day.
fn simulated_seconds(s: &str) -> Result<f64, String> {
    number(s, 0.0, 86_400.0, "seconds")
}

fn step_seconds(s: &str) -> Result<f64, String> {
    above(s, 0.0, 3600.0, "seconds")
}

fn track_seconds(s: &str) -> Result<f64, String> {
    above(s, 0.0, 86_400.0, "seconds")
}

fn slip_fraction(s: &str) -> Result<f64, String> {
    let v = number(s, 0.0, 0.9, "a fraction")?;
    if v < 0.9 { Ok(v) } else { Err(format!("found {v}, expected a fraction in [0, 0.9)")) }
}

fn slip_noise(s: &str) -> Result<f64, String> {
    number(s, 0.0, 1.0, "a fraction")
}

fn side_slip(s: &str) -> Result<f64, String> {
    number(s, 0.0, 1.0, "m/s")
}

fn offset_m(s: &str) -> Result<f64, String> {
    number(s, -100.0, 100.0, "metres")
}

/// Tree rows of an orchard route: 2 (one lane) to 201.
fn tree_rows(s: &str) -> Result<usize, String> {
    count(s, 2, 201).map(|v| v as usize)
}

fn lanes(s: &str) -> Result<usize, String> {
    count(s, 1, 200).map(|v| v as usize)
}

/// Distance between rows: what an orchard's rows are (0.5 m to 20 m).
fn row_spacing_m(s: &str) -> Result<f64, String> {
    number(s, 0.5, 20.0, "metres")
}

/// Length of a row: 1 m to 2 km.
fn row_length_m(s: &str) -> Result<f64, String> {
    number(s, 1.0, 2000.0, "metres")
}

fn turn_radius_m(s: &str) -> Result<f64, String> {
    number(s, 0.0, 10.0, "metres")
}

fn bearing_deg(s: &str) -> Result<f64, String> {
    number(s, -360.0, 360.0, "degrees")
}

fn voxel_m(s: &str) -> Result<f64, String> {
    above(s, 0.0, 10.0, "metres")
}

fn correspondence_m(s: &str) -> Result<f64, String> {
    above(s, 0.0, 100.0, "metres")
}

fn segment_m(s: &str) -> Result<f64, String> {
    above(s, 0.0, 1e6, "metres")
}

fn neighbors(s: &str) -> Result<usize, String> {
    count(s, 3, 100).map(|v| v as usize)
}

fn threads(s: &str) -> Result<usize, String> {
    count(s, 1, 16).map(|v| v as usize)
}

fn runs(s: &str) -> Result<usize, String> {
    count(s, 1, 1000).map(|v| v as usize)
}

fn scans(s: &str) -> Result<u64, String> {
    count(s, 1, u64::MAX)
}

fn zone(s: &str) -> Result<i64, String> {
    count(s, 1, 60).map(|v| v as i64)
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

fn parse_ground(s: &str) -> Result<GroundHandling, String> {
    s.parse()
}

fn parse_lat_lon(s: &str) -> Result<GeoPoint, String> {
    let (lat, lon) = s.split_once(',').ok_or_else(|| format!("found `{}`, expected LAT,LON", excerpt(s)))?;
    let lat: f64 = lat.trim().parse().map_err(|_| format!("latitude `{}` is not a number", excerpt(lat)))?;
    let lon: f64 = lon.trim().parse().map_err(|_| format!("longitude `{}` is not a number", excerpt(lon)))?;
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
    init_logging(cli.verbose);
    match dispatch(cli) {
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

/// An error and its causes, each said once: a cause whose text the message already holds (an error
/// that prints its source, wrapped by one that does too) is not repeated.
pub fn describe(error: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in error.chain() {
        let c = cause.to_string();
        if text.contains(&c) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&c);
    }
    text
}

/// The paths a command names: what it reads (to protect, the configuration file included), which of
/// them must be there as a file or a folder, and what it will write — files, and the files it puts in
/// an output folder.
#[derive(Default)]
struct Paths {
    inputs: Vec<PathBuf>,
    files: Vec<PathBuf>,
    folders: Vec<PathBuf>,
    outputs: Vec<PathBuf>,
}

impl Paths {
    fn of(command: &Command, config: Option<&Path>) -> Paths {
        use orchard_nav::daemon::journal::{DECISIONS, EVENTS, GNSS_RAW, INPUTS, LIDAR_PCAP};
        use orchard_nav::daemon::live::MCAP_FILE;
        use orchard_nav::record::manifest::MANIFEST;
        let mut p = Paths { inputs: config.map(Path::to_path_buf).into_iter().collect(), ..Paths::default() };
        let folder = |dir: &Path, names: &[&str]| -> Vec<PathBuf> {
            std::iter::once(dir.to_path_buf()).chain(names.iter().map(|n| dir.join(n))).collect()
        };
        let some = |paths: &[&Option<PathBuf>]| -> Vec<PathBuf> { paths.iter().filter_map(|p| (*p).clone()).collect() };
        match command {
            Command::Control(ControlCommand::StepResponse { out, .. }) => {
                p.outputs = folder(out, &["step_response.csv", "step_response.svg", "summary.json"]);
            }
            Command::Control(ControlCommand::Track { route, out, .. }) => {
                p.files = some(&[route]);
                p.outputs = folder(out, &["track.csv", "track.svg", "summary.json"]);
            }
            Command::Inspect(a) => {
                // a folder is told apart by inspect itself, which names the recording's files
                if !a.file.is_dir() {
                    p.files.push(a.file.clone());
                }
                p.outputs = some(&[&a.scans_out]);
            }
            Command::Simulate(a) => {
                p.files = some(&[&a.scenario]);
                let mut names: Vec<&str> = orchard_nav::sim::run::RECORDING_FILES.to_vec();
                names.extend(["summary.json", MANIFEST]);
                p.outputs = folder(&a.out, &names);
            }
            Command::SimVehicle(a) => {
                p.files = some(&[&a.scenario]);
                p.outputs = some(&[&a.truth_out, &a.route_out, &a.gnss_link]);
            }
            Command::Align(a) => p.files = vec![a.target.clone(), a.source.clone()],
            Command::Odometry(a) => {
                p.files = some(&[&a.pcap]);
                p.folders = some(&[&a.scans_dir]);
                p.outputs = std::iter::once(a.out.clone()).chain(some(&[&a.log, &a.scans_out])).collect();
            }
            Command::Evaluate(a) => p.files = vec![a.truth.clone(), a.estimate.clone()],
            Command::Experiment(a) => {
                p.files = a.scenario.clone();
                p.outputs = folder(&a.out, &["report.md", "report.json"]);
            }
            Command::Run(a) => {
                p.files = some(&[&a.route]);
                if let Some(dir) = &a.record {
                    p.outputs = folder(dir, &[GNSS_RAW, LIDAR_PCAP, INPUTS, DECISIONS, EVENTS, MANIFEST, MCAP_FILE]);
                }
            }
            Command::Replay(a) => {
                p.files = some(&[&a.route]);
                p.folders = vec![a.dir.clone()];
                p.inputs.extend([GNSS_RAW, LIDAR_PCAP, INPUTS, DECISIONS, EVENTS, MANIFEST].map(|n| a.dir.join(n)));
                p.outputs = folder(&a.out, &[DECISIONS, EVENTS]);
            }
            Command::CheckConfig { .. } | Command::Geo(_) | Command::Route(_) | Command::Doctor(_) => {}
        }
        // standard input is a stream, not a file
        let stdin = |p: &PathBuf| p.as_os_str() != "-";
        p.files.retain(stdin);
        p.inputs.extend(p.files.iter().chain(&p.folders).cloned());
        p
    }

    /// Before anything is opened or written (exit 2): every input named is there, as a file or a
    /// folder as wanted; no output is an input (through another path or a link too), and no two
    /// outputs are one file.
    fn check(&self) -> Result<(), Failure> {
        let usage = |m: String| Failure { status: Exit::Usage, error: anyhow::anyhow!(m) };
        let wanted = self.files.iter().map(|p| (p, false)).chain(self.folders.iter().map(|p| (p, true)));
        for (p, folder) in wanted {
            let kind = if folder { "folder" } else { "file" };
            match std::fs::metadata(p) {
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                    return Err(usage(format!("{}: no such {kind}", p.display())));
                }
                Ok(m) if m.is_dir() && !folder => {
                    return Err(usage(format!("{} is a folder; give a file", p.display())));
                }
                Ok(m) if !m.is_dir() && folder => return Err(usage(format!("{} is not a folder", p.display()))),
                _ => {}
            }
        }
        let inputs: Vec<&Path> = self.inputs.iter().map(PathBuf::as_path).collect();
        let outputs: Vec<&Path> = self.outputs.iter().map(PathBuf::as_path).collect();
        orchard_nav::record::atomic::check_outputs(&inputs, &outputs).status(Exit::Usage)
    }
}

fn dispatch(cli: Cli) -> Result<(), Failure> {
    let config = cli.config.as_deref();
    Paths::of(&cli.command, config).check()?;
    match cli.command {
        Command::CheckConfig { file } => cmd::check_config::run(file.as_deref().or(config)),
        Command::Geo(c) => cmd::geo::run(c, &cmd::load_config(config)?),
        Command::Route(c) => cmd::route::run(c, &cmd::load_config(config)?),
        Command::Control(c) => cmd::control::run(c, cmd::load_config(config)?),
        Command::Inspect(a) => cmd::inspect::run(&a, &cmd::load_config(config)?),
        Command::Simulate(a) => {
            refuse_config(config, "simulate", "the scenario file describes the vehicle and its devices")?;
            cmd::simulate::run(&a)
        }
        Command::SimVehicle(a) => cmd::sim_vehicle::run(&a, &cmd::load_config(config)?),
        Command::Align(a) => cmd::align::run(&a, &cmd::load_config(config)?),
        Command::Odometry(a) => cmd::odometry::run(&a, &cmd::load_config(config)?),
        Command::Evaluate(a) => {
            refuse_config(config, "evaluate", "it compares two trajectories and has no setting")?;
            cmd::evaluate::run(&a)
        }
        Command::Experiment(a) => {
            // the file checked as a configuration of its own, then its keys laid over each scenario's
            let overlay = match config {
                Some(p) => {
                    cmd::load_config(Some(p))?;
                    let text = std::fs::read_to_string(p).status(Exit::Usage)?;
                    Some(toml::from_str::<toml::Table>(&text).status(Exit::Usage)?)
                }
                None => None,
            };
            cmd::experiment::run(&a, overlay.as_ref())
        }
        Command::Run(a) => cmd::run::run(&a, cmd::load_config(config)?),
        Command::Replay(a) => cmd::replay::run(&a, cmd::load_config(config)?),
        Command::Doctor(a) => cmd::doctor::run(&a, &cmd::load_config(config)?),
    }
}

/// A command that takes no configuration says so, rather than ignoring `--config`.
fn refuse_config(config: Option<&std::path::Path>, command: &str, why: &str) -> Result<(), Failure> {
    match config {
        Some(p) => Err(Failure {
            status: Exit::Usage,
            error: anyhow::anyhow!("--config {} does not apply to `{command}`: {why}", p.display()),
        }),
        None => Ok(()),
    }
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

    #[test]
    fn an_error_chain_says_each_cause_once() {
        #[derive(Debug, thiserror::Error)]
        #[error("row 2: {0}")]
        struct Row(#[source] std::io::Error);
        let e = anyhow::Error::from(Row(std::io::Error::other("latitude 91° is outside [-90°, 90°]")))
            .context("cannot read x.csv");
        assert_eq!(describe(&e), "cannot read x.csv: row 2: latitude 91° is outside [-90°, 90°]");
    }

    #[test]
    fn lat_lon_arguments_are_checked() {
        assert_eq!(parse_lat_lon("40.1,116.2").unwrap(), GeoPoint::new(40.1, 116.2));
        assert!(parse_lat_lon("40.1").is_err());
        assert!(parse_lat_lon("95,116").is_err());
        assert!(parse_lat_lon("a,b").is_err());
    }
}
