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

/// Reads `imu.csv` line by line.
#[derive(Debug)]
pub struct ImuCsvReader<R: BufRead> {
    input: R,
    line: u64,
    text: String,
}

impl<R: BufRead> ImuCsvReader<R> {
    /// Checks the header line.
    pub fn new(mut input: R) -> Result<Self, RecordError> {
        let mut text = String::new();
        input.read_line(&mut text)?;
        if text.trim_end() != IMU_CSV_HEADER {
            return Err(RecordError::Csv { line: 1, message: format!("header is not `{IMU_CSV_HEADER}`") });
        }
        Ok(ImuCsvReader { input, line: 1, text })
    }

    /// The next sample, `None` at the end.
    pub fn next_sample(&mut self) -> Result<Option<ImuSample>, RecordError> {
        self.text.clear();
        if self.input.read_line(&mut self.text)? == 0 {
            return Ok(None);
        }
        self.line += 1;
        let line = self.line;
        let bad = |message: String| RecordError::Csv { line, message };
        let mut fields = self.text.trim_end().split(',');
        let stamp = fields
            .next()
            .and_then(|s| s.parse::<u64>().ok())
            .ok_or_else(|| bad("the stamp is not a whole number of ns".into()))?;
        let mut values = [0.0f64; 6];
        for (i, v) in values.iter_mut().enumerate() {
            *v = fields
                .next()
                .and_then(|s| s.parse::<f64>().ok())
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(format!("field {} is not a finite number", i + 2)))?;
        }
        if fields.next().is_some() {
            return Err(bad("more than 7 fields".into()));
        }
        let [gx, gy, gz, ax, ay, az] = values;
        Ok(Some(ImuSample { stamp: Stamp(stamp), gyro_radps: [gx, gy, gz], accel_mps2: [ax, ay, az] }))
    }
}

impl<R: BufRead> Iterator for ImuCsvReader<R> {
    type Item = Result<ImuSample, RecordError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_sample().transpose()
    }
}

/// What an `imu.csv` holds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImuReport {
    pub samples: u64,
    /// Stamps of the first and last sample (s).
    pub first_s: f64,
    pub last_s: f64,
    /// Sample interval (s).
    pub interval_s: Option<Spread>,
    /// Samples whose stamp is not after the one before.
    pub out_of_order: u64,
    /// Mean and standard deviation of each axis: gyro (rad/s) x y z, then accelerometer (m/s²) x y z.
    pub mean: [f64; 6],
    pub std: [f64; 6],
}

/// Reads a whole `imu.csv`; the first bad row stops it with its line number.
pub fn inspect_imu(input: impl BufRead) -> Result<ImuReport, RecordError> {
    let mut reader = ImuCsvReader::new(input)?;
    let (mut n, mut out_of_order) = (0u64, 0u64);
    let (mut first, mut last) = (None::<Stamp>, None::<Stamp>);
    let mut intervals = Vec::new();
    let (mut sum, mut sum_sq) = ([0.0f64; 6], [0.0f64; 6]);
    while let Some(sample) = reader.next_sample()? {
        if let Some(prev) = last {
            if sample.stamp <= prev {
                out_of_order += 1;
            } else {
                intervals.push((sample.stamp.as_nanos() - prev.as_nanos()) as f64 * 1e-9);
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
        samples: n,
        first_s: first.map_or(0.0, Stamp::as_secs_f64),
        last_s: last.map_or(0.0, Stamp::as_secs_f64),
        interval_s: Spread::of(intervals),
        out_of_order,
        mean,
        std,
    })
}

impl ImuReport {
    pub fn render(&self, name: &str) -> String {
        let mut s = format!("{name}: IMU samples, {} over {:.3} – {:.3} s\n", self.samples, self.first_s, self.last_s);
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
        assert!(e.to_string().contains("line 3") && e.to_string().contains("field 4"), "{e}");
        assert!(ImuCsvReader::new(&b"t,gx\n"[..]).is_err());
    }
}
