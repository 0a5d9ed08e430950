//! What a run shows of itself to Foxglove: the robot's state as Foxglove messages on fixed topics,
//! encoded and stamped, for any sink — the daemon's MCAP file and live WebSocket view
//! (`daemon::view`) log what [`Encoder`] gives them, unchanged.
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/pose` | `foxglove.PoseInFrame` | the localizer's pose, frame `odom` |
//! | `/tf` | `foxglove.FrameTransforms` | `odom` → `base_link` (and `base_link` → `lidar` once the mount is set) |
//! | `/path` | `foxglove.PosesInFrame` | the driven path, one pose per [`PATH_SPACING_M`], at most [`PATH_MAX_POSES`] |
//! | `/gnss` | `foxglove.LocationFix` | the fixes with a position, covariance from the receiver's σ |
//! | `/gnss/status` | `orchard.GnssStatus` (JSON) | quality, status, satellites, HDOP, σ, age of corrections |
//! | `/scan` | `foxglove.PointCloud` | the scans as taken, frame `lidar`, `x y z intensity` float32 |
//! | `/route` | `foxglove.SceneUpdate` | the route in `odom`, one line per lane, turn or path stretch |
//! | `/nav` | `orchard.Nav` (JSON) | the navigator's mode, pose source and fix quality; the commanded track speeds |
//! | `/log` | `foxglove.Log` | the daemon's events |
//!
//! **Time.** Every message's log time (and its `timestamp`) is `time_base.unix_ns(stamp)`, the UTC of
//! the stamp it carries on the run's one time base.
//!
//! **The driven path** is bounded: a pose joins it when it is [`PATH_SPACING_M`] from the last one
//! kept; when the path holds [`PATH_MAX_POSES`], every other pose goes and the spacing doubles, so
//! the path covers the whole run in bounded memory. The published path always ends with the latest
//! pose, and is republished at most every [`PATH_PERIOD`] (by the poses' stamps) and once more at
//! the end ([`Encoder::finish`]).
//!
//! **Odd input.** Poses with a non-finite position or yaw, fixes with a non-finite latitude or
//! longitude, route points that are not finite and a non-finite LiDAR mount are skipped and counted
//! ([`Encoder::invalid`]); nothing a message holds makes the encoder panic.
//!
//! Pure: messages and their stamps in, encoded messages out. Sinks, threads and files are the
//! caller's.

use std::time::Duration;

use foxglove::schemas::{
    Color, FrameTransform, FrameTransforms, LinePrimitive, LocationFix, Log, PackedElementField, Point3, PointCloud,
    Pose, PoseInFrame, PosesInFrame, Quaternion, SceneEntity, SceneUpdate, Timestamp, Vector3, line_primitive,
    location_fix, log, packed_element_field,
};
use foxglove::{Encode, Schema};
use nalgebra::Isometry3;
use serde_json::json;

use crate::control::route::{Route, Section};
use crate::msg::{FixQuality, GnssFix, NavPose, Scan, TrackSpeeds};
use crate::time::{Stamp, TimeBase};

/// Spacing of the driven path's poses (doubled each time the path reaches [`PATH_MAX_POSES`]).
pub const PATH_SPACING_M: f64 = 0.2;
/// Most poses the driven path keeps: when full, every other pose is dropped and the spacing doubles,
/// so the path covers the whole run in bounded memory (the published path ends with the latest pose).
pub const PATH_MAX_POSES: usize = 2000;
/// `/path` is republished at most this often (by the poses' stamps), and once more at the end.
pub const PATH_PERIOD: Duration = Duration::from_secs(2);

/// The topics, each with its index into a sink's channel table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Topic {
    Pose,
    Tf,
    Path,
    Gnss,
    GnssStatus,
    Scan,
    Route,
    Nav,
    Log,
}

impl Topic {
    pub const ALL: [Topic; 9] = [
        Topic::Pose,
        Topic::Tf,
        Topic::Path,
        Topic::Gnss,
        Topic::GnssStatus,
        Topic::Scan,
        Topic::Route,
        Topic::Nav,
        Topic::Log,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Topic::Pose => "/pose",
            Topic::Tf => "/tf",
            Topic::Path => "/path",
            Topic::Gnss => "/gnss",
            Topic::GnssStatus => "/gnss/status",
            Topic::Scan => "/scan",
            Topic::Route => "/route",
            Topic::Nav => "/nav",
            Topic::Log => "/log",
        }
    }

    /// The topic's place in [`Topic::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// The topic's schema and message encoding, for the channel a sink opens for it.
    pub fn schema(self) -> (Option<Schema>, String) {
        match self {
            Topic::Pose => schema_of::<PoseInFrame>(),
            Topic::Tf => schema_of::<FrameTransforms>(),
            Topic::Path => schema_of::<PosesInFrame>(),
            Topic::Gnss => schema_of::<LocationFix>(),
            Topic::GnssStatus => json_schema("orchard.GnssStatus", GNSS_STATUS_SCHEMA),
            Topic::Scan => schema_of::<PointCloud>(),
            Topic::Route => schema_of::<SceneUpdate>(),
            Topic::Nav => json_schema("orchard.Nav", NAV_SCHEMA),
            Topic::Log => schema_of::<Log>(),
        }
    }
}

