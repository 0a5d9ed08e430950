//! The CSV streams of `orchard-nav geo`: `lat,lon` → `zone,northing,easting` (the format of the PROJ
//! reference script) and back. Rows stream through — a line at most [`MAX_LINE_BYTES`], each row
//! written as it is read (and flushed at once when the output is a live pipe) —; the first bad row
//! stops the stream with its line number and field, after the complete rows before it (never a
//! partial row).

use std::io::{BufRead, Write};

use super::gauss_kruger::{GeoError, GeoPoint, GridPoint, Zone, ZoneChoice, forward, inverse};
use crate::text::{BoundedLines, LineError, excerpt};

/// Longest line read: a row of three numbers is a few dozen bytes.
pub const MAX_LINE_BYTES: usize = 4096;

#[derive(Debug, thiserror::Error)]
pub enum GeoCsvError {
    #[error("{source_name}:{line}: field `{field}`: {message}")]
    Row { source_name: String, line: usize, field: &'static str, message: String },
    #[error("{source_name}:{line}: {source}")]
    Geo { source_name: String, line: usize, source: GeoError },
    #[error("{source_name}: {source}")]
    Line { source_name: String, source: LineError },
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// Whether every row is flushed as it is written (a live pipe) or only at the end (a file).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flush {
    EachRow,
    AtEnd,
}

/// Parses the rows of a CSV stream with the given columns; a non-numeric first line must be the header.
fn rows<R: BufRead>(
    input: R,
    columns: &'static [&'static str],
    source_name: &str,
    mut each: impl FnMut(usize, &[f64]) -> Result<(), GeoCsvError>,
) -> Result<usize, GeoCsvError> {
    let header = columns.join(",");
    let mut count = 0;
    let mut values = Vec::with_capacity(columns.len());
    let mut lines = BoundedLines::new(input, MAX_LINE_BYTES);
    loop {
        let (line_no, line) = match lines.next_line() {
            Ok(Some((n, l))) => (n as usize, l),
            Ok(None) => break,
            Err(LineError::Io(e)) => return Err(e.into()),
            Err(source) => return Err(GeoCsvError::Line { source_name: source_name.to_owned(), source }),
        };
        let row = line.trim();
        if row.is_empty() {
            continue;
        }
        let fields: Vec<&str> = row.split(',').map(str::trim).collect();
        if line_no == 1 && fields.first().is_some_and(|f| f.parse::<f64>().is_err()) {
            if fields.join(",") != header {
                return Err(GeoCsvError::Row {
                    source_name: source_name.to_owned(),
                    line: line_no,
                    field: "header",
                    message: format!("found `{}`, expected `{header}`", excerpt(row)),
                });
            }
            continue;
        }
        if fields.len() != columns.len() {
            return Err(GeoCsvError::Row {
                source_name: source_name.to_owned(),
                line: line_no,
                field: "row",
                message: format!("found {} fields, expected {} ({header})", fields.len(), columns.len()),
            });
        }
        values.clear();
        for (field, name) in fields.iter().zip(columns) {
            let v = field.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| GeoCsvError::Row {
                source_name: source_name.to_owned(),
                line: line_no,
                field: name,
                message: format!("found `{}`, expected a finite number", excerpt(field)),
            })?;
            values.push(v);
        }
        each(line_no, &values)?;
        count += 1;
    }
    Ok(count)
}

/// `lat,lon` in, `zone,northing,easting` out (6 decimals, micrometres). Returns the rows written.
pub fn forward_stream<R: BufRead, W: Write>(
    input: R,
    mut output: W,
    zone: ZoneChoice,
    source_name: &str,
    flush: Flush,
) -> Result<usize, GeoCsvError> {
    writeln!(output, "zone,northing,easting")?;
    let result = rows(input, &["lat", "lon"], source_name, |line, v| {
        let geo_err = |source| GeoCsvError::Geo { source_name: source_name.to_owned(), line, source };
        let p = GeoPoint::new(v[0], v[1]);
        let z = zone.zone_for(p.lon_deg).map_err(geo_err)?;
        let g = forward(p, z).map_err(geo_err)?;
        writeln!(output, "{},{:.6},{:.6}", g.zone, g.northing_m, g.easting_m)?;
        if flush == Flush::EachRow {
            output.flush()?;
        }
        Ok(())
    });
    output.flush()?;
    result
}

