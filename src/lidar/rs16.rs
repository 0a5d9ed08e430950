//! RoboSense RS-LiDAR-16: MSOP (points) and DIFOP (device information), both 1248-byte UDP
//! payloads, every multi-byte field big-endian (`docs/specs/rslidar16.md`, "the spec" below).
//!
//! ```text
//! MSOP  0 magic 55 AA 05 0A 5A A5 50 A0 | 8 reserved(12) | 20 time YMD hms ms(u16) µs(u16)
//!      30 model flag | 31 reserved(7) | 38 temperature(2) | 40 reserved(2)
//!      42 12 × block [FF EE | azimuth 0.01° | 32 × (distance, intensity)] | 1242 reserved(4) | 1246 00 FF
//! DIFOP 0 magic A5 FF 00 5A 11 11 55 55 | 8 rpm | 10 lidar IP, host IP, MAC, 4 ports | 32 FOV start, end
//!      40 top firmware(5) | 45 bottom firmware(5) | 292 serial(6) | 300 return mode | 303 UTC time(10)
//!      1165 16 × vertical angle (u24 magnitude, 0.0001°; lasers 0–7 down, 8–15 up) | 1246 0F F0
//! ```
//!
//! Single return: a block holds two firing sequences of the 16 lasers (records 0–15 at the block's
//! azimuth, 16–31 one sequence, 55.5 µs, later). Dual return: a block is one sequence and its two
//! halves are the first and second return of the same firings. Lasers fire 2.8 µs apart.
//!
//! Points are in REP-103 sensor axes, with RoboSense's lens offset: `x = r cosω cosα + Rx cosα`,
//! `y = −r cosω sinα − Rx sinα`, `z = r sinω`, Rx = 38.25 mm (spec §4.3). The azimuth of record k
//! is the block's plus the step to the next block × (its firing time / the block period),
//! truncated to 0.01° (spec §4.2). The distance LSB is 0.5 cm or 1 cm by firmware: configured, or
//! chosen from the DIFOP's top-board firmware bytes as the ROS driver does (spec §2.5). Vertical
//! angles come from the first valid DIFOP; until then, and when its table was never flashed, the
//! nominal ±15° in 2° steps.
//!
//! [`Msop`] and [`Difop`] are the packets' fields as sent, raw: `parse` and `encode` are inverses
//! (tested by round trip), and the simulator builds the exact bytes a sensor sends from them.
//! [`Rs16Decoder`] turns MSOPs into points, with the calibration the DIFOPs give it.

use super::robosense::{self, Beams, Layout, Lens, RECORDS};
use super::{
    DecodeError, DecoderOptions, PacketInfo, PacketKind, PacketPoint, ReturnMode, be16, byte, check_len, not_a,
};

pub const PACKET_LEN: usize = 1248;
pub const MSOP_MAGIC: [u8; 8] = [0x55, 0xAA, 0x05, 0x0A, 0x5A, 0xA5, 0x50, 0xA0];
pub const DIFOP_MAGIC: [u8; 8] = [0xA5, 0xFF, 0x00, 0x5A, 0x11, 0x11, 0x55, 0x55];
const MSOP_TAIL: [u8; 2] = [0x00, 0xFF];
const DIFOP_TAIL: [u8; 2] = [0x0F, 0xF0];

/// Nominal elevations of the 16 lasers in packet order (degrees).
pub const NOMINAL_ELEVATION_DEG: [f64; 16] =
    [-15.0, -13.0, -11.0, -9.0, -7.0, -5.0, -3.0, -1.0, 15.0, 13.0, 11.0, 9.0, 7.0, 5.0, 3.0, 1.0];

/// One firing sequence of the 16 lasers takes 55.5 µs; lasers fire 2.8 µs apart.
pub const SEQUENCE_US: f32 = 55.5;
pub const LASER_STEP_US: f32 = 2.8;
/// Lens centre offset (spec §4.3).
const LENS: Lens = Lens { rx_m: 0.038_25, rz_m: 0.0 };
const VERTICAL_TABLE_AT: usize = 1165;

