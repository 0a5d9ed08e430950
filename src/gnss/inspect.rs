//! What `orchard-nav inspect` reports of a GNSS receiver log: counts per message type as named on
//! the wire, errors by kind with where each kind was first seen, and a fix-quality timeline.
//!
//! A GNSS log is either the receiver's bare byte stream (a capture with `cat`, a vendor tool's log)
//! or a raw-bytes recording ([`crate::record`]) that keeps the receive time of every chunk; the
//! latter is told by its magic line and decoded chunk by chunk at its stamps, so the timeline gives
//! receive times and the report the latency from each epoch to the receipt of its last byte. Both
//! stream: memory is bounded by a chunk and the framer's longest line, not by the file.

use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::io::Read;

use super::source::{ByteSource, Chunk, LogSource};
use super::{FirstSeen, GnssConfig, GnssDecoder, Located, Message};
use crate::msg::{FixQuality, GnssFix};
use crate::record::{RawReader, RecordError, Spread, is_raw};
use crate::time::Stamp;

/// A run of consecutive fixes of one quality.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct QualitySpan {
    pub quality: FixQuality,
    pub status: i8,
    pub fixes: u64,
    /// UTC time of day of its first and last fix (s), when the sentences carry time.
    pub first_time_s: Option<f64>,
    pub last_time_s: Option<f64>,
    /// Receive stamps of its first and last fix (s on the recorder's clock), for a recording.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub first_receive_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub last_receive_s: Option<f64>,
}

/// What the raw-bytes recording itself says (`record::raw`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecordingSummary {
    /// The header's device.
    pub device: String,
    /// UTC of stamp 0, from the header.
    pub start_unix_s: Option<f64>,
    pub records: u64,
    /// Receive stamps of the first and last record (s on the recorder's clock).
    pub first_stamp_s: Option<f64>,
    pub last_stamp_s: Option<f64>,
    /// Receive time of each fix minus the epoch time its sentences carry (needs `start_unix_s`).
    pub latency_ms: Option<Spread>,
    /// Why reading stopped before the end (a file cut short, a corrupt record).
    pub error: Option<String>,
}

/// The report on a GNSS log.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GnssReport {
    /// Sentence families present: "NMEA", "NovAtel", "FPD", "CHC", joined with "+".
    pub format: String,
    /// Sentences by wire name, and binary frames by kind.
    pub counts: BTreeMap<String, u64>,
    pub errors: BTreeMap<String, FirstSeen>,
    pub bytes: u64,
    pub noise_bytes: u64,
    pub fixes: u64,
    pub timeline: Vec<QualitySpan>,
    /// Present when the file was a raw-bytes recording.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<RecordingSummary>,
}

fn family(m: &Message) -> &'static str {
    match m {
        Message::Novatel(_) => "NovAtel",
        Message::Fpd(_) | Message::Gtimu(_) => "FPD",
        Message::Chc(_) => "CHC",
        _ => "NMEA",
    }
}

const DAY_MS: f64 = 86_400_000.0;

/// The decoder and what the report gathers from it, fed chunk by chunk.
struct Summariser<'a> {
    decoder: GnssDecoder,
    timeline: Vec<QualitySpan>,
    families: BTreeSet<&'static str>,
    /// UTC of stamp 0 in ms, when the receive stamps mean something.
    start_unix_ms: Option<f64>,
    stamped: bool,
    latencies_ms: Vec<f64>,
    on_fix: &'a mut dyn FnMut(&GnssFix),
}

impl<'a> Summariser<'a> {
    fn new(config: &GnssConfig, stamped: bool, start_unix_s: Option<f64>, on_fix: &'a mut dyn FnMut(&GnssFix)) -> Self {
        Summariser {
            decoder: GnssDecoder::new(config),
            timeline: Vec::new(),
            families: BTreeSet::new(),
            start_unix_ms: start_unix_s.map(|s| s * 1000.0),
            stamped,
            latencies_ms: Vec::new(),
            on_fix,
        }
    }

    fn add(&mut self, f: GnssFix) {
        (self.on_fix)(&f);
        let t = f.time_of_day_ms.map(|ms| f64::from(ms) / 1000.0);
        let received = self.stamped.then(|| f.stamp.as_secs_f64());
        if let (Some(start_ms), Some(tod_ms)) = (self.start_unix_ms, f.time_of_day_ms) {
            let received_tod_ms = (start_ms + f.stamp.as_nanos() as f64 / 1e6).rem_euclid(DAY_MS);
            // across midnight: the nearest reading
            let d = (received_tod_ms - f64::from(tod_ms) + DAY_MS / 2.0).rem_euclid(DAY_MS) - DAY_MS / 2.0;
            self.latencies_ms.push(d);
        }
        match self.timeline.last_mut() {
            Some(span) if span.quality == f.quality => {
                span.fixes += 1;
                span.last_time_s = t.or(span.last_time_s);
                span.last_receive_s = received.or(span.last_receive_s);
            }
            _ => self.timeline.push(QualitySpan {
                quality: f.quality,
                status: f.status,
                fixes: 1,
                first_time_s: t,
                last_time_s: t,
                first_receive_s: received,
                last_receive_s: received,
            }),
        }
    }

