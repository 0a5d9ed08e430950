//! Velodyne VLP-16 data packets: 1206-byte UDP payloads (port 2368), little-endian.
//!
//! ```text
//! 0     12 × block [FF EE | azimuth u16 LE 0.01° | 32 × (distance u16 LE 2 mm, intensity u8)]
//! 1200  timestamp u32 LE, µs since the top of the hour | 1204 return mode | 1205 product (0x22)
//! ```
//!
//! A block holds two firing sequences of the 16 lasers (records 0–15, then 16–31 55.296 µs
//! later); lasers fire 2.304 µs apart. Dual return (mode byte 0x39): blocks come in pairs of one
//! firing, the even block the last return and the odd block the strongest (or the second strongest
//! when the strongest is the last); a second return equal to the first is dropped. Lasers in packet
//! order point at −15°, 1°, −13°, 3°, … −1°, 15° (the nominal calibration; the VLP-16 sends none).
//!
//! Azimuth of a record: the block's, plus the step to the next block (pair, in dual mode) × its
//! firing time / 110.592 µs, rounded to 0.01°; the last block (pair) of a packet takes the step
//! before it. [`AzimuthRule::Nebula`] instead reproduces what tier4/nebula's decoder did at the
//! commit of our reference cloud — used only to compare against that cloud (`tests/integration/lidar_nebula.rs`).

use super::trig::SinCos;
use super::{DecodeError, DecoderOptions, PacketInfo, PacketKind, PacketPoint, ReturnMode, byte, check_len, le16};

pub const PACKET_LEN: usize = 1206;
pub const DATA_PORT: u16 = 2368;
pub const DISTANCE_RESOLUTION_M: f32 = 0.002;
const BLOCKS: usize = 12;
const BLOCK_LEN: usize = 100;
/// The factory byte of a VLP-16.
pub const PRODUCT_VLP16: u8 = 0x22;
/// A VLP-16 position packet (GPS/PPS status, NMEA) is this long, sent to port 8308.
pub const POSITION_PACKET_LEN: usize = 512;
const MODE_STRONGEST: u8 = 0x37;
const MODE_LAST: u8 = 0x38;
const MODE_DUAL: u8 = 0x39;
/// Lasers fire 2.304 µs apart, a sequence of 16 takes 55.296 µs, a block (two sequences) 110.592 µs.
const LASER_US: f32 = 2.304;
const SEQUENCE_US: f32 = 55.296;
const BLOCK_US: f32 = 110.592;
/// Nominal elevations in packet order (degrees).
pub const ELEVATION_DEG: [f64; 16] =
    [-15.0, 1.0, -13.0, 3.0, -11.0, 5.0, -9.0, 7.0, -7.0, 9.0, -5.0, 11.0, -3.0, 13.0, -1.0, 15.0];

/// How the azimuth of each block and its step to the next are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AzimuthRule {
    /// The VLP-16 manual's: both blocks of a dual-return pair at the pair's azimuth, the last
    /// block (pair) extrapolated with the step before it.
    #[default]
    Manual,
    /// tier4/nebula's VLP-16 decoder at commit 606ac41 (the one that made our reference cloud):
    /// block b > 0 takes the azimuth of block b + dual, read one iteration early, and steps to block
    /// b + 1 + 2·dual. In dual mode the odd block of each pair so sits at the *next* pair's azimuth
    /// and is not interpolated; the last block of the packet (the last pair, in dual mode) steps by 0.
    Nebula,
}

/// Turns VLP-16 data packets into points.
#[derive(Debug, Clone)]
pub struct Vlp16Decoder {
    options: DecoderOptions,
    rule: AzimuthRule,
    cos_el: [f32; 16],
    sin_el: [f32; 16],
    rings: [u8; 16],
}

impl Vlp16Decoder {
    pub fn new(options: DecoderOptions) -> Vlp16Decoder {
        let mut d = Vlp16Decoder {
            options,
            rule: AzimuthRule::Manual,
            cos_el: [0.0; 16],
            sin_el: [0.0; 16],
            rings: super::rings_from_elevations(&ELEVATION_DEG),
        };
        for (i, e) in ELEVATION_DEG.iter().enumerate() {
            let (s, c) = (e.to_radians() as f32).sin_cos();
            d.sin_el[i] = s;
            d.cos_el[i] = c;
        }
        d
    }

    pub fn with_azimuth_rule(mut self, rule: AzimuthRule) -> Vlp16Decoder {
        self.rule = rule;
        self
    }

    pub fn rings(&self) -> [u8; 16] {
        self.rings
    }