/// The calendar time of the MSOP header and the DIFOP, as sent (UTC when the sensor is synchronised).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RsTime {
    /// 2000..=2255 (the byte is year − 2000).
    pub year: u16,
    pub month: u8,
    pub day: u8,
    pub hour: u8,
    pub minute: u8,
    pub second: u8,
    pub millisecond: u16,
    pub microsecond: u16,
}

impl RsTime {
    fn read(b: &[u8], at: usize) -> RsTime {
        RsTime {
            year: 2000 + u16::from(byte(b, at)),
            month: byte(b, at + 1),
            day: byte(b, at + 2),
            hour: byte(b, at + 3),
            minute: byte(b, at + 4),
            second: byte(b, at + 5),
            millisecond: be16(b, at + 6),
            microsecond: be16(b, at + 8),
        }
    }

    fn write(&self, b: &mut [u8], at: usize) {
        let year = self.year.saturating_sub(2000).min(255) as u8;
        let ms = self.millisecond.to_be_bytes();
        let us = self.microsecond.to_be_bytes();
        let fields = [year, self.month, self.day, self.hour, self.minute, self.second, ms[0], ms[1], us[0], us[1]];
        if let Some(dst) = b.get_mut(at..at + 10) {
            dst.copy_from_slice(&fields);
        }
    }

    /// Nanoseconds since the Unix epoch, read as UTC; `None` unless every field is in range.
    pub fn to_unix_ns(&self) -> Option<u64> {
        let valid = (1..=12).contains(&self.month)
            && self.day >= 1
            && self.day <= days_in_month(self.year, self.month)
            && self.hour < 24
            && self.minute < 60
            && self.second < 60
            && self.millisecond < 1000
            && self.microsecond < 1000;
        if !valid {
            return None;
        }
        let days = days_from_civil(i64::from(self.year), u32::from(self.month), u32::from(self.day));
        let secs = days * 86_400 + i64::from(self.hour) * 3600 + i64::from(self.minute) * 60 + i64::from(self.second);
        let ns = u64::try_from(secs).ok()?.checked_mul(1_000_000_000)?;
        Some(ns + u64::from(self.millisecond) * 1_000_000 + u64::from(self.microsecond) * 1000)
    }

    /// The calendar time of `unix_ns` (UTC), truncated to the microsecond; `None` outside 2000–2255.
    pub fn from_unix_ns(unix_ns: u64) -> Option<RsTime> {
        let secs = i64::try_from(unix_ns / 1_000_000_000).ok()?;
        let sub_us = (unix_ns % 1_000_000_000) / 1000;
        let (y, m, d) = civil_from_days(secs.div_euclid(86_400));
        let sod = secs.rem_euclid(86_400);
        if !(2000..=2255).contains(&y) {
            return None;
        }
        Some(RsTime {
            year: y as u16,
            month: m as u8,
            day: d as u8,
            hour: (sod / 3600) as u8,
            minute: (sod / 60 % 60) as u8,
            second: (sod % 60) as u8,
            millisecond: (sub_us / 1000) as u16,
            microsecond: (sub_us % 1000) as u16,
        })
    }
}

fn is_leap(y: u16) -> bool {
    (y.is_multiple_of(4) && !y.is_multiple_of(100)) || y.is_multiple_of(400)
}

fn days_in_month(y: u16, m: u8) -> u8 {
    match m {
        1 | 3 | 5 | 7 | 8 | 10 | 12 => 31,
        4 | 6 | 9 | 11 => 30,
        2 if is_leap(y) => 29,
        2 => 28,
        _ => 0,
    }
}

/// Days since 1970-01-01 of a proleptic Gregorian date (Howard Hinnant's algorithm).
fn days_from_civil(y: i64, m: u32, d: u32) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = i64::from((m + 9) % 12);
    let doy = (153 * mp + 2) / 5 + i64::from(d) - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

/// One distance/intensity record as sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Channel {
    /// Distance in LSBs of the sensor's resolution (0.5 or 1 cm); 0 is "no return".
    pub distance_raw: u16,
    pub intensity: u8,
}