    fn feed(&mut self, stamp: Stamp, bytes: &[u8]) {
        let mut fixes = Vec::new();
        let families = &mut self.families;
        self.decoder.feed(
            stamp,
            bytes,
            &mut |l: &Located| {
                families.insert(family(&l.sentence.message));
            },
            &mut |f| fixes.push(f),
        );
        for f in fixes {
            self.add(f);
        }
    }

    fn finish(mut self, stamp: Stamp, recording: Option<RecordingSummary>) -> GnssReport {
        let mut fixes = Vec::new();
        let families = &mut self.families;
        self.decoder.flush(
            stamp,
            &mut |l: &Located| {
                families.insert(family(&l.sentence.message));
            },
            &mut |f| fixes.push(f),
        );
        for f in fixes {
            self.add(f);
        }
        let recording =
            recording.map(|r| RecordingSummary { latency_ms: Spread::of(std::mem::take(&mut self.latencies_ms)), ..r });
        let c = &self.decoder.counts;
        let mut errors = c.errors.clone();
        if let Some(e) = recording.as_ref().and_then(|r| r.error.as_ref()) {
            // the recording's own fault, beside the decoder's: one place for every error
            let offset = self.decoder.counts.bytes;
            errors.insert(
                "recording".to_owned(),
                FirstSeen { count: 1, first_line: 0, first_offset: offset, first_message: e.clone() },
            );
        }
        let families: Vec<&str> = self.families.iter().copied().collect();
        let mut counts = c.sentences.clone();
        counts.extend(c.binary.iter().map(|(k, v)| (k.clone(), *v)));
        GnssReport {
            format: if families.is_empty() { "unknown".into() } else { families.join("+") },
            counts,
            errors,
            bytes: c.bytes,
            noise_bytes: c.noise_bytes,
            fixes: c.fixes,
            timeline: self.timeline,
            recording,
        }
    }
}

/// Bytes read at a time from a log: the framer bounds a line, so memory stays this and a line.
const CHUNK_BYTES: usize = 64 * 1024;

/// Decodes a GNSS log as it streams in; every fix also goes to `on_fix` (for `--dump`). A raw-bytes
/// recording (`record::raw`) is recognised by its magic and read with its receive stamps
/// ([`inspect_gnss_recording`]).
pub fn inspect_gnss(
    mut input: impl std::io::BufRead,
    config: &GnssConfig,
    mut on_fix: impl FnMut(&GnssFix),
) -> std::io::Result<GnssReport> {
    if is_raw(input.fill_buf()?) {
        return Ok(inspect_gnss_recording(input, config, on_fix));
    }
    let mut s = Summariser::new(config, false, None, &mut on_fix);
    let mut source = LogSource::new(input, CHUNK_BYTES);
    loop {
        match source.next_chunk() {
            Ok(Chunk::Bytes(stamp, bytes)) => s.feed(stamp, &bytes),
            Ok(Chunk::Quiet(_)) => {}
            Ok(Chunk::End(stamp)) => return Ok(s.finish(stamp, None)),
            Err(RecordError::Io(e)) => return Err(e),
            Err(e) => return Err(std::io::Error::other(e)),
        }
    }
}

