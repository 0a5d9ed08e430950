//! `orchard-nav replay DIR`: a recording through the navigation core ([`NavCore`]) on a manual
//! clock. Deterministic: the streams are merged by stamp and the odometer runs in the loop, so two
//! replays write the same `decisions.jsonl`.
//!
//! - A recording of `run` or of `experiment --record` (it holds `inputs.jsonl`) is replayed as the
//!   run saw it ([`Schedule::Recorded`]): its control ticks at their stamps, the odometer on exactly
//!   the scans the run's odometer took (live it may skip some) with its poses arriving when they
//!   arrived, the resets applied before the same scans, the measured track speeds, the quiet times
//!   that completed GNSS epochs. Its decisions are then the run's, line for line, and the replay says
//!   how many agree.
//! - A recording of `simulate` (no `inputs.jsonl`) is replayed the way the experiment runs
//!   ([`Schedule::Simulated`]): ticks every control period, each scan's pose a fixed latency after
//!   the scan's end, the GNSS decoder polled at its deadlines.
//!
//! Either way the receiver's IMU sentences in `gnss.raw` reach the navigator through the decoder,
//! as on the vehicle.
//!
//! Memory is bounded by the work: every stream is read record by record, and only the last few
//! scans are kept (for the odometer to find the one the run took).

use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::config::Config;
use crate::control::waypoints::GeoRoute;
use crate::gnss::source::Chunk;
use crate::lidar::pcap::Packets;
use crate::lidar::pipeline::{DatagramSource, PcapSource, SourceItem};
use crate::msg::TrackSpeeds;
use crate::nav::NavError;
use crate::nav::core::{NavCore, Schedule};
use crate::nav::journal::{DECISIONS, EVENTS, GNSS_RAW, INPUTS, Input, LIDAR_PCAP};
use crate::record::atomic::AtomicFile;
use crate::record::{RawReader, Recording};
use crate::time::Stamp;

/// Longest line of `inputs.jsonl` (a line is ~100 bytes).
const MAX_INPUT_LINE: usize = 4096;

/// How fast.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// No waiting: as fast as the odometer allows.
    Fast,
    /// This many times real time.
    Times(f64),
}

#[derive(Debug, Clone)]
pub struct ReplayOptions {
    pub dir: PathBuf,
    pub out: PathBuf,
    pub config: Config,
    pub route: GeoRoute,
    pub route_name: String,
    pub speed: Speed,
    /// Scan end → pose, for a recording without `inputs.jsonl`.
    pub odometer_latency: Duration,
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct ReplaySummary {
    pub seconds: f64,
    pub wall_s: f64,
    pub ticks: u64,
    pub fixes: u64,
    pub scans: u64,
    pub odometer_poses: u64,
    /// IMU samples from the receiver's sentences the navigator took.
    pub imu_samples: u64,
    /// Poses of the run whose scan was not in the recording (datagrams the recorder dropped).
    pub scans_not_found: u64,
    /// The run's decisions, when the recording holds them, and how many of ours are the same line.
    pub recorded_decisions: Option<u64>,
    pub same_decisions: u64,
    pub first_difference: Option<u64>,
    pub decisions_file: PathBuf,
}

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    #[error("{0}")]
    Setup(String),
    #[error("cannot write {path}: {message}")]
    Output { path: PathBuf, message: String },
}

fn input_err(path: &Path, e: impl std::fmt::Display) -> ReplayError {
    ReplayError::Input { path: path.to_owned(), message: e.to_string() }
}

/// `inputs.jsonl`, line by line.
struct Inputs {
    lines: Option<BufReader<std::fs::File>>,
    path: PathBuf,
    line_no: u64,
    buf: String,
}

impl Inputs {
    fn next(&mut self) -> Result<Option<Input>, ReplayError> {
        let Some(r) = self.lines.as_mut() else { return Ok(None) };
        self.buf.clear();
        let n = r
            .by_ref()
            .take(MAX_INPUT_LINE as u64 + 1)
            .read_line(&mut self.buf)
            .map_err(|e| input_err(&self.path, e))?;
        if n == 0 {
            return Ok(None);
        }
        self.line_no += 1;
        if n > MAX_INPUT_LINE {
            return Err(input_err(&self.path, format!("line {}: longer than {MAX_INPUT_LINE} bytes", self.line_no)));
        }
        serde_json::from_str(self.buf.trim_end())
            .map(Some)
            .map_err(|e| input_err(&self.path, format!("line {}: {e}", self.line_no)))
    }
}

enum Next {
    Gnss(Stamp, Vec<u8>),
    Datagram(crate::lidar::pipeline::Datagram),
    Input(Input),
    /// Synthesized (a recording without inputs): a control tick.
    Tick(Stamp),
}

