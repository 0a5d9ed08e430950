//! `orchard-nav experiment` end to end: the closed loop on the vehicle's own estimate, its scores,
//! and that the same arguments give the same bytes.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/scenarios").join(name)
}

fn experiment(args: &[&str], out: &Path) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_orchard-nav"))
        .arg("experiment")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Every file under `dir`, relative path → bytes.
fn files(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.strip_prefix(dir).unwrap().to_path_buf(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn the_same_experiment_gives_the_same_bytes_on_one_thread_or_two() {
    let tmp = tempfile::tempdir().unwrap();
    let short = scenario("short-net.toml");
    let args = ["--scenario", short.to_str().unwrap(), "--duration", "30", "--seed", "3"];
    experiment(&[&args[..], &["--jobs", "1"]].concat(), &tmp.path().join("a"));
    experiment(&[&args[..], &["--jobs", "2"]].concat(), &tmp.path().join("b"));
    let (a, b) = (files(&tmp.path().join("a")), files(&tmp.path().join("b")));
    let names: Vec<_> = a.iter().map(|(p, _)| p.display().to_string()).collect();
    for want in
        ["report.md", "report.json", "short-net-seed3-fused/timeline.jsonl", "short-net-seed3-paper/estimate.tum"]
    {
        assert!(names.iter().any(|n| n == want), "{want} missing from {names:?}");
    }
    assert!(names.iter().any(|n| n.ends_with(".svg")), "{names:?}");
    assert_eq!(a.len(), b.len());
    for ((pa, ba), (pb, bb)) in a.iter().zip(&b) {
        assert_eq!(pa, pb);
        assert!(ba == bb, "{} differs between the runs", pa.display());
    }
}

#[test]
fn the_vehicle_drives_a_lane_under_a_net_on_its_own_estimate() {
    let tmp = tempfile::tempdir().unwrap();
    let short = scenario("short-net.toml");
    let out = tmp.path().join("x");
    let md = experiment(&["--scenario", short.to_str().unwrap(), "--methods", "fused"], &out);
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    let run = &report[0];
    assert_eq!(run["method"], "fused", "{md}");
    assert_eq!(run["outcome"], "arrived", "{md}");
    let net = &run["under_net"];
    let (mean, max) = (net["mean_abs"].as_f64().unwrap(), net["max_abs"].as_f64().unwrap());
    assert!(net["count"].as_u64().unwrap() > 100, "{md}");
    assert!(mean < 0.05 && max < 0.15, "under the net: mean {mean} max {max}\n{md}");
    let lateral = run["lateral"]["max_abs"].as_f64().unwrap();
    assert!(lateral < 0.10, "{md}");
    assert!(run["max_step_excess_m"].as_f64().unwrap() <= 0.02, "{md}");
    // the timeline says where the pose came from: RTK lost under the net, the LiDAR carrying it
    let timeline = std::fs::read_to_string(out.join("short-net-seed1-fused/timeline.jsonl")).unwrap();
    assert!(timeline.lines().any(|l| l.contains("\"source\":\"lidar\"") && l.contains("\"under_net\":true")));
    let events = std::fs::read_to_string(out.join("short-net-seed1-fused/events.jsonl")).unwrap();
    assert!(events.contains("\"event\":\"rtk_returned\""), "{events}");
}

/// The experiment drives the navigation core the daemon runs: what it took, recorded as `run
/// --record` records it, replays through `replay` to the same decisions, every one of them — the
/// receiver's IMU sentences among the GNSS bytes.
#[test]
fn a_recorded_experiment_replays_to_every_one_of_its_decisions() {
    let tmp = tempfile::tempdir().unwrap();
    let short = scenario("short-net.toml");
    let out = tmp.path().join("x");
    experiment(&["--scenario", short.to_str().unwrap(), "--methods", "fused", "--duration", "25", "--record"], &out);
    let rec = out.join("short-net-seed1-fused/recording");
    for f in ["gnss.raw", "lidar.pcap", "inputs.jsonl", "decisions.jsonl", "events.jsonl", "recording.json"] {
        assert!(rec.join(f).is_file(), "{f} missing");
    }
    let replayed = tmp.path().join("replay");
    let o = Command::new(env!("CARGO_BIN_EXE_orchard-nav"))
        .arg("--config")
        .arg(rec.join("config.toml"))
        .arg("replay")
        .arg(&rec)
        .arg("--route")
        .arg(rec.join("route.geojson"))
        .arg("--fast")
        .arg("--out")
        .arg(&replayed)
        .output()
        .unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "{stderr}");
    let recorded = std::fs::read_to_string(rec.join("decisions.jsonl")).unwrap();
    let again = std::fs::read_to_string(replayed.join("decisions.jsonl")).unwrap();
    let n = recorded.lines().count();
    assert!(n >= 100, "{n} decisions");
    assert!(recorded == again, "the replay's decisions differ:\n{stdout}");
    assert!(stdout.contains(&format!("reproduced: {n} of {n}")), "{stdout}");
    // the gyro came from the receiver's bytes: its sentences are in the recorded stream
    let raw = std::fs::read(rec.join("gnss.raw")).unwrap();
    assert!(raw.windows(6).filter(|w| w == b"$GTIMU").count() > 1000, "GTIMU sentences in gnss.raw");
}

/// The navigator knows only its configuration: `--config` is what it runs on (a LiDAR said to sit
/// 30 cm from where the scenario's vehicle has it moves the estimate), and the scenario's truth is
/// not copied into it.
#[test]
fn the_navigator_runs_on_its_configuration_not_on_the_scenarios_truth() {
    let tmp = tempfile::tempdir().unwrap();
    let short = scenario("short-net.toml");
    let run = |config: Option<&str>, out: &str| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_orchard-nav"));
        if let Some(text) = config {
            let path = tmp.path().join(format!("{out}.toml"));
            std::fs::write(&path, text).unwrap();
            c.arg("--config").arg(path);
        }
        let o = c
            .args(["experiment", "--methods", "fused", "--duration", "40", "--scenario"])
            .arg(&short)
            .arg("--record")
            .arg("--out")
            .arg(tmp.path().join(out))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let dir = tmp.path().join(out).join("short-net-seed1-fused");
        let recorded = std::fs::read_to_string(dir.join("recording/config.toml")).unwrap();
        let report: serde_json::Value =
            serde_json::from_slice(&std::fs::read(tmp.path().join(out).join("report.json")).unwrap()).unwrap();
        (recorded, report[0]["error"]["mean_abs"].as_f64().unwrap())
    };
    let (defaults, good) = run(None, "a");
    assert!(defaults.contains("imu_position_m = [0.35, 0.0, 0.95]"), "{defaults}");
    let wrong = "[vehicle]\nantenna_position_m = [-0.5, 0.0, 1.3]\n";
    let (told, bad) = run(Some(wrong), "b");
    assert!(told.contains("antenna_position_m = [-0.5, 0.0, 1.3]"), "{told}");
    // an antenna said to be 30 cm behind where it is: the estimate is 30 cm off (the filter's lever
    // arm state cannot learn 15 of its σ in a straight lane)
    assert!(good < 0.03 && bad > 0.1, "mean error {good} m with the right lever arm, {bad} m with it 30 cm off");
}

