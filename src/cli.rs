//! The command line: clap arguments → validated configuration → the library → an exit status.
//!
//! Exit status: 0 success, 1 failure while running (I/O), 2 bad usage or configuration,
//! 3 bad input data (a row, a route file).

use anyhow::Context as _;
use clap::{Args, Parser, Subcommand, ValueEnum};
use serde_json::json;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use orchard_nav::config::Config;
use orchard_nav::control::orchard::{OrchardLayout, Side};
use orchard_nav::control::pid::PidPreset;
use orchard_nav::control::waypoints::GeoRoute;
use orchard_nav::eval::report::StepResponse;
use orchard_nav::eval::report::{TrackSummary, write_step_response, write_track};
use orchard_nav::geo::csv::{forward_stream, inverse_stream};
use orchard_nav::geo::{GeoPoint, Zone, ZoneChoice};
use orchard_nav::sim::kinematic::{PlantParams, SlipParams, drive_route, step_response};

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
    config: Option<PathBuf>,
    /// Log more (-v: debug, -vv: trace). Logs go to stderr.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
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
    Inspect {
        file: PathBuf,
        /// Print one JSON object (format, counts, errors, …) instead of the text summary.
        #[arg(long)]
        json: bool,
        /// GNSS: write every decoded fix as a JSON line on stdout (the summary goes to stderr).
        /// LiDAR: write every scan as a PLY file into --scans-out.
        #[arg(long)]
        dump: bool,
        /// Folder for the PLY scans of --dump.
        #[arg(long, value_name = "DIR")]
        scans_out: Option<PathBuf>,
    },
    /// Simulate an orchard and record what every device sends: lidar.pcap, gnss.raw (the
    /// receiver's bytes with receive times), imu.csv, truth.tum and truth_lidar.tum (evo reads them),
    /// gnss_truth.csv, route.geojson, scenario.toml, map.svg, summary.json.
    ///
    /// The vehicle follows the scenario's route, steered by the path tracker on its true pose, with
    /// the scenario's slip. Deterministic: the same scenario and seed give the same bytes. Without
    /// --scenario it runs the paper's orchard (fixtures/scenarios/paper.toml, built in).
    Simulate {
        /// Scenario file (TOML; fixtures/scenarios/*.toml document every key).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Override the scenario's seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Override the scenario's duration (s); 0 runs until the route is driven.
        #[arg(long)]
        duration: Option<f64>,
    },
    /// Run the simulated vehicle live, in real time, with its devices where the daemon looks for
    /// them: the GNSS receiver on a pseudo-terminal, LiDAR packets to UDP (127.0.0.1:6699/7788 by
    /// default), the motor driver (KEYA over SLCAN) on a second pseudo-terminal. The vehicle moves
    /// at the track speeds commanded through it. Prints the terminal paths and ports, then runs
    /// until stopped (Ctrl-C, SIGTERM).
    SimVehicle {
        /// Scenario file; default: the paper's orchard.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Where the MSOP datagrams go.
        #[arg(long, default_value = "127.0.0.1:6699")]
        msop: std::net::SocketAddr,
        /// Where the DIFOP datagrams go.
        #[arg(long, default_value = "127.0.0.1:7788")]
        difop: std::net::SocketAddr,
        /// Stop after this many seconds (default: run until stopped).
        #[arg(long)]
        duration: Option<f64>,
    },
    /// Register SOURCE onto TARGET with GICP; print T_target_source and median timings.
    Align(orchard_nav::odometry::align_cmd::AlignArgs),
    /// Run the LiDAR odometer over a recording (a capture, or a folder of scans) and write the
    /// sensor's poses as TUM (evo reads them); progress on stderr, a summary on stdout.
    Odometry(orchard_nav::odometry::odometry_cmd::OdometryArgs),
    /// Compare an estimated trajectory with the truth (both TUM, e.g. `odometry`'s output and a
    /// recording's truth_lidar.tum): the estimate's first pose is put on the truth's, then position
    /// errors (APE), drift at the end in % of the distance, and relative error over segments.
    Evaluate {
        /// The true trajectory (TUM).
        truth: PathBuf,
        /// The estimate (TUM), in its own frame.
        estimate: PathBuf,
        /// Segment length of the relative error (m).
        #[arg(long, default_value_t = 10.0)]
        segment: f64,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, Subcommand)]
