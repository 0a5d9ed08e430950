//! RS-LiDAR-16 against its spec (`docs/specs/rslidar16.md`) and its own encoder: we have no
//! real RS-LiDAR-16 capture, so the decoder is checked on packets built byte by byte from the spec,
//! recomputed independently here in f64, and by encode → decode round trips over random packets.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use orchard_nav::lidar::rs16::{
    Channel, Difop, EncodeError, Msop, MsopBlock, NOMINAL_ELEVATION_DEG, PACKET_LEN, Rs16Decoder, Rs16ReturnMode,
    RsTime,
};
use orchard_nav::lidar::scan::{ScanAssembler, ScanLimits};
use orchard_nav::lidar::{
    DecodeError, Decoded, DecoderOptions, LidarModel, PacketDecoder, PacketKind, PacketPoint, ReturnMode, detect,
};
use orchard_nav::time::Stamp;
use proptest::prelude::*;

/// Lens offset Rx (spec §4.3).
const RX_M: f64 = 0.03825;

fn options() -> DecoderOptions {
    DecoderOptions { min_range_m: 0.4, max_range_m: 200.0, return_mode: None, distance_resolution_m: None }
}

/// An MSOP built byte by byte from the spec's table (not through the encoder).
fn handmade_msop(azimuths: [u16; 12], raw: impl Fn(usize, usize) -> u16) -> Vec<u8> {
    let mut b = vec![0u8; PACKET_LEN];
    b[..8].copy_from_slice(&[0x55, 0xAA, 0x05, 0x0A, 0x5A, 0xA5, 0x50, 0xA0]);
    // 2024-05-17 08:09:10.123456 UTC
    b[20..30].copy_from_slice(&[24, 5, 17, 8, 9, 10, 0x00, 0x7B, 0x01, 0xC8]);
    for (blk, az) in azimuths.iter().enumerate() {
        let at = 42 + 100 * blk;
        b[at] = 0xFF;
        b[at + 1] = 0xEE;
        b[at + 2..at + 4].copy_from_slice(&az.to_be_bytes());
        for k in 0..32 {
            let r = raw(blk, k);
            b[at + 4 + 3 * k..at + 6 + 3 * k].copy_from_slice(&r.to_be_bytes());
            b[at + 6 + 3 * k] = (blk * 32 + k) as u8;
        }
    }
    b[1246] = 0x00;
    b[1247] = 0xFF;
    b
}

/// The spec's point for record k of block blk, in f64.
fn spec_point(azimuth_cdeg: f64, range_m: f64, elevation_deg: f64) -> [f64; 3] {
    let (a, w) = ((azimuth_cdeg * 0.01).to_radians(), elevation_deg.to_radians());
    [range_m * w.cos() * a.cos() + RX_M * a.cos(), -range_m * w.cos() * a.sin() - RX_M * a.sin(), range_m * w.sin()]
}

fn close(p: &PacketPoint, e: [f64; 3], tol_m: f64) -> bool {
    p.xyz_m.iter().zip(e).all(|(a, b)| (f64::from(*a) - b).abs() <= tol_m)
}

