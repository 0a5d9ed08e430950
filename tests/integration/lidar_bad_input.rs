//! Input from outside never panics, hangs or grows memory without bound: garbage, truncated
//! packets, wrong lengths, mutated real packets, packets of another model, damaged capture files.
//! Each gets a typed error and a counter.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use orchard_nav::lidar::inspect::Inspector;
use orchard_nav::lidar::pcap::Packets;
use orchard_nav::lidar::pipeline::{Datagram, SourceItem};
use orchard_nav::lidar::scan::{ScanAssembler, ScanLimits};
use orchard_nav::lidar::{
    DecodeError, DecoderOptions, LidarConfig, LidarModel, PacketDecoder, PacketInfo, PacketKind, PacketPoint, detect,
};
use orchard_nav::time::Stamp;
use proptest::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/lidar").join(rel)
}

/// Real payloads: (Helios MSOP, Helios DIFOP, VLP-16 dual).
fn real() -> &'static (Vec<u8>, Vec<u8>, Vec<u8>) {
    static REAL: OnceLock<(Vec<u8>, Vec<u8>, Vec<u8>)> = OnceLock::new();
    REAL.get_or_init(|| {
        let payloads = |f: &str| -> Vec<Vec<u8>> {
            Packets::open(&fixture(f)).unwrap().map(|r| r.unwrap().datagram.unwrap().payload).collect()
        };
        let h = payloads("helios16p/helios16p_derived.pcap");
        let difop = h.iter().find(|p| detect(p) == PacketKind::Helios16pDifop).unwrap().clone();
        let v = payloads("vlp16-dual/vlp16_dual_derived.pcap");
        (h[0].clone(), difop, v[0].clone())
    })
}

fn rs16_msop() -> Vec<u8> {
    let mut m = orchard_nav::lidar::rs16::Msop::default();
    for b in &mut m.blocks {
        for half in &mut b.records {
            half[3].distance_raw = 2000;
        }
    }
    m.encode().unwrap().to_vec()
}

fn decoders() -> Vec<PacketDecoder> {
    [LidarModel::Rs16, LidarModel::Helios16p, LidarModel::Vlp16]
        .map(|m| PacketDecoder::new(m, DecoderOptions::default()))
        .into()
}

/// Decodes with every model; returns the results and checks the bound on points.
fn decode_all(b: &[u8]) -> Vec<Result<usize, DecodeError>> {
    decoders()
        .iter_mut()
        .map(|d| {
            let mut out = Vec::new();
            let r = d.decode(b, &mut out).map(|_| out.len());
            assert!(out.len() <= 384, "a packet has at most 12 × 32 records");
            if r.is_err() {
                assert!(out.is_empty(), "nothing appended on an error");
            }
            r
        })
        .collect()
}

#[test]
fn every_truncation_of_a_real_packet_is_a_wrong_length() {
    let (helios, difop, vlp) = real();
    for packet in [helios, difop, vlp, &rs16_msop()] {
        for cut in 0..packet.len() {
            for r in decode_all(&packet[..cut]) {
                // cut to 1206 bytes, a RoboSense packet has the VLP-16's length, and fails on its content
                let typed = matches!(r, Err(DecodeError::WrongLength { found, .. }) if found == cut)
                    || (cut == 1206 && matches!(r, Err(DecodeError::BadBlockFlag { block: 0, .. })));
                assert!(typed, "cut {cut}: {r:?}");
            }
        }
    }
}

#[test]
fn swapped_models_are_rejected_by_magic_or_length() {
    let (helios, difop, vlp) = real();
    let rs = rs16_msop();
    let opts = DecoderOptions::default();
    let mut out = Vec::new();
    let rs16 = orchard_nav::lidar::rs16::Rs16Decoder::new(opts.clone());
    let he = orchard_nav::lidar::helios16p::Helios16pDecoder::new(opts.clone());
    let vl = orchard_nav::lidar::vlp16::Vlp16Decoder::new(opts);
    assert_eq!(
        rs16.decode(helios, &mut out),
        Err(DecodeError::WrongModel { expected: PacketKind::Rs16Msop, found: PacketKind::Helios16pMsop })
    );
    assert_eq!(
        he.decode(&rs, &mut out),
        Err(DecodeError::WrongModel { expected: PacketKind::Helios16pMsop, found: PacketKind::Rs16Msop })
    );
    assert!(matches!(rs16.decode(vlp, &mut out), Err(DecodeError::WrongLength { found: 1206, expected: 1248, .. })));
    assert!(matches!(he.decode(vlp, &mut out), Err(DecodeError::WrongLength { found: 1206, .. })));
    assert!(matches!(vl.decode(helios, &mut out), Err(DecodeError::WrongLength { found: 1248, expected: 1206, .. })));
    assert_eq!(
        rs16.decode(difop, &mut out),
        Err(DecodeError::WrongModel { expected: PacketKind::Rs16Msop, found: PacketKind::Helios16pDifop })
    );
    assert_eq!(detect(difop), PacketKind::Helios16pDifop);
    let mut rs16_stream = PacketDecoder::new(LidarModel::Rs16, DecoderOptions::default());
    assert_eq!(
        rs16_stream.decode(difop, &mut out),
        Err(DecodeError::WrongModel { expected: PacketKind::Rs16Difop, found: PacketKind::Helios16pDifop })
    );
    let rs_difop = orchard_nav::lidar::rs16::Difop::default().encode().unwrap();
    let mut helios_stream = PacketDecoder::new(LidarModel::Helios16p, DecoderOptions::default());
    assert_eq!(
        helios_stream.decode(&rs_difop, &mut out),
        Err(DecodeError::WrongModel { expected: PacketKind::Helios16pDifop, found: PacketKind::Rs16Difop })
    );
    // decoded as the configured VLP-16 whatever the factory byte (some firmware writes 0x21)
    let mut puck = vlp.clone();
    puck[1205] = 0x21;
    assert_eq!(vl.decode(&puck, &mut out).unwrap().factory_byte, Some(0x21));
    out.clear();
    let mut mode = vlp.clone();
    mode[1204] = 0x00;
    assert_eq!(vl.decode(&mode, &mut out), Err(DecodeError::UnknownReturnMode(0)));
    let mut az = vlp.clone();
    az[2..4].copy_from_slice(&36_000u16.to_le_bytes());
    assert_eq!(vl.decode(&az, &mut out), Err(DecodeError::BadAzimuth { block: 0, azimuth_cdeg: 36_000 }));
    assert!(out.is_empty());
}

