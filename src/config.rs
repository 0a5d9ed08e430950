//! The vehicle's configuration: TOML → [`Config`], in two stages. serde reads the file with
//! `deny_unknown_fields` (a misspelt key is an error, not a silently ignored default), then
//! [`Config::validate`] checks ranges and the consistency between keys. Every error, of either stage,
//! names the file, line and column, the key, what was found and what was expected.
//!
//! Every key has a default, and `Config::default()` is what the shipped `config.toml` spells out (a
//! test holds them equal), so a config file is optional and only needs the keys that differ.
//! Units are in the key names.

use serde::{Deserialize, Deserializer, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};

use crate::control::pid::{PidGains, PidPreset};
use crate::geo::{Zone, ZoneChoice};
use crate::gnss::GnssConfig;
use crate::lidar::LidarConfig;
use crate::motor::MotorConfig;
use crate::odometry::OdometryConfig;

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub vehicle: VehicleConfig,
    pub geo: GeoConfig,
    pub path: PathConfig,
    pub control: ControlConfig,
    pub gnss: GnssConfig,
    pub lidar: LidarConfig,
    pub motor: MotorConfig,
    pub odometry: OdometryConfig,
}

/// The tracked chassis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleConfig {
    /// Distance between the centres of the two tracks, L_r of eq. 21.
    pub track_centre_distance_m: f64,
    /// Highest track speed the drive can command, either direction.
    pub max_track_speed_mps: f64,
    /// Highest track acceleration the drive delivers (used by the kinematic model).
    pub max_track_accel_mps2: f64,
    /// First-order lag of a track's speed behind its command (used by the kinematic model).
    pub motor_time_constant_s: f64,
}

impl Default for VehicleConfig {
    fn default() -> Self {
        VehicleConfig {
            track_centre_distance_m: 0.60,
            max_track_speed_mps: 1.0,
            max_track_accel_mps2: 2.0,
            motor_time_constant_s: 0.05,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GeoConfig {
    /// "auto" (the 6° zone holding the start position) or a zone number 1..=60 for a field that
    /// straddles a zone edge.
    pub zone: ZoneSetting,
}

/// `[geo] zone`: `"auto"` or a zone number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ZoneSetting(pub ZoneChoice);

impl Serialize for ZoneSetting {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.0 {
            ZoneChoice::Auto => s.serialize_str("auto"),
            ZoneChoice::Fixed(z) => s.serialize_u8(z.number()),
        }
    }
}

impl<'de> Deserialize<'de> for ZoneSetting {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = ZoneSetting;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("\"auto\" or a zone number 1..=60")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<ZoneSetting, E> {
                if v == "auto" {
                    Ok(ZoneSetting(ZoneChoice::Auto))
                } else {
                    Err(E::invalid_value(serde::de::Unexpected::Str(v), &self))
                }
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<ZoneSetting, E> {
                Zone::new(v)
                    .map(|z| ZoneSetting(ZoneChoice::Fixed(z)))
                    .map_err(|_| E::invalid_value(serde::de::Unexpected::Signed(v), &self))
            }
        }
        d.deserialize_any(V)
    }
}

/// Following the route.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PathConfig {
    /// Speed along the route where a waypoint gives none (the paper drives 0.25–0.35 m/s).
    pub cruise_speed_mps: f64,
    /// How far ahead of the current progress the tracker may look for the nearest route point. It
    /// must exceed the distance driven in one control period, and stay below the route length of a
    /// row-end turn so that the tracker never jumps to the neighbouring row.
    pub search_window_m: f64,
    /// The route is done when this little of it remains.
    pub end_tolerance_m: f64,
    /// Distance over which the speed ramps down before the end of the route.
    pub end_slowdown_m: f64,
    /// Half-length of the stretch of route over which the curvature for the feed-forward is averaged.
    pub curvature_window_m: f64,
}

impl Default for PathConfig {
    fn default() -> Self {
        PathConfig {
            cruise_speed_mps: 0.25,
            search_window_m: 2.0,
            end_tolerance_m: 0.05,
            end_slowdown_m: 0.5,
            curvature_window_m: 0.5,
        }
    }
}