#[test]
fn a_single_return_packet_decodes_as_the_spec_says() {
    // blocks 0.40° apart from 359.00° (wrapping after block 2), a 1.5° jump before the last block
    let mut az = [0u16; 12];
    for (i, a) in az.iter_mut().enumerate() {
        *a = ((35_900 + 40 * i as u32) % 36_000) as u16;
    }
    az[11] = az[10] + 150;
    let b = handmade_msop(az, |blk, k| 1000 + (blk * 32 + k) as u16);
    let d = Rs16Decoder::new(options());
    let mut pts = Vec::new();
    let info = d.decode(&b, &mut pts).unwrap();
    assert_eq!(pts.len(), 384);
    assert_eq!(info.sensor_time_ns, Some(1_715_933_350_123_456_000));
    assert_eq!(info.duration_ns, 12 * 111_000);
    for p in &pts {
        let (blk, k) = (p.block as usize, (p.laser as usize) + 16 * usize::from(p.time_offset_ns % 111_000 >= 55_500));
        let raw = 1000 + (blk * 32 + k) as u16;
        // the step to the next block; the last block, and the one before the 1.5° jump, take the nominal 0.40°
        let step = if blk >= 10 { 40.0 } else { f64::from((az[blk + 1] as i32 - az[blk] as i32).rem_euclid(36_000)) };
        let t_us = if k < 16 { 2.8 * k as f64 } else { 55.5 + 2.8 * (k - 16) as f64 };
        let azimuth = f64::from(az[blk]) + (step * t_us / 111.0).floor();
        let e = spec_point(azimuth, f64::from(raw) * 0.005, NOMINAL_ELEVATION_DEG[k % 16]);
        assert!(close(p, e, 1e-4), "block {blk} record {k}: {:?} vs {e:?}", p.xyz_m);
        assert_eq!(p.intensity, (blk * 32 + k) as u8);
        assert_eq!(p.time_offset_ns, (111_000 * blk as u32) + (t_us * 1000.0).round() as u32);
        assert_eq!(p.azimuth_cdeg, (azimuth as u32 % 36_000) as u16);
    }
    // rings: laser 0 (−15°) is the lowest, laser 8 (+15°) the highest, laser 15 (+1°) ring 8
    let ring_of = |laser| pts.iter().find(|p| p.laser == laser).unwrap().ring;
    assert_eq!((ring_of(0), ring_of(7), ring_of(15), ring_of(8)), (0, 7, 8, 15));
    // block 2 is at 359.80° and steps 0.40°: its record 16 (laser 0, −15°, half a block later)
    // sits at 0.00°, straight ahead and down
    let ahead = pts.iter().find(|p| p.block == 2 && p.laser == 0 && p.time_offset_ns >= 2 * 111_000 + 55_500).unwrap();
    assert_eq!(ahead.azimuth_cdeg, 0);
    assert!(ahead.xyz_m[0] > 0.0 && ahead.xyz_m[1].abs() < 1e-4 && ahead.xyz_m[2] < 0.0);
}

#[test]
fn a_dual_return_packet_pairs_the_halves_and_drops_a_repeated_second_return() {
    let mut az = [0u16; 12];
    for (i, a) in az.iter_mut().enumerate() {
        *a = 9000 + 20 * i as u16;
    }
    // second return equals the first on even lasers, 2 m farther on odd lasers
    let b =
        handmade_msop(az, |_, k| if k < 16 || k % 2 == 0 { 2000 + (k % 16) as u16 } else { 2400 + (k % 16) as u16 });
    let d = Rs16Decoder::new(DecoderOptions { return_mode: Some(ReturnMode::Dual), ..options() });
    let mut pts = Vec::new();
    let info = d.decode(&b, &mut pts).unwrap();
    assert_eq!(info.duplicate_returns, 12 * 8);
    assert_eq!(pts.len(), 12 * 24);
    assert_eq!(info.duration_ns, 12 * 55_500);
    for p in pts.iter().filter(|p| p.return_index == 1) {
        let first = pts.iter().find(|q| q.block == p.block && q.laser == p.laser && q.return_index == 0).unwrap();
        assert_eq!(p.time_offset_ns, first.time_offset_ns, "both returns of one firing");
        assert_eq!(p.azimuth_cdeg, first.azimuth_cdeg);
        assert!((p.range_m - first.range_m - 2.0).abs() < 1e-3);
    }
    // at 90° (pointing right): y ≈ −(r cos ω + Rx)
    let p = &pts[0];
    assert_eq!(p.azimuth_cdeg, 9000);
    let e = spec_point(9000.0, 10.0, -15.0);
    assert!(close(p, e, 1e-4) && p.xyz_m[1] < -9.0, "{:?}", p.xyz_m);
}

#[test]
fn the_range_filter_and_resolution_apply() {
    let az = [100, 140, 180, 220, 260, 300, 340, 380, 420, 460, 500, 540];
    // raw 0 (no return), 60 (0.30 m at 0.5 cm: too near), 200 (1 m), 50000 (250 m: too far)
    let b = handmade_msop(az, |_, k| [0, 60, 200, 50_000][k % 4]);
    let mut pts = Vec::new();
    let info = Rs16Decoder::new(options()).decode(&b, &mut pts).unwrap();
    assert_eq!((pts.len(), info.out_of_range), (96, 288));
    assert!(pts.iter().all(|p| (p.range_m - 1.0).abs() < 1e-6));
    pts.clear();
    let info = Rs16Decoder::new(DecoderOptions { distance_resolution_m: Some(0.01), ..options() })
        .decode(&b, &mut pts)
        .unwrap();
    assert_eq!((pts.len(), info.out_of_range), (192, 192), "0.6 m and 2 m now in range");
}

