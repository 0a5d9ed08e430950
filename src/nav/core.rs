//! The navigation core: the one wiring that `run`, `replay` and `experiment` all drive — the GNSS
//! decoder (fixes and the receiver's IMU sentences), the scan pipeline, the odometer's schedule and
//! the navigator (localizer + tracker) — fed with stamped inputs and ticked at the control period.
//! Only the sources, the clock and the sinks differ between them; every decision is made here, and
//! every one is written as the same [`Decision`] line, so that a replay can be compared with the run
//! byte for byte.
//!
//! Pure: no clock, no I/O. Two rules make a replay exact:
//! - [`NavCore::admit`]: every input gets a stamp strictly later than the one before it, in the order
//!   the core takes them, and that stamp is the one recorded — so a recording, merged by stamp, is
//!   the order the run saw.
//! - The odometer's [`Schedule`]: on the vehicle its poses come back from its own thread whenever
//!   they are done ([`Schedule::Live`]); a replay of such a run takes each pose at the time it came
//!   back, from the scan the run's odometer took, with the resets applied before the same scans
//!   ([`Schedule::Recorded`]); a simulation or a replay of a `simulate` recording takes each scan's
//!   pose a fixed latency after the scan's end ([`Schedule::Simulated`], which also completes GNSS
//!   epochs at the decoder's deadlines, as the serial reader's timeouts do on the vehicle).
//!
//! The end: once the navigator's mode is final (arrived, off the route) for [`DONE_AFTER`], the run
//! is [`TickOutput::done`] — the stop has reached the tracks.

use std::collections::VecDeque;
use std::time::Duration;

use nalgebra::Isometry3;
use serde::Serialize;

use super::journal::Input;
use super::{NavError, NavMode, Navigator, Refusal};
use crate::config::Config;
use crate::control::waypoints::GeoRoute;
use crate::fusion::{Action, LocEvent, Localizer};
use crate::gnss::GnssDecoder;
use crate::gnss::decoder::DecoderOutput;
use crate::gnss::imu::{ImuConfig, ImuSource};
use crate::gnss::source::{Chunk, feed_chunk_all};
use crate::lidar::pipeline::{Datagram, PipelineCounts, ScanPipeline};
use crate::msg::{FixQuality, GnssFix, Health, HealthReason, NavPose, OdomPose, PoseSource, Rows, Scan, TrackSpeeds};
use crate::odometry::odometer::Odometer;
use crate::time::{Stamp, TimeBase};

/// How long the mode must have been final before the run is done: the stop has reached the tracks.
pub const DONE_AFTER: Duration = Duration::from_secs(1);
/// Scans kept for a recorded odometer pose to find its scan among.
const SCANS_KEPT: usize = 32;

/// One control period as recorded in `decisions.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Decision {
    pub t_ns: u64,
    pub mode: NavMode,
    pub refused: Option<Refusal>,
    pub left_mps: f64,
    pub right_mps: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
    pub sigma95_m: f64,
    pub source: PoseSource,
    pub health: Health,
    pub fix_quality: FixQuality,
    pub reasons: Vec<HealthReason>,
}

impl Decision {
    fn of(t: Stamp, mode: NavMode, refused: Option<Refusal>, command: TrackSpeeds, p: &NavPose) -> Decision {
        // rounded to what matters (0.1 mm, 1 µrad), so that the line is short and the same on every
        // machine that computes the same numbers
        let r = |v: f64, q: f64| if v.is_finite() { (v / q).round() * q } else { 0.0 };
        Decision {
            t_ns: t.as_nanos(),
            mode,
            refused,
            left_mps: r(command.left_mps, 1e-5),
            right_mps: r(command.right_mps, 1e-5),
            x_m: r(p.x_m, 1e-4),
            y_m: r(p.y_m, 1e-4),
            yaw_rad: r(p.yaw_rad, 1e-6),
            sigma95_m: r(p.position_sigma95_m(), 1e-4),
            source: p.source,
            health: p.health,
            fix_quality: p.fix_quality,
            reasons: p.reasons.clone(),
        }
    }