enum GeoCommand {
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
enum RouteCommand {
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
enum SideArg {
    Right,
    Left,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum PresetArg {
    Tuned,
    Paper,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum ModelArg {
    /// Eq. 23 exactly: the tracks follow their commands at once.
    Ideal,
    /// With the configured motor lag and acceleration limit.
    Vehicle,
}

/// Slip of the kinematic model.
#[derive(Debug, Args)]
struct SlipArgs {
    /// Mean slip of the left track (fraction of its speed lost).
    #[arg(long, default_value_t = 0.0)]
    slip_left: f64,
    /// Mean slip of the right track.
    #[arg(long, default_value_t = 0.0)]
    slip_right: f64,
    /// Standard deviation of the random slip of each track (fraction; correlation time 1 s).
    #[arg(long, default_value_t = 0.0)]
    slip_noise: f64,
    /// Standard deviation of the sideways slip velocity (m/s; correlation time 1 s).
    #[arg(long, default_value_t = 0.0)]
    side_slip: f64,
}

impl SlipArgs {
    fn params(&self) -> anyhow::Result<SlipParams> {
        for (name, v) in [("--slip-left", self.slip_left), ("--slip-right", self.slip_right)] {
            anyhow::ensure!(
                v.is_finite() && (0.0..0.9).contains(&v),
                "{name}: found {v}, expected a fraction in [0, 0.9)"
            );
        }
        for (name, v) in [("--slip-noise", self.slip_noise), ("--side-slip", self.side_slip)] {
            anyhow::ensure!(v.is_finite() && (0.0..=1.0).contains(&v), "{name}: found {v}, expected a value in [0, 1]");
        }
        Ok(SlipParams {
            left: self.slip_left,
            right: self.slip_right,
            noise_std: self.slip_noise,
            side_std_mps: self.side_slip,
            correlation_time_s: 1.0,
        })
    }
}

#[derive(Debug, Subcommand)]
enum ControlCommand {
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
struct Failure {
    status: u8,
    error: anyhow::Error,
}

trait Status<T> {
    fn status(self, status: u8) -> Result<T, Failure>;
}

impl<T, E: Into<anyhow::Error>> Status<T> for Result<T, E> {
    fn status(self, status: u8) -> Result<T, Failure> {
        self.map_err(|e| Failure { status, error: e.into() })
    }
}

/// `print!` that treats a closed stdout (`orchard-nav … | head`) as the reader having seen enough.
macro_rules! out {
    ($($arg:tt)*) => { write_stdout(&format!($($arg)*)) };
}

macro_rules! outln {
    ($($arg:tt)*) => { write_stdout(&format!("{}\n", format!($($arg)*))) };
}

fn write_stdout(text: &str) {
    let mut stdout = std::io::stdout().lock();
    match stdout.write_all(text.as_bytes()).and_then(|()| stdout.flush()) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        Err(e) => {
            eprintln!("error: cannot write to stdout: {e}");
            std::process::exit(i32::from(FAILED));
        }
    }
}

const FAILED: u8 = 1;
const BAD_CONFIG: u8 = 2;
const BAD_INPUT: u8 = 3;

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
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("error: {:#}", f.error);
            ExitCode::from(f.status)
        }
    }
}

fn load_config(path: Option<&Path>) -> Result<Config, Failure> {
    match path {
        Some(p) => Config::load(p).status(BAD_CONFIG),
        None => Ok(Config::default()),
    }
}

fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::CheckConfig { file } => {
            let file = file.or(cli.config).unwrap_or_else(|| PathBuf::from("config.toml"));
            let config = Config::load(&file).status(BAD_CONFIG)?;
            let text = toml::to_string(&config).context("cannot print the configuration").status(FAILED)?;
            outln!("# {}: valid; every key with its value, defaults filled in\n{text}", file.display());
            Ok(())
        }
        Command::Geo(cmd) => {
            let config = load_config(cli.config.as_deref())?;
            geo(cmd, &config)
        }
        Command::Route(cmd) => route(cmd),
        Command::Simulate { scenario, out, seed, duration } => simulate(scenario.as_deref(), &out, seed, duration),
        Command::SimVehicle { scenario, msop, difop, duration } => {
            let config = load_config(cli.config.as_deref())?;
            sim_vehicle(scenario.as_deref(), &config, msop, difop, duration)
        }
        Command::Inspect { file, json, dump, scans_out } => {
            let config = load_config(cli.config.as_deref())?;
            inspect(&file, json, dump, scans_out.as_deref(), &config)
        }
        Command::Control(cmd) => {
            let config = load_config(cli.config.as_deref())?;
            control(cmd, config)
        }
        Command::Odometry(args) => {
            let config = load_config(cli.config.as_deref())?;
            let run = orchard_nav::odometry::odometry_cmd::run(&args, &config.odometry, &config.lidar)
                .map_err(|e| Failure { status: e.exit_status(), error: e.into() })?;
            outln!(
                "odometry: {} poses from {} scans ({} skipped), {:.1} m travelled; {} keyframes, {} degenerate, {} failed; {:.1} ms/scan median, {:.1} max; poses in {}",
                run.poses,
                run.scans,
                run.skipped_scans,
                run.path_length_m,
                run.counts.keyframes,
                run.counts.degenerate,
                run.counts.failed,
                run.median_ms,
                run.max_ms,
                args.out.display()
            );
            Ok(())
        }
        Command::Evaluate { truth, estimate, segment, json } => evaluate(&truth, &estimate, segment, json),
        Command::Align(args) => {
            let config = load_config(cli.config.as_deref())?;
            let text = orchard_nav::odometry::align_cmd::run(&args, &config.odometry)
                .map_err(|e| Failure { status: e.exit_status(), error: e.into() })?;
            out!("{text}");
            Ok(())
        }
    }
}

