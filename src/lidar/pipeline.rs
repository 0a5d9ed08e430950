//! Datagrams in, scans out: the LiDAR's one pipeline, whatever feeds it — the UDP socket on the
//! vehicle ([`super::receiver`]), a capture file ([`PcapSource`]), or the twin in the simulator. A
//! datagram carries its [`Stamp`], given where it was received (the socket's `recv`, or the capture
//! time less the recording's time base); the pipeline decodes it with the configured model (or the
//! first point packet's, for `inspect`), assembles revolutions, and counts everything it saw: packet
//! kinds as the manuals name them, errors by kind with the first record of each, points, and the
//! assembler's lost, reordered and duplicate packets.

use serde::Serialize;
use std::collections::BTreeMap;
use std::io::Read;
use std::net::SocketAddrV4;

use super::pcap::{CaptureError, NotUdp, Packets};
use super::scan::{ScanAssembler, ScanCounts, ScanLimits};
use super::{Decoded, ErrorKind, LidarConfig, LidarModel, PacketDecoder, PacketKind, PacketPoint, detect};
use crate::msg::Scan;
use crate::time::{Stamp, TimeBase};

/// One UDP datagram, stamped where it was received.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Datagram {
    pub stamp: Stamp,
    /// The sender, where known.
    pub src: Option<SocketAddrV4>,
    /// The port it was sent to (MSOP 6699, DIFOP 7788 by default).
    pub dst_port: u16,
    pub payload: Vec<u8>,
}

/// What a source gives next.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SourceItem {
    Datagram(Datagram),
    /// A capture record that is not a UDP/IPv4 datagram (counted by the pipeline).
    NotUdp(NotUdp),
    /// Nothing yet (a socket's wait timed out).
    Idle,
    /// The source is exhausted (the end of a capture).
    End,
}

/// Anything that yields datagrams: a socket, a capture, a test's list.
pub trait DatagramSource {
    fn next_item(&mut self) -> Result<SourceItem, CaptureError>;
}

/// A capture file as a datagram source: capture times on the run's axis through its time base.
pub struct PcapSource<R: Read> {
    packets: Packets<R>,
    time_base: Option<TimeBase>,
}

impl<R: Read> PcapSource<R> {
    /// `time_base`: the recording's; `None` for a capture on its own, whose first record's capture
    /// time (to the second below) becomes stamp 0.
    pub fn new(packets: Packets<R>, time_base: Option<TimeBase>) -> PcapSource<R> {
        PcapSource { packets, time_base }
    }

    pub fn time_base(&self) -> Option<TimeBase> {
        self.time_base
    }
}

impl<R: Read> DatagramSource for PcapSource<R> {
    fn next_item(&mut self) -> Result<SourceItem, CaptureError> {
        let Some(record) = self.packets.next() else { return Ok(SourceItem::End) };
        let record = record?;
        let unix_ns = u64::try_from(record.capture_time.as_nanos()).unwrap_or(u64::MAX);
        let base = *self.time_base.get_or_insert(TimeBase { unix_ns_at_zero: unix_ns - unix_ns % 1_000_000_000 });
        let stamp = base.stamp_of_unix_ns(unix_ns).unwrap_or(Stamp::ZERO);
        Ok(match record.datagram {
            Ok(d) => {
                SourceItem::Datagram(Datagram { stamp, src: Some(d.src), dst_port: d.dst.port(), payload: d.payload })
            }
            Err(e) => SourceItem::NotUdp(e),
        })
    }
}

/// Where an error kind was first seen.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FirstPacket {
    pub count: u64,
    /// 1-based record number of its first occurrence.
    pub first_record: u64,
    pub first_message: String,
}

/// Kinds of [`PipelineCounts::errors`] that are damage to the capture file itself, not packets
/// of another kind: the records are skipped, the file read on, and the run ends as bad input.
pub const DAMAGED_RECORD_KINDS: [&str; 1] = ["bad timestamp"];

