//! One [`GnssFix`] per receiver epoch, merged from the sentences that share its time (GGA + HDT + GST +
//! VTG, or a BESTPOSA beside its GGA, or one `$GPFPD`).
//!
//! Epochs are keyed by UTC time of day in milliseconds; GPS-timed logs (NovAtel, `$GPFPD`, `$GPCHC`)
//! are moved to UTC with the configured GPS − UTC offset so that a NovAtel receiver's BESTPOSA and
//! GPGGA of one epoch merge. Untimed sentences (VTG, HDT, GSA) join the epoch in progress.
//!
//! When is an epoch complete? A receiver sends its sentences in a fixed order, so the assembler
//! learns which kind ends an epoch (the last one before the time changed) and emits the next epochs
//! as soon as that kind arrives, without waiting a whole period for the next epoch to begin. Until
//! it has learned, or when the order changes, the time change flushes the epoch; the serial reader
//! also flushes on a quiet line.
//!
//! When several sentences give a position, the most complete solution wins: an INS solution
//! (INSPVAX/INSPVA/`$GPFPD`/`$GPCHC`) over BESTPOS over GGA over RMC.
//!
//! The paper's switch (§2.1.2) uses the status of ROS `NavSatStatus`: 2 (`STATUS_GBAS_FIX`) means a
//! ground-based differential solution good enough to steer by. Here that is RTK fixed, and RTK float
//! only if configured. Code-differential DGPS (≈ 0.5 m) and SBAS read 1: too coarse for 3.5 m rows.

use serde::Serialize;
use std::collections::BTreeMap;

use super::config::{GnssConfig, Receiver};
use super::fpd::{Chc, Fpd};
use super::nmea::Gga;
use super::novatel::{NovatelLog, PosType};
use super::sentence::{Message, Sentence};
use crate::geo::GeoPoint;
use crate::msg::{FixQuality, GnssFix, STATUS_NO_FIX};
use crate::time::Stamp;

/// The fix quality a GGA quality indicator means.
pub fn quality_from_gga(q: u8) -> FixQuality {
    match q {
        1 | 3 => FixQuality::Single,
        2 => FixQuality::Dgps,
        4 => FixQuality::RtkFixed,
        5 => FixQuality::RtkFloat,
        6 => FixQuality::DeadReckoning,
        7 => FixQuality::Manual,
        8 => FixQuality::Simulator,
        9 => FixQuality::Sbas,
        _ => FixQuality::NoFix,
    }
}

/// The GGA indicator a receiver writes for this quality (for the twin).
pub fn gga_indicator(quality: FixQuality) -> u8 {
    match quality {
        FixQuality::NoFix => 0,
        FixQuality::Single | FixQuality::Ppp => 1,
        FixQuality::Dgps => 2,
        FixQuality::RtkFixed => 4,
        FixQuality::RtkFloat => 5,
        FixQuality::DeadReckoning => 6,
        FixQuality::Manual => 7,
        FixQuality::Simulator => 8,
        FixQuality::Sbas => 9,
    }
}

/// The fix quality of a NovAtel position type.
pub fn quality_from_pos_type(p: PosType) -> FixQuality {
    match p {
        PosType::None => FixQuality::NoFix,
        PosType::Fixed => FixQuality::Manual,
        PosType::Single | PosType::InsPsrSp => FixQuality::Single,
        PosType::PsrDiff | PosType::InsPsrDiff => FixQuality::Dgps,
        PosType::Sbas | PosType::InsSbas => FixQuality::Sbas,
        PosType::Propagated => FixQuality::DeadReckoning,
        PosType::Float | PosType::InsRtkFloat => FixQuality::RtkFloat,
        PosType::Integer | PosType::InsRtkFixed => FixQuality::RtkFixed,
        PosType::Ppp | PosType::InsPpp => FixQuality::Ppp,
        PosType::Other => FixQuality::NoFix,
    }
}

/// Rank of a position source: a more complete solution replaces a less complete one.
fn rank(name: &str) -> u8 {
    match name {
        "INSPVAXA" | "INSPVAA" | "INSPVASA" | "GPFPD" | "GPCHC" => 3,
        "BESTPOSA" => 2,
        "GGA" => 1,
        _ => 0,
    }
}