fn difop(angles: Option<[i32; 16]>) -> Difop {
    Difop {
        rpm: 1200,
        lidar_ip: [192, 168, 1, 200],
        host_ip: [192, 168, 1, 102],
        mac: [0x40, 0x2c, 0x76, 0x08, 0x4a, 0xcc],
        ports: [6699, 6699, 7788, 7788],
        fov_start_cdeg: 0,
        fov_end_cdeg: 36_000,
        top_firmware: [0x00, 0x06, 0x00, 0x03, 0x10],
        bottom_firmware: [0x00, 0x08, 0x02, 0x09, 0x00],
        serial: [1, 2, 3, 4, 5, 6],
        return_mode: Rs16ReturnMode::Dual,
        time: RsTime { year: 2024, month: 5, day: 17, hour: 8, minute: 9, second: 10, millisecond: 0, microsecond: 0 },
        vertical_angles: angles,
    }
}

/// The calibrated table of the spec's example unit (ROS `angle.csv`), 0.0001°.
const EXAMPLE_ANGLES: [i32; 16] = [
    -149_994, -129_766, -109_894, -89_750, -69_734, -49_900, -29_946, -9_918, 149_860, 129_630, 109_756, 89_960,
    69_945, 50_113, 29_803, 10_133,
];

#[test]
fn a_difop_sets_angles_once_and_the_speed_mode_and_resolution() {
    let bytes = difop(Some(EXAMPLE_ANGLES)).encode().unwrap();
    assert_eq!(detect(&bytes), PacketKind::Rs16Difop);
    // the table at 1165: 24-bit magnitudes, laser 0 = 14.9994° = 0x0249EA
    assert_eq!(&bytes[1165..1168], &[0x02, 0x49, 0xEA]);
    assert_eq!(&bytes[8..10], &[0x04, 0xB0]);
    assert_eq!(&bytes[1246..], &[0x0F, 0xF0]);
    let mut d = PacketDecoder::new(LidarModel::Rs16, options());
    assert_eq!(d.decode(&bytes, &mut Vec::new()), Ok(Decoded::DeviceInfo));
    let PacketDecoder::Rs16(rs) = &d else { unreachable!() };
    assert!(rs.calibrated());
    assert_eq!((rs.return_mode(), rs.distance_resolution_m()), (ReturnMode::Dual, 0.005));

    // a second DIFOP with another table does not move the angles
    let mut other = EXAMPLE_ANGLES;
    other[0] = -100_000;
    d.decode(&difop(Some(other)).encode().unwrap(), &mut Vec::new()).unwrap();
    let az = [1000; 12];
    let msop = handmade_msop(az, |_, _| 2000);
    let mut pts = Vec::new();
    d.decode(&msop, &mut pts).unwrap();
    let p = pts.iter().find(|p| p.laser == 0).unwrap();
    let e = spec_point(1000.0, 10.0, -14.9994);
    assert!(close(p, e, 1e-4), "{:?} vs {e:?}", p.xyz_m);
    // 1200 rpm, dual: the nominal step for the last block is 0.40°
    let last = pts.iter().filter(|p| p.block == 11).map(|p| p.azimuth_cdeg).max().unwrap();
    assert_eq!(last, 1000 + 30, "0.40° × 42 µs / 55.5 µs");
}

#[test]
fn without_a_flashed_table_the_nominal_angles_stay() {
    let mut d = Rs16Decoder::new(options());
    let parsed = Difop::parse(&difop(None).encode().unwrap()).unwrap();
    assert_eq!(parsed.vertical_angles, None);
    d.apply_difop(&parsed);
    assert!(!d.calibrated());
    let mut fw = difop(None);
    fw.top_firmware = [0x00, 0x55, 0xAA, 0x5A, 0x00];
    d.apply_difop(&fw);
    assert_eq!(d.distance_resolution_m(), 0.01, "the firmware heuristic's 1 cm case");
}

#[test]
fn encoders_refuse_what_no_packet_can_carry() {
    let mut m = Msop::default();
    m.blocks[3].azimuth_cdeg = 36_000;
    assert_eq!(m.encode(), Err(EncodeError::Azimuth { block: 3, azimuth_cdeg: 36_000 }));
    let m = Msop { temperature_sixteenths: -5000, ..Msop::default() };
    assert_eq!(m.encode(), Err(EncodeError::Temperature(-5000)));
    let mut a = EXAMPLE_ANGLES;
    a[2] = 5;
    assert!(matches!(difop(Some(a)).encode(), Err(EncodeError::VerticalAngle { laser: 2, .. })));
    assert_eq!(difop(Some([0; 16])).encode(), Err(EncodeError::UnflashedTable));
}

