//! CAN log lines — candump, cansend and SLCAN notation — read into frames, for `orchard-nav inspect`
//! and the tests. Pure: a line in, a frame (with its time and interface, when the line has them) or a
//! typed reason out.
//!
//! It sits above both [`super::can`] (the frame) and [`super::slcan`] (an SLCAN line is one of the
//! notations), so that those two depend one way: the SLCAN codec on the frame, never back.

#![deny(clippy::indexing_slicing)]

use super::can::{CanError, CanFrame, CanId};
use super::slcan::{Message, SlcanError};

/// A log line that is not a CAN frame in any notation we read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LogLineError {
    #[error("no CAN frame in this line")]
    NoFrame,
    #[error("bad hexadecimal in `{0}`")]
    BadHex(String),
    #[error("identifier `{0}` is neither 3 (standard) nor 8 (extended) hex digits")]
    BadId(String),
    #[error("CAN FD frames (`##`) are not supported")]
    CanFd,
    #[error(transparent)]
    Frame(#[from] CanError),
    #[error("SLCAN: {0}")]
    Slcan(#[from] SlcanError),
}

/// One frame read from a log line.
#[derive(Debug, Clone, PartialEq)]
pub struct LogRecord<'a> {
    /// Seconds, when the line carries a `(…)` timestamp.
    pub time_s: Option<f64>,
    /// Interface name, when the line names one.
    pub interface: Option<&'a str>,
    pub frame: CanFrame,
}

/// Reads a frame from one line in any of these notations:
///
/// | notation | example |
/// |---|---|
/// | `candump -L` | `(1436509052.249713) can0 06000001#230D200100000000` |
/// | cansend | `06000001#230D200100000000`, `123#R` |
/// | candump | `  can0  06000001   [8]  23 0D 20 01 00 00 00 00` (optionally after a timestamp) |
/// | SLCAN | `T060000018230D200100000000` |
///
/// Blank lines and `#` comments give `Ok(None)`.
pub fn parse_log_line(line: &str) -> Result<Option<LogRecord<'_>>, LogLineError> {
    let line = line.trim();
    if line.is_empty() || line.starts_with('#') {
        return Ok(None);
    }
    let mut rest = line;
    let mut time_s = None;
    if let Some(after) = rest.strip_prefix('(') {
        let (stamp, tail) = after.split_once(')').ok_or(LogLineError::NoFrame)?;
        time_s = stamp.trim().parse::<f64>().ok().filter(|t| t.is_finite());
        rest = tail.trim_start();
    }
    let words: Vec<&str> = rest.split_whitespace().take(12).collect();
    // cansend notation, alone or after an interface name
    if let Some(pos) = words.iter().position(|w| w.contains('#')) {
        let interface = if pos > 0 { words.first().copied() } else { None };
        let frame = parse_compact(words.get(pos).copied().unwrap_or_default())?;
        return Ok(Some(LogRecord { time_s, interface, frame }));
    }
    // candump: IFACE ID [N] BYTES...
    if let [iface, id, dlc, bytes @ ..] = words.as_slice()
        && dlc.starts_with('[')
    {
        let id = parse_id(id)?;
        let n: usize = dlc.trim_matches(|c| c == '[' || c == ']').parse().map_err(|_| LogLineError::NoFrame)?;
        if bytes.first().is_some_and(|b| b.eq_ignore_ascii_case("remote")) {
            return Ok(Some(LogRecord { time_s, interface: Some(iface), frame: CanFrame::remote(id, n as u8)? }));
        }
        let data = bytes.get(..n).ok_or(LogLineError::NoFrame)?;
        let mut buf = [0u8; 8];
        for (slot, b) in buf.iter_mut().zip(data) {
            *slot = u8::from_str_radix(b, 16).map_err(|_| LogLineError::BadHex((*b).to_owned()))?;
        }
        let frame = CanFrame::new(id, buf.get(..n).ok_or(CanError::TooLong(n))?)?;
        return Ok(Some(LogRecord { time_s, interface: Some(iface), frame }));
    }
    // SLCAN line
    if let [word] = words.as_slice() {
        return match Message::decode(word.as_bytes())? {
            Message::Frame { frame, .. } => Ok(Some(LogRecord { time_s, interface: None, frame })),
            _ => Err(LogLineError::NoFrame),
        };
    }
    Err(LogLineError::NoFrame)
}

