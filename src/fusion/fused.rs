//! `fused`: one extended Kalman filter of everything the vehicle knows about its motion.
//!
//! **State** (18): the chassis' planar pose (x, y, yaw) and the gyro's bias about the vertical; the
//! pose of the odometer's frame in the navigation frame (ox, oy, oyaw) and the odometer's scale
//! error k; the calibration the installer measured, as corrections to it — the LiDAR's yaw on the
//! chassis, the antenna's and the LiDAR's place (x, y each); the tracks' turn and speed scales and the
//! turn rate the tracks make going straight; and, in a lane, the rows' centre line against the
//! route's lane and how far the route runs beyond the rows' ends. The odometer is read as what it
//! is — a pose in a frame of its own that slowly drifts, with a little white noise on each scan, and
//! distances a little short or long — so its frame and its scale are part of the state: RTK pins
//! them down in the open, and under the net the frame drifts as a random walk per metre travelled and
//! per radian turned, rotating about the vehicle (where the drift is made), not about the frame's
//! distant origin, while the scale learnt in the open corrects the distance (in a row, a corridor
//! where the trees repeat, the odometer's error is mostly such a scale error, growing with the
//! distance). The scale is about the frame's first position (the odometer's reset), where the
//! odometer's distances start.
//!
//! **Propagation** between measurements, on every IMU sample: the gyro's yaw rate (turned out of the
//! tilted body by [`Tilt`]) less the bias, and the measured or commanded track speed (without one,
//! the odometer's recent speed; without that, standing still with a large σ). This is what carries
//! the pose between scans and through a failed one.
//!
//! **Measurements**, each at its own time (a scan is processed after it ends, a fix arrives after its
//! epoch): the pose is taken from a 2 s history of the propagated poses at that time, the innovation
//! formed there and the correction applied to the present (the delay is a few hundred milliseconds;
//! the covariance barely moves in it).
//! - *Odometer pose*: `o⁻¹ ⊕ x`, its distance from the frame's first position stretched by `1 + k`,
//!   with σ along and across the vehicle and in yaw, the along-direction σ widened along a degenerate
//!   scan's weak direction (a row is a corridor). Gated (χ², 3 dof); a run of rejections means the
//!   odometer's frame jumped (a lost track, a rebuilt map), and its frame is taken afresh. The first
//!   pose after a reset (a new anchor) only sets the frame: the odometer's reset tells nothing about
//!   where the vehicle is.
//! - *RTK fixed fix*: the antenna (lever arm turned by the tilt) and, with it, the INS heading. Each
//!   fix is gated on its innovation against the propagated pose and both covariances (χ², 2 dof),
//!   so a "fixed" solution a metre off is refused. After an outage the fixes must pass the gate for
//!   `rtk_debounce_s` before they count, and their INS headings are set aside for as long as the
//!   outage lasted, up to `ins_heading_settle_s`: the receiver's heading carries the outage's drift
//!   until its own filter has taken it out. Fixes that fail the gate but agree with each other for
//!   `rtk_rejoin_s` mean the estimate, not the receiver, is wrong: the estimate is re-anchored on
//!   them (counted, an event); so, after 2 s, do INS headings that fail their own gate (χ², 1 dof)
//!   while agreeing with each other. Float, DGPS and single fixes are not used while the odometer carries
//!   the pose (their errors are correlated over tens of seconds and larger than the odometer's
//!   drift), only when nothing else is left (no odometer, the pose lost).
//! - *The tree rows* (`rows = true`, in a lane of the route): the lane's centre line across the
//!   vehicle and the rows' heading, every `row_update_m`, weighed by `row_correlation_m` (successive
//!   scans see the same trees), gated (χ², 2 dof), leaving the calibration alone; the rows' end as a
//!   fix along the lane, gated (χ², 1 dof); ends that fail it but ask for the same shift along the
//!   lane for 2.5 s (the end stays in view for its last metres) re-anchor the estimate along the
//!   lane, as RTK fixes that agree do: the drift they show is taken as the uncertainty it was.
//!
//! **Output**: the filter's pose plus an offset that absorbs every correction the moment it is made
//! and gives it back at `correction_rate_mps` (and `correction_rate_deg_per_s`) plus a share of itself,
//! so the tracker sees motion, not jumps, and corrections that keep coming cannot pile up; the yaw's
//! offset is at most 2°; the offset is part of the reported covariance.
//!
//! **Re-anchoring**: at every row end (as soon as RTK is good there) and whenever RTK has been good
//! for `reanchor_interval_s`, the odometer is reset to the filter's pose (its keyframes cleared), so
//! that its drift starts from zero at every net.
//!
//! Its parameters are the localizer's configuration ([`LocalizerConfig`]), read where they are used.

use nalgebra::{Matrix2, Matrix3, SMatrix, SVector, Vector2, Vector3};
use std::collections::VecDeque;
use std::time::Duration;

use super::geometry::{FixObs, Mounting, OdomObs, Tilt, compose, interpolate, inverse};
use super::{Action, Calibration, Estimate, Estimator, LocEvent, LocalizerConfig, Outbox, ResetReason};
use crate::geo::{Pose2, wrap_pi};
use crate::msg::{HealthReason, ImuSample, PoseSource};
use crate::time::Stamp;

const N: usize = 18;
type Vn = SVector<f64, N>;
type Mn = SMatrix<f64, N, N>;
const PX: usize = 0;
const PY: usize = 1;
const TH: usize = 2;
const BG: usize = 3;
const OX: usize = 4;
const OY: usize = 5;
const OT: usize = 6;
const KS: usize = 7;
/// The LiDAR's yaw on the chassis beyond `[vehicle] lidar_rotation_deg` (rad).
const LY: usize = 8;
/// The antenna's place beyond `[vehicle] antenna_position_m`, vehicle frame x and y (m).
const AX: usize = 9;
const AY: usize = 10;
/// The LiDAR's place beyond `[vehicle] lidar_position_m`, x and y (m).
const LX: usize = 11;
const LL: usize = 12;
/// The chassis' turn rate over the tracks' (their difference over the gauge), less 1.
const KW: usize = 13;
/// The chassis' speed over the ground over the tracks' mean speed, less 1 (their slip).
const KV: usize = 14;
/// σ of the chassis' roll and pitch where neither the receiver nor an IMU says them (rad): what an
/// orchard's ground gives a tracked chassis.
const UNKNOWN_TILT_SIGMA_RAD: f64 = 1.5 * std::f64::consts::PI / 180.0;
/// The tracks' turn rate when the chassis goes straight (rad/s): one track slipping more than the
/// other makes a tracker that holds a line command a steady difference.
const BW: usize = 15;
/// The centre line of the lane the vehicle is in, to the left of the route's lane (m): how the rows
/// were planted against how the route was drawn. Taken afresh in every lane.
const RO: usize = 16;
/// How far the route's lanes reach beyond the rows' ends, along them (m): where the route runs out
/// onto the headland before it turns. One for every lane; learnt where the rows' ends are seen with
/// the vehicle's place known.
const RE: usize = 17;
/// The rows' heading is trusted over INS headings that disagree with it for this long after it
/// was last measured (s): a headland turn.
const ROWS_HEADING_TRUSTED_S: f64 = 60.0;
/// σ of a row end seen (m): the last trees' places along the row, and a missing one.
const ROW_END_SIGMA_M: f64 = 0.3;
/// A row end is in view for its last 4.5 m, a few updates of the rows: each is weighed as at most
/// this many (not the correlation length's share, which would leave the end's information unused
/// and the vehicle held at the row end, its σ along the lane too wide to drive on).
const ROW_END_WEIGHT_MAX: f64 = 1.0;
/// Rows' ends that fail their gate but ask for the same shift of the estimate along the lane within
/// this (m) ...
const ROW_END_REJOIN_AGREEMENT_M: f64 = 0.5;
/// ... for this long (s: the end stays in view for its last few metres) mean the estimate has
/// drifted along the lane, not that the ends are wrong: the estimate is re-anchored on them.
const ROW_END_REJOIN_S: f64 = 2.5;
/// χ² gate of the rows' measurement: 99.9 % of 2 degrees of freedom.
const GATE_ROWS: f64 = 13.8;
/// The rows' measurement is at least this uncertain: across (m) and in heading (rad).
const ROWS_MIN_SIGMA_M: f64 = 0.01;
const ROWS_MIN_SIGMA_RAD: f64 = 0.1 * std::f64::consts::PI / 180.0;
/// σ of that turn before the filter has seen any (rad/s): a 4 % difference of slip at 0.3 m/s over
/// a 0.6 m gauge is 0.02 rad/s.
const TRACK_TURN_BIAS_SIGMA_RADPS: f64 = 0.03;
/// How far it wanders with the ground (rad/s per √m).
const TRACK_TURN_BIAS_DRIFT_PER_SQRT_M: f64 = 0.002;
/// Track speed (m/s) from which the turn bias applies in full: tracks that stand still turn nothing.
const TRACK_TURN_BIAS_FULL_MPS: f64 = 0.05;
/// How far the tracks' slip wanders from one stretch of ground to the next (per √m).
const SPEED_SCALE_DRIFT_PER_SQRT_M: f64 = 0.002;
/// How far the LiDAR's apparent yaw on the chassis wanders with the scene (rad per √m): what
/// keeps the filter from being surer of it than the odometer's own consistency allows.
const LIDAR_YAW_DRIFT_PER_SQRT_M: f64 = 0.01 * std::f64::consts::PI / 180.0;