/// One encoded message: its topic, its bytes in the topic's encoding, and its log time (UTC ns).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Message {
    pub topic: Topic,
    pub bytes: Vec<u8>,
    pub log_time: u64,
}

/// The log level of a `/log` line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    Debug,
    Info,
    Warning,
    Error,
    Fatal,
}

impl From<tracing::Level> for Level {
    fn from(l: tracing::Level) -> Level {
        match l {
            tracing::Level::ERROR => Level::Error,
            tracing::Level::WARN => Level::Warning,
            tracing::Level::INFO => Level::Info,
            _ => Level::Debug,
        }
    }
}

/// The driven path: one pose per `spacing_m`, at most `max` of them (when full, every other pose
/// goes and the spacing doubles).
#[derive(Debug, Clone)]
struct Trail {
    poses: Vec<Pose>,
    spacing_m: f64,
    max: usize,
    changed: bool,
    published_at: Option<Stamp>,
    /// The stamp of the latest pose pushed.
    latest: Stamp,
    /// The latest pose pushed, which ends the published path even when closer than the spacing.
    last_pose: Option<Pose>,
}

impl Trail {
    fn new(spacing_m: f64, max: usize) -> Trail {
        Trail {
            poses: Vec::new(),
            spacing_m,
            max: max.max(2),
            changed: false,
            published_at: None,
            latest: Stamp::ZERO,
            last_pose: None,
        }
    }

    fn push(&mut self, stamp: Stamp, pose: Pose) {
        self.latest = self.latest.max(stamp);
        self.last_pose = Some(pose);
        self.changed = true;
        let far = match (self.poses.last().and_then(|p| p.position.as_ref()), pose.position.as_ref()) {
            (Some(a), Some(b)) => (a.x - b.x).hypot(a.y - b.y) >= self.spacing_m,
            _ => true,
        };
        if !far {
            return;
        }
        self.poses.push(pose);
        if self.poses.len() > self.max {
            let last = self.poses.len() - 1;
            let mut i = 0;
            self.poses.retain(|_| {
                let keep = i % 2 == 0 || i == last;
                i += 1;
                keep
            });
            self.spacing_m *= 2.0;
        }
    }

    /// The kept poses, ended by the latest one.
    fn path(&self) -> Vec<Pose> {
        let mut poses = self.poses.clone();
        if let Some(last) = self.last_pose
            && poses.last() != Some(&last)
        {
            poses.push(last);
        }
        poses
    }

    /// Whether to republish at `stamp`.
    fn due(&self, stamp: Stamp) -> bool {
        self.changed && self.published_at.is_none_or(|t| stamp.saturating_since(t) >= PATH_PERIOD || stamp < t)
    }
}

const NAV_SCHEMA: &str = r#"{
  "title": "orchard.Nav",
  "type": "object",
  "properties": {
    "kind": { "type": "string", "enum": ["mode", "command"] },
    "mode": { "type": "string" },
    "source": { "type": "string" },
    "fix_quality": { "type": "string" },
    "left_mps": { "type": ["number", "null"] },
    "right_mps": { "type": ["number", "null"] }
  },
  "required": ["kind"]
}"#;

const GNSS_STATUS_SCHEMA: &str = r#"{
  "title": "orchard.GnssStatus",
  "type": "object",
  "properties": {
    "quality": { "type": "string" },
    "status": { "type": "integer" },
    "satellites": { "type": ["integer", "null"] },
    "hdop": { "type": ["number", "null"] },
    "horizontal_sigma_m": { "type": ["number", "null"] },
    "diff_age_s": { "type": ["number", "null"] },
    "heading_true_deg": { "type": ["number", "null"] },
    "heading_valid": { "type": "boolean" },
    "ins_status": { "type": ["string", "null"] },
    "has_position": { "type": "boolean" }
  },
  "required": ["quality", "status"]
}"#;

/// The robot's state as Foxglove messages; see the module docs. Each call gives the messages it
/// makes, in the order a sink logs them (none for a skipped input; a message that fails to encode is
/// left out).
#[derive(Debug, Clone)]
pub struct Encoder {
    time_base: TimeBase,
    trail: Trail,
    lidar_mount: Option<FrameTransform>,
    invalid: u64,
}

impl Encoder {
    pub fn new(time_base: TimeBase) -> Encoder {
        Encoder { time_base, trail: Trail::new(PATH_SPACING_M, PATH_MAX_POSES), lidar_mount: None, invalid: 0 }
    }

    /// Inputs skipped so far for non-finite values.
    pub fn invalid(&self) -> u64 {
        self.invalid
    }