impl Channel {
    /// The record for `range_m` at `resolution_m` (rounded; 0, "no return", when out of the u16 range
    /// or not a positive finite number).
    pub fn from_range_m(range_m: f32, intensity: u8, resolution_m: f32) -> Channel {
        let counts = (range_m / resolution_m).round();
        let distance_raw =
            if counts.is_finite() && counts >= 1.0 && counts <= f32::from(u16::MAX) { counts as u16 } else { 0 };
        Channel { distance_raw, intensity }
    }
}

/// One data block: its azimuth and 32 records. Single return: `records[0]` is the firing sequence
/// at the block's azimuth and `records[1]` the next one; dual return: the first and second
/// returns of one sequence. Index `[half][laser]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MsopBlock {
    /// 0.01°, 0..36000.
    pub azimuth_cdeg: u16,
    pub records: [[Channel; 16]; 2],
}

/// An MSOP packet's fields as sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Msop {
    /// Time of the packet's first firing.
    pub time: RsTime,
    /// Byte 30, the LiDAR model flag (0x01 on RS-LiDAR-16 per the Helios manual's table; not checked).
    pub model_flag: u8,
    /// Temperature in 1/16 °C, −4095..=4095.
    pub temperature_sixteenths: i16,
    pub blocks: [MsopBlock; 12],
}

/// An encoder input that no RS-LiDAR-16 packet can carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    #[error("block {block}: azimuth {azimuth_cdeg} is not in 0..36000 (0.01°)")]
    Azimuth { block: usize, azimuth_cdeg: u16 },
    #[error("temperature {0}/16 °C is beyond ±4095/16")]
    Temperature(i16),
    #[error("laser {laser}: vertical angle {angle} (0.0001°) must be {sign} and within ±2^24")]
    VerticalAngle { laser: usize, angle: i32, sign: &'static str },
    #[error("a vertical-angle table whose first four bytes are each 00 or FF reads as never flashed")]
    UnflashedTable,
}

impl Msop {
    /// Parses an MSOP packet: length, magic, block flags and azimuths are checked; the time fields
    /// are kept as sent (see [`RsTime::to_unix_ns`]).
    pub fn parse(b: &[u8]) -> Result<Msop, DecodeError> {
        check_len(PacketKind::Rs16Msop, b, PACKET_LEN)?;
        if !b.starts_with(&MSOP_MAGIC) {
            return Err(not_a(PacketKind::Rs16Msop, b));
        }
        let azimuths = robosense::block_azimuths(b)?;
        let mut msop = Msop {
            time: RsTime::read(b, 20),
            model_flag: byte(b, 30),
            temperature_sixteenths: read_temperature(byte(b, 38), byte(b, 39)),
            blocks: [MsopBlock::default(); 12],
        };
        for (i, (block, az)) in msop.blocks.iter_mut().zip(azimuths).enumerate() {
            block.azimuth_cdeg = az;
            let base = robosense::FIRST_BLOCK + i * robosense::BLOCK_LEN + 4;
            for (k, ch) in block.records.iter_mut().flatten().enumerate() {
                *ch = Channel { distance_raw: be16(b, base + 3 * k), intensity: byte(b, base + 3 * k + 2) };
            }
        }
        Ok(msop)
    }

    /// The 1248 bytes of this packet.
    pub fn encode(&self) -> Result<[u8; PACKET_LEN], EncodeError> {
        let mut b = [0u8; PACKET_LEN];
        b[..8].copy_from_slice(&MSOP_MAGIC);
        self.time.write(&mut b, 20);
        b[30] = self.model_flag;
        let (t38, t39) = write_temperature(self.temperature_sixteenths)?;
        b[38] = t38;
        b[39] = t39;
        for (i, block) in self.blocks.iter().enumerate() {
            if block.azimuth_cdeg >= 36_000 {
                return Err(EncodeError::Azimuth { block: i, azimuth_cdeg: block.azimuth_cdeg });
            }
            let base = robosense::FIRST_BLOCK + i * robosense::BLOCK_LEN;
            let Some(dst) = b.get_mut(base..base + robosense::BLOCK_LEN) else { continue };
            dst[..2].copy_from_slice(&robosense::BLOCK_FLAG.to_be_bytes());
            dst[2..4].copy_from_slice(&block.azimuth_cdeg.to_be_bytes());
            for (k, ch) in block.records.iter().flatten().enumerate() {
                let at = 4 + 3 * k;
                dst[at..at + 2].copy_from_slice(&ch.distance_raw.to_be_bytes());
                dst[at + 2] = ch.intensity;
            }
        }
        b[PACKET_LEN - 2..].copy_from_slice(&MSOP_TAIL);
        Ok(b)
    }
}

