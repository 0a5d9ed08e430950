//! What `orchard-nav inspect FILE` needs for a packet capture: a stream of records in, a
//! [`LidarReport`] out — packet kinds, UDP ports, errors by kind with the first record of each, the
//! scans with their counts — and each finished scan handed to the caller (to dump as PLY). The
//! model is the configured one or, with `model = None`, the one the first point packet shows.
//! Record numbers are 1-based, as Wireshark numbers frames.

use serde::Serialize;
use std::collections::BTreeMap;
use std::time::Duration;

use super::pcap::{CaptureError, Captured, Packets};
use super::scan::{ScanAssembler, ScanCounts, ScanLimits};
use super::{Decoded, LidarConfig, LidarModel, PacketDecoder, PacketKind, PacketPoint, detect};
use crate::msg::Scan;
use crate::time::Stamp;

/// One scan, summed up.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ScanSummary {
    pub points: usize,
    pub complete: bool,
    pub start: Stamp,
    pub end: Stamp,
    pub packets: u32,
    pub lost_packets: u32,
    pub reordered_packets: u32,
}

/// Where an error kind was first seen.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FirstPacket {
    pub count: u64,
    /// 1-based record number of its first occurrence.
    pub first_record: u64,
    pub first_message: String,
}

/// The report on a LiDAR capture.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LidarReport {
    /// The container: "pcap" or "pcapng" (set by the caller that opened the file).
    pub format: String,
    /// Datagrams by packet type as the manuals name them: `MSOP`, `DIFOP`, `DATA`.
    pub counts: BTreeMap<String, u64>,
    /// Capture records read.
    pub records: u64,
    /// Datagrams by packet kind ("RS-LiDAR-16 MSOP", …).
    pub packets: BTreeMap<String, u64>,
    /// Datagrams per UDP destination port.
    pub ports: BTreeMap<u16, u64>,
    /// Rejected records by error kind.
    pub errors: BTreeMap<String, FirstPacket>,
    pub model: Option<LidarModel>,
    pub device_info_packets: u64,
    pub points: u64,
    pub out_of_range: u64,
    pub duplicate_returns: u64,
    pub scans: Vec<ScanSummary>,
    pub scan_counts: ScanCounts,
    pub first_capture: Option<Duration>,
    pub last_capture: Option<Duration>,
}

pub struct Inspector {
    config: LidarConfig,
    fixed_model: Option<LidarModel>,
    decoder: Option<PacketDecoder>,
    /// A device-info packet seen before the model was known, applied once it is.
    pending_difop: Option<Vec<u8>>,
    assembler: ScanAssembler,
    points: Vec<PacketPoint>,
    report: LidarReport,
}

fn model_of(kind: PacketKind) -> Option<LidarModel> {
    match kind {
        PacketKind::Rs16Msop => Some(LidarModel::Rs16),
        PacketKind::Helios16pMsop => Some(LidarModel::Helios16p),
        PacketKind::Vlp16Data => Some(LidarModel::Vlp16),
        _ => None,
    }
}

impl Inspector {
    /// `model`: the model to decode as, or `None` to take it from the first point packet.
    pub fn new(config: &LidarConfig, model: Option<LidarModel>) -> Result<Inspector, String> {
        let mut config = config.clone();
        let decoder = match model {
            Some(m) => {
                config.model = m;
                Some(PacketDecoder::from_config(&config)?)
            }
            None => None,
        };
        Ok(Inspector {
            fixed_model: model,
            decoder,
            pending_difop: None,
            assembler: ScanAssembler::new(config.split_azimuth_cdeg(), ScanLimits::default()),
            points: Vec::with_capacity(384),
            report: LidarReport { model, ..LidarReport::default() },
            config,
        })
    }

