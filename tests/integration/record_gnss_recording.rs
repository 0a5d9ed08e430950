//! Raw-bytes recordings of the receiver twin: byte-identical for a seed, read back by `inspect` at
//! their receive stamps, and the committed simulated recordings in `fixtures/gnss/sim/` (which
//! `tools/gnss_sim_check.py` checks with pynmea2) are what the twin makes today.
//!
//! To rewrite the fixtures after a deliberate change of the twin:
//! `ORCHARD_UPDATE_FIXTURES=1 cargo test --test integration record_gnss_recording::`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use orchard_nav::gnss::GnssConfig;
use orchard_nav::gnss::inspect::{inspect_gnss, inspect_gnss_recording};
use orchard_nav::record::{RawHeader, RawReader, RawWriter};
use orchard_nav::sim::gnss::{EpochOutput, ReceiverTwin};
use orchard_nav::sim::scenario::{GnssFormat, GnssSimSpec, Scenario};
use orchard_nav::sim::world::{Sky, World};
use orchard_nav::time::Stamp;
use std::path::PathBuf;

use crate::gnss_sim_twin::{drive, netted};

const SEED: u64 = 2024;

/// 50 s along lane 2 at 1 m/s from x = 24 m: 6 s of open sky, 30 s under the net, 14 s out.
fn recording(format: GnssFormat, seed: u64) -> (Vec<u8>, Vec<EpochOutput>) {
    let scenario = netted();
    let world = World::build(&scenario).unwrap();
    let pose = drive(&world, 2, 24.0, 1.0);
    let spec = GnssSimSpec { format, ..GnssSimSpec::default() };
    let mut twin = ReceiverTwin::new(&spec, scenario.vehicle.antenna_position_m, seed, scenario.start_unix_s).unwrap();
    let header = RawHeader {
        device: "gnss".into(),
        start_unix_s: Some(scenario.start_unix_s),
        baud: Some(115_200),
        source: Some(format!("orchard-nav receiver twin ({format:?}, seed {seed})")),
    };
    let mut writer = RawWriter::new(Vec::new(), &header).unwrap();
    let mut epochs = Vec::new();
    twin.run_until(&world, Stamp::from_secs_f64(50.0), &pose, &mut |e| {
        writer.write(e.stamp, &e.bytes).unwrap();
        epochs.push(e.clone());
    })
    .unwrap();
    (writer.finish().unwrap(), epochs)
}

/// What the twin knows of each epoch, for the independent check (receive times are in the
/// recordings: they depend on the format's length).
fn truth_csv(epochs: &[EpochOutput]) -> String {
    let mut s = String::from(
        "epoch_s,sky,solution,wrong_fix,true_lat_deg,true_lon_deg,true_height_m,error_east_m,error_north_m,\
         error_up_m,sigma_east_m,sigma_north_m,sigma_up_m,true_heading_deg,reported_heading_deg\n",
    );
    for e in epochs {
        let sky = match e.sky {
            Sky::Open => "open",
            Sky::NearCanopy => "near_canopy",
            Sky::UnderNet => "under_net",
        };
        s.push_str(&format!(
            "{:.3},{sky},{:?},{},{:.10},{:.10},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.3},{:.3}\n",
            e.epoch.as_secs_f64(),
            e.solution,
            u8::from(e.wrong_fix),
            e.true_position.lat_deg,
            e.true_position.lon_deg,
            e.true_height_m,
            e.error_m[0],
            e.error_m[1],
            e.error_up_m,
            e.reported_sigma_m[0],
            e.reported_sigma_m[1],
            e.reported_sigma_m[2],
            e.true_heading_deg,
            e.reported_heading_deg,
        ));
    }
    s
}

#[test]
fn the_same_seed_gives_byte_identical_recordings_in_every_format() {
    for format in [GnssFormat::Nmea, GnssFormat::Novatel, GnssFormat::Fpd] {
        let (a, _) = recording(format, 5);
        let (b, _) = recording(format, 5);
        let (c, _) = recording(format, 6);
        assert_eq!(a, b, "{format:?}");
        assert_ne!(a, c, "{format:?}");
    }
}