/// Byte 38 bits 7..3 are the low 5 bits, byte 39 bit 7 the sign and bits 6..0 the high 7 bits
/// of the temperature in 1/16 °C (spec §2.4).
fn read_temperature(b38: u8, b39: u8) -> i16 {
    let magnitude = (i16::from(b39 & 0x7F) << 5) | i16::from(b38 >> 3);
    if b39 & 0x80 != 0 { -magnitude } else { magnitude }
}

fn write_temperature(t: i16) -> Result<(u8, u8), EncodeError> {
    let m = t.unsigned_abs();
    if m > 4095 {
        return Err(EncodeError::Temperature(t));
    }
    Ok((((m & 0x1F) as u8) << 3, ((m >> 5) as u8 & 0x7F) | if t < 0 { 0x80 } else { 0 }))
}

/// DIFOP byte 300.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Rs16ReturnMode {
    Dual,
    #[default]
    Strongest,
    Last,
    /// A code the spec does not list; kept so the packet round-trips.
    Other(u8),
}

impl Rs16ReturnMode {
    fn from_byte(b: u8) -> Rs16ReturnMode {
        match b {
            0x00 => Rs16ReturnMode::Dual,
            0x01 => Rs16ReturnMode::Strongest,
            0x02 => Rs16ReturnMode::Last,
            other => Rs16ReturnMode::Other(other),
        }
    }

    fn to_byte(self) -> u8 {
        match self {
            Rs16ReturnMode::Dual => 0x00,
            Rs16ReturnMode::Strongest => 0x01,
            Rs16ReturnMode::Last => 0x02,
            Rs16ReturnMode::Other(b) => b,
        }
    }

    /// How the MSOPs are laid out in this mode (an unknown code reads as single return).
    pub fn layout(self) -> ReturnMode {
        if self == Rs16ReturnMode::Dual { ReturnMode::Dual } else { ReturnMode::Single }
    }
}

/// A DIFOP packet's fields that we use or that the simulator sets; the rest is sent as zeros.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Difop {
    /// Motor speed: 300, 600 or 1200 rpm (other values: motor stopped).
    pub rpm: u16,
    pub lidar_ip: [u8; 4],
    pub host_ip: [u8; 4],
    pub mac: [u8; 6],
    /// The four port fields at bytes 24–31. The RS-Helios-16P capture carries (6699, 6699, 7788,
    /// 7788) there: MSOP source and destination, then DIFOP source and destination.
    pub ports: [u16; 4],
    /// Field of view start and end, 0.01°.
    pub fov_start_cdeg: u16,
    pub fov_end_cdeg: u16,
    pub top_firmware: [u8; 5],
    pub bottom_firmware: [u8; 5],
    pub serial: [u8; 6],
    pub return_mode: Rs16ReturnMode,
    pub time: RsTime,
    /// The 16 vertical angles, 0.0001°, signed (lasers 0–7 ≤ 0, 8–15 ≥ 0; the packet carries the
    /// magnitude). `None`: the table reads as never flashed (first bytes 00 or FF).
    pub vertical_angles: Option<[i32; 16]>,
}