    /// One datagram: record number, capture time, UDP destination port and payload. Returns the
    /// scan it finished, if any.
    pub fn push(&mut self, index: u64, capture_time: Duration, dst_port: u16, payload: &[u8]) -> Option<Scan> {
        let r = &mut self.report;
        r.records += 1;
        r.first_capture.get_or_insert(capture_time);
        r.last_capture = Some(capture_time);
        *r.ports.entry(dst_port).or_default() += 1;
        let kind = detect(payload);
        *r.packets.entry(kind.name().to_owned()).or_default() += 1;
        *r.counts.entry(kind.wire_name().to_owned()).or_default() += 1;
        if self.decoder.is_none() && self.fixed_model.is_none() {
            match model_of(kind) {
                Some(m) => {
                    let mut config = self.config.clone();
                    config.model = m;
                    let decoder = PacketDecoder::from_config(&config).unwrap_or_else(|e| {
                        self.error("configuration", index, e);
                        PacketDecoder::new(m, config.decoder_options())
                    });
                    self.decoder = Some(decoder);
                    self.report.model = Some(m);
                    if let (Some(d), Some(difop)) = (self.decoder.as_mut(), self.pending_difop.take()) {
                        let _ = d.decode(&difop, &mut self.points);
                    }
                }
                None if matches!(kind, PacketKind::Rs16Difop | PacketKind::Helios16pDifop) => {
                    self.pending_difop = Some(payload.to_vec());
                    self.report.device_info_packets += 1;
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
            self.error(kind, index, message);
            return None;
        };
        self.points.clear();
        match decoder.decode(payload, &mut self.points) {
            Ok(Decoded::DeviceInfo) => {
                self.report.device_info_packets += 1;
                None
            }
            Ok(Decoded::Points(info)) => {
                self.report.points += self.points.len() as u64;
                self.report.out_of_range += u64::from(info.out_of_range);
                self.report.duplicate_returns += u64::from(info.duplicate_returns);
                let stamp = Stamp(u64::try_from(capture_time.as_nanos()).unwrap_or(u64::MAX));
                let scan = self.assembler.push(&info, &self.points, stamp);
                self.note(scan)
            }
            Err(e) => {
                self.error(e.kind().name(), index, e.to_string());
                None
            }
        }
    }

    fn error(&mut self, kind: &str, index: u64, message: String) {
        let e = self.report.errors.entry(kind.to_owned()).or_insert(FirstPacket {
            count: 0,
            first_record: index + 1,
            first_message: message,
        });
        e.count += 1;
    }

    /// A record from [`Packets`].
    pub fn push_captured(&mut self, c: &Captured) -> Option<Scan> {
        match &c.datagram {
            Ok(d) => self.push(c.index, c.capture_time, d.dst.port(), &d.payload),
            Err(e) => {
                self.report.records += 1;
                self.error(super::ErrorKind::NotUdp.name(), c.index, e.to_string());
                None
            }
        }
    }

    /// Ends the stream: the scan in progress, if any.
    pub fn finish(&mut self) -> Option<Scan> {
        let scan = self.assembler.flush();
        self.note(scan)
    }

    fn note(&mut self, scan: Option<Scan>) -> Option<Scan> {
        self.report.scan_counts = self.assembler.counts();
        if let Some(s) = &scan {
            self.report.scans.push(ScanSummary {
                points: s.points.len(),
                complete: s.complete,
                start: s.start,
                end: s.end,
                packets: s.packets,
                lost_packets: s.lost_packets,
                reordered_packets: s.reordered_packets,
            });
        }
        scan
    }

    pub fn report(&self) -> &LidarReport {
        &self.report
    }
}

impl LidarReport {
    /// The text summary `inspect` prints.
    pub fn render(&self, name: &str) -> String {
        let model = self.model.map_or("no LiDAR model found", LidarModel::name);
        let span = match (self.first_capture, self.last_capture) {
            (Some(a), Some(b)) => b.saturating_sub(a).as_secs_f64(),
            _ => 0.0,
        };
        let mut s = format!("{name}: LiDAR capture ({model}), {} records over {span:.3} s\n", self.records);
        s.push_str("packets:\n");
        for (k, v) in &self.packets {
            s.push_str(&format!("  {k:<22} {v:>8}\n"));
        }
        s.push_str("UDP destination ports:\n");
        for (k, v) in &self.ports {
            s.push_str(&format!("  {k:<22} {v:>8}\n"));
        }
        if self.errors.is_empty() {
            s.push_str("errors: none\n");
        } else {
            s.push_str("errors:\n");
            for (k, e) in &self.errors {
                s.push_str(&format!(
                    "  {k:<22} {:>8}  first at record {}: {}\n",
                    e.count, e.first_record, e.first_message
                ));
            }
        }
        let c = &self.scan_counts;
        s.push_str(&format!(
            "points: {} (dropped: {} without a return or out of range, {} repeated second returns)\n\
             scans: {} ({} incomplete); packets lost {}, reordered {}, late {}, duplicate {}, stream breaks {}\n",
            self.points,
            self.out_of_range,
            self.duplicate_returns,
            c.scans,
            c.incomplete_scans,
            c.lost_packets,
            c.reordered_packets,
            c.late_packets_dropped,
            c.duplicate_packets,
            c.stream_breaks
        ));
        for (i, sc) in self.scans.iter().enumerate() {
            s.push_str(&format!(
                "  scan {i:>4}: {:>7} points, {:>4} packets, {:.3} s{}{}\n",
                sc.points,
                sc.packets,
                sc.end.saturating_since(sc.start).as_secs_f64(),
                if sc.complete { "" } else { ", incomplete" },
                if sc.lost_packets > 0 { format!(", {} lost", sc.lost_packets) } else { String::new() },
            ));
        }
        s
    }
}

/// Inspects a whole capture file, handing each scan to `on_scan`.
pub fn inspect_file(
    path: &std::path::Path,
    config: &LidarConfig,
    model: Option<LidarModel>,
    mut on_scan: impl FnMut(&Scan),
) -> Result<LidarReport, CaptureError> {
    let mut inspector = Inspector::new(config, model).map_err(CaptureError::Format)?;
    for record in Packets::open(path)? {
        if let Some(scan) = inspector.push_captured(&record?) {
            on_scan(&scan);
        }
    }
    if let Some(scan) = inspector.finish() {
        on_scan(&scan);
    }
    Ok(inspector.report().clone())
}
