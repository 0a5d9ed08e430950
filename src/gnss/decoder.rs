//! Bytes in, fixes out: the framer, the parsers and the epoch assembler in one pure state machine,
//! with counters of everything seen. The serial reader, `inspect` and the replay all drive it.
//!
//! Time is an input, in the shape of `motor::machine::DriveMachine`: bytes come with their receive
//! [`Stamp`], and an epoch whose last sentence is not known yet is complete when the line has been
//! quiet for `[gnss] epoch_gap_ms` — [`GnssDecoder::next_deadline`] says when that is, and
//! [`GnssDecoder::poll`] (or bytes arriving after it) completes the epoch. So a live port, a raw
//! recording and a log emit the same fixes with the same stamps, whatever the reads' sizes.

use serde::Serialize;
use std::collections::BTreeMap;
use std::time::Duration;

use super::config::GnssConfig;
use super::fix::EpochAssembler;
use super::framer::{FrameEvent, Framer};
use super::imu::ReceiverImu;
use super::sentence::Message;
use super::sentence::{Sentence, parse_sentence};
use crate::msg::GnssFix;
use crate::time::Stamp;

/// What the decoder gives: a completed fix, or one of the receiver's IMU sentences (which need no
/// epoch: each is a sample of its own).
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)] // a fix ten times a second, one at a time: not worth a box
pub enum DecoderOutput {
    Fix(GnssFix),
    Imu(ReceiverImu),
}

/// A `$GTIMU` line: an IMU sample and nothing of an epoch.
fn is_imu_only(text: &str) -> bool {
    text.get(1..6).is_some_and(|a| a.eq_ignore_ascii_case("GTIMU"))
}

/// The IMU sample an INS sentence carries, if it carries one.
fn imu_of(stamp: Stamp, m: &Message) -> Option<ReceiverImu> {
    match m {
        Message::Gtimu(g) => {
            Some(ReceiverImu { stamp, gps_seconds: g.gps_seconds, gyro_dps: g.gyro_dps, accel_g: g.accel_g })
        }
        Message::Chc(c) => {
            Some(ReceiverImu { stamp, gps_seconds: c.gps_seconds, gyro_dps: c.gyro_dps, accel_g: c.accel_g })
        }
        _ => None,
    }
}

/// Where an error kind was first seen.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FirstSeen {
    pub count: u64,
    /// 1-based line and byte offset of its first occurrence.
    pub first_line: u64,
    pub first_offset: u64,
    /// The first occurrence's message.
    pub first_message: String,
}

/// Everything the decoder has seen.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize)]
pub struct DecoderCounts {
    /// Decoded sentences by wire name (`GGA`, `BESTPOSA`, `GPFPD`, …).
    pub sentences: BTreeMap<String, u64>,
    /// Checksum-valid binary frames by kind (`RTCM3`, `UBX`, `NovAtel binary`).
    pub binary: BTreeMap<String, u64>,
    /// Rejected frames and undecodable sentences by kind.
    pub errors: BTreeMap<String, FirstSeen>,
    pub noise_bytes: u64,
    pub bytes: u64,
    pub fixes: u64,
    /// IMU sentences (`$GTIMU`, `$GPCHC`) with a sample in them.
    pub imu_samples: u64,
}

impl DecoderCounts {
    fn error(&mut self, kind: &str, line: u64, offset: u64, message: String) {
        self.errors.entry(kind.to_owned()).and_modify(|e| e.count += 1).or_insert(FirstSeen {
            count: 1,
            first_line: line,
            first_offset: offset,
            first_message: message,
        });
    }

    pub fn error_total(&self) -> u64 {
        self.errors.values().map(|e| e.count).sum()
    }
}

/// One decoded sentence with its place in the stream.
#[derive(Debug, Clone, PartialEq)]
pub struct Located {
    pub line: u64,
    pub offset: u64,
    pub sentence: Sentence,
}

/// The receiver stream decoder.
#[derive(Debug, Clone)]
pub struct GnssDecoder {
    framer: Framer,
    assembler: EpochAssembler,
    epoch_gap: Duration,
    /// Receive time of the latest bytes that belong to an epoch: a sentence other than an IMU-only
    /// one (`$GTIMU` comes 50–100 times a second between the epochs and never ends one), or
    /// anything else on the line.
    last_bytes: Option<Stamp>,
    pub counts: DecoderCounts,
}

impl GnssDecoder {
    pub fn new(config: &GnssConfig) -> Self {
        GnssDecoder {
            framer: Framer::new(config.max_line_len, config.max_log_len),
            assembler: EpochAssembler::new(config),
            epoch_gap: Duration::from_millis(config.epoch_gap_ms),
            last_bytes: None,
            counts: DecoderCounts::default(),
        }
    }

    /// When the epoch in progress is complete if no byte arrives before: `epoch_gap_ms` after the
    /// latest bytes. `None` when no epoch is in progress.
    pub fn next_deadline(&self) -> Option<Stamp> {
        if self.assembler.pending() { self.last_bytes.map(|t| t.saturating_add(self.epoch_gap)) } else { None }
    }