#[test]
fn decoders_reject_other_models_by_magic_and_length() {
    let msop = Msop::default().encode().unwrap();
    let mut helios = msop;
    helios[..4].copy_from_slice(&[0x55, 0xAA, 0x05, 0x5A]);
    let rs = Rs16Decoder::new(options());
    let mut pts = Vec::new();
    assert_eq!(
        rs.decode(&helios, &mut pts),
        Err(DecodeError::WrongModel { expected: PacketKind::Rs16Msop, found: PacketKind::Helios16pMsop })
    );
    let he = orchard_nav::lidar::helios16p::Helios16pDecoder::new(options());
    assert_eq!(
        he.decode(&msop, &mut pts),
        Err(DecodeError::WrongModel { expected: PacketKind::Helios16pMsop, found: PacketKind::Rs16Msop })
    );
    let vlp = orchard_nav::lidar::vlp16::Vlp16Decoder::new(options());
    assert!(matches!(vlp.decode(&msop, &mut pts), Err(DecodeError::WrongLength { found: 1248, expected: 1206, .. })));
    assert!(matches!(rs.decode(&msop[..1206], &mut pts), Err(DecodeError::WrongLength { found: 1206, .. })));
    let mut bad_block = msop;
    bad_block[42 + 500] = 0xDD;
    assert_eq!(rs.decode(&bad_block, &mut pts), Err(DecodeError::BadBlockFlag { block: 5, flag: 0xDDEE }));
    assert!(pts.is_empty(), "nothing appended on an error");
}

/// A simulated RS-LiDAR-16 at 600 rpm: packet `n` of a stream starting at azimuth `start_cdeg`.
fn sim_packet(n: u64, start_cdeg: u64, range_m: f32) -> (Vec<u8>, Stamp) {
    let t0_ns = 1_700_000_000_000_000_000 + n * 1_332_000;
    let mut m = Msop { time: RsTime::from_unix_ns(t0_ns).unwrap(), ..Msop::default() };
    for (i, b) in m.blocks.iter_mut().enumerate() {
        // 0.40° per block, 4.80° per packet (4.795 at exactly 600 rpm; the sensor reports 0.01°)
        b.azimuth_cdeg = ((start_cdeg + 480 * n + 40 * i as u64) % 36_000) as u16;
        for half in &mut b.records {
            *half = [Channel::from_range_m(range_m, 50, 0.005); 16];
        }
    }
    (m.encode().unwrap().to_vec(), Stamp(n * 1_332_000 + 2_000_000))
}

#[test]
fn simulated_revolutions_assemble_into_scans_with_lost_and_reordered_packets_counted() {
    let mut d = PacketDecoder::new(LidarModel::Rs16, options());
    let mut asm = ScanAssembler::new(0, ScanLimits::default());
    let mut pts = Vec::new();
    let mut scans = Vec::new();
    let mut order: Vec<u64> = (0..240).collect();
    order.retain(|&n| n != 100); // lost
    order.swap(150, 151); // reordered
    for n in order {
        let (bytes, stamp) = sim_packet(n, 18_000, 12.0);
        pts.clear();
        if let Decoded::Points(info) = d.decode(&bytes, &mut pts).unwrap() {
            scans.extend(asm.push(&info, &pts, stamp));
        }
    }
    // 75 packets a turn from 180°: crossings in packets 37, 112, 187
    assert_eq!(scans.len(), 3);
    assert!(!scans[0].complete && scans[1].complete && scans[2].complete);
    assert_eq!(scans[1].points.len(), 74 * 384, "one packet lost");
    assert_eq!((scans[1].lost_packets, scans[1].reordered_packets), (1, 0));
    assert_eq!((scans[2].points.len(), scans[2].lost_packets, scans[2].reordered_packets), (75 * 384, 0, 1));
    let span = scans[2].points.iter().map(|p| p.time_offset_ns).max().unwrap();
    assert!((99_800_000..99_900_000).contains(&span), "{span} ns ≈ 75 × 1.332 ms − 1 sequence");
    assert_eq!(scans[2].end.0 - scans[2].start.0, u64::from(span));
    let counts = asm.counts();
    assert_eq!((counts.lost_packets, counts.reordered_packets), (1, 1));
}

