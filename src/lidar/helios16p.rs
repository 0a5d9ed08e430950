//! RoboSense RS-Helios-16P: the RS-LiDAR-16's 1248-byte framing, `FF EE` blocks and DIFOP magic,
//! with its own MSOP header, timing, resolution and DIFOP layout. Facts read from the real capture
//! in `fixtures/lidar/helios16p/` (see its README) and from the layout tier4/nebula decodes it with.
//!
//! ```text
//! MSOP  0 magic 55 AA 05 5A | 4 protocol version | 8 packet counters | 16 reserved, range resolution
//!      18 angle-interval count | 20 UTC seconds u48 BE | 26 microseconds u32 BE | 30 reserved(12)
//!      42 12 × block [FF EE | azimuth 0.01° | 32 × (distance 0.25 cm, intensity)] | 1242 tail(6)
//! DIFOP 0 magic A5 FF 00 5A 11 11 55 55 | 8 rpm | 10 IPs, MAC, ports | 32 FOV | 300 return mode
//!      468 32 × vertical angle (sign byte 0/1, u16 BE 0.01°) | 564 32 × horizontal offset (same)
//! ```
//!
//! Distances are 0.25 cm per LSB, the lens offset Rx is 34.98 mm. The 16 lasers have a horizontal
//! offset each (±4°), added to the interpolated azimuth before the point is placed; the lens term
//! uses the azimuth before that offset. Records 0–15 and 16–31 of a block are the 16 lasers twice;
//! a block is 55.56 µs and its azimuth step 0.2° at 600 rpm, and record k's azimuth is the block's
//! plus the step × (firing time of k / 111.12 µs), its time the firing time of k (the firing table
//! below). The second half's firing times (55.56–99.46 µs) overlap the next block's, which the
//! capture's 666 µs per 12-block packet contradicts; they are the vendor driver's, kept so that our
//! times equal the reference's, and uncertain by up to one block (55 µs: 0.06 mm at 1 m/s).
//! Return modes (DIFOP byte 300): 0x00 dual (blocks in pairs of first/second return), 0x04
//! strongest, 0x05 last, 0x06 nearest.

use super::robosense::{self, Beams, Layout, Lens, RECORDS};
use super::rs16::{DIFOP_MAGIC, PACKET_LEN};
use super::{
    DecodeError, DecoderOptions, PacketInfo, PacketKind, PacketPoint, ReturnMode, be16, byte, check_len, not_a,
};

pub const MSOP_MAGIC: [u8; 4] = [0x55, 0xAA, 0x05, 0x5A];
pub const DISTANCE_RESOLUTION_M: f32 = 0.0025;
const LENS: Lens = Lens { rx_m: 0.034_98, rz_m: 0.0 };
/// One firing group (block) every 55.56 µs.
const BLOCK_US: f32 = 55.56;
/// Firing time of each record after its block's first firing (µs).
const FIRING_US: [f32; 32] = [
    0.00, 3.15, 6.30, 9.45, 13.26, 17.08, 20.56, 23.71, 26.53, 27.77, 31.49, 32.73, 36.46, 38.94, 41.42, 43.91, 55.56,
    58.70, 61.85, 65.00, 68.82, 72.64, 76.12, 79.27, 82.08, 83.32, 87.05, 88.29, 92.01, 94.50, 96.98, 99.46,
];
const VERTICAL_AT: usize = 468;
const HORIZONTAL_AT: usize = 564;

/// Nominal angles of the 16 lasers, (elevation, horizontal offset) in degrees: nebula's
/// `RobosenseHelios16P.csv`, which equals the DIFOP of the captured unit.
pub const NOMINAL_ANGLES_DEG: [(f64, f64); 16] = [
    (14.94, -4.05),
    (13.03, 3.61),
    (10.92, -4.00),
    (8.90, 3.58),
    (6.96, -3.97),
    (5.46, 3.56),
    (3.98, -3.96),
    (2.67, 3.55),
    (1.33, -3.95),
    (0.0, 3.55),
    (-1.33, -3.95),
    (-2.67, 3.55),
    (-3.96, -3.96),
    (-5.23, 3.56),
    (-6.63, -3.97),
    (-8.01, 3.57),
];

/// DIFOP byte 300 of the Helios family.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeliosReturnMode {
    Dual,
    Strongest,
    Last,
    Nearest,
    Other(u8),
}

