//! What `orchard-nav inspect FILE` needs for a packet capture: a stream of datagrams through the
//! vehicle's [`ScanPipeline`], and a [`LidarReport`] out — packet kinds, UDP ports, errors by kind
//! with the first record of each, the scans with their counts — each finished scan handed to the
//! caller (to dump as PLY). The model is the configured one or, with `model = None`, the one the
//! first point packet shows. Record numbers are 1-based, as Wireshark numbers frames.

use serde::Serialize;
use std::collections::BTreeMap;

use super::pcap::CaptureError;
use super::pipeline::{DatagramSource, FirstPacket, PcapSource, ScanPipeline, SourceItem};
use super::scan::ScanCounts;
use super::{LidarConfig, LidarModel};
use crate::msg::Scan;
use crate::time::{Stamp, TimeBase};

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
    /// UTC of stamp 0: the recording's, or the first record's second.
    pub time_base: Option<TimeBase>,
    /// Stamps of the first and last datagram.
    pub first_capture: Option<Stamp>,
    pub last_capture: Option<Stamp>,
    /// Why reading stopped before the end of the file (everything before it is in the report).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// The pipeline with what `inspect` adds to it: ports, time span, one summary per scan.
pub struct Inspector {
    pipeline: ScanPipeline,
    ports: BTreeMap<u16, u64>,
    first: Option<Stamp>,
    last: Option<Stamp>,
    scans: Vec<ScanSummary>,
}

impl Inspector {
    /// `model`: the model to decode as, or `None` to take it from the first point packet.
    pub fn new(config: &LidarConfig, model: Option<LidarModel>) -> Result<Inspector, String> {
        Ok(Inspector {
            pipeline: ScanPipeline::new(config, model)?,
            ports: BTreeMap::new(),
            first: None,
            last: None,
            scans: Vec::new(),
        })
    }

    /// One item of a source; returns the scan it finished, if any.
    pub fn push(&mut self, item: &SourceItem) -> Option<Scan> {
        let scan = match item {
            SourceItem::Datagram(d) => {
                self.first.get_or_insert(d.stamp);
                self.last = Some(d.stamp);
                *self.ports.entry(d.dst_port).or_default() += 1;
                self.pipeline.push(d)
            }
            SourceItem::NotUdp(e) => {
                self.pipeline.not_udp(e);
                None
            }
            SourceItem::Idle | SourceItem::End => None,
        };
        self.note(scan)
    }

    /// Ends the stream: the scan in progress, if any.
    pub fn finish(&mut self) -> Option<Scan> {
        let scan = self.pipeline.finish();
        self.note(scan)
    }

    fn note(&mut self, scan: Option<Scan>) -> Option<Scan> {
        if let Some(s) = &scan {
            self.scans.push(ScanSummary {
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

    pub fn report(&self) -> LidarReport {
        let c = self.pipeline.counts();
        LidarReport {
            format: String::new(),
            counts: c.counts.clone(),
            records: c.records,
            packets: c.packets.clone(),
            ports: self.ports.clone(),
            errors: c.errors.clone(),
            model: c.model,
            device_info_packets: c.device_info_packets,
            points: c.points,
            out_of_range: c.out_of_range,
            duplicate_returns: c.duplicate_returns,
            scans: self.scans.clone(),
            scan_counts: c.scans,
            time_base: None,
            first_capture: self.first,
            last_capture: self.last,
            error: None,
        }
    }
}

impl LidarReport {
    /// The text summary `inspect` prints.
    pub fn render(&self, name: &str) -> String {
        let model = self.model.map_or("no LiDAR model found", LidarModel::name);
        let span = match (self.first_capture, self.last_capture) {
            (Some(a), Some(b)) => b.saturating_since(a).as_secs_f64(),
            _ => 0.0,
        };
        let mut s = format!("{name}: LiDAR capture ({model}), {} records over {span:.3} s\n", self.records);
        if let Some(e) = &self.error {
            s.push_str(&format!("capture: {e}; the report covers the records before it\n"));
        }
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

/// Inspects a capture as it streams from `source`, handing each scan to `on_scan`. A damaged record
/// ends the reading: the report covers what came before it and says where (`error`).
pub fn inspect_capture<R: std::io::Read>(
    mut source: PcapSource<R>,
    inspector: &mut Inspector,
    on_scan: &mut impl FnMut(&Scan),
) -> Result<LidarReport, CaptureError> {
    let mut stopped = None;
    loop {
        let item = match source.next_item() {
            Ok(SourceItem::End) => break,
            Ok(item) => item,
            // a damaged record: the file cannot be read on, what came before stands
            Err(e @ CaptureError::Record { .. }) => {
                stopped = Some(e.to_string());
                break;
            }
            Err(e) => return Err(e),
        };
        if let Some(scan) = inspector.push(&item) {
            on_scan(&scan);
        }
    }
    if let Some(scan) = inspector.finish() {
        on_scan(&scan);
    }
    let mut report = inspector.report();
    report.time_base = source.time_base();
    report.error = stopped;
    Ok(report)
}
