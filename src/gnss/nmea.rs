//! NMEA 0183 sentences: GGA, RMC, VTG, HDT, GST and GSA from any talker (GP, GN, GB, BD, GL, GA, GQ,
//! …), parsed from a checksum-verified line, and encoded again for the receiver twin.
//!
//! Empty fields are `None` ("no data" in NMEA), never zero. Latitude/longitude `ddmm.mmmm` are read
//! as degrees and minutes separately. The encoders write what real RTK receivers write: 7 decimals of
//! minutes (0.2 mm), which is more than NMEA's 82-byte limit allows but is what such receivers send.
#![deny(clippy::indexing_slicing)]

use super::fields::{FieldError, Fields};
use super::framer::nmea_checksum;

/// The two address parts of `$GNGGA`: talker `GN`, type `GGA`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Address {
    pub talker: String,
    pub kind: String,
}

/// Splits `$GNGGA,...*hh` into the address and the body between it and `*`.
pub fn split_sentence(text: &str) -> Option<(Address, &str)> {
    let inner = text.strip_prefix('$')?;
    let star = inner.rfind('*')?;
    let inner = inner.get(..star)?;
    let (address, body) = inner.split_once(',').unwrap_or((inner, ""));
    if address.len() < 3 || !address.bytes().all(|b| b.is_ascii_alphanumeric()) {
        return None;
    }
    // proprietary sentences ($P…) have a one-letter "talker"
    let split = if address.starts_with('P') { 1 } else { address.len().saturating_sub(3) };
    let (talker, kind) = address.split_at_checked(split)?;
    Some((Address { talker: talker.to_owned(), kind: kind.to_owned() }, body))
}

/// GGA: position fix.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Gga {
    pub time_of_day_ms: Option<u32>,
    pub lat_deg: Option<f64>,
    pub lon_deg: Option<f64>,
    /// 0 invalid, 1 GPS, 2 DGPS, 3 PPS, 4 RTK fixed, 5 RTK float, 6 dead reckoning, 7 manual,
    /// 8 simulator, 9 SBAS (some receivers).
    pub quality: u8,
    pub satellites: Option<u32>,
    pub hdop: Option<f64>,
    /// Altitude above mean sea level.
    pub altitude_msl_m: Option<f64>,
    /// Geoid separation: ellipsoidal height = altitude_msl_m + geoid_separation_m.
    pub geoid_separation_m: Option<f64>,
    pub dgps_age_s: Option<f64>,
    pub station_id: Option<u32>,
}

/// RMC: recommended minimum.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Rmc {
    pub time_of_day_ms: Option<u32>,
    /// Status `A` (valid) rather than `V`.
    pub valid: bool,
    pub lat_deg: Option<f64>,
    pub lon_deg: Option<f64>,
    pub speed_knots: Option<f64>,
    pub course_true_deg: Option<f64>,
    /// (day, month, two-digit year).
    pub date: Option<(u8, u8, u8)>,
    /// FAA mode (NMEA ≥ 2.3): A, D, E, F (RTK float), M, N, P, R (RTK integer), S.
    pub mode: Option<char>,
}

/// VTG: course and speed over ground.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Vtg {
    pub course_true_deg: Option<f64>,
    pub course_magnetic_deg: Option<f64>,
    pub speed_knots: Option<f64>,
    pub speed_kmh: Option<f64>,
    pub mode: Option<char>,
}

/// HDT: true heading (empty when the receiver has no heading solution).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Hdt {
    pub heading_true_deg: Option<f64>,
}

/// GST: pseudorange error statistics (standard deviations in metres).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Gst {
    pub time_of_day_ms: Option<u32>,
    pub rms: Option<f64>,
    pub semi_major_m: Option<f64>,
    pub semi_minor_m: Option<f64>,
    pub orientation_deg: Option<f64>,
    pub lat_sigma_m: Option<f64>,
    pub lon_sigma_m: Option<f64>,
    pub alt_sigma_m: Option<f64>,
}

