//! The receiver twin's half that belongs to the codecs: what an RTK-GNSS/INS receiver reports for one
//! epoch ([`Report`]: solution, time, position, σ, attitude, velocity) → the bytes it sends, in the
//! chosen format. Every sentence is written by the encoders beside the parsers ([`Gga::encode`],
//! [`BestPos::encode`], [`Fpd::encode`], …) and every quality is what the decoder's own tables make of
//! the code written ([`Encoding::reported_quality`]), so a test that decodes the twin's bytes tests the
//! code the vehicle runs. What the orchard does to the receiver — sky, errors, outages, the serial
//! line — is the simulator's (`sim::gnss`).

use serde::{Deserialize, Serialize};

use super::config::GnssConfig;
use super::fix::{gga_indicator, quality_from_gga, quality_from_pos_type};
use super::fpd::{Chc, Fpd, Gtimu};
use super::nmea::{Gga, Gst, Hdt, Rmc, Vtg};
use super::novatel::{BestPos, Header, InsPvaX, PosType};
use crate::geo::GeoPoint;
use crate::msg::FixQuality;

/// What the receiver sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GnssFormat {
    /// GGA + RMC + HDT + GST + VTG.
    #[default]
    Nmea,
    /// BESTPOSA + INSPVAXA.
    Novatel,
    /// `$GPFPD`.
    Fpd,
    /// `$GPCHC` (CHCNAV): one sentence per IMU sample, the navigation solution and the IMU together.
    Chc,
}

impl GnssFormat {
    /// Whether the format's IMU sentence is the navigation solution itself (`$GPCHC`): its epochs
    /// are then written with the IMU's samples, not on their own.
    pub fn solution_with_imu(self) -> bool {
        self == GnssFormat::Chc
    }
}

/// How a receiver writes its epochs.
#[derive(Debug, Clone, PartialEq)]
pub struct Encoding {
    pub format: GnssFormat,
    /// NMEA talker ("GN": several constellations).
    pub talker: String,
    /// Geoid separation N (ellipsoidal height = MSL height + N), written in GGA and BESTPOS.
    pub geoid_separation_m: f64,
    /// Dual-antenna baseline written in `$GPFPD`.
    pub baseline_m: f64,
}

/// σ of the attitude an INS reports (degrees), written in INSPVAXA.
pub const ATTITUDE_SIGMA_DEG: f64 = 0.05;
const KNOTS_PER_MPS: f64 = 3600.0 / 1852.0;
/// Unix time of the GPS epoch (1980-01-06) and GPS − UTC since 2017.
const GPS_EPOCH_UNIX_MS: i64 = 315_964_800_000;
const GPS_UTC_OFFSET_MS: i64 = 18_000;
const WEEK_MS: i64 = 604_800_000;
const DAY_MS: i64 = 86_400_000;

/// The solution the receiver computes (before a format names it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Solution {
    RtkFixed,
    RtkFloat,
    Dgps,
    Single,
}

impl Solution {
    pub fn gga(self) -> u8 {
        match self {
            Solution::RtkFixed => gga_indicator(FixQuality::RtkFixed),
            Solution::RtkFloat => gga_indicator(FixQuality::RtkFloat),
            Solution::Dgps => gga_indicator(FixQuality::Dgps),
            Solution::Single => gga_indicator(FixQuality::Single),
        }
    }

    /// FAA mode letter of RMC and VTG.
    pub fn faa_mode(self) -> char {
        match self {
            Solution::RtkFixed => 'R',
            Solution::RtkFloat => 'F',
            Solution::Dgps => 'D',
            Solution::Single => 'A',
        }
    }

    /// BESTPOS and INSPVAX position types.
    pub fn novatel_pos_types(self) -> (&'static str, &'static str) {
        match self {
            Solution::RtkFixed => ("NARROW_INT", "INS_RTKFIXED"),
            Solution::RtkFloat => ("NARROW_FLOAT", "INS_RTKFLOAT"),
            Solution::Dgps => ("PSRDIFF", "INS_PSRDIFF"),
            Solution::Single => ("SINGLE", "INS_PSRSP"),
        }
    }