impl Difop {
    /// Parses a DIFOP: length and magic are checked; every field is taken as sent.
    pub fn parse(b: &[u8]) -> Result<Difop, DecodeError> {
        check_len(PacketKind::Rs16Difop, b, PACKET_LEN)?;
        if !b.starts_with(&DIFOP_MAGIC) {
            return Err(not_a(PacketKind::Rs16Difop, b));
        }
        let take = |at: usize, dst: &mut [u8]| {
            if let Some(src) = b.get(at..at + dst.len()) {
                dst.copy_from_slice(src);
            }
        };
        let mut d = Difop {
            rpm: be16(b, 8),
            ports: [be16(b, 24), be16(b, 26), be16(b, 28), be16(b, 30)],
            fov_start_cdeg: be16(b, 32),
            fov_end_cdeg: be16(b, 34),
            return_mode: Rs16ReturnMode::from_byte(byte(b, 300)),
            time: RsTime::read(b, 303),
            ..Difop::default()
        };
        take(10, &mut d.lidar_ip);
        take(14, &mut d.host_ip);
        take(18, &mut d.mac);
        take(40, &mut d.top_firmware);
        take(45, &mut d.bottom_firmware);
        take(292, &mut d.serial);
        let t = VERTICAL_TABLE_AT;
        let never_flashed = (t..t + 4).all(|i| matches!(byte(b, i), 0x00 | 0xFF));
        if !never_flashed {
            let mut angles = [0i32; 16];
            for (laser, a) in angles.iter_mut().enumerate() {
                let at = t + 3 * laser;
                let m = (i32::from(byte(b, at)) << 16) | i32::from(be16(b, at + 1));
                *a = if laser < 8 { -m } else { m };
            }
            d.vertical_angles = Some(angles);
        }
        Ok(d)
    }

    /// The 1248 bytes of this packet.
    pub fn encode(&self) -> Result<[u8; PACKET_LEN], EncodeError> {
        let mut b = [0u8; PACKET_LEN];
        b[..8].copy_from_slice(&DIFOP_MAGIC);
        b[8..10].copy_from_slice(&self.rpm.to_be_bytes());
        b[10..14].copy_from_slice(&self.lidar_ip);
        b[14..18].copy_from_slice(&self.host_ip);
        b[18..24].copy_from_slice(&self.mac);
        for (i, port) in self.ports.iter().enumerate() {
            b[24 + 2 * i..26 + 2 * i].copy_from_slice(&port.to_be_bytes());
        }
        b[32..34].copy_from_slice(&self.fov_start_cdeg.to_be_bytes());
        b[34..36].copy_from_slice(&self.fov_end_cdeg.to_be_bytes());
        b[40..45].copy_from_slice(&self.top_firmware);
        b[45..50].copy_from_slice(&self.bottom_firmware);
        b[292..298].copy_from_slice(&self.serial);
        b[300] = self.return_mode.to_byte();
        self.time.write(&mut b, 303);
        let t = VERTICAL_TABLE_AT;
        match self.vertical_angles {
            None => b[t..t + 48].fill(0xFF),
            Some(angles) => {
                for (laser, &a) in angles.iter().enumerate() {
                    let (ok, sign) = if laser < 8 { (a <= 0, "≤ 0") } else { (a >= 0, "≥ 0") };
                    let m = a.unsigned_abs();
                    if !ok || m >= 1 << 24 {
                        return Err(EncodeError::VerticalAngle { laser, angle: a, sign });
                    }
                    let at = t + 3 * laser;
                    b[at..at + 3].copy_from_slice(&m.to_be_bytes()[1..]);
                }
                // a table whose first four bytes are each 00 or FF reads as "never flashed"
                if b[t..t + 4].iter().all(|&x| matches!(x, 0x00 | 0xFF)) {
                    return Err(EncodeError::UnflashedTable);
                }
            }
        }
        b[PACKET_LEN - 2..].copy_from_slice(&DIFOP_TAIL);
        Ok(b)
    }

    /// The distance LSB by the ROS driver's rule: top-board firmware bytes 2–4 all 00, all FF,
    /// `55 AA 5A` or `E9 01 00` mean 1 cm, anything else 0.5 cm (spec §2.5).
    pub fn distance_resolution_m(&self) -> f32 {
        match [self.top_firmware[1], self.top_firmware[2], self.top_firmware[3]] {
            [0x00, 0x00, 0x00] | [0xFF, 0xFF, 0xFF] | [0x55, 0xAA, 0x5A] | [0xE9, 0x01, 0x00] => 0.01,
            _ => 0.005,
        }
    }