    /// Where the LiDAR sits on the chassis (`[vehicle]`'s `t_base_lidar`): from now on `/tf` also
    /// carries `base_link` → `lidar`, so the scans show in the `odom` frame. A non-finite mount is
    /// skipped.
    pub fn set_lidar_mount(&mut self, base_lidar: &Isometry3<f64>) {
        let t = base_lidar.translation.vector;
        let q = base_lidar.rotation;
        let finite = t.iter().chain(q.coords.iter()).all(|v| v.is_finite());
        if !finite {
            self.invalid += 1;
            return;
        }
        self.lidar_mount = Some(FrameTransform {
            timestamp: None,
            parent_frame_id: "base_link".into(),
            child_frame_id: "lidar".into(),
            translation: Some(Vector3 { x: t.x, y: t.y, z: t.z }),
            rotation: Some(Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }),
        });
    }

    /// The localizer's pose: `/pose`, `/tf`, and the driven path (`/path`, every [`PATH_PERIOD`]).
    pub fn pose(&mut self, p: &NavPose) -> Vec<Message> {
        let mut out = Vec::new();
        if ![p.x_m, p.y_m, p.z_m, p.yaw_rad].iter().all(|v| v.is_finite()) {
            self.invalid += 1;
            return out;
        }
        let unix = self.time_base.unix_ns(p.stamp);
        let timestamp = Some(timestamp(unix));
        let pose = Pose {
            position: Some(Vector3 { x: p.x_m, y: p.y_m, z: p.z_m }),
            orientation: Some(yaw_quaternion(p.yaw_rad)),
        };
        push(&mut out, Topic::Pose, &PoseInFrame { timestamp, frame_id: "odom".into(), pose: Some(pose) }, unix);
        let mut transforms = vec![FrameTransform {
            timestamp,
            parent_frame_id: "odom".into(),
            child_frame_id: "base_link".into(),
            translation: pose.position,
            rotation: pose.orientation,
        }];
        if let Some(mount) = &self.lidar_mount {
            transforms.push(FrameTransform { timestamp, ..mount.clone() });
        }
        push(&mut out, Topic::Tf, &FrameTransforms { transforms }, unix);
        self.trail.push(p.stamp, pose);
        if self.trail.due(p.stamp) {
            out.extend(self.path_at(p.stamp));
        }
        out
    }

    /// The driven path as it stands, stamped `stamp`; it counts as published.
    fn path_at(&mut self, stamp: Stamp) -> Option<Message> {
        let unix = self.time_base.unix_ns(stamp);
        let msg = PosesInFrame { timestamp: Some(timestamp(unix)), frame_id: "odom".into(), poses: self.trail.path() };
        self.trail.changed = false;
        self.trail.published_at = Some(stamp);
        encode(&msg).map(|bytes| Message { topic: Topic::Path, bytes, log_time: unix })
    }

    /// The end of the run: the driven path once more, stamped with the latest pose, if it changed
    /// since it was last published.
    pub fn finish(&mut self) -> Vec<Message> {
        if self.trail.changed { self.path_at(self.trail.latest).into_iter().collect() } else { Vec::new() }
    }

    /// A GNSS epoch: `/gnss` when it has a position, `/gnss/status` always.
    pub fn fix(&mut self, f: &GnssFix) -> Vec<Message> {
        let mut out = Vec::new();
        let unix = self.time_base.unix_ns(f.stamp);
        let status = json!({
            "quality": f.quality.as_str(),
            "status": f.status,
            "satellites": f.satellites,
            "hdop": f.hdop,
            "horizontal_sigma_m": f.horizontal_sigma_m,
            "diff_age_s": f.diff_age_s,
            "heading_true_deg": f.heading_true_deg,
            "heading_valid": f.heading_valid,
            "ins_status": f.ins_status,
            "has_position": f.position.is_some(),
        });
        push_json(&mut out, Topic::GnssStatus, &status, unix);
        let Some(position) = f.position else { return out };
        if !(position.lat_deg.is_finite() && position.lon_deg.is_finite()) {
            self.invalid += 1;
            return out;
        }
        let (position_covariance, covariance_type) = match f.horizontal_sigma_m.filter(|s| s.is_finite() && *s >= 0.0) {
            // the receiver's σ is √(σ_lat² + σ_lon²): half of its square on each axis; the height's
            // error taken as twice the horizontal one's per axis (receivers give it apart, or not)
            Some(h) => {
                let axis = 0.5 * h * h;
                (
                    vec![axis, 0.0, 0.0, 0.0, axis, 0.0, 0.0, 0.0, 4.0 * axis],
                    location_fix::PositionCovarianceType::Approximated,
                )
            }
            None => (vec![0.0; 9], location_fix::PositionCovarianceType::Unknown),
        };
        let msg = LocationFix {
            timestamp: Some(timestamp(unix)),
            frame_id: "gnss".into(),
            latitude: position.lat_deg,
            longitude: position.lon_deg,
            // ROS's convention for no altitude
            altitude: f.height_m.unwrap_or(f64::NAN),
            position_covariance,
            position_covariance_type: covariance_type as i32,
            color: Some(quality_color(f.quality)),
        };
        push(&mut out, Topic::Gnss, &msg, unix);
        out
    }

    /// A scan, its points as taken, stamped with its last point (where the odometer's pose applies).
    pub fn scan(&self, s: &Scan) -> Vec<Message> {
        let unix = self.time_base.unix_ns(s.end);
        let mut data = Vec::with_capacity(s.points.len() * 16);
        for p in &s.points {
            let [x, y, z] = p.xyz_m;
            for v in [x, y, z, f32::from(p.intensity)] {
                data.extend_from_slice(&v.to_le_bytes());
            }
        }
        let field = |name: &str, offset: u32| PackedElementField {
            name: name.into(),
            offset,
            r#type: packed_element_field::NumericType::Float32 as i32,
        };
        let msg = PointCloud {
            timestamp: Some(timestamp(unix)),
            frame_id: "lidar".into(),
            pose: Some(Pose {
                position: Some(Vector3 { x: 0.0, y: 0.0, z: 0.0 }),
                orientation: Some(yaw_quaternion(0.0)),
            }),
            point_stride: 16,
            fields: vec![field("x", 0), field("y", 4), field("z", 8), field("intensity", 12)],
            data: data.into(),
        };
        let mut out = Vec::new();
        push(&mut out, Topic::Scan, &msg, unix);
        out
    }

    /// The route in the odometer frame: `points`, and `sections[i]` the section of the stretch that
    /// starts at `points[i]` (empty: all one path). One line per stretch: lanes green, turns orange,
    /// other paths grey. A point that is not finite is skipped and breaks the line there.
    pub fn route(&mut self, stamp: Stamp, points: &[(f64, f64)], sections: &[Section]) -> Vec<Message> {
        let unix = self.time_base.unix_ns(stamp);
        let mut lines: Vec<LinePrimitive> = Vec::new();
        let mut current: Option<Section> = None;
        for (i, &(x, y)) in points.iter().enumerate() {
            if !(x.is_finite() && y.is_finite()) {
                self.invalid += 1;
                current = None;
                continue;
            }
            let section = sections.get(i).copied().unwrap_or_default();
            let p = Point3 { x, y, z: 0.0 };
            // the segment that ends here is the current stretch's (unless a bad point broke it)
            if let (Some(_), Some(line)) = (current, lines.last_mut()) {
                line.points.push(p);
            }
            if current != Some(section) {
                // the stretch that starts here
                lines.push(LinePrimitive {
                    r#type: line_primitive::Type::LineStrip as i32,
                    pose: None,
                    thickness: 0.15,
                    scale_invariant: false,
                    points: vec![p],
                    color: Some(section_color(section)),
                    colors: Vec::new(),
                    indices: Vec::new(),
                });
                current = Some(section);
            }
        }
        let msg = SceneUpdate {
            deletions: Vec::new(),
            entities: vec![SceneEntity {
                timestamp: Some(timestamp(unix)),
                frame_id: "odom".into(),
                id: "route".into(),
                lifetime: None,
                frame_locked: false,
                lines,
                ..SceneEntity::default()
            }],
        };
        let mut out = Vec::new();
        push(&mut out, Topic::Route, &msg, unix);
        out
    }

    /// [`Encoder::route`] of a [`Route`]: its vertices, each with the section of the segment it starts.
    pub fn route_of(&mut self, stamp: Stamp, route: &Route) -> Vec<Message> {
        let points: Vec<(f64, f64)> = route.vertices().iter().map(|p| (p.x, p.y)).collect();
        let sections: Vec<Section> =
            (0..points.len()).map(|i| route.section(i.min(route.segments().saturating_sub(1)))).collect();
        self.route(stamp, &points, &sections)
    }

    /// The navigator's mode, where its pose comes from and the latest fix quality, on `/nav`.
    pub fn mode(&self, stamp: Stamp, mode: &str, source: &str, fix_quality: FixQuality) -> Vec<Message> {
        let unix = self.time_base.unix_ns(stamp);
        let msg = json!({"kind": "mode", "mode": mode, "source": source, "fix_quality": fix_quality.as_str()});
        let mut out = Vec::new();
        push_json(&mut out, Topic::Nav, &msg, unix);
        out
    }

    /// The commanded track speeds, on `/nav` (a non-finite speed is written as `null`).
    pub fn command(&self, stamp: Stamp, speeds: TrackSpeeds) -> Vec<Message> {
        let unix = self.time_base.unix_ns(stamp);
        let msg = json!({"kind": "command", "left_mps": speeds.left_mps, "right_mps": speeds.right_mps});
        let mut out = Vec::new();
        push_json(&mut out, Topic::Nav, &msg, unix);
        out
    }

    /// A line on `/log`.
    pub fn log(&self, stamp: Stamp, level: impl Into<Level>, text: &str) -> Vec<Message> {
        let unix = self.time_base.unix_ns(stamp);
        let level = match level.into() {
            Level::Debug => log::Level::Debug,
            Level::Info => log::Level::Info,
            Level::Warning => log::Level::Warning,
            Level::Error => log::Level::Error,
            Level::Fatal => log::Level::Fatal,
        };
        let msg = Log {
            timestamp: Some(timestamp(unix)),
            level: level as i32,
            message: text.to_owned(),
            name: "orchard-nav".into(),
            file: String::new(),
            line: 0,
        };
        let mut out = Vec::new();
        push(&mut out, Topic::Log, &msg, unix);
        out
    }
}

