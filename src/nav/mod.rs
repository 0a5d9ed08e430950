//! The navigation core that every way of running the vehicle shares (the daemon, a replay, the
//! experiment): [`core::NavCore`] takes the devices' stamped inputs, [`journal`] is what a run
//! records of them, [`view`] what it shows of itself to Foxglove, [`supervisor`] is what the daemon
//! decides about itself; and, in this file, the navigator — the localizer's pose into the path
//! tracker, once per control period, and the row ends back into the localizer.
//!
//! Pure: messages in with their stamps, [`Navigator::tick`] at the control period with the time,
//! track speeds and a report out. Nothing reads a clock.
//!
//! - The route (latitude/longitude) is put into the navigation frame when the localizer sets it up;
//!   until then the vehicle waits (zero speeds).
//! - The tracker steers on the localizer's pose, never on anything else. It refuses — zero speeds,
//!   counted, the PID left as it was — a pose that is `lost`, one whose 95 % position radius exceeds
//!   `[control] max_pose_sigma95_m`, and one built on no fix and no scan younger than
//!   `[control] max_pose_age_s` (stale). Once stopped for an uncertain pose it drives on only when
//!   the radius is back below [`RESUME_SIGMA_FRACTION`] of the limit: an uncertainty that grows with
//!   the distance driven would otherwise let the vehicle creep on a tick at a time whenever a scan
//!   brings it just under the limit. In a lane of the route the radius is replaced by the 95 % bounds
//!   across the lane (against `max_pose_sigma95_m`: the rows hold the vehicle there) and along it
//!   (against `max_along_sigma95_m`: how far the row's end may be from where it is thought); in a
//!   headland turn that follows a lane, by the bounds across and along that lane, each against
//!   `max_pose_sigma95_m` (a turn joins two parallel lanes: the error across them is the next lane's
//!   offset, the error along them how far into the headland the turn reaches).
//! - Row ends are the two ends of every lane section of the route; when the tracker's progress
//!   passes one, the localizer hears of it (the paper re-anchors the odometer there).

pub mod core;
pub mod journal;
pub mod supervisor;
pub mod view;

use serde::Serialize;

use crate::control::config::{ControlConfig, PathConfig};
use crate::control::route::{Route, Section};
use crate::control::tracker::{PathTracker, TrackerMode, TrackerOutput, TrackerSettings};
use crate::control::waypoints::{GeoRoute, WaypointError};
use crate::fusion::geometry::Lane;
use crate::fusion::{Action, LocEvent, Localizer};
use crate::msg::{GnssFix, Health, ImuSample, NavPose, OdomPose, TrackSpeeds};
use crate::time::Stamp;
use crate::vehicle::VehicleConfig;

/// What the navigator is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum NavMode {
    /// No frame yet: waiting for a good RTK fix with a heading.
    WaitingForFrame,
    Tracking,
    Pivoting,
    /// The pose may not be steered by: standing still until it may.
    Holding,
    Arrived,
    OffRoute,
}

impl NavMode {
    pub fn is_final(self) -> bool {
        matches!(self, NavMode::Arrived | NavMode::OffRoute)
    }
}

/// Why a pose was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Refusal {
    Lost,
    Uncertain,
    Stale,
}

/// What the navigator counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct NavCounts {
    pub ticks: u64,
    pub refused_lost: u64,
    pub refused_uncertain: u64,
    pub refused_stale: u64,
    pub row_ends: u64,
}

/// One control period.
#[derive(Debug, Clone)]
pub struct Tick {
    pub pose: NavPose,
    pub command: TrackSpeeds,
    pub mode: NavMode,
    pub refused: Option<Refusal>,
    /// The tracker's output, when it ran.
    pub tracker: Option<TrackerOutput>,
}