/// GSA: DOP and active satellites.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Gsa {
    /// `M` manual or `A` automatic 2D/3D selection.
    pub selection: Option<char>,
    /// 1 no fix, 2 2D, 3 3D.
    pub fix_type: Option<u32>,
    pub satellites: Vec<u32>,
    pub pdop: Option<f64>,
    pub hdop: Option<f64>,
    pub vdop: Option<f64>,
    /// NMEA 4.1: 1 GPS, 2 GLONASS, 3 Galileo, 4 BeiDou.
    pub system_id: Option<u32>,
}

const FAA_MODES: &str = "ADEFMNPRSCU";

pub(crate) fn parse_gga(f: &Fields<'_>) -> Result<Gga, FieldError> {
    f.expect_count(14, 15)?;
    let quality = f.opt_u32(6, "quality")?.unwrap_or(0);
    Ok(Gga {
        time_of_day_ms: f.opt_time_of_day_ms(1, "time")?,
        lat_deg: f.opt_nmea_angle(2, "latitude", 2, 'N', 'S')?,
        lon_deg: f.opt_nmea_angle(4, "longitude", 3, 'E', 'W')?,
        quality: u8::try_from(quality).unwrap_or(u8::MAX),
        satellites: f.opt_u32(7, "satellites")?,
        hdop: f.opt_f64(8, "HDOP")?,
        altitude_msl_m: f.opt_f64(9, "altitude")?,
        geoid_separation_m: f.opt_f64(11, "geoid separation")?,
        dgps_age_s: f.opt_f64(13, "DGPS age")?,
        station_id: f.opt_u32(14, "station id")?,
    })
}

fn parse_date(f: &Fields<'_>, index: usize) -> Result<Option<(u8, u8, u8)>, FieldError> {
    let s = f.raw(index).trim();
    if s.is_empty() {
        return Ok(None);
    }
    let bad = || FieldError::Value {
        sentence: f.sentence.to_owned(),
        index,
        name: "date",
        value: s.chars().take(40).collect(),
        expected: "a date ddmmyy",
    };
    if s.len() != 6 || !s.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad());
    }
    let part = |r: std::ops::Range<usize>| s.get(r).and_then(|p| p.parse::<u8>().ok()).ok_or_else(bad);
    let (d, m, y) = (part(0..2)?, part(2..4)?, part(4..6)?);
    if !(1..=31).contains(&d) || !(1..=12).contains(&m) {
        return Err(bad());
    }
    Ok(Some((d, m, y)))
}

pub(crate) fn parse_rmc(f: &Fields<'_>) -> Result<Rmc, FieldError> {
    f.expect_count(11, 13)?;
    Ok(Rmc {
        time_of_day_ms: f.opt_time_of_day_ms(1, "time")?,
        valid: f.opt_char(2, "status", "AV")? == Some('A'),
        lat_deg: f.opt_nmea_angle(3, "latitude", 2, 'N', 'S')?,
        lon_deg: f.opt_nmea_angle(5, "longitude", 3, 'E', 'W')?,
        speed_knots: f.opt_f64(7, "speed")?,
        course_true_deg: f.opt_f64(8, "course")?,
        date: parse_date(f, 9)?,
        mode: f.opt_char(12, "mode", FAA_MODES)?,
    })
}

pub(crate) fn parse_vtg(f: &Fields<'_>) -> Result<Vtg, FieldError> {
    // NMEA 2.3+: cog,T,cogm,M,sog,N,kmh,K[,mode]; the old form has no unit letters
    if f.len() >= 8 {
        f.expect_count(8, 9)?;
        Ok(Vtg {
            course_true_deg: f.opt_f64(1, "course true")?,
            course_magnetic_deg: f.opt_f64(3, "course magnetic")?,
            speed_knots: f.opt_f64(5, "speed knots")?,
            speed_kmh: f.opt_f64(7, "speed km/h")?,
            mode: f.opt_char(9, "mode", FAA_MODES)?,
        })
    } else {
        f.expect_count(4, 4)?;
        Ok(Vtg {
            course_true_deg: f.opt_f64(1, "course true")?,
            course_magnetic_deg: f.opt_f64(2, "course magnetic")?,
            speed_knots: f.opt_f64(3, "speed knots")?,
            speed_kmh: f.opt_f64(4, "speed km/h")?,
            mode: None,
        })
    }
}