/// The 4 Hz path-tracking loop (eq. 25–28).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// Control period T (the paper: 250 ms).
    pub period_ms: u64,
    /// Gain set: "tuned" (ours, meets the paper's step-response spec) or "paper" (the paper's
    /// 59.6 / 0.65 / 1.2 / 6.5 in the scaling derived in `control::pid`). A gain key below overrides
    /// the preset's value.
    pub preset: PidPreset,
    /// Lateral gain Kp1: steering u (m/s of track-speed difference) per metre of cross-track error.
    pub kp_lateral_mps_per_m: Option<f64>,
    /// Heading gain Kp2: u per radian of heading error.
    pub kp_heading_mps_per_rad: Option<f64>,
    /// Integral gain KI: u per metre-second of accumulated cross-track error.
    pub ki_mps_per_m_s: Option<f64>,
    /// Derivative gain KD: u per m/s of cross-track error rate.
    pub kd_mps_per_mps: Option<f64>,
    /// Anti-windup: bound on the integral of the cross-track error.
    pub integral_limit_m_s: f64,
    /// The integral accumulates only while the cross-track error is within this band.
    pub integral_band_m: f64,
    /// Bound on the steering output u = v_left − v_right.
    pub max_steer_mps: f64,
    /// Bound on how fast u may change.
    pub steer_rate_limit_mps2: f64,
    /// Steepest angle at which the tracker steers back towards the route from far off it (bounds
    /// Kp1·d + KI·∫d by Kp2 times this angle).
    pub max_approach_angle_deg: f64,
    /// Add the route's curvature as a feed-forward turn rate (not in the paper; halves the error in
    /// headland turns).
    pub curvature_feedforward: bool,
    /// Heading error above which the tracked chassis stops and turns on the spot.
    pub pivot_enter_heading_deg: f64,
    /// Heading error below which a pivot turn ends and tracking resumes.
    pub pivot_exit_heading_deg: f64,
    /// Stop (zero speeds, route abandoned) when the cross-track error exceeds this.
    pub off_route_limit_m: f64,
}

impl Default for ControlConfig {
    fn default() -> Self {
        ControlConfig {
            period_ms: 250,
            preset: PidPreset::Tuned,
            kp_lateral_mps_per_m: None,
            kp_heading_mps_per_rad: None,
            ki_mps_per_m_s: None,
            kd_mps_per_mps: None,
            integral_limit_m_s: 0.5,
            integral_band_m: 0.05,
            max_steer_mps: 1.2,
            steer_rate_limit_mps2: 6.0,
            max_approach_angle_deg: 35.0,
            curvature_feedforward: true,
            pivot_enter_heading_deg: 50.0,
            pivot_exit_heading_deg: 10.0,
            off_route_limit_m: 1.5,
        }
    }
}

impl ControlConfig {
    pub fn period_s(&self) -> f64 {
        self.period_ms as f64 / 1000.0
    }

    /// The preset's gains with this file's overrides applied.
    pub fn gains(&self) -> PidGains {
        let p = self.preset.gains();
        PidGains {
            kp_lateral_mps_per_m: self.kp_lateral_mps_per_m.unwrap_or(p.kp_lateral_mps_per_m),
            kp_heading_mps_per_rad: self.kp_heading_mps_per_rad.unwrap_or(p.kp_heading_mps_per_rad),
            ki_mps_per_m_s: self.ki_mps_per_m_s.unwrap_or(p.ki_mps_per_m_s),
            kd_mps_per_mps: self.kd_mps_per_mps.unwrap_or(p.kd_mps_per_mps),
        }
    }
}

/// A configuration error, located in its file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct ConfigError {
    pub file: PathBuf,
    /// 1-based line and column of the offending key (or of the syntax error); 0 when unknown.
    pub line: usize,
    pub column: usize,
    /// Dotted key path, such as `control.period_ms`, when the error belongs to a key.
    pub key: Option<String>,
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if self.line > 0 {
            write!(f, ":{}:{}", self.line, self.column)?;
        }
        match &self.key {
            Some(key) => write!(f, ": `{key}`: {}", self.message),
            None => write!(f, ": {}", self.message),
        }
    }
}

