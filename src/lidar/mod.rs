//! The LiDAR: packet codecs for the RoboSense RS-LiDAR-16 (our sensor), the RS-Helios-16P and the
//! Velodyne VLP-16, scan assembly, the UDP receiver and the pcap reader.
//!
//! The shape is the crate's: pure codecs that take `&[u8]` and return a value or a typed
//! [`DecodeError`], a pure [`scan::ScanAssembler`] that takes decoded packets with their [`Stamp`] and
//! returns whole revolutions, and two thin adapters at the edge ([`receiver`] on UDP sockets,
//! [`pcap`] on capture files). Nothing here reads a clock or sleeps except those adapters, and they
//! take the clock and the sleep as parameters.
//!
//! - [`rs16`]: RS-LiDAR-16 MSOP and DIFOP, decoders *and* encoders (the simulator's device twin
//!   emits exactly the bytes the sensor sends). Checked against `docs/specs/rslidar16.md` and
//!   by encode → decode round trips; we have no real RS-LiDAR-16 capture.
//! - [`helios16p`], [`vlp16`]: decoders checked point by point against tier4/nebula's decoded
//!   reference clouds of real captures (`fixtures/lidar/`, `tests/integration/lidar_nebula.rs`).
//! - [`PacketDecoder`]: the configured model behind one interface; [`detect`] tells the models apart
//!   by length and header magic.
//! - [`scan`]: split revolutions at a configured azimuth, count lost and reordered packets.
//! - [`inspect`]: what `orchard-nav inspect FILE` reports: packet kinds, errors by kind with the first
//!   packet of each, scans. [`ply`] writes scans for `inspect --dump`.
//!
//! Frames: every decoder returns points in the sensor frame of REP-103 — x forward (azimuth 0),
//! y left, z up — in metres. RoboSense and Velodyne both count azimuth clockwise seen from above
//! from the +x axis, so a point at azimuth α and elevation ω lies at
//! `(r cosω cosα, −r cosω sinα, r sinω)` (plus the RoboSense lens offset, see [`rs16`]).

mod config;
pub mod files;
pub mod helios16p;
pub mod inspect;
pub mod pcap;
pub mod pcap_writer;
pub mod pipeline;
pub mod ply;
pub mod receiver;
mod robosense;
pub mod rs16;
pub mod scan;
pub mod sim;
mod trig;
pub mod vlp16;

pub use config::{LidarConfig, LidarModel, ResolutionSetting, ReturnModeSetting};

use std::fmt;

/// One point decoded from one packet, in the sensor frame (REP-103: x forward, y left, z up).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PacketPoint {
    pub xyz_m: [f32; 3],
    pub range_m: f32,
    pub intensity: u8,
    /// Row of the point in elevation order: 0 is the lowest beam.
    pub ring: u8,
    /// Laser (channel) number in packet order.
    pub laser: u8,
    /// 0: the first return set of a dual-return packet (or the only one), 1: the second.
    pub return_index: u8,
    /// The block (0..12) the point came from; scan assembly splits packets at block boundaries.
    pub block: u8,
    /// Horizontal angle of the point after interpolation and correction, 0.01° in [0, 36000).
    pub azimuth_cdeg: u16,
    /// Time of the point's firing after the packet's first firing.
    pub time_offset_ns: u32,
}

/// What one packet says besides its points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PacketInfo {
    /// Time of the packet's first firing by the sensor's clock (RoboSense: ns since the Unix epoch,
    /// UTC; VLP-16: ns since the top of the hour, see [`PacketInfo::sensor_clock_period_ns`]);
    /// `None` when the packet's time fields are not a valid time.
    pub sensor_time_ns: Option<u64>,
    /// The sensor clock wraps after this long (VLP-16: one hour), `None` if it does not.
    pub sensor_clock_period_ns: Option<u64>,
    /// Azimuth field of each of the 12 blocks, 0.01°.
    pub block_azimuths_cdeg: [u16; 12],
    /// Nominal time from this packet's first firing to the next packet's.
    pub duration_ns: u32,
    pub dual_return: bool,
    /// Records dropped by the range filter (a raw distance of 0, "no return", included).
    pub out_of_range: u16,
    /// Second returns dropped because they repeat the first (dual-return mode).
    pub duplicate_returns: u16,
    /// The factory byte of a Velodyne packet (0x22 for a VLP-16; some firmware writes others).
    pub factory_byte: Option<u8>,
}