pub(crate) fn parse_hdt(f: &Fields<'_>) -> Result<Hdt, FieldError> {
    f.expect_count(1, 2)?;
    let heading = f.opt_f64(1, "heading")?;
    if let Some(h) = heading
        && !(0.0..=360.0).contains(&h)
    {
        return Err(FieldError::Value {
            sentence: f.sentence.to_owned(),
            index: 1,
            name: "heading",
            value: f.raw(1).to_owned(),
            expected: "degrees in [0, 360]",
        });
    }
    Ok(Hdt { heading_true_deg: heading })
}

pub(crate) fn parse_gst(f: &Fields<'_>) -> Result<Gst, FieldError> {
    f.expect_count(8, 8)?;
    Ok(Gst {
        time_of_day_ms: f.opt_time_of_day_ms(1, "time")?,
        rms: f.opt_f64(2, "rms")?,
        semi_major_m: f.opt_f64(3, "semi-major sigma")?,
        semi_minor_m: f.opt_f64(4, "semi-minor sigma")?,
        orientation_deg: f.opt_f64(5, "orientation")?,
        lat_sigma_m: f.opt_f64(6, "latitude sigma")?,
        lon_sigma_m: f.opt_f64(7, "longitude sigma")?,
        alt_sigma_m: f.opt_f64(8, "altitude sigma")?,
    })
}

pub(crate) fn parse_gsa(f: &Fields<'_>) -> Result<Gsa, FieldError> {
    f.expect_count(17, 18)?;
    let mut satellites = Vec::new();
    for i in 3..=14 {
        if let Some(prn) = f.opt_u32(i, "satellite")? {
            satellites.push(prn);
        }
    }
    Ok(Gsa {
        selection: f.opt_char(1, "selection", "MA")?,
        fix_type: f.opt_u32(2, "fix type")?,
        satellites,
        pdop: f.opt_f64(15, "PDOP")?,
        hdop: f.opt_f64(16, "HDOP")?,
        vdop: f.opt_f64(17, "VDOP")?,
        system_id: f.opt_u32(18, "system id")?,
    })
}

/// `$` + body + `*hh` + CRLF.
pub fn finish_sentence(body: &str) -> String {
    format!("${body}*{:02X}\r\n", nmea_checksum(body.as_bytes()))
}

fn opt<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map(|v| v.to_string()).unwrap_or_default()
}

fn opt_fixed(v: Option<f64>, decimals: usize) -> String {
    v.map(|v| format!("{v:.decimals$}")).unwrap_or_default()
}

fn hhmmss(ms: Option<u32>) -> String {
    ms.map(|ms| {
        let s = ms / 1000;
        format!("{:02}{:02}{:02}.{:02}", s / 3600, s / 60 % 60, s % 60, ms % 1000 / 10)
    })
    .unwrap_or_default()
}

/// Degrees → `ddmm.mmmmmmm,H` with `degree_digits` digits of degrees.
fn ddmm(v: Option<f64>, degree_digits: usize, positive: char, negative: char) -> String {
    let Some(v) = v else { return ",".into() };
    let hemisphere = if v < 0.0 { negative } else { positive };
    let a = v.abs();
    let mut deg = a.floor();
    let mut min = (a - deg) * 60.0;
    // 59.99999999 rounded to 7 decimals would print 60.0000000
    if (min * 1e7).round() >= 60.0 * 1e7 {
        deg += 1.0;
        min = 0.0;
    }
    format!("{:0dw$}{:010.7},{hemisphere}", deg as u32, min, dw = degree_digits)
}

impl Gga {
    /// The sentence with talker `talker` (e.g. "GN"), CRLF-terminated. Times are written to 10 ms.
    pub fn encode(&self, talker: &str) -> String {
        finish_sentence(&format!(
            "{talker}GGA,{},{},{},{},{},{},{},M,{},M,{},{}",
            hhmmss(self.time_of_day_ms),
            ddmm(self.lat_deg, 2, 'N', 'S'),
            ddmm(self.lon_deg, 3, 'E', 'W'),
            self.quality,
            self.satellites.map(|n| format!("{n:02}")).unwrap_or_default(),
            opt_fixed(self.hdop, 2),
            opt_fixed(self.altitude_msl_m, 4),
            opt_fixed(self.geoid_separation_m, 4),
            opt_fixed(self.dgps_age_s, 1),
            self.station_id.map(|n| format!("{n:04}")).unwrap_or_default(),
        ))
    }
}