/// The first damaged record of `errors` (see [`DAMAGED_RECORD_KINDS`]) as a message naming its
/// record and byte, with how many there were.
pub fn damaged_records(errors: &BTreeMap<String, FirstPacket>) -> Option<String> {
    DAMAGED_RECORD_KINDS.iter().find_map(|kind| {
        errors.get(*kind).map(|e| {
            format!(
                "record {} {} ({} damaged record(s) skipped, the rest read)",
                e.first_record, e.first_message, e.count
            )
        })
    })
}

/// Everything the pipeline has seen.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PipelineCounts {
    /// Datagrams and capture records handed in.
    pub records: u64,
    /// Datagrams by packet type as the manuals name them: `MSOP`, `DIFOP`, `DATA`.
    pub counts: BTreeMap<String, u64>,
    /// Datagrams by packet kind ("RS-LiDAR-16 MSOP", …).
    pub packets: BTreeMap<String, u64>,
    /// Rejected records by error kind.
    pub errors: BTreeMap<String, FirstPacket>,
    pub model: Option<LidarModel>,
    pub device_info_packets: u64,
    /// VLP-16 position packets (GPS/PPS status), counted and not decoded.
    pub position_packets: u64,
    /// Velodyne packets whose factory byte is not the configured model's, by byte (decoded anyway).
    pub factory_bytes: BTreeMap<String, u64>,
    pub points: u64,
    pub out_of_range: u64,
    pub duplicate_returns: u64,
    pub scans: ScanCounts,
}

/// The pipeline; see the module docs.
pub struct ScanPipeline {
    config: LidarConfig,
    fixed_model: Option<LidarModel>,
    decoder: Option<PacketDecoder>,
    /// A device-info packet seen before the model was known, applied once it is.
    pending_difop: Option<Vec<u8>>,
    assembler: ScanAssembler,
    points: Vec<PacketPoint>,
    counts: PipelineCounts,
}

fn model_of(kind: PacketKind) -> Option<LidarModel> {
    match kind {
        PacketKind::Rs16Msop => Some(LidarModel::Rs16),
        PacketKind::Helios16pMsop => Some(LidarModel::Helios16p),
        PacketKind::Vlp16Data => Some(LidarModel::Vlp16),
        _ => None,
    }
}

impl ScanPipeline {
    /// `model`: the model to decode as, or `None` to take it from the first point packet.
    pub fn new(config: &LidarConfig, model: Option<LidarModel>) -> Result<ScanPipeline, String> {
        let mut config = config.clone();
        let decoder = match model {
            Some(m) => {
                config.model = m;
                Some(PacketDecoder::from_config(&config)?)
            }
            None => None,
        };
        Ok(ScanPipeline {
            fixed_model: model,
            decoder,
            pending_difop: None,
            assembler: ScanAssembler::new(config.split_azimuth_cdeg(), ScanLimits::default()),
            points: Vec::with_capacity(384),
            counts: PipelineCounts { model, ..PipelineCounts::default() },
            config,
        })
    }

    pub fn counts(&self) -> &PipelineCounts {
        &self.counts
    }