impl HeliosReturnMode {
    fn from_byte(b: u8) -> HeliosReturnMode {
        match b {
            0x00 => HeliosReturnMode::Dual,
            0x04 => HeliosReturnMode::Strongest,
            0x05 => HeliosReturnMode::Last,
            0x06 => HeliosReturnMode::Nearest,
            other => HeliosReturnMode::Other(other),
        }
    }

    pub fn layout(self) -> ReturnMode {
        if self == HeliosReturnMode::Dual { ReturnMode::Dual } else { ReturnMode::Single }
    }
}

/// The Helios DIFOP fields we use.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeliosDifop {
    pub rpm: u16,
    pub lidar_ip: [u8; 4],
    pub host_ip: [u8; 4],
    pub ports: [u16; 4],
    pub fov_start_cdeg: u16,
    pub fov_end_cdeg: u16,
    pub return_mode: HeliosReturnMode,
    /// (elevation, horizontal offset) of lasers 0–15 in 0.01°, if the table is valid (sign bytes
    /// 0 or 1, each angle within ±90°).
    pub angles_cdeg: Option<[(i32, i32); 16]>,
}

/// A signed angle (sign byte 0: +, 1: −; 0xFF: not flashed) at `at`, 0.01°.
fn signed_angle(b: &[u8], at: usize) -> Option<i32> {
    let v = i32::from(be16(b, at + 1));
    let v = match byte(b, at) {
        0x00 => v,
        0x01 => -v,
        _ => return None,
    };
    (-9000..9000).contains(&v).then_some(v)
}

/// Whether a DIFOP-magic packet has the Helios layout: a Helios return-mode code, or a valid,
/// non-empty angle table at byte 468.
pub(crate) fn looks_like_helios_difop(b: &[u8]) -> bool {
    if matches!(byte(b, 300), 0x04..=0x06) {
        return true;
    }
    let table_valid = (0..32).all(|i| signed_angle(b, VERTICAL_AT + 3 * i).is_some());
    let nonzero = b.get(VERTICAL_AT..VERTICAL_AT + 96).is_some_and(|t| t.iter().any(|&x| x != 0));
    table_valid && nonzero
}

impl HeliosDifop {
    pub fn parse(b: &[u8]) -> Result<HeliosDifop, DecodeError> {
        check_len(PacketKind::Helios16pDifop, b, PACKET_LEN)?;
        if !b.starts_with(&DIFOP_MAGIC) {
            return Err(not_a(PacketKind::Helios16pDifop, b));
        }
        let ip = |at: usize| [byte(b, at), byte(b, at + 1), byte(b, at + 2), byte(b, at + 3)];
        let mut angles = [(0, 0); 16];
        let mut valid = true;
        for (i, a) in angles.iter_mut().enumerate() {
            match (signed_angle(b, VERTICAL_AT + 3 * i), signed_angle(b, HORIZONTAL_AT + 3 * i)) {
                (Some(v), Some(h)) => *a = (v, h),
                _ => valid = false,
            }
        }
        Ok(HeliosDifop {
            rpm: be16(b, 8),
            lidar_ip: ip(10),
            host_ip: ip(14),
            ports: [be16(b, 24), be16(b, 26), be16(b, 28), be16(b, 30)],
            fov_start_cdeg: be16(b, 32),
            fov_end_cdeg: be16(b, 34),
            return_mode: HeliosReturnMode::from_byte(byte(b, 300)),
            angles_cdeg: valid.then_some(angles),
        })
    }
}

/// Turns RS-Helios-16P MSOPs into points.
#[derive(Debug, Clone)]
pub struct Helios16pDecoder {
    options: DecoderOptions,
    beams: Beams,
    angles_locked: bool,
    rpm: u16,
    fov_blind_ns: u32,
    return_mode: ReturnMode,
    layout: Layout,
}

impl Helios16pDecoder {
    pub fn new(options: DecoderOptions) -> Helios16pDecoder {
        let return_mode = options.return_mode.unwrap_or(ReturnMode::Single);
        let angles = NOMINAL_ANGLES_DEG.map(|(v, h)| ((v * 100.0).round() as i32, (h * 100.0).round() as i32));
        Helios16pDecoder {
            options,
            beams: beams_cdeg(&angles),
            angles_locked: false,
            rpm: 600,
            fov_blind_ns: 0,
            return_mode,
            layout: layout(return_mode, 600, 0),
        }
    }

