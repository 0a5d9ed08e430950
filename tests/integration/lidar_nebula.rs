//! Our RS-Helios-16P and VLP-16 decoders against tier4/nebula's decoded reference clouds of the
//! same real captures (`fixtures/lidar/README.md`): same points, in the same order, each within
//! 1 mm, with the same intensity and ring. `cargo test --test integration lidar_nebula:: -- --nocapture` prints
//! the figures.
//!
//! Conventions converted, and why:
//! - Helios angles: nebula read `RobosenseHelios16P.csv` as `(int)(float(deg) × 100)`, which
//!   truncates 8.90° to 8.89° (and the like); the test gives our decoder the angles nebula used,
//!   and checks that they differ from the file's by at most 0.01°.
//! - Range filters: nebula's Helios keeps [0.2, 180] m, its VLP-16 (0.3, 300) m; ours are set so.
//!   nebula's VLP-16 test also keeps azimuths within [0°, 359°] only; the test applies that
//!   window to our points.
//! - VLP-16 azimuths: nebula (at the reference's commit) placed the second return of each
//!   dual-return pair at the next pair's azimuth and stopped interpolating in the last pair;
//!   [`AzimuthRule::Nebula`] reproduces that for the comparison, and the manual's rule (our default)
//!   is measured against the reference too.
//!
//! Both decoders already give REP-103 axes (x forward, y left, z up), as nebula does.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use orchard_nav::lidar::helios16p::Helios16pDecoder;
use orchard_nav::lidar::pcap::Packets;
use orchard_nav::lidar::scan::{ScanAssembler, ScanLimits};
use orchard_nav::lidar::vlp16::{AzimuthRule, Vlp16Decoder};
use orchard_nav::lidar::{DecodeError, DecoderOptions, PacketInfo, PacketPoint, ReturnMode};
use orchard_nav::msg::Scan;
use orchard_nav::time::Stamp;
use std::path::{Path, PathBuf};

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/lidar").join(rel)
}

/// A reference point: x y z, intensity, channel (ring).
#[derive(Debug, Clone, Copy)]
struct RefPoint {
    xyz: [f32; 3],
    intensity: u8,
    ring: u16,
}

/// nebula's PCDs: fields x y z intensity return_type channel azimuth elevation distance time_stamp,
/// sizes 4 4 4 1 1 2 4 4 4 4, ascii or binary.
fn read_pcd(path: &Path) -> Vec<RefPoint> {
    let bytes = std::fs::read(path).unwrap();
    let header_end = |tag: &[u8]| bytes.windows(tag.len()).position(|w| w == tag).map(|p| p + tag.len());
    if let Some(at) = header_end(b"DATA binary\n") {
        bytes[at..]
            .chunks_exact(32)
            .map(|r| RefPoint {
                xyz: [0, 4, 8].map(|o| f32::from_le_bytes(r[o..o + 4].try_into().unwrap())),
                intensity: r[12],
                ring: u16::from_le_bytes([r[14], r[15]]),
            })
            .collect()
    } else {
        let at = header_end(b"DATA ascii\n").unwrap();
        std::str::from_utf8(&bytes[at..])
            .unwrap()
            .lines()
            .filter(|l| !l.trim().is_empty())
            .map(|l| {
                let f: Vec<&str> = l.split_whitespace().collect();
                RefPoint {
                    xyz: [f[0].parse().unwrap(), f[1].parse().unwrap(), f[2].parse().unwrap()],
                    intensity: f[3].parse().unwrap(),
                    ring: f[5].parse().unwrap(),
                }
            })
            .collect()
    }
}

/// Decodes every packet of a capture on `port` and assembles scans split at 0°.
fn scans_of(
    capture: &Path,
    port: u16,
    mut decode: impl FnMut(&[u8], &mut Vec<PacketPoint>) -> Result<PacketInfo, DecodeError>,
) -> Vec<Scan> {
    let mut asm = ScanAssembler::new(0, ScanLimits::default());
    let mut scans = Vec::new();
    let mut points = Vec::new();
    for record in Packets::open(capture).unwrap() {
        let record = record.unwrap();
        let d = record.datagram.unwrap();
        if d.dst.port() != port {
            continue;
        }
        points.clear();
        let info = decode(&d.payload, &mut points).unwrap();
        let stamp = Stamp(record.capture_time.as_nanos() as u64);
        scans.extend(asm.push(&info, &points, stamp));
    }
    scans.extend(asm.flush());
    scans
}

/// (max distance in m, points beyond 1 mm) of the first `reference.len()` points of `ours`; panics on a
/// ring or intensity mismatch.
fn compare(ours: &Scan, reference: &[RefPoint]) -> (f64, usize) {
    let mut worst = 0f64;
    let mut beyond = 0;
    for (i, (o, r)) in ours.points.iter().zip(reference).enumerate() {
        assert_eq!((o.intensity, u16::from(o.ring)), (r.intensity, r.ring), "point {i}");
        let d = o.xyz_m.iter().zip(r.xyz).map(|(a, b)| f64::from(a - b).powi(2)).sum::<f64>().sqrt();
        worst = worst.max(d);
        beyond += usize::from(d > 1e-3);
    }
    (worst, beyond)
}

