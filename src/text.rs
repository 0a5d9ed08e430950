//! Reading text input that may be anything: lines bounded by a maximum length (a file of zeros or a
//! 3 GB line is an error at its line, not an allocation that grows until the machine gives up), and
//! short escaped excerpts of bad data for error messages.

use std::io::{self, BufRead};

/// Longest excerpt of input data an error message quotes.
pub const EXCERPT_CHARS: usize = 40;

/// At most [`EXCERPT_CHARS`] characters of `s`, escaped (control characters, quotes and non-printing
/// characters as escapes), with `…` and the full length when it was cut: what an error message
/// quotes of bad data, however long the data.
pub fn excerpt(s: &str) -> String {
    // what `truncated` adds is printable: escaping it changes nothing
    truncated(s).escape_debug().collect()
}

/// Text that is already escaped (JSON, say) cut as [`excerpt`] cuts: its head, and how long it was.
pub fn truncated(s: &str) -> String {
    let n = s.chars().count();
    if n > EXCERPT_CHARS {
        let head: String = s.chars().take(EXCERPT_CHARS).collect();
        format!("{head}… ({n} characters)")
    } else {
        s.to_owned()
    }
}

/// A number as an error message quotes it: as written for everyday sizes, in exponent form where
/// that would run long (1e300 is "1e300", not 301 digits).
pub fn shown(v: f64) -> String {
    let plain = v.to_string();
    if plain.len() <= 24 { plain } else { format!("{v:e}") }
}

/// A line that did not fit, or was not text.
#[derive(Debug, thiserror::Error)]
pub enum LineError {
    #[error("line {line}: longer than {max} bytes")]
    TooLong { line: u64, max: usize },
    #[error("line {line}: not UTF-8 text (at byte {column} of the line)")]
    NotText { line: u64, column: usize },
    #[error("{0}")]
    Io(#[from] io::Error),
}

/// The lines of a reader, each at most `max` bytes (without its `\n`, a trailing `\r` dropped),
/// numbered from 1. Memory is the reader's buffer and one line.
pub struct BoundedLines<R: BufRead> {
    input: R,
    max: usize,
    line: u64,
    buf: Vec<u8>,
}

impl<R: BufRead> BoundedLines<R> {
    pub fn new(input: R, max: usize) -> BoundedLines<R> {
        BoundedLines { input, max, line: 0, buf: Vec::new() }
    }

    /// The number of the line last returned.
    pub fn line(&self) -> u64 {
        self.line
    }

    /// The next line and its number, `None` at the end.
    pub fn next_line(&mut self) -> Result<Option<(u64, &str)>, LineError> {
        self.buf.clear();
        let mut got_any = false;
        loop {
            let chunk = match self.input.fill_buf() {
                Ok(c) => c,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e.into()),
            };
            if chunk.is_empty() {
                break;
            }
            got_any = true;
            let (take, done) = match chunk.iter().position(|&b| b == b'\n') {
                Some(i) => (i, true),
                None => (chunk.len(), false),
            };
            if self.buf.len() + take > self.max {
                let line = self.line + 1;
                return Err(LineError::TooLong { line, max: self.max });
            }
            self.buf.extend_from_slice(chunk.get(..take).unwrap_or_default());
            self.input.consume(if done { take + 1 } else { take });
            if done {
                break;
            }
        }
        if !got_any {
            return Ok(None);
        }
        self.line += 1;
        if self.buf.last() == Some(&b'\r') {
            self.buf.pop();
        }
        let line = self.line;
        std::str::from_utf8(&self.buf)
            .map(|s| Some((line, s)))
            .map_err(|e| LineError::NotText { line, column: e.valid_up_to() + 1 })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_are_bounded_numbered_and_text() {
        let mut l = BoundedLines::new(&b"a,b\r\nccc\n\nlast"[..], 4);
        assert_eq!(l.next_line().unwrap(), Some((1, "a,b")));
        assert_eq!(l.next_line().unwrap(), Some((2, "ccc")));
        assert_eq!(l.next_line().unwrap(), Some((3, "")));
        assert_eq!(l.next_line().unwrap(), Some((4, "last")));
        assert_eq!(l.line(), 4);
        assert!(l.next_line().unwrap().is_none());
        let zeros = vec![0u8; 1 << 20];
        let e = BoundedLines::new(zeros.as_slice(), 4096).next_line().unwrap_err();
        assert!(matches!(e, LineError::TooLong { line: 1, max: 4096 }), "{e}");
        let mut l = BoundedLines::new(&b"ok\n\xff\xfe\n"[..], 10);
        assert_eq!(l.next_line().unwrap(), Some((1, "ok")));
        assert!(matches!(l.next_line(), Err(LineError::NotText { line: 2, column: 1 })));
    }

    #[test]
    fn an_excerpt_is_short_and_escaped() {
        assert_eq!(excerpt("40.5"), "40.5");
        assert_eq!(excerpt("a\0b\n"), "a\\0b\\n");
        let long = "x".repeat(100_000_000);
        let e = excerpt(&long);
        assert!(e.len() < 80 && e.ends_with("(100000000 characters)"), "{e}");
    }
}