    /// `$GPCHC` status: the GNSS digit (4 RTK fixed, 5 float, 2 DGPS, 1 single, all with a heading)
    /// and the INS digit (2: integrated).
    pub fn chc_status(self) -> &'static str {
        match self {
            Solution::RtkFixed => "42",
            Solution::RtkFloat => "52",
            Solution::Dgps => "22",
            Solution::Single => "12",
        }
    }

    /// `$GPFPD` status (XW-GI/StarNeto: 4B fixed, 5B float, 04 single; the format has no DGPS).
    pub fn fpd_status(self) -> &'static str {
        match self {
            Solution::RtkFixed => "4B",
            Solution::RtkFloat => "5B",
            Solution::Dgps | Solution::Single => "04",
        }
    }
}

/// What the receiver reports for one epoch, before a format writes it.
#[derive(Debug, Clone, Copy)]
pub struct Report {
    pub solution: Solution,
    pub time: EpochTime,
    pub position: GeoPoint,
    /// Ellipsoidal.
    pub height_m: f64,
    /// East, north, up.
    pub sigma_m: [f64; 3],
    pub heading_deg: f64,
    pub heading_sigma_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
    pub velocity_enu_mps: [f64; 3],
    pub satellites: u32,
    pub hdop: f64,
    pub diff_age_s: Option<f64>,
}

/// One IMU sample as the receiver reports it: its time, its axes, the sentences' units.
#[derive(Debug, Clone, Copy)]
pub struct ImuReport {
    pub time: EpochTime,
    pub gyro_dps: [f64; 3],
    pub accel_g: [f64; 3],
    pub temperature_c: f64,
}

/// Days since 1970-01-01 → (year, month, day) (proleptic Gregorian; H. Hinnant's algorithm).
fn civil_from_days(days: i64) -> (i64, u8, u8) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u8;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u8;
    let year = yoe + era * 400 + i64::from(month <= 2);
    (year, month, day)
}

/// The times a receiver writes for one epoch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochTime {
    pub time_of_day_ms: u32,
    /// (day, month, two-digit year).
    pub date: (u8, u8, u8),
    pub gps_week: u32,
    pub gps_seconds: f64,
}

pub fn epoch_time(utc_ms: i64) -> EpochTime {
    let (year, month, day) = civil_from_days(utc_ms.div_euclid(DAY_MS));
    let gps_ms = utc_ms - GPS_EPOCH_UNIX_MS + GPS_UTC_OFFSET_MS;
    EpochTime {
        time_of_day_ms: utc_ms.rem_euclid(DAY_MS) as u32,
        date: (day, month, year.rem_euclid(100) as u8),
        gps_week: gps_ms.div_euclid(WEEK_MS).max(0) as u32,
        gps_seconds: gps_ms.rem_euclid(WEEK_MS) as f64 / 1000.0,
    }
}

impl Encoding {
    /// The quality the decoder reads from what this format writes for `solution`.
    pub fn reported_quality(&self, solution: Solution) -> FixQuality {
        match self.format {
            GnssFormat::Nmea => quality_from_gga(solution.gga()),
            GnssFormat::Novatel => quality_from_pos_type(PosType::from_name(solution.novatel_pos_types().1)),
            GnssFormat::Fpd => {
                GnssConfig::default().fpd_status.get(solution.fpd_status()).copied().unwrap_or(FixQuality::NoFix)
            }
            GnssFormat::Chc => GnssConfig::default()
                .chc_status
                .get(solution.chc_status().get(0..1).unwrap_or(""))
                .copied()
                .unwrap_or(FixQuality::NoFix),
        }
    }

