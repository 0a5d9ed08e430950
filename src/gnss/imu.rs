//! `[imu]`: the gyro and accelerometer of the GNSS/INS receiver, read from the same serial line as
//! its fixes — `$GTIMU` (with `$GPFPD`, or beside NMEA) and `$GPCHC` carry the body rates in °/s and
//! the specific force in g.
//!
//! A decoded sentence ([`ReceiverImu`]) becomes the vehicle's [`ImuSample`] here: its axes turned
//! into the vehicle's (x forward, y left, z up) by `axes`, SI units, and dated by its GPS time on the
//! run's axis (the receive time less the latency the two give; without a usable time, the receive
//! time less `latency_ms`). Where the IMU sits is `[vehicle] imu_position_m`.

use serde::{Deserialize, Serialize};

use crate::msg::ImuSample;
use crate::time::{Stamp, TimeBase};
use crate::validate::{Invalid, check, in_range};

/// Standard gravity: the unit of the sentences' accelerations.
pub const G_MPS2: f64 = 9.806_65;

/// Where the IMU samples come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ImuSource {
    /// The receiver's IMU sentences on the GNSS line.
    #[default]
    Receiver,
    /// None: the localizer turns on the track speeds and the odometer alone.
    None,
}

/// One of the receiver's axes, with a sign: `"x"`, `"-y"`, `"+z"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SignedAxis {
    pub index: usize,
    pub negative: bool,
}

impl SignedAxis {
    pub const X: SignedAxis = SignedAxis { index: 0, negative: false };
    pub const Y: SignedAxis = SignedAxis { index: 1, negative: false };
    pub const Z: SignedAxis = SignedAxis { index: 2, negative: false };

    fn of(v: [f64; 3], a: SignedAxis) -> f64 {
        let x = v.get(a.index).copied().unwrap_or(f64::NAN);
        if a.negative { -x } else { x }
    }
}

impl std::str::FromStr for SignedAxis {
    type Err = String;

    fn from_str(s: &str) -> Result<SignedAxis, String> {
        let (negative, name) = match s.as_bytes().first() {
            Some(b'-') => (true, s.get(1..).unwrap_or("")),
            Some(b'+') => (false, s.get(1..).unwrap_or("")),
            _ => (false, s),
        };
        let index = match name {
            "x" => 0,
            "y" => 1,
            "z" => 2,
            _ => {
                return Err(format!(
                    "found `{}`, expected a receiver axis: x, y or z, with an optional sign (\"-y\")",
                    crate::text::excerpt(s)
                ));
            }
        };
        Ok(SignedAxis { index, negative })
    }
}

impl std::fmt::Display for SignedAxis {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name = ["x", "y", "z"].get(self.index).copied().unwrap_or("?");
        write!(f, "{}{name}", if self.negative { "-" } else { "" })
    }
}

impl Serialize for SignedAxis {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> Deserialize<'de> for SignedAxis {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<SignedAxis, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuConfig {
    /// Where the gyro and accelerometer come from.
    pub source: ImuSource,
    /// IMU sentences per second the receiver sends (what `doctor` expects to count).
    pub rate_hz: f64,
    /// For each vehicle axis (x forward, y left, z up), the receiver axis it is, with a sign: a
    /// receiver mounted with its y axis forward and x to the right is `["y", "-x", "z"]`.
    pub axes: [SignedAxis; 3],
    /// A sentence whose GPS time cannot date it is taken this long before it was received (ms).
    pub latency_ms: f64,
}

impl Default for ImuConfig {
    fn default() -> Self {
        ImuConfig {
            source: ImuSource::Receiver,
            rate_hz: 50.0,
            axes: [SignedAxis::X, SignedAxis::Y, SignedAxis::Z],
            latency_ms: 5.0,
        }
    }
}

/// One IMU sentence as the receiver wrote it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReceiverImu {
    /// Receive time of the sentence.
    pub stamp: Stamp,
    pub gps_seconds: f64,
    /// Body rates (°/s) and specific force (g), the receiver's axes.
    pub gyro_dps: [f64; 3],
    pub accel_g: [f64; 3],
}

impl ImuConfig {
    pub fn validate(&self, e: &mut Vec<Invalid>) {
        in_range(e, "imu.rate_hz", self.rate_hz, 1.0, 1000.0);
        in_range(e, "imu.latency_ms", self.latency_ms, 0.0, 1000.0);
        let [a, b, c] = self.axes;
        let distinct = a.index != b.index && b.index != c.index && a.index != c.index;
        check(
            e,
            distinct,
            "imu.axes",
            format!("[\"{a}\", \"{b}\", \"{c}\"]"),
            "each receiver axis once, e.g. [\"x\", \"y\", \"z\"]".into(),
        );
        if distinct {
            // a right-handed frame: the determinant of the signed permutation is +1
            let column = |s: SignedAxis| {
                let mut v = [0.0; 3];
                if let Some(x) = v.get_mut(s.index) {
                    *x = if s.negative { -1.0 } else { 1.0 };
                }
                nalgebra::Vector3::from(v)
            };
            let det =
                nalgebra::Matrix3::from_rows(&[column(a).transpose(), column(b).transpose(), column(c).transpose()])
                    .determinant();
            check(
                e,
                det > 0.0,
                "imu.axes",
                format!("[\"{a}\", \"{b}\", \"{c}\"]"),
                "a right-handed frame (one sign flipped too many or too few)".into(),
            );
        }
    }