#[test]
fn inspect_reads_a_twin_recording_at_its_receive_stamps_and_gives_the_latency() {
    let (bytes, epochs) = recording(GnssFormat::Nmea, 3);
    let mut stamps = Vec::new();
    // the CLI's entry point recognises the recording by its magic line
    let report = inspect_gnss(bytes.as_slice(), &GnssConfig::default(), |f| stamps.push(f.stamp)).unwrap();
    let rec = report.recording.as_ref().unwrap();
    assert_eq!((rec.device.as_str(), rec.records, rec.error.as_deref()), ("gnss", 501, None));
    assert_eq!(report.fixes, 501);
    assert!(report.errors.is_empty() && report.noise_bytes == 0);
    assert_eq!(stamps, epochs.iter().map(|e| e.stamp).collect::<Vec<_>>());
    // 15–20 ms output latency + 25 ms for ~290 bytes at 115200 baud
    let latency = rec.latency_ms.unwrap();
    assert!(
        latency.min >= 15.0 + 250.0 * 10.0 / 115.2 - 1.0 && latency.max <= 20.0 + 300.0 * 10.0 / 115.2 + 1.0,
        "{latency:?}"
    );
    // the timeline: fixed, then what the net gives, then fixed again, with receive times
    let first = &report.timeline[0];
    assert_eq!(first.quality, orchard_nav::msg::FixQuality::RtkFixed);
    assert_eq!(first.first_receive_s, Some(epochs[0].stamp.as_secs_f64()));
    assert_eq!(report.timeline.last().unwrap().quality, orchard_nav::msg::FixQuality::RtkFixed);
    assert!(report.timeline.len() >= 4, "{:?}", report.timeline);
    let text = report.render("gnss.raw");
    assert!(text.contains("raw-bytes recording of \"gnss\" (NMEA), 501 records") && text.contains("latency"), "{text}");
    assert!(text.contains("received 0.0"), "{text}");
}

#[test]
fn a_recording_cut_short_inspects_up_to_its_last_whole_record_and_says_where() {
    let (bytes, _) = recording(GnssFormat::Fpd, 3);
    let cut = &bytes[..bytes.len() - 40];
    let report = inspect_gnss_recording(cut, &GnssConfig::default(), |_| {});
    let rec = report.recording.unwrap();
    assert_eq!(rec.records, 500);
    assert!(rec.error.as_deref().unwrap().contains("record 500"), "{:?}", rec.error);
    assert_eq!(report.fixes, 500);
    // a header that is not one is said, not decoded as sentences
    let report = inspect_gnss_recording(&b"ORCHARD-RAW 9\n{}\n"[..], &GnssConfig::default(), |_| {});
    assert!(report.recording.unwrap().error.unwrap().contains("version 9"));
    assert_eq!(report.fixes, 0);
}

#[test]
fn a_recording_streams_from_a_file_record_by_record() {
    let (bytes, epochs) = recording(GnssFormat::Novatel, 4);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("gnss.raw");
    std::fs::write(&path, &bytes).unwrap();
    let reader = RawReader::new(std::io::BufReader::new(std::fs::File::open(&path).unwrap())).unwrap();
    assert_eq!(reader.header().start_unix_s, Some(Scenario::default().start_unix_s));
    let records: Vec<_> = reader.collect::<Result<_, _>>().unwrap();
    assert_eq!(records.len(), epochs.len());
    assert!(records.iter().zip(&epochs).all(|(r, e)| r.stamp == e.stamp && r.bytes == e.bytes));
    let report = inspect_gnss_recording(std::fs::File::open(&path).unwrap(), &GnssConfig::default(), |_| {});
    assert_eq!((report.format.as_str(), report.fixes), ("NovAtel", 501));
}

fn fixture_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/gnss/sim")
}

#[test]
fn the_committed_simulated_recordings_are_what_the_twin_makes_today() {
    let update = std::env::var_os("ORCHARD_UPDATE_FIXTURES").is_some();
    let mut files = Vec::new();
    let mut truth = None;
    for (format, name) in
        [(GnssFormat::Nmea, "nmea.raw"), (GnssFormat::Novatel, "novatel.raw"), (GnssFormat::Fpd, "fpd.raw")]
    {
        let (bytes, epochs) = recording(format, SEED);
        // the truth does not depend on the format: one file for all three
        let csv = truth_csv(&epochs);
        assert!(truth.as_ref().is_none_or(|t| *t == csv), "{format:?}: the truth differs between formats");
        truth = Some(csv);
        files.push((name, bytes));
    }
    files.push(("truth.csv", truth.unwrap().into_bytes()));
    for (name, bytes) in files {
        let path = fixture_dir().join(name);
        if update {
            std::fs::create_dir_all(fixture_dir()).unwrap();
            std::fs::write(&path, &bytes).unwrap();
        }
        let committed = std::fs::read(&path).unwrap_or_default();
        assert!(
            committed == bytes,
            "{} differs from what the twin makes ({} vs {} bytes); if the change is meant, rewrite with \
             ORCHARD_UPDATE_FIXTURES=1 cargo test --test integration record_gnss_recording:: and rerun tools/gnss_sim_check.py",
            path.display(),
            committed.len(),
            bytes.len()
        );
    }
}
