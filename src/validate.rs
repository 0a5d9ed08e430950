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
            Some(key) => write!(f, ": `{}`: {}", crate::text::excerpt(key), self.message),
            None => write!(f, ": {}", self.message),
        }
    }
}

/// A value that failed validation: where and why, before it is located in a file.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    pub key: std::borrow::Cow<'static, str>,
    pub found: String,
    pub expected: String,
    /// The other key of a consistency check: where the error points when `key` is left to its
    /// default and only the other one is set in the file.
    pub related: Option<std::borrow::Cow<'static, str>>,
}

impl Invalid {
    /// The same error for a section nested under `table` (a scenario's `[navigator]` holds a whole
    /// configuration).
    pub fn under(self, table: &str) -> Invalid {
        Invalid {
            key: format!("{table}.{}", self.key).into(),
            related: self.related.map(|r| format!("{table}.{r}").into()),
            ..self
        }
    }
}

/// Records an error for `key` unless `ok`.
pub fn check(errors: &mut Vec<Invalid>, ok: bool, key: &'static str, found: impl fmt::Display, expected: String) {
    if !ok {
        errors.push(Invalid { key: key.into(), found: found.to_string(), expected, related: None });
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
        errors.push(Invalid { key: key.into(), found: found.to_string(), expected, related: Some(related.into()) });
    }
}

/// `v` must be finite and in (lo, hi].
pub fn in_range(errors: &mut Vec<Invalid>, key: &'static str, v: f64, lo: f64, hi: f64) {
    check(errors, v.is_finite() && v > lo && v <= hi, key, shown(v), format!("a number in ({lo}, {hi}]"));
}

pub use crate::text::shown;

/// The text of a TOML file, or an error naming it.
pub fn read_text(path: &Path) -> Result<String, ConfigError> {
    let err = |line, column, message: String| ConfigError { file: path.to_owned(), line, column, key: None, message };
    let meta = std::fs::metadata(path).map_err(|e| err(0, 0, format!("cannot read: {e}")))?;
    if meta.len() > MAX_FILE_BYTES {
        return Err(err(0, 0, format!("{} bytes: a configuration is at most {MAX_FILE_BYTES}", meta.len())));
    }
    let bytes = std::fs::read(path).map_err(|e| err(0, 0, format!("cannot read: {e}")))?;
    let text = String::from_utf8(bytes).map_err(|e| {
        let ok = e.utf8_error().valid_up_to();
        let head = String::from_utf8_lossy(e.as_bytes().get(..ok).unwrap_or_default()).into_owned();
        let (line, column) = line_column(&head, ok);
        err(line, column, "not UTF-8 text (TOML files are UTF-8)".into())
    })?;
    check_characters(&text).map_err(|(line, column, message)| err(line, column, message))?;
    Ok(text)
}

/// Longest configuration or scenario file read (the shipped ones are a few kB).
const MAX_FILE_BYTES: u64 = 1 << 20;

/// TOML allows no control character but tab, newline and carriage return: the first other one, with
/// where it is.
fn check_characters(text: &str) -> Result<(), (usize, usize, String)> {
    for (offset, c) in text.char_indices() {
        if (c.is_control() && !matches!(c, '\t' | '\n' | '\r')) || c == '\u{feff}' && offset > 0 {
            let (line, column) = line_column(text, offset);
            return Err((line, column, format!("a control character (U+{:04X}) is not allowed in TOML", u32::from(c))));
        }
    }
    Ok(())
}

/// toml's and serde's words for what was expected, in the file's words.
fn plain(message: &str) -> String {
    let mut m = message.replace(" as i128", "").replace(" as u128", "");
    for (rust, plain) in [
        ("f64", "a number"),
        ("f32", "a number"),
        ("usize", "a whole number ≥ 0"),
        ("u64", "a whole number ≥ 0"),
        ("u32", "a whole number ≥ 0"),
        ("u16", "a whole number ≥ 0"),
        ("u8", "a whole number ≥ 0"),
        ("i64", "a whole number"),
        ("i32", "a whole number"),
        ("i16", "a whole number"),
        ("i8", "a whole number"),
    ] {
        let from = format!("expected {rust}");
        if let Some(i) = m.find(&from)
            && !m[i + from.len()..].starts_with(|c: char| c.is_ascii_alphanumeric())
        {
            m.replace_range(i..i + from.len(), &format!("expected {plain}"));
        }
    }
    if let Some(i) = m.find("expected struct ") {
        m.truncate(i);
        m.push_str("expected a table");
    }
    if let Some(i) = m.find("expected a sequence") {
        m.replace_range(i..i + "expected a sequence".len(), "expected an array");
    }
    let m = m.replacen("invalid type: ", "found ", 1).replacen("invalid value: ", "found ", 1);
    shorten_quoted(&m)
}

