//! The capture reader on the real captures, the same capture as pcapng (both timestamp
//! resolutions), replay pacing on a manual clock, and the inspect report with its PLY dump.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use orchard_nav::lidar::files::inspect_file;
use orchard_nav::lidar::pcap::{Captured, Pace, Pacer, Packets};
use orchard_nav::lidar::ply::{PlyFormat, write_ply};
use orchard_nav::lidar::{LidarConfig, LidarModel};
use orchard_nav::time::{Clock, ManualClock, Stamp};
use pcap_file::DataLink;
use pcap_file::pcapng::PcapNgWriter;
use pcap_file::pcapng::blocks::enhanced_packet::EnhancedPacketBlock;
use pcap_file::pcapng::blocks::interface_description::{InterfaceDescriptionBlock, InterfaceDescriptionOption};
use std::borrow::Cow;
use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::{Path, PathBuf};
use std::time::Duration;

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/lidar").join(rel)
}

fn records(path: &Path) -> Vec<Captured> {
    Packets::open(path).unwrap().map(Result::unwrap).collect()
}

#[test]
fn the_helios_capture_holds_750_msop_and_one_difop_in_time_order() {
    let r = records(&fixture("helios16p/helios16p_derived.pcap"));
    assert_eq!(r.len(), 751);
    let ports: Vec<u16> = r.iter().map(|c| c.datagram.as_ref().unwrap().dst.port()).collect();
    assert_eq!(ports.iter().filter(|&&p| p == 6699).count(), 750);
    assert_eq!(ports.iter().position(|&p| p == 7788), Some(543));
    assert_eq!(r[0].capture_time, Duration::new(1_691_031_766, 681_512_000));
    assert!(r.windows(2).all(|w| w[0].capture_time <= w[1].capture_time));
    assert!(r.iter().all(|c| c.datagram.as_ref().unwrap().payload.len() == 1248));
}

/// An Ethernet/IPv4/UDP frame around `payload`, as the fixtures' own headers are.
fn frame(src: SocketAddrV4, dst: SocketAddrV4, payload: &[u8]) -> Vec<u8> {
    let mut f = vec![0u8; 12];
    f.extend_from_slice(&[0x08, 0x00]);
    let total = (28 + payload.len()) as u16;
    f.extend_from_slice(&[0x45, 0, (total >> 8) as u8, total as u8, 0, 0, 0x40, 0, 64, 17, 0, 0]);
    f.extend_from_slice(&src.ip().octets());
    f.extend_from_slice(&dst.ip().octets());
    f.extend_from_slice(&src.port().to_be_bytes());
    f.extend_from_slice(&dst.port().to_be_bytes());
    f.extend_from_slice(&((8 + payload.len()) as u16).to_be_bytes());
    f.extend_from_slice(&[0, 0]);
    f.extend_from_slice(payload);
    f
}

/// Writes `records` as pcapng; `nanosecond` picks `if_tsresol` 9, else the default (µs).
fn write_pcapng(records: &[Captured], path: &Path, nanosecond: bool) {
    let file = std::fs::File::create(path).unwrap();
    let mut w = PcapNgWriter::new(file).unwrap();
    let options = if nanosecond { vec![InterfaceDescriptionOption::IfTsResol(9)] } else { vec![] };
    w.write_pcapng_block(InterfaceDescriptionBlock { linktype: DataLink::ETHERNET, snaplen: 0, options }).unwrap();
    for c in records {
        let d = c.datagram.as_ref().unwrap();
        let f = frame(d.src, d.dst, &d.payload);
        // pcap-file writes the Duration's nanoseconds as the raw tick count
        let ticks = if nanosecond { c.capture_time.as_nanos() } else { c.capture_time.as_micros() };
        let block = EnhancedPacketBlock {
            interface_id: 0,
            timestamp: Duration::from_nanos(ticks as u64),
            original_len: f.len() as u32,
            data: Cow::Owned(f),
            options: vec![],
        };
        w.write_pcapng_block(block).unwrap();
    }
}

#[test]
fn pcapng_gives_the_same_packets_and_times_as_pcap_at_either_resolution() {
    let pcap = records(&fixture("vlp16-dual/vlp16_dual_derived.pcap"));
    let dir = tempfile::tempdir().unwrap();
    for nanosecond in [false, true] {
        let path = dir.path().join(format!("vlp16_{nanosecond}.pcapng"));
        write_pcapng(&pcap, &path, nanosecond);
        let ng = records(&path);
        assert_eq!(ng.len(), pcap.len());
        for (a, b) in pcap.iter().zip(&ng) {
            assert_eq!(a.datagram, b.datagram);
            assert_eq!(a.capture_time, b.capture_time);
        }
    }
}

