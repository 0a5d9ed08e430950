//! Where the receiver's bytes come from: the serial port on the vehicle ([`super::reader`]), a
//! raw-bytes recording (`gnss.raw`, [`RawSource`]), a bare log ([`LogSource`]) or the twin in the
//! simulator. Each yields stamped [`Chunk`]s, and the one decoder ([`GnssDecoder`]) takes them
//! ([`feed_chunk`]), so every source gives the same fixes with the same stamps.

use std::io::Read;

use super::decoder::{DecoderOutput, GnssDecoder};
use crate::msg::GnssFix;
use crate::record::{RawReader, RecordError};
use crate::time::Stamp;

/// What a source gives next.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Chunk {
    /// Bytes, with the receive time of their last byte.
    Bytes(Stamp, Vec<u8>),
    /// Nothing came up to this time (a read timed out): time for the decoder to look at the clock.
    Quiet(Stamp),
    /// The source is exhausted at this time (the end of a file).
    End(Stamp),
}

/// A source of the receiver's bytes.
pub trait ByteSource {
    fn next_chunk(&mut self) -> Result<Chunk, RecordError>;
}

/// Hands one chunk to the decoder: bytes are decoded, quiet time may complete an epoch, the end
/// flushes everything pending.
pub fn feed_chunk(decoder: &mut GnssDecoder, chunk: &Chunk, on_fix: &mut impl FnMut(GnssFix)) {
    match chunk {
        Chunk::Bytes(stamp, bytes) => decoder.feed_fixes(*stamp, bytes, on_fix),
        Chunk::Quiet(now) => decoder.poll(*now, on_fix),
        Chunk::End(now) => decoder.flush(*now, &mut |_| {}, on_fix),
    }
}

/// [`feed_chunk`], with the receiver's IMU samples among the fixes, in the stream's order.
pub fn feed_chunk_all(decoder: &mut GnssDecoder, chunk: &Chunk, on_output: &mut impl FnMut(DecoderOutput)) {
    match chunk {
        Chunk::Bytes(stamp, bytes) => decoder.feed_all(*stamp, bytes, &mut |_| {}, on_output),
        Chunk::Quiet(now) => decoder.poll(*now, &mut |f| on_output(DecoderOutput::Fix(f))),
        Chunk::End(now) => decoder.flush_all(*now, &mut |_| {}, on_output),
    }
}

/// A raw-bytes recording: each record at its receive stamp.
pub struct RawSource<R: Read> {
    reader: RawReader<R>,
    last: Stamp,
}

impl<R: Read> RawSource<R> {
    pub fn new(reader: RawReader<R>) -> RawSource<R> {
        RawSource { reader, last: Stamp::ZERO }
    }

    pub fn reader(&self) -> &RawReader<R> {
        &self.reader
    }
}

impl<R: Read> ByteSource for RawSource<R> {
    fn next_chunk(&mut self) -> Result<Chunk, RecordError> {
        Ok(match self.reader.next_record()? {
            Some(r) => {
                self.last = r.stamp;
                Chunk::Bytes(r.stamp, r.bytes)
            }
            None => Chunk::End(self.last),
        })
    }
}

/// A bare log of the receiver's output, read in chunks of `chunk_bytes`; it has no receive times,
/// so every chunk is at stamp 0 (epochs end by the sentences' times and order, not by quiet gaps).
pub struct LogSource<R: Read> {
    input: R,
    chunk_bytes: usize,
}

impl<R: Read> LogSource<R> {
    pub fn new(input: R, chunk_bytes: usize) -> LogSource<R> {
        LogSource { input, chunk_bytes: chunk_bytes.max(1) }
    }
}

impl<R: Read> ByteSource for LogSource<R> {
    fn next_chunk(&mut self) -> Result<Chunk, RecordError> {
        let mut buf = vec![0u8; self.chunk_bytes];
        loop {
            return match self.input.read(&mut buf) {
                Ok(0) => Ok(Chunk::End(Stamp::ZERO)),
                Ok(n) => {
                    buf.truncate(n);
                    Ok(Chunk::Bytes(Stamp::ZERO, buf))
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => Err(e.into()),
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gnss::GnssConfig;
    use crate::record::{RawHeader, RawWriter};

    #[test]
    fn a_log_and_its_raw_recording_give_the_same_fixes() {
        let text = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/gnss/nmea.log")).unwrap();
        let run = |source: &mut dyn ByteSource| {
            let mut d = GnssDecoder::new(&GnssConfig::default());
            let mut fixes = Vec::new();
            loop {
                let c = source.next_chunk().unwrap();
                feed_chunk(&mut d, &c, &mut |f| fixes.push(f));
                if matches!(c, Chunk::End(_)) {
                    return fixes;
                }
            }
        };
        let from_log = run(&mut LogSource::new(text.as_slice(), 100));
        let mut w = RawWriter::new(Vec::new(), &RawHeader::new("gnss")).unwrap();
        for (i, piece) in text.chunks(77).enumerate() {
            // a 10 Hz receiver's pace: 2 ms between reads
            w.write(Stamp::from_millis(2 * i as u64), piece).unwrap();
        }
        let raw = w.finish().unwrap();
        let from_raw = run(&mut RawSource::new(RawReader::new(raw.as_slice()).unwrap()));
        assert_eq!(from_log.len(), 120);
        assert_eq!(from_raw.len(), from_log.len());
        let positions = |f: &[GnssFix]| f.iter().map(|f| f.position).collect::<Vec<_>>();
        assert_eq!(positions(&from_raw), positions(&from_log));
    }
}