    /// Uses these angles ((elevation, horizontal offset) per laser, 0.01°) from now on, whatever
    /// the DIFOPs say (an angle file given in the configuration).
    pub fn with_angles_cdeg(mut self, angles: &[(i32, i32); 16]) -> Helios16pDecoder {
        self.beams = beams_cdeg(angles);
        self.angles_locked = true;
        self
    }

    pub fn apply_difop(&mut self, d: &HeliosDifop) {
        if matches!(d.rpm, 300 | 600 | 1200) {
            self.rpm = d.rpm;
        }
        self.fov_blind_ns = robosense::fov_blind_ns(d.fov_start_cdeg, d.fov_end_cdeg, self.rpm);
        if self.options.return_mode.is_none() {
            self.return_mode = d.return_mode.layout();
        }
        if !self.angles_locked
            && let Some(a) = d.angles_cdeg
        {
            self.beams = beams_cdeg(&a);
            self.angles_locked = true;
        }
        self.layout = layout(self.return_mode, self.rpm, self.fov_blind_ns);
    }

    pub fn return_mode(&self) -> ReturnMode {
        self.return_mode
    }

    pub fn decode(&self, b: &[u8], out: &mut Vec<PacketPoint>) -> Result<PacketInfo, DecodeError> {
        check_len(PacketKind::Helios16pMsop, b, PACKET_LEN)?;
        if !b.starts_with(&MSOP_MAGIC) {
            return Err(not_a(PacketKind::Helios16pMsop, b));
        }
        let resolution_m = self.options.distance_resolution_m.unwrap_or(DISTANCE_RESOLUTION_M);
        let info = robosense::decode_blocks(b, &self.options, &self.layout, &self.beams, LENS, resolution_m, out)?;
        let seconds = (u64::from(be16(b, 20)) << 32) | (u64::from(be16(b, 22)) << 16) | u64::from(be16(b, 24));
        let micros = (u64::from(be16(b, 26)) << 16) | u64::from(be16(b, 28));
        let sensor_time_ns = if micros < 1_000_000 {
            seconds.checked_mul(1_000_000_000).and_then(|s| s.checked_add(micros * 1000))
        } else {
            None
        };
        let groups = if self.layout.paired_blocks { 6 } else { 12 };
        Ok(PacketInfo {
            sensor_time_ns,
            sensor_clock_period_ns: None,
            block_azimuths_cdeg: info.block_azimuths_cdeg,
            duration_ns: groups * self.layout.group_period_ns,
            dual_return: self.return_mode == ReturnMode::Dual,
            out_of_range: info.out_of_range,
            duplicate_returns: info.duplicate_returns,
            factory_byte: None,
        })
    }
}

fn beams_cdeg(angles: &[(i32, i32); 16]) -> Beams {
    Beams::new(&angles.map(|(v, _)| f64::from(v) * 0.01), angles.map(|(_, h)| h))
}

/// Single return: blocks 55.56 µs apart, record k at azimuth fraction FIRING_US[k] / 111.12 µs.
/// Dual return: pairs of blocks per 55.56 µs firing, fraction FIRING_US[k mod 16] / 55.56 µs.
fn layout(mode: ReturnMode, rpm: u16, fov_blind_ns: u32) -> Layout {
    let dual = mode == ReturnMode::Dual;
    let mut fraction = [0f32; RECORDS];
    let mut time_ns = [0u32; RECORDS];
    for k in 0..RECORDS {
        let t = if dual { FIRING_US[k % 16] } else { FIRING_US[k] };
        fraction[k] = if dual { t / BLOCK_US } else { t / (BLOCK_US * 2.0) };
        time_ns[k] = (t * 1000.0).round() as u32;
    }
    Layout {
        chan_az_fraction: fraction,
        chan_time_ns: time_ns,
        group_period_ns: (BLOCK_US * 1000.0).round() as u32,
        nominal_step_cdeg: robosense::nominal_step_cdeg(rpm, f64::from(BLOCK_US)),
        paired_blocks: dual,
        dual,
        fov_blind_ns,
    }
}