    /// The IMU sentence of one sample: `$GTIMU`, or for `$GPCHC` the whole solution `r` (the epoch's,
    /// carried to the sample's time) with it — `None` without one.
    pub fn encode_imu(&self, r: Option<&Report>, imu: &ImuReport) -> Option<String> {
        if self.format != GnssFormat::Chc {
            return Some(
                Gtimu {
                    gps_week: imu.time.gps_week,
                    gps_seconds: imu.time.gps_seconds,
                    gyro_dps: imu.gyro_dps,
                    accel_g: imu.accel_g,
                    temperature_c: imu.temperature_c,
                }
                .encode(),
            );
        }
        let r = r?;
        let [ve, vn, vu] = r.velocity_enu_mps;
        Some(
            Chc {
                gps_week: imu.time.gps_week,
                gps_seconds: imu.time.gps_seconds,
                heading_deg: r.heading_deg,
                pitch_deg: r.pitch_deg,
                roll_deg: r.roll_deg,
                gyro_dps: imu.gyro_dps,
                accel_g: imu.accel_g,
                lat_deg: r.position.lat_deg,
                lon_deg: r.position.lon_deg,
                // the format has no geoid separation: the ellipsoidal height
                altitude_m: r.height_m,
                east_mps: ve,
                north_mps: vn,
                up_mps: vu,
                speed_mps: ve.hypot(vn),
                satellites_1: r.satellites,
                satellites_2: r.satellites.saturating_sub(2),
                status: r.solution.chc_status().into(),
                diff_age_s: r.diff_age_s.unwrap_or(0.0).round(),
                warning: 0,
            }
            .encode(),
        )
    }

    /// The sentences of one epoch, in the order the receiver sends them.
    pub fn encode(&self, r: &Report) -> String {
        match self.format {
            GnssFormat::Nmea => self.encode_nmea(r),
            GnssFormat::Novatel => self.encode_novatel(r),
            GnssFormat::Fpd => self.encode_fpd(r),
            // written with each IMU sample (`encode_imu`)
            GnssFormat::Chc => String::new(),
        }
    }

    fn encode_nmea(&self, r: &Report) -> String {
        let talker = self.talker.as_str();
        let tod = Some(r.time.time_of_day_ms);
        let [ve, vn, _] = r.velocity_enu_mps;
        let speed_mps = ve.hypot(vn);
        let course_deg = ve.atan2(vn).to_degrees().rem_euclid(360.0);
        let [sigma_e, sigma_n, sigma_u] = r.sigma_m;
        let mut s = Gga {
            time_of_day_ms: tod,
            lat_deg: Some(r.position.lat_deg),
            lon_deg: Some(r.position.lon_deg),
            quality: r.solution.gga(),
            satellites: Some(r.satellites),
            hdop: Some(r.hdop),
            altitude_msl_m: Some(r.height_m - self.geoid_separation_m),
            geoid_separation_m: Some(self.geoid_separation_m),
            dgps_age_s: r.diff_age_s,
            station_id: r.diff_age_s.map(|_| 0),
        }
        .encode(talker);
        s.push_str(
            &Rmc {
                time_of_day_ms: tod,
                valid: true,
                lat_deg: Some(r.position.lat_deg),
                lon_deg: Some(r.position.lon_deg),
                speed_knots: Some(speed_mps * KNOTS_PER_MPS),
                course_true_deg: Some(course_deg),
                date: Some(r.time.date),
                mode: Some(r.solution.faa_mode()),
            }
            .encode(talker),
        );
        s.push_str(&Hdt { heading_true_deg: Some(r.heading_deg) }.encode(talker));
        s.push_str(
            &Gst {
                time_of_day_ms: tod,
                rms: Some(sigma_e.hypot(sigma_n)),
                semi_major_m: Some(sigma_e.max(sigma_n)),
                semi_minor_m: Some(sigma_e.min(sigma_n)),
                orientation_deg: Some(if sigma_n >= sigma_e { 0.0 } else { 90.0 }),
                lat_sigma_m: Some(sigma_n),
                lon_sigma_m: Some(sigma_e),
                alt_sigma_m: Some(sigma_u),
            }
            .encode(talker),
        );
        s.push_str(
            &Vtg {
                course_true_deg: Some(course_deg),
                course_magnetic_deg: None,
                speed_knots: Some(speed_mps * KNOTS_PER_MPS),
                speed_kmh: Some(speed_mps * 3.6),
                mode: Some(r.solution.faa_mode()),
            }
            .encode(talker),
        );
        s
    }