/// Longest step of the propagation (s).
const MAX_STEP_S: f64 = 0.02;
/// How long the pose history reaches back (s).
const HISTORY_S: f64 = 2.0;
/// χ² gates: 99.9 % of 3 and 1 degrees of freedom.
const GATE_ODOM: f64 = 16.27;
const GATE_HEADING: f64 = 10.83;
/// Consecutive odometer rejections after which its frame is taken afresh.
const ODOM_REJECTS_RESTART: u32 = 10;
/// RTK is "out" after this long without an accepted fix (s).
const RTK_OUTAGE_S: f64 = 1.0;
/// A track speed, gyro rate or odometer speed older than this is not used (s).
const INPUT_FRESH_S: f64 = 0.5;
/// The odometer's drift per radian turned counts the heading's moves beyond this band (rad): the
/// heading drags a reference along once it is more than this from it, and only the drag counts (a
/// backlash). A heading that comes back within it is no turn — the gyro's noise (1°/√h), a
/// tracker's steering and the tracks' slip (±6° about the lane on the paper orchard's ground), all
/// of which the per-metre drift measured in the lanes already holds — while a headland turn counts
/// all but this much. Smoothed over 1 s and summed, the steering made a straight 67 s lane 1.3 rad
/// of turning (tests `gyro_noise_on_a_straight_lane_is_not_counted_as_turning`,
/// `steering_wobble_is_not_counted_as_turning_and_a_sustained_turn_is`).
const TURN_BAND_RAD: f64 = 5.0 * std::f64::consts::PI / 180.0;
/// Correlation time of the track-speed error (slip changes over about a second).
const SPEED_ERROR_CORRELATION_S: f64 = 1.0;
/// The σ of the position at which a reset of the odometer is made, at most (m).
const REANCHOR_SIGMA_M: f64 = 0.03;
/// The output's offset (see the module docs) is given back at its configured rate plus itself over
/// this time (s); the position's at twice its configured rate at most, so that no output moves by
/// more than that beyond the vehicle's motion.
const OFFSET_GIVE_BACK_S: f64 = 4.0;
/// The yaw's offset is at most this (rad): a yaw held back from the tracker by more would steer.
const MAX_YAW_OFFSET_RAD: f64 = 0.035;
/// Two rejected RTK fixes "agree" when their innovations differ by less than this (m).
const REJOIN_AGREEMENT_M: f64 = 0.10;
/// INS headings of used RTK fixes that fail the heading gate while agreeing with each other within
/// [`HEADING_REJOIN_AGREEMENT_RAD`] for this long mean the filter's yaw, not the receiver's, is
/// wrong (a turn the tracks reported and the chassis did not make): the yaw is re-anchored on them.
/// Shorter than the position's `rtk_rejoin_s`: a wrong yaw steers the vehicle off at once, and an
/// INS heading that agrees with itself for seconds while its fixes pass the position gate is sound.
const HEADING_REJOIN_S: f64 = 2.0;
const HEADING_REJOIN_AGREEMENT_RAD: f64 = 0.05;
/// The odometer's noise is matched to its innovations: the mean χ² per degree of freedom over about
/// this many scans scales its σ², of the position and of the yaw apart (never below the configured
/// σ, at most [`ODOM_NOISE_MAX_SCALE`] times its σ²).
const ODOM_NOISE_SCANS: f64 = 20.0;
const ODOM_NOISE_MAX_SCALE: f64 = 25.0;
/// One scan's χ² per degree of freedom counts at most this much in that mean (a single bad scan
/// does not blind it).
const ODOM_NOISE_MAX_SAMPLE: f64 = 30.0;

fn secs(d: Duration) -> f64 {
    d.as_secs_f64()
}

fn since(now: Stamp, then: Stamp) -> f64 {
    secs(now.saturating_since(then))
}

/// Notes an innovation `y` at `t` that failed its gate, in `failing` (since when such innovations
/// have agreed with the first of them, and that first); true — and `failing` cleared — once they
/// have agreed for `hold_s`: the measurements, not the estimate, are then to be believed.
fn rejected_in_agreement<T: Copy>(
    failing: &mut Option<(Stamp, T)>,
    t: Stamp,
    y: T,
    agree: impl Fn(T, T) -> bool,
    hold_s: f64,
) -> bool {
    match *failing {
        Some((since_t, first)) if agree(y, first) => {
            let held = since(t, since_t) >= hold_s;
            if held {
                *failing = None;
            }
            held
        }
        _ => {
            *failing = Some((t, y));
            false
        }
    }
}

/// The odometer's frame as the filter knows it.
#[derive(Debug, Clone, Copy)]
struct Chain {
    anchor: u32,
    /// The odometer's first position in this frame: its scale error stretches the distance from here.
    origin: Vector2<f64>,
    /// The last pose used, for the speed and the height.
    last: Option<(Stamp, Pose2, f64)>,
    rejects: u32,
}

/// RTK's state as the filter sees it.
#[derive(Debug, Clone, Copy, Default)]
struct RtkGate {
    /// The last RTK fix used.
    accepted: Option<Stamp>,
    /// Since when the fixes have passed the gate, after an outage.
    passing_since: Option<Stamp>,
    /// Since when the fixes have failed the gate while agreeing, and the first of their innovations.
    failing: Option<(Stamp, Vector2<f64>)>,
    /// An outage was reported (for the event of RTK's return).
    out_reported: bool,
    /// The newest fix was RTK fixed and used. An outage shows first as a float fix: the odometer is
    /// not re-anchored after one, though the last fixed fix is still recent.
    newest_used: bool,
    /// Since when the INS headings have failed the heading gate while agreeing, and the first
    /// innovation (rad).
    heading_failing: Option<(Stamp, f64)>,
    /// INS headings are set aside until then: after an outage the receiver's heading carries the
    /// outage's drift until its own filter has converged again (`ins_heading_settle_s`).
    heading_settles_at: Option<Stamp>,
}

/// Where the propagation's turn rate comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Turn {
    Gyro,
    /// The tracks', with their own turn rate and the share of the turn bias it carries.
    Tracks(f64, f64),
    None,
}

#[derive(Debug, Clone, Copy, Default)]
struct Inputs {
    /// Yaw rate about the vertical from the gyro (rad/s), and when.
    gyro: Option<(Stamp, f64)>,
    /// Forward speed and turn rate from the tracks.
    tracks: Option<(Stamp, f64, f64)>,
    /// Forward speed from the odometer's last two poses.
    odometer_speed: Option<(Stamp, f64)>,
}

/// The `fused` method.
#[derive(Debug, Clone)]
pub struct Fused {
    /// The localizer's configuration: the filter's noise, gates and rates, read where they are used.
    c: LocalizerConfig,
    mounting: Mounting,
    t: Stamp,
    x: Vn,
    p: Mn,
    history: VecDeque<(Stamp, Pose2)>,
    inputs: Inputs,
    tilt: Tilt,
    chain: Option<Chain>,
    rtk: RtkGate,
    z_m: f64,
    /// Correction not yet given to the output: x, y, yaw.
    offset: Vector3<f64>,
    /// The last output's time and the filter's pose then.
    last_output: Option<(Stamp, Pose2)>,
    last_reset: Option<Stamp>,
    row_end_pending: bool,
    last_fix_time: Option<Stamp>,
    /// Whether the last scans were degenerate, failed, and when the last was used.
    degenerate_scans: u32,
    failed_scans: u32,
    last_scan_used: Option<Stamp>,
    /// The means of the odometer's recent innovations' χ² per degree of freedom against its
    /// configured noise, position and yaw: the factors their σ² are scaled by.
    odom_noise_scale: Vector2<f64>,
    /// The heading's reference for the turn counted ([`TURN_BAND_RAD`]); set on the first step.
    turn_ref: Option<f64>,
    /// The last fix said no tilt and no IMU gave one: the antenna's lever arm is not learnt.
    tilt_unknown: bool,
    /// The route's lanes; the one the rows were last measured in, and where the last rows' update
    /// was made.
    lanes: Vec<super::geometry::Lane>,
    row_lane: Option<usize>,
    last_rows_at: Option<Vector2<f64>>,
    /// When the rows last measured the heading.
    rows_heading_at: Option<Stamp>,
    /// Since when the rows' ends have failed their gate in agreement, and the shift along the lane
    /// the first of them asked for.
    row_end_failing: Option<(Stamp, f64)>,
    counters: FusedCounters,
}

