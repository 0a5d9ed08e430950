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