#[derive(Debug, thiserror::Error)]
pub enum NavError {
    #[error("the route cannot be put into the navigation frame: {0}")]
    Route(#[from] WaypointError),
}

/// The navigator; see the module docs.
pub struct Navigator {
    localizer: Localizer,
    geo_route: GeoRoute,
    route_name: String,
    path: PathConfig,
    settings: TrackerSettings,
    gate: PoseGate,
    tracker: Option<PathTracker>,
    row_ends_m: Vec<f64>,
    /// The headland turns that follow a lane; see [`turns_after_lanes`].
    turns: Vec<TurnAfterLane>,
    next_row_end: usize,
    counts: NavCounts,
    mode: NavMode,
    /// The tracker's progress along the route at its last step (m).
    last_progress_m: Option<f64>,
}

/// The two ends of every lane section, in order along the route.
fn row_ends(route: &Route) -> Vec<f64> {
    let mut ends = Vec::new();
    for (section, s0, s1) in route.sections() {
        if let Section::Lane(_) = section {
            ends.push(s0);
            ends.push(s1);
        }
    }
    ends.retain(|&s| s > 0.0);
    ends
}

/// Where the gate bounds the uncertainty along and across a lane rather than by the radius.
#[derive(Debug, Clone, Copy, PartialEq)]
struct GateFrame {
    /// The lane's direction (rad).
    yaw: f64,
    /// In the headland turn after the lane, not in the lane.
    turn: bool,
}

/// A headland turn that follows a lane: where it runs along the route (m), and the lane's direction
/// at its end (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
struct TurnAfterLane {
    from_m: f64,
    to_m: f64,
    yaw: f64,
}

/// Every turn section of the route that follows a lane section.
fn turns_after_lanes(route: &Route) -> Vec<TurnAfterLane> {
    let sections: Vec<_> = route.sections().into_iter().filter(|(_, s0, s1)| s1 > s0).collect();
    sections
        .windows(2)
        .filter_map(|w| match (w[0], w[1]) {
            ((Section::Lane(_), _, lane_end), (Section::Turn(_), from_m, to_m)) => {
                Some(TurnAfterLane { from_m, to_m, yaw: route.yaw_at(lane_end - 1e-6) })
            }
            _ => None,
        })
        .collect()
}

/// The gate's frame at `s_m` along `route`: its lane's, or the lane's before a turn; none elsewhere.
fn gate_frame(route: &Route, turns: &[TurnAfterLane], s_m: f64) -> Option<GateFrame> {
    match route.section_at(s_m) {
        Section::Lane(_) => Some(GateFrame { yaw: route.yaw_at(s_m), turn: false }),
        Section::Turn(_) => {
            turns.iter().find(|t| t.from_m <= s_m && s_m < t.to_m).map(|t| GateFrame { yaw: t.yaw, turn: true })
        }
        Section::Path => None,
    }
}

/// Every lane section of the route, as a line from its start to its end.
fn lanes(route: &Route) -> Vec<Lane> {
    route
        .sections()
        .into_iter()
        .filter(|(section, s0, s1)| matches!(section, Section::Lane(_)) && s1 > s0)
        .map(|(_, s0, s1)| {
            let (a, b) = (route.point_at(s0), route.point_at(s1));
            Lane { start: a.coords, end: b.coords }
        })
        .collect()
}

/// Once the tracker has stopped for an uncertain pose, it drives on below this share of
/// `[control] max_pose_sigma95_m`.
pub const RESUME_SIGMA_FRACTION: f64 = 0.8;

/// What the tracker will drive on.
#[derive(Debug)]
struct PoseGate {
    max_sigma95_m: f64,
    max_along_sigma95_m: f64,
    max_age_s: f64,
    /// Holding because the pose was too uncertain (the limit is lower until it clears).
    holding_uncertain: bool,
}

impl PoseGate {
    fn new(control: &ControlConfig) -> PoseGate {
        PoseGate {
            max_sigma95_m: control.max_pose_sigma95_m,
            max_along_sigma95_m: control.max_along_sigma95_m,
            max_age_s: control.max_pose_age_s,
            holding_uncertain: false,
        }
    }