/// Decodes a raw-bytes recording of a GNSS receiver, each record at its receive stamp, as the serial
/// reader would have. A recording cut short or corrupt is decoded up to its last good record and the
/// reason is in [`RecordingSummary::error`]; an unreadable header gives an empty report saying why.
pub fn inspect_gnss_recording(input: impl Read, config: &GnssConfig, mut on_fix: impl FnMut(&GnssFix)) -> GnssReport {
    let mut reader = match RawReader::new(input) {
        Ok(r) => r,
        Err(e) => {
            let s = Summariser::new(config, true, None, &mut on_fix);
            let summary = RecordingSummary {
                device: String::new(),
                start_unix_s: None,
                records: 0,
                first_stamp_s: None,
                last_stamp_s: None,
                latency_ms: None,
                error: Some(e.to_string()),
            };
            return s.finish(Stamp::ZERO, Some(summary));
        }
    };
    let header = reader.header().clone();
    let mut s = Summariser::new(config, true, header.start_unix_s, &mut on_fix);
    let (mut first, mut last, mut error) = (None, None, None);
    loop {
        match reader.next_record() {
            Ok(Some(r)) => {
                first = first.or(Some(r.stamp));
                last = Some(r.stamp);
                s.feed(r.stamp, &r.bytes);
            }
            Ok(None) => break,
            Err(e) => {
                error = Some(e.to_string());
                break;
            }
        }
    }
    let summary = RecordingSummary {
        device: header.device,
        start_unix_s: header.start_unix_s,
        records: reader.records(),
        first_stamp_s: first.map(Stamp::as_secs_f64),
        last_stamp_s: last.map(Stamp::as_secs_f64),
        latency_ms: None,
        error,
    };
    s.finish(last.unwrap_or(Stamp::ZERO), Some(summary))
}

fn hms(t: Option<f64>) -> String {
    t.map(|s| {
        let whole = s as u64;
        format!("{:02}:{:02}:{:05.2}", whole / 3600, whole / 60 % 60, s - (whole - whole % 60) as f64)
    })
    .unwrap_or_else(|| "--:--:--".into())
}

impl GnssReport {
    /// The human-readable summary.
    pub fn render(&self, name: &str) -> String {
        let mut s = match &self.recording {
            None => {
                format!("{name}: GNSS receiver log ({}), {} bytes, {} fixes\n", self.format, self.bytes, self.fixes)
            }
            Some(r) => {
                let span = match (r.first_stamp_s, r.last_stamp_s) {
                    (Some(a), Some(b)) => format!(", receive stamps {a:.3} – {b:.3} s"),
                    _ => String::new(),
                };
                let mut s = format!(
                    "{name}: raw-bytes recording of \"{}\" ({}), {} records, {} bytes{span}, {} fixes\n",
                    r.device, self.format, r.records, self.bytes, self.fixes
                );
                if let Some(l) = r.latency_ms {
                    s.push_str(&format!(
                        "latency, epoch to receive: min {:.1} ms, median {:.1} ms, max {:.1} ms\n",
                        l.min, l.median, l.max
                    ));
                }
                if let Some(e) = &r.error {
                    s.push_str(&format!("recording: {e}\n"));
                }
                s
            }
        };
        s.push_str("messages:\n");
        for (k, v) in &self.counts {
            s.push_str(&format!("  {k:<16} {v:>8}\n"));
        }
        if self.noise_bytes > 0 {
            s.push_str(&format!("  {:<16} {:>8}\n", "(noise bytes)", self.noise_bytes));
        }
        if self.errors.is_empty() {
            s.push_str("errors: none\n");
        } else {
            s.push_str("errors:\n");
            for (k, e) in &self.errors {
                s.push_str(&format!(
                    "  {k:<16} {:>8}  first at line {} (byte {}): {}\n",
                    e.count, e.first_line, e.first_offset, e.first_message
                ));
            }
        }
        s.push_str("fix quality timeline (UTC):\n");
        for span in &self.timeline {
            let received = match (span.first_receive_s, span.last_receive_s) {
                (Some(a), Some(b)) => format!("  received {a:.3} – {b:.3} s"),
                _ => String::new(),
            };
            s.push_str(&format!(
                "  {} – {}  {:<15} status {:>2}  {:>6} fixes{received}\n",
                hms(span.first_time_s),
                hms(span.last_time_s),
                span.quality.as_str(),
                span.status,
                span.fixes
            ));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_timeline_groups_fixes_by_quality() {
        let mut log = String::new();
        for (i, q) in [4, 4, 5, 1, 4].iter().enumerate() {
            let g = crate::gnss::nmea::Gga {
                time_of_day_ms: Some(1000 * i as u32),
                lat_deg: Some(40.0),
                lon_deg: Some(116.0),
                quality: *q,
                ..Default::default()
            };
            log.push_str(&g.encode("GN"));
        }
        let r = inspect_gnss(log.as_bytes(), &GnssConfig::default(), |_| {}).unwrap();
        let q: Vec<_> = r.timeline.iter().map(|s| (s.quality, s.fixes)).collect();
        assert_eq!(
            q,
            [(FixQuality::RtkFixed, 2), (FixQuality::RtkFloat, 1), (FixQuality::Single, 1), (FixQuality::RtkFixed, 1)]
        );
        assert_eq!(r.timeline[0].last_time_s, Some(1.0));
        assert_eq!(r.format, "NMEA");
        assert!(r.render("x").contains("rtk_fixed"));
    }
}
