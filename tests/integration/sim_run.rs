//! `orchard-nav simulate` end to end, through the binary: every shipped scenario simulates, the same
//! seed gives byte-identical recordings, another seed other bytes, and `inspect` reads what it wrote.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::path::Path;
use std::process::Command;

use orchard_nav::sim::run::RECORDING_FILES;

const BIN: &str = env!("CARGO_BIN_EXE_orchard-nav");

fn simulate(scenario: Option<&str>, out: &Path, seed: u64, duration_s: f64) -> String {
    let mut c = Command::new(BIN);
    c.arg("simulate").arg("--out").arg(out).arg("--seed").arg(seed.to_string());
    c.arg("--duration").arg(duration_s.to_string());
    if let Some(s) = scenario {
        c.arg("--scenario").arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/scenarios").join(s));
    }
    let o = c.output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "simulate failed: {stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    stdout
}

fn inspect(file: &Path) -> String {
    let o = Command::new(BIN).arg("inspect").arg(file).output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "inspect {} failed: {text}\n{}", file.display(), String::from_utf8_lossy(&o.stderr));
    text
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn the_same_seed_gives_the_same_bytes_and_another_seed_others() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b, c) = (tmp.path().join("a"), tmp.path().join("b"), tmp.path().join("c"));
    simulate(None, &a, 7, 0.6);
    simulate(None, &b, 7, 0.6);
    simulate(None, &c, 8, 0.6);
    for name in RECORDING_FILES.iter().chain(&["summary.json"]) {
        let (x, y) = (std::fs::read(a.join(name)).unwrap(), std::fs::read(b.join(name)).unwrap());
        assert!(!x.is_empty(), "{name} is empty");
        assert!(x == y, "{name} differs between two runs of the same seed");
    }
    for name in ["lidar.pcap", "gnss.raw", "imu.csv", "truth.tum"] {
        assert_ne!(std::fs::read(a.join(name)).unwrap(), std::fs::read(c.join(name)).unwrap(), "{name}");
    }
}

#[test]
fn every_shipped_scenario_simulates_and_inspect_reads_the_recording() {
    let tmp = tempfile::tempdir().unwrap();
    for scenario in ["paper.toml", "open-sky.toml", "harsh.toml"] {
        let dir = tmp.path().join(scenario);
        simulate(Some(scenario), &dir, 1, 0.5);
        let s = summary(&dir);
        assert_eq!(s["simulated_s"].as_f64().unwrap(), 0.5, "{scenario}");
        // 0.5 s: 5 revolutions of ~75 MSOPs, a DIFOP, 5 GNSS epochs at 10 Hz, 51 IMU samples at 100 Hz
        let packets = s["lidar_packets"].as_u64().unwrap();
        assert!((370..=380).contains(&packets), "{scenario}: {packets} LiDAR packets");
        assert_eq!(s["imu_samples"].as_u64().unwrap(), 51, "{scenario}");
        assert!((5..=6).contains(&s["gnss_epochs"].as_u64().unwrap()), "{scenario}");

        let lidar = inspect(&dir.join("lidar.pcap"));
        assert!(lidar.contains("RS-LiDAR-16 MSOP") && lidar.contains("errors: none"), "{lidar}");
        assert!(lidar.contains("packets lost 0, reordered 0"), "{lidar}");
        let gnss = inspect(&dir.join("gnss.raw"));
        assert!(gnss.contains("raw-bytes recording") && gnss.contains("errors: none"), "{gnss}");
        let imu = inspect(&dir.join("imu.csv"));
        assert!(imu.contains("IMU samples, 51") && imu.contains("(100.0 Hz)"), "{imu}");
        // the copy of the scenario is a scenario, and runs again to the same bytes
        let again = tmp.path().join(format!("{scenario}-again"));
        let copy = dir.join("scenario.toml");
        let o =
            Command::new(BIN).arg("simulate").arg("--scenario").arg(&copy).arg("--out").arg(&again).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert_eq!(std::fs::read(dir.join("gnss.raw")).unwrap(), std::fs::read(again.join("gnss.raw")).unwrap());
        let tum = std::fs::read_to_string(dir.join("truth.tum")).unwrap();
        assert_eq!(tum.lines().count(), 51);
        assert!(std::fs::read_to_string(dir.join("map.svg")).unwrap().starts_with("<svg"));
    }
}

#[test]
fn a_bad_scenario_is_refused_with_its_key() {
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join("bad.toml");
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/scenarios/paper.toml"))
        .unwrap()
        .replace("row_spacing_m = 3.5", "row_spacing_m = -3.5");
    std::fs::write(&bad, text).unwrap();
    let o = Command::new(BIN)
        .args(["simulate", "--out"])
        .arg(tmp.path().join("out"))
        .arg("--scenario")
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("row_spacing_m") && err.contains("bad.toml"), "{err}");
}
