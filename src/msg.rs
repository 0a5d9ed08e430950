//! The messages that cross modules and threads: what the devices produce (GNSS fixes, IMU samples,
//! LiDAR scans), what the odometer and the localizer estimate (odometer poses, the navigation pose),
//! what the tracker commands (track speeds) and what the motor driver reports. A leaf: every module
//! may use it, it uses only [`time`](crate::time) and [`geo`](crate::geo), so that no device imports
//! the tracker to learn what a track speed is and no estimator imports a codec to learn what a scan is.
//!
//! Every message carries a [`Stamp`]: monotonic nanoseconds on the run's clock, assigned once at the
//! I/O boundary (see [`time`](crate::time) for the one time base of a run).

use nalgebra::{Isometry3, Matrix6};
use serde::{Deserialize, Serialize};

use crate::geo::GeoPoint;
use crate::time::Stamp;

// ---- GNSS ----

/// Quality of a position solution, unified across receivers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FixQuality {
    #[default]
    NoFix,
    /// Autonomous single-point solution (≈ 1.5 m).
    Single,
    /// Code-differential (DGPS, ≈ 0.5 m).
    Dgps,
    /// Satellite-based augmentation.
    Sbas,
    /// Precise point positioning (converging or converged).
    Ppp,
    RtkFloat,
    RtkFixed,
    /// Propagated by the INS or dead reckoning without a fresh GNSS solution.
    DeadReckoning,
    Manual,
    Simulator,
}

/// ROS `sensor_msgs/NavSatStatus` status values (the paper's "status").
pub const STATUS_NO_FIX: i8 = -1;
pub const STATUS_FIX: i8 = 0;
pub const STATUS_SBAS_FIX: i8 = 1;
pub const STATUS_GBAS_FIX: i8 = 2;

impl FixQuality {
    /// The name used in configuration and reports.
    pub fn as_str(self) -> &'static str {
        match self {
            FixQuality::NoFix => "no_fix",
            FixQuality::Single => "single",
            FixQuality::Dgps => "dgps",
            FixQuality::Sbas => "sbas",
            FixQuality::Ppp => "ppp",
            FixQuality::RtkFloat => "rtk_float",
            FixQuality::RtkFixed => "rtk_fixed",
            FixQuality::DeadReckoning => "dead_reckoning",
            FixQuality::Manual => "manual",
            FixQuality::Simulator => "simulator",
        }
    }

    /// The `NavSatStatus` status of this quality.
    pub fn nav_sat_status(self, rtk_float_is_differential: bool) -> i8 {
        match self {
            FixQuality::RtkFixed => STATUS_GBAS_FIX,
            FixQuality::RtkFloat if rtk_float_is_differential => STATUS_GBAS_FIX,
            FixQuality::RtkFloat | FixQuality::Dgps | FixQuality::Sbas => STATUS_SBAS_FIX,
            FixQuality::Single | FixQuality::Ppp => STATUS_FIX,
            FixQuality::NoFix | FixQuality::DeadReckoning | FixQuality::Manual | FixQuality::Simulator => STATUS_NO_FIX,
        }
    }
}

/// One receiver epoch.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct GnssFix {
    /// Receive time of the sentence that completed the epoch.
    pub stamp: Stamp,
    /// UTC time of day of the epoch, when a sentence gave one.
    pub time_of_day_ms: Option<u32>,
    pub position: Option<GeoPoint>,
    /// Ellipsoidal height where the receiver gives the geoid separation, else height above MSL.
    pub height_m: Option<f64>,
    pub quality: FixQuality,
    /// The paper's status (ROS `NavSatStatus`): 2 = differential (RTK) solution.
    pub status: i8,
    pub satellites: Option<u32>,
    pub hdop: Option<f64>,
    /// Horizontal standard deviation √(σ_lat² + σ_lon²), when the receiver gives one (GST, BESTPOS,
    /// INSPVAX).
    pub horizontal_sigma_m: Option<f64>,
    /// True heading, clockwise from north.
    pub heading_true_deg: Option<f64>,
    /// Whether the receiver vouches for the heading (INS aligned, or an HDT solution).
    pub heading_valid: bool,
    /// Attitude as the receiver reports it: pitch nose up positive, roll right side down positive
    /// (degrees).
    pub pitch_deg: Option<f64>,
    pub roll_deg: Option<f64>,
    /// East, north, up.
    pub velocity_enu_mps: Option<[f64; 3]>,
    /// Speed and course over ground (RMC, VTG).
    pub speed_mps: Option<f64>,
    pub course_true_deg: Option<f64>,
    pub diff_age_s: Option<f64>,
    /// INS status as the receiver names it (`INS_SOLUTION_GOOD`, `$GPFPD` status, …).
    pub ins_status: Option<String>,
    /// The wire names of the sentences merged into this fix, in arrival order.
    pub sentences: Vec<String>,
}