fn evaluate(truth: &Path, estimate: &Path, segment: f64, json: bool) -> Result<(), Failure> {
    use orchard_nav::eval::{trajectory, tum};
    if !(segment.is_finite() && segment > 0.0) {
        return Err(anyhow::anyhow!("--segment {segment}: expected a length in metres above 0")).status(BAD_CONFIG);
    }
    let read = |p: &Path| -> Result<Vec<tum::TumPose>, Failure> {
        let text =
            std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display())).status(BAD_INPUT)?;
        let mut poses = tum::parse(&text, &p.display().to_string()).status(BAD_INPUT)?;
        poses.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
        Ok(poses)
    };
    let (t, e) = (read(truth)?, read(estimate)?);
    let f = trajectory::compare(&t, &e, segment)
        .ok_or_else(|| {
            anyhow::anyhow!(
                "fewer than two poses of {} fall within the time span of {}",
                estimate.display(),
                truth.display()
            )
        })
        .status(BAD_INPUT)?;
    if json {
        outln!("{}", serde_json::to_string(&f).status(FAILED)?);
    } else {
        outln!("{} poses over {:.1} s, {:.2} m travelled", f.poses, f.duration_s, f.distance_m);
        outln!(
            "position error: mean {:.3} m, RMSE {:.3} m, max {:.3} m; at the end {:.3} m = {:.2} % of the distance",
            f.ape_m.mean_abs,
            f.ape_m.rmse,
            f.ape_m.max_abs,
            f.final_error_m,
            f.drift_percent
        );
        if let (Some(m), Some(x)) = (f.rpe_mean_percent, f.rpe_max_percent) {
            outln!("relative error over {} m segments: mean {:.2} %, max {:.2} %", f.segment_m, m, x);
        }
    }
    Ok(())
}

fn geo(cmd: GeoCommand, config: &Config) -> Result<(), Failure> {
    let stdin = std::io::stdin().lock();
    let stdout = std::io::BufWriter::new(std::io::stdout().lock());
    let result = match cmd {
        GeoCommand::Forward { zone } => {
            let zone = match zone {
                Some(n) => ZoneChoice::Fixed(Zone::new(n).status(BAD_CONFIG)?),
                None => config.geo.zone.0,
            };
            forward_stream(stdin, stdout, zone, "<stdin>")
        }
        GeoCommand::Inverse => inverse_stream(stdin, stdout, "<stdin>"),
    };
    match result {
        Ok(_) => Ok(()),
        Err(orchard_nav::geo::csv::GeoCsvError::Io(e)) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        Err(e @ orchard_nav::geo::csv::GeoCsvError::Io(_)) => Err(e).status(FAILED),
        Err(e) => Err(e).status(BAD_INPUT),
    }
}