fn parse_id(text: &str) -> Result<CanId, LogLineError> {
    let value = u32::from_str_radix(text, 16).map_err(|_| LogLineError::BadHex(text.to_owned()))?;
    match text.len() {
        3 => Ok(CanId::standard(value as u16)?),
        8 => Ok(CanId::extended(value)?),
        _ => Err(LogLineError::BadId(text.to_owned())),
    }
}

fn parse_compact(word: &str) -> Result<CanFrame, LogLineError> {
    let (id, data) = word.split_once('#').ok_or(LogLineError::NoFrame)?;
    if data.starts_with('#') {
        return Err(LogLineError::CanFd);
    }
    let id = parse_id(id)?;
    if let Some(dlc) = data.strip_prefix('R').or_else(|| data.strip_prefix('r')) {
        let dlc = if dlc.is_empty() { 0 } else { dlc.parse().map_err(|_| LogLineError::BadHex(dlc.to_owned()))? };
        return Ok(CanFrame::remote(id, dlc)?);
    }
    let hex: Vec<u8> = data.bytes().filter(|&b| b != b'.').collect();
    if !hex.len().is_multiple_of(2) || hex.len() > 16 {
        return Err(LogLineError::BadHex(data.to_owned()));
    }
    let mut buf = [0u8; 8];
    for (slot, pair) in buf.iter_mut().zip(hex.chunks_exact(2)) {
        let text = std::str::from_utf8(pair).map_err(|_| LogLineError::BadHex(data.to_owned()))?;
        *slot = u8::from_str_radix(text, 16).map_err(|_| LogLineError::BadHex(data.to_owned()))?;
    }
    Ok(CanFrame::new(id, buf.get(..hex.len() / 2).unwrap_or(&[]))?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ext(id: u32, data: &[u8]) -> CanFrame {
        CanFrame::new(CanId::extended(id).unwrap(), data).unwrap()
    }

    #[test]
    fn every_log_notation_gives_the_same_frame() {
        let want = ext(0x0600_0001, &[0x23, 0x0D, 0x20, 1, 0, 0, 0, 0]);
        let lines = [
            "(1436509052.249713) can0 06000001#230D200100000000",
            "06000001#230D200100000000",
            "  can0  06000001   [8]  23 0D 20 01 00 00 00 00",
            "(0.5) vcan0  06000001   [8]  23 0d 20 01 00 00 00 00",
            "T060000018230D200100000000",
        ];
        for line in lines {
            let rec = parse_log_line(line).unwrap().unwrap();
            assert_eq!(rec.frame, want, "{line}");
        }
        let rec = parse_log_line(lines[0]).unwrap().unwrap();
        assert_eq!((rec.time_s, rec.interface), (Some(1436509052.249713), Some("can0")));
    }

    #[test]
    fn comments_blank_lines_and_nonsense_are_told_apart() {
        assert_eq!(parse_log_line("  # note"), Ok(None));
        assert_eq!(parse_log_line(""), Ok(None));
        assert_eq!(parse_log_line("hello world"), Err(LogLineError::NoFrame));
        assert_eq!(parse_log_line("123##0112233"), Err(LogLineError::CanFd));
        assert_eq!(parse_log_line("12345#00"), Err(LogLineError::BadId("12345".into())));
        assert!(matches!(parse_log_line("123#0G"), Err(LogLineError::BadHex(_))));
        assert!(matches!(parse_log_line("123#001122334455667788"), Err(LogLineError::BadHex(_))));
        assert!(matches!(parse_log_line("(1.0"), Err(LogLineError::NoFrame)));
        assert!(matches!(parse_log_line("can0 123 [9] 00"), Err(LogLineError::NoFrame)));
    }
}
