//! `orchard-nav control step-response|track`: the PID path tracker on the kinematic vehicle model.

use clap::{Args, Subcommand, ValueEnum};
use serde_json::json;
use std::path::{Path, PathBuf};

use orchard_nav::config::Config;
use orchard_nav::control::orchard::OrchardLayout;
use orchard_nav::control::pid::PidPreset;
use orchard_nav::eval::report::{
    STEP_RESPONSE_FILES, StepResponse, TRACK_FILES, TrackSummary, write_step_response, write_track,
};
use orchard_nav::sim::kinematic::{PlantParams, SlipParams, drive_route, step_response};

use super::common::{Command, Paths, folder, load_config, outln, print_files, some};
use super::parse::{above, number};
use crate::exit::{Exit, Failure, Status};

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

/// The PID path tracker on the kinematic vehicle model.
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

impl SlipArgs {
    /// The slip the flags ask for (each in range already), the ones not given 0; `None` when no
    /// flag is given.
    fn params(&self) -> Option<SlipParams> {
        let given = [self.slip_left, self.slip_right, self.slip_noise, self.side_slip];
        given.iter().any(Option::is_some).then(|| SlipParams {
            left: self.slip_left.unwrap_or(0.0),
            right: self.slip_right.unwrap_or(0.0),
            noise_std: self.slip_noise.unwrap_or(0.0),
            side_std_mps: self.side_slip.unwrap_or(0.0),
            correlation_time_s: 1.0,
        })
    }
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

impl Command for ControlCommand {
    fn paths(&self) -> Paths {
        match self {
            ControlCommand::StepResponse { out, .. } => {
                Paths { outputs: folder(out, &STEP_RESPONSE_FILES), ..Paths::default() }
            }
            ControlCommand::Track { route, out, .. } => {
                Paths { files: some(&[route]), outputs: folder(out, &TRACK_FILES), ..Paths::default() }
            }
        }
    }

    fn run(self, config: Option<&Path>) -> Result<(), Failure> {
        run(self, load_config(config)?)
    }
}

fn run(cmd: ControlCommand, mut config: Config) -> Result<(), Failure> {
    match cmd {
        ControlCommand::StepResponse { offset, out, duration, preset, model, slip } => {
            if let Some(p) = preset {
                config.control.preset = match p {
                    PresetArg::Robust => PidPreset::Robust,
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
                .status(Exit::Usage);
            }
            let slip = slip.params().unwrap_or_default();
            let samples = step_response(&config, offset, plant(&config, model, slip), duration, 1);
            let figures = StepResponse::of(&samples);
            let setup = json!({
                "offset_m": offset, "duration_s": duration, "period_ms": config.control.period_ms,
                "speed_mps": config.path.cruise_speed_mps, "gains": config.control.gains(),
                "preset": config.control.preset, "model": format!("{model:?}").to_lowercase(),
            });
            let files = write_step_response(&out, &samples, &figures, &setup).status(Exit::Failed)?;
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
            let slip = slip.params().unwrap_or(default_slip);
            let (geo, name) = match &route {
                Some(path) => (super::common::load_route(path, &config)?, path.display().to_string()),
                None => {
                    let (g, _) =
                        OrchardLayout::paper_experiment().serpentine(config.geo.zone.0).status(Exit::Failed)?;
                    (g, "the paper's orchard (built in)".to_owned())
                }
            };
            let odom_route = super::common::check_route(&geo, &name, &config)?;
            tracing::info!("driving {name}: {:.1} m, {} segments", odom_route.length_m(), odom_route.segments());
            let samples = drive_route(&config, odom_route.clone(), plant(&config, model, slip), seed, max_duration);
            let summary = TrackSummary::of(&odom_route, &samples);
            let setup = json!({
                "route": name, "seed": seed, "period_ms": config.control.period_ms,
                "speed_mps": config.path.cruise_speed_mps, "gains": config.control.gains(),
                "model": format!("{model:?}").to_lowercase(),
                "slip": { "left": slip.left, "right": slip.right, "noise_std": slip.noise_std, "side_std_mps": slip.side_std_mps },
            });
            let files = write_track(&out, &odom_route, &samples, &summary, &setup).status(Exit::Failed)?;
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
                return Err(anyhow::anyhow!("the route was not completed: {}", summary.final_mode))
                    .status(Exit::Failed);
            }
            Ok(())
        }
    }
}