/// A value that failed validation: where and why, before it is located in a file.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    pub key: &'static str,
    pub found: String,
    pub expected: String,
    /// The other key of a consistency check: where the error points when `key` is left to its
    /// default and only the other one is set in the file.
    pub related: Option<&'static str>,
}

/// Records an error for `key` unless `ok`.
pub(crate) fn check(
    errors: &mut Vec<Invalid>,
    ok: bool,
    key: &'static str,
    found: impl fmt::Display,
    expected: String,
) {
    if !ok {
        errors.push(Invalid { key, found: found.to_string(), expected, related: None });
    }
}

/// A check between two keys.
pub(crate) fn check_with(
    errors: &mut Vec<Invalid>,
    ok: bool,
    (key, related): (&'static str, &'static str),
    found: impl fmt::Display,
    expected: String,
) {
    if !ok {
        errors.push(Invalid { key, found: found.to_string(), expected, related: Some(related) });
    }
}

/// `v` must be finite and in (lo, hi].
pub(crate) fn in_range(errors: &mut Vec<Invalid>, key: &'static str, v: f64, lo: f64, hi: f64) {
    check(errors, v.is_finite() && v > lo && v <= hi, key, v, format!("a number in ({lo}, {hi}]"));
}

impl Config {
    /// Checks ranges and consistency. Returns every problem, not just the first.
    pub fn validate(&self) -> Vec<Invalid> {
        let mut e = Vec::new();
        let v = &self.vehicle;
        in_range(&mut e, "vehicle.track_centre_distance_m", v.track_centre_distance_m, 0.1, 5.0);
        in_range(&mut e, "vehicle.max_track_speed_mps", v.max_track_speed_mps, 0.0, 5.0);
        in_range(&mut e, "vehicle.max_track_accel_mps2", v.max_track_accel_mps2, 0.0, 50.0);
        check(
            &mut e,
            v.motor_time_constant_s.is_finite() && (0.0..=2.0).contains(&v.motor_time_constant_s),
            "vehicle.motor_time_constant_s",
            v.motor_time_constant_s,
            "a number in [0, 2]".into(),
        );

        let c = &self.control;
        check(
            &mut e,
            (20..=1000).contains(&c.period_ms),
            "control.period_ms",
            c.period_ms,
            "an integer in 20..=1000".into(),
        );
        let gains = [
            ("control.kp_lateral_mps_per_m", c.kp_lateral_mps_per_m),
            ("control.kp_heading_mps_per_rad", c.kp_heading_mps_per_rad),
            ("control.ki_mps_per_m_s", c.ki_mps_per_m_s),
            ("control.kd_mps_per_mps", c.kd_mps_per_mps),
        ];
        for (key, gain) in gains {
            if let Some(g) = gain {
                check(&mut e, g.is_finite() && (0.0..=1000.0).contains(&g), key, g, "a gain in [0, 1000]".into());
            }
        }
        in_range(&mut e, "control.integral_limit_m_s", c.integral_limit_m_s, 0.0, 100.0);
        in_range(&mut e, "control.integral_band_m", c.integral_band_m, 0.0, 100.0);
        in_range(&mut e, "control.max_steer_mps", c.max_steer_mps, 0.0, 10.0);
        check_with(
            &mut e,
            c.max_steer_mps <= 2.0 * v.max_track_speed_mps,
            ("control.max_steer_mps", "vehicle.max_track_speed_mps"),
            c.max_steer_mps,
            format!("at most 2 × vehicle.max_track_speed_mps = {} (u = v_left − v_right)", 2.0 * v.max_track_speed_mps),
        );
        in_range(&mut e, "control.steer_rate_limit_mps2", c.steer_rate_limit_mps2, 0.0, 1000.0);
        in_range(&mut e, "control.max_approach_angle_deg", c.max_approach_angle_deg, 0.0, 90.0);
        in_range(&mut e, "control.pivot_enter_heading_deg", c.pivot_enter_heading_deg, 0.0, 180.0);
        check_with(
            &mut e,
            c.pivot_exit_heading_deg.is_finite()
                && c.pivot_exit_heading_deg > 0.0
                && c.pivot_exit_heading_deg < c.pivot_enter_heading_deg,
            ("control.pivot_exit_heading_deg", "control.pivot_enter_heading_deg"),
            c.pivot_exit_heading_deg,
            format!("a number in (0, control.pivot_enter_heading_deg = {})", c.pivot_enter_heading_deg),
        );
        in_range(&mut e, "control.off_route_limit_m", c.off_route_limit_m, 0.0, 100.0);

        let p = &self.path;
        in_range(&mut e, "path.cruise_speed_mps", p.cruise_speed_mps, 0.0, 5.0);
        check_with(
            &mut e,
            p.cruise_speed_mps <= v.max_track_speed_mps,
            ("path.cruise_speed_mps", "vehicle.max_track_speed_mps"),
            p.cruise_speed_mps,
            format!("at most vehicle.max_track_speed_mps = {}", v.max_track_speed_mps),
        );
        in_range(&mut e, "path.search_window_m", p.search_window_m, 0.0, 50.0);
        let per_tick_m = v.max_track_speed_mps * c.period_s();
        check_with(
            &mut e,
            p.search_window_m >= 2.0 * per_tick_m,
            ("path.search_window_m", "vehicle.max_track_speed_mps"),
            p.search_window_m,
            format!(
                "at least twice the distance driven in one control period at full speed \
                 ({:.3} m = 2 × vehicle.max_track_speed_mps × control.period_ms)",
                2.0 * per_tick_m
            ),
        );
        in_range(&mut e, "path.end_tolerance_m", p.end_tolerance_m, 0.0, 10.0);
        check(
            &mut e,
            p.end_slowdown_m.is_finite() && (0.0..=50.0).contains(&p.end_slowdown_m),
            "path.end_slowdown_m",
            p.end_slowdown_m,
            "a number in [0, 50]".into(),
        );
        in_range(&mut e, "path.curvature_window_m", p.curvature_window_m, 0.0, 10.0);
        self.gnss.validate(&mut e);
        self.lidar.validate(&mut e);
        self.motor.validate(&mut e);
        self.odometry.validate(&mut e);
        let timeout_ms = self.motor.safety.command_timeout_ms;
        check_with(
            &mut e,
            timeout_ms >= 2 * c.period_ms,
            ("motor.safety.command_timeout_ms", "control.period_ms"),
            timeout_ms,
            format!(
                "at least twice control.period_ms = {} ms, so that one late control tick does not stop the vehicle",
                c.period_ms
            ),
        );
        e
    }

