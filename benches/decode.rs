//! Packet → points, XYZ included: one RS-LiDAR-16 MSOP (single and dual return, every record in
//! range), a real RS-Helios-16P and VLP-16 packet from the fixtures, and scan assembly of one
//! packet. The goal is 100 × the sensor's 750 packets/s on one core: ≤ 13.3 µs a packet.
//! `cargo bench --bench decode`.
//!
//! Measured (criterion medians, one run on a shared 2-core machine, another process busy on the
//! other core): RS-LiDAR-16 single return 4.36 µs (229,000 packets/s: 306 × the sensor's 750),
//! dual 4.71 µs, Helios-16P 4.65 µs, VLP-16 dual 3.23 µs, RS-LiDAR-16 encode + decode + assembly
//! 6.78 µs.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use criterion::{Criterion, criterion_group, criterion_main};
use orchard_nav::lidar::helios16p::Helios16pDecoder;
use orchard_nav::lidar::pcap::Packets;
use orchard_nav::lidar::rs16::{Channel, Msop, Rs16Decoder, RsTime};
use orchard_nav::lidar::scan::{ScanAssembler, ScanLimits};
use orchard_nav::lidar::vlp16::Vlp16Decoder;
use orchard_nav::lidar::{DecoderOptions, ReturnMode};
use orchard_nav::time::Stamp;
use std::hint::black_box;
use std::path::Path;

fn rs16_packet() -> [u8; 1248] {
    let mut m = Msop { time: RsTime::from_unix_ns(1_700_000_000_000_000_000).unwrap(), ..Msop::default() };
    for (i, b) in m.blocks.iter_mut().enumerate() {
        b.azimuth_cdeg = 1000 + 40 * i as u16;
        for (k, ch) in b.records.iter_mut().flatten().enumerate() {
            *ch = Channel { distance_raw: 400 + (k as u16 * 37) % 3000, intensity: k as u8 };
        }
    }
    m.encode().unwrap()
}

fn first_payload(capture: &str) -> Vec<u8> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/lidar").join(capture);
    Packets::open(&path).unwrap().next().unwrap().unwrap().datagram.unwrap().payload
}

fn decode(c: &mut Criterion) {
    let options = DecoderOptions::default();
    let rs = rs16_packet();
    let mut out = Vec::with_capacity(384);
    let single = Rs16Decoder::new(options.clone());
    c.bench_function("rs16 msop single return → 384 points", |b| {
        b.iter(|| {
            out.clear();
            black_box(single.decode(black_box(&rs), &mut out).unwrap());
        })
    });
    let dual = Rs16Decoder::new(DecoderOptions { return_mode: Some(ReturnMode::Dual), ..options.clone() });
    c.bench_function("rs16 msop dual return → 384 points", |b| {
        b.iter(|| {
            out.clear();
            black_box(dual.decode(black_box(&rs), &mut out).unwrap());
        })
    });
    let helios = first_payload("helios16p/helios16p_derived.pcap");
    let hd = Helios16pDecoder::new(DecoderOptions { min_range_m: 0.0, ..options.clone() });
    c.bench_function("helios16p msop (real packet)", |b| {
        b.iter(|| {
            out.clear();
            black_box(hd.decode(black_box(&helios), &mut out).unwrap());
        })
    });
    let vlp = first_payload("vlp16-dual/vlp16_dual_derived.pcap");
    let vd = Vlp16Decoder::new(DecoderOptions { min_range_m: 0.0, ..options });
    c.bench_function("vlp16 dual (real packet)", |b| {
        b.iter(|| {
            out.clear();
            black_box(vd.decode(black_box(&vlp), &mut out).unwrap());
        })
    });
    // the simulator's encode, then decode and assembly, per packet, over a stream of revolutions
    let mut asm = ScanAssembler::new(0, ScanLimits::default());
    let mut m = Msop::parse(&rs).unwrap();
    let mut n = 0u64;
    c.bench_function("rs16 msop encode + decode + scan assembly", |b| {
        b.iter(|| {
            n += 1;
            m.time = RsTime::from_unix_ns(1_700_000_000_000_000_000 + n * 1_332_000).unwrap();
            for (i, blk) in m.blocks.iter_mut().enumerate() {
                blk.azimuth_cdeg = ((n * 480 + 40 * i as u64) % 36_000) as u16;
            }
            let bytes = m.encode().unwrap();
            out.clear();
            let info = single.decode(&bytes, &mut out).unwrap();
            black_box(asm.push(&info, &out, Stamp(n)));
        })
    });
}

criterion_group!(benches, decode);
criterion_main!(benches);