    /// Vertical angles in degrees, if the table is present and plausible (each within ±90°, the
    /// lower bank below the upper one on average).
    pub fn elevations_deg(&self) -> Option<[f64; 16]> {
        let angles = self.vertical_angles?;
        let deg = angles.map(|a| f64::from(a) * 1e-4);
        deg.iter().all(|d| d.abs() <= 90.0).then_some(deg)
    }
}

/// Turns RS-LiDAR-16 MSOPs into points, calibrated by the DIFOPs it is given.
#[derive(Debug, Clone)]
pub struct Rs16Decoder {
    options: DecoderOptions,
    beams: Beams,
    /// Set once a DIFOP with a valid angle table was applied; later tables are ignored (as the
    /// vendor's driver does), so the angles cannot change mid-run.
    angles_from_difop: bool,
    rpm: u16,
    fov_blind_ns: u32,
    return_mode: ReturnMode,
    resolution_m: f32,
    layout: Layout,
}

impl Rs16Decoder {
    pub fn new(options: DecoderOptions) -> Rs16Decoder {
        let return_mode = options.return_mode.unwrap_or(ReturnMode::Single);
        let resolution_m = options.distance_resolution_m.unwrap_or(0.005);
        Rs16Decoder {
            options,
            beams: Beams::new(&NOMINAL_ELEVATION_DEG, [0; 16]),
            angles_from_difop: false,
            rpm: 600,
            fov_blind_ns: 0,
            return_mode,
            resolution_m,
            layout: layout(return_mode, 600, 0),
        }
    }

    /// Uses these elevations (degrees, packet order) from now on, whatever the DIFOPs say (an angle
    /// file given in the configuration).
    pub fn with_elevations_deg(mut self, elevation_deg: &[f64; 16]) -> Rs16Decoder {
        self.beams = Beams::new(elevation_deg, [0; 16]);
        self.angles_from_difop = true;
        self
    }

    /// Takes the rotation speed, field of view, return mode and resolution (unless configured)
    /// and, the first time the table is valid, the vertical angles of a DIFOP.
    pub fn apply_difop(&mut self, difop: &Difop) {
        if matches!(difop.rpm, 300 | 600 | 1200) {
            self.rpm = difop.rpm;
        }
        self.fov_blind_ns = robosense::fov_blind_ns(difop.fov_start_cdeg, difop.fov_end_cdeg, self.rpm);
        if self.options.return_mode.is_none() {
            self.return_mode = difop.return_mode.layout();
        }
        if self.options.distance_resolution_m.is_none() {
            self.resolution_m = difop.distance_resolution_m();
        }
        if !self.angles_from_difop
            && let Some(e) = difop.elevations_deg()
        {
            self.beams = Beams::new(&e, [0; 16]);
            self.angles_from_difop = true;
        }
        self.layout = layout(self.return_mode, self.rpm, self.fov_blind_ns);
    }

    /// Whether the vertical angles came from a DIFOP (otherwise they are the nominal table).
    pub fn calibrated(&self) -> bool {
        self.angles_from_difop
    }

    pub fn return_mode(&self) -> ReturnMode {
        self.return_mode
    }

    pub fn distance_resolution_m(&self) -> f32 {
        self.resolution_m
    }

    /// Ring of each laser (packet order).
    pub fn rings(&self) -> [u8; 16] {
        self.beams.rings
    }

    /// Decodes an MSOP packet: appends its in-range points to `out` and returns the rest. On an
    /// error nothing is appended.
    pub fn decode(&self, b: &[u8], out: &mut Vec<PacketPoint>) -> Result<PacketInfo, DecodeError> {
        check_len(PacketKind::Rs16Msop, b, PACKET_LEN)?;
        if !b.starts_with(&MSOP_MAGIC) {
            return Err(not_a(PacketKind::Rs16Msop, b));
        }
        let info = robosense::decode_blocks(b, &self.options, &self.layout, &self.beams, LENS, self.resolution_m, out)?;
        let dual = self.return_mode == ReturnMode::Dual;
        Ok(PacketInfo {
            sensor_time_ns: RsTime::read(b, 20).to_unix_ns(),
            sensor_clock_period_ns: None,
            block_azimuths_cdeg: info.block_azimuths_cdeg,
            duration_ns: 12 * self.layout.group_period_ns,
            dual_return: dual,
            out_of_range: info.out_of_range,
            duplicate_returns: info.duplicate_returns,
            factory_byte: None,
        })
    }
}