    /// Why the tracker must not drive on `pose`, if it must not; `frame`: the lane of the route the
    /// vehicle is in, or the turn after it, if it is in one.
    fn refusal(&mut self, pose: &NavPose, frame: Option<&GateFrame>) -> Option<Refusal> {
        let stale = |age: Option<f64>| age.is_none_or(|a| a > self.max_age_s);
        let share = if self.holding_uncertain { RESUME_SIGMA_FRACTION } else { 1.0 };
        if pose.health == Health::Lost {
            return Some(Refusal::Lost);
        }
        self.holding_uncertain = match frame {
            Some(f) => {
                let (along, across) = pose.position_sigma95_along_across_m((f.yaw.cos(), f.yaw.sin()));
                let along_limit = if f.turn { self.max_sigma95_m } else { self.max_along_sigma95_m };
                across > share * self.max_sigma95_m || along > share * along_limit
            }
            None => pose.position_sigma95_m() > share * self.max_sigma95_m,
        };
        if self.holding_uncertain {
            Some(Refusal::Uncertain)
        } else if stale(pose.fix_age_s) && stale(pose.scan_age_s) {
            Some(Refusal::Stale)
        } else {
            None
        }
    }
}

impl Navigator {
    pub fn new(
        localizer: Localizer,
        geo_route: GeoRoute,
        route_name: &str,
        vehicle: &VehicleConfig,
        path: &PathConfig,
        control: &ControlConfig,
    ) -> Navigator {
        Navigator {
            localizer,
            geo_route,
            route_name: route_name.to_owned(),
            path: path.clone(),
            settings: TrackerSettings::new(vehicle, path, control),
            gate: PoseGate::new(control),
            tracker: None,
            row_ends_m: Vec::new(),
            turns: Vec::new(),
            next_row_end: 0,
            counts: NavCounts::default(),
            mode: NavMode::WaitingForFrame,
            last_progress_m: None,
        }
    }

    pub fn localizer(&self) -> &Localizer {
        &self.localizer
    }

    pub fn counts(&self) -> NavCounts {
        self.counts
    }

    pub fn mode(&self) -> NavMode {
        self.mode
    }

    /// The route in the navigation frame, once there is one.
    pub fn route(&self) -> Option<&Route> {
        self.tracker.as_ref().map(|t| t.route())
    }

    pub fn handle_fix(&mut self, fix: &GnssFix) -> Result<(), NavError> {
        self.localizer.handle_fix(fix);
        if self.tracker.is_none()
            && let Some(frame) = self.localizer.frame()
        {
            let route = self.geo_route.to_route(&frame.frame, &self.route_name, self.path.max_gap_m)?;
            let tracker = PathTracker::new(route, self.settings);
            self.row_ends_m = row_ends(tracker.route());
            self.turns = turns_after_lanes(tracker.route());
            self.localizer.set_lanes(lanes(tracker.route()));
            self.tracker = Some(tracker);
            self.mode = NavMode::Tracking;
        }
        Ok(())
    }

    pub fn handle_odom(&mut self, odom: &OdomPose) {
        self.localizer.handle_odom(odom);
    }

    pub fn handle_imu(&mut self, s: &ImuSample) {
        self.localizer.handle_imu(s);
    }

    pub fn handle_tracks(&mut self, stamp: Stamp, tracks: TrackSpeeds) {
        self.localizer.handle_tracks(stamp, tracks);
    }

    pub fn take_actions(&mut self) -> Vec<Action> {
        self.localizer.take_actions()
    }

    pub fn take_events(&mut self) -> Vec<LocEvent> {
        self.localizer.take_events()
    }