#[test]
fn the_inspector_counts_each_error_kind_with_its_first_record() {
    let (helios, _, vlp) = real();
    let mut i = Inspector::new(&LidarConfig::default(), Some(LidarModel::Rs16)).unwrap();
    let rs = rs16_msop();
    let inputs: [&[u8]; 6] = [&rs, helios, &vlp[..], b"garbage", &rs[..1000], helios];
    for (n, p) in inputs.iter().enumerate() {
        let d = Datagram { stamp: Stamp::from_millis(n as u64), src: None, dst_port: 6699, payload: p.to_vec() };
        i.push(&SourceItem::Datagram(d));
    }
    let r = i.report();
    assert_eq!(r.errors["wrong model"].count, 2);
    assert_eq!(r.errors["wrong model"].first_record, 2);
    assert_eq!(r.errors["wrong length"].count, 3);
    assert_eq!(r.errors["wrong length"].first_record, 3);
    assert_eq!(r.points, 24);
    assert!(r.render("x").contains("wrong model"), "{}", r.render("x"));
}

#[test]
fn damaged_capture_files_end_in_an_error_not_a_panic() {
    let bytes = std::fs::read(fixture("helios16p/helios16p_derived.pcap")).unwrap();
    for cut in [0, 3, 4, 23, 24, 30, 40, 1000, 1331, 50_000, bytes.len() - 1] {
        let r = Packets::new(&bytes[..cut]);
        let Ok(packets) = r else { continue };
        let mut n = 0;
        for rec in packets {
            n += 1;
            if rec.is_err() {
                break;
            }
            assert!(n <= 751);
        }
    }
    assert!(Packets::new(&b"not a capture file"[..]).is_err());
    // a record header claiming 4 GB
    let mut huge = bytes[..24].to_vec();
    huge.extend_from_slice(&[0, 0, 0, 0, 0, 0, 0, 0, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF]);
    let results: Vec<_> = Packets::new(&huge[..]).unwrap().collect();
    assert!(results.len() == 1 && results[0].is_err());
}

fn info(times_us: u64, azimuths: [u16; 12]) -> PacketInfo {
    PacketInfo {
        sensor_time_ns: Some(times_us * 1000),
        sensor_clock_period_ns: None,
        block_azimuths_cdeg: azimuths,
        duration_ns: 1_332_000,
        dual_return: false,
        out_of_range: 0,
        duplicate_returns: 0,
        factory_byte: None,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn garbage_of_any_length_is_an_error_or_points_never_a_panic(b in prop::collection::vec(any::<u8>(), 0..1400)) {
        decode_all(&b);
    }

    #[test]
    fn mutated_real_packets_decode_or_fail_typed(
        which in 0usize..4,
        edits in prop::collection::vec((0usize..1248, any::<u8>()), 1..24),
    ) {
        let (helios, difop, vlp) = real();
        let mut p = [helios.clone(), difop.clone(), vlp.clone(), rs16_msop()][which].clone();
        for (at, v) in edits {
            if let Some(x) = p.get_mut(at) {
                *x = v;
            }
        }
        decode_all(&p);
    }

    #[test]
    fn the_scan_assembler_takes_any_sequence_of_packets_within_its_bound(
        packets in prop::collection::vec((any::<u32>(), prop::array::uniform12(0u16..36_000), 0usize..40), 1..300),
    ) {
        let mut asm = ScanAssembler::new(0, ScanLimits { max_packets: 50 });
        for (i, (t, az, n)) in packets.iter().enumerate() {
            let pts: Vec<PacketPoint> = (0..*n).map(|k| PacketPoint { block: (k % 12) as u8, ..PacketPoint::default() }).collect();
            if let Some(scan) = asm.push(&info(u64::from(*t), *az), &pts, Stamp(i as u64)) {
                prop_assert!(scan.packets <= 51);
                prop_assert!(scan.points.len() <= 51 * 40);
            }
        }
        let c = asm.counts();
        prop_assert_eq!(c.packets, packets.len() as u64);
    }
}