fn inspect(file: &Path, json: bool, dump: bool, scans_out: Option<&Path>, config: &Config) -> Result<(), Failure> {
    use orchard_nav::inspect::{FileKind, detect, inspect_gnss};
    let bytes = std::fs::read(file).with_context(|| format!("cannot read {}", file.display())).status(FAILED)?;
    let name = file.display().to_string();
    match detect(&bytes) {
        kind @ (FileKind::Pcap | FileKind::PcapNg) => {
            use orchard_nav::lidar::ply::{PlyFormat, write_ply};
            let scans_dir = match (dump, scans_out) {
                (true, Some(dir)) => {
                    std::fs::create_dir_all(dir)
                        .with_context(|| format!("cannot create {}", dir.display()))
                        .status(FAILED)?;
                    Some(dir)
                }
                (true, None) => {
                    return Err(anyhow::anyhow!("--dump of a packet capture needs --scans-out DIR")).status(BAD_CONFIG);
                }
                (false, _) => None,
            };
            let mut written = 0usize;
            let mut write_error = None;
            let report = orchard_nav::lidar::inspect::inspect_file(file, &config.lidar, None, |scan| {
                let Some(dir) = scans_dir else { return };
                if write_error.is_some() {
                    return;
                }
                let path = dir.join(format!("scan_{written:06}.ply"));
                let result = std::fs::File::create(&path)
                    .and_then(|f| write_ply(std::io::BufWriter::new(f), scan, PlyFormat::BinaryLittleEndian));
                match result {
                    Ok(()) => written += 1,
                    Err(e) => {
                        write_error = Some(anyhow::Error::from(e).context(format!("cannot write {}", path.display())))
                    }
                }
            });
            let mut report = report.with_context(|| format!("cannot read {name}")).status(BAD_INPUT)?;
            if let Some(e) = write_error {
                return Err(e).status(FAILED);
            }
            report.format = if kind == FileKind::Pcap { "pcap" } else { "pcapng" }.to_owned();
            if json {
                outln!("{}", serde_json::to_string(&report).status(FAILED)?);
            } else {
                out!("{}", report.render(&name));
            }
            if let Some(dir) = scans_dir {
                eprintln!("wrote {written} scans as PLY into {}", dir.display());
            }
            if report.counts.is_empty() {
                return Err(anyhow::anyhow!("{name}: no LiDAR packet found")).status(BAD_INPUT);
            }
            Ok(())
        }
        FileKind::ImuCsv => {
            let report = orchard_nav::inspect::inspect_imu(bytes.as_slice())
                .with_context(|| format!("cannot read {name}"))
                .status(BAD_INPUT)?;
            if json {
                outln!("{}", serde_json::to_string(&report).status(FAILED)?);
            } else {
                out!("{}", report.render(&name));
            }
            Ok(())
        }
        FileKind::GnssLog => {
            let mut out = std::io::BufWriter::new(std::io::stdout().lock());
            let mut write_error = None;
            let report = inspect_gnss(&bytes, &config.gnss, |fix| {
                if dump
                    && write_error.is_none()
                    && let Err(e) =
                        serde_json::to_writer(&mut out, fix).map_err(std::io::Error::from).and_then(|()| writeln!(out))
                {
                    write_error = Some(e);
                }
            });
            if let Some(e) = write_error {
                return Err(e).context("cannot write the fixes").status(FAILED);
            }
            out.flush().status(FAILED)?;
            let text = if json {
                format!("{}\n", serde_json::to_string(&report).status(FAILED)?)
            } else {
                report.render(&name)
            };
            if dump {
                eprint!("{text}");
            } else {
                out!("{text}");
            }
            if report.counts.is_empty() {
                return Err(anyhow::anyhow!("{name}: no GNSS sentence or packet found")).status(BAD_INPUT);
            }
            Ok(())
        }
    }
}

/// The paper's scenario, built into the binary so that `simulate` runs without any file.
const PAPER_SCENARIO: &str = include_str!("../fixtures/scenarios/paper.toml");

fn load_scenario(path: Option<&Path>) -> Result<orchard_nav::sim::scenario::Scenario, Failure> {
    use orchard_nav::sim::scenario::Scenario;
    match path {
        Some(p) => Scenario::load(p).status(BAD_CONFIG),
        None => Scenario::from_toml(PAPER_SCENARIO, Path::new("paper.toml (built in)")).status(BAD_CONFIG),
    }
}