/// Every `…` or "…" stretch of `m` cut to an excerpt: a 100 MB string in a file is not repeated.
fn shorten_quoted(m: &str) -> String {
    let mut out = String::with_capacity(m.len().min(400));
    let mut rest = m;
    while let Some(i) = rest.find(['`', '"']) {
        let q = rest[i..].chars().next().unwrap_or('"');
        out.push_str(&rest[..=i]);
        let after = &rest[i + 1..];
        match after.find(q) {
            Some(j) => {
                out.push_str(&crate::text::excerpt(&after[..j]));
                out.push(q);
                rest = &after[j + 1..];
            }
            None => {
                out.push_str(&crate::text::excerpt(after));
                rest = "";
            }
        }
    }
    out.push_str(rest);
    out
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
    let message = err.message().trim();
    let mut key = err.span().and_then(|s| key_path_at(text, s.start));
    // a file that does not parse has no key paths: name the duplicate from the text itself
    if key.is_none() && message.starts_with("duplicate key") {
        key = err.span().and_then(|s| key_written_at(text, s.start));
    }
    ConfigError { file: file.to_owned(), line, column, key, message: plain(message) }
}

/// The dotted path of the key written at byte `offset` (`a = 1` under `[t]`: `t.a`), read from the
/// text alone.
fn key_written_at(text: &str, offset: usize) -> Option<String> {
    let rest = text.get(offset..)?;
    let name: String =
        rest.trim_start().chars().take_while(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.')).collect();
    if name.is_empty() {
        return None;
    }
    let before = text.get(..offset)?;
    let table = before
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('[') && !l.starts_with("[["))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim().to_owned());
    Some(match table {
        Some(t) if !t.is_empty() => format!("{t}.{name}"),
        _ => name,
    })
}

/// A validation error, located at its key in `text` (or at the key it conflicts with, when the file
/// leaves it to its default).
pub fn locate_error(text: &str, file: &Path, inv: Invalid) -> ConfigError {
    let span = key_span(text, &inv.key).or_else(|| inv.related.as_deref().and_then(|r| key_span(text, r)));
    let (line, column) = span.map_or((0, 0), |s| line_column(text, s.start));
    ConfigError {
        file: file.to_owned(),
        line,
        column,
        key: Some(inv.key.into_owned()),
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

pub use crate::text::excerpt;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_and_column_count_characters_from_one() {
        assert_eq!(line_column("ab\ncd", 0), (1, 1));
        assert_eq!(line_column("ab\ncd", 4), (2, 2));
        assert_eq!(line_column("é\nx", 3), (2, 1));
        assert_eq!(line_column("x", 99), (1, 2));
    }

    #[test]
    fn toml_and_serde_words_become_the_files_words() {
        assert_eq!(plain("invalid type: string \"wide\", expected f64"), "found string \"wide\", expected a number");
        assert_eq!(
            plain("invalid value: integer `-5`, expected u64"),
            "found integer `-5`, expected a whole number ≥ 0"
        );
        assert_eq!(
            plain("invalid type: integer `99999999999999999999` as i128, expected u64"),
            "found integer `99999999999999999999`, expected a whole number ≥ 0"
        );
        assert_eq!(
            plain("invalid type: integer `5`, expected struct VehicleConfig"),
            "found integer `5`, expected a table"
        );
        let long = format!("invalid type: string \"{}\", expected f64", "x".repeat(10_000));
        assert!(plain(&long).len() < 150, "{}", plain(&long));
    }

    #[test]
    fn a_duplicate_key_is_named_and_control_characters_and_non_text_are_located() {
        assert_eq!(key_written_at("[control]\nperiod_ms = 1\nperiod_ms = 2\n", 24), Some("control.period_ms".into()));
        assert_eq!(
            check_characters("a = 1\nb = 2\u{0}5\n"),
            Err((2, 6, "a control character (U+0000) is not allowed in TOML".into()))
        );
        assert!(check_characters("a = \"tab\there\"\r\n").is_ok());
    }
}