/// The kinds of packet we know, told apart by [`detect`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum PacketKind {
    Rs16Msop,
    Rs16Difop,
    Helios16pMsop,
    Helios16pDifop,
    Vlp16Data,
    /// A VLP-16 position packet (GPS/PPS status): counted, not decoded.
    Vlp16Position,
    Unknown,
}

impl PacketKind {
    pub const ALL: [PacketKind; 7] = [
        PacketKind::Rs16Msop,
        PacketKind::Rs16Difop,
        PacketKind::Helios16pMsop,
        PacketKind::Helios16pDifop,
        PacketKind::Vlp16Data,
        PacketKind::Vlp16Position,
        PacketKind::Unknown,
    ];

    pub fn name(self) -> &'static str {
        match self {
            PacketKind::Rs16Msop => "RS-LiDAR-16 MSOP",
            PacketKind::Rs16Difop => "RS-LiDAR-16 DIFOP",
            PacketKind::Helios16pMsop => "RS-Helios-16P MSOP",
            PacketKind::Helios16pDifop => "RS-Helios-16P DIFOP",
            PacketKind::Vlp16Data => "VLP-16 data",
            PacketKind::Vlp16Position => "VLP-16 position",
            PacketKind::Unknown => "unknown",
        }
    }

    /// The packet type as the sensor's manual names it: `MSOP` and `DIFOP` (RoboSense), `DATA`
    /// (Velodyne's data packet).
    pub fn wire_name(self) -> &'static str {
        match self {
            PacketKind::Rs16Msop | PacketKind::Helios16pMsop => "MSOP",
            PacketKind::Rs16Difop | PacketKind::Helios16pDifop => "DIFOP",
            PacketKind::Vlp16Data => "DATA",
            PacketKind::Vlp16Position => "POSITION",
            PacketKind::Unknown => "unknown",
        }
    }
}

impl fmt::Display for PacketKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Tells the packet kinds apart: by length (1248 bytes for RoboSense, 1206 for VLP-16), then by
/// header magic. RS-LiDAR-16 and RS-Helios-16P DIFOPs share their 8-byte magic; they differ in
/// layout, and this looks at the Helios angle table (32 entries of sign byte 0/1 and a
/// magnitude ≤ 90° at byte 468) and the return-mode byte (Helios codes 4–6) to tell them apart.
pub fn detect(payload: &[u8]) -> PacketKind {
    match payload.len() {
        rs16::PACKET_LEN => {
            if payload.starts_with(&rs16::MSOP_MAGIC) {
                PacketKind::Rs16Msop
            } else if payload.starts_with(&helios16p::MSOP_MAGIC) {
                PacketKind::Helios16pMsop
            } else if payload.starts_with(&rs16::DIFOP_MAGIC) {
                if helios16p::looks_like_helios_difop(payload) {
                    PacketKind::Helios16pDifop
                } else {
                    PacketKind::Rs16Difop
                }
            } else {
                PacketKind::Unknown
            }
        }
        vlp16::PACKET_LEN if payload.starts_with(&[0xFF, 0xEE]) => PacketKind::Vlp16Data,
        vlp16::POSITION_PACKET_LEN => PacketKind::Vlp16Position,
        _ => PacketKind::Unknown,
    }
}

