//! The raw-bytes recording (format in the [module above](super)): a writer that refuses what a
//! reader would refuse, and a reader that streams records from any [`Read`] without holding the
//! file.

use serde::{Deserialize, Serialize};
use std::io::{Read, Write};

use super::RecordError;
use crate::time::Stamp;

/// The magic line's prefix; the version and a line feed follow.
pub const MAGIC: &[u8] = b"ORCHARD-RAW ";
const VERSION: &str = "1";
const MAX_HEADER_LEN: usize = 4096;
/// Longest record: far above any serial read, short enough to refuse a corrupt length quickly.
pub const MAX_RECORD_LEN: u32 = 1 << 20;
const RECORD_HEAD_LEN: u64 = 12;

/// Whether `head` (the first bytes of a file) starts a raw recording.
pub fn is_raw(head: &[u8]) -> bool {
    head.starts_with(MAGIC)
}

/// The header line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RawHeader {
    /// What was recorded: "gnss" for the receiver's serial stream.
    pub device: String,
    /// UTC time of stamp 0, seconds since 1970, when the recorder knew it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_unix_s: Option<f64>,
    /// Baud rate of the port, for serial devices.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baud: Option<u32>,
    /// Who wrote it: "orchard-nav record", "orchard-nav simulate (seed 7)", ….
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
}

impl RawHeader {
    pub fn new(device: &str) -> Self {
        RawHeader { device: device.into(), start_unix_s: None, baud: None, source: None }
    }
}

/// One chunk of bytes and when its last byte was received.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawRecord {
    pub stamp: Stamp,
    pub bytes: Vec<u8>,
}

/// Writes a raw recording.
#[derive(Debug)]
pub struct RawWriter<W: Write> {
    out: W,
    last: Option<Stamp>,
    records: u64,
    bytes_written: u64,
}

impl<W: Write> RawWriter<W> {
    /// Writes the magic and header lines.
    pub fn new(mut out: W, header: &RawHeader) -> Result<Self, RecordError> {
        let json = serde_json::to_string(header).map_err(|e| RecordError::Header(e.to_string()))?;
        if json.len() >= MAX_HEADER_LEN {
            return Err(RecordError::Header(format!("{} bytes, more than {MAX_HEADER_LEN}", json.len())));
        }
        out.write_all(MAGIC)?;
        out.write_all(VERSION.as_bytes())?;
        out.write_all(b"\n")?;
        out.write_all(json.as_bytes())?;
        out.write_all(b"\n")?;
        let bytes_written = (MAGIC.len() + VERSION.len() + json.len() + 2) as u64;
        Ok(RawWriter { out, last: None, records: 0, bytes_written })
    }

    /// Appends a record. Empty chunks are skipped; a stamp before the previous one, or a chunk over
    /// 1 MiB, is refused (nothing is written).
    pub fn write(&mut self, stamp: Stamp, bytes: &[u8]) -> Result<(), RecordError> {
        if bytes.is_empty() {
            return Ok(());
        }
        let offset = self.bytes_written;
        if let Some(previous) = self.last
            && stamp < previous
        {
            return Err(RecordError::StampWentBack {
                record: self.records,
                offset,
                stamp_ns: stamp.as_nanos(),
                previous_ns: previous.as_nanos(),
            });
        }
        let length = u32::try_from(bytes.len()).ok().filter(|l| *l <= MAX_RECORD_LEN).ok_or(RecordError::Length {
            record: self.records,
            offset,
            length: u32::try_from(bytes.len()).unwrap_or(u32::MAX),
        })?;
        self.out.write_all(&stamp.as_nanos().to_le_bytes())?;
        self.out.write_all(&length.to_le_bytes())?;
        self.out.write_all(bytes)?;
        self.last = Some(stamp);
        self.records += 1;
        self.bytes_written += RECORD_HEAD_LEN + u64::from(length);
        Ok(())
    }

    pub fn records(&self) -> u64 {
        self.records
    }

    /// Bytes in the file so far, header included.
    pub fn bytes_written(&self) -> u64 {
        self.bytes_written
    }