    /// Decodes a data packet: appends its in-range points to `out`. On an error nothing is appended.
    pub fn decode(&self, b: &[u8], out: &mut Vec<PacketPoint>) -> Result<PacketInfo, DecodeError> {
        check_len(PacketKind::Vlp16Data, b, PACKET_LEN)?;
        let mut rot = [0u16; BLOCKS];
        for (i, r) in rot.iter_mut().enumerate() {
            let at = i * BLOCK_LEN;
            let flag = u16::from_be_bytes([byte(b, at), byte(b, at + 1)]);
            if flag != 0xFFEE {
                return Err(DecodeError::BadBlockFlag { block: i as u8, flag });
            }
            *r = le16(b, at + 2);
            if *r >= 36_000 {
                return Err(DecodeError::BadAzimuth { block: i as u8, azimuth_cdeg: *r });
            }
        }
        // decoded as the configured model whatever the factory byte says, as Velodyne's own driver
        // does (some VLP-16 firmware writes 0x21); the pipeline warns once
        let product = byte(b, 1205);
        let mode_byte = byte(b, 1204);
        let mode = match (self.options.return_mode, mode_byte) {
            (Some(m), _) => m,
            (None, MODE_DUAL) => ReturnMode::Dual,
            (None, MODE_STRONGEST | MODE_LAST) => ReturnMode::Single,
            (None, other) => return Err(DecodeError::UnknownReturnMode(other)),
        };
        let dual = mode == ReturnMode::Dual;
        let (azimuth, step) = match self.rule {
            AzimuthRule::Manual => manual_azimuths(&rot, dual),
            AzimuthRule::Nebula => nebula_azimuths(&rot, dual),
        };
        let mut out_of_range = 0u16;
        let mut duplicates = 0u16;
        out.reserve(BLOCKS * 32);
        let trig = SinCos::get();
        for blk in 0..BLOCKS {
            let base = blk * BLOCK_LEN + 4;
            let block_az = azimuth.get(blk).copied().unwrap_or(0) as f32;
            let d = step.get(blk).copied().unwrap_or(0.0);
            let group = if dual { blk / 2 } else { blk };
            let block_time_us = group as f32 * BLOCK_US;
            for firing in 0..2 {
                for laser in 0..16 {
                    let at = base + 3 * (firing * 16 + laser);
                    let raw = le16(b, at);
                    if dual && blk % 2 == 1 && raw != 0 && raw == le16(b, at - BLOCK_LEN) {
                        duplicates += 1;
                        continue;
                    }
                    let range_m = f32::from(raw) * DISTANCE_RESOLUTION_M;
                    if raw == 0 || !self.options.in_range(range_m) {
                        out_of_range += 1;
                        continue;
                    }
                    let t_us = laser as f32 * LASER_US + firing as f32 * SEQUENCE_US;
                    let az = (block_az + d * t_us / BLOCK_US).round() as i32 % 36_000;
                    let (sin_a, cos_a) = trig.of(az);
                    let cos_el = self.cos_el.get(laser).copied().unwrap_or(1.0);
                    let sin_el = self.sin_el.get(laser).copied().unwrap_or(0.0);
                    let xy = range_m * cos_el;
                    out.push(PacketPoint {
                        xyz_m: [xy * cos_a, -(xy * sin_a), range_m * sin_el],
                        range_m,
                        intensity: byte(b, at + 2),
                        ring: self.rings.get(laser).copied().unwrap_or(0),
                        laser: laser as u8,
                        return_index: if dual { (blk % 2) as u8 } else { 0 },
                        block: blk as u8,
                        azimuth_cdeg: az as u16,
                        time_offset_ns: ((block_time_us + t_us) * 1000.0).round() as u32,
                    });
                }
            }
        }
        let micros_past_hour = u64::from(le16(b, 1200)) | (u64::from(le16(b, 1202)) << 16);
        let mut block_azimuths_cdeg = [0u16; 12];
        block_azimuths_cdeg.copy_from_slice(&rot);
        Ok(PacketInfo {
            sensor_time_ns: (micros_past_hour < 3_600_000_000).then_some(micros_past_hour * 1000),
            sensor_clock_period_ns: Some(3_600_000_000_000),
            block_azimuths_cdeg,
            duration_ns: ((if dual { 6.0 } else { 12.0 } * BLOCK_US) * 1000.0).round() as u32,
            dual_return: dual,
            out_of_range,
            duplicate_returns: duplicates,
            factory_byte: Some(product),
        })
    }
}

/// Step from `a` to `b` in 0.01°, across the turn.
fn step_cdeg(a: u16, b: u16) -> f32 {
    ((36_000 + u32::from(b) - u32::from(a)) % 36_000) as f32
}

