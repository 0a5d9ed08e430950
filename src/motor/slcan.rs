//! SLCAN (Lawicel CAN232/CANUSB ASCII protocol): what a USB–CAN adapter on a serial port speaks.
//! Pure: bytes in, [`Message`]s out, and back.
//!
//! Every message is one line ended by `\r`; the adapter answers a command with `\r` (done) or BEL
//! (`0x07`, refused). Both directions use the same grammar, so the one codec serves the driver (host
//! side) and the twin (adapter side).
//!
//! | line | meaning | length |
//! |---|---|---|
//! | `tIIIL` + 2L hex [+ `TTTT`] | 11-bit data frame: id 3 hex, DLC 1 hex, data, optional ms stamp | 5 + 2L [+ 4] |
//! | `TIIIIIIIIL` + 2L hex [+ `TTTT`] | 29-bit data frame, id 8 hex | 10 + 2L [+ 4] |
//! | `rIIIL`, `RIIIIIIIIL` [+ `TTTT`] | remote request | 5 / 10 [+ 4] |
//! | `Sn` | bit rate n: 0 = 10k, 1 = 20k, 2 = 50k, 3 = 100k, 4 = 125k, 5 = 250k, 6 = 500k, 7 = 800k, 8 = 1M | 2 |
//! | `O` / `L` / `C` | open the channel / open listen-only / close it | 1 |
//! | `Z0` / `Z1` | time stamps off / on | 2 |
//! | `z` / `Z` | transmit done (11-bit / 29-bit), sent by some adapters after `t` / `T` | 1 |
//! | `V` / `Vhhss` | version request / reply | 1 / 5 |
//! | `F` / `Fxx` | status-flags request / reply | 1 / 3 |
//! | empty line | done | 0 |
//! | BEL (no `\r`) | refused | — |
//!
//! The [`Framer`] cuts a byte stream into lines. It never needs more than [`MAX_LINE`] bytes: a
//! longer line is reported once as [`SlcanError::LineTooLong`] and skipped up to its `\r`, so a
//! corrupted stream resynchronises at the next line. `\n` is ignored (some tools send `\r\n`).

#![deny(clippy::indexing_slicing)]

use super::can::{CanFrame, CanId};

/// Longest valid line: `T` + 8 id + 1 DLC + 16 data + 4 stamp.
pub const MAX_LINE: usize = 30;

const BEL: u8 = 0x07;

/// A line that is not valid SLCAN.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SlcanError {
    #[error("unknown SLCAN command {0:?}")]
    UnknownCommand(char),
    #[error("non-hexadecimal character at position {at} of an SLCAN line")]
    BadHex { at: usize },
    #[error("SLCAN `{command}` line of {len} bytes; expected {expected}")]
    BadLength { command: char, len: usize, expected: &'static str },
    #[error("SLCAN data length code {0} (at most 8)")]
    BadDlc(u8),
    #[error("SLCAN identifier {0:#x} out of range")]
    IdOutOfRange(u32),
    #[error("SLCAN bit-rate code {0:?} (0..=8)")]
    BadBitrate(char),
    #[error("SLCAN line longer than {MAX_LINE} bytes")]
    LineTooLong,
    #[error("the SLCAN adapter refused a command (BEL)")]
    Refused,
}

/// The standard SLCAN bit rates (`S0`..`S8`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Bitrate {
    K10,
    K20,
    K50,
    K100,
    K125,
    K250,
    K500,
    K800,
    M1,
}

impl Bitrate {
    pub const ALL: [Bitrate; 9] = [
        Bitrate::K10,
        Bitrate::K20,
        Bitrate::K50,
        Bitrate::K100,
        Bitrate::K125,
        Bitrate::K250,
        Bitrate::K500,
        Bitrate::K800,
        Bitrate::M1,
    ];

    pub fn kbps(self) -> u32 {
        match self {
            Bitrate::K10 => 10,
            Bitrate::K20 => 20,
            Bitrate::K50 => 50,
            Bitrate::K100 => 100,
            Bitrate::K125 => 125,
            Bitrate::K250 => 250,
            Bitrate::K500 => 500,
            Bitrate::K800 => 800,
            Bitrate::M1 => 1000,
        }
    }

    pub fn from_kbps(kbps: u32) -> Option<Bitrate> {
        Bitrate::ALL.into_iter().find(|b| b.kbps() == kbps)
    }

    fn code(self) -> u8 {
        b'0' + Bitrate::ALL.iter().position(|&b| b == self).unwrap_or(0) as u8
    }
}

