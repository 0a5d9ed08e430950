//! The INS sentences of Chinese GNSS/INS receivers: `$GPFPD` (navigation solution, StarNeto/XW-GI
//! style), `$GTIMU` (raw IMU) and `$GPCHC` (CHCNAV/Huace CGI series), NMEA-framed with an XOR
//! checksum. Their status fields are two characters whose meaning varies by vendor: they are kept
//! raw here and mapped to a fix quality through the configured tables (`gnss::fix`).
#![deny(clippy::indexing_slicing)]

use super::fields::{FieldError, Fields};
use super::nmea::finish_sentence;

/// `$GPFPD,GPSWeek,GPSTime,Heading,Pitch,Roll,Lat,Lon,Alt,Ve,Vn,Vu,Baseline,NSV1,NSV2,Status*cs`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Fpd {
    pub gps_week: u32,
    pub gps_seconds: f64,
    /// Clockwise from true north.
    pub heading_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub altitude_m: f64,
    pub east_mps: f64,
    pub north_mps: f64,
    pub up_mps: f64,
    /// Dual-antenna baseline; negative when absent.
    pub baseline_m: f64,
    pub satellites_1: u32,
    pub satellites_2: u32,
    /// The two status characters, e.g. "4B".
    pub status: String,
}

/// `$GTIMU,GPSWeek,GPSTime,GyroX,GyroY,GyroZ,AccX,AccY,AccZ,Tpr*cs`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Gtimu {
    pub gps_week: u32,
    pub gps_seconds: f64,
    pub gyro_dps: [f64; 3],
    pub accel_g: [f64; 3],
    pub temperature_c: f64,
}

/// `$GPCHC`, 23 fields after the address.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Chc {
    pub gps_week: u32,
    pub gps_seconds: f64,
    pub heading_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
    pub gyro_dps: [f64; 3],
    pub accel_g: [f64; 3],
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub altitude_m: f64,
    pub east_mps: f64,
    pub north_mps: f64,
    pub up_mps: f64,
    pub speed_mps: f64,
    pub satellites_1: u32,
    pub satellites_2: u32,
    /// Two digits: GNSS status then INS status.
    pub status: String,
    pub diff_age_s: f64,
    pub warning: u32,
}

fn status(f: &Fields<'_>, index: usize) -> Result<String, FieldError> {
    let s = f.raw(index).trim();
    if s.len() == 2 && s.bytes().all(|b| b.is_ascii_hexdigit()) {
        Ok(s.to_ascii_uppercase())
    } else {
        Err(FieldError::Value {
            sentence: f.sentence.to_owned(),
            index,
            name: "status",
            value: s.chars().take(40).collect(),
            expected: "two hexadecimal characters",
        })
    }
}

pub(crate) fn parse_fpd(f: &Fields<'_>) -> Result<Fpd, FieldError> {
    f.expect_count(15, 15)?;
    let (lat_deg, lon_deg) = f.lat_lon_deg(6)?;
    Ok(Fpd {
        gps_week: f.u32(1, "GPS week")?,
        gps_seconds: f.f64(2, "GPS time")?,
        heading_deg: f.f64(3, "heading")?,
        pitch_deg: f.f64(4, "pitch")?,
        roll_deg: f.f64(5, "roll")?,
        lat_deg,
        lon_deg,
        altitude_m: f.f64(8, "altitude")?,
        east_mps: f.f64(9, "east velocity")?,
        north_mps: f.f64(10, "north velocity")?,
        up_mps: f.f64(11, "up velocity")?,
        baseline_m: f.f64(12, "baseline")?,
        satellites_1: f.u32(13, "satellites 1")?,
        satellites_2: f.u32(14, "satellites 2")?,
        status: status(f, 15)?,
    })
}

pub(crate) fn parse_gtimu(f: &Fields<'_>) -> Result<Gtimu, FieldError> {
    f.expect_count(9, 9)?;
    Ok(Gtimu {
        gps_week: f.u32(1, "GPS week")?,
        gps_seconds: f.f64(2, "GPS time")?,
        gyro_dps: [f.f64(3, "gyro x")?, f.f64(4, "gyro y")?, f.f64(5, "gyro z")?],
        accel_g: [f.f64(6, "accel x")?, f.f64(7, "accel y")?, f.f64(8, "accel z")?],
        temperature_c: f.f64(9, "temperature")?,
    })
}