fn accepted(receiver: Receiver, s: &Sentence) -> bool {
    let nmea = matches!(
        s.message,
        Message::Gga(_) | Message::Rmc(_) | Message::Vtg(_) | Message::Hdt(_) | Message::Gst(_) | Message::Gsa(_)
    );
    match receiver {
        Receiver::Auto => true,
        Receiver::Nmea => nmea,
        Receiver::Novatel => matches!(s.message, Message::Novatel(_)),
        Receiver::Fpd => matches!(s.message, Message::Fpd(_) | Message::Hdt(_) | Message::Gst(_)),
        Receiver::Chc => matches!(s.message, Message::Chc(_) | Message::Hdt(_) | Message::Gst(_)),
    }
}

const KNOTS_TO_MPS: f64 = 1852.0 / 3600.0;

#[derive(Debug, Clone)]
struct Epoch {
    key_ms: Option<u32>,
    fix: GnssFix,
    position_rank: Option<u8>,
    last_name: String,
}

/// Counters of the assembler.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct AssemblerCounts {
    pub fixes: u64,
    /// Sentences of an epoch that had already been emitted (dropped).
    pub late: u64,
    /// Sentences of a family the configuration does not use.
    pub ignored: u64,
}

/// What the assembler needs of `[gnss]`: which sentences count, how status codes read, GPS − UTC.
#[derive(Debug, Clone, PartialEq)]
pub struct EpochRules {
    pub receiver: Receiver,
    pub rtk_float_is_differential: bool,
    pub gps_utc_offset_s: u32,
    pub fpd_status: BTreeMap<String, FixQuality>,
    pub chc_status: BTreeMap<String, FixQuality>,
}

impl EpochRules {
    pub fn from_config(c: &GnssConfig) -> EpochRules {
        EpochRules {
            receiver: c.receiver,
            rtk_float_is_differential: c.rtk_float_is_differential,
            gps_utc_offset_s: c.gps_utc_offset_s,
            fpd_status: c.fpd_status.clone(),
            chc_status: c.chc_status.clone(),
        }
    }
}

/// Merges sentences into epochs.
#[derive(Debug, Clone)]
pub struct EpochAssembler {
    config: EpochRules,
    current: Option<Epoch>,
    /// The kind of sentence that ends an epoch, once learned.
    learned_last: Option<String>,
    last_emitted_key: Option<u32>,
    pub counts: AssemblerCounts,
}

/// GPS seconds of week → UTC milliseconds of the day.
fn gps_to_utc_ms(gps_seconds: f64, offset_s: u32) -> Option<u32> {
    if !gps_seconds.is_finite() || gps_seconds < 0.0 {
        return None;
    }
    let utc = (gps_seconds - f64::from(offset_s)).rem_euclid(86_400.0);
    Some(((utc * 1000.0).round() as u64 % 86_400_000) as u32)
}

fn sigma(a: f64, b: f64) -> Option<f64> {
    (a.is_finite() && b.is_finite() && a >= 0.0 && b >= 0.0).then(|| a.hypot(b))
}

impl EpochAssembler {
    pub fn new(config: &GnssConfig) -> Self {
        EpochAssembler {
            config: EpochRules::from_config(config),
            current: None,
            learned_last: None,
            last_emitted_key: None,
            counts: AssemblerCounts::default(),
        }
    }

    /// The epoch time of a sentence, if it carries one.
    fn key(&self, s: &Sentence) -> Option<u32> {
        let offset = self.config.gps_utc_offset_s;
        match &s.message {
            Message::Gga(g) => g.time_of_day_ms,
            Message::Rmc(r) => r.time_of_day_ms,
            Message::Gst(g) => g.time_of_day_ms,
            Message::Fpd(f) => gps_to_utc_ms(f.gps_seconds, offset),
            Message::Chc(c) => gps_to_utc_ms(c.gps_seconds, offset),
            Message::Novatel(NovatelLog::BestPos(h, _) | NovatelLog::InsPvaX(h, _)) => {
                gps_to_utc_ms(h.gps_seconds, offset)
            }
            Message::Novatel(NovatelLog::InsPva(_, p)) => gps_to_utc_ms(p.gps_seconds, offset),
            _ => None,
        }
    }