#[test]
fn replay_at_original_timing_sleeps_the_capture_span_on_a_manual_clock() {
    let r = records(&fixture("vlp16-dual/vlp16_dual_derived.pcap"));
    let clock = ManualClock::new(Stamp::from_millis(1));
    let mut pacer = Pacer::new(Pace::Original);
    let mut slept = Duration::ZERO;
    let mut stamps = Vec::new();
    for c in &r {
        stamps.push(pacer.pace(c.capture_time, &clock, &mut |d| {
            slept += d;
            clock.advance(d);
        }));
    }
    let span = r.last().unwrap().capture_time - r[0].capture_time;
    assert_eq!(slept, span);
    assert_eq!(clock.now(), Stamp::from_millis(1).saturating_add(span));
    // as fast as possible: no sleep, the same stamps
    let mut fast = Pacer::new(Pace::AsFastAsPossible);
    let fast_clock = ManualClock::new(Stamp::from_millis(1));
    for (c, s) in r.iter().zip(&stamps) {
        assert_eq!(fast.pace(c.capture_time, &fast_clock, &mut |_| panic!("no sleeping")), *s);
    }
}

#[test]
fn inspect_finds_the_model_counts_packets_and_dumps_scans_as_ply() {
    let dir = tempfile::tempdir().unwrap();
    let mut files = Vec::new();
    let report = inspect_file(&fixture("helios16p/helios16p_derived.pcap"), &LidarConfig::default(), None, |scan| {
        let path = dir.path().join(format!("scan_{:03}.ply", files.len()));
        write_ply(std::fs::File::create(&path).unwrap(), scan, PlyFormat::BinaryLittleEndian).unwrap();
        files.push((path, scan.points.len()));
    })
    .unwrap();
    assert_eq!(report.model, Some(LidarModel::Helios16p));
    assert_eq!(report.packets["RS-Helios-16P MSOP"], 750);
    assert_eq!(report.packets["RS-Helios-16P DIFOP"], 1);
    assert_eq!((report.device_info_packets, report.ports[&6699], report.ports[&7788]), (1, 750, 1));
    assert!(report.errors.is_empty(), "{:?}", report.errors);
    assert_eq!(report.scans.len(), 6);
    assert_eq!(report.scan_counts.lost_packets, 0);
    assert_eq!(files.len(), 6);
    for (path, n) in &files {
        let bytes = std::fs::read(path).unwrap();
        let header_end = bytes.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        let header = std::str::from_utf8(&bytes[..header_end]).unwrap();
        assert!(header.contains(&format!("element vertex {n}\n")));
        assert_eq!(bytes.len() - header_end, 18 * n);
    }
    let json = serde_json::to_string(&report).unwrap();
    assert!(json.contains("\"RS-Helios-16P MSOP\":750") && json.contains("\"model\":\"helios16p\""), "{json}");
    let text = report.render("helios16p_derived.pcap");
    assert!(text.contains("RS-Helios-16P") && text.contains("errors: none"), "{text}");
    println!("{text}");
}

#[test]
fn a_simulated_rs16_capture_inspects_as_one_with_its_difop_and_a_whole_turn() {
    use orchard_nav::lidar::rs16::{Channel, Difop, Msop, Rs16ReturnMode, RsTime};
    use pcap_file::pcap::{PcapPacket, PcapWriter};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rs16.pcap");
    let mut w = PcapWriter::new(std::fs::File::create(&path).unwrap()).unwrap();
    let t0 = 1_700_000_000_000_000_000u64;
    let difop = Difop { rpm: 600, return_mode: Rs16ReturnMode::Strongest, ..Difop::default() }.encode().unwrap();
    let mut write = |t_ns: u64, payload: &[u8], port: u16| {
        let (lidar, host) = (Ipv4Addr::new(192, 168, 1, 200), Ipv4Addr::new(192, 168, 1, 102));
        let f = frame(SocketAddrV4::new(lidar, port), SocketAddrV4::new(host, port), payload);
        w.write_packet(&PcapPacket::new(Duration::from_nanos(t_ns), f.len() as u32, &f)).unwrap();
    };
    write(t0, &difop, 7788);
    // 200 packets from 10°, 4.8° each: 0° is crossed in packets 72 and 147
    for n in 0..200u64 {
        let t = t0 + n * 1_332_000;
        let mut m = Msop { time: RsTime::from_unix_ns(t).unwrap(), ..Msop::default() };
        for (i, b) in m.blocks.iter_mut().enumerate() {
            b.azimuth_cdeg = ((1000 + 480 * n + 40 * i as u64) % 36_000) as u16;
            b.records = [[Channel { distance_raw: 1000, intensity: 9 }; 16]; 2];
        }
        write(t + 1_400_000, &m.encode().unwrap(), 6699);
    }
    write(t0 + 300_000_000, b"not a lidar packet", 6699);
    drop(w);
    let report = inspect_file(&path, &LidarConfig::default(), None, |_| {}).unwrap();
    assert_eq!(report.model, Some(LidarModel::Rs16));
    assert_eq!((report.packets["RS-LiDAR-16 MSOP"], report.packets["RS-LiDAR-16 DIFOP"]), (200, 1));
    assert_eq!(report.device_info_packets, 1);
    assert_eq!(report.errors["wrong length"].first_record, 202);
    let whole: Vec<_> = report.scans.iter().filter(|s| s.complete).collect();
    assert_eq!(whole.len(), 1);
    assert_eq!(whole[0].points, 75 * 384);
    assert_eq!(report.scans.len(), 3);
}