/// `zone,northing,easting` in, `lat,lon` out (10 decimals, 0.01 mm). Returns the rows written.
pub fn inverse_stream<R: BufRead, W: Write>(
    input: R,
    mut output: W,
    source_name: &str,
    flush: Flush,
) -> Result<usize, GeoCsvError> {
    writeln!(output, "lat,lon")?;
    let result = rows(input, &["zone", "northing", "easting"], source_name, |line, v| {
        let geo_err = |source| GeoCsvError::Geo { source_name: source_name.to_owned(), line, source };
        if v[0].fract() != 0.0 {
            return Err(GeoCsvError::Row {
                source_name: source_name.to_owned(),
                line,
                field: "zone",
                message: format!("found `{}`, expected a zone number 1..=60", v[0]),
            });
        }
        let zone = Zone::new(v[0] as i64).map_err(geo_err)?;
        let p = inverse(GridPoint { zone, northing_m: v[1], easting_m: v[2] }).map_err(geo_err)?;
        writeln!(output, "{:.10},{:.10}", p.lat_deg, p.lon_deg)?;
        if flush == Flush::EachRow {
            output.flush()?;
        }
        Ok(())
    });
    output.flush()?;
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fwd(input: &str, zone: ZoneChoice) -> (String, Result<usize, GeoCsvError>) {
        let mut out = Vec::new();
        let r = forward_stream(input.as_bytes(), &mut out, zone, "<stdin>", Flush::AtEnd);
        (String::from_utf8(out).unwrap(), r)
    }

    #[test]
    fn forward_writes_the_reference_format() {
        // the values are PROJ's (the reference script on the same two rows)
        let (out, r) = fwd("lat,lon\n40,117\n0,120\n", ZoneChoice::Auto);
        assert_eq!(r.unwrap(), 2);
        assert_eq!(out, "zone,northing,easting\n20,4429529.030351,500000.000000\n21,0.000000,165887.798200\n");
    }

    #[test]
    fn a_forced_zone_is_used_for_every_row() {
        let (out, _) = fwd("40,120.5\n", ZoneChoice::Fixed(Zone::new(20).unwrap()));
        assert!(out.lines().nth(1).unwrap().starts_with("20,"), "{out}");
    }

    #[test]
    fn a_bad_row_stops_with_its_line_after_the_complete_rows_before_it() {
        let (out, r) = fwd("lat,lon\n40,117\n40,abc\n41,117\n", ZoneChoice::Auto);
        assert_eq!(out.lines().count(), 2, "header and the one good row, nothing after: {out}");
        assert!(out.ends_with('\n'));
        assert_eq!(r.unwrap_err().to_string(), "<stdin>:3: field `lon`: found `abc`, expected a finite number");
        let (_, r) = fwd("40,117,5\n", ZoneChoice::Auto);
        assert_eq!(r.unwrap_err().to_string(), "<stdin>:1: field `row`: found 3 fields, expected 2 (lat,lon)");
        let (_, r) = fwd("lon,lat\n", ZoneChoice::Auto);
        assert!(r.unwrap_err().to_string().contains("field `header`"));
        let (_, r) = fwd("95,117\n", ZoneChoice::Auto);
        assert_eq!(r.unwrap_err().to_string(), "<stdin>:1: latitude 95° is outside [-90°, 90°]");
        let (_, r) = fwd("40,130\n", ZoneChoice::Fixed(Zone::new(20).unwrap()));
        assert!(r.unwrap_err().to_string().starts_with("<stdin>:1: longitude 130° is 13.000° from"));
    }

    #[test]
    fn inverse_reads_what_forward_writes() {
        let (out, _) = fwd("40.123456789,116.987654321\n", ZoneChoice::Auto);
        let mut back = Vec::new();
        inverse_stream(out.as_bytes(), &mut back, "x", Flush::AtEnd).unwrap();
        let back = String::from_utf8(back).unwrap();
        let row: Vec<f64> = back.lines().nth(1).unwrap().split(',').map(|f| f.parse().unwrap()).collect();
        assert!((row[0] - 40.123456789).abs() < 1e-10 && (row[1] - 116.987654321).abs() < 1e-10);
    }

    #[test]
    fn inverse_refuses_a_fractional_or_missing_zone() {
        let mut sink = Vec::new();
        let e = inverse_stream("20.5,4e6,5e5\n".as_bytes(), &mut sink, "x", Flush::AtEnd).unwrap_err();
        assert!(e.to_string().contains("field `zone`"), "{e}");
        let e = inverse_stream("0,4e6,5e5\n".as_bytes(), &mut sink, "x", Flush::AtEnd).unwrap_err();
        assert!(e.to_string().contains("zone 0 does not exist"), "{e}");
    }
}
