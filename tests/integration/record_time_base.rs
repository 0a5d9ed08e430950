//! One time base for a recording's three streams: a `simulate` recording's GNSS fixes, IMU samples
//! and LiDAR scans, read back through the vehicle's own readers on the time base of its
//! `recording.json`, line up with `truth.tum` to the sensors' own timing — no offset per file.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::io::BufReader;
use std::process::Command;

use orchard_nav::eval::tum;
use orchard_nav::gnss::source::{ByteSource, Chunk, RawSource, feed_chunk};
use orchard_nav::gnss::{GnssConfig, GnssDecoder};
use orchard_nav::lidar::LidarConfig;
use orchard_nav::lidar::pcap::Packets;
use orchard_nav::lidar::pipeline::{DatagramSource, PcapSource, ScanPipeline, SourceItem};
use orchard_nav::record::{ImuCsvReader, RawReader, Recording};
use orchard_nav::time::Stamp;

#[test]
fn gnss_imu_and_scans_of_a_recording_agree_in_time_with_its_truth() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("rec");
    let o = Command::new(env!("CARGO_BIN_EXE_orchard-nav"))
        .args(["simulate", "--duration", "5", "--out"])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let recording = Recording::open(&rec).unwrap();
    let base = recording.time_base();
    assert_eq!(base.unix_ns_at_zero, 1_715_679_000_000_000_000, "the scenario's start_unix_s");

    // the truth's times on the run's axis: 100 Hz from stamp 0
    let truth = tum::parse(&std::fs::read_to_string(rec.join("truth.tum")).unwrap(), "truth").unwrap();
    let truth_ns: Vec<i64> =
        truth.iter().map(|p| ((p.t_s - base.unix_ns_at_zero as f64 * 1e-9) * 1e9).round() as i64).collect();
    assert!(truth_ns[0].abs() < 1000, "the truth starts at stamp 0: {} ns", truth_ns[0]);
    let (t0, t1) = (truth_ns[0], *truth_ns.last().unwrap());

    // IMU: sampled on the truth's instants (the truth is what it measured)
    let imu =
        ImuCsvReader::new(BufReader::new(std::fs::File::open(recording.stream("imu").unwrap()).unwrap())).unwrap();
    let mut samples = 0;
    for s in imu {
        let t = s.unwrap().stamp.as_nanos() as i64;
        assert!(t >= t0 && t <= t1, "an IMU sample at {t} ns outside the truth's span");
        let nearest = truth_ns.iter().map(|&u| (u - t).abs()).min().unwrap();
        assert!(nearest < 1000, "IMU sample {t} ns is {nearest} ns from any truth instant");
        samples += 1;
    }
    assert!(samples >= 490, "{samples} IMU samples in 5 s");

    // GNSS: each fix received 15–60 ms after its epoch (output latency, jitter, 115200 baud)
    let raw = RawReader::new(BufReader::new(std::fs::File::open(recording.stream("gnss").unwrap()).unwrap())).unwrap();
    let mut source = RawSource::new(raw);
    let mut decoder = GnssDecoder::new(&GnssConfig::default());
    let mut fixes = Vec::new();
    loop {
        let c = source.next_chunk().unwrap();
        feed_chunk(&mut decoder, &c, &mut |f| fixes.push(f));
        if matches!(c, Chunk::End(_)) {
            break;
        }
    }
    assert!(fixes.len() >= 49, "{} fixes", fixes.len());
    let day_ns = 86_400_000_000_000u64;
    let base_day_start = base.unix_ns_at_zero - base.unix_ns_at_zero % day_ns;
    for f in &fixes {
        let epoch_utc = base_day_start + u64::from(f.time_of_day_ms.unwrap()) * 1_000_000;
        let epoch = base.stamp_of_unix_ns(epoch_utc).unwrap();
        let latency_ms = f.stamp.saturating_since(epoch).as_secs_f64() * 1e3;
        assert!(
            f.stamp > epoch && (15.0..60.0).contains(&latency_ms),
            "fix at {:?}: {latency_ms} ms after its epoch",
            f.stamp
        );
        assert!(epoch.as_nanos() as i64 <= t1 + 100_000_000);
    }

    // LiDAR: a scan's first point by the sensor's clock (UTC, PPS) is its receive-axis start
    let packets =
        Packets::new(BufReader::new(std::fs::File::open(recording.stream("lidar").unwrap()).unwrap())).unwrap();
    let mut pcap = PcapSource::new(packets, Some(base));
    let mut pipeline = ScanPipeline::new(&LidarConfig::default(), None).unwrap();
    let mut scans = Vec::new();
    loop {
        match pcap.next_item().unwrap() {
            SourceItem::Datagram(d) => scans.extend(pipeline.push(&d)),
            SourceItem::End => break,
            _ => {}
        }
    }
    let complete: Vec<_> = scans.iter().filter(|s| s.complete).collect();
    assert!(complete.len() >= 45, "{} scans", complete.len());
    for s in complete {
        let sensor = base.stamp_of_unix_ns(s.sensor_start_ns.unwrap()).unwrap();
        let d_us = (s.start.as_nanos() as i64 - sensor.as_nanos() as i64).abs() as f64 / 1e3;
        assert!(d_us < 1.0, "scan start {:?} vs sensor clock {:?}: {d_us} µs", s.start, sensor);
        let span_ms = s.end.saturating_since(s.start).as_secs_f64() * 1e3;
        assert!((99.0..=100.1).contains(&span_ms), "a revolution of {span_ms} ms");
        assert!(s.end <= Stamp(u64::try_from(t1).unwrap() + 1_000_000));
    }
}
