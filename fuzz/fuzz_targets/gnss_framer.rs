//! The GNSS stream decoder (framer, parsers, epoch assembly) on arbitrary bytes in arbitrary chunks:
//! never a panic, and every byte accounted for.
#![no_main]

use libfuzzer_sys::fuzz_target;
use orchard_nav::gnss::{FrameEvent, Framer, GnssConfig, GnssDecoder};
use orchard_nav::time::Stamp;

fuzz_target!(|data: &[u8]| {
    // the first byte picks a chunk size, so that partial frames cross feed boundaries
    let (chunk, bytes) = match data.split_first() {
        Some((c, rest)) => (usize::from(*c).max(1), rest),
        None => return,
    };
    let mut decoder = GnssDecoder::new(&GnssConfig::default());
    for (i, c) in bytes.chunks(chunk).enumerate() {
        decoder.feed(Stamp(i as u64), c, &mut |_| {}, &mut |_| {});
    }
    decoder.flush(Stamp(u64::MAX), &mut |_| {}, &mut |_| {});
    assert_eq!(decoder.counts.bytes, bytes.len() as u64);

    // the framer alone reports every byte exactly once
    let mut framer = Framer::new(256, 512);
    let mut reported = 0usize;
    let mut sink = |e: FrameEvent<'_>| match e {
        FrameEvent::Sentence { len, .. }
        | FrameEvent::Binary { len, .. }
        | FrameEvent::Error { len, .. }
        | FrameEvent::Noise { len, .. } => reported += len,
    };
    for c in bytes.chunks(chunk) {
        framer.feed(c, &mut sink);
    }
    framer.finish(&mut sink);
    assert_eq!(reported, bytes.len());
});