    /// Time has come to `now`: at or past [`Self::next_deadline`], the epoch in progress goes to
    /// `on_fix` (a partial line stays pending).
    pub fn poll(&mut self, now: Stamp, on_fix: &mut impl FnMut(GnssFix)) {
        if self.next_deadline().is_some_and(|d| now >= d) {
            let Self { assembler, counts, .. } = self;
            assembler.flush(&mut |f: GnssFix| {
                counts.fixes += 1;
                on_fix(f)
            });
        }
    }

    /// Feeds bytes received at `stamp`. Each decoded sentence goes to `on_sentence`, each completed
    /// fix to `on_fix` (IMU sentences are counted, not reported: [`Self::feed_all`] gives them). Bytes
    /// that arrive after the quiet gap first complete the epoch in progress (as [`Self::poll`] at
    /// `stamp` would).
    pub fn feed(
        &mut self,
        stamp: Stamp,
        bytes: &[u8],
        on_sentence: &mut impl FnMut(&Located),
        on_fix: &mut impl FnMut(GnssFix),
    ) {
        self.feed_all(stamp, bytes, on_sentence, &mut |o| {
            if let DecoderOutput::Fix(f) = o {
                on_fix(f)
            }
        });
    }

    /// [`Self::feed`], with the fixes and the IMU samples in the order the stream completes them.
    pub fn feed_all(
        &mut self,
        stamp: Stamp,
        bytes: &[u8],
        on_sentence: &mut impl FnMut(&Located),
        on_output: &mut impl FnMut(DecoderOutput),
    ) {
        if bytes.is_empty() {
            return;
        }
        self.poll(stamp, &mut |f| on_output(DecoderOutput::Fix(f)));
        self.counts.bytes += bytes.len() as u64;
        let Self { framer, assembler, counts, last_bytes, .. } = self;
        framer.feed(bytes, &mut |e| {
            if !matches!(&e, FrameEvent::Sentence { text, .. } if is_imu_only(text)) {
                *last_bytes = Some(stamp);
            }
            handle(e, stamp, assembler, counts, on_sentence, on_output)
        });
    }

    /// Ends the stream: pending bytes and the epoch in progress out.
    pub fn flush(&mut self, stamp: Stamp, on_sentence: &mut impl FnMut(&Located), on_fix: &mut impl FnMut(GnssFix)) {
        self.flush_all(stamp, on_sentence, &mut |o| {
            if let DecoderOutput::Fix(f) = o {
                on_fix(f)
            }
        });
    }

    /// [`Self::flush`], IMU samples included.
    pub fn flush_all(
        &mut self,
        stamp: Stamp,
        on_sentence: &mut impl FnMut(&Located),
        on_output: &mut impl FnMut(DecoderOutput),
    ) {
        let Self { framer, assembler, counts, .. } = self;
        framer.finish(&mut |e| handle(e, stamp, assembler, counts, on_sentence, on_output));
        let mut counted = |f: GnssFix| {
            counts.fixes += 1;
            on_output(DecoderOutput::Fix(f))
        };
        assembler.flush(&mut counted);
    }

    /// The epoch assembler's counters (late and ignored sentences).
    pub fn assembler_counts(&self) -> super::fix::AssemblerCounts {
        self.assembler.counts
    }

    /// Fixes only; sentences are counted, not reported.
    pub fn feed_fixes(&mut self, stamp: Stamp, bytes: &[u8], on_fix: &mut impl FnMut(GnssFix)) {
        self.feed(stamp, bytes, &mut |_| {}, on_fix);
    }
}