    /// Whether a sentence contributes to fixes at all (GSV, GTIMU, TIMEA… do not).
    fn contributes(s: &Sentence) -> bool {
        !matches!(s.message, Message::Other | Message::Gtimu(_) | Message::Novatel(NovatelLog::Other(_)))
    }

    /// Adds a sentence received at `stamp`; completed fixes go to `sink`.
    pub fn push(&mut self, stamp: Stamp, s: &Sentence, sink: &mut impl FnMut(GnssFix)) {
        if !Self::contributes(s) {
            return;
        }
        if !accepted(self.config.receiver, s) {
            self.counts.ignored += 1;
            return;
        }
        let key = self.key(s);
        if let (Some(k), Some(cur)) = (key, &self.current)
            && cur.key_ms.is_some_and(|ck| ck != k)
        {
            // the time moved on: the epoch in progress is over, and its last sentence ends epochs
            self.learned_last = Some(cur.last_name.clone());
            self.emit(sink);
        }
        if self.current.is_none() && key.is_some() && key == self.last_emitted_key {
            // a straggler of an epoch already emitted: the learned order was wrong
            self.counts.late += 1;
            self.learned_last = None;
            return;
        }
        let epoch = self.current.get_or_insert_with(|| Epoch {
            key_ms: None,
            fix: GnssFix { quality: FixQuality::NoFix, status: STATUS_NO_FIX, ..GnssFix::default() },
            position_rank: None,
            last_name: String::new(),
        });
        if epoch.key_ms.is_none() {
            epoch.key_ms = key;
        }
        epoch.fix.stamp = stamp;
        epoch.fix.sentences.push(s.name.clone());
        epoch.last_name = s.name.clone();
        merge(&self.config, epoch, s);
        if self.learned_last.as_deref() == Some(s.name.as_str()) {
            self.emit(sink);
        }
    }

    /// Whether an epoch is in progress (sentences merged, not yet emitted).
    pub fn pending(&self) -> bool {
        self.current.is_some()
    }

    /// Emits the epoch in progress, if any (at the end of a stream or on a quiet line).
    pub fn flush(&mut self, sink: &mut impl FnMut(GnssFix)) {
        self.emit(sink);
    }

    fn emit(&mut self, sink: &mut impl FnMut(GnssFix)) {
        if let Some(mut epoch) = self.current.take() {
            epoch.fix.time_of_day_ms = epoch.key_ms;
            epoch.fix.status = epoch.fix.quality.nav_sat_status(self.config.rtk_float_is_differential);
            self.last_emitted_key = epoch.key_ms;
            self.counts.fixes += 1;
            sink(epoch.fix);
        }
    }
}

/// Sets the position fields if `rank` beats what the epoch has.
fn take_position(
    epoch: &mut Epoch,
    rank: u8,
    position: GeoPoint,
    height_m: Option<f64>,
    quality: FixQuality,
    horizontal_sigma_m: Option<f64>,
) {
    if epoch.position_rank.is_some_and(|r| r >= rank) {
        return;
    }
    epoch.position_rank = Some(rank);
    let fix = &mut epoch.fix;
    fix.position = Some(position);
    fix.height_m = height_m;
    fix.quality = quality;
    if horizontal_sigma_m.is_some() {
        fix.horizontal_sigma_m = horizontal_sigma_m;
    }
}

