//! Reading and checking configuration files, shared by the vehicle's `config.toml` and the simulator's
//! scenarios: serde reads the TOML with `deny_unknown_fields`, then each section's `validate` lists
//! every value out of range ([`Invalid`]), and the first problem becomes a [`ConfigError`] located in
//! the file — line, column and key, or the related key when the offending one is left to its default.
//!
//! A leaf: every section's configuration (in its own module: `gnss`, `lidar`, `motor`, …) uses these
//! helpers, and `config` assembles the sections, so no module needs `config` to check its own keys.

use std::fmt;
use std::path::{Path, PathBuf};

/// A configuration error, located in its file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct ConfigError {
    pub file: PathBuf,
    /// 1-based line and column of the offending key (or of the syntax error); 0 when unknown.
    pub line: usize,
    pub column: usize,
    /// Dotted key path, such as `control.period_ms`, when the error belongs to a key.
    pub key: Option<String>,
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if self.line > 0 {
            write!(f, ":{}:{}", self.line, self.column)?;
        }
        match &self.key {
            Some(key) => write!(f, ": `{key}`: {}", self.message),
            None => write!(f, ": {}", self.message),
        }
    }
}

/// A value that failed validation: where and why, before it is located in a file.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    pub key: &'static str,
    pub found: String,
    pub expected: String,
    /// The other key of a consistency check: where the error points when `key` is left to its
    /// default and only the other one is set in the file.
    pub related: Option<&'static str>,
}

/// Records an error for `key` unless `ok`.
pub fn check(errors: &mut Vec<Invalid>, ok: bool, key: &'static str, found: impl fmt::Display, expected: String) {
    if !ok {
        errors.push(Invalid { key, found: found.to_string(), expected, related: None });
    }
}

/// A check between two keys.
pub fn check_with(
    errors: &mut Vec<Invalid>,
    ok: bool,
    (key, related): (&'static str, &'static str),
    found: impl fmt::Display,
    expected: String,
) {
    if !ok {
        errors.push(Invalid { key, found: found.to_string(), expected, related: Some(related) });
    }
}

/// `v` must be finite and in (lo, hi].
pub fn in_range(errors: &mut Vec<Invalid>, key: &'static str, v: f64, lo: f64, hi: f64) {
    check(errors, v.is_finite() && v > lo && v <= hi, key, v, format!("a number in ({lo}, {hi}]"));
}

/// The text of a TOML file, or an error naming it.
pub fn read_text(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|e| ConfigError {
        file: path.to_owned(),
        line: 0,
        column: 0,
        key: None,
        message: format!("cannot read: {e}"),
    })
}

/// Parses `text` into a `T` and validates it; the first problem becomes an error located in `file`.
pub fn parse_validated<T: serde::de::DeserializeOwned>(
    text: &str,
    file: &Path,
    validate: impl FnOnce(&T) -> Vec<Invalid>,
) -> Result<T, ConfigError> {
    let value: T = toml::from_str(text).map_err(|err| toml_error(text, file, &err))?;
    match validate(&value).into_iter().next() {
        None => Ok(value),
        Some(inv) => Err(locate_error(text, file, inv)),
    }
}

/// A TOML or serde error of `text`, located in the file with the key it belongs to.
pub fn toml_error(text: &str, file: &Path, err: &toml::de::Error) -> ConfigError {
    let (line, column) = err.span().map_or((0, 0), |s| line_column(text, s.start));
    ConfigError {
        file: file.to_owned(),
        line,
        column,
        key: err.span().and_then(|s| key_path_at(text, s.start)),
        message: err.message().trim().to_owned(),
    }
}

/// A validation error, located at its key in `text` (or at the key it conflicts with, when the file
/// leaves it to its default).
pub fn locate_error(text: &str, file: &Path, inv: Invalid) -> ConfigError {
    let span = key_span(text, inv.key).or_else(|| inv.related.and_then(|r| key_span(text, r)));
    let (line, column) = span.map_or((0, 0), |s| line_column(text, s.start));
    ConfigError {
        file: file.to_owned(),
        line,
        column,
        key: Some(inv.key.to_owned()),
        message: format!("found {}, expected {}", inv.found, inv.expected),
    }
}

/// 1-based line and column (in characters) of byte `offset`.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = text.get(..offset.min(text.len())).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before.get(line_start..).map_or(0, |s| s.chars().count()) + 1;
    (line, column)
}

/// The span of the value of a dotted key, if the file sets it (a key left to its default has none).
fn key_span(text: &str, dotted: &str) -> Option<std::ops::Range<usize>> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let mut table = doc.get_ref();
    let mut parts = dotted.split('.').peekable();
    while let Some(part) = parts.next() {
        let value = table.get(part)?;
        if parts.peek().is_none() {
            return Some(value.span());
        }
        table = value.get_ref().as_table()?;
    }
    None
}

/// The dotted path of the innermost key whose key or value contains byte `offset`. (A `[table]`'s
/// own span covers only its header, so every table is searched.)
fn key_path_at(text: &str, offset: usize) -> Option<String> {
    fn walk(table: &toml::de::DeTable<'_>, offset: usize, prefix: &str) -> Option<String> {
        for (k, v) in table.iter() {
            let name = if prefix.is_empty() { k.get_ref().to_string() } else { format!("{prefix}.{}", k.get_ref()) };
            if k.span().contains(&offset) {
                return Some(name);
            }
            if let Some(found) = v.get_ref().as_table().and_then(|inner| walk(inner, offset, &name)) {
                return Some(found);
            }
            if v.span().contains(&offset) {
                return Some(name);
            }
        }
        None
    }
    let doc = toml::de::DeTable::parse(text).ok()?;
    walk(doc.get_ref(), offset, "")
}

/// Longest excerpt of input data an error message quotes.
pub const EXCERPT_CHARS: usize = 40;

/// At most [`EXCERPT_CHARS`] characters of `s`, escaped (control characters, quotes and non-printing
/// characters as `\u{…}` escapes), with `…` and the full length when it was cut: what an error
/// message quotes of bad data, however long the data.
pub fn excerpt(s: &str) -> String {
    let n = s.chars().count();
    let head: String = s.chars().take(EXCERPT_CHARS).collect();
    let escaped: String = head.escape_debug().collect();
    if n > EXCERPT_CHARS { format!("{escaped}… ({n} characters)") } else { escaped }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_excerpt_is_short_and_escaped() {
        assert_eq!(excerpt("40.5"), "40.5");
        assert_eq!(excerpt("a\0b\n"), "a\\0b\\n");
        let long = "x".repeat(100_000_000);
        let e = excerpt(&long);
        assert!(e.len() < 80 && e.ends_with("(100000000 characters)"), "{e}");
    }

    #[test]
    fn line_and_column_count_characters_from_one() {
        assert_eq!(line_column("ab\ncd", 0), (1, 1));
        assert_eq!(line_column("ab\ncd", 4), (2, 2));
        assert_eq!(line_column("é\nx", 3), (2, 1));
        assert_eq!(line_column("x", 99), (1, 2));
    }
}