// ---- IMU ----

/// One IMU sample: angular rate and specific force (gravity included) in the body frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuSample {
    /// Measurement time.
    pub stamp: Stamp,
    pub gyro_radps: [f64; 3],
    pub accel_mps2: [f64; 3],
}

// ---- LiDAR ----

/// One point of a scan, in the sensor frame (REP-103: x forward, y left, z up).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ScanPoint {
    pub xyz_m: [f32; 3],
    pub intensity: u8,
    /// 0 is the lowest beam.
    pub ring: u8,
    /// Firing time after the scan's first point (for deskewing).
    pub time_offset_ns: u32,
}

/// One revolution.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Scan {
    /// Time of the first point (receive clock).
    pub start: Stamp,
    /// Time of the last point (receive clock).
    pub end: Stamp,
    pub points: Vec<ScanPoint>,
    /// Sensor-clock time of the first point, when the packets carried one.
    pub sensor_start_ns: Option<u64>,
    /// Began at the split azimuth (and was not cut short).
    pub complete: bool,
    /// Packets of this revolution, with or without points in range (the packet split between two
    /// scans counts in both).
    pub packets: u32,
    /// Packets missing from the sequence (sensor-time gaps).
    pub lost_packets: u32,
    /// Packets that arrived after a later one.
    pub reordered_packets: u32,
}

// ---- odometer ----

/// The rows' end is taken as seen when both rows' last trees are nearer than this (m): trunks are
/// found reliably to 6–7 m (the beams that reach the trunks' band thin out beyond), so a row that
/// goes on shows trees beyond this in at least one of the two rows.
pub const END_WITHIN_M: f64 = 4.5;
/// The two rows' last trees within this of each other (m): one tree's spacing and a little.
pub const END_AGREE_M: f64 = 2.0;

/// One row as seen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Row {
    /// Perpendicular distance from the sensor to the row's line, positive to the left (m).
    pub offset_m: f64,
    /// Trees fitted.
    pub trees: u32,
    /// The first and last tree along the row, from the sensor (m; negative behind).
    pub first_m: f64,
    pub last_m: f64,
    /// Whether something stands in the row's line beyond its last (first) tree, farther than the
    /// trunks are found: the row goes on past a gap, it does not end there.
    pub more_ahead: bool,
    pub more_behind: bool,
}

/// What one scan says of the rows, in the sensor frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Rows {
    /// Direction of the rows from the sensor's x axis (rad), within ±25°.
    pub heading_rad: f64,
    pub left: Option<Row>,
    pub right: Option<Row>,
    /// Perpendicular distance from the sensor to the lane's centre line (midway between the two
    /// rows), positive to the left; only with both rows (m).
    pub centre_m: Option<f64>,
    /// Covariance of (centre, heading); without a centre only the heading's entry is meaningful.
    pub covariance: [[f64; 2]; 2],
    /// σ of the trees about their lines (m).
    pub residual_m: f64,
    /// The reach the rows were looked for within (m).
    pub reach_m: f64,
}

impl Rows {
    /// Distance ahead of the sensor to where the trees stop, when both rows' ends are in view and
    /// agree (within [`END_AGREE_M`]: rows are planted to one headland line, and a gap in one row
    /// leaves the other going on); the farther of the two, so that a missing last tree in one row
    /// is not taken for the end.
    pub fn end_ahead_m(&self) -> Option<f64> {
        let (l, r) = (self.left?, self.right?);
        if l.more_ahead || r.more_ahead {
            return None;
        }
        self.end_of(l.last_m, r.last_m)
    }

    /// Distance behind the sensor to where the trees start (positive), as [`Rows::end_ahead_m`].
    pub fn end_behind_m(&self) -> Option<f64> {
        let (l, r) = (self.left?, self.right?);
        if l.more_behind || r.more_behind {
            return None;
        }
        self.end_of(-l.first_m, -r.first_m)
    }

