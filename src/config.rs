//! The vehicle's configuration: TOML → [`Config`], in two stages. serde reads the file with
//! `deny_unknown_fields` (a misspelt key is an error, not a silently ignored default), then
//! [`Config::validate`] checks ranges and the consistency between keys. Every error, of either stage,
//! names the file, line and column, the key, what was found and what was expected
//! ([`validate`](crate::validate) does the locating).
//!
//! Every key has a default, and `Config::default()` is what the shipped `config.toml` spells out (a
//! test holds them equal), so a config file is optional and only needs the keys that differ.
//! Units are in the key names. Each section lives with the module it configures; this file only
//! assembles them and checks the keys that tie sections together.

use serde::{Deserialize, Deserializer, Serialize};
use std::fmt;
use std::path::Path;

pub use crate::control::config::{ControlConfig, PathConfig};
pub use crate::fusion::LocalizerConfig;
use crate::geo::{Zone, ZoneChoice};
use crate::gnss::GnssConfig;
pub use crate::gnss::imu::ImuConfig;
use crate::lidar::LidarConfig;
use crate::motor::MotorConfig;
use crate::odometry::OdometryConfig;
use crate::odometry::odometer::OdometerParams;
pub use crate::validate::ConfigError;
use crate::validate::{Invalid, check_with, locate_error, parse_validated, read_text};
pub use crate::vehicle::VehicleConfig;

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub vehicle: VehicleConfig,
    pub geo: GeoConfig,
    pub path: PathConfig,
    pub control: ControlConfig,
    pub gnss: GnssConfig,
    pub imu: ImuConfig,
    pub lidar: LidarConfig,
    pub motor: MotorConfig,
    pub odometry: OdometryConfig,
    pub localizer: LocalizerConfig,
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

impl Config {
    /// Checks ranges and consistency. Returns every problem, not just the first.
    pub fn validate(&self) -> Vec<Invalid> {
        let mut e = Vec::new();
        self.vehicle.validate(&mut e);
        self.control.validate(&self.vehicle, &mut e);
        self.path.validate(&self.vehicle, &self.control, &mut e);
        self.gnss.validate(&mut e);
        self.imu.validate(&mut e);
        self.lidar.validate(&mut e);
        self.motor.validate(&mut e);
        self.odometry.validate(&mut e);
        self.localizer.validate(&mut e);
        let (timeout_ms, period_ms) = (self.motor.safety.command_timeout_ms, self.control.period_ms);
        check_with(
            &mut e,
            timeout_ms >= 2 * period_ms,
            ("motor.safety.command_timeout_ms", "control.period_ms"),
            timeout_ms,
            format!(
                "at least twice control.period_ms = {period_ms} ms, so that one late control tick does not stop the vehicle"
            ),
        );
        e
    }

    /// The navigator's odometer: `[odometry]`, looking for the tree rows only where the localizer
    /// measures the vehicle against them (they cost the odometer's step ~5 %).
    pub fn odometer_params(&self) -> OdometerParams {
        let mut p = self.odometry.odometer_params();
        if !self.localizer.uses_rows() {
            p.rows = None;
        }
        p
    }

    /// Reads, parses and validates a configuration file, and the files it names.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        Config::from_toml(&read_text(path)?, path)
    }

    /// Parses and validates `text`, and reads the files it names (the LiDAR angle file); `file`
    /// names it in errors.
    pub fn from_toml(text: &str, file: &Path) -> Result<Config, ConfigError> {
        let mut config: Config = parse_validated(text, file, Config::validate)?;
        if let Err(message) = config.lidar.read_angles_file() {
            let found = format!("\"{}\"", config.lidar.angles_file);
            let inv = Invalid {
                key: "lidar.angles_file".into(),
                found,
                expected: format!("a readable angle file ({message})"),
                related: None,
            };
            return Err(locate_error(text, file, inv));
        }
        Ok(config)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::pid::PidPreset;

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
    fn lidar_keys_parse_and_are_checked() {
        let c = Config::from_toml(
            "[lidar]\nmodel = \"vlp16\"\nmsop_port = 2368\ndistance_resolution_m = 0.01\nreturn_mode = \"dual\"\n",
            Path::new("x"),
        )
        .unwrap();
        assert_eq!(c.lidar.model, crate::lidar::LidarModel::Vlp16);
        assert_eq!(c.lidar.decoder_options().distance_resolution_m, Some(0.01));
        let err = |t: &str| Config::from_toml(t, Path::new("x")).unwrap_err().to_string();
        assert!(err("[lidar]\nmin_range_m = 5.0\nmax_range_m = 2.0\n").contains("lidar.max_range_m"));
        assert!(err("[lidar]\ndistance_resolution_m = \"fine\"\n").contains("\"auto\" or a distance resolution"));
        assert!(err("[lidar]\nmodel = \"hdl32\"\n").contains("unknown variant"));
        assert!(err("[lidar]\ndifop_port = 6699\n").contains("other than lidar.msop_port"));
        assert!(err("[lidar]\nsplit_azimuth_deg = 360.0\n").contains("[0, 360)"));
    }

    #[test]
    fn a_missing_or_bad_angle_file_is_a_configuration_error_at_its_key() {
        let e = err("[lidar]\nangles_file = \"/nonexistent/angles.csv\"\n");
        assert_eq!((e.line, e.key.as_deref()), (2, Some("lidar.angles_file")));
        assert!(e.message.contains("cannot read"), "{e}");
        let dir = std::env::temp_dir().join(format!("orchard-angles-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bad = dir.join("bad.csv");
        std::fs::write(&bad, "1,2\n").unwrap();
        let e = err(&format!("[lidar]\nangles_file = \"{}\"\n", bad.display()));
        assert_eq!(e.key.as_deref(), Some("lidar.angles_file"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