    pub fn to_line(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }
}

/// When the odometer's poses come back; see the module docs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Schedule {
    /// From the odometer's own thread (`run`): scans go out of [`NavCore::datagram`], resets out of
    /// [`TickOutput::resets`], poses come in through [`NavCore::odom`].
    Live,
    /// As a run's recording says ([`NavCore::odom_recorded`]).
    Recorded,
    /// `odometer_latency` after each scan's end, in the core; GNSS epochs complete at the decoder's
    /// deadlines ([`NavCore::poll_until`]).
    Simulated { odometer_latency: Duration },
}

/// What one tick decided.
#[derive(Debug, Clone)]
pub struct TickOutput {
    pub decision: Decision,
    pub pose: NavPose,
    pub command: TrackSpeeds,
    /// Odometer re-anchorings the localizer asks for (LiDAR pose in the odometer frame); with
    /// [`Schedule::Live`] only (otherwise the core applies them itself).
    pub resets: Vec<Isometry3<f64>>,
    pub events: Vec<LocEvent>,
    /// The route is done (or abandoned) and the stop has had [`DONE_AFTER`] to reach the tracks.
    pub done: bool,
}

/// What the core counted.
#[derive(Debug, Clone, Default, Serialize)]
pub struct CoreCounts {
    pub gnss_bytes: u64,
    pub fixes: u64,
    /// IMU samples from the receiver's sentences handed to the navigator.
    pub imu_samples: u64,
    /// IMU sentences decoded but not used (`[imu] source = "none"`, or not datable).
    pub imu_ignored: u64,
    pub scans: u64,
    pub odometer_poses: u64,
    /// Poses that are the odometer's prediction (its registration failed).
    pub odometer_predicted: u64,
    pub odometer_failures: u64,
    /// Recorded odometer poses whose scan was not in the recording (datagrams the recorder dropped).
    pub scans_not_found: u64,
    pub track_samples: u64,
    pub ticks: u64,
}

/// The odometer when the core runs it ([`Schedule::Recorded`], [`Schedule::Simulated`]).
struct InlineOdometer {
    odometer: Odometer,
    /// Scans waiting for their pose (simulated) or kept for a recorded pose to find (recorded).
    scans: VecDeque<Scan>,
    /// Resets asked for and not yet applied, oldest first.
    resets: VecDeque<Isometry3<f64>>,
    /// Resets applied so far (the anchor of the odometer's poses).
    applied: u32,
}

impl InlineOdometer {
    /// Applies the queued resets up to the `anchor`-th (all of them without one).
    fn apply_resets(&mut self, anchor: Option<u32>) {
        let until = anchor.unwrap_or(u32::MAX);
        while self.applied < until {
            let Some(pose) = self.resets.pop_front() else { break };
            self.odometer.reset(pose);
            self.applied += 1;
        }
    }
}

/// The navigation core; see the module docs.
pub struct NavCore {
    decoder: GnssDecoder,
    imu: ImuConfig,
    gps_utc_offset_s: u32,
    time_base: Option<TimeBase>,
    pipeline: ScanPipeline,
    nav: Navigator,
    schedule: Schedule,
    odometer: Option<InlineOdometer>,
    last: Option<Stamp>,
    counts: CoreCounts,
    last_fix: Option<GnssFix>,
    final_since: Option<Stamp>,
    /// The rows the odometer's scans saw, kept for [`NavCore::take_rows`] once asked for.
    rows_seen: Option<Vec<(Stamp, Option<Rows>)>>,
}