/// What the filter did with its inputs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct FusedCounters {
    pub rtk_fixes_used: u64,
    pub rtk_fixes_rejected: u64,
    /// RTK fixes that passed the gate while RTK's return was being debounced.
    pub rtk_fixes_held: u64,
    pub rejoins: u64,
    pub headings_rejected: u64,
    /// INS headings set aside while the receiver's heading settled after an outage.
    pub headings_settling: u64,
    pub heading_rejoins: u64,
    pub other_fixes_used: u64,
    pub scans_used: u64,
    pub scans_rejected: u64,
    pub scans_predicted_only: u64,
    pub odometer_frames: u64,
    /// Measurements older than the pose history.
    pub too_late: u64,
    /// Scans whose rows were used: the lane's centre and heading, the heading alone (one row);
    /// refused by the gate.
    pub rows_used: u64,
    pub rows_heading_only: u64,
    pub rows_rejected: u64,
    /// Row ends seen (ahead or behind) and used, and refused by their gate.
    pub row_ends_used: u64,
    pub row_ends_rejected: u64,
    /// Re-anchorings along the lane on rows' ends that agreed with each other, not with the estimate.
    pub row_end_rejoins: u64,
}

impl Fused {
    /// A filter with the chassis at `pose` (from the first good fix) at `t`.
    pub fn new(config: &LocalizerConfig, mounting: Mounting, t: Stamp, pose: Pose2, sigma_m: f64, z_m: f64) -> Fused {
        let mut x = Vn::zeros();
        x[PX] = pose.x_m;
        x[PY] = pose.y_m;
        x[TH] = pose.yaw_rad;
        let mut p = Mn::zeros();
        p[(PX, PX)] = sigma_m * sigma_m;
        p[(PY, PY)] = sigma_m * sigma_m;
        p[(TH, TH)] = (config.heading_sigma_deg.to_radians() * 2.0).powi(2);
        p[(BG, BG)] = (config.gyro_bias_deg_per_h.to_radians() / 3600.0).powi(2);
        for i in [OX, OY] {
            p[(i, i)] = 1.0;
        }
        p[(OT, OT)] = 1.0;
        p[(KS, KS)] = config.odom_scale_sigma.powi(2);
        p[(LY, LY)] = config.lidar_yaw_sigma_deg.to_radians().powi(2);
        for i in [AX, AY, LX, LL] {
            p[(i, i)] = config.lever_arm_sigma_m.powi(2);
        }

        p[(KW, KW)] = config.track_turn_scale_sigma.powi(2);
        p[(KV, KV)] = config.speed_sigma_fraction.powi(2);
        p[(BW, BW)] = TRACK_TURN_BIAS_SIGMA_RADPS.powi(2);
        p[(RO, RO)] = config.row_offset_sigma_m.powi(2);
        p[(RE, RE)] = config.lane_overrun_sigma_m.powi(2);
        x[RE] = config.lane_overrun_m;

        // the pose comes from the antenna less the configured lever arm: where the antenna really
        // sits is unknown by the lever arm's σ, and the pose with it (x = antenna − R·(a + δa))
        let (s, c) = pose.yaw_rad.sin_cos();
        let r = Matrix2::new(c, -s, s, c);
        let paa = Matrix2::identity() * config.lever_arm_sigma_m.powi(2);
        let pxa = -(r * paa);
        let pxx = p.fixed_view::<2, 2>(PX, PX).into_owned() + r * paa * r.transpose();
        p.fixed_view_mut::<2, 2>(PX, PX).copy_from(&pxx);
        p.fixed_view_mut::<2, 2>(PX, AX).copy_from(&pxa);
        p.fixed_view_mut::<2, 2>(AX, PX).copy_from(&pxa.transpose());
        let mut history = VecDeque::new();
        history.push_back((t, pose));
        Fused {
            c: config.clone(),
            mounting,
            t,
            x,
            p,
            history,
            inputs: Inputs::default(),
            tilt: Tilt::default(),
            chain: None,
            rtk: RtkGate { accepted: Some(t), newest_used: true, ..RtkGate::default() },
            z_m,
            offset: Vector3::zeros(),
            last_output: None,
            last_reset: Some(t),
            row_end_pending: false,
            last_fix_time: Some(t),
            degenerate_scans: 0,
            failed_scans: 0,
            last_scan_used: None,
            odom_noise_scale: Vector2::new(1.0, 1.0),
            turn_ref: None,
            tilt_unknown: false,
            lanes: Vec::new(),
            row_lane: None,
            last_rows_at: None,
            rows_heading_at: None,
            row_end_failing: None,
            counters: FusedCounters::default(),
        }
    }

    pub fn counters(&self) -> FusedCounters {
        self.counters
    }

    fn pose(&self) -> Pose2 {
        Pose2::new(self.x[PX], self.x[PY], self.x[TH])
    }

    fn odom_frame(&self) -> Pose2 {
        Pose2::new(self.x[OX], self.x[OY], self.x[OT])
    }

    fn position_sigma_m(&self) -> f64 {
        (0.5 * (self.p[(PX, PX)] + self.p[(PY, PY)])).max(0.0).sqrt()
    }

    /// The position's σ were the sensors' places known: what is left of it once the calibration
    /// states are given (the Schur complement) — how well the chassis is placed relative to its
    /// sensors' view, which is what a reset of the odometer needs.
    fn relative_position_sigma_m(&self) -> f64 {
        let idx = [LY, AX, AY, LX, LL];
        let pos = self.p.fixed_view::<2, 2>(PX, PX).into_owned();
        let mut cross = SMatrix::<f64, 2, 5>::zeros();
        let mut cal = SMatrix::<f64, 5, 5>::zeros();
        for (j, &c) in idx.iter().enumerate() {
            cross[(0, j)] = self.p[(PX, c)];
            cross[(1, j)] = self.p[(PY, c)];
            for (k, &d) in idx.iter().enumerate() {
                cal[(j, k)] = self.p[(c, d)];
            }
        }
        let conditional = cal.try_inverse().map_or(pos, |ci| pos - cross * ci * cross.transpose());
        (0.5 * (conditional[(0, 0)] + conditional[(1, 1)])).max(0.0).sqrt()
    }

    // ---- propagation ----

    /// Forward speed, its σ, and the tracks' own speed when it comes from them (the slip learnt
    /// applied to it).
    fn speed(&self, now: Stamp) -> (f64, f64, Option<f64>) {
        let fresh = |t: Stamp| since(now, t) <= INPUT_FRESH_S;
        match (self.inputs.tracks, self.inputs.odometer_speed) {
            (Some((t, v, _)), _) if fresh(t) => {
                ((1.0 + self.x[KV]) * v, self.c.speed_sigma_fraction * v.abs() + 0.005, Some(v))
            }
            (_, Some((t, v))) if fresh(t) => (v, 0.1 * v.abs() + 0.02, None),
            _ => (0.0, 0.15, None),
        }
    }

    /// Yaw rate, its σ (per √s for the gyro, a rate error for the others), and where it comes from.
    fn turn_rate(&self, now: Stamp) -> (f64, f64, Turn) {
        let fresh = |t: Stamp| since(now, t) <= INPUT_FRESH_S;
        match (self.inputs.gyro, self.inputs.tracks) {
            (Some((t, w)), _) if fresh(t) => {
                (w - self.x[BG], (self.c.gyro_arw_deg_per_sqrt_h.to_radians() / 60.0), Turn::Gyro)
            }
            // the tracks' turn, scaled by what the filter has learnt of the chassis' response to it;
            // its σ: slip beyond that
            (_, Some((t, v, w))) if fresh(t) => {
                let biased = bias_share(v, w);
                ((1.0 + self.x[KW]) * w - biased * self.x[BW], 0.02 + 0.3 * w.abs(), Turn::Tracks(w, biased))
            }
            _ => (0.0, 0.05, Turn::None),
        }
    }