/// Replays `options.dir`; `progress` gets the simulated seconds now and then.
pub fn replay(options: &ReplayOptions, progress: &mut dyn FnMut(f64)) -> Result<ReplaySummary, ReplayError> {
    let wall = Instant::now();
    let dir = &options.dir;
    let recording = Recording::open(dir).map_err(|e| input_err(dir, e))?;
    let time_base = recording.time_base();
    let gnss_path = recording.stream("gnss").unwrap_or_else(|| dir.join(GNSS_RAW));
    let lidar_path = recording.stream("lidar").unwrap_or_else(|| dir.join(LIDAR_PCAP));
    let decisions_path = options.out.join(DECISIONS);
    let events_path = options.out.join(EVENTS);
    let inputs_path = dir.join(INPUTS);
    let recorded_decisions_path = dir.join(DECISIONS);
    // the outputs are never one of the inputs
    crate::record::atomic::check_outputs(
        &[&gnss_path, &lidar_path, &inputs_path, &recorded_decisions_path, &dir.join(EVENTS)],
        &[&decisions_path, &events_path],
    )
    .map_err(|e| ReplayError::Setup(e.to_string()))?;

    let mut gnss = match std::fs::File::open(&gnss_path) {
        Ok(f) => Some(RawReader::new(BufReader::new(f)).map_err(|e| input_err(&gnss_path, e))?),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => return Err(input_err(&gnss_path, e)),
    };
    let mut lidar = match Packets::open(&lidar_path) {
        Ok(p) => Some(PcapSource::new(p, Some(time_base))),
        Err(crate::lidar::pcap::CaptureError::Io(e)) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => return Err(input_err(&lidar_path, e)),
    };
    let mut inputs = Inputs {
        lines: match std::fs::File::open(&inputs_path) {
            Ok(f) => Some(BufReader::new(f)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(e) => return Err(input_err(&inputs_path, e)),
        },
        path: inputs_path.clone(),
        line_no: 0,
        buf: String::new(),
    };
    let live = inputs.lines.is_some();
    let mut recorded = match std::fs::File::open(&recorded_decisions_path) {
        Ok(f) if live => Some(BufReader::new(f)),
        _ => None,
    };

    let config = &options.config;
    let schedule =
        if live { Schedule::Recorded } else { Schedule::Simulated { odometer_latency: options.odometer_latency } };
    let mut core = NavCore::new(config, options.route.clone(), &options.route_name, Some(time_base), schedule)
        .map_err(ReplayError::Setup)?;
    let period = Duration::from_millis(config.control.period_ms);

    let out_err =
        |path: &Path, e: &dyn std::fmt::Display| ReplayError::Output { path: path.to_owned(), message: e.to_string() };
    std::fs::create_dir_all(&options.out).map_err(|e| out_err(&options.out, &e))?;
    let mut decisions = AtomicFile::create(&decisions_path).map_err(|e| out_err(&decisions_path, &e))?;
    let mut events = AtomicFile::create(&events_path).map_err(|e| out_err(&events_path, &e))?;
    let mut summary = ReplaySummary { decisions_file: decisions_path.clone(), ..ReplaySummary::default() };

    let mut head_gnss: Option<(Stamp, Vec<u8>)> = None;
    let mut head_lidar: Option<crate::lidar::pipeline::Datagram> = None;
    let mut head_input: Option<Input> = None;
    let mut gnss_done = gnss.is_none();
    let mut lidar_done = lidar.is_none();
    let mut inputs_done = !live;
    let mut next_tick: Option<Stamp> = None;
    let mut first: Option<Stamp> = None;
    let mut last_progress = Instant::now();
    let mut recorded_line = String::new();
    let paced_start = Instant::now();

    loop {
        if head_gnss.is_none() && !gnss_done {
            match gnss.as_mut().map(|g| g.next_record()).transpose().map_err(|e| input_err(&gnss_path, e))?.flatten() {
                Some(r) => head_gnss = Some((r.stamp, r.bytes)),
                None => gnss_done = true,
            }
        }
        while head_lidar.is_none() && !lidar_done {
            match lidar.as_mut().map(|l| l.next_item()).transpose().map_err(|e| input_err(&lidar_path, e))? {
                Some(SourceItem::Datagram(d)) => head_lidar = Some(d),
                Some(SourceItem::NotUdp(_) | SourceItem::Idle) => {}
                Some(SourceItem::End) | None => lidar_done = true,
            }
        }
        if head_input.is_none() && !inputs_done {
            match inputs.next()? {
                Some(i) => head_input = Some(i),
                None => inputs_done = true,
            }
        }
        // the earliest of what is waiting
        let mut best: Option<(Stamp, u8)> = None;
        fn consider(best: &mut Option<(Stamp, u8)>, t: Stamp, k: u8) {
            if best.is_none_or(|(b, _)| t < b) {
                *best = Some((t, k));
            }
        }
        if let Some((t, _)) = &head_gnss {
            consider(&mut best, *t, 0);
        }
        if let Some(d) = &head_lidar {
            consider(&mut best, d.stamp, 1);
        }
        if let Some(i) = &head_input {
            consider(&mut best, Stamp(i.t_ns()), 2);
        }
        if !live && best.is_some() {
            if first.is_none() {
                first = best.map(|b| b.0);
            }
            let tick = *next_tick.get_or_insert(first.unwrap_or(Stamp::ZERO));
            consider(&mut best, tick, 3);
        }
        let Some((t, k)) = best else { break };
        let next = match k {
            0 => head_gnss.take().map(|(t, b)| Next::Gnss(t, b)),
            1 => head_lidar.take().map(Next::Datagram),
            2 => head_input.take().map(Next::Input),
            _ => Some(Next::Tick(t)),
        };
        let Some(next) = next else { break };
        if let Speed::Times(x) = options.speed {
            let since = t.saturating_since(first.unwrap_or(t)).as_secs_f64() / x.max(1e-3);
            let wait = Duration::from_secs_f64(since).saturating_sub(paced_start.elapsed());
            if !wait.is_zero() {
                std::thread::sleep(wait);
            }
        }
        if first.is_none() {
            first = Some(t);
        }
        summary.seconds = t.saturating_since(first.unwrap_or(t)).as_secs_f64();
        // a recording of `simulate`: what the core does by itself comes first (epochs completed at
        // their deadlines, scans' poses falling due)
        core.poll_until(t);
        let setup = |e: NavError| ReplayError::Setup(e.to_string());
        match next {
            Next::Gnss(t, bytes) => {
                let t = core.admit(t);
                core.gnss(&Chunk::Bytes(t, bytes)).map_err(setup)?;
            }
            Next::Datagram(d) => {
                let d = crate::lidar::pipeline::Datagram { stamp: core.admit(d.stamp), ..d };
                core.datagram(&d);
            }
            Next::Tick(t) => {
                let t = core.admit(t);
                next_tick = Some(t.saturating_add(period));
                tick(&mut core, t, &mut decisions, &mut events, &decisions_path, &mut summary)?;
            }
            Next::Input(i) => match i {
                Input::Quiet { t_ns } => {
                    let t = core.admit(Stamp(t_ns));
                    core.gnss(&Chunk::Quiet(t)).map_err(setup)?;
                }
                Input::GnssEnd { t_ns } => {
                    let t = core.admit(Stamp(t_ns));
                    core.gnss(&Chunk::End(t)).map_err(setup)?;
                }
                Input::Tracks { t_ns, left_mps, right_mps } => {
                    let t = core.admit(Stamp(t_ns));
                    core.tracks(t, TrackSpeeds { left_mps, right_mps });
                }
                Input::Odom { t_ns, scan_end_ns, anchor, resets } => {
                    core.admit(Stamp(t_ns));
                    core.odom_recorded(scan_end_ns, anchor, resets);
                }
                Input::Tick { t_ns } => {
                    let t = core.admit(Stamp(t_ns));
                    let line = tick(&mut core, t, &mut decisions, &mut events, &decisions_path, &mut summary)?;
                    if let Some(r) = recorded.as_mut() {
                        recorded_line.clear();
                        if r.by_ref().take(MAX_INPUT_LINE as u64).read_line(&mut recorded_line).unwrap_or(0) > 0 {
                            *summary.recorded_decisions.get_or_insert(0) += 1;
                            if recorded_line.trim_end() == line {
                                summary.same_decisions += 1;
                            } else if summary.first_difference.is_none() {
                                summary.first_difference = Some(summary.ticks);
                            }
                        }
                    }
                }
            },
        }
        if last_progress.elapsed() >= Duration::from_secs(5) {
            last_progress = Instant::now();
            progress(summary.seconds);
        }
    }
    let counts = core.counts();
    summary.fixes = counts.fixes;
    summary.scans = counts.scans;
    summary.odometer_poses = counts.odometer_poses;
    summary.imu_samples = counts.imu_samples;
    summary.scans_not_found = counts.scans_not_found;
    decisions.commit().map_err(|e| out_err(&decisions_path, &e))?;
    events.commit().map_err(|e| out_err(&events_path, &e))?;
    summary.wall_s = wall.elapsed().as_secs_f64();
    Ok(summary)
}

fn tick(
    core: &mut NavCore,
    t: Stamp,
    decisions: &mut AtomicFile,
    events: &mut AtomicFile,
    path: &Path,
    summary: &mut ReplaySummary,
) -> Result<String, ReplayError> {
    let out = core.tick(t);
    summary.ticks += 1;
    let line = out.decision.to_line();
    let err = |e: std::io::Error| ReplayError::Output { path: path.to_owned(), message: e.to_string() };
    writeln!(decisions, "{line}").map_err(err)?;
    for e in &out.events {
        writeln!(events, "{}", serde_json::to_string(e).unwrap_or_default()).map_err(err)?;
    }
    Ok(line)
}
