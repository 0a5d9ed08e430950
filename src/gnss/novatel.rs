//! NovAtel OEM ASCII logs (also what Unicore receivers write): the long header `#NAMEA,port,seq,
//! idle,time_status,week,seconds,rx_status,reserved,version;body*crc` and the short header
//! `%NAMEA,week,seconds;body*crc`. BESTPOSA, INSPVAA, INSPVASA and INSPVAXA are decoded; other logs
//! are recognised by name. The CRC is checked by the framer before anything here runs.
#![deny(clippy::indexing_slicing)]

use super::fields::{FieldError, Fields};
use super::framer::novatel_crc32;

/// The header fields we use.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Header {
    /// Log name with its trailing `A`, e.g. `BESTPOSA`.
    pub name: String,
    pub port: Option<String>,
    pub sequence: Option<u32>,
    pub time_status: Option<String>,
    pub gps_week: u32,
    pub gps_seconds: f64,
}

/// Position type (BESTPOS `pos_type`, INSPVAX `pos_type`), by its ASCII name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PosType {
    None,
    Fixed,
    Single,
    PsrDiff,
    Sbas,
    Propagated,
    Float,
    Integer,
    InsSbas,
    InsPsrSp,
    InsPsrDiff,
    InsRtkFloat,
    InsRtkFixed,
    Ppp,
    InsPpp,
    Other,
}

impl PosType {
    pub fn from_name(name: &str) -> PosType {
        match name {
            "NONE" => PosType::None,
            "FIXEDPOS" | "FIXEDHEIGHT" => PosType::Fixed,
            "SINGLE" => PosType::Single,
            "PSRDIFF" => PosType::PsrDiff,
            "WAAS" => PosType::Sbas,
            "PROPAGATED" => PosType::Propagated,
            "L1_FLOAT" | "IONOFREE_FLOAT" | "NARROW_FLOAT" | "FLOATCONV" => PosType::Float,
            "L1_INT" | "WIDE_INT" | "NARROW_INT" | "WIDELANE" | "NARROWLANE" | "RTK_DIRECT_INS" => PosType::Integer,
            "INS_SBAS" => PosType::InsSbas,
            "INS_PSRSP" => PosType::InsPsrSp,
            "INS_PSRDIFF" => PosType::InsPsrDiff,
            "INS_RTKFLOAT" => PosType::InsRtkFloat,
            "INS_RTKFIXED" => PosType::InsRtkFixed,
            "PPP_CONVERGING" | "PPP" | "PPP_BASIC_CONVERGING" | "PPP_BASIC" => PosType::Ppp,
            "INS_PPP_CONVERGING" | "INS_PPP" | "INS_PPP_BASIC_CONVERGING" | "INS_PPP_BASIC" => PosType::InsPpp,
            _ => PosType::Other,
        }
    }
}

/// BESTPOSA body (21 fields).
#[derive(Debug, Clone, PartialEq)]
pub struct BestPos {
    pub solution_status: String,
    pub position_type: String,
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Height above mean sea level.
    pub height_msl_m: f64,
    pub undulation_m: f64,
    pub datum: String,
    pub lat_sigma_m: f64,
    pub lon_sigma_m: f64,
    pub height_sigma_m: f64,
    pub station_id: String,
    pub diff_age_s: f64,
    pub solution_age_s: f64,
    pub satellites_tracked: u32,
    pub satellites_used: u32,
}

/// INSPVAA / INSPVASA body (12 fields).
#[derive(Debug, Clone, PartialEq)]
pub struct InsPva {
    pub gps_week: u32,
    pub gps_seconds: f64,
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Ellipsoidal height.
    pub height_m: f64,
    pub north_mps: f64,
    pub east_mps: f64,
    pub up_mps: f64,
    pub roll_deg: f64,
    pub pitch_deg: f64,
    /// Clockwise from true north.
    pub azimuth_deg: f64,
    pub ins_status: String,
}

/// INSPVAXA body (23 fields).
#[derive(Debug, Clone, PartialEq)]
pub struct InsPvaX {
    pub ins_status: String,
    pub position_type: String,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub height_msl_m: f64,
    pub undulation_m: f64,
    pub north_mps: f64,
    pub east_mps: f64,
    pub up_mps: f64,
    pub roll_deg: f64,
    pub pitch_deg: f64,
    pub azimuth_deg: f64,
    pub lat_sigma_m: f64,
    pub lon_sigma_m: f64,
    pub height_sigma_m: f64,
    pub north_sigma_mps: f64,
    pub east_sigma_mps: f64,
    pub up_sigma_mps: f64,
    pub roll_sigma_deg: f64,
    pub pitch_sigma_deg: f64,
    pub azimuth_sigma_deg: f64,
    pub extended_status: u32,
    pub since_update_s: f64,
}

