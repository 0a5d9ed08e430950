//! `imu.csv`: one IMU sample a line, body frame (x forward, y left, z up), SI units.
//!
//! ```text
//! stamp_ns,gyro_x_radps,gyro_y_radps,gyro_z_radps,accel_x_mps2,accel_y_mps2,accel_z_mps2
//! 10000000,0.000012345,-0.000004567,0.000071234,0.0012345,-0.0004567,9.8017123
//! ```
//!
//! Rates are written to 1e-9 rad/s and specific forces to 1e-7 m/s², far below any MEMS noise, with
//! a fixed number of decimals so that the same samples always give the same bytes.

use std::io::{BufRead, Write};

use serde::Serialize;

use super::{RecordError, Spread};
use crate::msg::ImuSample;
use crate::text::{BoundedLines, LineError, excerpt};
use crate::time::Stamp;

/// The header line.
pub const IMU_CSV_HEADER: &str =
    "stamp_ns,gyro_x_radps,gyro_y_radps,gyro_z_radps,accel_x_mps2,accel_y_mps2,accel_z_mps2";

/// Writes `imu.csv`.
#[derive(Debug)]
pub struct ImuCsvWriter<W: Write> {
    out: W,
    rows: u64,
}

impl<W: Write> ImuCsvWriter<W> {
    pub fn new(mut out: W) -> Result<Self, RecordError> {
        writeln!(out, "{IMU_CSV_HEADER}")?;
        Ok(ImuCsvWriter { out, rows: 0 })
    }

    pub fn write(&mut self, s: &ImuSample) -> Result<(), RecordError> {
        let [gx, gy, gz] = s.gyro_radps;
        let [ax, ay, az] = s.accel_mps2;
        writeln!(self.out, "{},{gx:.9},{gy:.9},{gz:.9},{ax:.7},{ay:.7},{az:.7}", s.stamp.as_nanos())?;
        self.rows += 1;
        Ok(())
    }

    pub fn rows(&self) -> u64 {
        self.rows
    }

    pub fn finish(mut self) -> Result<W, RecordError> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// The columns, by name, as the header has them.
const COLUMNS: [&str; 7] =
    ["stamp_ns", "gyro_x_radps", "gyro_y_radps", "gyro_z_radps", "accel_x_mps2", "accel_y_mps2", "accel_z_mps2"];

/// Longest line read (a row is under 100 bytes).
const MAX_LINE_BYTES: usize = 1024;

/// Whether `line` reads as a row of samples (seven numbers), to tell an `imu.csv` whose header is
/// missing from other files.
pub fn looks_like_rows(line: &str) -> bool {
    let fields: Vec<&str> = line.trim().split(',').collect();
    fields.len() == COLUMNS.len() && fields.iter().all(|f| f.trim().parse::<f64>().is_ok())
}

/// Reads `imu.csv` line by line; blank lines are skipped, a line is at most 1 KiB.
pub struct ImuCsvReader<R: BufRead> {
    lines: BoundedLines<R>,
}

fn line_error(e: LineError) -> RecordError {
    match e {
        LineError::Io(e) => RecordError::Io(e),
        LineError::TooLong { line, max } => RecordError::Csv { line, message: format!("longer than {max} bytes") },
        LineError::NotText { line, column } => {
            RecordError::Csv { line, message: format!("not UTF-8 text (at byte {column} of the line)") }
        }
    }
}

impl<R: BufRead> ImuCsvReader<R> {
    /// Checks the header line.
    pub fn new(input: R) -> Result<Self, RecordError> {
        let mut lines = BoundedLines::new(input, MAX_LINE_BYTES);
        match lines.next_line().map_err(line_error)? {
            Some((_, h)) if h.trim_end() == IMU_CSV_HEADER => Ok(ImuCsvReader { lines }),
            Some((_, h)) if looks_like_rows(h) => Err(RecordError::Csv {
                line: 1,
                message: format!("the header is missing: the first line must be `{IMU_CSV_HEADER}`"),
            }),
            Some((_, h)) => Err(RecordError::Csv {
                line: 1,
                message: format!("found `{}`, expected the header `{IMU_CSV_HEADER}`", excerpt(h)),
            }),
            None => Err(RecordError::Csv { line: 1, message: "the file is empty".into() }),
        }
    }