impl Rmc {
    pub fn encode(&self, talker: &str) -> String {
        finish_sentence(&format!(
            "{talker}RMC,{},{},{},{},{},{},{},,,{}",
            hhmmss(self.time_of_day_ms),
            if self.valid { 'A' } else { 'V' },
            ddmm(self.lat_deg, 2, 'N', 'S'),
            ddmm(self.lon_deg, 3, 'E', 'W'),
            opt_fixed(self.speed_knots, 3),
            opt_fixed(self.course_true_deg, 2),
            self.date.map(|(d, m, y)| format!("{d:02}{m:02}{y:02}")).unwrap_or_default(),
            opt(self.mode),
        ))
    }
}

impl Vtg {
    pub fn encode(&self, talker: &str) -> String {
        finish_sentence(&format!(
            "{talker}VTG,{},T,{},M,{},N,{},K,{}",
            opt_fixed(self.course_true_deg, 2),
            opt_fixed(self.course_magnetic_deg, 2),
            opt_fixed(self.speed_knots, 3),
            opt_fixed(self.speed_kmh, 3),
            opt(self.mode),
        ))
    }
}

impl Hdt {
    pub fn encode(&self, talker: &str) -> String {
        finish_sentence(&format!("{talker}HDT,{},T", opt_fixed(self.heading_true_deg, 3)))
    }
}

