//! What the RoboSense mechanical LiDARs share: 12 data blocks of 100 bytes from byte 42 of a
//! 1248-byte packet, each `FF EE`, a big-endian azimuth in 0.01° and 32 records of (distance u16 BE,
//! intensity u8); azimuth interpolation between blocks; polar → XYZ with the lens offset.
//!
//! ```text
//! block:  FF EE | azimuth u16 BE | 32 × [ distance u16 BE | intensity u8 ]      (100 bytes)
//! ```
//!
//! The model modules ([`super::rs16`], [`super::helios16p`]) give the firing times of the 32
//! records, the block period and the lens offset; this module does the rest. Azimuths stay
//! integers in 0.01°, truncated after interpolation as RoboSense's `rs_driver` does, so a point
//! lands on the same 0.01° step as in the vendor's driver (at 150 m one step is 2.6 cm).

use super::trig::{SinCos, wrap_cdeg};
use super::{DecodeError, DecoderOptions, PacketPoint, be16, byte};

pub(crate) const BLOCKS: usize = 12;
pub(crate) const RECORDS: usize = 32;
pub(crate) const FIRST_BLOCK: usize = 42;
pub(crate) const BLOCK_LEN: usize = 100;
pub(crate) const BLOCK_FLAG: u16 = 0xFFEE;

/// A gap between blocks larger than this (0.01°) is a field-of-view blind zone or a glitch.
const MAX_BLOCK_GAP_CDEG: i32 = 100;

/// Timing of one model in one return mode.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Layout {
    /// Fraction of the azimuth step to the next firing group at which each record fires.
    pub chan_az_fraction: [f32; RECORDS],
    /// Firing time of each record after its block's first firing.
    pub chan_time_ns: [u32; RECORDS],
    /// Time from one firing group (a block, or a pair of blocks when `paired`) to the next.
    pub group_period_ns: u32,
    /// Azimuth step from one firing group to the next at the current speed, 0.01°; used for the
    /// last group of a packet and across blind zones.
    pub nominal_step_cdeg: i32,
    /// Dual return laid out as pairs of blocks (2k: first return, 2k+1: second, same firing),
    /// rather than as the two halves of each block.
    pub paired_blocks: bool,
    /// Both halves of a block (or both blocks of a pair) are returns of the same firing.
    pub dual: bool,
    /// Time spent crossing the blind part of a restricted field of view.
    pub fov_blind_ns: u32,
}

/// The 16 beams: elevation and horizontal offset per laser, with what follows from them.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Beams {
    pub cos_el: [f32; 16],
    pub sin_el: [f32; 16],
    pub horiz_offset_cdeg: [i32; 16],
    pub rings: [u8; 16],
}

impl Beams {
    /// From elevations in degrees and horizontal offsets in 0.01°.
    pub fn new(elevation_deg: &[f64; 16], horiz_offset_cdeg: [i32; 16]) -> Beams {
        let mut b = Beams { cos_el: [0.0; 16], sin_el: [0.0; 16], horiz_offset_cdeg, rings: [0; 16] };
        for (i, e) in elevation_deg.iter().enumerate() {
            let (s, c) = e.to_radians().sin_cos();
            b.sin_el[i] = s as f32;
            b.cos_el[i] = c as f32;
        }
        b.rings = super::rings_from_elevations(elevation_deg);
        b
    }
}

/// Lens centre offset of the optical centre from the rotation axis (RoboSense's Rx, Rz).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Lens {
    pub rx_m: f32,
    pub rz_m: f32,
}

/// What decoding the blocks found besides the points.
pub(crate) struct BlocksInfo {
    pub block_azimuths_cdeg: [u16; BLOCKS],
    pub out_of_range: u16,
    pub duplicate_returns: u16,
}