    fn step(&mut self, dt: f64) {
        let now = self.t;
        let (v, sv, tracks_v) = self.speed(now);
        let (w, sw, turn) = self.turn_rate(now);
        let gyro = turn == Turn::Gyro;
        let th = self.x[TH];
        let (s, c) = (th + 0.5 * w * dt).sin_cos();
        self.x[PX] += v * dt * c;
        self.x[PY] += v * dt * s;
        self.x[TH] = wrap_pi(th + w * dt);
        let turned = self.turn_counted();
        let mut f = Mn::identity();
        f[(PX, TH)] = -v * dt * s;
        f[(PY, TH)] = v * dt * c;
        if gyro {
            f[(TH, BG)] = -dt;
            f[(PX, BG)] = 0.5 * v * dt * dt * s;
            f[(PY, BG)] = -0.5 * v * dt * dt * c;
        }
        if let Turn::Tracks(w_tracks, biased) = turn {
            f[(TH, KW)] = w_tracks * dt;
            f[(TH, BW)] = -biased * dt;
        }
        if let Some(vt) = tracks_v {
            f[(PX, KV)] = vt * dt * c;
            f[(PY, KV)] = vt * dt * s;
        }
        let mut q = Mn::zeros();
        let along = sv * sv * dt * SPEED_ERROR_CORRELATION_S;
        let side = (self.c.side_slip_sigma_mps * (v.abs() / 0.3).min(2.0)).powi(2) * dt * SPEED_ERROR_CORRELATION_S;
        let (sy, cy) = th.sin_cos();
        let r = Matrix2::new(cy, -sy, sy, cy);
        let qp = r * Matrix2::new(along, 0.0, 0.0, side) * r.transpose();
        q.fixed_view_mut::<2, 2>(PX, PX).copy_from(&qp);
        // the gyro's noise is white (angle random walk); a rate from the tracks errs for a while
        q[(TH, TH)] = if gyro { sw * sw * dt } else { sw * sw * dt * SPEED_ERROR_CORRELATION_S };
        q[(BG, BG)] = ((self.c.gyro_bias_deg_per_h.to_radians() / 3600.0) * 0.05).powi(2) * dt;
        if self.chain.is_some() {
            let d = v.abs() * dt;
            let qt = self.c.odom_drift_m_per_sqrt_m.powi(2) * d;
            let qr = self.c.odom_drift_yaw_deg_per_sqrt_m.to_radians().powi(2) * d
                + self.c.odom_drift_yaw_deg_per_sqrt_rad.to_radians().powi(2) * turned;
            // the odometer's frame turns about the vehicle, where the drift is made
            let rel = Vector2::new(self.x[OX] - self.x[PX], self.x[OY] - self.x[PY]);
            let g = Matrix3::new(1.0, 0.0, -rel.y, 0.0, 1.0, rel.x, 0.0, 0.0, 1.0);
            let qo = g * Matrix3::from_diagonal(&Vector3::new(qt, qt, qr)) * g.transpose();
            q.fixed_view_mut::<3, 3>(OX, OX).copy_from(&qo);
            q[(KS, KS)] = self.c.odom_scale_drift_per_sqrt_m.powi(2) * d;
        }
        let d = v.abs() * dt;
        q[(KV, KV)] = SPEED_SCALE_DRIFT_PER_SQRT_M.powi(2) * d;
        q[(BW, BW)] = TRACK_TURN_BIAS_DRIFT_PER_SQRT_M.powi(2) * d;

        q[(LY, LY)] = LIDAR_YAW_DRIFT_PER_SQRT_M.powi(2) * d;
        self.p = f * self.p * f.transpose() + q;
    }

    /// The turn of the last step beyond the band: how far the heading dragged its reference (rad).
    fn turn_counted(&mut self) -> f64 {
        let th = self.x[TH];
        let r = *self.turn_ref.get_or_insert(th);
        let d = wrap_pi(th - r);
        let beyond = d.abs() - TURN_BAND_RAD;
        if beyond <= 0.0 {
            return 0.0;
        }
        self.turn_ref = Some(wrap_pi(th - d.signum() * TURN_BAND_RAD));
        beyond
    }

    /// Propagates the state to `to` (no-op for an earlier time).
    fn advance(&mut self, to: Stamp) {
        const MAX_STEP_NS: u64 = (MAX_STEP_S * 1e9) as u64;
        while self.t < to {
            let step_ns = (to.as_nanos() - self.t.as_nanos()).min(MAX_STEP_NS);
            self.step(step_ns as f64 * 1e-9);
            self.t = Stamp(self.t.as_nanos() + step_ns);
            self.history.push_back((self.t, self.pose()));
        }
        while self.history.front().is_some_and(|(t, _)| since(self.t, *t) > HISTORY_S) {
            self.history.pop_front();
        }
    }

    /// The pose at a past time `t`, from the history (interpolated), or `None` before it.
    fn pose_then(&self, t: Stamp) -> Option<Pose2> {
        if t >= self.t {
            return Some(self.pose());
        }
        let i = self.history.partition_point(|(ht, _)| *ht <= t);
        if i == 0 {
            return None;
        }
        let (t0, p0) = self.history[i - 1];
        let Some(&(t1, p1)) = self.history.get(i) else { return Some(p0) };
        let span = since(t1, t0);
        Some(if span > 0.0 { interpolate(p0, p1, since(t, t0) / span) } else { p1 })
    }

    /// Brings the state to a measurement at `t` and returns the pose then, or `None` (too late).
    fn pose_for(&mut self, t: Stamp) -> Option<Pose2> {
        self.advance(t);
        let pose = self.pose_then(t);
        if pose.is_none() {
            self.counters.too_late += 1;
        }
        pose
    }

    // ---- the update ----

    /// Mahalanobis distance² of innovation `y` with `h` and `r`.
    fn chi2<const M: usize>(&self, y: &SVector<f64, M>, h: &SMatrix<f64, M, N>, r: &SMatrix<f64, M, M>) -> f64 {
        let s = h * self.p * h.transpose() + r;
        s.try_inverse().map_or(f64::INFINITY, |si| (y.transpose() * si * y)[(0, 0)])
    }

    /// Applies a measurement; the pose's change goes into the output's offset.
    /// Applies a measurement; the pose's change goes into the output's offset. Without a tilt (no
    /// IMU, a receiver that says none) the antenna's lever arm is left as it is whatever measures:
    /// the chassis' roll under a tall antenna looks like a lever arm error, and a lever arm learnt
    /// from it wanders without end.
    fn correct<const M: usize>(&mut self, y: &SVector<f64, M>, h: &SMatrix<f64, M, N>, r: &SMatrix<f64, M, M>) {
        let considered: &[usize] = if self.tilt_unknown { &[AX, AY] } else { &[] };
        self.correct_but(y, h, r, considered);
    }

    /// [`Self::correct`] leaving the states `considered` as they are (a Schmidt update): their
    /// uncertainty still widens the innovation and is carried in the covariance, but the
    /// measurement does not move them — for a measurement whose model is too coarse to learn them
    /// from.
    fn correct_but<const M: usize>(
        &mut self,
        y: &SVector<f64, M>,
        h: &SMatrix<f64, M, N>,
        r: &SMatrix<f64, M, M>,
        considered: &[usize],
    ) {
        let s = h * self.p * h.transpose() + r;
        let Some(si) = s.try_inverse() else { return };
        let mut k = self.p * h.transpose() * si;
        for &i in considered {
            k.row_mut(i).fill(0.0);
        }
        let dx = k * y;
        let before = self.pose();
        self.x += dx;
        self.x[TH] = wrap_pi(self.x[TH]);
        self.x[OT] = wrap_pi(self.x[OT]);
        let i_kh = Mn::identity() - k * h;
        self.p = i_kh * self.p * i_kh.transpose() + k * r * k.transpose();
        self.p = 0.5 * (self.p + self.p.transpose());
        let d = Vector3::new(self.x[PX] - before.x_m, self.x[PY] - before.y_m, wrap_pi(self.x[TH] - before.yaw_rad));
        self.offset -= d;
        // the past poses move with the present, so that later delayed measurements see them corrected
        for (_, p) in &mut self.history {
            p.x_m += d.x;
            p.y_m += d.y;
            p.yaw_rad = wrap_pi(p.yaw_rad + d.z);
        }
    }

    fn rtk_good(&self, now: Stamp) -> bool {
        self.rtk.accepted.is_some_and(|t| since(now, t) <= 0.5) && self.rtk.passing_since.is_none()
    }

    /// Resets the odometer to the estimate at a row end and every `reanchor_interval_s`, while RTK is
    /// good and its newest fix was used: a reset throws the odometer's map away, and one made after
    /// the first float fix of an outage (the last fixed one less than 0.5 s old) left the odometer a
    /// map of one scan where the net begins (paper seed 2: its error under the net 0.035 m across
    /// the row, from the first two seconds under it).
    fn reanchor_if_due(&mut self, now: Stamp, out: &mut Outbox) {
        if !self.rtk_good(now) || !self.rtk.newest_used || self.relative_position_sigma_m() > REANCHOR_SIGMA_M {
            return;
        }
        // without a gyro the pose's yaw between fixes is known less well than that of an odometer
        // frame RTK has pinned for a while: a periodic reset would trade the one for the other, and
        // one just before an outage (a net's edge) left the frame 0.5° loose under the net (paper,
        // install errors, seed 3: σ95 0.30 m after 44 s, the vehicle held with the estimate 2 cm off)
        let gyro = self.turn_rate(now).2 == Turn::Gyro;
        let periodic = gyro
            && self.c.reanchor_interval_s > 0.0
            && self.last_reset.is_none_or(|t| since(now, t) >= self.c.reanchor_interval_s);
        let reason = if self.row_end_pending {
            ResetReason::RowEnd
        } else if periodic {
            ResetReason::Periodic
        } else {
            return;
        };
        self.row_end_pending = false;
        self.last_reset = Some(now);
        let (roll, pitch) = (self.tilt.roll_rad, self.tilt.pitch_rad);
        // the LiDAR where the filter has learnt it sits, so that the odometer's frame starts level
        // with the navigation frame's
        let mounting = self.mounting.with_lidar_moved(self.x[LY], self.x[LX], self.x[LL]);
        let pose = mounting.lidar_of_base(self.pose_then(now).unwrap_or(self.pose()), self.z_m, roll, pitch);
        out.actions.push(Action::ResetOdometer { pose, stamp: now, reason });
        out.events.push(LocEvent::OdometerReset { t_s: now.as_secs_f64(), reason });
    }