    /// The rows' end from the two rows' outermost trees, each at `a`, `b` (m, positive the way
    /// looked), if both are in view and agree.
    fn end_of(&self, a: f64, b: f64) -> Option<f64> {
        let far = a.max(b);
        ((a - b).abs() <= END_AGREE_M && far > 0.0 && far < END_WITHIN_M.min(self.reach_m)).then_some(far)
    }
}

/// One pose of the odometer.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OdomPose {
    /// Time of the scan's last point, where the pose applies.
    pub stamp: Stamp,
    /// Odometer frame ← sensor at `stamp`.
    #[serde(skip)]
    pub pose: Isometry3<f64>,
    /// 6 × 6 covariance of the pose, rotation (rad) first, then translation (m), odometer frame.
    #[serde(skip)]
    pub covariance: Matrix6<f64>,
    /// Along a direction the scan hardly constrains.
    pub degenerate: bool,
    /// That direction (odometer frame), when degenerate.
    pub weak_direction: Option<[f64; 3]>,
    /// Smallest over largest eigenvalue of the translation information.
    pub conditioning: f64,
    /// Share of the scan's points with a correspondence in the map, 0..1; 0 when registration failed.
    pub quality: f64,
    pub fitness: f64,
    pub iterations: usize,
    pub points: usize,
    /// This scan started a keyframe.
    pub keyframe: bool,
    /// Registration failed and the pose is the prediction.
    pub predicted_only: bool,
    /// Resets before this pose: the poses of one anchor share a frame, a new anchor starts a new
    /// one (its first pose is the pose the reset gave).
    pub anchor: u32,
    /// The tree rows seen in the scan (`odometry::rows`), sensor frame.
    pub rows: Option<Rows>,
}

// ---- the localizer ----

/// Where the navigation pose comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseSource {
    /// No estimate yet (the frame is not set).
    #[default]
    None,
    /// The GNSS/INS solution (the paper's status 2).
    Gnss,
    /// The LiDAR odometer.
    Lidar,
    /// A filter of both (`[localizer] method = "fused"`, `"gnss_ins_akf"`).
    Fused,
    /// Carried forward by the IMU and the track speeds alone.
    DeadReckoning,
}

/// Whether the pose may be steered by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Health {
    /// Good to steer by.
    Ok,
    /// Usable, with a reason to watch it (listed in [`NavPose::reasons`]).
    Degraded,
    /// Not to be steered by.
    #[default]
    Lost,
}

/// Why a pose is degraded or lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HealthReason {
    /// The odometer frame is not set yet (no good RTK fix with an INS heading so far).
    NoFrame,
    /// No GNSS fix for longer than the localizer's limit.
    GnssSilent,
    /// No odometer pose for longer than the localizer's limit.
    LidarSilent,
    /// GNSS is not RTK fixed (or its fixes are being rejected).
    NoRtk,
    /// The odometer flagged the last scans as degenerate (a corridor).
    Degenerate,
    /// The odometer could not register the last scans.
    OdometerFailing,
    /// The position uncertainty exceeds the localizer's limit.
    Uncertain,
}

/// The localizer's pose of the vehicle: the chassis centre on the ground, in the odometer frame of
/// eq. 12 (REP-103: x forward at the start, y left, yaw counter-clockwise).
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct NavPose {
    /// The time the pose is for.
    pub stamp: Stamp,
    pub x_m: f64,
    pub y_m: f64,
    /// Height of the chassis centre's ground point above the frame's origin.
    pub z_m: f64,
    pub yaw_rad: f64,
    /// Forward speed and yaw rate, as estimated.
    pub speed_mps: f64,
    pub yaw_rate_radps: f64,
    /// Covariance of (x, y, yaw): m², m·rad, rad², row-major.
    pub covariance: [[f64; 3]; 3],
    pub source: PoseSource,
    /// Quality of the latest GNSS fix.
    pub fix_quality: FixQuality,
    /// Age of the latest GNSS fix and of the latest odometer pose, at `stamp`.
    pub fix_age_s: Option<f64>,
    pub scan_age_s: Option<f64>,
    pub health: Health,
    pub reasons: Vec<HealthReason>,
}

