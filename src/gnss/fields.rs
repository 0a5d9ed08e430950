//! Typed access to the comma-separated fields of a checksum-verified sentence, with errors that name
//! the sentence, the field's position and name, and what was found.
#![deny(clippy::indexing_slicing)]

/// A field that could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FieldError {
    #[error("{sentence}: {found} fields, expected {expected}")]
    Count { sentence: String, found: usize, expected: String },
    #[error("{sentence} field {index} ({name}): found `{value}`, expected {expected}")]
    Value { sentence: String, index: usize, name: &'static str, value: String, expected: &'static str },
}

impl FieldError {
    pub fn kind(&self) -> &'static str {
        match self {
            FieldError::Count { .. } => "field_count",
            FieldError::Value { .. } => "field_value",
        }
    }
}

/// The fields of one sentence body (between the sync character and `*`), numbered from 1 after the
/// address/header field as the specifications number them.
pub(crate) struct Fields<'a> {
    pub sentence: &'a str,
    fields: Vec<&'a str>,
}

impl<'a> Fields<'a> {
    /// `body` is the text after the address (or header), comma separated.
    pub fn new(sentence: &'a str, body: &'a str) -> Self {
        Fields { sentence, fields: if body.is_empty() { Vec::new() } else { body.split(',').collect() } }
    }

    pub fn len(&self) -> usize {
        self.fields.len()
    }

    /// Requires between `min` and `max` fields.
    pub fn expect_count(&self, min: usize, max: usize) -> Result<(), FieldError> {
        if (min..=max).contains(&self.len()) {
            Ok(())
        } else {
            Err(FieldError::Count {
                sentence: self.sentence.to_owned(),
                found: self.len(),
                expected: if min == max { min.to_string() } else { format!("{min} to {max}") },
            })
        }
    }

    /// The raw text of field `index` (1-based); missing trailing fields read as empty.
    pub fn raw(&self, index: usize) -> &'a str {
        index.checked_sub(1).and_then(|i| self.fields.get(i)).copied().unwrap_or("")
    }

    fn err(&self, index: usize, name: &'static str, expected: &'static str) -> FieldError {
        FieldError::Value {
            sentence: self.sentence.to_owned(),
            index,
            name,
            value: self.raw(index).chars().take(40).collect(),
            expected,
        }
    }

    /// A finite number, or `None` for an empty field.
    pub fn opt_f64(&self, index: usize, name: &'static str) -> Result<Option<f64>, FieldError> {
        let s = self.raw(index).trim();
        if s.is_empty() {
            return Ok(None);
        }
        match s.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(Some(v)),
            _ => Err(self.err(index, name, "a number")),
        }
    }

    pub fn f64(&self, index: usize, name: &'static str) -> Result<f64, FieldError> {
        self.opt_f64(index, name)?.ok_or_else(|| self.err(index, name, "a number"))
    }

    pub fn opt_u32(&self, index: usize, name: &'static str) -> Result<Option<u32>, FieldError> {
        let s = self.raw(index).trim();
        if s.is_empty() {
            return Ok(None);
        }
        s.parse::<u32>().map(Some).map_err(|_| self.err(index, name, "an unsigned integer"))
    }

    pub fn u32(&self, index: usize, name: &'static str) -> Result<u32, FieldError> {
        self.opt_u32(index, name)?.ok_or_else(|| self.err(index, name, "an unsigned integer"))
    }

    /// An unsigned integer in hexadecimal (NovAtel status words, CHC warnings).
    pub fn hex_u32(&self, index: usize, name: &'static str) -> Result<u32, FieldError> {
        let s = self.raw(index).trim();
        let digits = !s.is_empty() && s.bytes().all(|b| b.is_ascii_hexdigit());
        u32::from_str_radix(s, 16).ok().filter(|_| digits).ok_or_else(|| self.err(index, name, "a hexadecimal number"))
    }

    /// A single character from `allowed`, or `None` for an empty field.
    pub fn opt_char(
        &self,
        index: usize,
        name: &'static str,
        allowed: &'static str,
    ) -> Result<Option<char>, FieldError> {
        let s = self.raw(index).trim();
        let mut chars = s.chars();
        match (chars.next(), chars.next()) {
            (None, _) => Ok(None),
            (Some(c), None) if allowed.contains(c) => Ok(Some(c)),
            _ => Err(self.err(index, name, "one of the letters the format allows")),
        }
    }

    /// Decimal degrees of latitude at `index` and longitude at `index + 1`, range-checked.
    pub fn lat_lon_deg(&self, index: usize) -> Result<(f64, f64), FieldError> {
        let lat = self.f64(index, "latitude")?;
        let lon = self.f64(index + 1, "longitude")?;
        if lat.abs() > 90.0 {
            return Err(self.err(index, "latitude", "degrees within [-90, 90]"));
        }
        if lon.abs() > 180.0 {
            return Err(self.err(index + 1, "longitude", "degrees within [-180, 180]"));
        }
        Ok((lat, lon))
    }

    /// NMEA `hhmmss.ss` → milliseconds of the day.
    pub fn opt_time_of_day_ms(&self, index: usize, name: &'static str) -> Result<Option<u32>, FieldError> {
        let s = self.raw(index).trim();
        if s.is_empty() {
            return Ok(None);
        }
        parse_hhmmss(s).map(Some).ok_or_else(|| self.err(index, name, "a time hhmmss.ss"))
    }

    /// NMEA `ddmm.mmmm` (latitude, `degree_digits` = 2) or `dddmm.mmmm` (longitude, 3) with its
    /// hemisphere letter in the next field → signed degrees. Both empty → `None`.
    pub fn opt_nmea_angle(
        &self,
        index: usize,
        name: &'static str,
        degree_digits: usize,
        positive: char,
        negative: char,
    ) -> Result<Option<f64>, FieldError> {
        let s = self.raw(index).trim();
        let hemisphere = self.raw(index + 1).trim();
        if s.is_empty() && hemisphere.is_empty() {
            return Ok(None);
        }
        let magnitude = parse_ddmm(s, degree_digits).ok_or_else(|| self.err(index, name, "degrees and minutes"))?;
        let limit = if degree_digits == 2 { 90.0 } else { 180.0 };
        if magnitude > limit {
            return Err(self.err(index, name, "an angle within the hemisphere"));
        }
        let mut h = hemisphere.chars();
        match (h.next(), h.next()) {
            (Some(c), None) if c == positive => Ok(Some(magnitude)),
            (Some(c), None) if c == negative => Ok(Some(-magnitude)),
            _ => Err(self.err(index + 1, name, "a hemisphere letter")),
        }
    }
}

