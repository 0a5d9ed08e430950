//! TUM trajectory files, as evo and the TUM RGB-D tools read them: one pose per line,
//! `timestamp tx ty tz qx qy qz qw`, timestamp in seconds, position in metres, orientation a unit
//! quaternion (x, y, z, w). `#` starts a comment.

use crate::text::{BoundedLines, LineError, excerpt};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use std::fmt::Write as _;

/// One pose of a trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TumPose {
    pub t_s: f64,
    pub position_m: Vector3<f64>,
    pub orientation: UnitQuaternion<f64>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}:{line}: {message}")]
pub struct TumError {
    pub file: String,
    pub line: usize,
    pub message: String,
}

/// One line (with its newline) for a pose; timestamps to the microsecond, positions to 0.1 mm.
pub fn line(p: &TumPose) -> String {
    let q = p.orientation.quaternion();
    let mut s = String::with_capacity(96);
    let _ = writeln!(
        s,
        "{:.6} {:.5} {:.5} {:.5} {:.7} {:.7} {:.7} {:.7}",
        p.t_s, p.position_m.x, p.position_m.y, p.position_m.z, q.i, q.j, q.k, q.w
    );
    s
}

/// Parses a TUM text; `file` names it in errors.
pub fn parse(text: &str, file: &str) -> Result<Vec<TumPose>, TumError> {
    read(text.as_bytes(), file)
}

/// Longest TUM line read (a pose is under 120 bytes).
const MAX_LINE_BYTES: usize = 4096;

/// Reads a TUM stream line by line (a line at most 4 KiB); `file` names it in errors.
pub fn read(input: impl std::io::BufRead, file: &str) -> Result<Vec<TumPose>, TumError> {
    let mut poses = Vec::new();
    let mut lines = BoundedLines::new(input, MAX_LINE_BYTES);
    loop {
        let (n, raw) = match lines.next_line() {
            Ok(Some(l)) => l,
            Ok(None) => break,
            Err(e) => {
                let line = match &e {
                    LineError::TooLong { line, .. } | LineError::NotText { line, .. } => *line as usize,
                    LineError::Io(_) => 0,
                };
                let message = match e {
                    LineError::TooLong { max, .. } => format!("longer than {max} bytes"),
                    LineError::NotText { column, .. } => format!("not UTF-8 text (at byte {column})"),
                    LineError::Io(e) => format!("cannot read: {e}"),
                };
                return Err(TumError { file: file.to_owned(), line, message });
            }
        };
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let n = n as usize - 1;
        let err = |message: String| TumError { file: file.to_owned(), line: n + 1, message };
        let v: Vec<f64> = l
            .split_whitespace()
            .map(|f| f.parse::<f64>().ok().filter(|x| x.is_finite()))
            .collect::<Option<Vec<_>>>()
            .ok_or_else(|| err(format!("found `{}`, expected 8 numbers", excerpt(l))))?;
        let [t, x, y, z, qx, qy, qz, qw] = v[..] else {
            return Err(err(format!("found {} fields, expected 8 (timestamp tx ty tz qx qy qz qw)", v.len())));
        };
        let q = Quaternion::new(qw, qx, qy, qz);
        if (q.norm() - 1.0).abs() > 1e-3 {
            return Err(err(format!("quaternion norm {:.4}, expected 1", q.norm())));
        }
        poses.push(TumPose {
            t_s: t,
            position_m: Vector3::new(x, y, z),
            orientation: UnitQuaternion::from_quaternion(q),
        });
    }
    Ok(poses)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_round_trips_through_its_line() {
        let p = TumPose {
            t_s: 1_715_679_000.123_456,
            position_m: Vector3::new(1.25, -3.5, 0.1234),
            orientation: UnitQuaternion::from_euler_angles(0.01, -0.02, 1.2),
        };
        let back = parse(&line(&p), "t").unwrap();
        assert_eq!(back.len(), 1);
        assert!((back[0].t_s - p.t_s).abs() < 1e-6);
        assert!((back[0].position_m - p.position_m).norm() < 1e-4);
        assert!(back[0].orientation.angle_to(&p.orientation) < 1e-6);
    }

    #[test]
    fn bad_lines_name_their_number() {
        let e = parse("# header\n1 2 3\n", "traj.tum").unwrap_err();
        assert_eq!(e.to_string(), "traj.tum:2: found 3 fields, expected 8 (timestamp tx ty tz qx qy qz qw)");
        assert!(parse("1 0 0 0 0 0 0 2\n", "t").is_err());
        assert!(parse("1 0 0 nan 0 0 0 1\n", "t").is_err());
    }
}
