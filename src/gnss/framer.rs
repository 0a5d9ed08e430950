//! Streaming framer for a GNSS receiver's serial byte stream.
//!
//! A receiver port carries text sentences (NMEA `$…*hh`, NovAtel ASCII `#…;…*xxxxxxxx` and the short
//! header `%…;…*xxxxxxxx`) mixed with binary frames (RTCM 3 corrections echoed back, u-blox UBX,
//! NovAtel binary) and line noise. The framer finds every frame, verifies its checksum, and reports
//! each byte of the stream exactly once: as part of a sentence, of a binary frame, of an error, or as
//! noise. It keeps at most one partial frame between calls ("need more bytes" is simply no event
//! yet), so bytes may arrive in any chunking; a bad frame costs only its own bytes and the framer
//! resynchronises on the next sync character.
//!
//! | frame | sync | length | check |
//! |---|---|---|---|
//! | NMEA | `$` | to `\n`, at most `max_line_len` | `*hh`: XOR of the bytes between `$` and `*` |
//! | NovAtel ASCII | `#` or `%` | to `\n`, at most `max_log_len` (INSPVAXA is ~300 bytes) | `*xxxxxxxx`: CRC-32 (reflected 0xEDB88320, init 0, no final XOR) of the bytes between the sync and `*` |
//! | RTCM 3 | `D3`, 6 zero bits, 10-bit length | 3 + length + 3 | CRC-24Q |
//! | UBX | `B5 62` class id u16-LE length | 6 + length + 2 | 8-bit Fletcher over class … payload |
//! | NovAtel binary | `AA 44 12` (long) / `AA 44 13` (short) | header + length + 4 | CRC-32 as ASCII |
#![deny(clippy::indexing_slicing)]

/// What kind of frame was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub enum FrameKind {
    Nmea,
    NovatelAscii,
    NovatelShortAscii,
    Rtcm3,
    Ubx,
    NovatelBinary,
}

impl FrameKind {
    pub fn as_str(self) -> &'static str {
        match self {
            FrameKind::Nmea => "NMEA",
            FrameKind::NovatelAscii => "NovAtel ASCII",
            FrameKind::NovatelShortAscii => "NovAtel short ASCII",
            FrameKind::Rtcm3 => "RTCM3",
            FrameKind::Ubx => "UBX",
            FrameKind::NovatelBinary => "NovAtel binary",
        }
    }
}

/// Why a candidate frame was rejected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("checksum mismatch: computed {computed}, sentence says {stated}")]
    BadChecksum { computed: String, stated: String },
    #[error("no `*` checksum at the end of the sentence")]
    MissingChecksum,
    #[error("line longer than {limit} bytes")]
    TooLong { limit: usize },
    #[error("sentence cut off by the next sync character")]
    Truncated,
    #[error("byte 0x{byte:02x} inside a text sentence")]
    NotText { byte: u8 },
}

impl FrameError {
    /// A stable name per kind, for counters.
    pub fn kind(&self) -> &'static str {
        match self {
            FrameError::BadChecksum { .. } => "bad_checksum",
            FrameError::MissingChecksum => "missing_checksum",
            FrameError::TooLong { .. } => "too_long",
            FrameError::Truncated => "truncated",
            FrameError::NotText { .. } => "not_text",
        }
    }
}

/// One result of framing, with the byte offset of its first byte in the stream and the 1-based line
/// number it starts on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FrameEvent<'a> {
    /// A checksum-verified text sentence, without its line ending (from the sync character through
    /// the checksum digits); `len` counts the bytes it took in the stream, line ending included.
    Sentence { kind: FrameKind, text: &'a str, len: usize, offset: u64, line: u64 },
    /// A checksum-verified binary frame (not decoded further).
    Binary { kind: FrameKind, len: usize, offset: u64 },
    /// A rejected frame of `len` bytes.
    Error { error: FrameError, len: usize, offset: u64, line: u64 },
    /// `len` bytes that belong to no frame.
    Noise { len: usize, offset: u64 },
}