/// Why a packet was rejected. Every variant is a counter in [`ErrorCounts`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("{found} bytes, a {kind} packet has {expected}")]
    WrongLength { kind: PacketKind, found: usize, expected: usize },
    #[error("header {found:02x?} is not a {expected} packet")]
    BadMagic { expected: PacketKind, found: [u8; 4] },
    #[error("a {found} packet, the decoder is for {expected}")]
    WrongModel { expected: PacketKind, found: PacketKind },
    #[error("block {block}: flag {flag:04x}, expected ffee")]
    BadBlockFlag { block: u8, flag: u16 },
    #[error("block {block}: azimuth {azimuth_cdeg} is not in 0..36000 (0.01°)")]
    BadAzimuth { block: u8, azimuth_cdeg: u16 },
    #[error("return-mode byte {0:#04x} is not one we know")]
    UnknownReturnMode(u8),
}

/// The counter a [`DecodeError`] (or a packet the adapters refuse) goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ErrorKind {
    WrongLength,
    BadMagic,
    WrongModel,
    BadBlockFlag,
    BadAzimuth,
    UnknownReturnMode,
    /// A capture record that is not Ethernet/IPv4/UDP (or is an IP fragment).
    NotUdp,
}

impl ErrorKind {
    pub const ALL: [ErrorKind; 7] = [
        ErrorKind::WrongLength,
        ErrorKind::BadMagic,
        ErrorKind::WrongModel,
        ErrorKind::BadBlockFlag,
        ErrorKind::BadAzimuth,
        ErrorKind::UnknownReturnMode,
        ErrorKind::NotUdp,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ErrorKind::WrongLength => "wrong length",
            ErrorKind::BadMagic => "bad header magic",
            ErrorKind::WrongModel => "wrong model",
            ErrorKind::BadBlockFlag => "bad block flag",
            ErrorKind::BadAzimuth => "bad azimuth",
            ErrorKind::UnknownReturnMode => "unknown return mode",
            ErrorKind::NotUdp => "not UDP/IPv4",
        }
    }
}

impl fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl DecodeError {
    pub fn kind(&self) -> ErrorKind {
        match self {
            DecodeError::WrongLength { .. } => ErrorKind::WrongLength,
            DecodeError::BadMagic { .. } => ErrorKind::BadMagic,
            DecodeError::WrongModel { .. } => ErrorKind::WrongModel,
            DecodeError::BadBlockFlag { .. } => ErrorKind::BadBlockFlag,
            DecodeError::BadAzimuth { .. } => ErrorKind::BadAzimuth,
            DecodeError::UnknownReturnMode(_) => ErrorKind::UnknownReturnMode,
        }
    }
}

/// A count per [`ErrorKind`], with the number of the first packet of each kind.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ErrorCounts {
    counts: [(u64, Option<u64>); ErrorKind::ALL.len()],
}

impl ErrorCounts {
    /// Counts one error of `kind` seen in packet number `packet` (0-based).
    pub fn record(&mut self, kind: ErrorKind, packet: u64) {
        if let Some((n, first)) = self.counts.get_mut(kind as usize) {
            *n += 1;
            first.get_or_insert(packet);
        }
    }

    pub fn count(&self, kind: ErrorKind) -> u64 {
        self.counts.get(kind as usize).map_or(0, |c| c.0)
    }

    /// The number of the first packet that had an error of `kind`.
    pub fn first_packet(&self, kind: ErrorKind) -> Option<u64> {
        self.counts.get(kind as usize).and_then(|c| c.1)
    }

    pub fn total(&self) -> u64 {
        self.counts.iter().map(|c| c.0).sum()
    }

    /// (kind, count, first packet) for every kind seen.
    pub fn iter(&self) -> impl Iterator<Item = (ErrorKind, u64, u64)> + '_ {
        ErrorKind::ALL.iter().filter_map(|&k| Some((k, self.count(k), self.first_packet(k)?)))
    }
}

/// Single or dual return, as a decoder applies it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReturnMode {
    Single,
    Dual,
}

/// What a decoder needs from the configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct DecoderOptions {
    pub min_range_m: f32,
    pub max_range_m: f32,
    /// `None`: from the DIFOP (RoboSense) or the packet (VLP-16).
    pub return_mode: Option<ReturnMode>,
    /// `None`: the model's rule (RS-LiDAR-16: the DIFOP firmware heuristic, 0.5 cm until then).
    pub distance_resolution_m: Option<f32>,
}