fn manual_azimuths(rot: &[u16; BLOCKS], dual: bool) -> ([u16; BLOCKS], [f32; BLOCKS]) {
    let stride = if dual { 2 } else { 1 };
    let mut az = [0u16; BLOCKS];
    let mut step = [0f32; BLOCKS];
    let mut last = 0.0;
    for g in (0..BLOCKS).step_by(stride) {
        let a = rot.get(g).copied().unwrap_or(0);
        let d = match rot.get(g + stride) {
            Some(&n) => step_cdeg(a, n),
            None => last,
        };
        last = d;
        for i in g..g + stride {
            if let (Some(x), Some(s)) = (az.get_mut(i), step.get_mut(i)) {
                *x = a;
                *s = d;
            }
        }
    }
    (az, step)
}

fn nebula_azimuths(rot: &[u16; BLOCKS], dual: bool) -> ([u16; BLOCKS], [f32; BLOCKS]) {
    let skip = 1 + usize::from(dual);
    let mut az = [0u16; BLOCKS];
    let mut step = [0f32; BLOCKS];
    let (mut next, mut last) = (0u16, 0f32);
    for blk in 0..BLOCKS {
        let a = if blk == 0 { rot[0] } else { next };
        let d = if blk < BLOCKS - skip {
            next = rot.get(blk + skip).copied().unwrap_or(0);
            last = step_cdeg(a, next);
            last
        } else if blk == BLOCKS - skip {
            0.0
        } else {
            last
        };
        az[blk] = a;
        step[blk] = d;
    }
    (az, step)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A single-return packet: blocks 0.20° apart from 90°, every record 5 m.
    fn single_packet() -> Vec<u8> {
        let mut b = vec![0u8; PACKET_LEN];
        for blk in 0..BLOCKS {
            let at = blk * BLOCK_LEN;
            b[at] = 0xFF;
            b[at + 1] = 0xEE;
            b[at + 2..at + 4].copy_from_slice(&(9000 + 20 * blk as u16).to_le_bytes());
            for k in 0..32 {
                b[at + 4 + 3 * k..at + 6 + 3 * k].copy_from_slice(&2500u16.to_le_bytes());
            }
        }
        b[1200..1204].copy_from_slice(&1_234_567u32.to_le_bytes());
        b[1204] = MODE_STRONGEST;
        b[1205] = PRODUCT_VLP16;
        b
    }

    #[test]
    fn a_single_return_packet_follows_the_manuals_timing_and_axes() {
        let d = Vlp16Decoder::new(DecoderOptions::default());
        let mut out = Vec::new();
        let info = d.decode(&single_packet(), &mut out).unwrap();
        assert_eq!(out.len(), 384);
        assert_eq!(info.sensor_time_ns, Some(1_234_567_000));
        assert_eq!(info.duration_ns, 1_327_104);
        let last = out.last().unwrap();
        // block 11, second sequence, laser 15: 11 × 110.592 + 55.296 + 15 × 2.304 µs
        assert_eq!(last.time_offset_ns, 1_306_368);
        // half a block after block 11 at 92.20°, stepping 0.20°: 92.20 + 0.20 × 90.864 / 110.592
        assert_eq!(last.azimuth_cdeg, 9236);
        // laser 0 at 90°: to the right (−y), 15° down
        let p = out[0];
        assert!((p.xyz_m[1] + 5.0 * 15f32.to_radians().cos()).abs() < 1e-4 && p.xyz_m[0].abs() < 1e-4);
        assert!((p.xyz_m[2] + 5.0 * 15f32.to_radians().sin()).abs() < 1e-4);
        assert_eq!((p.ring, out[1].ring, out[15].ring), (0, 8, 15));
    }

    #[test]
    fn manual_azimuths_share_a_pair_and_extrapolate_the_last() {
        let rot = [100, 100, 140, 140, 180, 180, 220, 220, 260, 260, 300, 300];
        let (az, step) = manual_azimuths(&rot, true);
        assert_eq!(az, rot);
        assert_eq!(step, [40.0; 12]);
        let rot = [35980, 0, 20, 40, 60, 80, 100, 120, 140, 160, 180, 200];
        let (az, step) = manual_azimuths(&rot, false);
        assert_eq!((az[1], step[0], step[11]), (0, 20.0, 20.0));
    }

    #[test]
    fn the_nebula_rule_shifts_odd_blocks_to_the_next_pair_and_stops_the_last() {
        let rot = [100, 100, 140, 140, 180, 180, 220, 220, 260, 260, 300, 300];
        let (az, step) = nebula_azimuths(&rot, true);
        assert_eq!(az, [100, 140, 140, 180, 180, 220, 220, 260, 260, 300, 300, 300]);
        assert_eq!(step, [40.0, 0.0, 40.0, 0.0, 40.0, 0.0, 40.0, 0.0, 40.0, 0.0, 0.0, 0.0]);
        let (_, step) = nebula_azimuths(&[0, 20, 40, 60, 80, 100, 120, 140, 160, 180, 200, 220], false);
        assert_eq!((step[10], step[11]), (20.0, 0.0));
    }
}