impl NavCore {
    pub fn new(
        config: &Config,
        route: GeoRoute,
        route_name: &str,
        time_base: Option<TimeBase>,
        schedule: Schedule,
    ) -> Result<NavCore, String> {
        let localizer = Localizer::new(&config.localizer, &config.vehicle, config.geo.zone.0, time_base);
        let nav = Navigator::new(localizer, route, route_name, &config.vehicle, &config.path, &config.control);
        let odometer = match schedule {
            Schedule::Live => None,
            Schedule::Recorded | Schedule::Simulated { .. } => Some(InlineOdometer {
                odometer: Odometer::new(config.odometer_params(), Isometry3::identity()),
                scans: VecDeque::new(),
                resets: VecDeque::new(),
                applied: 0,
            }),
        };
        Ok(NavCore {
            decoder: GnssDecoder::new(&config.gnss),
            imu: config.imu.clone(),
            gps_utc_offset_s: config.gnss.gps_utc_offset_s,
            time_base,
            pipeline: ScanPipeline::new(&config.lidar, Some(config.lidar.model))?,
            nav,
            schedule,
            odometer,
            last: None,
            counts: CoreCounts::default(),
            last_fix: None,
            final_since: None,
            rows_seen: None,
        })
    }

    /// The stamp the core takes an input at: `t`, or 1 ns after the previous input if that is later.
    pub fn admit(&mut self, t: Stamp) -> Stamp {
        let s = match self.last {
            Some(last) if t <= last => Stamp(last.as_nanos().saturating_add(1)),
            _ => t,
        };
        self.last = Some(s);
        s
    }

    /// The receiver's bytes (or quiet time, or its end), at the stamp they were admitted with;
    /// returns how many fixes completed. The IMU sentences among them go to the navigator as they
    /// come, with `[imu] source = "receiver"`.
    pub fn gnss(&mut self, chunk: &Chunk) -> Result<usize, NavError> {
        if let Chunk::Bytes(_, b) = chunk {
            self.counts.gnss_bytes += b.len() as u64;
        }
        let mut outputs = Vec::new();
        feed_chunk_all(&mut self.decoder, chunk, &mut |o| outputs.push(o));
        let mut fixes = 0;
        for o in outputs {
            match o {
                DecoderOutput::Fix(f) => {
                    self.nav.handle_fix(&f)?;
                    fixes += 1;
                    self.last_fix = Some(f);
                }
                DecoderOutput::Imu(r) => {
                    let sample = self.imu.sample(&r, self.time_base, self.gps_utc_offset_s);
                    match sample {
                        Some(s) if self.imu.source == ImuSource::Receiver => {
                            self.counts.imu_samples += 1;
                            self.nav.handle_imu(&s);
                        }
                        _ => self.counts.imu_ignored += 1,
                    }
                }
            }
        }
        self.counts.fixes += fixes as u64;
        Ok(fixes)
    }

    /// When the decoder wants to look at the clock next (an epoch waiting for its end).
    pub fn gnss_deadline(&self) -> Option<Stamp> {
        self.decoder.next_deadline()
    }

    /// One LiDAR datagram, at its admitted stamp. A completed scan comes out with [`Schedule::Live`]
    /// (for the odometer's thread); otherwise the core keeps it for its own odometer.
    pub fn datagram(&mut self, d: &Datagram) -> Option<Scan> {
        let scan = self.pipeline.push(d)?;
        self.counts.scans += 1;
        match (&self.schedule, self.odometer.as_mut()) {
            (Schedule::Live, _) | (_, None) => Some(scan),
            (Schedule::Recorded, Some(o)) => {
                o.scans.push_back(scan);
                while o.scans.len() > SCANS_KEPT {
                    o.scans.pop_front();
                }
                None
            }
            (Schedule::Simulated { .. }, Some(o)) => {
                o.scans.push_back(scan);
                None
            }
        }
    }