impl Default for DecoderOptions {
    fn default() -> Self {
        DecoderOptions { min_range_m: 0.4, max_range_m: 200.0, return_mode: None, distance_resolution_m: None }
    }
}

impl DecoderOptions {
    pub fn in_range(&self, range_m: f32) -> bool {
        range_m >= self.min_range_m && range_m <= self.max_range_m
    }
}

/// The configured model's decoder: MSOP/data packets to points, DIFOP packets to calibration.
#[derive(Debug, Clone)]
pub enum PacketDecoder {
    Rs16(rs16::Rs16Decoder),
    Helios16p(helios16p::Helios16pDecoder),
    Vlp16(vlp16::Vlp16Decoder),
}

/// What [`PacketDecoder::decode`] made of one packet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decoded {
    /// Points were appended; here is the rest of the packet.
    Points(PacketInfo),
    /// A device-information packet, applied to the decoder.
    DeviceInfo,
}

impl PacketDecoder {
    pub fn new(model: LidarModel, options: DecoderOptions) -> PacketDecoder {
        match model {
            LidarModel::Rs16 => PacketDecoder::Rs16(rs16::Rs16Decoder::new(options)),
            LidarModel::Helios16p => PacketDecoder::Helios16p(helios16p::Helios16pDecoder::new(options)),
            LidarModel::Vlp16 => PacketDecoder::Vlp16(vlp16::Vlp16Decoder::new(options)),
        }
    }

    /// The decoder `config` describes, with the table of its angle file (read with the
    /// configuration) if it names one.
    pub fn from_config(config: &LidarConfig) -> Result<PacketDecoder, String> {
        let decoder = PacketDecoder::new(config.model, config.decoder_options());
        let Some(angles) = config.angles_cdeg else {
            return if config.angles_file.is_empty() {
                Ok(decoder)
            } else {
                Err(format!("lidar.angles_file `{}` was not read with the configuration", config.angles_file))
            };
        };
        Ok(match decoder {
            PacketDecoder::Rs16(d) => {
                PacketDecoder::Rs16(d.with_elevations_deg(&angles.map(|(v, _)| f64::from(v) * 0.01)))
            }
            PacketDecoder::Helios16p(d) => PacketDecoder::Helios16p(d.with_angles_cdeg(&angles)),
            PacketDecoder::Vlp16(_) => return Err("lidar.angles_file applies to RoboSense models only".into()),
        })
    }

    pub fn model(&self) -> LidarModel {
        match self {
            PacketDecoder::Rs16(_) => LidarModel::Rs16,
            PacketDecoder::Helios16p(_) => LidarModel::Helios16p,
            PacketDecoder::Vlp16(_) => LidarModel::Vlp16,
        }
    }

    /// Decodes any packet of this decoder's model: point packets append to `out`, device-info
    /// packets update the calibration. A packet of another model is a [`DecodeError::WrongModel`].
    pub fn decode(&mut self, payload: &[u8], out: &mut Vec<PacketPoint>) -> Result<Decoded, DecodeError> {
        let kind = detect(payload);
        match self {
            PacketDecoder::Rs16(d) => match kind {
                PacketKind::Rs16Difop => {
                    d.apply_difop(&rs16::Difop::parse(payload)?);
                    Ok(Decoded::DeviceInfo)
                }
                PacketKind::Helios16pDifop => {
                    Err(DecodeError::WrongModel { expected: PacketKind::Rs16Difop, found: PacketKind::Helios16pDifop })
                }
                _ => d.decode(payload, out).map(Decoded::Points),
            },
            PacketDecoder::Helios16p(d) => match kind {
                PacketKind::Helios16pDifop => {
                    d.apply_difop(&helios16p::HeliosDifop::parse(payload)?);
                    Ok(Decoded::DeviceInfo)
                }
                PacketKind::Rs16Difop => {
                    Err(DecodeError::WrongModel { expected: PacketKind::Helios16pDifop, found: PacketKind::Rs16Difop })
                }
                _ => d.decode(payload, out).map(Decoded::Points),
            },
            PacketDecoder::Vlp16(d) => d.decode(payload, out).map(Decoded::Points),
        }
    }
}