/// A vehicle whose LiDAR sits turned 1° (and the rest of the install errors): the filter learns the
/// yaw from RTK-fixed driving and reports it beside the truth.
#[test]
fn install_errors_are_in_the_truth_and_the_lidar_yaw_is_learnt() {
    let tmp = tempfile::tempdir().unwrap();
    let short = scenario("short-net.toml");
    let out = tmp.path().join("x");
    let md = experiment(
        &[
            "--scenario",
            short.to_str().unwrap(),
            "--methods",
            "fused",
            "--duration",
            "60",
            "--calibration-error",
            "install",
        ],
        &out,
    );
    assert!(md.contains("short-net+install"), "{md}");
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    let run = &report[0];
    assert_eq!(run["install"]["lidar_rotation_deg"][2].as_f64(), Some(1.0), "{md}");
    let learnt = run["learnt"]["lidar_yaw_deg"].as_array().unwrap();
    let (yaw, sigma) = (learnt[0].as_f64().unwrap(), learnt[1].as_f64().unwrap());
    assert!(
        (yaw - 1.0).abs() < 0.3 && (yaw - 1.0).abs() < 3.0 * sigma.max(0.05) && sigma < 0.5,
        "learnt {yaw}° ± {sigma}°\n{md}"
    );
}

/// `replay` of a `simulate` recording feeds the gyro of the receiver's `$GTIMU` sentences in
/// `gnss.raw` to the navigator, through the same decoder as `run`.
#[test]
fn a_simulate_recording_replays_with_the_receivers_gyro() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("rec");
    let bin = env!("CARGO_BIN_EXE_orchard-nav");
    let short = scenario("short-net.toml");
    let o = Command::new(bin)
        .args(["simulate", "--duration", "6", "--scenario", short.to_str().unwrap(), "--out"])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let replayed = tmp.path().join("replay");
    let o = Command::new(bin)
        .arg("replay")
        .arg(&rec)
        .arg("--route")
        .arg(rec.join("route.geojson"))
        .args(["--fast", "--out"])
        .arg(&replayed)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // 6 s at the receiver's 50 Hz, less the first moments before the first epoch dates them
    let imu: u64 = stdout
        .split(" IMU samples")
        .next()
        .and_then(|s| s.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no IMU count in {stdout}"));
    assert!((250..=301).contains(&imu), "{imu} IMU samples in 6 s: {stdout}");
}

/// A seed, a method or a set of install errors named twice is one run, not two writing one folder.
#[test]
fn a_run_named_twice_runs_once() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("x");
    let o = Command::new(env!("CARGO_BIN_EXE_orchard-nav"))
        .args(["experiment", "--seed", "1,1", "--methods", "fused,fused", "--calibration-error", "install,install"])
        .args(["--duration", "1", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("experiment: 1 run on 1 thread into"), "{stderr}");
    let runs = std::fs::read_dir(&out).unwrap().filter(|e| e.as_ref().unwrap().path().is_dir()).count();
    assert_eq!(runs, 1);
}