/// nebula's reading of an angle file: `static_cast<int32_t>(stof(field) * 100)`.
fn nebula_angles(csv: &str) -> [(i32, i32); 16] {
    let mut a = [(0, 0); 16];
    for (slot, line) in a.iter_mut().zip(csv.lines().filter(|l| !l.trim().is_empty())) {
        let mut f = line.trim().split(',').map(|s| s.trim().parse::<f32>().unwrap());
        *slot = ((f.next().unwrap() * 100.0) as i32, (f.next().unwrap_or(0.0) * 100.0) as i32);
    }
    a
}

#[test]
fn helios16p_points_match_nebulas_reference_within_a_millimetre() {
    let reference = read_pcd(&fixture("helios16p/1691031766781547066.pcd"));
    let csv = std::fs::read_to_string(fixture("helios16p/RobosenseHelios16P.csv")).unwrap();
    let angles = nebula_angles(&csv);
    let file = orchard_nav::lidar::helios16p::parse_angle_csv(&csv).unwrap();
    let truncated: Vec<usize> = (0..16).filter(|&i| angles[i] != file[i]).collect();
    for &i in &truncated {
        assert!((angles[i].0 - file[i].0).abs() <= 1 && (angles[i].1 - file[i].1).abs() <= 1);
    }
    let options = DecoderOptions {
        min_range_m: 0.2,
        max_range_m: 180.0,
        return_mode: Some(ReturnMode::Single),
        distance_resolution_m: None,
    };
    let decoder = Helios16pDecoder::new(options).with_angles_cdeg(&angles);
    let scans = scans_of(&fixture("helios16p/helios16p_derived.pcap"), 6699, |b, out| decoder.decode(b, out));
    // the reference is the capture's first (partial) revolution, up to the 0° crossing
    let first = &scans[0];
    assert!(!first.complete);
    assert_eq!(first.points.len(), reference.len());
    let (worst, beyond) = compare(first, &reference);
    println!(
        "Helios-16P: {} points ours, {} nebula; max difference {:.4} mm; {} beyond 1 mm; \
         lasers whose angle nebula truncated: {truncated:?}; {} scans in the capture ({} complete, {:?} points)",
        first.points.len(),
        reference.len(),
        worst * 1e3,
        beyond,
        scans.len(),
        scans.iter().filter(|s| s.complete).count(),
        scans.iter().map(|s| s.points.len()).collect::<Vec<_>>()
    );
    assert!(worst <= 1e-3, "{worst} m");
}

/// nebula's VLP-16 test keeps azimuths in [cloud_min_angle, cloud_max_angle] = [0°, 359°]: a block
/// whose azimuth (by nebula's rule, see [`AzimuthRule::Nebula`]) is past 359°, and a point whose
/// interpolated azimuth is, are dropped. The same window applied to our points.
fn nebula_window(rule: AzimuthRule, info: &PacketInfo, out: &mut Vec<PacketPoint>) {
    let rot = info.block_azimuths_cdeg;
    let block_azimuth = |b: usize| match rule {
        AzimuthRule::Nebula if b > 0 => rot[(b + 1).min(11)], // dual: one block on, read early
        _ => rot[b],
    };
    out.retain(|p| p.azimuth_cdeg <= 35_900 && block_azimuth(usize::from(p.block)) <= 35_900);
}

#[test]
fn vlp16_dual_points_match_nebulas_reference_within_a_millimetre() {
    let reference = read_pcd(&fixture("vlp16-dual/1673400472138016708.pcd"));
    let options =
        DecoderOptions { min_range_m: 0.3, max_range_m: 300.0, return_mode: None, distance_resolution_m: None };
    let capture = fixture("vlp16-dual/vlp16_dual_derived.pcap");
    for rule in [AzimuthRule::Nebula, AzimuthRule::Manual] {
        let decoder = Vlp16Decoder::new(options.clone()).with_azimuth_rule(rule);
        let unfiltered = scans_of(&capture, 2368, |b, out| decoder.decode(b, out));
        let scans = scans_of(&capture, 2368, |b, out| {
            let info = decoder.decode(b, out)?;
            nebula_window(rule, &info, out);
            Ok(info)
        });
        assert_eq!(
            scans.iter().map(|s| (s.complete, s.lost_packets, s.reordered_packets)).collect::<Vec<_>>(),
            [(false, 0, 0), (true, 0, 0), (true, 0, 0), (true, 0, 0), (false, 0, 0)]
        );
        // the reference is the capture's last whole revolution: from the 0° crossing in packet 452
        // to the one in packet 602 (our second-to-last scan; the last holds the 32 points after it)
        let ours = &scans[scans.len() - 2];
        let (worst, beyond) = compare(ours, &reference);
        let window = unfiltered[scans.len() - 2].points.len() - ours.points.len();
        println!(
            "VLP-16 dual, {rule:?} azimuth rule: {} points ours, {} nebula ({window} of ours outside nebula's \
             [0°, 359°] window); max difference {:.4} mm; {beyond} beyond 1 mm",
            ours.points.len(),
            reference.len(),
            worst * 1e3,
        );
        match rule {
            AzimuthRule::Nebula => {
                assert_eq!(ours.points.len(), reference.len());
                assert_eq!(window, 48, "the last packet's blocks 2–7, 359.05°–359.85°");
                assert!(worst <= 1e-3, "{worst} m");
            }
            // the manual's rule moves the points nebula misplaces: second returns and the last pair
            AzimuthRule::Manual => assert!(beyond > 0 && beyond < reference.len() / 5),
        }
    }
}