impl Gst {
    pub fn encode(&self, talker: &str) -> String {
        finish_sentence(&format!(
            "{talker}GST,{},{},{},{},{},{},{},{}",
            hhmmss(self.time_of_day_ms),
            opt_fixed(self.rms, 3),
            opt_fixed(self.semi_major_m, 4),
            opt_fixed(self.semi_minor_m, 4),
            opt_fixed(self.orientation_deg, 1),
            opt_fixed(self.lat_sigma_m, 4),
            opt_fixed(self.lon_sigma_m, 4),
            opt_fixed(self.alt_sigma_m, 4),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fields(text: &str) -> (Address, Fields<'_>) {
        let (a, body) = split_sentence(text).unwrap();
        (a, Fields::new("test", body))
    }

    #[test]
    fn the_address_splits_into_talker_and_type_for_every_talker() {
        for (text, talker, kind) in [
            ("$GNGGA,1*00", "GN", "GGA"),
            ("$BDGSA,1*00", "BD", "GSA"),
            ("$GBGSV*00", "GB", "GSV"),
            ("$GQRMC,*00", "GQ", "RMC"),
            ("$PASHR,1*00", "P", "ASHR"),
            ("$GPFPD,1*00", "GP", "FPD"),
        ] {
            let (a, _) = split_sentence(text).unwrap();
            assert_eq!((a.talker.as_str(), a.kind.as_str()), (talker, kind), "{text}");
        }
        assert!(split_sentence("$G*00").is_none());
        assert!(split_sentence("$GP GGA,1*00").is_none());
        assert!(split_sentence("GPGGA,1*00").is_none());
    }

    #[test]
    fn gga_reads_a_real_rtk_fixed_sentence() {
        let (_, f) = fields("$GNGGA,092542.00,4846.4008666,N,00854.7249096,E,4,12,0.47,419.166,M,47.535,M,0.0,0000*66");
        let g = parse_gga(&f).unwrap();
        assert_eq!(g.time_of_day_ms, Some(33_942_000));
        assert!((g.lat_deg.unwrap() - 48.773_347_776_666_67).abs() < 1e-12);
        assert!((g.lon_deg.unwrap() - 8.912_081_826_666_667).abs() < 1e-12);
        assert_eq!((g.quality, g.satellites, g.hdop), (4, Some(12), Some(0.47)));
        assert_eq!((g.altitude_msl_m, g.geoid_separation_m), (Some(419.166), Some(47.535)));
        assert_eq!((g.dgps_age_s, g.station_id), (Some(0.0), Some(0)));
    }

    #[test]
    fn empty_fields_are_none_and_southern_western_hemispheres_are_negative() {
        let (_, f) = fields("$GPGGA,,,,,,0,,,,,,,,*66");
        let g = parse_gga(&f).unwrap();
        assert_eq!(g, Gga::default());
        let (_, f) = fields("$GPGGA,222306.75,2926.6326,S,09836.8840,W,1,08,1.2,255.75,M,-26.00,M,,*57");
        let g = parse_gga(&f).unwrap();
        assert!(g.lat_deg.unwrap() < 0.0 && g.lon_deg.unwrap() < -98.0);
    }

    #[test]
    fn bad_fields_are_typed_errors() {
        let (_, f) = fields("$GPGGA,222306.75,2926.6326,X,09836.8840,W,1,08,1.2,255.75,M,-26.00,M,,*57");
        assert!(parse_gga(&f).unwrap_err().to_string().contains("field 3 (latitude)"));
        let (_, f) = fields("$GPGGA,222306.75*57");
        assert!(matches!(parse_gga(&f), Err(FieldError::Count { found: 1, .. })));
        let (_, f) = fields("$GPHDT,400.0,T*00");
        assert!(parse_hdt(&f).is_err());
        let (_, f) = fields("$GNRMC,092542.00,A,4846.4,N,00854.7,E,0.011,,320420,,,R,V*01");
        assert!(parse_rmc(&f).unwrap_err().to_string().contains("date"));
    }

    #[test]
    fn rmc_vtg_hdt_gst_gsa_read_their_fields() {
        let (_, f) = fields("$GNRMC,092542.00,A,4846.4008666,N,00854.7249096,E,0.011,,200420,,,R,V*01");
        let r = parse_rmc(&f).unwrap();
        assert!(r.valid && r.mode == Some('R') && r.date == Some((20, 4, 20)) && r.course_true_deg.is_none());
        let (_, f) = fields("$GPVTG,054.7,T,034.4,M,005.5,N,010.2,K,A*00");
        let v = parse_vtg(&f).unwrap();
        assert_eq!((v.course_true_deg, v.speed_kmh, v.mode), (Some(54.7), Some(10.2), Some('A')));
        let (_, f) = fields("$GPVTG,054.7,034.4,005.5,010.2*00");
        assert_eq!(parse_vtg(&f).unwrap().speed_knots, Some(5.5));
        let (_, f) = fields("$GPHDT,,T*1B");
        assert_eq!(parse_hdt(&f).unwrap().heading_true_deg, None);
        let (_, f) = fields("$GPGST,172814.0,0.006,0.023,0.020,273.6,0.023,0.020,0.031*6A");
        let g = parse_gst(&f).unwrap();
        assert_eq!((g.lat_sigma_m, g.lon_sigma_m, g.alt_sigma_m), (Some(0.023), Some(0.020), Some(0.031)));
        let (_, f) = fields("$GNGSA,A,3,80,71,73,79,69,,,,,,,,1.83,1.09,1.47,2*00");
        let g = parse_gsa(&f).unwrap();
        assert_eq!((g.fix_type, g.satellites.len(), g.system_id), (Some(3), 5, Some(2)));
    }

    #[test]
    fn minutes_that_round_to_sixty_carry_into_the_degrees() {
        assert_eq!(ddmm(Some(48.999_999_999_9), 2, 'N', 'S'), "4900.0000000,N");
        assert_eq!(ddmm(Some(-8.5), 3, 'E', 'W'), "00830.0000000,W");
        assert_eq!(ddmm(None, 2, 'N', 'S'), ",");
    }

    #[test]
    fn encoded_sentences_carry_a_valid_checksum_and_crlf() {
        let g = Gga {
            time_of_day_ms: Some(33_942_000),
            lat_deg: Some(48.77),
            lon_deg: Some(8.91),
            quality: 4,
            ..Gga::default()
        };
        let s = g.encode("GN");
        assert!(s.starts_with("$GNGGA,092542.00,4846.2000000,N,00854.6000000,E,4,"), "{s}");
        assert!(s.ends_with("\r\n"));
        let body = &s[1..s.len() - 5];
        assert_eq!(&s[s.len() - 4..s.len() - 2], format!("{:02X}", nmea_checksum(body.as_bytes())));
    }
}