    /// Reads, parses and validates a configuration file.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        Config::from_toml(&read_text(path)?, path)
    }

    /// Parses and validates `text`; `file` names it in errors.
    pub fn from_toml(text: &str, file: &Path) -> Result<Config, ConfigError> {
        parse_validated(text, file, Config::validate)
    }
}

/// The text of a TOML file, or an error naming it.
pub(crate) fn read_text(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|e| ConfigError {
        file: path.to_owned(),
        line: 0,
        column: 0,
        key: None,
        message: format!("cannot read: {e}"),
    })
}

/// Parses `text` into a `T` and validates it; the first problem becomes an error located in `file`.
pub(crate) fn parse_validated<T: serde::de::DeserializeOwned>(
    text: &str,
    file: &Path,
    validate: impl FnOnce(&T) -> Vec<Invalid>,
) -> Result<T, ConfigError> {
    let value: T = toml::from_str(text).map_err(|err| toml_error(text, file, &err))?;
    match validate(&value).into_iter().next() {
        None => Ok(value),
        Some(inv) => Err(locate_error(text, file, inv)),
    }
}

/// A TOML or serde error of `text`, located in the file with the key it belongs to.
pub(crate) fn toml_error(text: &str, file: &Path, err: &toml::de::Error) -> ConfigError {
    let (line, column) = err.span().map_or((0, 0), |s| line_column(text, s.start));
    ConfigError {
        file: file.to_owned(),
        line,
        column,
        key: err.span().and_then(|s| key_path_at(text, s.start)),
        message: err.message().trim().to_owned(),
    }
}