fn simulate(scenario: Option<&Path>, out: &Path, seed: Option<u64>, duration: Option<f64>) -> Result<(), Failure> {
    let mut s = load_scenario(scenario)?;
    if let Some(seed) = seed {
        s.seed = seed;
    }
    if let Some(d) = duration {
        if !(d.is_finite() && (0.0..=86_400.0).contains(&d)) {
            return Err(anyhow::anyhow!("--duration: found {d}, expected seconds in [0, 86400]")).status(BAD_CONFIG);
        }
        s.duration_s = d;
    }
    eprintln!("simulating \"{}\" (seed {}) into {}", s.name, s.seed, out.display());
    let mut last = std::time::Instant::now();
    let summary = orchard_nav::sim::run::simulate(&s, out, &mut |p| {
        if last.elapsed() >= std::time::Duration::from_secs(2) {
            last = std::time::Instant::now();
            eprintln!(
                "  {:6.0} s simulated ({:3.0} %), {:6.1} of {:.1} m driven",
                p.simulated_s,
                100.0 * (p.progress_m / p.route_length_m.max(1e-9)),
                p.progress_m,
                p.route_length_m
            );
        }
    })
    .status(FAILED)?;
    outln!(
        "{}: {:.1} s simulated in {:.1} s ({:.1}× real time), {:.1} of {:.1} m driven{}; {} LiDAR packets, {} GNSS epochs {:?}, {} IMU samples",
        s.name,
        summary.simulated_s,
        summary.wall_s,
        summary.simulated_s / summary.wall_s.max(1e-9),
        summary.progress_m,
        summary.route_length_m,
        if summary.arrived { " (arrived)" } else { "" },
        summary.lidar_packets,
        summary.gnss_epochs,
        summary.gnss_quality,
        summary.imu_samples
    );
    for (name, bytes) in &summary.files {
        outln!("  {:<16} {:>12} bytes", name, bytes);
    }
    Ok(())
}

fn sim_vehicle(
    scenario: Option<&Path>,
    config: &Config,
    msop: std::net::SocketAddr,
    difop: std::net::SocketAddr,
    duration: Option<f64>,
) -> Result<(), Failure> {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    let s = load_scenario(scenario)?;
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, stop.clone()).context("cannot watch for Ctrl-C").status(FAILED)?;
    }
    if let Some(d) = duration {
        let stop = stop.clone();
        std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_secs_f64(d.max(0.0)));
            stop.store(true, Ordering::Relaxed);
        });
    }
    let summary = orchard_nav::sim::live::run_live(&s, &config.motor, msop, difop, &stop, &mut |e| {
        outln!("sim-vehicle: \"{}\" running in real time", s.name);
        outln!("  GNSS receiver ([gnss] port):  {}", e.gnss_tty);
        outln!("  motor driver  ([motor] port): {}  (KEYA over SLCAN)", e.motor_tty);
        outln!("  LiDAR MSOP to {}, DIFOP to {}", e.msop, e.difop);
        outln!("  stop with Ctrl-C");
    })
    .status(FAILED)?;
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

fn route(cmd: RouteCommand) -> Result<(), Failure> {
    let RouteCommand::Orchard { rows, spacing, length, start, bearing, turn_radius, side } = cmd;
    let layout = OrchardLayout {
        passes: rows,
        spacing_m: spacing,
        length_m: length,
        start,
        bearing_deg: bearing,
        turn_radius_m: turn_radius.unwrap_or(spacing / 2.0),
        side: match side {
            SideArg::Right => Side::Right,
            SideArg::Left => Side::Left,
        },
    };
    let (geo, length_m) = layout.serpentine(ZoneChoice::Auto).status(BAD_CONFIG)?;
    let properties = json!({
        "name": "orchard serpentine",
        "passes": layout.passes,
        "spacing_m": layout.spacing_m,
        "row_length_m": layout.length_m,
        "bearing_deg": layout.bearing_deg,
        "turn_radius_m": layout.turn_radius_m,
        "side": layout.side,
        "length_m": (length_m * 1000.0).round() / 1000.0,
    });
    let mut out = std::io::stdout().lock();
    out.write_all(geo.to_geojson(properties).as_bytes()).status(FAILED)?;
    tracing::info!(
        "{} passes, {} turns, {:.1} m, {} waypoints",
        layout.passes,
        layout.passes.saturating_sub(1),
        length_m,
        geo.waypoints.len()
    );
    Ok(())
}

fn plant(config: &Config, model: ModelArg, slip: SlipParams) -> PlantParams {
    let mut p = match model {
        ModelArg::Ideal => {
            PlantParams::ideal(config.vehicle.track_centre_distance_m, config.vehicle.max_track_speed_mps)
        }
        ModelArg::Vehicle => PlantParams::from_vehicle(&config.vehicle),
    };
    p.slip = slip;
    p
}

