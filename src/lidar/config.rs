//! `[lidar]`: the sensor model, its UDP sockets, and how packets become points and scans.

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;
use std::net::Ipv4Addr;

use super::{DecoderOptions, ReturnMode};
use crate::validate::{Invalid, check, check_with};

/// The sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LidarModel {
    /// RoboSense RS-LiDAR-16.
    #[default]
    Rs16,
    /// RoboSense RS-Helios-16P.
    Helios16p,
    /// Velodyne VLP-16.
    Vlp16,
}

impl LidarModel {
    pub fn name(self) -> &'static str {
        match self {
            LidarModel::Rs16 => "RS-LiDAR-16",
            LidarModel::Helios16p => "RS-Helios-16P",
            LidarModel::Vlp16 => "VLP-16",
        }
    }
}

/// `"auto"` or a fixed value.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum ResolutionSetting {
    /// The model's rule (RS-LiDAR-16: DIFOP firmware heuristic; Helios 2.5 mm; VLP-16 2 mm).
    #[default]
    Auto,
    Metres(f64),
}

/// `"auto"`, `"single"` or `"dual"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReturnModeSetting {
    /// From the DIFOP (RoboSense, single until the first one) or from each packet (VLP-16).
    #[default]
    Auto,
    Single,
    Dual,
}

impl Serialize for ResolutionSetting {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            ResolutionSetting::Auto => s.serialize_str("auto"),
            ResolutionSetting::Metres(m) => s.serialize_f64(*m),
        }
    }
}

impl<'de> Deserialize<'de> for ResolutionSetting {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = ResolutionSetting;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("\"auto\" or a distance resolution in metres such as 0.005")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<ResolutionSetting, E> {
                if v == "auto" {
                    Ok(ResolutionSetting::Auto)
                } else {
                    Err(E::invalid_value(serde::de::Unexpected::Str(v), &self))
                }
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<ResolutionSetting, E> {
                Ok(ResolutionSetting::Metres(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<ResolutionSetting, E> {
                Ok(ResolutionSetting::Metres(v as f64))
            }
        }
        d.deserialize_any(V)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarConfig {
    /// "rs16", "helios16p" or "vlp16".
    pub model: LidarModel,
    /// Local IPv4 address the UDP sockets bind to.
    pub bind_address: Ipv4Addr,
    /// UDP port of the MSOP (point data) packets; a VLP-16 sends its data to 2368.
    pub msop_port: u16,
    /// UDP port of the DIFOP (device information) packets (RoboSense only).
    pub difop_port: u16,
    /// Kernel receive buffer asked for on each socket (SO_RCVBUF).
    pub receive_buffer_bytes: u32,
    /// The sensor's IPv4 address: datagrams from any other sender are dropped and counted by the
    /// daemon; "any" takes every sender.
    pub source_address: String,
    /// Distance LSB: "auto" or metres.
    pub distance_resolution_m: ResolutionSetting,
    /// "auto", "single" or "dual".
    pub return_mode: ReturnModeSetting,
    /// Points nearer than this are dropped (the sensor's own housing and blind range).
    pub min_range_m: f64,
    /// Points farther than this are dropped.
    pub max_range_m: f64,
    /// A scan (revolution) ends where the azimuth crosses this angle.
    pub split_azimuth_deg: f64,
    /// RoboSense angle file (`elevation,horizontal offset` per laser, degrees) that overrides the
    /// DIFOP's table; empty for none.
    pub angles_file: String,
    /// The angle file's table (elevation, horizontal offset per laser, 0.01°), read with the
    /// configuration ([`LidarConfig::read_angles_file`]): the decoder itself reads no file.
    #[serde(skip)]
    pub angles_cdeg: Option<[(i32, i32); 16]>,
}

impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig {
            model: LidarModel::Rs16,
            bind_address: Ipv4Addr::UNSPECIFIED,
            msop_port: 6699,
            difop_port: 7788,
            receive_buffer_bytes: 4 * 1024 * 1024,
            source_address: "192.168.1.200".into(),
            distance_resolution_m: ResolutionSetting::Auto,
            return_mode: ReturnModeSetting::Auto,
            min_range_m: 0.4,
            max_range_m: 200.0,
            split_azimuth_deg: 0.0,
            angles_file: String::new(),
            angles_cdeg: None,
        }
    }
}

impl LidarConfig {
    pub fn validate(&self, e: &mut Vec<Invalid>) {
        check(e, self.msop_port != 0, "lidar.msop_port", self.msop_port, "a UDP port 1..=65535".into());
        check(e, self.difop_port != 0, "lidar.difop_port", self.difop_port, "a UDP port 1..=65535".into());
        check_with(
            e,
            self.model == LidarModel::Vlp16 || self.difop_port != self.msop_port,
            ("lidar.difop_port", "lidar.msop_port"),
            self.difop_port,
            format!("a port other than lidar.msop_port = {}", self.msop_port),
        );
        check(
            e,
            (65_536..=256 * 1024 * 1024).contains(&self.receive_buffer_bytes),
            "lidar.receive_buffer_bytes",
            self.receive_buffer_bytes,
            "a size in 65536..=268435456".into(),
        );
        check(
            e,
            self.source_address == "any" || self.source_address.parse::<Ipv4Addr>().is_ok(),
            "lidar.source_address",
            &self.source_address,
            "the sensor's IPv4 address (e.g. \"192.168.1.200\") or \"any\"".into(),
        );
        if let ResolutionSetting::Metres(m) = self.distance_resolution_m {
            check(
                e,
                m.is_finite() && m > 0.0 && m <= 0.1,
                "lidar.distance_resolution_m",
                m,
                "\"auto\" or a resolution in (0, 0.1] m".into(),
            );
        }
        check(
            e,
            self.min_range_m.is_finite() && (0.0..100.0).contains(&self.min_range_m),
            "lidar.min_range_m",
            self.min_range_m,
            "a number in [0, 100)".into(),
        );
        check_with(
            e,
            self.max_range_m.is_finite() && self.max_range_m > self.min_range_m && self.max_range_m <= 1000.0,
            ("lidar.max_range_m", "lidar.min_range_m"),
            self.max_range_m,
            format!("a number in (lidar.min_range_m = {}, 1000]", self.min_range_m),
        );
        check(
            e,
            self.split_azimuth_deg.is_finite() && (0.0..360.0).contains(&self.split_azimuth_deg),
            "lidar.split_azimuth_deg",
            self.split_azimuth_deg,
            "an angle in [0, 360)".into(),
        );
    }

    /// The only sender whose datagrams are taken; `None`: any.
    pub fn source(&self) -> Option<Ipv4Addr> {
        self.source_address.parse().ok()
    }

    /// What the decoders take from this section.
    pub fn decoder_options(&self) -> DecoderOptions {
        DecoderOptions {
            min_range_m: self.min_range_m as f32,
            max_range_m: self.max_range_m as f32,
            return_mode: match self.return_mode {
                ReturnModeSetting::Auto => None,
                ReturnModeSetting::Single => Some(ReturnMode::Single),
                ReturnModeSetting::Dual => Some(ReturnMode::Dual),
            },
            distance_resolution_m: match self.distance_resolution_m {
                ResolutionSetting::Auto => None,
                ResolutionSetting::Metres(m) => Some(m as f32),
            },
        }
    }

    /// The split azimuth in 0.01°.
    pub fn split_azimuth_cdeg(&self) -> u16 {
        ((self.split_azimuth_deg * 100.0).round() as i64).rem_euclid(36_000) as u16
    }
}