/// Upper bound of a UBX payload accepted as a frame; a longer claimed length makes the sync bytes
/// noise. A binary candidate holds back the sentences behind it until it completes, so the bound is
/// also the worst-case delay a false sync can cause: 2 KiB is 0.18 s at 115200 baud.
const UBX_MAX_PAYLOAD: usize = 2048;
/// Upper bound of a NovAtel binary message body (BESTPOS is 72 bytes, INSPVAX 126).
const NOVATEL_MAX_BODY: usize = 2048;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    Idle,
    Text(FrameKind),
    Binary,
}

/// The framer's state between chunks.
#[derive(Debug, Clone)]
pub struct Framer {
    max_line_len: usize,
    max_log_len: usize,
    state: State,
    buf: Vec<u8>,
    /// Stream offset and line of `buf[0]`.
    start_offset: u64,
    start_line: u64,
    /// Offset of the next byte to arrive, and the current line.
    offset: u64,
    line: u64,
    noise_start: Option<u64>,
    noise_len: usize,
    /// Bytes to (re)process before new input: the tail of a false binary candidate.
    replay: std::collections::VecDeque<u8>,
}

fn is_text_sync(b: u8) -> Option<FrameKind> {
    match b {
        b'$' => Some(FrameKind::Nmea),
        b'#' => Some(FrameKind::NovatelAscii),
        b'%' => Some(FrameKind::NovatelShortAscii),
        _ => None,
    }
}

fn is_binary_sync(b: u8) -> bool {
    matches!(b, 0xD3 | 0xB5 | 0xAA)
}

impl Framer {
    /// A framer that rejects NMEA lines longer than `max_line_len` bytes and NovAtel ASCII logs longer
    /// than `max_log_len` (line endings excluded).
    pub fn new(max_line_len: usize, max_log_len: usize) -> Self {
        Framer {
            max_line_len: max_line_len.max(8),
            max_log_len: max_log_len.max(8),
            state: State::Idle,
            buf: Vec::with_capacity(max_line_len.max(max_log_len).max(8) + 2),
            start_offset: 0,
            start_line: 1,
            offset: 0,
            line: 1,
            noise_start: None,
            noise_len: 0,
            replay: std::collections::VecDeque::new(),
        }
    }

    /// Bytes held back waiting for the rest of a frame.
    pub fn pending_len(&self) -> usize {
        self.buf.len()
    }

