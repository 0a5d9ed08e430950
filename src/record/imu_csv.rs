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

use super::RecordError;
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