/// `hhmmss[.sss]` → milliseconds of the day.
fn parse_hhmmss(s: &str) -> Option<u32> {
    let (whole, frac) = s.split_once('.').unwrap_or((s, ""));
    if whole.len() != 6 || !whole.bytes().all(|b| b.is_ascii_digit()) || !frac.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let h: u32 = whole.get(0..2)?.parse().ok()?;
    let m: u32 = whole.get(2..4)?.parse().ok()?;
    let sec: u32 = whole.get(4..6)?.parse().ok()?;
    // leap second 60 allowed
    if h > 23 || m > 59 || sec > 60 {
        return None;
    }
    let ms = if frac.is_empty() {
        0
    } else {
        let padded: String = frac.chars().chain(std::iter::repeat('0')).take(3).collect();
        let ms: u32 = padded.parse().ok()?;
        // round a 4th digit and beyond
        let rest = frac.get(3..).unwrap_or("");
        if rest.bytes().next().is_some_and(|b| b >= b'5') { ms + 1 } else { ms }
    };
    Some(((h * 60 + m) * 60 + sec) * 1000 + ms)
}

/// `ddmm.mmmm` with `degree_digits` degree digits → degrees. Degrees and minutes are read separately
/// so that no binary rounding of the combined number leaks into the result.
fn parse_ddmm(s: &str, degree_digits: usize) -> Option<f64> {
    let dot = s.find('.').unwrap_or(s.len());
    if dot != degree_digits + 2 {
        return None;
    }
    let deg_str = s.get(..degree_digits)?;
    let min_str = s.get(degree_digits..)?;
    if !deg_str.bytes().all(|b| b.is_ascii_digit()) || min_str.starts_with(['+', '-']) {
        return None;
    }
    let deg: f64 = deg_str.parse().ok()?;
    let min: f64 = min_str.parse().ok()?;
    if !(0.0..60.0).contains(&min) {
        return None;
    }
    Some(deg + min / 60.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_of_day_read_to_the_millisecond() {
        assert_eq!(parse_hhmmss("092542.50"), Some(((9 * 60 + 25) * 60 + 42) * 1000 + 500));
        assert_eq!(parse_hhmmss("235959"), Some(86_399_000));
        assert_eq!(parse_hhmmss("120000.1234"), Some(43_200_123));
        assert_eq!(parse_hhmmss("120000.9996"), Some(43_201_000));
        assert_eq!(parse_hhmmss("246000"), None);
        assert_eq!(parse_hhmmss("12:00:00"), None);
        assert_eq!(parse_hhmmss("1200"), None);
    }

    #[test]
    fn degrees_and_minutes_are_read_apart() {
        assert!((parse_ddmm("4846.4008666", 2).unwrap() - (48.0 + 46.4008666 / 60.0)).abs() < 1e-13);
        assert!((parse_ddmm("00854.7249096", 3).unwrap() - (8.0 + 54.7249096 / 60.0)).abs() < 1e-13);
        assert_eq!(parse_ddmm("4860.0", 2), None, "60 minutes");
        assert_eq!(parse_ddmm("846.40", 2), None, "a digit short");
        assert_eq!(parse_ddmm("48-6.40", 2), None);
        assert_eq!(parse_ddmm("4846", 2), Some(48.0 + 46.0 / 60.0));
    }

    #[test]
    fn field_errors_name_the_sentence_index_and_value() {
        let f = Fields::new("GPGGA", "092542.00,48x6.4,N");
        let e = f.opt_nmea_angle(2, "latitude", 2, 'N', 'S').unwrap_err();
        assert_eq!(e.to_string(), "GPGGA field 2 (latitude): found `48x6.4`, expected degrees and minutes");
        let e = f.expect_count(14, 15).unwrap_err();
        assert_eq!(e.to_string(), "GPGGA: 3 fields, expected 14 to 15");
        assert_eq!(f.raw(99), "");
        let f = Fields::new("GPCHC", "00a2,+1f");
        assert_eq!(f.hex_u32(1, "warning").unwrap(), 0xa2);
        assert!(f.hex_u32(2, "warning").is_err(), "a sign is not a hex digit");
        assert_eq!(f.raw(0), "");
    }
}
