//! `[gnss]`: the receiver's serial port, which of its sentences to use, and how its status codes
//! read.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

use crate::msg::FixQuality;
use crate::validate::{Invalid, check, in_range};

/// Which sentence families feed the fixes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Receiver {
    /// Every sentence the framer finds.
    #[default]
    Auto,
    /// NMEA 0183 only (GGA, RMC, VTG, HDT, GST, GSA).
    Nmea,
    /// NovAtel ASCII logs only (BESTPOSA, INSPVAA, INSPVASA, INSPVAXA).
    Novatel,
    /// `$GPFPD` (and NMEA HDT/GST if present).
    Fpd,
    /// `$GPCHC` (and NMEA HDT/GST if present).
    Chc,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Parity {
    #[default]
    None,
    Even,
    Odd,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GnssConfig {
    /// Serial device of the receiver.
    pub port: String,
    /// Baud rate of the receiver's output port.
    pub baud: u32,
    /// Serial parity (8 data bits and 1 stop bit always).
    pub parity: Parity,
    /// Wait before reopening the port after a read error or unplug.
    pub reconnect_period_ms: u64,
    /// An epoch whose end the decoder has not learned is complete after the line is quiet this long.
    pub epoch_gap_ms: u64,
    /// Longest NMEA-framed line accepted, `$` to checksum (real receivers send 90–183 bytes).
    pub max_line_len: usize,
    /// Longest NovAtel ASCII log accepted (INSPVAXA is ~300 bytes).
    pub max_log_len: usize,
    /// Sentence families to use.
    pub receiver: Receiver,
    /// Count RTK float as a differential solution (the paper's status 2). Default: only RTK fixed does.
    pub rtk_float_is_differential: bool,
    /// GPS − UTC in seconds, to put NovAtel/INS sentences (GPS time) and NMEA (UTC) into one epoch.
    pub gps_utc_offset_s: u32,
    /// `$GPFPD` status (two characters) → fix quality. Unlisted codes read as `no_fix`.
    pub fpd_status: BTreeMap<String, FixQuality>,
    /// `$GPCHC` GNSS status (first status digit) → fix quality. Unlisted digits read as `no_fix`.
    pub chc_status: BTreeMap<String, FixQuality>,
}

impl Default for GnssConfig {
    fn default() -> Self {
        let table = |entries: &[(&str, FixQuality)]| entries.iter().map(|(k, v)| ((*k).to_owned(), *v)).collect();
        GnssConfig {
            port: "/dev/orchard-gnss".into(),
            baud: 115_200,
            parity: Parity::None,
            reconnect_period_ms: 500,
            epoch_gap_ms: 50,
            max_line_len: 256,
            max_log_len: 512,
            receiver: Receiver::Auto,
            rtk_float_is_differential: false,
            gps_utc_offset_s: 18,
            // XW-GI/StarNeto documentation: 03/04 single point, 45/4B RTK fixed, 55/5B RTK float
            fpd_status: table(&[
                ("03", FixQuality::Single),
                ("04", FixQuality::Single),
                ("45", FixQuality::RtkFixed),
                ("4B", FixQuality::RtkFixed),
                ("55", FixQuality::RtkFloat),
                ("5B", FixQuality::RtkFloat),
            ]),
            // CHCNAV CGI: 0 none, 1/6 single, 2/7 DGPS, 3 dead reckoning, 4/8 RTK fixed, 5/9 RTK float
            chc_status: table(&[
                ("0", FixQuality::NoFix),
                ("1", FixQuality::Single),
                ("2", FixQuality::Dgps),
                ("3", FixQuality::DeadReckoning),
                ("4", FixQuality::RtkFixed),
                ("5", FixQuality::RtkFloat),
                ("6", FixQuality::Single),
                ("7", FixQuality::Dgps),
                ("8", FixQuality::RtkFixed),
                ("9", FixQuality::RtkFloat),
            ]),
        }
    }
}

impl GnssConfig {
    pub fn validate(&self, e: &mut Vec<Invalid>) {
        check(e, !self.port.is_empty(), "gnss.port", "\"\"", "a serial device path".into());
        check(
            e,
            (1200..=4_000_000).contains(&self.baud),
            "gnss.baud",
            self.baud,
            "a baud rate in 1200..=4000000".into(),
        );
        in_range(e, "gnss.reconnect_period_ms", self.reconnect_period_ms as f64, 0.0, 60_000.0);
        check(
            e,
            (5..=1000).contains(&self.epoch_gap_ms),
            "gnss.epoch_gap_ms",
            self.epoch_gap_ms,
            "5..=1000 ms (shorter than the receiver's period, longer than a pause within an epoch)".into(),
        );
        check(
            e,
            (90..=4096).contains(&self.max_line_len),
            "gnss.max_line_len",
            self.max_line_len,
            "a length in 90..=4096 bytes (receivers send up to 183)".into(),
        );
        check(
            e,
            (256..=8192).contains(&self.max_log_len),
            "gnss.max_log_len",
            self.max_log_len,
            "a length in 256..=8192 bytes (INSPVAXA is ~300)".into(),
        );
        check(
            e,
            self.gps_utc_offset_s <= 60,
            "gnss.gps_utc_offset_s",
            self.gps_utc_offset_s,
            "0..=60 s (18 since 2017)".into(),
        );
        for code in self.fpd_status.keys() {
            let ok = code.len() == 2 && code.bytes().all(|b| b.is_ascii_digit() || (b'A'..=b'F').contains(&b));
            check(e, ok, "gnss.fpd_status", format!("\"{code}\""), "two upper-case hexadecimal characters".into());
        }
        for code in self.chc_status.keys() {
            let ok = code.len() == 1 && code.bytes().all(|b| b.is_ascii_digit());
            check(e, ok, "gnss.chc_status", format!("\"{code}\""), "one decimal digit".into());
        }
    }
}