pub(crate) fn parse_chc(f: &Fields<'_>) -> Result<Chc, FieldError> {
    f.expect_count(23, 23)?;
    let (lat_deg, lon_deg) = f.lat_lon_deg(12)?;
    Ok(Chc {
        gps_week: f.u32(1, "GPS week")?,
        gps_seconds: f.f64(2, "GPS time")?,
        heading_deg: f.f64(3, "heading")?,
        pitch_deg: f.f64(4, "pitch")?,
        roll_deg: f.f64(5, "roll")?,
        gyro_dps: [f.f64(6, "gyro x")?, f.f64(7, "gyro y")?, f.f64(8, "gyro z")?],
        accel_g: [f.f64(9, "accel x")?, f.f64(10, "accel y")?, f.f64(11, "accel z")?],
        lat_deg,
        lon_deg,
        altitude_m: f.f64(14, "altitude")?,
        east_mps: f.f64(15, "east velocity")?,
        north_mps: f.f64(16, "north velocity")?,
        up_mps: f.f64(17, "up velocity")?,
        speed_mps: f.f64(18, "speed")?,
        satellites_1: f.u32(19, "satellites 1")?,
        satellites_2: f.u32(20, "satellites 2")?,
        // CHC writes its status as decimal digits; the pattern is the same two characters
        status: status(f, 21)?,
        diff_age_s: f.f64(22, "differential age")?,
        warning: f.hex_u32(23, "warning")?,
    })
}

impl Fpd {
    /// `$GPFPD,…*cs\r\n` as the receiver writes it (7 decimals of degree: 1 cm).
    pub fn encode(&self) -> String {
        finish_sentence(&format!(
            "GPFPD,{},{:.3},{:.3},{:.3},{:.3},{:.7},{:.7},{:.2},{:.3},{:.3},{:.3},{:.3},{},{},{}",
            self.gps_week,
            self.gps_seconds,
            self.heading_deg,
            self.pitch_deg,
            self.roll_deg,
            self.lat_deg,
            self.lon_deg,
            self.altitude_m,
            self.east_mps,
            self.north_mps,
            self.up_mps,
            self.baseline_m,
            self.satellites_1,
            self.satellites_2,
            self.status,
        ))
    }
}

impl Gtimu {
    /// `$GTIMU,…*cs\r\n` as the receiver writes it (4 decimals of °/s and of g).
    pub fn encode(&self) -> String {
        let [gx, gy, gz] = self.gyro_dps;
        let [ax, ay, az] = self.accel_g;
        finish_sentence(&format!(
            "GTIMU,{},{:.3},{gx:.4},{gy:.4},{gz:.4},{ax:.4},{ay:.4},{az:.4},{:.1}",
            self.gps_week, self.gps_seconds, self.temperature_c
        ))
    }
}

