//! One parser per kind of number for the options of more than one command, so that nan, inf, 1e300,
//! negative or zero values are refused (exit 2) where they make no sense. A parser only one command
//! uses sits in that command's file, built on these.

/// A finite number in `lo..=hi`.
pub fn number(s: &str, lo: f64, hi: f64, unit: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|_| format!("`{}` is not a number", excerpt(s)))?;
    if v.is_finite() && v >= lo && v <= hi {
        Ok(v)
    } else {
        Err(format!("found {}, expected {unit} in [{lo}, {hi}]", orchard_nav::validate::shown(v)))
    }
}

/// A finite number in `(lo, hi]`.
pub fn above(s: &str, lo: f64, hi: f64, unit: &str) -> Result<f64, String> {
    let v = number(s, lo, hi, unit)?;
    if v > lo {
        Ok(v)
    } else {
        Err(format!("found {}, expected {unit} in ({lo}, {hi}]", orchard_nav::validate::shown(v)))
    }
}

/// A whole number in `lo..=hi`.
pub fn count(s: &str, lo: u64, hi: u64) -> Result<u64, String> {
    let v: u64 = s.trim().parse().map_err(|_| format!("`{}` is not a whole number ≥ 0", excerpt(s)))?;
    if (lo..=hi).contains(&v) { Ok(v) } else { Err(format!("found {v}, expected a whole number in {lo}..={hi}")) }
}

/// At most 40 characters of `s`, escaped, for an error message.
pub fn excerpt(s: &str) -> String {
    orchard_nav::validate::excerpt(s)
}

/// A time a run lasts: (0 s, one year].
pub fn seconds_above_zero(s: &str) -> Result<f64, String> {
    above(s, 0.0, 365.0 * 86_400.0, "seconds")
}

/// A simulated duration: 0 (to the end of the route) to a day.
pub fn simulated_seconds(s: &str) -> Result<f64, String> {
    number(s, 0.0, 86_400.0, "seconds")
}

/// Threads of the odometer's work (1..=16).
pub fn threads(s: &str) -> Result<usize, String> {
    count(s, 1, 16).map(|v| v as usize)
}