    /// The antenna's position predicted from `pose` (lever arm at `tilt`) against the fix: the
    /// innovation, its Jacobian, and the levelled lever arm.
    fn fix_innovation(
        &self,
        f: &FixObs,
        pose: Pose2,
        tilt: (f64, f64),
    ) -> (Vector2<f64>, SMatrix<f64, 2, N>, Vector3<f64>) {
        let lever = self.mounting.antenna_level_m(tilt.0, tilt.1);
        // the antenna's place as the filter has it: the configured lever arm and what it has learnt
        let (lx, ly) = (lever.x + self.x[AX], lever.y + self.x[AY]);
        let (s, c) = pose.yaw_rad.sin_cos();
        let arm = Vector2::new(c * lx - s * ly, s * lx + c * ly);
        let y = f.antenna - (Vector2::new(pose.x_m, pose.y_m) + arm);
        let mut h = SMatrix::<f64, 2, N>::zeros();
        h[(0, PX)] = 1.0;
        h[(1, PY)] = 1.0;
        h[(0, TH)] = -arm.y;
        h[(1, TH)] = arm.x;
        h.fixed_view_mut::<2, 2>(0, AX).copy_from(&Matrix2::new(c, -s, s, c));
        (y, h, lever)
    }

    /// The tilt the antenna's lever arm is levelled with — the receiver's, else the IMU's — and the
    /// σ of the horizontal error the lever arm leaves when neither knows it (m): an antenna 1.3 m
    /// up on a chassis rolling 2° moves 4.5 cm sideways.
    fn fix_tilt(&self, f: &FixObs) -> ((f64, f64), f64) {
        match f.tilt {
            Some(t) => (t, 0.0),
            None if self.tilt.is_set() => ((self.tilt.roll_rad, self.tilt.pitch_rad), 0.0),
            None => ((0.0, 0.0), self.mounting.antenna_m.z.abs() * UNKNOWN_TILT_SIGMA_RAD),
        }
    }

    fn use_fix(&mut self, f: &FixObs, pose: Pose2, sigma_m: f64) {
        let (tilt, tilt_sigma) = self.fix_tilt(f);
        let (y, h, lever) = self.fix_innovation(f, pose, tilt);
        let r = Matrix2::identity() * (sigma_m * sigma_m + tilt_sigma * tilt_sigma);
        self.tilt_unknown = tilt_sigma > 0.0;
        self.correct(&y, &h, &r);
        if let Some(z) = f.antenna_z_m {
            self.z_m += 0.2 * ((z - lever.z) - self.z_m);
        }
    }

    fn rtk_fix(&mut self, f: &FixObs, out: &mut Outbox) {
        let Some(pose) = self.pose_for(f.time) else { return };
        let (tilt, tilt_sigma) = self.fix_tilt(f);
        self.tilt_unknown = tilt_sigma > 0.0;
        let (y, h, _) = self.fix_innovation(f, pose, tilt);
        let sigma = f.sigma_m * self.c.rtk_sigma_scale;
        let r = Matrix2::identity() * (sigma * sigma + tilt_sigma * tilt_sigma);
        let d2 = self.chi2(&y, &h, &r);
        let t = f.time;
        let in_outage = self.rtk.accepted.is_none_or(|a| since(t, a) > RTK_OUTAGE_S);
        if d2 > self.c.gate_chi2 {
            self.counters.rtk_fixes_rejected += 1;
            self.rtk.passing_since = None;
            out.events.push(LocEvent::FixRejected { t_s: t.as_secs_f64(), innovation_m: y.norm(), chi2: d2 });
            let agree = |a: Vector2<f64>, b: Vector2<f64>| (a - b).norm() < REJOIN_AGREEMENT_M;
            if rejected_in_agreement(&mut self.rtk.failing, t, y, agree, self.c.rtk_rejoin_s) {
                // the fixes agree with each other and not with the estimate, for long: the
                // estimate has drifted — re-anchor it on them
                self.counters.rejoins += 1;
                for i in [PX, PY] {
                    self.p[(i, i)] += y.norm_squared();
                }
                self.use_fix(f, pose, sigma);
                self.rtk.accepted = Some(t);
                out.events.push(LocEvent::Rejoined { t_s: t.as_secs_f64(), innovation_m: y.norm() });
            }
            return;
        }
        self.rtk.failing = None;
        if in_outage {
            let start = *self.rtk.passing_since.get_or_insert(t);
            if since(t, start) < self.c.rtk_debounce_s {
                self.counters.rtk_fixes_held += 1;
                return;
            }
        }
        if in_outage && let Some(last) = self.rtk.accepted {
            let settle = since(t, last).min(self.c.ins_heading_settle_s);
            let settle = std::time::Duration::try_from_secs_f64(settle).unwrap_or_default();
            self.rtk.heading_settles_at = Some(t.saturating_add(settle));
        }
        if self.rtk.passing_since.take().is_some() || self.rtk.out_reported {
            self.rtk.out_reported = false;
            out.events.push(LocEvent::RtkReturned { t_s: t.as_secs_f64(), innovation_m: y.norm() });
        }
        self.counters.rtk_fixes_used += 1;
        self.use_fix(f, pose, sigma);
        self.rtk.accepted = Some(t);
        self.rtk.newest_used = true;
        let settling = self.rtk.heading_settles_at.is_some_and(|s| t < s);
        if settling && f.yaw_rad.is_some() {
            self.counters.headings_settling += 1;
        }
        if let Some(yaw) = f.yaw_rad.filter(|_| !settling)
            && let Some(pose) = self.pose_then(t)
        {
            let y = SVector::<f64, 1>::new(wrap_pi(yaw - pose.yaw_rad));
            let mut h = SMatrix::<f64, 1, N>::zeros();
            h[(0, TH)] = 1.0;
            let r = SMatrix::<f64, 1, 1>::new(self.c.heading_sigma_deg.to_radians().powi(2));
            if self.chi2(&y, &h, &r) <= GATE_HEADING {
                self.rtk.heading_failing = None;
                self.correct(&y, &h, &r);
            } else {
                self.counters.headings_rejected += 1;
                let agree = |a: f64, b: f64| wrap_pi(a - b).abs() < HEADING_REJOIN_AGREEMENT_RAD;
                // the rows measured the heading lately: an INS heading that disagrees with them is
                // the receiver's drift (it carries it a while after RTK returns), not the filter's
                let rows_lately = self.rows_heading_at.is_some_and(|r| since(t, r) <= ROWS_HEADING_TRUSTED_S);
                if !rows_lately
                    && rejected_in_agreement(&mut self.rtk.heading_failing, t, y[0], agree, HEADING_REJOIN_S)
                {
                    self.counters.heading_rejoins += 1;
                    self.p[(TH, TH)] += y[0] * y[0];
                    self.correct(&y, &h, &r);
                    out.events
                        .push(LocEvent::HeadingRejoined { t_s: t.as_secs_f64(), innovation_deg: y[0].to_degrees() });
                }
            }
        }
        self.reanchor_if_due(t, out);
    }

    fn other_fix(&mut self, f: &FixObs) {
        // only when nothing better is left: no scan used lately and the pose uncertain beyond the fix
        let odometer_alive = self.last_scan_used.is_some_and(|t| since(f.time, t) <= 2.0 * self.c.max_input_age_s);
        if odometer_alive || self.position_sigma_m() < 2.0 * f.sigma_m {
            return;
        }
        let Some(pose) = self.pose_for(f.time) else { return };
        // correlated errors: weigh as one fix in ten
        self.use_fix(f, pose, f.sigma_m * 3.0);
        self.counters.other_fixes_used += 1;
    }