impl NavPose {
    pub fn planar(&self) -> crate::geo::Pose2 {
        crate::geo::Pose2::new(self.x_m, self.y_m, self.yaw_rad)
    }

    /// The semi-major axis of the 95 % position error ellipse (m).
    pub fn position_sigma95_m(&self) -> f64 {
        let [[a, b, _], [_, d, _], _] = self.covariance;
        let mean = 0.5 * (a + d);
        let radius = (0.25 * (a - d) * (a - d) + b * b).sqrt();
        // 95 % of a 2-D Gaussian lies within √5.991 σ along each principal axis
        (5.991 * (mean + radius).max(0.0)).sqrt()
    }

    /// The 95 % bounds of the position error along the unit direction `(cos, sin)` and across it
    /// (m; 1.96 σ each).
    pub fn position_sigma95_along_across_m(&self, (cos, sin): (f64, f64)) -> (f64, f64) {
        let [[xx, xy, _], [_, yy, _], _] = self.covariance;
        let along = (cos * cos * xx + 2.0 * sin * cos * xy + sin * sin * yy).max(0.0).sqrt();
        let across = (sin * sin * xx - 2.0 * sin * cos * xy + cos * cos * yy).max(0.0).sqrt();
        (1.96 * along, 1.96 * across)
    }
}

// ---- tracks and motor driver ----

/// Commanded or measured track speeds, forward positive.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct TrackSpeeds {
    pub left_mps: f64,
    pub right_mps: f64,
}

impl TrackSpeeds {
    pub const ZERO: TrackSpeeds = TrackSpeeds { left_mps: 0.0, right_mps: 0.0 };
}

/// What the driver said about one channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct ChannelReport {
    /// Whether the channel is enabled, when the protocol tells.
    pub enabled: Option<bool>,
    /// Whether any fault bit is set.
    pub fault: bool,
    /// The raw fault/status word.
    pub word: u16,
}

/// Where the motor driver's state machine is (`motor::machine` draws its diagram).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum DrivePhase {
    Enabling,
    Running,
    Faulted,
    CommLost,
    Stopping,
    Stopped,
}

/// Everything the machine counted since it started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct DriveCounters {
    /// Requests released to the wire.
    pub frames_sent: u64,
    /// Answers of the driver (to the request in flight or not).
    pub replies: u64,
    pub heartbeats: u64,
    /// Requests that got no answer within `reply_timeout_ms`.
    pub reply_timeouts: u64,
    /// SDO aborts / Modbus exceptions.
    pub rejected: u64,
    /// Messages not addressed to us.
    pub ignored: u64,
    /// Messages (or bytes) that did not decode.
    pub decode_errors: u64,
    /// Transitions into `Faulted` on a reported fault.
    pub faults_seen: u64,
    pub comm_losses: u64,
    /// Returns to `Enabling` after having run, faulted or lost the link.
    pub reenables: u64,
    /// Times the command went stale (older than `command_timeout_ms`) and zero was sent instead.
    pub stale_commands: u64,
    /// Commands with a non-finite speed (sent as zero).
    pub invalid_commands: u64,
    /// Cycles whose speed had to be bounded to the rated speed.
    pub saturated_commands: u64,
    /// Queued speeds and queries dropped because a newer cycle superseded them.
    pub superseded: u64,
    /// I/O errors of the adapter (counted by `driver.rs`).
    pub io_errors: u64,
}

/// The latest measurements, as far as the protocol reports them.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct DriveTelemetry {
    pub motor_rpm: [Option<f64>; 2],
    /// The measured speeds as track speeds (m/s, forward positive).
    pub track_mps: [Option<f64>; 2],
    pub current_raw: [Option<u16>; 2],
    pub bus_voltage_raw: Option<u16>,
    pub temperature_raw: Option<u32>,
}

/// A snapshot for logs, `orchard-nav` status output and tests.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MotorStatus {
    pub phase: DrivePhase,
    /// The track speeds the last cycle put on the wire (zero unless running on a fresh command).
    pub commanded: TrackSpeeds,
    pub command_fresh: bool,
    /// Whether each side's channel is confirmed enabled (left, right).
    pub enabled: [bool; 2],
    /// The driver's latest report per side (left, right).
    pub reports: [Option<ChannelReport>; 2],
    pub telemetry: DriveTelemetry,
    pub counters: DriveCounters,
    pub last_decode_error: Option<String>,
}