/// One SLCAN line (or BEL).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Message {
    /// A frame: to transmit (host → adapter) or received (adapter → host), with the adapter's
    /// millisecond time stamp when time stamps are on.
    Frame {
        frame: CanFrame,
        timestamp_ms: Option<u16>,
    },
    SetBitrate(Bitrate),
    Open,
    ListenOnly,
    Close,
    /// `Z0` / `Z1`.
    Timestamps(bool),
    /// `z` / `Z`: a frame was transmitted (11-bit / 29-bit).
    Transmitted {
        extended: bool,
    },
    /// `V` (request, `None`) or `Vhhss` (reply).
    Version(Option<[u8; 4]>),
    /// `F` (request, `None`) or `Fxx` (reply).
    Status(Option<u8>),
    /// An empty line: the last command was done.
    Ok,
    /// BEL: the last command was refused.
    Refused,
}

fn hex_digit(b: u8) -> Option<u32> {
    (b as char).to_digit(16)
}

/// Parses `digits` as hexadecimal; `offset` is their position in the line, for the error.
fn hex(digits: &[u8], offset: usize) -> Result<u32, SlcanError> {
    digits.iter().enumerate().try_fold(0u32, |acc, (i, &b)| {
        hex_digit(b).map(|d| (acc << 4) | d).ok_or(SlcanError::BadHex { at: offset + i })
    })
}

const HEX: &[u8; 16] = b"0123456789ABCDEF";

fn push_hex(out: &mut Vec<u8>, value: u32, digits: u32) {
    for shift in (0..digits).rev() {
        out.push(HEX.get(((value >> (4 * shift)) & 0xF) as usize).copied().unwrap_or(b'0'));
    }
}

impl Message {
    /// Decodes one line, without its `\r`.
    pub fn decode(line: &[u8]) -> Result<Message, SlcanError> {
        let Some((&command, rest)) = line.split_first() else { return Ok(Message::Ok) };
        let length =
            |expected: &'static str| SlcanError::BadLength { command: command as char, len: line.len(), expected };
        match command {
            b't' | b'T' | b'r' | b'R' => decode_frame(line),
            BEL if rest.is_empty() => Ok(Message::Refused),
            b'S' => match rest {
                [code] => match code.checked_sub(b'0').and_then(|i| Bitrate::ALL.get(usize::from(i))) {
                    Some(&rate) => Ok(Message::SetBitrate(rate)),
                    None => Err(SlcanError::BadBitrate(*code as char)),
                },
                _ => Err(length("2")),
            },
            b'O' | b'L' | b'C' | b'z' if !rest.is_empty() => Err(length("1")),
            b'O' => Ok(Message::Open),
            b'L' => Ok(Message::ListenOnly),
            b'C' => Ok(Message::Close),
            b'z' => Ok(Message::Transmitted { extended: false }),
            b'Z' => match rest {
                [] => Ok(Message::Transmitted { extended: true }),
                [b'0'] => Ok(Message::Timestamps(false)),
                [b'1'] => Ok(Message::Timestamps(true)),
                _ => Err(length("1 or 2 (`Z0`, `Z1`)")),
            },
            b'V' => match rest {
                [] => Ok(Message::Version(None)),
                [a, b, c, d] => Ok(Message::Version(Some([*a, *b, *c, *d]))),
                _ => Err(length("1 or 5")),
            },
            b'F' => match rest {
                [] => Ok(Message::Status(None)),
                [_, _] => Ok(Message::Status(Some(hex(rest, 1)? as u8))),
                _ => Err(length("1 or 3")),
            },
            other => Err(SlcanError::UnknownCommand(other as char)),
        }
    }

    /// Appends the line, with its `\r` (BEL alone for [`Message::Refused`]).
    pub fn encode(&self, out: &mut Vec<u8>) {
        match *self {
            Message::Frame { frame, timestamp_ms } => {
                let (command, id_digits) = match (frame.id(), frame.is_remote()) {
                    (CanId::Standard(_), false) => (b't', 3),
                    (CanId::Extended(_), false) => (b'T', 8),
                    (CanId::Standard(_), true) => (b'r', 3),
                    (CanId::Extended(_), true) => (b'R', 8),
                };
                out.push(command);
                push_hex(out, frame.id().raw(), id_digits);
                push_hex(out, frame.dlc().into(), 1);
                for &b in frame.data() {
                    push_hex(out, b.into(), 2);
                }
                if let Some(t) = timestamp_ms {
                    push_hex(out, t.into(), 4);
                }
            }
            Message::SetBitrate(rate) => out.extend_from_slice(&[b'S', rate.code()]),
            Message::Open => out.push(b'O'),
            Message::ListenOnly => out.push(b'L'),
            Message::Close => out.push(b'C'),
            Message::Timestamps(on) => out.extend_from_slice(if on { b"Z1" } else { b"Z0" }),
            Message::Transmitted { extended } => out.push(if extended { b'Z' } else { b'z' }),
            Message::Version(v) => {
                out.push(b'V');
                out.extend_from_slice(v.as_ref().map_or(&[][..], |v| &v[..]));
            }
            Message::Status(s) => {
                out.push(b'F');
                if let Some(s) = s {
                    push_hex(out, s.into(), 2);
                }
            }
            Message::Ok => {}
            Message::Refused => {
                out.push(BEL);
                return;
            }
        }
        out.push(b'\r');
    }
}