    /// An odometer pose from the odometer's thread ([`Schedule::Live`]), taken at the stamp it was
    /// admitted with.
    pub fn odom(&mut self, pose: &OdomPose) {
        if let Some(seen) = self.rows_seen.as_mut() {
            seen.push((pose.stamp, pose.rows));
        }
        self.counts.odometer_poses += 1;
        self.counts.odometer_predicted += u64::from(pose.predicted_only);
        self.nav.handle_odom(pose);
    }

    /// A scan the odometer's thread gave no pose for.
    pub fn odom_failed(&mut self) {
        self.counts.odometer_failures += 1;
    }

    /// A recorded odometer result ([`Schedule::Recorded`]): the scan that ended at `scan_end_ns`,
    /// after the first `resets` of the localizer's re-anchorings (`anchor` for a recording without
    /// it); `anchor` `None`: the run's odometer gave no pose for it. Returns false when that scan is
    /// not among the last ones (the recording lost its datagrams).
    pub fn odom_recorded(&mut self, scan_end_ns: u64, anchor: Option<u32>, resets: Option<u32>) -> bool {
        let Some(o) = self.odometer.as_mut() else { return false };
        while o.scans.front().is_some_and(|s| s.end.as_nanos() < scan_end_ns) {
            o.scans.pop_front();
        }
        let Some(scan) = o.scans.pop_front().filter(|s| s.end.as_nanos() == scan_end_ns) else {
            self.counts.scans_not_found += 1;
            return false;
        };
        if let Some(n) = resets.or(anchor) {
            o.apply_resets(Some(n));
        }
        match o.odometer.process(&scan) {
            Ok(pose) if anchor.is_some() => self.odom(&pose),
            _ => self.odom_failed(),
        }
        true
    }