    /// Feeds a chunk of the stream; every complete frame, error and noise run goes to `sink`.
    pub fn feed(&mut self, data: &[u8], sink: &mut impl FnMut(FrameEvent<'_>)) {
        for &b in data {
            self.byte(b, sink);
            while let Some(r) = self.replay.pop_front() {
                self.byte(r, sink);
            }
        }
    }

    /// Ends the stream: whatever is pending is reported (a last line without line ending as a
    /// sentence if its checksum holds, else as truncated).
    pub fn finish(&mut self, sink: &mut impl FnMut(FrameEvent<'_>)) {
        // a binary candidate still waiting for bytes is not a frame: re-frame its bytes
        while self.state == State::Binary && !self.buf.is_empty() {
            self.abandon_binary_candidate();
            while let Some(r) = self.replay.pop_front() {
                self.byte(r, sink);
            }
        }
        if let State::Text(kind) = self.state {
            // a last line without its line ending is judged by its checksum, if it has a whole one
            match verify_text(kind, &self.buf) {
                Ok(()) | Err(FrameError::BadChecksum { .. }) => self.finish_text(kind, sink),
                Err(_) => self.reject(FrameError::Truncated, sink),
            }
        }
        self.flush_noise(sink);
    }

    fn note_noise(&mut self, at: u64, len: usize) {
        if self.noise_start.is_none() {
            self.noise_start = Some(at);
        }
        self.noise_len += len;
    }

    fn flush_noise(&mut self, sink: &mut impl FnMut(FrameEvent<'_>)) {
        if let Some(offset) = self.noise_start.take() {
            sink(FrameEvent::Noise { len: self.noise_len, offset });
            self.noise_len = 0;
        }
    }

    fn start(&mut self, b: u8, state: State) {
        self.state = state;
        self.buf.clear();
        self.buf.push(b);
        self.start_offset = self.offset;
        self.start_line = self.line;
    }

    fn byte(&mut self, b: u8, sink: &mut impl FnMut(FrameEvent<'_>)) {
        match self.state {
            State::Idle => {
                if let Some(kind) = is_text_sync(b) {
                    self.start(b, State::Text(kind));
                } else if is_binary_sync(b) {
                    self.start(b, State::Binary);
                } else {
                    self.note_noise(self.offset, 1);
                }
                self.advance(b);
            }
            State::Text(kind) => self.text_byte(kind, b, sink),
            State::Binary => {
                self.buf.push(b);
                self.advance(b);
                self.binary_progress(sink);
            }
        }
    }

    fn advance(&mut self, b: u8) {
        self.offset += 1;
        if b == b'\n' {
            self.line += 1;
        }
    }

    fn text_byte(&mut self, kind: FrameKind, b: u8, sink: &mut impl FnMut(FrameEvent<'_>)) {
        match b {
            b'\n' => {
                self.advance(b);
                self.finish_text(kind, sink);
            }
            b'\r' => {
                self.buf.push(b);
                self.advance(b);
            }
            _ if is_text_sync(b).is_some() || !(0x20..=0x7e).contains(&b) => {
                // the sentence ends here without its line end: report it, then take this byte afresh
                let error =
                    if is_text_sync(b).is_some() { FrameError::Truncated } else { FrameError::NotText { byte: b } };
                self.reject(error, sink);
                self.byte(b, sink);
            }
            _ if self.buf.len() >= self.limit(kind) => {
                self.buf.push(b);
                self.advance(b);
                self.reject(FrameError::TooLong { limit: self.limit(kind) }, sink);
            }
            _ => {
                self.buf.push(b);
                self.advance(b);
            }
        }
    }

    fn limit(&self, kind: FrameKind) -> usize {
        if kind == FrameKind::Nmea { self.max_line_len } else { self.max_log_len }
    }

    fn reject(&mut self, error: FrameError, sink: &mut impl FnMut(FrameEvent<'_>)) {
        self.flush_noise(sink);
        sink(FrameEvent::Error { error, len: self.buf.len(), offset: self.start_offset, line: self.start_line });
        self.buf.clear();
        self.state = State::Idle;
    }

    fn finish_text(&mut self, kind: FrameKind, sink: &mut impl FnMut(FrameEvent<'_>)) {
        // bytes consumed, including the line ending(s)
        let consumed = (self.offset - self.start_offset) as usize;
        while self.buf.last() == Some(&b'\r') {
            self.buf.pop();
        }
        let verdict = verify_text(kind, &self.buf);
        self.flush_noise(sink);
        match (verdict, std::str::from_utf8(&self.buf)) {
            (Ok(()), Ok(text)) => sink(FrameEvent::Sentence {
                kind,
                text,
                len: consumed,
                offset: self.start_offset,
                line: self.start_line,
            }),
            (Err(error), _) => {
                sink(FrameEvent::Error { error, len: consumed, offset: self.start_offset, line: self.start_line })
            }
            (Ok(()), Err(_)) => sink(FrameEvent::Error {
                error: FrameError::NotText { byte: 0 },
                len: consumed,
                offset: self.start_offset,
                line: self.start_line,
            }),
        }
        self.buf.clear();
        self.state = State::Idle;
    }

    /// Decides, as bytes of a binary candidate arrive, whether it is complete, still short, or not a
    /// frame at all (then its first byte is noise and the rest is framed again).
    fn binary_progress(&mut self, sink: &mut impl FnMut(FrameEvent<'_>)) {
        match binary_status(&self.buf) {
            Binary::NeedMore => {}
            Binary::Complete(kind) => {
                self.flush_noise(sink);
                sink(FrameEvent::Binary { kind, len: self.buf.len(), offset: self.start_offset });
                self.buf.clear();
                self.state = State::Idle;
            }
            Binary::NotAFrame => self.abandon_binary_candidate(),
        }
    }

    /// The binary candidate's sync byte was noise: everything after it is queued to be framed again,
    /// ahead of new input, from the position just after that byte.
    fn abandon_binary_candidate(&mut self) {
        let first = self.start_offset;
        for &b in self.buf.iter().skip(1).rev() {
            self.replay.push_front(b);
        }
        self.buf.clear();
        self.state = State::Idle;
        self.note_noise(first, 1);
        self.offset = first + 1;
        self.line = self.start_line;
    }
}

enum Binary {
    NeedMore,
    Complete(FrameKind),
    NotAFrame,
}

fn binary_status(buf: &[u8]) -> Binary {
    let Some(&first) = buf.first() else { return Binary::NeedMore };
    match first {
        0xD3 => {
            let (Some(&b1), Some(&b2)) = (buf.get(1), buf.get(2)) else { return Binary::NeedMore };
            if b1 & 0xFC != 0 {
                return Binary::NotAFrame;
            }
            let len = (usize::from(b1 & 0x03) << 8) | usize::from(b2);
            let total = 3 + len + 3;
            if buf.len() < total {
                return Binary::NeedMore;
            }
            let (body, crc) = buf.split_at(total - 3);
            let stated = crc.iter().fold(0u32, |acc, &b| (acc << 8) | u32::from(b));
            if crc24q(body) == stated { Binary::Complete(FrameKind::Rtcm3) } else { Binary::NotAFrame }
        }
        0xB5 => {
            let Some(&b1) = buf.get(1) else { return Binary::NeedMore };
            if b1 != 0x62 {
                return Binary::NotAFrame;
            }
            let (Some(&lo), Some(&hi)) = (buf.get(4), buf.get(5)) else { return Binary::NeedMore };
            let len = usize::from(u16::from_le_bytes([lo, hi]));
            if len > UBX_MAX_PAYLOAD {
                return Binary::NotAFrame;
            }
            let total = 6 + len + 2;
            if buf.len() < total {
                return Binary::NeedMore;
            }
            let (Some(body), Some(&ck_a), Some(&ck_b)) =
                (buf.get(2..total - 2), buf.get(total - 2), buf.get(total - 1))
            else {
                return Binary::NotAFrame;
            };
            let (a, b) = body.iter().fold((0u8, 0u8), |(a, b), &x| {
                let a = a.wrapping_add(x);
                (a, b.wrapping_add(a))
            });
            if (a, b) == (ck_a, ck_b) { Binary::Complete(FrameKind::Ubx) } else { Binary::NotAFrame }
        }
        0xAA => {
            let (Some(&b1), Some(&b2)) = (buf.get(1), buf.get(2)) else { return Binary::NeedMore };
            if b1 != 0x44 || !(b2 == 0x12 || b2 == 0x13) {
                return Binary::NotAFrame;
            }
            let total = if b2 == 0x12 {
                // long header: header length at 3, message length u16-LE at 8
                let (Some(&hlen), Some(&lo), Some(&hi)) = (buf.get(3), buf.get(8), buf.get(9)) else {
                    return Binary::NeedMore;
                };
                let body = usize::from(u16::from_le_bytes([lo, hi]));
                if hlen < 28 || body > NOVATEL_MAX_BODY {
                    return Binary::NotAFrame;
                }
                usize::from(hlen) + body + 4
            } else {
                // short header: 12 bytes, message length u8 at 3
                let Some(&len) = buf.get(3) else { return Binary::NeedMore };
                12 + usize::from(len) + 4
            };
            if buf.len() < total {
                return Binary::NeedMore;
            }
            let (body, crc) = buf.split_at(total - 4);
            let stated = u32::from_le_bytes([
                crc.first().copied().unwrap_or(0),
                crc.get(1).copied().unwrap_or(0),
                crc.get(2).copied().unwrap_or(0),
                crc.get(3).copied().unwrap_or(0),
            ]);
            if novatel_crc32(body) == stated { Binary::Complete(FrameKind::NovatelBinary) } else { Binary::NotAFrame }
        }
        _ => Binary::NotAFrame,
    }
}

/// Checks the checksum of a text sentence (no line ending).
fn verify_text(kind: FrameKind, line: &[u8]) -> Result<(), FrameError> {
    let star = line.iter().rposition(|&b| b == b'*').ok_or(FrameError::MissingChecksum)?;
    let (body, tail) = line.split_at(star);
    let body = body.get(1..).unwrap_or_default();
    let digits = tail.get(1..).unwrap_or_default();
    let stated = std::str::from_utf8(digits).unwrap_or("");
    // from_str_radix alone would take a sign: `*+0` is not a checksum
    let hex = digits.iter().all(u8::is_ascii_hexdigit);
    match kind {
        FrameKind::Nmea => {
            if digits.len() != 2 {
                return Err(FrameError::MissingChecksum);
            }
            let computed = nmea_checksum(body);
            match u8::from_str_radix(stated, 16) {
                Ok(v) if hex && v == computed => Ok(()),
                _ => Err(FrameError::BadChecksum { computed: format!("{computed:02X}"), stated: stated.to_owned() }),
            }
        }
        _ => {
            if digits.len() != 8 {
                return Err(FrameError::MissingChecksum);
            }
            let computed = novatel_crc32(body);
            match u32::from_str_radix(stated, 16) {
                Ok(v) if hex && v == computed => Ok(()),
                _ => Err(FrameError::BadChecksum { computed: format!("{computed:08x}"), stated: stated.to_owned() }),
            }
        }
    }
}

/// NMEA checksum: XOR of the bytes between `$` and `*`.
pub fn nmea_checksum(body: &[u8]) -> u8 {
    body.iter().fold(0, |acc, b| acc ^ b)
}

// `i < 256` by the loop bound; `get_mut` is not available in a const fn
#[allow(clippy::indexing_slicing)]
const fn crc32_table() -> [u32; 256] {
    let mut table = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
            k += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
}

static CRC32_TABLE: [u32; 256] = crc32_table();

/// NovAtel's CRC-32: reflected polynomial 0xEDB88320, initial value 0, no final XOR.
pub fn novatel_crc32(data: &[u8]) -> u32 {
    data.iter().fold(0u32, |crc, &b| {
        let index = usize::from((crc as u8) ^ b);
        CRC32_TABLE.get(index).copied().unwrap_or(0) ^ (crc >> 8)
    })
}

/// CRC-24Q of RTCM 3 (polynomial 0x1864CFB, initial value 0).
pub fn crc24q(data: &[u8]) -> u32 {
    let mut crc: u32 = 0;
    for &b in data {
        crc ^= u32::from(b) << 16;
        for _ in 0..8 {
            crc <<= 1;
            if crc & 0x0100_0000 != 0 {
                crc ^= 0x0186_4CFB;
            }
        }
    }
    crc & 0x00FF_FFFF
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq)]
    enum Ev {
        S(FrameKind, String, u64, u64),
        B(FrameKind, usize, u64),
        E(&'static str, usize, u64),
        N(usize, u64),
    }

    fn frame_chunks(chunks: &[&[u8]]) -> Vec<Ev> {
        let mut f = Framer::new(256, 512);
        let mut out = Vec::new();
        let mut sink = |e: FrameEvent<'_>| {
            out.push(match e {
                FrameEvent::Sentence { kind, text, offset, line, .. } => Ev::S(kind, text.to_owned(), offset, line),
                FrameEvent::Binary { kind, len, offset } => Ev::B(kind, len, offset),
                FrameEvent::Error { error, len, offset, .. } => Ev::E(error.kind(), len, offset),
                FrameEvent::Noise { len, offset } => Ev::N(len, offset),
            })
        };
        for c in chunks {
            f.feed(c, &mut sink);
        }
        f.finish(&mut sink);
        out
    }

    fn frame(data: &[u8]) -> Vec<Ev> {
        frame_chunks(&[data])
    }

    const GGA: &str = "$GNGGA,092542.00,4846.4008666,N,00854.7249096,E,4,12,0.47,419.166,M,47.535,M,0.0,0000*66";
    const BESTPOS: &str = "#BESTPOSA,COM1,0,78.5,FINESTEERING,1419,336208.000,02000040,6145,2724;SOL_COMPUTED,NARROW_INT,51.11635910984,-114.03833105168,1063.8416,-16.2712,WGS84,0.0135,0.0084,0.0172,\"AAAA\",1.000,0.000,8,8,8,8,0,01,0,03*072421c0";

    #[test]
    fn crc32_matches_the_check_value_and_a_real_log() {
        assert_eq!(novatel_crc32(b"123456789"), 0x2DFD_2D88);
        let body = BESTPOS.get(1..BESTPOS.len() - 9).unwrap();
        assert_eq!(novatel_crc32(body.as_bytes()), 0x0724_21c0);
    }

    #[test]
    fn crc24q_matches_the_check_value() {
        // CRC-24Q of "123456789" is 0xCDE703
        assert_eq!(crc24q(b"123456789"), 0xCD_E703);
    }

    #[test]
    fn sentences_are_found_whatever_the_chunking() {
        let stream = format!("{GGA}\r\n{BESTPOS}\r\n");
        let whole = frame(stream.as_bytes());
        assert_eq!(whole.len(), 2);
        assert_eq!(whole[0], Ev::S(FrameKind::Nmea, GGA.into(), 0, 1));
        assert_eq!(whole[1], Ev::S(FrameKind::NovatelAscii, BESTPOS.into(), GGA.len() as u64 + 2, 2));
        let bytes = stream.as_bytes();
        for split in [1, 7, 50, 91, 92, 150] {
            let (a, b) = bytes.split_at(split);
            assert_eq!(frame_chunks(&[a, b]), whole, "split at {split}");
        }
        let singles: Vec<&[u8]> = bytes.chunks(1).collect();
        assert_eq!(frame_chunks(&singles), whole);
    }

    #[test]
    fn a_bad_checksum_is_an_error_and_the_next_sentence_is_still_found() {
        let bad = GGA.replace("*66", "*67");
        let stream = format!("{bad}\r\n{GGA}\n");
        let ev = frame(stream.as_bytes());
        assert_eq!(ev[0], Ev::E("bad_checksum", bad.len() + 2, 0));
        assert!(matches!(ev[1], Ev::S(FrameKind::Nmea, _, _, 2)));
    }

    #[test]
    fn a_sentence_cut_by_the_next_one_is_truncated() {
        let stream = format!("$GNGGA,0925{GGA}\r\n");
        let ev = frame(stream.as_bytes());
        assert_eq!(ev[0], Ev::E("truncated", 11, 0));
        assert_eq!(ev[1], Ev::S(FrameKind::Nmea, GGA.into(), 11, 1));
    }

    #[test]
    fn an_overlong_line_is_refused_and_the_framer_resynchronises() {
        let long = format!("$GPXXX,{}*00\r\n{GGA}\r\n", "9".repeat(400));
        let ev = frame(long.as_bytes());
        assert_eq!(ev[0], Ev::E("too_long", 257, 0));
        // the rest of the long line is noise, then the good sentence
        assert!(matches!(ev[1], Ev::N(_, 257)));
        assert!(matches!(ev[2], Ev::S(FrameKind::Nmea, _, _, 2)));
    }

    #[test]
    fn regression_a_signed_checksum_is_not_a_checksum() {
        // fuzzing found `$*+0` accepted: u8::from_str_radix("+0", 16) is 0, the XOR of nothing
        assert!(matches!(frame(b"$*+0\r\n")[0], Ev::E("bad_checksum", 6, 0)));
        assert!(matches!(frame(b"$GPHDT,,T*+1B\r\n")[0], Ev::E(..)));
    }

    #[test]
    fn regression_sentence_lengths_count_every_carriage_return() {
        // fuzzing found a sentence ended by five CRs and a LF reported as if it took two bytes
        let stream = format!("{GGA}\r\r\r\r\r\n");
        let mut f = Framer::new(256, 512);
        let mut lens = Vec::new();
        f.feed(stream.as_bytes(), &mut |e| {
            if let FrameEvent::Sentence { len, .. } = e {
                lens.push(len)
            }
        });
        assert_eq!(lens, [stream.len()]);
    }

    #[test]
    fn a_last_line_without_line_ending_is_a_sentence_if_its_checksum_holds() {
        assert_eq!(frame(GGA.as_bytes()), vec![Ev::S(FrameKind::Nmea, GGA.into(), 0, 1)]);
        assert_eq!(frame(&GGA.as_bytes()[..GGA.len() - 1]), vec![Ev::E("truncated", GGA.len() - 1, 0)]);
    }

    #[test]
    fn missing_checksum_and_binary_inside_text_are_errors() {
        let ev = frame(b"$GPHDT,123.4,T\r\n");
        assert_eq!(ev, vec![Ev::E("missing_checksum", 16, 0)]);
        let ev = frame(b"$GPHDT,1\x0023.4,T*00\r\n");
        assert_eq!(ev[0], Ev::E("not_text", 8, 0));
    }

    fn rtcm_frame(payload: &[u8]) -> Vec<u8> {
        let mut f = vec![0xD3, (payload.len() >> 8) as u8 & 0x03, payload.len() as u8];
        f.extend_from_slice(payload);
        let crc = crc24q(&f);
        f.extend_from_slice(&[(crc >> 16) as u8, (crc >> 8) as u8, crc as u8]);
        f
    }

    fn ubx_frame(class: u8, id: u8, payload: &[u8]) -> Vec<u8> {
        let mut f = vec![0xB5, 0x62, class, id, payload.len() as u8, (payload.len() >> 8) as u8];
        f.extend_from_slice(payload);
        let (a, b) =
            f[2..].iter().fold((0u8, 0u8), |(a, b), &x| (a.wrapping_add(x), b.wrapping_add(a.wrapping_add(x))));
        f.extend_from_slice(&[a, b]);
        f
    }

    #[test]
    fn binary_frames_between_sentences_are_skipped_whole_even_with_a_dollar_inside() {
        let mut stream = Vec::new();
        stream.extend(rtcm_frame(b"$GPGGA,not a sentence*00\r\n"));
        stream.extend_from_slice(GGA.as_bytes());
        stream.extend_from_slice(b"\r\n");
        stream.extend(ubx_frame(0x01, 0x07, &[b'$'; 92]));
        stream.extend_from_slice(GGA.as_bytes());
        stream.extend_from_slice(b"\r\n");
        let ev = frame(&stream);
        assert_eq!(ev.len(), 4, "{ev:?}");
        assert_eq!(ev[0], Ev::B(FrameKind::Rtcm3, 3 + 26 + 3, 0));
        assert!(matches!(ev[1], Ev::S(FrameKind::Nmea, _, 32, _)));
        assert!(matches!(ev[2], Ev::B(FrameKind::Ubx, 100, _)));
        assert!(matches!(ev[3], Ev::S(FrameKind::Nmea, _, _, _)));
    }

    #[test]
    fn a_false_binary_sync_is_noise_and_what_follows_is_framed() {
        // 0xD3 with non-zero reserved bits, 0xB5 not followed by 0x62, then a sentence
        let mut stream = vec![0xD3, 0xFF, 0xB5, 0x00, b'x'];
        stream.extend_from_slice(GGA.as_bytes());
        stream.extend_from_slice(b"\n");
        let ev = frame(&stream);
        assert_eq!(ev[0], Ev::N(5, 0));
        assert_eq!(ev[1], Ev::S(FrameKind::Nmea, GGA.into(), 5, 1));
    }

    #[test]
    fn a_corrupted_binary_frame_does_not_swallow_the_sentence_inside_it() {
        // an RTCM frame whose CRC fails: its bytes are re-framed, and a sentence hidden inside is found
        let mut f = rtcm_frame(format!("{GGA}\n").as_bytes());
        let n = f.len();
        f[n - 1] ^= 0xFF;
        let ev = frame(&f);
        assert!(ev.iter().any(|e| matches!(e, Ev::S(FrameKind::Nmea, t, 3, _) if t == GGA)), "{ev:?}");
    }

    #[test]
    fn every_byte_is_accounted_for_exactly_once() {
        let mut stream = b"garbage\x01\x02".to_vec();
        stream.extend(rtcm_frame(&[1, 2, 3]));
        stream.extend_from_slice(format!("{GGA}\r\n$GPBAD*00\r\n{BESTPOS}\r\n$partial").as_bytes());
        assert!(matches!(frame(&stream).last(), Some(Ev::E("truncated", 8, _))));
        let mut f = Framer::new(256, 512);
        let mut total = 0;
        let mut sink = |e: FrameEvent<'_>| match e {
            FrameEvent::Sentence { len, .. }
            | FrameEvent::Binary { len, .. }
            | FrameEvent::Error { len, .. }
            | FrameEvent::Noise { len, .. } => total += len,
        };
        f.feed(&stream, &mut sink);
        f.finish(&mut sink);
        assert_eq!(total, stream.len());
    }
}