    /// The chassis' pose as the odometer reports it when the chassis is at `pose`: the odometer
    /// reads the LiDAR and the localizer turns that into the chassis through the configured
    /// mounting, so a LiDAR turned by `LY` and moved by `LX`, `LL` from it shows the chassis at
    /// `pose ⊕ D`, D = (p + δl − R(δψ)·p, δψ), p the configured place of the LiDAR. With its
    /// Jacobian (3 × N, pose rows x, y, yaw).
    fn seen_by_odometer(&self, pose: Pose2) -> (Pose2, SMatrix<f64, 3, N>) {
        let p = self.mounting.lidar_xy();
        let (sd, cd) = self.x[LY].sin_cos();
        let d = Vector2::new(p.x + self.x[LX] - (cd * p.x - sd * p.y), p.y + self.x[LL] - (sd * p.x + cd * p.y));
        let dd = Vector2::new(sd * p.x + cd * p.y, -cd * p.x + sd * p.y);
        let (s, c) = pose.yaw_rad.sin_cos();
        let r = Matrix2::new(c, -s, s, c);
        let seen =
            Pose2::new(pose.x_m + c * d.x - s * d.y, pose.y_m + s * d.x + c * d.y, wrap_pi(pose.yaw_rad + self.x[LY]));
        let mut b = SMatrix::<f64, 3, N>::zeros();
        b[(0, PX)] = 1.0;
        b[(1, PY)] = 1.0;
        b[(0, TH)] = -s * d.x - c * d.y;
        b[(1, TH)] = c * d.x - s * d.y;
        b[(2, TH)] = 1.0;
        let rdd = r * dd;
        b[(0, LY)] = rdd.x;
        b[(1, LY)] = rdd.y;
        b[(2, LY)] = 1.0;
        b.fixed_view_mut::<2, 2>(0, LX).copy_from(&r);
        (seen, b)
    }

    fn start_chain(&mut self, o: &OdomObs, pose: Pose2, out: &mut Outbox) {
        // o = x' ⊕ q⁻¹: the odometer frame that puts this pose where the filter has the vehicle
        // (as the odometer would see it)
        let (seen, b) = self.seen_by_odometer(pose);
        let frame = compose(seen, inverse(o.pose));
        let rq = {
            let (s, c) = frame.yaw_rad.sin_cos();
            Vector2::new(c * o.pose.x_m - s * o.pose.y_m, s * o.pose.x_m + c * o.pose.y_m)
        };
        // δo = A δx' = A B δx
        let a = Matrix3::new(1.0, 0.0, rq.y, 0.0, 1.0, -rq.x, 0.0, 0.0, 1.0);
        let j: SMatrix<f64, 3, N> = a * b;
        let cross = j * self.p;
        let mut oo = j * self.p * j.transpose();
        let white =
            Vector3::new(self.c.odom_sigma_along_m, self.c.odom_sigma_along_m, self.c.odom_sigma_yaw_deg.to_radians());
        oo += Matrix3::from_diagonal(&white.component_mul(&white));
        for r in 0..3 {
            for c in 0..N {
                self.p[(OX + r, c)] = cross[(r, c)];
                self.p[(c, OX + r)] = cross[(r, c)];
            }
        }
        self.p.fixed_view_mut::<3, 3>(OX, OX).copy_from(&oo);
        self.x[OX] = frame.x_m;
        self.x[OY] = frame.y_m;
        self.x[OT] = frame.yaw_rad;
        let origin = Vector2::new(o.pose.x_m, o.pose.y_m);
        self.chain = Some(Chain { anchor: o.anchor, origin, last: Some((o.time, o.pose, o.z_m)), rejects: 0 });
        self.counters.odometer_frames += 1;
        out.events.push(LocEvent::OdometerFrame { t_s: o.time.as_secs_f64(), anchor: o.anchor });
    }

    fn odometer(&mut self, o: &OdomObs, out: &mut Outbox) {
        if o.predicted_only {
            self.counters.scans_predicted_only += 1;
            self.failed_scans += 1;
            return;
        }
        let Some(pose) = self.pose_for(o.time) else { return };
        let chain = match self.chain {
            Some(c) if c.anchor == o.anchor => c,
            _ => return self.start_chain(o, pose, out),
        };
        let (seen, b) = self.seen_by_odometer(pose);
        let frame = self.odom_frame();
        let (sf, cf) = frame.yaw_rad.sin_cos();
        let dp = Vector2::new(seen.x_m - frame.x_m, seen.y_m - frame.y_m);
        // h = o⁻¹ ⊕ x', its distance from the frame's first position stretched by the scale
        let hp = Vector2::new(cf * dp.x + sf * dp.y, -sf * dp.x + cf * dp.y);
        let stretch = 1.0 + self.x[KS];
        let from_origin = hp - chain.origin;
        let hs = chain.origin + stretch * from_origin;
        let hth = wrap_pi(seen.yaw_rad - frame.yaw_rad);
        let y = Vector3::new(o.pose.x_m - hs.x, o.pose.y_m - hs.y, wrap_pi(o.pose.yaw_rad - hth));
        let rt = Matrix2::new(cf, sf, -sf, cf) * stretch; // (1 + k)·R(−oθ)
        // ∂h/∂x' (position rows through (1 + k)·R(−oθ), the yaw row 1) and x' through the state
        let mut hx = Matrix3::zeros();
        hx.fixed_view_mut::<2, 2>(0, 0).copy_from(&rt);
        hx[(2, 2)] = 1.0;
        let mut h: SMatrix<f64, 3, N> = hx * b;
        h.fixed_view_mut::<2, 2>(0, OX).copy_from(&(-rt));
        // ∂((1 + k)·R(−oθ)·dp)/∂oθ = −(1 + k)·J·h_p
        h[(0, OT)] = stretch * hp.y;
        h[(1, OT)] = -stretch * hp.x;
        h[(0, KS)] = from_origin.x;
        h[(1, KS)] = from_origin.y;
        h[(2, OT)] = -1.0;
        let (sq, cq) = o.pose.yaw_rad.sin_cos();
        let rq = Matrix2::new(cq, -sq, sq, cq);
        let (a, cr) = (self.c.odom_sigma_along_m, self.c.odom_sigma_cross_m);
        let mut rp = rq * Matrix2::new(a * a, 0.0, 0.0, cr * cr) * rq.transpose();
        if let Some(w) = o.weak {
            rp += (self.c.odom_degenerate_factor.powi(2) - 1.0) * a * a * (w * w.transpose());
        }
        let mut r = Matrix3::zeros();
        r.fixed_view_mut::<2, 2>(0, 0).copy_from(&rp);
        r[(2, 2)] = self.c.odom_sigma_yaw_deg.to_radians().powi(2);
        // covariance matching: the configured σ is the odometer's on a good scene; where its
        // innovations say it is noisier (rough ground shakes the sensor, a sparse row), its σ²
        // follows them, so that a noisy odometer is used with its noise rather than refused. The
        // position and the yaw are matched apart: a shaken sensor errs in yaw long before it errs
        // across the row.
        let s = h * self.p * h.transpose() + r;
        let yp = Vector2::new(y.x, y.y);
        let nis_p = s
            .fixed_view::<2, 2>(0, 0)
            .into_owned()
            .try_inverse()
            .map_or(ODOM_NOISE_MAX_SAMPLE, |si| (yp.transpose() * si * yp)[(0, 0)] / 2.0);
        let nis_yaw = if s[(2, 2)] > 0.0 { y.z * y.z / s[(2, 2)] } else { ODOM_NOISE_MAX_SAMPLE };
        let nis = Vector2::new(nis_p, nis_yaw).map(|v| v.min(ODOM_NOISE_MAX_SAMPLE));
        self.odom_noise_scale += (nis - self.odom_noise_scale) / ODOM_NOISE_SCANS;
        let scale = self.odom_noise_scale.map(|v| v.clamp(1.0, ODOM_NOISE_MAX_SCALE));
        r.fixed_view_mut::<2, 2>(0, 0).scale_mut(scale.x);
        r[(2, 2)] *= scale.y;
        let d2 = self.chi2(&y, &h, &r);
        if d2 > GATE_ODOM {
            self.counters.scans_rejected += 1;
            self.failed_scans += 1;
            let rejects = chain.rejects + 1;
            out.events.push(LocEvent::ScanRejected { t_s: o.time.as_secs_f64(), chi2: d2 });
            if rejects >= ODOM_REJECTS_RESTART {
                return self.start_chain(o, pose, out);
            }
            self.chain = Some(Chain { rejects, ..chain });
            return;
        }
        self.correct(&y, &h, &r);
        self.counters.scans_used += 1;
        self.failed_scans = 0;
        self.degenerate_scans = if o.weak.is_some() { self.degenerate_scans + 1 } else { 0 };
        self.last_scan_used = Some(o.time);
        if let Some((t0, p0, z0)) = chain.last {
            let dt = since(o.time, t0);
            if dt > 0.0 {
                let step = Vector2::new(o.pose.x_m - p0.x_m, o.pose.y_m - p0.y_m);
                let forward = step.dot(&Vector2::new(p0.yaw_rad.cos(), p0.yaw_rad.sin()));
                self.inputs.odometer_speed = Some((o.time, forward / dt));
            }
            self.z_m += o.z_m - z0;
        }
        self.chain = Some(Chain { last: Some((o.time, o.pose, o.z_m)), rejects: 0, ..chain });
    }
}

