//! Scans as PLY files (`inspect --dump`): one vertex per point with `x y z` (float, metres, sensor
//! frame REP-103), `intensity` and `ring` (uchar) and `time` (uint, ns after the scan's first
//! point). Binary little-endian by default (18 bytes a point), ASCII on request; CloudCompare,
//! MeshLab, Open3D and PCL read both.

use std::io::{self, Write};

use crate::msg::Scan;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyFormat {
    BinaryLittleEndian,
    /// Binary little-endian with every property a float (intensity, ring, and time in µs), for
    /// readers that take nothing else (small_gicp's, which the peer scripts use).
    BinaryFloats,
    Ascii,
}

/// Writes `scan` to `w`.
pub fn write_ply<W: Write>(mut w: W, scan: &Scan, format: PlyFormat) -> io::Result<()> {
    let format_line = match format {
        PlyFormat::BinaryLittleEndian | PlyFormat::BinaryFloats => "binary_little_endian",
        PlyFormat::Ascii => "ascii",
    };
    let (small, time) = match format {
        PlyFormat::BinaryFloats => ("float", "float time_us"),
        _ => ("uchar", "uint time"),
    };
    write!(
        w,
        "ply\nformat {format_line} 1.0\ncomment orchard-nav LiDAR scan, sensor frame x forward y left z up (m)\n\
         comment start_stamp_ns {} end_stamp_ns {} complete {}\n\
         element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
         property {small} intensity\nproperty {small} ring\nproperty {time}\nend_header\n",
        scan.start.as_nanos(),
        scan.end.as_nanos(),
        scan.complete,
        scan.points.len()
    )?;
    match format {
        PlyFormat::BinaryLittleEndian => {
            let mut buf = Vec::with_capacity(scan.points.len() * 18);
            for p in &scan.points {
                for c in p.xyz_m {
                    buf.extend_from_slice(&c.to_le_bytes());
                }
                buf.push(p.intensity);
                buf.push(p.ring);
                buf.extend_from_slice(&p.time_offset_ns.to_le_bytes());
            }
            w.write_all(&buf)?;
        }
        PlyFormat::BinaryFloats => {
            let mut buf = Vec::with_capacity(scan.points.len() * 24);
            for p in &scan.points {
                let extra = [f32::from(p.intensity), f32::from(p.ring), p.time_offset_ns as f32 * 1e-3];
                for c in p.xyz_m.iter().chain(&extra) {
                    buf.extend_from_slice(&c.to_le_bytes());
                }
            }
            w.write_all(&buf)?;
        }
        PlyFormat::Ascii => {
            for p in &scan.points {
                let [x, y, z] = p.xyz_m;
                writeln!(w, "{x} {y} {z} {} {} {}", p.intensity, p.ring, p.time_offset_ns)?;
            }
        }
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::ScanPoint;

    fn scan() -> Scan {
        Scan {
            points: vec![
                ScanPoint { xyz_m: [1.5, -2.0, 0.25], intensity: 7, ring: 3, time_offset_ns: 42 },
                ScanPoint { xyz_m: [0.0, 1.0, -1.0], intensity: 255, ring: 15, time_offset_ns: 99_999_999 },
            ],
            ..Scan::default()
        }
    }

    #[test]
    fn ascii_ply_lists_every_point_after_its_header() {
        let mut out = Vec::new();
        write_ply(&mut out, &scan(), PlyFormat::Ascii).unwrap();
        let text = String::from_utf8(out).unwrap();
        let body = text.split("end_header\n").nth(1).unwrap();
        assert!(text.contains("element vertex 2\n"));
        assert_eq!(body, "1.5 -2 0.25 7 3 42\n0 1 -1 255 15 99999999\n");
    }

    #[test]
    fn binary_ply_holds_18_bytes_a_point() {
        let mut out = Vec::new();
        write_ply(&mut out, &scan(), PlyFormat::BinaryLittleEndian).unwrap();
        let at = out.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        let body = &out[at..];
        assert_eq!(body.len(), 36);
        assert_eq!(f32::from_le_bytes(body[0..4].try_into().unwrap()), 1.5);
        assert_eq!((body[12], body[13]), (7, 3));
        assert_eq!(u32::from_le_bytes(body[32..36].try_into().unwrap()), 99_999_999);
    }
}