/// Reads a RoboSense angle file: one line per laser, `elevation[,horizontal offset]` in degrees
/// (the format of nebula's and the ROS driver's `angle.csv`). Angles are rounded to 0.01°.
pub fn parse_angle_csv(text: &str) -> Result<[(i32, i32); 16], String> {
    let mut angles = [(0, 0); 16];
    let mut n = 0;
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let mut fields = line.split(',').map(str::trim);
        let parse = |f: Option<&str>, what: &str| -> Result<i32, String> {
            let v: f64 = f.unwrap_or("0").parse().map_err(|_| format!("line {}: {what} is not a number", i + 1))?;
            if !v.is_finite() || v.abs() > 90.0 {
                return Err(format!("line {}: {what} {v} is not within ±90°", i + 1));
            }
            Ok((v * 100.0).round() as i32)
        };
        let v = parse(fields.next(), "elevation")?;
        let h = parse(fields.next(), "horizontal offset")?;
        let slot = angles.get_mut(n).ok_or_else(|| format!("line {}: more than 16 lasers", i + 1))?;
        *slot = (v, h);
        n += 1;
    }
    if n == 16 { Ok(angles) } else { Err(format!("{n} lasers, expected 16")) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_angle_file_of_nebula_reads_as_the_nominal_table() {
        let csv = "14.94,-4.05\t\n13.03,3.61\n10.92,-4.00\n8.90,3.58\n6.96,-3.97\n5.46,3.56\n3.98,-3.96\n\
                   2.67,3.55\n1.33,-3.95\n0,3.55\n-1.33,-3.95\n-2.67,3.55\n-3.96,-3.96\n-5.23,3.56\n-6.63,-3.97\n-8.01,3.57";
        let a = parse_angle_csv(csv).unwrap();
        assert_eq!(a[3], (890, 358));
        assert_eq!(a, NOMINAL_ANGLES_DEG.map(|(v, h)| ((v * 100.0).round() as i32, (h * 100.0).round() as i32)));
        assert!(parse_angle_csv("1,2\n").unwrap_err().contains("1 lasers"));
        assert!(parse_angle_csv("x\n").unwrap_err().contains("line 1"));
    }

    #[test]
    fn a_dual_return_packet_pairs_blocks_and_drops_repeated_second_returns() {
        let mut b = vec![0u8; PACKET_LEN];
        b[..4].copy_from_slice(&MSOP_MAGIC);
        b[20..26].copy_from_slice(&[0, 0, 0x65, 0x5F, 0x1E, 0x00]);
        for blk in 0..12 {
            let at = 42 + 100 * blk;
            b[at..at + 2].copy_from_slice(&[0xFF, 0xEE]);
            b[at + 2..at + 4].copy_from_slice(&(1000 + 20 * (blk / 2) as u16).to_be_bytes());
            for k in 0..32 {
                // second returns (odd blocks) repeat the first on even records
                let raw: u16 = if blk % 2 == 1 && k % 2 == 1 { 3000 } else { 2000 };
                b[at + 4 + 3 * k..at + 6 + 3 * k].copy_from_slice(&raw.to_be_bytes());
            }
        }
        let d =
            Helios16pDecoder::new(DecoderOptions { return_mode: Some(ReturnMode::Dual), ..DecoderOptions::default() });
        let mut out = Vec::new();
        let info = d.decode(&b, &mut out).unwrap();
        assert_eq!(info.duplicate_returns, 6 * 16);
        assert_eq!(out.len(), 384 - 96);
        assert_eq!(info.duration_ns, 6 * 55_560);
        assert_eq!(info.sensor_time_ns, Some(0x655F_1E00 * 1_000_000_000));
        for p in out.iter().filter(|p| p.return_index == 1) {
            let first = out
                .iter()
                .find(|q| q.block + 1 == p.block && q.laser == p.laser && q.time_offset_ns == p.time_offset_ns);
            let first = first.expect("a first return of the same firing");
            assert!((p.range_m - first.range_m - 2.5).abs() < 1e-3);
        }
    }

    #[test]
    fn signed_angles_use_a_sign_byte() {
        assert_eq!(signed_angle(&[0x01, 0x01, 0x95], 0), Some(-405));
        assert_eq!(signed_angle(&[0x00, 0x05, 0xd6], 0), Some(1494));
        assert_eq!(signed_angle(&[0xFF, 0xFF, 0xFF], 0), None);
        assert_eq!(signed_angle(&[0x00, 0xFF, 0xFF], 0), None);
    }
}
