//! `orchard-nav simulate`: drive a scenario from start to end and record what every device sent.
//!
//! One loop at 100 Hz on simulated time: the vehicle advances under the current track command; its
//! pose goes into the truth; then every twin emits what falls due up to that instant, each asking the
//! truth for the pose at its own times (a LiDAR firing, a GNSS epoch, an IMU sample). Every 250 ms
//! the scripted driver — the project's own path tracker, steering on the true pose — sets a new
//! command. Everything runs on the manual clock of the loop, as fast as the CPU allows, and the same
//! scenario and seed give the same bytes.
//!
//! The recording folder:
//!
//! | file | content |
//! |---|---|
//! | `lidar.pcap` | MSOP to UDP 6699 and DIFOP to 7788, Ethernet/IPv4/UDP, timestamped in UTC |
//! | `gnss.raw` | the receiver's serial byte stream with receive times (`record::raw`) |
//! | `imu.csv` | the IMU's samples (`record::imu_csv`) |
//! | `truth.tum`, `truth_lidar.tum` | the true pose of the vehicle base and of the LiDAR, 100 Hz, TUM (evo reads it), orchard frame, UTC seconds |
//! | `gnss_truth.csv` | per epoch: reported quality, sky, true and reported antenna position error |
//! | `route.geojson` | the route driven, as latitude/longitude |
//! | `scenario.toml` | the scenario as run (seed and duration included) |
//! | `map.svg` | world, nets, route and the driven path coloured by GNSS quality |
//! | `summary.json` | counts, sizes, distances and times of the run |
//! | `recording.json` | the time base of the streams' stamps and their files (`record::manifest`) |

use serde::Serialize;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::gnss::{GnssSimError, ReceiverEvent, ReceiverTwin};
use super::lidar::LidarTwin;
use super::map::map_svg;
use super::route::{SimRouteError, scenario_route};
use super::scenario::Scenario;
use super::truth::TruthBuffer;
use super::vehicle::{Pose3, SimVehicle};
use super::world::{World, WorldError};
use crate::config::Config;
use crate::control::route::Route;
use crate::control::tracker::{PathTracker, TrackerMode, TrackerSettings};
use crate::control::waypoints::GeoRoute;
use crate::eval::tum::{TumPose, line as tum_line};
use crate::geo::Pose2;
use crate::lidar::sim::{LidarPacket, LidarPcapWriter, LidarSimError};
use crate::msg::FixQuality;
use crate::msg::TrackSpeeds;
use crate::record::atomic::{AtomicFile, OutputError, write_atomic};
use crate::record::{ImuCsvWriter, MANIFEST, Manifest, RawHeader, RawWriter, RecordError};
use crate::sim::imu::{ImuSimError, ImuTwin};
use crate::time::{Stamp, TimeBase};
use crate::vehicle::mounting_rotation;

/// The recording's summary: counts, sizes, distances and times of the run.
pub const SUMMARY_FILE: &str = "summary.json";

/// The files a recording holds besides `summary.json` and the manifest.
pub const RECORDING_FILES: [&str; 9] = [
    "lidar.pcap",
    "gnss.raw",
    "imu.csv",
    "truth.tum",
    "truth_lidar.tum",
    "gnss_truth.csv",
    "route.geojson",
    "scenario.toml",
    "map.svg",
];