/// A decoded NovAtel log.
#[derive(Debug, Clone, PartialEq)]
pub enum NovatelLog {
    BestPos(Header, BestPos),
    InsPva(Header, InsPva),
    InsPvaX(Header, InsPvaX),
    /// A well-formed log we do not decode (TIMEA, RANGEA, …).
    Other(Header),
}

/// Splits `#NAME,...;body*crc` into header text and body text.
fn split(text: &str) -> Option<(char, &str, &str)> {
    let mut chars = text.chars();
    let sync = chars.next()?;
    let inner = text.get(1..)?;
    let star = inner.rfind('*')?;
    let (header, body) = inner.get(..star)?.split_once(';')?;
    Some((sync, header, body))
}

fn word(f: &Fields<'_>, index: usize, name: &'static str) -> Result<String, FieldError> {
    let s = f.raw(index).trim();
    if !s.is_empty() && s.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_') {
        Ok(s.to_owned())
    } else {
        Err(FieldError::Value {
            sentence: f.sentence.to_owned(),
            index,
            name,
            value: s.chars().take(40).collect(),
            expected: "an enumeration name",
        })
    }
}

fn count_err(sentence: &str, what: &str) -> FieldError {
    FieldError::Count { sentence: sentence.to_owned(), found: 0, expected: what.to_owned() }
}

/// Parses a CRC-verified NovAtel ASCII log (long or short header). Field numbers in errors count
/// from 1 within the header (for header errors) or the body.
pub fn parse(text: &str) -> Result<NovatelLog, FieldError> {
    let (sync, header_text, body_text) =
        split(text).ok_or_else(|| count_err("NovAtel log", "a header ending in `;`"))?;
    let name = header_text.split(',').next().unwrap_or("").to_owned();
    let h = Fields::new(&name, header_text.get(name.len()..).and_then(|s| s.strip_prefix(',')).unwrap_or(""));
    let header = if sync == '%' {
        h.expect_count(2, 2)?;
        Header {
            name: name.clone(),
            port: None,
            sequence: None,
            time_status: None,
            gps_week: h.u32(1, "week")?,
            gps_seconds: h.f64(2, "seconds")?,
        }
    } else {
        h.expect_count(9, 9)?;
        Header {
            name: name.clone(),
            port: Some(h.raw(1).to_owned()),
            sequence: h.opt_u32(2, "sequence")?,
            time_status: Some(h.raw(4).to_owned()),
            gps_week: h.u32(5, "week")?,
            gps_seconds: h.f64(6, "seconds")?,
        }
    };
    let f = Fields::new(&name, body_text);
    match name.as_str() {
        "BESTPOSA" => {
            f.expect_count(21, 21)?;
            let (lat_deg, lon_deg) = f.lat_lon_deg(3)?;
            Ok(NovatelLog::BestPos(
                header,
                BestPos {
                    solution_status: word(&f, 1, "solution status")?,
                    position_type: word(&f, 2, "position type")?,
                    lat_deg,
                    lon_deg,
                    height_msl_m: f.f64(5, "height")?,
                    undulation_m: f.f64(6, "undulation")?,
                    datum: word(&f, 7, "datum")?,
                    lat_sigma_m: f.f64(8, "latitude sigma")?,
                    lon_sigma_m: f.f64(9, "longitude sigma")?,
                    height_sigma_m: f.f64(10, "height sigma")?,
                    station_id: f.raw(11).trim_matches('"').to_owned(),
                    diff_age_s: f.f64(12, "differential age")?,
                    solution_age_s: f.f64(13, "solution age")?,
                    satellites_tracked: f.u32(14, "satellites tracked")?,
                    satellites_used: f.u32(15, "satellites used")?,
                },
            ))
        }
        "INSPVAA" | "INSPVASA" => {
            f.expect_count(12, 12)?;
            let (lat_deg, lon_deg) = f.lat_lon_deg(3)?;
            Ok(NovatelLog::InsPva(
                header,
                InsPva {
                    gps_week: f.u32(1, "week")?,
                    gps_seconds: f.f64(2, "seconds")?,
                    lat_deg,
                    lon_deg,
                    height_m: f.f64(5, "height")?,
                    north_mps: f.f64(6, "north velocity")?,
                    east_mps: f.f64(7, "east velocity")?,
                    up_mps: f.f64(8, "up velocity")?,
                    roll_deg: f.f64(9, "roll")?,
                    pitch_deg: f.f64(10, "pitch")?,
                    azimuth_deg: f.f64(11, "azimuth")?,
                    ins_status: word(&f, 12, "INS status")?,
                },
            ))
        }
        "INSPVAXA" => {
            f.expect_count(23, 23)?;
            let (lat_deg, lon_deg) = f.lat_lon_deg(3)?;
            Ok(NovatelLog::InsPvaX(
                header,
                InsPvaX {
                    ins_status: word(&f, 1, "INS status")?,
                    position_type: word(&f, 2, "position type")?,
                    lat_deg,
                    lon_deg,
                    height_msl_m: f.f64(5, "height")?,
                    undulation_m: f.f64(6, "undulation")?,
                    north_mps: f.f64(7, "north velocity")?,
                    east_mps: f.f64(8, "east velocity")?,
                    up_mps: f.f64(9, "up velocity")?,
                    roll_deg: f.f64(10, "roll")?,
                    pitch_deg: f.f64(11, "pitch")?,
                    azimuth_deg: f.f64(12, "azimuth")?,
                    lat_sigma_m: f.f64(13, "latitude sigma")?,
                    lon_sigma_m: f.f64(14, "longitude sigma")?,
                    height_sigma_m: f.f64(15, "height sigma")?,
                    north_sigma_mps: f.f64(16, "north velocity sigma")?,
                    east_sigma_mps: f.f64(17, "east velocity sigma")?,
                    up_sigma_mps: f.f64(18, "up velocity sigma")?,
                    roll_sigma_deg: f.f64(19, "roll sigma")?,
                    pitch_sigma_deg: f.f64(20, "pitch sigma")?,
                    azimuth_sigma_deg: f.f64(21, "azimuth sigma")?,
                    extended_status: f.hex_u32(22, "extended status")?,
                    since_update_s: f.f64(23, "time since update")?,
                },
            ))
        }
        _ => Ok(NovatelLog::Other(header)),
    }
}