fn push<T: Encode>(out: &mut Vec<Message>, topic: Topic, msg: &T, log_time: u64) {
    if let Some(bytes) = encode(msg) {
        out.push(Message { topic, bytes, log_time });
    }
}

fn push_json(out: &mut Vec<Message>, topic: Topic, msg: &serde_json::Value, log_time: u64) {
    if let Ok(bytes) = serde_json::to_vec(msg) {
        out.push(Message { topic, bytes, log_time });
    }
}

fn schema_of<T: Encode>() -> (Option<Schema>, String) {
    (T::get_schema(), T::get_message_encoding())
}

fn json_schema(name: &str, schema: &'static str) -> (Option<Schema>, String) {
    (Some(Schema::new(name, "jsonschema", schema.as_bytes())), "json".into())
}

fn encode<T: Encode>(msg: &T) -> Option<Vec<u8>> {
    let mut buf = Vec::with_capacity(msg.encoded_len().unwrap_or(256));
    msg.encode(&mut buf).ok()?;
    Some(buf)
}

/// UTC nanoseconds as a Foxglove timestamp (saturating past 2106, where its seconds end).
fn timestamp(unix_ns: u64) -> Timestamp {
    let sec = unix_ns / 1_000_000_000;
    let nsec = (unix_ns % 1_000_000_000) as u32;
    u32::try_from(sec).ok().and_then(|s| Timestamp::new_checked(s, nsec)).unwrap_or(Timestamp::MAX)
}

