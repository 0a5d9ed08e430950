//! `orchard-nav inspect FILE`: what is in a recording. A packet capture (pcap/pcapng) is read as LiDAR
//! packets, anything else as a GNSS receiver log; the report gives counts per message or packet type
//! as named on the wire, errors by kind with where each kind was first seen, and for GNSS a
//! fix-quality timeline.

use serde::Serialize;
use std::collections::BTreeMap;

use crate::gnss::{FirstSeen, FixQuality, GnssConfig, GnssDecoder, GnssFix, Located, Message};
use crate::time::Stamp;

/// What kind of file it is, from its first bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileKind {
    Pcap,
    PcapNg,
    GnssLog,
}

pub fn detect(head: &[u8]) -> FileKind {
    match head.get(..4) {
        Some(
            [0xd4, 0xc3, 0xb2, 0xa1] | [0xa1, 0xb2, 0xc3, 0xd4] | [0x4d, 0x3c, 0xb2, 0xa1] | [0xa1, 0xb2, 0x3c, 0x4d],
        ) => FileKind::Pcap,
        Some([0x0a, 0x0d, 0x0d, 0x0a]) => FileKind::PcapNg,
        _ => FileKind::GnssLog,
    }
}

/// A run of consecutive fixes of one quality.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct QualitySpan {
    pub quality: FixQuality,
    pub status: i8,
    pub fixes: u64,
    /// UTC time of day of its first and last fix (s), when the sentences carry time.
    pub first_time_s: Option<f64>,
    pub last_time_s: Option<f64>,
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
}

fn family(m: &Message) -> &'static str {
    match m {
        Message::Novatel(_) => "NovAtel",
        Message::Fpd(_) | Message::Gtimu(_) => "FPD",
        Message::Chc(_) => "CHC",
        _ => "NMEA",
    }
}

/// Decodes a GNSS log; every fix also goes to `on_fix` (for `--dump`).
pub fn inspect_gnss(bytes: &[u8], config: &GnssConfig, mut on_fix: impl FnMut(&GnssFix)) -> GnssReport {
    let mut decoder = GnssDecoder::new(config);
    let mut timeline: Vec<QualitySpan> = Vec::new();
    let mut add = |f: GnssFix| {
        on_fix(&f);
        let t = f.time_of_day_ms.map(|ms| f64::from(ms) / 1000.0);
        match timeline.last_mut() {
            Some(span) if span.quality == f.quality => {
                span.fixes += 1;
                span.last_time_s = t.or(span.last_time_s);
            }
            _ => timeline.push(QualitySpan {
                quality: f.quality,
                status: f.status,
                fixes: 1,
                first_time_s: t,
                last_time_s: t,
            }),
        }
    };
    let mut families = std::collections::BTreeSet::new();
    let mut note = |l: &Located| {
        families.insert(family(&l.sentence.message));
    };
    decoder.feed(Stamp::ZERO, bytes, &mut note, &mut add);
    decoder.flush(Stamp::ZERO, &mut note, &mut add);
    let c = &decoder.counts;
    let families: Vec<&str> = families.into_iter().collect();
    let mut counts = c.sentences.clone();
    counts.extend(c.binary.iter().map(|(k, v)| (k.clone(), *v)));
    GnssReport {
        format: if families.is_empty() { "unknown".into() } else { families.join("+") },
        counts,
        errors: c.errors.clone(),
        bytes: c.bytes,
        noise_bytes: c.noise_bytes,
        fixes: c.fixes,
        timeline,
    }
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
        let mut s =
            format!("{name}: GNSS receiver log ({}), {} bytes, {} fixes\n", self.format, self.bytes, self.fixes);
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
            s.push_str(&format!(
                "  {} – {}  {:<15} status {:>2}  {:>6} fixes\n",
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
    fn file_kinds_are_told_by_their_magic() {
        assert_eq!(detect(&[0xd4, 0xc3, 0xb2, 0xa1, 2, 0]), FileKind::Pcap);
        assert_eq!(detect(&[0x0a, 0x0d, 0x0d, 0x0a]), FileKind::PcapNg);
        assert_eq!(detect(b"$GPGGA"), FileKind::GnssLog);
        assert_eq!(detect(b""), FileKind::GnssLog);
    }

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
        let r = inspect_gnss(log.as_bytes(), &GnssConfig::default(), |_| {});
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