fn merge(config: &EpochRules, epoch: &mut Epoch, s: &Sentence) {
    let rank = rank(&s.name);
    match &s.message {
        Message::Gga(g) => merge_gga(epoch, rank, g),
        Message::Rmc(r) => {
            if let (true, Some(lat), Some(lon)) = (r.valid, r.lat_deg, r.lon_deg) {
                let quality = match r.mode {
                    Some('R') => FixQuality::RtkFixed,
                    Some('F') => FixQuality::RtkFloat,
                    Some('D') => FixQuality::Dgps,
                    Some('E') => FixQuality::DeadReckoning,
                    Some('N') => FixQuality::NoFix,
                    _ => FixQuality::Single,
                };
                take_position(epoch, rank, GeoPoint::new(lat, lon), None, quality, None);
            }
            let fix = &mut epoch.fix;
            fix.speed_mps = fix.speed_mps.or(r.speed_knots.map(|k| k * KNOTS_TO_MPS));
            fix.course_true_deg = fix.course_true_deg.or(r.course_true_deg);
        }
        Message::Vtg(v) => {
            let fix = &mut epoch.fix;
            let speed = v.speed_kmh.map(|k| k / 3.6).or(v.speed_knots.map(|k| k * KNOTS_TO_MPS));
            fix.speed_mps = speed.or(fix.speed_mps);
            fix.course_true_deg = v.course_true_deg.or(fix.course_true_deg);
        }
        Message::Hdt(h) => {
            if let Some(heading) = h.heading_true_deg {
                epoch.fix.heading_true_deg = Some(heading);
                epoch.fix.heading_valid = true;
            }
        }
        Message::Gst(g) => {
            if let (Some(a), Some(b)) = (g.lat_sigma_m, g.lon_sigma_m) {
                // GST is the receiver's own error estimate for the NMEA position: it fills σ but
                // does not override the σ an INS or BESTPOS solution brought
                if epoch.fix.horizontal_sigma_m.is_none() {
                    epoch.fix.horizontal_sigma_m = sigma(a, b);
                }
            }
        }
        Message::Gsa(g) => {
            epoch.fix.hdop = epoch.fix.hdop.or(g.hdop);
        }
        Message::Fpd(f) => merge_fpd(config, epoch, rank, f),
        Message::Chc(c) => merge_chc(config, epoch, rank, c),
        Message::Novatel(NovatelLog::BestPos(_, b)) => {
            let quality = if b.solution_status == "SOL_COMPUTED" {
                quality_from_pos_type(PosType::from_name(&b.position_type))
            } else {
                FixQuality::NoFix
            };
            take_position(
                epoch,
                rank,
                GeoPoint::new(b.lat_deg, b.lon_deg),
                Some(b.height_msl_m + b.undulation_m),
                quality,
                sigma(b.lat_sigma_m, b.lon_sigma_m),
            );
            let fix = &mut epoch.fix;
            fix.satellites = Some(b.satellites_used);
            fix.diff_age_s = Some(b.diff_age_s);
        }
        Message::Novatel(NovatelLog::InsPvaX(_, x)) => {
            take_position(
                epoch,
                rank,
                GeoPoint::new(x.lat_deg, x.lon_deg),
                Some(x.height_msl_m + x.undulation_m),
                quality_from_pos_type(PosType::from_name(&x.position_type)),
                sigma(x.lat_sigma_m, x.lon_sigma_m),
            );
            merge_ins(
                epoch,
                x.azimuth_deg,
                x.pitch_deg,
                x.roll_deg,
                [x.east_mps, x.north_mps, x.up_mps],
                &x.ins_status,
            );
        }
        Message::Novatel(NovatelLog::InsPva(_, p)) => {
            // INSPVA has no position type: take the quality the epoch's other sentences give, and
            // propagate the position only if it has none yet
            let quality = epoch.fix.quality;
            take_position(epoch, rank, GeoPoint::new(p.lat_deg, p.lon_deg), Some(p.height_m), quality, None);
            merge_ins(
                epoch,
                p.azimuth_deg,
                p.pitch_deg,
                p.roll_deg,
                [p.east_mps, p.north_mps, p.up_mps],
                &p.ins_status,
            );
        }
        Message::Novatel(NovatelLog::Other(_)) | Message::Gtimu(_) | Message::Other => {}
    }
}