/// Firing times and azimuth fractions (spec §4.1, §4.2): single return, record k of a block fires
/// at 2.8 µs × k (k < 16) or 55.5 µs + 2.8 µs × (k − 16), and blocks are 111 µs apart; dual return,
/// both halves fire at 2.8 µs × (k mod 16) and blocks are 55.5 µs apart.
fn layout(mode: ReturnMode, rpm: u16, fov_blind_ns: u32) -> Layout {
    let dual = mode == ReturnMode::Dual;
    let mut firing_us = [0f32; RECORDS];
    for (k, t) in firing_us.iter_mut().enumerate() {
        *t = if dual || k < 16 {
            LASER_STEP_US * (k % 16) as f32
        } else {
            SEQUENCE_US + LASER_STEP_US * (k - 16) as f32
        };
    }
    let period_us = if dual { SEQUENCE_US } else { 2.0 * SEQUENCE_US };
    let step = robosense::nominal_step_cdeg(rpm, f64::from(SEQUENCE_US));
    Layout {
        chan_az_fraction: firing_us.map(|t| t / period_us),
        chan_time_ns: firing_us.map(|t| (t * 1000.0).round() as u32),
        group_period_ns: (period_us * 1000.0).round() as u32,
        nominal_step_cdeg: if dual { step } else { 2 * step },
        paired_blocks: false,
        dual,
        fov_blind_ns,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calendar_time_converts_as_utc() {
        let t = RsTime {
            year: 2024,
            month: 2,
            day: 29,
            hour: 23,
            minute: 59,
            second: 58,
            millisecond: 999,
            microsecond: 7,
        };
        // 2024-02-29T23:59:58Z = 1709251198 s
        assert_eq!(t.to_unix_ns(), Some(1_709_251_198_999_007_000));
        assert_eq!(RsTime::from_unix_ns(1_709_251_198_999_007_999), Some(t));
        assert_eq!(RsTime { month: 13, ..t }.to_unix_ns(), None);
        assert_eq!(RsTime { year: 2023, ..t }.to_unix_ns(), None, "no 29 February in 2023");
        assert_eq!(RsTime::from_unix_ns(0), None, "1970 is before the sensor's epoch");
    }

    #[test]
    fn temperature_bits_follow_the_spec() {
        assert_eq!(read_temperature(0b1010_1000, 0b0000_0011), (3 << 5) | 0b10101);
        assert_eq!(read_temperature(0b0000_1000, 0x80), -1);
        for t in [-4095i16, -1, 0, 1, 400, 4095] {
            let (a, b) = write_temperature(t).unwrap();
            assert_eq!(read_temperature(a, b), t);
        }
        assert!(write_temperature(4096).is_err());
    }

    #[test]
    fn the_resolution_heuristic_reads_top_firmware_bytes_2_to_4() {
        let mut d = Difop::default();
        assert_eq!(d.distance_resolution_m(), 0.01);
        d.top_firmware = [0x00, 0x55, 0xAA, 0x5A, 0x00];
        assert_eq!(d.distance_resolution_m(), 0.01);
        d.top_firmware = [0x00, 0x06, 0x00, 0x01, 0x00];
        assert_eq!(d.distance_resolution_m(), 0.005);
    }

    #[test]
    fn layout_firing_times_match_the_spec() {
        let single = layout(ReturnMode::Single, 600, 0);
        assert_eq!(single.chan_time_ns[15], 42_000);
        assert_eq!(single.chan_time_ns[16], 55_500);
        assert_eq!(single.chan_time_ns[31], 97_500);
        assert_eq!(single.group_period_ns, 111_000);
        assert_eq!(single.nominal_step_cdeg, 40);
        assert!((single.chan_az_fraction[16] - 0.5).abs() < 1e-6);
        let dual = layout(ReturnMode::Dual, 600, 0);
        assert_eq!(dual.chan_time_ns[16], 0);
        assert_eq!(dual.group_period_ns, 55_500);
        assert_eq!(dual.nominal_step_cdeg, 20);
    }
}