impl Fused {
    /// The LiDAR's place in the navigation frame with the chassis at `pose`: where `[vehicle]`
    /// puts it and what the filter has learnt of that.
    fn lidar_at(&self, pose: Pose2) -> Vector2<f64> {
        let l = self.mounting.lidar_xy() + Vector2::new(self.x[LX], self.x[LL]);
        let (s, c) = pose.yaw_rad.sin_cos();
        Vector2::new(pose.x_m + c * l.x - s * l.y, pose.y_m + s * l.x + c * l.y)
    }

    /// The Jacobian of `dir · lidar_at(pose)` over the state: the position, the yaw
    /// (∂p_l/∂θ = R'(θ)·l) and the LiDAR's learnt place (∂p_l/∂(lx, ll) = R(θ)).
    fn lidar_along(&self, pose: Pose2, dir: Vector2<f64>) -> SMatrix<f64, 1, N> {
        let l = self.mounting.lidar_xy() + Vector2::new(self.x[LX], self.x[LL]);
        let (s, c) = pose.yaw_rad.sin_cos();
        let mut h = SMatrix::<f64, 1, N>::zeros();
        h[(0, PX)] = dir.x;
        h[(0, PY)] = dir.y;
        h[(0, TH)] = dir.dot(&Vector2::new(-s * l.x - c * l.y, c * l.x - s * l.y));
        h[(0, LX)] = dir.dot(&Vector2::new(c, s));
        h[(0, LL)] = dir.dot(&Vector2::new(-s, c));
        h
    }

    /// The rows a scan ending at `t` saw: the perpendicular distance from the LiDAR to the lane's
    /// centre line and the rows' direction, both in the LiDAR's frame, against the lane of the
    /// route the LiDAR is in (and the offset of its centre line, [`RO`]). Used every
    /// `row_update_m` driven, each weighed as its share of the correlation length; gated.
    fn rows(&mut self, t: Stamp, rows: &crate::msg::Rows, out: &mut Outbox) {
        let Some(pose) = self.pose_for(t) else { return };
        let at = self.lidar_at(pose);
        let lidar_yaw = pose.yaw_rad + super::geometry::yaw_of(&self.mounting.t_base_lidar.rotation) + self.x[LY];
        let Some(in_lane) = super::geometry::lane_at(&self.lanes, at, lidar_yaw) else { return };
        let (lane, a, u) = (in_lane.index, in_lane.from, in_lane.dir);
        if self.last_rows_at.is_some_and(|p| (at - p).norm() < self.c.row_update_m) && self.row_lane == Some(lane) {
            return;
        }
        if self.row_lane != Some(lane) {
            // a new lane: its centre line's offset is its own
            self.row_lane = Some(lane);
            self.x[RO] = 0.0;
            for i in 0..N {
                self.p[(RO, i)] = 0.0;
                self.p[(i, RO)] = 0.0;
            }
            self.p[(RO, RO)] = self.c.row_offset_sigma_m.powi(2);
        }
        // the centre line to the LiDAR's left: n·(a − p_l) + offset, n = u turned left
        let n = Vector2::new(-u.y, u.x);
        let predicted_centre = n.dot(&(a - at)) + self.x[RO];
        let predicted_heading = wrap_pi(u.y.atan2(u.x) - lidar_yaw);
        let mut h = SMatrix::<f64, 2, N>::zeros();
        h.set_row(0, &(-self.lidar_along(pose, n)));
        h[(0, RO)] = 1.0;
        h[(1, TH)] = -1.0;
        h[(1, LY)] = -1.0;
        let w = (self.c.row_correlation_m / self.c.row_update_m).max(1.0);
        let cv = rows.covariance;
        let var_heading = (cv[1][1] * w).max(ROWS_MIN_SIGMA_RAD.powi(2));
        let used = match rows.centre_m {
            Some(centre) => {
                let y = Vector2::new(centre - predicted_centre, wrap_pi(rows.heading_rad - predicted_heading));
                let r =
                    Matrix2::new((cv[0][0] * w).max(ROWS_MIN_SIGMA_M.powi(2)), cv[0][1] * w, cv[1][0] * w, var_heading);
                if self.chi2(&y, &h, &r) > GATE_ROWS {
                    false
                } else {
                    self.correct_but(&y, &h, &r, CALIBRATION);
                    self.counters.rows_used += 1;
                    true
                }
            }
            None => {
                let y = SVector::<f64, 1>::new(wrap_pi(rows.heading_rad - predicted_heading));
                let h1 = h.fixed_rows::<1>(1).into_owned();
                let r = SMatrix::<f64, 1, 1>::new(var_heading);
                if self.chi2(&y, &h1, &r) > GATE_HEADING {
                    false
                } else {
                    self.correct_but(&y, &h1, &r, CALIBRATION);
                    self.counters.rows_heading_only += 1;
                    true
                }
            }
        };
        if used {
            self.last_rows_at = Some(at);
            self.rows_heading_at = Some(t);
        } else {
            self.counters.rows_rejected += 1;
        }
        // the rows' ends, along the lane: the lane's end less how far it reaches beyond the trees
        let ends = [
            rows.end_ahead_m().map(|e| (e, in_lane.from + u * in_lane.length_m, 1.0)),
            rows.end_behind_m().map(|e| (e, a, -1.0)),
        ];
        for (seen, lane_end, sign) in ends.into_iter().flatten() {
            // the pose as the updates before this one left it
            let Some(pose) = self.pose_then(t) else { return };
            let dir = u * sign;
            let predicted = dir.dot(&(lane_end - self.lidar_at(pose))) - self.x[RE];
            let mut h = -self.lidar_along(pose, dir);
            h[(0, RE)] = -1.0;
            let y = SVector::<f64, 1>::new(seen - predicted);
            let r = SMatrix::<f64, 1, 1>::new(ROW_END_SIGMA_M.powi(2) * w.min(ROW_END_WEIGHT_MAX));
            if self.chi2(&y, &h, &r) > GATE_HEADING {
                self.counters.row_ends_rejected += 1;
                // ends that agree with each other and not with the estimate, scan after scan: the
                // estimate has drifted along the lane; the ends are believed, the drift taken as the
                // uncertainty it was (the shift compared as the estimate's, the same for an end
                // ahead and one behind)
                let agree = |a: f64, b: f64| (a - b).abs() < ROW_END_REJOIN_AGREEMENT_M;
                if rejected_in_agreement(&mut self.row_end_failing, t, y[0] * sign, agree, ROW_END_REJOIN_S) {
                    let mut position = self.p.fixed_view_mut::<2, 2>(PX, PX);
                    position += dir * dir.transpose() * y[0].powi(2);
                    self.correct_but(&y, &h, &r, CALIBRATION);
                    self.counters.row_end_rejoins += 1;
                    out.events.push(LocEvent::RowEndRejoined { t_s: t.as_secs_f64(), innovation_m: y[0] * sign });
                }
            } else {
                self.row_end_failing = None;
                self.correct_but(&y, &h, &r, CALIBRATION);
                self.counters.row_ends_used += 1;
            }
        }
    }
}

/// The calibration's states: what the rows, a measurement of the vehicle against the orchard, do
/// not move.
const CALIBRATION: &[usize] = &[LY, AX, AY, LX, LL];

impl Estimator for Fused {
    fn calibration(&self) -> Option<Calibration> {
        let v = |i: usize| [self.x[i], self.p[(i, i)].max(0.0).sqrt()];
        let pair = |i: usize, j: usize| [[self.x[i], self.x[j]], [v(i)[1], v(j)[1]]];
        Some(Calibration {
            lidar_yaw_deg: v(LY).map(f64::to_degrees),
            antenna_m: pair(AX, AY),
            lidar_m: pair(LX, LL),
            track_turn_scale: [1.0 + self.x[KW], v(KW)[1]],
            track_speed_scale: [1.0 + self.x[KV], v(KV)[1]],
        })
    }

    fn fix(&mut self, f: &FixObs, out: &mut Outbox) {
        self.last_fix_time = Some(f.time);
        self.rtk.newest_used = false;
        if f.is_rtk_fixed() {
            self.rtk_fix(f, out);
        } else {
            if !self.rtk.out_reported && self.rtk.accepted.is_some_and(|a| since(f.time, a) > RTK_OUTAGE_S) {
                self.rtk.out_reported = true;
                out.events.push(LocEvent::RtkLost { t_s: f.time.as_secs_f64() });
            }
            self.rtk.passing_since = None;
            self.other_fix(f);
        }
    }

    fn odom(&mut self, o: &OdomObs, out: &mut Outbox) {
        self.odometer(o, out);
        if let Some(rows) = &o.rows
            && self.c.rows
        {
            self.rows(o.time, rows, out);
        }
    }

    fn lanes(&mut self, lanes: &[super::geometry::Lane]) {
        self.lanes = lanes.to_vec();
        self.row_lane = None;
    }

    fn imu(&mut self, s: &ImuSample) {
        self.advance(s.stamp);
        let rate = self.tilt.update(s);
        self.inputs.gyro = Some((s.stamp, rate));
    }