    /// The vehicle's sample of a receiver's sentence; `None` for a sentence with a value that is not
    /// a finite number. `gps_utc_offset_s`: GPS − UTC (`[gnss]`).
    pub fn sample(&self, r: &ReceiverImu, base: Option<TimeBase>, gps_utc_offset_s: u32) -> Option<ImuSample> {
        if !r.gyro_dps.iter().chain(&r.accel_g).all(|v| v.is_finite()) {
            return None;
        }
        let turn = |v: [f64; 3], k: f64| self.axes.map(|a| SignedAxis::of(v, a) * k);
        let fallback = Stamp(r.stamp.as_nanos().saturating_sub((self.latency_ms * 1e6) as u64));
        let stamp = match (base, time_of_day_ns(r.gps_seconds, gps_utc_offset_s)) {
            (Some(base), Some(tod)) => base.date_by_time_of_day(r.stamp, tod).unwrap_or(fallback),
            _ => fallback,
        };
        Some(ImuSample {
            stamp,
            gyro_radps: turn(r.gyro_dps, std::f64::consts::PI / 180.0),
            accel_mps2: turn(r.accel_g, G_MPS2),
        })
    }
}

/// UTC time of day (ns) of a GPS time of week.
fn time_of_day_ns(gps_seconds: f64, gps_utc_offset_s: u32) -> Option<u64> {
    if !(gps_seconds.is_finite() && gps_seconds >= 0.0) {
        return None;
    }
    let utc = (gps_seconds - f64::from(gps_utc_offset_s)).rem_euclid(86_400.0);
    Some((utc * 1e9).round() as u64 % 86_400_000_000_000)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(axes: [&str; 3]) -> ImuConfig {
        ImuConfig { axes: axes.map(|a| a.parse().unwrap_or_else(|e: String| panic!("{e}"))), ..ImuConfig::default() }
    }

    #[test]
    fn a_sentence_becomes_a_vehicle_sample_in_si_units_and_axes() {
        // a receiver mounted with its y axis forward and its x axis to the right
        let c = config(["y", "-x", "z"]);
        let r = ReceiverImu {
            stamp: Stamp::from_millis(1000),
            gps_seconds: 0.0,
            gyro_dps: [1.0, 2.0, 90.0],
            accel_g: [0.1, 0.0, 1.0],
        };
        let s = c.sample(&r, None, 18).unwrap_or_else(|| panic!("a sample"));
        assert!((s.gyro_radps[0] - 2f64.to_radians()).abs() < 1e-12);
        assert!((s.gyro_radps[1] + 1f64.to_radians()).abs() < 1e-12);
        assert!((s.gyro_radps[2] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(s.accel_mps2[1], -0.1 * G_MPS2);
        assert_eq!(s.accel_mps2[2], G_MPS2);
        assert_eq!(s.stamp, Stamp::from_millis(995), "no time base: the receive time less the latency");
        let bad = ReceiverImu { gyro_dps: [f64::NAN, 0.0, 0.0], ..r };
        assert_eq!(c.sample(&bad, None, 18), None);
    }

    #[test]
    fn a_sample_is_dated_by_its_gps_time() {
        // 2024-05-14 09:30:00 UTC is GPS second 2 × 86 400 + 34 218 of week 2314
        let base = TimeBase::from_unix_s(1_715_679_000.0).unwrap_or_else(|| panic!("a base"));
        let c = ImuConfig::default();
        let r = ReceiverImu {
            stamp: Stamp::from_millis(10_012),
            gps_seconds: 2.0 * 86_400.0 + 34_218.0 + 10.0,
            gyro_dps: [0.0; 3],
            accel_g: [0.0, 0.0, 1.0],
        };
        assert_eq!(c.sample(&r, Some(base), 18).map(|s| s.stamp), Some(Stamp::from_millis(10_000)));
        // a clock an hour off is a clock problem: the receive time less the latency
        let odd = ReceiverImu { gps_seconds: r.gps_seconds + 3600.0, ..r };
        assert_eq!(c.sample(&odd, Some(base), 18).map(|s| s.stamp), Some(Stamp::from_millis(10_007)));
    }

    #[test]
    fn axes_are_checked_to_be_a_right_handed_frame() {
        let mut e = Vec::new();
        config(["y", "-x", "z"]).validate(&mut e);
        assert!(e.is_empty(), "{e:?}");
        config(["y", "x", "z"]).validate(&mut e);
        assert_eq!(e.len(), 1, "left-handed: {e:?}");
        e.clear();
        config(["x", "x", "z"]).validate(&mut e);
        assert_eq!(e.len(), 1, "an axis twice: {e:?}");
        assert!("w".parse::<SignedAxis>().is_err());
    }
}