fn merge_gga(epoch: &mut Epoch, rank: u8, g: &Gga) {
    if let (Some(lat), Some(lon)) = (g.lat_deg, g.lon_deg) {
        let height = match (g.altitude_msl_m, g.geoid_separation_m) {
            (Some(a), Some(n)) => Some(a + n),
            (a, _) => a,
        };
        take_position(epoch, rank, GeoPoint::new(lat, lon), height, quality_from_gga(g.quality), None);
    }
    let fix = &mut epoch.fix;
    fix.satellites = fix.satellites.or(g.satellites);
    fix.hdop = g.hdop.or(fix.hdop);
    fix.diff_age_s = fix.diff_age_s.or(g.dgps_age_s);
}

fn merge_ins(epoch: &mut Epoch, heading: f64, pitch: f64, roll: f64, enu: [f64; 3], status: &str) {
    let fix = &mut epoch.fix;
    fix.heading_true_deg = Some(heading.rem_euclid(360.0));
    fix.heading_valid = matches!(status, "INS_SOLUTION_GOOD" | "INS_ALIGNMENT_COMPLETE" | "INS_SOLUTION_FREE");
    fix.pitch_deg = Some(pitch);
    fix.roll_deg = Some(roll);
    fix.velocity_enu_mps = Some(enu);
    fix.ins_status = Some(status.to_owned());
}

fn merge_fpd(config: &EpochRules, epoch: &mut Epoch, rank: u8, f: &Fpd) {
    let quality = config.fpd_status.get(&f.status).copied().unwrap_or(FixQuality::NoFix);
    if quality != FixQuality::NoFix {
        take_position(epoch, rank, GeoPoint::new(f.lat_deg, f.lon_deg), Some(f.altitude_m), quality, None);
    }
    merge_ins(epoch, f.heading_deg, f.pitch_deg, f.roll_deg, [f.east_mps, f.north_mps, f.up_mps], &f.status);
    // the second status character is the INS mode: 0 initialising, 1 coarse alignment; above: aligned
    let aligned = f.status.as_bytes().get(1).is_some_and(|m| *m >= b'2');
    epoch.fix.heading_valid = aligned;
    epoch.fix.satellites = Some(f.satellites_1);
}