/// `#` + header + `;` + body + `*crc` + CRLF.
fn finish_log(sync: char, header: &str, body: &str) -> String {
    let inner = format!("{header};{body}");
    format!("{sync}{inner}*{:08x}\r\n", novatel_crc32(inner.as_bytes()))
}

fn long_header(name: &str, h: &Header) -> String {
    format!(
        "{name},{},{},0.0,{},{},{:.3},02000000,0000,17000",
        h.port.as_deref().unwrap_or("COM1"),
        h.sequence.unwrap_or(0),
        h.time_status.as_deref().unwrap_or("FINESTEERING"),
        h.gps_week,
        h.gps_seconds
    )
}

impl BestPos {
    /// `#BESTPOSA,…` as a receiver writes it (11 decimals of degree, as NovAtel does).
    pub fn encode(&self, header: &Header) -> String {
        let body = format!(
            "{},{},{:.11},{:.11},{:.4},{:.4},{},{:.4},{:.4},{:.4},\"{}\",{:.3},{:.3},{},{},{},{},0,00,00,03",
            self.solution_status,
            self.position_type,
            self.lat_deg,
            self.lon_deg,
            self.height_msl_m,
            self.undulation_m,
            self.datum,
            self.lat_sigma_m,
            self.lon_sigma_m,
            self.height_sigma_m,
            self.station_id,
            self.diff_age_s,
            self.solution_age_s,
            self.satellites_tracked,
            self.satellites_used,
            self.satellites_used,
            self.satellites_used,
        );
        finish_log('#', &long_header("BESTPOSA", header), &body)
    }
}