fn arb_time() -> impl Strategy<Value = RsTime> {
    (2000u16..=2255, 1u8..=12, 1u8..=28, 0u8..24, 0u8..60, 0u8..60, 0u16..1000, 0u16..1000).prop_map(
        |(year, month, day, hour, minute, second, millisecond, microsecond)| RsTime {
            year,
            month,
            day,
            hour,
            minute,
            second,
            millisecond,
            microsecond,
        },
    )
}

fn arb_block() -> impl Strategy<Value = MsopBlock> {
    (0u16..36_000, prop::collection::vec((any::<u16>(), any::<u8>()), 32)).prop_map(|(azimuth_cdeg, recs)| {
        let mut b = MsopBlock { azimuth_cdeg, ..MsopBlock::default() };
        for (ch, (d, i)) in b.records.iter_mut().flatten().zip(recs) {
            *ch = Channel { distance_raw: d, intensity: i };
        }
        b
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn msop_encode_then_parse_gives_the_packet_back(
        time in arb_time(),
        model_flag in any::<u8>(),
        temperature in -4095i16..=4095,
        blocks in prop::collection::vec(arb_block(), 12),
    ) {
        let mut m = Msop { time, model_flag, temperature_sixteenths: temperature, ..Msop::default() };
        m.blocks.copy_from_slice(&blocks);
        let bytes = m.encode().unwrap();
        prop_assert_eq!(Msop::parse(&bytes).unwrap(), m);
        prop_assert_eq!(detect(&bytes), PacketKind::Rs16Msop);
        // and the decoder sees the same ranges, intensities and time
        let mut pts = Vec::new();
        let info = Rs16Decoder::new(DecoderOptions { min_range_m: 0.0, max_range_m: 1000.0, ..options() })
            .decode(&bytes, &mut pts).unwrap();
        prop_assert_eq!(info.sensor_time_ns, time.to_unix_ns());
        let nonzero = m.blocks.iter().flat_map(|b| b.records.iter().flatten()).filter(|c| c.distance_raw != 0).count();
        prop_assert_eq!(pts.len(), nonzero);
        for p in &pts {
            let half = usize::from(p.time_offset_ns % 111_000 >= 55_500);
            let ch = m.blocks[usize::from(p.block)].records[half][usize::from(p.laser)];
            prop_assert_eq!(p.intensity, ch.intensity);
            prop_assert!((p.range_m - f32::from(ch.distance_raw) * 0.005).abs() <= 1e-3);
        }
    }

    #[test]
    fn difop_encode_then_parse_gives_the_packet_back(
        rpm in any::<u16>(),
        lidar_ip in any::<[u8; 4]>(),
        host_ip in any::<[u8; 4]>(),
        mac in any::<[u8; 6]>(),
        ports in any::<[u16; 4]>(),
        fov in (any::<u16>(), any::<u16>()),
        top_firmware in any::<[u8; 5]>(),
        bottom_firmware in any::<[u8; 5]>(),
        serial in any::<[u8; 6]>(),
        mode in prop_oneof![Just(Rs16ReturnMode::Dual), Just(Rs16ReturnMode::Strongest), Just(Rs16ReturnMode::Last),
                            (3u8..=255).prop_map(Rs16ReturnMode::Other)],
        time in arb_time(),
        magnitudes in prop::array::uniform16(1u32..(1 << 24)),
        flashed in any::<bool>(),
    ) {
        let mut angles = [0i32; 16];
        for (i, (a, m)) in angles.iter_mut().zip(magnitudes).enumerate() {
            *a = if i < 8 { -(m as i32) } else { m as i32 };
        }
        angles[0] = angles[0].min(-65_536); // a flashed table does not start with a 00 byte
        let d = Difop {
            rpm, lidar_ip, host_ip, mac, ports, fov_start_cdeg: fov.0, fov_end_cdeg: fov.1, top_firmware,
            bottom_firmware, serial, return_mode: mode, time, vertical_angles: flashed.then_some(angles),
        };
        match d.encode() {
            Ok(bytes) => prop_assert_eq!(Difop::parse(&bytes).unwrap(), d),
            Err(e) => prop_assert!(flashed && matches!(e, EncodeError::UnflashedTable), "{e}"),
        }
    }

    #[test]
    fn calendar_time_round_trips_through_unix_nanoseconds(t in arb_time()) {
        let ns = t.to_unix_ns().unwrap();
        prop_assert_eq!(RsTime::from_unix_ns(ns), Some(t));
    }
}