/// `Ok` if `b` is `expected` bytes long, else the `WrongLength` of a `kind` packet.
pub(crate) fn check_len(kind: PacketKind, b: &[u8], expected: usize) -> Result<(), DecodeError> {
    if b.len() == expected { Ok(()) } else { Err(DecodeError::WrongLength { kind, found: b.len(), expected }) }
}

/// What a packet of the right length but the wrong magic for `expected` is instead.
pub(crate) fn not_a(expected: PacketKind, b: &[u8]) -> DecodeError {
    match detect(b) {
        PacketKind::Unknown => DecodeError::BadMagic { expected, found: head4(b) },
        found => DecodeError::WrongModel { expected, found },
    }
}

/// Reads a big-endian u16 at `at`; 0 past the end (callers check the length first).
pub(crate) fn be16(b: &[u8], at: usize) -> u16 {
    match b.get(at..at + 2) {
        Some(&[hi, lo]) => u16::from_be_bytes([hi, lo]),
        _ => 0,
    }
}

/// Reads a little-endian u16 at `at`; 0 past the end.
pub(crate) fn le16(b: &[u8], at: usize) -> u16 {
    match b.get(at..at + 2) {
        Some(&[lo, hi]) => u16::from_le_bytes([lo, hi]),
        _ => 0,
    }
}

pub(crate) fn byte(b: &[u8], at: usize) -> u8 {
    b.get(at).copied().unwrap_or(0)
}

/// The first four bytes, for error messages.
pub(crate) fn head4(b: &[u8]) -> [u8; 4] {
    [byte(b, 0), byte(b, 1), byte(b, 2), byte(b, 3)]
}

/// Ring numbers from elevation angles: the number of beams strictly below each one.
pub(crate) fn rings_from_elevations<const N: usize>(elevation: &[f64; N]) -> [u8; N] {
    let mut rings = [0u8; N];
    for (ring, e) in rings.iter_mut().zip(elevation) {
        *ring = elevation.iter().filter(|o| *o < e).count() as u8;
    }
    rings
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packets_are_told_apart_by_length_and_magic() {
        let mut rs = vec![0u8; 1248];
        rs[..8].copy_from_slice(&rs16::MSOP_MAGIC);
        assert_eq!(detect(&rs), PacketKind::Rs16Msop);
        rs[..4].copy_from_slice(&helios16p::MSOP_MAGIC);
        assert_eq!(detect(&rs), PacketKind::Helios16pMsop);
        rs[..8].copy_from_slice(&rs16::DIFOP_MAGIC);
        assert_eq!(detect(&rs), PacketKind::Rs16Difop);
        assert_eq!(detect(&rs[..1206]), PacketKind::Unknown);
        let mut vlp = vec![0u8; 1206];
        vlp[..2].copy_from_slice(&[0xFF, 0xEE]);
        assert_eq!(detect(&vlp), PacketKind::Vlp16Data);
        assert_eq!(detect(&[]), PacketKind::Unknown);
    }

    #[test]
    fn error_counts_keep_the_first_packet_of_each_kind() {
        let mut c = ErrorCounts::default();
        c.record(ErrorKind::BadMagic, 7);
        c.record(ErrorKind::BadMagic, 3);
        c.record(ErrorKind::WrongLength, 9);
        assert_eq!((c.count(ErrorKind::BadMagic), c.first_packet(ErrorKind::BadMagic)), (2, Some(7)));
        assert_eq!(c.total(), 3);
        assert_eq!(c.iter().count(), 2);
    }

    #[test]
    fn rings_count_the_beams_below() {
        assert_eq!(rings_from_elevations(&[-15.0, 1.0, -13.0, 3.0]), [0, 2, 1, 3]);
    }
}