    /// The next sample, `None` at the end.
    pub fn next_sample(&mut self) -> Result<Option<ImuSample>, RecordError> {
        loop {
            let Some((line, text)) = self.lines.next_line().map_err(line_error)? else { return Ok(None) };
            if text.trim().is_empty() {
                continue;
            }
            let bad = |message: String| RecordError::Csv { line, message };
            let fields: Vec<&str> = text.trim_end().split(',').collect();
            if fields.len() != COLUMNS.len() {
                return Err(bad(format!(
                    "found {} fields, expected {} ({IMU_CSV_HEADER})",
                    fields.len(),
                    COLUMNS.len()
                )));
            }
            let field = |i: usize| fields.get(i).copied().unwrap_or("").trim();
            let stamp = field(0).parse::<u64>().map_err(|_| {
                bad(format!("field `{}`: found `{}`, expected a whole number of ns", COLUMNS[0], excerpt(field(0))))
            })?;
            let mut values = [0.0f64; 6];
            for (i, v) in values.iter_mut().enumerate() {
                let (name, raw) = (COLUMNS.get(i + 1).copied().unwrap_or(""), field(i + 1));
                *v = raw.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| {
                    bad(format!("field `{name}`: found `{}`, expected a finite number", excerpt(raw)))
                })?;
            }
            let [gx, gy, gz, ax, ay, az] = values;
            return Ok(Some(ImuSample { stamp: Stamp(stamp), gyro_radps: [gx, gy, gz], accel_mps2: [ax, ay, az] }));
        }
    }
}

impl<R: BufRead> Iterator for ImuCsvReader<R> {
    type Item = Result<ImuSample, RecordError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_sample().transpose()
    }
}

/// Where an error kind was first seen (the shape every `inspect` report gives its errors).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ImuFirstError {
    pub count: u64,
    pub first_line: u64,
    pub first_message: String,
}

/// What an `imu.csv` holds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImuReport {
    /// "imu.csv".
    pub format: String,
    /// `samples`: the rows read.
    pub counts: std::collections::BTreeMap<String, u64>,
    /// A row that stopped the reading (everything before it is in the report).
    pub errors: std::collections::BTreeMap<String, ImuFirstError>,
    pub samples: u64,
    /// Stamps of the first and last sample (s).
    pub first_s: f64,
    pub last_s: f64,
    /// Sample interval (s), to the microsecond.
    pub interval_s: Option<Spread>,
    /// Samples whose stamp is not after the one before.
    pub out_of_order: u64,
    /// Mean and standard deviation of each axis: gyro (rad/s) x y z, then accelerometer (m/s²) x y z.
    pub mean: [f64; 6],
    pub std: [f64; 6],
}

/// Min, median and max of values counted to the microsecond: memory is the number of distinct
/// intervals, not of samples.
fn spread_of(counts: &std::collections::BTreeMap<u64, u64>) -> Option<Spread> {
    let total: u64 = counts.values().sum();
    let (min, max) = (*counts.keys().next()?, *counts.keys().next_back()?);
    let mut seen = 0;
    let median = counts.iter().find(|(_, c)| {
        seen += **c;
        seen > total / 2
    });
    let us = |v: u64| v as f64 * 1e-6;
    Some(Spread { min: us(min), median: us(median.map_or(max, |(k, _)| *k)), max: us(max) })
}