    fn tracks(&mut self, t: Stamp, speed_mps: f64, turn_radps: f64) {
        self.advance(t);
        self.inputs.tracks = Some((t, speed_mps, turn_radps));
    }

    fn row_end(&mut self, now: Stamp, out: &mut Outbox) {
        self.row_end_pending = true;
        self.reanchor_if_due(now, out);
    }

    fn estimate(&mut self, now: Stamp, out: &mut Outbox) -> Estimate {
        self.advance(now);
        self.reanchor_if_due(now, out);
        let raw = self.pose();
        // give back the correction since the last output: at the configured rate, and faster in
        // proportion to what is owed, so that corrections that keep coming (track speeds that
        // overstate a turn or the speed, as slipping tracks do) cannot pile up into an offset that
        // grows without end; the tracker steers on this pose
        if let Some((t0, _)) = self.last_output {
            let dt = since(now, t0);
            let n = self.offset.xy().norm();
            let rate = (self.c.correction_rate_mps + n / OFFSET_GIVE_BACK_S).min(2.0 * self.c.correction_rate_mps);
            let dth_rate = self.c.correction_rate_deg_per_s.to_radians() + self.offset.z.abs() / OFFSET_GIVE_BACK_S;
            let (dp, dth) = (rate * dt, dth_rate * dt);
            if n > dp {
                let k = (n - dp) / n;
                self.offset.x *= k;
                self.offset.y *= k;
            } else {
                self.offset.x = 0.0;
                self.offset.y = 0.0;
            }
            self.offset.z = self.offset.z.signum() * (self.offset.z.abs() - dth).clamp(0.0, MAX_YAW_OFFSET_RAD);
        } else {
            self.offset = Vector3::zeros();
        }
        self.last_output = Some((now, raw));
        let pose = Pose2::new(raw.x_m + self.offset.x, raw.y_m + self.offset.y, wrap_pi(raw.yaw_rad + self.offset.z));
        let mut cov = self.p.fixed_view::<3, 3>(PX, PX).into_owned();
        cov += self.offset * self.offset.transpose();
        let (v, _, _) = self.speed(now);
        let (w, _, _) = self.turn_rate(now);
        let mut reasons = Vec::new();
        let rtk = self.rtk_good(now);
        if !rtk {
            reasons.push(HealthReason::NoRtk);
        }
        if self.degenerate_scans >= 5 {
            reasons.push(HealthReason::Degenerate);
        }
        if self.failed_scans >= 5 {
            reasons.push(HealthReason::OdometerFailing);
        }
        let scan_fresh = self.last_scan_used.is_some_and(|t| since(now, t) <= self.c.max_input_age_s);
        let source = if rtk {
            PoseSource::Fused
        } else if scan_fresh {
            PoseSource::Lidar
        } else {
            PoseSource::DeadReckoning
        };
        Estimate { pose, z_m: self.z_m, covariance: cov, source, speed_mps: v, yaw_rate_radps: w, reasons, lost: false }
    }
}

/// The share of the tracks' turn bias in a turn at forward speed `v` and turn rate `w` (rad/s): a
/// skid-steered chassis pulls to one side as its tracks move (forward or pivoting), not at rest.
fn bias_share(v: f64, w: f64) -> f64 {
    // a track's speed: the forward speed and half the turn over a typical 0.6 m gauge
    ((v.abs() + 0.3 * w.abs()) / TRACK_TURN_BIAS_FULL_MPS).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn filter() -> Fused {
        let m = Mounting::new(&crate::vehicle::VehicleConfig::default());
        Fused::new(&LocalizerConfig::default(), m, Stamp::ZERO, Pose2::new(0.0, 0.0, 0.0), 0.01, 0.0)
    }

    /// An RTK fixed fix at `t` of an antenna standing at `antenna` (level), with the INS heading `yaw_rad`.
    fn rtk_fixed(t: Stamp, antenna: Vector3<f64>, yaw_rad: f64) -> FixObs {
        FixObs {
            time: t,
            quality: crate::msg::FixQuality::RtkFixed,
            status: 2,
            antenna: Vector2::new(antenna.x, antenna.y),
            antenna_z_m: None,
            sigma_m: 0.01,
            yaw_rad: Some(yaw_rad),
            tilt: None,
            velocity: None,
        }
    }

    /// A vehicle standing still, the filter sure of a yaw 0.2 rad off: the position tells nothing
    /// of the yaw, the INS heading is refused by its gate — until it has said the same for long.
    #[test]
    fn a_confident_wrong_yaw_is_re_anchored_on_headings_that_agree() {
        let m = Mounting::new(&crate::vehicle::VehicleConfig::default());
        let lever = m.antenna_level_m(0.0, 0.0);
        let mut f = Fused::new(&LocalizerConfig::default(), m, Stamp::ZERO, Pose2::new(0.0, 0.0, 0.2), 0.01, 0.0);
        let mut out = Outbox::default();
        let fix = |t: Stamp| rtk_fixed(t, lever, 0.0);
        let yaw_at = |f: &mut Fused, out: &mut Outbox, until_ms: u64, from_ms: u64| {
            for ms in (from_ms..until_ms).step_by(100) {
                f.tracks(Stamp::from_millis(ms), 0.0, 0.0);
                Estimator::fix(f, &fix(Stamp::from_millis(ms)), out);
            }
            f.estimate(Stamp::from_millis(until_ms), out).pose.yaw_rad
        };
        let early = yaw_at(&mut f, &mut out, 1500, 100);
        assert!(early.abs() > 0.1, "refused by the gate at first: {early}");
        let late = yaw_at(&mut f, &mut out, 6000, 1500);
        assert!(late.abs() < 0.01, "{late}");
        assert_eq!(f.counters.heading_rejoins, 1);
        assert!(out.events.iter().any(|e| matches!(e, LocEvent::HeadingRejoined { .. })), "{:?}", out.events);
    }

    /// RTK returns after an outage with the receiver's INS heading still carrying the outage's
    /// drift (3° here): its headings are set aside for as long as the outage lasted, up to
    /// `ins_heading_settle_s`, and used after.
    #[test]
    fn after_an_outage_the_ins_heading_is_set_aside_while_it_settles() {
        // the outage counts from the last fix used to the first used again, 1 s of debounce later
        for (outage_s, settle_s) in [(40u64, 15u64), (4, 5)] {
            let m = Mounting::new(&crate::vehicle::VehicleConfig::default());
            let lever = m.antenna_level_m(0.0, 0.0);
            let mut f = Fused::new(&LocalizerConfig::default(), m, Stamp::ZERO, Pose2::new(0.0, 0.0, 0.0), 0.01, 0.0);
            let mut out = Outbox::default();
            let drift = 3f64.to_radians();
            let mut yaw_at = |f: &mut Fused, from_s: u64, until_s: u64, yaw: Option<f64>| {
                for ms in (from_s * 1000..until_s * 1000).step_by(100) {
                    f.tracks(Stamp::from_millis(ms), 0.0, 0.0);
                    if let Some(yaw) = yaw {
                        Estimator::fix(f, &rtk_fixed(Stamp::from_millis(ms), lever, yaw), &mut out);
                    }
                }
                f.estimate(Stamp::from_millis(until_s * 1000), &mut out).pose.yaw_rad
            };
            yaw_at(&mut f, 0, 2, Some(0.0));
            yaw_at(&mut f, 2, 2 + outage_s, None);
            let back = 2 + outage_s;
            // the debounce (1 s), then the settling: the yaw is where it was
            let settled = yaw_at(&mut f, back, back + 1 + settle_s, Some(drift));
            assert!(settled.abs() < 0.05 * drift, "outage {outage_s} s: {settled}");
            let set_aside = f.counters.headings_settling;
            assert!((10 * settle_s - 1..=10 * settle_s).contains(&set_aside), "{set_aside}");
            // then the receiver's heading is used again
            let used = yaw_at(&mut f, back + 1 + settle_s, back + 6 + settle_s, Some(drift));
            assert!(used > 0.5 * drift, "outage {outage_s} s: {used}");
            assert!(f.counters.headings_settling <= set_aside + 1, "{}", f.counters.headings_settling);
        }
    }

    #[test]
    fn the_tracks_carry_the_pose_forward_and_the_covariance_grows() {
        let mut f = filter();
        let mut out = Outbox::default();
        for k in 0..=100u64 {
            f.tracks(Stamp::from_millis(10 * k), 0.3, 0.0);
        }
        let e = f.estimate(Stamp::from_millis(1000), &mut out);
        assert!((e.pose.x_m - 0.3).abs() < 1e-9 && e.pose.y_m.abs() < 1e-12, "{:?}", e.pose);
        // a second without a fix: dead reckoning, and the σ along the way grows by the speed's σ
        assert!(e.covariance[(0, 0)] > 3e-4 && e.source == PoseSource::DeadReckoning, "{e:?}");
    }
}