    /// One datagram; returns the scan it finished, if any.
    pub fn push(&mut self, d: &Datagram) -> Option<Scan> {
        self.counts.records += 1;
        let record = self.counts.records;
        let payload = d.payload.as_slice();
        let kind = detect(payload);
        *self.counts.packets.entry(kind.name().to_owned()).or_default() += 1;
        *self.counts.counts.entry(kind.wire_name().to_owned()).or_default() += 1;
        if kind == PacketKind::Vlp16Position {
            self.counts.position_packets += 1;
            return None;
        }
        if self.decoder.is_none() && self.fixed_model.is_none() {
            match model_of(kind) {
                Some(m) => {
                    let mut config = self.config.clone();
                    config.model = m;
                    let decoder = PacketDecoder::from_config(&config).unwrap_or_else(|e| {
                        self.error("configuration", record, e);
                        PacketDecoder::new(m, config.decoder_options())
                    });
                    self.decoder = Some(decoder);
                    self.counts.model = Some(m);
                    if let (Some(dec), Some(difop)) = (self.decoder.as_mut(), self.pending_difop.take()) {
                        let _ = dec.decode(&difop, &mut self.points);
                    }
                }
                None if matches!(kind, PacketKind::Rs16Difop | PacketKind::Helios16pDifop) => {
                    self.pending_difop = Some(payload.to_vec());
                    self.counts.device_info_packets += 1;
                    return None;
                }
                None => {}
            }
        }
        let Some(decoder) = self.decoder.as_mut() else {
            // no model yet and not a packet of any: it can only be an error
            let kind = match payload.len() {
                super::rs16::PACKET_LEN | super::vlp16::PACKET_LEN => "bad header magic",
                _ => "wrong length",
            };
            let message = format!("{} bytes starting {:02x?}", payload.len(), super::head4(payload));
            self.error(kind, record, message);
            return None;
        };
        self.points.clear();
        match decoder.decode(payload, &mut self.points) {
            Ok(Decoded::DeviceInfo) => {
                self.counts.device_info_packets += 1;
                None
            }
            Ok(Decoded::Points(info)) => {
                if let Some(f) = info.factory_byte.filter(|f| *f != super::vlp16::PRODUCT_VLP16) {
                    let n = self.counts.factory_bytes.entry(format!("{f:#04x}")).or_default();
                    if *n == 0 {
                        tracing::warn!(
                            "VLP-16 packets with factory byte {f:#04x} (a VLP-16 writes 0x22): decoding them as the configured VLP-16"
                        );
                    }
                    *n += 1;
                }
                let before = self.assembler.counts();
                let scan = self.assembler.push(&info, &self.points, d.stamp);
                let after = self.assembler.counts();
                // a duplicate or a packet too late for its scan gives no point
                if after.duplicate_packets == before.duplicate_packets
                    && after.late_packets_dropped == before.late_packets_dropped
                {
                    self.counts.points += self.points.len() as u64;
                    self.counts.out_of_range += u64::from(info.out_of_range);
                    self.counts.duplicate_returns += u64::from(info.duplicate_returns);
                }
                self.counts.scans = after;
                scan
            }
            Err(e) => {
                self.error(e.kind().name(), record, e.to_string());
                None
            }
        }
    }

    /// A capture record that is not a datagram (or whose timestamp is not a time).
    pub fn not_udp(&mut self, error: &NotUdp) {
        self.counts.records += 1;
        let record = self.counts.records;
        let kind = match error {
            NotUdp::BadTimestamp(_) => "bad timestamp",
            _ => ErrorKind::NotUdp.name(),
        };
        self.error(kind, record, error.to_string());
    }

    /// Ends the stream: the scan in progress, if any.
    pub fn finish(&mut self) -> Option<Scan> {
        let scan = self.assembler.flush();
        self.counts.scans = self.assembler.counts();
        scan
    }

    fn error(&mut self, kind: &str, record: u64, message: String) {
        let e = self.counts.errors.entry(kind.to_owned()).or_insert(FirstPacket {
            count: 0,
            first_record: record,
            first_message: message,
        });
        e.count += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn garbage_before_any_model_is_counted_with_its_record() {
        let mut p = ScanPipeline::new(&LidarConfig::default(), None).unwrap();
        let d = |payload: Vec<u8>| Datagram { stamp: Stamp::ZERO, src: None, dst_port: 6699, payload };
        assert!(p.push(&d(vec![0u8; 10])).is_none());
        assert!(p.push(&d(vec![0u8; 1248])).is_none());
        p.not_udp(&NotUdp::Fragment);
        let c = p.counts();
        assert_eq!(c.records, 3);
        assert_eq!(c.errors["wrong length"].first_record, 1);
        assert_eq!(c.errors["bad header magic"].first_record, 2);
        assert_eq!(c.errors["not UDP/IPv4"].first_record, 3);
        assert_eq!(c.model, None);
    }
}