/// Reads an `imu.csv` to its end, or to its first bad row (the report then says which, and holds the
/// rows before it). A missing or wrong header is an error.
pub fn inspect_imu(input: impl BufRead) -> Result<ImuReport, RecordError> {
    let mut reader = ImuCsvReader::new(input)?;
    let (mut n, mut out_of_order) = (0u64, 0u64);
    let (mut first, mut last) = (None::<Stamp>, None::<Stamp>);
    let mut intervals_us = std::collections::BTreeMap::<u64, u64>::new();
    let (mut sum, mut sum_sq) = ([0.0f64; 6], [0.0f64; 6]);
    let mut errors = std::collections::BTreeMap::new();
    loop {
        let sample = match reader.next_sample() {
            Ok(Some(s)) => s,
            Ok(None) => break,
            Err(RecordError::Csv { line, message }) => {
                errors
                    .insert("bad row".to_owned(), ImuFirstError { count: 1, first_line: line, first_message: message });
                break;
            }
            Err(e) => return Err(e),
        };
        if let Some(prev) = last {
            if sample.stamp <= prev {
                out_of_order += 1;
            } else {
                let us = (sample.stamp.as_nanos() - prev.as_nanos()).div_ceil(1000);
                *intervals_us.entry(us).or_default() += 1;
            }
        }
        first.get_or_insert(sample.stamp);
        last = Some(sample.stamp);
        let values = sample.gyro_radps.iter().chain(&sample.accel_mps2);
        for ((s, q), v) in sum.iter_mut().zip(sum_sq.iter_mut()).zip(values) {
            *s += v;
            *q += v * v;
        }
        n += 1;
    }
    let count = n.max(1) as f64;
    let mean = sum.map(|s| s / count);
    let mut std = [0.0; 6];
    for ((d, q), m) in std.iter_mut().zip(sum_sq).zip(mean) {
        *d = (q / count - m * m).max(0.0).sqrt();
    }
    Ok(ImuReport {
        format: "imu.csv".into(),
        counts: [("samples".to_owned(), n)].into_iter().collect(),
        errors,
        samples: n,
        first_s: first.map_or(0.0, Stamp::as_secs_f64),
        last_s: last.map_or(0.0, Stamp::as_secs_f64),
        interval_s: spread_of(&intervals_us),
        out_of_order,
        mean,
        std,
    })
}

impl ImuReport {
    pub fn render(&self, name: &str) -> String {
        let mut s = format!("{name}: IMU samples, {} over {:.3} – {:.3} s\n", self.samples, self.first_s, self.last_s);
        for (kind, e) in &self.errors {
            s += &format!("{kind}: line {}: {}; the report covers the rows before it\n", e.first_line, e.first_message);
        }
        if let Some(i) = self.interval_s {
            s += &format!(
                "interval: min {:.2} ms, median {:.2} ms ({:.1} Hz), max {:.2} ms; {} out of order\n",
                1e3 * i.min,
                1e3 * i.median,
                1.0 / i.median.max(1e-9),
                1e3 * i.max,
                self.out_of_order
            );
        }
        let m = self.mean;
        let d = self.std;
        s += &format!(
            "gyro  mean {:+.5} {:+.5} {:+.5} rad/s, std {:.5} {:.5} {:.5}\n",
            m[0], m[1], m[2], d[0], d[1], d[2]
        );
        s += &format!(
            "accel mean {:+.4} {:+.4} {:+.4} m/s², std {:.4} {:.4} {:.4}\n",
            m[3], m[4], m[5], d[3], d[4], d[5]
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_round_trip_to_the_written_resolution() {
        let s = ImuSample {
            stamp: Stamp(10_000_000),
            gyro_radps: [1.234_567_891_2e-5, -0.5, 0.0],
            accel_mps2: [0.1, -0.2, 9.801_712_345],
        };
        let mut w = ImuCsvWriter::new(Vec::new()).unwrap();
        w.write(&s).unwrap();
        let bytes = w.finish().unwrap();
        let text = String::from_utf8(bytes.clone()).unwrap();
        assert_eq!(
            text.lines().nth(1),
            Some("10000000,0.000012346,-0.500000000,0.000000000,0.1000000,-0.2000000,9.8017123")
        );
        let back: Vec<ImuSample> = ImuCsvReader::new(bytes.as_slice()).unwrap().collect::<Result<_, _>>().unwrap();
        assert_eq!(back.len(), 1);
        assert_eq!(back[0].stamp, s.stamp);
        assert!((back[0].gyro_radps[0] - s.gyro_radps[0]).abs() <= 5e-10);
        assert!((back[0].accel_mps2[2] - s.accel_mps2[2]).abs() <= 5e-8);
    }

    #[test]
    fn a_bad_line_is_named() {
        let text = format!("{IMU_CSV_HEADER}\n1,0,0,0,0,0,9.8\n2,0,0,x,0,0,9.8\n");
        let mut r = ImuCsvReader::new(text.as_bytes()).unwrap();
        assert!(r.next_sample().unwrap().is_some());
        let e = r.next_sample().unwrap_err();
        assert!(e.to_string().contains("line 3") && e.to_string().contains("field `gyro_z_radps`"), "{e}");
        assert!(ImuCsvReader::new(&b"t,gx\n"[..]).is_err());
    }
}