    /// One control period at `now`.
    pub fn tick(&mut self, now: Stamp) -> Tick {
        self.counts.ticks += 1;
        let pose = self.localizer.pose_at(now);
        let Some(tracker) = self.tracker.as_mut() else {
            return Tick {
                pose,
                command: TrackSpeeds::ZERO,
                mode: NavMode::WaitingForFrame,
                refused: None,
                tracker: None,
            };
        };
        if self.mode.is_final() {
            return Tick { pose, command: TrackSpeeds::ZERO, mode: self.mode, refused: None, tracker: None };
        }
        let frame = self.last_progress_m.and_then(|s| gate_frame(tracker.route(), &self.turns, s));
        let refused = self.gate.refusal(&pose, frame.as_ref());
        match refused {
            Some(Refusal::Lost) => self.counts.refused_lost += 1,
            Some(Refusal::Uncertain) => self.counts.refused_uncertain += 1,
            Some(Refusal::Stale) => self.counts.refused_stale += 1,
            None => {}
        }
        if refused.is_some() {
            self.mode = NavMode::Holding;
            return Tick { pose, command: TrackSpeeds::ZERO, mode: NavMode::Holding, refused, tracker: None };
        }
        let out = tracker.step(pose.planar());
        self.last_progress_m = Some(out.progress_m);
        self.mode = match out.mode {
            TrackerMode::Tracking => NavMode::Tracking,
            TrackerMode::Pivoting => NavMode::Pivoting,
            TrackerMode::Arrived => NavMode::Arrived,
            TrackerMode::OffRoute => NavMode::OffRoute,
        };
        while self.row_ends_m.get(self.next_row_end).is_some_and(|&s| out.progress_m >= s) {
            self.next_row_end += 1;
            self.counts.row_ends += 1;
            self.localizer.row_end(now);
        }
        let command = if self.mode.is_final() { TrackSpeeds::ZERO } else { out.tracks };
        Tick { pose, command, mode: self.mode, refused: None, tracker: Some(out) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(sigma95_m: f64) -> NavPose {
        let var = sigma95_m * sigma95_m / 5.991;
        NavPose {
            covariance: [[var, 0.0, 0.0], [0.0, var, 0.0], [0.0, 0.0, 1e-4]],
            fix_age_s: Some(0.1),
            scan_age_s: Some(0.1),
            health: Health::Degraded,
            ..NavPose::default()
        }
    }

    /// The uncertainty grows while the vehicle drives and stays while it stands: without the lower
    /// limit to resume at, a scan that brings it just under the limit would let it creep on.
    #[test]
    fn stopped_for_an_uncertain_pose_it_drives_on_only_well_below_the_limit() {
        let mut n = PoseGate::new(&ControlConfig::default());
        let limit = n.max_sigma95_m;
        assert_eq!(n.refusal(&pose(0.9 * limit), None), None);
        assert_eq!(n.refusal(&pose(1.01 * limit), None), Some(Refusal::Uncertain));
        assert_eq!(
            n.refusal(&pose(0.99 * limit), None),
            Some(Refusal::Uncertain),
            "just under the limit: still holding"
        );
        assert_eq!(n.refusal(&pose(0.85 * limit), None), Some(Refusal::Uncertain));
        assert_eq!(n.refusal(&pose(0.79 * limit), None), None, "below {RESUME_SIGMA_FRACTION} of it: on again");
        assert_eq!(n.refusal(&pose(0.99 * limit), None), None, "and the full limit applies again");
        let lost = NavPose { health: Health::Lost, ..pose(0.1 * limit) };
        assert_eq!(n.refusal(&lost, None), Some(Refusal::Lost));
    }

    /// In a lane the rows hold the vehicle across it: a pose known to 2 cm across and 30 cm along
    /// is driven on there, and refused off the lanes (a headland turn) and when the lane runs the
    /// other way (the 30 cm are then across it).
    #[test]
    fn in_a_lane_the_gate_limits_the_uncertainty_across_it_and_along_it_apart() {
        let mut n = PoseGate::new(&ControlConfig::default());
        let (along, across) = (0.30_f64, 0.02_f64);
        let p = NavPose {
            covariance: [[along * along, 0.0, 0.0], [0.0, across * across, 0.0], [0.0, 0.0, 1e-4]],
            ..pose(0.0)
        };
        assert!(p.position_sigma95_m() > n.max_sigma95_m);
        assert_eq!(n.refusal(&p, Some(&lane(0.0))), None, "along the x axis: 2 cm across");
        assert_eq!(n.refusal(&p, Some(&lane(std::f64::consts::PI))), None, "driven the other way: the same");
        let mut m = PoseGate::new(&ControlConfig::default());
        assert_eq!(m.refusal(&p, None), Some(Refusal::Uncertain), "off the lanes: the radius");
        let mut m = PoseGate::new(&ControlConfig::default());
        assert_eq!(m.refusal(&p, Some(&lane(std::f64::consts::FRAC_PI_2))), Some(Refusal::Uncertain), "30 cm across");
        let lost_along =
            NavPose { covariance: [[0.6 * 0.6, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 1e-4]], ..pose(0.0) };
        assert_eq!(n.refusal(&lost_along, Some(&lane(0.0))), Some(Refusal::Uncertain), "1.2 m along: beyond the limit");
    }

    fn lane(yaw: f64) -> GateFrame {
        GateFrame { yaw, turn: false }
    }

    /// In a headland turn the lane before it is the frame: the 95 % bound along it is held to the
    /// same limit as across (how far into the headland the turn reaches), not the lane's
    /// `max_along_sigma95_m`; the radius, which adds the two, is not what limits it.
    #[test]
    fn in_a_turn_the_gate_bounds_the_uncertainty_along_and_across_the_lane_before_it() {
        let turn = GateFrame { turn: true, ..lane(0.0) };
        let at = |along: f64| NavPose {
            covariance: [[along * along, 0.0, 0.0], [0.0, 0.04 * 0.04, 0.0], [0.0, 0.0, 1e-4]],
            ..pose(0.0)
        };
        let mut n = PoseGate::new(&ControlConfig::default());
        let limit = n.max_sigma95_m;
        let known = at(0.14);
        assert!(known.position_sigma95_m() > limit, "the radius is over the limit");
        assert_eq!(n.refusal(&known, Some(&turn)), None, "0.27 m along (95 %): into the turn");
        let mut n = PoseGate::new(&ControlConfig::default());
        assert_eq!(n.refusal(&known, None), Some(Refusal::Uncertain), "off the lanes and their turns: the radius");
        let mut n = PoseGate::new(&ControlConfig::default());
        let far = at(0.2);
        assert_eq!(n.refusal(&far, Some(&turn)), Some(Refusal::Uncertain), "0.39 m along: not into the turn");
        let mut n = PoseGate::new(&ControlConfig::default());
        assert_eq!(n.refusal(&far, Some(&lane(0.0))), None, "but on along the lane towards its end");
    }

    /// A turn takes the frame of the lane it follows; a turn after no lane, and the plain path, none.
    #[test]
    fn the_gates_frames_are_the_lanes_and_the_turns_that_follow_them() {
        use crate::control::route::RoutePoint;
        use nalgebra::Point2;
        let pt = |x: f64, y: f64, section| RoutePoint { p: Point2::new(x, y), speed_mps: None, section };
        let route = Route::from_points(&[
            pt(0.0, -2.0, Section::Turn(9)),
            pt(0.0, 0.0, Section::Lane(0)),
            pt(10.0, 0.0, Section::Lane(0)),
            pt(10.0, 0.0, Section::Turn(0)),
            pt(12.0, 2.0, Section::Turn(0)),
            pt(10.0, 3.5, Section::Lane(1)),
            pt(0.0, 3.5, Section::Path),
            pt(-5.0, 3.5, Section::Path),
        ])
        .expect("a route");
        let turns = turns_after_lanes(&route);
        let frame = |s_m: f64| gate_frame(&route, &turns, s_m).map(|f| (f.turn, (f.yaw * 1e6).round() / 1e6));
        let pi = (std::f64::consts::PI * 1e6).round() / 1e6;
        assert_eq!(frame(1.0), None, "a turn after no lane");
        assert_eq!(
            (frame(2.01), frame(5.0), frame(11.99)),
            (Some((false, 0.0)), Some((false, 0.0)), Some((false, 0.0)))
        );
        assert_eq!(frame(12.01), Some((true, 0.0)), "the turn, in its lane's frame");
        let lane_1 = turns[0].to_m;
        assert_eq!(turns.len(), 1, "{turns:?}");
        assert_eq!(turns[0].from_m, 12.0);
        assert_eq!((frame(lane_1 + 0.01), frame(lane_1 + 9.99)), (Some((false, pi)), Some((false, pi))));
        assert_eq!(frame(lane_1 + 10.01), None, "the last lane, not the path after it");
    }
}