fn decode_frame(line: &[u8]) -> Result<Message, SlcanError> {
    let Some((&command, _)) = line.split_first() else { return Ok(Message::Ok) };
    let extended = command.is_ascii_uppercase();
    let remote = command == b'r' || command == b'R';
    let id_digits = if extended { 8 } else { 3 };
    let header = 1 + id_digits + 1;
    let too_short = SlcanError::BadLength { command: command as char, len: line.len(), expected: "a full header" };
    let id = hex(line.get(1..1 + id_digits).ok_or(too_short)?, 1)?;
    let dlc = hex(line.get(header - 1..header).ok_or(too_short)?, header - 1)? as u8;
    if dlc > 8 {
        return Err(SlcanError::BadDlc(dlc));
    }
    let id = if extended {
        CanId::extended(id).map_err(|_| SlcanError::IdOutOfRange(id))?
    } else {
        CanId::standard(id as u16).map_err(|_| SlcanError::IdOutOfRange(id))?
    };
    let data_digits = if remote { 0 } else { 2 * usize::from(dlc) };
    let body = line.get(header..).unwrap_or(&[]);
    let (data_hex, stamp_hex) = match body.len() {
        n if n == data_digits => (body, None),
        n if n == data_digits + 4 => {
            let (d, s) = body.split_at(data_digits);
            (d, Some(s))
        }
        _ => {
            let expected =
                if remote { "header [+ 4 stamp digits]" } else { "header + 2 × DLC digits [+ 4 stamp digits]" };
            return Err(SlcanError::BadLength { command: command as char, len: line.len(), expected });
        }
    };
    let mut data = [0u8; 8];
    for (i, (slot, pair)) in data.iter_mut().zip(data_hex.chunks_exact(2)).enumerate() {
        *slot = hex(pair, header + 2 * i)? as u8;
    }
    let frame =
        if remote { CanFrame::remote(id, dlc) } else { CanFrame::new(id, data.get(..usize::from(dlc)).unwrap_or(&[])) }
            .map_err(|_| SlcanError::BadDlc(dlc))?;
    let timestamp_ms = stamp_hex.map(|s| hex(s, header + data_digits)).transpose()?.map(|t| t as u16);
    Ok(Message::Frame { frame, timestamp_ms })
}

/// Cuts a byte stream into SLCAN messages; see the module docs.
#[derive(Debug, Clone)]
pub struct Framer {
    line: [u8; MAX_LINE],
    len: usize,
    /// Inside a line that was too long: skip up to its end.
    skipping: bool,
}

impl Default for Framer {
    fn default() -> Self {
        Framer::new()
    }
}

impl Framer {
    pub fn new() -> Framer {
        Framer { line: [0; MAX_LINE], len: 0, skipping: false }
    }

    /// Bytes of an unfinished line held back.
    pub fn pending(&self) -> usize {
        self.len
    }