/// Simulation step: the vehicle, the truth and the twins advance together.
pub const STEP: Duration = Duration::from_millis(10);

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    World(#[from] WorldError),
    #[error(transparent)]
    Route(#[from] SimRouteError),
    #[error(transparent)]
    Gnss(#[from] GnssSimError),
    #[error(transparent)]
    Imu(#[from] ImuSimError),
    #[error(transparent)]
    Lidar(#[from] LidarSimError),
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: {source}", path.display())]
    Record { path: PathBuf, source: RecordError },
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error("the scripted driver left the route at {x_m:.2}, {y_m:.2} (t = {t_s:.1} s)")]
    OffRoute { t_s: f64, x_m: f64, y_m: f64 },
    #[error("configuration: {0}")]
    Config(String),
    #[error("navigation: {0}")]
    Navigation(String),
}

/// Derives the seed of one part of the simulation from the scenario's seed (splitmix64), so that the
/// parts draw independent streams and adding draws to one never shifts another.
pub fn sub_seed(seed: u64, part: u64) -> u64 {
    let mut z = seed.wrapping_add(part.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// What a run did.
#[derive(Debug, Clone, Serialize)]
pub struct SimSummary {
    pub scenario: String,
    pub seed: u64,
    pub simulated_s: f64,
    pub route_length_m: f64,
    pub progress_m: f64,
    pub arrived: bool,
    pub lidar_packets: u64,
    pub gnss_epochs: u64,
    /// Epochs by reported quality.
    pub gnss_quality: BTreeMap<String, u64>,
    pub imu_samples: u64,
    pub truth_poses: u64,
    /// Bytes of each file written.
    pub files: BTreeMap<String, u64>,
    /// Wall-clock time of the run; not written to `summary.json`, which depends on the scenario and
    /// seed alone.
    #[serde(skip)]
    pub wall_s: f64,
}

/// Progress of a long run, reported about once a simulated second.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    pub simulated_s: f64,
    pub planned_s: f64,
    pub progress_m: f64,
    pub route_length_m: f64,
}

/// A file of the recording, written beside its place and renamed there once complete.
fn create(dir: &Path, name: &str) -> Result<AtomicFile, SimError> {
    AtomicFile::create(&dir.join(name)).map_err(SimError::Output)
}

/// The vehicle's configuration for the vehicle of a scenario: its chassis, its sensors' mounting
/// (the scenario's `[vehicle]` has `config.toml`'s mounting keys, the IMU at the LiDAR and the LiDAR
/// level when it leaves them out) and the route's speed.
pub fn driver_config(s: &Scenario) -> Config {
    let mut c = Config::default();
    c.vehicle.track_centre_distance_m = s.vehicle.track_centre_distance_m;
    c.vehicle.max_track_speed_mps = s.vehicle.max_track_speed_mps;
    c.vehicle.max_track_accel_mps2 = s.vehicle.max_track_accel_mps2;
    c.vehicle.motor_time_constant_s = s.vehicle.motor_time_constant_s;
    c.vehicle.antenna_position_m = s.vehicle.antenna_position_m;
    c.vehicle.lidar_position_m = s.vehicle.lidar_position_m;
    c.vehicle.lidar_rotation_deg = s.vehicle.lidar_rotation();
    c.vehicle.imu_position_m = s.vehicle.imu_position();
    c.path.cruise_speed_mps = s.route.speed_mps;
    c
}

/// A TUM line of the vehicle's pose, or of a sensor's on it: `offset_m` where it sits, `rotation` how
/// its axes are turned (none: the vehicle's).
fn tum(
    pose: &Pose3,
    start_unix_s: f64,
    offset_m: Option<&[f64; 3]>,
    rotation: Option<&nalgebra::UnitQuaternion<f64>>,
) -> String {
    let position = match offset_m {
        Some(o) => pose.transform(&nalgebra::Vector3::new(o[0], o[1], o[2])),
        None => pose.position,
    };
    let orientation = match rotation {
        Some(r) => pose.quaternion() * r,
        None => pose.quaternion(),
    };
    tum_line(&TumPose { t_s: start_unix_s + pose.stamp.as_secs_f64(), position_m: position, orientation })
}

/// What every way of running a scenario (`simulate`, `sim-vehicle`, `experiment`) starts from: the
/// world, its route, and the vehicle at the route's start with the LiDAR twin and the GNSS/INS
/// receiver twin (its IMU inside it, on the same serial line), each on its own sub-seed.
pub(crate) struct Rig {
    pub world: World,
    pub route: Route,
    pub geo_route: GeoRoute,
    pub vehicle: SimVehicle,
    pub lidar: LidarTwin,
    pub gnss: ReceiverTwin,
}

impl Rig {
    pub(crate) fn build(s: &Scenario) -> Result<Rig, SimError> {
        let world = World::build(s)?;
        let (route, geo_route) = scenario_route(s, &world)?;
        let start = route.vertices().first().map_or(Pose2::default(), |p| Pose2::new(p.x, p.y, route.start_yaw_rad()));
        let vehicle = SimVehicle::new(&s.vehicle, &world, start, Stamp::ZERO, sub_seed(s.seed, 1));
        let lidar = LidarTwin::new(s, &world, sub_seed(s.seed, 2), Stamp::ZERO)?;
        let mut gnss = ReceiverTwin::new(&s.gnss, s.vehicle.antenna_position_m, sub_seed(s.seed, 3), s.start_unix_s)?;
        let imu = ImuTwin::new(&s.imu, &world, s.vehicle.imu_position(), sub_seed(s.seed, 4))?;
        gnss.attach_imu(imu, s.imu.output_hz, s.imu.axes, sub_seed(s.seed, 3))?;
        Ok(Rig { world, route, geo_route, vehicle, lidar, gnss })
    }
}

/// Runs `s` and writes the recording into `out`.
pub fn simulate(s: &Scenario, out: &Path, progress: &mut dyn FnMut(&Progress)) -> Result<SimSummary, SimError> {
    let wall = Instant::now();
    std::fs::create_dir_all(out).map_err(|source| SimError::Io { path: out.to_owned(), source })?;
    let Rig { world, route, geo_route, mut vehicle, mut lidar, mut gnss } = Rig::build(s)?;
    let config = driver_config(s);
    let route_length_m = route.length_m();
    let mut tracker =
        PathTracker::new(route.clone(), TrackerSettings::new(&config.vehicle, &config.path, &config.control));

    let record_err = |name: &str| {
        let path = out.join(name);
        move |source| SimError::Record { path: path.clone(), source }
    };
    let mut pcap = LidarPcapWriter::new(create(out, "lidar.pcap")?, s.start_unix_s)?;
    let mut header = RawHeader::new("gnss");
    header.start_unix_s = Some(s.start_unix_s);
    header.baud = Some(s.gnss.baud);
    header.source = Some(format!("orchard-nav simulate ({}, seed {})", s.name, s.seed));
    let mut raw = RawWriter::new(create(out, "gnss.raw")?, &header).map_err(record_err("gnss.raw"))?;
    let mut imu_csv = ImuCsvWriter::new(create(out, "imu.csv")?).map_err(record_err("imu.csv"))?;
    let mut truth_tum = create(out, "truth.tum")?;
    let mut truth_lidar_tum = create(out, "truth_lidar.tum")?;
    // the LiDAR's axes on the vehicle, for its truth (none: level, as the vehicle's)
    let lidar_rotation = s.vehicle.lidar_rotation_deg.map(mounting_rotation);
    let mut gnss_truth = create(out, "gnss_truth.csv")?;
    let io = |name: &'static str| move |source| SimError::Io { path: out.join(name), source };
    writeln!(
        gnss_truth,
        "t_s,quality,sky,wrong_fix,error_east_m,error_north_m,reported_sigma_east_m,reported_sigma_north_m"
    )
    .map_err(io("gnss_truth.csv"))?;

    let planned_s = if s.duration_s > 0.0 { s.duration_s } else { 1.3 * route_length_m / s.route.speed_mps + 30.0 };
    let mut truth = TruthBuffer::new(Duration::from_secs(2));
    truth.push(vehicle.pose());
    let mut command = TrackSpeeds::ZERO;
    let mut counts = SimSummary {
        scenario: s.name.clone(),
        seed: s.seed,
        simulated_s: 0.0,
        route_length_m,
        progress_m: 0.0,
        arrived: false,
        lidar_packets: 0,
        gnss_epochs: 0,
        gnss_quality: BTreeMap::new(),
        imu_samples: 0,
        truth_poses: 0,
        files: BTreeMap::new(),
        wall_s: 0.0,
    };
    let mut driven: Vec<(f64, f64, FixQuality)> = Vec::new();
    let mut last_quality = FixQuality::NoFix;
    let control_every = (config.control.period_ms / 10).max(1);
    let mut write_error: Option<SimError> = None;
    for k in 0u64.. {
        let t = Stamp(k * STEP.as_nanos() as u64);
        if k % control_every == 0 {
            let out = tracker.step(vehicle.pose().planar());
            counts.progress_m = out.progress_m;
            match out.mode {
                TrackerMode::Arrived => {
                    counts.arrived = true;
                    break;
                }
                TrackerMode::OffRoute => {
                    let p = vehicle.pose();
                    return Err(SimError::OffRoute { t_s: t.as_secs_f64(), x_m: p.position.x, y_m: p.position.y });
                }
                _ => command = out.tracks,
            }
        }
        if s.duration_s > 0.0 && t.as_secs_f64() > s.duration_s + 1e-9 {
            break;
        }
        let pose = if k == 0 { vehicle.pose() } else { vehicle.step(&world, command, STEP.as_secs_f64()) };
        truth.push(pose);
        counts.truth_poses += 1;
        truth_tum.write_all(tum(&pose, s.start_unix_s, None, None).as_bytes()).map_err(io("truth.tum"))?;
        let lidar_line = tum(&pose, s.start_unix_s, Some(&s.vehicle.lidar_position_m), lidar_rotation.as_ref());
        truth_lidar_tum.write_all(lidar_line.as_bytes()).map_err(io("truth_lidar.tum"))?;
        let pose_at = |q: Stamp| truth.pose_at(q).unwrap_or(pose);
        lidar.run_until(t, &pose_at, &mut |p: LidarPacket| {
            counts.lidar_packets += 1;
            if let Err(e) = pcap.write(&p) {
                write_error.get_or_insert(SimError::Lidar(e));
            }
        })?;
        gnss.run_line_until(&world, t, &pose_at, &mut |event| match event {
            ReceiverEvent::Epoch(e) => {
                counts.gnss_epochs += 1;
                *counts.gnss_quality.entry(e.quality.as_str().to_owned()).or_insert(0) += 1;
                last_quality = e.quality;
                if let Err(err) = writeln!(
                    gnss_truth,
                    "{:.3},{},{:?},{},{:.4},{:.4},{:.4},{:.4}",
                    e.epoch.as_secs_f64(),
                    e.quality.as_str(),
                    e.sky,
                    e.wrong_fix,
                    e.error_m[0],
                    e.error_m[1],
                    e.reported_sigma_m[0],
                    e.reported_sigma_m[1]
                ) {
                    write_error.get_or_insert(SimError::Io { path: out.join("gnss_truth.csv"), source: err });
                }
            }
            ReceiverEvent::Bytes { stamp, bytes } => {
                if let Err(err) = raw.write(stamp, bytes) {
                    write_error.get_or_insert(SimError::Record { path: out.join("gnss.raw"), source: err });
                }
            }
            ReceiverEvent::Imu(o) => {
                counts.imu_samples += 1;
                if let Err(err) = imu_csv.write(&o.sample) {
                    write_error.get_or_insert(SimError::Record { path: out.join("imu.csv"), source: err });
                }
            }
        })?;
        if let Some(e) = write_error.take() {
            return Err(e);
        }
        if k % 10 == 0 {
            driven.push((pose.position.x, pose.position.y, last_quality));
        }
        if k % 100 == 0 {
            progress(&Progress {
                simulated_s: t.as_secs_f64(),
                planned_s,
                progress_m: counts.progress_m,
                route_length_m,
            });
        }
        counts.simulated_s = (t.as_secs_f64() * 1e3).round() / 1e3;
    }

    pcap.into_inner().commit()?;
    raw.finish().map_err(record_err("gnss.raw"))?.commit()?;
    imu_csv.finish().map_err(record_err("imu.csv"))?.commit()?;
    for w in [truth_tum, truth_lidar_tum, gnss_truth] {
        w.commit()?;
    }
    let mut as_run = s.clone();
    as_run.duration_s = counts.simulated_s;
    let files = [
        ("route.geojson", geo_route.to_geojson(serde_json::json!({ "name": s.name, "length_m": route_length_m }))),
        ("scenario.toml", toml::to_string(&as_run).unwrap_or_default()),
        ("map.svg", map_svg(&world, &route, &driven, &format!("{} — driven path by GNSS quality", s.name))),
    ];
    for (name, text) in files {
        write_atomic(&out.join(name), text.as_bytes())?;
    }
    counts.wall_s = wall.elapsed().as_secs_f64();
    for name in RECORDING_FILES {
        let meta = std::fs::metadata(out.join(name)).map_err(|source| SimError::Io { path: out.join(name), source })?;
        counts.files.insert(name.to_owned(), meta.len());
    }
    // the one time base of the three streams (pcap capture times are it + stamp; gnss.raw and imu.csv
    // hold stamps); summary.json does not list it, so that its bytes stay those of earlier recordings
    let base = TimeBase::from_unix_s(s.start_unix_s).unwrap_or(TimeBase { unix_ns_at_zero: 0 });
    let manifest = Manifest::new(
        base,
        format!("orchard-nav simulate ({}, seed {})", s.name, s.seed),
        &[("lidar", "lidar.pcap"), ("gnss", "gnss.raw"), ("imu", "imu.csv")],
    );
    write_atomic(&out.join(MANIFEST), manifest.to_json().as_bytes())?;
    let summary = serde_json::to_string_pretty(&counts).unwrap_or_default();
    write_atomic(&out.join(SUMMARY_FILE), (summary + "\n").as_bytes())?;
    Ok(counts)
}