/// The azimuth step and time of each block: interpolation needs the step to the next firing
/// group; the last one (and a jump over a blind zone) takes the nominal step.
fn steps(az: &[u16; BLOCKS], layout: &Layout) -> ([i32; BLOCKS], [u32; BLOCKS]) {
    let mut delta = [layout.nominal_step_cdeg; BLOCKS];
    let mut time = [0u32; BLOCKS];
    let stride = if layout.paired_blocks { 2 } else { 1 };
    let mut t = 0u32;
    let mut b = 0;
    while b < BLOCKS {
        let next = az.get(b + stride).copied();
        let mut step_ns = layout.group_period_ns;
        let d = match next {
            Some(n) => {
                let mut d = i32::from(n) - i32::from(az.get(b).copied().unwrap_or(0));
                if d < 0 {
                    d += 36_000;
                }
                if d > MAX_BLOCK_GAP_CDEG {
                    step_ns = layout.fov_blind_ns.max(layout.group_period_ns);
                    layout.nominal_step_cdeg
                } else {
                    d
                }
            }
            None => layout.nominal_step_cdeg,
        };
        for i in b..(b + stride).min(BLOCKS) {
            if let (Some(dd), Some(tt)) = (delta.get_mut(i), time.get_mut(i)) {
                *dd = d;
                *tt = t;
            }
        }
        t = t.saturating_add(step_ns);
        b += stride;
    }
    (delta, time)
}

/// Checks the 12 block flags and azimuths of a packet whose length was checked.
pub(crate) fn block_azimuths(packet: &[u8]) -> Result<[u16; BLOCKS], DecodeError> {
    let mut az = [0u16; BLOCKS];
    for (b, a) in az.iter_mut().enumerate() {
        let at = FIRST_BLOCK + b * BLOCK_LEN;
        let flag = be16(packet, at);
        if flag != BLOCK_FLAG {
            return Err(DecodeError::BadBlockFlag { block: b as u8, flag });
        }
        *a = be16(packet, at + 2);
        if *a >= 36_000 {
            return Err(DecodeError::BadAzimuth { block: b as u8, azimuth_cdeg: *a });
        }
    }
    Ok(az)
}

/// Decodes the 12 blocks of a 1248-byte packet (length checked by the caller) into `out`. On an
/// error nothing is appended.
pub(crate) fn decode_blocks(
    packet: &[u8],
    opts: &DecoderOptions,
    layout: &Layout,
    beams: &Beams,
    lens: Lens,
    resolution_m: f32,
    out: &mut Vec<PacketPoint>,
) -> Result<BlocksInfo, DecodeError> {
    let az = block_azimuths(packet)?;
    let (delta, block_time) = steps(&az, layout);
    let mut info = BlocksInfo { block_azimuths_cdeg: az, out_of_range: 0, duplicate_returns: 0 };
    out.reserve(BLOCKS * RECORDS);
    let trig = SinCos::get();
    for b in 0..BLOCKS {
        let base = FIRST_BLOCK + b * BLOCK_LEN + 4;
        let block_az = i32::from(az.get(b).copied().unwrap_or(0));
        let d = delta.get(b).copied().unwrap_or(0) as f32;
        let t0 = block_time.get(b).copied().unwrap_or(0);
        for k in 0..RECORDS {
            let at = base + 3 * k;
            let raw = be16(packet, at);
            let laser = k % 16;
            let return_index = if !layout.dual {
                0
            } else if layout.paired_blocks {
                (b % 2) as u8
            } else {
                (k / 16) as u8
            };
            if return_index == 1 {
                // the second return repeats the first: one echo, keep one point
                let first_at = if layout.paired_blocks { at - BLOCK_LEN } else { at - 48 };
                if raw != 0 && raw == be16(packet, first_at) {
                    info.duplicate_returns += 1;
                    continue;
                }
            }
            let range_m = f32::from(raw) * resolution_m;
            if raw == 0 || !opts.in_range(range_m) {
                info.out_of_range += 1;
                continue;
            }
            let frac = layout.chan_az_fraction.get(k).copied().unwrap_or(0.0);
            let az_h = block_az + (d * frac) as i32;
            let az_final = az_h + beams.horiz_offset_cdeg.get(laser).copied().unwrap_or(0);
            let (sin_f, cos_f) = trig.of(az_final);
            let (sin_h, cos_h) = if az_final == az_h { (sin_f, cos_f) } else { trig.of(az_h) };
            let cos_el = beams.cos_el.get(laser).copied().unwrap_or(1.0);
            let sin_el = beams.sin_el.get(laser).copied().unwrap_or(0.0);
            out.push(PacketPoint {
                xyz_m: [
                    range_m * cos_el * cos_f + lens.rx_m * cos_h,
                    -range_m * cos_el * sin_f - lens.rx_m * sin_h,
                    range_m * sin_el + lens.rz_m,
                ],
                range_m,
                intensity: byte(packet, at + 2),
                ring: beams.rings.get(laser).copied().unwrap_or(0),
                laser: laser as u8,
                return_index,
                block: b as u8,
                azimuth_cdeg: wrap_cdeg(az_final),
                time_offset_ns: t0.saturating_add(layout.chan_time_ns.get(k).copied().unwrap_or(0)),
            });
        }
    }
    Ok(info)
}