    /// Flushes and hands the sink back.
    pub fn finish(mut self) -> Result<W, RecordError> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// Reads a raw recording record by record.
#[derive(Debug)]
pub struct RawReader<R: Read> {
    input: R,
    header: RawHeader,
    offset: u64,
    records: u64,
    last: Option<Stamp>,
    /// Set once an error or the end was met: the iterator then ends.
    done: bool,
}

/// Reads until `buf` is full or the input ends; returns how many bytes were read.
fn read_full(input: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut filled = 0;
    while filled < buf.len() {
        let Some(rest) = buf.get_mut(filled..) else { break };
        match input.read(rest) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(filled)
}

/// Reads one `\n`-terminated line of at most `max` bytes (without the `\n`).
fn read_line(input: &mut impl Read, max: usize) -> Result<Vec<u8>, RecordError> {
    let mut line = Vec::new();
    let mut byte = [0u8; 1];
    loop {
        if read_full(input, &mut byte)? == 0 {
            return Err(RecordError::Header("the file ends inside the header".into()));
        }
        if byte[0] == b'\n' {
            return Ok(line);
        }
        if line.len() >= max {
            return Err(RecordError::Header(format!("a header line longer than {max} bytes")));
        }
        line.push(byte[0]);
    }
}

impl<R: Read> RawReader<R> {
    /// Reads and checks the magic and header lines.
    pub fn new(mut input: R) -> Result<Self, RecordError> {
        let mut magic = vec![0u8; MAGIC.len()];
        if read_full(&mut input, &mut magic)? < MAGIC.len() || magic != MAGIC {
            return Err(RecordError::BadMagic);
        }
        let version = read_line(&mut input, 16)?;
        if version != VERSION.as_bytes() {
            return Err(RecordError::Version(String::from_utf8_lossy(&version).into_owned()));
        }
        let line = read_line(&mut input, MAX_HEADER_LEN)?;
        let header: RawHeader = serde_json::from_slice(&line).map_err(|e| RecordError::Header(e.to_string()))?;
        let offset = (MAGIC.len() + version.len() + line.len() + 2) as u64;
        Ok(RawReader { input, header, offset, records: 0, last: None, done: false })
    }

    pub fn header(&self) -> &RawHeader {
        &self.header
    }

    /// Records read so far.
    pub fn records(&self) -> u64 {
        self.records
    }

    /// The next record, `None` at a clean end of the file.
    pub fn next_record(&mut self) -> Result<Option<RawRecord>, RecordError> {
        if self.done {
            return Ok(None);
        }
        let result = self.read_record();
        if !matches!(result, Ok(Some(_))) {
            self.done = true;
        }
        result
    }

    fn read_record(&mut self) -> Result<Option<RawRecord>, RecordError> {
        let (record, offset) = (self.records, self.offset);
        let truncated = RecordError::Truncated { record, offset };
        let mut head = [0u8; RECORD_HEAD_LEN as usize];
        match read_full(&mut self.input, &mut head)? {
            0 => return Ok(None),
            n if n < head.len() => return Err(truncated),
            _ => {}
        }
        let (stamp_bytes, length_bytes) = head.split_at(8);
        let stamp_ns =
            u64::from_le_bytes(stamp_bytes.try_into().map_err(|_| RecordError::Truncated { record, offset })?);
        let length =
            u32::from_le_bytes(length_bytes.try_into().map_err(|_| RecordError::Truncated { record, offset })?);
        if length == 0 || length > MAX_RECORD_LEN {
            return Err(RecordError::Length { record, offset, length });
        }
        if let Some(previous) = self.last
            && stamp_ns < previous.as_nanos()
        {
            return Err(RecordError::StampWentBack { record, offset, stamp_ns, previous_ns: previous.as_nanos() });
        }
        let mut bytes = vec![0u8; length as usize];
        if read_full(&mut self.input, &mut bytes)? < bytes.len() {
            return Err(truncated);
        }
        let stamp = Stamp(stamp_ns);
        self.last = Some(stamp);
        self.records += 1;
        self.offset += RECORD_HEAD_LEN + u64::from(length);
        Ok(Some(RawRecord { stamp, bytes }))
    }
}

impl<R: Read> Iterator for RawReader<R> {
    type Item = Result<RawRecord, RecordError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_record().transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn recording(records: &[(u64, &[u8])]) -> Vec<u8> {
        let mut header = RawHeader::new("gnss");
        header.start_unix_s = Some(1_715_679_000.0);
        let mut w = RawWriter::new(Vec::new(), &header).unwrap();
        for (stamp, bytes) in records {
            w.write(Stamp(*stamp), bytes).unwrap();
        }
        assert_eq!(w.bytes_written() as usize, w.finish().unwrap().len());
        let mut w = RawWriter::new(Vec::new(), &header).unwrap();
        for (stamp, bytes) in records {
            w.write(Stamp(*stamp), bytes).unwrap();
        }
        w.finish().unwrap()
    }

    #[test]
    fn records_read_back_with_their_stamps_and_the_header() {
        let file = recording(&[(5, b"$GPGGA"), (5, b",1*00\r\n"), (1_000_000_000, &[0xd3, 0x00, 0x13])]);
        assert!(file.starts_with(b"ORCHARD-RAW 1\n{\"device\":\"gnss\",\"start_unix_s\":1715679000.0}\n"));
        let mut r = RawReader::new(file.as_slice()).unwrap();
        assert_eq!(r.header().start_unix_s, Some(1_715_679_000.0));
        let all: Vec<RawRecord> = r.by_ref().collect::<Result<_, _>>().unwrap();
        assert_eq!(all.len(), 3);
        assert_eq!((all[1].stamp, all[1].bytes.as_slice()), (Stamp(5), &b",1*00\r\n"[..]));
        assert_eq!(all[2].bytes, [0xd3, 0x00, 0x13]);
        assert_eq!(r.records(), 3);
    }

    #[test]
    fn a_file_cut_inside_a_record_reads_to_its_last_whole_record_and_says_where() {
        let file = recording(&[(1, b"first"), (2, b"second")]);
        for cut in [file.len() - 1, file.len() - 6, file.len() - 16] {
            let mut r = RawReader::new(&file[..cut]).unwrap();
            assert_eq!(r.next_record().unwrap().unwrap().bytes, b"first");
            let e = r.next_record().unwrap_err();
            assert!(
                matches!(e, RecordError::Truncated { record: 1, offset } if offset as usize == file.len() - 18),
                "{e}"
            );
            assert!(r.next_record().unwrap().is_none());
        }
    }

    #[test]
    fn wrong_magic_version_header_length_and_order_are_refused() {
        assert!(matches!(RawReader::new(&b"$GPGGA,1*00\r\n"[..]), Err(RecordError::BadMagic)));
        assert!(matches!(RawReader::new(&b"ORCHARD-RAW 2\n{}\n"[..]), Err(RecordError::Version(v)) if v == "2"));
        assert!(matches!(RawReader::new(&b"ORCHARD-RAW 1\n{\"dev\n"[..]), Err(RecordError::Header(_))));
        assert!(matches!(RawReader::new(&b"ORCHARD-RAW 1\n{}\n"[..]), Err(RecordError::Header(_))));
        let mut file = recording(&[]);
        file.extend_from_slice(&7u64.to_le_bytes());
        file.extend_from_slice(&0u32.to_le_bytes());
        assert!(matches!(
            RawReader::new(file.as_slice()).unwrap().next_record(),
            Err(RecordError::Length { length: 0, .. })
        ));
        let mut file = recording(&[(9, b"a")]);
        file.extend_from_slice(&8u64.to_le_bytes());
        file.extend_from_slice(&1u32.to_le_bytes());
        file.push(b'b');
        let mut r = RawReader::new(file.as_slice()).unwrap();
        assert!(r.next_record().unwrap().is_some());
        assert!(matches!(r.next_record(), Err(RecordError::StampWentBack { stamp_ns: 8, previous_ns: 9, .. })));
        let mut w = RawWriter::new(Vec::new(), &RawHeader::new("gnss")).unwrap();
        w.write(Stamp(9), b"a").unwrap();
        assert!(matches!(w.write(Stamp(8), b"b"), Err(RecordError::StampWentBack { .. })));
        w.write(Stamp(9), b"").unwrap();
        assert_eq!(w.records(), 1);
    }

    #[test]
    fn unknown_header_keys_are_ignored() {
        let file = b"ORCHARD-RAW 1\n{\"device\":\"gnss\",\"operator\":\"x\"}\n";
        assert_eq!(RawReader::new(&file[..]).unwrap().header().device, "gnss");
        assert!(is_raw(file) && !is_raw(b"#BESTPOSA"));
    }
}