/// A validation error, located at its key in `text` (or at the key it conflicts with, when the file
/// leaves it to its default).
pub(crate) fn locate_error(text: &str, file: &Path, inv: Invalid) -> ConfigError {
    let span = key_span(text, inv.key).or_else(|| inv.related.and_then(|r| key_span(text, r)));
    let (line, column) = span.map_or((0, 0), |s| line_column(text, s.start));
    ConfigError {
        file: file.to_owned(),
        line,
        column,
        key: Some(inv.key.to_owned()),
        message: format!("found {}, expected {}", inv.found, inv.expected),
    }
}

/// 1-based line and column (in characters) of byte `offset`.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = text.get(..offset.min(text.len())).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before.get(line_start..).map_or(0, |s| s.chars().count()) + 1;
    (line, column)
}

/// The span of the value of a dotted key, if the file sets it (a key left to its default has none).
fn key_span(text: &str, dotted: &str) -> Option<std::ops::Range<usize>> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let mut table = doc.get_ref();
    let mut parts = dotted.split('.').peekable();
    while let Some(part) = parts.next() {
        let value = table.get(part)?;
        if parts.peek().is_none() {
            return Some(value.span());
        }
        table = value.get_ref().as_table()?;
    }
    None
}

/// The dotted path of the innermost key whose key or value contains byte `offset`. (A `[table]`'s
/// own span covers only its header, so every table is searched.)
fn key_path_at(text: &str, offset: usize) -> Option<String> {
    fn walk(table: &toml::de::DeTable<'_>, offset: usize, prefix: &str) -> Option<String> {
        for (k, v) in table.iter() {
            let name = if prefix.is_empty() { k.get_ref().to_string() } else { format!("{prefix}.{}", k.get_ref()) };
            if k.span().contains(&offset) {
                return Some(name);
            }
            if let Some(found) = v.get_ref().as_table().and_then(|inner| walk(inner, offset, &name)) {
                return Some(found);
            }
            if v.span().contains(&offset) {
                return Some(name);
            }
        }
        None
    }
    let doc = toml::de::DeTable::parse(text).ok()?;
    walk(doc.get_ref(), offset, "")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> ConfigError {
        Config::from_toml(text, Path::new("test.toml")).unwrap_err()
    }

    #[test]
    fn an_empty_file_is_the_default_configuration() {
        assert_eq!(Config::from_toml("", Path::new("x")).unwrap(), Config::default());
        assert!(Config::default().validate().is_empty());
    }

    #[test]
    fn the_zone_is_auto_or_a_number() {
        let c = Config::from_toml("[geo]\nzone = 20\n", Path::new("x")).unwrap();
        assert_eq!(c.geo.zone.0, ZoneChoice::Fixed(Zone::new(20).unwrap()));
        let c = Config::from_toml("[geo]\nzone = \"auto\"\n", Path::new("x")).unwrap();
        assert_eq!(c.geo.zone.0, ZoneChoice::Auto);
        let e = err("[geo]\nzone = 61\n");
        assert_eq!((e.line, e.key.as_deref()), (2, Some("geo.zone")));
        assert!(e.message.contains("zone number 1..=60"), "{e}");
    }

    #[test]
    fn a_gain_key_overrides_only_that_gain_of_the_preset() {
        let c = Config::from_toml("[control]\npreset = \"paper\"\nki_mps_per_m_s = 0.0\n", Path::new("x")).unwrap();
        let paper = PidPreset::Paper.gains();
        assert_eq!(c.control.gains().ki_mps_per_m_s, 0.0);
        assert_eq!(c.control.gains().kp_lateral_mps_per_m, paper.kp_lateral_mps_per_m);
    }

    #[test]
    fn line_and_column_count_characters_from_one() {
        assert_eq!(line_column("ab\ncd", 0), (1, 1));
        assert_eq!(line_column("ab\ncd", 4), (2, 2));
        assert_eq!(line_column("é\nx", 3), (2, 1));
        assert_eq!(line_column("x", 99), (1, 2));
    }
}