fn handle(
    e: FrameEvent<'_>,
    stamp: Stamp,
    assembler: &mut EpochAssembler,
    counts: &mut DecoderCounts,
    on_sentence: &mut impl FnMut(&Located),
    on_output: &mut impl FnMut(DecoderOutput),
) {
    match e {
        FrameEvent::Sentence { kind, text, offset, line, .. } => match parse_sentence(kind, text) {
            Ok(sentence) => {
                *counts.sentences.entry(sentence.name.clone()).or_insert(0) += 1;
                let located = Located { line, offset, sentence };
                on_sentence(&located);
                let mut counted = |f: GnssFix| {
                    counts.fixes += 1;
                    on_output(DecoderOutput::Fix(f))
                };
                assembler.push(stamp, &located.sentence, &mut counted);
                if let Some(imu) = imu_of(stamp, &located.sentence.message) {
                    counts.imu_samples += 1;
                    on_output(DecoderOutput::Imu(imu));
                }
            }
            Err(err) => counts.error(err.kind(), line, offset, err.to_string()),
        },
        FrameEvent::Binary { kind, .. } => *counts.binary.entry(kind.as_str().to_owned()).or_insert(0) += 1,
        FrameEvent::Error { error, offset, line, .. } => counts.error(error.kind(), line, offset, error.to_string()),
        FrameEvent::Noise { len, .. } => counts.noise_bytes += len as u64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_sentences_by_wire_name_and_errors_with_their_first_line() {
        let mut d = GnssDecoder::new(&GnssConfig::default());
        let good = "$GNGGA,092542.00,4846.4008666,N,00854.7249096,E,4,12,0.47,419.166,M,47.535,M,0.0,0000*66\r\n";
        let stream = format!("{good}{}{}", good.replace("*66", "*67"), crate::gnss::nmea::finish_sentence("GPGGA,1"));
        let mut fixes = Vec::new();
        d.feed(Stamp(1), stream.as_bytes(), &mut |_| {}, &mut |f| fixes.push(f));
        d.flush(Stamp(2), &mut |_| {}, &mut |f| fixes.push(f));
        assert_eq!(d.counts.sentences.get("GGA"), Some(&1));
        let bad = &d.counts.errors["bad_checksum"];
        assert_eq!((bad.count, bad.first_line), (1, 2));
        let short = &d.counts.errors["field_count"];
        assert_eq!((short.count, short.first_line), (1, 3));
        assert!(short.first_message.contains("GPGGA: 1 fields"), "{}", short.first_message);
        assert_eq!(fixes.len(), 1);
        assert_eq!(d.counts.fixes, 1);
        assert_eq!(d.counts.bytes, stream.len() as u64);
    }

    #[test]
    fn imu_sentences_between_the_epochs_neither_end_one_nor_hold_it_back() {
        let ms = |m: u64| Stamp::from_millis(m);
        let gga = "$GNGGA,092542.00,4846.4008666,N,00854.7249096,E,4,12,0.47,419.166,M,47.535,M,0.0,0000*66\r\n";
        let imu = |t: f64| {
            crate::gnss::fpd::Gtimu { gps_week: 2314, gps_seconds: t, accel_g: [0.0, 0.0, 1.0], ..Default::default() }
                .encode()
        };
        let mut d = GnssDecoder::new(&GnssConfig::default());
        let mut out = Vec::new();
        d.feed_all(ms(100), gga.as_bytes(), &mut |_| {}, &mut |o| out.push(o));
        // GTIMU every 20 ms after the epoch's last sentence: the epoch still ends 50 ms after it
        for k in 1..=4u64 {
            d.feed_all(ms(100 + 20 * k), imu(k as f64 * 0.02).as_bytes(), &mut |_| {}, &mut |o| out.push(o));
            if k == 2 {
                assert_eq!(d.next_deadline(), Some(ms(150)), "the IMU's sentences do not move the epoch's end");
            }
        }
        let fixes = out.iter().filter(|o| matches!(o, DecoderOutput::Fix(_))).count();
        let samples = out.iter().filter(|o| matches!(o, DecoderOutput::Imu(_))).count();
        assert_eq!((fixes, samples), (1, 4), "the sentence at 160 ms found the epoch complete");
        assert_eq!(d.counts.imu_samples, 4);
    }

    #[test]
    fn an_epoch_is_complete_after_the_quiet_gap_whoever_reads_the_line() {
        let gga = "$GNGGA,092542.00,4846.4008666,N,00854.7249096,E,4,12,0.47,419.166,M,47.535,M,0.0,0000*66\r\n";
        let ms = |m: u64| Stamp::from_millis(m);
        // one read, or the same bytes in two reads: the fix comes out at 50 ms after the last byte
        for cut in [gga.len(), 20] {
            let mut d = GnssDecoder::new(&GnssConfig::default());
            let mut fixes = Vec::new();
            let (a, b) = gga.as_bytes().split_at(cut);
            d.feed_fixes(ms(100), a, &mut |f| fixes.push(f));
            d.feed_fixes(ms(103), b, &mut |f| fixes.push(f));
            let last = if b.is_empty() { ms(100) } else { ms(103) };
            assert_eq!(d.next_deadline(), Some(last.saturating_add(Duration::from_millis(50))));
            d.poll(ms(140), &mut |f| fixes.push(f));
            assert!(fixes.is_empty(), "not before the gap");
            d.poll(ms(160), &mut |f| fixes.push(f));
            assert_eq!(fixes.len(), 1);
            assert_eq!(fixes[0].stamp, last, "the fix keeps the stamp of its last sentence");
            assert_eq!(d.next_deadline(), None);
        }
        // bytes arriving after the gap complete the epoch before they are decoded
        let mut d = GnssDecoder::new(&GnssConfig::default());
        let mut fixes = Vec::new();
        d.feed_fixes(ms(0), gga.as_bytes(), &mut |f| fixes.push(f));
        d.feed_fixes(ms(100), gga.replace("092542.00", "092542.10").as_bytes(), &mut |f| fixes.push(f));
        assert_eq!(fixes.len(), 1);
        assert_eq!(fixes[0].stamp, ms(0));
    }
}