impl Chc {
    /// `$GPCHC,…*cs\r\n` with the precision CHCNAV receivers write: 2 decimals of time, attitude and
    /// °/s, 4 of g, 8 of degree (1 mm), 3 of m/s.
    pub fn encode(&self) -> String {
        let [gx, gy, gz] = self.gyro_dps;
        let [ax, ay, az] = self.accel_g;
        finish_sentence(&format!(
            "GPCHC,{},{:.2},{:.2},{:.2},{:.2},{gx:.2},{gy:.2},{gz:.2},{ax:.4},{ay:.4},{az:.4},{:.8},{:.8},{:.2},{:.3},{:.3},{:.3},{:.3},{},{},{},{:.0},{:X}",
            self.gps_week,
            self.gps_seconds,
            self.heading_deg,
            self.pitch_deg,
            self.roll_deg,
            self.lat_deg,
            self.lon_deg,
            self.altitude_m,
            self.east_mps,
            self.north_mps,
            self.up_mps,
            self.speed_mps,
            self.satellites_1,
            self.satellites_2,
            self.status,
            self.diff_age_s,
            self.warning,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gnss::nmea::split_sentence;

    fn fields(text: &str) -> Fields<'_> {
        let (_, body) = split_sentence(text).unwrap();
        Fields::new("test", body)
    }

    #[test]
    fn fpd_reads_a_receiver_sentence() {
        let f = fields(
            "$GPFPD,2164,374485.800,261.108,0.862,-0.820,31.34534646,120.75819276,13.16,-0.006,-0.002,-0.008,2.047,30,31,4B*33",
        );
        let p = parse_fpd(&f).unwrap();
        assert_eq!((p.gps_week, p.gps_seconds, p.heading_deg), (2164, 374_485.8, 261.108));
        assert_eq!((p.lat_deg, p.lon_deg, p.altitude_m), (31.345_346_46, 120.758_192_76, 13.16));
        assert_eq!((p.satellites_1, p.satellites_2, p.status.as_str()), (30, 31, "4B"));
    }

    #[test]
    fn gtimu_and_chc_read_their_fields() {
        let f = fields("$GTIMU,2164,374485.500,0.0289,-0.0068,-0.0090,0.0137,0.0155,0.9935,53.0*63");
        let m = parse_gtimu(&f).unwrap();
        assert_eq!((m.gyro_dps[0], m.accel_g[2], m.temperature_c), (0.0289, 0.9935, 53.0));
        let f = fields(
            "$GPCHC,2066,272455.70,181.26,-0.09,0.70,-0.05,0.05,0.01,-0.0121,-0.0012,1.0015,40.12198055,116.45963268,20.71,-0.004,0.007,0.002,0.008,45,37,42,2,2*7F",
        );
        let c = parse_chc(&f).unwrap();
        assert_eq!(
            (c.lat_deg, c.lon_deg, c.status.as_str(), c.diff_age_s, c.warning),
            (40.121_980_55, 116.459_632_68, "42", 2.0, 2)
        );
    }

    #[test]
    fn gtimu_and_chc_encode_what_they_parse() {
        let m = Gtimu {
            gps_week: 2314,
            gps_seconds: 207_018.02,
            gyro_dps: [0.0123, -1.5, 30.25],
            accel_g: [0.01, -0.0205, 0.9987],
            temperature_c: 41.5,
        };
        let text = m.encode();
        assert!(text.ends_with("\r\n") && text.len() < 100, "{text}");
        assert_eq!(parse_gtimu(&fields(text.trim_end())).unwrap(), m);
        let c = Chc {
            gps_week: 2314,
            gps_seconds: 207_018.02,
            heading_deg: 12.34,
            pitch_deg: -0.5,
            roll_deg: 1.25,
            gyro_dps: [0.01, -0.02, 5.5],
            accel_g: [0.0012, -0.0033, 1.0001],
            lat_deg: 40.178_612_34,
            lon_deg: 116.449_712_34,
            altitude_m: 30.55,
            east_mps: 0.061,
            north_mps: 0.293,
            up_mps: -0.001,
            speed_mps: 0.3,
            satellites_1: 24,
            satellites_2: 22,
            status: "42".into(),
            diff_age_s: 1.0,
            warning: 0,
        };
        let text = c.encode();
        assert!(text.len() <= 183, "{} bytes: {text}", text.len());
        assert_eq!(parse_chc(&fields(text.trim_end())).unwrap(), c);
    }

    #[test]
    fn malformed_ins_sentences_are_typed_errors() {
        let f = fields("$GPFPD,2164,374485.800,261.108*00");
        assert!(matches!(parse_fpd(&f), Err(FieldError::Count { found: 3, .. })));
        let f = fields(
            "$GPFPD,2164,374485.800,261.108,0.862,-0.820,91.3,120.7,13.16,-0.006,-0.002,-0.008,2.047,30,31,4B*33",
        );
        assert!(parse_fpd(&f).unwrap_err().to_string().contains("latitude"));
        let f = fields(
            "$GPFPD,2164,374485.800,261.108,0.862,-0.820,31.3,120.7,13.16,-0.006,-0.002,-0.008,2.047,30,31,XYZ*33",
        );
        assert!(parse_fpd(&f).unwrap_err().to_string().contains("status"));
    }
}