/// The azimuth step between firing groups `period_us` apart at `rpm`, in 0.01°, rounded as the
/// vendor's driver rounds it (its rotation rate is whole revolutions per second).
pub(crate) fn nominal_step_cdeg(rpm: u16, period_us: f64) -> i32 {
    let rps = match rpm / 60 {
        0 => 10,
        r => r,
    };
    (36_000.0 * f64::from(rps) * period_us * 1e-6).round() as i32
}

/// Time to cross the blind part of the field of view `[start, end)` (0.01°) at `rpm`.
pub(crate) fn fov_blind_ns(fov_start_cdeg: u16, fov_end_cdeg: u16, rpm: u16) -> u32 {
    let (s, e) = (i64::from(fov_start_cdeg % 36_000), i64::from(fov_end_cdeg % 36_000));
    let range = if s < e { e - s } else { e + 36_000 - s };
    let blind = 36_000 - range.clamp(0, 36_000);
    let rps = match rpm / 60 {
        0 => 10,
        r => r,
    };
    (blind as f64 / (36_000.0 * f64::from(rps)) * 1e9) as u32
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout(paired: bool) -> Layout {
        Layout {
            chan_az_fraction: [0.0; RECORDS],
            chan_time_ns: [0; RECORDS],
            group_period_ns: 100,
            nominal_step_cdeg: 20,
            paired_blocks: paired,
            dual: paired,
            fov_blind_ns: 5000,
        }
    }

    #[test]
    fn steps_wrap_at_a_turn_take_the_nominal_step_last_and_across_a_blind_zone() {
        let az = [35990, 10, 30, 50, 500, 520, 540, 560, 580, 600, 620, 640];
        let (d, t) = steps(&az, &layout(false));
        assert_eq!(d, [20, 20, 20, 20, 20, 20, 20, 20, 20, 20, 20, 20]);
        assert_eq!(t[..5], [0, 100, 200, 300, 5300]);
        let az = [0, 0, 40, 40, 80, 80, 120, 120, 160, 160, 200, 200];
        let (d, t) = steps(&az, &layout(true));
        assert_eq!(d, [40, 40, 40, 40, 40, 40, 40, 40, 40, 40, 20, 20]);
        assert_eq!(t, [0, 0, 100, 100, 200, 200, 300, 300, 400, 400, 500, 500]);
    }

    #[test]
    fn the_nominal_step_follows_the_rotation_rate() {
        assert_eq!(nominal_step_cdeg(600, 55.5), 20);
        assert_eq!(nominal_step_cdeg(1200, 55.5), 40);
        assert_eq!(nominal_step_cdeg(0, 55.5), 20);
        assert_eq!(fov_blind_ns(0, 36_000, 600), 0);
        assert_eq!(fov_blind_ns(0, 18_000, 600), 50_000_000);
    }
}