    /// Feeds bytes; `sink` receives each complete message or error, in order.
    pub fn push(&mut self, bytes: &[u8], mut sink: impl FnMut(Result<Message, SlcanError>)) {
        for &b in bytes {
            match b {
                b'\r' => {
                    if self.skipping {
                        self.skipping = false;
                    } else {
                        sink(Message::decode(self.line.get(..self.len).unwrap_or(&[])));
                    }
                    self.len = 0;
                }
                b'\n' => {}
                BEL => {
                    if self.len > 0 {
                        // a refusal cannot sit inside a line: what came before it was cut short
                        sink(Err(SlcanError::BadLength {
                            command: '?',
                            len: self.len,
                            expected: "a line ended by CR",
                        }));
                    }
                    self.len = 0;
                    self.skipping = false;
                    sink(Ok(Message::Refused));
                }
                _ if self.skipping => {}
                _ => match self.line.get_mut(self.len) {
                    Some(slot) => {
                        *slot = b;
                        self.len += 1;
                    }
                    None => {
                        sink(Err(SlcanError::LineTooLong));
                        self.len = 0;
                        self.skipping = true;
                    }
                },
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(bytes: &[u8]) -> Vec<Result<Message, SlcanError>> {
        let mut out = Vec::new();
        Framer::new().push(bytes, |m| out.push(m));
        out
    }

    fn ext(id: u32, data: &[u8]) -> CanFrame {
        CanFrame::new(CanId::extended(id).unwrap(), data).unwrap()
    }

    #[test]
    fn a_keya_enable_is_one_extended_line() {
        let f = ext(0x0600_0001, &[0x23, 0x0D, 0x20, 0x01, 0, 0, 0, 0]);
        let mut out = Vec::new();
        Message::Frame { frame: f, timestamp_ms: None }.encode(&mut out);
        assert_eq!(out, b"T060000018230D200100000000\r");
        assert_eq!(Message::decode(&out[..out.len() - 1]), Ok(Message::Frame { frame: f, timestamp_ms: None }));
    }

    #[test]
    fn lowercase_hex_and_time_stamps_are_read() {
        let m = Message::decode(b"t1232abcd1F2E").unwrap();
        let f = CanFrame::new(CanId::Standard(0x123), &[0xAB, 0xCD]).unwrap();
        assert_eq!(m, Message::Frame { frame: f, timestamp_ms: Some(0x1F2E) });
        assert_eq!(
            Message::decode(b"R1FFFFFFF4").unwrap(),
            Message::Frame { frame: CanFrame::remote(CanId::Extended(0x1FFF_FFFF), 4).unwrap(), timestamp_ms: None }
        );
    }

    #[test]
    fn commands_and_answers_decode() {
        assert_eq!(Message::decode(b"S6"), Ok(Message::SetBitrate(Bitrate::K500)));
        assert_eq!(Message::decode(b"S9"), Err(SlcanError::BadBitrate('9')));
        assert_eq!(Message::decode(b"O"), Ok(Message::Open));
        assert_eq!(Message::decode(b"Z"), Ok(Message::Transmitted { extended: true }));
        assert_eq!(Message::decode(b"Z1"), Ok(Message::Timestamps(true)));
        assert_eq!(Message::decode(b"V1013"), Ok(Message::Version(Some(*b"1013"))));
        assert_eq!(Message::decode(b"F0C"), Ok(Message::Status(Some(0x0C))));
        assert_eq!(Message::decode(b""), Ok(Message::Ok));
        assert_eq!(Message::decode(b"Q"), Err(SlcanError::UnknownCommand('Q')));
        assert!(matches!(Message::decode(b"Ox"), Err(SlcanError::BadLength { command: 'O', .. })));
    }

    #[test]
    fn a_truncated_frame_line_is_a_typed_error() {
        assert!(matches!(Message::decode(b"T0600000182"), Err(SlcanError::BadLength { command: 'T', len: 11, .. })));
        assert!(matches!(Message::decode(b"T06"), Err(SlcanError::BadLength { command: 'T', .. })));
        assert_eq!(Message::decode(b"t1239"), Err(SlcanError::BadDlc(9)));
        assert_eq!(Message::decode(b"T2000000000"), Err(SlcanError::IdOutOfRange(0x2000_0000)));
        assert_eq!(Message::decode(b"t8000"), Err(SlcanError::IdOutOfRange(0x800)));
        assert_eq!(Message::decode(b"t1231G0"), Err(SlcanError::BadHex { at: 5 }));
        assert_eq!(Message::decode(b"t12310G"), Err(SlcanError::BadHex { at: 6 }));
    }

    #[test]
    fn the_framer_splits_lines_and_reports_refusals() {
        let out = frames(b"\rS6\r\x07t0010\r\n");
        assert_eq!(out.len(), 4);
        assert_eq!(out[0], Ok(Message::Ok));
        assert_eq!(out[1], Ok(Message::SetBitrate(Bitrate::K500)));
        assert_eq!(out[2], Ok(Message::Refused));
        assert!(matches!(out[3], Ok(Message::Frame { .. })));
    }

    #[test]
    fn the_framer_resynchronises_after_an_overlong_line() {
        let mut bytes = vec![b'T'; 100];
        bytes.extend_from_slice(b"\rt0010\r");
        let out = frames(&bytes);
        assert_eq!(out[0], Err(SlcanError::LineTooLong));
        assert_eq!(out.len(), 2, "one error, then the next line: {out:?}");
        assert!(matches!(out[1], Ok(Message::Frame { .. })));
    }

    #[test]
    fn a_line_split_across_reads_is_held_until_its_end() {
        let mut framer = Framer::new();
        let mut out = Vec::new();
        framer.push(b"T0600000", |m| out.push(m));
        assert!(out.is_empty());
        assert_eq!(framer.pending(), 8);
        framer.push(b"10\r", |m| out.push(m));
        assert_eq!(out, vec![Ok(Message::Frame { frame: ext(0x0600_0001, &[]), timestamp_ms: None })]);
    }

    #[test]
    fn bit_rates_map_both_ways() {
        for rate in Bitrate::ALL {
            assert_eq!(Bitrate::from_kbps(rate.kbps()), Some(rate));
        }
        assert_eq!(Bitrate::from_kbps(300), None);
    }
}
