//! The wiring every way of running the vehicle shares: the GNSS decoder, the scan pipeline, the
//! navigator (localizer + tracker) — fed with stamped inputs, ticked at the control period. `run`
//! feeds it from the devices on the system clock, `replay` from a recording on a manual clock; both
//! write the same [`Decision`] lines, so a replay can be compared with the run byte for byte.
//!
//! Pure: no clock, no I/O. The one rule that makes a replay exact is [`NavCore::admit`]: every input
//! gets a stamp strictly later than the one before it, in the order the core takes them, and that
//! stamp is the one recorded — so a recording, merged by stamp, is the order the run saw.

use serde::Serialize;

use crate::config::Config;
use crate::control::waypoints::GeoRoute;
use crate::fusion::{Action, LocEvent, Localizer};
use crate::gnss::GnssDecoder;
use crate::gnss::source::{Chunk, feed_chunk};
use crate::lidar::pipeline::{Datagram, PipelineCounts, ScanPipeline};
use crate::msg::{FixQuality, GnssFix, Health, HealthReason, NavPose, OdomPose, PoseSource, Scan, TrackSpeeds};
use crate::nav::{NavError, NavMode, Navigator, Refusal};
use crate::time::{Stamp, TimeBase};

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

/// What one tick decided.
#[derive(Debug, Clone)]
pub struct TickOutput {
    pub decision: Decision,
    pub pose: NavPose,
    pub command: TrackSpeeds,
    /// Odometer re-anchorings the localizer asks for (LiDAR pose in the odometer frame).
    pub resets: Vec<nalgebra::Isometry3<f64>>,
    pub events: Vec<LocEvent>,
}

/// What the core counted.
#[derive(Debug, Clone, Default, Serialize)]
pub struct CoreCounts {
    pub gnss_bytes: u64,
    pub fixes: u64,
    pub scans: u64,
    pub odometer_poses: u64,
    pub odometer_failures: u64,
    pub track_samples: u64,
    pub ticks: u64,
}

/// The shared wiring; see the module docs.
pub struct NavCore {
    decoder: GnssDecoder,
    pipeline: ScanPipeline,
    nav: Navigator,
    last: Option<Stamp>,
    counts: CoreCounts,
    last_fix: Option<GnssFix>,
}

impl NavCore {
    pub fn new(
        config: &Config,
        route: GeoRoute,
        route_name: &str,
        time_base: Option<TimeBase>,
    ) -> Result<NavCore, String> {
        let localizer = Localizer::new(&config.localizer, &config.vehicle, config.geo.zone.0, time_base);
        let nav = Navigator::new(localizer, route, route_name, &config.vehicle, &config.path, &config.control);
        Ok(NavCore {
            decoder: GnssDecoder::new(&config.gnss),
            pipeline: ScanPipeline::new(&config.lidar, Some(config.lidar.model))?,
            nav,
            last: None,
            counts: CoreCounts::default(),
            last_fix: None,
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

    /// The receiver's bytes (or quiet time); returns how many fixes completed.
    pub fn gnss(&mut self, chunk: &Chunk) -> Result<usize, NavError> {
        if let Chunk::Bytes(_, b) = chunk {
            self.counts.gnss_bytes += b.len() as u64;
        }
        let mut fixes = Vec::new();
        feed_chunk(&mut self.decoder, chunk, &mut |f| fixes.push(f));
        for f in &fixes {
            self.nav.handle_fix(f)?;
        }
        self.counts.fixes += fixes.len() as u64;
        let n = fixes.len();
        if let Some(f) = fixes.pop() {
            self.last_fix = Some(f);
        }
        Ok(n)
    }

    /// When the decoder wants to look at the clock next (an epoch waiting for its end).
    pub fn gnss_deadline(&self) -> Option<Stamp> {
        self.decoder.next_deadline()
    }

    /// One LiDAR datagram; a completed scan comes out.
    pub fn datagram(&mut self, d: &Datagram) -> Option<Scan> {
        let scan = self.pipeline.push(d);
        self.counts.scans += u64::from(scan.is_some());
        scan
    }

    /// An odometer pose, taken at the stamp it was admitted with.
    pub fn odom(&mut self, pose: &OdomPose) {
        self.counts.odometer_poses += 1;
        self.nav.handle_odom(pose);
    }

    pub fn odom_failed(&mut self) {
        self.counts.odometer_failures += 1;
    }

    /// The track speeds the driver measured.
    pub fn tracks(&mut self, t: Stamp, tracks: TrackSpeeds) {
        self.counts.track_samples += 1;
        self.nav.handle_tracks(t, tracks);
    }

    /// One control period at `now`.
    pub fn tick(&mut self, now: Stamp) -> TickOutput {
        self.counts.ticks += 1;
        let tick = self.nav.tick(now);
        let resets = self
            .nav
            .take_actions()
            .into_iter()
            .map(|a| {
                let Action::ResetOdometer { pose, .. } = a;
                pose
            })
            .collect();
        let events = self.nav.take_events();
        TickOutput {
            decision: Decision::of(now, tick.mode, tick.refused, tick.command, &tick.pose),
            pose: tick.pose,
            command: tick.command,
            resets,
            events,
        }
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

    #[test]
    fn admitted_stamps_strictly_increase() {
        let config = Config::default();
        let route = GeoRoute { waypoints: Vec::new(), joins: Vec::new() };
        let mut core = NavCore::new(&config, route, "test", None).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(core.admit(Stamp(10)), Stamp(10));
        assert_eq!(core.admit(Stamp(10)), Stamp(11));
        assert_eq!(core.admit(Stamp(5)), Stamp(12));
        assert_eq!(core.admit(Stamp(100)), Stamp(100));
    }
}