fn control(cmd: ControlCommand, mut config: Config) -> Result<(), Failure> {
    match cmd {
        ControlCommand::StepResponse { offset, out, duration, preset, model, slip } => {
            if let Some(p) = preset {
                config.control.preset = match p {
                    PresetArg::Tuned => PidPreset::Tuned,
                    PresetArg::Paper => PidPreset::Paper,
                };
            }
            let ok = offset.is_finite() && offset.abs() <= config.control.off_route_limit_m;
            if !ok {
                return Err(anyhow::anyhow!(
                    "--offset: found {offset}, expected at most control.off_route_limit_m = {} m",
                    config.control.off_route_limit_m
                ))
                .status(BAD_CONFIG);
            }
            if !(duration.is_finite() && duration > 0.0 && duration <= 3600.0) {
                return Err(anyhow::anyhow!("--duration: found {duration}, expected (0, 3600] s")).status(BAD_CONFIG);
            }
            let slip = slip.params().status(BAD_CONFIG)?;
            let samples = step_response(&config, offset, plant(&config, model, slip), duration, 1);
            let figures = StepResponse::of(&samples);
            let setup = json!({
                "offset_m": offset, "duration_s": duration, "period_ms": config.control.period_ms,
                "speed_mps": config.path.cruise_speed_mps, "gains": config.control.gains(),
                "preset": config.control.preset, "model": format!("{model:?}").to_lowercase(),
            });
            let files = write_step_response(&out, &samples, &figures, &setup).status(FAILED)?;
            let l = figures.lateral;
            let opt = |v: Option<f64>| v.map_or("never".to_owned(), |t| format!("{t:.2} s"));
            outln!(
                "step response from {offset:+.3} m: rise (10–90 %) {}, lateral overshoot {:.3} m, heading peak {:.3} rad, \
                 heading overshoot {:.3} rad, settling to ±2 cm {}, steady-state error {:.4} m",
                opt(l.rise_time_s),
                l.overshoot,
                figures.heading_peak_rad,
                figures.heading_overshoot_rad,
                opt(l.settling_time_s),
                l.steady_state
            );
            print_files(&files);
            Ok(())
        }
        ControlCommand::Track { route, out, seed, max_duration, slip, model } => {
            let default_slip =
                SlipParams { left: 0.02, right: 0.0, noise_std: 0.05, side_std_mps: 0.02, correlation_time_s: 1.0 };
            let any_slip =
                slip.slip_left != 0.0 || slip.slip_right != 0.0 || slip.slip_noise != 0.0 || slip.side_slip != 0.0;
            let slip = if any_slip { slip.params().status(BAD_CONFIG)? } else { default_slip };
            let (geo, name) = match &route {
                Some(path) => (GeoRoute::load(path).status(BAD_INPUT)?, path.display().to_string()),
                None => {
                    let (g, _) = OrchardLayout::paper_experiment().serpentine(config.geo.zone.0).status(FAILED)?;
                    (g, "the paper's orchard (built in)".to_owned())
                }
            };
            let frame = geo.start_frame(config.geo.zone.0, &name).status(BAD_INPUT)?;
            let odom_route = geo.to_route(&frame, &name).status(BAD_INPUT)?;
            tracing::info!("driving {name}: {:.1} m, {} segments", odom_route.length_m(), odom_route.segments());
            let samples = drive_route(&config, odom_route.clone(), plant(&config, model, slip), seed, max_duration);
            let summary = TrackSummary::of(&odom_route, &samples);
            let setup = json!({
                "route": name, "seed": seed, "period_ms": config.control.period_ms,
                "speed_mps": config.path.cruise_speed_mps, "gains": config.control.gains(),
                "model": format!("{model:?}").to_lowercase(),
                "slip": { "left": slip.left, "right": slip.right, "noise_std": slip.noise_std, "side_std_mps": slip.side_std_mps },
            });
            let files = write_track(&out, &odom_route, &samples, &summary, &setup).status(FAILED)?;
            match &summary.lateral_m {
                Some(s) => outln!(
                    "{}: {:.1} of {:.1} m in {:.0} s ({}); lateral deviation max {:.3} m, mean {:.3} m, std {:.3} m, RMSE {:.3} m",
                    name,
                    summary.progress_m,
                    summary.route_length_m,
                    summary.driven_s,
                    summary.final_mode,
                    s.max_abs,
                    s.mean_abs,
                    s.std_abs,
                    s.rmse
                ),
                None => outln!("{name}: nothing driven"),
            }
            print_files(&files);
            if summary.final_mode != "arrived" {
                return Err(anyhow::anyhow!("the route was not completed: {}", summary.final_mode)).status(FAILED);
            }
            Ok(())
        }
    }
}

fn print_files(files: &[PathBuf]) {
    for f in files {
        outln!("wrote {}", f.display());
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