/// A rotation by `yaw` about z.
fn yaw_quaternion(yaw: f64) -> Quaternion {
    let half = 0.5 * yaw;
    Quaternion { x: 0.0, y: 0.0, z: half.sin(), w: half.cos() }
}

fn rgb(r: f64, g: f64, b: f64) -> Color {
    Color { r, g, b, a: 1.0 }
}

fn quality_color(q: FixQuality) -> Color {
    match q {
        FixQuality::RtkFixed => rgb(0.1, 0.8, 0.2),
        FixQuality::RtkFloat => rgb(0.95, 0.75, 0.1),
        FixQuality::Dgps | FixQuality::Sbas | FixQuality::Ppp => rgb(0.95, 0.5, 0.1),
        _ => rgb(0.9, 0.15, 0.15),
    }
}

fn section_color(s: Section) -> Color {
    match s {
        Section::Lane(_) => rgb(0.2, 0.8, 0.3),
        Section::Turn(_) => rgb(1.0, 0.6, 0.1),
        Section::Path => rgb(0.7, 0.7, 0.7),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::GeoPoint;
    use crate::msg::ScanPoint;
    use foxglove::Decode;

    const BASE: TimeBase = TimeBase { unix_ns_at_zero: 1_780_000_000_123_000_000 };

    fn ms(t: u64) -> Stamp {
        Stamp::from_millis(t)
    }

    fn pose(t: u64, x: f64, y: f64) -> NavPose {
        NavPose { stamp: ms(t), x_m: x, y_m: y, yaw_rad: 0.3, ..NavPose::default() }
    }

    fn one(mut messages: Vec<Message>, topic: Topic) -> Message {
        assert_eq!(messages.len(), 1, "{messages:?}");
        let m = messages.remove(0);
        assert_eq!(m.topic, topic);
        m
    }

    fn json(m: &Message) -> serde_json::Value {
        serde_json::from_slice(&m.bytes).unwrap()
    }

    fn unix_of(t: Option<Timestamp>) -> u64 {
        let t = t.unwrap();
        u64::from(t.sec()) * 1_000_000_000 + u64::from(t.nsec())
    }

    #[test]
    fn the_topics_have_their_names_places_and_schemas() {
        let names: Vec<_> = Topic::ALL.iter().map(|t| t.name()).collect();
        assert_eq!(names, ["/pose", "/tf", "/path", "/gnss", "/gnss/status", "/scan", "/route", "/nav", "/log"]);
        for (i, t) in Topic::ALL.iter().enumerate() {
            assert_eq!(t.index(), i);
            let (schema, encoding) = t.schema();
            let schema = schema.unwrap();
            let want = match t {
                Topic::Pose => ("foxglove.PoseInFrame", "protobuf"),
                Topic::Tf => ("foxglove.FrameTransforms", "protobuf"),
                Topic::Path => ("foxglove.PosesInFrame", "protobuf"),
                Topic::Gnss => ("foxglove.LocationFix", "protobuf"),
                Topic::GnssStatus => ("orchard.GnssStatus", "json"),
                Topic::Scan => ("foxglove.PointCloud", "protobuf"),
                Topic::Route => ("foxglove.SceneUpdate", "protobuf"),
                Topic::Nav => ("orchard.Nav", "json"),
                Topic::Log => ("foxglove.Log", "protobuf"),
            };
            assert_eq!((schema.name.as_str(), encoding.as_str()), want);
            if encoding == "json" {
                let doc: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
                assert_eq!(doc["title"], want.0);
            }
        }
    }

    #[test]
    fn a_pose_round_trips_on_pose_and_tf_with_the_lidar_mount_once_set() {
        let mut e = Encoder::new(BASE);
        let out = e.pose(&NavPose { z_m: 0.25, ..pose(1500, 3.0, -2.0) });
        let topics: Vec<_> = out.iter().map(|m| m.topic).collect();
        assert_eq!(topics, [Topic::Pose, Topic::Tf, Topic::Path], "the first pose publishes the path");
        assert!(out.iter().all(|m| m.log_time == BASE.unix_ns(ms(1500))));
        let p = PoseInFrame::decode(out[0].bytes.as_slice()).unwrap();
        assert_eq!(p.frame_id, "odom");
        assert_eq!(unix_of(p.timestamp), BASE.unix_ns(ms(1500)));
        let at = p.pose.unwrap();
        let v = at.position.unwrap();
        assert_eq!((v.x, v.y, v.z), (3.0, -2.0, 0.25));
        let q = at.orientation.unwrap();
        assert!((2.0 * q.z.atan2(q.w) - 0.3).abs() < 1e-12 && q.x == 0.0 && q.y == 0.0, "{q:?}");
        let tf = FrameTransforms::decode(out[1].bytes.as_slice()).unwrap();
        assert_eq!(tf.transforms.len(), 1);
        assert_eq!(
            (tf.transforms[0].parent_frame_id.as_str(), tf.transforms[0].child_frame_id.as_str()),
            ("odom", "base_link")
        );

        e.set_lidar_mount(&Isometry3::translation(0.35, 0.0, 0.95));
        let out = e.pose(&pose(1600, 3.1, -2.0));
        let tf = FrameTransforms::decode(out[1].bytes.as_slice()).unwrap();
        assert_eq!(tf.transforms.len(), 2);
        let mount = &tf.transforms[1];
        assert_eq!((mount.parent_frame_id.as_str(), mount.child_frame_id.as_str()), ("base_link", "lidar"));
        assert_eq!(unix_of(mount.timestamp), BASE.unix_ns(ms(1600)), "the mount carries the pose's stamp");
        let t = mount.translation.unwrap();
        assert_eq!((t.x, t.y, t.z), (0.35, 0.0, 0.95));
        assert_eq!(e.invalid(), 0);
    }

    #[test]
    fn non_finite_poses_fixes_mounts_and_route_points_are_skipped_and_counted() {
        let mut e = Encoder::new(BASE);
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(e.pose(&pose(0, bad, 0.0)).is_empty());
            assert!(e.pose(&NavPose { yaw_rad: bad, ..pose(0, 0.0, 0.0) }).is_empty());
        }
        assert_eq!(e.invalid(), 6);
        let mut mount = Isometry3::translation(0.35, 0.0, 0.95);
        mount.translation.vector.x = f64::NAN;
        e.set_lidar_mount(&mount);
        assert_eq!(e.invalid(), 7);
        let tf = FrameTransforms::decode(e.pose(&pose(0, 0.0, 0.0))[1].bytes.as_slice()).unwrap();
        assert_eq!(tf.transforms.len(), 1, "a non-finite mount is not used");
        let fix = GnssFix { position: Some(GeoPoint::new(f64::NAN, 108.0)), ..GnssFix::default() };
        let out = e.fix(&fix);
        assert_eq!(one(out, Topic::GnssStatus).topic, Topic::GnssStatus, "the status still goes out");
        assert_eq!(e.invalid(), 8);
        let out = e.route(ms(0), &[(0.0, 0.0), (f64::NAN, 1.0), (1.0, f64::INFINITY), (2.0, 2.0)], &[]);
        assert_eq!(one(out, Topic::Route).topic, Topic::Route);
        assert_eq!(e.invalid(), 10);
    }

    #[test]
    fn the_driven_path_is_bounded_and_keeps_the_whole_run_ending_with_the_newest_pose() {
        let mut e = Encoder { trail: Trail::new(1.0, 8), ..Encoder::new(BASE) };
        let mut last_path = None;
        for k in 0..200u64 {
            // poses 0.5 m apart, 3 s apart: the path is due at every pose
            for m in e.pose(&pose(3000 * k, 0.5 * k as f64, 0.0)) {
                if m.topic == Topic::Path {
                    last_path = Some(m);
                }
            }
        }
        let path = PosesInFrame::decode(last_path.unwrap().bytes.as_slice()).unwrap();
        assert_eq!(path.frame_id, "odom");
        assert_eq!(unix_of(path.timestamp), BASE.unix_ns(ms(3000 * 199)));
        let xs: Vec<f64> = path.poses.iter().map(|p| p.position.unwrap().x).collect();
        assert!(xs.len() <= 8 + 1 && xs.len() >= 4, "{xs:?}");
        assert_eq!(xs.first(), Some(&0.0), "the start stays");
        assert_eq!(xs.last(), Some(&(0.5 * 199.0)), "the newest pose ends the path");
        assert!(xs.windows(2).all(|w| w[1] > w[0]), "in order: {xs:?}");
        // the kept poses (all but the newest) are at least the doubled spacing apart
        let kept = &xs[..xs.len() - 1];
        assert!(kept.windows(2).all(|w| w[1] - w[0] >= e.trail.spacing_m - 1e-9), "{xs:?} {}", e.trail.spacing_m);
        assert!(e.trail.spacing_m > 1.0, "the spacing doubled");
    }

    #[test]
    fn the_path_is_republished_at_most_every_period_and_once_more_at_the_end() {
        let mut e = Encoder::new(BASE);
        let paths = |out: Vec<Message>| out.iter().filter(|m| m.topic == Topic::Path).count();
        assert_eq!(paths(e.pose(&pose(0, 0.0, 0.0))), 1);
        assert_eq!(paths(e.pose(&pose(1000, 1.0, 0.0))), 0);
        assert_eq!(paths(e.pose(&pose(1999, 2.0, 0.0))), 0);
        assert_eq!(paths(e.pose(&pose(2000, 3.0, 0.0))), 1);
        assert_eq!(paths(e.pose(&pose(2500, 4.0, 0.0))), 0);
        // a stamp that went back publishes at once
        assert_eq!(paths(e.pose(&pose(100, 5.0, 0.0))), 1);
        assert_eq!(paths(e.pose(&pose(600, 6.0, 0.0))), 0);
        let end = one(e.finish(), Topic::Path);
        assert_eq!(end.log_time, BASE.unix_ns(ms(2500)), "stamped with the latest pose");
        let path = PosesInFrame::decode(end.bytes.as_slice()).unwrap();
        assert_eq!(path.poses.last().unwrap().position.unwrap().x, 6.0);
        assert!(e.finish().is_empty(), "nothing changed since");
        assert!(Encoder::new(BASE).finish().is_empty(), "no pose, no path");
    }

    #[test]
    fn the_scene_of_a_route_has_a_line_per_change_of_section_in_its_colour_joined_end_to_start() {
        let route = Route::from_points(
            &[
                ((0.0, 0.0), Section::Lane(0)),
                ((20.0, 0.0), Section::Turn(0)),
                ((21.75, 1.75), Section::Turn(0)),
                ((20.0, 3.5), Section::Lane(1)),
                ((0.0, 3.5), Section::Path),
                ((-2.0, 5.0), Section::Path),
            ]
            .map(|((x, y), section)| crate::control::route::RoutePoint {
                p: nalgebra::Point2::new(x, y),
                speed_mps: None,
                section,
            }),
        )
        .unwrap();
        let mut e = Encoder::new(BASE);
        let m = one(e.route_of(ms(250), &route), Topic::Route);
        assert_eq!(m.log_time, BASE.unix_ns(ms(250)));
        let scene = SceneUpdate::decode(m.bytes.as_slice()).unwrap();
        assert_eq!(scene.entities.len(), 1);
        let entity = &scene.entities[0];
        assert_eq!((entity.id.as_str(), entity.frame_id.as_str()), ("route", "odom"));
        assert_eq!(unix_of(entity.timestamp), BASE.unix_ns(ms(250)));
        let lines: Vec<(Vec<(f64, f64)>, Color)> =
            entity.lines.iter().map(|l| (l.points.iter().map(|p| (p.x, p.y)).collect(), l.color.unwrap())).collect();
        let (green, orange, grey) = (rgb(0.2, 0.8, 0.3), rgb(1.0, 0.6, 0.1), rgb(0.7, 0.7, 0.7));
        // A line per stretch, in its section's colour, each starting where the last ended: a vertex's
        // section is that of the segment it starts.
        assert_eq!(
            lines,
            [
                (vec![(0.0, 0.0), (20.0, 0.0)], green),
                (vec![(20.0, 0.0), (21.75, 1.75), (20.0, 3.5)], orange),
                (vec![(20.0, 3.5), (0.0, 3.5)], green),
                (vec![(0.0, 3.5), (-2.0, 5.0)], grey),
            ]
        );
        assert!(entity.lines.iter().all(|l| l.r#type == line_primitive::Type::LineStrip as i32));
    }

    #[test]
    fn a_bad_point_breaks_the_line_and_an_empty_route_is_an_empty_scene() {
        let mut e = Encoder::new(BASE);
        let lane = [Section::Lane(0); 5];
        let m = one(
            e.route(ms(0), &[(0.0, 0.0), (1.0, 0.0), (f64::NAN, 0.0), (3.0, 0.0), (4.0, 0.0)], &lane),
            Topic::Route,
        );
        let scene = SceneUpdate::decode(m.bytes.as_slice()).unwrap();
        let xs: Vec<Vec<f64>> =
            scene.entities[0].lines.iter().map(|l| l.points.iter().map(|p| p.x).collect()).collect();
        assert_eq!(xs, [vec![0.0, 1.0], vec![3.0, 4.0]], "not joined across the bad point");
        // points beyond the sections are a plain path
        let m = one(e.route(ms(0), &[(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)], &[Section::Lane(0)]), Topic::Route);
        let scene = SceneUpdate::decode(m.bytes.as_slice()).unwrap();
        assert_eq!(scene.entities[0].lines.len(), 2);
        assert_eq!(scene.entities[0].lines[1].color, Some(rgb(0.7, 0.7, 0.7)));
        for points in [&[][..], &[(f64::NAN, f64::NAN)][..]] {
            let m = one(e.route(ms(0), points, &[]), Topic::Route);
            let scene = SceneUpdate::decode(m.bytes.as_slice()).unwrap();
            assert_eq!(scene.entities.len(), 1);
            assert!(scene.entities[0].lines.is_empty());
        }
    }

    #[test]
    fn a_fix_gives_its_status_always_and_a_location_with_its_covariance_and_colour() {
        let mut e = Encoder::new(BASE);
        let fix = GnssFix {
            stamp: ms(200),
            position: Some(GeoPoint::new(34.25, 108.07)),
            height_m: Some(402.5),
            quality: FixQuality::RtkFixed,
            status: 2,
            satellites: Some(21),
            horizontal_sigma_m: Some(0.02),
            ..GnssFix::default()
        };
        let out = e.fix(&fix);
        assert_eq!(out.iter().map(|m| m.topic).collect::<Vec<_>>(), [Topic::GnssStatus, Topic::Gnss]);
        let status = json(&out[0]);
        assert_eq!(status["quality"], "rtk_fixed");
        assert_eq!((status["status"].as_i64(), status["satellites"].as_u64()), (Some(2), Some(21)));
        assert_eq!(status["has_position"], true);
        assert!(status["hdop"].is_null());
        let loc = LocationFix::decode(out[1].bytes.as_slice()).unwrap();
        assert_eq!((loc.latitude, loc.longitude, loc.altitude), (34.25, 108.07, 402.5));
        assert_eq!(loc.frame_id, "gnss");
        assert_eq!(unix_of(loc.timestamp), BASE.unix_ns(ms(200)));
        let axis = 0.5 * 0.02 * 0.02;
        assert_eq!(loc.position_covariance, [axis, 0.0, 0.0, 0.0, axis, 0.0, 0.0, 0.0, 4.0 * axis]);
        assert_eq!(loc.position_covariance_type, location_fix::PositionCovarianceType::Approximated as i32);
        assert_eq!(loc.color, Some(rgb(0.1, 0.8, 0.2)));

        // no σ (or a meaningless one): unknown covariance; no height: NaN; colour by quality
        for sigma in [None, Some(f64::NAN), Some(-1.0)] {
            let f = GnssFix { horizontal_sigma_m: sigma, height_m: None, quality: FixQuality::Single, ..fix.clone() };
            let out = e.fix(&f);
            let loc = LocationFix::decode(out[1].bytes.as_slice()).unwrap();
            assert_eq!(loc.position_covariance, [0.0; 9]);
            assert_eq!(loc.position_covariance_type, location_fix::PositionCovarianceType::Unknown as i32);
            assert!(loc.altitude.is_nan());
            assert_eq!(loc.color, Some(rgb(0.9, 0.15, 0.15)));
        }
        // NaN σ is written to the status as null, not as an error
        assert!(
            json(&e.fix(&GnssFix { horizontal_sigma_m: Some(f64::NAN), ..fix.clone() })[0])["horizontal_sigma_m"]
                .is_null()
        );
        let status = one(e.fix(&GnssFix { position: None, ..fix }), Topic::GnssStatus);
        assert_eq!(json(&status)["has_position"], false);
        assert_eq!(e.invalid(), 0);
    }

    #[test]
    fn a_scan_is_a_cloud_of_little_endian_float32_points_in_the_lidar_frame() {
        let point = |x: f32, i: u8| ScanPoint { xyz_m: [x, -x, 0.5], intensity: i, ring: 3, time_offset_ns: 7 };
        let scan =
            Scan { start: ms(900), end: ms(1000), points: vec![point(1.5, 10), point(-2.25, 255)], ..Scan::default() };
        let e = Encoder::new(BASE);
        let m = one(e.scan(&scan), Topic::Scan);
        assert_eq!(m.log_time, BASE.unix_ns(ms(1000)), "stamped with its last point");
        let cloud = PointCloud::decode(m.bytes.as_slice()).unwrap();
        assert_eq!((cloud.frame_id.as_str(), cloud.point_stride), ("lidar", 16));
        let fields: Vec<_> = cloud.fields.iter().map(|f| (f.name.as_str(), f.offset)).collect();
        assert_eq!(fields, [("x", 0), ("y", 4), ("z", 8), ("intensity", 12)]);
        let floats: Vec<f32> = cloud.data.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect();
        assert_eq!(floats, [1.5, -1.5, 0.5, 10.0, -2.25, 2.25, 0.5, 255.0]);
        let empty = PointCloud::decode(one(e.scan(&Scan::default()), Topic::Scan).bytes.as_slice()).unwrap();
        assert!(empty.data.is_empty());
    }

    #[test]
    fn the_mode_the_commands_and_the_log_lines_are_written_as_their_schemas_say() {
        let e = Encoder::new(BASE);
        let mode = json(&one(e.mode(ms(5), "tracking", "fused", FixQuality::RtkFloat), Topic::Nav));
        assert_eq!(
            mode,
            serde_json::json!({"kind": "mode", "mode": "tracking", "source": "fused", "fix_quality": "rtk_float"})
        );
        let command = json(&one(e.command(ms(5), TrackSpeeds { left_mps: 0.5, right_mps: f64::NAN }), Topic::Nav));
        assert_eq!(command, serde_json::json!({"kind": "command", "left_mps": 0.5, "right_mps": null}));
        for (level, want) in [
            (tracing::Level::ERROR, log::Level::Error),
            (tracing::Level::WARN, log::Level::Warning),
            (tracing::Level::INFO, log::Level::Info),
            (tracing::Level::DEBUG, log::Level::Debug),
            (tracing::Level::TRACE, log::Level::Debug),
        ] {
            let m = one(e.log(ms(7), level, "a line"), Topic::Log);
            let line = Log::decode(m.bytes.as_slice()).unwrap();
            assert_eq!((line.level, line.message.as_str(), line.name.as_str()), (want as i32, "a line", "orchard-nav"));
            assert_eq!(unix_of(line.timestamp), BASE.unix_ns(ms(7)));
        }
        let fatal = Log::decode(one(e.log(ms(7), Level::Fatal, ""), Topic::Log).bytes.as_slice()).unwrap();
        assert_eq!(fatal.level, log::Level::Fatal as i32);
    }

    #[test]
    fn times_past_the_timestamps_range_saturate_and_keep_the_log_time() {
        let late = TimeBase { unix_ns_at_zero: u64::MAX - 10 };
        let mut e = Encoder::new(late);
        let out = e.pose(&pose(1_000, 0.0, 0.0));
        assert_eq!(out[0].log_time, u64::MAX);
        let p = PoseInFrame::decode(out[0].bytes.as_slice()).unwrap();
        assert_eq!(p.timestamp, Some(Timestamp::MAX));
        assert_eq!(timestamp(BASE.unix_ns(ms(1))), Timestamp::new(1_780_000_000, 124_000_000));
    }
}