    fn encode_novatel(&self, r: &Report) -> String {
        let (bestpos_type, ins_type) = r.solution.novatel_pos_types();
        let header = |name: &str| Header {
            name: name.into(),
            port: Some("COM1".into()),
            sequence: Some(0),
            time_status: Some("FINESTEERING".into()),
            gps_week: r.time.gps_week,
            gps_seconds: r.time.gps_seconds,
        };
        let n = self.geoid_separation_m;
        let [sigma_e, sigma_n, sigma_u] = r.sigma_m;
        let [ve, vn, vu] = r.velocity_enu_mps;
        let mut s = BestPos {
            solution_status: "SOL_COMPUTED".into(),
            position_type: bestpos_type.into(),
            lat_deg: r.position.lat_deg,
            lon_deg: r.position.lon_deg,
            height_msl_m: r.height_m - n,
            undulation_m: n,
            datum: "WGS84".into(),
            lat_sigma_m: sigma_n,
            lon_sigma_m: sigma_e,
            height_sigma_m: sigma_u,
            station_id: "0".into(),
            diff_age_s: r.diff_age_s.unwrap_or(0.0),
            solution_age_s: 0.0,
            satellites_tracked: r.satellites + 4,
            satellites_used: r.satellites,
        }
        .encode(&header("BESTPOSA"));
        // position update, phase update (RTK), converged, Doppler, pseudorange, velocity; turn-on
        // biases estimated, alignment direction verified
        let extended_status = 0x0300_03c1 | if r.solution == Solution::RtkFixed { 0x2 } else { 0 };
        s.push_str(
            &InsPvaX {
                ins_status: "INS_SOLUTION_GOOD".into(),
                position_type: ins_type.into(),
                lat_deg: r.position.lat_deg,
                lon_deg: r.position.lon_deg,
                height_msl_m: r.height_m - n,
                undulation_m: n,
                north_mps: vn,
                east_mps: ve,
                up_mps: vu,
                roll_deg: r.roll_deg,
                pitch_deg: r.pitch_deg,
                azimuth_deg: r.heading_deg,
                lat_sigma_m: sigma_n,
                lon_sigma_m: sigma_e,
                height_sigma_m: sigma_u,
                north_sigma_mps: 0.02,
                east_sigma_mps: 0.02,
                up_sigma_mps: 0.03,
                roll_sigma_deg: ATTITUDE_SIGMA_DEG,
                pitch_sigma_deg: ATTITUDE_SIGMA_DEG,
                azimuth_sigma_deg: r.heading_sigma_deg,
                extended_status,
                since_update_s: 0.0,
            }
            .encode(&header("INSPVAXA")),
        );
        s
    }

    fn encode_fpd(&self, r: &Report) -> String {
        let [ve, vn, vu] = r.velocity_enu_mps;
        Fpd {
            gps_week: r.time.gps_week,
            gps_seconds: r.time.gps_seconds,
            heading_deg: r.heading_deg,
            pitch_deg: r.pitch_deg,
            roll_deg: r.roll_deg,
            lat_deg: r.position.lat_deg,
            lon_deg: r.position.lon_deg,
            // the format has no geoid separation: the ellipsoidal height
            altitude_m: r.height_m,
            east_mps: ve,
            north_mps: vn,
            up_mps: vu,
            baseline_m: self.baseline_m,
            satellites_1: r.satellites,
            satellites_2: r.satellites.saturating_sub(2),
            status: r.solution.fpd_status().into(),
        }
        .encode()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates_and_gps_time_follow_the_calendars() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(19_857), (2024, 5, 14));
        assert_eq!(civil_from_days(11_016), (2000, 2, 29));
        // 2024-05-14 09:30:00 UTC: GPS week 2314, 2 days 9:30:18 into it
        let t = epoch_time(1_715_679_000_000);
        assert_eq!((t.time_of_day_ms, t.date), (34_200_000, (14, 5, 24)));
        assert_eq!((t.gps_week, t.gps_seconds), (2314, 2.0 * 86_400.0 + 34_218.0));
    }
}