fn merge_chc(config: &EpochRules, epoch: &mut Epoch, rank: u8, c: &Chc) {
    let gnss = c.status.get(0..1).unwrap_or("0");
    let ins = c.status.as_bytes().get(1).copied().unwrap_or(b'0');
    let quality = config.chc_status.get(gnss).copied().unwrap_or(FixQuality::NoFix);
    let quality = if quality == FixQuality::NoFix && ins == b'3' { FixQuality::DeadReckoning } else { quality };
    if quality != FixQuality::NoFix {
        take_position(epoch, rank, GeoPoint::new(c.lat_deg, c.lon_deg), Some(c.altitude_m), quality, None);
    }
    merge_ins(epoch, c.heading_deg, c.pitch_deg, c.roll_deg, [c.east_mps, c.north_mps, c.up_mps], &c.status);
    // GNSS status digits 1, 2, 4, 5 carry a dual-antenna heading; the INS (2 integrated, 3 pure) does too
    epoch.fix.heading_valid = matches!(gnss, "1" | "2" | "4" | "5") || matches!(ins, b'2' | b'3');
    epoch.fix.satellites = Some(c.satellites_1);
    epoch.fix.diff_age_s = Some(c.diff_age_s);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gnss::framer::FrameKind;
    use crate::gnss::sentence::parse_sentence;
    use crate::msg::{STATUS_FIX, STATUS_GBAS_FIX, STATUS_SBAS_FIX};

    fn fixes(config: &GnssConfig, lines: &[&str]) -> (Vec<GnssFix>, AssemblerCounts) {
        let mut a = EpochAssembler::new(config);
        let mut out = Vec::new();
        for (i, line) in lines.iter().enumerate() {
            let kind = match line.as_bytes()[0] {
                b'#' => FrameKind::NovatelAscii,
                b'%' => FrameKind::NovatelShortAscii,
                _ => FrameKind::Nmea,
            };
            let s = parse_sentence(kind, line).unwrap();
            a.push(Stamp(i as u64), &s, &mut |f| out.push(f));
        }
        a.flush(&mut |f| out.push(f));
        (out, a.counts)
    }

    const GGA_1: &str = "$GPGGA,120000.00,4000.0000000,N,11600.0000000,E,4,20,0.6,40.0,M,-9.0,M,1.0,0001*00";
    const HDT_1: &str = "$GPHDT,12.5,T*00";
    const GST_1: &str = "$GPGST,120000.00,0.01,0.02,0.01,10.0,0.012,0.016,0.03*00";
    const GGA_2: &str = "$GPGGA,120000.10,4000.0000060,N,11600.0000000,E,5,20,0.6,40.0,M,-9.0,M,1.0,0001*00";
    const HDT_2: &str = "$GPHDT,12.6,T*00";
    const GGA_3: &str = "$GPGGA,120000.20,4000.0000120,N,11600.0000000,E,1,20,0.6,40.0,M,-9.0,M,,*00";

    #[test]
    fn sentences_of_one_time_merge_into_one_fix() {
        let (f, _) = fixes(&GnssConfig::default(), &[GGA_1, HDT_1, GST_1, GGA_2, HDT_2]);
        assert_eq!(f.len(), 2);
        let a = &f[0];
        assert_eq!(a.time_of_day_ms, Some(43_200_000));
        assert_eq!((a.quality, a.status), (FixQuality::RtkFixed, STATUS_GBAS_FIX));
        assert_eq!((a.heading_true_deg, a.heading_valid), (Some(12.5), true));
        assert!((a.horizontal_sigma_m.unwrap() - 0.02).abs() < 1e-12);
        assert_eq!(a.height_m, Some(31.0));
        assert_eq!(a.sentences, ["GGA", "HDT", "GST"]);
        assert_eq!((f[1].quality, f[1].status), (FixQuality::RtkFloat, STATUS_SBAS_FIX));
    }

    #[test]
    fn rtk_float_counts_as_differential_only_when_configured() {
        let config = GnssConfig { rtk_float_is_differential: true, ..GnssConfig::default() };
        let (f, _) = fixes(&config, &[GGA_2]);
        assert_eq!(f[0].status, STATUS_GBAS_FIX);
    }

    #[test]
    fn the_learned_epoch_end_emits_without_waiting_for_the_next_epoch() {
        let mut a = EpochAssembler::new(&GnssConfig::default());
        let mut out = Vec::new();
        for line in [GGA_1, HDT_1, GGA_2, HDT_2] {
            let s = parse_sentence(FrameKind::Nmea, line).unwrap();
            a.push(Stamp(0), &s, &mut |f| out.push(f));
        }
        // the first epoch ended at the time change; the second ends with its HDT, learned as last
        assert_eq!(out.len(), 2);
        assert_eq!(out[1].heading_true_deg, Some(12.6));
        // a straggler of an emitted epoch is dropped and counted
        let s = parse_sentence(FrameKind::Nmea, "$GPGST,120000.10,0.01,0.02,0.01,10.0,0.012,0.016,0.03*00").unwrap();
        a.push(Stamp(1), &s, &mut |f| out.push(f));
        assert_eq!(a.counts.late, 1);
        let s = parse_sentence(FrameKind::Nmea, GGA_3).unwrap();
        a.push(Stamp(2), &s, &mut |f| out.push(f));
        a.flush(&mut |f| out.push(f));
        assert_eq!(out.len(), 3);
        assert_eq!(out[2].quality, FixQuality::Single);
    }

    #[test]
    fn novatel_bestpos_and_gga_of_one_epoch_merge_across_time_systems() {
        // the real NovAtel stream: BESTPOSA (GPS time) and GPGGA (UTC) of 22:23:06.75
        let lines = [
            "#BESTPOSA,ICOM1,0,80.0,FINESTEERING,1957,339804.750,00000800,7145,6938;SOL_COMPUTED,SINGLE,29.44387747069,-98.61473389841,255.7484,-26.0000,WGS84,2.1423,2.2259,4.1807,\"\",0.000,0.000,8,8,8,0,0,02,00,01*b52aef0c",
            "$GPGGA,222306.75,2926.6326,N,09836.8840,W,1,08,1.2,255.75,M,-26.00,M,,*57",
        ];
        let (f, _) = fixes(&GnssConfig::default(), &lines);
        assert_eq!(f.len(), 1);
        // BESTPOS's 11 decimals win over GGA's 4
        assert_eq!(f[0].position, Some(GeoPoint::new(29.443_877_470_69, -98.614_733_898_41)));
        assert_eq!(f[0].sentences, ["BESTPOSA", "GGA"]);
        assert!((f[0].horizontal_sigma_m.unwrap() - 2.1423f64.hypot(2.2259)).abs() < 1e-12);
    }

    #[test]
    fn fpd_status_reads_through_the_configured_table() {
        let rtk = "$GPFPD,2164,374485.800,261.108,0.862,-0.820,31.34534646,120.75819276,13.16,-0.006,-0.002,-0.008,2.047,30,31,4B*33";
        let (f, _) = fixes(&GnssConfig::default(), &[rtk]);
        assert_eq!((f[0].quality, f[0].status, f[0].heading_valid), (FixQuality::RtkFixed, STATUS_GBAS_FIX, true));
        assert_eq!(f[0].heading_true_deg, Some(261.108));
        let mut config = GnssConfig::default();
        config.fpd_status.insert("4B".into(), FixQuality::RtkFloat);
        let (f, _) = fixes(&config, &[rtk]);
        assert_eq!(f[0].quality, FixQuality::RtkFloat);
        let init = "$GPFPD,2050,193365.700,316.668,0.081,-0.740,31.2842571,121.1778514,15.81,-0.031,-0.028,-0.002,-1.000,14,16,0B*17";
        let (f, _) = fixes(&GnssConfig::default(), &[init]);
        assert_eq!((f[0].quality, f[0].position), (FixQuality::NoFix, None));
    }

    #[test]
    fn chc_status_digits_give_gnss_quality_and_heading_validity() {
        let chc = "$GPCHC,2066,272455.70,181.26,-0.09,0.70,-0.05,0.05,0.01,-0.0121,-0.0012,1.0015,40.12198055,116.45963268,20.71,-0.004,0.007,0.002,0.008,45,37,42,2,2*7F";
        let (f, _) = fixes(&GnssConfig::default(), &[chc]);
        assert_eq!((f[0].quality, f[0].heading_valid, f[0].diff_age_s), (FixQuality::RtkFixed, true, Some(2.0)));
        assert_eq!(f[0].velocity_enu_mps, Some([-0.004, 0.007, 0.002]));
    }

    #[test]
    fn a_receiver_selection_ignores_the_other_families() {
        let config = GnssConfig { receiver: Receiver::Novatel, ..GnssConfig::default() };
        let (f, counts) = fixes(&config, &[GGA_1, HDT_1]);
        assert!(f.is_empty());
        assert_eq!(counts.ignored, 2);
    }

    #[test]
    fn gps_time_moves_to_utc_with_the_offset() {
        assert_eq!(gps_to_utc_ms(339_804.75, 18), Some(80_586_750));
        assert_eq!(gps_to_utc_ms(10.0, 18), Some(86_392_000));
        assert_eq!(gps_to_utc_ms(f64::NAN, 18), None);
    }

    #[test]
    fn every_quality_maps_to_the_paper_status() {
        assert_eq!(quality_from_gga(4).nav_sat_status(false), STATUS_GBAS_FIX);
        assert_eq!(quality_from_gga(2).nav_sat_status(false), STATUS_SBAS_FIX);
        assert_eq!(quality_from_gga(1).nav_sat_status(false), STATUS_FIX);
        assert_eq!(quality_from_gga(0).nav_sat_status(true), STATUS_NO_FIX);
        assert_eq!(quality_from_gga(6).nav_sat_status(true), STATUS_NO_FIX);
        for q in 0..=9 {
            assert_eq!(quality_from_gga(gga_indicator(quality_from_gga(q))), quality_from_gga(q));
        }
    }
}