impl InsPvaX {
    pub fn encode(&self, header: &Header) -> String {
        let body = format!(
            "{},{},{:.11},{:.11},{:.4},{:.4},{:.4},{:.4},{:.4},{:.9},{:.9},{:.9},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:08x},{}",
            self.ins_status,
            self.position_type,
            self.lat_deg,
            self.lon_deg,
            self.height_msl_m,
            self.undulation_m,
            self.north_mps,
            self.east_mps,
            self.up_mps,
            self.roll_deg,
            self.pitch_deg,
            self.azimuth_deg,
            self.lat_sigma_m,
            self.lon_sigma_m,
            self.height_sigma_m,
            self.north_sigma_mps,
            self.east_sigma_mps,
            self.up_sigma_mps,
            self.roll_sigma_deg,
            self.pitch_sigma_deg,
            self.azimuth_sigma_deg,
            self.extended_status,
            self.since_update_s,
        );
        finish_log('#', &long_header("INSPVAXA", header), &body)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn strip(s: &str) -> &str {
        s.trim_end()
    }

    #[test]
    fn bestpos_reads_the_rtk_fixed_vector() {
        let t = "#BESTPOSA,COM1,0,78.5,FINESTEERING,1419,336208.000,02000040,6145,2724;SOL_COMPUTED,NARROW_INT,51.11635910984,-114.03833105168,1063.8416,-16.2712,WGS84,0.0135,0.0084,0.0172,\"AAAA\",1.000,0.000,8,8,8,8,0,01,0,03*072421c0";
        let NovatelLog::BestPos(h, b) = parse(t).unwrap() else { panic!() };
        assert_eq!((h.gps_week, h.gps_seconds, h.port.as_deref()), (1419, 336_208.0, Some("COM1")));
        assert_eq!(
            (b.position_type.as_str(), b.lat_deg, b.lon_deg),
            ("NARROW_INT", 51.116_359_109_84, -114.038_331_051_68)
        );
        assert_eq!((b.lat_sigma_m, b.lon_sigma_m, b.station_id.as_str()), (0.0135, 0.0084, "AAAA"));
        assert_eq!(PosType::from_name(&b.position_type), PosType::Integer);
    }

    #[test]
    fn short_header_inspvas_and_inspvax_read_their_fields() {
        let t = "%INSPVASA,2083,374524.200;2083,374524.200000000,31.51668826020,120.38636567293,13.9998,13.1095,-12.9404,-0.0070,2.093819658,2.854168081,316.626703726,INS_SOLUTION_GOOD*8fc5adb1";
        let NovatelLog::InsPva(h, p) = parse(t).unwrap() else { panic!() };
        assert_eq!((h.gps_week, h.port), (2083, None));
        assert_eq!(
            (p.azimuth_deg, p.north_mps, p.ins_status.as_str()),
            (316.626_703_726, 13.1095, "INS_SOLUTION_GOOD")
        );
        let t = "#INSPVAXA,COM3,0,54.0,FINESTEERING,2060,199947.720,02008000,471d,14970;INS_SOLUTION_GOOD,INS_RTKFIXED,30.48279810362,114.16884102924,32.9221,-15.0000,-0.0016,-0.0011,0.0004,0.744013246,3.969861907,109.516743370,0.0226,0.0219,0.0277,0.0015,0.0015,0.0014,0.0277,0.0270,0.1252,0f0000d7,0*49c32c60";
        let NovatelLog::InsPvaX(_, x) = parse(t).unwrap() else { panic!() };
        assert_eq!(
            (x.position_type.as_str(), x.azimuth_deg, x.extended_status),
            ("INS_RTKFIXED", 109.516_743_37, 0x0f00_00d7)
        );
    }

    #[test]
    fn unknown_logs_are_recognised_by_name_and_bad_bodies_are_typed_errors() {
        let t = "#TIMEA,COM1,0,86.5,FINESTEERING,1957,339804.000,00000800,9924,6938;VALID,1.0e-09,0.0,-18.0,2017,7,12,22,23,6000,VALID*ffffffff";
        assert!(matches!(parse(t).unwrap(), NovatelLog::Other(h) if h.name == "TIMEA"));
        let t =
            "#BESTPOSA,COM1,0,78.5,FINESTEERING,1419,336208.000,02000040,6145,2724;SOL_COMPUTED,NARROW_INT*00000000";
        assert!(matches!(parse(t), Err(FieldError::Count { found: 2, .. })));
        assert!(parse("#BESTPOSA,no semicolon*00000000").is_err());
        let t = "#INSPVAXA,COM3,0,54.0,FINESTEERING,2060,199947.720,02008000,471d,14970;INS_SOLUTION_GOOD,INS_RTKFIXED,95.4,114.1,32.9,-15.0,-0.0016,-0.0011,0.0004,0.74,3.96,109.51,0.0226,0.0219,0.0277,0.0015,0.0015,0.0014,0.0277,0.0270,0.1252,0f0000d7,0*49c32c60";
        assert!(parse(t).unwrap_err().to_string().contains("latitude"));
    }

    #[test]
    fn encoded_logs_carry_a_valid_crc() {
        let h = Header { name: "BESTPOSA".into(), gps_week: 2345, gps_seconds: 123_456.5, ..Header::default() };
        let b = BestPos {
            solution_status: "SOL_COMPUTED".into(),
            position_type: "NARROW_INT".into(),
            lat_deg: 40.1,
            lon_deg: 116.4,
            height_msl_m: 40.0,
            undulation_m: -9.0,
            datum: "WGS84".into(),
            lat_sigma_m: 0.01,
            lon_sigma_m: 0.012,
            height_sigma_m: 0.02,
            station_id: "0".into(),
            diff_age_s: 1.0,
            solution_age_s: 0.0,
            satellites_tracked: 30,
            satellites_used: 25,
        };
        let s = b.encode(&h);
        let t = strip(&s);
        let star = t.rfind('*').unwrap();
        assert_eq!(u32::from_str_radix(&t[star + 1..], 16).unwrap(), novatel_crc32(&t.as_bytes()[1..star]));
        let NovatelLog::BestPos(h2, b2) = parse(t).unwrap() else { panic!() };
        assert_eq!((h2.gps_week, h2.gps_seconds), (2345, 123_456.5));
        assert_eq!(b2, b);
    }
}