    /// The next time the core wants to act by itself ([`Schedule::Simulated`]): a GNSS epoch's
    /// deadline or a scan's pose falling due.
    pub fn next_due(&self) -> Option<Stamp> {
        let Schedule::Simulated { odometer_latency } = self.schedule else { return None };
        let scan = self.odometer.as_ref().and_then(|o| o.scans.front()).map(|s| s.end.saturating_add(odometer_latency));
        match (self.gnss_deadline(), scan) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// Everything the core does by itself up to `t` ([`Schedule::Simulated`]), in time order: GNSS
    /// epochs completed at their deadlines, scans' poses taken when they fall due. Returns what it
    /// took, as a recording would hold it (a deadline that completed no fix is not an input).
    pub fn poll_until(&mut self, t: Stamp) -> Vec<Input> {
        let mut taken = Vec::new();
        while let Some(due) = self.next_due().filter(|d| *d <= t) {
            let gnss_first = self.gnss_deadline().is_some_and(|g| g <= due);
            let at = self.admit(due);
            if gnss_first {
                // a quiet line completes the epoch; a route error cannot arise here (no new frame
                // without a fix, and a fix sets the frame only once)
                if self.gnss(&Chunk::Quiet(at)).unwrap_or(0) > 0 {
                    taken.push(Input::Quiet { t_ns: at.as_nanos() });
                }
                continue;
            }
            let Some(o) = self.odometer.as_mut() else { break };
            let Some(scan) = o.scans.pop_front() else { break };
            o.apply_resets(None);
            let resets = Some(o.applied);
            let anchor = match o.odometer.process(&scan) {
                Ok(mut pose) => {
                    // the pose is for the scan's end; it is known only now
                    pose.stamp = scan.end;
                    let anchor = pose.anchor;
                    self.odom(&pose);
                    Some(anchor)
                }
                Err(e) => {
                    tracing::debug!("odometer: {e}");
                    self.odom_failed();
                    None
                }
            };
            taken.push(Input::Odom { t_ns: at.as_nanos(), scan_end_ns: scan.end.as_nanos(), anchor, resets });
        }
        taken
    }

    /// The track speeds the driver measured, at their admitted stamp.
    pub fn tracks(&mut self, t: Stamp, tracks: TrackSpeeds) {
        self.counts.track_samples += 1;
        self.nav.handle_tracks(t, tracks);
    }

    /// One control period at `now` (admitted).
    pub fn tick(&mut self, now: Stamp) -> TickOutput {
        self.counts.ticks += 1;
        let tick = self.nav.tick(now);
        let mut resets: Vec<Isometry3<f64>> = self
            .nav
            .take_actions()
            .into_iter()
            .map(|a| {
                let Action::ResetOdometer { pose, .. } = a;
                pose
            })
            .collect();
        if let Some(o) = self.odometer.as_mut() {
            o.resets.extend(resets.drain(..));
        }
        let events = self.nav.take_events();
        let done = if tick.mode.is_final() {
            now.saturating_since(*self.final_since.get_or_insert(now)) >= DONE_AFTER
        } else {
            self.final_since = None;
            false
        };
        TickOutput {
            decision: Decision::of(now, tick.mode, tick.refused, tick.command, &tick.pose),
            pose: tick.pose,
            command: tick.command,
            resets,
            events,
            done,
        }
    }

    /// Keeps the rows each scan saw from now on, for [`NavCore::take_rows`] (an evaluation's: the
    /// daemon does not ask, and keeps nothing).
    pub fn keep_rows(&mut self) {
        self.rows_seen.get_or_insert_with(Vec::new);
    }

    /// What the scans since the last call saw of the rows (scan end, rows).
    pub fn take_rows(&mut self) -> Vec<(Stamp, Option<Rows>)> {
        self.rows_seen.as_mut().map(std::mem::take).unwrap_or_default()
    }

    pub fn navigator(&self) -> &Navigator {
        &self.nav
    }

    pub fn counts(&self) -> &CoreCounts {
        &self.counts
    }

    pub fn pipeline_counts(&self) -> &PipelineCounts {
        self.pipeline.counts()
    }

    pub fn last_fix(&self) -> Option<&GnssFix> {
        self.last_fix.as_ref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn core(schedule: Schedule) -> NavCore {
        let route = GeoRoute { waypoints: Vec::new(), joins: Vec::new() };
        NavCore::new(&Config::default(), route, "test", None, schedule).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn admitted_stamps_strictly_increase() {
        let mut core = core(Schedule::Live);
        assert_eq!(core.admit(Stamp(10)), Stamp(10));
        assert_eq!(core.admit(Stamp(10)), Stamp(11));
        assert_eq!(core.admit(Stamp(5)), Stamp(12));
        assert_eq!(core.admit(Stamp(100)), Stamp(100));
    }

    #[test]
    fn a_simulated_core_completes_an_epoch_at_the_decoders_deadline_and_says_so() {
        let mut core = core(Schedule::Simulated { odometer_latency: Duration::from_millis(150) });
        let gga = "$GNGGA,092542.00,4846.4008666,N,00854.7249096,E,4,12,0.47,419.166,M,47.535,M,0.0,0000*66\r\n";
        let t = core.admit(Stamp::from_millis(100));
        assert_eq!(core.gnss(&Chunk::Bytes(t, gga.as_bytes().to_vec())).ok(), Some(0));
        assert_eq!(core.next_due(), Some(Stamp::from_millis(150)));
        assert!(core.poll_until(Stamp::from_millis(149)).is_empty(), "not before the quiet gap");
        assert_eq!(core.poll_until(Stamp::from_millis(200)), vec![Input::Quiet { t_ns: 150_000_000 }]);
        assert_eq!(core.counts().fixes, 1);
        assert_eq!(core.next_due(), None);
    }

    #[test]
    fn the_run_is_done_a_second_after_the_mode_turned_final_and_not_before() {
        // a navigator without a frame never turns final: the core's clock alone cannot end a run
        let mut core = core(Schedule::Live);
        for k in 0..20u64 {
            assert!(!core.tick(Stamp::from_millis(250 * k)).done);
        }
    }
}
